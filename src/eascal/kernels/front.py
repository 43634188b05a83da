"""The conical shower front of one event: its core, its corrections and its refits.

Conical fronts (``Selection.front_slope`` = α > 0; the only case in which the
fits need the ``corr`` buffer): the model becomes
t_j = t0 − u·r_j/c + α ρ_j + Δ_j, with ρ_j the distance of detector j from
the shower axis through the core r_c, in the shower plane,
ρ_j² = |r_j − r_c|² − (u·(r_j − r_c))². The core is the charge-weighted
centroid (x, y) of the event's fitted hits (unit weights without charges), a
given per-event core, or the LDF core (eascal.kernels.ldf), at the mean
height of the fitted hits. :func:`fit_front` starts from the plane fit,
subtracts α ρ_j(u) from the times, refits, and repeats
``Selection.front_iterations`` times. The corrections live in a per-event
work buffer ``corr`` read only under the ``correcting`` flag, as
``rejected`` is under ``rejecting``: the plane path never touches it. Every
residual (rejection, χ², calibration sums, returned residuals) is then taken
with the corrected times t_j − α ρ_j.

Front thickness (``Selection.thickness_tau0`` = τ0 > 0, a fixed-slope cone
with charges): the time of a detector is that of the first of its k
particles (k = its charge), each delayed behind the front by an exponential
of mean τ(ρ) = τ0 (1 + ρ/r_τ)^b, so the first one is late by τ(ρ)/k on
average. The corrections become α ρ_j + τ(ρ_j)/max(k_j, 1).

Fitted slope (``Selection.fit_slope``, with α = ``front_slope`` as the
start): after the plane fit and one refit with that α, each refit is
:func:`eascal.kernels.planefit.fit_event_slope` with ρ_j from the previous
direction; ``corr`` then holds α̂ ρ_j.

Learned profile (``Selection.profile_nodes`` not empty; eascal.kernels.profile):
the corrections are P_b(ρ_j) instead of α ρ_j, b the zenith band of the
previous fit's direction, with the same cores and refits.
"""

import numpy as np
from numba import njit

from .ldf import ldf_core
from .planefit import fit_event, fit_event_slope
from .profile import axis_distance, profile_corrections
from .status import OK

# The core of :func:`fit_front`: the centroid (or the given cores), kept
# from the caller, or fitted from the LDF.
CORE_CENTROID, CORE_KEPT, CORE_LDF = 0, 1, 2


@njit(cache=True, nogil=True)
def event_core(hits, detectors, start, stop, rejected, rejecting, event):
    """(x_c, y_c, z_c) of the conical front: ``hits.cores[event]`` when the
    cores have rows, else the charge-weighted centroid of the fitted hits
    (unit weights when ``hits.charge`` is empty); at the mean height of the
    fitted hits."""
    detector_index, charge, cores = hits.detector_index, hits.charge, hits.cores
    x, y, z, used = detectors.x, detectors.y, detectors.z, detectors.used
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
def front_corrections(hits, detectors, start, stop, core, axis, slope, thickness, corr):
    """Fill ``corr[h − start]`` = α ρ_h for every hit of the event, α =
    ``slope``, ρ the distance from the axis of direction ``axis`` = (l, m, n)
    through ``core`` = (xc, yc, zc); with ``thickness`` = (τ0, r_τ, b) and
    τ0 > 0 plus the mean first-particle delay τ0 (1 + ρ/r_τ)^b / max(k, 1),
    k = ``hits.charge[h]``."""
    detector_index, charge = hits.detector_index, hits.charge
    x, y, z = detectors.x, detectors.y, detectors.z
    tau0, r_tau, b_tau = thickness
    thick = tau0 > 0.0
    for h in range(start, stop):
        d = detector_index[h]
        rho = axis_distance(x[d], y[d], z[d], core, axis)
        c = slope * rho
        if thick:
            c += tau0 * (1.0 + rho / r_tau) ** b_tau / max(charge[h], 1.0)
        corr[h - start] = c


@njit(cache=True, nogil=True)
def fit_front(hits, detectors, selection, start, stop, event, rejected, rejecting, corr,
              correcting, core_mode, core):
    """The plane fit, then, when ``correcting``, refits with the conical
    front of the previous fit's direction. Returns (status, l, m, n, t0,
    n_used, α, xc, yc, zc).

    The core is ``core`` = (xc, yc, zc) with ``core_mode`` CORE_KEPT (fixed
    by the caller), else :func:`event_core` of the fitted hits, or
    (CORE_LDF) the LDF core of :func:`eascal.kernels.ldf.ldf_core` fitted
    with the plane's direction. With ``selection.fit_slope`` the first refit
    uses the fixed α = ``selection.front_slope``, then
    ``selection.front_iterations`` fits of
    :func:`~eascal.kernels.planefit.fit_event_slope` each take ρ from the
    previous direction; ``corr`` holds α̂ ρ on return. Otherwise
    ``front_iterations`` refits with α = ``front_slope``; with a profile,
    ``front_iterations`` refits with P_b(ρ) (α NaN).
    """
    slope = selection.front_slope
    iterations = selection.front_iterations
    z, used = detectors.z, detectors.used
    detector_index = hits.detector_index
    xc, yc, zc = core
    st, l, m, n, t0, nu = fit_event(hits, detectors, start, stop, rejected, rejecting, corr,
                                    False)
    alpha = slope
    if not correcting or st != OK:
        return st, l, m, n, t0, nu, np.nan, xc, yc, zc
    if core_mode == CORE_CENTROID:
        xc, yc, zc = event_core(hits, detectors, start, stop, rejected, rejecting, event)
    elif core_mode == CORE_LDF:
        k = 0
        zc = 0.0
        for h in range(start, stop):
            d = detector_index[h]
            if used[d]:
                zc += z[d]
                k += 1
        zc /= k
        xl, yl, _s, _k = ldf_core(hits, detectors, start, stop, (l, m, n), zc, selection)
        if np.isfinite(xl):
            xc = xl
            yc = yl
        else:
            xc, yc, zc = event_core(hits, detectors, start, stop, rejected, rejecting, event)
    if selection.profile_nodes.size > 0:
        for _ in range(iterations):
            profile_corrections(hits, detectors, start, stop, (xc, yc, zc), (l, m, n),
                                selection, corr)
            st, l, m, n, t0, nu = fit_event(hits, detectors, start, stop, rejected, rejecting,
                                            corr, True)
            if st != OK:
                break
        return st, l, m, n, t0, nu, np.nan, xc, yc, zc
    if not selection.fit_slope:
        thickness = (selection.thickness_tau0, selection.thickness_radius,
                     selection.thickness_index)
        for _ in range(iterations):
            front_corrections(hits, detectors, start, stop, (xc, yc, zc), (l, m, n), slope,
                              thickness, corr)
            st, l, m, n, t0, nu = fit_event(hits, detectors, start, stop, rejected, rejecting,
                                            corr, True)
            if st != OK:
                alpha = np.nan
                break
        return st, l, m, n, t0, nu, alpha, xc, yc, zc
    # The fitted slope takes no thickness: ρ alone, then α ρ.
    bare = (0.0, 1.0, 0.0)
    front_corrections(hits, detectors, start, stop, (xc, yc, zc), (l, m, n), slope, bare, corr)
    st, l, m, n, t0, nu = fit_event(hits, detectors, start, stop, rejected, rejecting, corr,
                                    True)
    for _ in range(iterations):
        if st != OK:
            break
        front_corrections(hits, detectors, start, stop, (xc, yc, zc), (l, m, n), 1.0, bare,
                          corr)
        st, l, m, n, t0, nu, alpha = fit_event_slope(hits, detectors, start, stop, rejected,
                                                     rejecting, corr)
    if st == OK:
        for i in range(stop - start):
            corr[i] *= alpha
    else:
        alpha = np.nan
    return st, l, m, n, t0, nu, alpha, xc, yc, zc
