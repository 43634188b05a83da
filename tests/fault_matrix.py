"""The fault matrix: every bad-input and fault case that the tests run, as
one table (docs/faults.md).

The rows live in the test files that run them (``tests/test_faults_*.py``,
each case a parametrized row: the command line, the exit code and a fragment
of the one line the command prints); this module only gathers and renders
them, so that the table cannot drift from the tests.
``tests/test_fault_matrix.py`` checks that docs/faults.md is the rendering of
the rows; after adding a row, regenerate it with::

    .venv/bin/python tests/fault_matrix.py > docs/faults.md
"""

from __future__ import annotations

import importlib
import shlex
import signal
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: (test module, the title of its part of the table, the name of its rows)
PARTS = (
    ("test_faults_input", "Bad input: hits, geometry, offsets, options", "CASES"),
    ("test_faults_paths", "Inputs never written, preflight, run folders", "FAULTS"),
    ("test_faults_integrity", "Corrupt files and a wrong truth", "FAULTS"),
    ("test_faults_signals", "Signals at any instant", "SIGNAL_CASES"),
    ("test_faults_verdict", "Science that fails: the verdict and --strict", "CASES"),
    ("test_faults_rootobj", "ROOT object trees: layouts eascal cannot read", "CASES"),
    ("test_faults_hisparc", "HiSPARC ESD files: stations, tables, layouts", "CASES"),
    ("test_faults_hitcuts", "The hit filter: --duplicates, --min-charge, --hit-cut", "CASES"),
    ("test_faults_simulate", "simulate: arrays, sites, event times, offset changes", "CASES"),
    ("test_faults_history", "Runs that cannot be combined: eascal history", "CASES"),
    ("test_faults_plan", "plan: arrays, realistic showers, the quick simulation", "CASES"),
    ("test_faults_report", "Summaries the report cannot draw: eascal report", "CASES"),
    ("test_faults_options", "Options without the option they refine", "CASES"),
)

#: Faults that no command line can cause, made in the test by replacing a
#: function: (case, exit code, fragment, the test that makes it).
INJECTED = (
    ("an internal failure during the calibration", 1, "internal error",
     "test_cli.py::test_internal_failure_is_exit_1_and_writes_nothing"),
    ("the disk fills while the outputs are written", 1, "No space left on device",
     "test_cli.py::test_disk_full_while_writing_is_exit_1_and_leaves_nothing"),
)

HEADER = """\
# Fault matrix

Every bad-input and fault case that the tests run, with the exit code and a
fragment of the one line eascal prints (docs/conventions.md §5: 0 success, 1
an internal failure, 2 bad input or usage, 3 a calibration whose verdict is
not `ok` under `--strict`, 130 and 143 SIGINT and SIGTERM). In every case of
exit 2 nothing is written, and nothing the user gave is changed; after a
signal nothing is written either, unless it came during the renames that
publish the outputs, which it does not split (the line then names the
outputs, which stand complete); no temporary file is ever left and no case
prints a traceback. The placeholders in braces are the files each test
builds: see the docstring of its test file.

Generated from the rows of `tests/test_faults_*.py` by
`tests/fault_matrix.py` (`.venv/bin/python tests/fault_matrix.py >
docs/faults.md`); `tests/test_fault_matrix.py` keeps the two equal.
"""


def _values(row):
    """The values of a row: a tuple, or the values of a ``pytest.param``."""
    return tuple(getattr(row, "values", row))


def _command(words) -> str:
    """A command line as the user types it, with its placeholders."""
    if isinstance(words, str):
        return words
    return " ".join(w if shlex.quote(w.replace("{", "").replace("}", "")) == w.replace(
        "{", "").replace("}", "") else shlex.quote(w) for w in words)


def _cell(text: str) -> str:
    """Code in a Markdown table cell."""
    return "`" + str(text).replace("|", "\\|").replace("`", "'") + "`"


def normalise(module: str, row) -> tuple[str, int, str]:
    """(the case as Markdown, exit code, message fragment) of a row of ``module``."""
    v = _values(row)
    if module == "test_faults_integrity":       # (case, command, code, fragment)
        return f"{v[0]}: {_cell('eascal ' + _command(v[1]))}", v[2], v[3]
    if module == "test_faults_signals":         # (command, signal, code, fragment, instants)
        name = signal.Signals(v[1]).name
        return f"{name} at {v[4]} instants over {_cell('eascal ' + _command(v[0]))}", v[2], v[3]
    return _cell("eascal " + _command(v[0])), v[1], v[2]


def rows():
    """Every row of the matrix: (part title, command, exit code, fragment)."""
    sys.path.insert(0, str(HERE))
    try:
        for module, title, name in PARTS:
            for row in getattr(importlib.import_module(module), name):
                yield (title, *normalise(module, row))
    finally:
        sys.path.remove(str(HERE))


def render() -> str:
    """The Markdown of docs/faults.md."""
    lines = [HEADER]
    current = None
    for title, command, code, fragment in rows():
        if title != current:
            lines += ["", f"## {title}", "", "| command | exit | message contains |",
                      "|---|---|---|"]
            current = title
        lines.append(f"| {command} | {code} | {_cell(fragment)} |")
    lines += ["", "## Faults of the machine, injected by the tests", "",
              "| case | exit | message contains | test |", "|---|---|---|---|"]
    lines += [f"| {case} | {code} | {_cell(fragment)} | `tests/{test}` |"
              for case, code, fragment, test in INJECTED]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(render())
