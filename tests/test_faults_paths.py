"""Faults of the paths and the preflight: each a row (command line, exit code,
fragment of the one-line message) of the fault matrix.

Every row is refused before any hit is read (the readers are replaced by
ones that fail the test), with one line on stderr, exit 2, and nothing
written: the inputs are unchanged and no file appears.
"""

import dataclasses
import hashlib
import json
import os

import numpy as np
import pytest

from eascal import io
from eascal.cli import main
from eascal.io.formats import hits_formats, register_format

# (command line, exit code, fragment of the message). {run}: a simulate run
# folder of a 3 × 3 grid; {other}: one of a 2 × 2 grid; {hitsdir}: a
# directory of two hits files; {tmp}: an empty scratch folder (with a file
# 'a_file', a symlink 'link.csv' to {run}/hits.parquet and an empty folder
# 'empty'); {dirty}: a run folder with a foreign file in it.
CAL = "calibrate {run}/hits.parquet --geometry {run}/geometry.csv"
FAULTS = [
    # no input is ever written
    (CAL + " --output {run}/hits.parquet", 2, "--output and HITS name the same file"),
    (CAL + " --output {run}/geometry.csv", 2, "--output and --geometry name the same file"),
    (CAL + " --output {tmp}/o.csv --summary {run}/hits.parquet", 2,
     "--summary and HITS name the same file"),
    (CAL + " --output {tmp}/link.csv", 2, "--output and HITS name the same file"),
    (CAL + " --output {tmp}/../tmp/o.csv --report {tmp}/o.csv", 2,
     "--output and --report name the same file"),
    (CAL + " --output {run}/sub/../hits.parquet", 2, "--output and HITS name the same file"),
    (CAL + " --output {tmp}/o.csv --truth {run} --summary {run}/truth_offsets.csv", 2,
     "--summary and --truth name the same file"),
    (CAL + " --output {tmp}/o.csv --events {run}/truth_events.parquet --window 1h "
     "--windows-output {tmp}/o.csv", 2, "--output and --windows-output name the same file"),
    ("calibrate {run} --geometry {run}/geometry.csv --output {run}/o.csv", 2,
     "--output lies inside the input directory of HITS"),
    ("calibrate {hitsdir} --geometry {run}/geometry.csv --output {hitsdir}/o.csv", 2,
     "--output lies inside the input directory of HITS"),
    ("reconstruct {run}/hits.parquet --geometry {run}/geometry.csv --offsets {tmp}/o.csv "
     "--output {tmp}/o.csv", 2, "--output and --offsets name the same file"),
    ("reconstruct {hitsdir} --geometry {run}/geometry.csv --output {hitsdir}/e.parquet", 2,
     "--output lies inside the input directory of HITS"),
    ("convert {run}/hits.parquet {run}/hits.parquet --geometry {run}/geometry.csv", 2,
     "DST and SRC name the same file"),
    ("convert {run}/hits.parquet {run}/geometry.csv --geometry {run}/geometry.csv", 2,
     "DST and --geometry name the same file"),
    ("convert {hitsdir} {hitsdir}/all.parquet --geometry {run}/geometry.csv", 2,
     "DST lies inside the input directory of SRC"),
    ("report {tmp}/s.json --output {tmp}/s.json", 2,
     "--output and SUMMARY.json name the same file"),
    ("plan --geometry {run}/geometry.csv --target 0.1 --json {run}/geometry.csv", 2,
     "--json and --geometry name the same file"),
    ("simulate --output {run} --overwrite --geometry {run}/geometry.csv", 2,
     "the input --geometry lies inside the output directory of --output"),
    # an output's suffix is the format written
    (CAL + " --output {tmp}/o.parquet", 2,
     "--output writes the offsets CSV: its name must end in .csv"),
    (CAL + " --output {tmp}/o.csv --summary {tmp}/s.csv", 2,
     "--summary writes the summary JSON: its name must end in .json"),
    (CAL + " --output {tmp}/o.csv --report {tmp}/r.json", 2,
     "--report writes the HTML report: its name must end in .html"),
    ("reconstruct {run}/hits.parquet --geometry {run}/geometry.csv --output {tmp}/e.csv", 2,
     "--output writes the events Parquet file: its name must end in .parquet"),
    ("convert {run}/hits.parquet {tmp}/h.txt --geometry {run}/geometry.csv", 2,
     "its name must end in .parquet, .csv or .root"),
    ("report {tmp}/s.json --output {tmp}/r.pdf", 2, "its name must end in .html"),
    ("plan --grid 3x3:20 --target 0.1 --json {tmp}/plan.csv", 2,
     "--json writes the plan JSON: its name must end in .json"),
    # outputs that cannot be written, found first
    (CAL + " --output {tmp}/nonexist/o.csv", 2, "cannot write here: directory"),
    (CAL + " --output {tmp}/o.csv --summary {tmp}/a_file/s.json", 2,
     "cannot write here: "),
    (CAL + " --output {tmp}/empty", 2, "its name must end in .csv"),
    ("reconstruct {run}/hits.parquet --geometry {run}/geometry.csv "
     "--output {tmp}/nonexist/e.parquet", 2, "cannot write here: directory"),
    ("convert {run}/hits.parquet {tmp}/nonexist/h.csv --geometry {run}/geometry.csv", 2,
     "cannot write here: directory"),
    ("report {tmp}/s.json --output {tmp}/nonexist/r.html", 2, "cannot write here: directory"),
    ("plan --grid 3x3:20 --target 0.1 --json {tmp}/nonexist/p.json", 2,
     "cannot write here: directory"),
    ("simulate --output {tmp}/a_file --events 10", 2, "a_file: exists and is not a directory"),
    ("simulate --output {tmp}/a_file/run --events 10", 2, "a_file' is not a directory"),
    # inputs that are missing
    ("calibrate {tmp}/nowhere.parquet --geometry {run}/geometry.csv --output {tmp}/o.csv", 2,
     "nowhere.parquet: no such file or directory (HITS)"),
    (CAL + " --output {tmp}/o.csv --truth {tmp}/nowhere", 2, "no such directory (--truth)"),
    (CAL + " --output {tmp}/o.csv --truth {tmp}/empty", 2,
     "truth_offsets.csv: no such file (--truth)"),
    (CAL + " --output {tmp}/o.csv --truth {run}/hits.parquet", 2,
     "is not a directory (--truth)"),
    (CAL + " --output {tmp}/o.csv --events {tmp}/nowhere.parquet --window 1h "
     "--summary {tmp}/s.json", 2, "nowhere.parquet: no such file (--events)"),
    ("reconstruct {run}/hits.parquet --geometry {run}/geometry.csv --offsets {tmp}/no.csv "
     "--output {tmp}/e.parquet", 2, "no.csv: no such file (--offsets)"),
    ("convert {tmp}/nowhere.csv {tmp}/h.parquet --geometry {run}/geometry.csv", 2,
     "nowhere.csv: no such file or directory (SRC)"),
    ("report {tmp}/nowhere.json --output {tmp}/r.html", 2, "no such file (SUMMARY.json)"),
    ("simulate --geometry {tmp}/nowhere.csv --output {tmp}/new", 2,
     "nowhere.csv: no such file (--geometry)"),
    # a truth of another array
    (CAL + " --output {tmp}/o.csv --truth {other}", 2,
     "no true offset of detector 4 of the geometry (--truth of another array?)"),
    # options that exclude each other
    (CAL + " --output {tmp}/o.csv --workers 2 --out-of-core", 2,
     "--out-of-core and --workers exclude each other"),
    (CAL + " --output {tmp}/o.csv --scheduler tcp://127.0.0.1:1 --out-of-core", 2,
     "--out-of-core and --scheduler exclude each other"),
    # simulate into a folder that holds something
    ("simulate --output {run} --events 10", 2,
     "the output folder is not empty (4 entries): give --overwrite"),
    ("simulate --output {dirty} --events 10 --overwrite", 2,
     "the folder also holds 'notes.txt': eascal deletes no file it did not write"),
]


def _simulate(out, grid):
    assert main(["simulate", "--output", str(out), "--grid", grid, "--events", "300",
                 "--seed", "2"]) == 0


@pytest.fixture(scope="module")
def places(tmp_path_factory):
    """The folders of the rows, built once; rows must leave them unchanged."""
    base = tmp_path_factory.mktemp("faults")
    run, other, dirty = base / "run", base / "other", base / "dirty"
    _simulate(run, "3x3:20")
    _simulate(other, "2x2:20")
    _simulate(dirty, "2x2:20")
    (dirty / "notes.txt").write_text("the user's, not eascal's")
    hitsdir = base / "hitsdir"
    hitsdir.mkdir()
    geometry = io.read_geometry(run / "geometry.csv")
    hits = io.read_hits(run / "hits.parquet", geometry)
    first = np.arange(hits.n_events) < hits.n_events // 2
    io.write_hits(hits.select_events(first), geometry, hitsdir / "part-0.parquet")
    io.write_hits(hits.select_events(~first), geometry, hitsdir / "part-1.parquet")
    tmp = base / "tmp"
    tmp.mkdir()
    (tmp / "a_file").write_text("not a directory")
    (tmp / "empty").mkdir()
    (tmp / "link.csv").symlink_to(run / "hits.parquet")
    (tmp / "s.json").write_text(json.dumps({"not": "read"}))
    return {"run": run, "other": other, "dirty": dirty, "hitsdir": hitsdir, "tmp": tmp}


def _tree(base):
    """Every path under ``base`` with a digest of its content."""
    return {p.relative_to(base).as_posix(): (hashlib.sha256(p.read_bytes()).hexdigest()
                                              if p.is_file() and not p.is_symlink() else "")
            for p in sorted(base.rglob("*"))}


@pytest.fixture
def no_hits_read(monkeypatch):
    """Fail the test if a hits file (or any Parquet file) is opened."""
    import eascal.io.parquet

    def refuse(*args, **kwargs):
        raise AssertionError("a hits file was read before the preflight refused")

    saved = hits_formats()
    for fmt in saved.values():
        register_format(dataclasses.replace(fmt, source=refuse))
    monkeypatch.setattr(eascal.io.parquet, "open_parquet", refuse)
    yield
    for fmt in saved.values():
        register_format(fmt)


@pytest.mark.parametrize("line, code, fragment", FAULTS,
                         ids=[f"{i:02d}-{row[0].split()[0]}" for i, row in enumerate(FAULTS)])
def test_fault(places, no_hits_read, capsys, line, code, fragment):
    base = places["run"].parent
    before = _tree(base)
    argv = [word.format(**{k: str(v) for k, v in places.items()}) for word in line.split()]
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"eascal {argv[0]}: error: ") and fragment in err, err
    assert _tree(base) == before  # no input changed, nothing left behind


def test_a_preflight_failure_comes_before_reading_huge_hits(places, tmp_path, capsys):
    # Regression (issue 12, "failing late"): --output nonexist/o.csv was found
    # after the whole calibration. Hits that would take long to read (a file
    # that is no Parquet at all, 8 MB of zeros) are never opened: the
    # preflight's message comes first.
    huge = tmp_path / "huge.parquet"
    with open(huge, "wb") as f:
        f.truncate(8 << 20)
    assert main(["calibrate", str(huge), "--geometry", str(places["run"] / "geometry.csv"),
                 "--output", str(tmp_path / "nonexist" / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "nonexist" in err and "huge.parquet" not in err, err


def test_the_output_is_an_input_refused_for_a_relative_path(places, monkeypatch, capsys):
    # Regression (issue 12, "inputs overwritten"): --output s/hits.parquet
    # replaced the hits with the offsets CSV.
    monkeypatch.chdir(places["run"])
    before = _tree(places["run"])
    assert main(["calibrate", "hits.parquet", "--geometry", "geometry.csv",
                 "--output", "./hits.parquet"]) == 2
    assert "--output and HITS name the same file" in capsys.readouterr().err
    assert _tree(places["run"]) == before


def test_a_hard_link_to_an_input_is_the_input(places, tmp_path, capsys):
    link = tmp_path / "o.csv"
    os.link(places["run"] / "geometry.csv", link)
    assert main(["calibrate", str(places["run"] / "hits.parquet"), "--geometry",
                 str(places["run"] / "geometry.csv"), "--output", str(link)]) == 2
    assert "--output and --geometry name the same file" in capsys.readouterr().err


def test_simulate_overwrite_replaces_the_run_and_nothing_else(tmp_path, capsys):
    # Regression (issue 12, item 7): simulate into an existing folder left
    # stale files beside the new ones.
    out = tmp_path / "run"
    _simulate(out, "3x3:20")
    old = _tree(out)
    assert main(["simulate", "--output", str(out), "--grid", "2x2:20", "--events", "300",
                 "--seed", "3"]) == 2
    assert _tree(out) == old
    assert main(["simulate", "--output", str(out), "--grid", "2x2:20", "--events", "300",
                 "--seed", "3", "--overwrite"]) == 0
    new = _tree(out)
    assert sorted(new) == sorted(old)  # the four files of a run, no more
    assert all(new[name] != old[name] for name in new)  # each replaced
    assert len(io.read_geometry(out / "geometry.csv")) == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no temporary left


def test_a_run_folder_is_hits(places, tmp_path, capsys):
    # Regression (issue 12, item 7): `eascal calibrate run1/` failed because
    # truth_events.parquet sits beside hits.parquet.
    run = places["run"]
    by_folder, by_file = tmp_path / "folder.csv", tmp_path / "file.csv"
    for hits, out in ((run, by_folder), (run / "hits.parquet", by_file)):
        assert main(["calibrate", str(hits), "--geometry", str(run / "geometry.csv"),
                     "--output", str(out), "--min-hits", "10", "--min-events", "50",
                     "--truth", str(run)]) == 0, capsys.readouterr().err
    assert by_folder.read_text() == by_file.read_text()


def test_windows_line_counts_the_failed_windows(places, tmp_path, capsys):
    # Regression (issue 12, item 7): "six windows are reported when one
    # failed". A split point 20 events before the end leaves a last window
    # below --min-events 50: one of the two windows fails.
    run = places["run"]
    events = io.read_events(run / "truth_events.parquet")
    split = int(np.sort(events["timestamp_ns"])[-20])
    assert main(["calibrate", str(run / "hits.parquet"), "--geometry", str(run / "geometry.csv"),
                 "--output", str(tmp_path / "o.csv"), "--min-hits", "10", "--min-events", "50",
                 "--events", str(run / "truth_events.parquet"), "--window", "run",
                 "--split-at", str(split), "--summary", str(tmp_path / "s.json")]) == 0
    out = capsys.readouterr().out
    assert "2 windows (1 calibrated, 1 failed), 0 jumps above" in out, out
