"""The kernels of one pass over the data: every event fitted, results per
event (:func:`reconstruct_events`) or per-detector residual sums
(:func:`calibration_pass`).

Each event is fitted by :func:`eascal.kernels.eventfit.fit_event_selected`
under the ``selection`` record (eascal.kernels.records.Selection). The
kernels take the hit and detector arrays as their callers hold them and
pack them into the records of the fits (EventHits, Detectors) on entry;
their parallel loops write only to the arrays they were given, or hand the
records to a function per block of events (see eascal.kernels.records on
why). The
per-detector sums have one row per block of consecutive events; the blocks
are fixed by the data size alone, so that the caller's ordered reduction
over rows gives the same bits for any number of threads.
"""

import numpy as np
from numba import njit, prange

from .eventfit import fit_event_selected
from .planefit import hit_time, residual
from .records import Detectors, EventHits, PassSums
from .status import CUT_HITS, OK


@njit(parallel=True, cache=True)
def reconstruct_events(event_offsets, detector_index, time_ns, weight, x, y, z, offsets,
                       used, selection, max_hits, status, l, m, n, t0, chi2, n_used,
                       n_rejected, residuals, charge, cores, alpha, core_x, core_y, size):
    """Fit every event; per-hit residuals when ``residuals`` has one slot per
    hit (NaN for unused and rejected hits and events that did not fit), none
    when it is empty. ``charge`` (per hit, or empty) and ``cores`` (one row
    (x, y) per event, or none) place the core of a conical front; ``alpha``,
    ``core_x``, ``core_y`` and ``size`` receive the front's slope, core and
    LDF size (see :func:`eascal.kernels.eventfit.fit_event_selected`)."""
    hits = EventHits(event_offsets, detector_index, time_ns, weight, charge, cores)
    detectors = Detectors(x, y, z, offsets, used)
    want_residuals = residuals.size > 0
    n_corr = max_hits if selection.front_slope > 0.0 else 0
    # The loop writes only to the arrays it was given (eascal.kernels.records).
    for e in prange(event_offsets.size - 1):
        rejected = np.empty(max_hits, dtype=np.bool_)
        corr = np.empty(n_corr)
        a = event_offsets[e]
        b = event_offsets[e + 1]
        fit = fit_event_selected(hits, detectors, selection, e, rejected, corr, True)
        status[e] = fit.status
        l[e] = fit.l
        m[e] = fit.m
        n[e] = fit.n
        t0[e] = fit.t0
        n_used[e] = fit.n_used
        n_rejected[e] = fit.n_rejected
        chi2[e] = fit.chi2
        alpha[e] = fit.alpha
        core_x[e] = fit.core_x
        core_y[e] = fit.core_y
        size[e] = fit.size
        if want_residuals:
            fitted = fit.status == OK or fit.status >= CUT_HITS
            for h in range(a, b):
                d = detector_index[h]
                if fitted and used[d] and not (fit.rejecting and rejected[h - a]):
                    residuals[h] = residual(hit_time(time_ns, h, corr, h - a, fit.correcting),
                                            offsets[d], fit.t0, fit.l, fit.m, fit.n, x[d], y[d],
                                            z[d])
                else:
                    residuals[h] = np.nan


@njit(parallel=True, cache=True)
def calibration_pass(event_offsets, detector_index, time_ns, weight, x, y, z, offsets, used,
                     selection, max_hits, status, l, m, sum_w, sum_w2, sum_wr, sum_wr2,
                     count, rejected_count, charge, cores):
    """One pass of the calibration: fit every event with times t − Δ̂ and
    accumulate, per detector, the residuals of the events that pass
    (:func:`sum_event`; rows of the sums: blocks of events, see above)."""
    hits = EventHits(event_offsets, detector_index, time_ns, weight, charge, cores)
    detectors = Detectors(x, y, z, offsets, used)
    sums = PassSums(sum_w, sum_w2, sum_wr, sum_wr2, count, rejected_count)
    n_blocks = sum_w.shape[0]
    for b in prange(n_blocks):
        _calibration_block(hits, detectors, selection, max_hits, b, n_blocks, status, l, m,
                           sums)


@njit(cache=True, nogil=True)
def _calibration_block(hits, detectors, selection, max_hits, b, n_blocks, status, l, m, sums):
    """Block ``b`` of ``n_blocks`` of :func:`calibration_pass`: its events'
    (status, l, m) and their sums into row b."""
    n_events = hits.event_offsets.size - 1
    rejected = np.empty(max_hits, dtype=np.bool_)
    corr = np.empty(max_hits if selection.front_slope > 0.0 else 0)
    for e in range((b * n_events) // n_blocks, ((b + 1) * n_events) // n_blocks):
        fit = fit_event_selected(hits, detectors, selection, e, rejected, corr, False)
        status[e] = fit.status
        l[e] = fit.l
        m[e] = fit.m
        sum_event(hits, detectors, e, b, fit, rejected, corr, sums)


@njit(cache=True, nogil=True, inline="always")
def sum_event(hits, detectors, event, block, fit, rejected, corr, sums):
    """Add the rejected hits and (when it passed) the residuals of event
    ``event``, fitted as ``fit`` (an EventFit, with its ``rejected`` and
    ``corr`` buffers), to row ``block`` of the per-detector ``sums``
    (:class:`~eascal.kernels.records.PassSums`)."""
    a = hits.event_offsets[event]
    z_end = hits.event_offsets[event + 1]
    detector_index, time_ns, weight = hits.detector_index, hits.time_ns, hits.weight
    x, y, z = detectors.x, detectors.y, detectors.z
    offsets, used = detectors.offsets, detectors.used
    sum_w, sum_w2, sum_wr, sum_wr2 = sums.sum_w, sums.sum_w2, sums.sum_wr, sums.sum_wr2
    count, rejected_count = sums.count, sums.rejected
    weighted = weight.size > 0
    b = block
    rejecting, correcting = fit.rejecting, fit.correcting
    le, me, ne, te = fit.l, fit.m, fit.n, fit.t0
    if fit.n_rejected > 0:
        for h in range(a, z_end):
            if rejected[h - a]:
                rejected_count[b, detector_index[h]] += 1
    if fit.status != OK:
        return
    for h in range(a, z_end):
        d = detector_index[h]
        if not used[d] or (rejecting and rejected[h - a]):
            continue
        r = residual(hit_time(time_ns, h, corr, h - a, correcting), offsets[d], te, le, me, ne,
                     x[d], y[d], z[d])
        count[b, d] += 1
        if weighted:
            w = weight[h]
            sum_w[b, d] += w
            sum_w2[b, d] += w * w
            sum_wr[b, d] += w * r
            sum_wr2[b, d] += w * r * r
        else:  # sum_w = sum_w2 = count, filled by the caller
            sum_wr[b, d] += r
            sum_wr2[b, d] += r * r
