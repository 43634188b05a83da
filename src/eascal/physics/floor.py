"""The statistical-floor planner: how many showers a calibration needs.

When to use it
--------------
*Before* there are data, or before simulating them: to decide how many
showers (how long a run) a target timing precision needs on a given array,
zenith law, time resolution and hit probability, with or without the
pre-modulation step; and to see which term limits it, the sky (CP term) or
the timing (residual term). It predicts, without simulating anything, the
floor that :func:`eascal.calib.calibrate` will report
(``CalibrationResult.floor_ns``, docs/conventions.md §4): the RMS over detectors of
the per-detector statistical errors in the mean gauge. Once there are data,
the floor that ``calibrate`` reports from them is the number to quote; this
module is the plan. ``eascal plan`` (:mod:`eascal.cli.plan`) is its command
line and prints it as a table.

- :func:`expected_floor`: the floor and its terms at N showers.
- :func:`events_needed`: the smallest N whose floor is ≤ a target.
- :func:`plan_summary`: both, with the detectors a calibration's ``min_hits``
  would drop.

The formulas (docs/conventions.md §4, docs/method.md §6)
------------------------------------------------
Positions x̃_j, ỹ_j are relative to the centroid of the calibrated detectors
(the mean gauge of ``calibrate``); c = 0.299792458 m/ns; N_fit is the number
of fitted events (those with ≥ 3 hits, see "hit statistics" below).

**CP term.** The CP step makes the mean reconstructed cosines equal (L, M),
so the calibration errs by the plane −(ε_a x̃ + ε_b ỹ)/c, ε being the error
of that mean. With ``premodulation="none"``

    cov(ε) = V/N_fit,   V = ½⟨sin²θ⟩ 1 + Σ_fit,

½⟨sin²θ⟩ = var(l) = var(m) for a uniform azimuth, and Σ_fit the covariance of
the per-event fit error of (l, m) from the time jitter σ_t (below). Then
σ_CP,j² = (x̃_j, ỹ_j) cov(ε) (x̃_j, ỹ_j)ᵀ / c².

With ``premodulation="auto"`` ε is the error of the fixed point of
:func:`eascal.calib.premodulation.premodulation_update`, F = ⟨l⟩ − ⟨sinθ⟩⟨cosφ⟩ = 0
on the calibrated directions (likewise for m with sinφ):

1. A residual shift e of all directions (l → l + e) changes ⟨cosφ⟩ by
   e⟨sin²φ/sinθ⟩ = ½e⟨1/sinθ⟩ and ⟨sinθ⟩ only at O(e g1), so F changes by
   k e with k = 1 − ½⟨sinθ⟩⟨1/sinθ⟩ (Eq. 10-11). At the fixed point
   F(true) + k e = 0: the error of L is e = −F(true)/k.
2. F is a smooth function of three sample means, of l, sinθ and cosφ. By the
   delta method var F = var(q)/N with the influence (the gradient of F,
   (1, −⟨cosφ⟩, −⟨sinθ⟩), applied to each event)

       q = l − ⟨cosφ⟩ sinθ − ⟨sinθ⟩ cosφ.

3. Under isotropy (⟨cosφ⟩ = 0, φ independent of θ) q = cosφ (sinθ − ⟨sinθ⟩),
   so var(q) = ⟨cos²φ⟩ var(sinθ) = ½ var(sinθ), and

       σ_ε = √(½ var(sinθ)) / (|k| √N_fit)   per coordinate.

   This is what ``calibration.mean_cosines_covariance`` estimates from the
   sample. For cos⁶θ: √(0.0377/2)/0.262 = 0.524 = 1.57 × std(l) = 1.57/3.
   A pre-modulation g1 = 0.05, g2 = 0.02 (Sec. 3.2) changes var(q) by
   ⟨cos²φ⟩ − ⟨cosφ⟩² − ½ = O(g2, g1²), < 0.4 %: ignored.

The planner takes ⟨sinθ⟩, ⟨sin²θ⟩ and ⟨1/sinθ⟩ from the zenith law in closed
form (:class:`eascal.physics.zenith.ZenithLaw`); ``calibrate`` uses sample means of
the reconstructed directions. The smearing of the directions by the fit
changes ⟨1/sinθ⟩ (a Rice mean, √(π/2)/σ · e^(−u²/4) I0(u²/4) at
u = sinθ/σ) by < 1e-4 relative for σ_fit ≤ 0.01: ignored.

**Per-event fit noise.** For a flat array the plane fit of n hits with time
jitter σ_t gives cov(l, m) = (c σ_t)² S⁻¹, S the centred 2×2 moment matrix of
the hit detectors' (x, y), i.e. ≈ (c σ_t)²/(n var_x) per coordinate. We use
the expected S over the hit patterns, E[S] ≈ Σ q_j d_j d_jᵀ −
Σ q_j(1 − q_j) d_j d_jᵀ / n̄ (q_j: the probability that j is hit in a fitted
event, d_j from the q-weighted centroid, n̄ = Σ q_j), and S⁻¹ ≈ E[S]⁻¹:
exact with every unit hit; with partial hits Jensen's inequality makes it
a little low (by ~var(n)/n̄², 2 % at P = 0.3 on 100 units). Heights are
ignored (the fit of a non-flat array differs at the order of its slopes).
For the paper's array it is (0.3 m)²/13200 m² = 6.8e-6 against var(l) = 1/9:
it is included but never matters. With ``auto`` the same noise enters q
through l, sinθ and cosφ; linearising (δcosφ = (sin²φ δl − sinφcosφ δm)/sinθ)
and averaging over φ gives, per coordinate,

    Σ_xx (1 − ⟨s⟩⟨1/s⟩ + ⅜⟨s⟩²⟨1/s²⟩) + Σ_yy ⅛⟨s⟩²⟨1/s²⟩,   s = sinθ,

(cov term Σ_xy (1 − ⟨s⟩⟨1/s⟩ + ¼⟨s⟩²⟨1/s²⟩)). ⟨1/s²⟩ diverges
logarithmically (pdf ∝ θ at the zenith), where the linearisation fails
anyway: 1/s is replaced by w = s/(s² + 2σ_fit²) in both moments (numerical
integrals over the law), which keeps each variance ≥ 0 (it is the φ-average
of a square). For the paper's array this adds 0.2 % to var(q) at P = 1; it
becomes a crude guess only when σ_fit approaches the typical sinθ.

**Residual term.** :func:`residual_term_variance`, the formula ``calibrate``
uses, at the expected hits and leverages: with e_j the probability that j is
hit in a fitted event (N e_j its expected hits), q_j = e_j/f and
h_j = 1/n̄_j + d_jᵀ E[S]⁻¹ d_j the leverage of j in its fits (n̄_j the mean
hits of a fitted event that includes j),

    σ²_res,j = [Q⊥ diag(c) Q⊥]_jj,   c_j = σ_t² / (N e_j (1 − (1 − q_j) h_j)),

Q⊥ = I − H, H the projector onto {1, x, y} over the calibrated detectors:
the non-planar part of the global least-squares solution that the residual
step converges to (its derivation is in that function). With every unit hit
it is σ_t²(1 − H_jj)/N, exact, and the mean of H_jj over detectors is 3/D
(the "h ≈ 3/n" of docs/method.md §6); for a uniform hit probability h_j ≈
3/n̄ and the RMS over detectors is ≈ σ_t √((1 − 3/D)/(N P (1 − (1 − P) 3/n̄))),
8 % above a per-detector std(r_j)/√n_j at P = 0.3, which misses the
coupling of the detectors through the event fits (docs/method.md §6, "Known
limits" (a)). The term is small next to the CP term.

**Total.** σ_j = √(σ_CP,j² + σ_res,j²) (the two are orthogonal, H versus
I − H); the floor is the RMS of σ_j over the calibrated detectors. Every term
is ∝ 1/√N, so floor(N) = floor(1)/√N and the N needed for a target T is
⌈floor(1)²/T²⌉ (:func:`events_needed` checks the neighbours for rounding).

**Hit statistics.** With hit probabilities P_j (independent), an event is
fitted when it has ≥ 3 hits; the chance of that, f, and e_j =
P_j · P(≥ 2 other hits) follow exactly from the count distribution
(truncated at 3, by a forward and a backward recursion). N_fit = f N;
q_j = e_j/f. Detectors with P_j = 0 are not calibrated (NaN), as
``calibrate`` reports them ``no_hits``.

Check (the paper's Sec. 3.1 scenario: 10 × 10 units on 40 × 40 m², cos⁶θ,
10⁶ showers, 1 ns jitter, every unit hit): CP term (1/3)·10⁻³·√264 m/c =
0.01807 ns, residual term √(1 − 0.03) ns/10³ = 0.00098 ns, floor 0.0181 ns;
with ``auto`` 0.0284 ns (docs/method.md §6; ``eascal demo``, seed 1,
measures 0.0181 and 0.0285).

What it does not model: a reference-detector gauge (the mean gauge only),
event cuts other than "≥ 3 hits", detectors dropped for too few hits
(``calibrate``'s ``min_hits``: :func:`plan_summary` lists the detectors whose
expected hits fall below it), a zenith-dependent azimuth, and the
sample fluctuations of the quantities ``calibrate`` estimates (std(l): ~0.4/√N
relative; the sample k with ``auto``: a few % at 10⁴-10⁵ showers, because
⟨1/sinθ⟩ has an infinite variance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eascal.errors import InputError
from eascal.frame import C_M_PER_NS
from eascal.geometry import ArrayGeometry
from eascal.physics.zenith import ZenithLaw

__all__ = ["FloorPrediction", "expected_floor", "events_needed", "plan_summary",
           "residual_term_variance", "calibrated_residual_variance", "mean_leverage"]

#: Pseudo-hits at the pooled leverage in each detector's sampled leverage
#: ratio (:func:`calibrated_residual_variance`): about the ratio of the
#: spread of one hit's leverage to the spread of λ_j between detectors, so
#: it weighs only where a detector has a handful of sampled hits.
LEVERAGE_PRIOR_HITS = 2.0


@dataclass(frozen=True, eq=False)
class FloorPrediction:
    """The statistical floor expected at ``n_events`` showers.

    Attributes
    ----------
    total_ns, cp_ns, residual_ns : float
        The floor (RMS over the calibrated detectors of σ_j) and the RMS of its
        CP and residual terms.
    sigma_ns, sigma_cp_ns, sigma_residual_ns : ndarray
        Per detector (NaN for detectors that are never hit).
    expected_hits : ndarray
        Expected hits of each detector in fitted events.
    calibrated : ndarray of bool
        Detectors with a hit probability > 0.
    cp_covariance : ndarray (2, 2)
        Covariance of the CP error (ε_a, ε_b) at ``n_events``.
    coordinate_sd : tuple of float
        Per-event standard deviation of the CP coordinates (√V_xx, √V_yy):
        std(l) without pre-modulation, std(q)/|k| with it.
    fit_noise_sd : tuple of float
        Per-event fit error of (l, m) from the jitter.
    k : float or None
        1 − ½⟨sinθ⟩⟨1/sinθ⟩ of the law, with ``premodulation='auto'``.
    fitted_fraction : float
        Probability that an event has ≥ 3 hits.
    hits_per_event : float
        Mean hits of a fitted event.
    n_events, zenith_law, jitter_ns, hit_probability, premodulation, geometry
        The inputs used (``hit_probability`` per detector).

    Examples
    --------
    >>> from eascal.geometry import ArrayGeometry
    >>> p = expected_floor(ArrayGeometry.square_grid(3, side=20.0), 10000)
    >>> p.hits_per_event, p.fitted_fraction, p.k
    (9.0, 1.0, None)
    >>> sorted(p.to_dict())
    ['cp_ns', 'derived', 'detectors', 'floor_ns', 'inputs', 'n_events', 'residual_ns']
    """

    total_ns: float
    cp_ns: float
    residual_ns: float
    sigma_ns: np.ndarray
    sigma_cp_ns: np.ndarray
    sigma_residual_ns: np.ndarray
    expected_hits: np.ndarray
    calibrated: np.ndarray
    cp_covariance: np.ndarray
    coordinate_sd: tuple
    fit_noise_sd: tuple
    k: float | None
    fitted_fraction: float
    hits_per_event: float
    n_events: int
    zenith_law: ZenithLaw
    jitter_ns: float
    hit_probability: np.ndarray
    premodulation: str
    geometry: ArrayGeometry

    def to_dict(self) -> dict:
        """Plain numbers and lists, for the JSON of ``eascal plan``."""
        law = self.zenith_law
        return {
            "n_events": self.n_events, "floor_ns": self.total_ns, "cp_ns": self.cp_ns,
            "residual_ns": self.residual_ns,
            "inputs": {"n_detectors": self.geometry.n_detectors,
                       "zenith_index": law.p, "theta_max_deg": math.degrees(law.theta_max),
                       "jitter_ns": self.jitter_ns, "premodulation": self.premodulation,
                       "hit_probability": (float(self.hit_probability[0])
                                           if np.all(self.hit_probability == self.hit_probability[0])
                                           else self.hit_probability)},
            "derived": {"coordinate_sd": list(self.coordinate_sd),
                        "fit_noise_sd": list(self.fit_noise_sd), "k": self.k,
                        "fitted_fraction": self.fitted_fraction,
                        "hits_per_event": self.hits_per_event,
                        "sigma_a": math.sqrt(self.cp_covariance[0, 0]),
                        "sigma_b": math.sqrt(self.cp_covariance[1, 1])},
            "detectors": {"detector_id": self.geometry.detector_id, "sigma_ns": self.sigma_ns,
                          "sigma_cp_ns": self.sigma_cp_ns,
                          "sigma_residual_ns": self.sigma_residual_ns,
                          "expected_hits": self.expected_hits},
        }


# ------------------------------------------------------ the residual term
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
    n, n2, count = stats.sum_w[idx], stats.sum_w2[idx], stats.count[idx]
    # Σ w (r − r̄)²: the offsets' own last change, r̄, is not noise.
    rss = np.maximum(stats.sum_wr2[idx] - stats.sum_wr[idx] ** 2 / n, 0.0)
    lam = mean_leverage(stats, idx)
    with np.errstate(invalid="ignore", divide="ignore"):
        # λ = 1 only if every event has 3 hits: nothing is then measured.
        s2 = np.where(lam < 1.0, rss / (n * (1.0 - lam)), 0.0)
    r = None if ref is None else int(np.searchsorted(idx, ref))
    out = np.full(geometry.n_detectors, np.nan)
    out[idx] = residual_term_variance(s2, n, n2, lam, count / stats.moments.n_ok,
                                      geometry.x[idx], geometry.y[idx], r)
    return out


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


# ------------------------------------------------------------- internals
@dataclass(frozen=True, eq=False)
class _Unit:
    """Everything at N = 1: variances scale as 1/N."""

    var_cp: np.ndarray          # per detector, ns², NaN where not calibrated
    var_res: np.ndarray
    hits: np.ndarray            # expected hits per shower, per detector
    used: np.ndarray
    cov: np.ndarray             # CP error covariance, N = 1 (per fitted fraction)
    coordinate_var: np.ndarray  # V (2×2), per fitted event
    fit_cov: np.ndarray         # Σ_fit (2×2)
    k: float | None
    fitted: float
    hits_per_event: float
    law: ZenithLaw
    jitter_ns: float
    prob: np.ndarray
    premodulation: str
    geometry: ArrayGeometry

    def floor2(self) -> float:
        """floor² at N = 1."""
        return float(np.mean(self.var_cp[self.used] + self.var_res[self.used]))

    def floor_at(self, n_events: int) -> float:
        """The floor at N, √(floor(1)²/N): the one expression that both
        :func:`expected_floor` and :func:`events_needed` use."""
        return math.sqrt(self.floor2() / n_events)

    def at(self, n_events: int) -> FloorPrediction:
        cp, res = self.var_cp / n_events, self.var_res / n_events
        u = self.used
        return FloorPrediction(
            total_ns=self.floor_at(n_events),
            cp_ns=float(np.sqrt(np.mean(cp[u]))), residual_ns=float(np.sqrt(np.mean(res[u]))),
            sigma_ns=np.sqrt(cp + res), sigma_cp_ns=np.sqrt(cp), sigma_residual_ns=np.sqrt(res),
            expected_hits=self.hits * n_events, calibrated=u.copy(),
            cp_covariance=self.cov / n_events,
            coordinate_sd=tuple(float(v) for v in np.sqrt(np.diag(self.coordinate_var))),
            fit_noise_sd=tuple(float(v) for v in np.sqrt(np.diag(self.fit_cov))),
            k=self.k, fitted_fraction=self.fitted, hits_per_event=self.hits_per_event,
            n_events=int(n_events), zenith_law=self.law, jitter_ns=self.jitter_ns,
            hit_probability=self.prob.copy(), premodulation=self.premodulation,
            geometry=self.geometry)


def _hit_statistics(p: np.ndarray):
    """(P(≥ 3 hits), per detector P(hit and ≥ 2 other hits)) for independent
    hit probabilities p, from the count distribution truncated at 3."""
    d = p.size
    pre = np.empty((d + 1, 3))
    suf = np.empty((d + 1, 3))
    a = (1.0, 0.0, 0.0)
    pre[0] = a
    for i in range(d):
        pi, qi = float(p[i]), 1.0 - float(p[i])
        a = (qi * a[0], qi * a[1] + pi * a[0], qi * a[2] + pi * a[1])
        pre[i + 1] = a
    a = (1.0, 0.0, 0.0)
    suf[d] = a
    for i in range(d - 1, -1, -1):
        pi, qi = float(p[i]), 1.0 - float(p[i])
        a = (qi * a[0], qi * a[1] + pi * a[0], qi * a[2] + pi * a[1])
        suf[i] = a
    fitted = max(0.0, 1.0 - float(pre[d].sum()))
    others0 = pre[:-1, 0] * suf[1:, 0]
    others1 = pre[:-1, 0] * suf[1:, 1] + pre[:-1, 1] * suf[1:, 0]
    return fitted, p * np.clip(1.0 - others0 - others1, 0.0, 1.0)


def _regularised_inverse_moments(law: ZenithLaw, eps2: float) -> tuple[float, float]:
    """⟨w⟩ and ⟨w²⟩ over the zenith law, w = sinθ/(sin²θ + ε²): 1/sinθ cut
    off below sinθ ~ ε (numerical integrals)."""
    from scipy import integrate

    eps = math.sqrt(eps2)
    points = [v for v in (eps, 10 * eps, 100 * eps) if v < 0.5 * law.theta_max] or None

    def mean(power):
        def f(t):
            s = math.sin(t)
            return law.pdf(t) * (s / (s * s + eps2)) ** power
        return float(integrate.quad(f, 0.0, law.theta_max, points=points, limit=400)[0])

    return mean(1), mean(2)


def _check_options(geometry, zenith_law, jitter_ns, hit_probability, premodulation):
    if not isinstance(geometry, ArrayGeometry):
        raise InputError("geometry must be an ArrayGeometry")
    if not isinstance(zenith_law, ZenithLaw):
        raise InputError("zenith_law must be a ZenithLaw")
    try:
        jitter = float(jitter_ns)
    except (TypeError, ValueError):
        raise InputError(f"jitter {jitter_ns!r} is not a number") from None
    if not (math.isfinite(jitter) and jitter >= 0):
        raise InputError(f"jitter must be a finite number >= 0 ns, not {jitter_ns!r}")
    if not isinstance(premodulation, str) or premodulation not in ("none", "auto"):
        raise InputError(f"premodulation must be 'none' or 'auto', not {premodulation!r}")
    nd = geometry.n_detectors
    try:
        prob = np.array(hit_probability, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"hit probability {hit_probability!r} is not a number") from None
    if prob.ndim == 0:
        prob = np.full(nd, float(prob))
    if prob.shape != (nd,):
        raise InputError(f"hit probability: one number or {nd} (one per detector), "
                         f"not {prob.size}")
    if not np.all(np.isfinite(prob) & (prob >= 0) & (prob <= 1)):
        raise InputError("hit probability must be in [0, 1]")
    used = prob > 0
    if used.sum() < 3:
        raise InputError("at least 3 detectors need a hit probability > 0")
    return jitter, prob, used


def _unit(geometry, zenith_law, jitter_ns, hit_probability, premodulation) -> _Unit:
    jitter, prob, used = _check_options(geometry, zenith_law, jitter_ns, hit_probability,
                                        premodulation)
    p = prob[used]
    x, y = geometry.x[used], geometry.y[used]
    fitted, hit_fit = _hit_statistics(p)          # per shower
    if not fitted > 0:
        raise InputError("no event can have 3 hits with these hit probabilities")
    q = hit_fit / fitted                           # P(hit | fitted)
    n_bar = float(q.sum())
    # Expected centred moment matrix of the hit detectors of a fitted event.
    dx, dy = x - np.dot(q, x) / n_bar, y - np.dot(q, y) / n_bar
    wq = q - q * (1.0 - q) / n_bar
    s = np.array([[np.dot(wq, dx * dx), np.dot(wq, dx * dy)],
                  [np.dot(wq, dx * dy), np.dot(wq, dy * dy)]])
    if not np.linalg.det(s) > 1e-10 * np.trace(s) ** 2:
        raise InputError("the detectors lie on a line: a plane front cannot be fitted")
    s_inv = np.linalg.inv(s)
    fit_cov = (C_M_PER_NS * jitter) ** 2 * s_inv  # per-event cov of the fitted (l, m)

    law = zenith_law
    mean_s, mean_s2 = law.mean_sin, law.mean_sin2
    if premodulation == "none":
        v = 0.5 * mean_s2 * np.eye(2) + fit_cov
        k = None
    else:
        k = law.premodulation_k
        var_s = mean_s2 - mean_s ** 2
        v = 0.5 * var_s * np.eye(2)
        if jitter > 0:
            # Fit noise through l, sinθ and cosφ (module docstring), 1/sinθ cut
            # off at the noise: w = s/(s² + 2σ_fit²) in place of 1/s.
            w1, w2 = _regularised_inverse_moments(law, float(np.trace(fit_cov)))
            same = 1.0 - mean_s * w1 + 0.375 * mean_s ** 2 * w2
            other = 0.125 * mean_s ** 2 * w2
            mixed = 1.0 - mean_s * w1 + 0.25 * mean_s ** 2 * w2
            sxx, syy, sxy = fit_cov[0, 0], fit_cov[1, 1], fit_cov[0, 1]
            v = v + np.array([[sxx * same + syy * other, sxy * mixed],
                              [sxy * mixed, syy * same + sxx * other]])
        v = v / k ** 2
    cov = v / fitted                               # CP error covariance × N

    # CP term: positions from the (unweighted) centroid of the calibrated detectors.
    cx, cy = x - x.mean(), y - y.mean()
    var_cp = (cov[0, 0] * cx * cx + 2 * cov[0, 1] * cx * cy + cov[1, 1] * cy * cy) / C_M_PER_NS ** 2
    # Residual term: calibrate's formula at the expected hits and leverages
    # (h_j, the leverage of j in its fits).
    lever = (1.0 / (n_bar + 1.0 - q)
             + s_inv[0, 0] * dx * dx + 2 * s_inv[0, 1] * dx * dy + s_inv[1, 1] * dy * dy)
    var_res = residual_term_variance(np.full(p.size, jitter ** 2), hit_fit, hit_fit,
                                     np.clip(lever, 0.0, 1.0), q, x, y)

    nd = geometry.n_detectors
    full = {}
    for name, values in (("var_cp", var_cp), ("var_res", var_res), ("hits", hit_fit)):
        out = np.full(nd, np.nan if name != "hits" else 0.0)
        out[used] = values
        full[name] = out
    return _Unit(var_cp=full["var_cp"], var_res=full["var_res"], hits=full["hits"], used=used,
                 cov=cov, coordinate_var=v, fit_cov=fit_cov, k=k, fitted=fitted,
                 hits_per_event=n_bar, law=law, jitter_ns=jitter, prob=prob,
                 premodulation=premodulation, geometry=geometry)


def _check_events(n_events) -> int:
    try:
        n = float(n_events)
    except (TypeError, ValueError):
        raise InputError(f"number of events {n_events!r} is not a number") from None
    if not (math.isfinite(n) and n >= 1 and n == int(n)):
        raise InputError(f"number of events must be a whole number >= 1, not {n_events!r}")
    return int(n)


def _check_target(target_ns) -> float:
    try:
        t = float(target_ns)
    except (TypeError, ValueError):
        raise InputError(f"target {target_ns!r} is not a number") from None
    if not (math.isfinite(t) and t > 0):
        raise InputError(f"target floor must be a finite number > 0 ns, not {target_ns!r}")
    return t


def _events_for(unit: _Unit, target: float) -> int:
    f2 = unit.floor2()
    ratio = f2 / target ** 2
    if not math.isfinite(ratio) or ratio > 1e18:
        raise InputError(f"target {target:g} ns would need more than 1e18 events")
    n = max(1, math.ceil(ratio))
    # Guard the rounding of the ceiling both ways, with the floor as reported.
    while unit.floor_at(n) > target:
        n += 1
    while n > 1 and unit.floor_at(n - 1) <= target:
        n -= 1
    return n


# ------------------------------------------------------------------- API
def expected_floor(geometry: ArrayGeometry, n_events, *, zenith_law: ZenithLaw = ZenithLaw(),
                   jitter_ns: float = 1.0, hit_probability=1.0,
                   premodulation: str = "none") -> FloorPrediction:
    """The statistical floor that ``calibrate`` reports at ``n_events`` showers.

    Parameters
    ----------
    geometry : ArrayGeometry
    n_events : int
        Showers recorded (fitted ones are those with ≥ 3 hits).
    zenith_law : ZenithLaw
        pdf ∝ cos^p θ sinθ on [0, θmax] (default: the paper's cos⁶θ).
    jitter_ns : float
        Gaussian time resolution σ_t per hit.
    hit_probability : float or array_like
        Probability that a detector is hit in a shower, one number or one per
        detector (0: never hit, not calibrated).
    premodulation : {'none', 'auto'}
        Without or with the pre-modulation step of Sec. 3.2.

    Returns
    -------
    FloorPrediction

    Raises
    ------
    InputError
        For a bad option, fewer than 3 detectors that can be hit, or
        detectors on a line.

    Notes
    -----
    The formulas and their approximations are in the module docstring.

    Examples
    --------
    The floor falls as 1/√N:

    >>> from eascal.geometry import ArrayGeometry
    >>> g = ArrayGeometry.square_grid(3, side=20.0)
    >>> round(expected_floor(g, 10000).total_ns, 4)
    0.0861
    >>> round(expected_floor(g, 40000).total_ns, 4)
    0.0431
    >>> round(float(expected_floor(g, 10000, premodulation="auto").k), 4)
    0.2621
    """
    n = _check_events(n_events)
    return _unit(geometry, zenith_law, jitter_ns, hit_probability, premodulation).at(n)


def events_needed(geometry: ArrayGeometry, target_ns, *, zenith_law: ZenithLaw = ZenithLaw(),
                  jitter_ns: float = 1.0, hit_probability=1.0,
                  premodulation: str = "none") -> int:
    """The smallest number of showers whose expected floor is ≤ ``target_ns``.

    floor(N)² = floor(1)²/N exactly (every term is a variance of a mean), so
    N = ⌈floor(1)²/target²⌉, checked against its neighbours for rounding.
    Options as in :func:`expected_floor`.

    Examples
    --------
    >>> from eascal.geometry import ArrayGeometry
    >>> g = ArrayGeometry.square_grid(3, side=20.0)
    >>> n = events_needed(g, 0.1)
    >>> n, expected_floor(g, n).total_ns <= 0.1 < expected_floor(g, n - 1).total_ns
    (7415, True)
    """
    target = _check_target(target_ns)
    return _events_for(_unit(geometry, zenith_law, jitter_ns, hit_probability, premodulation),
                       target)


def plan_summary(geometry: ArrayGeometry, target_ns, *, min_hits: int, other_targets=None,
                 zenith_law: ZenithLaw = ZenithLaw(), jitter_ns: float = 1.0,
                 hit_probability=1.0, premodulation: str = "none") -> dict:
    """The plan as a dict: events needed, the prediction there, other targets,
    and the detectors expected to have fewer than ``min_hits`` hits there
    (those a calibration with that ``min_hits`` would drop).

    ``other_targets`` (ns) default to ½, 2 and 5 times the target.

    Examples
    --------
    >>> from eascal.geometry import ArrayGeometry
    >>> s = plan_summary(ArrayGeometry.square_grid(3, side=20.0), 0.1, min_hits=10)
    >>> s["events_needed"], [t["events_needed"] for t in s["other_targets"]]
    (7415, [29660, 1854, 297])
    >>> s["detectors_below_min_hits"]
    []
    """
    target = _check_target(target_ns)
    unit = _unit(geometry, zenith_law, jitter_ns, hit_probability, premodulation)
    n = _events_for(unit, target)
    prediction = unit.at(n)
    others = ([0.5 * target, 2.0 * target, 5.0 * target] if other_targets is None
              else [_check_target(t) for t in other_targets])
    low = prediction.calibrated & (prediction.expected_hits < min_hits)
    return {"target_ns": target, "events_needed": n, "prediction": prediction,
            "floor_per_sqrt_event_ns": math.sqrt(unit.floor2()),
            "other_targets": [{"target_ns": t, "events_needed": _events_for(unit, t)}
                              for t in others],
            "min_hits": int(min_hits),
            "detectors_below_min_hits": [int(i) for i in prediction.geometry.detector_id[low]]}
