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
- :class:`MeasuredTerms`: where no closed form applies (realistic showers,
  noise, a geomagnetic pre-modulation), the inputs of the same formulas
  measured on a quick simulation (:mod:`eascal.studies.plan_simulation`),
  which each of the three functions takes as ``measured=`` in place of the
  closed form.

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
from eascal.physics.residual_term import (LEVERAGE_PRIOR_HITS, calibrated_residual_variance,
                                          mean_leverage, measured_residual_inputs,
                                          residual_term_variance)
from eascal.physics.zenith import ZenithLaw

# The residual term's names stay importable from here, where they were first.
__all__ = ["FloorPrediction", "MeasuredTerms", "expected_floor", "events_needed", "plan_summary",
           "LEVERAGE_PRIOR_HITS", "residual_term_variance", "calibrated_residual_variance",
           "measured_residual_inputs", "mean_leverage"]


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


@dataclass(frozen=True, eq=False)
class MeasuredTerms:
    """What the floor's formulas need, measured on a sample of showers where
    no closed form holds (realistic showers, noise, hit probabilities that
    depend on the core distance): :func:`plan_summary` and
    :func:`expected_floor` then take these in place of the closed-form terms
    (``eascal plan``'s quick simulation, :mod:`eascal.studies.plan_simulation`).

    The per-detector arrays are over the detectors of ``used`` (in order);
    the sums are those of one calibration pass over the sample at the true
    offsets (:func:`measured_residual_inputs`).

    Attributes
    ----------
    n_showers : int
        Showers in the sample (triggered ones; fitted or not).
    n_fitted : int
        Those the pass fitted.
    used : ndarray of bool
        Detectors with hits in fitted events.
    time_variance, hits, hits2, leverage, hit_fraction : ndarray
        s_j² (ns²: jitter, front thickness and curvature, noise together),
        Σw, Σw², λ_j and P_j of :func:`residual_term_variance`.
    cp_covariance : ndarray (2, 2)
        Covariance of the CP (a, b) over the sample (with pre-modulation: of
        its fixed point).
    k : float or None
        The measured pre-modulation response (mean of k_l, k_m), or None.
    source : str
        How the sample was made, for the output.

    Examples
    --------
    Four corners of a square, every unit hit in 100 showers, s² = 1 ns²:
    the residual term s²(1 − 3/4)/N at N = 100 is 0.05 ns.

    >>> from eascal.geometry import ArrayGeometry
    >>> m = MeasuredTerms(100, 100, np.ones(4, bool), np.ones(4), np.full(4, 100.0),
    ...                   np.full(4, 100.0), np.full(4, 0.75), np.ones(4), np.eye(2) * 1e-9,
    ...                   None, "a test")
    >>> p = expected_floor(ArrayGeometry.square_grid(2, side=20.0), 100, measured=m)
    >>> round(p.residual_ns, 4), p.hits_per_event, p.fitted_fraction
    (0.05, 4.0, 1.0)
    """

    n_showers: int
    n_fitted: int
    used: np.ndarray
    time_variance: np.ndarray
    hits: np.ndarray
    hits2: np.ndarray
    leverage: np.ndarray
    hit_fraction: np.ndarray
    cp_covariance: np.ndarray
    k: float | None
    source: str

    def to_dict(self) -> dict:
        """The inputs as plain numbers, for the JSON of ``eascal plan``.

        >>> m = MeasuredTerms(10, 8, np.ones(3, bool), np.full(3, 2.0), np.full(3, 8.0),
        ...                   np.full(3, 8.0), np.full(3, 0.9), np.ones(3), np.eye(2), None, "x")
        >>> d = m.to_dict(); d["time_rms_ns"], d["fitted_fraction"], d["hits_per_fitted_event"]
        (1.4142135623730951, 0.8, 3.0)
        """
        n = self.hits
        return {"source": self.source, "n_showers": int(self.n_showers),
                "n_fitted": int(self.n_fitted),
                "fitted_fraction": self.n_fitted / self.n_showers,
                "hits_per_fitted_event": float(n.sum() / self.n_fitted),
                "time_rms_ns": float(np.sqrt(np.sum(n * self.time_variance) / n.sum())),
                "k": self.k,
                "per_detector": {"time_variance_ns2": self.time_variance,
                                 "hits_per_shower": n / self.n_showers,
                                 "leverage": self.leverage, "hit_fraction": self.hit_fraction}}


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


def _measured_unit(geometry, measured: MeasuredTerms, zenith_law, jitter_ns,
                   premodulation) -> _Unit:
    """The _Unit of terms measured on a sample (:class:`MeasuredTerms`): the
    same CP and residual formulas as the closed form, with measured inputs."""
    if not isinstance(measured, MeasuredTerms):
        raise InputError("measured must be a MeasuredTerms")
    nd, n_q = geometry.n_detectors, float(measured.n_showers)
    used = np.asarray(measured.used, dtype=bool)
    if used.shape != (nd,) or used.sum() < 3 or measured.n_fitted < 1:
        raise InputError("the sample has fewer than 3 detectors with hits in fitted events")
    x, y = geometry.x[used], geometry.y[used]
    cov = np.asarray(measured.cp_covariance, dtype=float) * n_q     # × N: per shower
    cx, cy = x - x.mean(), y - y.mean()
    var_cp = (cov[0, 0] * cx * cx + 2 * cov[0, 1] * cx * cy + cov[1, 1] * cy * cy) / C_M_PER_NS ** 2
    # The sums of the sample per shower: the residual term of one shower.
    var_res = residual_term_variance(measured.time_variance, measured.hits / n_q,
                                     measured.hits2 / n_q, measured.leverage,
                                     measured.hit_fraction, x, y)
    full = {}
    for name, values in (("var_cp", var_cp), ("var_res", var_res),
                         ("hits", measured.hits / n_q)):
        out = np.full(nd, np.nan if name != "hits" else 0.0)
        out[used] = values
        full[name] = out
    fitted = measured.n_fitted / n_q
    return _Unit(var_cp=full["var_cp"], var_res=full["var_res"], hits=full["hits"], used=used,
                 cov=cov, coordinate_var=cov * fitted, fit_cov=np.full((2, 2), np.nan),
                 k=measured.k, fitted=fitted,
                 hits_per_event=float(measured.hits.sum() / measured.n_fitted),
                 law=zenith_law, jitter_ns=float(jitter_ns), prob=full["hits"],
                 premodulation=premodulation, geometry=geometry)


def _unit_of(geometry, zenith_law, jitter_ns, hit_probability, premodulation,
             measured) -> _Unit:
    """The closed form's _Unit, or that of the ``measured`` terms."""
    if measured is None:
        return _unit(geometry, zenith_law, jitter_ns, hit_probability, premodulation)
    _check_options(geometry, zenith_law, jitter_ns, 1.0, premodulation)
    return _measured_unit(geometry, measured, zenith_law, jitter_ns, premodulation)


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
                   premodulation: str = "none", measured=None) -> FloorPrediction:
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
    measured : MeasuredTerms, optional
        Terms measured on a sample of showers, in place of the closed form
        (``hit_probability`` is then not used; the law and the jitter are
        only reported).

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
    return _unit_of(geometry, zenith_law, jitter_ns, hit_probability, premodulation,
                    measured).at(n)


def events_needed(geometry: ArrayGeometry, target_ns, *, zenith_law: ZenithLaw = ZenithLaw(),
                  jitter_ns: float = 1.0, hit_probability=1.0,
                  premodulation: str = "none", measured=None) -> int:
    """The smallest number of showers whose expected floor is ≤ ``target_ns``.

    floor(N)² = floor(1)²/N exactly (every term is a variance of a mean), so
    N = ⌈floor(1)²/target²⌉, checked against its neighbours for rounding.
    Options (``measured`` too) as in :func:`expected_floor`.

    Examples
    --------
    >>> from eascal.geometry import ArrayGeometry
    >>> g = ArrayGeometry.square_grid(3, side=20.0)
    >>> n = events_needed(g, 0.1)
    >>> n, expected_floor(g, n).total_ns <= 0.1 < expected_floor(g, n - 1).total_ns
    (7415, True)
    """
    target = _check_target(target_ns)
    return _events_for(_unit_of(geometry, zenith_law, jitter_ns, hit_probability, premodulation,
                                measured), target)


def plan_summary(geometry: ArrayGeometry, target_ns, *, min_hits: int, other_targets=None,
                 zenith_law: ZenithLaw = ZenithLaw(), jitter_ns: float = 1.0,
                 hit_probability=1.0, premodulation: str = "none", measured=None) -> dict:
    """The plan as a dict: events needed, the prediction there, other targets,
    and the detectors expected to have fewer than ``min_hits`` hits there
    (those a calibration with that ``min_hits`` would drop).

    ``other_targets`` (ns) default to ½, 2 and 5 times the target;
    ``measured`` (:class:`MeasuredTerms`) replaces the closed form as in
    :func:`expected_floor`.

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
    unit = _unit_of(geometry, zenith_law, jitter_ns, hit_probability, premodulation, measured)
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
