"""Fault matrix, the hit filter: --duplicates, --min-charge and --hit-cut on
inputs they cannot act on (docs/conventions.md §5).

Each row of CASES is a command line (``{run}``: a small run of ``eascal
simulate``, whose hits have no charge and no status; ``{bad}``: the files the
fixture writes from its first 5000 rows: ``dup.parquet`` with a detector hit
twice, ``status.parquet`` / ``status.csv`` / ``status.root`` with a charge
and a ``status``, ``text_status.parquet`` with a string status,
``nan_status.parquet`` with a nan status at row 9; ``{out}``: an empty
output folder), the exit code and a fragment of the one line on stderr.
Every case checks that nothing is written and no traceback is printed.
"""


import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from helpers import assert_refused

from eascal.cli import main
from eascal.cli.exit_codes import EXIT_BAD_INPUT

GEO = "--geometry {run}/geometry.csv"
CAL = "calibrate {bad}/%s " + GEO + " --output {out}/o.csv"
REC = "reconstruct {bad}/%s " + GEO + " --output {out}/e.parquet"
CONV = "convert {bad}/%s {out}/c.parquet " + GEO
RUN = "calibrate {run}/hits.parquet " + GEO + " --output {out}/o.csv"

#: (command line, exit code, fragment of the one-line message)
CASES = [
    (CAL % "dup.parquet", EXIT_BAD_INPUT, "give --duplicates first|largest to keep one"),
    (REC % "dup.parquet", EXIT_BAD_INPUT, "give --duplicates first|largest to keep one"),
    (CONV % "dup.parquet", EXIT_BAD_INPUT, "give --duplicates first|largest to keep one"),
    (CAL % "dup.parquet" + " --duplicates largest", EXIT_BAD_INPUT,
     "--duplicates largest needs a 'charge' column"),
    (RUN + " --min-charge 0.001", EXIT_BAD_INPUT, "--min-charge needs a 'charge' column"),
    (RUN + " --min-charge 0.001 --out-of-core", EXIT_BAD_INPUT,
     "--min-charge needs a 'charge' column"),
    (REC % "dup.parquet" + " --min-charge 0.001", EXIT_BAD_INPUT,
     "--min-charge needs a 'charge' column"),
    (RUN + " --min-charge -1", EXIT_BAD_INPUT, "must be >= 0"),
    (RUN + " --duplicates last", EXIT_BAD_INPUT, "--duplicates"),
    (RUN + " --hit-cut status>>3", EXIT_BAD_INPUT, "is not COLUMN OP NUMBER"),
    (RUN + " --hit-cut 'status>=3 or 1'", EXIT_BAD_INPUT, "is not COLUMN OP NUMBER"),
    (RUN + " --hit-cut status>=3", EXIT_BAD_INPUT, "column 'status': missing column"),
    (RUN + " --hit-cut status>=3 --out-of-core", EXIT_BAD_INPUT,
     "column 'status': missing column"),
    (CAL % "status.csv" + " --hit-cut quality==1", EXIT_BAD_INPUT,
     "column 'quality': missing column"),
    (CAL % "status.root" + " --hit-cut quality==1", EXIT_BAD_INPUT,
     "column 'quality': missing branch"),
    (CONV % "status.parquet" + " --hit-cut quality==1", EXIT_BAD_INPUT,
     "column 'quality': missing column"),
    (CAL % "text_status.parquet" + " --hit-cut status>=3", EXIT_BAD_INPUT,
     "expected numbers for --hit-cut"),
    (CAL % "nan_status.parquet" + " --hit-cut status>=3", EXIT_BAD_INPUT,
     "column 'status', row 9: value is nan"),
    (CAL % "status.parquet" + " --min-charge 1e9", EXIT_BAD_INPUT,
     "no hits left after the hit filter"),
    (REC % "status.csv" + " --hit-cut status>99", EXIT_BAD_INPUT,
     "no hits left after the hit filter"),
]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A run of 600 events and the files of the module docstring."""
    root = tmp_path_factory.mktemp("faults_hitcuts")
    run, bad = root / "run", root / "bad"
    assert main(["simulate", "--output", str(run), "--events", "600", "--seed", "3"]) == 0
    bad.mkdir()
    table = pq.read_table(run / "hits.parquet").slice(0, 5000)
    cols = {n: table[n].to_numpy() for n in ("event_id", "detector_id", "time_ns")}
    n = cols["time_ns"].size
    d = cols["detector_id"].copy()
    d[201] = d[200]
    pq.write_table(pa.table({**cols, "detector_id": d}), bad / "dup.parquet")
    status = {**cols, "charge": np.ones(n), "status": np.full(n, 5, dtype=np.int16)}
    pq.write_table(pa.table(status), bad / "status.parquet")
    pq.write_table(pa.table({**status, "status": np.full(n, "ok")}),
                   bad / "text_status.parquet")
    s = np.full(n, 5.0)
    s[9] = np.nan
    pq.write_table(pa.table({**status, "status": s}), bad / "nan_status.parquet")
    with open(bad / "status.csv", "w") as f:
        f.write(",".join(status) + "\n")
        np.savetxt(f, np.column_stack(list(status.values())), delimiter=",",
                   fmt=["%d", "%d", "%.17g", "%.17g", "%d"])
    uproot = pytest.importorskip("uproot")
    with uproot.recreate(bad / "status.root") as f:
        f.mktree("hits", {k: v.dtype for k, v in status.items()})
        f["hits"].extend(status)
    return {"run": run, "bad": bad}


@pytest.mark.parametrize("command, code, fragment", CASES)
def test_bad_input(files, tmp_path, capsys, command, code, fragment):
    assert_refused(capsys, command, code, fragment, tmp_path, files["bad"], **files)
