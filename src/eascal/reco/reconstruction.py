"""Plane-front reconstruction of every shower.

:func:`reconstruct` fits each event with the weighted least-squares plane of
docs/conventions.md §1 (paper Eq. 1 in this frame) and returns an :class:`EventFits`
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

from eascal.frame import angles_from_cosines
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.reco.selection import STATUS_NAMES, STATUS_OK, EventSelection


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

    >>> from eascal.frame import C_M_PER_NS
    >>> geometry = ArrayGeometry.square_grid(2, side=20.0)
    >>> t = np.append(-(0.1 * geometry.x - 0.2 * geometry.y) / C_M_PER_NS, [0.0, 0.0])
    >>> fits = reconstruct(Hits.from_rows([7, 7, 7, 7, 8, 8], [0, 1, 2, 3, 0, 1], t, n_detectors=4), geometry)
    >>> fits.ok.tolist(), round(float(np.degrees(fits.theta[0])), 4), round(float(np.degrees(fits.phi[0])), 4)
    ([True, False], 12.921, 296.5651)
    >>> {name: n for name, n in fits.status_counts().items() if n}
    {'ok': 1, 'too_few_hits': 1}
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

    >>> x, y, z, offsets, used = kernel_arrays(ArrayGeometry.square_grid(2, side=2.0), [0.0, np.nan, 1.0, 2.0])
    >>> offsets.tolist(), used.tolist()
    ([0.0, 0.0, 1.0, 2.0], [True, False, True, True])
    """
    n_det = geometry.n_detectors
    off = np.zeros(n_det) if offsets is None else np.ascontiguousarray(offsets, dtype=np.float64)
    if off.shape != (n_det,):
        raise ValueError(f"offsets must have one entry per detector ({n_det})")
    use = np.ones(n_det, dtype=np.bool_) if used is None else np.array(used, dtype=np.bool_)
    use &= np.isfinite(off)
    return geometry.x, geometry.y, geometry.z, np.where(np.isfinite(off), off, 0.0), use


def hit_weights(hits: Hits, weights) -> np.ndarray:
    """Per-hit weights as the kernels take them (size 0 for unit weights).

    >>> hits = Hits.from_rows([0, 0, 0], [0, 1, 2], np.zeros(3), [2.0, 1.0, 4.0], n_detectors=3)
    >>> hit_weights(hits, None).size, hit_weights(hits, "charge").tolist()
    (0, [2.0, 1.0, 4.0])
    >>> hit_weights(hits, [1.0, -1.0, 1.0])
    Traceback (most recent call last):
        ...
    eascal.errors.InputError: weight -1.0 of hit 1: weights must be finite and positive
    """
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
        from eascal.errors import InputError

        row = int(np.flatnonzero(~(np.isfinite(w) & (w > 0)))[0])
        raise InputError(f"weight {w[row]} of hit {row}: weights must be finite and positive")
    return w


def front_arrays(hits: Hits, selection: EventSelection, cores=None):
    """(charge, cores) as the kernels take them: the per-hit charges (size 0
    without a charge column, or for a plane front) and one (x, y) row per
    event when ``selection.core`` is 'given' (none otherwise).

    >>> hits = Hits.from_rows([0, 0, 0], [0, 1, 2], np.zeros(3), [2.0, 1.0, 4.0], n_detectors=3)
    >>> [a.shape for a in front_arrays(hits, EventSelection())]                 # a plane front
    [(0,), (0, 2)]
    >>> front_arrays(hits, EventSelection(front_slope_ns_per_m=0.05))[0].tolist()   # a cone
    [2.0, 1.0, 4.0]
    """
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
    if not (selection.front_slope_ns_per_m or selection.front_profile is not None) \
            or hits.charge is None:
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

    Examples
    --------
    A plane front from l = 0.1, m = −0.2 on the corners of a 10 m square:

    >>> from eascal.frame import C_M_PER_NS
    >>> geometry = ArrayGeometry.square_grid(2, side=20.0)
    >>> times = -(0.1 * geometry.x - 0.2 * geometry.y) / C_M_PER_NS       # t0 = 0
    >>> fits = reconstruct(Hits.from_rows([1, 1, 1, 1], [0, 1, 2, 3], times, n_detectors=4), geometry)
    >>> round(float(fits.l[0]), 12), round(float(fits.m[0]), 12), abs(float(fits.t0_ns[0])) < 1e-9
    (0.1, -0.2, True)
    """
    from eascal.kernels import passes as kernels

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
    kernels.reconstruct_events(hits.event_offsets, hits.detector_index, hits.time_ns, w,
                               x, y, z, off, use, selection.kernel_array(),
                               max_hits_per_event(hits), status, l, m, n, t0, chi2, n_used,
                               n_rejected, res, charge, core_xy, alpha, core_x, core_y, size)
    cone = bool(selection.front_slope_ns_per_m) or selection.front_profile is not None
    return EventFits(status, l, m, n, t0, chi2, n_used, n_rejected, res if residuals else None,
                     front_slope_ns_per_m=alpha if selection.fit_front_slope else None,
                     core_x=core_x if cone else None, core_y=core_y if cone else None,
                     core_size=size if selection.core == "ldf" else None)


def max_hits_per_event(hits: Hits) -> int:
    """Size of the kernels' per-event work buffer.

    >>> max_hits_per_event(Hits.from_rows([1, 1, 1, 2, 2], [0, 1, 2, 0, 1], np.zeros(5), n_detectors=3))
    3
    """
    return int(max(1, hits.hits_per_event().max(initial=0)))
