"""The pre-modulation step: a true first harmonic of the azimuth (Sec. 3.2).

When the true azimuth distribution has a first harmonic, the mean true
cosines (L, M) are not zero (Eq. 9) and a CP step that assumed them zero
leaves a first harmonic g1' = k g1 (Eq. 10-11). :func:`premodulation_step`
infers the change of (L, M) from the directions of a pass;
:func:`mean_cosines_covariance` is the error of the CP it leads to. The
driver (:mod:`eascal.calib.driver`) repeats the step until it settles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eascal.reco.moments import DirectionMoments


@dataclass(frozen=True)
class PremodulationUpdate:
    """One pre-modulation step: the change of (L, M) and what it rests on.

    ``k_l``, ``k_m`` are the responses used for the step (see
    :func:`premodulation_update`); ``k`` = 1 − ½⟨sinθ⟩⟨1/sinθ⟩ is the paper's
    Eq. 10-11 value of the same quantity, reported and used for the warning.

    Examples
    --------
    Two rings of uniform azimuth, sinθ = 0.2 and 0.6: no first harmonic, so
    no step, and k = 1 − ½ · 0.4 · (5 + 5/3)/2 = 1/3:

    >>> phi = np.tile(np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False), 2)
    >>> sin_theta = np.repeat([0.2, 0.6], 8)
    >>> u = premodulation_update(sin_theta * np.cos(phi), sin_theta * np.sin(phi))
    >>> round(abs(u.delta_l), 12), round(u.k, 12), round(u.k_l, 4), round(u.mean_sin_theta, 12)
    (0.0, 0.333333333333, 0.3333, 0.4)
    """

    delta_l: float
    delta_m: float
    k: float
    k_l: float
    k_m: float
    mean_sin_theta: float
    mean_inv_sin_theta: float


def first_harmonic_mismatch(l, m) -> tuple[float, float]:
    """(⟨sinθ⟩⟨cosφ⟩ − ⟨l⟩, ⟨sinθ⟩⟨sinφ⟩ − ⟨m⟩): zero for directions whose
    azimuth is independent of their zenith (Eq. 9).

    >>> phi = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)   # uniform azimuth
    >>> sin_theta = np.repeat([0.2, 0.6], 8)
    >>> l, m = sin_theta * np.cos(np.tile(phi, 2)), sin_theta * np.sin(np.tile(phi, 2))
    >>> [round(abs(v), 12) for v in first_harmonic_mismatch(l, m)]
    [0.0, 0.0]
    """
    l = np.asarray(l, dtype=float)
    return DirectionMoments.of(np.zeros(l.size, np.int8), l, m).mismatch()


def premodulation_step(moments: DirectionMoments) -> PremodulationUpdate:
    """Change of the assumed (L, M) = (⟨l⟩, ⟨m⟩) from the directions of a
    pass with the current calibration (He et al. 2007, Sec. 3.2).

    If the true azimuth is independent of the zenith, ⟨l⟩ = ⟨sinθ⟩⟨cosφ⟩ and
    ⟨m⟩ = ⟨sinθ⟩⟨sinφ⟩ (Eq. 9 with A1 = 2⟨cosφ⟩ = g1 cosφ1 and
    B1 = 2⟨sinφ⟩ = −g1 sinφ1). A residual CP shift s of the directions breaks
    this, because it moves the azimuth by ∝ s/sinθ: to first order the
    mismatch D = ⟨sinθ⟩⟨cosφ⟩ − ⟨l⟩ is k (L_true − L), with
    k = 1 − ½⟨sinθ⟩⟨1/sinθ⟩ (Eq. 10-11). The update is ΔL = D/k, likewise for
    M; from L = M = 0 the first one is the paper's g1 = g1'/k with Eq. 9
    (docs/conventions.md §3). Repeating it removes the higher-order remainder; its
    fixed point, D = 0, does not depend on k. With the zenith shape
    'sincos' the condition is D = ⟨cosφ⟩⟨sinθ h⟩/⟨h⟩ − ⟨l⟩ = 0 instead and
    k = 1 − ½⟨1/sinθ⟩⟨sinθ h⟩/⟨h⟩ (:mod:`eascal.reco.moments`).

    k is measured as the response of D to a shift of all directions by ±δ in
    the direction cosine (what a change of L by ±δ does to the next fit),
    k = −∂D/∂L by a central difference. To first order this is Eq. 10's k;
    unlike the sample mean of 1/sinθ, whose variance is infinite, the finite
    shift bounds what a near-vertical shower (sinθ ≲ δ) contributes, which
    makes k, and with it the step and its error, stable from sample to
    sample. δ = RESPONSE_SHIFT = 1e-3 moves ⟨1/sinθ⟩ of cos⁶θ by
    ~7δ/3.44 = 0.2 %.

    See :func:`premodulation_update` for an example.

    >>> from eascal.sim.simulation import simulate_directions
    >>> l, m, n = simulate_directions(200_000, seed=2)
    >>> step = premodulation_step(DirectionMoments.of(np.zeros(l.size, np.int8), l, m))
    >>> round(step.k, 2), round(step.mean_sin_theta, 2)   # Eq. 10-11: 0.262; ⟨sinθ⟩ = 0.4295
    (0.26, 0.43)
    """
    d_l, d_m = moments.mismatch()
    k_l, k_m = moments.response()
    mean_sin, mean_inv = moments.mean_sin_theta, moments.mean_inv_sin_theta
    return PremodulationUpdate(d_l / k_l, d_m / k_m,
                               1.0 - 0.5 * mean_inv * moments.shape_ratio(), k_l, k_m,
                               mean_sin, mean_inv)


def premodulation_update(l, m, shape: str = "flat") -> PremodulationUpdate:
    """:func:`premodulation_step` of the directions (l, m).

    Examples
    --------
    Directions of the paper's cos⁶θ sky with a uniform azimuth (k = 0.26,
    Eq. 10-11); a residual CP shift of 0.003 in l moves the update by −0.003:

    >>> from eascal.sim.simulation import simulate_directions
    >>> l, m, n = simulate_directions(200_000, seed=2)
    >>> before, after = premodulation_update(l, m), premodulation_update(l + 0.003, m)
    >>> round(after.delta_l - before.delta_l, 4), round(before.k, 2)
    (-0.003, 0.26)
    """
    l = np.asarray(l, dtype=float)
    return premodulation_step(DirectionMoments.of(np.zeros(l.size, np.int8), l, m, shape))


def mean_cosines_covariance(l, m, response=None, shape: str = "flat") -> np.ndarray:
    """Covariance of the error of the CP (a, b) (docs/conventions.md §4).

    Without the pre-modulation step (``response`` None) the error of
    a = ⟨l'⟩ − L is that of the sample mean of l: cov(l, m)/N. With it, the
    error is that of the fixed point of :func:`premodulation_step`,
    ε = (⟨l⟩ − ⟨sinθ⟩⟨cosφ⟩)/k, whose variance follows by the delta method
    from the influence q_i = l_i − ⟨cosφ⟩ sinθ_i − ⟨sinθ⟩ cosφ_i, with
    ``response`` = (k_l, k_m). This accounts for the correlation between the
    mean of l and the first harmonic, which a propagation of σ(g1') alone
    (docs/conventions.md §4) ignores.

    For the paper's sky, σ(⟨l⟩) = std(l)/√N with std(l) = √(⟨sin²θ⟩/2) = 1/3
    (⟨sin²θ⟩ = 2/9); the fixed point of the pre-modulation step costs 1.6×:

    >>> from eascal.sim.simulation import simulate_directions
    >>> l, m, n = simulate_directions(200_000, seed=2)
    >>> plain = mean_cosines_covariance(l, m)
    >>> fixed = mean_cosines_covariance(l, m, response=(0.26, 0.26))
    >>> round(float(np.sqrt(plain[0, 0] * l.size)), 3), round(float(np.sqrt(fixed[0, 0] / plain[0, 0])), 1)
    (0.333, 1.6)
    """
    l = np.asarray(l, dtype=float)
    moments = DirectionMoments.of(np.zeros(l.size, np.int8), l, m, shape)
    return cp_covariance(moments, response)


def cp_covariance(moments: DirectionMoments, response=None) -> np.ndarray:
    """Covariance of the CP (a, b) from the sufficient statistics of a pass:
    the sample mean of (l, m), or with ``response`` = (k_l, k_m) the
    pre-modulation fixed point (:func:`mean_cosines_covariance`).

    >>> l, m = np.array([0.1, -0.1, 0.3, -0.3]), np.array([0.2, -0.2, 0.0, 0.0])
    >>> cov = cp_covariance(DirectionMoments.of(np.zeros(4, np.int8), l, m))
    >>> (cov * 4).round(3).tolist()   # the sample covariance of (l, m), over N = 4
    [[0.067, 0.013], [0.013, 0.027]]
    """
    if response is None:
        return moments.lm_covariance()
    return moments.fixed_point_covariance(response)
