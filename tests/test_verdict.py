"""The verdict of a calibration (eascal.calib.verdict): each check fires on a
calibration that fails it and stays quiet on the paper's scenarios.

Quiet is a statistical statement: on a correct calibration the two checks
with a significance (residual_width, radial_pattern) together alarm with a
chance of at most FALSE_ALARM_RATE = 1e-3 per calibration (Bonferroni), so
the five correct calibrations below stay ok with probability ≥ 0.995 for any
seeds; the other checks compare deterministic quantities that sit orders of
magnitude from their thresholds there (the last change 1e-14 of the floor
against 0.1, the width ratio 1.00 against 2).
"""

import json
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from eascal import ArrayGeometry, CalibrationConfig, SimulationConfig, calibrate, simulate
from eascal.calib import verdict as v
from eascal.io import json_ready
from eascal.reco.selection import EventSelection
from eascal.report import render_report
from eascal.sim.scenarios import paper_config
from eascal.sim.simulation import ShowerRealism
from eascal.studies.paper import PAPER_CP, offsets_with_plane


def checks(result):
    return {r["check"]: r["level"] for r in result.verdict()["reasons"]}


def quietly(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")     # the ConvergenceWarning the verdict restates
        return calibrate(*args, **kwargs)


# ------------------------------------------------------------------ quiet
@pytest.mark.parametrize("seed", [1, 2])
def test_paper_sec31_is_ok(paper_geometry, seed):
    offsets = offsets_with_plane(paper_geometry, *PAPER_CP, seed)
    sim = simulate(paper_geometry, paper_config(n_events=20_000, seed=seed), offsets_ns=offsets)
    result = calibrate(sim.hits, paper_geometry, CalibrationConfig())
    assert result.verdict() == {"status": "ok", "reasons": []}
    # 1 ns jitter, plane fronts: the pooled time RMS is the jitter (ν ≈ 1.4e6:
    # a relative error of 6e-4).
    assert abs(result.time_rms_ns - 1.0) < 5e-3


@pytest.mark.parametrize("mode", ["none", "auto"])
def test_paper_sec32_is_ok(paper_geometry, mode):
    offsets = offsets_with_plane(paper_geometry, *PAPER_CP, 1)
    sim = simulate(paper_geometry, paper_config(premodulated=True, n_events=20_000, seed=2),
                   offsets_ns=offsets)
    result = calibrate(sim.hits, paper_geometry, CalibrationConfig(premodulation=mode))
    # With 'none' the offsets carry the wrong CP (Eq. 9), a plane: no check of
    # the data can see it, which is why the paper's pre-modulation step exists.
    assert result.verdict()["status"] == "ok"


def test_demo_run_is_ok():
    from eascal.studies.demo import run_demo

    rows = run_demo(n_events=20_000, out=lambda line: None)
    assert [r.verdict()["status"] for _, _, r, _ in rows] == ["ok", "ok", "ok"]


# ------------------------------------------------------------------ firing
@pytest.fixture(scope="module")
def cone_sim():
    """Cone fronts (0.1 ns/m) over 10 × 10 detectors 150 m wide, cores spread
    100 m beyond, 0.3 ns jitter, offsets of 0.5 ns RMS."""
    realism = ShowerRealism(front="cone", front_slope_ns_per_m=0.1, thickness_ns=0.0)
    config = SimulationConfig(n_events=10_000, jitter_ns=0.3, offset_spread_ns=0.5, seed=1,
                              realism=realism)
    return simulate(ArrayGeometry.square_grid(10, side=150.0), config)


def test_cone_fronts_fitted_as_planes_fail(cone_sim):
    # Stated time resolution = the jitter: the cone's lag (up to ~10 ns across
    # the footprint) widens the residuals far beyond it, and the offsets take
    # on the mean lag of each detector, which grows with its distance to the
    # centre (more cores land inside than at the edges).
    config = CalibrationConfig(selection=EventSelection(time_resolution_ns=0.3))
    result = calibrate(cone_sim.hits, cone_sim.geometry, config)
    fired = checks(result)
    assert fired["radial_pattern"] == "failed" and "residual_width" in fired
    assert result.verdict()["status"] == "failed"
    # And the verdict is right: the calibration is worse than leaving the offsets
    # alone (0.5 ns RMS).
    error = (result.offsets_ns - cone_sim.true_offsets_ns)[result.ok]
    assert np.std(error - error.mean()) > 0.5


def test_running_out_of_passes_is_a_warning(paper_geometry):
    # With P = 0.3 the residual iteration needs several passes (tests/test_calibration.py).
    sim = simulate(paper_geometry, SimulationConfig(n_events=20_000, hit_probability=0.3,
                                                    jitter_ns=1.0, seed=3))
    result = quietly(sim.hits, paper_geometry, CalibrationConfig(max_passes=2))
    assert not result.converged
    fired = checks(result)
    assert fired["not_converged"] == "warning"
    reason = next(r for r in result.verdict()["reasons"] if r["check"] == "not_converged")
    assert reason["value"] == result.max_change_ns[-1] and reason["threshold"] == 1e-3


def test_unsettled_premodulation_is_a_warning(paper_geometry):
    # One update from L = M = 0 moves the offsets by ~0.7 ns at the edge
    # (tests/test_calibration.py): not settled.
    sim = simulate(paper_geometry, paper_config(premodulated=True, n_events=20_000, seed=5))
    result = quietly(sim.hits, paper_geometry,
                     CalibrationConfig(premodulation="auto", max_premodulation_steps=1))
    fired = checks(result)
    assert fired == {"premodulation_unsettled": "warning"}      # not also not_converged
    assert result.verdict()["status"] == "warning"


def test_ill_conditioned_premodulation_is_a_warning():
    result = SimpleNamespace(premodulation={"k": 0.03, "settled": True}, converged=True,
                             max_change_ns=[1e-4], passes=3, config=CalibrationConfig())
    assert [r["check"] for r in v._convergence(result)] == ["premodulation_ill_conditioned"]


@pytest.fixture(scope="module")
def noisy_sim():
    """1 kHz of noise per detector over a 10 µs readout, 10 × 10 detectors
    13.5 m apart (docs/realism.md), calibrated without a noise window: the
    noise hits enter the fits, as on the KM2A-like preset."""
    realism = ShowerRealism(front="plane", thickness_ns=0.0, noise_rate_hz=1000.0,
                            noise_window_ns=10_000.0)
    config = SimulationConfig(n_events=5_000, jitter_ns=1.0, seed=1, realism=realism)
    return simulate(ArrayGeometry.square_grid(10, side=121.5), config)


def test_noise_inside_the_fits_fails(noisy_sim):
    result = quietly(noisy_sim.hits, noisy_sim.geometry, CalibrationConfig())
    assert checks(result)["residual_width"] == "failed"
    # ~100 ns: a noise hit µs away in every few events.
    assert result.time_rms_ns > 20.0
    error = (result.offsets_ns - noisy_sim.true_offsets_ns)[result.ok]
    assert np.std(error - error.mean()) > 3.0   # worse than not calibrating (3 ns RMS)


def fake(offsets, *, ok=None, floor=0.1, step=None, time_rms=1.0, dof=1e6, n=None):
    """A CalibrationResult's face for the verdict: a 10 × 10 grid 90 m wide."""
    geometry = ArrayGeometry.square_grid(10, side=90.0)
    ok = np.ones(100, bool) if ok is None else ok
    sigma = np.full(100, floor)
    return SimpleNamespace(geometry=geometry, offsets_ns=np.where(ok, offsets, np.nan), ok=ok,
                           floor_ns=floor, sigma_ns=sigma, last_step_ns=step,
                           time_rms_ns=time_rms, time_rms_dof=dof, converged=True,
                           premodulation={"mode": "none"}, max_change_ns=[1e-4], passes=3,
                           config=CalibrationConfig())


def test_still_moving_warns_then_fails():
    rng = np.random.default_rng(1)
    offsets = rng.normal(0, 3, 100)
    assert v._still_moving(fake(offsets, step=np.full(100, 0.005))) == []      # 0.05 floor
    assert v._still_moving(fake(offsets, step=np.full(100, 0.05)))[0]["level"] == "warning"
    assert v._still_moving(fake(offsets, step=np.full(100, 0.2)))[0]["level"] == "failed"


def test_most_detectors_excluded_is_a_warning():
    ok = np.arange(100) < 40
    reasons = v._detectors_excluded(fake(np.zeros(100), ok=ok))
    assert [r["check"] for r in reasons] == ["detectors_excluded"]
    assert reasons[0]["value"] == 0.4


def test_huge_samples_do_not_alarm_on_tiny_effects():
    # A width 1 % above the stated resolution at ν = 10¹⁰ is 1,400 σ, and a
    # radial slope of 1e-4 ns/m with a 1e-4 ns scatter is ~100 σ: both
    # far below their effect sizes (2×; 0.1 of the time RMS).
    g = ArrayGeometry.square_grid(10, side=90.0)
    r = np.hypot(g.x - g.x.mean(), g.y - g.y.mean())
    offsets = 1e-4 * r + np.random.default_rng(2).normal(0, 1e-4, 100)
    result = fake(offsets, time_rms=1.01, dof=1e10)
    assert v.verdict(result) == {"status": "ok", "reasons": []}
    beta, se, dof, rms = v.radial_slope(g.x, g.y, offsets)
    assert beta / se > 20
    # The same pattern 1000× larger against the same time RMS: failed.
    assert checks_of(fake(1e3 * offsets)) == {"radial_pattern": "failed"}


def checks_of(result):
    return {r["check"]: r["level"] for r in v.verdict(result)["reasons"]}


def test_radial_slope_false_alarm_rate_is_nominal():
    # Under the null (offsets that scatter with no radial part) the slope in
    # units of its error is Student t with D − 4 degrees of freedom: at the
    # two-sided 5 % level 4000 draws alarm 200 ± 14 times (binomial).
    g = ArrayGeometry.square_grid(4, side=30.0)
    rng = np.random.default_rng(3)
    t = np.array([b / s for b, s, _, _ in
                  (v.radial_slope(g.x, g.y, rng.normal(0, 3, 16)) for _ in range(4000))])
    rate = np.mean(np.abs(t) > stats.t.isf(0.025, 12))
    assert abs(rate - 0.05) < 5 * np.sqrt(0.05 * 0.95 / 4000)


def test_radial_slope_needs_six_detectors_and_a_radial_lever():
    g = ArrayGeometry.square_grid(2, side=10.0)
    assert v.radial_slope(g.x, g.y, np.zeros(4)) is None
    ring = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    assert v.radial_slope(np.cos(ring), np.sin(ring), np.zeros(8)) is None  # r constant


def test_thresholds_follow_from_the_rates():
    # One-sided normal quantiles at 1e-3 / 2 and 1e-12 / 2 (two checks).
    assert v.alarm_threshold(v.FALSE_ALARM_RATE) == pytest.approx(stats.norm.isf(5e-4))
    assert v.alarm_threshold(v.FAILURE_RATE, two_sided=True) == pytest.approx(
        stats.norm.isf(2.5e-13))


# ------------------------------------------------------------------ where it shows
def test_summary_and_report_carry_the_verdict(paper_geometry):
    sim = simulate(paper_geometry, SimulationConfig(n_events=20_000, hit_probability=0.3,
                                                    jitter_ns=1.0, seed=3))
    result = quietly(sim.hits, paper_geometry, CalibrationConfig(max_passes=2))
    summary = json.loads(json.dumps(json_ready(result.summary())))
    verdict = summary["verdict"]
    assert verdict["status"] in ("warning", "failed")
    assert {"check", "level", "value", "threshold", "message"} <= set(verdict["reasons"][0])
    page = render_report(summary)
    assert f'class="verdict verdict-{verdict["status"]}"' in page
    assert page.index('id="verdict"') < page.index('id="headline"')
    assert verdict["reasons"][0]["message"].split(":")[0] in page


def test_pair_calibration_has_a_verdict():
    geometry = ArrayGeometry([1, 2], [0.0, 10.0], [0.0, 0.0])
    sim = simulate(geometry, SimulationConfig(n_events=2_000, jitter_ns=1.0, seed=4))
    assert calibrate(sim.hits, geometry, CalibrationConfig(min_hits=10)).verdict()["status"] == "ok"
