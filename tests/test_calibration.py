"""Calibration against the truth of seeded simulations of the paper's array.

How the tests can tell "at the floor" from "close": the CP step makes the mean
reconstructed cosines equal (L, M), so a calibration at the floor errs by
exactly the plane −(ε_l x + ε_m y)/c with ε = (sample mean of the true l, m)
− (L, M), plus the residual-step noise (docs/conventions.md §4). Both are known in a
simulation: we remove that plane and compare what is left with the residual
term of the floor, and compare the RMS with the whole floor.
"""

import numpy as np
import pytest

from eascal import C_M_PER_NS, ArrayGeometry, Hits, InputError
from eascal import reference
from eascal.calib import calibrate, CalibrationConfig
from eascal.errors import ConvergenceWarning, IllConditionedWarning
from eascal.reco.passes import calibration_pass
from eascal.physics.harmonics import azimuthal_harmonics
from eascal.reco.reconstruction import EventSelection
from eascal.sim.scenarios import paper_config
from eascal.sim.simulation import SimulationConfig, simulate

PREMODULATION = ((1, 0.05, 0.3), (2, 0.02, 1.2))  # Sec. 3.2
N_EVENTS = 200_000  # the paper's 10⁶ scaled down: floor 0.018·√5 = 0.040 ns


def errors_against_truth(sim, result):
    """(RMS of true − found, RMS of what is left after the sample-mean plane)."""
    g, ok = sim.geometry, result.ok
    d = result.offsets_ns[ok] - sim.true_offsets_ns[ok]
    d -= d.mean()
    sel = result.ok_after
    eps_l = sim.l[sel].mean() - result.premodulation["L"]
    eps_m = sim.m[sel].mean() - result.premodulation["M"]
    xc, yc = g.x[ok] - g.x[ok].mean(), g.y[ok] - g.y[ok].mean()
    plane = -(eps_l * xc + eps_m * yc) / C_M_PER_NS
    rest = d - (plane - plane.mean())
    return np.sqrt(np.mean(d ** 2)), np.sqrt(np.mean(rest ** 2))


@pytest.fixture(scope="module")
def uniform_sim(paper_geometry):
    return simulate(paper_geometry, SimulationConfig(n_events=N_EVENTS, jitter_ns=1.0, seed=31))


@pytest.fixture(scope="module")
def premodulated_sim(paper_geometry):
    return simulate(paper_geometry, SimulationConfig(n_events=500_000, jitter_ns=1.0,
                                                     harmonics=PREMODULATION, seed=32))


def assert_at_floor(sim, result, rest_factor):
    rms, rest = errors_against_truth(sim, result)
    terms = result.floor_terms_ns()
    # CP-dominated: RMS²/floor² ~ χ²₂/2, P(RMS > 3.7 floor) = exp(−3.7²) ≈ 1e-6.
    assert rms < 3.7 * result.floor_ns
    # What is left is the residual-step noise, at the residual term of the
    # floor; with 100 detectors its RMS is known to ±7 % (χ²₁₀₀), and
    # `rest_factor` allows for the approximation of docs/conventions.md §4 (see below).
    assert 0.7 * terms["residual"] < rest < rest_factor * terms["residual"]
    assert result.converged


def test_paper_scenario_reaches_the_floor(uniform_sim, paper_geometry):
    r = calibrate(uniform_sim.hits, paper_geometry, CalibrationConfig(tolerance_ns=1e-4))
    # Every unit in every event: the residual step is exact in one pass, the
    # second confirms (docs/conventions.md §3).
    assert r.passes == 2
    # docs/conventions.md §4: σ_a = std(l')/√N with std(l) = 1/3 for cos⁶θ, RMS of
    # √(x² + y²) = √264 m on the 4 m grid → floor = 0.0181 ns·√(10⁶/N).
    assert r.floor_terms_ns()["cp"] == pytest.approx(0.0181 * np.sqrt(1e6 / N_EVENTS), rel=0.02)
    assert_at_floor(uniform_sim, r, rest_factor=1.3)
    # After calibration the azimuth is flat: Rayleigh probability not small.
    assert r.harmonics_after[0].rayleigh_probability > 1e-4
    # Before, it is the CP modulation of Eq. 7: A1 + iB1 = sinθ0⟨1/sinθ⟩ e^{iφ0}
    # (φ_1 = −φ0, docs/conventions.md §2), with the true CP of the uncalibrated data.
    sel = r.ok_before
    a = np.mean(r.l_before[sel] - uniform_sim.l[sel])
    b = np.mean(r.m_before[sel] - uniform_sim.m[sel])
    g1 = np.hypot(a, b) * np.mean(1 / np.sin(uniform_sim.theta[sel]))
    h1 = r.harmonics_before[0]
    sigma = np.sqrt(2 / sel.sum())
    assert abs(h1.A - g1 * np.cos(np.arctan2(b, a))) < 4 * sigma
    assert abs(h1.B - g1 * np.sin(np.arctan2(b, a))) < 4 * sigma


def test_partial_hits_with_jitter_reach_the_floor(paper_geometry, tilted_geometry):
    for g in (paper_geometry, tilted_geometry):
        sim = simulate(g, SimulationConfig(n_events=N_EVENTS, jitter_ns=1.0, hit_probability=0.3,
                                           seed=33))
        r = calibrate(sim.hits, g, CalibrationConfig(tolerance_ns=1e-4))
        assert 3 <= r.passes < 20
        # With P = 0.3 each event fits ~30 hits, so each residual is shared
        # with the other detectors of its events; the residual term accounts
        # for it (docs/method.md §6, to ~1 % on the tilted grid too), and one
        # run's RMS of 100 detectors scatters by ±7 %.
        assert_at_floor(sim, r, rest_factor=1.3)


def test_premodulation_auto_recovers_and_none_fails(premodulated_sim, paper_geometry):
    sim = premodulated_sim
    auto = calibrate(sim.hits, paper_geometry, CalibrationConfig(premodulation="auto",
                                                                 tolerance_ns=1e-4))
    assert_at_floor(sim, auto, rest_factor=1.3)
    # The inferred (L, M) against the sample's true mean cosines: pull < 4.
    pm = auto.premodulation
    sel = auto.ok_after
    assert abs(pm["L"] - sim.l[sel].mean()) < 4 * pm["sigma_L"]
    assert abs(pm["M"] - sim.m[sel].mean()) < 4 * pm["sigma_M"]
    # The CP error is that of (L, M): a = ⟨l'⟩ − L errs by ⟨l⟩ − L.
    cp = auto.characteristic_plane
    assert (cp["sigma_a"], cp["sigma_b"]) == (pm["sigma_L"], pm["sigma_M"])
    # g1, φ1 inferred against the injected 0.05, 0.3 (Eq. 9 inverted).
    assert abs(pm["g1"] - 0.05) < 4 * 2 * np.hypot(pm["sigma_L"], pm["sigma_M"]) / pm["mean_sin_theta"]

    none = calibrate(sim.hits, paper_geometry, CalibrationConfig(premodulation="none",
                                                                 tolerance_ns=1e-4))
    rms_none, _ = errors_against_truth(sim, none)
    # The CP step removes ⟨l⟩, ⟨m⟩ = ½ g1 (cosφ1, −sinφ1) ⟨sinθ⟩ (Eq. 9), a bias
    # of 0.0107 in direction cosine → RMS 0.0107·√132 m / c = 0.41 ns.
    expected_bias = 0.5 * 0.05 * (35 * np.pi / 256) * np.sqrt(132.0) / C_M_PER_NS
    assert rms_none == pytest.approx(expected_bias, abs=4 * none.floor_ns)
    assert rms_none > 5 * auto.floor_ns


def test_first_harmonic_after_the_cp_step_follows_eq10(premodulated_sim, paper_geometry):
    sim = premodulated_sim
    r = calibrate(sim.hits, paper_geometry, CalibrationConfig(premodulation="auto",
                                                              tolerance_ns=1e-4))
    h1_after_cp = r.harmonics_after_cp_step[0]
    h1_true, h2_true, _ = azimuthal_harmonics(sim.phi)
    # Eq. 10-11 with the sample's own ⟨sinθ⟩, ⟨1/sinθ⟩ (true zenith).
    s = np.sin(sim.theta)
    k = 1 - 0.5 * s.mean() * (1 / s).mean()
    assert k == pytest.approx(0.262, abs=0.01)  # docs/conventions.md §2 for cos⁶θ
    # Measured and predicted g1' share the events: their difference is the
    # fluctuation of the CP shift, ~ std(l)/√N · ⟨1/sinθ⟩ ≈ 0.0016 here;
    # tolerance 4 √(2/N) = 0.008 also covers the higher orders of Eq. 5.
    sigma = np.sqrt(2 / sim.hits.n_events)
    assert abs(h1_after_cp.amplitude - k * h1_true.amplitude) < 4 * sigma
    assert abs(h1_after_cp.phase - h1_true.phase) < 4 * sigma / h1_after_cp.amplitude
    # The second harmonic is untouched by the CP step (Sec. 3.2).
    h2_after_cp = r.harmonics_after_cp_step[1]
    assert abs(h2_after_cp.amplitude - h2_true.amplitude) < 4 * sigma


def test_given_premodulation_equals_auto(premodulated_sim, paper_geometry):
    sim = premodulated_sim
    auto = calibrate(sim.hits, paper_geometry, CalibrationConfig(premodulation="auto",
                                                                 tolerance_ns=1e-5))
    given = calibrate(sim.hits, paper_geometry, CalibrationConfig(
        premodulation=(auto.premodulation["L"], auto.premodulation["M"]), tolerance_ns=1e-5))
    # Same fixed point, both stopped within the tolerance (1e-5 ns).
    np.testing.assert_allclose(given.offsets_ns, auto.offsets_ns, atol=1e-4)


def test_reference_detector_gauge(uniform_sim, paper_geometry):
    mean_gauge = calibrate(uniform_sim.hits, paper_geometry, CalibrationConfig(tolerance_ns=1e-5))
    ref = calibrate(uniform_sim.hits, paper_geometry,
                    CalibrationConfig(tolerance_ns=1e-5, reference_detector=42))
    assert ref.offsets_ns[42] == 0.0 and ref.sigma_ns[42] == 0.0
    # The gauge only shifts all offsets by one constant.
    np.testing.assert_allclose(ref.offsets_ns - mean_gauge.offsets_ns,
                               -mean_gauge.offsets_ns[42], atol=1e-4)
    with pytest.raises(InputError, match="reference detector 1000"):
        calibrate(uniform_sim.hits, paper_geometry, CalibrationConfig(reference_detector=1000))


def test_detectors_with_too_few_hits_get_no_offset(paper_geometry):
    g = paper_geometry
    prob = np.full(g.n_detectors, 0.5)
    prob[7] = 0.0        # dead
    prob[8] = 2e-4       # ~8 hits in 40 000 events < min_hits = 100
    sim = simulate(g, SimulationConfig(n_events=40_000, jitter_ns=1.0, seed=34),
                   hit_probability=prob)
    r = calibrate(sim.hits, g, CalibrationConfig(tolerance_ns=1e-4))
    assert r.status[7] == "no_hits" and r.status[8] == "too_few_hits"
    assert np.isnan(r.offsets_ns[[7, 8]]).all() and np.isnan(r.sigma_ns[[7, 8]]).all()
    assert (r.status == "ok").sum() == 98
    assert_at_floor(sim, r, rest_factor=1.5)
    assert r.summary()["detector_counts"] == {"ok": 98, "no_hits": 1, "too_few_hits": 1,
                                              "high_rate": 0, "wide_residuals": 0}
    assert [(h["detector_id"], h["reason"]) for h in r.health] == [(7, "no_hits"),
                                                                   (8, "too_few_hits")]


def test_results_do_not_depend_on_the_number_of_threads(paper_geometry, one_thread):
    sim = simulate(paper_geometry, SimulationConfig(n_events=50_000, jitter_ns=1.0,
                                                    hit_probability=0.4, seed=35,
                                                    harmonics=PREMODULATION))
    cfg = CalibrationConfig(premodulation="auto", tolerance_ns=1e-4)
    many = calibrate(sim.hits, paper_geometry, cfg)
    with one_thread:
        single = calibrate(sim.hits, paper_geometry, cfg)
    np.testing.assert_array_equal(many.offsets_ns, single.offsets_ns)
    np.testing.assert_array_equal(many.sigma_ns, single.sigma_ns)
    assert many.passes == single.passes


def test_pass_agrees_with_the_numpy_reference(tilted_geometry):
    g = tilted_geometry
    sim = simulate(g, SimulationConfig(n_events=20_000, jitter_ns=1.0, hit_probability=0.3,
                                       seed=36))
    offsets = np.random.default_rng(1).normal(0, 2, g.n_detectors)
    used = np.ones(g.n_detectors, bool)
    used[3] = False
    p = calibration_pass(sim.hits, g, offsets, used)
    status, l, m, s_r, s_r2, s_w, count = reference.calibration_pass(
        sim.hits.event_offsets, sim.hits.detector_index, sim.hits.time_ns, g.x, g.y, g.z,
        offsets, used)
    np.testing.assert_array_equal(p.status, status)
    np.testing.assert_array_equal(p.count, count)
    np.testing.assert_allclose(p.l[p.ok], l[p.ok], atol=1e-9)
    np.testing.assert_allclose(p.sum_wr, s_r, atol=1e-9 * max(1.0, np.abs(s_r).max()))
    np.testing.assert_allclose(p.sum_wr2, s_r2, rtol=1e-9)


def test_pass_leverage_sample_agrees_with_numpy(tilted_geometry):
    """Σ w and Σ w h over the leverage sample: h from the linearised design
    [1, x − (l/n) z, y − (m/n) z] of each sampled event, in numpy."""
    from eascal.kernels.passes import LEVERAGE_BITS

    g = tilted_geometry
    sim = simulate(g, SimulationConfig(n_events=5_000, jitter_ns=1.0, hit_probability=0.3,
                                       seed=39))
    weights = np.random.default_rng(2).exponential(1.0, sim.hits.n_hits) + 0.1
    used = np.ones(g.n_detectors, bool)
    used[3] = False
    p = calibration_pass(sim.hits, g, np.zeros(g.n_detectors), used, weights)
    # The events whose frac(φ · event_id) < 2^-LEVERAGE_BITS: ⌊2^64/φ⌋ = 0x9E37…
    with np.errstate(over="ignore"):
        hashed = sim.hits.event_id.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    sampled = (hashed >> np.uint64(64 - LEVERAGE_BITS)) == 0
    assert 0.02 < sampled.mean() < 0.043                      # 1/32
    want_w, want_wh = np.zeros(g.n_detectors), np.zeros(g.n_detectors)
    off = sim.hits.event_offsets
    for e in np.flatnonzero(sampled & p.ok):
        hit = np.arange(off[e], off[e + 1])
        d = sim.hits.detector_index[hit]
        hit, d = hit[used[d]], d[used[d]]
        w = weights[hit]
        n = np.sqrt(1 - p.l[e] ** 2 - p.m[e] ** 2)
        x = np.column_stack((np.ones(d.size), g.x[d] - p.l[e] / n * g.z[d],
                             g.y[d] - p.m[e] / n * g.z[d]))
        lever = w * np.einsum("ij,jk,ik->i", x, np.linalg.inv(x.T @ (w[:, None] * x)), x)
        np.add.at(want_w, d, w)
        np.add.at(want_wh, d, w * lever)
    np.testing.assert_allclose(p.lever_w, want_w, rtol=1e-12)
    np.testing.assert_allclose(p.lever_wh, want_wh, rtol=1e-9)
    assert p.lever_w[3] == 0.0


def _concatenate(a: Hits, b: Hits) -> Hits:
    return Hits(np.concatenate((a.event_offsets, b.event_offsets[1:] + a.n_hits)),
                np.concatenate((a.detector_index, b.detector_index)),
                np.concatenate((a.time_ns, b.time_ns)),
                np.concatenate((a.event_id, b.event_id + a.n_events)))


def test_ill_conditioned_premodulation_warns(paper_geometry):
    # k = 1 − ½⟨sinθ⟩⟨1/sinθ⟩ ≈ 0 for 8 % near-vertical showers (cos²⁰⁰θ:
    # ⟨1/sinθ⟩ = 17.8) among inclined ones (cos^−0.9 θ up to 70°): from the
    # moments of ZenithLaw, k = −0.003 for this mix.
    vertical = simulate(paper_geometry, SimulationConfig(n_events=4000, zenith_index=200,
                                                         jitter_ns=0.1, seed=37))
    inclined = simulate(paper_geometry, SimulationConfig(n_events=46_000, zenith_index=-0.9,
                                                         theta_max_deg=70.0, jitter_ns=0.1,
                                                         seed=38),
                        offsets_ns=vertical.true_offsets_ns)
    hits = _concatenate(vertical.hits, inclined.hits)
    # One update allowed, far from settled with k ≈ 0: both warnings.
    with pytest.warns(ConvergenceWarning, match="did not settle"):
        with pytest.warns(IllConditionedWarning, match="ill-conditioned"):
            r = calibrate(hits, paper_geometry, CalibrationConfig(premodulation="auto",
                                                                  max_premodulation_steps=1))
    assert abs(r.premodulation["k"]) < 0.1
    # Regression: the result said converged although the step had not settled.
    assert r.premodulation["settled"] is False
    assert not r.converged and not r.summary()["converged"]


def test_converged_is_false_when_the_premodulation_updates_run_out(paper_geometry):
    # The paper's Sec. 3.2 pre-modulation (g1 = 0.05, φ1 = 0.3): from L = M = 0
    # the first update sets L ≈ ½ g1 cosφ1 ⟨sinθ⟩ = 0.0103 (Eq. 9), a plane of
    # up to 0.0103 · 20 m / c ≈ 0.7 ns at the array's edge, far above the
    # 1e-3 ns tolerance: one update cannot have settled; ten do (the demo needs 3).
    sim = simulate(paper_geometry, paper_config(premodulated=True, n_events=50_000, seed=5))
    with pytest.warns(ConvergenceWarning, match="did not settle in 1 updates"):
        one = calibrate(sim.hits, paper_geometry,
                        CalibrationConfig(premodulation="auto", max_premodulation_steps=1))
    assert not one.converged and one.premodulation["settled"] is False
    full = calibrate(sim.hits, paper_geometry, CalibrationConfig(premodulation="auto"))
    assert full.converged and full.premodulation["settled"] is True
    assert 1 < full.premodulation["steps"] < 10


def test_running_out_of_passes_warns(paper_geometry):
    # With P = 0.3 the residual iteration needs several passes (test above).
    sim = simulate(paper_geometry, SimulationConfig(n_events=20_000, hit_probability=0.3,
                                                    jitter_ns=1.0, seed=39))
    with pytest.warns(ConvergenceWarning, match="no convergence in 2 passes"):
        r = calibrate(sim.hits, paper_geometry, CalibrationConfig(max_passes=2))
    assert not r.converged and r.passes == 2 and not r.summary()["converged"]


def test_bad_configuration():
    with pytest.raises(InputError, match="premodulation"):
        CalibrationConfig(premodulation="sometimes")
    with pytest.raises(InputError, match="L² \\+ M² < 1"):
        CalibrationConfig(premodulation=(0.9, 0.9))
    with pytest.raises(InputError, match="tolerance_ns"):
        CalibrationConfig(tolerance_ns=0)


def test_no_fittable_event_is_an_input_error():
    g = ArrayGeometry([0, 1, 2], [0.0, 1.0, 2.0], [0.0, 0.0, 0.0])  # all on one line
    hits = Hits.from_rows(np.repeat(np.arange(200), 3), np.tile([0, 1, 2], 200),
                          np.zeros(600), n_detectors=3)
    with pytest.raises(InputError, match="no event passed the fit and the cuts .*200 collinear"):
        calibrate(hits, g)


def test_robust_calibration_with_late_hits(paper_geometry):
    g = paper_geometry
    sim = simulate(g, SimulationConfig(n_events=100_000, jitter_ns=1.0, seed=40))
    h = sim.hits
    rng = np.random.default_rng(2)
    # Each detector sees its own fraction (0-4 %) of hits 20-200 ns late: a
    # per-detector bias of up to 4 ns on a plain residual mean.
    fraction = rng.uniform(0.0, 0.04, g.n_detectors)
    late = rng.random(h.n_hits) < fraction[h.detector_index]
    t = h.time_ns + np.where(late, rng.uniform(20.0, 200.0, h.n_hits), 0.0)
    spoiled = Hits(h.event_offsets, h.detector_index, t, h.event_id)
    cfg = dict(tolerance_ns=1e-4, health_sigma=None)
    plain = calibrate(spoiled, g, CalibrationConfig(**cfg))
    robust = calibrate(spoiled, g, CalibrationConfig(
        selection=EventSelection(reject_sigma=4.0), **cfg))
    rms_plain, _ = errors_against_truth(sim, plain)
    assert rms_plain > 10 * plain.floor_ns  # measured: 1.23 ns, 16 floors
    # 4σ: a good hit is rejected with probability 6e-5 by the jitter alone, a
    # late one always. The robust width (1.4826 MAD of the deletion
    # residuals) also rejects the good hits that the late ones of their
    # event displace beyond it: measured ~50 of each detector's 1e5, 5e-4;
    # bound 2e-3 of its hits.
    assert_at_floor(sim, robust, rest_factor=1.5)
    per_det_late = np.bincount(h.detector_index[late], minlength=g.n_detectors)
    per_det_hits = np.bincount(h.detector_index, minlength=g.n_detectors)
    extra = robust.rejected_hits - per_det_late
    assert np.all(extra >= -0.01 * per_det_late.max() - 5)
    assert np.all(extra <= 2e-3 * per_det_hits + 5)
    assert robust.summary()["selection"]["reject_sigma"] == 4.0


def test_health_excludes_noisy_and_high_rate_detectors(paper_geometry):
    g = paper_geometry
    prob = np.full(g.n_detectors, 0.3)
    prob[9] = 1.0          # hit in every event: 3.3× the median rate
    sim = simulate(g, SimulationConfig(n_events=60_000, jitter_ns=1.0, seed=41),
                   hit_probability=prob)
    h = sim.hits
    noise = np.random.default_rng(3).normal(0.0, 4.0, h.n_hits)
    t = h.time_ns + np.where(h.detector_index == 55, noise, 0.0)  # detector 55: 4 ns worse
    noisy = Hits(h.event_offsets, h.detector_index, t, h.event_id)
    r = calibrate(noisy, g, CalibrationConfig(tolerance_ns=1e-4))
    assert r.status[9] == "high_rate" and r.status[55] == "wide_residuals"
    assert (r.status == "ok").sum() == 98
    reasons = {e["detector_id"]: e["reason"] for e in r.health}
    assert reasons == {9: "high_rate", 55: "wide_residuals"}
    assert np.isnan(r.offsets_ns[[9, 55]]).all()
    assert_at_floor(sim, r, rest_factor=1.5)
    # With the checks off both stay, and the wide one is merely imprecise.
    off = calibrate(noisy, g, CalibrationConfig(tolerance_ns=1e-4, health_sigma=None))
    assert (off.status == "ok").all()


def test_noiseless_data_flag_no_wide_residuals(paper_geometry):
    # Regression: with no jitter the residual RMS is rounding noise (~1e-13 ns)
    # and the width check flagged good detectors.
    sim = simulate(paper_geometry, SimulationConfig(n_events=20_000, jitter_ns=0.0,
                                                    hit_probability=0.5, seed=42))
    r = calibrate(sim.hits, paper_geometry, CalibrationConfig(tolerance_ns=1e-6))
    assert (r.status == "ok").all()
