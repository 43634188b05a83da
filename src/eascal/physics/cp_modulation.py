"""What a Characteristic Plane does to the azimuth distribution (Eq. 5-7, 9-11).

A Characteristic Plane (θ0, φ0) shifts every direction cosine by
(sinθ0 cosφ0, sinθ0 sinφ0) and turns a uniform azimuth into the quasi-sinusoidal
law of Eq. 5, with first harmonic g_1 = sinθ0 ⟨1/sinθ⟩, φ_1 = −φ0 (Eq. 7), in
the harmonic form of Eq. 8 (:mod:`eascal.physics.harmonics`). These are
predictions, no data:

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

import numpy as np

from eascal.errors import InputError
from eascal.frame import TWO_PI

__all__ = ["cp_azimuth_pdf", "cp_azimuth_pdf_first_order", "cp_azimuth_pdf_integrated_first_order", "cp_azimuth_pdf_integrated", "premodulation_mean_cosines", "first_harmonic_after_cp_step"]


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
    (docs/conventions.md §1, Eq. 4). With ψ = φ' − φ0 and r = sinθ0 / sinθ:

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

    Times 2π: 1 ± r at ψ = 0, π for r = 0.2; for r = 2, 2r at ψ = 0 and 0 at 90°:

    >>> (2 * np.pi * cp_azimuth_pdf([0.0, np.pi], np.pi / 6, np.arcsin(0.1), 0.0)).round(9).tolist()
    [1.2, 0.8]
    >>> (2 * np.pi * cp_azimuth_pdf([0.0, np.pi / 2], np.arcsin(0.05), np.arcsin(0.1), 0.0)).tolist()
    [4.0, 0.0]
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

    >>> [round(2 * np.pi * f(np.pi / 3, np.pi / 6, np.arcsin(0.1), 0.0), 6)   # r = 0.2, ψ = 60°
    ...  for f in (cp_azimuth_pdf_first_order, cp_azimuth_pdf)]
    [1.1, 1.101535]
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

    >>> round(2 * np.pi * cp_azimuth_pdf_integrated_first_order(0.0, np.arcsin(0.01), 0.0, 3.5), 9)
    1.035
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

    θ0 = 0.01 on the cos⁶θ law: normalised, g_1 just below Eq. 7's 0.01 · 35π/32 =
    0.034361, and g_2 ≈ 7θ0²/2:

    >>> from eascal.physics.zenith import ZenithLaw
    >>> grid = np.linspace(0.0, 2 * np.pi, 256, endpoint=False)
    >>> f = 2 * np.pi * cp_azimuth_pdf_integrated(grid, 0.01, 0.0, ZenithLaw())
    >>> [round(float(np.mean(f * np.cos(n * grid))) * min(n + 1, 2), 6) for n in (0, 1, 2)]
    [1.0, 0.034358, 0.00035]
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

    >>> [round(v, 12) for v in premodulation_mean_cosines(0.1, -np.pi / 2, 0.5)]  # peak North
    [0.0, 0.025]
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

    >>> first_harmonic_after_cp_step(0.05, 0.5, 2.0)    # one zenith: half of g_1 is left
    0.025
    """
    out = np.asarray(g1, dtype=float) * (1.0 - 0.5 * mean_sin * mean_inv_sin)
    return out if out.ndim else float(out)
