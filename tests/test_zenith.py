"""Tests of eascal.physics.zenith: the cos^p θ sinθ zenith law and its moments."""

import math

import numpy as np
import pytest
from scipy import integrate, stats

from eascal.errors import InputError
from eascal.physics.zenith import ZenithLaw


def _moment_by_quadrature(p, theta_max, k):
    """⟨sin^k θ⟩ by direct quadrature of cos^p θ sin^(k+1) θ: independent of
    the closed form (incomplete beta) used by ZenithLaw."""

    def weight(t, kk):
        return math.cos(t) ** p * math.sin(t) ** (kk + 1)

    opts = dict(epsabs=0.0, epsrel=1e-13, limit=200)
    norm = integrate.quad(weight, 0.0, theta_max, args=(0,), **opts)[0]
    return integrate.quad(weight, 0.0, theta_max, args=(k,), **opts)[0] / norm


# ------------------------------------------------------------ closed forms
def test_paper_law_moments_match_conventions_closed_forms():
    # docs/conventions.md §2 for pdf ∝ cos⁶θ sinθ on [0, π/2], from the Wallis integrals
    # ∫cos⁶θ dθ = 5π/32, ∫cos⁶θ sin²θ dθ = 5π/256 and ∫u⁶(1 − u²) du = 2/63,
    # each times the normalisation 7.
    law = ZenithLaw()
    assert law.mean_sin == pytest.approx(35.0 * math.pi / 256.0, rel=1e-12)
    assert law.mean_inv_sin == pytest.approx(35.0 * math.pi / 32.0, rel=1e-12)
    assert law.mean_sin2 == pytest.approx(2.0 / 9.0, rel=1e-12)
    # The paper (Sec. 2.1) quotes ⟨1/sinθ⟩ = 3.44 for this law.
    assert round(law.mean_inv_sin, 2) == 3.44


def test_paper_law_mode_is_arctan_inverse_sqrt_p():
    # d/dθ(cos⁶θ sinθ) = 0 at tan²θ = 1/6; the paper (Sec. 2.1) says "~22°",
    # docs/conventions.md §2 says 22.2°.
    law = ZenithLaw()
    assert law.mode == pytest.approx(math.atan(1.0 / math.sqrt(6.0)), rel=1e-14)
    assert math.degrees(law.mode) == pytest.approx(22.208, abs=5e-4)
    # It is a maximum of the density.
    h = 1e-4
    assert law.pdf(law.mode) > law.pdf(law.mode - h)
    assert law.pdf(law.mode) > law.pdf(law.mode + h)


def test_mode_is_theta_max_when_the_density_rises_to_it():
    # p ≤ 0: cos^(p−1)θ (cos²θ − p sin²θ) > 0 everywhere; p = 6 with θmax below
    # arctan(1/√6) = 0.388: the peak lies beyond θmax.
    assert ZenithLaw(p=0.0).mode == pytest.approx(math.pi / 2)
    assert ZenithLaw(p=-0.5, theta_max=1.0).mode == pytest.approx(1.0)
    assert ZenithLaw(p=6.0, theta_max=0.3).mode == pytest.approx(0.3)


def test_premodulation_k_of_paper_law():
    # k = 1 − ½ (35π/256)(35π/32) = 1 − 1225π²/16384 = 0.262 (docs/conventions.md §2).
    law = ZenithLaw()
    assert law.premodulation_k == pytest.approx(1.0 - 1225.0 * math.pi**2 / 16384.0, rel=1e-12)
    assert round(law.premodulation_k, 3) == 0.262


@pytest.mark.parametrize(
    "p, theta_max",
    [(6.0, math.pi / 2), (2.0, 1.0), (0.0, 0.3), (30.0, 0.05), (-0.9, 1.2), (3.5, 0.7)],
)
def test_moments_match_quadrature(p, theta_max):
    law = ZenithLaw(p=p, theta_max=theta_max)
    assert law.mean_sin == pytest.approx(_moment_by_quadrature(p, theta_max, 1), rel=1e-10)
    assert law.mean_inv_sin == pytest.approx(_moment_by_quadrature(p, theta_max, -1), rel=1e-10)
    assert law.mean_sin2 == pytest.approx(_moment_by_quadrature(p, theta_max, 2), rel=1e-10)


def test_narrow_law_moments_do_not_lose_digits_to_log_cos():
    # Regression: with log(cos θmax) for θmax = 1e-3, cos rounds near 1 and the
    # normalisation 1 − cos⁷θmax kept only ~6 digits (moments off by 1.6e-11).
    law = ZenithLaw(p=6.0, theta_max=1e-3)
    for k, value in ((1, law.mean_sin), (-1, law.mean_inv_sin), (2, law.mean_sin2)):
        assert value == pytest.approx(_moment_by_quadrature(6.0, 1e-3, k), rel=1e-12)
    u = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(law.cdf(law.ppf(u)), u, rtol=0, atol=1e-14)


def test_moments_match_a_large_sample():
    # 10^6 draws; tolerance 5 standard errors of the sample mean. For 1/sinθ the
    # variance is infinite (pdf ∝ θ near 0, so ⟨1/sin²θ⟩ diverges
    # logarithmically) and the sample standard error only approximates the
    # spread of the mean: hence 5, not 4.
    law = ZenithLaw()
    theta = law.sample(1_000_000, np.random.default_rng(20070528))
    s = np.sin(theta)
    for values, expected in ((s, law.mean_sin), (s * s, law.mean_sin2), (1.0 / s, law.mean_inv_sin)):
        standard_error = values.std(ddof=1) / math.sqrt(values.size)
        assert abs(values.mean() - expected) < 5.0 * standard_error


# -------------------------------------------------------------- distribution
def test_pdf_is_normalised_and_zero_outside():
    for law in (ZenithLaw(), ZenithLaw(p=2.0, theta_max=1.0)):
        total = integrate.quad(law.pdf, 0.0, law.theta_max, epsabs=1e-13)[0]
        assert total == pytest.approx(1.0, abs=1e-12)
        assert law.pdf(-0.1) == 0.0
        assert law.pdf(law.theta_max + 0.1) == 0.0


def test_cdf_endpoints_and_derivative():
    law = ZenithLaw(p=2.0, theta_max=1.0)
    assert law.cdf(0.0) == 0.0
    assert law.cdf(1.0) == 1.0
    assert law.cdf(5.0) == 1.0
    # Centred difference of the cdf against the pdf (truncation O(h²) ≈ 1e-10).
    theta = np.linspace(0.05, 0.95, 19)
    h = 1e-5
    numeric = (law.cdf(theta + h) - law.cdf(theta - h)) / (2 * h)
    np.testing.assert_allclose(numeric, law.pdf(theta), rtol=1e-8)


@pytest.mark.parametrize("law", [ZenithLaw(), ZenithLaw(p=-0.5, theta_max=1.3), ZenithLaw(p=12.0, theta_max=0.2)])
def test_ppf_inverts_cdf(law):
    u = np.linspace(0.0, 1.0, 1001)
    np.testing.assert_allclose(law.cdf(law.ppf(u)), u, rtol=0, atol=1e-13)
    # The other way round only where the cdf is not saturated at 1: near the
    # horizon 1 − cdf ∝ cos^(p+1)θ falls below the float64 resolution.
    theta = np.linspace(1e-6, min(law.theta_max, 1.2), 500)
    np.testing.assert_allclose(law.ppf(law.cdf(theta)), theta, rtol=1e-9)
    assert law.ppf(0.0) == 0.0
    assert law.ppf(1.0) == pytest.approx(law.theta_max, rel=1e-14)


def test_ppf_rejects_probabilities_outside_unit_interval():
    with pytest.raises(InputError):
        ZenithLaw().ppf([0.5, 1.5])
    with pytest.raises(InputError):
        ZenithLaw().ppf(np.nan)


def test_sample_follows_the_cdf():
    # Kolmogorov-Smirnov against the law's own cdf; the threshold 1e-3 fails a
    # correct sampler once in a thousand seeds, and this seed is fixed.
    law = ZenithLaw(p=3.0, theta_max=1.1)
    theta = law.sample(100_000, np.random.default_rng(7))
    assert theta.shape == (100_000,)
    assert theta.min() >= 0.0 and theta.max() <= law.theta_max
    assert stats.kstest(theta, law.cdf).pvalue > 1e-3
    # And it is not the uniform-in-cosθ law of p = 0 (the test can fail).
    assert stats.kstest(theta, ZenithLaw(p=0.0, theta_max=1.1).cdf).pvalue < 1e-6


def test_sample_is_reproducible_from_a_seed():
    law = ZenithLaw()
    np.testing.assert_array_equal(law.sample(10, 3), law.sample(10, np.random.default_rng(3)))
    assert law.sample(0, 3).shape == (0,)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(p=-1.0),
        dict(p=-2.0),
        dict(p=math.nan),
        dict(theta_max=0.0),
        dict(theta_max=-0.1),
        dict(theta_max=math.pi / 2 + 1e-6),
        dict(theta_max=math.inf),
    ],
)
def test_invalid_parameters_raise_input_error(kwargs):
    with pytest.raises(InputError):
        ZenithLaw(**kwargs)


def test_law_is_frozen():
    law = ZenithLaw()
    with pytest.raises(AttributeError):
        law.p = 2.0
