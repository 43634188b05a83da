"""Tests of eascal.physics.harmonics: estimators, Eq. 8 densities, the CP law (Eq. 5-7)
and the pre-modulation relations (Eq. 9-11)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import integrate, stats

from eascal.physics import harmonics as hm
from eascal.errors import InputError
from eascal.frame import wrap_phase
from eascal.physics.cp_modulation import (
    cp_azimuth_pdf,
    cp_azimuth_pdf_first_order,
    cp_azimuth_pdf_integrated,
    cp_azimuth_pdf_integrated_first_order,
    first_harmonic_after_cp_step,
    premodulation_mean_cosines,
)
from eascal.physics.harmonics import (
    azimuthal_harmonics,
    fit_harmonics_binned,
    harmonic_cdf,
    harmonic_pdf,
    rayleigh_probability,
)
from eascal.physics.zenith import ZenithLaw

TWO_PI = 2.0 * math.pi

# The paper's pre-modulation of Sec. 3.2: g1 = 0.05, φ1 = 0.3 rad, g2 = 0.02, φ2 = 1.2 rad.
PAPER_G = (0.05, 0.02)
PAPER_PHASES = (0.3, 1.2)


# ------------------------------------------------------------------ helpers
def eq8_density(phi, amplitudes, phases):
    """Eq. 8 written out here, independently of eascal.physics.harmonics."""
    total = np.ones_like(phi)
    for n, (g, ph) in enumerate(zip(amplitudes, phases), start=1):
        total += g * np.cos(n * phi + ph)
    return total / TWO_PI


def draw_eq8(n, amplitudes, phases, rng):
    """n azimuths from Eq. 8 by rejection under the bound (1 + Σ|g|)/2π."""
    bound = (1.0 + sum(abs(g) for g in amplitudes)) / TWO_PI
    chunks, have = [], 0
    while have < n:
        x = rng.random(2 * n + 100) * TWO_PI
        keep = x[rng.random(x.size) * bound < eq8_density(x, amplitudes, phases)]
        chunks.append(keep)
        have += keep.size
    return np.concatenate(chunks)[:n]


def shifted_azimuth(theta, phi, theta0, phi0):
    """φ' after the CP shift l' = l + sinθ0 cosφ0, m' = m + sinθ0 sinφ0 (docs/conventions.md §1)."""
    l = np.sin(theta) * np.cos(phi) + math.sin(theta0) * math.cos(phi0)
    m = np.sin(theta) * np.sin(phi) + math.sin(theta0) * math.sin(phi0)
    return np.mod(np.arctan2(m, l), TWO_PI)


def pearson_p_value(observed, expected, n_fitted=0):
    """Pearson χ² p-value over bins with non-zero expectation."""
    used = expected > 0
    chi2 = np.sum((observed[used] - expected[used]) ** 2 / expected[used])
    return stats.chi2.sf(chi2, used.sum() - 1 - n_fitted)


# --------------------------------------------------------------- estimators
def test_estimators_recover_a_known_eq8_distribution():
    amplitudes, phases = (0.10, 0.05, 0.03), (0.3, 1.2, -2.0)
    phi = draw_eq8(200_000, amplitudes, phases, np.random.default_rng(1))
    estimates = azimuthal_harmonics(phi, orders=(1, 2, 3))
    assert [e.order for e in estimates] == [1, 2, 3]
    for est, g, ph in zip(estimates, amplitudes, phases):
        # E[A_n] = g_n cos φ_n, E[B_n] = −g_n sin φ_n (docs/conventions.md §2).
        assert abs(est.A - g * math.cos(ph)) < 4 * est.sigma_A
        assert abs(est.B + g * math.sin(ph)) < 4 * est.sigma_B
        assert abs(est.amplitude - g) < 4 * est.sigma_amplitude
        assert abs(wrap_phase(est.phase - ph)) < 4 * est.sigma_phase
        assert est.n_events == 200_000


def test_pulls_over_repeated_small_samples_have_unit_spread():
    # 200 samples of 2000 events with g1 = 0.3 (g/σ ≈ 13, so the propagated
    # amplitude and phase errors are in their linear regime). For 200 pulls
    # the standard error of the mean is 1/√200 = 0.07 and that of the standard
    # deviation 1/√398 = 0.05: tolerances are 4 of them.
    rng = np.random.default_rng(2)
    g1, phi1 = 0.3, 0.3
    pulls = {"A": [], "B": [], "g": [], "phase": []}
    for _ in range(200):
        (est,) = azimuthal_harmonics(draw_eq8(2000, (g1,), (phi1,), rng), orders=(1,))
        pulls["A"].append((est.A - g1 * math.cos(phi1)) / est.sigma_A)
        pulls["B"].append((est.B + g1 * math.sin(phi1)) / est.sigma_B)
        pulls["g"].append((est.amplitude - g1) / est.sigma_amplitude)
        pulls["phase"].append(wrap_phase(est.phase - phi1) / est.sigma_phase)
    for name, values in pulls.items():
        values = np.asarray(values)
        assert abs(values.mean()) < 4 / math.sqrt(200), name
        assert abs(values.std(ddof=1) - 1.0) < 4 / math.sqrt(398), name


def test_isotropic_errors_are_sqrt_two_over_n():
    # For uniform φ, var(2 cos nφ) = 2 (docs/conventions.md §2). The sample standard
    # deviation of 2 cos nφ over 10^5 events is good to ~0.2 %; allow 1 %.
    n = 100_000
    phi = np.random.default_rng(3).random(n) * TWO_PI
    for est in azimuthal_harmonics(phi):
        assert est.sigma_A == pytest.approx(math.sqrt(2.0 / n), rel=0.01)
        assert est.sigma_B == pytest.approx(math.sqrt(2.0 / n), rel=0.01)


def test_chunked_rotation_matches_plain_numpy():
    # Plain NumPy reference over a sample that spans several chunks, with
    # orders reached by up to 6 rotations.
    n = 3 * hm._CHUNK + 17
    phi = draw_eq8(n, (0.1, 0.0, 0.0, 0.0, 0.0, 0.05, 0.02), (1.0, 0, 0, 0, 0, -1.0, 2.5),
                   np.random.default_rng(4))
    orders = (7, 1, 6)
    for est, order in zip(azimuthal_harmonics(phi, orders), orders):
        c, s = 2 * np.cos(order * phi), 2 * np.sin(order * phi)
        assert est.order == order
        assert est.A == pytest.approx(c.mean(), rel=0, abs=1e-13)
        assert est.B == pytest.approx(s.mean(), rel=0, abs=1e-13)
        assert est.sigma_A == pytest.approx(c.std(ddof=1) / math.sqrt(n), rel=1e-9)
        assert est.sigma_B == pytest.approx(s.std(ddof=1) / math.sqrt(n), rel=1e-9)
        assert est.amplitude == pytest.approx(math.hypot(c.mean(), s.mean()), rel=1e-10)
        assert est.phase == pytest.approx(math.atan2(-s.mean(), c.mean()), abs=1e-10)


def test_to_dict_has_plain_numbers():
    (est,) = azimuthal_harmonics([0.1, 0.5, 2.0], orders=(1,))
    d = est.to_dict()
    assert set(d) == {
        "order", "n_events", "A", "B", "sigma_A", "sigma_B", "amplitude", "phase",
        "sigma_amplitude", "sigma_phase", "rayleigh_probability",
    }
    assert type(d["order"]) is int and type(d["n_events"]) is int
    assert all(type(v) is float for k, v in d.items() if k not in ("order", "n_events"))
    json.dumps(d)


@pytest.mark.parametrize("bad", [[], [0.1, np.nan], [np.inf]])
def test_bad_azimuths_raise_input_error(bad):
    with pytest.raises(InputError):
        azimuthal_harmonics(bad)


@pytest.mark.parametrize("orders", [(), (0,), (1, 1), (1.5,), ("a",)])
def test_bad_orders_raise_input_error(orders):
    with pytest.raises(InputError):
        azimuthal_harmonics([0.1, 0.2], orders=orders)


# ------------------------------------------------------------------ Rayleigh
def test_rayleigh_probability_formula():
    # exp(−N g²/4) with N g²/4 = 1.
    assert rayleigh_probability(0.1, 400) == pytest.approx(math.exp(-1.0), rel=1e-15)
    np.testing.assert_allclose(rayleigh_probability([0.0, 0.2], 100), [1.0, math.exp(-1.0)])
    with pytest.raises(InputError):
        rayleigh_probability(-0.1, 10)


def test_rayleigh_probability_is_uniform_for_isotropy():
    # 1000 isotropic samples of 200 events: the probabilities are uniform on
    # (0, 1) up to O(1/N) corrections. KS threshold 1e-3; the fraction below
    # 0.1 must be within 4 binomial σ (√(1000·0.1·0.9) = 9.5 counts) of 100.
    rng = np.random.default_rng(5)
    probs = np.array([
        azimuthal_harmonics(rng.random(200) * TWO_PI, orders=(1,))[0].rayleigh_probability
        for _ in range(1000)
    ])
    assert stats.kstest(probs, "uniform").pvalue > 1e-3
    assert abs(np.sum(probs < 0.1) - 100) < 4 * math.sqrt(1000 * 0.1 * 0.9)


# ----------------------------------------------------------- Eq. 8 densities
def test_harmonic_pdf_is_eq8_and_normalised():
    phi = np.linspace(0, TWO_PI, 37)
    np.testing.assert_allclose(harmonic_pdf(phi, PAPER_G, PAPER_PHASES),
                               eq8_density(phi, PAPER_G, PAPER_PHASES), rtol=1e-14)
    total = integrate.quad(harmonic_pdf, 0.0, TWO_PI, args=(PAPER_G, PAPER_PHASES))[0]
    assert total == pytest.approx(1.0, abs=1e-12)
    # Explicit orders: a lone second harmonic.
    np.testing.assert_allclose(harmonic_pdf(phi, [0.2], [0.4], orders=[2]),
                               (1 + 0.2 * np.cos(2 * phi + 0.4)) / TWO_PI, rtol=1e-14)


def test_harmonic_cdf_is_the_integral_of_the_pdf():
    assert harmonic_cdf(0.0, PAPER_G, PAPER_PHASES) == 0.0
    assert harmonic_cdf(TWO_PI, PAPER_G, PAPER_PHASES) == 1.0
    for x in (0.7, 2.0, 5.5):
        expected = integrate.quad(harmonic_pdf, 0.0, x, args=(PAPER_G, PAPER_PHASES))[0]
        assert harmonic_cdf(x, PAPER_G, PAPER_PHASES) == pytest.approx(expected, abs=1e-13)


def test_negative_harmonic_density_raises_input_error():
    # 1 + 0.8 cosφ − 0.5 cos2φ is 1.5 + 0.8c − c² (c = cosφ): −0.3 at φ = π.
    with pytest.raises(InputError):
        harmonic_pdf(0.0, [0.8, 0.5], [0.0, math.pi])
    with pytest.raises(InputError):
        harmonic_cdf(1.0, [1.2], [0.3])
    with pytest.raises(InputError):
        harmonic_pdf(0.0, [0.1, 0.1], [0.0])


# ---------------------------------------------------- CP law at fixed zenith
def _cp_bin_probabilities(edges, theta, theta0, phi0):
    """∫ cp_azimuth_pdf over each bin by adaptive quadrature, with the cone
    edges φ0 ± arcsin(1/r) (integrable singularities for r > 1) as break points."""
    r = math.sin(theta0) / math.sin(theta)
    breaks = []
    if r > 1:
        half = math.asin(1 / r)
        breaks = [np.mod(phi0 + sign * half, TWO_PI) for sign in (-1, 1)]
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inner = [b for b in breaks if lo < b < hi]
        val = integrate.quad(cp_azimuth_pdf, lo, hi, args=(theta, theta0, phi0),
                             points=inner or None, limit=200)[0]
        out.append(val)
    return np.array(out)


@pytest.mark.parametrize("theta, theta0", [(0.3, 0.1), (0.05, 0.1), (0.1, 0.1)])
def test_cp_pdf_at_fixed_zenith_is_normalised(theta, theta0):
    # r = 0.33, 2.0 and 1 exactly.
    phi0 = 0.4
    total = _cp_bin_probabilities(np.linspace(0, TWO_PI, 9), theta, theta0, phi0).sum()
    assert total == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("theta, theta0", [(0.15, 0.1), (0.05, 0.1)])
def test_cp_pdf_at_fixed_zenith_matches_toy_monte_carlo(theta, theta0):
    # r = 0.67 and r = 2.0. The CP shift applied to 2·10^5 uniform azimuths
    # (docs/conventions.md §1), binned in 90 bins; Pearson χ² against the bin
    # integrals of the density, p > 1e-3.
    phi0 = 1.2
    rng = np.random.default_rng(6)
    phi_rec = shifted_azimuth(theta, rng.random(200_000) * TWO_PI, theta0, phi0)
    edges = np.linspace(0, TWO_PI, 91)
    observed, _ = np.histogram(phi_rec, edges)
    expected = phi_rec.size * _cp_bin_probabilities(edges, theta, theta0, phi0)
    assert np.all(observed[expected == 0] == 0)
    assert pearson_p_value(observed, expected) > 1e-3
    # The first-order law of Eq. 6 is measurably wrong here (the test can fail).
    first = phi_rec.size * np.diff(edges) * cp_azimuth_pdf_first_order(
        0.5 * (edges[1:] + edges[:-1]), theta, theta0, phi0)
    assert pearson_p_value(observed, np.clip(first, 1e-9, None)) < 1e-6


def test_cp_pdf_beyond_r_one_is_confined_to_the_cone():
    # r = 2: φ' only within |ψ| < arcsin(1/2) = π/6 of φ0.
    theta0 = 0.1
    theta = math.asin(math.sin(theta0) / 2.0)
    psi = np.array([-0.6, -0.5, 0.0, 0.5, 0.6, 2.0, math.pi])
    dens = cp_azimuth_pdf(1.0 + psi, theta, theta0, 1.0)
    inside = np.abs(psi) < math.pi / 6
    assert np.all(dens[~inside] == 0.0)
    # (1/2π)·2r cosψ/√(1 − r² sin²ψ) with r = 2, ψ = 0 and ψ = 0.5.
    assert dens[2] == pytest.approx(2.0 / math.pi, rel=1e-12)
    assert dens[3] == pytest.approx(4 * math.cos(0.5) / math.sqrt(1 - 4 * math.sin(0.5) ** 2) / TWO_PI,
                                    rel=1e-12)


def test_cp_pdf_at_r_one_has_no_nan():
    # r = 1: 1/π on the half circle towards φ0, 0 on the other half.
    psi = np.linspace(-math.pi, math.pi, 721)
    dens = cp_azimuth_pdf(psi, 0.2, 0.2, 0.0)
    assert np.all(np.isfinite(dens))
    towards = np.abs(psi) < math.pi / 2 - 1e-9
    away = np.abs(psi) > math.pi / 2 + 1e-9
    np.testing.assert_allclose(dens[towards], 1 / math.pi, rtol=1e-12)
    np.testing.assert_allclose(dens[away], 0.0, atol=1e-15)
    # Where the radicand s² cos²ψ vanishes (here it underflows) the two
    # one-sided limits 1/π and 0 meet: the function returns their mean 1/2π.
    assert cp_azimuth_pdf(math.pi / 2, 1e-160, 1e-160, 0.0) == pytest.approx(1 / TWO_PI)


def test_cp_pdf_reduces_to_eq6_with_an_r_cubed_difference():
    # Expanding Eq. 5, exact − Eq. 6 = (1/2π) r³ cosψ sin²ψ / 2 + O(r⁵), whose
    # maximum over ψ is (1/2π) r³ / (3√3): the difference is O(r³), not O(r²).
    psi = np.linspace(-math.pi, math.pi, 4001)
    for r in (0.02, 0.01):
        theta0 = 0.01
        theta = math.asin(math.sin(theta0) / r)
        diff = cp_azimuth_pdf(psi, theta, theta0, 0.0) - cp_azimuth_pdf_first_order(psi, theta, theta0, 0.0)
        assert np.max(np.abs(diff)) * TWO_PI / r**3 == pytest.approx(1 / (3 * math.sqrt(3)), rel=1e-3)


def test_cp_pdf_below_r_one_has_only_odd_harmonics():
    # Sec. 2.1: no even harmonics; g1 = r + r³/8 and g3 = r³/8 from the same
    # expansion (cosψ sin²ψ = (cosψ − cos3ψ)/4). Rectangle rule on a periodic
    # grid is exact to rounding for these smooth densities.
    r, theta0 = 0.05, 0.01
    theta = math.asin(math.sin(theta0) / r)
    psi = np.linspace(0, TWO_PI, 2048, endpoint=False)
    dens = cp_azimuth_pdf(psi, theta, theta0, 0.0)
    coeff = [2 * TWO_PI * np.mean(dens * np.cos(n * psi)) for n in (1, 2, 3, 4)]
    assert coeff[0] == pytest.approx(r + r**3 / 8, rel=1e-4)
    assert coeff[2] == pytest.approx(-(r**3) / 8, rel=1e-2)
    assert abs(coeff[1]) < 1e-14 and abs(coeff[3]) < 1e-14


def test_cp_pdf_broadcasts_and_validates():
    dens = cp_azimuth_pdf(np.zeros((5, 1)), np.array([[0.1, 0.2, 0.3]]), 0.05, 0.0)
    assert dens.shape == (5, 3)
    assert isinstance(cp_azimuth_pdf(0.0, 0.2, 0.05, 0.0), float)
    assert cp_azimuth_pdf(1.0, 0.3, 0.0, 0.5) == pytest.approx(1 / TWO_PI)
    with pytest.raises(InputError):
        cp_azimuth_pdf(0.0, 2.0, 0.05, 0.0)
    with pytest.raises(InputError):
        cp_azimuth_pdf(0.0, 0.2, -0.05, 0.0)
    with pytest.raises(InputError):
        cp_azimuth_pdf_first_order(0.0, 0.0, 0.05, 0.0)


def test_eq7_is_eq8_with_phase_minus_phi0():
    # docs/conventions.md §2: in Eq. 8 notation g1 = sinθ0 ⟨1/sinθ⟩ and φ1 = −φ0.
    theta0, phi0, inv = 0.02, 0.4, 35 * math.pi / 32
    phi = np.linspace(0, TWO_PI, 50)
    np.testing.assert_allclose(
        cp_azimuth_pdf_integrated_first_order(phi, theta0, phi0, inv),
        eq8_density(phi, (math.sin(theta0) * inv,), (-phi0,)), rtol=1e-14)
    # And the peak is at φ' = φ0.
    assert np.argmax(cp_azimuth_pdf_integrated_first_order(phi, theta0, phi0, inv)) == np.argmin(
        np.abs(phi - phi0))


# ------------------------------------------------- CP law over the zenith law
def _gauss_legendre_over_segments(func, breaks, nodes=64):
    """Nodes and weights of composite Gauss-Legendre over consecutive breaks."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    xs, ws = [], []
    for lo, hi in zip(breaks[:-1], breaks[1:]):
        xs.append(lo + (hi - lo) * (x + 1) / 2)
        ws.append(w * (hi - lo) / 2)
    xs, ws = np.concatenate(xs), np.concatenate(ws)
    return xs, ws, func(xs)


@pytest.mark.parametrize("theta0", [0.02, 0.2, 1.0])
def test_integrated_cp_pdf_is_normalised(theta0):
    # Break points at ψ = 0, ±π/2, π: the density has kinks where the r > 1
    # cone (|ψ| < π/2) ends. Composite Gauss-Legendre, 64 nodes per quarter.
    law, phi0 = ZenithLaw(), 1.2
    breaks = phi0 + np.array([-1, -0.5, 0, 0.5, 1]) * math.pi
    _, w, f = _gauss_legendre_over_segments(
        lambda x: cp_azimuth_pdf_integrated(x, theta0, phi0, law), breaks)
    assert np.sum(w * f) == pytest.approx(1.0, abs=1e-8)
    assert np.all(f >= 0)


def test_integrated_cp_pdf_agrees_with_scalar_quadrature():
    # An independent evaluation: scipy quad over θ of the fixed-θ density,
    # split at the cone edge and at θ0, for a few ψ.
    law, theta0, phi0 = ZenithLaw(), 0.2, 1.2
    psi = np.array([0.0, 0.7, 1.5, 2.5, math.pi])
    got = cp_azimuth_pdf_integrated(phi0 + psi, theta0, phi0, law)
    for value, p in zip(got, psi):
        def integrand(t):
            return law.pdf(t) * cp_azimuth_pdf(phi0 + p, t, theta0, phi0)
        edge = math.asin(math.sin(theta0) * abs(math.sin(p)))
        bounds = sorted({0.0, edge, theta0, math.pi / 2})
        ref = sum(integrate.quad(integrand, a, b, limit=200)[0] for a, b in zip(bounds[:-1], bounds[1:]))
        assert value == pytest.approx(ref, rel=1e-7)


def test_integrated_cp_first_harmonic_is_eq7_for_small_theta0():
    # Eq. 7: g1 = sinθ0 ⟨1/sinθ⟩ with ⟨1/sinθ⟩ = 35π/32. The exact law differs at
    # relative order θ0² (the order-θ0 terms cancel); we require the deviation
    # to stay below θ0² and to scale as θ0² (ratio 4 ± 0.5 when θ0 doubles).
    law, phi0 = ZenithLaw(), 0.4
    psi = np.linspace(0, TWO_PI, 2048, endpoint=False)
    deviation = {}
    for theta0 in (0.01, 0.02):
        dens = cp_azimuth_pdf_integrated(phi0 + psi, theta0, phi0, law)
        a1 = 2 * TWO_PI * np.mean(dens * np.cos(psi))
        b1 = 2 * TWO_PI * np.mean(dens * np.sin(psi))
        assert abs(b1) < 1e-12  # symmetric about φ0: phase −φ0 exactly
        eq7 = math.sin(theta0) * 35 * math.pi / 32
        deviation[theta0] = a1 / eq7 - 1
        assert abs(deviation[theta0]) < theta0**2
    assert 3.5 < deviation[0.02] / deviation[0.01] < 4.5


def test_integrated_cp_pdf_matches_toy_monte_carlo():
    # The paper's second toy case (Sec. 2.1, Fig. 1): θ0 = 0.20, φ0 = 1.2 rad,
    # cos⁶θ law, uniform azimuth; 10^6 showers in 60 bins aligned so that the
    # kinks at φ0 ± π/2 are bin edges. Pearson χ², p > 1e-3.
    law, theta0, phi0 = ZenithLaw(), 0.2, 1.2
    rng = np.random.default_rng(8)
    n = 1_000_000
    phi_rec = shifted_azimuth(law.sample(n, rng), rng.random(n) * TWO_PI, theta0, phi0)
    psi_rec = np.mod(phi_rec - phi0 + math.pi, TWO_PI) - math.pi
    edges = np.linspace(-math.pi, math.pi, 61)
    observed, _ = np.histogram(psi_rec, edges)
    x, w = np.polynomial.legendre.leggauss(16)
    lo, hi = edges[:-1, None], edges[1:, None]
    nodes = lo + (hi - lo) * (x + 1) / 2
    dens = cp_azimuth_pdf_integrated(phi0 + nodes, theta0, phi0, law)
    expected = n * np.sum(dens * w * (hi - lo) / 2, axis=1)
    assert pearson_p_value(observed, expected) > 1e-3
    # Eq. 7 alone does not describe it (the paper needed A2, A3 here).
    first = n * np.diff(edges) * cp_azimuth_pdf_integrated_first_order(
        phi0 + 0.5 * (edges[1:] + edges[:-1]), theta0, phi0, law.mean_inv_sin)
    assert pearson_p_value(observed, first) < 1e-6


def test_integrated_cp_pdf_without_cp_is_uniform():
    np.testing.assert_allclose(cp_azimuth_pdf_integrated([0.0, 1.0], 0.0, 0.3, ZenithLaw()), 1 / TWO_PI)


# ----------------------------------------------------------- pre-modulation
def test_premodulation_mean_cosines_match_monte_carlo():
    # Eq. 9 against the sample means of l = sinθ cosφ, m = sinθ sinφ with φ from
    # the paper's pre-modulation (Sec. 3.2) and θ from the cos⁶θ law; 4 σ.
    law = ZenithLaw()
    rng = np.random.default_rng(9)
    n = 1_000_000
    theta = law.sample(n, rng)
    phi = draw_eq8(n, PAPER_G, PAPER_PHASES, rng)
    l, m = np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi)
    mean_l, mean_m = premodulation_mean_cosines(PAPER_G[0], PAPER_PHASES[0], law.mean_sin)
    assert abs(l.mean() - mean_l) < 4 * l.std() / math.sqrt(n)
    assert abs(m.mean() - mean_m) < 4 * m.std() / math.sqrt(n)
    # Signs of Eq. 9 for φ1 = 0.3: ⟨l⟩ > 0, ⟨m⟩ < 0.
    assert mean_l > 0 > mean_m


def test_first_harmonic_after_cp_step_formula():
    # Eq. 11 for the cos⁶θ law: g1' = g1 (1 − ½ (35π/256)(35π/32)) = 0.262 g1.
    law = ZenithLaw()
    assert first_harmonic_after_cp_step(0.05, law.mean_sin, law.mean_inv_sin) == pytest.approx(
        0.05 * (1 - 1225 * math.pi**2 / 16384), rel=1e-12)


def test_first_harmonic_after_cp_step_matches_monte_carlo():
    # Paper Sec. 3.2: pre-modulated sky, no offsets; a CP step that assumes
    # ⟨l⟩ = ⟨m⟩ = 0 subtracts the sample means. The azimuths left keep a first
    # harmonic g1' = k g1 with phase φ1 (Eq. 10, 11) and an unchanged g2.
    # 2·10^6 showers: σ(g) = 0.001; the neglected second-order terms
    # (g1·sinθ0⟨1/sinθ⟩, g2·sinθ0⟨1/sinθ⟩ ~ 5e-4) stay inside the 4 σ.
    law = ZenithLaw()
    rng = np.random.default_rng(10)
    n = 2_000_000
    theta = law.sample(n, rng)
    phi = draw_eq8(n, PAPER_G, PAPER_PHASES, rng)
    l, m = np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi)
    after = np.arctan2(m - m.mean(), l - l.mean())
    first, second = azimuthal_harmonics(after, orders=(1, 2))
    g1_after = first_harmonic_after_cp_step(PAPER_G[0], law.mean_sin, law.mean_inv_sin)
    assert abs(first.amplitude - g1_after) < 4 * first.sigma_amplitude
    assert abs(wrap_phase(first.phase - PAPER_PHASES[0])) < 4 * first.sigma_phase
    assert abs(second.amplitude - PAPER_G[1]) < 4 * second.sigma_amplitude
    # The untouched g1 = 0.05 is excluded by many σ.
    assert abs(first.amplitude - PAPER_G[0]) > 10 * first.sigma_amplitude


# --------------------------------------------------------------- binned fit
def test_importing_harmonics_does_not_import_iminuit():
    code = "import sys, eascal.physics.harmonics; sys.exit('iminuit' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_binned_fit_recovers_injected_first_harmonic():
    # g1 = 0.05, φ1 = 0.3 (paper Sec. 3.2), 2·10^5 events: σ(g1) ≈ √(2/N) = 0.003.
    phi = draw_eq8(200_000, PAPER_G[:1], PAPER_PHASES[:1], np.random.default_rng(11))
    fit = fit_harmonics_binned(phi, orders=(1,), bins=72)
    assert fit.valid
    assert abs(fit.amplitudes[0] - PAPER_G[0]) < 4 * fit.sigma_amplitudes[0]
    assert abs(wrap_phase(fit.phases[0] - PAPER_PHASES[0])) < 4 * fit.sigma_phases[0]
    assert fit.sigma_amplitudes[0] == pytest.approx(math.sqrt(2 / phi.size), rel=0.05)
    assert fit.ndof == 72 - 1 - 2 and fit.n_events == phi.size
    assert fit.counts.sum() == phi.size and fit.bin_edges[[0, -1]].tolist() == [0.0, TWO_PI]
    assert fit.p_value > 1e-3
    total = integrate.quad(fit.model, 0.0, TWO_PI)[0]
    assert total == pytest.approx(1.0, abs=1e-12)
    # Binning at 5° loses ~0.05 % of the information on g1, so binned and
    # unbinned estimates differ by ~0.03 σ; allow 0.5 σ.
    (unbinned,) = azimuthal_harmonics(phi, orders=(1,))
    assert abs(fit.amplitudes[0] - unbinned.amplitude) < 0.5 * fit.sigma_amplitudes[0]


def test_binned_fit_of_two_harmonics_and_a_phase_near_pi():
    # φ1 = 3.0 rad lies close to the wrap at π; g2 as in the paper.
    amplitudes, phases = (0.05, 0.02), (3.0, 1.2)
    phi = draw_eq8(300_000, amplitudes, phases, np.random.default_rng(12))
    fit = fit_harmonics_binned(phi, orders=(1, 2), bins=60)
    assert fit.valid
    for k in range(2):
        assert fit.amplitudes[k] > 0
        assert -math.pi < fit.phases[k] <= math.pi
        assert abs(fit.amplitudes[k] - amplitudes[k]) < 4 * fit.sigma_amplitudes[k]
        assert abs(wrap_phase(fit.phases[k] - phases[k])) < 4 * fit.sigma_phases[k]
    np.testing.assert_allclose(fit.model(np.array([0.5, 4.0])),
                               eq8_density(np.array([0.5, 4.0]), fit.amplitudes, fit.phases), rtol=1e-14)


def test_negative_fitted_amplitude_becomes_positive_with_phase_turned_by_pi():
    g, ph = hm._canonical_harmonics([-0.1, 0.02], [0.2, 4.0])
    np.testing.assert_allclose(g, [0.1, 0.02])
    np.testing.assert_allclose(ph, [0.2 - math.pi, 4.0 - TWO_PI])
    x = np.linspace(0, TWO_PI, 11)
    np.testing.assert_allclose(eq8_density(x, g, ph), eq8_density(x, (-0.1, 0.02), (0.2, 4.0)), rtol=1e-14)


def test_binned_fit_rejects_too_few_bins():
    with pytest.raises(InputError):
        fit_harmonics_binned([0.1, 0.2, 0.3], orders=(1, 2), bins=5)


def test_harmonics_of_directions_equal_those_of_the_azimuths():
    # Same estimator, computed from cos φ = l/sinθ, sin φ = m/sinθ instead of φ.
    rng = np.random.default_rng(77)
    theta = rng.uniform(0.05, 1.2, 50_000)
    phi = rng.uniform(0.0, 2 * np.pi, 50_000)
    l, m = np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi)
    from eascal.physics.harmonics import harmonics_of_directions

    for a, b in zip(azimuthal_harmonics(phi), harmonics_of_directions(l, m)):
        assert a.order == b.order and a.n_events == b.n_events
        np.testing.assert_allclose([a.A, a.B, a.sigma_A, a.sigma_B],
                                   [b.A, b.B, b.sigma_A, b.sigma_B], rtol=1e-9, atol=1e-12)
    # A vertical direction has no azimuth: left out.
    assert harmonics_of_directions(np.array([0.0, 0.3]), np.array([0.0, 0.1]))[0].n_events == 1
