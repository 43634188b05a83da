"""The null distributions of eascal.studies.verdicts against closed forms of
docs/method.md and independent Monte Carlo computations in the tests."""

import numpy as np
import pytest
from scipy import stats

from eascal.sim.simulation import simulate_directions
from eascal.studies.verdicts import (FALSE_ALARM_RATE, FloorRms, HarmonicPhase, InverseSineMean, Rice,
                             first_harmonic_sigma_after_cp_step)
from eascal.physics.zenith import ZenithLaw

#: The paper's zenith law, cos⁶θ sinθ on [0, π/2] (Sec. 2.1).
LAW = ZenithLaw(p=6.0)


def test_rms_at_a_cp_dominated_floor_is_sqrt_chi2_2_over_2():
    # P(RMS/floor > t) = exp(−t²) (docs/method.md §6): 20 % above the paper's
    # 0.023 ns against its 0.0181 ns floor, and the 1e-3 bound at √ln 1000.
    null = FloorRms(cp=0.0181, residual=0.0, dof=97)
    assert null.sf(0.023) == pytest.approx(np.exp(-(0.023 / 0.0181) ** 2), rel=1e-12)
    assert null.sf(0.023) == pytest.approx(0.20, abs=0.005)
    assert null.acceptance(1e-3)[1] == pytest.approx(0.0181 * np.sqrt(np.log(1e3)), rel=1e-9)


def test_rms_null_with_a_residual_term_matches_monte_carlo():
    # RMS² = cp²χ²₂/2 + res²χ²_d/d drawn directly; a residual term as large
    # as half the CP one, far more than the paper's 1 ns jitter gives.
    null = FloorRms(cp=1.0, residual=0.5, dof=20)
    rng = np.random.default_rng(7)
    rms = np.sqrt(0.5 * rng.chisquare(2, 400_000) + 0.25 * rng.chisquare(20, 400_000) / 20)
    for q in (0.5, 0.9, 0.99):
        x = np.quantile(rms, q)
        assert null.sf(x) == pytest.approx(1 - q, abs=4 * np.sqrt(q * (1 - q) / rms.size))


def test_mean_of_inverse_sine_matches_brute_force():
    # 20 000 sample means of 100 showers of the paper's law, drawn as
    # cosθ = U^(1/7) (cdf u⁷); the exact cdf must match their empirical one,
    # heavy upper tail included (a Gaussian of the same scale would put
    # 0.1 % above +3.1 scales, the tail 1/x³ puts far more there).
    n = 100
    null = InverseSineMean(n, LAW.p, LAW.mean_inv_sin)
    u = np.random.default_rng(11).random((20_000, n)) ** (1 / 7)
    means = np.mean(1 / np.sqrt(1 - u * u), axis=1)
    for q in (0.001, 0.1, 0.5, 0.9, 0.99, 0.999):
        x = np.quantile(means, q)
        assert null.cdf(x) == pytest.approx(q, abs=4 * np.sqrt(q * (1 - q) / means.size) + 2e-4)
    assert null.sf(null.mean + 3.1 * null.scale) > 10 * stats.norm.sf(3.1)


def test_harmonic_phase_matches_monte_carlo_and_the_gaussian_limit():
    rng = np.random.default_rng(5)
    for kappa in (0.5, 2.0, 6.0):
        psi = np.arctan2(rng.normal(size=200_000), kappa + rng.normal(size=200_000))
        null = HarmonicPhase(0.0, kappa)
        for d in (0.1, 0.5, 1.5, 3.0):
            expected = np.mean(np.abs(psi) >= d)
            assert null.sf_abs(d) == pytest.approx(expected, abs=4 * np.sqrt(expected / psi.size) + 1e-4)
    # κ ≫ 1: Gaussian of σ = 1/κ, two-sided z of the false-alarm rate.
    z = stats.norm.isf(FALSE_ALARM_RATE / 2)
    assert HarmonicPhase(1.0, 500.0).acceptance()[1] == pytest.approx(1.0 + z / 500.0, rel=1e-3)


def test_rice_tends_to_a_gaussian_at_high_signal_and_to_rayleigh_at_none():
    z = stats.norm.isf(FALSE_ALARM_RATE / 2)
    lo, hi = Rice(1.0, 1e-3).acceptance()
    assert (lo, hi) == pytest.approx((1.0 - z * 1e-3, 1.0 + z * 1e-3), rel=1e-5)
    # ν = 0: Rayleigh, P(g > x) = exp(−x²/2σ²).
    assert Rice(0.0, 1.0).sf(2.0) == pytest.approx(np.exp(-2.0), rel=1e-9)


def test_first_harmonic_after_a_cp_step_has_the_reduced_noise():
    # For a uniform azimuth of the paper's law, var(2cosφ − ⟨1/sinθ⟩ l) =
    # ½(4 − 4K⟨sinθ⟩ + K²⟨sin²θ⟩) with K = 35π/32, ⟨sinθ⟩ = 35π/256,
    # ⟨sin²θ⟩ = 2/9 (docs/method.md §3.4): 0.36, against 2 without the step.
    k, s1, s2 = 35 * np.pi / 32, 35 * np.pi / 256, 2 / 9
    expected = 0.5 * (4 - 4 * k * s1 + k * k * s2)
    n = 100_000
    l, m, _ = simulate_directions(n, zenith_index=6.0, theta_max_deg=90.0, seed=3)
    sigma2 = first_harmonic_sigma_after_cp_step(l - l.mean(), m - m.mean()) ** 2 * n
    assert expected == pytest.approx(0.360, abs=1e-3)
    # Sampling error of the estimate at this N: ~0.5 % from var(q) itself and
    # ~0.5 % from the heavy-tailed sample ⟨1/sinθ⟩ in q; 3 % is ~4 of them.
    assert sigma2 == pytest.approx(expected, rel=0.03)
