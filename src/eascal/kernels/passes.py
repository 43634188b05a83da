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

Leverages (:func:`add_leverages`): for the residual term of σ
(eascal.physics.floor), :func:`calibration_pass` also sums per detector w and
w h, h the hit's leverage in its event's fit, over a fixed 1/32 of the events
(:func:`leverage_sampled`, a hash of the event id: the same events for any
source, chunking or thread count).
"""

import numpy as np
from numba import njit, prange

from .eventfit import fit_event_selected, outside_window
from .planefit import hit_time, residual
from .profile import add_profile_sums
from .records import Detectors, EventHits, PassSums
from .status import CUT_HITS, OK


# Leverage sample of calibration_pass: the events whose frac(φ · event_id) is below
# 2^−LEVERAGE_BITS, φ the golden ratio (Fibonacci hashing: the multiplication by
# ⌊2^64/φ⌋ modulo 2^64 keeps the top bits), i.e. a fixed 1/32 of them, chosen by
# the event alone so that every source, chunking and thread count samples the
# same events.
LEVERAGE_BITS = 5
_FIBONACCI = 0x9E3779B97F4A7C15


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
    n_corr = max_hits if corrects(selection) else 0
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
                     count, rejected_count, charge, cores, event_id, lever_w, lever_wh,
                     dropped_count, span, profile_gram, profile_rhs, profile_stats,
                     profile_tilt, profile_detector_tilt):
    """One pass of the calibration: fit every event with times t − Δ̂ and
    accumulate, per detector, the residuals of the events that pass
    (:func:`sum_event`; rows of the sums: blocks of events, see above); and,
    when ``lever_w`` has rows, over the passing events of the leverage sample
    (:func:`leverage_sampled` of ``event_id``), Σ w and Σ w h of the hits
    (:func:`add_leverages`). ``dropped_count`` and ``span`` receive the
    noise window's dropped hits per detector and the largest time span of
    an event with dropped hits (see :func:`sum_event`); when ``profile_gram``
    has rows (a front profile being learned), the profile's normal equations
    (:func:`eascal.kernels.profile.add_profile_sums`)."""
    hits = EventHits(event_offsets, detector_index, time_ns, weight, charge, cores)
    detectors = Detectors(x, y, z, offsets, used)
    sums = PassSums(sum_w, sum_w2, sum_wr, sum_wr2, count, rejected_count, dropped_count, span,
                    profile_gram, profile_rhs, profile_stats, profile_tilt,
                    profile_detector_tilt)
    n_blocks = sum_w.shape[0]
    for b in prange(n_blocks):
        # prange's index is uint64: as int64, the block and the functions it
        # calls compile once for this kernel and the serial callers (~35 s less).
        _calibration_block(hits, detectors, selection, max_hits, np.int64(b), n_blocks, status,
                           l, m, sums, event_id, lever_w, lever_wh)


@njit(cache=True, nogil=True)
def _calibration_block(hits, detectors, selection, max_hits, b, n_blocks, status, l, m, sums,
                       event_id, lever_w, lever_wh):
    """Block ``b`` of ``n_blocks`` of :func:`calibration_pass`: its events'
    (status, l, m) and their sums into row b."""
    n_events = hits.event_offsets.size - 1
    rejected = np.empty(max_hits, dtype=np.bool_)
    corr = np.empty(max_hits if corrects(selection) else 0)
    sampling = lever_w.shape[0] > 0
    weighted = hits.weight.size > 0
    profiling = sums.profile_gram.shape[0] > 0
    work = np.empty((3, selection.profile_nodes.size + 1))
    for e in range((b * n_events) // n_blocks, ((b + 1) * n_events) // n_blocks):
        fit = fit_event_selected(hits, detectors, selection, e, rejected, corr, False)
        status[e] = fit.status
        l[e] = fit.l
        m[e] = fit.m
        sum_event(hits, detectors, e, b, fit, rejected, corr, sums)
        if profiling and fit.status == OK:
            add_profile_sums(hits, detectors, selection, e, b, fit, rejected, corr, sums, work)
        # Σ w h over every event would cost as much per hit as the residual
        # sums (+30 % on the pass); σ needs only the ratio Σ w h / Σ w of
        # each detector, which a fixed sample of the events gives (+1 %).
        if sampling and fit.status == OK and leverage_sampled(event_id[e]):
            add_leverages(hits.event_offsets[e], hits.event_offsets[e + 1], b,
                          hits.detector_index, hits.weight, weighted, detectors.x,
                          detectors.y, detectors.z, detectors.used, rejected, fit.rejecting,
                          fit.l / fit.n, fit.m / fit.n, lever_w, lever_wh)


@njit(cache=True, nogil=True, inline="always")
def corrects(selection):
    """Whether the fits of ``selection`` correct the times (a cone or a
    front profile): the ``corr`` buffer is then needed."""
    return selection.front_slope > 0.0 or selection.profile_nodes.size > 0


@njit(cache=True, nogil=True, inline="always")
def sum_event(hits, detectors, event, block, fit, rejected, corr, sums):
    """Add the dropped and the rejected hits and (when it passed) the
    residuals of event ``event``, fitted as ``fit`` (an EventFit, with its
    ``rejected`` and ``corr`` buffers), to row ``block`` of the per-detector
    ``sums`` (:class:`~eascal.kernels.records.PassSums`); for an event with
    dropped hits, its time span t_max − t_min (of t − Δ̂, all its hits: what
    the readout window let in) into the block's largest ``span``."""
    a = hits.event_offsets[event]
    z_end = hits.event_offsets[event + 1]
    detector_index, time_ns, weight = hits.detector_index, hits.time_ns, hits.weight
    x, y, z = detectors.x, detectors.y, detectors.z
    offsets, used = detectors.offsets, detectors.used
    sum_w, sum_w2, sum_wr, sum_wr2 = sums.sum_w, sums.sum_w2, sums.sum_wr, sums.sum_wr2
    count, rejected_count, dropped_count, span = sums.count, sums.rejected, sums.dropped, sums.span
    weighted = weight.size > 0
    b = block
    rejecting, correcting = fit.rejecting, fit.correcting
    le, me, ne, te = fit.l, fit.m, fit.n, fit.t0
    if fit.n_dropped > 0:
        lo, width = fit.window_lo, fit.window_width
        t_min, t_max = np.inf, -np.inf
        for h in range(a, z_end):
            d = detector_index[h]
            tau = time_ns[h] - offsets[d]
            t_min = min(t_min, tau)
            t_max = max(t_max, tau)
            if rejected[h - a]:
                if outside_window(tau, lo, width):
                    dropped_count[b, d] += 1
                else:
                    rejected_count[b, d] += 1
        span[b] = max(span[b], t_max - t_min)
    elif fit.n_rejected > 0:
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


@njit(cache=True, nogil=True, inline="always")
def leverage_sampled(event_id):
    """Whether the event is in the leverage sample (see LEVERAGE_BITS)."""
    hashed = np.uint64(event_id) * np.uint64(_FIBONACCI)
    return (hashed >> np.uint64(64 - LEVERAGE_BITS)) == 0


# Reassociation and contraction let LLVM schedule the moment sums freely: the
# result still depends only on the event's own hits (the same bits for any
# thread count), and the residual sums of the pass are not in this function.
@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def add_leverages(a, z_end, b, detector_index, weight, weighted, x, y, z, used, rejected,
                  rejecting, gl, gm, lever_w, lever_wh):
    """Add w and w h of each used hit of one fitted event to row ``b``.

    h is the hit's leverage, the diagonal of the weighted hat matrix
    X G⁻¹ Xᵀ W of the event's linearised fit, whose design rows are
    [1, u, v] = [1, x − (l/n) z, y − (m/n) z] (``gl`` = l/n, ``gm`` = m/n;
    as :mod:`eascal.kernels.solver`): with centred columns G⁻¹ =
    diag(1/Σw, S⁻¹), S the weighted centred moments of (u, v), so
    h = w (1/Σw + ξᵀ S⁻¹ ξ), ξ = (u − ū, v − v̄). Σ w − Σ w h over all events
    would be the diagonal of the normal matrix A of the offsets. The moments
    are taken about the first used hit, then centred, as in the fit, so that
    no digits are lost to the positions' origin.
    """
    u0 = v0 = 0.0
    first = True
    sw = su = sv = suu = suv = svv = 0.0
    for h in range(a, z_end):
        d = detector_index[h]
        if not used[d] or (rejecting and rejected[h - a]):
            continue
        u = x[d] - gl * z[d]
        v = y[d] - gm * z[d]
        if first:
            u0 = u
            v0 = v
            first = False
        w = weight[h] if weighted else 1.0
        du = u - u0
        dv = v - v0
        sw += w
        su += w * du
        sv += w * dv
        suu += w * du * du
        suv += w * du * dv
        svv += w * dv * dv
    mu = su / sw
    mv = sv / sw
    suu -= su * mu
    suv -= su * mv
    svv -= sv * mv
    det = suu * svv - suv * suv
    g0 = 1.0 / sw
    gxx = svv / det
    gxy = -suv / det
    gyy = suu / det
    u0 += mu
    v0 += mv
    for h in range(a, z_end):
        d = detector_index[h]
        if not used[d] or (rejecting and rejected[h - a]):
            continue
        w = weight[h] if weighted else 1.0
        du = x[d] - gl * z[d] - u0
        dv = y[d] - gm * z[d] - v0
        lever_w[b, d] += w
        lever_wh[b, d] += w * w * (g0 + du * (gxx * du + gxy * dv) + dv * (gxy * du + gyy * dv))
