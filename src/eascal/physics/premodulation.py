"""The pre-modulation an efficiency model makes: predictions and detected directions.

Predictions for the showers a model (:mod:`eascal.physics.efficiency`) lets
through, by numerical quadrature over the zenith law of the incident
showers, no sampling:

- :func:`predicted_harmonics`: g_n, φ_n of Eq. 8 for all zeniths;
- :func:`predicted_harmonics_by_zenith`: the same per zenith bin (the
  zenith-resolved check: Eq. 8 assumes one g_1 for all θ, the geomagnetic
  model does not);
- :func:`predicted_mean_cosines`: ⟨l⟩, ⟨m⟩ (Eq. 9 needs no θ-independence here);
- :func:`predicted_premodulation_bias`: where the paper's pre-modulation step
  (Sec. 3.2, Eq. 9–11; ``calibrate(premodulation='auto')``) ends up when the
  first harmonic depends on θ, and its bias on (L, M).

:func:`sample_detected_directions` draws detected directions by
accept–reject in plain NumPy (tests, documentation).

References
----------
H.H. He, P. Bernardini, A.K. Calabrese Melcarne, S.Z. Chen, Astropart. Phys. 27
(2007) 528, arXiv:physics/0701291, Sec. 3.2 and 3.3.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from eascal.errors import InputError
from eascal.frame import TWO_PI, wrap_phase
from eascal.physics.efficiency import model_efficiency
from eascal.physics.harmonics import check_orders

#: Points of the trapezoid rule over φ in the predictions. The rule is exact for
#: the harmonics of p = 2 and spectrally accurate for any smooth ε.
_N_PHI_QUADRATURE = 512


def _zenith_range(zenith_law, theta_range):
    theta_max = float(zenith_law.theta_max)
    if theta_range is None:
        return 0.0, theta_max
    lo, hi = (float(v) for v in theta_range)
    if not (0.0 <= lo < hi) or not (math.isfinite(lo) and math.isfinite(hi)):
        raise InputError(f"zenith range {theta_range!r}: need 0 <= low < high (rad)")
    return lo, min(hi, theta_max)


def _moments(model, zenith_law, orders, lo, hi):
    """Integrals over θ in [lo, hi] of p(θ) times φ-averages of ε·(…).

    Returns a dict of ∫p ε̄, ∫p ⟨ε cos nφ⟩, ∫p ⟨ε sin nφ⟩ (per order),
    ∫p sinθ⟨ε cosφ⟩, ∫p sinθ⟨ε sinφ⟩, ∫p sinθ ε̄, ∫p ε̄/sinθ, where ⟨·⟩ is
    the mean over φ (trapezoid rule on a periodic grid) and p the pdf of the
    incident zenith law.
    """
    from scipy.integrate import quad_vec

    phi = np.arange(_N_PHI_QUADRATURE) * (TWO_PI / _N_PHI_QUADRATURE)
    n_max = max(max(orders), 1)
    k = np.arange(1, n_max + 1)[:, None]
    cos_n, sin_n = np.cos(k * phi), np.sin(k * phi)

    def integrand(theta):
        eps = np.broadcast_to(np.asarray(model_efficiency(model, theta, phi), dtype=float),
                              phi.shape)
        mean = eps.mean()
        c = (cos_n * eps).mean(axis=1)
        s = (sin_n * eps).mean(axis=1)
        # Gauss-Kronrod nodes are interior, so sinθ > 0; pdf ∝ sinθ near the
        # zenith keeps pdf/sinθ finite.
        st = max(math.sin(theta), 1e-300)
        w = float(zenith_law.pdf(theta))
        return w * np.concatenate(([mean], c, s, [st * c[0], st * s[0], st * mean, mean / st]))

    # quad_vec's error norm is the max over the vector: absolute 1e-13 on
    # quantities of order 1e-2 … 1 is ample.
    value, _ = quad_vec(integrand, lo, hi, epsabs=1e-13, epsrel=1e-11, limit=500)
    out = {"norm": value[0], "cos": value[1:1 + n_max], "sin": value[1 + n_max:1 + 2 * n_max]}
    out["l"], out["m"], out["sin_theta"], out["inv_sin_theta"] = value[1 + 2 * n_max:]
    return out


@dataclass(frozen=True)
class PredictedHarmonics:
    """Eq. 8 harmonics of the detected azimuths predicted by a model.

    Attributes
    ----------
    orders : tuple of int
    amplitudes, phases : tuple of float
        g_n ≥ 0 and φ_n in (−π, π] (docs/conventions.md §2).
    A, B : tuple of float
        Expectations of the unbinned estimators A_n = 2⟨cos nφ⟩ and
        B_n = 2⟨sin nφ⟩ (:func:`eascal.physics.harmonics.azimuthal_harmonics`).
    theta_range : (float, float)
        The zenith range (rad) of the showers it describes.
    detected_fraction : float
        Fraction of all incident showers that are in the range and detected,
        ∫ p(θ) ε̄(θ) dθ over the range.
    """

    orders: tuple
    amplitudes: tuple
    phases: tuple
    A: tuple
    B: tuple
    theta_range: tuple
    detected_fraction: float

    def as_harmonics(self) -> tuple:
        """((n, g_n, φ_n), …): the ``harmonics`` format of SimulationConfig.

        >>> from eascal.physics.efficiency import EastWestModulation
        >>> from eascal.physics.zenith import ZenithLaw
        >>> predicted_harmonics(EastWestModulation(0.02, 0.5), ZenithLaw(), (2,)).as_harmonics()
        ((2, 0.02, 0.5),)
        """
        return tuple(zip(self.orders, self.amplitudes, self.phases))

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


def _harmonics_from(mom, orders, lo, hi) -> PredictedHarmonics:
    norm = mom["norm"]
    a = tuple(float(2.0 * mom["cos"][n - 1] / norm) for n in orders)
    b = tuple(float(2.0 * mom["sin"][n - 1] / norm) for n in orders)
    g = tuple(math.hypot(x, y) for x, y in zip(a, b))
    ph = tuple(float(wrap_phase(math.atan2(-y, x))) for x, y in zip(a, b))
    return PredictedHarmonics(tuple(orders), g, ph, a, b, (lo, hi), float(norm))


def predicted_harmonics(model, zenith_law, orders=(1, 2, 3), *,
                        theta_range=None) -> PredictedHarmonics:
    """Eq. 8 harmonics of the azimuths of detected showers, by quadrature.

    Incident showers follow ``zenith_law`` in θ and are uniform in φ; each is
    detected with probability ε(θ, φ). The detected azimuth density is
    f(φ) ∝ ∫ p(θ) ε(θ, φ) dθ, and

        A_n = 2 ∫∫ p ε cos nφ / ∫∫ p ε,   B_n = 2 ∫∫ p ε sin nφ / ∫∫ p ε,
        g_n = √(A_n² + B_n²),   φ_n = atan2(−B_n, A_n)   (docs/conventions.md §2).

    φ by the trapezoid rule on 512 points (exact for the p = 2 model), θ by
    adaptive Gauss–Kronrod (scipy ``quad_vec``).

    Parameters
    ----------
    model : efficiency model or sequence of them (product)
    zenith_law : eascal.physics.zenith.ZenithLaw
        Law of the *incident* zenith (anything with ``pdf`` and ``theta_max``).
    orders : sequence of int, optional
    theta_range : (float, float), optional
        Only showers with θ in this range (rad); default all.

    Returns
    -------
    PredictedHarmonics

    Examples
    --------
    >>> from eascal.physics.efficiency import GeomagneticEfficiency
    >>> from eascal.physics.zenith import ZenithLaw
    >>> h = predicted_harmonics(GeomagneticEfficiency(0.0, 1.0, -1.0), ZenithLaw(), (1, 2))
    >>> [round(g, 4) for g in h.amplitudes], [round(p, 4) for p in h.phases]
    ([0.0298, 0.0047], [1.5708, 3.1416])
    """
    orders = check_orders(orders)
    lo, hi = _zenith_range(zenith_law, theta_range)
    return _harmonics_from(_moments(model, zenith_law, orders, lo, hi), orders, lo, hi)


def predicted_harmonics_by_zenith(model, zenith_law, theta_edges, orders=(1, 2)) -> list:
    """:func:`predicted_harmonics` in each zenith bin [edges[i], edges[i+1]).

    The zenith-resolved check of Sec. 3.2's assumption: for θ-independent
    pre-modulation every bin has the same g_n, φ_n. For
    :class:`~eascal.physics.efficiency.GeomagneticEfficiency` g1 grows ∝ sinθ cosθ.

    Parameters
    ----------
    model : efficiency model or sequence of them
    zenith_law : eascal.physics.zenith.ZenithLaw
    theta_edges : array_like
        Strictly increasing bin edges (rad), within [0, θmax].
    orders : sequence of int, optional

    Returns
    -------
    list of PredictedHarmonics
        One per bin; ``detected_fraction`` is the bin's share of all incident
        showers, so fractions over bins add up to the total acceptance.

    Examples
    --------
    >>> from eascal.physics.efficiency import GeomagneticEfficiency
    >>> from eascal.physics.zenith import ZenithLaw
    >>> bins = predicted_harmonics_by_zenith(GeomagneticEfficiency(0.0, 1.0, -1.0), ZenithLaw(),
    ...                                      [0.0, 0.5, 1.0], (1,))
    >>> [round(h.amplitudes[0], 4) for h in bins]  # g1 grows with θ
    [0.0233, 0.0396]
    """
    edges = np.asarray(theta_edges, dtype=float)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0.0) or edges[0] < 0.0:
        raise InputError("zenith bins: the edges must be >= 0 and strictly increasing")
    if edges[-1] > float(zenith_law.theta_max) + 1e-12:
        raise InputError("zenith bins: the last edge is beyond the zenith law's theta_max")
    return [predicted_harmonics(model, zenith_law, orders, theta_range=(lo, hi))
            for lo, hi in zip(edges[:-1], edges[1:])]


def predicted_mean_cosines(model, zenith_law, *, theta_range=None):
    """⟨l⟩, ⟨m⟩ of the detected showers, by quadrature.

    ⟨l⟩ = ∫∫ p ε sinθ cosφ / ∫∫ p ε and likewise ⟨m⟩ with sinφ. This is the
    exact mean, with no assumption on how the modulation depends on θ; Eq. 9
    (⟨l⟩ = ½ g1 cosφ1 ⟨sinθ⟩) equals it only when it does not.

    Returns
    -------
    (mean_l, mean_m) : tuple of float

    Examples
    --------
    >>> from eascal.physics.efficiency import EastWestModulation
    >>> from eascal.physics.zenith import ZenithLaw
    >>> all(abs(v) < 1e-12 for v in predicted_mean_cosines(EastWestModulation(0.02), ZenithLaw()))
    True
    """
    lo, hi = _zenith_range(zenith_law, theta_range)
    mom = _moments(model, zenith_law, (1,), lo, hi)
    return float(mom["l"] / mom["norm"]), float(mom["m"] / mom["norm"])


@dataclass(frozen=True)
class PremodulationBias:
    """What the Sec. 3.2 pre-modulation step makes of a model's sky.

    All means are over the *detected* showers.

    Attributes
    ----------
    mean_l, mean_m : float
        True ⟨l⟩, ⟨m⟩: the (L, M) a perfect calibration would use.
    eq9_l, eq9_m : float
        Eq. 9 with the true integrated first harmonic, ⟨sinθ⟩⟨cosφ⟩ and
        ⟨sinθ⟩⟨sinφ⟩ (= ½ g1 cosφ1 ⟨sinθ⟩, −½ g1 sinφ1 ⟨sinθ⟩).
    mean_sin, mean_inv_sin : float
        ⟨sinθ⟩, ⟨1/sinθ⟩.
    k : float
        1 − ½⟨sinθ⟩⟨1/sinθ⟩ (Eq. 11).
    estimated_l, estimated_m : float
        The (L, M) the step ends at, to first order:
        ⟨l⟩ + (⟨sinθ⟩⟨cosφ⟩ − ⟨l⟩)/k, likewise for m. The paper's one step
        (g1 = g1'/k, then Eq. 9) and eascal's iterated one
        (:func:`eascal.calib.premodulation.premodulation_update`, fixed point
        ⟨sinθ⟩⟨cosφ⟩ = ⟨l⟩ on the reconstructed directions) give the same.
    bias_l, bias_m : float
        estimated − true: the CP (a, b) the calibration is left with, in
        direction cosine; offsets get a plane −(bias_l x + bias_m y)/c.

    Examples
    --------
    The paper's cos⁶θ sky: ⟨sinθ⟩ = 0.4295, ⟨1/sinθ⟩ = 3.436, k = 0.262:

    >>> from eascal.physics.efficiency import EastWestModulation
    >>> from eascal.physics.zenith import ZenithLaw
    >>> b = predicted_premodulation_bias(EastWestModulation(0.02), ZenithLaw())
    >>> round(b.mean_sin, 4), round(b.mean_inv_sin, 3), round(b.k, 3)
    (0.4295, 3.436, 0.262)
    >>> b.to_dict()["k"] == b.k
    True
    """

    mean_l: float
    mean_m: float
    eq9_l: float
    eq9_m: float
    mean_sin: float
    mean_inv_sin: float
    k: float
    estimated_l: float
    estimated_m: float
    bias_l: float
    bias_m: float

    def to_dict(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}


def predicted_premodulation_bias(model, zenith_law) -> PremodulationBias:
    """Bias of the pre-modulation step (Sec. 3.2) when g1 depends on θ.

    The step assumes the true azimuth is independent of θ, so that
    ⟨l⟩ = ⟨sinθ⟩⟨cosφ⟩ (Eq. 9). It finds the (L, M) for which the
    reconstructed directions satisfy that. A residual CP s of the directions
    changes the mismatch D = ⟨sinθ⟩⟨cosφ⟩ − ⟨l⟩ by −k s to first order (Eq. 7,
    10, 11), so it ends at s = D_true/k: L = ⟨l⟩ + D_true/k. With a first
    harmonic g1(θ) of constant phase φ1,
    D_true = ½ cosφ1 (⟨sinθ⟩⟨g1⟩ − ⟨g1 sinθ⟩) = −½ cosφ1 cov(g1, sinθ):
    zero when g1 does not depend on θ, and ≠ 0 for the geomagnetic model.

    Parameters
    ----------
    model : efficiency model or sequence of them
    zenith_law : eascal.physics.zenith.ZenithLaw
        Law of the incident zenith.

    Returns
    -------
    PremodulationBias

    Examples
    --------
    >>> from eascal.physics.efficiency import EastWestModulation
    >>> from eascal.physics.zenith import ZenithLaw
    >>> bias = predicted_premodulation_bias(EastWestModulation(0.02), ZenithLaw())
    >>> round(bias.k, 4), abs(bias.bias_l) < 1e-12  # no first harmonic: no bias
    (0.2621, True)
    """
    lo, hi = _zenith_range(zenith_law, None)
    mom = _moments(model, zenith_law, (1,), lo, hi)
    norm = mom["norm"]
    mean_l, mean_m = mom["l"] / norm, mom["m"] / norm
    mean_cos, mean_sin_phi = mom["cos"][0] / norm, mom["sin"][0] / norm
    mean_sin, mean_inv = mom["sin_theta"] / norm, mom["inv_sin_theta"] / norm
    k = 1.0 - 0.5 * mean_sin * mean_inv
    eq9_l, eq9_m = mean_sin * mean_cos, mean_sin * mean_sin_phi
    est_l = mean_l + (eq9_l - mean_l) / k
    est_m = mean_m + (eq9_m - mean_m) / k
    return PremodulationBias(*(float(v) for v in (
        mean_l, mean_m, eq9_l, eq9_m, mean_sin, mean_inv, k, est_l, est_m,
        est_l - mean_l, est_m - mean_m)))


@dataclass(frozen=True, eq=False)
class SampledDirections:
    """Arrival directions of detected showers (rad, docs/conventions.md §1).

    Examples
    --------
    >>> d = SampledDirections(np.array([np.pi / 2, 0.0]), np.array([0.0, 1.0]), n_drawn=3)
    >>> np.round(d.l, 12).tolist(), np.round(d.m, 12).tolist(), np.round(d.n, 12).tolist()
    ([1.0, 0.0], [0.0, 0.0], [0.0, 1.0])
    """

    theta: np.ndarray
    phi: np.ndarray
    #: Incident showers drawn to get these (acceptance = len / n_drawn).
    n_drawn: int

    @property
    def l(self) -> np.ndarray:
        return np.sin(self.theta) * np.cos(self.phi)

    @property
    def m(self) -> np.ndarray:
        return np.sin(self.theta) * np.sin(self.phi)

    @property
    def n(self) -> np.ndarray:
        return np.cos(self.theta)


def sample_detected_directions(n, model, zenith_law, rng) -> SampledDirections:
    """Draw n detected showers by accept–reject, in plain NumPy.

    Each incident shower has θ from ``zenith_law`` and φ uniform, and is kept
    with probability ε(θ, φ) (≤ 1 for every model here, so the bound is 1).
    A rejected shower is replaced by a new (θ, φ) pair, so the detected
    zenith law is p(θ) ε̄(θ), as :func:`predicted_harmonics` assumes.

    Parameters
    ----------
    n : int
        Number of detected showers.
    model : efficiency model or sequence of them
    zenith_law : eascal.physics.zenith.ZenithLaw
    rng : numpy.random.Generator or int
        Generator or seed.

    Returns
    -------
    SampledDirections

    Examples
    --------
    >>> from eascal.physics.efficiency import EastWestModulation
    >>> from eascal.physics.zenith import ZenithLaw
    >>> sample = sample_detected_directions(1000, EastWestModulation(0.02), ZenithLaw(), 1)
    >>> sample.theta.size, sample.n_drawn >= 1000
    (1000, True)
    """
    if int(n) != n or n < 0:
        raise InputError(f"cannot draw {n} directions")
    n = int(n)
    rng = np.random.default_rng(rng)
    thetas, phis, have, drawn = [], [], 0, 0
    while have < n:
        # Every model here accepts ≳ 90 %; a batch is capped to bound memory.
        acceptance = max(have / drawn, 1e-3) if have else 0.9
        batch = min(max(1024, int(1.05 * (n - have) / acceptance)), 1 << 22)
        theta = zenith_law.sample(batch, rng)
        phi = TWO_PI * rng.random(batch)
        keep = np.flatnonzero(rng.random(batch) < model_efficiency(model, theta, phi))
        if have + keep.size >= n:
            keep = keep[:n - have]
            drawn += int(keep[-1]) + 1 if keep.size else batch  # up to the n-th detected one
        else:
            drawn += batch
        thetas.append(theta[keep])
        phis.append(phi[keep])
        have += keep.size
    theta = np.concatenate(thetas) if thetas else np.empty(0)
    phi = np.concatenate(phis) if phis else np.empty(0)
    return SampledDirections(theta, phi, int(drawn))
