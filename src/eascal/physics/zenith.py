"""The zenith-angle law of the showers: pdf ∝ cos^p θ sinθ on [0, θmax].

The paper's fast simulations (Sec. 2.1, 3.1) draw θ from this law with p = 6;
its moments enter the Characteristic Plane relations: ⟨1/sinθ⟩ scales the
first harmonic of the CP modulation (Eq. 7), ⟨sinθ⟩ the mean direction cosines
of a pre-modulated sky (Eq. 9), and both the factor

    k = 1 − ½ ⟨sinθ⟩ ⟨1/sinθ⟩

that the CP step leaves on a pre-modulation (Eq. 10, 11).

With u = cosθ the law is a power law, pdf(u) ∝ u^p on [cos θmax, 1], so the
cdf, its inverse and every moment ⟨sin^k θ⟩ are closed forms (the last through
the regularised incomplete beta function); nothing here is a fit or a table.

References
----------
H.H. He, P. Bernardini, A.K. Calabrese Melcarne, S.Z. Chen, Astropart. Phys. 27
(2007) 528, arXiv:physics/0701291.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import special

from eascal.errors import InputError

__all__ = ["ZenithLaw"]


def _log_cos(theta):
    """log cosθ to full relative precision on [0, π/2].

    Near the zenith cosθ rounds to 1 and log(cosθ) loses its digits;
    ½ log1p(−sin²θ) keeps them. Near the horizon the direct form is the
    accurate one.
    """
    theta = np.asarray(theta, dtype=float)
    near_zenith = theta < np.pi / 4.0
    with np.errstate(divide="ignore"):  # log(cos π/2) = −inf is the exact limit
        return np.where(
            near_zenith, 0.5 * np.log1p(-np.sin(theta) ** 2), np.log(np.cos(theta))
        )


@dataclass(frozen=True)
class ZenithLaw:
    """Zenith-angle law pdf(θ) ∝ cos^p θ sinθ on [0, θmax].

    Parameters
    ----------
    p : float, optional
        Power of cosθ, p > −1 (default 6, the paper's law of Sec. 2.1).
    theta_max : float, optional
        Largest zenith angle (rad), 0 < θmax ≤ π/2 (default π/2).

    Raises
    ------
    eascal.InputError
        If p ≤ −1 or θmax is outside (0, π/2], or either is not finite.

    Notes
    -----
    For p = 6 and θmax = π/2 (docs/conventions.md §2): mode arctan(1/√6) = 22.21°,
    ⟨sinθ⟩ = 35π/256, ⟨1/sinθ⟩ = 35π/32 = 3.436, ⟨sin²θ⟩ = 2/9. The variance
    of 1/sinθ is infinite for every p (pdf ∝ θ near the zenith), so sample
    means of 1/sinθ converge slowly; prefer :attr:`mean_inv_sin`.

    Examples
    --------
    The moments of the paper's law against their closed forms:

    >>> law = ZenithLaw()
    >>> ratios = law.mean_sin / (35 * np.pi / 256), law.mean_inv_sin / (35 * np.pi / 32)
    >>> [round(float(v), 12) for v in (*ratios, 9 * law.mean_sin2)]
    [1.0, 1.0, 2.0]
    >>> round(float(np.degrees(law.mode)), 2), round(float(law.premodulation_k), 6)  # 1 − 1225π²/16384
    (22.21, 0.262069)
    """

    p: float = 6.0
    theta_max: float = math.pi / 2.0

    def __post_init__(self):
        p = float(self.p)
        theta_max = float(self.theta_max)
        if not math.isfinite(p) or p <= -1.0:
            raise InputError(f"zenith law: the power p must be > -1, not {self.p}")
        # A small tolerance lets π/2 computed in another way through.
        if not math.isfinite(theta_max) or not 0.0 < theta_max <= math.pi / 2.0 + 1e-15:
            raise InputError(
                f"zenith law: theta_max must be in (0, pi/2] rad, not {self.theta_max}"
            )
        object.__setattr__(self, "p", p)
        object.__setattr__(self, "theta_max", min(theta_max, math.pi / 2.0))

    # ------------------------------------------------------------ helpers
    @property
    def _cos_max(self) -> float:
        # cos(π/2) is 6e-17, not 0: keep the closed forms exact at the default.
        return 0.0 if self.theta_max == math.pi / 2.0 else math.cos(self.theta_max)

    @property
    def _norm_fraction(self) -> float:
        """1 − cos^(p+1) θmax: (p+1) times the integral of cos^p θ sinθ."""
        if self._cos_max == 0.0:
            return 1.0
        # −expm1 keeps full precision when θmax is small and c^(p+1) ≈ 1.
        return -math.expm1((self.p + 1.0) * float(_log_cos(self.theta_max)))

    def _mean_sin_power(self, k: float) -> float:
        """⟨sin^k θ⟩ in closed form.

        With t = cos²θ, ∫ cos^p θ sin^(k+1) θ dθ over [0, θmax] is
        ½ ∫ t^(a−1) (1 − t)^(b−1) dt over [cos²θmax, 1], a = (p+1)/2,
        b = k/2 + 1, i.e. ½ B(a, b) I_{sin²θmax}(b, a). The normalisation is
        the same expression with k = 0.
        """
        a = 0.5 * (self.p + 1.0)
        b = 0.5 * k + 1.0
        s2 = 1.0 if self._cos_max == 0.0 else math.sin(self.theta_max) ** 2
        # B(a, 1) = 1/a, and I_{sin²θmax}(1, a) is the normalisation fraction.
        integral = math.exp(special.betaln(a, b)) * special.betainc(b, a, s2)
        return a * integral / self._norm_fraction

    # -------------------------------------------------------- distribution
    def pdf(self, theta):
        """Probability density in θ (1/rad); 0 outside [0, θmax].

        Parameters
        ----------
        theta : float or array_like
            Zenith angles (rad).

        Returns
        -------
        float or ndarray

        >>> round(ZenithLaw().pdf(np.pi / 3) / (7 / 64 * 3 ** 0.5 / 2), 12)   # 7 cos⁶θ sinθ
        1.0
        >>> ZenithLaw(6.0, np.pi / 4).pdf(np.pi / 3)
        0.0
        """
        theta = np.asarray(theta, dtype=float)
        inside = (theta >= 0.0) & (theta <= self.theta_max)
        t = np.where(inside, theta, 0.0)
        with np.errstate(divide="ignore"):  # p < 0: the density diverges at π/2
            dens = (self.p + 1.0) / self._norm_fraction * np.cos(t) ** self.p * np.sin(t)
        out = np.where(inside, dens, 0.0)
        return out if out.ndim else float(out)

    def cdf(self, theta):
        """Cumulative probability P(θ' ≤ θ) = (1 − cos^(p+1) θ) / (1 − cos^(p+1) θmax).

        Parameters
        ----------
        theta : float or array_like
            Zenith angles (rad); clipped to [0, θmax].

        Returns
        -------
        float or ndarray

        >>> ZenithLaw().cdf(np.pi / 3), 1 - 0.5 ** 7
        (0.9921875, 0.9921875)
        """
        theta = np.clip(np.asarray(theta, dtype=float), 0.0, self.theta_max)
        num = -np.expm1((self.p + 1.0) * _log_cos(theta))
        out = np.where(theta >= self.theta_max, 1.0, num / self._norm_fraction)
        return out if out.ndim else float(out)

    def ppf(self, u):
        """Inverse of :meth:`cdf`, exact.

        cos^(p+1) θ = 1 − u (1 − cos^(p+1) θmax); θ is taken as
        atan2(sinθ, cosθ) with 1 − cos²θ from expm1, which keeps the relative
        precision both near the zenith and near θmax.

        Parameters
        ----------
        u : float or array_like
            Probabilities in [0, 1].

        Returns
        -------
        float or ndarray
            Zenith angles (rad) in [0, θmax].

        >>> round(ZenithLaw().ppf(1 - 0.5 ** 7) / (np.pi / 3), 12)
        1.0
        """
        u = np.asarray(u, dtype=float)
        if np.any(~((u >= 0.0) & (u <= 1.0))):
            raise InputError("zenith law: ppf needs probabilities in [0, 1]")
        with np.errstate(divide="ignore"):  # u (1 − c^(p+1)) = 1 → cosθ = 0
            log_cos = np.log1p(-u * self._norm_fraction) / (self.p + 1.0)
        cos_t = np.exp(log_cos)
        sin_t = np.sqrt(-np.expm1(2.0 * log_cos))
        out = np.minimum(np.arctan2(sin_t, cos_t), self.theta_max)
        return out if out.ndim else float(out)

    def sample(self, n: int, rng) -> np.ndarray:
        """Draw n zenith angles (rad) by inverting the cdf.

        Parameters
        ----------
        n : int
            Number of angles.
        rng : numpy.random.Generator or int
            Generator (or seed for one).

        Returns
        -------
        ndarray of shape (n,)

        ⟨sinθ⟩ of 100,000 draws (σ = 0.0006) against the closed form 35π/256:

        >>> law = ZenithLaw()
        >>> round(float(np.mean(np.sin(law.sample(100_000, rng=1)))), 3), round(float(law.mean_sin), 3)
        (0.43, 0.43)
        """
        if int(n) != n or n < 0:
            raise InputError(f"zenith law: cannot draw {n} angles")
        rng = np.random.default_rng(rng)
        return np.asarray(self.ppf(rng.random(int(n))), dtype=float).reshape(int(n))

    # ------------------------------------------------------------- moments
    @property
    def mean_sin(self) -> float:
        """⟨sinθ⟩, which scales the mean direction cosines of Eq. 9."""
        return self._mean_sin_power(1.0)

    @property
    def mean_inv_sin(self) -> float:
        """⟨1/sinθ⟩, which scales the CP first harmonic of Eq. 7."""
        return self._mean_sin_power(-1.0)

    @property
    def mean_sin2(self) -> float:
        """⟨sin²θ⟩ = ⟨l² + m²⟩."""
        return self._mean_sin_power(2.0)

    @property
    def mode(self) -> float:
        """Most probable zenith angle (rad).

        d/dθ (cos^p θ sinθ) = cos^(p−1) θ (cos²θ − p sin²θ) vanishes at
        tan²θ = 1/p; for p ≤ 0 the density rises up to θmax.
        """
        if self.p <= 0.0:
            return self.theta_max
        return min(math.atan(1.0 / math.sqrt(self.p)), self.theta_max)

    @property
    def premodulation_k(self) -> float:
        """k = 1 − ½ ⟨sinθ⟩ ⟨1/sinθ⟩, the factor of Eq. 11 (g1' = k g1)."""
        return 1.0 - 0.5 * self.mean_sin * self.mean_inv_sin
