"""Offsets against time across runs: many calibrations, one history.

Each run (the summary JSON of ``eascal calibrate --summary``, or an offsets
CSV) is gauged on its own: its offsets are defined up to a constant
(docs/method.md, docs/conventions.md §3). :func:`combine_runs` sorts the runs
by their start, puts every run on the gauge of the one before it (the mean
change over the detectors calibrated in both is zero; with a reference
detector, that detector is 0 in every run) and reports the detectors whose
change between consecutive runs exceeds ``jump_sigma`` times its error, with
the statistic of the time windows (:func:`eascal.calib.windows.find_jumps`,
its one home). Two calibrations of one array differ by a plane within the
errors of their CPs, nearly all of each offset's error on a large array;
where the runs are summaries (they carry the detectors' positions and the
residual part σ_res of each error) the change minus a robustly fitted plane
is tested against σ_res, as between windows; offsets CSVs carry neither, so
a pair of runs with one of them is tested against the total errors.
Hardware-change dates (split points) do not hide a jump: as between
windows, a jump across one is flagged ``at_split``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eascal.calib.windows import find_jumps, format_time_ns
from eascal.errors import InputError
from eascal.textformat import count

__all__ = ["Run", "run_of_summary", "read_offsets_run", "History", "combine_runs",
           "HISTORY_COLUMNS", "JUMP_COLUMNS", "write_history", "write_jumps"]

#: The history CSV (docs/conventions.md §5): one row per run and detector.
HISTORY_COLUMNS = ("run", "source", "start_utc", "stop_utc", "start_ns", "stop_ns",
                   "detector_id", "offset_ns", "sigma_ns", "status")
#: The jumps CSV: one row per jump between consecutive runs.
JUMP_COLUMNS = ("run", "source", "start_utc", "detector_id", "delta_ns", "sigma_ns",
                "significance", "at_split")
#: The status of a detector that a run does not list at all.
ABSENT = "absent"


@dataclass(frozen=True, eq=False)
class Run:
    """One run's offsets, in its own gauge.

    Attributes
    ----------
    source : str
        The file it came from, as given.
    start_ns, stop_ns : int
        First and last event timestamp (int64 ns, UTC); equal when only a
        start is known.
    detector_id : ndarray of int64
    offset_ns, sigma_ns : ndarray
        NaN where the status is not ``ok``.
    status : list of str
    reference_detector : int, optional
        The run's own reference detector, if it had one.
    xy : ndarray, shape (2, n_detectors), optional
        The detectors' positions (m), when the run's file gives them.
    sigma_residual_ns : ndarray, optional
        The residual part of each σ (the CP term's removed), when the run's
        file gives it; NaN where the status is not ``ok``.
    """

    source: str
    start_ns: int
    stop_ns: int
    detector_id: np.ndarray
    offset_ns: np.ndarray
    sigma_ns: np.ndarray
    status: list
    reference_detector: int | None = None
    xy: np.ndarray | None = None
    sigma_residual_ns: np.ndarray | None = None


def _float_column(values) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)


def run_of_summary(summary: dict, source, start_ns: int | None = None) -> Run:
    """The run of a (checked) summary JSON.

    Parameters
    ----------
    summary : dict
        As :func:`eascal.report.load_summary` returns it.
    source : str or os.PathLike
        Its file, for the messages and the CSV.
    start_ns : int, optional
        The run's start when the summary records no time span (``--times``);
        it then stands for the stop too. Given, it overrides the summary.

    Raises
    ------
    InputError
        When neither the summary (``inputs.time_span_ns``, written by
        ``calibrate --events``) nor ``start_ns`` says when the run was.

    Examples
    --------
    >>> summary = {"detectors": {"detector_id": [1, 2], "offset_ns": [0.5, None],
    ...                          "sigma_ns": [0.1, None], "status": ["ok", "no_hits"]},
    ...            "inputs": {"time_span_ns": [10, 20]}, "config": {}}
    >>> run = run_of_summary(summary, "a.json")
    >>> run.start_ns, run.stop_ns, run.offset_ns.tolist()[1:], run.status
    (10, 20, [nan], ['ok', 'no_hits'])
    >>> run_of_summary({**summary, "inputs": {}}, "a.json")
    Traceback (most recent call last):
    eascal.errors.InputError: a.json: records no time span (calibrate it with --events, or give --times)
    """
    table = summary["detectors"]
    ids = np.asarray(table["detector_id"], dtype=np.int64)
    status = [str(s) for s in table.get("status") or ["ok"] * ids.size]
    offset = _float_column(table["offset_ns"])
    sigma = _float_column(table.get("sigma_ns") or [None] * ids.size)
    bad = np.array([s != "ok" for s in status], dtype=bool)
    offset[bad] = np.nan
    sigma[bad] = np.nan
    span = (summary.get("inputs") or {}).get("time_span_ns")
    if start_ns is not None:
        start, stop = int(start_ns), int(start_ns)
    elif span is not None:
        start, stop = int(span[0]), int(span[1])
    else:
        raise InputError("records no time span (calibrate it with --events, or give --times)",
                         file=source)
    reference = (summary.get("config") or {}).get("reference_detector")
    xy = None
    if table.get("x") is not None and table.get("y") is not None:
        xy = np.array([_float_column(table["x"]), _float_column(table["y"])])
    sigma_res = None
    if table.get("sigma_residual_ns") is not None:
        sigma_res = _float_column(table["sigma_residual_ns"])
        sigma_res[bad] = np.nan
    return Run(str(source), start, stop, ids, offset, sigma, status,
               None if reference is None else int(reference), xy, sigma_res)


def read_offsets_run(path, start_ns: int) -> Run:
    """The run of an offsets CSV (``eascal calibrate --output``), which holds
    no time: ``start_ns`` is the run's start (and stop).

    Raises
    ------
    InputError
        For a file that is not an offsets CSV, naming its row and column.

    Examples
    --------
    >>> import tempfile
    >>> from eascal.io import write_offsets
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_offsets(Path(d) / "o.csv", [7, 8], [1.25, 0.0], [0.5, 0.5], [40, 0],
    ...                   ["ok", "no_hits"])
    ...     run = read_offsets_run(Path(d) / "o.csv", 5)
    >>> run.detector_id.tolist(), run.offset_ns.tolist()[0], run.status
    ([7, 8], 1.25, ['ok', 'no_hits'])
    """
    from eascal.io.csvfiles import OFFSETS_COLUMNS, CsvReader, parse_finite, parse_int

    ids, offsets, sigmas, status = [], [], [], []
    with CsvReader(Path(path), OFFSETS_COLUMNS, ",".join(OFFSETS_COLUMNS)) as reader:
        for row, cells in reader.rows():
            cell = {name: cells[reader.columns[name]] for name in OFFSETS_COLUMNS}
            ids.append(parse_int(cell["detector_id"], file=path, column="detector_id", row=row))
            ok = cell["status"] == "ok"
            offsets.append(parse_finite(cell["offset_ns"], file=path, column="offset_ns", row=row)
                           if ok and cell["offset_ns"] else np.nan)
            sigmas.append(parse_finite(cell["sigma_ns"], file=path, column="sigma_ns", row=row)
                          if ok and cell["sigma_ns"] else np.nan)
            status.append(cell["status"] or "unknown")
    if not ids:
        raise InputError("no data rows after the header", file=path)
    return Run(str(path), int(start_ns), int(start_ns), np.array(ids, dtype=np.int64),
               np.array(offsets), np.array(sigmas), status)


@dataclass(frozen=True, eq=False)
class History:
    """Runs in time order on one gauge, and the jumps between them.

    Attributes
    ----------
    runs : list of Run
        Sorted by start.
    detector_id : ndarray of int64
        Every detector of any run, sorted.
    offsets_ns, sigma_ns : ndarray, shape (n_runs, n_detectors)
        Each run shifted to the gauge of the one before it; NaN where a run
        has no offset for the detector.
    status : ndarray of str, shape (n_runs, n_detectors)
        The run's status, ``absent`` where the run does not list the detector.
    jumps : list of dict
        run (the later one), detector_id, delta_ns, sigma_ns, significance,
        at_split (a split point lies between the two runs).
    split_at_ns : tuple of int
    jump_sigma : float
    """

    runs: list
    detector_id: np.ndarray
    offsets_ns: np.ndarray
    sigma_ns: np.ndarray
    status: np.ndarray
    jumps: list
    split_at_ns: tuple
    jump_sigma: float

    def deviations_ns(self) -> np.ndarray:
        """Offsets minus each detector's mean over the runs (NaN kept).

        >>> h = History([], np.array([1]), np.array([[1.0], [3.0]]), np.ones((2, 1)),
        ...             np.array([["ok"], ["ok"]]), [], (), 5.0)
        >>> h.deviations_ns().ravel().tolist()
        [-1.0, 1.0]
        """
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a detector never calibrated
            return self.offsets_ns - np.nanmean(self.offsets_ns, axis=0)

    def table_rows(self):
        """Rows of the history CSV."""
        for k, run in enumerate(self.runs):
            for j, det in enumerate(self.detector_id):
                yield {"run": k, "source": run.source, "start_utc": format_time_ns(run.start_ns),
                       "stop_utc": format_time_ns(run.stop_ns), "start_ns": run.start_ns,
                       "stop_ns": run.stop_ns, "detector_id": int(det),
                       "offset_ns": float(self.offsets_ns[k, j]),
                       "sigma_ns": float(self.sigma_ns[k, j]), "status": str(self.status[k, j])}

    def jump_rows(self):
        """Rows of the jumps CSV."""
        for jump in self.jumps:
            run = self.runs[jump["run"]]
            yield {**jump, "source": run.source, "start_utc": format_time_ns(run.start_ns)}


def _on_common_grid(runs, ids):
    n, nd = len(runs), ids.size
    offsets, sigma = np.full((n, nd), np.nan), np.full((n, nd), np.nan)
    status = np.full((n, nd), ABSENT, dtype=object)
    for k, run in enumerate(runs):
        cols = np.searchsorted(ids, run.detector_id)
        offsets[k, cols], sigma[k, cols] = run.offset_ns, run.sigma_ns
        status[k, cols] = run.status
    return offsets, sigma, status.astype(str)


def _residual_errors_on_grid(runs, ids):
    """The detectors' positions (2, n) and σ_res (n_runs, n) on the common
    grid ``ids``; (None, None) when no run gives both. NaN σ_res where a run
    gives none (an offsets CSV) and for detectors no run places, so that the
    plane-removed test leaves them out (find_jumps fits only σ_res > 0)."""
    placed = [r for r in runs if r.xy is not None and r.sigma_residual_ns is not None]
    if not placed:
        return None, None
    xy = np.full((2, ids.size), np.nan)
    for run in reversed(placed):  # the first run giving a position wins
        xy[:, np.searchsorted(ids, run.detector_id)] = run.xy
    sigma_res = np.full((len(runs), ids.size), np.nan)
    for k, run in enumerate(runs):
        if run.xy is not None and run.sigma_residual_ns is not None:
            sigma_res[k, np.searchsorted(ids, run.detector_id)] = run.sigma_residual_ns
    sigma_res[:, ~np.all(np.isfinite(xy), axis=0)] = np.nan
    return np.nan_to_num(xy), sigma_res


def combine_runs(runs, *, jump_sigma: float = 5.0, split_at_ns=(),
                 reference_detector: int | None = None) -> History:
    """Sort the runs, put them on one gauge and find the jumps between
    consecutive runs.

    Parameters
    ----------
    runs : sequence of Run
        At least two; not in time order, they are sorted (with a warning).
    jump_sigma : float
        A change larger than this many combined errors of the two runs is a jump.
    split_at_ns : sequence of int
        Hardware changes: a jump between runs on either side is flagged ``at_split``.
    reference_detector : int, optional
        Gauge every run on this detector (offset 0) instead of the mean
        change over the common detectors; it must be calibrated in every run.
        A run calibrated on another gauge adds the reference's error to every
        offset's (in quadrature).

    Raises
    ------
    InputError
        Fewer than two runs; two consecutive runs sharing fewer than two
        calibrated detectors (another array?); a reference detector missing
        from a run.

    Examples
    --------
    Detector 3 moves by 1 ns between the second and the third run (errors
    0.1 ns); the third run's gauge differs by 7 ns:

    >>> def run(day, offsets):
    ...     return Run(f"day{day}.json", day * 86400 * 10**9, day * 86400 * 10**9,
    ...                np.arange(4), np.array(offsets), np.full(4, 0.1), ["ok"] * 4)
    >>> history = combine_runs([run(1, [0, 0, 0, 0]), run(2, [0, 0, 0, 0]),
    ...                         run(3, [7, 7, 7, 8])], split_at_ns=[2 * 86400 * 10**9 + 1])
    >>> [(j["run"], j["detector_id"], round(j["delta_ns"], 3), j["at_split"])
    ...  for j in history.jumps]
    [(2, 3, 0.75, True)]
    >>> history.offsets_ns[2].tolist()
    [-0.25, -0.25, -0.25, 0.75]
    """
    runs = list(runs)
    if len(runs) < 2:
        raise InputError(f"a history needs at least 2 runs, got {len(runs)}")
    order = sorted(range(len(runs)), key=lambda k: (runs[k].start_ns, k))
    if order != list(range(len(runs))):
        warnings.warn("the runs were not in time order: sorted by their start", stacklevel=2)
        runs = [runs[k] for k in order]
    ids = np.unique(np.concatenate([r.detector_id for r in runs]))
    offsets, sigma, status = _on_common_grid(runs, ids)
    regauge = reference_detector is None
    if not regauge:
        col = np.searchsorted(ids, reference_detector)
        if col >= ids.size or ids[col] != reference_detector:
            raise InputError(f"reference detector {reference_detector} is in none of the runs")
        for k, run in enumerate(runs):
            if not np.isfinite(offsets[k, col]):
                raise InputError(f"reference detector {reference_detector} is not calibrated "
                                 "in this run", file=run.source)
        offsets = offsets - offsets[:, col:col + 1]
        for k, run in enumerate(runs):
            if run.reference_detector != reference_detector:
                # Re-gauged here, not calibrated so: the reference's own error
                # enters every offset (its correlations neglected: conservative
                # for the CP term, a plane shared by neighbours).
                sigma[k] = np.hypot(sigma[k], sigma[k, col])
        sigma[:, col] = 0.0  # by definition: never a jump
    for k in range(1, len(runs)):
        both = np.isfinite(offsets[k - 1]) & np.isfinite(offsets[k])
        if both.sum() < 2:
            raise InputError(f"shares {count(both.sum())} calibrated detector(s) with "
                             f"{runs[k - 1].source} (another array?): the runs cannot be put on "
                             "one gauge", file=runs[k].source)
        if regauge:
            # The gauge of the run before: zero mean change over the detectors both calibrated.
            offsets[k] -= np.mean(offsets[k, both] - offsets[k - 1, both])
    edges = np.arange(len(runs) + 1)  # consecutive runs only: the split test is done below
    xy, sigma_res = _residual_errors_on_grid(runs, ids)
    jumps = find_jumps(offsets, sigma, ids, edges, (), jump_sigma, regauge=regauge, xy=xy,
                       sigma_residual=sigma_res)
    splits = sorted(int(t) for t in split_at_ns)
    for jump in jumps:
        k = jump.pop("window")
        jump["run"] = k
        jump["at_split"] = any(runs[k - 1].stop_ns < t <= runs[k].start_ns for t in splits)
    jumps = [{c: j[c] for c in ("run", "detector_id", "delta_ns", "sigma_ns", "significance",
                                "at_split")} for j in jumps]
    return History(runs, ids, offsets, sigma, status, jumps, tuple(splits), float(jump_sigma))


def _cell(value) -> str:
    if isinstance(value, float):
        return repr(value) if np.isfinite(value) else ""
    return str(value)


def _write_csv(path, columns, rows) -> None:
    import csv

    from eascal.io import atomic_output

    with atomic_output(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f)
            writer.writerow(columns)
            for row in rows:
                writer.writerow([_cell(row[c]) for c in columns])


def write_history(path, history: History) -> None:
    """The history CSV (:data:`HISTORY_COLUMNS`), written atomically; offset
    and σ empty where a run has none.

    >>> import tempfile
    >>> def run(day, offsets):
    ...     return Run(f"d{day}.json", day * 86400 * 10**9, day * 86400 * 10**9 + 5,
    ...                np.arange(2), np.array(offsets), np.full(2, 0.1), ["ok"] * 2)
    >>> history = combine_runs([run(1, [0.0, 0.0]), run(2, [1.0, 1.0])])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_history(Path(d) / "h.csv", history)
    ...     lines = (Path(d) / "h.csv").read_text().splitlines()
    >>> lines[0]
    'run,source,start_utc,stop_utc,start_ns,stop_ns,detector_id,offset_ns,sigma_ns,status'
    >>> lines[3].split(",")[:3], lines[3].split(",")[-3:]
    (['1', 'd2.json', '1970-01-03T00:00:00Z'], ['0.0', '0.1', 'ok'])
    """
    _write_csv(path, HISTORY_COLUMNS, history.table_rows())


def write_jumps(path, history: History) -> None:
    """The jumps CSV (:data:`JUMP_COLUMNS`), written atomically (a header
    only when there is none).

    >>> import tempfile
    >>> history = History([], np.array([1]), np.zeros((2, 1)), np.zeros((2, 1)),
    ...                   np.array([["ok"], ["ok"]]), [], (), 5.0)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_jumps(Path(d) / "j.csv", history)
    ...     print((Path(d) / "j.csv").read_text(), end="")
    run,source,start_utc,detector_id,delta_ns,sigma_ns,significance,at_split
    """
    _write_csv(path, JUMP_COLUMNS, history.jump_rows())
