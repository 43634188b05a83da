"""Conical-front reconstruction (EventSelection.front_slope_ns_per_m).

The simulated cone is t_j = t0 − u·r_j/c + α ρ_j + Δ_j with ρ_j the distance
from the shower axis in the shower plane (eascal.sim.simulation.ShowerRealism);
the fit models exactly that. Seeds are fixed; the tolerances are stated at
each test with what was measured.
"""

import numpy as np
import pytest

from eascal import ArrayGeometry, InputError
from eascal.calib import calibrate, CalibrationConfig
from eascal.reco.reconstruction import EventSelection, reconstruct
from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate

ALPHA = 0.05  # ns/m


@pytest.fixture(scope="module")
def grid():
    """10 × 10 detectors on 150 m × 150 m (16.7 m spacing)."""
    return ArrayGeometry.square_grid(10, side=150.0)


@pytest.fixture(scope="module")
def noiseless_cone(grid):
    """Cone front, no thickness, no noise, no jitter, no offsets."""
    realism = ShowerRealism(front="cone", front_slope_ns_per_m=ALPHA, thickness_ns=0.0,
                            noise_rate_hz=0.0)
    return simulate(grid, SimulationConfig(n_events=2000, jitter_ns=0.0, offset_spread_ns=0.0,
                                           realism=realism, seed=3))


def direction_error(fits, sim):
    """|u_fit − u_true| (rad, small angles) of every event."""
    return np.sqrt((fits.l - sim.l) ** 2 + (fits.m - sim.m) ** 2 + (fits.n - sim.n) ** 2)


def test_selection_fields_and_validation():
    sel = EventSelection()
    assert sel.front_slope_ns_per_m is None and sel.core == "centroid"
    assert sel.front_iterations == 3
    for bad in (dict(front_slope_ns_per_m=-0.1), dict(front_slope_ns_per_m=np.nan),
                dict(core="truth"), dict(front_iterations=0)):
        with pytest.raises(InputError):
            EventSelection(**bad)


def test_zero_slope_is_the_plane_fit(noiseless_cone, grid):
    """α = 0 and None take the plane path: the same bits."""
    h = noiseless_cone.hits
    a = reconstruct(h, grid, residuals=True)
    b = reconstruct(h, grid, residuals=True, selection=EventSelection(front_slope_ns_per_m=0.0))
    for name in ("status", "l", "m", "n", "t0_ns", "chi2", "residuals_ns"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()


def test_given_core_recovers_the_direction_exactly(noiseless_cone, grid):
    """With the true α and the true core the model is exact: the iteration
    converges geometrically (measured max error 8e-7 after 3 refits, 4e-14
    after 8), to rounding: direction to 1e-9, residuals and χ² to zero."""
    sim = noiseless_cone
    sel = EventSelection(front_slope_ns_per_m=ALPHA, core="given", front_iterations=8)
    fits = reconstruct(sim.hits, grid, selection=sel, cores=(sim.core_x, sim.core_y),
                       residuals=True)
    assert fits.ok.all()
    assert direction_error(fits, sim).max() < 1e-9
    assert np.nanmax(np.abs(fits.residuals_ns)) < 1e-9   # corrected times in the residuals
    assert fits.chi2.max() < 1e-15
    plane = reconstruct(sim.hits, grid)
    assert np.median(direction_error(plane, sim)) > 5e-3  # what the cone costs a plane fit
    # The default 3 refits: median 1.5e-9, max 8e-7 measured.
    sel3 = EventSelection(front_slope_ns_per_m=ALPHA, core="given")
    err3 = direction_error(reconstruct(sim.hits, grid, selection=sel3,
                                       cores=(sim.core_x, sim.core_y)), sim)
    assert np.median(err3) < 1e-8 and err3.max() < 1e-5


def test_given_core_needs_cores(noiseless_cone, grid):
    h = noiseless_cone.hits
    with pytest.raises(ValueError):
        reconstruct(h, grid, selection=EventSelection(front_slope_ns_per_m=ALPHA, core="given"))
    with pytest.raises(ValueError):
        reconstruct(h, grid, selection=EventSelection(front_slope_ns_per_m=ALPHA),
                    cores=(noiseless_cone.core_x, noiseless_cone.core_y))


def test_centroid_core_direction_error(noiseless_cone, grid):
    """The charge-weighted centroid is a biased core, the more so for cores
    off the array. For the 639 cores inside the array (|x|, |y| < 75 m)
    measured: RMS direction error 5.0e-3 rad with the cone against 1.13e-2
    for the plane (inner 100 m × 100 m: 3.7e-3 against 8.3e-3); all
    events: 1.0e-2 against 1.4e-2. Asserted with margin on the inside."""
    sim = noiseless_cone
    cone = reconstruct(sim.hits, grid, selection=EventSelection(front_slope_ns_per_m=ALPHA))
    plane = reconstruct(sim.hits, grid)
    inside = (np.abs(sim.core_x) < 75) & (np.abs(sim.core_y) < 75)
    assert inside.sum() > 500 and cone.ok.all()
    rms_cone = np.sqrt(np.mean(direction_error(cone, sim)[inside] ** 2))
    rms_plane = np.sqrt(np.mean(direction_error(plane, sim)[inside] ** 2))
    assert rms_cone < 7e-3
    assert rms_cone < 0.6 * rms_plane


def test_calibration_curvature_bias(grid):
    """ShowerRealism() defaults (cone α = 0.05 ns/m, 1 ns thickness), 1 ns
    jitter, 3 ns offsets, 1e5 triggered showers (16 hits each on average).

    Measured (seed 7), offsets gauged to a zero mean, floor = RMS of σ_j:
    plane fit RMS(true − found) = 1.00 ns against a floor of 0.22 ns, a
    radial pattern from +1.4 ns (r < 30 m) to −2.1 ns (r > 90 m); cone fit
    0.33 ns (floor 0.22 ns), radial means within ±0.12 ns. The excess left
    is what the cone does not model (the thickness, a radial delay too, and
    the centroid's core error).

    Statistics: the radial bin means average ≥ 16 detectors, each known to
    the floor, so to ≈ 0.22/√16 ≈ 0.06 ns: the plane's 3 ns centre-to-corner
    step is ~50σ, the 1 ns bound on it and the 0.5 ns bound on the cone's
    are many σ from both measurements. The RMS of 100 errors of the floor
    alone scatters by ≈ 1/√200 ≈ 7 %: 3 × floor (plane) and 2 × floor
    (cone) are ≥ 7σ from pure noise and from the measured values.
    """
    sim = simulate(grid, SimulationConfig(n_events=100_000, jitter_ns=1.0,
                                          realism=ShowerRealism(), seed=7))
    rad = np.hypot(grid.x - grid.x.mean(), grid.y - grid.y.mean())
    centre, corner = rad < 50, rad > 90
    out = {}
    for name, sel in (("plane", EventSelection()),
                      ("cone", EventSelection(front_slope_ns_per_m=ALPHA))):
        res = calibrate(sim.hits, grid, CalibrationConfig(selection=sel))
        assert res.converged
        d = sim.true_offsets_ns - res.offsets_ns
        assert np.isfinite(d).all()
        d -= d.mean()
        floor = np.sqrt(np.mean(res.sigma_ns ** 2))
        out[name] = (np.sqrt(np.mean(d ** 2)), floor, d[centre].mean() - d[corner].mean())
    rms, floor, step = out["plane"]
    assert rms > 3 * floor and step > 1.0
    rms_c, floor_c, step_c = out["cone"]
    assert rms_c < 2 * floor_c and abs(step_c) < 0.5
    assert rms_c < 0.5 * rms
