"""The command line: workflows, --help, exit codes and no partial output."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from eascal import io
from eascal.cli import main


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A small pre-modulated simulation written by `eascal simulate`."""
    out = tmp_path_factory.mktemp("cli") / "run"
    code = main(["simulate", "--output", str(out), "--events", "40000", "--jitter", "1",
                 "--harmonic", "1:0.05:0.3", "--harmonic", "2:0.02:1.2", "--seed", "5"])
    assert code == 0
    return out


#: The suffix of the --output of a command: the format it writes.
SUFFIX = {"calibrate": "csv", "reconstruct": "parquet"}


def one_line_error(capsys, *needles):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    return err


def test_simulate_writes_the_four_files(run_dir):
    assert sorted(p.name for p in run_dir.iterdir()) == [
        "geometry.csv", "hits.parquet", "truth_events.parquet", "truth_offsets.csv"]
    g = io.read_geometry(run_dir / "geometry.csv")
    hits = io.read_hits(run_dir / "hits.parquet", g)
    assert (hits.n_events, hits.n_hits) == (40000, 40000 * 100)
    events = io.read_events(run_dir / "truth_events.parquet")
    assert events["timestamp_ns"].dtype == np.int64
    truth = io.read_offsets(run_dir / "truth_offsets.csv", g)
    assert np.isfinite(truth).all() and truth.std() > 1.0  # drawn with RMS 3 ns


def test_calibrate_then_reconstruct(run_dir, tmp_path, capsys):
    offsets, summary = tmp_path / "offsets.csv", tmp_path / "summary.json"
    code = main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(offsets), "--summary", str(summary),
                 "--premodulation", "auto", "--tolerance", "1e-4"])
    assert code == 0, capsys.readouterr().err
    g = io.read_geometry(run_dir / "geometry.csv")
    found = io.read_offsets(offsets, g)
    truth = io.read_offsets(run_dir / "truth_offsets.csv", g)
    d = (found - found.mean()) - (truth - truth.mean())
    s = json.loads(summary.read_text())
    floor = s["statistical_floor_ns"]["total"]
    # RMS²/floor² ~ χ²₂/2 (docs/conventions.md §4): < 3.7 except with probability 1e-6.
    assert np.sqrt(np.mean(d ** 2)) < 3.7 * floor
    assert s["premodulation"]["mode"] == "auto" and s["config"]["tolerance_ns"] == 1e-4
    assert s["inputs"]["n_events"] == 40000 and s["converged"]

    events = tmp_path / "events.parquet"
    code = main(["reconstruct", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--offsets", str(offsets), "--output", str(events)])
    assert code == 0
    rec = io.read_events(events)
    true = io.read_events(run_dir / "truth_events.parquet")
    ok = rec["status"] == "ok"
    # Jitter 1 ns over a 36 m array: direction-cosine error per event ~0.003.
    assert np.median(np.abs(rec["l"][ok] - true["l"][ok])) < 0.01


@pytest.mark.parametrize("command", ["simulate", "convert", "reconstruct", "calibrate", "plan",
                                     "report", "paper", "demo"])
def test_every_subcommand_has_help(command):
    done = subprocess.run([sys.executable, "-m", "eascal.cli", command, "--help"],
                          capture_output=True, text=True)
    assert done.returncode == 0
    assert "usage: eascal " + command in done.stdout


def test_entry_point_is_installed():
    exe = Path(sys.executable).with_name("eascal")
    done = subprocess.run([str(exe), "--version"], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.startswith("eascal ")


def _write_table(path, **columns):
    pq.write_table(pa.table(columns), path)


def _bad_inputs(run_dir, tmp_path):
    """(name, hits path, expected words in the message), each one fault."""
    good = pq.read_table(run_dir / "hits.parquet").slice(0, 5000)
    cols = {n: good[n].to_numpy() for n in good.column_names}
    cases = []

    def case(name, words, **changes):
        path = tmp_path / f"{name}.parquet"
        table = {k: v for k, v in cols.items() if k not in changes.get("drop", ())}
        table.update({k: v for k, v in changes.items() if k != "drop"})
        _write_table(path, **table)
        cases.append((name, path, words))

    t = cols["time_ns"].copy(); t[17] = np.nan
    case("nan_time", ["time_ns", "row 17"], time_ns=t)
    case("missing_column", ["time_ns"], drop=("time_ns",))
    case("float32_time", ["time_ns", "float32"], time_ns=cols["time_ns"].astype(np.float32))
    d = cols["detector_id"].copy(); d[123] = 9999
    case("unknown_detector", ["9999", "row 123"], detector_id=d)
    d = cols["detector_id"].copy(); d[201] = d[200]
    case("duplicate_hit", ["row 201", "duplicate"], detector_id=d)
    e = cols["event_id"].copy(); e[350] = e[0]
    case("non_contiguous", ["event_id", "not contiguous"], event_id=e)
    empty = tmp_path / "empty.parquet"
    _write_table(empty, **{k: v[:0] for k, v in cols.items()})
    cases.append(("empty", empty, ["empty.parquet"]))
    corrupt = tmp_path / "corrupt.parquet"
    data = (run_dir / "hits.parquet").read_bytes()
    corrupt.write_bytes(data[: len(data) // 2])
    cases.append(("corrupt", corrupt, ["corrupt.parquet"]))
    cases.append(("missing_file", tmp_path / "nowhere.parquet", ["nowhere.parquet"]))
    return cases


def test_bad_hits_give_one_line_exit_2_and_no_output(run_dir, tmp_path, capsys):
    for name, path, words in _bad_inputs(run_dir, tmp_path):
        for command in ("calibrate", "reconstruct"):
            out = tmp_path / f"{name}-{command}.{SUFFIX[command]}"
            code = main([command, str(path), "--geometry", str(run_dir / "geometry.csv"),
                         "--output", str(out)])
            assert code == 2, name
            one_line_error(capsys, *words)
            assert not out.exists(), name
    # Nothing but our inputs and no temporary files left in the directory.
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


def test_usage_errors_are_one_line_exit_2(run_dir, tmp_path, capsys):
    hits, geo = str(run_dir / "hits.parquet"), str(run_dir / "geometry.csv")
    for argv, words in [
        (["calibrate", hits, "--geometry", geo], ["--output"]),
        (["calibrate", hits, "--geometry", geo, "--output", "o.csv", "--premodulation", "x"],
         ["--premodulation"]),
        (["calibrate", hits, "--geometry", geo, "--output", "o.csv", "--bogus"], ["--bogus"]),
        (["simulate", "--output", str(tmp_path / "s"), "--harmonic", "1:0.05"], ["n:g:phi"]),
        (["simulate", "--output", str(tmp_path / "s"), "--events", "0"], ["--events"]),
        (["simulate", "--output", str(tmp_path / "s"), "--hit-probability", "2"],
         ["hit_probability"]),
        (["nonsense"], ["nonsense"]),
    ]:
        assert main(argv) == 2, argv
        one_line_error(capsys, *words)
    assert not (tmp_path / "s").exists()


def test_unwritable_output_is_exit_2(run_dir, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    code = main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(blocker / "offsets.csv")])
    assert code == 2
    one_line_error(capsys, "offsets.csv")
    code = main(["simulate", "--output", str(blocker), "--events", "10"])
    assert code == 2
    one_line_error(capsys, "a_file")


def test_bad_reference_detector_is_exit_2(run_dir, tmp_path, capsys):
    out = tmp_path / "o.csv"
    code = main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(out),
                 "--reference-detector", "12345"])
    assert code == 2 and not out.exists()
    one_line_error(capsys, "12345")


def test_internal_failure_is_exit_1_and_writes_nothing(run_dir, tmp_path, capsys, monkeypatch):
    import eascal.calib

    def broken(*args, **kwargs):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(eascal.calib, "calibrate", broken)
    out = tmp_path / "o.csv"
    code = main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(out)])
    assert code == 1 and not out.exists()
    err = one_line_error(capsys, "internal error: RuntimeError: simulated failure")
    # No traceback reaches the user: it is in a file of its own, for a report.
    assert "Traceback" not in err
    report = Path(err.split("the traceback is in ")[1].split(" (please")[0])
    assert "simulated failure" in report.read_text() and "Traceback" in report.read_text()
    report.unlink()


def test_interrupt_leaves_no_partial_output(run_dir, tmp_path, capsys, monkeypatch):
    import eascal.io

    real = eascal.io.write_json

    def interrupted(path, obj):
        real(path, obj)          # the offsets are written, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(eascal.io, "write_json", interrupted)
    out, summary = tmp_path / "o.csv", tmp_path / "s.json"
    code = main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(out), "--summary", str(summary)])
    assert code == 130          # Ctrl-C's exit code (docs/conventions.md §5)
    assert not out.exists() and not summary.exists()
    assert list(tmp_path.iterdir()) == []
    # The outputs of the runs before, in this process, are not named: none of this run stands.
    assert "interrupted (SIGINT); no output written" in capsys.readouterr().err


def test_demo_prints_its_table(capsys):
    assert main(["demo", "--events", "20000"]) == 0
    text = capsys.readouterr().out
    for row in ("Sec. 3.1 uniform φ", "Sec. 3.2 pre-modulated, none",
                "Sec. 3.2 pre-modulated, auto", "RMS(true−found)", "floor"):
        assert row in text


def test_paper_writes_its_figures_atomically(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["paper", "--output", str(out), "--events", "20000"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert "numbers.md" in names and "numbers.json" in names
    assert sum(n.endswith(".png") for n in names) == 5 and sum(n.endswith(".pdf") for n in names) == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper"]  # no temporary left


def test_selection_and_health_options_reach_the_summary(run_dir, tmp_path, capsys):
    summary = tmp_path / "s.json"
    code = main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(tmp_path / "o.csv"),
                 "--summary", str(summary), "--reject-sigma", "4", "--zenith-range", "0:60",
                 "--max-chi2-ndf", "5", "--health-sigma", "off"])
    assert code == 0, capsys.readouterr().err
    s = json.loads(summary.read_text())
    assert s["config"]["selection"]["reject_sigma"] == 4.0
    assert s["config"]["selection"]["zenith_max_deg"] == 60.0
    assert s["config"]["health_sigma"] is None
    assert s["event_counts"]["skipped_cut_zenith"] > 0
    assert main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(tmp_path / "o2.csv"),
                 "--zenith-range", "60:10"]) == 2
    one_line_error(capsys, "zenith range")


def test_calibrate_per_window(run_dir, tmp_path, capsys):
    # The run: 40 000 events at 4 kHz = 10 s from 2026-01-01T00:00:00Z.
    table, summary = tmp_path / "w.csv", tmp_path / "s.json"
    argv = ["calibrate", str(run_dir / "hits.parquet"), "--geometry", str(run_dir / "geometry.csv"),
            "--output", str(tmp_path / "o.csv"), "--events", str(run_dir / "truth_events.parquet"),
            "--window", "5s", "--windows-output", str(table), "--summary", str(summary)]
    assert main(argv) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "windows" in out
    rows = table.read_text().splitlines()
    assert rows[0] == "window,start_ns,stop_ns,start_utc,n_events,detector_id,offset_ns,sigma_ns,n_hits,status"
    n_windows = len(json.loads(summary.read_text())["windows"]["n_events"])
    assert n_windows in (2, 3) and len(rows) == 1 + 100 * n_windows
    # Options that need each other.
    for extra, words in ((["--window", "1h"], ["--events"]),
                         (["--split-at", "2026-01-01T00:00:05Z"], ["--window"]),
                         (["--events", str(run_dir / "truth_events.parquet"), "--window", "1hour",
                           "--summary", str(tmp_path / "x.json")], ["window"])):
        base = ["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                str(run_dir / "geometry.csv"), "--output", str(tmp_path / "bad.csv")]
        assert main(base + extra) == 2
        one_line_error(capsys, *words)
        assert not (tmp_path / "bad.csv").exists()


def test_bad_geometry_and_hopeless_data_are_exit_2(run_dir, tmp_path, capsys):
    hits = str(run_dir / "hits.parquet")
    lines = (run_dir / "geometry.csv").read_text().splitlines()
    cases = {
        "dup.csv": ([lines[0], lines[1], lines[1]] + lines[2:], ["dup.csv", "0"]),
        "nan.csv": ([lines[0], lines[1].rsplit(",", 3)[0] + ",nan,0,0"] + lines[2:], ["nan.csv"]),
    }
    for name, (content, words) in cases.items():
        (tmp_path / name).write_text("\n".join(content) + "\n")
        out = tmp_path / f"{name}.out.csv"
        assert main(["calibrate", hits, "--geometry", str(tmp_path / name),
                     "--output", str(out)]) == 2, name
        one_line_error(capsys, *words)
        assert not out.exists()
    # All detectors on one line: no event can be fitted.
    line = tmp_path / "line.csv"
    line.write_text("detector_id,x,y\n" + "".join(f"{i},{i}.0,0.0\n" for i in range(100)))
    assert main(["calibrate", hits, "--geometry", str(line), "--output", str(tmp_path / "l.out.csv")]) == 2
    one_line_error(capsys, "collinear")
    # Fewer events than the minimum.
    assert main(["calibrate", hits, "--geometry", str(run_dir / "geometry.csv"), "--output",
                 str(tmp_path / "m.out.csv"), "--min-events", "1000000"]) == 2
    one_line_error(capsys, "at least 1,000,000")
    assert not list(tmp_path.glob("*.out.csv"))


def test_disk_full_while_writing_is_exit_1_and_leaves_nothing(run_dir, tmp_path, capsys,
                                                               monkeypatch):
    import errno

    import eascal.io

    real = eascal.io.write_json

    def full(path, obj):
        real(path, obj)
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(eascal.io, "write_json", full)
    out, summary = tmp_path / "o.csv", tmp_path / "s.json"
    code = main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(out), "--summary", str(summary)])
    assert code == 1
    one_line_error(capsys, "No space left on device")
    assert list(tmp_path.iterdir()) == []


def test_calibrate_with_truth_writes_report(run_dir, tmp_path, capsys):
    summary, report = tmp_path / "s.json", tmp_path / "r.html"
    code = main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(tmp_path / "o.csv"),
                 "--summary", str(summary), "--report", str(report), "--truth", str(run_dir),
                 "--premodulation", "auto"])
    assert code == 0, capsys.readouterr().err
    s = json.loads(summary.read_text())
    truth = s["truth"]
    assert truth["rms_true_minus_found_ns"] < 3.7 * s["statistical_floor_ns"]["total"]
    # After calibration the directions are closer to the truth (median angle).
    assert truth["space_angle_deg"]["median_after"] < truth["space_angle_deg"]["median_before"]
    html = report.read_text()
    assert html.startswith("<!DOCTYPE html>") and "data:image/png;base64," in html
    again = tmp_path / "again.html"
    assert main(["report", str(summary), "--output", str(again)]) == 0
    assert again.stat().st_size > 10_000
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["report", str(bad), "--output", str(tmp_path / "no.html")]) == 2
    assert not (tmp_path / "no.html").exists()
    one_line_error(capsys, "bad.json")


def test_calibrate_a_jagged_root_file(run_dir, tmp_path, capsys):
    root = tmp_path / "hits.root"
    geo = str(run_dir / "geometry.csv")
    assert main(["convert", str(run_dir / "hits.parquet"), str(root), "--geometry", geo,
                 "--out-layout", "jagged", "--out-tree", "T"]) == 0
    from_root, from_parquet = tmp_path / "r.csv", tmp_path / "p.csv"
    assert main(["calibrate", str(root), "--geometry", geo, "--output", str(from_root),
                 "--tree", "T", "--layout", "jagged"]) == 0, capsys.readouterr().err
    assert main(["calibrate", str(run_dir / "hits.parquet"), "--geometry", geo,
                 "--output", str(from_parquet)]) == 0
    # The same hits, bit for bit: the same offsets.
    assert from_root.read_text() == from_parquet.read_text()
    assert main(["calibrate", str(root), "--geometry", geo, "--output", str(tmp_path / "x.csv"),
                 "--tree", "T", "--layout", "jagged", "--branch", "time_ns=t"]) == 2
    one_line_error(capsys, "hits.root", "t")
    assert not (tmp_path / "x.csv").exists()


def test_simulate_realistic_showers(tmp_path, capsys):
    out = tmp_path / "real"
    assert main(["simulate", "--output", str(out), "--events", "3000", "--realistic",
                 "--front", "parabola", "--noise-rate", "500", "--seed", "3"]) == 0
    events = io.read_events(out / "truth_events.parquet")
    for column in ("core_x", "core_y", "size"):
        assert column in events
    hits = io.read_hits(out / "hits.parquet", io.read_geometry(out / "geometry.csv"))
    # Trigger: at least 5 shower hits; the charge carries the particle count.
    assert hits.n_events == 3000 and hits.hits_per_event().min() >= 5
    assert hits.charge is not None and hits.charge.min() >= 1
    assert main(["simulate", "--output", str(tmp_path / "x"), "--noise-rate", "5"]) == 2
    one_line_error(capsys, "--realistic")
    assert not (tmp_path / "x").exists()


def test_conical_front_option_removes_the_curvature_bias(tmp_path, capsys):
    # Curved fronts (0.05 ns/m) on a 150 m grid: the plane fit biases the
    # offsets radially, the cone fit much less (tests/test_curvature.py has
    # the statistics; here the command line reaches it).
    out = tmp_path / "run"
    assert main(["simulate", "--output", str(out), "--grid", "10x10:150", "--events", "30000",
                 "--realistic", "--seed", "7"]) == 0
    rms = {}
    for name, extra in (("plane", []), ("cone", ["--front-slope", "0.05"])):
        summary = tmp_path / f"{name}.json"
        assert main(["calibrate", str(out / "hits.parquet"), "--geometry", str(out / "geometry.csv"),
                     "--output", str(tmp_path / f"{name}.csv"), "--summary", str(summary),
                     "--truth", str(out), "--min-hits", "50"] + extra) == 0, capsys.readouterr().err
        rms[name] = json.loads(summary.read_text())["truth"]["rms_true_minus_found_ns"]
    assert rms["cone"] < 0.6 * rms["plane"], rms


def test_same_file_for_two_outputs_is_exit_2_before_any_work(run_dir, tmp_path, capsys):
    out = tmp_path / "o.csv"
    assert main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(out), "--summary", str(out)]) == 2
    one_line_error(capsys, "--output and --summary name the same file")
    assert not out.exists()


def test_charge_weights_need_positive_charges(run_dir, tmp_path, capsys):
    # Regression: a zero charge crashed --weights charge with a traceback (exit 1).
    table = pq.read_table(run_dir / "hits.parquet").slice(0, 3000)
    charge = np.ones(3000)
    charge[7] = 0.0
    path = tmp_path / "q.parquet"
    _write_table(path, **{n: table[n].to_numpy() for n in table.column_names}, charge=charge)
    for command in ("calibrate", "reconstruct"):
        out = tmp_path / f"{command}.{SUFFIX[command]}"
        assert main([command, str(path), "--geometry", str(run_dir / "geometry.csv"),
                     "--output", str(out), "--weights", "charge"]) == 2
        one_line_error(capsys, "q.parquet", "charge", "row 7")
        assert not out.exists()


@pytest.fixture(scope="module")
def realistic_dir(tmp_path_factory):
    """3000 realistic showers (cone 0.05 ns/m, NKG charges) on a 150 m grid."""
    out = tmp_path_factory.mktemp("cli_real") / "run"
    assert main(["simulate", "--output", str(out), "--grid", "10x10:150", "--events", "3000",
                 "--realistic", "--seed", "11"]) == 0
    return out


def test_reconstruct_with_the_ldf_core_and_a_fitted_slope(realistic_dir, tmp_path, capsys):
    # The events file gets the front's columns; the LDF cores are closer to
    # the true ones than the centroids (median 31 m against 62 m measured on
    # these 3000 showers, two thirds of them with cores outside the array;
    # tests/test_core_fit.py has the statistics).
    geo = str(realistic_dir / "geometry.csv")
    hits = str(realistic_dir / "hits.parquet")
    truth = io.read_events(realistic_dir / "truth_events.parquet")
    err = {}
    for core in ("centroid", "ldf"):
        out = tmp_path / f"{core}.parquet"
        assert main(["reconstruct", hits, "--geometry", geo, "--output", str(out),
                     "--front-slope", "0.05", "--core", core, "--fit-front-slope"]) == 0, \
            capsys.readouterr().err
        events = pq.read_table(out).to_pydict()
        assert "front_slope_ns_per_m" in events
        assert ("core_size" in events) == (core == "ldf")
        err[core] = np.nanmedian(np.hypot(np.asarray(events["core_x"]) - truth["core_x"],
                                          np.asarray(events["core_y"]) - truth["core_y"]))
    assert err["ldf"] < 0.75 * err["centroid"], err
    plane = tmp_path / "plane.parquet"
    assert main(["reconstruct", hits, "--geometry", geo, "--output", str(plane)]) == 0
    assert "core_x" not in pq.read_table(plane).column_names


def test_core_and_slope_options_need_a_cone_and_charges(realistic_dir, tmp_path, capsys):
    geo = str(realistic_dir / "geometry.csv")
    hits = str(realistic_dir / "hits.parquet")
    for command, out, extra, needle in (
            ("reconstruct", "e.parquet", ["--core", "ldf"], "--core ldf needs a conical front"),
            ("calibrate", "o.csv", ["--fit-front-slope"], "--fit-front-slope needs a conical"),
            # With its parent --core ldf (without it: tests/test_faults_options.py).
            ("calibrate", "o.csv", ["--front-slope", "0.05", "--core", "ldf", "--ldf-age", "3"],
             "ldf_age")):
        assert main([command, hits, "--geometry", geo, "--output", str(tmp_path / out)]
                    + extra) == 2
        one_line_error(capsys, needle)
        assert not (tmp_path / out).exists()
    table = pq.read_table(realistic_dir / "hits.parquet").drop(["charge"])
    bare = tmp_path / "bare.parquet"
    pq.write_table(table, bare)
    assert main(["calibrate", str(bare), "--geometry", geo, "--output", str(tmp_path / "o.csv"),
                 "--front-slope", "0.05", "--core", "ldf"]) == 2
    one_line_error(capsys, "bare.parquet", "--core ldf needs a 'charge' column")
    assert not (tmp_path / "o.csv").exists()


def test_calibrate_with_the_ldf_core_records_it_in_the_summary(realistic_dir, tmp_path, capsys):
    summary = tmp_path / "s.json"
    assert main(["calibrate", str(realistic_dir / "hits.parquet"), "--geometry",
                 str(realistic_dir / "geometry.csv"), "--output", str(tmp_path / "o.csv"),
                 "--summary", str(summary), "--min-hits", "20", "--front-slope", "0.05",
                 "--core", "ldf", "--fit-front-slope", "--ldf-moliere-radius", "100"]) == 0, \
        capsys.readouterr().err
    text = summary.read_text()
    assert '"core": "ldf"' in text and '"fit_front_slope": true' in text
    assert '"ldf_moliere_radius_m": 100.0' in text


@pytest.mark.parametrize("solver", ["cg", "direct"])
def test_calibrate_with_a_global_solver_matches_the_iteration(run_dir, tmp_path, capsys, solver):
    outputs = {}
    for name in ("iterate", solver):
        offsets, summary = tmp_path / f"{name}.csv", tmp_path / f"{name}.json"
        code = main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                     str(run_dir / "geometry.csv"), "--output", str(offsets), "--summary",
                     str(summary), "--premodulation", "auto", "--premodulation-shape", "sincos",
                     "--tolerance", "1e-5", "--solver", name])
        assert code == 0, capsys.readouterr().err
        outputs[name] = (io.read_offsets(offsets, io.read_geometry(run_dir / "geometry.csv")),
                         json.loads(summary.read_text()))
    (a, _), (b, sb) = outputs["iterate"], outputs[solver]
    # One fixed point, each stopped within its 1e-5 ns tolerance.
    assert np.max(np.abs(a - b)) < 1e-4
    assert sb["config"]["solver"] == solver and sb["premodulation"]["shape"] == "sincos"


def test_unknown_solver_is_a_usage_error(run_dir, tmp_path, capsys):
    code = main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(tmp_path / "o.csv"),
                 "--solver", "gauss"])
    assert code == 2
    assert "--solver" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists()


def test_calibrate_with_the_front_thickness_records_it(realistic_dir, tmp_path, capsys):
    summary = tmp_path / "s.json"
    assert main(["calibrate", str(realistic_dir / "hits.parquet"), "--geometry",
                 str(realistic_dir / "geometry.csv"), "--output", str(tmp_path / "o.csv"),
                 "--summary", str(summary), "--min-hits", "20", "--front-slope", "0.05",
                 "--front-thickness", "1:25"]) == 0, capsys.readouterr().err
    selection = json.loads(summary.read_text())["selection"]
    assert selection["front_thickness_ns"] == 1.0
    assert selection["front_thickness_radius_m"] == 25.0
    assert selection["front_thickness_index"] == 1.0


@pytest.mark.parametrize("extra, needle", [
    (["--front-thickness", "1"], "--front-slope"),
    (["--front-slope", "0.05", "--front-thickness", "1:x"], "TAU0[:R[:B]]"),
    (["--front-slope", "0.05", "--front-thickness", "-1"], "front_thickness_ns"),
])
def test_bad_front_thickness_is_a_usage_error(realistic_dir, tmp_path, capsys, extra, needle):
    out = tmp_path / "o.csv"
    code = main(["calibrate", str(realistic_dir / "hits.parquet"), "--geometry",
                 str(realistic_dir / "geometry.csv"), "--output", str(out), *extra])
    assert code == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_failed_windows_are_shown_on_stderr(run_dir, tmp_path, capsys):
    # Regression: a window whose calibration failed went into the summary's
    # failures only; the command said nothing. A split point 20 events before
    # the end makes a last window far below min_events = 100 (and min_hits).
    events = io.read_events(run_dir / "truth_events.parquet")
    split = int(np.sort(events["timestamp_ns"])[-20])
    summary = tmp_path / "s.json"
    code = main(["calibrate", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(tmp_path / "o.csv"),
                 "--events", str(run_dir / "truth_events.parquet"), "--window", "run",
                 "--split-at", str(split), "--summary", str(summary)])
    assert code == 0
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    assert "2 windows (1 calibrated, 1 failed), 0 jumps above" in captured.out
    failures = json.loads(summary.read_text())["windows"]["failures"]
    assert list(failures) == ["1"]
    assert "1 of 2 windows failed (no offsets; status window_failed):" in err
    line = [e for e in err if e.startswith("  window 1 (")]
    assert len(line) == 1 and line[0].endswith(f"20 events): {failures['1']}"), err


def test_reconstruct_writes_the_profile_and_the_events_together(run_dir, tmp_path, capsys,
                                                                 monkeypatch):
    # Regression: the learned profile was written before the events, apart,
    # so that a failure writing the events left the profile behind.
    import errno

    import eascal.io

    def full(path, columns):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(eascal.io, "write_events", full)
    code = main(["reconstruct", str(run_dir / "hits.parquet"), "--geometry",
                 str(run_dir / "geometry.csv"), "--output", str(tmp_path / "e.parquet"),
                 "--front-profile", "learn", "--front-profile-output", str(tmp_path / "p.csv")])
    assert code == 1
    one_line_error(capsys, "No space left on device")
    assert list(tmp_path.iterdir()) == []
