"""Fault matrix, ``eascal history``: runs that cannot be combined.

Each row of CASES is a command line (``{good}``: a folder of three valid
summaries ``s0.json``, ``s1.json``, ``s2.json`` of one array, days apart, and
their offsets CSVs ``o0.csv``, ``o1.csv``; ``{bad}``: the faulty files the
fixture writes; ``{out}``: an empty output folder), the exit code and a
fragment of the one line on stderr. Every case also checks that nothing is
written, that no input is changed and that no traceback reaches the user.
"""

import json
import shlex

import pytest

from eascal.cli import main
from eascal.cli.exit_codes import EXIT_BAD_INPUT

H = "history {good}/s0.json %s --output {out}/h.csv"

#: (command line, exit code, fragment of the one-line message)
CASES = [
    ("history {good}/s0.json --output {out}/h.csv", EXIT_BAD_INPUT, "at least 2 runs, got 1"),
    (H % "{bad}/corrupt.json", EXIT_BAD_INPUT, "corrupt.json: is not valid JSON"),
    (H % "{bad}/not_summary.json", EXIT_BAD_INPUT, "not an eascal summary"),
    (H % "{bad}/other_array.json", EXIT_BAD_INPUT, "another array?"),
    (H % "{bad}/no_span.json", EXIT_BAD_INPUT, "records no time span"),
    (H % "{good}/o1.csv", EXIT_BAD_INPUT, "give the start of every run with --times"),
    (H % "{bad}/offsets_nan.csv --times 0,1", EXIT_BAD_INPUT, "column 'offset_ns', row 0"),
    (H % "{bad}/runs.txt", EXIT_BAD_INPUT, "neither a summary JSON"),
    (H % "{bad}/nowhere.json", EXIT_BAD_INPUT, "nowhere.json: no such file (RUN)"),
    (H % "{good}/s1.json --times 1,2,3", EXIT_BAD_INPUT, "--times gives 3 time(s) for 2 runs"),
    (H % "{good}/s1.json --times yesterday", EXIT_BAD_INPUT, "--times: time 'yesterday'"),
    (H % "{good}/s1.json --split-at noon", EXIT_BAD_INPUT, "--split-at: time 'noon'"),
    (H % "{good}/s1.json --jump-sigma 0", EXIT_BAD_INPUT, "jump_sigma must be > 0"),
    (H % "{good}/s1.json --reference-detector 12345", EXIT_BAD_INPUT,
     "reference detector 12345 is in none of the runs"),
    (H % "{good}/s1.json --reference-detector 3", EXIT_BAD_INPUT,
     "reference detector 3 is not calibrated"),
    ("history {good}/s0.json {good}/s1.json --output {good}/s1.json", EXIT_BAD_INPUT,
     "an input is never written"),
    (H % "{good}/s1.json --jumps {out}/h.csv", EXIT_BAD_INPUT, "name the same file"),
    ("history {good}/s0.json {good}/s1.json --output {out}/h.txt", EXIT_BAD_INPUT,
     "must end in .csv"),
    (H % "{good}/s1.json --report {out}/h.pdf", EXIT_BAD_INPUT, "must end in .html"),
    ("history {good}/s0.json {good}/s1.json", EXIT_BAD_INPUT, "--output"),
]

DAY = 86400 * 10**9


def summary(day, ids, offsets, status=None, span=True):
    """A small valid summary JSON of a run of ``day``."""
    n = len(ids)
    status = status or ["ok"] * n
    return {"characteristic_plane": {"a": 4e-3, "b": 7e-3, "theta0_rad": 8.1e-3, "phi0_rad": 1.05},
            "premodulation": None, "passes": 3, "converged": True, "harmonics_before": [],
            "harmonics_after": [], "statistical_floor_ns": 0.1,
            "event_counts": {"total": 1000, "fitted": 990}, "detector_counts": {"ok": n},
            "config": {"reference_detector": None},
            "inputs": {"time_span_ns": [day * DAY, day * DAY + 3600 * 10**9] if span else None},
            "detectors": {"detector_id": ids, "x": [float(i) for i in range(n)],
                          "y": [float(i % 2) for i in range(n)],
                          "offset_ns": [o if s == "ok" else None for o, s in zip(offsets, status)],
                          "sigma_ns": [0.1 if s == "ok" else None for s in status],
                          "status": status}}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("faults_history")
    good, bad = root / "good", root / "bad"
    good.mkdir()
    bad.mkdir()
    ids = [0, 1, 2, 3]
    for day in range(3):
        status = ["ok", "ok", "ok", "no_hits"] if day == 1 else None
        (good / f"s{day}.json").write_text(json.dumps(summary(day, ids, [0.0, 0.5, -0.5, 1.0],
                                                              status)))
    for day in range(2):
        (good / f"o{day}.csv").write_text("detector_id,offset_ns,sigma_ns,n_hits,status\n"
                                          "0,0.0,0.1,50,ok\n1,0.5,0.1,50,ok\n2,0.0,0.1,50,ok\n")
    (bad / "corrupt.json").write_text('{"passes": 3,')
    (bad / "not_summary.json").write_text('{"passes": 3}')
    (bad / "other_array.json").write_text(json.dumps(summary(4, [100, 101, 102],
                                                             [0.0, 0.1, 0.2])))
    (bad / "no_span.json").write_text(json.dumps(summary(4, ids, [0.0] * 4, span=False)))
    (bad / "offsets_nan.csv").write_text("detector_id,offset_ns,sigma_ns,n_hits,status\n"
                                         "0,nan,0.1,50,ok\n1,0.5,0.1,50,ok\n")
    (bad / "runs.txt").write_text("s0.json\n")
    return {"good": good, "bad": bad}


def _listing(*folders):
    return {p: p.stat().st_mtime_ns for f in folders for p in sorted(f.iterdir())}


@pytest.mark.parametrize("command, code, fragment", CASES)
def test_bad_history(files, tmp_path, capsys, command, code, fragment):
    capsys.readouterr()
    before = _listing(files["good"], files["bad"])
    assert main(shlex.split(command.format(out=tmp_path, **files))) == code
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    assert fragment in err, err
    assert list(tmp_path.iterdir()) == []                                 # nothing written
    assert _listing(files["good"], files["bad"]) == before              # no input touched


def test_good_files_combine(files, tmp_path, capsys):
    """The fixture's valid runs do combine: the faults above are the only faults."""
    assert main(["history", str(files["good"] / "s0.json"), str(files["good"] / "s1.json"),
                 str(files["good"] / "s2.json"), "--output", str(tmp_path / "h.csv")]) == 0
    assert len((tmp_path / "h.csv").read_text().splitlines()) == 1 + 3 * 4
