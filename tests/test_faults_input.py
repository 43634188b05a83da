"""Fault matrix, bad input: hits, geometry, offsets and options that eascal
cannot use (docs/conventions.md §5).

Each row of CASES is a command line (``{run}``: a small run of ``eascal
simulate``; ``{bad}``: the folder of faulty files the fixture writes;
``{out}``: an empty output folder), the exit code and a fragment of the one
line on stderr. Every case also checks that nothing is written and that no
traceback reaches the user.
"""


import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from helpers import assert_refused

from eascal.cli import main
from eascal.cli.exit_codes import EXIT_BAD_INPUT

CAL = "calibrate {bad}/%s --geometry {run}/geometry.csv --output {out}/o.csv"
REC = "reconstruct {bad}/%s --geometry {run}/geometry.csv --output {out}/e.parquet"
RUN = "calibrate {run}/hits.parquet --geometry {run}/geometry.csv --output {out}/o.csv"
GEO = "calibrate {run}/hits.parquet --geometry {bad}/%s --output {out}/o.csv"

#: The faulty hits files: (file, the fragments of its message).
BAD_HITS = [
    ("nan_time.parquet", "column 'time_ns', row 17"),
    ("missing_column.parquet", "column 'time_ns': missing column"),
    ("float32_time.parquet", "float32"),
    ("unknown_detector.parquet", "row 123"),
    ("duplicate_hit.parquet", "row 201"),
    ("non_contiguous.parquet", "not contiguous"),
    ("empty.parquet", "empty.parquet"),
    ("truncated.parquet", "truncated.parquet"),
    ("nowhere.parquet", "nowhere.parquet"),
    ("nan_time.csv", "nan_time.csv"),
    ("no_rows.csv", "no data rows"),
]

#: (command line, exit code, fragment of the one-line message)
CASES = (
    [(CAL % name, EXIT_BAD_INPUT, fragment) for name, fragment in BAD_HITS]
    + [(REC % name, EXIT_BAD_INPUT, fragment) for name, fragment in BAD_HITS[:4]]
    + [
        (GEO % "duplicate_id.csv", EXIT_BAD_INPUT, "duplicate_id.csv"),
        (GEO % "nan_x.csv", EXIT_BAD_INPUT, "nan_x.csv"),
        (GEO % "collinear.csv", EXIT_BAD_INPUT, "collinear"),
        (GEO % "no_y.csv", EXIT_BAD_INPUT, "no_y.csv"),
        (CAL % "zero_charge.parquet" + " --weights charge", EXIT_BAD_INPUT,
         "column 'charge', row 7"),
        (RUN + " --weights charge --min-hits 1", EXIT_BAD_INPUT,
         "--weights charge needs a 'charge' column"),
        (RUN + " --min-events 1000000", EXIT_BAD_INPUT, "at least 1,000,000"),
        (RUN + " --reference-detector 12345", EXIT_BAD_INPUT, "12345"),
        (RUN + " --zenith-range 60:10", EXIT_BAD_INPUT, "zenith range"),
        (RUN + " --premodulation x", EXIT_BAD_INPUT, "--premodulation"),
        (RUN + " --solver gauss", EXIT_BAD_INPUT, "--solver"),
        (RUN + " --bogus", EXIT_BAD_INPUT, "--bogus"),
        (RUN + " --tree T", EXIT_BAD_INPUT, "apply to a .root file only"),
        (RUN + " --window 1h", EXIT_BAD_INPUT, "--window needs --events"),
        (RUN + " --core ldf", EXIT_BAD_INPUT, "--core ldf needs a conical front"),
        (RUN + " --front-thickness 1", EXIT_BAD_INPUT, "--front-slope"),
        ("calibrate {run}/hits.parquet --geometry {run}/geometry.csv", EXIT_BAD_INPUT,
         "--output"),
        ("reconstruct {run}/hits.parquet --geometry {run}/geometry.csv --offsets "
         "{bad}/offsets_nan.csv --output {out}/e.parquet", EXIT_BAD_INPUT, "offsets_nan.csv"),
        ("report {bad}/bad.json --output {out}/r.html", EXIT_BAD_INPUT, "bad.json"),
        ("simulate --output {out}/s --harmonic 1:0.05", EXIT_BAD_INPUT, "n:g:phi"),
        ("simulate --output {out}/s --events 0", EXIT_BAD_INPUT, "--events"),
        ("simulate --output {out}/s --noise-rate 5", EXIT_BAD_INPUT, "--realistic"),
        ("nonsense", EXIT_BAD_INPUT, "nonsense"),
    ]
)


def _write(path, columns):
    pq.write_table(pa.table(columns), path)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A run of 600 events on the paper's grid and the faulty files made of it."""
    root = tmp_path_factory.mktemp("faults_input")
    run, bad = root / "run", root / "bad"
    assert main(["simulate", "--output", str(run), "--events", "600", "--seed", "3"]) == 0
    bad.mkdir()
    table = pq.read_table(run / "hits.parquet").slice(0, 5000)
    cols = {n: table[n].to_numpy() for n in table.column_names}

    def variant(name, drop=(), **changes):
        new = {k: v for k, v in cols.items() if k not in drop}
        new.update(changes)
        _write(bad / name, new)

    t = cols["time_ns"].copy()
    t[17] = np.nan
    variant("nan_time.parquet", time_ns=t)
    variant("missing_column.parquet", drop=("time_ns",))
    variant("float32_time.parquet", time_ns=cols["time_ns"].astype(np.float32))
    d = cols["detector_id"].copy()
    d[123] = 9999
    variant("unknown_detector.parquet", detector_id=d)
    d = cols["detector_id"].copy()
    d[201] = d[200]
    variant("duplicate_hit.parquet", detector_id=d)
    e = cols["event_id"].copy()
    e[350] = e[0]
    variant("non_contiguous.parquet", event_id=e)
    q = np.ones(cols["time_ns"].size)
    q[7] = 0.0
    variant("zero_charge.parquet", charge=q)
    _write(bad / "empty.parquet", {k: v[:0] for k, v in cols.items()})
    data = (run / "hits.parquet").read_bytes()
    (bad / "truncated.parquet").write_bytes(data[: len(data) // 2])
    (bad / "nan_time.csv").write_text("event_id,detector_id,time_ns\n1,0,0.5\n1,1,nan\n")
    (bad / "no_rows.csv").write_text("event_id,detector_id,time_ns\n")

    lines = (run / "geometry.csv").read_text().splitlines()
    header, first, rest = lines[0], lines[1], lines[2:]
    (bad / "duplicate_id.csv").write_text("\n".join([header, first, first, *rest]) + "\n")
    nan_row = first.split(",")
    nan_row[header.split(",").index("x")] = "nan"
    (bad / "nan_x.csv").write_text("\n".join([header, ",".join(nan_row), *rest]) + "\n")
    (bad / "collinear.csv").write_text(
        "detector_id,x,y\n" + "".join(f"{i},{i}.0,0.0\n" for i in range(100)))
    (bad / "no_y.csv").write_text("detector_id,x\n" + "".join(f"{i},{i}.0\n" for i in range(100)))
    offsets = (run / "truth_offsets.csv").read_text().splitlines()
    data_rows = [i for i, line in enumerate(offsets) if line[:1].isdigit()]
    row = offsets[data_rows[0]].split(",")
    row[1] = "nan"
    offsets[data_rows[0]] = ",".join(row)
    (bad / "offsets_nan.csv").write_text("\n".join(offsets) + "\n")
    (bad / "bad.json").write_text("{not json")
    return {"run": run, "bad": bad}


@pytest.mark.parametrize("command, code, fragment", CASES)
def test_bad_input(files, tmp_path, capsys, command, code, fragment):
    assert_refused(capsys, command, code, fragment, tmp_path, files["bad"], **files)
