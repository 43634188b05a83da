"""Kernels of the global least-squares solver (eascal.calib.solver).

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

from .constants import C_M_PER_NS
from .eventfit import fit_event_selected
from .passes import sum_event
from .profile import add_profile_sums
from .records import Detectors, EventHits, OperatorSums, PassSums
from .status import OK


@njit(cache=True, nogil=True, inline="always")
def _event_design(hits, detectors, start, stop, rejected, rejecting, axis, idx, wts, xs, ys):
    """Detectors, weights and the two direction columns of the used hits
    start … stop − 1 at the fitted direction ``axis`` = (l, m, n), into
    ``idx``, ``wts``, ``xs``, ``ys``; returns their number and the inverse
    of G (upper triangle, 6 values)."""
    detector_index, weight = hits.detector_index, hits.weight
    x, y, z, used = detectors.x, detectors.y, detectors.z, detectors.used
    l, m, n = axis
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
def _apply_event(hits, detectors, start, stop, fit, vectors, products, b, work):
    """Add the share of the event of hits start … stop − 1, fitted as
    ``fit`` (an EventFit), of A v (each v of ``vectors``), of the change of
    (l, m) and of diag A to row ``b`` of ``products`` (OperatorSums)."""
    rejected, _corr, idx, wts, xs, ys = work
    prod, dirs, diag = products.prod, products.dirs, products.diag
    k, g0, gxx, gxy, gyy = _event_design(hits, detectors, start, stop, rejected,
                                         fit.rejecting, (fit.l, fit.m, fit.n), idx, wts, xs, ys)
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
        dirs[b, q, 0] += C_M_PER_NS * c1
        dirs[b, q, 1] += C_M_PER_NS * c2


@njit(parallel=True, cache=True)
def apply_operator(event_offsets, detector_index, time_ns, weight, x, y, z, offsets, used,
                   selection, max_hits, charge, cores, vectors, prod, dirs, diag, n_ok):
    """prod[b, k] += A v_k, dirs[b, k] += Σ_e (δl_e, δm_e)(v_k), diag[b] += diag A,
    n_ok[b] += fitted events, for the events of block b.

    δl_e(v) is the change of the event's fitted l when the offsets change by
    +v (so a plane v = −(a x + b y)/c gives δl = −a on a flat array).
    """
    hits = EventHits(event_offsets, detector_index, time_ns, weight, charge, cores)
    detectors = Detectors(x, y, z, offsets, used)
    products = OperatorSums(prod, dirs, diag, n_ok)
    none = np.empty((0, 0))
    none_i = np.empty((0, 0), dtype=np.int64)
    no_profile = (np.empty((0, 0, 0, 0)), np.empty((0, 0, 0)), np.empty((0, 0, 0)),
                  np.empty((0, 0, 0, 0)), np.empty((0, 0, 0)))
    no_sums = PassSums(none, none, none, none, none_i, none_i, none_i, np.empty(0), *no_profile)
    no_fits = (np.empty(0, dtype=np.int8), np.empty(0), np.empty(0))
    n_blocks = prod.shape[0]
    for b in prange(n_blocks):
        _sweep_block(hits, detectors, selection, max_hits, b, n_blocks, no_fits, no_sums,
                     vectors, products, False)


@njit(parallel=True, cache=True)
def calibration_pass_products(event_offsets, detector_index, time_ns, weight, x, y, z, offsets,
                              used, selection, max_hits, status, l, m, sum_w, sum_w2, sum_wr,
                              sum_wr2, count, rejected_count, charge, cores, vectors, prod,
                              dirs, diag, n_ok, dropped_count, span, profile_gram, profile_rhs,
                              profile_stats, profile_tilt, profile_detector_tilt):
    """passes.calibration_pass and :func:`apply_operator` in one sweep: each
    event is fitted once, its residuals (and, with ``profile_gram`` rows, the
    front profile's normal equations) summed and A applied to ``vectors``."""
    hits = EventHits(event_offsets, detector_index, time_ns, weight, charge, cores)
    detectors = Detectors(x, y, z, offsets, used)
    sums = PassSums(sum_w, sum_w2, sum_wr, sum_wr2, count, rejected_count, dropped_count, span,
                    profile_gram, profile_rhs, profile_stats, profile_tilt,
                    profile_detector_tilt)
    products = OperatorSums(prod, dirs, diag, n_ok)
    n_blocks = prod.shape[0]
    for b in prange(n_blocks):
        _sweep_block(hits, detectors, selection, max_hits, b, n_blocks, (status, l, m), sums,
                     vectors, products, True)


@njit(cache=True, nogil=True)
def _sweep_block(hits, detectors, selection, max_hits, b, n_blocks, fits, sums, vectors,
                 products, residuals):
    """Block ``b`` of ``n_blocks`` of both kernels above (:func:`_sweep_event`)."""
    n_events = hits.event_offsets.size - 1
    work = _work(max_hits)
    profile_work = np.empty((3, selection.profile_nodes.size + 1))
    for e in range((b * n_events) // n_blocks, ((b + 1) * n_events) // n_blocks):
        _sweep_event(hits, detectors, selection, e, b, fits, sums, vectors, products,
                     residuals, work, profile_work)


@njit(cache=True, nogil=True, inline="always")
def _work(max_hits):
    """Per-block work buffers: rejected, corr, idx, wts, xs, ys."""
    return (np.empty(max_hits, dtype=np.bool_), np.empty(max_hits),
            np.empty(max_hits, dtype=np.int64), np.empty(max_hits), np.empty(max_hits),
            np.empty(max_hits))


@njit(cache=True, nogil=True, inline="always")
def _sweep_event(hits, detectors, selection, e, b, fits, sums, vectors, products, residuals,
                 work, profile_work):
    """Event ``e`` of both kernels above: the fit, (with ``residuals``) its
    (status, l, m) into ``fits`` and the sums of a calibration pass, and the
    products, into row ``b``."""
    rejected, corr = work[0], work[1]
    fit = fit_event_selected(hits, detectors, selection, e, rejected, corr, False)
    if residuals:
        status, l, m = fits
        status[e] = fit.status
        l[e] = fit.l
        m[e] = fit.m
        sum_event(hits, detectors, e, b, fit, rejected, corr, sums)
        if sums.profile_gram.shape[0] > 0 and fit.status == OK:
            add_profile_sums(hits, detectors, selection, e, b, fit, rejected, corr, sums,
                             profile_work)
    if fit.status == OK:
        products.n_ok[b] += 1
        _apply_event(hits, detectors, hits.event_offsets[e], hits.event_offsets[e + 1], fit,
                     vectors, products, b, work)


@njit(parallel=True, cache=True)
def accumulate_normal_matrix(event_offsets, detector_index, time_ns, weight, x, y, z, offsets,
                             used, selection, max_hits, charge, cores, variance, rank, mat,
                             cov, response, n_ok):
    """mat[b] += A and cov[b] += B (see the module docstring) over the events
    of block b, upper triangles only (the caller mirrors them); ``variance``
    is S, one value per detector, and of size 0 skips B. response[b, 0] (and
    1) += g_l (g_m): Σ_e δl_e(v) = g_l · v, as in apply_operator. Rows and
    columns of ``mat`` and ``cov`` are ``rank[d]`` for detector d: a spatial
    order makes a shower's footprint a compact block, which the cache likes.

    With centred columns G⁻¹ is block-diagonal and the entries of U G⁻¹ Uᵀ are
    h_ij = w_i w_j (g0 + x_i (gxx x_j + gxy y_j) + y_i (gxy x_j + gyy y_j)).
    The event's hits are visited in detector order, so that j ≥ i writes the
    upper triangle and every row is walked forwards.
    """
    hits = EventHits(event_offsets, detector_index, time_ns, weight, charge, cores)
    detectors = Detectors(x, y, z, offsets, used)
    n_blocks = mat.shape[0]
    for b in prange(n_blocks):
        _normal_matrix_block(hits, detectors, selection, max_hits, b, n_blocks, variance, rank,
                             mat, cov, response, n_ok)


@njit(cache=True, nogil=True)
def _normal_matrix_block(hits, detectors, selection, max_hits, b, n_blocks, variance, rank, mat,
                         cov, response, n_ok):
    """Block ``b`` of ``n_blocks`` of :func:`accumulate_normal_matrix`."""
    event_offsets = hits.event_offsets
    n_events = event_offsets.size - 1
    want_cov = variance.size > 0
    rejected = np.empty(max_hits, dtype=np.bool_)
    corr = np.empty(max_hits)
    idx = np.empty(max_hits, dtype=np.int64)
    wts = np.empty(max_hits)
    xs = np.empty(max_hits)
    ys = np.empty(max_hits)
    # G⁻¹-rotated columns: h_ij = w_i w_j (g0 + xs_i p_x_j + ys_i p_y_j).
    p_x = np.empty(max_hits)
    p_y = np.empty(max_hits)
    sv = np.empty(max_hits)
    e_lo = (b * n_events) // n_blocks
    e_hi = ((b + 1) * n_events) // n_blocks
    for e in range(e_lo, e_hi):
        fit = fit_event_selected(hits, detectors, selection, e, rejected, corr, False)
        if fit.status != OK:
            continue
        n_ok[b] += 1
        k, g0, gxx, gxy, gyy = _event_design(hits, detectors, event_offsets[e],
                                             event_offsets[e + 1], rejected, fit.rejecting,
                                             (fit.l, fit.m, fit.n), idx, wts, xs, ys)
        for i in range(k):
            p_x[i] = rank[idx[i]]
        order = np.argsort(p_x[:k])
        idx[:k] = idx[:k][order]
        wts[:k] = wts[:k][order]
        xs[:k] = xs[:k][order]
        ys[:k] = ys[:k][order]
        # K = Uᵀ S U, for the U G⁻¹ K G⁻¹ Uᵀ term of B.
        k00 = k01 = k02 = k11 = k12 = k22 = 0.0
        for i in range(k):
            p_x[i] = gxx * xs[i] + gxy * ys[i]
            p_y[i] = gxy * xs[i] + gyy * ys[i]
            response[b, 0, idx[i]] += C_M_PER_NS * p_x[i] * wts[i]
            response[b, 1, idx[i]] += C_M_PER_NS * p_y[i] * wts[i]
            if want_cov:
                s = variance[idx[i]]
                sv[i] = s
                w2 = s * wts[i] * wts[i]
                k00 += w2
                k01 += w2 * xs[i]
                k02 += w2 * ys[i]
                k11 += w2 * xs[i] * xs[i]
                k12 += w2 * xs[i] * ys[i]
                k22 += w2 * ys[i] * ys[i]
        # G⁻¹ K G⁻¹ (symmetric), for B's last term.
        m00 = g0 * k00 * g0
        m01 = g0 * (k01 * gxx + k02 * gxy)
        m02 = g0 * (k01 * gxy + k02 * gyy)
        q11 = k11 * gxx + k12 * gxy
        q12 = k11 * gxy + k12 * gyy
        q21 = k12 * gxx + k22 * gxy
        q22 = k12 * gxy + k22 * gyy
        m11 = gxx * q11 + gxy * q21
        m12 = gxx * q12 + gxy * q22
        m22 = gxy * q12 + gyy * q22
        for i in range(k):
            di = rank[idx[i]]
            wi = wts[i]
            row = mat[b, di]
            row[di] += wi
            if want_cov:
                crow = cov[b, di]
                crow[di] += wi * wi * sv[i]
                # (G⁻¹ K G⁻¹ X_i) for the V K Vᵀ term.
                t0 = m00 + m01 * xs[i] + m02 * ys[i]
                t1 = m01 + m11 * xs[i] + m12 * ys[i]
                t2 = m02 + m12 * xs[i] + m22 * ys[i]
            for j in range(i, k):
                dj = rank[idx[j]]
                wj = wts[j]
                h = wi * wj * (g0 + xs[i] * p_x[j] + ys[i] * p_y[j])
                row[dj] -= h
                if want_cov:
                    crow[dj] += (wi * wj * (t0 + t1 * xs[j] + t2 * ys[j])
                                 - (wi * sv[i] + wj * sv[j]) * h)
