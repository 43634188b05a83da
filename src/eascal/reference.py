"""Plain NumPy implementations of the kernels, for tests and benchmarks.

Vectorised over hits with ``np.add.reduceat``, independent of the numba code:
the plane fit solves the normal equations event by event in matrix form and
runs the literal iteration n ← √(1 − l² − m²) of non-flat arrays (until
|Δn| < 1e-15 or 200 iterations), where the kernel solves its fixed point in
closed form. Tests assert that both agree; benchmarks time both.
"""

from __future__ import annotations

import numpy as np

from eascal.frame import C_M_PER_NS
from eascal.kernels.status import COLLINEAR, OK, TOO_FEW_HITS, UNPHYSICAL


def _event_sums(values, starts, n_events, nonempty):
    out = np.zeros(n_events)
    out[nonempty] = np.add.reduceat(values, starts[nonempty]) if values.size else 0.0
    return out


def fit_events(event_offsets, detector_index, time_ns, x, y, z, offsets=None, weight=None,
               used=None, *, max_iterations=200):
    """Least-squares plane fit of every event (docs/conventions.md §1).

    Returns a dict of per-event ``status``, ``l``, ``m``, ``n``, ``t0``,
    ``chi2``, ``n_used`` and per-hit ``residuals`` (NaN where not used).

    A plane front from l = 0.1, m = −0.2 on the corners of a 10 m square,
    then an event of 2 hits:

    >>> x, y, z = np.array([-5.0, 5.0, -5.0, 5.0]), np.array([-5.0, -5.0, 5.0, 5.0]), np.zeros(4)
    >>> t = np.append(-(0.1 * x - 0.2 * y) / C_M_PER_NS, [0.0, 0.0])
    >>> fit = fit_events(np.array([0, 4, 6]), np.array([0, 1, 2, 3, 0, 1]), t, x, y, z)
    >>> fit["status"].tolist(), round(float(fit["l"][0]), 12), round(float(fit["m"][0]), 12)
    ([0, 1], 0.1, -0.2)
    """
    n_det = x.size
    offsets = np.zeros(n_det) if offsets is None else np.asarray(offsets, dtype=float)
    used = np.ones(n_det, dtype=bool) if used is None else np.asarray(used, dtype=bool)
    n_events = event_offsets.size - 1
    counts = np.diff(event_offsets)
    event_of_hit = np.repeat(np.arange(n_events), counts)
    keep = used[detector_index]
    det = detector_index[keep]
    ev = event_of_hit[keep]
    w = np.ones(det.size) if weight is None else np.asarray(weight, dtype=float)[keep]
    t = time_ns[keep] - offsets[det]
    n_used = np.bincount(ev, minlength=n_events)
    starts = np.concatenate(([0], np.cumsum(n_used)[:-1]))
    nonempty = n_used > 0

    def esum(v):
        return _event_sums(v, starts, n_events, nonempty)

    with np.errstate(invalid="ignore", divide="ignore"):
        sw = esum(w)
        # Times relative to the event's mean time, to keep the sums small.
        t_mean = esum(w * t) / sw
        tau = C_M_PER_NS * (t - t_mean[ev])
        mx, my, mz, mt = (esum(w * v) / sw for v in (x[det], y[det], z[det], tau))
        dx, dy, dz, dt = x[det] - mx[ev], y[det] - my[ev], z[det] - mz[ev], tau - mt[ev]
        sxx, sxy, syy = esum(w * dx * dx), esum(w * dx * dy), esum(w * dy * dy)
        sxz, syz = esum(w * dx * dz), esum(w * dy * dz)
        sxt, syt = esum(w * dx * dt), esum(w * dy * dt)

        status = np.full(n_events, OK, dtype=np.int8)
        status[n_used < 3] = TOO_FEW_HITS
        det2 = sxx * syy - sxy * sxy
        trace = sxx + syy
        status[(status == OK) & ~(det2 > 1e-10 * trace * trace)] = COLLINEAR

        # Solve [[sxx, sxy], [sxy, syy]] (l, m) = −(sxt + n sxz, syt + n syz)
        # by iterating on n from the flat solution (n = 1 start).
        matrix = np.stack([np.stack([sxx, sxy], -1), np.stack([sxy, syy], -1)], -2)
        good = status == OK
        matrix[~good] = np.eye(2)
        n = np.ones(n_events)
        l = m = np.zeros(n_events)
        for _ in range(max_iterations):
            rhs = -np.stack([sxt + n * sxz, syt + n * syz], -1)
            lm = np.linalg.solve(matrix, rhs[..., None])[..., 0]
            l, m = lm[:, 0], lm[:, 1]
            n_new = np.sqrt(np.maximum(1.0 - l * l - m * m, 0.0))
            unphysical = l * l + m * m > 1.0
            done = np.all(np.abs(n_new - n)[good & ~unphysical] < 1e-15)
            n = n_new
            if done:
                break
        status[good & unphysical] = UNPHYSICAL
        good = status == OK
        t0 = t_mean + (mt + n * mz + l * mx + m * my) / C_M_PER_NS
        for arr in (l, m, n, t0):
            arr[~good] = np.nan

        r = t - t0[ev] + (l[ev] * x[det] + m[ev] * y[det] + n[ev] * z[det]) / C_M_PER_NS
        chi2 = esum(np.where(good[ev], w * r * r, 0.0))
        chi2[~good] = np.nan
    residuals = np.full(time_ns.size, np.nan)
    residuals[np.flatnonzero(keep)] = np.where(good[ev], r, np.nan)
    return {"status": status, "l": l, "m": m, "n": n, "t0": t0, "chi2": chi2,
            "n_used": n_used, "residuals": residuals}


def calibration_pass(event_offsets, detector_index, time_ns, x, y, z, offsets, used=None,
                     weight=None):
    """One calibration pass: fits, then per-detector residual sums over the
    hits of the events that fit. Returns (status, l, m, sum_wr, sum_wr2,
    sum_w, count).

    A vertical shower on the corners of a 10 m square, the last detector
    1 ns late: the plane fit leaves its saddle part ±¼ ns in the residuals,
    and the offset takes it out:

    >>> x, y, z = np.array([-5.0, 5.0, -5.0, 5.0]), np.array([-5.0, -5.0, 5.0, 5.0]), np.zeros(4)
    >>> args = (np.array([0, 4]), np.arange(4), np.array([0.0, 0.0, 0.0, 1.0]), x, y, z)
    >>> calibration_pass(*args, np.zeros(4))[3].tolist()
    [0.25, -0.25, -0.25, 0.25]
    >>> calibration_pass(*args, np.array([0.0, 0.0, 0.0, 1.0]))[3].tolist()
    [0.0, 0.0, 0.0, 0.0]
    """
    fit = fit_events(event_offsets, detector_index, time_ns, x, y, z, offsets, weight, used)
    r = fit["residuals"]
    sel = np.isfinite(r)
    d = detector_index[sel]
    w = np.ones(d.size) if weight is None else np.asarray(weight, dtype=float)[sel]
    n_det = x.size
    return (fit["status"], fit["l"], fit["m"],
            np.bincount(d, w * r[sel], n_det), np.bincount(d, w * r[sel] ** 2, n_det),
            np.bincount(d, w, n_det), np.bincount(d, minlength=n_det))
