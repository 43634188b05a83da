"""Plane-front least-squares fit of one shower, and the per-pass kernels.

Model (CONVENTIONS §1), for the used hits j of an event, in metres with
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

Status codes: 0 ok, 1 fewer than 3 used hits (5 with a fitted slope), 2
hits collinear (with a fitted slope also: ρ an affine function of the
positions), 3 no physical direction (l² + m² > 1 or n < 0); events that fit
but fail a selection cut: 4 too few hits left, 5 χ²/ndf too large, 6 zenith
outside the range. (eascal.kernels.moments counts 7 codes: a new code needs
its N_STATUS too.)

Robust fits (:func:`fit_event_selected`) reject, iteratively, the hits whose
residual exceeds k times the event's residual RMS, √(Σr²/(n − 3)), and refit.

Conical fronts (``selection[SEL_FRONT_SLOPE]`` = α > 0; the only case in
which the kernels need the ``corr`` buffer): the model becomes
t_j = t0 − u·r_j/c + α ρ_j + Δ_j, with ρ_j the distance of detector j from
the shower axis through the core r_c, in the shower plane,
ρ_j² = |r_j − r_c|² − (u·(r_j − r_c))². The core is the charge-weighted
centroid (x, y) of the event's fitted hits (unit weights without charges),
or a given per-event core, at the mean height of the fitted hits. The fit
starts from the plane, subtracts α ρ_j(u) from the times, refits, and
repeats ``selection[SEL_FRONT_ITER]`` times (:func:`fit_front`). The
corrections live in a per-event work buffer ``corr`` read only under the
``correcting`` flag, as ``rejected`` is under ``rejecting``: the plane path
never touches it. Every residual (rejection, χ², calibration sums, returned
residuals) is then taken with the corrected times t_j − α ρ_j.

Front thickness (``selection[SEL_THICK_TAU]`` = τ0 > 0, a fixed-slope cone
with charges): the time of a detector is that of the first of its k
particles (k = its charge), each delayed behind the front by an exponential
of mean τ(ρ) = τ0 (1 + ρ/r_τ)^b, so the first one is late by τ(ρ)/k on
average. The corrections become α ρ_j + τ(ρ_j)/max(k_j, 1).

Fitted slope (``selection[SEL_FIT_SLOPE]`` > 0, with α = SEL_FRONT_SLOPE as
the start): after the plane fit and one refit with that α, each refit
(:func:`fit_event_slope`) solves (T, l, m, α) of
τ_j + n z_j = T − l x_j − m y_j + c α ρ_j with ρ_j from the previous
direction: at fixed n the normal equations are linear in (l, m, α), their
solution again affine in n, so the same closed-form quadratic gives n.
``corr`` then holds α̂ ρ_j, and rejection and χ²/ndf use ndf = n − 4.

LDF core (``selection[SEL_CORE_LDF]`` > 0): :func:`ldf_core` fits the core
by the Poisson likelihood of the particle counts (the charges) of every used
detector, 0 for a detector not hit, under the NKG lateral distribution,
with the plane fit's direction; once per event, kept through the rejection
rounds. Its cost is a few passes over all used detectors per event.

Leverages (:func:`add_leverages`): for the residual term of σ
(eascal.floor), :func:`calibration_pass` also sums per detector w and w h,
h the hit's leverage in its event's fit, over a fixed 1/32 of the events
(:func:`leverage_sampled`, a hash of the event id: the same events for any
source, chunking or thread count).

:func:`fit_event_selected` keeps its arguments and return tuple;
:func:`fit_event_selected_front` returns, in addition, the slope, the core
and the LDF size.
"""

import math

import numpy as np
from numba import njit, prange

_C = 0.299792458  # m/ns, as eascal.frame.C_M_PER_NS

OK = 0
TOO_FEW_HITS = 1
COLLINEAR = 2
UNPHYSICAL = 3
CUT_HITS = 4
CUT_CHI2 = 5
CUT_ZENITH = 6

# Layout of the ``selection`` array of the kernels.
SEL_REJECT_K = 0        # k of the k·σ hit rejection (≤ 0: no rejection)
SEL_REJECT_ITER = 1     # largest number of rejection rounds
SEL_MIN_HITS = 2        # fewest hits left after rejection
SEL_MAX_CHI2_NDF = 3    # largest χ²/ndf (inf: no cut)
SEL_SIGMA_T = 4         # time resolution (ns) that makes χ² dimensionless
SEL_COS_MIN = 5         # cos of the largest zenith
SEL_COS_MAX = 6         # cos of the smallest zenith
SEL_FRONT_SLOPE = 7     # α of the conical front, ns/m (≤ 0: plane front)
SEL_FRONT_ITER = 8      # refits with the front corrections
SEL_FIT_SLOPE = 9       # > 0: fit α per event (SEL_FRONT_SLOPE > 0 is its start)
SEL_CORE_LDF = 10       # > 0: the core from the NKG likelihood of the charges (ldf_core)
SEL_LDF_AGE = 11        # s of the NKG shape
SEL_LDF_INV_RM = 12     # 1 / r_M, 1/m
SEL_LDF_DENSITY = 13    # A C(s) / r_M², 1/m² per particle of N_e (only the size needs it)
SEL_LDF_ITER = 14       # largest number of Fisher-scoring steps of the core
SEL_LDF_R_MIN = 15      # m: the NKG shape is taken flat inside this axis distance
SEL_THICK_TAU = 16      # τ0 (ns) of the first-particle delay τ(ρ)/k (≤ 0: not corrected)
SEL_THICK_R = 17        # r_τ (m) of τ(ρ) = τ0 (1 + ρ/r_τ)^b
SEL_THICK_B = 18        # b of τ(ρ)
SEL_LDF_TABLE = 19      # the tabulated NKG shape (ldf_table), LDF_TABLE_SIZE entries

SELECTION_SIZE = SEL_LDF_TABLE + 64 * 28 + 1  # = SEL_LDF_TABLE + LDF_TABLE_SIZE

# Leverage sample of calibration_pass: the events whose frac(φ · event_id) is below
# 2^−LEVERAGE_BITS, φ the golden ratio (Fibonacci hashing: the multiplication by
# ⌊2^64/φ⌋ modulo 2^64 keeps the top bits), i.e. a fixed 1/32 of them, chosen by
# the event alone so that every source, chunking and thread count samples the
# same events.
LEVERAGE_BITS = 5
_FIBONACCI = 0x9E3779B97F4A7C15

# det(S) below this fraction of trace(S)² means the hit pattern is a line.
_COLLINEAR_RTOL = 1e-10
# det of the (x, y, ρ) moments below this fraction of det(x, y) · S_ρρ: ρ is
# an affine function of the positions and the slope is not determined.
_SLOPE_RTOL = 1e-8


# Reassociation and fused multiply-adds let LLVM schedule the 12 moment sums
# freely (+7 % measured); the result of an event still depends only on its
# own hits, so it is the same for any number of threads.
@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def fit_event(start, stop, detector_index, time_ns, weight, x, y, z, offsets, used, rejected,
              rejecting, corr, correcting):
    """Fit one event. Returns (status, l, m, n, t0, n_used).

    ``weight`` of size 0 means unit weights; ``used[d]`` false drops the hits
    of detector d; with ``rejecting``, ``rejected[h − start]`` true drops hit h;
    with ``correcting``, the time of hit h is taken as t_h − ``corr[h − start]``.
    """
    # Two inlined copies, with ``correcting`` a constant in each, so that the
    # plane path's loop has no test of it.
    if correcting:
        return _fit_event(start, stop, detector_index, time_ns, weight, x, y, z, offsets, used,
                          rejected, rejecting, corr, True)
    return _fit_event(start, stop, detector_index, time_ns, weight, x, y, z, offsets, used,
                      rejected, rejecting, corr, False)


@njit(cache=True, nogil=True, inline="always", fastmath={"reassoc", "contract"})
def _fit_event(start, stop, detector_index, time_ns, weight, x, y, z, offsets, used, rejected,
               rejecting, corr, correcting):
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
        dt = _C * (t - t_r)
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
    if not (det > _COLLINEAR_RTOL * trace * trace):
        return COLLINEAR, np.nan, np.nan, np.nan, np.nan, n_used
    l0 = (sxy * syt - syy * sxt) / det
    m0 = (sxy * sxt - sxx * syt) / det
    l1 = (sxy * syz - syy * sxz) / det
    m1 = (sxy * sxz - sxx * syz) / det
    qa = 1.0 + l1 * l1 + m1 * m1
    qb = 2.0 * (l0 * l1 + m0 * m1)
    qc = l0 * l0 + m0 * m0 - 1.0
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0.0:
        return UNPHYSICAL, np.nan, np.nan, np.nan, np.nan, n_used
    n = (-qb + np.sqrt(disc)) / (2.0 * qa)
    if n < 0.0:
        return UNPHYSICAL, np.nan, np.nan, np.nan, np.nan, n_used
    l = l0 + n * l1
    m = m0 + n * m1
    t0 = t_r + (mt + n * mz + l * mx + m * my + l * x_r + m * y_r + n * z_r) / _C
    return OK, l, m, n, t0, n_used


@njit(cache=True, nogil=True, inline="always")
def residual(t, offset, t0, l, m, n, xd, yd, zd):
    """Measured minus fitted time of one hit, ns."""
    return t - offset - t0 + (l * xd + m * yd + n * zd) / _C


@njit(cache=True, nogil=True, inline="always")
def hit_time(time_ns, h, corr, i, correcting):
    """Time of hit h, less its front correction ``corr[i]`` when correcting."""
    return time_ns[h] - corr[i] if correcting else time_ns[h]


@njit(cache=True, nogil=True)
def event_core(start, stop, detector_index, x, y, z, used, rejected, rejecting, charge, cores,
               event):
    """(x_c, y_c, z_c) of the conical front: ``cores[event]`` when ``cores``
    has rows, else the charge-weighted centroid of the fitted hits (unit
    weights when ``charge`` is empty); at the mean height of the fitted hits."""
    charged = charge.size > 0
    sq = sqx = sqy = sx = sy = sz = 0.0
    k = 0
    for h in range(start, stop):
        d = detector_index[h]
        if not used[d] or (rejecting and rejected[h - start]):
            continue
        q = charge[h] if charged else 1.0
        sq += q
        sqx += q * x[d]
        sqy += q * y[d]
        sx += x[d]
        sy += y[d]
        sz += z[d]
        k += 1
    if cores.shape[0] > 0:
        xc = cores[event, 0]
        yc = cores[event, 1]
    elif sq > 0.0:
        xc = sqx / sq
        yc = sqy / sq
    else:  # no positive charge: the plain centroid
        xc = sx / k
        yc = sy / k
    return xc, yc, sz / k


@njit(cache=True, nogil=True)
def front_corrections(start, stop, detector_index, x, y, z, xc, yc, zc, l, m, n, slope, corr,
                      charge=np.empty(0), tau0=0.0, r_tau=1.0, b_tau=0.0):
    """Fill ``corr[h − start]`` = α ρ_h for every hit of the event, ρ the
    distance from the axis of direction (l, m, n) through the core (xc, yc, zc);
    with τ0 > 0 plus the mean first-particle delay τ0 (1 + ρ/r_τ)^b / max(k, 1),
    k = ``charge[h]``."""
    thick = tau0 > 0.0
    for h in range(start, stop):
        d = detector_index[h]
        dx = x[d] - xc
        dy = y[d] - yc
        dz = z[d] - zc
        along = l * dx + m * dy + n * dz
        r2 = dx * dx + dy * dy + dz * dz - along * along
        rho = np.sqrt(r2) if r2 > 0.0 else 0.0
        c = slope * rho
        if thick:
            c += tau0 * (1.0 + rho / r_tau) ** b_tau / max(charge[h], 1.0)
        corr[h - start] = c


# --------------------------------------------------------------- LDF core fit

_LDF_MAX_STEP = 0.25  # largest core step per iteration, in Molière radii
_LDF_TOL = 0.1        # m: stop when the core moves less
_LDF_HALVINGS = 4     # step halvings while the likelihood does not increase
_LDF_STARTS = 5       # starting points of the core fit (see ldf_core)
_LDF_REACH = (0.25, 0.5, 1.0)  # beyond the largest charge, in Molière radii


# The NKG shape f(r) = x^(s−2) (1 + x)^(s−4.5), x = max(r, r_min)/r_M, is
# read from a table held in ``selection[SEL_LDF_TABLE:]`` (filled by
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
    """Fill ``out`` (LDF_TABLE_SIZE entries) with the nodes of the NKG shape."""
    for k in range(LDF_TABLE_SIZE):
        e = 1 + k // _LDF_PER_OCTAVE
        r = r_min * 2.0 ** e * (0.5 + (k % _LDF_PER_OCTAVE) / (2.0 * _LDF_PER_OCTAVE))
        x = r * inv_rm
        out[k] = np.exp((age - 2.0) * np.log(x) + (age - 4.5) * np.log1p(x))


@njit(cache=True, nogil=True, inline="always")
def _nkg_shape(r, table, r_min):
    """(f, d log f/dr) of the tabulated NKG shape at axis distance r."""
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
def _ldf_moments(start, stop, detector_index, x, y, z, used, charge, xc, yc, zc, l, m, n, table,
                 r_min, want_fisher):
    """Profile log-likelihood Σ_hits k log f − K log F of the core (xc, yc)
    (F = Σ f over every used detector, K = Σ k over the hits) and, when
    ``want_fisher``, its score and profile Fisher matrix, with F and K."""
    # All used detectors (the non-hit ones are zero counts): F, Σ f g, Σ f g gᵀ.
    big_f = fgx = fgy = fgxx = fgxy = fgyy = 0.0
    for d in range(x.size):
        if not used[d]:
            continue
        r, px, py = _axis_offset(x[d], y[d], z[d], xc, yc, zc, l, m, n)
        f, dlf = _nkg_shape(r, table, r_min)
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
        f, dlf = _nkg_shape(r, table, r_min)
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
def ldf_core(start, stop, detector_index, x, y, z, used, charge, l, m, n, zc, inv_rm, density,
             iterations, r_min, table):
    """Core (x_c, y_c) and size N_e of one event by the Poisson likelihood
    of the particle counts k_j of every used detector (0 for those not hit)
    with expected μ_j = N_e f(r_j) · density · cosθ, f the NKG shape of
    :func:`_nkg_log_shape` and r_j the distance from the axis of direction
    (l, m, n) in the shower plane (the simulator's model).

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
        cl, _a, _b, _c, _d, _e, _f, _k = _ldf_moments(
            start, stop, detector_index, x, y, z, used, charge, xs, ys, zc, l, m, n, table,
            r_min, False)
        if cl > ll:
            ll = cl
            xc = xs
            yc = ys
    max_step = _LDF_MAX_STEP / inv_rm
    ll, sx, sy, ixx, ixy, iyy, big_f, big_k = _ldf_moments(
        start, stop, detector_index, x, y, z, used, charge, xc, yc, zc, l, m, n, table,
        r_min, True)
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
            nll, nsx, nsy, nixx, nixy, niyy, nf, nk = _ldf_moments(
                start, stop, detector_index, x, y, z, used, charge, xc + dx, yc + dy, zc, l, m,
                n, table, r_min, True)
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


# ------------------------------------------------------- fitted cone slope
@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def fit_event_slope(start, stop, detector_index, time_ns, weight, x, y, z, offsets, used,
                    rejected, rejecting, rho):
    """The fit of :func:`fit_event` with a 4th linear parameter, the cone
    slope α: t_j = t0 − u·r_j/c + α ρ_j, ρ_j = ``rho[h − start]`` (taken as
    fixed, from the previous direction). Returns (status, l, m, n, t0,
    n_used, α); status TOO_FEW_HITS with fewer than 5 used hits (ndf ≥ 1
    needs 5), COLLINEAR also when ρ is (nearly) an affine function of (x, y):
    the points (x, y, ρ) then lie on a plane and α is a tilt."""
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
        dt = _C * (t - t_r)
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
    if not (det2 > _COLLINEAR_RTOL * trace * trace):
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
    t0 = t_r + (mt + n * mz + l * mx + m * my + b * mp + l * x_r + m * y_r + n * z_r) / _C
    return OK, l, m, n, t0, n_used, -b / _C


@njit(cache=True, nogil=True)
def fit_front(start, stop, detector_index, time_ns, weight, x, y, z, offsets, used, rejected,
              rejecting, corr, correcting, slope, iterations, charge, cores, event, fit_slope,
              core_mode, ldf, xc, yc, zc):
    """The plane fit, then, when ``correcting``, refits with the conical
    front of the previous fit's direction. Returns (status, l, m, n, t0,
    n_used, α, xc, yc, zc).

    The core is (xc, yc, zc) with ``core_mode`` 1 (fixed by the caller),
    else :func:`event_core` of the fitted hits, or (``core_mode`` 2) the
    LDF core of :func:`ldf_core` fitted with the plane's direction, whose
    parameters are ``ldf`` = ``selection[SEL_LDF_AGE:]``. With
    ``fit_slope`` the first refit uses the fixed α = ``slope``, then
    ``iterations`` fits of :func:`fit_event_slope` each take ρ from the
    previous direction; ``corr`` holds α̂ ρ on return. Otherwise
    ``iterations`` refits with α = ``slope``.
    """
    st, l, m, n, t0, nu = fit_event(start, stop, detector_index, time_ns, weight, x, y, z,
                                    offsets, used, rejected, rejecting, corr, False)
    alpha = slope
    if not correcting or st != OK:
        return st, l, m, n, t0, nu, np.nan, xc, yc, zc
    if core_mode == 0:
        xc, yc, zc = event_core(start, stop, detector_index, x, y, z, used, rejected, rejecting,
                                charge, cores, event)
    elif core_mode == 2:
        k = 0
        zc = 0.0
        for h in range(start, stop):
            d = detector_index[h]
            if used[d]:
                zc += z[d]
                k += 1
        zc /= k
        xl, yl, _s, _k = ldf_core(start, stop, detector_index, x, y, z, used, charge, l, m, n,
                                  zc, ldf[SEL_LDF_INV_RM - SEL_LDF_AGE], ldf[SEL_LDF_DENSITY - SEL_LDF_AGE],
                                  int(ldf[SEL_LDF_ITER - SEL_LDF_AGE]),
                                  ldf[SEL_LDF_R_MIN - SEL_LDF_AGE],
                                  ldf[SEL_LDF_TABLE - SEL_LDF_AGE:])
        if np.isfinite(xl):
            xc = xl
            yc = yl
        else:
            xc, yc, zc = event_core(start, stop, detector_index, x, y, z, used, rejected,
                                    rejecting, charge, cores, event)
    if not fit_slope:
        tau0 = ldf[SEL_THICK_TAU - SEL_LDF_AGE]
        for _ in range(iterations):
            front_corrections(start, stop, detector_index, x, y, z, xc, yc, zc, l, m, n, slope,
                              corr, charge, tau0, ldf[SEL_THICK_R - SEL_LDF_AGE],
                              ldf[SEL_THICK_B - SEL_LDF_AGE])
            st, l, m, n, t0, nu = fit_event(start, stop, detector_index, time_ns, weight, x, y,
                                            z, offsets, used, rejected, rejecting, corr, True)
            if st != OK:
                alpha = np.nan
                break
        return st, l, m, n, t0, nu, alpha, xc, yc, zc
    front_corrections(start, stop, detector_index, x, y, z, xc, yc, zc, l, m, n, slope, corr)
    st, l, m, n, t0, nu = fit_event(start, stop, detector_index, time_ns, weight, x, y, z,
                                    offsets, used, rejected, rejecting, corr, True)
    for _ in range(iterations):
        if st != OK:
            break
        front_corrections(start, stop, detector_index, x, y, z, xc, yc, zc, l, m, n, 1.0, corr)
        st, l, m, n, t0, nu, alpha = fit_event_slope(start, stop, detector_index, time_ns,
                                                     weight, x, y, z, offsets, used, rejected,
                                                     rejecting, corr)
    if st == OK:
        for i in range(stop - start):
            corr[i] *= alpha
    else:
        alpha = np.nan
    return st, l, m, n, t0, nu, alpha, xc, yc, zc


@njit(cache=True, nogil=True)
def fit_event_selected_front(start, stop, detector_index, time_ns, weight, x, y, z, offsets,
                             used, selection, rejected, want_chi2, corr, charge, cores, event):
    """:func:`fit_event_selected` with the front's parameters: returns its
    tuple followed by (α, x_c, y_c, N̂_e): the slope used (fitted with
    ``selection[SEL_FIT_SLOPE]`` > 0, NaN when that fit failed), the core
    of the last fit and the LDF size (NaN unless the core is the LDF's);
    NaN for all four with a plane front."""
    weighted = weight.size > 0
    k = selection[SEL_REJECT_K]
    rejecting = k > 0.0
    slope = selection[SEL_FRONT_SLOPE]
    correcting = slope > 0.0
    front_iter = int(selection[SEL_FRONT_ITER])
    fit_slope = correcting and selection[SEL_FIT_SLOPE] > 0.0
    use_ldf = correcting and selection[SEL_CORE_LDF] > 0.0
    n_par = 4 if fit_slope else 3
    ldf = selection[SEL_LDF_AGE:]
    if rejecting:
        for i in range(stop - start):
            rejected[i] = False
    size = np.nan
    xc = yc = zc = np.nan
    alpha = np.nan
    if correcting:
        st, l, m, n, t0, nu, alpha, xc, yc, zc = fit_front(
            start, stop, detector_index, time_ns, weight, x, y, z, offsets, used, rejected,
            rejecting, corr, True, slope, front_iter, charge, cores, event, fit_slope,
            2 if use_ldf else 0, ldf, xc, yc, zc)
        if use_ldf and st == OK:
            # The size at the fitted core and the final direction (the core
            # itself is kept through the rejection rounds: the charges of
            # hits rejected for their times still count).
            _ll, _a, _b, _c, _d, _e, big_f, big_k = _ldf_moments(
                start, stop, detector_index, x, y, z, used, charge, xc, yc, zc, l, m, n,
                selection[SEL_LDF_TABLE:], selection[SEL_LDF_R_MIN], False)
            size = big_k / (big_f * selection[SEL_LDF_DENSITY] * n) \
                if big_f > 0.0 and n > 0.0 else np.nan
    else:
        st, l, m, n, t0, nu = fit_event(start, stop, detector_index, time_ns, weight, x, y, z,
                                        offsets, used, rejected, rejecting, corr, False)
    n_rejected = 0
    rounds = int(selection[SEL_REJECT_ITER]) if rejecting else 0
    for _ in range(rounds):
        if st != OK or nu <= n_par:
            break
        s2 = 0.0
        for h in range(start, stop):
            d = detector_index[h]
            if used[d] and not rejected[h - start]:
                r = residual(hit_time(time_ns, h, corr, h - start, correcting), offsets[d], t0,
                             l, m, n, x[d], y[d], z[d])
                s2 += r * r
        cut = k * np.sqrt(s2 / (nu - n_par))
        new = 0
        for h in range(start, stop):
            d = detector_index[h]
            if used[d] and not rejected[h - start]:
                r = residual(hit_time(time_ns, h, corr, h - start, correcting), offsets[d], t0,
                             l, m, n, x[d], y[d], z[d])
                if abs(r) > cut:
                    rejected[h - start] = True
                    new += 1
        if new == 0:
            break
        n_rejected += new
        st, l, m, n, t0, nu, alpha, xc, yc, zc = fit_front(
            start, stop, detector_index, time_ns, weight, x, y, z, offsets, used, rejected, True,
            corr, correcting, slope, front_iter, charge, cores, event, fit_slope,
            1 if use_ldf else 0, ldf, xc, yc, zc)
    if not correcting:
        alpha = np.nan
    chi2 = np.nan
    sw = 0.0
    chi2_cut = selection[SEL_MAX_CHI2_NDF] < np.inf
    if st == OK and (want_chi2 or chi2_cut):
        chi2 = 0.0
        for h in range(start, stop):
            d = detector_index[h]
            if used[d] and not (rejecting and rejected[h - start]):
                w = weight[h] if weighted else 1.0
                r = residual(hit_time(time_ns, h, corr, h - start, correcting), offsets[d], t0,
                             l, m, n, x[d], y[d], z[d])
                chi2 += w * r * r
                sw += w
    # The cuts, in this order: hits left, χ²/ndf, zenith.
    if st == OK:
        sigma_t = selection[SEL_SIGMA_T]
        if nu < selection[SEL_MIN_HITS]:
            st = CUT_HITS
        elif chi2_cut and nu > n_par and \
                chi2 * nu / (sw * sigma_t * sigma_t * (nu - n_par)) > selection[SEL_MAX_CHI2_NDF]:
            # Weights normalised to a mean of 1 in the event, σ_t sets the scale.
            st = CUT_CHI2
        elif n < selection[SEL_COS_MIN] or n > selection[SEL_COS_MAX]:
            st = CUT_ZENITH
    return (st, l, m, n, t0, nu, chi2, n_rejected, rejecting, correcting, alpha, xc, yc, size)


@njit(cache=True, nogil=True)
def fit_event_selected(start, stop, detector_index, time_ns, weight, x, y, z, offsets, used,
                       selection, rejected, want_chi2, corr, charge, cores, event):
    """Fit one event with the hit rejection and cuts of ``selection``.

    ``rejected`` is a work buffer of at least stop − start entries; with hit
    rejection on (``selection[SEL_REJECT_K]`` > 0) it marks on return the
    rejected hits, otherwise it is not touched (and means nothing). ``corr``
    likewise, with a conical front (``selection[SEL_FRONT_SLOPE]`` > 0: the
    only case that needs it, also with a fitted slope or an LDF core),
    holds on return the corrections α ρ of the times used by the last fit
    (``charge``, ``cores``, ``event``: see :func:`event_core`; the LDF core
    needs ``charge``). Returns (status, l, m, n, t0, n_used, chi2,
    n_rejected, rejecting, correcting), with χ² = Σ w r² over the used hits
    (ns² for unit weights), computed when ``want_chi2`` or the χ² cut needs
    it (NaN otherwise). :func:`fit_event_selected_front` also returns the
    fitted slope, the core and the size.
    """
    st, l, m, n, t0, nu, chi2, nr, rejecting, correcting, _a, _x, _y, _s = \
        fit_event_selected_front(start, stop, detector_index, time_ns, weight, x, y, z, offsets,
                                 used, selection, rejected, want_chi2, corr, charge, cores, event)
    return st, l, m, n, t0, nu, chi2, nr, rejecting, correcting


@njit(parallel=True, cache=True)
def reconstruct_events(event_offsets, detector_index, time_ns, weight, x, y, z, offsets,
                       used, selection, max_hits, status, l, m, n, t0, chi2, n_used,
                       n_rejected, residuals, charge, cores, alpha, core_x, core_y, size):
    """Fit every event; per-hit residuals when ``residuals`` has one slot per
    hit (NaN for unused and rejected hits and events that did not fit), none
    when it is empty. ``charge`` (per hit, or empty) and ``cores`` (one row
    (x, y) per event, or none) place the core of a conical front; ``alpha``,
    ``core_x``, ``core_y`` and ``size`` receive the front's slope, core and
    LDF size (see :func:`fit_event_selected_front`)."""
    want_residuals = residuals.size > 0
    n_corr = max_hits if selection[SEL_FRONT_SLOPE] > 0.0 else 0
    for e in prange(event_offsets.size - 1):
        rejected = np.empty(max_hits, dtype=np.bool_)
        corr = np.empty(n_corr)
        a = event_offsets[e]
        b = event_offsets[e + 1]
        (st, le, me, ne, te, nu, c2, nr, rejecting, correcting, ae, xe, ye,
         se) = fit_event_selected_front(a, b, detector_index, time_ns, weight, x, y, z, offsets,
                                        used, selection, rejected, True, corr, charge, cores, e)
        status[e] = st
        l[e] = le
        m[e] = me
        n[e] = ne
        t0[e] = te
        n_used[e] = nu
        n_rejected[e] = nr
        chi2[e] = c2
        alpha[e] = ae
        core_x[e] = xe
        core_y[e] = ye
        size[e] = se
        if want_residuals:
            fitted = st == OK or st >= CUT_HITS
            for h in range(a, b):
                d = detector_index[h]
                if fitted and used[d] and not (rejecting and rejected[h - a]):
                    residuals[h] = residual(hit_time(time_ns, h, corr, h - a, correcting),
                                            offsets[d], te, le, me, ne, x[d], y[d], z[d])
                else:
                    residuals[h] = np.nan


@njit(parallel=True, cache=True)
def calibration_pass(event_offsets, detector_index, time_ns, weight, x, y, z, offsets, used,
                     selection, max_hits, status, l, m, sum_w, sum_w2, sum_wr, sum_wr2,
                     count, rejected_count, charge, cores, event_id, lever_w, lever_wh):
    """One pass of the calibration: fit every event with times t − Δ̂ and
    accumulate, per detector, the residuals of the events that pass; and,
    when ``lever_w`` has rows, over the passing events of the leverage sample
    (:func:`leverage_sampled` of ``event_id``), Σ w and Σ w h of the hits
    (:func:`add_leverages`).

    The per-detector sums have one row per block of consecutive events; the
    blocks are fixed by the data size alone, so that the caller's ordered
    reduction over rows gives the same bits for any number of threads.
    """
    n_events = event_offsets.size - 1
    n_blocks = sum_w.shape[0]
    weighted = weight.size > 0
    n_corr = max_hits if selection[SEL_FRONT_SLOPE] > 0.0 else 0
    sampling = lever_w.shape[0] > 0
    for b in prange(n_blocks):
        rejected = np.empty(max_hits, dtype=np.bool_)
        corr = np.empty(n_corr)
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
            sum_event(a, z_end, b, st, nr, rejecting, correcting, le, me, ne, te,
                      detector_index, time_ns, weight, weighted, x, y, z, offsets, used,
                      rejected, corr, sum_w, sum_w2, sum_wr, sum_wr2, count, rejected_count)
            # Σ w h over every event would cost as much per hit as the
            # residual sums (+30 % on the pass); σ needs only the ratio
            # Σ w h / Σ w of each detector, which a fixed sample gives (+1 %).
            if sampling and st == OK and leverage_sampled(event_id[e]):
                add_leverages(a, z_end, b, detector_index, weight, weighted, x, y, z, used,
                              rejected, rejecting, le / ne, me / ne, lever_w, lever_wh)


@njit(cache=True, nogil=True, inline="always")
def sum_event(a, z_end, b, st, nr, rejecting, correcting, le, me, ne, te, detector_index,
              time_ns, weight, weighted, x, y, z, offsets, used, rejected, corr, sum_w, sum_w2,
              sum_wr, sum_wr2, count, rejected_count):
    """Add one fitted event's rejected hits and (when it passed) residuals to
    row ``b`` of the per-detector sums of :func:`calibration_pass`."""
    if nr > 0:
        for h in range(a, z_end):
            if rejected[h - a]:
                rejected_count[b, detector_index[h]] += 1
    if st != OK:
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
