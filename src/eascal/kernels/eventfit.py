"""The fit of one event under an event selection: front, hit rejection, cuts.

:func:`fit_event_selected` fits the front of the :class:`Selection`
(eascal.kernels.records): the plane of eascal.kernels.planefit, or the cone
of eascal.kernels.front. Robust fits (``Selection.reject_k`` = k > 0)
reject, iteratively, the hits whose residual exceeds k times the event's
residual RMS, √(Σr²/(n − n_par)), n_par = 3 (4 with a fitted slope), and
refit. Then the cuts, in this order: hits left, χ²/ndf, zenith (status
codes: eascal.kernels.status).
"""

import numpy as np
from numba import njit

from .front import CORE_CENTROID, CORE_KEPT, CORE_LDF, fit_front
from .ldf import ldf_moments
from .planefit import fit_event, hit_time, residual
from .records import EventFit
from .status import CUT_CHI2, CUT_HITS, CUT_ZENITH, OK


@njit(cache=True, nogil=True)
def fit_event_selected(hits, detectors, selection, event, rejected, corr, want_chi2):
    """Fit event ``event`` of ``hits`` on ``detectors`` with the hit
    rejection, front and cuts of ``selection`` (records of
    eascal.kernels.records). Returns an :class:`~eascal.kernels.records.EventFit`.

    ``rejected`` is a work buffer of at least as many entries as the event
    has hits; with hit rejection on (``selection.reject_k`` > 0) it marks on
    return the rejected hits (``EventFit.rejecting``), otherwise it is not
    touched (and means nothing). ``corr`` likewise, with a conical front
    (``selection.front_slope`` > 0 or a front profile: the only cases that
    need it, also with a fitted slope or an LDF core), holds on return the
    corrections (α ρ, or P_b(ρ)) of the times used by the last fit (``EventFit.correcting``; the LDF core and
    the thickness need ``hits.charge``). χ² = Σ w r² over the used hits (ns²
    for unit weights) is computed when ``want_chi2`` or the χ² cut needs it
    (NaN otherwise). α is the slope used (fitted with ``selection.fit_slope``,
    NaN when that fit failed), the core that of the last fit, the size that
    of the LDF core (NaN unless the core is the LDF's); NaN for all five
    (with the core's height) with a plane front, α also with a profile.
    """
    start = hits.event_offsets[event]
    stop = hits.event_offsets[event + 1]
    detector_index, time_ns, weight = hits.detector_index, hits.time_ns, hits.weight
    x, y, z = detectors.x, detectors.y, detectors.z
    offsets, used = detectors.offsets, detectors.used
    weighted = weight.size > 0
    k = selection.reject_k
    rejecting = k > 0.0
    correcting = selection.front_slope > 0.0 or selection.profile_nodes.size > 0
    fit_slope = selection.front_slope > 0.0 and selection.fit_slope
    use_ldf = correcting and selection.core_ldf
    n_par = 4 if fit_slope else 3
    if rejecting:
        for i in range(stop - start):
            rejected[i] = False
    size = np.nan
    xc = yc = zc = np.nan
    alpha = np.nan
    if correcting:
        st, l, m, n, t0, nu, alpha, xc, yc, zc = fit_front(
            hits, detectors, selection, start, stop, event, rejected, rejecting, corr, True,
            CORE_LDF if use_ldf else CORE_CENTROID, (xc, yc, zc))
        if use_ldf and st == OK:
            # The size at the fitted core and the final direction (the core
            # itself is kept through the rejection rounds: the charges of
            # hits rejected for their times still count).
            _ll, _a, _b, _c, _d, _e, big_f, big_k = ldf_moments(
                hits, detectors, start, stop, (xc, yc, zc), (l, m, n), selection, False)
            size = big_k / (big_f * selection.ldf_density * n) \
                if big_f > 0.0 and n > 0.0 else np.nan
    else:
        st, l, m, n, t0, nu = fit_event(hits, detectors, start, stop, rejected, rejecting, corr,
                                        False)
    n_rejected = 0
    rounds = selection.reject_iterations if rejecting else 0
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
            hits, detectors, selection, start, stop, event, rejected, True, corr, correcting,
            CORE_KEPT if use_ldf else CORE_CENTROID, (xc, yc, zc))
    if not correcting:
        alpha = np.nan
    chi2 = np.nan
    sw = 0.0
    chi2_cut = selection.max_chi2_ndf < np.inf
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
        sigma_t = selection.sigma_t
        if nu < selection.min_hits:
            st = CUT_HITS
        elif chi2_cut and nu > n_par and \
                chi2 * nu / (sw * sigma_t * sigma_t * (nu - n_par)) > selection.max_chi2_ndf:
            # Weights normalised to a mean of 1 in the event, σ_t sets the scale.
            st = CUT_CHI2
        elif n < selection.cos_min or n > selection.cos_max:
            st = CUT_ZENITH
    return EventFit(st, l, m, n, t0, nu, chi2, n_rejected, rejecting, correcting, alpha, xc,
                    yc, size, zc)
