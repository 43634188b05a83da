"""The fast pass: :func:`eascal.kernels.passes.calibration_pass` specialised to
the default selection (plane fits of unit-weight hits without rejection, noise
window, front corrections, profile, decision offsets or χ² cut), with the
same results to the bit.

The general kernel carries every option on its hot path: per event it
allocates the buffers of the rejection, tests the options' flags hit by hit
and gathers each hit's detector (x, y, z, Δ̂, used) twice, once for the fit
and once for the residual sums. Here the events of a block are taken
:data:`~eascal.kernels.lanes.LANES` at a time: each event's used hits are
read once into one lane of a small per-block buffer (x, y, z, τ = t − Δ̂
and the detector), the moments of all four events summed in one vector
loop and their residuals in another (:mod:`eascal.kernels.lanes`: each lane
with the arithmetic of one event, to the bit), then the residuals added to
the detectors' sums event by event, hit by hit, in order. The arithmetic
is the general kernel's: the moments as
:func:`eascal.kernels.planefit.fit_event` takes them (unit weights, hit by
hit in the same order, with its fused multiply-adds), the plane solved
from them by its :func:`~eascal.kernels.planefit.plane_of_moments`, the
residuals as :func:`eascal.kernels.planefit.residual` (strict IEEE) and
the leverage sample by :func:`eascal.kernels.passes.add_leverages` itself.
tests/test_fast_pass.py compares every output with the general kernel's,
for 1 and 2 threads.

Which kernel a pass uses is decided in one place,
:func:`eascal.reco.passes.fast_pass_applies`.
"""

import numpy as np
from numba import njit, prange

from .lanes import LANES, MOMENTS, lane_moments, lane_residuals
from .passes import add_leverages, leverage_sampled
from .planefit import plane_of_moments
from .status import CUT_HITS, CUT_ZENITH, OK, TOO_FEW_HITS


@njit(parallel=True, cache=True)
def calibration_pass_plain(event_offsets, detector_index, time_ns, x, y, z, offsets, used,
                           min_hits, cos_min, cos_max, max_hits, status, l, m, sum_wr,
                           sum_wr2, count, event_id, lever_w, lever_wh):
    """One pass of the calibration with the default selection: per event
    (status, l, m) and, per block of events (rows, as
    :func:`eascal.kernels.passes.calibration_pass`), per detector the count,
    Σ r and Σ r² of the residuals of the passing events, and over the
    leverage sample Σ w and Σ w h (when ``lever_w`` has rows). The cuts:
    fewer than ``min_hits`` hits, n outside [``cos_min``, ``cos_max``].

    A vertical shower on the corners of a 10 m square, the last detector
    1 ns late (the saddle of the plane fit, ±¼ ns):

    >>> xs, ys = np.array([-5.0, 5.0, -5.0, 5.0]), np.array([-5.0, -5.0, 5.0, 5.0])
    >>> status, l, m = np.empty(1, np.int8), np.empty(1), np.empty(1)
    >>> s, s2, c = np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4), np.int64)
    >>> calibration_pass_plain(np.array([0, 4]), np.arange(4, dtype=np.int32),
    ...                        np.array([0.0, 0.0, 0.0, 1.0]), xs, ys, np.zeros(4), np.zeros(4),
    ...                        np.ones(4, np.bool_), 3, -1.0, 2.0, 4, status, l, m, s, s2, c,
    ...                        np.zeros(1, np.int64), np.zeros((0, 4)), np.zeros((0, 4)))
    >>> status.tolist(), s.round(6).tolist(), c.tolist()
    ([0], [[0.25, -0.25, -0.25, 0.25]], [[1, 1, 1, 1]])
    """
    n_blocks = sum_wr.shape[0]
    for b in prange(n_blocks):
        _plain_block(event_offsets, detector_index, time_ns, x, y, z, offsets, used, min_hits,
                     cos_min, cos_max, max_hits, np.int64(b), n_blocks, status, l, m, sum_wr[b],
                     sum_wr2[b], count[b], event_id, lever_w, lever_wh)


@njit(cache=True, nogil=True)
def _plain_block(event_offsets, detector_index, time_ns, x, y, z, offsets, used, min_hits,
                 cos_min, cos_max, max_hits, b, n_blocks, status, l, m, sum_wr, sum_wr2, count,
                 event_id, lever_w, lever_wh):
    """Block ``b`` of :func:`calibration_pass_plain`: its events' (status, l,
    m) and their sums into the block's rows ``sum_wr``, ``sum_wr2``, ``count``,
    LANES events at a time."""
    n_events = event_offsets.size - 1
    hit_d = np.empty((max_hits, LANES), dtype=np.uint32)
    pos = np.empty((max_hits, 4, LANES))     # x, y, z, τ of hit i of lane j
    res = np.empty((max_hits, 2, LANES))     # its r and r²
    ref = np.empty((4, LANES))               # each lane's reference hit
    acc = np.empty((len(MOMENTS), LANES))
    fit = np.empty((4, LANES))               # t0, l, m, n
    k = np.empty(LANES, dtype=np.int64)      # used hits; 0 once an event does not pass
    detectors = np.empty(4 * x.size)         # (x, y, z, Δ̂) of each detector, flat
    for d in range(x.size):
        detectors[4 * d] = x[d]
        detectors[4 * d + 1] = y[d]
        detectors[4 * d + 2] = z[d]
        detectors[4 * d + 3] = offsets[d]
    no_weight = np.empty(0)
    no_rejected = np.empty(0, dtype=np.bool_)
    sampling = lever_w.shape[0] > 0
    e_hi = ((b + 1) * n_events) // n_blocks
    for e0 in range((b * n_events) // n_blocks, e_hi, LANES):
        lanes = min(LANES, e_hi - e0)
        k_max = _gather(event_offsets, detector_index, time_ns, detectors, used, e0, lanes,
                        hit_d.reshape(-1), pos.reshape(-1), ref, k)
        lane_moments(pos, ref, k_max, acc)
        fit[:] = 0.0
        for j in range(lanes):
            e = e0 + j
            st, le, me, ne, te = TOO_FEW_HITS, np.nan, np.nan, np.nan, np.nan
            if k[j] >= 3:
                # Σ 1 over the k used hits is k exactly.
                st, le, me, ne, te = plane_of_moments(
                    ref[0, j], ref[1, j], ref[2, j], ref[3, j], float(k[j]), acc[0, j],
                    acc[1, j], acc[2, j], acc[3, j], acc[4, j], acc[5, j], acc[6, j], acc[7, j],
                    acc[8, j], acc[9, j], acc[10, j])
            if st == OK:
                if k[j] < min_hits:
                    st = CUT_HITS
                elif ne < cos_min or ne > cos_max:
                    st = CUT_ZENITH
            status[e] = st
            l[e] = le
            m[e] = me
            if st != OK:
                k[j] = 0
                continue
            fit[0, j] = te
            fit[1, j] = le
            fit[2, j] = me
            fit[3, j] = ne
        lane_residuals(pos, fit, k_max, res)
        # Event by event, hit by hit: the general kernel's order of the sums.
        for j in range(lanes):
            for i in range(np.uint64(k[j])):
                d = hit_d[i, j]
                count[d] += 1
                sum_wr[d] += res[i, 0, j]
                sum_wr2[d] += res[i, 1, j]
        if sampling:
            for j in range(lanes):
                e = e0 + j
                if k[j] > 0 and leverage_sampled(event_id[e]):
                    add_leverages(event_offsets[e], event_offsets[e + 1], b, detector_index,
                                  no_weight, False, x, y, z, used, no_rejected, False,
                                  fit[1, j] / fit[3, j], fit[2, j] / fit[3, j], lever_w,
                                  lever_wh)


# Not inlined, on flat arrays and one table of the detectors: the loop then
# keeps its pointers in registers and its indices need no multiplications
# by strides (inlined into the block, on the 3-d buffers, it reloaded seven
# pointers from the stack hit by hit: 1.13× slower measured).
@njit(cache=True, nogil=True)
def _gather(event_offsets, detector_index, time_ns, detectors, used, e0, lanes, hit_d, pos,
            ref, k):
    """The used hits of events e0 … e0 + ``lanes`` − 1 into the lanes of
    ``hit_d`` and ``pos`` (flat: [i, j] and [i, c, j] of _plain_block's
    buffers), in order, their counts into ``k`` and their first used hits
    into ``ref``; every lane padded with copies of its reference hit up to
    the longest (lane_moments adds +0 for them), the lanes without an event
    empty. ``detectors`` holds (x, y, z, Δ̂) of each detector, flat. Returns
    the longest lane's count."""
    # Unsigned indices: no tests for negative ones (hits and ids are checked on input).
    one = np.uint64(1)
    lanes_u = np.uint64(LANES)
    k_max = np.uint64(0)
    for j in range(LANES):
        ju = np.uint64(j)
        kj = np.uint64(0)
        if j < lanes:
            for h in range(np.uint64(event_offsets[e0 + j]), np.uint64(event_offsets[e0 + j + 1])):
                d = np.uint64(np.uint32(detector_index[h]))
                if used[d]:
                    row = d * np.uint64(4)
                    at = kj * np.uint64(4 * LANES) + ju
                    hit_d[kj * lanes_u + ju] = d
                    pos[at] = detectors[row]
                    pos[at + lanes_u] = detectors[row + one]
                    pos[at + np.uint64(2 * LANES)] = detectors[row + np.uint64(2)]
                    pos[at + np.uint64(3 * LANES)] = time_ns[h] - detectors[row + np.uint64(3)]
                    kj += one
        k[j] = kj
        k_max = max(k_max, kj)
    for j in range(LANES):
        for c in range(4):
            ref[c, j] = pos[c * LANES + j] if k[j] > 0 else 0.0
        for i in range(k[j], k_max):
            for c in range(4):
                pos[(i * 4 + c) * LANES + j] = ref[c, j]
    return np.int64(k_max)
