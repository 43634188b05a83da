"""The fit of one event under an event selection: front, hit rejection, cuts.

:func:`fit_event_selected` fits the front of the :class:`Selection`
(eascal.kernels.records): the plane of eascal.kernels.planefit, or the cone
of eascal.kernels.front. Before any fit, a noise window
(``Selection.noise_window`` = W > 0, :func:`noise_window`) keeps only the
hits whose times t − Δ̂ lie in the W-wide window that holds the most of
them, as KM2A and ARGO-YBJ filter the noise of their readout windows.
Robust fits (``Selection.reject_k`` = k > 0) reject, iteratively, the hits
whose deletion residual r/(1 − h) (h the hit's leverage,
:func:`hit_leverages`: a far, lone hit pulls the fit onto itself) exceeds
k times the event's robust scale of them (:func:`robust_scale`: 1.4826 ×
MAD, never below σ_t; not the RMS, which the outliers themselves
inflate; and never below half the worst deviation, so that the worst
go first), and refit; each round decides afresh for every hit in the
window (a rejected hit's deviation is its residual from the fit without
it), so that the good hits a distorted first fit put beyond the cut come
back. Then the cuts, in this order:
hits left, χ²/ndf, zenith (status codes: eascal.kernels.status).

With decision offsets (``Selection.decision_offsets``, set by a
calibration whose offsets have stalled: eascal.calib.steps.freeze_decisions)
the window, the rejection and the cuts are decided at those offsets and
the kept hits are then fitted at the current ones (:func:`refit_decided`),
so that a pass is a smooth function of the offsets.

With learned hit weights (a learned front profile's variance table,
eascal.kernels.profile.weights_learned) each event is fitted twice: once
with the hits' own weights, then, with the weights of
eascal.kernels.profile.learned_weights at that fit's axis and core, again
from the start (:func:`fit_event_selected`).
"""

import numpy as np
from numba import njit

from .front import CORE_CENTROID, CORE_KEPT, CORE_LDF, fit_front
from .ldf import ldf_moments
from .planefit import fit_event, hit_time, residual
from .profile import learned_weights, weights_learned
from .records import Detectors, EventFit, EventHits
from .status import CUT_CHI2, CUT_HITS, CUT_ZENITH, OK

#: 1/Φ⁻¹(3/4): the MAD of a normal distribution times this is its σ.
MAD_TO_SIGMA = 1.4826


@njit(cache=True, nogil=True)
def noise_window(hits, detectors, start, stop, width, rejected, work):
    """Mark (``rejected`` true) the hits start … stop − 1 outside the densest
    window: of all windows [τ_i, τ_i + ``width``] that start at a hit of a
    used detector, τ = t − Δ̂ its time corrected by the current offset, the
    one that holds the most hits of used detectors; of equal ones the
    earliest. Every hit outside it (also of an unused detector) is marked,
    every other one cleared. ``work`` holds at least stop − start floats.
    O(n log n): one sort in ``work``, then two pointers. Returns (hits
    marked, τ_lo of the window); an event without a used hit keeps all its
    hits, τ_lo = −inf.
    """
    time_ns, detector_index = hits.time_ns, hits.detector_index
    offsets, used = detectors.offsets, detectors.used
    k = 0
    for h in range(start, stop):
        d = detector_index[h]
        if used[d]:
            work[k] = time_ns[h] - offsets[d]
            k += 1
    if k == 0:
        for i in range(stop - start):
            rejected[i] = False
        return 0, -np.inf
    work[:k].sort()
    best = 0
    lo = work[0]
    j = 0
    for i in range(k):
        # The same test as below, τ − τ_lo ≤ W, so that both agree to the bit.
        while j + 1 < k and work[j + 1] - work[i] <= width:
            j += 1
        if j - i + 1 > best:
            best = j - i + 1
            lo = work[i]
    dropped = 0
    for h in range(start, stop):
        tau = time_ns[h] - offsets[detector_index[h]]
        outside = outside_window(tau, lo, width)
        rejected[h - start] = outside
        if outside:
            dropped += 1
    return dropped, lo


@njit(cache=True, nogil=True, inline="always")
def outside_window(tau, lo, width):
    """Whether a time τ = t − Δ̂ lies outside the window [lo, lo + width]."""
    return tau < lo or tau - lo > width


#: Smallest 1 − h of a deletion residual r/(1 − h): a hit that alone fixes a
#: parameter (h = 1) is known to no better than 1000 × its residual.
MIN_FREEDOM = 1e-3


@njit(cache=True, nogil=True)
def hit_leverages(hits, detectors, start, stop, rejected, gl, gm, out):
    """``out[h − start]`` = the leverage h of each used, not rejected hit in
    the event's linearised plane fit: the diagonal of the weighted hat
    matrix of the design rows [1, u, v] = [1, x − (l/n) z, y − (m/n) z]
    (``gl`` = l/n, ``gm`` = m/n), h = w (1/Σw + ξᵀ S⁻¹ ξ), ξ the centred
    (u, v) and S their weighted moments (as
    :func:`eascal.kernels.passes.add_leverages`). A collinear event gets h = 1."""
    detector_index, weight = hits.detector_index, hits.weight
    x, y, z, used = detectors.x, detectors.y, detectors.z, detectors.used
    weighted = weight.size > 0
    sw = su = sv = 0.0
    for h in range(start, stop):
        d = detector_index[h]
        if used[d] and not rejected[h - start]:
            w = weight[h] if weighted else 1.0
            sw += w
            su += w * (x[d] - gl * z[d])
            sv += w * (y[d] - gm * z[d])
    mu = su / sw
    mv = sv / sw
    suu = suv = svv = 0.0
    for h in range(start, stop):
        d = detector_index[h]
        if used[d] and not rejected[h - start]:
            w = weight[h] if weighted else 1.0
            du = x[d] - gl * z[d] - mu
            dv = y[d] - gm * z[d] - mv
            suu += w * du * du
            suv += w * du * dv
            svv += w * dv * dv
    det = suu * svv - suv * suv
    for h in range(start, stop):
        d = detector_index[h]
        if used[d] and not rejected[h - start]:
            if det <= 0.0:
                out[h - start] = 1.0
                continue
            w = weight[h] if weighted else 1.0
            du = x[d] - gl * z[d] - mu
            dv = y[d] - gm * z[d] - mv
            out[h - start] = w * (1.0 / sw + (svv * du * du - 2.0 * suv * du * dv
                                              + suu * dv * dv) / det)


@njit(cache=True, nogil=True)
def robust_scale(values, n, n_par, floor):
    """1.4826 × MAD of ``values[:n]`` (reordered in place), times √(n/(n − n_par))
    for the parameters the fit took from them, and at least ``floor``: the
    scale of the hit rejection, which a few outliers cannot inflate."""
    v = values[:n]
    v.sort()
    half = n // 2
    med = v[half] if n % 2 else 0.5 * (v[half - 1] + v[half])
    for i in range(n):
        v[i] = abs(v[i] - med)
    v.sort()
    mad = v[half] if n % 2 else 0.5 * (v[half - 1] + v[half])
    return max(MAD_TO_SIGMA * mad * np.sqrt(n / (n - n_par)), floor)


@njit(cache=True, nogil=True)
def event_chi2(hits, detectors, start, stop, rejected, rejecting, corr, correcting, t0, l, m,
               n):
    """(χ², Σ w) of the fit (t0, l, m, n) over the used, not rejected hits
    start … stop − 1 (the times corrected by ``corr`` when ``correcting``)."""
    detector_index, time_ns, weight = hits.detector_index, hits.time_ns, hits.weight
    x, y, z = detectors.x, detectors.y, detectors.z
    offsets, used = detectors.offsets, detectors.used
    weighted = weight.size > 0
    chi2 = 0.0
    sw = 0.0
    for h in range(start, stop):
        d = detector_index[h]
        if used[d] and not (rejecting and rejected[h - start]):
            w = weight[h] if weighted else 1.0
            r = residual(hit_time(time_ns, h, corr, h - start, correcting), offsets[d], t0,
                         l, m, n, x[d], y[d], z[d])
            chi2 += w * r * r
            sw += w
    return chi2, sw


@njit(cache=True, nogil=True)
def fit_event_selected(hits, detectors, selection, event, rejected, corr, want_chi2):
    """Fit event ``event`` of ``hits`` on ``detectors`` with the selection
    of ``selection``: :func:`fit_event_deciding`, which decides which hits
    the fit keeps (window, rejection) and whether the event passes the
    cuts at the offsets it fits with; with decision offsets
    (``selection.decision_offsets`` of one entry per detector) it decides
    at those instead and :func:`refit_decided` fits the hits it kept with
    ``detectors.offsets``. Same arguments and result. With learned hit
    weights the event is then refitted with them (:func:`reweighted_hits`),
    its buffers indexed as before."""
    fit = _fit_with_own_weights(hits, detectors, selection, event, rejected, corr, want_chi2)
    if fit.status != OK or not weights_learned(selection):
        return fit
    return _fit_with_own_weights(reweighted_hits(hits, detectors, selection, event, fit),
                                 detectors, selection, 0, rejected, corr, want_chi2)


@njit(cache=True, nogil=True)
def reweighted_hits(hits, detectors, selection, event, fit):
    """The hits of event ``event`` alone (as event 0, views of its rows),
    their weights those of eascal.kernels.profile.learned_weights at the
    axis and core of ``fit``.

    >>> from eascal.reco.selection import EventSelection
    >>> sel = EventSelection().kernel_array()._replace(
    ...     profile_nodes=np.array([0.0, 10.0]),
    ...     profile_quad=np.r_[np.zeros(7), 1.0, 4.0, 1.0, 1.0])
    >>> hits = EventHits(np.array([0, 1, 3]), np.array([0, 0, 1], np.int32), np.arange(3.0),
    ...                  np.empty(0), np.ones(3), np.empty((0, 2)))
    >>> detectors = Detectors(np.array([0.0, 10.0]), np.zeros(2), np.zeros(2), np.zeros(2),
    ...                       np.ones(2, np.bool_))
    >>> fit = EventFit(OK, 0.0, 0.0, 1.0, 0.0, 2, np.nan, 0, False, True, np.nan, 0.0, 0.0,
    ...                np.nan, 0, -np.inf, np.inf, 0.0)
    >>> one = reweighted_hits(hits, detectors, sel, 1, fit)
    >>> one.event_offsets.tolist(), one.time_ns.tolist(), one.weight.tolist()
    ([0, 2], [1.0, 2.0], [1.0, 0.25])
    """
    start = hits.event_offsets[event]
    stop = hits.event_offsets[event + 1]
    weight = np.empty(stop - start)
    learned_weights(hits, detectors, start, stop, (fit.core_x, fit.core_y, fit.core_z),
                    (fit.l, fit.m, fit.n), selection, weight)
    offsets = np.zeros(2, dtype=hits.event_offsets.dtype)
    offsets[1] = stop - start
    charge = hits.charge[start:stop] if hits.charge.size > 0 else hits.charge
    cores = hits.cores[event:event + 1] if hits.cores.shape[0] > 0 else hits.cores
    return EventHits(offsets, hits.detector_index[start:stop], hits.time_ns[start:stop], weight,
                     charge, cores)


@njit(cache=True, nogil=True)
def _fit_with_own_weights(hits, detectors, selection, event, rejected, corr, want_chi2):
    """:func:`fit_event_selected` with the hits' own weights."""
    if selection.decision_offsets.size == 0:
        return fit_event_deciding(hits, detectors, selection, event, rejected, corr, want_chi2)
    deciding = Detectors(detectors.x, detectors.y, detectors.z, selection.decision_offsets,
                         detectors.used)
    decided = fit_event_deciding(hits, deciding, selection, event, rejected, corr, False)
    return refit_decided(hits, detectors, selection, event, rejected, corr, want_chi2, decided)


@njit(cache=True, nogil=True)
def refit_decided(hits, detectors, selection, event, rejected, corr, want_chi2, decided):
    """The fit of event ``event`` on ``detectors`` with what ``decided`` (its
    :func:`fit_event_deciding` at the decision offsets, with its
    ``rejected`` buffer) chose: the same hits, core (an LDF core is kept),
    LDF size, status of the cuts and counts of dropped and rejected hits.
    An event that failed at the decision offsets keeps that fit.

    Fixed decisions make a pass a smooth function of the offsets: near
    convergence a hard cut otherwise flips a few hits at its edge from pass
    to pass, and the offsets wander (:func:`eascal.calib.steps.freeze_decisions`).
    """
    if decided.status != OK and decided.status < CUT_HITS:
        return decided
    start = hits.event_offsets[event]
    stop = hits.event_offsets[event + 1]
    rejecting, correcting = decided.rejecting, decided.correcting
    use_ldf = correcting and selection.core_ldf
    st, l, m, n, t0, nu, alpha, xc, yc, zc = fit_front(
        hits, detectors, selection, start, stop, event, rejected, rejecting, corr, correcting,
        CORE_KEPT if use_ldf else CORE_CENTROID, (decided.core_x, decided.core_y, decided.core_z))
    if not correcting:
        alpha = np.nan
    chi2 = np.nan
    if st == OK:
        st = decided.status
        if want_chi2:
            chi2, _sw = event_chi2(hits, detectors, start, stop, rejected, rejecting, corr,
                                   correcting, t0, l, m, n)
    return EventFit(st, l, m, n, t0, nu, chi2, decided.n_rejected, rejecting, correcting, alpha,
                    xc, yc, decided.size, decided.n_dropped, decided.window_lo,
                    decided.window_width, zc)


@njit(cache=True, nogil=True)
def fit_event_deciding(hits, detectors, selection, event, rejected, corr, want_chi2):
    """Fit event ``event`` of ``hits`` on ``detectors`` with the hit
    rejection, front and cuts of ``selection`` (records of
    eascal.kernels.records). Returns an :class:`~eascal.kernels.records.EventFit`.

    ``rejected`` is a work buffer of at least as many entries as the event
    has hits; with a noise window or hit rejection on
    (``selection.noise_window`` > 0 or ``selection.reject_k`` > 0) it marks
    on return the hits dropped by the window (``EventFit.n_dropped`` of
    them, those outside [``window_lo``, ``window_lo`` + ``window_width``] in
    t − Δ̂) and those rejected (``EventFit.rejecting``), otherwise it is not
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
    detector_index, time_ns = hits.detector_index, hits.time_ns
    x, y, z = detectors.x, detectors.y, detectors.z
    offsets, used = detectors.offsets, detectors.used
    k = selection.reject_k
    width = selection.noise_window
    windowing = width > 0.0
    rejecting = k > 0.0 or windowing
    correcting = selection.front_slope > 0.0 or selection.profile_nodes.size > 0
    fit_slope = selection.front_slope > 0.0 and selection.fit_slope
    use_ldf = correcting and selection.core_ldf
    n_par = 4 if fit_slope else 3
    n_dropped = 0
    window_lo = -np.inf
    work = np.empty(stop - start if rejecting else 0)
    if windowing:
        n_dropped, window_lo = noise_window(hits, detectors, start, stop, width, rejected, work)
    elif rejecting:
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
    rounds = selection.reject_iterations if k > 0.0 else 0
    lever = np.empty(stop - start if rounds > 0 else 0)
    for _ in range(rounds):
        if st != OK or nu <= n_par:
            break
        # Deletion residuals r/(1 − h): a hit far from the others (a noise
        # pulse across the array) pulls the fit onto itself, its own
        # residual r → 0 as its leverage h → 1; r/(1 − h) is its distance
        # from the fit of the other hits.
        hit_leverages(hits, detectors, start, stop, rejected, l / n, m / n, lever)
        n_r = 0
        worst = 0.0
        for h in range(start, stop):
            d = detector_index[h]
            if used[d] and not (windowing and outside_window(time_ns[h] - offsets[d],
                                                             window_lo, width)):
                r = residual(hit_time(time_ns, h, corr, h - start, correcting), offsets[d], t0,
                             l, m, n, x[d], y[d], z[d])
                if rejected[h - start]:
                    lever[h - start] = r       # not in the fit: r is its prediction error
                else:
                    lever[h - start] = r / max(1.0 - lever[h - start], MIN_FREEDOM)
                    work[n_r] = lever[h - start]
                    worst = max(worst, abs(work[n_r]))
                    n_r += 1
        # Never below half the worst deviation of the fitted hits: a fit that
        # gross outliers distort puts many good hits beyond k robust σ, and
        # rejecting them all at once leaves a worse fit (a lone 150 ns hit
        # at 50° moves good ones by 15 ns). The worst go first; the good hits
        # return in the next rounds, and on clean events the bound is below
        # the cut (half of a ~2.5σ maximum).
        cut = max(k * robust_scale(work, n_r, n_par, selection.sigma_t), 0.5 * worst)
        # Every round decides afresh, against the latest fit: a good hit
        # that a distorted first fit put beyond the cut comes back.
        changed = 0
        n_out = 0
        for h in range(start, stop):
            d = detector_index[h]
            if used[d] and not (windowing and outside_window(time_ns[h] - offsets[d],
                                                             window_lo, width)):
                out = abs(lever[h - start]) > cut
                if out != rejected[h - start]:
                    rejected[h - start] = out
                    changed += 1
                if out:
                    n_out += 1
        if changed == 0:
            break
        new = n_out - n_rejected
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
        chi2, sw = event_chi2(hits, detectors, start, stop, rejected, rejecting, corr,
                              correcting, t0, l, m, n)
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
                    yc, size, n_dropped, window_lo, width if windowing else np.inf, zc)
