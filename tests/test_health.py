"""Detector health on small stations (eascal.calib.health): each detector
against what its own geometry predicts, at a stated false-exclusion rate."""

import numpy as np
import pytest

from eascal import CalibrationConfig, Hits, SimulationConfig, calibrate, simulate
from eascal.arrays import hisparc_like
from eascal.calib.health import FALSE_EXCLUSION_RATE, evidence_threshold, high_rate

#: The HiSPARC-like day of the issue: 5·10⁴ showers, P = 0.8, 2.5 ns jitter.
STATION_DAY = dict(n_events=50_000, hit_probability=0.8, jitter_ns=2.5)


def _station_day(n_detectors, seed, bad=None, extra_ns=4.0):
    """A simulated day of a station; detector index ``bad`` (if any) with
    ``extra_ns`` of extra Gaussian jitter added to its simulated times."""
    g = hisparc_like(n_detectors)
    sim = simulate(g, SimulationConfig(seed=seed, **STATION_DAY))
    h = sim.hits
    if bad is not None:
        extra = np.random.default_rng(10_000 + seed).normal(0.0, extra_ns, h.n_hits)
        h = Hits(h.event_offsets, h.detector_index,
                 h.time_ns + np.where(h.detector_index == bad, extra, 0.0), h.event_id)
    return g, sim, h


@pytest.mark.parametrize("n_detectors", [4, 10])
def test_no_healthy_detector_of_a_station_is_excluded_over_20_seeds(n_detectors):
    """Regression (issue 11): the centre detector of a HiSPARC-like station
    was excluded as 'wide_residuals' in 5 of 6 seeds, its residuals being
    structurally wider (less leverage in the fit). The checks allow at most
    FALSE_EXCLUSION_RATE per calibration, so 20 seeds exclude nothing with
    probability ≥ 1 − 20 · 2 · 1e-3 = 0.96 (measured: the largest evidence
    of a healthy detector over these seeds is 0.7 σ, the threshold 5 σ).

    At default settings the offsets are then at the floor: the mean over the
    seeds of RMS(found − true)²/floor² is 1 (measured 0.99 and 1.00, with a
    spread of 0.6 per seed: 0.14 for the mean of 20; the bounds are ±3.5 of
    that)."""
    ratios = []
    for seed in range(1, 21):
        g, sim, h = _station_day(n_detectors, seed)
        result = calibrate(h, g)
        assert (result.status == "ok").all(), (seed, result.health)
        error = result.offsets_ns - sim.true_offsets_ns
        ratios.append(np.mean((error - error.mean()) ** 2) / result.floor_ns ** 2)
    assert 0.5 < np.mean(ratios) < 1.5


def test_a_detector_with_4_ns_extra_jitter_is_caught_on_a_10_detector_station():
    """Its own time RMS is √(2.5² + 4²)/2.5 = 1.89 × the others' (width_factor
    1.5); unfolded from the fits (which shrink its residuals to 1.53 × what
    its geometry predicts) it is measured 1.8, the others' σ being pooled
    with the bad detector's influence on their fits; the evidence is ~32 σ
    (over 20 seeds: 31.5-32.7)."""
    g, sim, h = _station_day(10, seed=3, bad=0)
    result = calibrate(h, g)
    assert result.status.tolist() == ["wide_residuals"] + ["ok"] * 9
    (entry,) = result.health
    assert entry["time_ratio"] == pytest.approx(np.hypot(2.5, 4.0) / 2.5, rel=0.1)
    assert entry["z"] > 20.0
    # health_sigma acts: asking for 50 σ keeps it; width_factor too: 2.5 × keeps it.
    assert (calibrate(h, g, CalibrationConfig(health_sigma=50.0)).status == "ok").all()
    assert (calibrate(h, g, CalibrationConfig(width_factor=2.5)).status == "ok").all()


def test_evidence_threshold_is_bonferroni_at_the_false_exclusion_rate():
    """Φ(−z) = FALSE_EXCLUSION_RATE / D for a normal statistic; never below health_sigma."""
    from scipy.stats import norm, t

    for d in (4, 10, 5216):
        z = evidence_threshold(d, 0.0)
        assert norm.sf(z) == pytest.approx(FALSE_EXCLUSION_RATE / d, rel=1e-6)
        assert t.sf(evidence_threshold(d, 0.0, dof=d - 2), d - 2) == pytest.approx(
            FALSE_EXCLUSION_RATE / d, rel=1e-6)
    assert evidence_threshold(4, 100.0) == 100.0


def test_high_rate_asks_for_overwhelming_evidence_on_small_stations():
    """A count spread from 3 other detectors is known to a few dof only: a
    detector at 3.5 × the others is kept (t of 2 dof: ~45 σ needed, its
    evidence (3500 − 1000)/√(15² + 3500) ≈ 41 σ), at 10 × it is excluded;
    on 40 detectors (a spread from 39) 3.5 × is plenty."""
    config = CalibrationConfig()
    assert not high_rate(np.array([1000, 990, 1010, 3500]), config)[0].any()
    assert high_rate(np.array([1000, 990, 1010, 10_000]), config)[0].tolist() == [
        False, False, False, True]
    rng = np.random.default_rng(1)
    counts = rng.poisson(1000, 40)
    counts[7] = 3500
    assert np.flatnonzero(high_rate(counts, config)[0]).tolist() == [7]
    # rate_factor acts: 4 × the median is asked for and 3.5 × is not enough.
    assert not high_rate(counts, CalibrationConfig(rate_factor=4.0))[0].any()
    # Beyond LEAVE_ONE_OUT_MAX detectors the median of all stands for that of the others.
    many = rng.poisson(1000, 200)
    many[[3, 150]] = 3500, 1200
    mask, median, _ = high_rate(many, config)
    assert np.flatnonzero(mask).tolist() == [3]
    assert median[3] == np.median(many)


def test_wide_residuals_with_the_cg_solver_whose_passes_have_no_leverage_sample():
    """The 'cg' solver's fused passes carry no leverage sample: the check
    takes one plain pass for it, and the 4 ns detector is caught as with
    the default solver, the others kept."""
    g, _, h = _station_day(10, seed=3, bad=0)
    result = calibrate(h, g, CalibrationConfig(solver="cg"))
    assert result.status.tolist() == ["wide_residuals"] + ["ok"] * 9
