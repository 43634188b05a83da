"""The learned front profile of one event: its corrections and its normal equations.

Model (``Selection.profile_nodes`` of K ≥ 2 nodes): the front lags the
plane by P_b(ρ), ρ the distance from the shower axis in the shower plane
(as :func:`eascal.kernels.front.axis_distance`), P_b piecewise linear on
the nodes ρ_0 = 0 < ρ_1 < … < ρ_{K−1} (hat basis B_k) and constant beyond
the last, one profile per band b of sec θ (``Selection.profile_sec``: the
interior band edges, ascending; ``Selection.profile_values`` (bands, K)).

:func:`add_profile_sums` adds one fitted event to the normal equations of
a change δP of the profile of its band, with the event's own fit taken into
account: the residuals r of a fit are orthogonal to its design [1, u, v]
(u = x − (l/n) z, v = y − (m/n) z, as in eascal.kernels.passes.add_leverages),
so a change δP moves them by (1 − H) B δP, H the event's hat matrix. The
Gram matrix is therefore that of the projected basis,
Σ_e Bᵀ W (1 − H) B = Σ_e (Bᵀ W B − Mᵀ G⁻¹ M), M = Xᵀ W B, and the right-hand
side Σ_e Bᵀ W r (r ⊥ X already). Solving it is a Gauss-Newton step for P at
fixed offsets (eascal.calib.profile).

Identifiability: for a vertical shower ρ² = |r − r_c|² is |r − c|² plus a
plane and a constant in each event, which its fit takes: a front
P = β ρ² is the offsets' pattern Δ_j = β |r_j − c|², for any cores. Only
inclined showers (ρ in the shower plane) tell them apart. The normal
equations therefore carry one more column, that pattern q_j, so that the
step solves the profile and that mode of the offsets together
(eascal.calib.profile), and the offsets' residual step leaves it alone.
What tells them apart is the directions: a front β ρ² that the fits do not
model tilts event e by a gradient −2β (r_c − c) of the times, its fitted
direction by +2cβ (X_e, Y_e), so the fitted (l, m) follow the core, which
true directions do not. The sums therefore also hold what the correlation
of the fitted directions with the core, Σ_e (l_e − l̄)(X_e − X̄) + (m_e − m̄)(Y_e − Ȳ),
is and how each column moves it: subtracting δ B_k from the times moves
(l_e, m_e) by c δ a_k, a_k the gradient of the event's fit of B_k.
"""

import numpy as np
from numba import njit

from .planefit import hit_time, residual

#: Columns of PassSums.profile_stats, per band: events, hits, Σ w, Σ w r²,
#: and over the events whose core is inside the box of ``profile_quad``:
#: Σ l X, Σ l, Σ m Y, Σ m, Σ X, Σ Y, (X, Y) the core less the centre c of
#: the quadratic mode, and their number.
PROFILE_EVENTS, PROFILE_HITS, PROFILE_SW, PROFILE_SWR2 = 0, 1, 2, 3
PROFILE_LX, PROFILE_L, PROFILE_MY, PROFILE_M, PROFILE_X, PROFILE_Y = 4, 5, 6, 7, 8, 9
PROFILE_INSIDE = 10
#: ... and over every event Σ X, Σ Y, Σ (X² + Y²): whether the cores move.
PROFILE_XA, PROFILE_YA, PROFILE_R2A = 11, 12, 13
PROFILE_STATS = 14
#: Particle counts k that start the classes of the learned hit weights
#: (:func:`learned_weights`): k < 2, 2–3, 4–9, ≥ 10. At fixed ρ the earliest
#: of k particles is late by ~1/k of one particle's delay (on CORSIKA fronts,
#: 20–40 m: 7.2 ns at k = 1, 2.5 ns at k = 2–3, 1.1 ns at k = 4–9), and so
#: spread.
WEIGHT_CLASS_EDGES = (2.0, 4.0, 10.0)
WEIGHT_CLASSES = len(WEIGHT_CLASS_EDGES) + 1
#: Columns of PassSums.profile_tilt, per band and column k: Σ X a_k,x, Σ a_k,x,
#: Σ Y a_k,y, Σ a_k,y, a_k the gradient (ns/m) of the event's fit of B_k;
#: PassSums.profile_detector_tilt holds the same per detector, a the
#: gradient of the fit of the detector's indicator. From column
#: PROFILE_VAR_R2 on, per node k < K and weight class c, the sums of the
#: delays' variance (:func:`add_variance_sums`): Σ B_k r² at PROFILE_VAR_R2 + c,
#: Σ B_k (1 − h) at PROFILE_VAR_N + c (unused in the detector rows).
PROFILE_VAR_R2 = 4
PROFILE_VAR_N = PROFILE_VAR_R2 + WEIGHT_CLASSES
PROFILE_TILT = PROFILE_VAR_N + WEIGHT_CLASSES
#: Entries of ``Selection.profile_quad`` of a learning pass (c_x, c_y, 1/S²
#: and the core box); with learned weights it goes on with the variance
#: table σ²_c(ρ_k), WEIGHT_CLASSES rows of K (row-major; NaN before the
#: first pass has measured it: unit weights, the sums still taken).
PROFILE_QUAD_SIZE = 7


@njit(cache=True, nogil=True, inline="always")
def profile_band(sec_edges, n):
    """The band of an event of cos θ = ``n``: the number of interior edges
    ``sec_edges`` (ascending, in sec θ) at or below sec θ."""
    s = 1.0 / n if n > 0.0 else np.inf
    b = 0
    for e in sec_edges:
        if s >= e:
            b += 1
    return b


@njit(cache=True, nogil=True, inline="always")
def hat_position(nodes, rho):
    """(i, f): ρ lies between nodes i and i + 1 at the fraction f, so that
    B_i(ρ) = 1 − f and B_{i+1}(ρ) = f; beyond the last node (i, f) = (K − 2, 1)."""
    k = nodes.size
    if rho >= nodes[k - 1]:
        return k - 2, 1.0
    i = 0
    while rho >= nodes[i + 1]:
        i += 1
    return i, (rho - nodes[i]) / (nodes[i + 1] - nodes[i])


@njit(cache=True, nogil=True, inline="always")
def axis_distance(xd, yd, zd, core, axis):
    """ρ of a detector at (xd, yd, zd): its distance from the axis of
    direction ``axis`` = (l, m, n) through ``core``, in the shower plane."""
    dx = xd - core[0]
    dy = yd - core[1]
    dz = zd - core[2]
    along = axis[0] * dx + axis[1] * dy + axis[2] * dz
    r2 = dx * dx + dy * dy + dz * dz - along * along
    return np.sqrt(r2) if r2 > 0.0 else 0.0


@njit(cache=True, nogil=True)
def profile_corrections(hits, detectors, start, stop, core, axis, selection, corr):
    """Fill ``corr[h − start]`` = P_b(ρ_h) for every hit of the event, b the
    band of the direction ``axis``, ρ from ``core`` (x, y, z)."""
    detector_index = hits.detector_index
    x, y, z = detectors.x, detectors.y, detectors.z
    nodes = selection.profile_nodes
    values = selection.profile_values[profile_band(selection.profile_sec, axis[2])]
    for h in range(start, stop):
        d = detector_index[h]
        i, f = hat_position(nodes, axis_distance(x[d], y[d], z[d], core, axis))
        corr[h - start] = (1.0 - f) * values[i] + f * values[i + 1]


@njit(cache=True, nogil=True, inline="always")
def weight_class(charge, h):
    """The weight class of hit ``h`` (:data:`WEIGHT_CLASS_EDGES` of its
    particle count ``charge[h]``); 0 without charges.

    >>> weight_class(np.array([1.0, 3.0, 12.0]), 2), weight_class(np.empty(0), 0)
    (3, 0)
    """
    if charge.size == 0:
        return 0
    c = 0
    for e in WEIGHT_CLASS_EDGES:
        if charge[h] >= e:
            c += 1
    return c


@njit(cache=True, nogil=True, inline="always")
def sums_variance(selection):
    """Whether a learning pass sums the delays' variance (learned weights).

    >>> from eascal.reco.selection import EventSelection
    >>> sums_variance(EventSelection().kernel_array())
    False
    """
    return selection.profile_quad.size > PROFILE_QUAD_SIZE


@njit(cache=True, nogil=True, inline="always")
def weights_learned(selection):
    """Whether the fits weight the hits by a learned variance table (one
    that a pass has measured: not NaN).

    >>> from eascal.reco.selection import EventSelection
    >>> sel = EventSelection().kernel_array()
    >>> weights_learned(sel._replace(profile_quad=np.r_[np.zeros(7), np.nan, np.nan]))
    False
    """
    return sums_variance(selection) and np.isfinite(selection.profile_quad[PROFILE_QUAD_SIZE])


@njit(cache=True, nogil=True, inline="always")
def hit_variance(selection, c, i, f):
    """σ²_c(ρ) of the table in ``selection.profile_quad`` between nodes i
    and i + 1 at the fraction f (linear, constant beyond the last node).

    >>> from eascal.reco.selection import EventSelection
    >>> sel = EventSelection().kernel_array()._replace(
    ...     profile_nodes=np.array([0.0, 10.0]),
    ...     profile_quad=np.r_[np.zeros(7), 1.0, 4.0, 9.0, 16.0])
    >>> hit_variance(sel, 1, 0, 0.5)
    12.5
    """
    table = selection.profile_quad
    k = selection.profile_nodes.size
    at = PROFILE_QUAD_SIZE + c * k + i
    return (1.0 - f) * table[at] + f * table[at + 1]


@njit(cache=True, nogil=True)
def learned_weights(hits, detectors, start, stop, core, axis, selection, out):
    """``out[h − start]`` = w_h / σ²_c(ρ_h) for every hit of the event: its
    weight (1 without weights) over the learned variance of the delays at
    its distance ρ_h from the axis ``axis`` through ``core`` and in its
    particle-count class c (:func:`weight_class`). Inverse-variance weights
    make the fit's direction error uncorrelated, to first order, with its
    residuals: with unit weights the hits far from the axis, whose delays
    spread by tens of ns, set the direction, and ρ about that direction
    then follows the residuals (docs/method.md §10).

    >>> from eascal.kernels.records import Detectors, EventHits
    >>> from eascal.reco.selection import EventSelection
    >>> sel = EventSelection().kernel_array()._replace(
    ...     profile_nodes=np.array([0.0, 10.0]),
    ...     profile_quad=np.r_[np.zeros(7), 1.0, 4.0, 1.0, 1.0])
    >>> hits = EventHits(np.array([0, 2]), np.array([0, 1], np.int32), np.zeros(2), np.empty(0),
    ...                  np.array([1.0, 1.0]), np.empty((0, 2)))
    >>> detectors = Detectors(np.array([0.0, 10.0]), np.zeros(2), np.zeros(2), np.zeros(2),
    ...                       np.ones(2, np.bool_))
    >>> out = np.empty(2)
    >>> learned_weights(hits, detectors, 0, 2, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), sel, out)
    >>> out.tolist()
    [1.0, 0.25]
    """
    detector_index, weight, charge = hits.detector_index, hits.weight, hits.charge
    x, y, z = detectors.x, detectors.y, detectors.z
    nodes = selection.profile_nodes
    weighted = weight.size > 0
    for h in range(start, stop):
        d = detector_index[h]
        i, f = hat_position(nodes, axis_distance(x[d], y[d], z[d], core, axis))
        w = weight[h] if weighted else 1.0
        out[h - start] = w / hit_variance(selection, weight_class(charge, h), i, f)


@njit(cache=True, nogil=True, inline="always")
def _add_pair(gram, i, bi, j, bj, w):
    """gram[i, j] and gram[j, i] += w b_i b_j (once on the diagonal)."""
    gram[i, j] += w * bi * bj
    if i != j:
        gram[j, i] += w * bi * bj


@njit(cache=True, nogil=True)
def add_profile_sums(hits, detectors, selection, event, block, fit, rejected, corr, sums,
                     work):
    """Add event ``event``, fitted as ``fit`` (OK, with its ``rejected`` and
    ``corr`` buffers), to row ``block`` of the profile's normal equations in
    ``sums`` (PassSums.profile_gram, profile_rhs, profile_stats; see the
    module docstring), and the direction–core sums (profile_stats,
    profile_tilt). Column K (the last) is the offsets' quadratic mode
    q_j = |r_j − c|²/S² (``selection.profile_quad`` = (c_x, c_y, 1/S², the
    box x_lo, x_hi, y_lo, y_hi of the cores that enter the direction–core
    sums: those of cores outside the array are pulled inwards, and their
    errors tilt the fits). With learned weights (:func:`weights_learned`)
    every hit's weight is that of :func:`learned_weights` at the fit's
    axis, and with :func:`sums_variance` the variance sums of the delays
    (:func:`add_variance_sums`) are taken too.
    ``work`` is a (3, K + 1) buffer."""
    a = hits.event_offsets[event]
    z_end = hits.event_offsets[event + 1]
    detector_index, time_ns, weight = hits.detector_index, hits.time_ns, hits.weight
    charge = hits.charge
    x, y, z = detectors.x, detectors.y, detectors.z
    offsets, used = detectors.offsets, detectors.used
    nodes = selection.profile_nodes
    k_nodes = nodes.size
    learned = weights_learned(selection)
    n_cols = k_nodes + 1
    qx, qy, q_scale = selection.profile_quad[0], selection.profile_quad[1], \
        selection.profile_quad[2]
    weighted = weight.size > 0
    le, me, ne, te = fit.l, fit.m, fit.n, fit.t0
    core = (fit.core_x, fit.core_y, fit.core_z)
    axis = (le, me, ne)
    gl, gm = le / ne, me / ne
    band = profile_band(selection.profile_sec, ne)
    gram = sums.profile_gram[block, band]
    rhs = sums.profile_rhs[block, band]
    stats = sums.profile_stats[block, band]
    m0, mu, mv = work[0], work[1], work[2]
    for k in range(n_cols):
        m0[k] = 0.0
        mu[k] = 0.0
        mv[k] = 0.0
    u0 = v0 = 0.0
    first = True
    sw = su = sv = suu = suv = svv = swr2 = 0.0
    n_hits = 0
    for h in range(a, z_end):
        d = detector_index[h]
        if not used[d] or (fit.rejecting and rejected[h - a]):
            continue
        w = weight[h] if weighted else 1.0
        r = residual(hit_time(time_ns, h, corr, h - a, fit.correcting), offsets[d], te, le, me,
                     ne, x[d], y[d], z[d])
        i, f = hat_position(nodes, axis_distance(x[d], y[d], z[d], core, axis))
        if learned:
            w /= hit_variance(selection, weight_class(charge, h), i, f)
        bi = 1.0 - f
        q = ((x[d] - qx) ** 2 + (y[d] - qy) ** 2) * q_scale
        _add_pair(gram, i, bi, i, bi, w)
        _add_pair(gram, i, bi, i + 1, f, w)
        _add_pair(gram, i + 1, f, i + 1, f, w)
        _add_pair(gram, i, bi, k_nodes, q, w)
        _add_pair(gram, i + 1, f, k_nodes, q, w)
        _add_pair(gram, k_nodes, q, k_nodes, q, w)
        rhs[i] += w * bi * r
        rhs[i + 1] += w * f * r
        rhs[k_nodes] += w * q * r
        u = x[d] - gl * z[d]
        v = y[d] - gm * z[d]
        if first:
            u0 = u
            v0 = v
            first = False
        du = u - u0
        dv = v - v0
        m0[i] += w * bi
        m0[i + 1] += w * f
        m0[k_nodes] += w * q
        mu[i] += w * bi * du
        mu[i + 1] += w * f * du
        mu[k_nodes] += w * q * du
        mv[i] += w * bi * dv
        mv[i + 1] += w * f * dv
        mv[k_nodes] += w * q * dv
        sw += w
        su += w * du
        sv += w * dv
        suu += w * du * du
        suv += w * du * dv
        svv += w * dv * dv
        swr2 += w * r * r
        n_hits += 1
    if n_hits == 0:
        return
    # The event's hat matrix with centred columns: G⁻¹ = diag(1/Σw, S⁻¹).
    mean_u = su / sw
    mean_v = sv / sw
    suu -= su * mean_u
    suv -= su * mean_v
    svv -= sv * mean_v
    det = suu * svv - suv * suv
    gxx = svv / det
    gxy = -suv / det
    gyy = suu / det
    for k in range(n_cols):
        mu[k] -= mean_u * m0[k]
        mv[k] -= mean_v * m0[k]
    for k in range(n_cols):
        if m0[k] == 0.0:
            continue
        for q in range(n_cols):
            if m0[q] == 0.0:
                continue
            gram[k, q] -= (m0[k] * m0[q] / sw + mu[k] * (gxx * mu[q] + gxy * mv[q])
                           + mv[k] * (gxy * mu[q] + gyy * mv[q]))
    stats[PROFILE_EVENTS] += 1.0
    stats[PROFILE_HITS] += n_hits
    stats[PROFILE_SW] += sw
    stats[PROFILE_SWR2] += swr2
    stats[PROFILE_XA] += fit.core_x - qx
    stats[PROFILE_YA] += fit.core_y - qy
    stats[PROFILE_R2A] += (fit.core_x - qx) ** 2 + (fit.core_y - qy) ** 2
    if sums_variance(selection):
        add_variance_sums(hits, detectors, selection, fit, rejected, corr,
                          sums.profile_tilt[block, band], a, z_end,
                          (sw, u0 + mean_u, v0 + mean_v, gxx, gxy, gyy))
    quad = selection.profile_quad
    if not (quad[3] <= fit.core_x <= quad[4] and quad[5] <= fit.core_y <= quad[6]):
        return
    cx = fit.core_x - qx
    cy = fit.core_y - qy
    stats[PROFILE_INSIDE] += 1.0
    stats[PROFILE_LX] += le * cx
    stats[PROFILE_L] += le
    stats[PROFILE_MY] += me * cy
    stats[PROFILE_M] += me
    stats[PROFILE_X] += cx
    stats[PROFILE_Y] += cy
    # How each detector's offset moves T: its indicator's fitted gradient.
    det_tilt = sums.profile_detector_tilt[block]
    xcen = u0 + mean_u
    ycen = v0 + mean_v
    for h in range(a, z_end):
        d = detector_index[h]
        if not used[d] or (fit.rejecting and rejected[h - a]):
            continue
        w = weight[h] if weighted else 1.0
        if learned:
            i, f = hat_position(nodes, axis_distance(x[d], y[d], z[d], core, axis))
            w /= hit_variance(selection, weight_class(charge, h), i, f)
        du = x[d] - gl * z[d] - xcen
        dv = y[d] - gm * z[d] - ycen
        ax = w * (gxx * du + gxy * dv)
        ay = w * (gxy * du + gyy * dv)
        det_tilt[d, 0] += cx * ax
        det_tilt[d, 1] += ax
        det_tilt[d, 2] += cy * ay
        det_tilt[d, 3] += ay
    tilt = sums.profile_tilt[block, band]
    for k in range(n_cols):
        ax = gxx * mu[k] + gxy * mv[k]
        ay = gxy * mu[k] + gyy * mv[k]
        tilt[k, 0] += cx * ax
        tilt[k, 1] += ax
        tilt[k, 2] += cy * ay
        tilt[k, 3] += ay


@njit(cache=True, nogil=True)
def add_variance_sums(hits, detectors, selection, fit, rejected, corr, tilt, a, z_end, hat):
    """Add the hits of one fitted event (hits a … z_end − 1) to the variance
    sums of their band's rows ``tilt`` (PassSums.profile_tilt[block, band]):
    per node k and weight class c, Σ B_k r² and Σ B_k (1 − h), h the hit's
    leverage in the event's fit (``hat`` = (Σ w, ū, v̄, S⁻¹ as xx, xy, yy),
    the fit's weights), so that their ratio estimates σ²_c(ρ_k) without the
    shrinkage of the residuals by the fit (E r² = σ² (1 − h) for
    inverse-variance weights)."""
    detector_index, time_ns, weight, charge = (hits.detector_index, hits.time_ns, hits.weight,
                                               hits.charge)
    x, y, z = detectors.x, detectors.y, detectors.z
    offsets, used = detectors.offsets, detectors.used
    nodes = selection.profile_nodes
    weighted = weight.size > 0
    learned = weights_learned(selection)
    le, me, ne, te = fit.l, fit.m, fit.n, fit.t0
    core = (fit.core_x, fit.core_y, fit.core_z)
    axis = (le, me, ne)
    gl, gm = le / ne, me / ne
    sw, ubar, vbar, gxx, gxy, gyy = hat
    for h in range(a, z_end):
        d = detector_index[h]
        if not used[d] or (fit.rejecting and rejected[h - a]):
            continue
        r = residual(hit_time(time_ns, h, corr, h - a, fit.correcting), offsets[d], te, le, me,
                     ne, x[d], y[d], z[d])
        i, f = hat_position(nodes, axis_distance(x[d], y[d], z[d], core, axis))
        c = weight_class(charge, h)
        w = weight[h] if weighted else 1.0
        if learned:
            w /= hit_variance(selection, c, i, f)
        du = x[d] - gl * z[d] - ubar
        dv = y[d] - gm * z[d] - vbar
        free = max(1.0 - w * (1.0 / sw + du * (gxx * du + gxy * dv)
                              + dv * (gxy * du + gyy * dv)), 0.0)
        tilt[i, PROFILE_VAR_R2 + c] += (1.0 - f) * r * r
        tilt[i, PROFILE_VAR_N + c] += (1.0 - f) * free
        tilt[i + 1, PROFILE_VAR_R2 + c] += f * r * r
        tilt[i + 1, PROFILE_VAR_N + c] += f * free
