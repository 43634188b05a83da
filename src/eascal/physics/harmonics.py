"""Azimuthal harmonic analysis (Eq. 8).

An azimuth distribution is written as in the paper's Eq. 8 (docs/conventions.md §2)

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

What a Characteristic Plane does to these harmonics is predicted by
:mod:`eascal.physics.cp_modulation` (Eq. 5-7, 9-11).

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
    "fit_harmonics_binned",
]

#: Events per chunk in :func:`azimuthal_harmonics`: a few MB of work arrays.
_CHUNK = 1 << 18


# ---------------------------------------------------------------- estimators
@dataclass(frozen=True)
class HarmonicEstimate:
    """Unbinned estimate of one azimuthal harmonic (docs/conventions.md §2).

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

    >>> est = azimuthal_harmonics([0.0, np.pi / 2], orders=(1,))[0]    # peak between the two
    >>> est.A, est.B, est.phase == -np.pi / 4, round(est.rayleigh_probability, 6)    # 1/e
    (1.0, 1.0, True, 0.367879)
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
    """Harmonic orders as a tuple of distinct positive ints.

    Examples
    --------
    >>> check_orders(np.array([1.0, 2.0])), check_orders(3)
    ((1, 2), (3,))
    >>> check_orders([1, 1])
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: harmonic orders must be distinct positive integers, not [1, 1]
    """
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
    (docs/conventions.md §2). Applied to reconstructed azimuths under a CP it measures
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

    >>> (h1,) = azimuthal_harmonics(np.array([0.5, 0.5, 0.0, 1.0, 1.5]) * np.pi, orders=(1,))
    >>> round(h1.amplitude, 12), round(h1.phase / np.pi, 12)   # 2/5, peak at −φ_1 = π/2
    (0.4, -0.5)
    """
    phi = _check_azimuths(phi)
    orders = check_orders(orders)
    sums = np.zeros((max(orders) + 1, 5))
    for start in range(0, phi.size, _CHUNK):
        x = phi[start:start + _CHUNK]
        _add_harmonic_sums(sums, np.cos(x), np.sin(x), orders)
    return harmonic_estimates(sums, phi.size, orders)


def harmonics_of_directions(l, m, orders=(1, 2, 3)) -> list[HarmonicEstimate]:
    """:func:`azimuthal_harmonics` of the azimuths of directions (l, m),
    without computing the angles: cos φ = l/sinθ, sin φ = m/sinθ.

    Directions with l = m = 0 (vertical, no azimuth) are left out.

    >>> l, m = [0.0, 0.1, 0.0, -0.3, 0.0, 0.0], [0.0, 0.0, 0.2, 0.0, -0.1, 0.05]  # vertical + 5
    >>> [(h.n_events, round(h.amplitude, 12)) for h in harmonics_of_directions(l, m, (1,))]
    [(5, 0.4)]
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
    return harmonic_estimates(sums, n_events, orders)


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


def harmonic_estimates(sums, n_events, orders) -> list[HarmonicEstimate]:
    """HarmonicEstimate of each order from the sums of its cosines and sines.

    ``sums[n]`` holds (Σc, Σs, Σc², Σs², Σcs) of c = cos nφ, s = sin nφ over
    ``n_events`` azimuths (the sums :func:`azimuthal_harmonics` accumulates, and
    :class:`eascal.reco.moments.DirectionMoments` merges across chunks).

    >>> phi = np.array([0.0, 0.5 * np.pi, np.pi, 1.5 * np.pi, 0.5 * np.pi])
    >>> c, s = np.cos(phi), np.sin(phi)
    >>> sums = np.zeros((2, 5)); sums[1] = (c.sum(), s.sum(), c @ c, s @ s, c @ s)
    >>> h = harmonic_estimates(sums, phi.size, (1,))[0]
    >>> round(h.amplitude, 3), round(h.phase, 3)     # g1 = 2/5, peak at π/2
    (0.4, -1.571)
    """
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

    >>> rayleigh_probability([0.0, 0.2], 100).round(6).tolist()     # 1 and 1/e
    [1.0, 0.367879]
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
    if g.ndim != 1 or g.shape != ph.shape:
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
    grid = np.linspace(0.0, TWO_PI, 64 * int(n.max(initial=0)) + 512, endpoint=False)
    if np.min(_pdf_unchecked(grid, g, ph, n)) < -1e-12:
        raise InputError("these harmonic amplitudes make the azimuth density negative")


def harmonic_pdf(phi, amplitudes=(), phases=(), orders=None, *, harmonics=None, check=True):
    """Azimuth density of Eq. 8: 1/2π [1 + Σ g_n cos(nφ + φ_n)].

    Parameters
    ----------
    phi : float or array_like
        Azimuths (rad); the density is 2π-periodic.
    amplitudes, phases : sequence of float
        g_n and φ_n (rad); none at all gives the uniform 1/2π.
    orders : sequence of int, optional
        The order n of each amplitude; default 1, 2, …, len(amplitudes).
    harmonics : sequence, optional
        Instead of the three above: (n, g_n, φ_n) triples, or dicts with ``order``,
        ``amplitude``, ``phase`` (:meth:`HarmonicEstimate.to_dict`, the summary JSON).
    check : bool, optional
        Raise if the density dips below 0 (default); truncated estimates may dip.

    Returns
    -------
    float or ndarray
        Density in 1/rad.

    Raises
    ------
    eascal.InputError
        If ``check`` and the density is negative on a fine grid of [0, 2π), a
        term is not finite, or the harmonics are given both ways.

    Examples
    --------
    >>> 2 * math.pi * harmonic_pdf(0.0, harmonics=[(1, 0.5, 0.0), (2, 0.1, math.pi)])
    1.4
    """
    if harmonics is not None:
        if np.size(amplitudes) or np.size(phases) or orders is not None:
            raise InputError("give the harmonics or their amplitudes and phases, not both")
        terms = [(h["order"], h["amplitude"], h["phase"]) if isinstance(h, dict) else tuple(h)
                 for h in harmonics]
        orders, amplitudes, phases = [list(t) for t in zip(*terms)] if terms else (None, (), ())
    g, ph, n = _harmonic_terms(amplitudes, phases, orders)
    if check:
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

    >>> harmonic_cdf([0.0, np.pi, 2 * np.pi], [0.5], [-np.pi / 2]).round(9).tolist()  # ½ + g/π
    [0.0, 0.659154943, 1.0]
    """
    g, ph, n = _harmonic_terms(amplitudes, phases, orders)
    _check_non_negative(g, ph, n)
    out = _cdf_unchecked(phi, g, ph, n)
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

    >>> fit = fit_harmonics_binned(np.random.default_rng(2).uniform(0, 2 * np.pi, 10_000), (1, 2), 36)
    >>> grid = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    >>> fit.ndof, fit.n_events, round(float(np.mean(fit.model(grid))) * 2 * np.pi, 12)
    (31, 10000, 1.0)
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

    33,000 azimuths of g_1 = 0.2 peaking at 1 rad (φ_1 = −1), drawn by rejection:

    >>> rng = np.random.default_rng(1)
    >>> phi = rng.uniform(0.0, 2 * np.pi, 40_000)
    >>> fit = fit_harmonics_binned(phi[rng.random(phi.size) < (1 + 0.2 * np.cos(phi - 1.0)) / 1.2])
    >>> [round(v, 3) for v in fit.amplitudes + fit.sigma_amplitudes + fit.phases + fit.sigma_phases]
    [0.206, 0.008, -1.014, 0.037]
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
