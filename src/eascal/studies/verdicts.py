"""Sampling distributions under which ``eascal paper`` judges a reproduced
number of He et al. (2007): the verdict logic of :mod:`eascal.studies.paper`.

A reproduced number disagrees with the paper (or with the statistical floor)
when its p-value under its *null*, the distribution it has when the
implementation is right, is below :data:`FALSE_ALARM_RATE`. Which null:

- :class:`Gaussian`: a sample mean of a finite-variance quantity (the CP).
- :class:`Rice`, :class:`HarmonicPhase`: amplitude and phase of an azimuthal
  harmonic (a Gaussian 2-vector), right at low signal-to-noise, where
  "value ± z σ" is not.
- :class:`Rayleigh`: a first harmonic whose true value is 0.
- :class:`FloorRms`: RMS(true − found) of a calibration at its floor, a
  generalised χ² of the floor's CP and residual terms (docs/method.md §6).
- :class:`InverseSineMean`: the sample mean of 1/sinθ, whose variance is
  infinite.

:func:`first_harmonic_sigma_after_cp_step` gives the σ of a first harmonic
measured after a CP step, which is not the √(2/N) of an untouched sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import integrate, optimize, special, stats

from eascal.frame import wrap_phase
from eascal.textformat import count

__all__ = ["FALSE_ALARM_RATE", "FloorRms", "Gaussian", "HarmonicPhase", "InverseSineMean", "Null",
           "Rayleigh", "Rice", "first_harmonic_sigma_after_cp_step", "inverse_sine_excess_cf"]

#: Probability that a correct implementation is marked "disagree" on one
#: reproduced number: the p-value below which it disagrees.
FALSE_ALARM_RATE = 1e-3


class Null:
    """Sampling distribution of a reproduced number under a correct
    implementation.

    Subclasses give ``cdf`` and ``sf``, a ``bracket`` that holds the
    acceptance bounds, and ``describe``. Two-sided nulls alarm in both tails
    (p = 2 min(F, 1 − F)); ``upper_only`` ones only above (p = 1 − F), for
    numbers that the paper states as bounds.

    Examples
    --------
    Two-sided p-values and acceptance bounds, here of :class:`Gaussian`:

    >>> null = Gaussian(0.0, 1.0)
    >>> round(null.p_value(1.959963984540054), 6), [round(v, 4) for v in null.acceptance()]
    (0.05, [-3.2905, 3.2905])
    >>> Null().describe()
    Traceback (most recent call last):
    ...
    NotImplementedError
    """

    upper_only = False

    def cdf(self, x):
        """P(value ≤ x) under the null."""
        raise NotImplementedError

    def sf(self, x):
        """P(value > x) under the null (subclasses compute it directly where
        1 − cdf would lose the digits of a small tail)."""
        return 1.0 - self.cdf(x)

    def bracket(self) -> tuple[float, float]:
        """An interval that holds the acceptance bounds of any α ≥ 1e-4."""
        raise NotImplementedError

    def describe(self) -> str:
        """The distribution and its parameters, for numbers.md."""
        raise NotImplementedError

    def p_value(self, x: float) -> float:
        """Probability, under the null, of a value at least as far out as
        ``x``.

        Parameters
        ----------
        x : float
            The reproduced number.

        Returns
        -------
        float
            1 − F(x) for an upper-only null, else 2 min(F(x), 1 − F(x)).
        """
        if self.upper_only:
            return float(self.sf(x))
        return float(min(1.0, 2.0 * min(self.cdf(x), self.sf(x))))

    def acceptance(self, alpha: float = FALSE_ALARM_RATE) -> tuple[float, float]:
        """The values whose p-value is at least ``alpha``.

        Parameters
        ----------
        alpha : float, optional
            False-alarm rate (default :data:`FALSE_ALARM_RATE`).

        Returns
        -------
        (float, float)
            The α/2 and 1 − α/2 quantiles, or (−inf, the 1 − α quantile) for
            an upper-only null.
        """
        lo, hi = self.bracket()
        upper = _root(lambda x: self.sf(x) - (alpha if self.upper_only else alpha / 2), lo, hi)
        if self.upper_only:
            return -np.inf, upper
        return _root(lambda x: self.cdf(x) - alpha / 2, lo, hi), upper


def _root(f, lo, hi) -> float:
    """The root of a monotone f on [lo, hi] (a quantile), to ~1e-12."""
    return float(optimize.brentq(f, lo, hi, xtol=1e-15, rtol=1e-12))


@dataclass(frozen=True)
class Gaussian(Null):
    """N(mean, sigma²), two-sided: a sample mean of a finite-variance
    quantity.

    Examples
    --------
    >>> null = Gaussian(1.0, 0.5)
    >>> float(null.cdf(1.0)), round(null.p_value(2.0), 6), null.describe()
    (0.5, 0.0455, 'Gaussian, σ = 0.5')
    """

    mean: float
    sigma: float

    def cdf(self, x):
        return stats.norm.cdf(x, self.mean, self.sigma)

    def sf(self, x):
        return stats.norm.sf(x, self.mean, self.sigma)

    def bracket(self):
        return self.mean - 40 * self.sigma, self.mean + 40 * self.sigma

    def describe(self):
        return f"Gaussian, σ = {self.sigma:.3g}"


@dataclass(frozen=True)
class Rice(Null):
    """Amplitude |v| of a Gaussian 2-vector v of length nu and per-component
    σ: an azimuthal harmonic amplitude g_n = √(A_n² + B_n²). Tends to
    N(nu, σ²) when nu ≫ σ, and keeps its upward bias σ²/2nu when not.

    Examples
    --------
    With ν = 0 it is Rayleigh's, F(x) = 1 − exp(−x²/2σ²):

    >>> round(float(Rice(0.0, 1.0).cdf(1.0)), 12) == round(1 - float(np.exp(-0.5)), 12)
    True
    """

    nu: float
    sigma: float

    def cdf(self, x):
        # (|v|/σ)² is non-central χ² with 2 degrees of freedom and
        # non-centrality (ν/σ)²: scipy's special function, without the cost
        # of building a frozen scipy.stats distribution per call.
        return special.chndtr(np.square(x / self.sigma), 2, (self.nu / self.sigma) ** 2)

    def bracket(self):
        return 0.0, self.nu + 40 * self.sigma

    def describe(self):
        return f"Rice, σ = {self.sigma:.3g} (ν/σ = {self.nu / self.sigma:.3g})"


@dataclass(frozen=True)
class HarmonicPhase(Null):
    """Direction of a Gaussian 2-vector (the offset-normal angle): the phase
    of a harmonic whose true amplitude is kappa per-component standard errors
    (κ = g/σ) and whose true phase is ``mean``. Two-sided in the wrapped
    deviation ψ ∈ (−π, π]; tends to N(mean, 1/κ²) when κ ≫ 1 and to uniform
    as κ → 0.

    Examples
    --------
    κ = 0 is uniform, P(|ψ| ≥ 3) = (π − 3)/π; at κ = 50 the bounds are the
    Gaussian's ±3.29/κ:

    >>> round(HarmonicPhase(0.0, 0.0).p_value(3.0), 9) == round(1 - 3 / np.pi, 9)
    True
    >>> [round(v, 3) for v in HarmonicPhase(0.0, 50.0).acceptance()]
    [-0.066, 0.066]
    """

    mean: float
    kappa: float

    def density(self, psi):
        """pdf of the deviation ψ: e^(−κ²/2)/2π + κ cosψ e^(−κ² sin²ψ/2)
        Φ(κ cosψ)/√(2π), written so that no factor overflows."""
        k = self.kappa
        c = k * np.cos(psi)
        return (np.exp(-0.5 * k * k) / (2 * np.pi)
                + c * np.exp(-0.5 * (k * np.sin(psi)) ** 2) * special.ndtr(c) / np.sqrt(2 * np.pi))

    def sf_abs(self, d: float) -> float:
        """P(|ψ| ≥ d) for d ∈ [0, π]."""
        if d >= np.pi:
            return 0.0
        # The density is peaked within ~1/κ of 0: give quad the scale.
        near = min(np.pi, d + 10.0 / max(self.kappa, 1e-3))
        tail = integrate.quad(self.density, d, near, epsabs=1e-15, epsrel=1e-10, limit=200)[0]
        if near < np.pi:
            tail += integrate.quad(self.density, near, np.pi, epsabs=1e-15, limit=200)[0]
        return float(min(1.0, 2.0 * tail))

    def deviation(self, x) -> float:
        return float(wrap_phase(x - self.mean))

    def p_value(self, x):
        return self.sf_abs(abs(self.deviation(x)))

    def acceptance(self, alpha=FALSE_ALARM_RATE):
        if self.sf_abs(np.pi - 1e-12) >= alpha:  # nearly uniform: nothing alarms
            return self.mean - np.pi, self.mean + np.pi
        d = _root(lambda d: self.sf_abs(d) - alpha, 0.0, np.pi - 1e-12)
        return self.mean - d, self.mean + d

    def describe(self):
        return f"offset-normal phase, κ = g/σ = {self.kappa:.3g}"


@dataclass(frozen=True)
class Rayleigh(Null):
    """Amplitude of a first harmonic whose true value is 0, each component of
    standard error sigma: P(g ≥ x) = exp(−x²/2σ²). Upper-only: "the
    modulation disappears".

    Examples
    --------
    >>> null = Rayleigh(1.0)
    >>> round(null.p_value(2.0), 12) == round(float(np.exp(-2.0)), 12)
    True
    >>> lo, hi = null.acceptance()            # hi = √(2 ln 1000)
    >>> float(lo), round(hi, 9) == round(float(np.sqrt(2 * np.log(1000))), 9)
    (-inf, True)
    """

    sigma: float
    upper_only = True

    def cdf(self, x):
        return -np.expm1(-0.5 * (x / self.sigma) ** 2)

    def sf(self, x):
        return np.exp(-0.5 * (x / self.sigma) ** 2)

    def bracket(self):
        return 0.0, 40 * self.sigma

    def describe(self):
        return f"Rayleigh, σ = {self.sigma:.3g} per component"


@dataclass(frozen=True)
class FloorRms(Null):
    """RMS(true − found) of a calibration at its statistical floor
    (docs/method.md §6).

    RMS² = w_cp χ²₂ + w_res χ²_d, independent: the CP error is a plane
    −(ε_a x̃ + ε_b ỹ)/c with (ε_a, ε_b) Gaussian, of equal variance and
    uncorrelated on a square grid (⟨x̃ỹ⟩ = 0, ⟨x̃²⟩ = ⟨ỹ²⟩) under an azimuth
    that is nearly uniform, so its two components share w_cp = cp²/2; the
    residual-step error is the mean timing noise projected off the planes,
    d = n − 3 components of w_res = residual²/d (n calibrated detectors).
    E[RMS²] = cp² + residual² = floor². With residual = 0 this is
    RMS/floor ~ √(χ²₂/2). Upper-only: the paper states a bound.

    Examples
    --------
    Without a residual term, P(RMS > floor) = e⁻¹:

    >>> round(float(FloorRms(1.0, 0.0, 7).sf(1.0)), 12) == round(float(np.exp(-1.0)), 12)
    True
    >>> null = FloorRms(1.0, 0.1, 7)
    >>> round(float(null.sf(0.0)), 12), round(null.p_value(1.0), 4)
    (1.0, 0.3716)
    """

    cp: float
    residual: float
    dof: int
    upper_only = True

    def sf(self, x):
        """P(RMS > x), in closed form.

        With E = w_cp χ²₂ (exponential) and R = w_res χ²_d ~ Gamma(d/2, θ),
        P(E + R > q) = P(R > q) + E[e^(−(q − R)/2w_cp); R ≤ q], and the
        expectation is a scaled regularised incomplete gamma function.
        """
        q = np.square(x)
        w = 0.5 * self.cp ** 2
        if self.residual == 0.0:
            return np.exp(-q / (2 * w))
        k, theta = 0.5 * self.dof, 2 * self.residual ** 2 / self.dof
        rho = theta / (2 * w)
        if rho >= 1.0:
            raise ValueError("the residual term dominates the floor: RMS² is then not "
                             "CP-dominated and this closed form does not hold")
        return (special.gammaincc(k, q / theta)
                + np.exp(-q / (2 * w) - k * np.log1p(-rho)) * special.gammainc(k, q * (1 - rho) / theta))

    def cdf(self, x):
        return 1.0 - self.sf(x)

    def bracket(self):
        return 0.0, 10 * np.hypot(self.cp, self.residual)

    def describe(self):
        return (f"generalised χ²: RMS² = {self.cp:.3g}²·χ²₂/2 + {self.residual:.2g}²·"
                f"χ²_{self.dof}/{self.dof}")


def inverse_sine_excess_cf(s, p: float):
    """E[e^(isX)] − 1 − isμ for X = 1/sinθ, θ ~ cos^pθ sinθ on [0, π/2], s > 0.

    X has the density f(x) = (p + 1)(1 − x⁻²)^((p−1)/2) x⁻³ on [1, ∞): a 1/x³
    tail, so an infinite variance. Its part c/x³ (c = p + 1) integrates in
    closed form, by parts twice,

        ∫₁^∞ (e^(isx) − 1 − isx)/x³ dx = ½(e^(is) − 1 − is) + ½ is(e^(is) − 1)
                                         − ½ s² (−Ci(s) + i(π/2 − Si(s))),

    and the rest, f − c/x³ = O(x⁻⁵), by Gauss–Legendre in u = 1/x.

    Parameters
    ----------
    s : ndarray
        Positive arguments.
    p : float
        Power of cosθ.

    Returns
    -------
    ndarray of complex

    Examples
    --------
    For p = 1, f(x) = 2/x³ and the closed form is all there is; against
    quadrature in u = 1/x:

    >>> from scipy import integrate
    >>> re = integrate.quad(lambda u: (np.cos(1 / u) - 1) * 2 * u, 0, 1, limit=500)[0]
    >>> im = integrate.quad(lambda u: (np.sin(1 / u) - 1 / u) * 2 * u, 0, 1, limit=500)[0]
    >>> z = complex(inverse_sine_excess_cf(np.array([1.0]), 1.0)[0])
    >>> round(z.real - re, 6), round(z.imag - im, 6)
    (0.0, 0.0)
    """
    c = p + 1.0
    s = np.asarray(s, dtype=float)
    si, ci = special.sici(s)
    e = np.exp(1j * s)
    tail = (0.5 * (e - 1 - 1j * s) + 0.5j * s * (e - 1)
            - 0.5 * s * s * (-ci + 1j * (0.5 * np.pi - si)))
    u, w = np.polynomial.legendre.leggauss(200)
    u, w = 0.5 * (u + 1.0), 0.5 * w
    rest = c * u * ((1.0 - u * u) ** (0.5 * (p - 1.0)) - 1.0)  # (f − c/x³) dx in u
    x = np.outer(s, 1.0 / u)
    return c * tail + (np.expm1(1j * x) - 1j * x) @ (rest * w)


@dataclass(frozen=True)
class InverseSineMean(Null):
    """Sample mean of 1/sinθ over n showers of the zenith law
    cos^pθ sinθ on [0, π/2], two-sided.

    The 1/x³ tail of 1/sinθ (near-vertical showers) gives the mean an infinite
    variance: it tends to a Gaussian of variance (p + 1) ln n/(2n) only
    logarithmically, and its upper tail stays far heavier (one shower with
    sinθ ≈ 1/(n y) moves it by y). The cdf is therefore the exact one,
    inverted from the characteristic function φ(t/n)ⁿ (Gil-Pelaez), with
    φ from :func:`inverse_sine_excess_cf`.

    Examples
    --------
    The paper's cos⁶θ (⟨1/sinθ⟩ = 3.4361) over 10⁴ showers: the scale
    √(7 ln n/2n), and acceptance bounds skewed upwards by the tail:

    >>> null = InverseSineMean(10_000, 6.0, 3.4361)
    >>> round(null.scale, 6), [round(v, 3) for v in null.acceptance()]
    (0.056777, [3.274, 4.281])
    """

    n: int
    p: float
    mean: float
    #: t grid of the inversion, in units of 1/scale (converged to 1e-6 in cdf).
    _T_MAX = 12.0
    _T_POINTS = 1000
    #: |mean − μ| in scales beyond which the cdf is the tail's (no aliasing).
    _Y_MAX = 200.0

    @property
    def scale(self) -> float:
        """√((p + 1) ln n/(2n)), the width the generalised CLT gives."""
        return float(np.sqrt(0.5 * (self.p + 1) * np.log(self.n) / self.n))

    def _cf(self):
        # The characteristic function of (mean − μ) on the t grid, cached on
        # the frozen instance (one evaluation per null).
        if "_grid" not in self.__dict__:
            t = np.linspace(0.0, self._T_MAX / self.scale, self._T_POINTS + 1)[1:]
            s = t / self.n
            z = 1j * s * self.mean + inverse_sine_excess_cf(s, self.p)
            object.__setattr__(self, "_grid", (t, np.exp(self.n * (np.log1p(z) - 1j * s * self.mean))))
        return self.__dict__["_grid"]

    def cdf(self, x):
        """Gil-Pelaez: F(y) = ½ − (1/π) ∫₀^∞ Im[e^(−ity) ψ(t)]/t dt, y = x − μ
        (trapezoid; the integrand tends to −y at t = 0 since E[y] = 0).

        The t grid aliases y with period 2π/Δt ≈ 520 scale, so beyond
        ±_Y_MAX scales the one-shower tail (p + 1)/(2 n y²) (above) and 0
        (below) are used instead; both are below 1e-5 there for any n.
        """
        y = x - self.mean
        if abs(y) > self._Y_MAX * self.scale:
            return 0.0 if y < 0 else 1.0 - 0.5 * (self.p + 1) / (self.n * y * y)
        t, psi = self._cf()
        f = np.imag(np.exp(-1j * t * y) * psi) / t
        integral = (t[1] - t[0]) * (-0.5 * y + f[:-1].sum() + 0.5 * f[-1])
        return float(min(1.0, max(0.0, 0.5 - integral / np.pi)))

    def bracket(self):
        # 1/sinθ ≥ 1 bounds the lower tail; above, P(mean − μ > 100 scale)
        # ≈ 1/(10⁴ ln n), far below any α/2 of interest.
        return max(1.0, self.mean - 40 * self.scale), self.mean + 100 * self.scale

    def describe(self):
        return (f"mean of the 1/x³-tailed 1/sinθ over {count(self.n)} showers (exact cdf; "
                f"scale {self.scale:.3g})")


def first_harmonic_sigma_after_cp_step(l, m) -> float:
    """Per-component standard error of the first harmonic of azimuths whose
    mean direction cosines a CP step has set.

    The step shifts every direction by the sample mean ε of (l, m), which
    moves A1 = (2/N) Σ cosφ by −⟨1/sinθ⟩ ε_a to first order (∂cosφ/∂l =
    sin²φ/sinθ). So A1 has the influence q = 2 cosφ − ⟨1/sinθ⟩ l, not 2 cosφ:
    for a uniform azimuth and the paper's law var(q) = ½(4 − 4K⟨sinθ⟩ +
    K²⟨sin²θ⟩) = 0.36 with K = ⟨1/sinθ⟩, against 2 without the step.

    Parameters
    ----------
    l, m : ndarray
        Direction cosines of the events after the step.

    Returns
    -------
    float
        √(½ (var q_A + var q_B)/N), q_B = 2 sinφ − ⟨1/sinθ⟩ m.

    Examples
    --------
    √0.36 = 0.6 per √N for the paper's sky (√2 without the step):

    >>> from eascal.sim.simulation import simulate_directions
    >>> l, m, _ = simulate_directions(200_000, seed=2)
    >>> round(first_harmonic_sigma_after_cp_step(l - l.mean(), m - m.mean()) * l.size ** 0.5, 2)
    0.6
    """
    rho = np.hypot(l, m)
    k = np.mean(1.0 / rho)
    q_a = 2 * l / rho - k * l
    q_b = 2 * m / rho - k * m
    return float(np.sqrt(0.5 * (np.var(q_a) + np.var(q_b)) / l.size))
