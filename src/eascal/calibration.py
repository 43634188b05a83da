"""Off-line calibration of the detector time offsets (CONVENTIONS §3, §4).

:func:`calibrate` runs the procedure of He et al. (2007):

1. *Residual step*: fit every event with the current offsets Δ̂ and add to
   Δ̂_j the mean residual ρ_j of detector j. Alone it converges only up to a
   plane a x + b y + δ0 (Eq. 3).
2. *CP step*: that plane is the Characteristic Plane, measured by the mean
   reconstructed direction cosines, a = ⟨l'⟩ − L, b = ⟨m'⟩ − M (Eq. 4), with
   L = M = 0 for a uniform true azimuth; Δ̂_j −= (a x_j + b y_j)/c.
3. *Gauge*: the common shift δ0 is unobservable; fix the mean of Δ̂ (or one
   reference detector) to 0.
4. Repeat (one pass = one read of all hits) until the largest change of Δ̂
   is below the tolerance.
5. *Pre-modulation step* (Sec. 3.2, ``premodulation='auto'``): when the true
   azimuth has a first harmonic, ⟨l⟩, ⟨m⟩ ≠ 0 (Eq. 9). A CP step that assumed
   them zero leaves g1' = k g1 with k = 1 − ½⟨sinθ⟩⟨1/sinθ⟩ (Eq. 10-11); we
   infer (L, M) from it and repeat. See :func:`premodulation_update` for the
   exact form used and why it is iterated.

The result carries every offset with its statistical error (§4: the CP term,
the residual term and, with ``auto``, the pre-modulation term) and the
statistical floor, the RMS of those errors, that no unbiased method beats.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .errors import InputError
from .frame import C_M_PER_NS, wrap_azimuth, wrap_phase
from .geometry import ArrayGeometry
from .hits import Hits
from .moments import SHAPES, DirectionMoments
from .reconstruction import (STATUS_NAMES, STATUS_OK, EventSelection, front_arrays, kernel_arrays,
                             max_hits_per_event)


#: Smallest residual-width difference the health check acts on, ns (10 ps:
#: below any detector's time resolution).
WIDTH_RESOLUTION_NS = 0.01

#: Status of a detector: calibrated, or why not.
DETECTOR_STATUSES = ("ok", "no_hits", "too_few_hits", "high_rate", "wide_residuals")


class ConvergenceWarning(UserWarning):
    """The passes or the pre-modulation updates ran out before convergence."""


class IllConditionedWarning(UserWarning):
    """The pre-modulation step amplifies the noise by 1/|k| with |k| < 0.1."""


@dataclass(frozen=True)
class CalibrationConfig:
    """Settings of :func:`calibrate`.

    Parameters
    ----------
    premodulation : 'none', 'auto' or (L, M)
        Mean true direction cosines assumed by the CP step: zero, inferred
        from the first harmonic (Sec. 3.2), or given.
    premodulation_shape : 'flat' or 'sincos'
        Zenith dependence h(θ) of the true first harmonic assumed by 'auto':
        flat, as the paper (Sec. 3.2), or ∝ sinθ cosθ, as the geomagnetic
        effect (docs/geomagnetic.md); see :mod:`eascal.moments`.
    tolerance_ns : float
        Stop when no offset changes by more than this in a pass.
    max_passes : int
        Upper limit on the passes over the data.
    min_hits : int
        Detectors with fewer hits (in fitted events) get no offset.
    min_events : int
        Fewer events passing the fit and the cuts is an error: the CP and
        its floor rest on the mean over events.
    reference_detector : int, optional
        Id of the detector whose offset is fixed to 0; by default the mean
        offset of the calibrated detectors is 0.
    max_premodulation_steps : int
        Upper limit on the pre-modulation updates with ``'auto'``.
    weights : None or 'charge'
        Weights of the plane fits.
    selection : EventSelection
        Hit rejection and event cuts of every pass.
    health_sigma : float, optional
        Detector health: exclude a detector whose hit count, or whose residual
        RMS once the offsets have converged, lies more than this many robust
        standard deviations (1.4826 × MAD, at least the counting error) above
        the median of the array *and* more than ``rate_factor`` (counts) or
        ``width_factor`` (RMS) times the median. None: no health checks.
    rate_factor, width_factor : float
        See ``health_sigma``.
    solver : 'iterate', 'cg' or 'direct'
        The offset update of a pass: the paper's residual step (the mean
        residual of each detector), or a Gauss-Newton step that solves the
        normal equations of all events at once, by conjugate gradients
        (matrix-free, one data pass per iteration) or densely by Cholesky
        (one pass; a few thousand detectors at most). See :mod:`eascal.solver`.
        'direct' also gives the covariance of the offsets from the same system.
    """

    premodulation: str | tuple = "none"
    premodulation_shape: str = "flat"
    tolerance_ns: float = 1e-3
    max_passes: int = 50
    min_hits: int = 100
    min_events: int = 100
    reference_detector: int | None = None
    max_premodulation_steps: int = 10
    weights: str | None = None
    selection: EventSelection = EventSelection()
    health_sigma: float | None = 5.0
    rate_factor: float = 3.0
    width_factor: float = 1.5
    solver: str = "iterate"

    def __post_init__(self):
        pm = self.premodulation
        if isinstance(pm, str):
            if pm not in ("none", "auto"):
                raise InputError(f"premodulation '{pm}' is not 'none', 'auto' or L,M")
        else:
            try:
                lm = tuple(float(v) for v in pm)
            except (TypeError, ValueError):
                raise InputError(f"premodulation {pm!r} is not 'none', 'auto' or L,M") from None
            if len(lm) != 2 or not all(np.isfinite(lm)) or lm[0] ** 2 + lm[1] ** 2 >= 1:
                raise InputError(f"premodulation {pm!r}: L, M must be two finite numbers with L² + M² < 1")
            object.__setattr__(self, "premodulation", lm)
        checks = [
            (self.tolerance_ns > 0, "tolerance_ns must be > 0"),
            (self.max_passes >= 1, "max_passes must be >= 1"),
            (self.min_hits >= 1, "min_hits must be >= 1"),
            (self.min_events >= 2, "min_events must be >= 2"),
            (self.max_premodulation_steps >= 1, "max_premodulation_steps must be >= 1"),
            (self.weights in (None, "charge"), "weights must be None or 'charge'"),
            (self.health_sigma is None or self.health_sigma > 0, "health_sigma must be > 0"),
            (self.rate_factor >= 1 and self.width_factor >= 1,
             "rate_factor and width_factor must be >= 1"),
            (isinstance(self.selection, EventSelection), "selection must be an EventSelection"),
            (self.solver in ("iterate", "cg", "direct"),
             "solver must be 'iterate', 'cg' or 'direct'"),
            (self.premodulation_shape in SHAPES,
             f"premodulation_shape must be one of {', '.join(SHAPES)}"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)

    def to_dict(self) -> dict:
        d = asdict(self)
        if isinstance(self.premodulation, tuple):
            d["premodulation"] = list(self.premodulation)
        return d


@dataclass(frozen=True, eq=False)
class PassStatistics:
    """What one pass over the data measures: per-detector residual sums, the
    sufficient statistics of the fitted directions, and (in memory only) the
    per-event status and direction cosines."""

    sum_w: np.ndarray       # per detector
    sum_w2: np.ndarray
    sum_wr: np.ndarray
    sum_wr2: np.ndarray
    count: np.ndarray
    rejected: np.ndarray    # hits rejected by the robust fit, per detector
    moments: DirectionMoments
    status: np.ndarray | None = None   # per event
    l: np.ndarray | None = None
    m: np.ndarray | None = None
    products: object | None = None     # solver.OperatorProducts of the pass's vectors
    # Per detector, over the hits of the leverage sample (kernels.planefit):
    # Σ w and Σ w h, h the hit's leverage in its event's fit (eascal.floor).
    lever_w: np.ndarray | None = None
    lever_wh: np.ndarray | None = None

    @property
    def ok(self) -> np.ndarray:
        return self.status == STATUS_OK

    def detached(self) -> "PassStatistics":
        """A copy whose per-event arrays are not the buffers the next pass reuses."""
        if self.status is None:
            return self
        return replace(self, status=self.status.copy(), l=self.l.copy(), m=self.m.copy())

    def merge(self, other: "PassStatistics") -> "PassStatistics":
        """The statistics of both sets of events (per-event arrays dropped)."""
        products = None
        if self.products is not None and other.products is not None:
            products = self.products.merge(other.products)
        lever = {}
        if self.lever_w is not None and other.lever_w is not None:
            lever = {"lever_w": self.lever_w + other.lever_w,
                     "lever_wh": self.lever_wh + other.lever_wh}
        return PassStatistics(self.sum_w + other.sum_w, self.sum_w2 + other.sum_w2,
                              self.sum_wr + other.sum_wr, self.sum_wr2 + other.sum_wr2,
                              self.count + other.count, self.rejected + other.rejected,
                              self.moments.merge(other.moments), products=products, **lever)

    def mean_residual(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.sum_wr / self.sum_w

    def residual_term_variance(self) -> np.ndarray:
        """σ²_res,j = var(r_j)/n_eff,j (CONVENTIONS §4), n_eff = (Σw)²/Σw²: the
        residual term of solver 'cg'. It misses the coupling of the detectors
        through the event fits with partial hits, which the default solver's
        term (:func:`eascal.floor.calibrated_residual_variance`) includes."""
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self.sum_wr / self.sum_w
            var = np.maximum(self.sum_wr2 / self.sum_w - mean * mean, 0.0)
            return var * self.sum_w2 / (self.sum_w * self.sum_w)


def n_blocks(n_events: int, n_detectors: int) -> int:
    """Blocks of events with per-detector partial sums: fixed by the data size
    alone (never by the thread count) so that results are reproducible to
    the bit; ~1000 events each, at most ~32 MB of partial sums (a third more
    with the two of the leverage sample)."""
    cap = max(16, int(32e6 // (40 * n_detectors)))
    return int(max(1, min(n_events // 1024, cap)))


def calibration_pass(hits: Hits, geometry: ArrayGeometry, offsets, used, weights=None,
                     out=None, selection: EventSelection = EventSelection(),
                     shape: str = "flat", vectors=None) -> PassStatistics:
    """Fit all events with times t − Δ̂ and sum the residuals per detector.

    ``weights`` are per-hit weights (None: unit weights); ``out`` may hold
    (status, l, m) arrays to reuse between passes; ``shape`` is the zenith
    shape of the pre-modulation sums (:mod:`eascal.moments`). With
    ``vectors`` (k × n_detectors), the same sweep also applies the normal
    matrix of the offsets to them (``products``; :mod:`eascal.solver`).
    """
    from .kernels import planefit

    x, y, z, off, use = kernel_arrays(geometry, offsets, used)
    w = np.empty(0) if weights is None else weights
    ne, nd = hits.n_events, geometry.n_detectors
    if out is None:
        out = (np.empty(ne, dtype=np.int8), np.empty(ne), np.empty(ne))
    status, l, m = out
    nb = n_blocks(ne, nd)
    sums = [np.zeros((nb, nd)) for _ in range(4)]
    count = np.zeros((nb, nd), dtype=np.int64)
    rejected = np.zeros((nb, nd), dtype=np.int64)
    charge, cores = front_arrays(hits, selection)  # core 'given' has no cores here: an error
    args = (hits.event_offsets, hits.detector_index, hits.time_ns, w, x, y, z, off, use,
            selection.kernel_array(), max_hits_per_event(hits), status, l, m)
    products = None
    lever = {}
    if vectors is None:
        # The leverage sample, for the residual term of σ (eascal.floor).
        lever_w, lever_wh = np.zeros((nb, nd)), np.zeros((nb, nd))
        planefit.calibration_pass(*args, *sums, count, rejected, charge, cores,
                                  np.ascontiguousarray(hits.event_id, dtype=np.int64),
                                  lever_w, lever_wh)
        lever = {"lever_w": lever_w.sum(axis=0), "lever_wh": lever_wh.sum(axis=0)}
    else:
        products, prod_arrays = _product_arrays(vectors, nb, nd)
        sums = [s[:prod_arrays[0].shape[0]] for s in sums]
        count, rejected = count[:len(sums[0])], rejected[:len(sums[0])]
        from .kernels import solver as ks

        ks.calibration_pass_products(*args, *sums, count, rejected, charge, cores,
                                     np.ascontiguousarray(vectors, dtype=np.float64),
                                     *prod_arrays)
        products = products(*prod_arrays)
    # Ordered reduction over the blocks: the same bits for any thread count.
    sum_w, sum_w2, sum_wr, sum_wr2 = (s.sum(axis=0) for s in sums)
    count = count.sum(axis=0)
    if weights is None:
        sum_w = sum_w2 = count.astype(np.float64)
    return PassStatistics(sum_w, sum_w2, sum_wr, sum_wr2, count, rejected.sum(axis=0),
                          DirectionMoments.of(status, l, m, shape), status, l, m, products,
                          **lever)


def _product_arrays(vectors, nb, nd):
    """Partial-sum arrays of the products of a fused pass, at most ``nb``
    blocks and ~256 MB, and the function that reduces them."""
    from .solver import OperatorProducts

    nv = vectors.shape[0]
    nb = int(max(1, min(nb, (256e6 // (8.0 * nd * (nv + 1))))))
    arrays = (np.zeros((nb, nv, nd)), np.zeros((nb, nv, 2)), np.zeros((nb, nd)),
              np.zeros(nb, dtype=np.int64))

    def reduce(prod, dirs, diag, n_ok):
        return OperatorProducts(prod.sum(axis=0), dirs.sum(axis=0), diag.sum(axis=0),
                                int(n_ok.sum()))

    return reduce, arrays


@dataclass(frozen=True)
class PremodulationUpdate:
    """One pre-modulation step: the change of (L, M) and what it rests on.

    ``k_l``, ``k_m`` are the responses used for the step (see
    :func:`premodulation_update`); ``k`` = 1 − ½⟨sinθ⟩⟨1/sinθ⟩ is the paper's
    Eq. 10-11 value of the same quantity, reported and used for the warning.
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
    azimuth is independent of their zenith (Eq. 9)."""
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
    (CONVENTIONS §3). Repeating it removes the higher-order remainder; its
    fixed point, D = 0, does not depend on k. With the zenith shape
    'sincos' the condition is D = ⟨cosφ⟩⟨sinθ h⟩/⟨h⟩ − ⟨l⟩ = 0 instead and
    k = 1 − ½⟨1/sinθ⟩⟨sinθ h⟩/⟨h⟩ (:mod:`eascal.moments`).

    k is measured as the response of D to a shift of all directions by ±δ in
    the direction cosine (what a change of L by ±δ does to the next fit),
    k = −∂D/∂L by a central difference. To first order this is Eq. 10's k;
    unlike the sample mean of 1/sinθ, whose variance is infinite, the finite
    shift bounds what a near-vertical shower (sinθ ≲ δ) contributes, which
    makes k, and with it the step and its error, stable from sample to
    sample. δ = RESPONSE_SHIFT = 1e-3 moves ⟨1/sinθ⟩ of cos⁶θ by
    ~7δ/3.44 = 0.2 %.
    """
    d_l, d_m = moments.mismatch()
    k_l, k_m = moments.response()
    mean_sin, mean_inv = moments.mean_sin_theta, moments.mean_inv_sin_theta
    return PremodulationUpdate(d_l / k_l, d_m / k_m,
                               1.0 - 0.5 * mean_inv * moments.shape_ratio(), k_l, k_m,
                               mean_sin, mean_inv)


def premodulation_update(l, m, shape: str = "flat") -> PremodulationUpdate:
    """:func:`premodulation_step` of the directions (l, m)."""
    l = np.asarray(l, dtype=float)
    return premodulation_step(DirectionMoments.of(np.zeros(l.size, np.int8), l, m, shape))


def mean_cosines_covariance(l, m, response=None, shape: str = "flat") -> np.ndarray:
    """Covariance of the error of the CP (a, b) (CONVENTIONS §4).

    Without the pre-modulation step (``response`` None) the error of
    a = ⟨l'⟩ − L is that of the sample mean of l: cov(l, m)/N. With it, the
    error is that of the fixed point of :func:`premodulation_step`,
    ε = (⟨l⟩ − ⟨sinθ⟩⟨cosφ⟩)/k, whose variance follows by the delta method
    from the influence q_i = l_i − ⟨cosφ⟩ sinθ_i − ⟨sinθ⟩ cosφ_i, with
    ``response`` = (k_l, k_m). This accounts for the correlation between the
    mean of l and the first harmonic, which a propagation of σ(g1') alone
    (CONVENTIONS §4) ignores.
    """
    l = np.asarray(l, dtype=float)
    moments = DirectionMoments.of(np.zeros(l.size, np.int8), l, m, shape)
    return _cp_covariance(moments, response)


def _cp_covariance(moments: DirectionMoments, response) -> np.ndarray:
    if response is None:
        return moments.lm_covariance()
    return moments.fixed_point_covariance(response)


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Offsets, their errors and everything measured on the way.

    Attributes
    ----------
    geometry : ArrayGeometry
    offsets_ns : ndarray
        Δ̂ per detector, NaN when ``status`` is not 'ok'. Subtract from the
        measured times to calibrate them.
    sigma_ns, sigma_cp_ns, sigma_residual_ns : ndarray
        Total statistical error and its CP (with pre-modulation) and residual
        terms (CONVENTIONS §4).
    n_hits : ndarray
        Hits of each detector in the fitted events of the last pass.
    residual_rms_ns : ndarray
        RMS of each detector's time residuals in the last pass.
    rejected_hits : ndarray
        Hits of each detector rejected by the robust fit in the last pass.
    health : list of dict
        Each excluded detector with its reason ('no_hits', 'too_few_hits',
        'high_rate', 'wide_residuals') and the values that decided it.
    status : ndarray of str
        'ok' or the reason the detector has no offset (see ``health``).
    characteristic_plane : dict
        a, b (with errors), θ0, φ0 of the uncalibrated data (Eq. 4).
    premodulation : dict
        Mode, (L, M) used, their errors, and with 'auto' the g1, φ1 and k.
    harmonics_before, harmonics_after : list of HarmonicEstimate
        Azimuthal harmonics 1-3 of the first and the last pass.
    harmonics_after_cp_step : list of HarmonicEstimate or None
        With 'auto': after the first CP step that assumed L = M = 0 (Eq. 10).
    passes : int
    converged : bool
    max_change_ns : list of float
        Largest offset change of each pass that updated the offsets.
    event_counts : dict
    config : CalibrationConfig
    moments_before, moments_after : DirectionMoments
        Sufficient statistics of the directions of the first and the last pass.
    l_before, m_before, ok_before, l_after, m_after, ok_after : ndarray or None
        Direction cosines of the first and the last pass, for plots (None
        when the passes streamed the data).
    """

    geometry: ArrayGeometry
    offsets_ns: np.ndarray
    sigma_ns: np.ndarray
    sigma_cp_ns: np.ndarray
    sigma_residual_ns: np.ndarray
    n_hits: np.ndarray
    residual_rms_ns: np.ndarray
    rejected_hits: np.ndarray
    health: list
    status: np.ndarray
    characteristic_plane: dict
    premodulation: dict
    harmonics_before: list
    harmonics_after: list
    harmonics_after_cp_step: list | None
    passes: int
    converged: bool
    max_change_ns: list
    event_counts: dict
    config: CalibrationConfig
    moments_before: DirectionMoments = field(repr=False)
    moments_after: DirectionMoments = field(repr=False)
    l_before: np.ndarray | None = field(default=None, repr=False)
    m_before: np.ndarray | None = field(default=None, repr=False)
    ok_before: np.ndarray | None = field(default=None, repr=False)
    l_after: np.ndarray | None = field(default=None, repr=False)
    m_after: np.ndarray | None = field(default=None, repr=False)
    ok_after: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> np.ndarray:
        return self.status == "ok"

    @property
    def floor_ns(self) -> float:
        """Statistical floor: RMS over calibrated detectors of σ (CONVENTIONS §4)."""
        return float(np.sqrt(np.mean(self.sigma_ns[self.ok] ** 2)))

    def floor_terms_ns(self) -> dict:
        ok = self.ok
        return {"total": self.floor_ns,
                "cp": float(np.sqrt(np.mean(self.sigma_cp_ns[ok] ** 2))),
                "residual": float(np.sqrt(np.mean(self.sigma_residual_ns[ok] ** 2)))}

    def summary(self) -> dict:
        """Machine-readable summary (the summary JSON of CONVENTIONS §5)."""
        return {
            "characteristic_plane": self.characteristic_plane,
            "premodulation": self.premodulation,
            "passes": self.passes,
            "converged": self.converged,
            "max_change_ns": list(self.max_change_ns),
            "harmonics_before": [h.to_dict() for h in self.harmonics_before],
            "harmonics_after": [h.to_dict() for h in self.harmonics_after],
            "harmonics_after_cp_step": (None if self.harmonics_after_cp_step is None else
                                        [h.to_dict() for h in self.harmonics_after_cp_step]),
            "statistical_floor_ns": self.floor_terms_ns(),
            "event_counts": self.event_counts,
            "detector_counts": {s: int(np.sum(self.status == s)) for s in DETECTOR_STATUSES},
            "health": {"excluded": self.health,
                       "criteria": {"min_hits": self.config.min_hits,
                                    "health_sigma": self.config.health_sigma,
                                    "rate_factor": self.config.rate_factor,
                                    "width_factor": self.config.width_factor}},
            "selection": {**self.config.selection.to_dict(),
                          "rejected_hits": int(self.rejected_hits.sum())},
            "config": self.config.to_dict(),
            "detectors": self.detector_table(),
            "azimuth_histograms": self.azimuth_histograms(),
        }

    def detector_table(self) -> dict:
        """Per-detector columns: id, position, offset, σ and its terms, hits,
        residual RMS, status (NaN where not calibrated)."""
        g = self.geometry
        return {"detector_id": g.detector_id, "x": g.x, "y": g.y, "z": g.z,
                "offset_ns": self.offsets_ns, "sigma_ns": self.sigma_ns,
                "sigma_cp_ns": self.sigma_cp_ns, "sigma_residual_ns": self.sigma_residual_ns,
                "n_hits": self.n_hits, "residual_rms_ns": self.residual_rms_ns,
                "rejected_hits": self.rejected_hits, "status": self.status}

    def azimuth_histograms(self) -> dict:
        """Reconstructed azimuths of the first and the last pass in 72 bins."""
        return {"edges_rad": np.linspace(0.0, 2.0 * np.pi, self.moments_before.histogram.size + 1),
                "before": self.moments_before.histogram, "after": self.moments_after.histogram}


def high_outliers(values, used, n_sigma, factor, floor):
    """Detectors (among ``used``) whose value exceeds the median by more than
    ``n_sigma`` robust standard deviations — 1.4826 × MAD, at least ``floor``
    — and is more than ``factor`` times the median."""
    v = values[used]
    median = float(np.median(v))
    spread = max(1.4826 * float(np.median(np.abs(v - median))), floor(median))
    return used & (values > median + n_sigma * spread) & (values > factor * median), median, spread


def calibrate(hits, geometry: ArrayGeometry,
              config: CalibrationConfig = CalibrationConfig(), *,
              progress: bool | None = False, on_update=None) -> CalibrationResult:
    """Find the time offsets of all detectors from shower data.

    Parameters
    ----------
    hits : Hits or a pass source
        Measured times (no correction applied): in memory, or a source of
        passes over data elsewhere (:mod:`eascal.sources`: a Parquet
        dataset read in chunks, a Dask cluster).
    geometry : ArrayGeometry
    config : CalibrationConfig
    progress : bool or None
        Show a progress bar (None: only on a terminal).
    on_update : callable, optional
        Called as ``on_update(passes, offsets)`` after every update of the
        offsets, with the data passes so far and a copy of the offsets (NaN
        where not calibrated), e.g. to follow the convergence.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    InputError
        When no event can be fitted, or the reference detector is unknown or
        not calibrated.

    References
    ----------
    He et al., Astropart. Phys. 27 (2007) 528, Sec. 3 (Eq. 3, 4, 9-11).
    """
    from .progress import progress_bar
    from .sources import as_source

    source = as_source(hits)
    nd = geometry.n_detectors
    ref = None
    if config.reference_detector is not None:
        match = np.flatnonzero(geometry.detector_id == config.reference_detector)
        if match.size == 0:
            raise InputError(f"reference detector {config.reference_detector} is not in the geometry")
        ref = int(match[0])
    source.check(geometry, config)

    offsets = np.zeros(nd)
    used = np.ones(nd, dtype=bool)
    status_det = np.full(nd, "ok", dtype=object)
    if isinstance(config.premodulation, tuple):
        big_l, big_m = config.premodulation
    else:
        big_l = big_m = 0.0
    first = None
    last = None
    passes = 0
    changes: list[float] = []
    after_cp_step = None
    updates: list[PremodulationUpdate] = []
    converged = False
    health: list[dict] = []
    solver_state = {"covariance": None, "diagonal": None, "used": None}
    width_checked = config.health_sigma is None
    # Uncalibrated offsets inflate every χ²: the χ² cut waits for convergence.
    selection = (replace(config.selection, max_chi2_ndf=None)
                 if config.selection.max_chi2_ndf is not None else config.selection)

    def centred_xy():
        xc, yc, _ = geometry.centroid(used)
        return geometry.x - xc, geometry.y - yc

    def gauge(values):
        values[used] -= values[ref] if ref is not None else values[used].mean()

    bar = progress_bar("calibrating", unit="pass", enabled=progress)
    try:
        while True:
            converged = False
            while passes < config.max_passes:
                coarse = _coarse(geometry, used) if config.solver == "cg" else None
                last = _run_pass(source, geometry, offsets, used, config, selection, coarse)
                passes += 1
                bar.update(1)
                if first is None:
                    first = last.detached()
                    status_det[last.count == 0] = "no_hits"
                    if config.health_sigma is not None and (last.count > 0).sum() >= 3:
                        # Hit rate: counting error √median sets the scale.
                        noisy, median, spread = high_outliers(
                            last.count.astype(float), last.count > 0, config.health_sigma,
                            config.rate_factor, np.sqrt)
                        for j in np.flatnonzero(noisy):
                            status_det[j] = "high_rate"
                            health.append({"detector_id": int(geometry.detector_id[j]),
                                           "reason": "high_rate", "value": int(last.count[j]),
                                           "median": median, "robust_sigma": spread})
                        if noisy.any():
                            used &= ~noisy
                            offsets[~used] = 0.0
                            _check_reference(ref, used, config, "has a high hit rate")
                            continue
                n_ok = last.moments.n_ok
                if n_ok == 0:
                    counts = last.moments.status_counts
                    why = ", ".join(f"{c} {n}" for n, c in zip(STATUS_NAMES, counts) if c)
                    raise InputError(f"no event passed the fit and the cuts ({why})")
                if n_ok < config.min_events:
                    raise InputError(f"only {n_ok} events pass the fit and the cuts; at least "
                                     f"{config.min_events} are needed (min_events)")
                starved = used & (last.count < config.min_hits)
                if starved.any():
                    # Their unknown offsets would bias every event they are in:
                    # drop them and fit again before updating anything.
                    status_det[starved & (status_det == "ok")] = "too_few_hits"
                    used &= ~starved
                    offsets[~used] = 0.0
                    for j in np.flatnonzero(starved):
                        health.append({"detector_id": int(geometry.detector_id[j]),
                                       "reason": str(status_det[j]),
                                       "value": int(last.count[j])})
                    _check_reference(ref, used, config, f"has fewer than {config.min_hits} hits")
                    if not used.any():
                        raise InputError(f"no detector has {config.min_hits} hits or more")
                    continue
                mean_l, mean_m = last.moments.mean_lm
                a, b = mean_l - big_l, mean_m - big_m
                xc, yc = centred_xy()
                if config.solver == "iterate":
                    new = offsets + np.where(used, last.mean_residual(), 0.0)
                else:
                    step = _solver_step(source, geometry, offsets, used, selection, config, last,
                                        solver_state, config.max_passes - passes, coarse,
                                        _follow(on_update, passes, offsets, used, a, b,
                                                centred_xy, gauge))
                    passes += step.passes
                    bar.update(step.passes)
                    new = offsets + step.delta
                    # The step moves the fitted directions too: the CP step
                    # acts on the directions of the new offsets.
                    a += step.mean_dl
                    b += step.mean_dm
                new[used] -= (a * xc[used] + b * yc[used]) / C_M_PER_NS
                gauge(new)
                change = float(np.max(np.abs(new[used] - offsets[used])))
                offsets = new
                changes.append(change)
                if on_update is not None:
                    on_update(passes, np.where(used, offsets, np.nan))
                bar.set_postfix(change_ns=f"{change:.2g}")
                if change < config.tolerance_ns:
                    if selection is not config.selection:
                        # Offsets now right: the χ² cut measures the events, not
                        # the offsets. Apply it and go on.
                        selection = config.selection
                        continue
                    wide = _wide_residuals(last, used, config) if not width_checked else None
                    width_checked = True
                    if wide is not None and wide[0].any():
                        # Once the offsets are right, a wide residual distribution is
                        # the detector's own (noise, bad timing): drop it, go on.
                        flagged, median, spread = wide
                        rms = np.sqrt(last.sum_wr2 / np.maximum(last.sum_w, 1e-300))
                        for j in np.flatnonzero(flagged):
                            status_det[j] = "wide_residuals"
                            health.append({"detector_id": int(geometry.detector_id[j]),
                                           "reason": "wide_residuals", "value": float(rms[j]),
                                           "median": median, "robust_sigma": spread})
                        used &= ~flagged
                        offsets[~used] = 0.0
                        _check_reference(ref, used, config, "has wide residuals")
                        continue
                    converged = True
                    break
            if config.premodulation != "auto" or not converged:
                break
            if len(updates) >= config.max_premodulation_steps:
                warnings.warn(f"the pre-modulation step did not settle in "
                              f"{config.max_premodulation_steps} updates", ConvergenceWarning,
                              stacklevel=2)
                break
            if not updates:
                after_cp_step = last.moments.harmonics()
            upd = premodulation_step(last.moments)
            updates.append(upd)
            if abs(upd.k) < 0.1:
                warnings.warn(f"pre-modulation step ill-conditioned: k = 1 − ½⟨sinθ⟩⟨1/sinθ⟩ "
                              f"= {upd.k:.3f}, noise amplified by 1/|k| = {1 / abs(upd.k):.0f}",
                              IllConditionedWarning, stacklevel=2)
            big_l += upd.delta_l
            big_m += upd.delta_m
            # The CP step with the new (L, M) moves Δ̂ by this plane: apply it
            # now, so that the next pass starts converged.
            xc, yc = centred_xy()
            shift = np.where(used, (upd.delta_l * xc + upd.delta_m * yc) / C_M_PER_NS, 0.0)
            offsets = offsets + shift
            gauge(offsets)
            if np.max(np.abs(shift[used])) < config.tolerance_ns:
                break
    finally:
        bar.close()
    if not converged:
        warnings.warn(f"no convergence in {config.max_passes} passes: the largest offset change "
                      f"of the last pass was {changes[-1] if changes else float('nan'):.3g} ns "
                      f"(tolerance {config.tolerance_ns:g} ns)", ConvergenceWarning, stacklevel=2)

    covariance = solver_state["covariance"]
    if covariance is not None and not np.array_equal(solver_state["used"], used):
        covariance = None
    return _result(geometry, config, offsets, used, status_det, ref, first, last, passes,
                   converged, changes, big_l, big_m, updates, after_cp_step, health, covariance)


def _follow(on_update, passes, offsets, used, a, b, centred_xy, gauge):
    """on_update for the offsets of each CG iteration (None without on_update)."""
    if on_update is None:
        return None

    def report(step):
        xc, yc = centred_xy()
        new = offsets + step.delta
        new[used] -= ((a + step.mean_dl) * xc[used] + (b + step.mean_dm) * yc[used]) / C_M_PER_NS
        gauge(new)
        on_update(passes + step.passes, np.where(used, new, np.nan))

    return report


def _coarse(geometry, used):
    """The deflation basis of the 'cg' solver for the used detectors."""
    from .solver import coarse_basis, gauge_basis

    return coarse_basis(geometry, used, gauge_basis(geometry, used))


def _run_pass(source, geometry, offsets, used, config, selection, coarse):
    """A pass; with the coarse basis of 'cg', its products in the same sweep."""
    if coarse is None or coarse.shape[1] == 0:
        return source.run_pass(geometry, offsets, used, config.weights, selection,
                               config.premodulation_shape)
    vectors = np.zeros((coarse.shape[1], geometry.n_detectors))
    vectors[:, used] = coarse.T
    return source.run_pass(geometry, offsets, used, config.weights, selection,
                           config.premodulation_shape, vectors=vectors)


def _solver_step(source, geometry, offsets, used, selection, config, last, state, budget,
                 coarse=None, on_iteration=None):
    """One Gauss-Newton step of the 'cg' or 'direct' solver (eascal.solver)."""
    from .solver import cg_step, direct_step

    if config.solver == "cg":
        return cg_step(source, geometry, offsets, used, config.weights, selection, last.sum_wr,
                       last.sum_w, config.tolerance_ns, max(budget, 1), on_iteration,
                       coarse=coarse, coarse_products=last.products)
    # Variance of one time of each detector: E[Σ w r²] = s² diag(A) (the
    # leverage of the fits removed). Before A is known, no B: the first step
    # only solves.
    diagonal = state["diagonal"]
    variance = None
    if diagonal is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            variance = last.sum_wr2 / diagonal
        variance = np.where(used & np.isfinite(variance), variance, 0.0)
    step = direct_step(source, geometry, offsets, used, config.weights, selection, last.sum_wr,
                       variance)
    state.update(covariance=step.covariance, diagonal=step.diagonal, used=used.copy())
    return step


def _check_reference(ref, used, config, why):
    if ref is not None and not used[ref]:
        raise InputError(f"reference detector {config.reference_detector} {why}")


def _wide_residuals(last, used, config):
    """Health check of the residual widths (see CalibrationConfig)."""
    if used.sum() < 3:
        return None
    rms = np.sqrt(last.sum_wr2 / np.maximum(last.sum_w, 1e-300))
    n_median = float(np.median(last.count[used]))
    # The RMS of n residuals is known to ≈ RMS/√(2n); and no detector times
    # to better than WIDTH_RESOLUTION_NS, so widths closer than that (rounding
    # noise of noiseless simulations) are never outliers.
    return high_outliers(rms, used, config.health_sigma, config.width_factor,
                         lambda med: max(med / np.sqrt(2.0 * max(n_median, 1.0)),
                                         WIDTH_RESOLUTION_NS))


def _result(geometry, config, offsets, used, status_det, ref, first, last, passes,
            converged, changes, big_l, big_m, updates, after_cp_step, health,
            covariance=None):
    auto = config.premodulation == "auto"
    response = (updates[-1].k_l, updates[-1].k_m) if (auto and updates) else None
    cov = _cp_covariance(last.moments, response)

    # Error terms per detector, positions relative to the gauge's origin.
    if ref is None:
        xc, yc, _ = geometry.centroid(used)
    else:
        xc, yc = geometry.x[ref], geometry.y[ref]
    dx, dy = geometry.x - xc, geometry.y - yc
    var_cp = (cov[0, 0] * dx * dx + 2 * cov[0, 1] * dx * dy + cov[1, 1] * dy * dy) / C_M_PER_NS ** 2
    if covariance is not None:
        # The solver's covariance of the non-plane part (mean gauge), in the
        # gauge in use: Δ_j − Δ_ref has variance C_jj − 2 C_jr + C_rr.
        idx = np.flatnonzero(used)
        r = None if ref is None else int(np.searchsorted(idx, ref))
        var_res = np.full(geometry.n_detectors, np.nan)
        var_res[idx] = np.maximum(covariance.variances(r), 0.0)
    elif config.solver == "iterate":
        # The non-planar part of the global least squares from the pass's
        # leverages, not std(r)/√n: docs/method.md §6.
        from .floor import calibrated_residual_variance
        var_res = calibrated_residual_variance(last, geometry, used, ref)
    else:
        var_res = np.where(used, last.residual_term_variance(), np.nan)
        if ref is not None:
            var_res = var_res + var_res[ref]
            var_res[ref] = 0.0
    sigma_cp = np.where(used, np.sqrt(var_cp), np.nan)
    sigma_res = np.sqrt(var_res)
    sigma = np.sqrt(sigma_cp ** 2 + sigma_res ** 2)

    mean_l, mean_m = first.moments.mean_lm
    a, b = mean_l - big_l, mean_m - big_m
    # Error of a = ⟨l'⟩ − L against the true CP ⟨l' − l⟩: that of ⟨l⟩ − L, the
    # sample mean of l alone (L given) or the pre-modulation fixed point.
    cov1 = cov if (auto and updates) else first.moments.lm_covariance()
    s0 = np.hypot(a, b)
    cp = {"a": a, "b": b, "sigma_a": float(np.sqrt(cov1[0, 0])), "sigma_b": float(np.sqrt(cov1[1, 1])),
          "theta0_rad": float(np.arcsin(min(s0, 1.0))), "phi0_rad": float(wrap_azimuth(np.arctan2(b, a)))}

    pm = {"mode": config.premodulation if isinstance(config.premodulation, str) else "given",
          "shape": config.premodulation_shape, "L": float(big_l), "M": float(big_m)}
    if auto and updates:
        mean_sin = updates[-1].mean_sin_theta
        pm.update({
            "sigma_L": float(np.sqrt(cov[0, 0])), "sigma_M": float(np.sqrt(cov[1, 1])),
            "g1": float(2.0 * np.hypot(big_l, big_m) / mean_sin),
            "phi1_rad": float(wrap_phase(np.arctan2(-big_m, big_l))),
            "k": updates[-1].k, "k_response": [updates[-1].k_l, updates[-1].k_m],
            "mean_sin_theta": mean_sin,
            "mean_inv_sin_theta": updates[-1].mean_inv_sin_theta, "steps": len(updates)})

    counts = last.moments.status_counts
    event_counts = {"total": int(counts.sum()), "fitted": int(counts[STATUS_OK])}
    event_counts.update({f"skipped_{name}": int(c) for name, c in zip(STATUS_NAMES, counts)
                         if name != "ok"})
    off = np.where(used, offsets, np.nan)
    return CalibrationResult(
        geometry=geometry, offsets_ns=off, sigma_ns=sigma, sigma_cp_ns=sigma_cp,
        sigma_residual_ns=sigma_res, n_hits=last.count.copy(),
        residual_rms_ns=np.where(used, np.sqrt(last.sum_wr2 / np.maximum(last.sum_w, 1e-300)),
                                 np.nan),
        rejected_hits=last.rejected.copy(), health=health,
        status=status_det.astype(str), characteristic_plane=cp, premodulation=pm,
        harmonics_before=first.moments.harmonics(),
        harmonics_after=last.moments.harmonics(),
        harmonics_after_cp_step=after_cp_step, passes=passes, converged=converged,
        max_change_ns=changes, event_counts=event_counts, config=config,
        moments_before=first.moments, moments_after=last.moments,
        **_event_arrays(first, last))


def _event_arrays(first, last) -> dict:
    """Per-event directions of the first and the last pass, when in memory."""
    if first.l is None or last.l is None:
        return {}
    return {"l_before": first.l, "m_before": first.m, "ok_before": first.ok,
            "l_after": last.l.copy(), "m_after": last.m.copy(), "ok_after": last.ok}
