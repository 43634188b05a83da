"""Detector health: which detectors get no offset, and why.

A detector is excluded when it has no hits or fewer than ``min_hits``, when
its hit count stands out above the other detectors' (``high_rate``: noise),
or when, once the offsets have converged, its residuals are wider than its
own geometry predicts (``wide_residuals``: bad timing).

Each check is a one-sided test of the detector against what it should show,
and excludes only on evidence of at least ``health_sigma`` standard
deviations *and* never below the Bonferroni threshold that keeps the chance
of excluding any healthy detector of the calibration at most
:data:`FALSE_EXCLUSION_RATE` per check (:func:`evidence_threshold`); the
effect must also be large, ``rate_factor`` or ``width_factor`` times the
expectation (:class:`~eascal.calib.config.CalibrationConfig`):

- ``wide_residuals``: with unit weights and a common time variance σ², a
  hit of leverage h in its event's fit has E[r²] = σ²(1 − h); detector j's
  residual sum of squares has the mean σ² n_j (1 − λ_j), λ_j the mean
  leverage of its hits (:func:`eascal.physics.floor.mean_leverage`, from
  the pass's leverage sample). A centre detector of a small station has
  little leverage and therefore wide residuals: that is no fault. σ² is
  pooled over the *other* detectors, so that a bad detector does not hide
  itself. The statistic is the log of the ratio of measured to expected,
  normal to a good approximation with the variance of a χ² of ν_j = n_j
  (1 − λ_j) degrees of freedom (an upper bound: the exact ν is
  (Σ(1 − h))²/Σ(1 − h)² ≥ Σ(1 − h)), that of the sampled λ_j
  (Var(h) ≤ λ(1 − λ) for 0 ≤ h ≤ 1) and that of the pooled σ². Heavier
  tails than a Gaussian's would make the test too eager (the pass sums hold
  no Σ r⁴ to measure the kurtosis); ``width_factor`` is the guard against
  that: the detector's own time RMS, unfolded from the fits (a wide
  detector's residuals are shrunk by its leverage, E[r_j²] = (1 − h)((1 − h)
  s_j² + h σ²)), must also be that many times the others' σ. On a
  4-detector station an event has at most one residual degree of freedom
  (4 hits, 3 parameters), shared by all four detectors: a bad one widens
  them all alike and cannot be singled out; on a 10-detector station it is
  (tests/test_health.py).
- ``high_rate``: the hit count against the median of the others, in units
  of √(spread² + count) (the others' robust spread, 1.4826 × MAD, at least
  the counting error √median, and the count's own Poisson error), with a
  Student-t threshold of k − 1 degrees of freedom for a spread estimated
  from k other detectors: on a 4-detector station (k = 3) that asks for
  ~45 σ, overwhelming evidence.

A detector whose hits the noise window (``EventSelection.noise_window_ns``)
drops far more often than the array's is flagged ``noisy``
(:func:`noisy_detectors`), not excluded: the hits it keeps in the window are
its shower hits, timed as well as any; if its noise also reaches into the
window, its residuals widen and ``wide_residuals`` excludes it.
"""

from __future__ import annotations

from statistics import NormalDist

import numpy as np
# scipy.special, not scipy.stats: the same functions (bit for bit) without
# the ~1 s that importing scipy.stats adds to every command's start.
from scipy import special

#: Largest chance, per check (``high_rate``, ``wide_residuals``) and per
#: calibration, of excluding at least one healthy detector (a Bonferroni
#: bound over the detectors tested; at most twice this over both checks).
FALSE_EXCLUSION_RATE = 1e-3

#: Smallest residual-width difference the health check acts on, ns (10 ps:
#: below any detector's time resolution).
WIDTH_RESOLUTION_NS = 0.01

#: Above this many detectors, ``high_rate`` takes the median and MAD of all
#: of them rather than of the others (the same to O(1/D), and O(D) instead
#: of O(D²)).
LEAVE_ONE_OUT_MAX = 64

#: Status of a detector: calibrated, or why not.
DETECTOR_STATUSES = ("ok", "no_hits", "too_few_hits", "high_rate", "wide_residuals")

#: Flags of a calibrated detector (its status stays 'ok', its offset is kept):
#: 'noisy', many hits dropped by the noise window (:func:`noisy_detectors`).
DETECTOR_FLAGS = ("noisy",)


def evidence_threshold(n_tested: int, health_sigma: float, dof: float = np.inf) -> float:
    """The one-sided threshold, in standard deviations, of a health check
    over ``n_tested`` detectors: the larger of ``health_sigma`` and the
    Bonferroni quantile at FALSE_EXCLUSION_RATE / n_tested (of a Student t
    with ``dof`` degrees of freedom when the scale is itself estimated).

    >>> round(evidence_threshold(4, 1.0), 2), round(evidence_threshold(10**5, 5.0), 2)
    (3.48, 5.61)
    >>> round(evidence_threshold(4, 5.0, dof=2), 1)      # a spread from 3 detectors
    44.7
    """
    p = FALSE_EXCLUSION_RATE / max(int(n_tested), 1)
    if np.isfinite(dof):
        quantile = float(-special.stdtrit(dof, p))     # t.isf(p, dof)
    else:
        quantile = NormalDist().inv_cdf(1.0 - p)
    return max(float(health_sigma), quantile)


def high_rate(count: np.ndarray, config):
    """The ``high_rate`` check of the hit counts of a pass (see the module
    docstring). Returns the mask, and per detector the others' median and
    the scale (√(spread² + count)) of the test.

    >>> from eascal.calib.config import CalibrationConfig
    >>> config = CalibrationConfig()
    >>> high_rate(np.array([1000, 990, 1010, 1005, 9000]), config)[0].tolist()
    [False, False, False, False, True]
    >>> high_rate(np.array([1000, 990, 1010, 3500]), config)[0].tolist()   # 3 others: ~45 σ needed
    [False, False, False, False]
    """
    count = np.asarray(count)
    used = count > 0
    idx = np.flatnonzero(used)
    median = np.full(count.size, np.nan)
    spread = np.full(count.size, np.nan)
    if idx.size > LEAVE_ONE_OUT_MAX:
        # Leaving one of many out moves the median and the MAD by O(1/D).
        values = count[idx].astype(float)
        median[idx] = np.median(values)
        spread[idx] = 1.4826 * np.median(np.abs(values - median[idx][0]))
    else:
        for j in idx:
            others = count[idx[idx != j]].astype(float)
            median[j] = np.median(others)
            spread[j] = 1.4826 * np.median(np.abs(others - median[j]))
    with np.errstate(invalid="ignore"):
        scale = np.sqrt(np.maximum(spread, np.sqrt(median)) ** 2 + count)
    threshold = evidence_threshold(idx.size, config.health_sigma, dof=max(idx.size - 2, 1))
    with np.errstate(invalid="ignore"):
        mask = used & ((count - median) > threshold * scale) & (count > config.rate_factor * median)
    return mask, median, scale


def residual_rms(sum_wr2: np.ndarray, sum_w: np.ndarray) -> np.ndarray:
    """RMS of each detector's residuals from the sums of a pass (0 without hits).

    >>> residual_rms(np.array([4.0, 0.0]), np.array([1.0, 0.0])).tolist()
    [2.0, 0.0]
    """
    return np.sqrt(sum_wr2 / np.maximum(sum_w, 1e-300))


def wide_residuals(statistics, used, config):
    """The ``wide_residuals`` check of a converged pass (None below 4 used
    detectors: with 3, every fit goes through every hit). Returns the mask
    and, per detector (NaN where not tested), the details: the expected RMS
    σ_−j √(1 − λ_j) ('expected'), the evidence z ('z') and the detector's
    own time RMS over the others' ('time_ratio'); see the module docstring.

    Five detectors, 10⁴ hits each, σ = 1 ns; the fifth has the leverage
    0.5 of a station's centre (expected RMS 0.71 ns) and is healthy at
    0.72 ns but wide at 1.5 ns (its own time RMS 2.8 σ):

    >>> from types import SimpleNamespace
    >>> from eascal.calib.config import CalibrationConfig
    >>> n, lam = np.full(5, 1e4), np.array([0.8, 0.8, 0.8, 0.8, 0.5])
    >>> def stats(rms):
    ...     return SimpleNamespace(sum_w=n, sum_w2=n, count=n, sum_wr=0 * n, sum_wr2=rms ** 2 * n,
    ...                            lever_w=n / 32, lever_wh=lam * n / 32, moments=SimpleNamespace(n_ok=1e4))
    >>> rms = np.sqrt(1 - lam)
    >>> checks = [wide_residuals(stats(np.r_[rms[:4], r]), np.ones(5, bool), CalibrationConfig())
    ...           for r in (0.72, 1.5)]
    >>> [c[0].tolist() for c in checks], round(float(checks[1][1]["time_ratio"][4]), 2)
    ([[False, False, False, False, False], [False, False, False, False, True]], 2.83)
    """
    from eascal.physics.floor import LEVERAGE_PRIOR_HITS, mean_leverage

    idx = np.flatnonzero(used & (statistics.count > 0))
    if idx.size < 4:
        return None
    n, n2, count = statistics.sum_w[idx], statistics.sum_w2[idx], statistics.count[idx]
    rss = np.maximum(statistics.sum_wr2[idx] - statistics.sum_wr[idx] ** 2 / n, 0.0)
    lam = np.clip(mean_leverage(statistics, idx), 0.0, 1.0 - 1e-12)
    expected = n * (1.0 - lam)                   # E[rss] / σ²
    nu = np.maximum(n * n / n2 * (1.0 - lam), 1.0)
    lever_w = statistics.lever_w[idx] if statistics.lever_w is not None else 0.0
    sampled = lever_w * count / n + LEVERAGE_PRIOR_HITS       # sampled hits, prior included
    var_log = 2.0 / nu + lam / (sampled * (1.0 - lam))   # of log rss_j and of log(1 − λ_j)
    total_rss, total_expected = rss.sum(), expected.sum()
    total_var = (expected ** 2 * var_log).sum()
    with np.errstate(invalid="ignore", divide="ignore"):
        others = total_expected - expected
        sigma2 = (total_rss - rss) / others      # σ² pooled over the other detectors
        var_pool = (total_var - expected ** 2 * var_log) / others ** 2
        ratio = rss / (sigma2 * expected)
        z = np.log(ratio) / np.sqrt(var_log + var_pool)
        # E[r_j²] = (1 − h)((1 − h) s_j² + h σ²) for a detector of time
        # variance s_j² among others of σ² (H idempotent): its own RMS is
        # that of the others times √((R − λ)/(1 − λ)), to first order in the
        # spread of h about λ.
        time_ratio = np.sqrt(np.maximum(ratio - lam, 0.0) / (1.0 - lam))
        rms, rms_expected = np.sqrt(rss / n), np.sqrt(sigma2 * (1.0 - lam))
    threshold = evidence_threshold(idx.size, config.health_sigma)
    # Also an outlier among its peers: a few gross outliers (noise pulses
    # inside the noise window, late particles) inflate a residual variance
    # far beyond the Gaussian expectation that z assumes, on many detectors
    # at once; a detector is wide only if it stands out from the others'
    # time ratios too (their median, and 1.4826 × MAD, at least the
    # resolution), by ``health_sigma`` robust σ and ``width_factor`` times.
    median = float(np.nanmedian(time_ratio))
    spread = max(1.4826 * float(np.nanmedian(np.abs(time_ratio - median))),
                 WIDTH_RESOLUTION_NS)
    peer = (time_ratio > median + config.health_sigma * spread) \
        & (time_ratio > config.width_factor * median)
    wide = (z > threshold) & (time_ratio > config.width_factor) & peer \
        & (rms - rms_expected > WIDTH_RESOLUTION_NS)
    mask = np.zeros(used.size, dtype=bool)
    mask[idx] = wide
    details = {}
    for name, values in (("expected", rms_expected), ("z", z), ("time_ratio", time_ratio)):
        details[name] = np.full(used.size, np.nan)
        details[name][idx] = values
    return mask, details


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
    p_max = special.ndtr(-config.health_sigma)        # norm.sf
    # P(X ≥ D) = poisson.sf(D − 1): pdtrc of floor(D − 1), 1 for D = 0.
    with np.errstate(invalid="ignore"):
        tail = np.where(dropped >= 1.0, special.pdtrc(np.floor(dropped - 1.0), mu), 1.0)
    mask = np.asarray(candidates, bool) & (tail < p_max) & (dropped > config.rate_factor * mu)
    exposure_ns = n_events * (readout_span_ns - noise_window_ns)
    scale = 1e9 / exposure_ns if exposure_ns > 0 else np.nan
    return mask, dropped * scale, float(np.median(dropped)) * scale
