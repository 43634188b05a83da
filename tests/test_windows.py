import numpy as np
import pytest

from eascal import Hits, InputError
from eascal.calib import CalibrationConfig
from eascal.sim.simulation import DEFAULT_START_NS, SimulationConfig, simulate
from eascal.calib.windows import (WindowConfig, attach_timestamps, calibrate_windows, parse_time_ns,
                            parse_window, window_edges)

HOUR = 3600 * 10**9


def test_parse_window_and_times():
    assert parse_window("1h") == HOUR
    assert parse_window("30min") == HOUR // 2
    assert parse_window("2d") == 48 * HOUR
    assert parse_window("run") is None
    for bad in ("1 hour", "0h", "h", "1.5h"):
        with pytest.raises(InputError, match="window"):
            parse_window(bad)
    # 2026-01-01T00:00:00Z = 20454 days after the epoch (exact integer ns).
    assert parse_time_ns("2026-01-01T00:00:00Z") == 20454 * 86400 * 10**9 == DEFAULT_START_NS
    assert parse_time_ns("2026-01-01T01:00:00.000001+01:00") == DEFAULT_START_NS + 1000
    assert parse_time_ns("123") == 123
    with pytest.raises(InputError, match="ISO 8601"):
        parse_time_ns("yesterday")


def test_window_edges_align_to_utc_and_respect_splits():
    t = DEFAULT_START_NS + np.array([10, HOUR + 5, 2 * HOUR + 7 * 60 * 10**9], dtype=np.int64)
    split = DEFAULT_START_NS + HOUR + HOUR // 4
    edges = window_edges(t, WindowConfig(length_ns=HOUR, split_at_ns=(split,)))
    np.testing.assert_array_equal(edges, [t[0], DEFAULT_START_NS + HOUR, split,
                                          DEFAULT_START_NS + 2 * HOUR, t[-1] + 1])
    runs = window_edges(t, WindowConfig(length_ns=None, split_at_ns=(split,)))
    np.testing.assert_array_equal(runs, [t[0], split, t[-1] + 1])


def _two_runs(geometry, jump_ns, detectors, n_per_run=36_000, rate_hz=20.0):
    """Two runs of 30 min (20 Hz) back to back; the second with some offsets
    changed by jump_ns (a board swapped at the boundary)."""
    first = simulate(geometry, SimulationConfig(n_events=n_per_run, jitter_ns=1.0, seed=50,
                                                event_rate_hz=rate_hz))
    off = first.true_offsets_ns.copy()
    off[list(detectors)] += jump_ns
    start = DEFAULT_START_NS + HOUR // 2
    second = simulate(geometry, SimulationConfig(n_events=n_per_run, jitter_ns=1.0, seed=51,
                                                 event_rate_hz=rate_hz, start_time_ns=start),
                      offsets_ns=off)
    a, b = first.hits, second.hits
    assert a.timestamp_ns[-1] < start <= b.timestamp_ns[0]
    hits = Hits(np.concatenate((a.event_offsets, b.event_offsets[1:] + a.n_hits)),
                np.concatenate((a.detector_index, b.detector_index)),
                np.concatenate((a.time_ns, b.time_ns)),
                np.concatenate((a.event_id, b.event_id + a.n_events)), None,
                np.concatenate((a.timestamp_ns, b.timestamp_ns)))
    return hits, start


def test_a_jump_between_windows_is_found(paper_geometry):
    hits, start = _two_runs(paper_geometry, 2.0, (3, 17))
    w = calibrate_windows(hits, paper_geometry, CalibrationConfig(tolerance_ns=1e-4),
                          WindowConfig(length_ns=HOUR // 4, jump_sigma=5.0))
    # 15-min windows from 00:00: [start of data, 00:15), [00:15, 00:30), …
    assert w.n_events.size == 4 and not w.failures
    found = sorted((j["detector_id"], j["window"]) for j in w.jumps)
    # Only the swapped boards, only at 00:30. With 18 000 events a window the
    # floor is ~0.135 ns, so a 2 ns jump is ~10σ and a 5σ false alarm among
    # 98 × 3 comparisons has probability ~2e-4.
    assert found == [(3, 2), (17, 2)]
    for j in w.jumps:
        assert j["delta_ns"] == pytest.approx(2.0, abs=5 * j["sigma_ns"])
    assert w.offsets_ns.shape == (4, paper_geometry.n_detectors)


def test_split_points_make_runs(paper_geometry):
    hits, start = _two_runs(paper_geometry, 1.0, (40,))
    w = calibrate_windows(hits, paper_geometry, CalibrationConfig(tolerance_ns=1e-4),
                          WindowConfig(length_ns=None, split_at_ns=(start,)))
    assert w.n_events.tolist() == [36_000, 36_000]
    assert [(j["detector_id"], j["at_split"]) for j in w.jumps] == [(40, True)]
    s = w.summary()
    assert s["start_ns"][1] == start and len(s["offsets_ns"]) == 2


def test_timestamps_are_looked_up_by_event_id(paper_geometry):
    sim = simulate(paper_geometry, SimulationConfig(n_events=10, seed=52))
    ids = sim.hits.event_id[::-1].copy()
    ts = np.arange(10, dtype=np.int64)[::-1] * 1000
    hits = attach_timestamps(sim.hits, ids, ts)
    np.testing.assert_array_equal(hits.timestamp_ns, np.arange(10) * 1000)
    with pytest.raises(InputError, match="event_id 9 of the hits has no timestamp"):
        attach_timestamps(sim.hits, ids[1:], ts[1:], file="events.parquet")
    with pytest.raises(InputError, match="int64"):
        attach_timestamps(sim.hits, ids, ts.astype(float))
    untimed = Hits(sim.hits.event_offsets, sim.hits.detector_index, sim.hits.time_ns,
                   sim.hits.event_id)
    with pytest.raises(InputError, match="timestamps"):
        calibrate_windows(untimed, paper_geometry, CalibrationConfig(), WindowConfig(length_ns=HOUR))


def test_iso_times_keep_their_nanoseconds():
    # Regression: datetime keeps microseconds only; 123456789 ns were cut to 123456000.
    assert parse_time_ns("2026-01-01T00:00:00.123456789Z") == DEFAULT_START_NS + 123_456_789
    assert parse_time_ns("2026-01-01T00:00:00.5") == DEFAULT_START_NS + 500_000_000


def test_reference_gauge_makes_no_infinite_jumps(paper_geometry):
    # Regression: with a reference detector (σ = 0, offset 0 in every window)
    # the re-gauge to zero mean turned the reference into a jump of ∞ σ.
    hits, start = _two_runs(paper_geometry, 0.0, ())
    w = calibrate_windows(hits, paper_geometry,
                          CalibrationConfig(tolerance_ns=1e-4, reference_detector=0),
                          WindowConfig(length_ns=HOUR // 4, jump_sigma=5.0))
    assert w.jumps == []


def test_jumps_are_tested_beyond_the_plane_of_the_windows_cp_errors():
    """On a large array a window's offset errors are mostly its CP term, a
    plane: 256 detectors over 600 × 600 m², ~10,000 showers a window with 20 %
    of the detectors hit give σ_CP ≈ 2.6 ns (median; 4.4 ns at the corners)
    against σ_res ≈ 0.022 ns. Ten detectors jump by 1 ns: ≲ 0.3 σ of the
    total error, ≈ 30 σ of the change beyond the fitted plane. Regression: the jumps were tested against
    the total error and none was found. No other detector passes 5 σ but by
    a chance of ~1.5e-4 (256 one-sided Gaussian tails at 5 σ, twice)."""
    from eascal.calib.windows import find_jumps
    from eascal.geometry import ArrayGeometry
    from eascal.sim.offset_changes import OffsetChanges, OffsetJump, apply_offset_changes

    geometry = ArrayGeometry.square_grid(16, side=600.0)
    config = SimulationConfig(n_events=20_000, hit_probability=0.2, jitter_ns=1.0, seed=11,
                              event_rate_hz=20_000 / 7000)  # ends ~200 s before 2 h
    jumped = tuple(range(40, 50))
    changes = OffsetChanges((OffsetJump(DEFAULT_START_NS + HOUR, jumped, 1.0),))
    sim = apply_offset_changes(simulate(geometry, config), changes)
    windowed = calibrate_windows(sim.hits, geometry, CalibrationConfig(),
                                 WindowConfig(length_ns=HOUR))
    assert windowed.n_events.size == 2
    found = {j["detector_id"]: j for j in windowed.jumps}
    assert sorted(found) == list(jumped)
    for j in found.values():
        assert j["window"] == 1 and abs(j["delta_ns"] - 1.0) < 4 * j["sigma_ns"], j
    cp = np.nanmax(windowed.sigma_ns)
    assert cp > 1.0                                  # the total error hides a 1 ns jump
    plain = find_jumps(windowed.offsets_ns, windowed.sigma_ns, geometry.detector_id,
                       windowed.edges_ns, (), 5.0)
    assert not {j["detector_id"] for j in plain} & set(jumped)
