"""Kernels of the global least-squares solver (eascal.solver).

For the hits of one event that the fit uses, with weights W and the design
of the linearised fit X (rows [1, x_j − (l/n) z_j, y_j − (m/n) z_j]: the
derivatives of the plane-front model in (t0, l, m) at the fitted direction,
n = √(1 − l² − m²)), a change v of the offsets changes the residuals by
−(I − H) v, H = X G⁻¹ Xᵀ W, G = Xᵀ W X. Summed over events, the normal
equations of the offsets are A Δ = b with

    A = Σ_e Pᵀ (W − U G⁻¹ Uᵀ) P,   U = W X,

P picking the event's detectors. The kernels fit every event with the
current offsets (the same fit, hit rejection and cuts as a calibration pass,
which fixes the events and hits that enter A) and then

- :func:`apply_operator`: accumulate A v for each of the given vectors v, the
  change of the fitted (l, m) that v causes, summed over the events, and the
  diagonal of A (the Jacobi preconditioner);
- :func:`accumulate_normal_matrix`: accumulate A itself, dense, and the
  covariance of the residual sums b, B = Σ_e Pᵀ Y S Y P with Y = W − U G⁻¹ Uᵀ
  and S the per-detector variance of one time.

The front corrections of a conical fit enter only through the fitted times:
their dependence on the direction is left out of X (a linearisation; the
fixed point is set by the residual sums of the regular pass).

One row (or slab) of partial sums per block of events, blocks fixed by the
data size alone: the same bits for any number of threads.
"""

import numpy as np
from numba import njit, prange

from .planefit import OK, fit_event_selected, hit_time, residual

_C = 0.299792458


@njit(cache=True, nogil=True, inline="always")
def _event_design(start, stop, detector_index, weight, x, y, z, used, rejected, rejecting, l, m,
                  n, idx, wts, xs, ys):
    """Detectors, weights and the two direction columns of the used hits;
    returns their number and the inverse of G (upper triangle, 6 values)."""
    weighted = weight.size > 0
    k = 0
    gl = l / n
    gm = m / n
    sw = sx = sy = sxx = sxy = syy = 0.0
    for h in range(start, stop):
        d = detector_index[h]
        if not used[d] or (rejecting and rejected[h - start]):
            continue
        w = weight[h] if weighted else 1.0
        idx[k] = d
        wts[k] = w
        xs[k] = x[d] - gl * z[d]
        ys[k] = y[d] - gm * z[d]
        k += 1
    # Centre the columns (numerically kinder; H is unchanged by it).
    for i in range(k):
        sw += wts[i]
        sx += wts[i] * xs[i]
        sy += wts[i] * ys[i]
    mx = sx / sw
    my = sy / sw
    for i in range(k):
        xs[i] -= mx
        ys[i] -= my
        sxx += wts[i] * xs[i] * xs[i]
        sxy += wts[i] * xs[i] * ys[i]
        syy += wts[i] * ys[i] * ys[i]
    det = sxx * syy - sxy * sxy
    # With centred columns G = diag(sw, [[sxx, sxy], [sxy, syy]]).
    return k, 1.0 / sw, syy / det, -sxy / det, sxx / det


@njit(cache=True, nogil=True, inline="always")
def _apply_event(a, z_end, detector_index, weight, x, y, z, used, rejected, rejecting, le, me,
                 ne, vectors, prod, dirs, diag, b, idx, wts, xs, ys):
    """Add one fitted event's share of A v (each v of ``vectors``), of the
    change of (l, m) and of diag A to row ``b`` of the sums."""
    k, g0, gxx, gxy, gyy = _event_design(a, z_end, detector_index, weight, x, y, z, used,
                                         rejected, rejecting, le, me, ne, idx, wts, xs, ys)
    for i in range(k):
        w = wts[i]
        lev = w * (g0 + xs[i] * (gxx * xs[i] + gxy * ys[i])
                   + ys[i] * (gxy * xs[i] + gyy * ys[i]))
        diag[b, idx[i]] += w * (1.0 - lev)
    for q in range(vectors.shape[0]):
        v = vectors[q]
        s0 = s1 = s2 = 0.0
        for i in range(k):
            wv = wts[i] * v[idx[i]]
            s0 += wv
            s1 += wv * xs[i]
            s2 += wv * ys[i]
        c0 = g0 * s0
        c1 = gxx * s1 + gxy * s2
        c2 = gxy * s1 + gyy * s2
        for i in range(k):
            r = v[idx[i]] - c0 - c1 * xs[i] - c2 * ys[i]
            prod[b, q, idx[i]] += wts[i] * r
        # Fitted data t − Δ − v: the x, y coefficients of the fit of −v are
        # −(δl, δm)/c.
        dirs[b, q, 0] += _C * c1
        dirs[b, q, 1] += _C * c2


@njit(parallel=True, cache=True)
def apply_operator(event_offsets, detector_index, time_ns, weight, x, y, z, offsets, used,
                   selection, max_hits, charge, cores, vectors, prod, dirs, diag, n_ok):
    """prod[b, k] += A v_k, dirs[b, k] += Σ_e (δl_e, δm_e)(v_k), diag[b] += diag A,
    n_ok[b] += fitted events, for the events of block b.

    δl_e(v) is the change of the event's fitted l when the offsets change by
    +v (so a plane v = −(a x + b y)/c gives δl = −a on a flat array).
    """
    n_events = event_offsets.size - 1
    n_blocks = prod.shape[0]
    for b in prange(n_blocks):
        rejected = np.empty(max_hits, dtype=np.bool_)
        corr = np.empty(max_hits)
        idx = np.empty(max_hits, dtype=np.int64)
        wts = np.empty(max_hits)
        xs = np.empty(max_hits)
        ys = np.empty(max_hits)
        e_lo = (b * n_events) // n_blocks
        e_hi = ((b + 1) * n_events) // n_blocks
        for e in range(e_lo, e_hi):
            a = event_offsets[e]
            z_end = event_offsets[e + 1]
            st, le, me, ne, te, nu, c2, nr, rejecting, correcting = fit_event_selected(
                a, z_end, detector_index, time_ns, weight, x, y, z, offsets, used, selection,
                rejected, False, corr, charge, cores, e)
            if st != OK:
                continue
            n_ok[b] += 1
            _apply_event(a, z_end, detector_index, weight, x, y, z, used, rejected, rejecting,
                         le, me, ne, vectors, prod, dirs, diag, b, idx, wts, xs, ys)


@njit(parallel=True, cache=True)
def calibration_pass_products(event_offsets, detector_index, time_ns, weight, x, y, z, offsets,
                              used, selection, max_hits, status, l, m, sum_w, sum_w2, sum_wr,
                              sum_wr2, count, rejected_count, charge, cores, vectors, prod,
                              dirs, diag, n_ok):
    """planefit.calibration_pass and :func:`apply_operator` in one sweep: each
    event is fitted once, its residuals summed and A applied to ``vectors``."""
    n_events = event_offsets.size - 1
    n_blocks = sum_w.shape[0]
    weighted = weight.size > 0
    for b in prange(n_blocks):
        rejected = np.empty(max_hits, dtype=np.bool_)
        corr = np.empty(max_hits)
        idx = np.empty(max_hits, dtype=np.int64)
        wts = np.empty(max_hits)
        xs = np.empty(max_hits)
        ys = np.empty(max_hits)
        e_lo = (b * n_events) // n_blocks
        e_hi = ((b + 1) * n_events) // n_blocks
        for e in range(e_lo, e_hi):
            a = event_offsets[e]
            z_end = event_offsets[e + 1]
            st, le, me, ne, te, nu, c2, nr, rejecting, correcting = fit_event_selected(
                a, z_end, detector_index, time_ns, weight, x, y, z, offsets, used, selection,
                rejected, False, corr, charge, cores, e)
            status[e] = st
            l[e] = le
            m[e] = me
            if nr > 0:
                for h in range(a, z_end):
                    if rejected[h - a]:
                        rejected_count[b, detector_index[h]] += 1
            if st != OK:
                continue
            for h in range(a, z_end):
                d = detector_index[h]
                if not used[d] or (rejecting and rejected[h - a]):
                    continue
                r = residual(hit_time(time_ns, h, corr, h - a, correcting), offsets[d], te, le,
                             me, ne, x[d], y[d], z[d])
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
            n_ok[b] += 1
            _apply_event(a, z_end, detector_index, weight, x, y, z, used, rejected, rejecting,
                         le, me, ne, vectors, prod, dirs, diag, b, idx, wts, xs, ys)


@njit(parallel=True, cache=True)
def accumulate_normal_matrix(event_offsets, detector_index, time_ns, weight, x, y, z, offsets,
                             used, selection, max_hits, charge, cores, variance, mat, cov,
                             response, n_ok):
    """mat[b] += A and cov[b] += B (see the module docstring) over the events
    of block b; ``variance`` is S, one value per detector. response[b, 0]
    (and 1) += g_l (g_m): Σ_e δl_e(v) = g_l · v, as in apply_operator."""
    n_events = event_offsets.size - 1
    n_blocks = mat.shape[0]
    for b in prange(n_blocks):
        rejected = np.empty(max_hits, dtype=np.bool_)
        corr = np.empty(max_hits)
        idx = np.empty(max_hits, dtype=np.int64)
        wts = np.empty(max_hits)
        xs = np.empty(max_hits)
        ys = np.empty(max_hits)
        u = np.empty((max_hits, 3))
        vv = np.empty((max_hits, 3))
        e_lo = (b * n_events) // n_blocks
        e_hi = ((b + 1) * n_events) // n_blocks
        for e in range(e_lo, e_hi):
            a = event_offsets[e]
            z_end = event_offsets[e + 1]
            st, le, me, ne, te, nu, c2, nr, rejecting, correcting = fit_event_selected(
                a, z_end, detector_index, time_ns, weight, x, y, z, offsets, used, selection,
                rejected, False, corr, charge, cores, e)
            if st != OK:
                continue
            n_ok[b] += 1
            k, g0, gxx, gxy, gyy = _event_design(a, z_end, detector_index, weight, x, y, z, used,
                                                 rejected, rejecting, le, me, ne, idx, wts, xs, ys)
            # U = W X and V = U G⁻¹; K = Uᵀ S U.
            k00 = k01 = k02 = k11 = k12 = k22 = 0.0
            for i in range(k):
                w = wts[i]
                u[i, 0] = w
                u[i, 1] = w * xs[i]
                u[i, 2] = w * ys[i]
                vv[i, 0] = g0 * u[i, 0]
                vv[i, 1] = gxx * u[i, 1] + gxy * u[i, 2]
                vv[i, 2] = gxy * u[i, 1] + gyy * u[i, 2]
                s = variance[idx[i]]
                k00 += s * u[i, 0] * u[i, 0]
                k01 += s * u[i, 0] * u[i, 1]
                k02 += s * u[i, 0] * u[i, 2]
                k11 += s * u[i, 1] * u[i, 1]
                k12 += s * u[i, 1] * u[i, 2]
                k22 += s * u[i, 2] * u[i, 2]
            for i in range(k):
                di = idx[i]
                si = variance[di]
                wi = wts[i]
                # (V K)_i, for the V K Vᵀ term.
                t0_ = vv[i, 0] * k00 + vv[i, 1] * k01 + vv[i, 2] * k02
                t1_ = vv[i, 0] * k01 + vv[i, 1] * k11 + vv[i, 2] * k12
                t2_ = vv[i, 0] * k02 + vv[i, 1] * k12 + vv[i, 2] * k22
                mat[b, di, di] += wi
                response[b, 0, di] += _C * (gxx * xs[i] + gxy * ys[i]) * wi
                response[b, 1, di] += _C * (gxy * xs[i] + gyy * ys[i]) * wi
                cov[b, di, di] += wi * wi * si
                for j in range(k):
                    dj = idx[j]
                    uv_ij = u[i, 0] * vv[j, 0] + u[i, 1] * vv[j, 1] + u[i, 2] * vv[j, 2]
                    uv_ji = u[j, 0] * vv[i, 0] + u[j, 1] * vv[i, 1] + u[j, 2] * vv[i, 2]
                    mat[b, di, dj] -= uv_ij
                    cov[b, di, dj] += (t0_ * vv[j, 0] + t1_ * vv[j, 1] + t2_ * vv[j, 2]
                                       - wi * si * uv_ij - wts[j] * variance[dj] * uv_ji)
