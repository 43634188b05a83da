# eascal: the two quick-start commands are `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
BENCH_STAMP := $(VENV)/.installed-bench

.PHONY: demo test bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	@# numba's cache of the kernels of a simulation, a Parquet read and a
	@# default calibration, beside the sources (src/eascal/kernels/__pycache__):
	@# valid as long as the sources keep their modification times, so the first
	@# commands after the install load them instead of compiling (a minute or
	@# more on a busy machine).
	d=$$(mktemp -d) && $(BIN)/eascal simulate --output $$d/run --events 2000 --quiet > /dev/null \
	  && $(BIN)/eascal calibrate $$d/run/hits.parquet --geometry $$d/run/geometry.csv \
	     --output $$d/offsets.csv --min-events 2 > /dev/null; status=$$?; rm -rf $$d; exit $$status
	touch $(STAMP)

# The bench extra: hisparc-sapphire, the field's tool that bench/sapphire.py compares with.
$(BENCH_STAMP): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[bench]"
	touch $(BENCH_STAMP)

demo: $(STAMP)
	$(BIN)/eascal demo

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(BENCH_STAMP)
	$(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) build src/*.egg-info
