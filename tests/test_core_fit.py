"""Curvature-aware reconstruction: the LDF core fit (EventSelection(core='ldf'))
and the fitted cone slope (EventSelection(fit_front_slope=True)).

Showers from eascal.sim.simulation.ShowerRealism (NKG hits, cone front, cores
spread 100 m beyond the array); the LDF fit uses the simulator's NKG form.
Seeds are fixed; every tolerance says where it comes from.
"""

import numpy as np
import pytest

from eascal import ArrayGeometry, InputError
from eascal.calib import calibrate, CalibrationConfig
from eascal.kernels import ldf, status
from eascal.reco.reconstruction import EventSelection, reconstruct
from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate

ALPHA = 0.05  # ns/m


@pytest.fixture(scope="module")
def grid():
    """10 × 10 detectors on 150 m × 150 m; cores up to 100 m beyond the edge."""
    return ArrayGeometry.square_grid(10, side=150.0)


@pytest.fixture(scope="module")
def thin_cone(grid):
    """Cone front without thickness, 1 ns jitter, no offsets, 5000 showers."""
    realism = ShowerRealism(front="cone", front_slope_ns_per_m=ALPHA, thickness_ns=0.0)
    return simulate(grid, SimulationConfig(n_events=5000, jitter_ns=1.0, offset_spread_ns=0.0,
                                           realism=realism, seed=3))


def outside_distance(sim, grid):
    """How far each core lies outside the grid's 150 m square (< 0: inside)."""
    return np.maximum(np.abs(sim.core_x - grid.x.mean()), np.abs(sim.core_y - grid.y.mean())) - 75.0


def test_selection_validation_and_defaults():
    sel = EventSelection()
    assert not sel.fit_front_slope and sel.ldf_age == 1.2 and sel.ldf_moliere_radius_m == 120.0
    for bad in (dict(fit_front_slope=True),                       # no starting slope
                dict(core="ldf"),                                 # no conical front
                dict(front_slope_ns_per_m=ALPHA, core="ldf", ldf_age=2.5),
                dict(front_slope_ns_per_m=ALPHA, core="ldf", ldf_moliere_radius_m=0.0),
                dict(front_slope_ns_per_m=ALPHA, core="ldf", ldf_iterations=0),
                dict(front_slope_ns_per_m=ALPHA, core="ldf", ldf_min_radius_m=0.01),
                dict(front_slope_ns_per_m=ALPHA, fit_front_slope="yes")):
        with pytest.raises(InputError):
            EventSelection(**bad)
    assert EventSelection(front_slope_ns_per_m=ALPHA).kernel_array().ldf_table.size == \
        ldf.LDF_TABLE_SIZE


def test_ldf_table_matches_the_nkg_shape():
    """The tabulated shape against the simulator's closed form, between the
    nodes too: linear interpolation with nodes Δr ≤ r/64 apart errs by
    ≈ (Δr)² f''/(8 f), at most 6.2e-4 measured on 20 011 radii from 5 m to
    20 km (4.8e-4 up to 1 km); bound 1e-3."""
    from eascal.kernels.simulate import nkg_mean_particles

    sel = EventSelection(front_slope_ns_per_m=ALPHA, core="ldf").kernel_array()
    table = sel.ldf_table
    r_min = sel.ldf_r_min
    for r in np.geomspace(r_min * 1.001, 2e4, 997):
        f, _ = ldf.nkg_shape(r, table, r_min)
        want = nkg_mean_particles(r, 1.0, 1.2, 1.0 / 120.0)
        assert abs(f / want - 1.0) < 1e-3, r
    assert ldf.nkg_shape(0.5 * r_min, table, r_min) == (table[0], 0.0)


def test_ldf_core_is_closer_to_the_truth_than_the_centroid(thin_cone, grid):
    """Median distance from the true core, by how far the core lies outside
    the array. Measured (seed 3, 5000 showers): inside 19.0 m (centroid)
    against 4.7 m (LDF); 0–25 m outside 56.3 against 25.7 m; 25–50 m outside
    87.9 against 63.7 m. Each bin has > 1000 events, so the medians are
    known to a few per cent: the bounds (ratio < 0.4, < 0.6, < 0.85) lie
    far from both."""
    sim = thin_cone
    out = outside_distance(sim, grid)
    err = {}
    for core in ("centroid", "ldf"):
        fits = reconstruct(sim.hits, grid, selection=EventSelection(front_slope_ns_per_m=ALPHA,
                                                                    core=core))
        assert fits.ok.mean() > 0.998 and fits.front_slope_ns_per_m is None
        err[core] = np.hypot(fits.core_x - sim.core_x, fits.core_y - sim.core_y)
        if core == "ldf":
            assert fits.core_size is not None
            inside = out < 0
            # The profiled size at the fitted core: median ratio to the truth
            # near 1 for cores inside (0.98 measured on 20 000 showers).
            assert 0.85 < np.nanmedian(fits.core_size[inside] / sim.size[inside]) < 1.15
        else:
            assert fits.core_size is None
    for (lo, hi), bound in (((-80, 0), 0.4), ((0, 25), 0.6), ((25, 50), 0.85)):
        sel = (out >= lo) & (out < hi)
        assert sel.sum() > 1000
        ratio = np.nanmedian(err["ldf"][sel]) / np.nanmedian(err["centroid"][sel])
        assert ratio < bound, (lo, hi, ratio)


def test_fitted_slope_recovers_the_simulated_slope(thin_cone, grid):
    """Mean fitted α against the simulated 0.05 ns/m, tolerance 4 × the
    observed spread/√N. Measured (seed 3): true cores, all 4994 fitted
    showers: 0.0497 ± 0.0024 (spread 0.168, heavy tails from the cores far
    outside, where ρ is nearly affine in the positions); LDF core, the 1597
    cores inside the array: 0.0510 ± 0.0006, the centroid there 0.0370 ±
    0.0005: the centroid's core error biases α by 26σ, the LDF's does not."""
    sim = thin_cone
    inside = outside_distance(sim, grid) < 0
    for core, subset in (("given", None), ("ldf", inside), ("centroid", inside)):
        sel = EventSelection(front_slope_ns_per_m=ALPHA, core=core, fit_front_slope=True)
        fits = reconstruct(sim.hits, grid, selection=sel,
                           cores=(sim.core_x, sim.core_y) if core == "given" else None)
        keep = fits.ok if subset is None else fits.ok & subset
        assert keep.sum() > (4900 if subset is None else 1500)
        a = fits.front_slope_ns_per_m[keep]
        mean, err = a.mean(), a.std() / np.sqrt(a.size)
        if core == "centroid":
            assert mean < ALPHA - 10 * err
        else:
            assert abs(mean - ALPHA) < 4 * err, (core, mean, err)
        assert np.isnan(fits.front_slope_ns_per_m[~fits.ok]).all()


def test_fitted_slope_statuses_and_exactness(grid):
    """Noiseless, thin cone with the true cores: the 4-parameter fit is exact
    (α to 1e-6 after 8 refits); 4 hits cannot fit 4 parameters with ndf ≥ 1:
    status too_few_hits (the plane fit of the same hits is fine)."""
    realism = ShowerRealism(front="cone", front_slope_ns_per_m=ALPHA, thickness_ns=0.0)
    sim = simulate(grid, SimulationConfig(n_events=300, jitter_ns=0.0, offset_spread_ns=0.0,
                                          realism=realism, seed=5))
    sel = EventSelection(front_slope_ns_per_m=0.03, core="given", fit_front_slope=True,
                         front_iterations=8)
    fits = reconstruct(sim.hits, grid, selection=sel, cores=(sim.core_x, sim.core_y),
                       residuals=True)
    ok = fits.ok
    assert ok.mean() > 0.98
    assert np.abs(fits.front_slope_ns_per_m[ok] - ALPHA).max() < 1e-6
    assert np.nanmax(np.abs(fits.residuals_ns)) < 1e-6
    # Keep the first 4 hits of every event: status too_few_hits.
    from eascal import Hits

    h = sim.hits
    keep = np.concatenate([np.arange(a, a + 4) for a in h.event_offsets[:-1]])
    four = Hits.from_rows(np.repeat(np.arange(h.n_events), 4), h.detector_index[keep],
                          h.time_ns[keep], n_detectors=grid.n_detectors)
    cores = (sim.core_x, sim.core_y)
    f4 = reconstruct(four, grid, selection=sel, cores=cores, residuals=True)
    plane = reconstruct(four, grid).status
    assert (plane == status.OK).sum() > 250
    assert (f4.status[plane == status.OK] == status.TOO_FEW_HITS).all()
    assert np.isnan(f4.residuals_ns).all()


def test_ldf_needs_charges(thin_cone, grid):
    from eascal import Hits

    h = thin_cone.hits
    bare = Hits(h.event_offsets, h.detector_index, h.time_ns, h.event_id)
    with pytest.raises(ValueError, match="charge"):
        reconstruct(bare, grid, selection=EventSelection(front_slope_ns_per_m=ALPHA, core="ldf"))


def test_ldf_and_fitted_slope_do_not_depend_on_the_number_of_threads(thin_cone, grid,
                                                                     one_thread):
    sel = EventSelection(front_slope_ns_per_m=ALPHA, core="ldf", fit_front_slope=True,
                         reject_sigma=3.0)
    many = reconstruct(thin_cone.hits, grid, selection=sel, residuals=True)
    with one_thread:
        single = reconstruct(thin_cone.hits, grid, selection=sel, residuals=True)
    for name in ("status", "l", "m", "chi2", "residuals_ns", "front_slope_ns_per_m", "core_x",
                 "core_y", "core_size"):
        assert getattr(many, name).tobytes() == getattr(single, name).tobytes(), name


def _calibrate_rms(sim, grid, sel):
    res = calibrate(sim.hits, grid, CalibrationConfig(selection=sel))
    assert res.converged and res.ok.all()
    d = sim.true_offsets_ns - res.offsets_ns
    d -= d.mean()
    rad = np.hypot(grid.x - grid.x.mean(), grid.y - grid.y.mean())
    return np.sqrt(np.mean(d ** 2)), res.floor_ns, np.polyfit(rad, -d, 1)[0]


def test_ldf_core_removes_the_centroid_bias_of_the_calibration(grid):
    """Thin cone (no thickness: the cone is then the exact front), 1 ns
    jitter, 3 ns offsets, 60 000 showers, fixed α = 0.05 ns/m.

    Measured (seed 7), RMS(true − found) / floor (floor 0.28 ns) and the
    radial slope of found − true: plane 0.60 ns = 2.16 floors, +0.025 ns/m;
    centroid core 0.52 ns = 1.87 floors, −0.0205 ns/m (the centroid, pulled
    into the array, misplaces the cores outside it); LDF core 0.14 ns = 0.52
    floors, −0.0034 ns/m.
    Statistics: an RMS of 100 floor-sized errors scatters by ≈ 1/√200 ≈ 7 %
    of the floor; the slope of 100 detectors with errors ≈ the floor over
    radii spread by ≈ 26 m is known to ≈ 0.28/(26 √100) ≈ 0.0011 ns/m. The
    slope bounds (centroid < −0.012, |LDF| < 0.008) are ≥ 4σ from the
    measured values on either side; the RMS bounds (plane and centroid
    > 1.5 floors, LDF < 1.0) ≥ 4σ for the plane and the LDF, 2.8σ for
    the centroid (whose bias its slope shows at 18σ).
    """
    realism = ShowerRealism(front="cone", front_slope_ns_per_m=ALPHA, thickness_ns=0.0)
    sim = simulate(grid, SimulationConfig(n_events=60_000, jitter_ns=1.0, realism=realism,
                                          seed=7))
    rms_p, floor_p, _ = _calibrate_rms(sim, grid, EventSelection())
    rms_c, floor_c, slope_c = _calibrate_rms(sim, grid, EventSelection(front_slope_ns_per_m=ALPHA))
    rms_l, floor_l, slope_l = _calibrate_rms(sim, grid, EventSelection(front_slope_ns_per_m=ALPHA,
                                                                       core="ldf"))
    assert rms_p > 1.5 * floor_p
    assert rms_c > 1.5 * floor_c and slope_c < -0.012
    assert rms_l < 1.0 * floor_l and abs(slope_l) < 0.008


def test_modelled_front_calibrates_realistic_showers_to_the_floor(grid):
    """ShowerRealism() defaults (cone 0.05 ns/m, and a thickness τ(r) = 1 ns
    (1 + r/30 m): the first of k particles lags by τ(ρ)/k), 1 ns jitter,
    3 ns offsets, 60 000 showers.

    Measured (seed 7), RMS(true − found) / floor (floor 0.28 ns): plane
    0.98 ns = 3.52 floors; cone with the LDF core 0.36 ns = 1.28 floors (the
    thickness lag, radial slope +0.016 ns/m, left to the offsets); the same
    with the thickness correction τ(ρ)/k (front_thickness_ns) 0.13 ns = 0.47
    floors. (The centroid core's error happens to offset the thickness lag:
    0.91 floors without the correction, 2.57 with it.) Bounds from the ≈ 7 %
    χ scatter of an RMS over 100 detectors: plane > 2.5 floors, modelled
    front < 1.0 floor and below 0.6 times the LDF core alone (≥ 4σ each)."""
    sim = simulate(grid, SimulationConfig(n_events=60_000, jitter_ns=1.0,
                                          realism=ShowerRealism(), seed=7))
    rms_p, floor_p, _ = _calibrate_rms(sim, grid, EventSelection())
    rms_l, floor_l, _ = _calibrate_rms(sim, grid, EventSelection(front_slope_ns_per_m=ALPHA,
                                                                 core="ldf"))
    rms_t, floor_t, slope_t = _calibrate_rms(sim, grid, EventSelection(
        front_slope_ns_per_m=ALPHA, core="ldf", front_thickness_ns=1.0))
    assert rms_p > 2.5 * floor_p
    assert rms_t < 1.0 * floor_t and rms_t < 0.6 * rms_l
    assert abs(slope_t) < 0.008


def test_thickness_correction_needs_a_cone_and_charges(grid):
    with pytest.raises(InputError, match="conical front"):
        EventSelection(front_thickness_ns=1.0)
    with pytest.raises(InputError, match="fit_front_slope"):
        EventSelection(front_slope_ns_per_m=ALPHA, fit_front_slope=True, front_thickness_ns=1.0)
    with pytest.raises(InputError, match="> 0"):
        EventSelection(front_slope_ns_per_m=ALPHA, front_thickness_ns=-1.0)
    sim = simulate(grid, SimulationConfig(n_events=200, seed=1))   # plane showers: no charges
    with pytest.raises(ValueError, match="charge"):
        reconstruct(sim.hits, grid, selection=EventSelection(front_slope_ns_per_m=ALPHA,
                                                             front_thickness_ns=1.0))
