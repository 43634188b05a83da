"""Detector health: which detectors get no offset, and why.

A detector is excluded when it has no hits or fewer than ``min_hits``, when
its hit count is an outlier high above the array's (``high_rate``: noise), or
when, once the offsets have converged, its residual RMS is (``wide_residuals``:
bad timing). An outlier lies more than ``health_sigma`` robust standard
deviations (1.4826 × MAD, at least the counting error) above the median *and*
more than ``rate_factor`` or ``width_factor`` times it
(:class:`~eascal.calib.config.CalibrationConfig`).

A detector whose hits the noise window (``EventSelection.noise_window_ns``)
drops far more often than the array's is flagged ``noisy``
(:func:`noisy_detectors`), not excluded: the hits it keeps in the window are
its shower hits, timed as well as any; if its noise also reaches into the
window, its residuals widen and ``wide_residuals`` excludes it.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

#: Smallest residual-width difference the health check acts on, ns (10 ps:
#: below any detector's time resolution).
WIDTH_RESOLUTION_NS = 0.01

#: Status of a detector: calibrated, or why not.
DETECTOR_STATUSES = ("ok", "no_hits", "too_few_hits", "high_rate", "wide_residuals")

#: Flags of a calibrated detector (its status stays 'ok', its offset is kept):
#: 'noisy', many hits dropped by the noise window (:func:`noisy_detectors`).
DETECTOR_FLAGS = ("noisy",)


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


def noisy_detectors(dropped, n_events: int, readout_span_ns: float, noise_window_ns: float,
                    candidates, config):
    """The ``noisy`` flag: detectors (among ``candidates``) whose count of hits
    dropped by the noise window stands out from the array's.

    Every detector reads out every event, so its dropped hits are Poisson
    with the same mean where the noise is the same; the reference is the
    median count μ of all detectors (at least 1). A detector is noisy when
    P(X ≥ D_j | μ) is below the one-sided normal tail of ``health_sigma``
    (2.9e-7 at the default 5: overwhelming counting evidence) *and* D_j is
    more than ``rate_factor`` times μ (a noise rate that varies by less
    across the array is the array's). Its rate, Hz, is D_j over the events
    times the exposure T − W, T the readout window the data show (the
    largest time span of an event, :attr:`PassStatistics.readout_span_ns`)
    and W the noise window (NaN when T ≤ W).

    Returns the mask, the rates (Hz) and the array's median rate (Hz); None
    without health checks.

    >>> from eascal.calib.config import CalibrationConfig
    >>> dropped = np.array([100, 95, 110, 102, 1000])       # detector 4: 10× the noise
    >>> mask, rate, median = noisy_detectors(dropped, 100_000, 10_000.0, 500.0,
    ...                                      np.ones(5, bool), CalibrationConfig())
    >>> mask.tolist(), round(float(rate[4])), round(median)
    ([False, False, False, False, True], 1053, 107)
    """
    if config.health_sigma is None:
        return None
    dropped = np.asarray(dropped, dtype=float)
    mu = max(float(np.median(dropped)), 1.0)
    p_max = stats.norm.sf(config.health_sigma)
    # sf(D − 1) = P(X ≥ D)
    tail = stats.poisson.sf(dropped - 1.0, mu)
    mask = np.asarray(candidates, bool) & (tail < p_max) & (dropped > config.rate_factor * mu)
    exposure_ns = n_events * (readout_span_ns - noise_window_ns)
    scale = 1e9 / exposure_ns if exposure_ns > 0 else np.nan
    return mask, dropped * scale, float(np.median(dropped)) * scale
