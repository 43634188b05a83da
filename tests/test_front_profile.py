"""The front profile P_b(ρ) (eascal.reco.profile, eascal.calib.profile):
what is identifiable, what it learns on plane and curved fronts, its files,
and its sources.

Tolerances: the profile's errors are those of its normal equations
(FrontProfile.error_ns); the offsets' is the statistical floor, whose RMS
over N detectors has a relative sampling spread of about 1/√(2N) per
independent mode (wider: the CP modes are few), so the bounds below are
ratios to the floor with a margin of several such spreads.
"""

import subprocess
import sys
import warnings
from dataclasses import replace

import numpy as np
import pytest

from eascal import ArrayGeometry, CalibrationConfig, InputError, calibrate, io
from eascal.reco.profile import FrontProfile, read_profile_csv, write_profile_csv
from eascal.reco.reconstruction import reconstruct
from eascal.reco.selection import EventSelection
from eascal.sim.scenarios import paper_config, paper_geometry
from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate
from eascal.sources import ParquetSource

LEARN = EventSelection(front_profile="learn")
LEARN_LDF = EventSelection(front_profile="learn", core="ldf")
LEARN_WEIGHTS = EventSelection(front_profile="learn", front_profile_weights="learned")


def rms_over_floor(result, truth) -> float:
    """RMS(true − found) over the calibrated detectors, the mean removed (the
    gauge), in units of the floor."""
    err = result.offsets_ns[result.ok] - truth[result.ok]
    err = err - err.mean()
    return float(np.sqrt(np.mean(err ** 2)) / result.floor_ns)


def quiet_calibrate(hits, geometry, config):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return calibrate(hits, geometry, config)


@pytest.fixture(scope="module")
def grid():
    return ArrayGeometry.square_grid(8, side=105.0)


def realistic(grid, front, *, n_events=20_000, seed=4, spread=3.0):
    real = ShowerRealism(front=front, thickness_ns=0.0, core_margin_m=20.0)
    return simulate(grid, SimulationConfig(n_events=n_events, jitter_ns=1.0, seed=seed,
                                           offset_spread_ns=spread, realism=real))


@pytest.fixture(scope="module")
def cone(grid):
    return realistic(grid, "cone")


@pytest.fixture(scope="module")
def cone_learned(grid, cone):
    return quiet_calibrate(cone.hits, grid, CalibrationConfig(selection=LEARN_LDF))


def test_a_constant_in_the_profile_is_t0s(cone, grid):
    """(a) P + c changes t0 by c and nothing else: directions, offsets."""
    profile = FrontProfile([0.0, 20.0, 60.0, 200.0], [[0.0, 1.0, 3.0, 10.0]])
    shifted = FrontProfile(profile.nodes_m, profile.delay_ns + 5.0)
    fits = [reconstruct(cone.hits, grid, selection=EventSelection(front_profile=p))
            for p in (profile, shifted)]
    ok = fits[0].status == 0
    np.testing.assert_array_equal(fits[0].status, fits[1].status)
    np.testing.assert_allclose(fits[1].l[ok], fits[0].l[ok], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fits[1].m[ok], fits[0].m[ok], rtol=0, atol=1e-12)
    # The times less P + c: t0 takes −c.
    np.testing.assert_allclose(fits[1].t0_ns[ok] - fits[0].t0_ns[ok], -5.0, rtol=0, atol=1e-9)
    results = [quiet_calibrate(cone.hits, grid, CalibrationConfig(
        selection=EventSelection(front_profile=p))) for p in (profile, shifted)]
    np.testing.assert_allclose(results[1].offsets_ns, results[0].offsets_ns, rtol=0, atol=1e-9)


def without_quadratic(rho, delay, truth):
    """found − true less its best a + b ρ² (the constant is t0's; the ρ²
    part trades with the offsets' quadratic mode, docs/method.md §10)."""
    design = np.column_stack([np.ones_like(rho), rho ** 2])
    diff = delay - truth
    coef, *_ = np.linalg.lstsq(design, diff, rcond=None)
    return diff - design @ coef


def test_no_part_of_the_offsets_leaks_into_the_profile(grid, cone, cone_learned):
    """(b) The same showers with and without offsets: the same profile
    (within its errors, but for the ρ² mode), the same errors of the offsets
    (to a tenth of the floor), and an improvement on the plane fit."""
    zero = realistic(grid, "cone", spread=0.0)
    np.testing.assert_array_equal(zero.hits.detector_index, cone.hits.detector_index)
    learned_zero = quiet_calibrate(zero.hits, grid, CalibrationConfig(selection=LEARN_LDF))
    a, b = cone_learned.front_profile, learned_zero.front_profile
    solved = np.isfinite(a.error_ns[0]) & (a.error_ns[0] > 0)
    rho = a.nodes_m[solved]
    left = without_quadratic(rho, a.delay_ns[0, solved], b.delay_ns[0, solved])
    assert np.all(np.abs(left) < a.error_ns[0, solved])
    err_random = cone_learned.offsets_ns - cone.true_offsets_ns
    err_zero = learned_zero.offsets_ns
    diff = (err_random - err_random.mean()) - (err_zero - err_zero.mean())
    assert np.max(np.abs(diff)) < 0.1 * cone_learned.floor_ns
    assert cone_learned.converged
    plain = quiet_calibrate(cone.hits, grid, CalibrationConfig())
    assert rms_over_floor(cone_learned, cone.true_offsets_ns) < \
        rms_over_floor(plain, cone.true_offsets_ns)


def test_plane_fronts_learn_a_flat_profile(grid):
    """(c) On plane fronts no node is off zero by more than 3σ, but for at
    most one: with K ≤ 10 nodes at a 0.27 % false rate each, P(≥ 2) < 4e-4."""
    sim = realistic(grid, "plane", seed=7)
    result = quiet_calibrate(sim.hits, grid, CalibrationConfig(selection=LEARN))
    p = result.front_profile
    solved = np.isfinite(p.error_ns) & (p.error_ns > 0)
    assert solved.sum() >= 5
    assert np.sum(np.abs(p.delay_ns[solved]) > 3 * p.error_ns[solved]) <= 1
    assert rms_over_floor(result, sim.true_offsets_ns) < 1.3


def test_the_paper_scenario_stays_at_the_floor():
    """(c) Sec. 3.1 (plane front, full hits): learning the profile costs at
    most 3/√(2N) of the floor beyond the plane fit's own result."""
    geometry = paper_geometry()
    sim = simulate(geometry, paper_config(n_events=50_000, seed=11))
    plain = quiet_calibrate(sim.hits, geometry, CalibrationConfig())
    learned = quiet_calibrate(sim.hits, geometry, CalibrationConfig(selection=LEARN))
    spread = 3 / np.sqrt(2 * geometry.n_detectors)
    assert learned.converged
    assert rms_over_floor(learned, sim.true_offsets_ns) < \
        rms_over_floor(plain, sim.true_offsets_ns) + spread


@pytest.mark.parametrize("front", ["cone", "parabola"])
def test_curved_fronts_are_learned(grid, front, cone, cone_learned):
    """(d) On the realistic simulator's curved fronts the profile follows
    the true delay but for a constant and its ρ² mode (to 0.1 ns + 10 %),
    and the offsets beat the plane fit's."""
    sim, result = (cone, cone_learned) if front == "cone" else (
        realistic(grid, front), None)
    if result is None:
        result = quiet_calibrate(sim.hits, grid, CalibrationConfig(selection=LEARN_LDF))
    real = sim.config.realism
    p = result.front_profile
    rho = p.nodes_m[1:-1]
    rho = rho[rho < 100.0]
    truth = (real.front_slope_ns_per_m * rho if front == "cone"
             else real.front_curvature_ns_per_m2 * rho ** 2)
    left = without_quadratic(rho, p.delay_at(rho, 1.0), truth)
    assert np.all(np.abs(left) <= 0.1 * truth + 0.1)
    plain = quiet_calibrate(sim.hits, grid, CalibrationConfig())
    assert rms_over_floor(result, sim.true_offsets_ns) < rms_over_floor(plain, sim.true_offsets_ns)


def test_saved_profile_applies_to_the_same_offsets(tmp_path, grid, cone, cone_learned):
    """(e) Save → apply: a fixed profile has the learned offsets as its fixed
    point (up to the convergence tolerance)."""
    path = tmp_path / "p.csv"
    write_profile_csv(cone_learned.front_profile, path)
    applied = quiet_calibrate(cone.hits, grid, CalibrationConfig(
        selection=EventSelection(front_profile=path, core="ldf")))
    assert applied.front_profile.delay_ns.tolist() == \
        cone_learned.front_profile.delay_ns.tolist()
    assert np.max(np.abs(applied.offsets_ns - cone_learned.offsets_ns)) < \
        0.1 * cone_learned.floor_ns


@pytest.mark.parametrize("text, message", [
    ("band,rho_m\n0,0\n", "missing column"),
    ("band,cos_lo,cos_hi,size_lo,size_hi,rho_m,delay_ns,error_ns\n0,0,1,0,inf,0,x,0\n",
     "'x' is not a number"),
    ("band,cos_lo,cos_hi,size_lo,size_hi,rho_m,delay_ns,error_ns\n0,0,1,0,inf,5,0,0\n",
     "nodes must start at 0"),
    ("band,cos_lo,cos_hi,size_lo,size_hi,rho_m,delay_ns,error_ns\n0,0,1,0,inf,0,0,0\n"
     "0,0,1,1,inf,9,1,0\n", "shower-size bands"),
])
def test_a_bad_profile_csv_is_one_input_error(tmp_path, text, message):
    path = tmp_path / "p.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as info:
        EventSelection(front_profile=path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_the_cli_learns_saves_and_refuses(tmp_path, grid):
    sim = realistic(grid, "cone", n_events=3_000)
    hits, geometry = tmp_path / "h.parquet", tmp_path / "g.csv"
    io.write_hits(sim.hits, grid, hits)
    io.write_geometry(grid, geometry)
    base = [sys.executable, "-m", "eascal.cli", "calibrate", str(hits), "--geometry",
            str(geometry), "--output", str(tmp_path / "o.csv"), "--min-hits", "10"]
    ok = subprocess.run(base + ["--front-profile", "learn", "--front-profile-output",
                                str(tmp_path / "p.csv"), "--summary", str(tmp_path / "s.json"),
                                "--report", str(tmp_path / "r.html")],
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    profile = read_profile_csv(tmp_path / "p.csv")
    import json

    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["front_profile"]["nodes_m"] == profile.nodes_m.tolist()
    assert 'id="profile"' in (tmp_path / "r.html").read_text()
    (tmp_path / "bad.csv").write_text("band\n0\n")
    for extra in (["--front-profile", str(tmp_path / "bad.csv")],
                  ["--front-profile", "learn", "--front-slope", "0.05"],
                  ["--front-profile-weights", "learned"]):
        bad = subprocess.run(base + extra, capture_output=True, text=True)
        assert bad.returncode == 2
        assert len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    rec = subprocess.run([sys.executable, "-m", "eascal.cli", "reconstruct", str(hits),
                          "--geometry", str(geometry), "--output", str(tmp_path / "e.parquet"),
                          "--front-profile", str(tmp_path / "p.csv")],
                         capture_output=True, text=True)
    assert rec.returncode == 0, rec.stderr


@pytest.mark.parametrize("selection", [LEARN, LEARN_WEIGHTS], ids=["unit", "learned weights"])
def test_the_stream_source_learns_the_same(tmp_path, grid, cone, selection):
    """(f) ParquetSource in chunks: the same profile and offsets as in memory."""
    path = tmp_path / "h.parquet"
    io.write_hits(cone.hits, grid, path)
    config = CalibrationConfig(selection=selection)
    memory = quiet_calibrate(cone.hits, grid, config)
    streamed = quiet_calibrate(ParquetSource(path, grid, chunk_hits=100_000), grid, config)
    np.testing.assert_allclose(streamed.offsets_ns, memory.offsets_ns, rtol=0, atol=1e-9)
    np.testing.assert_allclose(streamed.front_profile.delay_ns, memory.front_profile.delay_ns,
                               rtol=0, atol=1e-9)


def test_the_profile_is_not_combined_with_a_cone():
    with pytest.raises(InputError, match="not combined with a cone"):
        EventSelection(front_profile="learn", front_slope_ns_per_m=0.05)
    with pytest.raises(InputError, match="learned by a calibration"):
        replace(LEARN).kernel_array()
    with pytest.raises(InputError, match="front_profile_mode must be one of residuals, tilt"):
        EventSelection(front_profile="learn", front_profile_mode="guess")


def test_the_tilt_condition_learns_a_rising_profile(grid, cone):
    """The 'tilt' mode condition runs through the same passes and learns a
    delay that rises with ρ on the cone (its accuracy is not asserted: the
    condition's noise, the chance correlation of the sample's true
    directions with its cores, is ~0.6 floors of the offsets' mode at any
    number of showers; docs/method.md §10)."""
    sel = EventSelection(front_profile="learn", core="ldf", front_profile_mode="tilt")
    result = quiet_calibrate(cone.hits, grid, CalibrationConfig(selection=sel, max_passes=15))
    delay = result.front_profile.delay_ns[0, :5]
    assert np.all(np.isfinite(delay)) and np.all(np.diff(delay) > 0)


def test_a_node_moving_within_its_error_does_not_hold_up_convergence():
    """Regression (issue 11, CORSIKA fronts): the outermost node, with few
    hits of delays spread by ~100 ns, jumped by up to its error from pass to
    pass after the offsets had stopped, and the calibration ended
    unconverged at max_passes. A step below the node's own error is still."""
    from types import SimpleNamespace

    from eascal.calib.profile import MIN_BAND_EVENTS, ProfileLearning
    from eascal.kernels.profile import (PROFILE_EVENTS, PROFILE_HITS, PROFILE_R2A, PROFILE_STATS,
                                        PROFILE_SWR2, PROFILE_TILT)
    from eascal.reco.profile import FINE_SEC_EDGES

    def one_pass(rhs_nodes):
        # One band; node k ≥ 1 has Gram 100 and the residual variance is 1 ns²,
        # so each node's error is 0.1 ns and its step rhs/100.
        learning = ProfileLearning.start(ArrayGeometry.square_grid(3, side=30.0))
        k, bands = learning.nodes.size, len(FINE_SEC_EDGES) + 1
        gram = np.zeros((bands, k + 1, k + 1))
        gram[0, 1:k, 1:k] = 100.0 * np.eye(k - 1)
        rhs = np.zeros((bands, k + 1))
        rhs[0, 1:k] = rhs_nodes
        stats = np.zeros((bands, PROFILE_STATS))
        n = MIN_BAND_EVENTS
        stats[0, [PROFILE_EVENTS, PROFILE_HITS, PROFILE_SWR2, PROFILE_R2A]] = \
            [n, 4 * n, n, n * 100.0 ** 2]
        tilt = np.zeros((bands, k + 1, PROFILE_TILT))
        change, _ = learning.update(SimpleNamespace(profile_gram=gram, profile_rhs=rhs,
                                                    profile_stats=stats, profile_tilt=tilt),
                                    offsets_mode=False)
        return change, learning

    change, learning = one_pass([0.5, 0.5, 0.5, 5.0])      # steps 0.005 … 0.05 ns < 0.1 ns
    assert np.allclose(learning.errors[0, 1:], 0.1)
    assert np.allclose(learning.values[0, 1:], [0.005, 0.005, 0.005, 0.05])   # still taken
    assert change == 0.0                                    # but below the tolerance: converged
    change, _ = one_pass([0.5, 0.5, 0.5, 50.0])             # a step of 5 errors still moves
    assert change == pytest.approx(0.5)


def test_learned_weights_follow_the_spread_of_the_delays(grid):
    """With the front thickness (the first of k particles, each late by an
    exponential of mean τ(ρ) = 1 ns (1 + ρ/30 m)), the learned variance of
    the delays rises with ρ and falls with the particle count: at the node
    near 50 m the k = 1 class's variance is ≥ τ² + σ_t² ≈ 8 ns² less a
    third, and every class of k ≥ 2 less than half of it (σ_t² + (τ/k)²,
    plus the square of its mean's distance from P(ρ), which pools the
    classes: about τ/2; a class without hits there takes the node's pooled
    value); thousands of hits, so the estimates' errors are a few per cent."""
    from eascal.calib.profile import ProfileLearning, learning_selection
    from eascal.sources import as_source

    real = ShowerRealism(front="cone", core_margin_m=20.0)
    sim = simulate(grid, SimulationConfig(n_events=10_000, jitter_ns=1.0, seed=5,
                                          offset_spread_ns=3.0, realism=real))
    learning = ProfileLearning.start(grid)
    source, used = as_source(sim.hits), np.ones(grid.n_detectors, bool)
    for _ in range(3):
        stats = source.run_pass(grid, sim.true_offsets_ns, used, None,
                                learning_selection(LEARN_WEIGHTS, learning), "flat")
        learning.update(stats, offsets_mode=False)
    node = int(np.argmin(np.abs(learning.nodes - 50.0)))
    tau = 1.0 + learning.nodes[node] / 30.0
    variance = learning.variance
    assert variance[0, node] > (2 / 3) * (tau ** 2 + 1.0)
    assert np.all(variance[1:, node] < variance[0, node] / 2)
    assert variance[0, node] > variance[0, 1]


def test_learned_weights_cost_nothing_on_plane_fronts(grid):
    """Plane fronts: with learned weights the offsets stay at the floor (as
    test_plane_fronts_learn_a_flat_profile), and on the paper's Sec. 3.1
    scenario they cost at most 3/√(2N) of the floor beyond the plane fit."""
    sim = realistic(grid, "plane", seed=7)
    result = quiet_calibrate(sim.hits, grid, CalibrationConfig(selection=LEARN_WEIGHTS))
    assert rms_over_floor(result, sim.true_offsets_ns) < 1.3
    geometry = paper_geometry()
    sim = simulate(geometry, paper_config(n_events=50_000, seed=11))
    plain = quiet_calibrate(sim.hits, geometry, CalibrationConfig())
    learned = quiet_calibrate(sim.hits, geometry, CalibrationConfig(selection=LEARN_WEIGHTS))
    assert learned.converged
    assert rms_over_floor(learned, sim.true_offsets_ns) < \
        rms_over_floor(plain, sim.true_offsets_ns) + 3 / np.sqrt(2 * geometry.n_detectors)


def test_learned_weights_need_a_learned_profile():
    with pytest.raises(InputError, match="front_profile_weights='learned' needs"):
        EventSelection(front_profile_weights="learned")
    with pytest.raises(InputError, match="front_profile_weights must be one of unit, learned"):
        EventSelection(front_profile="learn", front_profile_weights="charge")
