import numpy as np
import pytest
from scipy import stats

from eascal import C_M_PER_NS, ArrayGeometry, InputError
from eascal.physics.harmonics import azimuthal_harmonics
from eascal.sim.simulation import (SimulationConfig, draw_offsets, harmonic_density, simulate,
                                   simulate_directions, toy_characteristic_plane)
from eascal.physics.zenith import ZenithLaw


def test_noiseless_times_follow_the_plane_front(tilted_geometry):
    # docs/conventions.md §1: t_j = t0 − (l x_j + m y_j + n z_j)/c + Δ_j, exactly.
    g = tilted_geometry
    sim = simulate(g, SimulationConfig(n_events=50, jitter_ns=0.0, seed=4))
    h = sim.hits
    ev = np.repeat(np.arange(h.n_events), h.hits_per_event())
    d = h.detector_index
    expected = (sim.t0_ns[ev] - (sim.l[ev] * g.x[d] + sim.m[ev] * g.y[d] + sim.n[ev] * g.z[d])
                / C_M_PER_NS + sim.true_offsets_ns[d])
    np.testing.assert_allclose(h.time_ns, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.l ** 2 + sim.m ** 2 + sim.n ** 2, 1.0, atol=1e-14)


def test_zenith_law_is_the_requested_one():
    # KS test of the simulated zenith against the exact cdf of ZenithLaw;
    # p-value threshold 1e-3 (a correct sampler fails one run in a thousand
    # seeds; the seed is fixed).
    for p, tmax in ((6.0, 90.0), (2.0, 60.0)):
        l, m, _ = simulate_directions(200_000, zenith_index=p, theta_max_deg=tmax, seed=11)
        theta = np.arcsin(np.hypot(l, m))
        law = ZenithLaw(p=p, theta_max=np.radians(tmax))
        assert stats.kstest(theta, law.cdf).pvalue > 1e-3
        assert theta.max() <= np.radians(tmax)


def test_uniform_azimuth_has_no_harmonics():
    l, m, _ = simulate_directions(400_000, seed=5)
    phi = np.arctan2(m, l)
    for h in azimuthal_harmonics(phi):
        # Rayleigh: an isotropic sample shows g ≥ 4.3σ with probability ~1e-4.
        assert h.amplitude < 4.3 * np.sqrt(2 / phi.size)


def test_premodulated_azimuth_recovers_its_harmonics():
    # Sec. 3.2 pre-modulation; unbinned estimators, pulls within 4σ.
    harmonics = ((1, 0.05, 0.3), (2, 0.02, 1.2))
    l, m, _ = simulate_directions(1_000_000, harmonics=harmonics, seed=6)
    h1, h2, h3 = azimuthal_harmonics(np.arctan2(m, l))
    assert abs(h1.amplitude - 0.05) < 4 * h1.sigma_amplitude
    assert abs(h1.phase - 0.3) < 4 * h1.sigma_phase
    assert abs(h2.amplitude - 0.02) < 4 * h2.sigma_amplitude
    assert abs(h2.phase - 1.2) < 4 * h2.sigma_phase
    assert h3.amplitude < 4.3 * h3.sigma_amplitude


def test_hit_probability_and_jitter(paper_geometry):
    g = paper_geometry
    cfg = SimulationConfig(n_events=20_000, jitter_ns=1.5, hit_probability=0.3,
                           offset_spread_ns=0.0, seed=8)
    sim = simulate(g, cfg)
    n_cells = cfg.n_events * g.n_detectors
    # Binomial: mean 0.3·N, σ = √(N·0.3·0.7); 5σ band.
    assert abs(sim.hits.n_hits - 0.3 * n_cells) < 5 * np.sqrt(n_cells * 0.21)
    h = sim.hits
    ev = np.repeat(np.arange(h.n_events), h.hits_per_event())
    d = h.detector_index
    plane = sim.t0_ns[ev] - (sim.l[ev] * g.x[d] + sim.m[ev] * g.y[d]) / C_M_PER_NS
    noise = (h.time_ns - plane) / 1.5
    # Standard normal: KS p > 1e-3; mean within 5/√N.
    assert stats.kstest(noise, "norm").pvalue > 1e-3
    assert abs(noise.mean()) < 5 / np.sqrt(noise.size)
    # Hits of an event come ordered by detector, each detector at most once.
    assert np.all(np.diff(d)[np.diff(ev) == 0] > 0)


def test_results_do_not_depend_on_the_number_of_threads(paper_geometry, one_thread):
    cfg = SimulationConfig(n_events=30_000, jitter_ns=1.0, hit_probability=0.5,
                           harmonics=((1, 0.05, 0.3),), seed=9)
    many = simulate(paper_geometry, cfg)
    with one_thread:
        single = simulate(paper_geometry, cfg)
    for a, b in ((many.hits.time_ns, single.hits.time_ns),
                 (many.hits.detector_index, single.hits.detector_index),
                 (many.hits.event_offsets, single.hits.event_offsets), (many.l, single.l)):
        np.testing.assert_array_equal(a, b)


def test_seed_controls_everything(paper_geometry):
    cfg = SimulationConfig(n_events=1000, jitter_ns=1.0)
    a = simulate(paper_geometry, cfg)
    b = simulate(paper_geometry, cfg)
    c = simulate(paper_geometry, SimulationConfig(n_events=1000, jitter_ns=1.0, seed=2))
    np.testing.assert_array_equal(a.hits.time_ns, b.hits.time_ns)
    np.testing.assert_array_equal(a.hits.timestamp_ns, b.hits.timestamp_ns)
    assert not np.array_equal(a.hits.time_ns, c.hits.time_ns)
    assert not np.array_equal(a.true_offsets_ns, c.true_offsets_ns)


def test_offsets_drawn_with_the_requested_rms():
    for dist in ("gaussian", "uniform"):
        off = draw_offsets(200_000, 2.0, dist, seed=3)
        # RMS of N draws: relative error ≲ 1/√(2N) (Gaussian), smaller for uniform.
        assert off.std() == pytest.approx(2.0, rel=5 / np.sqrt(2 * off.size))
    uni = draw_offsets(10_000, 2.0, "uniform", seed=3)
    assert np.abs(uni).max() <= 2.0 * np.sqrt(3.0)


def test_timestamps_are_int64_and_increasing(paper_geometry):
    sim = simulate(paper_geometry, SimulationConfig(n_events=5000, event_rate_hz=4000.0))
    ts = sim.hits.timestamp_ns
    assert ts.dtype == np.int64 and np.all(np.diff(ts) >= 0)
    # Poisson process: mean gap 1/rate = 250 000 ns, relative error 1/√N.
    assert np.diff(ts).mean() == pytest.approx(250_000, rel=5 / np.sqrt(ts.size))


def test_toy_cp_first_harmonic_follows_eq7():
    # Sec. 2.1: θ0 = 0.02, φ0 = 0.4; Eq. 7: g1 = sinθ0 ⟨1/sinθ⟩ with
    # ⟨1/sinθ⟩ = 35π/32 for cos⁶θ (docs/conventions.md §2), peak at φ0 (φ_1 = −φ0).
    toy = toy_characteristic_plane(1_000_000, 0.02, 0.4, seed=12)
    h1 = azimuthal_harmonics(toy.phi_reconstructed)[0]
    expected = np.sin(0.02) * 35 * np.pi / 32
    # Eq. 7 is first order in r = sinθ0/sinθ; the r³ terms and the r > 1
    # region (θ < 1.1°) change g1 by < 1% here, below the 4σ band of 0.0057.
    assert abs(h1.amplitude - expected) < 4 * h1.sigma_amplitude
    assert abs(h1.phase + 0.4) < 4 * h1.sigma_phase


@pytest.mark.parametrize("kwargs, message", [
    ({"n_events": 0}, "n_events"),
    ({"hit_probability": 0.0}, "hit_probability"),
    ({"harmonics": ((1, 0.8, 0.0), (2, 0.8, np.pi))}, "negative azimuth density"),  # −0.6 at φ = π
    ({"offset_distribution": "cauchy"}, "offset_distribution"),
])
def test_bad_configuration(kwargs, message):
    with pytest.raises(InputError, match=message):
        SimulationConfig(**kwargs)


@pytest.mark.parametrize("harmonic", [(1, np.nan, 0.0), (1, 0.1, np.inf), (2, np.inf, 0.0)])
def test_non_finite_harmonic_used_to_hang_the_simulator(harmonic):
    """A NaN amplitude or phase passed the old checks (NaN < 0 is false) and
    left the azimuth rejection loop of the kernel without an exit."""
    with pytest.raises(InputError, match="finite"):
        SimulationConfig(harmonics=(harmonic,))


def test_repeated_harmonic_orders_add_up():
    """Two terms of one order are one harmonic, Σ g e^{iφ}: their validation
    and density are those of the sum (g = 0.4 + 0.6 at φ = 0 here)."""
    phi = np.linspace(0.0, 2 * np.pi, 7)
    np.testing.assert_allclose(harmonic_density(phi, ((1, 0.4, 0.0), (1, 0.6, 0.0))),
                               1.0 + np.cos(phi), atol=1e-15)
    SimulationConfig(harmonics=((1, 0.5, 0.0), (1, 0.5, 0.0)))  # 1 + cos φ >= 0: valid
    with pytest.raises(InputError, match="negative azimuth density"):
        SimulationConfig(harmonics=((1, 0.6, 0.0), (1, 0.6, 0.0)))


def test_given_offsets_must_fit_the_geometry():
    g = ArrayGeometry.square_grid(3, side=3.0)
    with pytest.raises(InputError, match="9 finite numbers"):
        simulate(g, SimulationConfig(n_events=10), offsets_ns=np.zeros(4))
