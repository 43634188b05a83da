"""Plane-front reconstruction of every shower.

:func:`reconstruct` fits each event with the weighted least-squares plane of
CONVENTIONS §1 (paper Eq. 1 in this frame) and returns an :class:`EventFits`
with the direction cosines, angles, reference time, χ² and the status of each
event. Non-flat arrays are handled exactly (see :mod:`eascal.kernels.planefit`
for how the n = √(1 − l² − m²) iteration is solved). Events that cannot be
fitted are flagged in ``status``, never silently kept.

:class:`EventSelection` also selects a conical front (fixed or per-event
fitted slope) around a core that is the charge-weighted centroid, given, or
fitted to the charges with an NKG lateral distribution (``core='ldf'``);
docs/realism.md has what each choice does to a calibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frame import angles_from_cosines
from .geometry import ArrayGeometry
from .hits import Hits

#: Names of the event status codes of :mod:`eascal.kernels.planefit`.
STATUS_NAMES = ("ok", "too_few_hits", "collinear", "unphysical", "cut_hits", "cut_chi2",
                "cut_zenith")
STATUS_OK = 0


def _finite(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and bool(np.isfinite(v))


def nkg_normalisation(age: float) -> float:
    """C(s) = Γ(4.5 − s) / (2π Γ(s) Γ(4.5 − 2s)) of the NKG density."""
    from math import gamma, pi

    return gamma(4.5 - age) / (2 * pi * gamma(age) * gamma(4.5 - 2 * age))


@dataclass(frozen=True)
class EventSelection:
    """Robust fitting and event cuts.

    Parameters
    ----------
    reject_sigma : float, optional
        Reject, iteratively, the hits whose residual exceeds this many times
        the event's residual RMS √(Σr²/(n − 3)), and refit (None: keep all).
    reject_iterations : int
        Largest number of rejection rounds per event.
    min_hits : int
        Events with fewer hits left are cut.
    max_chi2_ndf : float, optional
        Cut events with χ²/ndf above this, χ² = Σ w r²/σ_t² with the weights
        normalised to a mean of 1 in the event, ndf = n − 3. The calibration
        applies it only once the offsets have converged without it: before,
        the unknown offsets, not the events, dominate every χ².
    time_resolution_ns : float
        σ_t of that χ².
    zenith_min_deg, zenith_max_deg : float
        Keep events whose fitted zenith is in this range.
    front_slope_ns_per_m : float, optional
        α of a conical front, ns/m: fit t_j = t0 − u·r_j/c + α ρ_j + Δ_j, ρ_j
        the distance of detector j from the shower axis through the core, in
        the shower plane (see :mod:`eascal.kernels.planefit`). None: the plane.
    fit_front_slope : bool
        Fit α per event as a 4th linear parameter, t_j = t0 − u·r_j/c + α ρ_j
        + Δ_j, ρ_j from the previous fit's direction and the core; the
        direction is still solved in closed form. Needs a
        ``front_slope_ns_per_m`` > 0, the starting value: the plane fit is
        followed by one refit with that fixed α, then ``front_iterations``
        fits of (t0, l, m, α). Events with fewer than 5 used hits (4
        parameters, ndf ≥ 1) get status ``too_few_hits``; events whose ρ
        is an affine function of the positions (no curvature to tell α
        from a tilt) ``collinear``. ndf = n − 4 in the hit rejection and
        the χ² cut. :attr:`EventFits.front_slope_ns_per_m`
        holds the fitted α.
    core : {'centroid', 'given', 'ldf'}
        Core of the conical front: the charge-weighted centroid of the event's
        fitted hits (unit weights for hits without charges), per-event
        cores given to :func:`reconstruct` (``cores=``; for tests with the
        true cores), or (``'ldf'``, needs charges) the maximum-likelihood
        core of an NKG lateral distribution: Poisson likelihood of the
        particle counts of every used detector (charge k_j of a hit, 0 for
        a detector not hit) with mean μ_j = N_e A C(s)/r_M² f(r_j) cosθ,
        f = x^(s−2) (1 + x)^(s−4.5), x = max(r_j, 0.1 m)/r_M and r_j the
        distance from the axis in the shower plane (the simulator's model,
        :class:`eascal.simulation.ShowerRealism`), with the size N_e
        profiled out; started at the charge-weighted centroid of the hits,
        with the plane fit's direction, then Fisher-scoring steps (see
        :func:`eascal.kernels.planefit.ldf_core`). The LDF core uses every
        used hit (also those rejected for their times) and is kept through
        the hit rejection. All at the mean height of the fitted hits.
    front_iterations : int
        Refits of the conical front, each with the corrections α ρ_j(u) of
        the previous fit's direction u, starting from the plane fit.
    ldf_age, ldf_moliere_radius_m : float
        Shower age s (0 < s ≤ 2) and Molière radius r_M (m) of the LDF core
        fit, fixed for every event (defaults: those of ShowerRealism).
    ldf_detector_area_m2 : float
        A of the LDF; it scales only the size N_e reported in
        :attr:`EventFits.core_size`.
    ldf_iterations : int
        Largest number of Fisher-scoring steps of the LDF core.
    ldf_min_radius_m : float
        The LDF fit takes the NKG shape flat inside this axis distance
        (m, ≥ 0.1; default 5). The simulator's 0.1 m makes the likelihood
        spike at every hit detector, which traps the fit; 5 m smooths that
        at the cost of a slightly worse model within 5 m of the axis.
    front_thickness_ns : float, optional
        τ0 of the front thickness: correct each time by the mean delay of the
        first of its k particles (k = the hit's charge), τ(ρ)/max(k, 1) with
        τ(ρ) = τ0 (1 + ρ/r_τ)^b, as the simulator draws it (ShowerRealism).
        Needs a fixed-slope cone and charges. None: no correction.
    front_thickness_radius_m, front_thickness_index : float
        r_τ (m) and b of τ(ρ) (defaults: those of ShowerRealism, 30 m and 1).
    """

    reject_sigma: float | None = None
    reject_iterations: int = 3
    min_hits: int = 3
    max_chi2_ndf: float | None = None
    time_resolution_ns: float = 1.0
    zenith_min_deg: float = 0.0
    zenith_max_deg: float = 90.0
    front_slope_ns_per_m: float | None = None
    core: str = "centroid"
    front_iterations: int = 3
    fit_front_slope: bool = False
    ldf_age: float = 1.2
    ldf_moliere_radius_m: float = 120.0
    ldf_detector_area_m2: float = 1.0
    ldf_iterations: int = 5
    ldf_min_radius_m: float = 5.0
    front_thickness_ns: float | None = None
    front_thickness_radius_m: float = 30.0
    front_thickness_index: float = 1.0

    def __post_init__(self):
        from .errors import InputError

        checks = [
            (self.reject_sigma is None or self.reject_sigma > 0, "reject_sigma must be > 0"),
            (self.reject_iterations >= 1, "reject_iterations must be >= 1"),
            (self.min_hits >= 3, "min_hits must be >= 3 (a plane has 3 parameters)"),
            (self.max_chi2_ndf is None or self.max_chi2_ndf > 0, "max_chi2_ndf must be > 0"),
            (self.time_resolution_ns > 0, "time_resolution_ns must be > 0"),
            (0 <= self.zenith_min_deg < self.zenith_max_deg <= 90,
             "the zenith range must satisfy 0 <= min < max <= 90 degrees"),
            (self.front_slope_ns_per_m is None
             or (np.isfinite(self.front_slope_ns_per_m) and self.front_slope_ns_per_m >= 0),
             "front_slope_ns_per_m must be None or a finite number >= 0"),
            (self.core in ("centroid", "given", "ldf"),
             "core must be 'centroid', 'given' or 'ldf'"),
            (isinstance(self.front_iterations, (int, np.integer))
             and self.front_iterations >= 1, "front_iterations must be an integer >= 1"),
            (isinstance(self.fit_front_slope, (bool, np.bool_)), "fit_front_slope must be a bool"),
            (not self.fit_front_slope or bool(self.front_slope_ns_per_m),
             "fit_front_slope needs front_slope_ns_per_m > 0 (its starting value)"),
            (self.core != "ldf" or bool(self.front_slope_ns_per_m),
             "core='ldf' needs a conical front (front_slope_ns_per_m > 0)"),
            (_finite(self.ldf_age) and 0 < self.ldf_age <= 2, "ldf_age must be in (0, 2]"),
            (_finite(self.ldf_moliere_radius_m) and self.ldf_moliere_radius_m > 0,
             "ldf_moliere_radius_m must be > 0"),
            (_finite(self.ldf_detector_area_m2) and self.ldf_detector_area_m2 > 0,
             "ldf_detector_area_m2 must be > 0"),
            (_finite(self.ldf_min_radius_m) and self.ldf_min_radius_m >= 0.1,
             "ldf_min_radius_m must be >= 0.1"),
            (isinstance(self.ldf_iterations, (int, np.integer))
             and not isinstance(self.ldf_iterations, bool) and self.ldf_iterations >= 1,
             "ldf_iterations must be an integer >= 1"),
            (self.front_thickness_ns is None
             or (_finite(self.front_thickness_ns) and self.front_thickness_ns > 0),
             "front_thickness_ns must be None or > 0"),
            (_finite(self.front_thickness_radius_m) and self.front_thickness_radius_m > 0,
             "front_thickness_radius_m must be > 0"),
            (_finite(self.front_thickness_index) and self.front_thickness_index >= 0,
             "front_thickness_index must be >= 0"),
            (self.front_thickness_ns is None or bool(self.front_slope_ns_per_m),
             "front_thickness_ns needs a conical front (front_slope_ns_per_m > 0)"),
            (self.front_thickness_ns is None or not self.fit_front_slope,
             "front_thickness_ns is not combined with fit_front_slope"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)

    def kernel_array(self) -> np.ndarray:
        """The ``selection`` array of :mod:`eascal.kernels.planefit`."""
        from .kernels import planefit as k

        sel = np.empty(k.SELECTION_SIZE)
        sel[k.SEL_REJECT_K] = -1.0 if self.reject_sigma is None else self.reject_sigma
        sel[k.SEL_REJECT_ITER] = self.reject_iterations
        sel[k.SEL_MIN_HITS] = self.min_hits
        sel[k.SEL_MAX_CHI2_NDF] = np.inf if self.max_chi2_ndf is None else self.max_chi2_ndf
        sel[k.SEL_SIGMA_T] = self.time_resolution_ns
        # Zenith range as a range of n = cosθ, with a margin of one ulp-ish so
        # that the default [0°, 90°] cuts nothing.
        sel[k.SEL_COS_MIN] = -1.0 if self.zenith_max_deg >= 90 else np.cos(np.radians(self.zenith_max_deg))
        sel[k.SEL_COS_MAX] = 2.0 if self.zenith_min_deg <= 0 else np.cos(np.radians(self.zenith_min_deg))
        # α = 0 is the plane: the kernels then skip the corrections entirely.
        sel[k.SEL_FRONT_SLOPE] = -1.0 if not self.front_slope_ns_per_m else self.front_slope_ns_per_m
        sel[k.SEL_FRONT_ITER] = self.front_iterations
        sel[k.SEL_FIT_SLOPE] = 1.0 if self.fit_front_slope else -1.0
        sel[k.SEL_CORE_LDF] = 1.0 if self.core == "ldf" else -1.0
        sel[k.SEL_LDF_AGE] = self.ldf_age
        sel[k.SEL_LDF_INV_RM] = 1.0 / self.ldf_moliere_radius_m
        sel[k.SEL_LDF_DENSITY] = self.ldf_detector_area_m2 * nkg_normalisation(
            self.ldf_age) / self.ldf_moliere_radius_m ** 2
        sel[k.SEL_LDF_ITER] = self.ldf_iterations
        sel[k.SEL_LDF_R_MIN] = self.ldf_min_radius_m
        sel[k.SEL_THICK_TAU] = -1.0 if not self.front_thickness_ns else self.front_thickness_ns
        sel[k.SEL_THICK_R] = self.front_thickness_radius_m
        sel[k.SEL_THICK_B] = self.front_thickness_index
        k.ldf_table(self.ldf_age, 1.0 / self.ldf_moliere_radius_m, self.ldf_min_radius_m,
                    sel[k.SEL_LDF_TABLE:])
        return sel

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


@dataclass(frozen=True, eq=False)
class EventFits:
    """Per-event result of the plane fit.

    Attributes
    ----------
    status : ndarray of int8
        0 ok, 1 fewer than 3 used hits (5 with a fitted slope), 2 collinear
        hits (with a fitted slope also: ρ affine in the positions), 3 no
        physical direction, 4–6 cut (hits, χ²/ndf, zenith; see
        :data:`STATUS_NAMES`).
    l, m, n : ndarray of float64
        Direction cosines of the arrival direction (NaN when not ok).
    t0_ns : ndarray of float64
        Time at which the front passes the frame origin.
    chi2 : ndarray of float64
        Σ w r² over the used hits (ns² for unit weights).
    n_hits : ndarray of int64
        Hits used by the fit.
    n_rejected : ndarray of int64
        Hits rejected by the robust fit.
    residuals_ns : ndarray of float64 or None
        Per-hit residual (measured − fitted), when asked for.
    front_slope_ns_per_m : ndarray of float64 or None
        The fitted cone slope α of every event, with
        ``EventSelection(fit_front_slope=True)`` (NaN where the slope fit
        failed); None otherwise.
    core_x, core_y : ndarray of float64 or None
        The core of the conical front of every event (centroid, given or
        LDF, as the selection says; NaN where the plane fit failed); None
        for a plane front.
    core_size : ndarray of float64 or None
        The LDF size N_e at that core and the final direction, with
        ``core='ldf'``; None otherwise.
    """

    status: np.ndarray
    l: np.ndarray
    m: np.ndarray
    n: np.ndarray
    t0_ns: np.ndarray
    chi2: np.ndarray
    n_hits: np.ndarray
    n_rejected: np.ndarray
    residuals_ns: np.ndarray | None = None
    front_slope_ns_per_m: np.ndarray | None = None
    core_x: np.ndarray | None = None
    core_y: np.ndarray | None = None
    core_size: np.ndarray | None = None

    @property
    def ok(self) -> np.ndarray:
        return self.status == STATUS_OK

    @property
    def theta(self) -> np.ndarray:
        return angles_from_cosines(self.l, self.m)[0]

    @property
    def phi(self) -> np.ndarray:
        return angles_from_cosines(self.l, self.m)[1]

    def status_counts(self) -> dict[str, int]:
        counts = np.bincount(self.status, minlength=len(STATUS_NAMES))
        return {name: int(c) for name, c in zip(STATUS_NAMES, counts)}


def kernel_arrays(geometry: ArrayGeometry, offsets=None, used=None):
    """x, y, z, offsets and the used-detector mask as the kernels take them.

    Detectors whose offset is NaN (not calibrated) are not used.
    """
    n_det = geometry.n_detectors
    off = np.zeros(n_det) if offsets is None else np.ascontiguousarray(offsets, dtype=np.float64)
    if off.shape != (n_det,):
        raise ValueError(f"offsets must have one entry per detector ({n_det})")
    use = np.ones(n_det, dtype=np.bool_) if used is None else np.array(used, dtype=np.bool_)
    use &= np.isfinite(off)
    return geometry.x, geometry.y, geometry.z, np.where(np.isfinite(off), off, 0.0), use


def hit_weights(hits: Hits, weights) -> np.ndarray:
    """Per-hit weights as the kernels take them (size 0 for unit weights)."""
    if weights is None:
        return np.empty(0)
    if isinstance(weights, str):
        if weights != "charge":
            raise ValueError(f"unknown weights '{weights}' (use None, 'charge' or an array)")
        if hits.charge is None:
            raise ValueError("weights='charge' needs hits with a charge column")
        weights = hits.charge
    w = np.ascontiguousarray(weights, dtype=np.float64)
    if w.shape != (hits.n_hits,):
        raise ValueError("weights must have one entry per hit")
    if not np.all(np.isfinite(w) & (w > 0)):
        from .errors import InputError

        row = int(np.flatnonzero(~(np.isfinite(w) & (w > 0)))[0])
        raise InputError(f"weight {w[row]} of hit {row}: weights must be finite and positive")
    return w


def front_arrays(hits: Hits, selection: EventSelection, cores=None):
    """(charge, cores) as the kernels take them: the per-hit charges (size 0
    without a charge column, or for a plane front) and one (x, y) row per
    event when ``selection.core`` is 'given' (none otherwise)."""
    no_cores = np.empty((0, 2))
    if selection.core == "given":
        if cores is None:
            raise ValueError("selection.core='given' needs cores=(core_x, core_y), one per event")
        c = np.ascontiguousarray(np.column_stack([np.asarray(v, dtype=np.float64).ravel()
                                                  for v in cores]))
        if c.shape != (hits.n_events, 2) or not np.all(np.isfinite(c)):
            raise ValueError("cores must be two finite arrays (core_x, core_y), one entry per event")
    elif cores is not None:
        raise ValueError("cores are only used with selection.core='given'")
    else:
        c = no_cores
    if selection.core == "ldf" and hits.charge is None:
        raise ValueError("selection.core='ldf' needs hits with a charge column "
                         "(the particle counts)")
    if selection.front_thickness_ns and hits.charge is None:
        raise ValueError("selection.front_thickness_ns needs hits with a charge column "
                         "(the particle counts)")
    if not selection.front_slope_ns_per_m or hits.charge is None:
        return np.empty(0), c
    return np.ascontiguousarray(hits.charge, dtype=np.float64), c


def reconstruct(hits: Hits, geometry: ArrayGeometry, offsets=None, *, weights=None,
                used=None, selection: EventSelection = EventSelection(),
                residuals: bool = False, cores=None) -> EventFits:
    """Fit a plane front to every event.

    Parameters
    ----------
    hits : Hits
        Measured times.
    geometry : ArrayGeometry
    offsets : array_like, optional
        Time offsets Δ̂ per detector (ns) subtracted before the fit; detectors
        with a NaN offset are left out.
    weights : None, 'charge' or array_like, optional
        Per-hit weights of the least squares (unit by default).
    used : array_like of bool, optional
        Detectors to use (all by default).
    selection : EventSelection
        Hit rejection and event cuts (none by default).
    residuals : bool
        Also return per-hit residuals.
    cores : (core_x, core_y), optional
        Per-event cores of the conical front, with ``selection.core='given'``.

    Returns
    -------
    EventFits

    References
    ----------
    He et al., Astropart. Phys. 27 (2007) 528, Eq. 1.
    """
    from .kernels import planefit

    x, y, z, off, use = kernel_arrays(geometry, offsets, used)
    w = hit_weights(hits, weights)
    ne = hits.n_events
    status = np.empty(ne, dtype=np.int8)
    l, m, n, t0, chi2 = (np.empty(ne) for _ in range(5))
    n_used = np.empty(ne, dtype=np.int64)
    n_rejected = np.empty(ne, dtype=np.int64)
    res = np.empty(hits.n_hits if residuals else 0)
    charge, core_xy = front_arrays(hits, selection, cores)
    alpha, core_x, core_y, size = (np.empty(ne) for _ in range(4))
    planefit.reconstruct_events(hits.event_offsets, hits.detector_index, hits.time_ns, w,
                                x, y, z, off, use, selection.kernel_array(),
                                max_hits_per_event(hits), status, l, m, n, t0, chi2, n_used,
                                n_rejected, res, charge, core_xy, alpha, core_x, core_y, size)
    cone = bool(selection.front_slope_ns_per_m)
    return EventFits(status, l, m, n, t0, chi2, n_used, n_rejected, res if residuals else None,
                     front_slope_ns_per_m=alpha if selection.fit_front_slope else None,
                     core_x=core_x if cone else None, core_y=core_y if cone else None,
                     core_size=size if selection.core == "ldf" else None)


def max_hits_per_event(hits: Hits) -> int:
    """Size of the kernels' per-event work buffer."""
    return int(max(1, hits.hits_per_event().max(initial=0)))
