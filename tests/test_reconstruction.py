import numpy as np
import pytest

from eascal import C_M_PER_NS, ArrayGeometry, Hits
from eascal import reference
from eascal.frame import astronomical_azimuth, direction_cosines
from eascal.reco.reconstruction import STATUS_NAMES, EventSelection, reconstruct
from eascal.sim.simulation import SimulationConfig, simulate


@pytest.mark.parametrize("geometry_name", ["paper_geometry", "tilted_geometry"])
def test_noiseless_showers_reconstruct_to_the_truth(request, geometry_name):
    g = request.getfixturevalue(geometry_name)
    sim = simulate(g, SimulationConfig(n_events=20_000, jitter_ns=0.0, hit_probability=0.4,
                                       seed=21))
    fit = reconstruct(sim.hits, g, sim.true_offsets_ns, residuals=True)
    ok = fit.ok
    # Events with < 3 hits or collinear hits are flagged, not fitted (P = 0.4).
    assert fit.status_counts()["unphysical"] == 0
    assert ok.mean() > 0.99
    for got, want in ((fit.l, sim.l), (fit.m, sim.m), (fit.n, sim.n), (fit.t0_ns, sim.t0_ns)):
        np.testing.assert_allclose(got[ok], want[ok], rtol=0, atol=1e-9)
    assert np.nanmax(np.abs(fit.residuals_ns)) < 1e-9


def test_azimuth_convention_on_a_shower_from_the_north_east():
    # A shower from zenith 30°, azimuth 45° (North-East, counter-clockwise from
    # East): the front reaches the North-East corner first. Times written by
    # hand from docs/conventions.md §1 for three detectors.
    g = ArrayGeometry([1, 2, 3], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0])
    s = np.sin(np.radians(30.0)) / np.sqrt(2.0)   # l = m = sin30° cos45°
    t = np.array([0.0, -10.0 * s, -10.0 * s]) / C_M_PER_NS
    hits = Hits.from_rows([0, 0, 0], [0, 1, 2], t, n_detectors=3)
    fit = reconstruct(hits, g)
    assert np.degrees(fit.theta[0]) == pytest.approx(30.0, abs=1e-9)
    assert np.degrees(fit.phi[0]) == pytest.approx(45.0, abs=1e-9)
    assert np.degrees(astronomical_azimuth(fit.phi[0])) == pytest.approx(45.0, abs=1e-9)
    # From the West (φ = 180°): the West detector (x < 0) is hit first.
    g2 = ArrayGeometry([1, 2, 3], [-10.0, 10.0, 0.0], [0.0, 0.0, 10.0])
    l, m, n = direction_cosines(np.radians(20.0), np.pi)
    t2 = -(l * g2.x + m * g2.y) / C_M_PER_NS
    assert t2[0] < t2[1]
    fit2 = reconstruct(Hits.from_rows([0] * 3, [0, 1, 2], t2, n_detectors=3), g2)
    assert np.degrees(fit2.phi[0]) == pytest.approx(180.0, abs=1e-9)


@pytest.mark.parametrize("geometry_name", ["paper_geometry", "tilted_geometry"])
def test_kernel_agrees_with_the_numpy_reference(request, geometry_name):
    # The reference iterates n ← √(1 − l² − m²); the kernel solves the fixed
    # point in closed form. Agreement to 1e-9 (the requirement).
    g = request.getfixturevalue(geometry_name)
    sim = simulate(g, SimulationConfig(n_events=5000, jitter_ns=2.0, hit_probability=0.3,
                                       seed=22))
    h = sim.hits
    rng = np.random.default_rng(5)
    weights = rng.uniform(0.5, 3.0, h.n_hits)
    used = rng.random(g.n_detectors) > 0.1
    offsets = rng.normal(0, 1, g.n_detectors)
    fit = reconstruct(h, g, offsets, weights=weights, used=used, residuals=True)
    ref = reference.fit_events(h.event_offsets, h.detector_index, h.time_ns, g.x, g.y, g.z,
                               offsets, weights, used)
    np.testing.assert_array_equal(fit.status, ref["status"])
    np.testing.assert_array_equal(fit.n_hits, ref["n_used"])
    ok = fit.ok
    for name, got in (("l", fit.l), ("m", fit.m), ("n", fit.n), ("t0", fit.t0_ns)):
        np.testing.assert_allclose(got[ok], ref[name][ok], rtol=0, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(fit.chi2[ok], ref["chi2"][ok], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(fit.residuals_ns, ref["residuals"], rtol=0, atol=1e-9)


def test_events_that_cannot_be_fitted_are_flagged():
    g = ArrayGeometry([0, 1, 2, 3], [0.0, 10.0, 20.0, 0.0], [0.0, 0.0, 0.0, 10.0])
    rows = ([0, 0,            # 2 hits
             1, 1, 1,         # three detectors on the line y = 0
             2, 2, 2,         # a front faster than light: l² + m² > 1
             3, 3, 3],        # fine
            [0, 1, 0, 1, 2, 0, 1, 3, 0, 1, 3],
            [0.0, 0.0, 0.0, 1.0, 2.0, 0.0, -100.0, -100.0, 0.0, -10.0, 0.0])
    hits = Hits.from_rows(*rows, n_detectors=4)
    fit = reconstruct(hits, g)
    assert [STATUS_NAMES[s] for s in fit.status] == ["too_few_hits", "collinear",
                                                     "unphysical", "ok"]
    assert np.isnan(fit.l[:3]).all() and np.isfinite(fit.l[3])
    # Fourth event: t_1 − t_0 = −10 ns over 10 m East → l = 10·c/10 = c·1 ns/m.
    assert fit.l[3] == pytest.approx(C_M_PER_NS * 1.0, abs=1e-12)


def test_unused_detectors_are_left_out(paper_geometry):
    g = paper_geometry
    sim = simulate(g, SimulationConfig(n_events=200, jitter_ns=0.0, seed=23))
    bad = sim.true_offsets_ns.copy()
    bad[:10] += 1000.0  # a wrong offset on detectors we then leave out
    used = np.ones(g.n_detectors, bool)
    used[:10] = False
    fit = reconstruct(sim.hits, g, bad, used=used)
    np.testing.assert_allclose(fit.l, sim.l, atol=1e-9)
    assert np.all(fit.n_hits == 90)
    nan_offsets = sim.true_offsets_ns.copy()
    nan_offsets[:10] = np.nan  # NaN offsets mean "not calibrated": also left out
    np.testing.assert_array_equal(reconstruct(sim.hits, g, nan_offsets).n_hits, fit.n_hits)


def test_results_do_not_depend_on_the_number_of_threads(paper_geometry, one_thread):
    sim = simulate(paper_geometry, SimulationConfig(n_events=20_000, jitter_ns=1.0,
                                                    hit_probability=0.5, seed=24))
    many = reconstruct(sim.hits, paper_geometry, residuals=True)
    with one_thread:
        single = reconstruct(sim.hits, paper_geometry, residuals=True)
    for a, b in ((many.l, single.l), (many.chi2, single.chi2),
                 (many.residuals_ns, single.residuals_ns)):
        np.testing.assert_array_equal(a, b)


def _with_late_hits(sim, fraction, seed):
    """A copy of the hits where a random ``fraction`` arrive 20-200 ns late
    (late particles, noise): the outliers a robust fit must reject."""
    h = sim.hits
    rng = np.random.default_rng(seed)
    late = rng.random(h.n_hits) < fraction
    t = h.time_ns + np.where(late, rng.uniform(20.0, 200.0, h.n_hits), 0.0)
    return Hits(h.event_offsets, h.detector_index, t, h.event_id), late


def test_robust_fit_rejects_a_late_hit_and_refits_without_it(paper_geometry):
    g = paper_geometry
    sim = simulate(g, SimulationConfig(n_events=300, jitter_ns=0.5, seed=25))
    h = sim.hits
    t = h.time_ns.copy()
    t[h.event_offsets[:-1] + 17] += 50.0  # detector 17 late by 50 ns in every event
    late = Hits(h.event_offsets, h.detector_index, t, h.event_id)
    # k = 5: with the outlier the event RMS is ~5 ns, so it goes in round 1;
    # after it, a good hit beyond 5 × 0.5 ns has probability 6e-7.
    robust = reconstruct(late, g, sim.true_offsets_ns, residuals=True,
                         selection=EventSelection(reject_sigma=5.0))
    assert np.all(robust.n_rejected == 1)
    assert np.isnan(robust.residuals_ns[h.event_offsets[:-1] + 17]).all()
    # The same as a fit that never saw detector 17.
    used = np.ones(g.n_detectors, bool)
    used[17] = False
    without = reconstruct(sim.hits, g, sim.true_offsets_ns, used=used)
    np.testing.assert_allclose(robust.l, without.l, atol=1e-12)
    np.testing.assert_allclose(robust.t0_ns, without.t0_ns, atol=1e-9)


def test_robust_fit_recovers_the_resolution_with_late_hits(paper_geometry):
    g = paper_geometry
    sim = simulate(g, SimulationConfig(n_events=5000, jitter_ns=1.0, seed=26))
    hits, late = _with_late_hits(sim, 0.02, seed=1)
    plain = reconstruct(hits, g, sim.true_offsets_ns)
    robust = reconstruct(hits, g, sim.true_offsets_ns, selection=EventSelection(reject_sigma=3.0))
    clean = reconstruct(sim.hits, g, sim.true_offsets_ns)
    err = lambda f: np.sqrt(np.mean((f.l - sim.l) ** 2))  # noqa: E731
    # Late hits spoil the plain fit; the robust one is within 10 % of the
    # fit of the clean data (it also drops ~0.3 % good hits at 3σ).
    assert err(plain) > 3 * err(clean)
    assert err(robust) < 1.1 * err(clean)
    # Nearly every late hit is rejected: 20 ns is ≥ 20 σ of the 1 ns jitter.
    assert robust.n_rejected.sum() >= 0.98 * late.sum()


def test_event_cuts(paper_geometry):
    g = paper_geometry
    sim = simulate(g, SimulationConfig(n_events=20_000, jitter_ns=1.0, hit_probability=0.1,
                                       seed=27))
    sel = EventSelection(min_event_hits=8, zenith_max_deg=45.0, max_chi2_ndf=3.0,
                         time_resolution_ns=1.0)
    fit = reconstruct(sim.hits, g, sim.true_offsets_ns, selection=sel)
    names = np.asarray(STATUS_NAMES)[fit.status]
    counts = np.diff(sim.hits.event_offsets)
    # Fewer than 8 hits: cut, unless the fit failed first (collinear hits, or
    # no physical direction from 3-7 jittered times).
    assert np.all(np.isin(names[(counts >= 3) & (counts < 8)],
                          ["cut_hits", "collinear", "unphysical"]))
    assert (names[(counts >= 3) & (counts < 8)] == "cut_hits").mean() > 0.9
    zen = np.degrees(fit.theta)
    assert np.all(zen[names == "ok"] <= 45.0)
    assert np.all(zen[names == "cut_zenith"] > 45.0)
    # χ²/ndf of Gaussian 1 ns jitter: > 3 is rare (p < 1e-3 for ndf ≥ 5): a
    # handful, never more than 1 % of the events.
    assert 0 < (names == "cut_chi2").sum() < 0.01 * fit.status.size
    with pytest.raises(Exception, match="zenith range"):
        EventSelection(zenith_min_deg=50, zenith_max_deg=40)
