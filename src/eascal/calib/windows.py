"""Calibration per time window, offsets against time, and jumps.

Offsets drift (temperature, ageing) and jump (a cable or a board swapped).
:func:`calibrate_windows` splits the events by their absolute timestamps
(int64 ns) into windows of a given length (``'1h'``, ``'1d'``, ``'30min'``…,
aligned to UTC multiples of that length) or into runs between user split
points (hardware changes; windows never straddle one), calibrates each, and
compares consecutive windows detector by detector: a change larger than
``jump_sigma`` times its statistical error is reported as a jump.

Each window is gauged on its own (mean offset 0, or the reference detector):
a drift common to all detectors is unobservable, as in any one calibration.
Before differencing, two windows are re-gauged on the detectors calibrated in
both, so that a detector missing from one window does not fake a jump.

The error of a window's offsets is mostly its CP term on a large array (the
sky's mean direction, known to σ_a, σ_b from the window's showers): a plane
across the array, common to all detectors. Two windows then differ by a plane
of a few ns on a km² array, which hides every jump smaller than it. The jumps
are therefore tested on the change with that plane removed: a plane
c + p x + q y fitted to the changes (weights 1/σ_res², the detectors beyond
``jump_sigma`` left out and the fit repeated), each detector's change minus
the plane against σ_res of both windows and the plane's own error
(:func:`find_jumps`; docs/method.md §8 for σ_res).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from datetime import datetime, timezone

import numpy as np

from eascal.calib import CalibrationConfig, CalibrationResult, calibrate
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.options import option
from eascal.textformat import count

_UNITS_NS = {"s": 10**9, "min": 60 * 10**9, "h": 3600 * 10**9, "d": 86400 * 10**9}


def parse_window(text: str) -> int | None:
    """Window length in ns from ``'1h'``, ``'30min'``, ``'2d'``, ``'600s'``;
    None for ``'run'`` (one window between split points).

    >>> parse_window("30min") == 30 * 60 * 10**9, parse_window("run")
    (True, None)
    """
    if text == "run":
        return None
    match = re.fullmatch(r"\s*(\d+)\s*(s|min|h|d)\s*", text)
    if not match or int(match.group(1)) == 0:
        raise InputError(f"window '{text}' is not 'run' or a length such as 30min, 1h, 1d")
    return int(match.group(1)) * _UNITS_NS[match.group(2)]


def parse_time_ns(text: str) -> int:
    """Absolute time in int64 ns since the Unix epoch from an integer or an
    ISO 8601 time (UTC unless it says otherwise), exactly (no float64).

    >>> parse_time_ns("2026-01-01T00:00:00.000000001Z")
    1767225600000000001
    >>> parse_time_ns("1767225600000000001")
    1767225600000000001
    """
    text = text.strip()
    if re.fullmatch(r"-?\d+", text):
        return int(text)
    # datetime keeps microseconds only: take the fraction of a second apart
    # and add it as integer nanoseconds.
    match = re.fullmatch(r"(.*T\d\d:\d\d:\d\d)(?:\.(\d{1,9}))?(.*)", text)
    whole, fraction, zone = match.groups() if match else (text, None, "")
    try:
        t = datetime.fromisoformat((whole + zone).replace("Z", "+00:00"))
    except ValueError:
        raise InputError(f"time '{text}' is neither integer ns nor ISO 8601") from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=timezone.utc)
    delta = t - datetime(1970, 1, 1, tzinfo=timezone.utc)
    ns = int((fraction or "0").ljust(9, "0"))
    return (delta.days * 86400 + delta.seconds) * 10**9 + ns


def format_time_ns(t_ns: int) -> str:
    """ISO 8601 UTC of an int64 ns time (to the second).

    >>> format_time_ns(1767225600999999999)
    '2026-01-01T00:00:00Z'
    """
    return datetime.fromtimestamp(int(t_ns) // 10**9, tz=timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclass(frozen=True)
class WindowConfig:
    """How to split the events in time.

    Parameters
    ----------
    length_ns : int, optional
        Window length; None for one window per run between split points.
    split_at_ns : tuple of int
        Times of hardware changes: no window straddles one.
    jump_sigma : float
        A change between consecutive windows larger than this many standard
        errors is a jump.

    >>> WindowConfig(length_ns=parse_window("1h"), split_at_ns=(30, 10)).split_at_ns
    (10, 30)
    """

    length_ns: int | None = None
    split_at_ns: tuple = ()
    jump_sigma: float = field(default=5.0, metadata=option(
        "--jump-sigma", "report offset changes between windows above N σ", type=float,
        metavar="N"))

    def __post_init__(self):
        if self.length_ns is not None and self.length_ns <= 0:
            raise InputError("the window length must be positive")
        if not self.jump_sigma > 0:
            raise InputError("jump_sigma must be > 0")
        object.__setattr__(self, "split_at_ns", tuple(sorted(int(t) for t in self.split_at_ns)))


def window_edges(timestamps_ns: np.ndarray, config: WindowConfig) -> np.ndarray:
    """Edges (int64 ns) of the windows that cover the timestamps: multiples of
    the length (UTC-aligned) and the split points, clipped to the data.

    >>> window_edges(np.array([5, 12, 27]), WindowConfig(length_ns=10, split_at_ns=(15,))).tolist()
    [5, 10, 15, 20, 28]
    """
    t0, t1 = int(timestamps_ns.min()), int(timestamps_ns.max()) + 1
    edges = {t0, t1}
    edges.update(t for t in config.split_at_ns if t0 < t < t1)
    if config.length_ns is not None:
        step = config.length_ns
        first = (t0 // step + 1) * step
        edges.update(range(first, t1, step))
    return np.array(sorted(edges), dtype=np.int64)


@dataclass(frozen=True, eq=False)
class WindowedCalibration:
    """Per-window calibrations and the jumps between them.

    Attributes
    ----------
    edges_ns : ndarray of int64
        Window k covers [edges_ns[k], edges_ns[k + 1]).
    n_events : ndarray
    results : list of CalibrationResult or None
        None where a window could not be calibrated (see ``failures``).
    failures : dict
        Window index → the reason.
    offsets_ns, sigma_ns : ndarray, shape (n_windows, n_detectors)
        NaN where a detector (or the window) has no offset.
    jumps : list of dict
        detector_id, window (the later one), delta_ns, sigma_ns, significance,
        at_split (the windows are separated by a user split point).
    config : WindowConfig

    A calibrated window of one detector, then a window without events (the
    result needs only ``status`` and ``n_hits`` for the table):

    >>> from types import SimpleNamespace
    >>> done = SimpleNamespace(status=np.array(["ok"]), n_hits=np.array([120]))
    >>> windowed = WindowedCalibration(np.array([0, 3600, 7200]) * 10**9, np.array([150, 0]),
    ...                                [done, None], {1: "no events"}, np.array([[0.25], [np.nan]]),
    ...                                np.array([[0.05], [np.nan]]), [], WindowConfig(3600 * 10**9))
    >>> rows = windowed.table_rows(ArrayGeometry([10], [0.0], [0.0]))
    >>> [(row["start_utc"], float(row["offset_ns"]), row["status"]) for row in rows]
    [('1970-01-01T00:00:00Z', 0.25, 'ok'), ('1970-01-01T01:00:00Z', nan, 'window_failed')]
    >>> windowed.summary()["failures"]
    {'1': 'no events'}
    """

    edges_ns: np.ndarray
    n_events: np.ndarray
    results: list
    failures: dict
    offsets_ns: np.ndarray
    sigma_ns: np.ndarray
    jumps: list
    config: WindowConfig

    def summary(self) -> dict:
        """The ``windows`` section of the summary JSON."""
        return {"start_ns": self.edges_ns[:-1], "stop_ns": self.edges_ns[1:],
                "n_events": self.n_events, "offsets_ns": self.offsets_ns,
                "sigma_ns": self.sigma_ns, "jumps": self.jumps,
                "failures": {str(k): v for k, v in self.failures.items()},
                "length_ns": self.config.length_ns,
                "split_at_ns": list(self.config.split_at_ns),
                "jump_sigma": self.config.jump_sigma}

    def table_rows(self, geometry: ArrayGeometry):
        """Rows of the offsets-against-time CSV."""
        for k in range(self.n_events.size):
            result = self.results[k]
            for j, det in enumerate(geometry.detector_id):
                status = ("window_failed" if result is None else str(result.status[j]))
                yield {"window": k, "start_ns": int(self.edges_ns[k]),
                       "stop_ns": int(self.edges_ns[k + 1]),
                       "start_utc": format_time_ns(self.edges_ns[k]),
                       "n_events": int(self.n_events[k]), "detector_id": int(det),
                       "offset_ns": self.offsets_ns[k, j], "sigma_ns": self.sigma_ns[k, j],
                       "n_hits": 0 if result is None else int(result.n_hits[j]),
                       "status": status}


def _plane_removed(change, sigma_res, x, y, use, jump_sigma, max_rounds: int = 20):
    """(change minus a plane fitted robustly over ``use``, its error) or None
    when the plane cannot be fitted (fewer than 4 detectors, collinear)."""
    keep = use.copy()
    for _ in range(max_rounds):
        if keep.sum() < 4:
            return None
        w = 1.0 / sigma_res[keep]
        design = np.column_stack([np.ones(keep.sum()), x[keep], y[keep]]) * w[:, None]
        if np.linalg.matrix_rank(design) < 3:
            return None
        coef = np.linalg.lstsq(design, change[keep] * w, rcond=None)[0]
        resid = change - (coef[0] + coef[1] * x + coef[2] * y)
        with np.errstate(invalid="ignore"):
            again = use & (np.abs(resid) <= jump_sigma * sigma_res)
        if np.array_equal(again, keep):
            break
        keep = again
    cov = np.linalg.inv(design.T @ design)
    rows = np.column_stack([np.ones(x.size), x, y])
    plane_var = np.einsum("ij,jk,ik->i", rows, cov, rows)
    return resid, np.sqrt(sigma_res ** 2 + plane_var)


def find_jumps(offsets, sigma, detector_id, edges_ns, split_at_ns, jump_sigma,
               regauge: bool = True, *, xy=None, sigma_residual=None) -> list[dict]:
    """Jumps between consecutive windows that both have offsets.

    With ``regauge`` (mean gauge) both windows are first moved to zero mean
    over the detectors they share; without it (a reference detector, whose
    offset is 0 in every window) they are compared as they are, and the
    reference itself (σ = 0) is never a jump.

    Given the detectors' positions ``xy`` (2, n_detectors) and the residual
    part of each window's errors ``sigma_residual``, the change minus the
    plane the two windows' CP errors differ by is tested against σ_res (see
    the module): ``delta_ns`` is then that change beyond the plane.

    Detector 3 moves by 1 ns between two windows, with errors of 0.1 ns:

    >>> offsets = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    >>> sigma = np.full((2, 4), 0.1)
    >>> jumps = find_jumps(offsets, sigma, np.arange(4), np.array([0, 10, 20]), (), 5.0)
    >>> [(j["detector_id"], j["window"], round(j["delta_ns"], 3)) for j in jumps]
    [(3, 1, 0.75)]

    On a 6 × 6 grid the second window's CP error tilts all offsets by up to
    ±1.25 ns (σ = 0.5 ns, nearly all CP) and detector 20 jumps by 1 ns
    (σ_res = 0.05 ns): only the plane-removed test sees it, and nothing else:

    >>> x, y = (v.ravel() for v in np.meshgrid(np.arange(6.0), np.arange(6.0)))
    >>> offsets = np.zeros((2, 36))
    >>> offsets[1] = 0.5 * (x - 2.5)
    >>> offsets[1, 20] += 1.0
    >>> sigma, sigma_res = np.full((2, 36), 0.5), np.full((2, 36), 0.05)
    >>> edges = np.array([0, 10, 20])
    >>> find_jumps(offsets, sigma, np.arange(36), edges, (), 5.0)
    []
    >>> jumps = find_jumps(offsets, sigma, np.arange(36), edges, (), 5.0, xy=np.array([x, y]),
    ...                    sigma_residual=sigma_res)
    >>> [(j["detector_id"], round(j["delta_ns"], 2)) for j in jumps]
    [(20, 1.0)]
    """
    jumps = []
    splits = set(split_at_ns)
    done = [k for k in range(offsets.shape[0]) if np.isfinite(offsets[k]).any()]
    for k_prev, k in zip(done[:-1], done[1:]):
        both = np.isfinite(offsets[k_prev]) & np.isfinite(offsets[k])
        if both.sum() < 2:
            continue
        a, b = offsets[k_prev], offsets[k]
        if regauge:
            # Same gauge for both: zero mean over the detectors they share.
            a = a - a[both].mean()
            b = b - b[both].mean()
        change, s = b - a, np.hypot(sigma[k_prev], sigma[k])
        if xy is not None and sigma_residual is not None:
            s_res = np.hypot(sigma_residual[k_prev], sigma_residual[k])
            use = both & (s_res > 0)
            removed = _plane_removed(np.where(use, change, 0.0), np.where(use, s_res, 1.0),
                                     xy[0], xy[1], use, jump_sigma)
            if removed is not None:
                change, s = removed
                both = use
        both &= s > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            significance = np.abs(change) / s
        at_split = any(edges_ns[k_prev + 1] <= t <= edges_ns[k] for t in splits)
        for j in np.flatnonzero(both & (significance > jump_sigma)):
            jumps.append({"detector_id": int(detector_id[j]), "window": int(k),
                          "delta_ns": float(change[j]), "sigma_ns": float(s[j]),
                          "significance": float(significance[j]), "at_split": bool(at_split)})
    return jumps


def calibrate_windows(hits: Hits, geometry: ArrayGeometry, config: CalibrationConfig,
                      windows: WindowConfig, *, progress: bool | None = False,
                      log=None) -> WindowedCalibration:
    """Calibrate each time window of ``hits`` (which must carry timestamps).

    Raises
    ------
    InputError
        When the hits have no timestamps.

    One shower a second for 4,000 s in 30 min windows; the centre detector
    jumps by 2 ns at 1,800 s, i.e. 2 × 8/9 = 1.78 ns once both windows have
    zero mean (found to within its 0.03 ns error):

    >>> import dataclasses
    >>> from eascal import SimulationConfig, simulate
    >>> geometry = ArrayGeometry.square_grid(3, side=20.0)
    >>> sim = simulate(geometry, SimulationConfig(n_events=4_000, jitter_ns=1.0, seed=1))
    >>> late = np.repeat(np.arange(4_000) >= 1_800, sim.hits.hits_per_event())
    >>> late &= sim.hits.detector_index == 4
    >>> hits = dataclasses.replace(sim.hits, time_ns=sim.hits.time_ns + 2.0 * late,
    ...                            timestamp_ns=np.arange(4_000) * 10**9)
    >>> windows = WindowConfig(length_ns=parse_window("30min"))
    >>> windowed = calibrate_windows(hits, geometry, CalibrationConfig(), windows)
    >>> windowed.n_events.tolist()
    [1800, 1800, 400]
    >>> [(j["detector_id"], j["window"], round(j["delta_ns"], 2)) for j in windowed.jumps]
    [(4, 1, 1.77)]
    """
    if hits.timestamp_ns is None:
        raise InputError("time windows need event timestamps (an events file with timestamp_ns)")
    edges = window_edges(hits.timestamp_ns, windows)
    n_win = edges.size - 1
    index = np.searchsorted(edges, hits.timestamp_ns, side="right") - 1
    n_events = np.bincount(index, minlength=n_win)
    nd = geometry.n_detectors
    offsets = np.full((n_win, nd), np.nan)
    sigma = np.full((n_win, nd), np.nan)
    sigma_res = np.full((n_win, nd), np.nan)
    results: list[CalibrationResult | None] = []
    failures = {}
    for k in range(n_win):
        if n_events[k] == 0:
            results.append(None)
            failures[k] = "no events"
            continue
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                r = calibrate(hits.select_events(index == k), geometry, config, progress=progress)
        except InputError as err:
            results.append(None)
            failures[k] = err.reason
            continue
        for w in caught:
            warnings.warn(f"window {k} ({format_time_ns(edges[k])}): {w.message}", w.category,
                          stacklevel=2)
        results.append(r)
        offsets[k] = r.offsets_ns
        sigma[k] = r.sigma_ns
        sigma_res[k] = r.sigma_residual_ns
        if log is not None:
            log(f"  window {k}: {format_time_ns(edges[k])}, {count(n_events[k])} events, "
                f"{count(r.ok.sum())} detectors, floor {r.floor_ns:.3g} ns")
    jumps = find_jumps(offsets, sigma, geometry.detector_id, edges, windows.split_at_ns,
                       windows.jump_sigma, regauge=config.reference_detector is None,
                       xy=np.array([geometry.x, geometry.y]), sigma_residual=sigma_res)
    return WindowedCalibration(edges, n_events, results, failures, offsets, sigma, jumps, windows)


def attach_timestamps(hits: Hits, event_id, timestamp_ns, *, file=None) -> Hits:
    """The hits with the timestamps of their events, looked up by event id.

    Raises
    ------
    InputError
        Naming the first event of the hits that the events file lacks.

    >>> hits = Hits.from_rows([1, 1, 1, 2, 2, 2], [0, 1, 2, 0, 1, 2], np.zeros(6), n_detectors=3)
    >>> attach_timestamps(hits, [2, 1], np.array([20, 10])).timestamp_ns.tolist()
    [10, 20]
    >>> attach_timestamps(hits, [1], np.array([10]), file="events.csv")
    Traceback (most recent call last):
        ...
    eascal.errors.InputError: events.csv, column 'event_id': event_id 2 of the hits has no timestamp
    """
    import dataclasses

    event_id = np.asarray(event_id, dtype=np.int64)
    timestamp_ns = np.asarray(timestamp_ns)
    if timestamp_ns.dtype != np.int64:
        raise InputError("timestamp_ns must be int64 ns", file=file, column="timestamp_ns")
    order = np.argsort(event_id, kind="stable")
    ids = event_id[order]
    pos = np.minimum(np.searchsorted(ids, hits.event_id), max(ids.size - 1, 0))
    missing = (ids.size == 0) | (ids[pos] != hits.event_id)
    if np.any(missing):
        first = int(hits.event_id[np.flatnonzero(missing)[0]])
        raise InputError(f"event_id {first} of the hits has no timestamp", file=file,
                         column="event_id")
    return dataclasses.replace(hits, timestamp_ns=timestamp_ns[order][pos])


WINDOW_COLUMNS = ("window", "start_ns", "stop_ns", "start_utc", "n_events", "detector_id",
                  "offset_ns", "sigma_ns", "n_hits", "status")


def write_window_table(path, windowed: WindowedCalibration, geometry: ArrayGeometry) -> None:
    """Offsets against time as CSV, one row per window and detector
    (offset and σ empty where there is none), written atomically.

    >>> import pathlib, tempfile
    >>> from eascal import SimulationConfig, simulate
    >>> geometry = ArrayGeometry.square_grid(2, side=10.0)
    >>> hits = simulate(geometry, SimulationConfig(n_events=1_000, seed=5)).hits   # 4 kHz: one run
    >>> windowed = calibrate_windows(hits, geometry, CalibrationConfig(), WindowConfig())
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     write_window_table(pathlib.Path(tmp) / "offsets.csv", windowed, geometry)
    ...     lines = (pathlib.Path(tmp) / "offsets.csv").read_text().splitlines()
    >>> lines[0]
    'window,start_ns,stop_ns,start_utc,n_events,detector_id,offset_ns,sigma_ns,n_hits,status'
    >>> len(lines), lines[1].split(",")[3:6], lines[1].split(",")[-2:]
    (5, ['2026-01-01T00:00:00Z', '1000', '0'], ['1000', 'ok'])
    """
    import csv

    from eascal.io import atomic_output

    def cell(v):
        if isinstance(v, float):
            return "" if not np.isfinite(v) else repr(v)
        return str(v)

    with atomic_output(path) as tmp:
        with open(tmp, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(WINDOW_COLUMNS)
            for row in windowed.table_rows(geometry):
                writer.writerow([cell(row[c]) if not isinstance(row[c], np.floating)
                                 else cell(float(row[c])) for c in WINDOW_COLUMNS])
