"""Plane-front least-squares fit of one shower, and its variant with a cone slope.

Model (docs/conventions.md §1), for the used hits j of an event, in metres with
τ_j = c (t_j − Δ̂_j − t_r) and positions taken from the first used hit r:

    τ_j + n z_j = T − l x_j − m y_j,   n = √(1 − l² − m²),   t0 = t_r + (T + u·r_r)/c

minimised in (T, l, m) with weights w_j. At fixed n the normal equations are
linear, and their solution is affine in n: l = l0 + n l1, m = m0 + n m1. The
fixed point of the iteration n ← √(1 − l(n)² − m(n)²) that non-flat arrays
need is therefore the root of a quadratic,

    (1 + l1² + m1²) n² + 2 (l0 l1 + m0 m1) n + (l0² + m0² − 1) = 0,

solved in closed form: exactly the limit of the iteration (its stable fixed
point is the larger root), with no tolerance. For a flat array l1 = m1 = 0
and n = √(1 − l0² − m0²).

A conical front (eascal.kernels.front) subtracts its corrections from the
times (``corr``, read only under the ``correcting`` flag) and refits with
:func:`fit_event`. With its slope fitted, :func:`fit_event_slope` solves
(T, l, m, α) of τ_j + n z_j = T − l x_j − m y_j + c α ρ_j with ρ_j from the
previous direction: at fixed n the normal equations are linear in (l, m, α),
their solution again affine in n, so the same closed-form quadratic gives n.

Status codes: eascal.kernels.status (the fits here give OK, TOO_FEW_HITS,
COLLINEAR and UNPHYSICAL).
"""

import numpy as np
from numba import njit

from .constants import C_M_PER_NS
from .status import COLLINEAR, OK, TOO_FEW_HITS, UNPHYSICAL

# det(S) below this fraction of trace(S)² means the hit pattern is a line.
COLLINEAR_RTOL = 1e-10
# det of the (x, y, ρ) moments below this fraction of det(x, y) · S_ρρ: ρ is
# an affine function of the positions and the slope is not determined.
_SLOPE_RTOL = 1e-8


# Reassociation and fused multiply-adds let LLVM schedule the 12 moment sums
# freely (+7 % measured); the result of an event still depends only on its
# own hits, so it is the same for any number of threads.
@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def fit_event(hits, detectors, start, stop, rejected, rejecting, corr, correcting):
    """Fit the hits start … stop − 1 of ``hits`` (:class:`eascal.kernels.records.EventHits`)
    on ``detectors`` (:class:`~eascal.kernels.records.Detectors`). Returns
    (status, l, m, n, t0, n_used).

    ``hits.weight`` of size 0 means unit weights; ``detectors.used[d]`` false
    drops the hits of detector d; with ``rejecting``, ``rejected[h − start]``
    true drops hit h; with ``correcting``, the time of hit h is taken as
    t_h − ``corr[h − start]``.
    """
    # Two inlined copies, with ``correcting`` a constant in each, so that the
    # plane path's loop has no test of it.
    if correcting:
        return _fit_event(hits, detectors, start, stop, rejected, rejecting, corr, True)
    return _fit_event(hits, detectors, start, stop, rejected, rejecting, corr, False)


@njit(cache=True, nogil=True, inline="always", fastmath={"reassoc", "contract"})
def _fit_event(hits, detectors, start, stop, rejected, rejecting, corr, correcting):
    detector_index, time_ns, weight = hits.detector_index, hits.time_ns, hits.weight
    x, y, z = detectors.x, detectors.y, detectors.z
    offsets, used = detectors.offsets, detectors.used
    # One pass of moments about the first used hit (position and time), then
    # centred: the shift keeps every term of the order of the shower's extent,
    # so that the centring loses no significant digits.
    weighted = weight.size > 0
    x_r = y_r = z_r = t_r = 0.0
    sw = sx = sy = sz = st = 0.0
    sxx = sxy = syy = sxz = syz = sxt = syt = 0.0
    n_used = 0
    for h in range(start, stop):
        d = detector_index[h]
        if not used[d] or (rejecting and rejected[h - start]):
            continue
        t = time_ns[h] - offsets[d]
        if correcting:
            t -= corr[h - start]
        if n_used == 0:
            x_r = x[d]
            y_r = y[d]
            z_r = z[d]
            t_r = t
        w = weight[h] if weighted else 1.0
        dx = x[d] - x_r
        dy = y[d] - y_r
        dz = z[d] - z_r
        dt = C_M_PER_NS * (t - t_r)
        sw += w
        sx += w * dx
        sy += w * dy
        sz += w * dz
        st += w * dt
        sxx += w * dx * dx
        sxy += w * dx * dy
        syy += w * dy * dy
        sxz += w * dx * dz
        syz += w * dy * dz
        sxt += w * dx * dt
        syt += w * dy * dt
        n_used += 1
    if n_used < 3:
        return TOO_FEW_HITS, np.nan, np.nan, np.nan, np.nan, n_used
    status, l, m, n, t0 = plane_of_moments(x_r, y_r, z_r, t_r, sw, sx, sy, sz, st, sxx, sxy,
                                           syy, sxz, syz, sxt, syt)
    return status, l, m, n, t0, n_used


# The flags of fit_event: its plane and the fast pass's are the same bits.
@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def plane_of_moments(x_r, y_r, z_r, t_r, sw, sx, sy, sz, st, sxx, sxy, syy, sxz, syz, sxt,
                     syt):
    """(status, l, m, n, t0) of the plane whose weighted moments about the
    reference hit (x_r, y_r, z_r, t_r) are Σw, Σw dx, …, Σw dy dt (dt in m:
    c (t − t_r)), centred here: OK, or COLLINEAR (the positions nearly on a
    line) or UNPHYSICAL (no unit direction) with NaN. The one home of the
    solve of :func:`fit_event` and of the fast pass
    (:mod:`eascal.kernels.fastpass`).

    Three hits at the corners of a right triangle, a vertical plane front:

    >>> plane_of_moments(0.0, 0.0, 0.0, 0.0, 3.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0,
    ...                  0.0, 0.0)
    (0, 0.0, 0.0, 1.0, 0.0)
    """
    mx = sx / sw
    my = sy / sw
    mz = sz / sw
    mt = st / sw
    sxx -= sx * mx
    sxy -= sx * my
    syy -= sy * my
    sxz -= sx * mz
    syz -= sy * mz
    sxt -= sx * mt
    syt -= sy * mt
    det = sxx * syy - sxy * sxy
    trace = sxx + syy
    if not (det > COLLINEAR_RTOL * trace * trace):
        return COLLINEAR, np.nan, np.nan, np.nan, np.nan
    l0 = (sxy * syt - syy * sxt) / det
    m0 = (sxy * sxt - sxx * syt) / det
    l1 = (sxy * syz - syy * sxz) / det
    m1 = (sxy * sxz - sxx * syz) / det
    qa = 1.0 + l1 * l1 + m1 * m1
    qb = 2.0 * (l0 * l1 + m0 * m1)
    qc = l0 * l0 + m0 * m0 - 1.0
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0.0:
        return UNPHYSICAL, np.nan, np.nan, np.nan, np.nan
    n = (-qb + np.sqrt(disc)) / (2.0 * qa)
    if n < 0.0:
        return UNPHYSICAL, np.nan, np.nan, np.nan, np.nan
    l = l0 + n * l1
    m = m0 + n * m1
    t0 = t_r + (mt + n * mz + l * mx + m * my + l * x_r + m * y_r + n * z_r) / C_M_PER_NS
    return OK, l, m, n, t0


@njit(cache=True, nogil=True, inline="always")
def residual(t, offset, t0, l, m, n, xd, yd, zd):
    """Measured minus fitted time of one hit, ns.

    >>> residual(10.0, 1.0, 5.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)  # vertical shower, detector at 0
    4.0
    """
    return t - offset - t0 + (l * xd + m * yd + n * zd) / C_M_PER_NS


@njit(cache=True, nogil=True, inline="always")
def hit_time(time_ns, h, corr, i, correcting):
    """Time of hit h, less its front correction ``corr[i]`` when correcting."""
    return time_ns[h] - corr[i] if correcting else time_ns[h]


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def fit_event_slope(hits, detectors, start, stop, rejected, rejecting, rho):
    """The fit of :func:`fit_event` with a 4th linear parameter, the cone
    slope α: t_j = t0 − u·r_j/c + α ρ_j, ρ_j = ``rho[h − start]`` (taken as
    fixed, from the previous direction). Returns (status, l, m, n, t0,
    n_used, α); status TOO_FEW_HITS with fewer than 5 used hits (ndf ≥ 1
    needs 5), COLLINEAR also when ρ is (nearly) an affine function of (x, y):
    the points (x, y, ρ) then lie on a plane and α is a tilt."""
    detector_index, time_ns, weight = hits.detector_index, hits.time_ns, hits.weight
    x, y, z = detectors.x, detectors.y, detectors.z
    offsets, used = detectors.offsets, detectors.used
    weighted = weight.size > 0
    x_r = y_r = z_r = t_r = 0.0
    sw = sx = sy = sz = st = sp = 0.0
    sxx = sxy = syy = sxz = syz = sxt = syt = 0.0
    sxp = syp = spp = spz = spt = 0.0
    n_used = 0
    for h in range(start, stop):
        d = detector_index[h]
        if not used[d] or (rejecting and rejected[h - start]):
            continue
        t = time_ns[h] - offsets[d]
        if n_used == 0:
            x_r = x[d]
            y_r = y[d]
            z_r = z[d]
            t_r = t
        w = weight[h] if weighted else 1.0
        dx = x[d] - x_r
        dy = y[d] - y_r
        dz = z[d] - z_r
        dt = C_M_PER_NS * (t - t_r)
        p = rho[h - start]
        sw += w
        sx += w * dx
        sy += w * dy
        sz += w * dz
        st += w * dt
        sp += w * p
        sxx += w * dx * dx
        sxy += w * dx * dy
        syy += w * dy * dy
        sxz += w * dx * dz
        syz += w * dy * dz
        sxt += w * dx * dt
        syt += w * dy * dt
        sxp += w * dx * p
        syp += w * dy * p
        spp += w * p * p
        spz += w * p * dz
        spt += w * p * dt
        n_used += 1
    if n_used < 5:
        return TOO_FEW_HITS, np.nan, np.nan, np.nan, np.nan, n_used, np.nan
    mx = sx / sw
    my = sy / sw
    mz = sz / sw
    mt = st / sw
    mp = sp / sw
    sxx -= sx * mx
    sxy -= sx * my
    syy -= sy * my
    sxz -= sx * mz
    syz -= sy * mz
    sxt -= sx * mt
    syt -= sy * mt
    sxp -= sx * mp
    syp -= sy * mp
    spp -= sp * mp
    spz -= sp * mz
    spt -= sp * mt
    det2 = sxx * syy - sxy * sxy
    trace = sxx + syy
    if not (det2 > COLLINEAR_RTOL * trace * trace):
        return COLLINEAR, np.nan, np.nan, np.nan, np.nan, n_used, np.nan
    # Normal equations of (l, m, b = −cα) at fixed n: S (l, m, b) = −(s_·t + n s_·z),
    # S the moment matrix of (x, y, ρ); the solution is affine in n.
    c00 = syy * spp - syp * syp
    c01 = sxp * syp - sxy * spp
    c02 = sxy * syp - syy * sxp
    c11 = sxx * spp - sxp * sxp
    c12 = sxy * sxp - sxx * syp
    c22 = det2
    det = sxx * c00 + sxy * c01 + sxp * c02
    if not (det > _SLOPE_RTOL * det2 * spp):
        return COLLINEAR, np.nan, np.nan, np.nan, np.nan, n_used, np.nan
    l0 = -(c00 * sxt + c01 * syt + c02 * spt) / det
    m0 = -(c01 * sxt + c11 * syt + c12 * spt) / det
    b0 = -(c02 * sxt + c12 * syt + c22 * spt) / det
    l1 = -(c00 * sxz + c01 * syz + c02 * spz) / det
    m1 = -(c01 * sxz + c11 * syz + c12 * spz) / det
    b1 = -(c02 * sxz + c12 * syz + c22 * spz) / det
    qa = 1.0 + l1 * l1 + m1 * m1
    qb = 2.0 * (l0 * l1 + m0 * m1)
    qc = l0 * l0 + m0 * m0 - 1.0
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0.0:
        return UNPHYSICAL, np.nan, np.nan, np.nan, np.nan, n_used, np.nan
    n = (-qb + np.sqrt(disc)) / (2.0 * qa)
    if n < 0.0:
        return UNPHYSICAL, np.nan, np.nan, np.nan, np.nan, n_used, np.nan
    l = l0 + n * l1
    m = m0 + n * m1
    b = b0 + n * b1
    t0 = t_r + (mt + n * mz + l * mx + m * my + b * mp + l * x_r + m * y_r
                + n * z_r) / C_M_PER_NS
    return OK, l, m, n, t0, n_used, -b / C_M_PER_NS

