"""``eascal history`` on real calibrations: one simulated array cut into
four daily runs, with a known jump of some detectors' times in the last two.

The runs are re-gauged on the detectors they share (zero mean change), so a
jump J of one detector of N shows as J (1 − 1/N) on it and −J/N on each of
the others. Two calibrations of one array differ by a plane within the
errors of their CPs (the σ of each offset holds that term: 0.2 ns at the
centre, 0.5 ns at the corners with 10,000 events). The summaries carry the
positions and σ_res, so the change minus a robustly fitted plane is tested
against σ_res (~0.01 ns here): the jumper then shows its whole J, the
others' −J/N falls into the plane; at 5 σ a spurious jump (~10⁻⁶ per
comparison, 108 comparisons) is a 10⁻⁴ event. Offsets CSVs carry neither:
their runs are compared against the total errors, where J = 3 ns on a
central detector is ~12 σ and −J/N = −0.08 ns is 0.3 σ.
"""

import csv
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from eascal.cli import main

DAY = 86400 * 10**9
T0 = 1767225600 * 10**9          # 2026-01-01T00:00:00Z
N_RUNS, JUMP_NS, JUMPER, REFERENCE = 4, 3.0, 14, 21


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Four calibrated daily runs (summaries and offsets) of one 6 × 6 array."""
    root = tmp_path_factory.mktemp("history")
    sim = root / "sim"
    assert main(["simulate", "--output", str(sim), "--grid", "6x6:75", "--events", "40000",
                 "--seed", "14"]) == 0
    table = pq.read_table(sim / "hits.parquet")
    cols = {n: table[n].to_numpy() for n in table.column_names}
    events = np.unique(cols["event_id"])
    slices = np.array_split(events, N_RUNS)
    for k, ids in enumerate(slices):
        keep = np.isin(cols["event_id"], ids)
        part = {n: v[keep].copy() for n, v in cols.items()}
        if k >= 2:                              # a cable changed between days 1 and 2
            part["time_ns"] = part["time_ns"] + JUMP_NS * (part["detector_id"] == JUMPER)
        pq.write_table(pa.table(part), root / f"hits{k}.parquet")
        stamps = T0 + k * DAY + np.arange(ids.size, dtype=np.int64) * 10**9
        pq.write_table(pa.table({"event_id": ids, "timestamp_ns": stamps}),
                       root / f"events{k}.parquet")
        assert main(["calibrate", str(root / f"hits{k}.parquet"), "--geometry",
                     str(sim / "geometry.csv"), "--output", str(root / f"o{k}.csv"),
                     "--events", str(root / f"events{k}.parquet"),
                     "--summary", str(root / f"s{k}.json")]) in (0, 3)
    return root


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_summary_records_the_time_span(runs):
    span = json.loads((runs / "s1.json").read_text())["inputs"]["time_span_ns"]
    n = len(json.loads((runs / "s1.json").read_text())["detectors"]["detector_id"])
    assert n == 36
    assert span[0] == T0 + DAY and span[1] > span[0]


def test_history_finds_the_jump_and_no_other(runs, tmp_path, capsys):
    summaries = [str(runs / f"s{k}.json") for k in range(N_RUNS)]
    out = tmp_path / "h.csv"
    assert main(["history", *summaries, "--output", str(out), "--jumps", str(tmp_path / "j.csv"),
                 "--report", str(tmp_path / "h.html"), "--split-at", "2026-01-02T12:00Z"]) == 0
    rows = _rows(out)
    assert len(rows) == N_RUNS * 36
    assert rows[0]["start_utc"] == "2026-01-01T00:00:00Z"
    jumps = _rows(tmp_path / "j.csv")
    assert [(int(j["run"]), int(j["detector_id"])) for j in jumps] == [(2, JUMPER)], jumps
    jump = jumps[0]
    # Beyond the plane the whole jump (the re-gauge's −J/N is in the plane),
    # tested against σ_res and the plane's error: well below the total σ of
    # the offsets, mostly the CP term.
    assert abs(float(jump["delta_ns"]) - JUMP_NS) < 4 * float(jump["sigma_ns"])
    total = json.loads((runs / "s2.json").read_text())["detectors"]
    k = total["detector_id"].index(JUMPER)
    assert float(jump["sigma_ns"]) < 0.25 * total["sigma_ns"][k], (jump, total["sigma_ns"][k])
    assert jump["at_split"] == "True"       # the split between days 1 and 2 flags it
    page = (tmp_path / "h.html").read_text()
    assert page.count("<img ") == 2 and "<script" not in page
    assert "1 jump(s) above 5 σ" in capsys.readouterr().out


def test_offsets_files_with_times_give_the_same_history(runs, tmp_path):
    times = ",".join(str(T0 + k * DAY) for k in range(N_RUNS))
    main(["history", *[str(runs / f"o{k}.csv") for k in range(N_RUNS)], "--times", times,
          "--output", str(tmp_path / "a.csv"), "--jumps", str(tmp_path / "ja.csv")])
    main(["history", *[str(runs / f"s{k}.json") for k in range(N_RUNS)],
          "--output", str(tmp_path / "b.csv"), "--jumps", str(tmp_path / "jb.csv")])
    a, b = _rows(tmp_path / "a.csv"), _rows(tmp_path / "b.csv")
    assert [r["offset_ns"] for r in a] == [r["offset_ns"] for r in b]
    ja, jb = _rows(tmp_path / "ja.csv"), _rows(tmp_path / "jb.csv")
    assert [(j["run"], j["detector_id"]) for j in ja] == [(j["run"], j["detector_id"]) for j in jb]
    # The CSVs' runs are tested against the total errors: J (1 − 1/N) against
    # the summaries' J beyond the plane, each within 4 of its σ.
    assert abs(float(ja[0]["delta_ns"]) - JUMP_NS * (1 - 1 / 36)) < 4 * float(ja[0]["sigma_ns"])
    assert float(ja[0]["sigma_ns"]) > 4 * float(jb[0]["sigma_ns"])


def test_runs_out_of_order_are_sorted_with_a_warning(runs, tmp_path, capsys):
    order = [3, 0, 2, 1]
    assert main(["history", *[str(runs / f"s{k}.json") for k in order],
                 "--output", str(tmp_path / "h.csv"), "--jumps", str(tmp_path / "j.csv")]) == 0
    assert "not in time order: sorted" in capsys.readouterr().err
    rows = _rows(tmp_path / "h.csv")
    assert [r["source"][-7:] for r in rows[::36]] == [f"s{k}.json" for k in range(N_RUNS)]
    assert [(j["run"], j["detector_id"]) for j in _rows(tmp_path / "j.csv")] == [("2", "14")]


def test_reference_detector_gauge(runs, tmp_path):
    """Gauged on a central detector (0 in every run), the jumper moves by the
    whole jump; its error holds the reference's."""
    assert main(["history", *[str(runs / f"s{k}.json") for k in range(N_RUNS)],
                 "--reference-detector", str(REFERENCE), "--output", str(tmp_path / "h.csv"),
                 "--jumps", str(tmp_path / "j.csv")]) == 0
    rows = _rows(tmp_path / "h.csv")
    assert {r["offset_ns"] for r in rows if r["detector_id"] == str(REFERENCE)} == {"0.0"}
    jumps = _rows(tmp_path / "j.csv")
    assert [(j["run"], j["detector_id"]) for j in jumps] == [("2", "14")]
    assert abs(float(jumps[0]["delta_ns"]) - JUMP_NS) < 4 * float(jumps[0]["sigma_ns"])


def test_history_tests_jumps_beyond_the_plane_of_the_runs_cp_errors():
    """Regression: jumps between runs were tested against the total errors,
    nearly all CP term, so a jump small beside the CP error was missed. On a
    6 × 6 grid the second run's CP error tilts the offsets by ±1.25 ns
    (σ = 0.5 ns) and detector 20 jumps by 1 ns (σ_res = 0.05 ns): 1 ns is
    2σ of the total (not a jump at 5σ) but 14σ of σ_res; with the
    positions and σ_res (as summaries carry them) it is found, with nothing
    else; without them (offsets CSVs), not."""
    from eascal.calib.history import Run, combine_runs

    x, y = (v.ravel() for v in np.meshgrid(np.arange(6.0), np.arange(6.0)))
    second = 0.5 * (x - 2.5)
    second[20] += 1.0
    ids = np.arange(100, 136)

    def run(day, offsets, placed):
        return Run(f"d{day}.json", day * DAY, day * DAY, ids, offsets, np.full(36, 0.5),
                   ["ok"] * 36, None, np.array([x, y]) if placed else None,
                   np.full(36, 0.05) if placed else None)

    found = combine_runs([run(1, np.zeros(36), True), run(2, second, True)]).jumps
    assert [(j["run"], j["detector_id"]) for j in found] == [(1, 120)]
    assert abs(found[0]["delta_ns"] - 1.0) < 4 * found[0]["sigma_ns"]
    assert found[0]["sigma_ns"] < 0.1
    assert combine_runs([run(1, np.zeros(36), False), run(2, second, False)]).jumps == []
    # One run without σ_res (an offsets CSV): that pair falls back to the total errors.
    assert combine_runs([run(1, np.zeros(36), False), run(2, second, True)]).jumps == []
