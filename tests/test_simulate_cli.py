"""``eascal simulate`` for what is run (issue 14): presets, sites, event
times, offsets that jump and drift, and the chain of the commands' outputs.

The window tests calibrate 1 h windows of a 3 h run of 25 detectors against
detector 0 (``--reference-detector``: the window offsets are then differences
to a detector that never jumps, so a jump keeps its full size). With ~2,000
events a window the offsets' errors grow from 0.2 ns next to detector 0 to
0.8 ns across the 32 m (the characteristic plane of a window is known to
~0.007 in l and m), a jump's to 1.1 ns: a 10 ns jump is ≥ 9 σ, found on every
detector it moves (missed below 5 σ at < 1e-4), and no other detector passes
5 σ but by a ~1e-5 chance.
"""

import csv
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from eascal.cli import main
from eascal.io.run_id import csv_run_id, parquet_run_id
from eascal.sim.offset_changes import NS_PER_DAY, RUN_MEAN

START = "2026-01-01T00:00:00Z"
START_NS = 1_767_225_600_000_000_000
HOUR_NS = 3600 * 10**9
JUMPED = (3, 4, 5, 6, 7)
JUMP_NS = 10.0
BASE = ["--grid", "5x5:40", "--events", "6000", "--duration", "10800", "--start", START,
        "--seed", "5"]


def _windows(path):
    """(offsets, sigma) arrays of a windows CSV, window × detector."""
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f)]
    nw = 1 + max(int(r["window"]) for r in rows)
    nd = 1 + max(int(r["detector_id"]) for r in rows)
    off, sig = np.full((nw, nd), np.nan), np.full((nw, nd), np.nan)
    for r in rows:
        off[int(r["window"]), int(r["detector_id"])] = float(r["offset_ns"])
        sig[int(r["window"]), int(r["detector_id"])] = float(r["sigma_ns"])
    return off, sig


def _calibrate_windows(run, events, out, *extra):
    assert main(["calibrate", str(run / "hits.parquet"), "--geometry", str(run / "geometry.csv"),
                 "--output", str(out / "o.csv"), "--window", "1h", "--events", str(events),
                 "--windows-output", str(out / "w.csv"), "--summary", str(out / "s.json"),
                 "--reference-detector", "0", "--quiet", *extra]) == 0
    return json.loads((out / "s.json").read_text())["windows"]


@pytest.fixture(scope="module")
def jump_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("jump")
    jump = f"2026-01-01T01:00:00Z:3-7:{JUMP_NS}"
    assert main(["simulate", "--output", str(root / "run"), *BASE, "--offset-jump", jump]) == 0
    return root


def test_timestamps_follow_rate_and_start(jump_run):
    t = pq.read_table(jump_run / "run" / "truth_events.parquet")["timestamp_ns"].to_numpy()
    # 6,000 Poisson times over 3 h: the last within a few √6000 gaps of the end.
    span = (t[-1] - START_NS) / HOUR_NS
    assert t.dtype == np.int64 and t[0] >= START_NS and abs(span - 3.0) < 5 * 3 / np.sqrt(6000)


def test_truth_says_the_changes_and_carries_the_run_id(jump_run):
    run = jump_run / "run"
    with open(run / "truth_offset_changes.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["kind"] != RUN_MEAN]
    assert [int(r["detector_id"]) for r in rows] == list(JUMPED)
    assert {(r["kind"], int(r["time_ns"]), float(r["delta_ns"])) for r in rows} == {
        ("jump", START_NS + HOUR_NS, JUMP_NS)}
    ids = {parquet_run_id(run / "hits.parquet"), parquet_run_id(run / "truth_events.parquet"),
           csv_run_id(run / "truth_offsets.csv"), csv_run_id(run / "truth_offset_changes.csv")}
    assert len(ids) == 1 and None not in ids


def test_truth_compares_with_the_offsets_mean_over_the_run(jump_run, tmp_path):
    """A calibration of the whole run finds each detector's offset averaged
    over its hits: the truth's ``run_mean`` rows are that mean of the change
    (the jump times the fraction of the detector's hits after it), and
    ``--truth`` compares with it. Compared with the offsets at the start, the
    five detectors 10 ns × ~2/3 off would make the RMS ~2.7 ns, ≫ the floor."""
    run = jump_run / "run"
    with open(run / "truth_offset_changes.csv", newline="") as f:
        means = {int(r["detector_id"]): float(r["delta_ns"]) for r in csv.DictReader(f)
                 if r["kind"] == RUN_MEAN}
    hits = pq.read_table(run / "hits.parquet", columns=["event_id", "detector_id"])
    events = pq.read_table(run / "truth_events.parquet", columns=["event_id", "timestamp_ns"])
    when = dict(zip(events["event_id"].to_numpy().tolist(),
                    events["timestamp_ns"].to_numpy().tolist()))
    t = np.array([when[e] for e in hits["event_id"].to_numpy().tolist()])
    d = hits["detector_id"].to_numpy()
    assert sorted(means) == list(range(25))
    for j in range(25):
        after = np.mean(t[d == j] >= START_NS + HOUR_NS)
        expected = JUMP_NS * after if j in JUMPED else 0.0
        assert means[j] == pytest.approx(expected, abs=1e-12), j
    assert main(["calibrate", str(run / "hits.parquet"), "--geometry", str(run / "geometry.csv"),
                 "--output", str(tmp_path / "o.csv"), "--summary", str(tmp_path / "s.json"),
                 "--truth", str(run), "--quiet"]) == 0
    summary = json.loads((tmp_path / "s.json").read_text())
    # RMS² = CP² χ²₂/2 + residual² (docs/method.md): above 3 floors with
    # probability < e⁻⁹ ≈ 1e-4 even when the CP term is all of the floor.
    assert summary["truth"]["rms_true_minus_found_ns"] < 3 * summary["statistical_floor_ns"]["total"]


def test_run_id_changes_with_the_new_options(tmp_path, capsys):
    def run_id(*options):
        capsys.readouterr()
        out = tmp_path / str(len(list(tmp_path.iterdir())))
        assert main(["simulate", "--output", str(out), "--grid", "3x3:20", "--events", "50",
                     *options]) == 0
        return parquet_run_id(out / "hits.parquet")

    plain = run_id()
    assert plain == run_id("--rate", "4000")                    # the default: the same run
    others = [run_id("--rate", "10"), run_id("--start", "2026-02-01"),
              run_id("--offset-drift", "1"), run_id("--offset-jump", f"{START_NS}:all:1")]
    assert len({plain, *others}) == 5
    assert not (tmp_path / "0" / "truth_offset_changes.csv").exists()


def test_window_jump_found_at_its_window_with_its_size(jump_run):
    run = jump_run / "run"
    out = jump_run / "cal"
    out.mkdir()
    windows = _calibrate_windows(run, run / "truth_events.parquet", out, "--truth", str(run))
    jumps = windows["jumps"]
    assert sorted(j["detector_id"] for j in jumps) == list(JUMPED)
    assert {j["window"] for j in jumps} == {1}
    for j in jumps:
        assert abs(j["delta_ns"] - JUMP_NS) < 4 * j["sigma_ns"], j


def test_chain_reconstruct_events_feed_calibrate_window(jump_run):
    """simulate → calibrate → reconstruct --events → calibrate --window --events."""
    run, cal = jump_run / "run", jump_run / "cal"
    out = jump_run / "chain"
    out.mkdir()
    events = out / "e.parquet"
    assert main(["reconstruct", str(run / "hits.parquet"), "--geometry", str(run / "geometry.csv"),
                 "--offsets", str(cal / "o.csv"), "--events", str(run / "truth_events.parquet"),
                 "--output", str(events), "--quiet"]) == 0
    table = pq.read_table(events)
    truth = pq.read_table(run / "truth_events.parquet")
    assert table["timestamp_ns"].type == truth["timestamp_ns"].type
    assert np.array_equal(table["timestamp_ns"].to_numpy(), truth["timestamp_ns"].to_numpy())
    windows = _calibrate_windows(run, events, out)
    assert windows["jumps"] == json.loads((cal / "s.json").read_text())["windows"]["jumps"]


def test_offset_drift_is_the_drift_of_the_window_offsets(tmp_path):
    """48 ns/day RMS per detector: s_j − s_0 moves a window offset by ~5.7 ns
    RMS between the first and last window (their mean times ~2 h apart),
    against errors of 0.3 to 1.1 ns."""
    run = tmp_path / "run"
    assert main(["simulate", "--output", str(run), *BASE, "--offset-drift", "48"]) == 0
    with open(run / "truth_offset_changes.csv", newline="") as f:
        slope = {int(r["detector_id"]): float(r["drift_ns_per_day"]) for r in csv.DictReader(f)
                 if r["kind"] == "drift"}
    windows = _calibrate_windows(run, run / "truth_events.parquet", tmp_path)
    t = pq.read_table(run / "truth_events.parquet")["timestamp_ns"].to_numpy()
    edges = START_NS + HOUR_NS * np.arange(4)
    mean_t = np.array([t[(t >= a) & (t < b)].mean() for a, b in zip(edges[:-1], edges[1:])])
    off, sig = _windows(tmp_path / "w.csv")
    s = np.array([slope[j] for j in range(off.shape[1])])
    seen = off[2, 1:] - off[0, 1:]
    expected = (s[1:] - s[0]) * (mean_t[2] - mean_t[0]) / NS_PER_DAY
    err = np.hypot(sig[2, 1:], sig[0, 1:])
    assert np.all(np.abs(seen - expected) < 5 * err)            # the drift, per detector
    assert np.sum((seen / err) ** 2) > 10 * seen.size           # and it is not nothing


def test_overwrite_removes_the_old_runs_offset_changes(tmp_path):
    out = str(tmp_path / "run")
    small = ["simulate", "--output", out, "--grid", "3x3:20", "--events", "50", "--quiet"]
    assert main(small + ["--offset-drift", "1"]) == 0
    assert (tmp_path / "run" / "truth_offset_changes.csv").exists()
    assert main(small + ["--overwrite"]) == 0
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [
        "geometry.csv", "hits.parquet", "truth_events.parquet", "truth_offsets.csv"]


def test_array_preset_and_site(tmp_path):
    pytest.importorskip("ppigrf")
    out = tmp_path / "run"
    assert main(["simulate", "--output", str(out), "--array", "hawc", "--site", "haizishan",
                 "--events", "50", "--quiet"]) == 0
    assert len((out / "geometry.csv").read_text().splitlines()) == 1 + 300
