"""Detector health: which detectors get no offset, and why.

A detector is excluded when it has no hits or fewer than ``min_hits``, when
its hit count is an outlier high above the array's (``high_rate``: noise), or
when, once the offsets have converged, its residual RMS is (``wide_residuals``:
bad timing). An outlier lies more than ``health_sigma`` robust standard
deviations (1.4826 × MAD, at least the counting error) above the median *and*
more than ``rate_factor`` or ``width_factor`` times it
(:class:`~eascal.calib.config.CalibrationConfig`).
"""

from __future__ import annotations

import numpy as np

#: Smallest residual-width difference the health check acts on, ns (10 ps:
#: below any detector's time resolution).
WIDTH_RESOLUTION_NS = 0.01

#: Status of a detector: calibrated, or why not.
DETECTOR_STATUSES = ("ok", "no_hits", "too_few_hits", "high_rate", "wide_residuals")


def high_outliers(values, used, n_sigma, factor, floor):
    """Detectors (among ``used``) whose value exceeds the median by more than
    ``n_sigma`` robust standard deviations — 1.4826 × MAD, at least
    ``floor(median)`` — and is more than ``factor`` times the median.

    Returns the mask, the median and the robust standard deviation.

    >>> values = np.array([100.0, 98.0, 103.0, 101.0, 400.0])
    >>> mask, median, spread = high_outliers(values, values > 0, 5.0, 3.0, np.sqrt)
    >>> mask.tolist(), median, round(float(spread), 3)
    ([False, False, False, False, True], 101.0, 10.05)
    """
    v = values[used]
    median = float(np.median(v))
    spread = max(1.4826 * float(np.median(np.abs(v - median))), floor(median))
    return used & (values > median + n_sigma * spread) & (values > factor * median), median, spread


def high_rate(count: np.ndarray, config):
    """The ``high_rate`` check of the hit counts of a pass (see the module
    docstring): the counting error √median sets the smallest scale.

    >>> from eascal.calib.config import CalibrationConfig
    >>> high_rate(np.array([1000, 990, 1010, 1005, 9000]), CalibrationConfig())[0].tolist()
    [False, False, False, False, True]
    """
    return high_outliers(count.astype(float), count > 0, config.health_sigma,
                         config.rate_factor, np.sqrt)


def residual_rms(sum_wr2: np.ndarray, sum_w: np.ndarray) -> np.ndarray:
    """RMS of each detector's residuals from the sums of a pass (0 without hits).

    >>> residual_rms(np.array([4.0, 0.0]), np.array([1.0, 0.0])).tolist()
    [2.0, 0.0]
    """
    return np.sqrt(sum_wr2 / np.maximum(sum_w, 1e-300))


def wide_residuals(statistics, used, config):
    """The ``wide_residuals`` check of a converged pass (None below 3 detectors).

    The RMS of n residuals is known to ≈ RMS/√(2n); and no detector times to
    better than WIDTH_RESOLUTION_NS, so widths closer than that (rounding
    noise of noiseless simulations) are never outliers.

    >>> from types import SimpleNamespace
    >>> from eascal.calib.config import CalibrationConfig
    >>> rms = np.array([1.0, 1.02, 0.98, 1.01, 2.5])        # ns; detector 4 is 2.5× wider
    >>> count = np.full(5, 1000)
    >>> stats = SimpleNamespace(sum_wr2=rms ** 2 * count, sum_w=count * 1.0, count=count)
    >>> wide_residuals(stats, np.ones(5, bool), CalibrationConfig())[0].tolist()
    [False, False, False, False, True]
    """
    if used.sum() < 3:
        return None
    rms = residual_rms(statistics.sum_wr2, statistics.sum_w)
    n_median = float(np.median(statistics.count[used]))
    return high_outliers(rms, used, config.health_sigma, config.width_factor,
                         lambda med: max(med / np.sqrt(2.0 * max(n_median, 1.0)),
                                         WIDTH_RESOLUTION_NS))
