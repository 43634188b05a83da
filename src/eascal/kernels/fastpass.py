"""The fast pass: :func:`eascal.kernels.passes.calibration_pass` specialised to
the default selection (plane fits of unit-weight hits without rejection, noise
window, front corrections, profile, decision offsets or χ² cut), with the
same results to the bit.

The general kernel carries every option on its hot path: per event it
allocates the buffers of the rejection, tests the options' flags hit by hit
and gathers each hit's detector (x, y, z, Δ̂, used) twice, once for the fit
and once for the residual sums. Here each event is read once into a small
per-block buffer of its used hits (τ = t − Δ̂ and the detector), the fit's
moments taken from it and the residuals summed from it, with the arithmetic
of the general kernel: the moments as
:func:`eascal.kernels.planefit.fit_event` takes them (unit weights, hit by
hit in the same order, with its fused multiply-adds; reassociation, which
would let LLVM vectorise this simpler loop into other sums, is left off),
the plane solved from them with its flags, the residuals as
:func:`eascal.kernels.planefit.residual` (strict IEEE) and the leverage
sample by :func:`eascal.kernels.passes.add_leverages` itself. tests/test_fast_pass.py
compares every output with the general kernel's, for 1 and 2 threads.

Which kernel a pass uses is decided in one place,
:func:`eascal.reco.passes.fast_pass_applies`.
"""

import numpy as np
from numba import njit, prange

from .constants import C_M_PER_NS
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
    m) and their sums into the block's rows ``sum_wr``, ``sum_wr2``, ``count``."""
    n_events = event_offsets.size - 1
    hit_d = np.empty(max_hits, dtype=np.int64)
    hit_tau = np.empty(max_hits)
    no_weight = np.empty(0)
    no_rejected = np.empty(0, dtype=np.bool_)
    sampling = lever_w.shape[0] > 0
    for e in range((b * n_events) // n_blocks, ((b + 1) * n_events) // n_blocks):
        k = _gather(event_offsets[e], event_offsets[e + 1], detector_index, time_ns, offsets,
                    used, hit_d, hit_tau)
        st, le, me, ne, te = _plane_fit(hit_d, hit_tau, k, x, y, z)
        if st == OK:
            if k < min_hits:
                st = CUT_HITS
            elif ne < cos_min or ne > cos_max:
                st = CUT_ZENITH
        status[e] = st
        l[e] = le
        m[e] = me
        if st != OK:
            continue
        _sum_residuals(hit_d, hit_tau, k, x, y, z, te, le, me, ne, sum_wr, sum_wr2, count)
        if sampling and leverage_sampled(event_id[e]):
            add_leverages(event_offsets[e], event_offsets[e + 1], b, detector_index, no_weight,
                          False, x, y, z, used, no_rejected, False, le / ne, me / ne, lever_w,
                          lever_wh)


# Only (d, τ): gathering x, y, z as well (rows of 4, contiguous for the fit
# and the sums) measured 0.84× the speed: the detectors' columns stay in L1.
@njit(cache=True, nogil=True, inline="always")
def _gather(a, z_end, detector_index, time_ns, offsets, used, hit_d, hit_tau):
    """The used hits a … z_end − 1 into (``hit_d``, ``hit_tau``): detector and
    t − Δ̂, in order; returns how many."""
    k = 0
    for h in range(a, z_end):
        d = detector_index[h]
        if used[d]:
            hit_d[k] = d
            hit_tau[k] = time_ns[h] - offsets[d]
            k += 1
    return k


# Contraction (fused multiply-adds) as in eascal.kernels.planefit.fit_event,
# but no reassociation: the moments are summed hit by hit in order, as there.
@njit(cache=True, nogil=True, fastmath={"contract"})
def _plane_fit(hit_d, hit_tau, k, x, y, z):
    """(status, l, m, n, t0) of :func:`eascal.kernels.planefit.fit_event`
    with unit weights over the ``k`` gathered hits."""
    if k < 3:
        return TOO_FEW_HITS, np.nan, np.nan, np.nan, np.nan
    d = hit_d[0]
    x_r = x[d]
    y_r = y[d]
    z_r = z[d]
    t_r = hit_tau[0]
    sw = sx = sy = sz = st = 0.0
    sxx = sxy = syy = sxz = syz = sxt = syt = 0.0
    for i in range(k):
        d = hit_d[i]
        dx = x[d] - x_r
        dy = y[d] - y_r
        dz = z[d] - z_r
        dt = C_M_PER_NS * (hit_tau[i] - t_r)
        sw += 1.0
        sx += dx
        sy += dy
        sz += dz
        st += dt
        sxx += dx * dx
        sxy += dx * dy
        syy += dy * dy
        sxz += dx * dz
        syz += dy * dz
        sxt += dx * dt
        syt += dy * dt
    return plane_of_moments(x_r, y_r, z_r, t_r, sw, sx, sy, sz, st, sxx, sxy, syy, sxz, syz,
                            sxt, syt)


@njit(cache=True, nogil=True, inline="always")
def _sum_residuals(hit_d, hit_tau, k, x, y, z, t0, l, m, n, sum_wr, sum_wr2, count):
    """Add the residuals of the ``k`` gathered hits of a passing event to the
    block's rows, as :func:`eascal.kernels.passes.sum_event` (unit weights)."""
    for i in range(k):
        d = hit_d[i]
        # eascal.kernels.planefit.residual of (t − Δ̂) + Δ̂: the general kernel's bits.
        r = hit_tau[i] - t0 + (l * x[d] + m * y[d] + n * z[d]) / C_M_PER_NS
        count[d] += 1
        sum_wr[d] += r
        sum_wr2[d] += r * r
