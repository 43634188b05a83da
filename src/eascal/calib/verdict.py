"""The verdict of a calibration: whether its result is to be trusted.

A calibration can end with offsets and a floor and still be wrong: the
passes ran out, the pre-modulation step did not settle, or the data do not
fit the model the offsets were solved under (fronts that are not planes,
noise inside the fits). :func:`verdict` runs the checks below on a
:class:`~eascal.calib.result.CalibrationResult` and returns ``ok``,
``warning`` or ``failed`` with the reasons (docs/method.md §11 gives each
statistic, threshold and why).

Checks with a significance (``residual_width``, ``radial_pattern``) fire
only on evidence beyond the Bonferroni threshold that keeps the chance of
any false alarm of a correct calibration at most :data:`FALSE_ALARM_RATE`
(:func:`alarm_threshold`), *and* on an effect large enough to matter, so
that a huge sample does not alarm on a tiny effect. ``failed`` asks for
overwhelming evidence (a chance of :data:`FAILURE_RATE`) and a large effect.

- ``not_converged`` (warning): the passes ran out (``max_passes``) while
  the largest offset change was above the tolerance.
- ``premodulation_unsettled`` (warning): ``--premodulation auto`` ran out
  of updates with the next one still moving the offsets.
- ``premodulation_ill_conditioned`` (warning): |k| below
  :data:`eascal.calib.steps.ILL_CONDITIONED_K` (the step amplifies the
  noise by 1/|k|).
- ``still_moving``: the RMS over the detectors of the last update's change
  against the floor; above :data:`MOVING_FRACTION` a warning, above
  :data:`MOVING_FAILED` (the result moves by its own error in one pass)
  failed.
- ``residual_width``: the pooled time RMS of the last pass, unfolded for
  the leverage of the fits (:func:`pooled_time_rms`), against the
  ``time_resolution_ns`` of the selection.
- ``radial_pattern``: the slope of the offsets against the detectors'
  distance r to the centre of the calibrated detectors, fitted with a
  plane (:func:`radial_slope`): a mis-modelled front curvature leaves
  offsets ∝ r or r².
- ``detectors_excluded`` (warning): fewer than :data:`MIN_CALIBRATED_FRACTION`
  of the detectors have an offset.
"""

from __future__ import annotations

from statistics import NormalDist
from types import SimpleNamespace

import numpy as np

from eascal.textformat import count

#: Verdicts, from the best.
VERDICTS = ("ok", "warning", "failed")

#: Largest chance, per calibration, of any false alarm (warning) of the
#: significance checks on a correct calibration (a Bonferroni bound over
#: the :data:`SIGNIFICANCE_CHECKS`).
FALSE_ALARM_RATE = 1e-3

#: Chance, per calibration, below which the evidence is overwhelming
#: enough for ``failed`` (7.13 σ one-sided, 7.23 σ two-sided, for each of the two checks).
FAILURE_RATE = 1e-12

#: The checks that test a significance (each gets half the rates above).
SIGNIFICANCE_CHECKS = ("residual_width", "radial_pattern")

#: Pooled time RMS over the time resolution above which the model does not
#: fit (warning): a time variance 4× the one the fits assume.
WIDTH_RATIO = 2.0

#: ... and above which the result is failed: a variance 100× the assumed,
#: the fits dominated by hits that are not the front's (noise µs away: 200×
#: without a noise window on docs/realism.md's array, whose offsets end 3.5×
#: worse than uncalibrated). Below it, a few outliers per event (7× with a
#: 300 ns window) widen the residuals but average out of the detectors'
#: means, and the floor, which is made of the same residual variance,
#: already says how much they cost.
WIDTH_RATIO_FAILED = 10.0

#: RMS over the detectors of the radial part of the offsets, over the pooled
#: time RMS, above which a radial pattern is reported (warning): an offset
#: error of 0.1 σ_t adds 1 % to a hit's time variance, below what matters.
RADIAL_FRACTION = 0.1

#: ... and above which it is failed (25 % of the time variance).
RADIAL_FRACTION_FAILED = 0.5

#: RMS of the last update's change over the statistical floor above which
#: the offsets are still moving (warning): the fraction at which
#: :func:`eascal.calib.steps.freeze_decisions` stops waiting (1 % of the
#: floor's variance).
MOVING_FRACTION = 0.1

#: ... and above which the result is failed: it moves by its own error.
MOVING_FAILED = 1.0

#: Fraction of the geometry's detectors that must have an offset.
MIN_CALIBRATED_FRACTION = 0.5


def alarm_threshold(rate: float, two_sided: bool = False) -> float:
    """The threshold, in standard deviations of a normal statistic, of one of
    the :data:`SIGNIFICANCE_CHECKS` at the per-calibration ``rate``.

    >>> round(alarm_threshold(FALSE_ALARM_RATE), 2), round(alarm_threshold(FAILURE_RATE), 2)
    (3.29, 7.13)
    >>> round(alarm_threshold(FALSE_ALARM_RATE, two_sided=True), 2)
    3.48
    """
    p = rate / len(SIGNIFICANCE_CHECKS) / (2.0 if two_sided else 1.0)
    return -NormalDist().inv_cdf(p)


def pooled_time_rms(statistics, used: np.ndarray) -> tuple[float, float]:
    """The time RMS of the hits of a pass, pooled over the ``used`` detectors
    and unfolded for the leverage of the fits, and its degrees of freedom.

    With a common time variance σ², a hit of leverage h has E[r²] = σ²(1 − h)
    (:mod:`eascal.calib.health`), so σ̂² = Σ_j RSS_j / Σ_j n_j (1 − λ_j),
    RSS_j the sum of squares of detector j's residuals about their mean and
    λ_j its mean leverage (:func:`eascal.physics.floor.mean_leverage`), with
    ν = Σ_j n_j (1 − λ_j) degrees of freedom. NaN without hits.

    Two detectors of 10⁴ hits, residual RMS √0.5 at leverage 0.5: σ = 1 ns.

    >>> n = np.full(2, 1e4)
    >>> stats = SimpleNamespace(sum_w=n, count=n, sum_wr=0 * n, sum_wr2=0.5 * n,
    ...                         lever_w=n / 32, lever_wh=n / 64, moments=SimpleNamespace(n_ok=1e4))
    >>> [round(v, 3) for v in pooled_time_rms(stats, np.ones(2, bool))]
    [1.0, 10000.0]
    """
    from eascal.physics.floor import mean_leverage

    idx = np.flatnonzero(np.asarray(used, bool) & (statistics.count > 0))
    if idx.size == 0:
        return float("nan"), 0.0
    n = statistics.sum_w[idx]
    rss = np.maximum(statistics.sum_wr2[idx] - statistics.sum_wr[idx] ** 2 / n, 0.0)
    lam = np.clip(mean_leverage(statistics, idx), 0.0, 1.0 - 1e-12)
    dof = float(np.sum(n * (1.0 - lam)))
    return float(np.sqrt(rss.sum() / dof)), dof


def radial_slope(x, y, offsets_ns) -> tuple[float, float, int, float]:
    """The slope β of the offsets against r, the distance to the detectors'
    centre, with a plane a x + b y + δ0 fitted beside it (the CP step's
    plane and the gauge are free), its standard error, the degrees of
    freedom and the RMS over the detectors of β (r − r̄), ns.

    The error is that of an ordinary least-squares fit from the scatter of
    the offsets about it: the true offsets themselves scatter (3 ns in the
    paper) far beyond their statistical errors, and a correct calibration's
    slope is that of the true offsets, zero on average with this error.
    None with fewer than 6 detectors or r a combination of 1, x and y.

    Nine detectors on a 10 m grid, the offsets 0.1 ns/m × r plus a small
    scatter: 0.1 ns/m recovered.

    >>> gx, gy = np.meshgrid(np.arange(3.0) * 10, np.arange(3.0) * 10)
    >>> x, y = gx.ravel(), gy.ravel()
    >>> r = np.hypot(x - 10, y - 10)
    >>> scatter = np.array([0.1, -0.1, 0.05, 0.0, -0.05, 0.1, -0.1, 0.05, 0.0])
    >>> beta, se, dof, rms = radial_slope(x, y, 0.1 * r + scatter)
    >>> round(beta, 2), dof, round(beta / se)
    (0.1, 5, 15)
    """
    x, y, t = (np.asarray(v, float) for v in (x, y, offsets_ns))
    if x.size < 6:
        return None
    x, y = x - x.mean(), y - y.mean()
    r = np.hypot(x, y)
    design = np.column_stack([np.ones_like(r), x, y, r])
    coef, _, rank, _ = np.linalg.lstsq(design, t, rcond=None)
    if rank < 4:
        return None
    dof = x.size - 4
    scatter2 = float(np.sum((t - design @ coef) ** 2)) / dof
    cov = np.linalg.inv(design.T @ design)
    se = float(np.sqrt(max(scatter2 * cov[3, 3], 1e-300)))
    # Spread of the radial part once the plane and the constant are fitted
    # with it (its component outside them).
    r_free = r - design[:, :3] @ np.linalg.lstsq(design[:, :3], r, rcond=None)[0]
    return float(coef[3]), se, dof, float(abs(coef[3]) * np.sqrt(np.mean(r_free ** 2)))


def _reason(check, level, value, threshold, message) -> dict:
    return {"check": check, "level": level, "value": value, "threshold": threshold,
            "message": message}


def _convergence(result) -> list:
    from eascal.calib.steps import ILL_CONDITIONED_K, offsets_stalled

    reasons, pm = [], result.premodulation
    unsettled = pm.get("settled") is False
    if not result.converged and not unsettled:
        changes = list(result.max_change_ns)
        # No update at all: the passes ran out on the health checks' refits.
        last = float(changes[-1]) if changes else float("nan")
        stalled = offsets_stalled(SimpleNamespace(changes=changes))
        reasons.append(_reason(
            "not_converged", "warning", last, result.config.tolerance_ns,
            f"no convergence in {result.passes} passes: the largest offset change of the last "
            f"pass was {last:.3g} ns (tolerance {result.config.tolerance_ns:g} ns)"
            + ("; the changes have stopped falling" if stalled else "")))
    if unsettled:
        reasons.append(_reason(
            "premodulation_unsettled", "warning", int(pm.get("steps", 0)),
            result.config.max_premodulation_steps,
            f"the pre-modulation step did not settle in {pm.get('steps', 0)} updates"))
    k = pm.get("k")
    if k is not None and abs(k) < ILL_CONDITIONED_K:
        reasons.append(_reason(
            "premodulation_ill_conditioned", "warning", float(k), ILL_CONDITIONED_K,
            f"the pre-modulation step is ill-conditioned: k = {k:.3f}, the noise amplified "
            f"{1 / max(abs(k), 1e-300):.0f}×"))
    return reasons


def _still_moving(result) -> list:
    step = result.last_step_ns
    if step is None or not result.ok.any():
        return []
    floor = result.floor_ns
    ratio = float(np.sqrt(np.mean(step[result.ok] ** 2)) / floor) if floor > 0 else 0.0
    if not ratio >= MOVING_FRACTION:      # NaN too: no floor to compare with
        return []
    level, threshold = (("failed", MOVING_FAILED) if ratio >= MOVING_FAILED
                        else ("warning", MOVING_FRACTION))
    return [_reason("still_moving", level, ratio, threshold,
                    f"the offsets still move: the RMS change of the last update is "
                    f"{ratio:.2g} of the statistical floor ({floor:.3g} ns)")]


def _residual_width(result) -> list:
    sigma, dof = result.time_rms_ns, result.time_rms_dof
    sigma_t = result.config.selection.time_resolution_ns
    if sigma is None or not np.isfinite(sigma) or dof <= 0:
        return []
    ratio = sigma / sigma_t
    # ln(σ̂²/σ_t²) of a χ² of ν degrees of freedom: standard deviation √(2/ν).
    z = 2.0 * np.log(ratio) / np.sqrt(2.0 / dof)
    for level, rate, factor in (("failed", FAILURE_RATE, WIDTH_RATIO_FAILED),
                                ("warning", FALSE_ALARM_RATE, WIDTH_RATIO)):
        if z > alarm_threshold(rate) and ratio > factor:
            return [_reason("residual_width", level, float(ratio), factor,
                            f"the model does not fit: the residuals' time RMS, unfolded for "
                            f"the fits' leverage, is {sigma:.3g} ns, {ratio:.2g}× the time "
                            f"resolution {sigma_t:g} ns (--time-resolution; fronts not plane, "
                            "or noise inside the fits)")]
    return []


def _radial_pattern(result) -> list:
    ok = result.ok & np.isfinite(result.offsets_ns)
    g = result.geometry
    fit = radial_slope(g.x[ok], g.y[ok], result.offsets_ns[ok])
    sigma = result.time_rms_ns
    if fit is None or sigma is None or not np.isfinite(sigma) or sigma <= 0:
        return []
    beta, se, dof, rms = fit
    z = abs(beta) / se
    from scipy import special

    # The Student t of the fit turned into the normal scale of the thresholds:
    # −norm.ppf(t.sf(z, dof)), through scipy.special (scipy.stats costs ~1 s to import).
    z = float(-special.ndtri(special.stdtr(dof, -z)))
    effect = rms / sigma
    for level, rate, factor in (("failed", FAILURE_RATE, RADIAL_FRACTION_FAILED),
                                ("warning", FALSE_ALARM_RATE, RADIAL_FRACTION)):
        if z > alarm_threshold(rate, two_sided=True) and effect > factor:
            return [_reason("radial_pattern", level, float(effect), factor,
                            f"the offsets follow the distance to the array's centre: "
                            f"{beta:+.3g} ± {se:.2g} ns/m, RMS {rms:.3g} ns = {effect:.2g} of "
                            "the time RMS (a front curvature the fits do not model)")]
    return []


def _detectors_excluded(result) -> list:
    n_ok, n = int(result.ok.sum()), result.geometry.n_detectors
    if n_ok >= MIN_CALIBRATED_FRACTION * n:
        return []
    return [_reason("detectors_excluded", "warning", n_ok / n, MIN_CALIBRATED_FRACTION,
                    f"only {count(n_ok)} of {count(n)} detectors have an offset")]


#: The checks of :func:`verdict`, in the order of their reasons.
CHECKS = (_convergence, _still_moving, _residual_width, _radial_pattern, _detectors_excluded)


def verdict(result) -> dict:
    """The verdict of a calibration: ``{"status": 'ok'|'warning'|'failed',
    "reasons": [{check, level, value, threshold, message}, ...]}``, the
    status the worst level of the reasons (see the module docstring).

    On plane fronts with 1 ns jitter no check fires; with one pass allowed
    the calibration has not converged, and its offsets moved by far more
    than their errors in that pass:

    >>> from eascal import ArrayGeometry, CalibrationConfig, SimulationConfig, calibrate, simulate
    >>> geometry = ArrayGeometry.square_grid(4, side=30.0)
    >>> sim = simulate(geometry, SimulationConfig(n_events=3_000, jitter_ns=1.0, seed=3))
    >>> verdict(calibrate(sim.hits, geometry, CalibrationConfig(min_hits=10)))
    {'status': 'ok', 'reasons': []}
    >>> import warnings
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore")      # the ConvergenceWarning
    ...     short = verdict(calibrate(sim.hits, geometry, CalibrationConfig(min_hits=10, max_passes=1)))
    >>> short["status"], [r["check"] for r in short["reasons"]]
    ('failed', ['not_converged', 'still_moving'])
    """
    reasons = [reason for check in CHECKS for reason in check(result)]
    status = max((r["level"] for r in reasons), key=VERDICTS.index, default="ok")
    return {"status": status, "reasons": reasons}


def window_verdicts(windowed) -> list:
    """The verdict status of each window of a windowed calibration
    (:class:`eascal.calib.windows.WindowedCalibration`), None for a failed one.

    >>> window_verdicts(SimpleNamespace(results=[None]))
    [None]
    """
    return [None if r is None else verdict(r)["status"] for r in windowed.results]
