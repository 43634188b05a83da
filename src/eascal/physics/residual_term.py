"""The residual term of the statistical floor: one formula for ``calibrate``
(from the sums of its last pass) and for the planner (at the expected, or
in a quick simulation measured, hits and leverages).

- :func:`residual_term_variance`: σ²_res,j from per-detector time variances,
  hits, leverages and hit fractions (its derivation is in its Notes).
- :func:`measured_residual_inputs`: those inputs as one pass measures them.
- :func:`calibrated_residual_variance`: the term ``calibrate`` reports.
- :func:`mean_leverage`: λ_j of a pass, with a prior at the pooled value.

The floor it is part of, and the planner: :mod:`eascal.physics.floor`
(docs/conventions.md §4, docs/method.md §6).
"""

from __future__ import annotations

import numpy as np

from eascal.geometry import ArrayGeometry

__all__ = ["LEVERAGE_PRIOR_HITS", "residual_term_variance", "measured_residual_inputs",
           "calibrated_residual_variance", "mean_leverage"]

#: Pseudo-hits at the pooled leverage in each detector's sampled leverage
#: ratio (:func:`calibrated_residual_variance`): about the ratio of the
#: spread of one hit's leverage to the spread of λ_j between detectors, so
#: it weighs only where a detector has a handful of sampled hits.
LEVERAGE_PRIOR_HITS = 2.0


def residual_term_variance(time_variance, hits, hits2, leverage, hit_fraction, x, y,
                           ref=None) -> np.ndarray:
    """σ²_res,j, the variance of the non-planar part of each offset: the one
    formula of the residual term, for ``calibrate`` and for the planner.

    Parameters
    ----------
    time_variance : array_like
        s_j², the variance of one time of detector j, ns².
    hits, hits2 : array_like
        n_j = Σ w and Σ w² over j's hits in fitted events (both the hit
        count for unit weights; expected values for the planner).
    leverage : array_like
        λ_j = Σ w h / Σ w, the mean leverage h of j's hits in their events'
        fits (the diagonal of the fit's weighted hat matrix).
    hit_fraction : array_like
        P_j, the fraction of the fitted events in which j is hit.
    x, y : array_like
        Positions, m.
    ref : int, optional
        Index (into these arrays) of the reference detector of the gauge:
        the variance of Δ_j − Δ_ref is returned. None: the mean gauge.

    Returns
    -------
    ndarray
        σ²_res,j, ns², one per detector given.

    Notes
    -----
    The converged residual step (He et al. 2007, Eq. 3) is the least-squares
    solution of all events at once, A Δ = b (:mod:`eascal.solver`, docs/method.md
    §8), and for a common time variance s² the covariance of the non-planar part
    of Δ is s² A⁺. A is dense; its diagonal is exact and cheap, A_jj = n_j − κ_j
    with κ_j = λ_j n_j (unit weights). For hit patterns independent between
    detectors, to first order in the leverages,

        E[A] = N (Ď − Ď X (Xᵀ Ď X)⁻¹ Xᵀ Ď),   N Ď_j = D_j = n_j − (1 − P_j) κ_j,

    X = [1, x, y]: the right diagonal, and the null space exactly {1, x, y}.
    Its pseudo-inverse on the complement of {1, x, y} is exactly
    Q⊥ Ď⁻¹ Q⊥ / N, Q⊥ = I − H and H the projector onto {1, x, y} over the
    detectors given (Ď⁻¹ is a generalised inverse; the Penrose conditions
    hold with Q⊥ X = 0). Hence (docs/method.md §6)

        σ²_res,j = [Q⊥ diag(c) Q⊥]_jj = c_j (1 − 2 H_jj) + Σ_k H_jk² c_k,
        c_k = s_k² / D_k.

    With every unit hit (P = 1, D = n) it is s²(1 − H_jj)/n, exact; where the
    showers light small patches (P_j → 0) c_j → s²/A_jj. The part of D_j
    beyond A_jj, P_j κ_j, is the coupling of the detectors through the event
    fits that a per-detector std(r)/√n misses (docs/method.md §6, "Known limits"
    (a)). For a weighted fit the variance of a weighted mean of n_eff =
    (Σw)²/Σw² times enters, c_k = s_k² (Σw²/Σw)/D_k; for detectors of different
    s_k the formula is first order. ``sum(H_jk² c_k)`` is qᵀ(Σ c_k q_k q_kᵀ)q
    with q an orthonormal basis of {1, x, y}: O(n) for any array.

    Examples
    --------
    Four corners of a square, 100 unit hits each, every event hitting all:
    s²(1 − H_jj)/n with H_jj = 3/4.

    >>> residual_term_variance([1.0] * 4, [100] * 4, [100] * 4, [0.75] * 4, [1.0] * 4,
    ...                        [0, 1, 0, 1], [0, 0, 1, 1]).tolist()
    [0.0025, 0.0025, 0.0025, 0.0025]
    """
    s2, n, n2, lam, p = (np.asarray(v, dtype=float)
                         for v in (time_variance, hits, hits2, leverage, hit_fraction))
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    c = s2 * n2 / (n * n * (1.0 - (1.0 - p) * lam))
    q, _ = np.linalg.qr(np.column_stack((np.ones(x.size), x - x.mean(), y - y.mean())))
    hq = q @ (q.T @ (c[:, None] * q))            # row j: Σ_k c_k H_jk q_k
    variance = c * (1.0 - 2.0 * np.einsum("ij,ij->i", q, q)) + np.einsum("ij,ij->i", hq, q)
    if ref is None:
        return variance
    # Δ_j − Δ_ref: C_jj − 2 C_jr + C_rr, C_jr = c_j δ_jr − (c_j + c_r) H_jr + Σ_k H_jk c_k H_kr.
    h_r = q @ q[ref]
    cross = -(c + c[ref]) * h_r + hq @ q[ref]
    cross[ref] += c[ref]
    relative = np.maximum(variance - 2.0 * cross + variance[ref], 0.0)
    relative[ref] = 0.0          # exactly, not to the rounding
    return relative


def calibrated_residual_variance(stats, geometry: ArrayGeometry, used, ref=None) -> np.ndarray:
    """The residual term σ²_res,j that ``calibrate`` reports (solver 'iterate'),
    from the sums of its last pass (:class:`eascal.calibration.PassStatistics`).

    :func:`residual_term_variance` with, per calibrated detector,
    s_j² = Σ w (r − r̄)² / (Σ w (1 − λ_j)) (the leverage removed:
    E[Σ w r²] = s² A_jj), λ_j from the pass's leverage sample and P_j its
    hits over the fitted events. λ_j is the sample's ratio Σ w h / Σ w with
    LEVERAGE_PRIOR_HITS pseudo-hits at the pooled ratio of all detectors: a
    detector with few sampled hits then gets neither no leverage nor, from a
    few 3-hit events (h = 1, r = 0), a leverage of 1 and an infinite s_j².
    ``ref``: index of the reference detector in the geometry, or None (mean
    gauge). NaN for the detectors not ``used``.

    Examples
    --------
    The four corners of :func:`residual_term_variance`'s example, as pass
    sums with s² = 1 and λ = 3/4; the fifth detector is not used:

    >>> from types import SimpleNamespace
    >>> from eascal.geometry import ArrayGeometry
    >>> g = ArrayGeometry([1, 2, 3, 4, 5], [0, 1, 0, 1, 5], [0, 0, 1, 1, 5])
    >>> full = np.full(5, 100.0)
    >>> stats = SimpleNamespace(sum_w=full, sum_w2=full, count=full, sum_wr=0 * full,
    ...                         sum_wr2=25 + 0 * full, lever_w=full, lever_wh=75 + 0 * full,
    ...                         moments=SimpleNamespace(n_ok=100))
    >>> calibrated_residual_variance(stats, g, [True] * 4 + [False]).round(6).tolist()
    [0.0025, 0.0025, 0.0025, 0.0025, nan]
    """
    idx = np.flatnonzero(used)
    s2, n, n2, lam, p = measured_residual_inputs(stats, idx)
    r = None if ref is None else int(np.searchsorted(idx, ref))
    out = np.full(geometry.n_detectors, np.nan)
    out[idx] = residual_term_variance(s2, n, n2, lam, p, geometry.x[idx], geometry.y[idx], r)
    return out


def measured_residual_inputs(stats, idx) -> tuple:
    """The inputs of :func:`residual_term_variance` that a pass measures for
    the detectors ``idx``: (s_j², n_j, Σw², λ_j, P_j), as
    :func:`calibrated_residual_variance` describes them (``calibrate``'s
    residual term, and the planner's from a quick simulation).

    >>> from types import SimpleNamespace
    >>> full = np.full(2, 100.0)
    >>> stats = SimpleNamespace(sum_w=full, sum_w2=full, count=full, sum_wr=0 * full,
    ...                         sum_wr2=25 + 0 * full, lever_w=full, lever_wh=75 + 0 * full,
    ...                         moments=SimpleNamespace(n_ok=200))
    >>> [v.tolist() for v in measured_residual_inputs(stats, np.arange(2))]
    [[1.0, 1.0], [100.0, 100.0], [100.0, 100.0], [0.75, 0.75], [0.5, 0.5]]
    """
    n, n2, count = stats.sum_w[idx], stats.sum_w2[idx], stats.count[idx]
    # Σ w (r − r̄)²: the offsets' own last change, r̄, is not noise.
    rss = np.maximum(stats.sum_wr2[idx] - stats.sum_wr[idx] ** 2 / n, 0.0)
    lam = mean_leverage(stats, idx)
    with np.errstate(invalid="ignore", divide="ignore"):
        # λ = 1 only if every event has 3 hits: nothing is then measured.
        s2 = np.where(lam < 1.0, rss / (n * (1.0 - lam)), 0.0)
    return s2, n, n2, lam, count / stats.moments.n_ok


def mean_leverage(stats, idx) -> np.ndarray:
    """λ_j = Σ w h / Σ w of the detectors ``idx`` from the leverage sample of
    a pass (:class:`eascal.reco.passes.PassStatistics`), with
    LEVERAGE_PRIOR_HITS pseudo-hits at the pooled ratio of all of them (see
    :func:`calibrated_residual_variance`; also the expected residual
    variance σ²(1 − λ_j) of the health check, :mod:`eascal.calib.health`).
    A pass without a leverage sample (``lever_w`` None) gives every
    detector the pooled value.

    >>> from types import SimpleNamespace
    >>> full = np.full(2, 100.0)
    >>> stats = SimpleNamespace(sum_w=full, count=full, lever_w=np.array([10.0, 0.0]),
    ...                         lever_wh=np.array([5.0, 0.0]), moments=SimpleNamespace(n_ok=50))
    >>> mean_leverage(stats, np.arange(2)).round(4).tolist()    # the second: the pooled 0.5
    [0.5, 0.5]
    """
    n, count = stats.sum_w[idx], stats.count[idx]
    if stats.lever_w is None:    # a pass without the sample (the 'cg' solver's fused pass)
        sampled_w = sampled_wh = np.zeros(idx.size)
    else:
        sampled_w, sampled_wh = stats.lever_w[idx], stats.lever_wh[idx]
    if sampled_w.sum() > 0:
        pooled = sampled_wh.sum() / sampled_w.sum()
    else:   # no event sampled: the mean leverage of unit weights, 3 per event
        pooled = 3.0 * stats.moments.n_ok / count.sum()
    prior_w = LEVERAGE_PRIOR_HITS * n / count          # in units of j's mean weight
    return (sampled_wh + prior_w * pooled) / (sampled_w + prior_w)
