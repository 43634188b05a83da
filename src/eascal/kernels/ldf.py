"""The shower core of one event from the NKG likelihood of its particle counts.

With ``Selection.core_ldf`` (EventSelection(core='ldf')), the conical front
(eascal.kernels.front) takes its core from :func:`ldf_core`: the Poisson
likelihood of the particle counts (the charges) of every used detector, 0
for a detector not hit, under the NKG lateral distribution, with the plane
fit's direction; once per event, kept through the rejection rounds. Its
cost is a few passes over all used detectors per event. The model's
parameters are the ``ldf_*`` fields of the :class:`eascal.kernels.records.Selection`.

On real showers (issue 11's CORSIKA case, docs/method.md §10,
studies/ldf_core_bias.py) the NKG of the defaults follows the lateral
distribution within 15 % from 3 to 200 m, and the cores inside the array
are unbiased (tests/test_ldf_corsika.py); the cores of showers that fall
outside, whose hits hold one or two particles, are fitted tens of metres
inside it: the inward pull of the core comes from them.
"""

import math

import numpy as np
from numba import njit

_LDF_MAX_STEP = 0.25  # largest core step per iteration, in Molière radii
_LDF_TOL = 0.1        # m: stop when the core moves less
_LDF_HALVINGS = 4     # step halvings while the likelihood does not increase
_LDF_STARTS = 5       # starting points of the core fit (see ldf_core)
_LDF_REACH = (0.25, 0.5, 1.0)  # beyond the largest charge, in Molière radii


# The NKG shape f(r) = x^(s−2) (1 + x)^(s−4.5), x = max(r, r_min)/r_M, is
# read from a table held in ``Selection.ldf_table`` (filled by
# :func:`ldf_table`): nodes at u = r/r_min = 2^e (1/2 + j/128), e ≥ 1, 64
# per octave, entry k = 64 (e − 1) + j, up to u = 2^29, linear in between
# (one frexp instead of two logarithms and an exponential; the relative
# error of the interpolation is below 5e-4 up to 1 km and 7e-4 to 20 km, and
# the likelihood is that of the interpolated f, so the fit is exact for it).
# Flat inside r_min.
_LDF_OCTAVES = 28
_LDF_PER_OCTAVE = 64
LDF_TABLE_SIZE = _LDF_PER_OCTAVE * _LDF_OCTAVES + 1


@njit(cache=True, nogil=True)
def ldf_table(age, inv_rm, r_min, out):
    """Fill ``out`` (LDF_TABLE_SIZE entries) with the nodes of the NKG shape
    of age s = ``age``, 1/r_M = ``inv_rm`` and flat core ``r_min`` (m).

    >>> table = np.empty(LDF_TABLE_SIZE)
    >>> ldf_table(1.2, 1.0 / 120.0, 5.0, table)  # s = 1.2, r_M = 120 m, flat inside 5 m
    >>> bool(np.isclose(table[0], (5 / 120) ** -0.8 * (1 + 5 / 120) ** -3.3))  # its value at r_min
    True
    """
    for k in range(LDF_TABLE_SIZE):
        e = 1 + k // _LDF_PER_OCTAVE
        r = r_min * 2.0 ** e * (0.5 + (k % _LDF_PER_OCTAVE) / (2.0 * _LDF_PER_OCTAVE))
        x = r * inv_rm
        out[k] = np.exp((age - 2.0) * np.log(x) + (age - 4.5) * np.log1p(x))


@njit(cache=True, nogil=True, inline="always")
def nkg_shape(r, table, r_min):
    """(f, d log f/dr) of the tabulated NKG shape at axis distance r.

    >>> table = np.empty(LDF_TABLE_SIZE)
    >>> ldf_table(1.2, 1.0 / 120.0, 5.0, table)
    >>> nkg_shape(2.0, table, 5.0) == (table[0], 0.0)  # flat inside r_min
    True
    """
    if r <= r_min:
        return table[0], 0.0
    mant, e = math.frexp(r / r_min)
    pos = (mant - 0.5) * (2.0 * _LDF_PER_OCTAVE)
    j = np.int64(pos)
    k = (e - 1) * _LDF_PER_OCTAVE + j
    if k >= LDF_TABLE_SIZE - 1:
        return table[LDF_TABLE_SIZE - 1], 0.0
    f0 = table[k]
    df = table[k + 1] - f0
    f = f0 + (pos - j) * df
    return f, df / (math.ldexp(r_min, e) * (0.5 / _LDF_PER_OCTAVE) * f)


@njit(cache=True, nogil=True, inline="always")
def _axis_offset(xd, yd, zd, xc, yc, zc, l, m, n):
    """(r, p_x, p_y): distance from the axis and the (x, y) part of the
    perpendicular from the axis to the detector, P (r_d − r_c)."""
    dx = xd - xc
    dy = yd - yc
    dz = zd - zc
    along = l * dx + m * dy + n * dz
    r2 = dx * dx + dy * dy + dz * dz - along * along
    r = np.sqrt(r2) if r2 > 0.0 else 0.0
    return r, dx - along * l, dy - along * m


@njit(cache=True, nogil=True)
def ldf_moments(hits, detectors, start, stop, core, axis, selection, want_fisher):
    """Profile log-likelihood Σ_hits k log f − K log F of the core (xc, yc)
    of ``core`` = (xc, yc, zc), for the axis direction ``axis`` = (l, m, n)
    (F = Σ f over every used detector, K = Σ k over the hits) and, when
    ``want_fisher``, its score and profile Fisher matrix, with F and K."""
    detector_index, charge = hits.detector_index, hits.charge
    x, y, z, used = detectors.x, detectors.y, detectors.z, detectors.used
    xc, yc, zc = core
    l, m, n = axis
    table, r_min = selection.ldf_table, selection.ldf_r_min
    # All used detectors (the non-hit ones are zero counts): F, Σ f g, Σ f g gᵀ.
    big_f = fgx = fgy = fgxx = fgxy = fgyy = 0.0
    for d in range(x.size):
        if not used[d]:
            continue
        r, px, py = _axis_offset(x[d], y[d], z[d], xc, yc, zc, l, m, n)
        f, dlf = nkg_shape(r, table, r_min)
        big_f += f
        if want_fisher and r > r_min:
            # ∇_c r = −(p_x, p_y)/r, so ∇_c log f = −dlf (p_x, p_y)/r.
            gx = -dlf * px / r
            gy = -dlf * py / r
            fgx += f * gx
            fgy += f * gy
            fgxx += f * gx * gx
            fgxy += f * gx * gy
            fgyy += f * gy * gy
    # The hits: K, Σ k log f, Σ k g.
    big_k = klf = kgx = kgy = 0.0
    for h in range(start, stop):
        d = detector_index[h]
        if not used[d]:
            continue
        k = charge[h]
        r, px, py = _axis_offset(x[d], y[d], z[d], xc, yc, zc, l, m, n)
        f, dlf = nkg_shape(r, table, r_min)
        big_k += k
        klf += k * np.log(f)
        if want_fisher and r > r_min:
            kgx += -k * dlf * px / r
            kgy += -k * dlf * py / r
    if not (big_f > 0.0) or not (big_k > 0.0):
        return -np.inf, 0.0, 0.0, 0.0, 0.0, 0.0, big_f, big_k
    loglike = klf - big_k * np.log(big_f)
    # With the size at its profile value N̂ (μ_j = K f_j/F): score and the
    # Schur complement of the size in the Fisher matrix.
    w = big_k / big_f
    ex = fgx / big_f
    ey = fgy / big_f
    sx = kgx - big_k * ex
    sy = kgy - big_k * ey
    ixx = w * fgxx - big_k * ex * ex
    ixy = w * fgxy - big_k * ex * ey
    iyy = w * fgyy - big_k * ey * ey
    return loglike, sx, sy, ixx, ixy, iyy, big_f, big_k


@njit(cache=True, nogil=True)
def ldf_core(hits, detectors, start, stop, axis, zc, selection):
    """Core (x_c, y_c) and size N_e of one event by the Poisson likelihood
    of the particle counts k_j of every used detector (0 for those not hit)
    with expected μ_j = N_e f(r_j) · density · cosθ, f the NKG shape of
    :func:`nkg_shape` and r_j the distance from the axis of direction
    ``axis`` = (l, m, n) in the shower plane (the simulator's model), at the
    height ``zc``, with the ``ldf_*`` parameters of ``selection``.

    The size is profiled out (N̂_e = K/(F density cosθ)). The likelihood has
    local maxima (each detector's count shapes it), so the fit starts at the
    best of five points (the charge-weighted centroid of the hits, the hit
    of the largest charge and three points beyond it, see below), then
    takes up to ``iterations`` Fisher-scoring steps of the profile
    likelihood, each at most r_M/4 long and halved (up to 4 times) while the
    likelihood does not increase; it stops when the core moves by less than
    10 cm. Returns (x_c, y_c, N̂_e, n_steps); NaN for all three when the
    event has no positive charge.
    """
    detector_index, charge = hits.detector_index, hits.charge
    x, y, used = detectors.x, detectors.y, detectors.used
    n = axis[2]
    inv_rm, density = selection.ldf_inv_moliere_radius, selection.ldf_density
    iterations = selection.ldf_iterations
    sq = sqx = sqy = 0.0
    q_max = -1.0
    x_max = y_max = 0.0
    for h in range(start, stop):
        d = detector_index[h]
        if used[d]:
            q = charge[h]
            sq += q
            sqx += q * x[d]
            sqy += q * y[d]
            if q > q_max:
                q_max = q
                x_max = x[d]
                y_max = y[d]
    if not (sq > 0.0):
        return np.nan, np.nan, np.nan, 0
    # Starting points: the centroid, the hit of the largest charge and three
    # points beyond it on the ray from the centroid (r_M/4, r_M/2, r_M): the
    # likelihood has local maxima, and the cores outside the array lie out
    # there. The best of the five starts the Fisher scoring.
    x0 = sqx / sq
    y0 = sqy / sq
    ux = x_max - x0
    uy = y_max - y0
    norm = np.sqrt(ux * ux + uy * uy)
    if norm > 0.0:
        ux /= norm
        uy /= norm
    r_m = 1.0 / inv_rm
    xc = x0
    yc = y0
    ll = -np.inf
    for c in range(_LDF_STARTS):
        if c == 0:
            xs = x0
            ys = y0
        elif norm == 0.0:
            break
        else:
            reach = 0.0 if c == 1 else _LDF_REACH[c - 2] * r_m
            xs = x_max + reach * ux
            ys = y_max + reach * uy
        cl, _a, _b, _c, _d, _e, _f, _k = ldf_moments(hits, detectors, start, stop,
                                                     (xs, ys, zc), axis, selection, False)
        if cl > ll:
            ll = cl
            xc = xs
            yc = ys
    max_step = _LDF_MAX_STEP / inv_rm
    ll, sx, sy, ixx, ixy, iyy, big_f, big_k = ldf_moments(hits, detectors, start, stop,
                                                          (xc, yc, zc), axis, selection, True)
    steps = 0
    for _ in range(iterations):
        det = ixx * iyy - ixy * ixy
        if not (det > 0.0) or not (ixx > 0.0):
            break
        dx = (iyy * sx - ixy * sy) / det
        dy = (ixx * sy - ixy * sx) / det
        step = np.sqrt(dx * dx + dy * dy)
        if step > max_step:
            dx *= max_step / step
            dy *= max_step / step
            step = max_step
        accepted = False
        for _h in range(_LDF_HALVINGS):
            nll, nsx, nsy, nixx, nixy, niyy, nf, nk = ldf_moments(
                hits, detectors, start, stop, (xc + dx, yc + dy, zc), axis, selection, True)
            if nll >= ll:
                accepted = True
                break
            dx *= 0.5
            dy *= 0.5
            step *= 0.5
        if not accepted:
            break
        xc += dx
        yc += dy
        ll, sx, sy, ixx, ixy, iyy, big_f, big_k = nll, nsx, nsy, nixx, nixy, niyy, nf, nk
        steps += 1
        if step < _LDF_TOL:
            break
    size = big_k / (big_f * density * n) if n > 0.0 else np.nan
    return xc, yc, size, steps
