"""Azimuthal harmonic analysis and the Characteristic Plane modulation (Eq. 5-11).

An azimuth distribution is written as in the paper's Eq. 8 (CONVENTIONS §2)

    f(φ) = 1/2π [1 + Σ_n g_n cos(nφ + φ_n)],

so that a harmonic of amplitude g_n and phase φ_n peaks at φ = −φ_n / n.
A Characteristic Plane (θ0, φ0) shifts every direction cosine by
(sinθ0 cosφ0, sinθ0 sinφ0) and turns a uniform azimuth into the quasi-sinusoidal
law of Eq. 5, with first harmonic g_1 = sinθ0 ⟨1/sinθ⟩, φ_1 = −φ0 (Eq. 7).

Which function to use
---------------------
Measuring harmonics of reconstructed azimuths:

- :func:`azimuthal_harmonics`: the unbinned estimators A_n, B_n → g_n, φ_n with
  their errors and Rayleigh probability. The default: fast (10^7 events in about
  a second), no binning, no fit; what the calibration reports.
- :func:`fit_harmonics_binned`: a binned Poisson likelihood fit of Eq. 8 with
  iminuit, as the paper fits its histograms (Fig. 1, 3, 5). Use it for plots and
  for a goodness-of-fit test of the harmonic model; its values agree with the
  unbinned ones within errors.
- :func:`rayleigh_probability`: the chance that an isotropic sample shows an
  amplitude at least as large.

Harmonic densities: :func:`harmonic_pdf` and :func:`harmonic_cdf` (Eq. 8).

What a CP does to a uniform azimuth (predictions, no data):

- :func:`cp_azimuth_pdf`: exact density at fixed true zenith θ (Eq. 5 for
  r = sinθ0/sinθ < 1, and its continuation for r ≥ 1).
- :func:`cp_azimuth_pdf_first_order`: Eq. 6, its first harmonic only (r ≪ 1).
- :func:`cp_azimuth_pdf_integrated`: Eq. 5 integrated over a zenith law;
  the exact counterpart of
- :func:`cp_azimuth_pdf_integrated_first_order`: Eq. 7.

Pre-modulation (Sec. 3.2): :func:`premodulation_mean_cosines` (Eq. 9) and
:func:`first_harmonic_after_cp_step` (Eq. 10, 11).

References
----------
H.H. He, P. Bernardini, A.K. Calabrese Melcarne, S.Z. Chen, Astropart. Phys. 27
(2007) 528, arXiv:physics/0701291.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from eascal.errors import InputError
from eascal.frame import TWO_PI, wrap_azimuth, wrap_phase

__all__ = [
    "HarmonicEstimate",
    "HarmonicFit",
    "azimuthal_harmonics",
    "rayleigh_probability",
    "harmonic_pdf",
    "harmonic_cdf",
    "cp_azimuth_pdf",
    "cp_azimuth_pdf_first_order",
    "cp_azimuth_pdf_integrated",
    "cp_azimuth_pdf_integrated_first_order",
    "premodulation_mean_cosines",
    "first_harmonic_after_cp_step",
    "fit_harmonics_binned",
]

#: Events per chunk in :func:`azimuthal_harmonics`: a few MB of work arrays.
_CHUNK = 1 << 18


# ---------------------------------------------------------------- estimators
@dataclass(frozen=True)
class HarmonicEstimate:
    """Unbinned estimate of one azimuthal harmonic (CONVENTIONS §2).

    Attributes
    ----------
    order : int
        Harmonic order n.
    n_events : int
        Number of azimuths N.
    A, B : float
        A_n = (2/N) Σ cos nφ_i, B_n = (2/N) Σ sin nφ_i; for Eq. 8 their
        expectations are g_n cos φ_n and −g_n sin φ_n.
    sigma_A, sigma_B : float
        Standard errors: sample standard deviation of 2 cos nφ (2 sin nφ)
        over √N, ≈ √(2/N) for an isotropic sample.
    amplitude : float
        g_n = √(A_n² + B_n²) (biased upwards by ≈ σ²/2g when g ≈ σ).
    phase : float
        φ_n = atan2(−B_n, A_n) in (−π, π].
    sigma_amplitude, sigma_phase : float
        Linear propagation of σ(A), σ(B) and their covariance; σ(φ_n) ≈ σ/g_n.
        sigma_phase is infinite when g_n = 0.
    rayleigh_probability : float
        exp(−N g_n²/4): chance that an isotropic sample of N events gives an
        amplitude ≥ g_n.
    """

    order: int
    n_events: int
    A: float
    B: float
    sigma_A: float
    sigma_B: float
    amplitude: float
    phase: float
    sigma_amplitude: float
    sigma_phase: float
    rayleigh_probability: float

    def to_dict(self) -> dict:
        """The fields as plain Python ints and floats (for JSON summaries)."""
        out = asdict(self)
        for key, value in out.items():
            out[key] = int(value) if key in ("order", "n_events") else float(value)
        return out


def check_orders(orders) -> tuple[int, ...]:
    """Harmonic orders as a tuple of distinct positive ints."""
    try:
        values = tuple(int(n) for n in np.atleast_1d(orders))
        exact = all(int(n) == n for n in np.atleast_1d(orders))
    except (TypeError, ValueError):
        raise InputError(f"harmonic orders must be positive integers, not {orders!r}") from None
    if not values or not exact or min(values) < 1 or len(set(values)) != len(values):
        raise InputError(f"harmonic orders must be distinct positive integers, not {orders!r}")
    return values


def _check_azimuths(phi) -> np.ndarray:
    phi = np.asarray(phi, dtype=np.float64).ravel()
    if phi.size == 0:
        raise InputError("no azimuths: harmonics need at least one event")
    if not np.all(np.isfinite(phi)):
        raise InputError(f"azimuth {int(np.flatnonzero(~np.isfinite(phi))[0])} is not finite")
    return phi


def azimuthal_harmonics(phi, orders=(1, 2, 3)) -> list[HarmonicEstimate]:
    """Unbinned harmonic amplitudes and phases of a set of azimuths.

    Estimates g_n, φ_n of Eq. 8 by A_n = (2/N) Σ cos nφ_i and
    B_n = (2/N) Σ sin nφ_i, g_n = √(A_n² + B_n²), φ_n = atan2(−B_n, A_n)
    (CONVENTIONS §2). Applied to reconstructed azimuths under a CP it measures
    Eq. 7: g_1 = sinθ0 ⟨1/sinθ⟩, φ_1 = −φ0.

    Parameters
    ----------
    phi : array_like
        Azimuths (rad), any range; finite.
    orders : sequence of int, optional
        Harmonic orders n (default 1, 2, 3).

    Returns
    -------
    list of HarmonicEstimate
        One per order, in the order given.

    Raises
    ------
    eascal.InputError
        Empty input, a non-finite azimuth, or bad orders.

    Notes
    -----
    σ(A_n), σ(B_n) are the sample standard deviations of 2 cos nφ_i, 2 sin nφ_i
    over √N (N − 1 in the variance); with a single event the isotropic
    variance 2 is used instead. The azimuths are read in chunks, and cos nφ,
    sin nφ follow from cos φ, sin φ by the angle-addition rotation, so that
    only one pair of transcendental functions is evaluated per event.
    """
    phi = _check_azimuths(phi)
    orders = check_orders(orders)
    sums = np.zeros((max(orders) + 1, 5))
    for start in range(0, phi.size, _CHUNK):
        x = phi[start:start + _CHUNK]
        _add_harmonic_sums(sums, np.cos(x), np.sin(x), orders)
    return _estimates(sums, phi.size, orders)


def harmonics_of_directions(l, m, orders=(1, 2, 3)) -> list[HarmonicEstimate]:
    """:func:`azimuthal_harmonics` of the azimuths of directions (l, m),
    without computing the angles: cos φ = l/sinθ, sin φ = m/sinθ.

    Directions with l = m = 0 (vertical, no azimuth) are left out.
    """
    l = np.asarray(l, dtype=float)
    m = np.asarray(m, dtype=float)
    orders = check_orders(orders)
    sums = np.zeros((max(orders) + 1, 5))
    n_events = 0
    for start in range(0, l.size, _CHUNK):
        lc, mc = l[start:start + _CHUNK], m[start:start + _CHUNK]
        s = np.hypot(lc, mc)
        keep = s > 0
        if not np.all(np.isfinite(s)):
            raise InputError("direction cosines must be finite")
        _add_harmonic_sums(sums, lc[keep] / s[keep], mc[keep] / s[keep], orders)
        n_events += int(keep.sum())
    if n_events == 0:
        raise InputError("no azimuths: harmonics need at least one event")
    return _estimates(sums, n_events, orders)


def _add_harmonic_sums(sums, c1, s1, orders) -> None:
    """Add, per order n, Σc, Σs, Σc², Σs², Σcs with c = cos nφ, s = sin nφ."""
    c, s = c1, s1
    for n in range(1, sums.shape[0]):
        if n > 1:
            # cos(nφ) + i sin(nφ) = (cos φ + i sin φ)^n, one rotation per order;
            # the rounding error grows only linearly with n.
            c, s = c * c1 - s * s1, s * c1 + c * s1
        if n in orders:
            sums[n] += (c.sum(), s.sum(), c @ c, s @ s, c @ s)


def _estimates(sums, n_events, orders) -> list[HarmonicEstimate]:
    """HarmonicEstimate of each order from the sums of _add_harmonic_sums."""
    out = []
    for n in orders:
        sum_c, sum_s, sum_cc, sum_ss, sum_cs = (float(v) for v in sums[n])
        a = 2.0 * sum_c / n_events
        b = 2.0 * sum_s / n_events
        if n_events > 1:
            var_a = max(4.0 * sum_cc - n_events * a * a, 0.0) / (n_events - 1)
            var_b = max(4.0 * sum_ss - n_events * b * b, 0.0) / (n_events - 1)
            cov_ab = (4.0 * sum_cs - n_events * a * b) / (n_events - 1)
        else:
            var_a = var_b = 2.0
            cov_ab = 0.0
        # Variances of the means A_n, B_n.
        var_a, var_b, cov_ab = var_a / n_events, var_b / n_events, cov_ab / n_events
        g = math.hypot(a, b)
        if g > 0.0:
            var_g = (a * a * var_a + b * b * var_b + 2.0 * a * b * cov_ab) / (g * g)
            var_phase = (b * b * var_a + a * a * var_b - 2.0 * a * b * cov_ab) / g**4
            sigma_phase = math.sqrt(max(var_phase, 0.0))
        else:
            var_g = 0.5 * (var_a + var_b)
            sigma_phase = math.inf
        out.append(
            HarmonicEstimate(
                order=n,
                n_events=n_events,
                A=a,
                B=b,
                sigma_A=math.sqrt(var_a),
                sigma_B=math.sqrt(var_b),
                amplitude=g,
                phase=float(wrap_phase(math.atan2(-b, a))),
                sigma_amplitude=math.sqrt(max(var_g, 0.0)),
                sigma_phase=sigma_phase,
                rayleigh_probability=rayleigh_probability(g, n_events),
            )
        )
    return out


def rayleigh_probability(amplitude, n_events):
    """Chance that N isotropic azimuths give a harmonic amplitude ≥ g.

    For isotropy A_n, B_n are asymptotically independent normal with variance
    2/N, so N g²/2 is χ² with 2 degrees of freedom and P(≥ g) = exp(−N g²/4).

    Parameters
    ----------
    amplitude : float or array_like
        Amplitudes g ≥ 0.
    n_events : int or array_like
        Number of events N ≥ 0.

    Returns
    -------
    float or ndarray
    """
    g = np.asarray(amplitude, dtype=float)
    n = np.asarray(n_events, dtype=float)
    if np.any(g < 0.0) or np.any(n < 0.0):
        raise InputError("Rayleigh probability needs an amplitude >= 0 and N >= 0")
    out = np.exp(-0.25 * n * g * g)
    return out if out.ndim else float(out)


# ------------------------------------------------------- harmonic densities
def _harmonic_terms(amplitudes, phases, orders):
    g = np.atleast_1d(np.asarray(amplitudes, dtype=float))
    ph = np.atleast_1d(np.asarray(phases, dtype=float))
    if g.ndim != 1 or g.shape != ph.shape or g.size == 0:
        raise InputError("harmonics need one phase per amplitude")
    if not (np.all(np.isfinite(g)) and np.all(np.isfinite(ph))):
        raise InputError("harmonic amplitudes and phases must be finite")
    n = np.arange(1, g.size + 1) if orders is None else np.asarray(check_orders(orders))
    if n.size != g.size:
        raise InputError("harmonics need one order per amplitude")
    return g, ph, n


def _pdf_unchecked(phi, g, ph, n):
    phi = np.asarray(phi, dtype=float)
    series = np.zeros_like(phi)
    for gk, phk, nk in zip(g, ph, n):
        series += gk * np.cos(nk * phi + phk)
    return (1.0 + series) / TWO_PI


def _cdf_unchecked(phi, g, ph, n):
    phi = np.clip(np.asarray(phi, dtype=float), 0.0, TWO_PI)
    integral = phi.copy()
    for gk, phk, nk in zip(g, ph, n):
        integral += gk / nk * (np.sin(nk * phi + phk) - math.sin(phk))
    # Exact at the end: sin(2πn + φ_n) − sin φ_n is a rounding error, not 0.
    return np.where(phi >= TWO_PI, 1.0, integral / TWO_PI)


def _check_non_negative(g, ph, n):
    # 64 points per period of the highest harmonic resolve its minima to
    # ~0.1 % of its amplitude.
    grid = np.linspace(0.0, TWO_PI, 64 * int(n.max()) + 512, endpoint=False)
    if np.min(_pdf_unchecked(grid, g, ph, n)) < -1e-12:
        raise InputError("these harmonic amplitudes make the azimuth density negative")


def harmonic_pdf(phi, amplitudes, phases, orders=None):
    """Azimuth density of Eq. 8: 1/2π [1 + Σ g_n cos(nφ + φ_n)].

    Parameters
    ----------
    phi : float or array_like
        Azimuths (rad); the density is 2π-periodic.
    amplitudes, phases : sequence of float
        g_n and φ_n (rad).
    orders : sequence of int, optional
        The order n of each amplitude; default 1, 2, …, len(amplitudes).

    Returns
    -------
    float or ndarray
        Density in 1/rad.

    Raises
    ------
    eascal.InputError
        If the density is negative somewhere on a fine grid of [0, 2π).
    """
    g, ph, n = _harmonic_terms(amplitudes, phases, orders)
    _check_non_negative(g, ph, n)
    out = _pdf_unchecked(phi, g, ph, n)
    return out if out.ndim else float(out)


def harmonic_cdf(phi, amplitudes, phases, orders=None):
    """Cumulative distribution of Eq. 8 on [0, 2π].

    F(φ) = 1/2π [φ + Σ (g_n/n)(sin(nφ + φ_n) − sin φ_n)], with F(0) = 0 and
    F(2π) = 1 exactly; φ is clipped to [0, 2π].

    Parameters
    ----------
    phi : float or array_like
        Azimuths (rad).
    amplitudes, phases, orders
        As in :func:`harmonic_pdf`.

    Returns
    -------
    float or ndarray
    """
    g, ph, n = _harmonic_terms(amplitudes, phases, orders)
    _check_non_negative(g, ph, n)
    out = _cdf_unchecked(phi, g, ph, n)
    return out if out.ndim else float(out)


# --------------------------------------------------------- the CP modulation
def _check_angles(name, value, low_open=False):
    value = np.asarray(value, dtype=float)
    low_ok = value > 0.0 if low_open else value >= 0.0
    if not np.all(low_ok & (value <= 0.5 * np.pi)):
        interval = "(0, pi/2]" if low_open else "[0, pi/2]"
        raise InputError(f"{name} must be in {interval} rad")
    return value


def _cp_density(psi, s, s0):
    """Exact density of ψ = φ' − φ0 for sinθ = s, sinθ0 = s0 (uniform φ).

    The shifted point s e^{iα} + s0 (α = φ − φ0 uniform) lies on a circle of
    radius s around s0. The ray at angle ψ meets it at distances
    ρ± = s0 cosψ ± √(s² − s0² sin²ψ), and |dα/dψ| = ρ / √(s² − s0² sin²ψ).
    For s > s0 only ρ+ > 0: Eq. 5. For s < s0 both roots count where
    cosψ > 0 and s0|sinψ| < s, summing to 2 s0 cosψ; elsewhere no pre-image.
    """
    sin_psi = np.sin(psi)
    cos_psi = np.cos(psi)
    with np.errstate(divide="ignore", invalid="ignore"):
        # r ≤ 1. Written as a sum of non-negative terms, the radicand keeps its
        # precision when s → s0 and ψ → ±π/2.
        d_in = s * s * cos_psi**2 + (s - s0) * (s + s0) * sin_psi**2
        dens_in = 1.0 + s0 * cos_psi / np.sqrt(d_in)
        # r = 1 and cosψ = 0: the density jumps from 2 to 0 (×1/2π); take the middle.
        dens_in = np.where(d_in > 0.0, dens_in, 1.0)
        # r > 1: two pre-images inside the cone |ψ| < arcsin(1/r).
        q = s0 * np.abs(sin_psi)
        d_out = (s - q) * (s + q)
        inside = (cos_psi > 0.0) & (q < s)
        edge = (cos_psi > 0.0) & (q == s)  # integrable 1/√ singularity
        dens_out = np.where(inside, 2.0 * s0 * cos_psi / np.sqrt(d_out), 0.0)
        dens_out = np.where(edge, np.inf, dens_out)
    dens = np.where(s >= s0, dens_in, dens_out)
    # No CP: uniform, also for vertical showers whose azimuth is undefined.
    return np.where(s0 == 0.0, 1.0, dens) / TWO_PI


def cp_azimuth_pdf(phi_rec, theta, theta0, phi0):
    """Exact density of the reconstructed azimuth φ' at fixed true zenith θ.

    The true azimuth is uniform and the CP (θ0, φ0) shifts the direction
    cosines, l' = l + sinθ0 cosφ0, m' = m + sinθ0 sinφ0, φ' = atan2(m', l')
    (CONVENTIONS §1, Eq. 4). With ψ = φ' − φ0 and r = sinθ0 / sinθ:

    - r < 1 (Eq. 5): f(φ') = 1/2π [1 + r cosψ / √(1 − r² sin²ψ)];
    - r > 1 (the shifted circle leaves out the origin): two true azimuths
      map to each φ' in the cone |ψ| < arcsin(1/r), and
      f(φ') = 1/2π · 2r cosψ / √(1 − r² sin²ψ) there, 0 elsewhere;
    - r = 1: 1/π for |ψ| < π/2 and 0 beyond (1/2π at |ψ| = π/2).

    For r < 1 only odd harmonics appear, the (2k+1)-th ∝ r^(2k+1) (Sec. 2.1);
    for r > 1 even ones appear too.

    Parameters
    ----------
    phi_rec : float or array_like
        Reconstructed azimuths φ' (rad).
    theta : float or array_like
        True zenith angles θ in [0, π/2] (rad); broadcast with phi_rec.
    theta0, phi0 : float or array_like
        The CP angles (rad), θ0 in [0, π/2].

    Returns
    -------
    float or ndarray
        Density in 1/rad, normalised over φ' ∈ [0, 2π). It is infinite on the
        cone edge |sinψ| = 1/r for r > 1 (an integrable singularity); at θ = 0
        and θ0 > 0 it is a delta function at φ' = φ0, returned as 0 elsewhere.
    """
    theta = _check_angles("theta", theta)
    theta0 = _check_angles("theta0", theta0)
    psi = np.asarray(phi_rec, dtype=float) - np.asarray(phi0, dtype=float)
    out = _cp_density(psi, np.sin(theta), np.sin(theta0))
    return out if out.ndim else float(out)


def cp_azimuth_pdf_first_order(phi_rec, theta, theta0, phi0):
    """First-order CP density at fixed θ, Eq. 6: 1/2π [1 + r cos(φ' − φ0)].

    Differs from the exact :func:`cp_azimuth_pdf` by O(r³) (the third
    harmonic and the r³ term of the first); meaningful for r = sinθ0/sinθ ≪ 1.

    Parameters
    ----------
    phi_rec : float or array_like
        Reconstructed azimuths φ' (rad).
    theta : float or array_like
        True zenith angles θ in (0, π/2] (rad).
    theta0, phi0 : float or array_like
        The CP angles (rad).

    Returns
    -------
    float or ndarray
    """
    theta = _check_angles("theta", theta, low_open=True)
    theta0 = _check_angles("theta0", theta0)
    r = np.sin(theta0) / np.sin(theta)
    out = (1.0 + r * np.cos(np.asarray(phi_rec, dtype=float) - phi0)) / TWO_PI
    return out if out.ndim else float(out)


def cp_azimuth_pdf_integrated_first_order(phi_rec, theta0, phi0, mean_inv_sin):
    """First-order CP density integrated over θ, Eq. 7.

    f(φ') = 1/2π [1 + sinθ0 ⟨1/sinθ⟩ cos(φ' − φ0)]; in Eq. 8 notation
    g_1 = sinθ0 ⟨1/sinθ⟩ and φ_1 = −φ0. Events with sinθ < sinθ0 do not
    follow Eq. 6; against the exact :func:`cp_azimuth_pdf_integrated` the
    relative error of g_1 is O(θ0²) (about −p θ0²/8 for the cos^p θ sinθ law,
    found numerically), and the exact law also has a second harmonic
    g_2 ≈ P(θ < θ0) ≈ (p + 1) θ0²/2 that this form leaves out.

    Parameters
    ----------
    phi_rec : float or array_like
        Reconstructed azimuths φ' (rad).
    theta0, phi0 : float
        The CP angles (rad).
    mean_inv_sin : float
        ⟨1/sinθ⟩ of the zenith law (e.g. :attr:`eascal.physics.zenith.ZenithLaw.mean_inv_sin`).

    Returns
    -------
    float or ndarray
    """
    theta0 = _check_angles("theta0", theta0)
    g1 = np.sin(theta0) * mean_inv_sin
    out = (1.0 + g1 * np.cos(np.asarray(phi_rec, dtype=float) - phi0)) / TWO_PI
    return out if out.ndim else float(out)


def cp_azimuth_pdf_integrated(phi_rec, theta0, phi0, zenith_law, *, epsrel=1e-10):
    """Exact CP density of φ' integrated over a zenith law (Eq. 5 over θ).

    f(φ') = ∫ p(θ) f(φ'|θ) dθ with f(φ'|θ) of :func:`cp_azimuth_pdf`. The
    integral is split where r = 1 (θ = θ0): above, Eq. 5 is bounded but steep
    near θ0 when ψ ≈ ±π/2; below, the density is non-zero only for
    sinθ > sinθ0 |sinψ| and cosψ > 0, with a 1/√ singularity at that edge. On
    each piece θ = θ_start + (θ_end − θ_start) u², which removes the singularity,
    and all φ' are integrated at once by adaptive Gauss-Kronrod
    (scipy.integrate.quad_vec). Normalised to 1 over φ' because each f(φ'|θ) is
    and p(θ) is.

    Parameters
    ----------
    phi_rec : float or array_like
        Reconstructed azimuths φ' (rad).
    theta0, phi0 : float
        The CP angles (rad), θ0 in [0, π/2].
    zenith_law : eascal.physics.zenith.ZenithLaw
        Law of the true zenith angle (anything with ``pdf`` and ``theta_max``).
    epsrel : float, optional
        Relative tolerance of the adaptive quadrature.

    Returns
    -------
    float or ndarray
        Density in 1/rad.
    """
    from scipy.integrate import quad_vec

    theta0 = float(_check_angles("theta0", theta0))
    phi_rec = np.asarray(phi_rec, dtype=float)
    psi = (phi_rec - float(phi0)).ravel()
    theta_max = float(zenith_law.theta_max)
    if theta0 == 0.0:
        out = np.full(phi_rec.shape, 1.0 / TWO_PI)
        return out if out.ndim else float(out)

    s0 = math.sin(theta0)
    sin_psi, cos_psi = np.sin(psi), np.cos(psi)
    theta_c = theta0  # r = 1 where sinθ = sinθ0, i.e. θ = θ0 on [0, π/2]

    # Piece r < 1: θ from θ0 to θmax.
    len_a = max(theta_max - theta_c, 0.0)
    # Piece r > 1: θ from the cone edge arcsin(s0 |sinψ|) to min(θ0, θmax).
    theta_lo = np.arcsin(s0 * np.abs(sin_psi))
    len_b = np.where(cos_psi > 0.0, np.maximum(min(theta_c, theta_max) - theta_lo, 0.0), 0.0)

    def integrand(u):
        total = np.zeros_like(psi)
        if len_a > 0.0:
            delta = len_a * u * u
            theta = theta_c + delta
            s = math.sin(theta)
            # s − s0 from the half-angle form: no cancellation near θ0.
            s_minus = 2.0 * math.cos(theta_c + 0.5 * delta) * math.sin(0.5 * delta)
            d = s * s * cos_psi**2 + s_minus * (s + s0) * sin_psi**2
            f = (1.0 + s0 * cos_psi / np.sqrt(d)) / TWO_PI
            total += zenith_law.pdf(theta) * f * (2.0 * len_a * u)
        delta = len_b * u * u
        theta = theta_lo + delta
        s = np.sin(theta)
        s_minus = 2.0 * np.cos(theta_lo + 0.5 * delta) * np.sin(0.5 * delta)
        # Where the piece is empty (len_b = 0) this is 0 × ∞; the mask drops it.
        with np.errstate(divide="ignore", invalid="ignore"):
            f = 2.0 * s0 * cos_psi / np.sqrt(s_minus * (s + s0 * np.abs(sin_psi))) / TWO_PI
            contribution = zenith_law.pdf(theta) * f * (2.0 * len_b * u)
        total += np.where(len_b > 0.0, contribution, 0.0)
        return total

    value, _ = quad_vec(integrand, 0.0, 1.0, epsabs=1e-14, epsrel=epsrel, limit=2000)
    out = np.asarray(value).reshape(phi_rec.shape)
    return out if out.ndim else float(out)


# ---------------------------------------------------------- pre-modulation
def premodulation_mean_cosines(g1, phi1, mean_sin):
    """Mean true direction cosines of a pre-modulated sky, Eq. 9.

    Only the first harmonic g_1 cos(φ + φ_1) of Eq. 8 moves them:
    ⟨l⟩ = +½ g_1 cos φ_1 ⟨sinθ⟩, ⟨m⟩ = −½ g_1 sin φ_1 ⟨sinθ⟩ (azimuth
    independent of zenith).

    Parameters
    ----------
    g1, phi1 : float or array_like
        First-harmonic amplitude and phase (rad) of the true azimuths.
    mean_sin : float
        ⟨sinθ⟩ of the zenith law.

    Returns
    -------
    (mean_l, mean_m) : tuple of float or ndarray
    """
    g1 = np.asarray(g1, dtype=float)
    phi1 = np.asarray(phi1, dtype=float)
    mean_l = 0.5 * g1 * np.cos(phi1) * mean_sin
    mean_m = -0.5 * g1 * np.sin(phi1) * mean_sin
    if mean_l.ndim == 0:
        return float(mean_l), float(mean_m)
    return mean_l, mean_m


def first_harmonic_after_cp_step(g1, mean_sin, mean_inv_sin):
    """First-harmonic amplitude left after a CP step that assumed ⟨l⟩ = ⟨m⟩ = 0.

    g_1' = g_1 [1 − ½ ⟨sinθ⟩ ⟨1/sinθ⟩] (Eq. 10, 11), with the phase φ_1
    unchanged; to first order in g_1. The CP step removes the pre-modulation's
    ⟨l⟩, ⟨m⟩ of Eq. 9, which is a CP of sinθ0 = ½ g_1 ⟨sinθ⟩ pointing opposite
    to the pre-modulation's peak, and by Eq. 7 that subtracts
    ½ g_1 ⟨sinθ⟩ ⟨1/sinθ⟩ from the first harmonic. A negative result means the
    phase turned by π.

    Parameters
    ----------
    g1 : float or array_like
        Amplitude of the true first harmonic.
    mean_sin, mean_inv_sin : float
        ⟨sinθ⟩ and ⟨1/sinθ⟩ of the zenith law.

    Returns
    -------
    float or ndarray
    """
    out = np.asarray(g1, dtype=float) * (1.0 - 0.5 * mean_sin * mean_inv_sin)
    return out if out.ndim else float(out)


# --------------------------------------------------------------- binned fit
@dataclass(frozen=True, eq=False)
class HarmonicFit:
    """Result of :func:`fit_harmonics_binned`.

    Attributes
    ----------
    orders : tuple of int
        Fitted harmonic orders.
    amplitudes, phases : tuple of float
        g_n ≥ 0 and φ_n in (−π, π] of Eq. 8.
    sigma_amplitudes, sigma_phases : tuple of float
        HESSE errors.
    bin_edges : ndarray
        Edges on [0, 2π] (rad).
    counts : ndarray
        Events per bin.
    n_events : int
        Events in the histogram.
    chi2 : float
        Baker-Cousins likelihood-ratio χ² for multinomial counts,
        2 Σ n_i ln(n_i / μ_i) (the BinnedNLL minimum).
    ndof : int
        Bins − 1 − number of fitted parameters.
    p_value : float
        χ² survival probability of chi2 with ndof degrees of freedom.
    valid : bool
        MIGRAD converged and HESSE gave an accurate covariance.
    """

    orders: tuple
    amplitudes: tuple
    phases: tuple
    sigma_amplitudes: tuple
    sigma_phases: tuple
    bin_edges: np.ndarray
    counts: np.ndarray
    n_events: int
    chi2: float
    ndof: int
    p_value: float
    valid: bool

    def model(self, phi):
        """The fitted density of Eq. 8 at azimuths phi (1/rad)."""
        out = _pdf_unchecked(
            phi, np.array(self.amplitudes), np.array(self.phases), np.array(self.orders)
        )
        return out if out.ndim else float(out)


def _canonical_harmonics(amplitudes, phases):
    """Amplitudes made ≥ 0 and phases wrapped to (−π, π].

    −g cos(nφ + φ_n) = g cos(nφ + φ_n + π): a negative amplitude is the same
    harmonic with its phase turned by π.
    """
    g = np.array(amplitudes, dtype=float)
    ph = np.array(phases, dtype=float)
    flip = g < 0.0
    g[flip] = -g[flip]
    ph[flip] += np.pi
    return g, wrap_phase(ph)


def fit_harmonics_binned(phi, orders=(1,), bins=72) -> HarmonicFit:
    """Binned Poisson maximum-likelihood fit of Eq. 8 to azimuths.

    The histogram on [0, 2π) is fitted with iminuit's BinnedNLL, whose model is
    the harmonic cdf (:func:`harmonic_cdf`), so each bin's probability is exact,
    not a bin-centre approximation. The total is fixed to the number of events
    (multinomial), as Eq. 8 is normalised. MIGRAD starts from the unbinned
    :func:`azimuthal_harmonics`; HESSE gives the errors.

    Parameters
    ----------
    phi : array_like
        Azimuths (rad), wrapped to [0, 2π).
    orders : sequence of int, optional
        Harmonic orders to fit (default the first only, as Eq. 7).
    bins : int, optional
        Number of equal bins on [0, 2π) (default 72, 5° each).

    Returns
    -------
    HarmonicFit

    Raises
    ------
    eascal.InputError
        No azimuths, a non-finite one, bad orders, or fewer bins than needed
        for one degree of freedom.
    """
    from iminuit import Minuit
    from iminuit.cost import BinnedNLL
    from scipy.stats import chi2 as chi2_dist

    phi = wrap_azimuth(_check_azimuths(phi))
    orders = check_orders(orders)
    n_par = 2 * len(orders)
    if int(bins) != bins or bins < n_par + 2:
        raise InputError(f"a fit of {n_par} parameters needs at least {n_par + 2} bins")
    edges = np.linspace(0.0, TWO_PI, int(bins) + 1)
    counts, _ = np.histogram(phi, bins=edges)
    n_orders = np.asarray(orders)

    def cdf(xe, *par):
        return _cdf_unchecked(xe, np.asarray(par[0::2]), np.asarray(par[1::2]), n_orders)

    names = [f"{label}{n}" for n in orders for label in ("g", "phi")]
    start = []
    for est in azimuthal_harmonics(phi, orders):
        start += [est.amplitude, est.phase]
    cost = BinnedNLL(counts, edges, cdf, name=names)
    minuit = Minuit(cost, *start)
    minuit.migrad()
    minuit.hesse()

    values = np.array(minuit.values)
    errors = np.array(minuit.errors)
    g, ph = _canonical_harmonics(values[0::2], values[1::2])

    mu = counts.sum() * np.diff(_cdf_unchecked(edges, g, ph, n_orders))
    positive = counts > 0
    chi2 = 2.0 * float(np.sum(counts[positive] * np.log(counts[positive] / mu[positive])))
    ndof = int(bins) - 1 - n_par
    return HarmonicFit(
        orders=orders,
        amplitudes=tuple(float(v) for v in g),
        phases=tuple(float(v) for v in ph),
        sigma_amplitudes=tuple(float(v) for v in errors[0::2]),
        sigma_phases=tuple(float(v) for v in errors[1::2]),
        bin_edges=edges,
        counts=counts,
        n_events=int(counts.sum()),
        chi2=chi2,
        ndof=ndof,
        p_value=float(chi2_dist.sf(chi2, ndof)),
        valid=bool(minuit.valid and minuit.accurate),
    )
