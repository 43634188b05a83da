"""Readout-window noise: the noise window, the robust hit rejection, the
χ² cut's release and the ``noisy`` flag (eascal.kernels.eventfit,
eascal.calib.steps, eascal.calib.health).

Each number compared with says where it comes from: a brute-force
computation in the test, the Poisson statistics of the noise, or the
simulation's truth.
"""

import warnings

import numpy as np
import pytest
from scipy import stats

from eascal import ArrayGeometry, CalibrationConfig, calibrate
from eascal.calib.health import noisy_detectors
from eascal.cli import main
from eascal.errors import ConvergenceWarning, InputError
from eascal.hits import Hits
from eascal.kernels.eventfit import noise_window
from eascal.kernels.records import Detectors, EventHits
from eascal.reco.passes import calibration_pass
from eascal.reco.reconstruction import reconstruct
from eascal.reco.selection import EventSelection
from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate

#: 10 × 10 detectors 15 m apart (the issue's plane-front array).
GRID = (10, 135.0)


@pytest.fixture(scope="module")
def grid():
    return ArrayGeometry.square_grid(GRID[0], side=GRID[1])


def noisy_run(geometry, rate_hz, n_events, seed, readout_ns=10_000.0):
    realism = ShowerRealism(front="plane", noise_rate_hz=rate_hz, noise_window_ns=readout_ns)
    return simulate(geometry, SimulationConfig(n_events=n_events, jitter_ns=1.0, seed=seed,
                                               realism=realism))


def densest_window(tau, width):
    """Brute force: every window [τ_i, τ_i + W]; the one holding the most, the
    earliest of equal ones; the mask of the times outside it."""
    best, lo = -1, None
    for t in np.sort(tau):
        inside = np.sum((tau >= t) & (tau - t <= width))
        if inside > best:
            best, lo = inside, t
    return (tau < lo) | (tau - lo > width)


# ---------------------------------------------------------------- the window
def test_window_is_the_densest_and_drops_only_what_lies_outside():
    # Random events: a cluster, noise over 10 µs, and ties (integer times).
    rng = np.random.default_rng(11)
    n_det = 60
    x = rng.uniform(0, 100, n_det)
    det = Detectors(x, x * 0, x * 0, rng.normal(0, 3, n_det), np.ones(n_det, bool))
    for trial in range(300):
        n = int(rng.integers(1, 40))
        d = rng.choice(n_det, n, replace=False).astype(np.int32)
        if trial % 3 == 0:
            t = rng.integers(0, 40, n).astype(float)          # ties
        else:
            t = np.where(rng.random(n) < 0.7, rng.normal(0, 20, n), rng.uniform(-5e3, 5e3, n))
        hits = EventHits(np.array([0, n]), d, t, np.empty(0), np.empty(0), np.empty((0, 2)))
        rejected, work = np.empty(n, bool), np.empty(n)
        width = float(rng.choice([1.0, 30.0, 200.0]))
        dropped, lo = noise_window(hits, det, 0, n, width, rejected, work)
        expected = densest_window(t - det.offsets[d], width)
        np.testing.assert_array_equal(rejected, expected)
        assert dropped == expected.sum()


def test_dropped_hits_are_counted_per_detector(grid):
    sim = noisy_run(grid, 1e3, 3000, seed=5)
    hits, width = sim.hits, 300.0
    stats_ = calibration_pass(hits, grid, np.zeros(grid.n_detectors),
                              np.ones(grid.n_detectors, bool),
                              selection=EventSelection(noise_window_ns=width))
    expected = np.zeros(grid.n_detectors, dtype=np.int64)
    for e in range(hits.n_events):
        a, b = hits.event_offsets[e], hits.event_offsets[e + 1]
        out = densest_window(hits.time_ns[a:b], width)
        np.add.at(expected, hits.detector_index[a:b][out], 1)
    np.testing.assert_array_equal(stats_.dropped, expected)
    # 1 kHz over 10 µs: a detector has a pulse with p = 1 − exp(−0.01), 0.995
    # per event per 100 detectors (the issue's "about one noise hit per
    # shower"). A detector not hit by the shower records it; one hit keeps
    # the earlier time, the pulse with p/2 (the half of the window before
    # the trigger, ≈ before the shower hit). Binomial, 5σ.
    p = -np.expm1(-1e3 * 1e-5)
    n_shower = int((sim.hit_particles > 0).sum())
    free = hits.n_events * grid.n_detectors - n_shower
    expected_noise = p * free + 0.5 * p * n_shower
    assert abs(sim.hit_is_noise.sum() - expected_noise) < 5 * np.sqrt(expected_noise)
    # The noise outside a 300 ns window of a 10 µs readout, 97 % of it, is
    # dropped; of the shower hits only those of inclined showers beyond the
    # window (0.5 % here: a 300 ns window holds a 120 m footprint up to 48°).
    out = np.zeros(hits.n_hits, bool)
    for e in range(hits.n_events):
        a, b = hits.event_offsets[e], hits.event_offsets[e + 1]
        out[a:b] = densest_window(hits.time_ns[a:b], width)
    assert out[sim.hit_is_noise].mean() > 0.95
    assert out[~sim.hit_is_noise].mean() < 0.01


def test_memory_and_parquet_stream_give_the_same_window(tmp_path, grid):
    from eascal import io
    from eascal.sources import ParquetSource

    sim = noisy_run(grid, 1e3, 4000, seed=6)
    io.write_hits(sim.hits, grid, tmp_path / "h.parquet")
    source = ParquetSource(tmp_path / "h.parquet", grid, chunk_hits=5000)
    config = CalibrationConfig(selection=EventSelection(noise_window_ns=300.0), min_hits=10)
    in_memory = calibrate(sim.hits, grid, config)
    streamed = calibrate(source, grid, config)
    np.testing.assert_array_equal(in_memory.dropped_hits, streamed.dropped_hits)
    np.testing.assert_allclose(in_memory.offsets_ns, streamed.offsets_ns, rtol=0, atol=1e-9)
    assert in_memory.dropped_hits.sum() > 0


def test_window_is_what_makes_a_noisy_calibration_work(grid):
    # The 17.5 floors: without the window a noise hit µs off ruins
    # the events it is in; with it the offsets come out within a few floors
    # (one run's RMS/floor scatters as √(χ²₂/2): P(> 2.5) = exp(−6) = 0.25 %).
    sim = noisy_run(grid, 1e3, 20_000, seed=7)
    from eascal.calib.truth import offset_differences

    ratios = []
    for window in (None, 300.0):
        result = calibrate(sim.hits, grid, CalibrationConfig(
            selection=EventSelection(noise_window_ns=window)))
        _, rms = offset_differences(sim.true_offsets_ns, result.offsets_ns, result.ok)
        ratios.append(rms)
    assert ratios[1] < 0.2 * ratios[0]
    assert ratios[1] / result.floor_ns < 2.5


# ---------------------------------------------------------------- rejection
def test_reject_sigma_scale_is_robust_to_the_noise_that_inflated_the_rms(grid):
    # Regression (issue 11: "--reject-sigma scales with an event RMS that the
    # noise inflates to 100-170 ns"): a vertical shower on 100 detectors, 1 ns
    # jitter, one hit 8 ns late and one noise hit 2 µs late. The RMS after
    # the plane fit is ≈ 2000/√97 ≈ 200 ns, so 4 × RMS kept the 8 ns hit; the
    # robust scale (1.4826 × MAD ≈ 1 ns) rejects both, the noise hit first.
    rng = np.random.default_rng(3)
    t = rng.normal(0.0, 1.0, 100)
    t[17] += 8.0
    t[42] += 2000.0
    hits = Hits.from_rows(np.zeros(100), np.arange(100), t, n_detectors=100)
    fits = reconstruct(hits, grid, selection=EventSelection(reject_sigma=4.0),
                       residuals=True)
    rejected = np.flatnonzero(np.isnan(fits.residuals_ns))
    assert rejected.tolist() == [17, 42] and fits.n_rejected.tolist() == [2]


def test_a_lone_far_noise_hit_is_rejected_despite_its_leverage():
    # 12 hits of a vertical shower within 20 m, one noise hit 600 m away and
    # 300 ns late: the plane fit passes (almost) through the far hit, whose
    # own residual is then tiny; its deletion residual r/(1 − h) is not.
    g = ArrayGeometry(np.arange(13), np.r_[np.tile([0.0, 10.0, 20.0], 4), 600.0],
                      np.r_[np.repeat([0.0, 10.0, 20.0, 30.0], 3) * 0.5, 0.0], np.zeros(13))
    rng = np.random.default_rng(4)
    t = np.r_[rng.normal(0.0, 1.0, 12), 300.0]
    hits = Hits.from_rows(np.zeros(13), np.arange(13), t, n_detectors=13)
    fits = reconstruct(hits, g, selection=EventSelection(reject_sigma=4.0), residuals=True)
    assert np.isnan(fits.residuals_ns[12]) and np.isfinite(fits.residuals_ns[:12]).all()
    assert abs(fits.l[0]) < 0.01 and abs(fits.m[0]) < 0.01


# ---------------------------------------------------------------- the χ² cut
def test_chi2_cut_is_released_when_noise_keeps_the_offsets_from_converging(grid):
    # With rejection the set of rejected hits flips from pass to pass and the
    # largest change stalls above the tolerance: the χ² cut, which used to
    # wait for a convergence that never came, must act anyway.
    # (Here the change stalls at ~5e-3 ns from the 10th pass on.)
    sim = noisy_run(grid, 1e4, 10_000, seed=8)
    selection = EventSelection(noise_window_ns=300.0, reject_sigma=3.0, max_chi2_ndf=10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        result = calibrate(sim.hits, grid, CalibrationConfig(selection=selection,
                                                              max_passes=20))
        held = calibrate(sim.hits, grid, CalibrationConfig(
            selection=selection, max_passes=20, tolerance_ns=1e-9))
    assert min(result.max_change_ns) > 1e-3      # never converged without the cut
    assert result.event_counts["skipped_cut_chi2"] > 0
    assert held.event_counts["skipped_cut_chi2"] > 0


def test_chi2_cut_waits_for_convergence_on_clean_data(paper_geometry):
    # No noise: the change falls every pass, the offsets never stall, and
    # the cut is released at convergence only, as before.
    sim = simulate(paper_geometry, SimulationConfig(n_events=5000, jitter_ns=1.0, seed=9))
    result = calibrate(sim.hits, paper_geometry, CalibrationConfig(
        selection=EventSelection(max_chi2_ndf=3.0)))
    changes = result.max_change_ns
    assert result.converged and all(b < a for a, b in zip(changes, changes[1:-1]))


# ---------------------------------------------------------------- noisy flag
def test_noisy_flag_statistics_false_alarm_rate():
    # Poisson counts of 100 healthy detectors, 2000 arrays: P(X ≥ D | μ) below
    # the 5σ one-sided tail (2.9e-7) and D > 3μ: with μ = 50 a false flag
    # needs D ≥ 151, P ≈ 1e-28; none is seen.
    rng = np.random.default_rng(12)
    from eascal.calib.config import CalibrationConfig as Config

    flags = 0
    for _ in range(2000):
        d = rng.poisson(50.0, 100)
        flags += noisy_detectors(d, 10_000, 10_000.0, 300.0, np.ones(100, bool),
                                 Config())[0].sum()
    assert flags == 0
    # At μ = 1 (floor of the reference), D ≥ 7 for 5σ, and D > 3: the
    # per-detector false-alarm rate is P(X ≥ 7 | 1) = 8.3e-5.
    assert stats.poisson.sf(6, 1.0) < 1e-4


def add_noise(sim, detector, rate_hz, readout_ns, seed):
    """The hits of ``sim`` with extra noise pulses of ``rate_hz`` on one detector,
    over a readout window around each event's earliest hit: the detector keeps
    its earlier time (as the simulator)."""
    rng = np.random.default_rng(seed)
    h = sim.hits
    events = np.repeat(np.arange(h.n_events), np.diff(h.event_offsets))
    det, time = h.detector_index.copy(), h.time_ns.copy()
    starts = np.minimum.reduceat(time, h.event_offsets[:-1])
    p = -np.expm1(-rate_hz * 1e-9 * readout_ns)
    pulse = rng.random(h.n_events) < p
    t_noise = starts + rng.uniform(-readout_ns / 2, readout_ns / 2, h.n_events)
    has = np.zeros(h.n_events, bool)
    at = det == detector
    has[events[at]] = True
    replace = at & pulse[events] & (t_noise[events] < time)
    time[replace] = t_noise[events][replace]
    new = pulse & ~has
    rows = np.r_[events, np.flatnonzero(new)]
    order = np.argsort(rows, kind="stable")
    return Hits.from_rows(h.event_id[rows[order]], np.r_[det, np.full(new.sum(), detector)][order],
                          np.r_[time, t_noise[new]][order], n_detectors=len(sim.geometry))


def test_noisy_flag_fires_on_ten_times_the_noise_and_not_on_healthy_seeds(grid):
    # 20 healthy runs (1 kHz everywhere): no flag. One detector with 9 kHz
    # more (10×): flagged. Its rate is that of the pulses a single-hit
    # readout records: (1 − e^−νT)/T = 9.5 kHz for ν = 10 kHz over T = 10 µs,
    # less the events where its shower hit came first (18 % of the events
    # hit it; half of those pulses are later): ≈ 8.7 kHz, its ~330 dropped
    # hits known to ±6 %; the array's median rate 1 kHz less 8 % likewise.
    config = CalibrationConfig(selection=EventSelection(noise_window_ns=300.0), min_hits=10)
    for seed in range(20):
        sim = noisy_run(grid, 1e3, 4000, seed=100 + seed)
        result = calibrate(sim.hits, grid, config)
        assert result.flagged == [], seed
    hits = add_noise(sim, 37, 9e3, 1e4, seed=1)
    result = calibrate(hits, grid, config)
    assert [f["detector_id"] for f in result.flagged] == [int(grid.detector_id[37])]
    flag = result.flagged[0]
    assert result.status[37] == "ok" and np.isfinite(result.offsets_ns[37])
    assert 0.7e4 < flag["rate_hz"] < 1.05e4
    assert 0.7e3 < flag["array_median_rate_hz"] < 1.05e3
    assert result.summary()["health"]["flagged"] == result.flagged


# ---------------------------------------------------------------- options
def test_readout_window_sets_the_span_of_the_noise(grid):
    for readout in (2_000.0, 20_000.0):
        sim = noisy_run(grid, 1e4, 500, seed=10, readout_ns=readout)
        h = sim.hits
        span = np.maximum.reduceat(h.time_ns, h.event_offsets[:-1]) \
            - np.minimum.reduceat(h.time_ns, h.event_offsets[:-1])
        assert 0.8 * readout < span.max() <= readout + 100.0


def test_noise_window_option_acts(grid):
    sim = noisy_run(grid, 1e3, 2000, seed=11)
    a = reconstruct(sim.hits, grid, selection=EventSelection())
    b = reconstruct(sim.hits, grid, selection=EventSelection(noise_window_ns=300.0))
    assert (a.n_hits > b.n_hits).any()


@pytest.mark.parametrize("value", ["-5", "nan", "0", "inf"])
def test_bad_windows_give_one_line_and_exit_2(value, capsys, tmp_path):
    cal = ["calibrate", str(tmp_path / "h.csv"), "--geometry", str(tmp_path / "g.csv"),
           "--output", str(tmp_path / "o.csv"), "--noise-window", value]
    assert main(cal) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ("noise" in err), err
    sim_args = ["simulate", "--output", str(tmp_path / "d"), "--realistic",
                "--readout-window", value]
    assert main(sim_args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ("window" in err), err


def test_noise_window_refused_by_the_api():
    with pytest.raises(InputError, match="noise_window_ns"):
        EventSelection(noise_window_ns=float("inf"))
