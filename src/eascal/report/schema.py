"""The summary JSON as the report reads it: what it must hold, and its detectors.

- :func:`load_summary`: read a summary file and check it.
- :func:`check_summary`: check a summary dict (the API's, with numpy arrays,
  or the parsed JSON); raises :class:`~eascal.errors.InputError` with a one-line
  message that names the key at fault.
- :class:`Detectors`: the detector columns of a checked summary as arrays,
  with the detectors the page marks as excluded.

The checks are those the page needs to render: the keys of
:data:`REQUIRED_KEYS`, detector columns of one length, and the optional
sections (``azimuth_histograms``, ``truth``, ``windows``, ``health``,
``selection``) well formed when present.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from eascal.errors import InputError
from eascal.io import json_ready

__all__ = ["REQUIRED_KEYS", "Detectors", "check_summary", "failed_windows", "float_array",
           "load_summary"]

#: Keys every summary of :meth:`eascal.calib.CalibrationResult.summary` has.
REQUIRED_KEYS = ("characteristic_plane", "premodulation", "passes", "converged",
                 "harmonics_before", "harmonics_after", "statistical_floor_ns",
                 "event_counts", "detector_counts", "config", "detectors")

_DETECTOR_COLUMNS = ("detector_id", "x", "y", "offset_ns")
_CP_KEYS = ("a", "b", "theta0_rad", "phi0_rad")
_HARMONIC_KEYS = ("order", "amplitude", "phase")


class _Bad(ValueError):
    """A malformed summary, with the key path of the problem."""


def _require(mapping, key, where):
    if not isinstance(mapping, dict):
        raise _Bad(f"'{where}' is not an object")
    if key not in mapping:
        raise _Bad(f"missing key '{where + '.' if where else ''}{key}'")
    return mapping[key]


def float_array(values, where: str) -> np.ndarray:
    """A list of numbers of the summary (JSON null for NaN) as a float array.

    Parameters
    ----------
    values : sequence
    where : str
        The key path, named in the error.

    Returns
    -------
    ndarray of float64

    Raises
    ------
    ValueError
        When a value is not a number (:func:`check_summary` turns it into an
        :class:`~eascal.errors.InputError`).

    Examples
    --------
    >>> float_array([1, None, 2.5], "detectors.x")
    array([1. , nan, 2.5])
    """
    try:
        return np.array([np.nan if v is None else v for v in values], dtype=np.float64)
    except (TypeError, ValueError):
        raise _Bad(f"'{where}' must be a list of numbers") from None


def _check(summary) -> None:
    if not isinstance(summary, dict):
        raise _Bad("the top level is not an object")
    for key in REQUIRED_KEYS:
        _require(summary, key, "")
    for key in ("characteristic_plane", "event_counts", "detector_counts", "config"):
        if not isinstance(summary[key], dict):
            raise _Bad(f"'{key}' is not an object")
    for key in _CP_KEYS:
        _require(summary["characteristic_plane"], key, "characteristic_plane")
    detectors = summary["detectors"]
    n = None
    for key in _DETECTOR_COLUMNS:
        column = _require(detectors, key, "detectors")
        if not isinstance(column, list):
            raise _Bad(f"'detectors.{key}' is not a list")
        n = len(column) if n is None else n
    for key, column in detectors.items():
        if not isinstance(column, list) or len(column) != n:
            raise _Bad(f"'detectors.{key}' must be a list of {n} values, one per detector")
    for key in ("detector_id", "x", "y"):
        if any(v is None for v in detectors[key]):
            raise _Bad(f"'detectors.{key}' has a null")
    for key in ("x", "y", "z", "offset_ns", "sigma_ns", "sigma_cp_ns", "sigma_residual_ns",
                "n_hits", "residual_rms_ns"):
        if key in detectors:
            float_array(detectors[key], f"detectors.{key}")
    for stage in ("harmonics_before", "harmonics_after", "harmonics_after_cp_step"):
        harmonics = summary.get(stage)
        if harmonics is None and stage == "harmonics_after_cp_step":
            continue
        if not isinstance(harmonics, list):
            raise _Bad(f"'{stage}' is not a list")
        for h in harmonics:
            for key in _HARMONIC_KEYS:
                _require(h, key, stage)
    hist = summary.get("azimuth_histograms")
    if hist is not None:
        edges = float_array(_require(hist, "edges_rad", "azimuth_histograms"),
                            "azimuth_histograms.edges_rad")
        for key in ("before", "after"):
            counts = _require(hist, key, "azimuth_histograms")
            if len(counts) != edges.size - 1:
                raise _Bad(f"'azimuth_histograms.{key}' needs {edges.size - 1} counts, "
                           "one per bin of edges_rad")
            float_array(counts, f"azimuth_histograms.{key}")
    truth = summary.get("truth")
    if truth is not None:
        space = _require(truth, "space_angle_deg", "truth")
        edges = float_array(_require(space, "edges", "truth.space_angle_deg"),
                            "truth.space_angle_deg.edges")
        for key in ("before", "after"):
            counts = _require(space, key, "truth.space_angle_deg")
            if len(counts) != edges.size - 1:
                raise _Bad(f"'truth.space_angle_deg.{key}' needs {edges.size - 1} counts")
            float_array(counts, f"truth.space_angle_deg.{key}")
        true_offsets = truth.get("true_offsets_ns")
        if true_offsets is not None:
            if not isinstance(true_offsets, list) or len(true_offsets) != n:
                raise _Bad(f"'truth.true_offsets_ns' must be a list of {n} values, one per detector")
            float_array(true_offsets, "truth.true_offsets_ns")
        plane = truth.get("characteristic_plane")
        if plane is not None:
            for key in _CP_KEYS:
                _require(plane, key, "truth.characteristic_plane")
    windows = summary.get("windows")
    if windows is not None:
        _check_windows(windows, n)
    profile = summary.get("front_profile")
    if profile is not None:
        nodes = float_array(_require(profile, "nodes_m", "front_profile"), "front_profile.nodes_m")
        for b, band in enumerate(_require(profile, "bands", "front_profile")):
            for key in ("delay_ns", "error_ns"):
                values = _require(band, key, f"front_profile.bands[{b}]")
                if len(values) != nodes.size:
                    raise _Bad(f"'front_profile.bands[{b}].{key}' needs {nodes.size} values")
    verdict = summary.get("verdict")
    if verdict is not None:
        _check_verdict(verdict)
    for key in ("health", "selection"):
        if key in summary and summary[key] is not None and not isinstance(summary[key], dict):
            raise _Bad(f"'{key}' is not an object")
    excluded = (summary.get("health") or {}).get("excluded")
    if excluded is not None and not (isinstance(excluded, list)
                                     and all(isinstance(e, dict) for e in excluded)):
        raise _Bad("'health.excluded' must be a list of objects")


def _check_verdict(verdict) -> None:
    """The ``verdict`` section (:func:`eascal.calib.verdict.verdict`)."""
    from eascal.calib.verdict import VERDICTS

    if _require(verdict, "status", "verdict") not in VERDICTS:
        raise _Bad(f"'verdict.status' must be one of {', '.join(VERDICTS)}")
    reasons = _require(verdict, "reasons", "verdict")
    if not isinstance(reasons, list):
        raise _Bad("'verdict.reasons' is not a list")
    for i, reason in enumerate(reasons):
        for key in ("check", "level", "value", "threshold", "message"):
            _require(reason, key, f"verdict.reasons[{i}]")
        if reason["level"] not in VERDICTS[1:]:
            raise _Bad(f"'verdict.reasons[{i}].level' must be warning or failed")


def _check_windows(windows, n: int) -> None:
    start = float_array(_require(windows, "start_ns", "windows"), "windows.start_ns")
    for key in ("stop_ns", "n_events"):
        if key in windows and len(windows[key]) != start.size:
            raise _Bad(f"'windows.{key}' needs {start.size} values, one per window")
    for key in ("offsets_ns", "sigma_ns"):
        rows = windows.get(key)
        if rows is None and key == "sigma_ns":
            continue
        rows = _require(windows, key, "windows")
        if (not isinstance(rows, list) or len(rows) != start.size
                or any(not isinstance(r, list) or len(r) != n for r in rows)):
            raise _Bad(f"'windows.{key}' must be {start.size} lists (one per window) "
                       f"of {n} values (one per detector)")
        for r in rows:
            float_array(r, f"windows.{key}")
    for jump in windows.get("jumps") or []:
        for key in ("detector_id", "window", "delta_ns"):
            _require(jump, key, "windows.jumps")
    failures = windows.get("failures")
    if failures is not None and not (isinstance(failures, dict) and all(
            _window_index(k) is not None and _window_index(k) < start.size for k in failures)):
        raise _Bad(f"'windows.failures' must map window indices (0 to {start.size - 1}) to reasons")


def _window_index(key) -> int | None:
    """A key of ``windows.failures`` as a window index: an int in the API's
    summary, its decimal text in the JSON; None for anything else."""
    if isinstance(key, int) and not isinstance(key, bool) and key >= 0:
        return key
    if isinstance(key, str) and key.isascii() and key.isdigit():
        return int(key)
    return None


def failed_windows(windows: dict) -> list[tuple[int, str]]:
    """The windows that could not be calibrated, in time order.

    Parameters
    ----------
    windows : dict
        The ``windows`` section of a checked summary; its ``failures`` map a
        window index to the reason (:meth:`eascal.calib.windows.WindowedCalibration.summary`).

    Returns
    -------
    list of (int, str)
        (window index, reason); empty when none failed or the section does
        not say.

    Examples
    --------
    >>> failed_windows({"start_ns": [0, 10, 20], "failures": {"2": "no events", "0": "too few"}})
    [(0, 'too few'), (2, 'no events')]
    """
    failures = windows.get("failures") or {}
    return sorted((_window_index(k), str(reason)) for k, reason in failures.items())


def check_summary(summary, file=None) -> None:
    """Raise :class:`~eascal.errors.InputError` unless ``summary`` is an eascal summary.

    Parameters
    ----------
    summary : object
        Normally the dict of :meth:`~eascal.calib.CalibrationResult.summary`
        or the parsed summary JSON.
    file : str or os.PathLike, optional
        Named in the message.

    Raises
    ------
    InputError
        When a key of :data:`REQUIRED_KEYS` is missing, the detector columns
        differ in length, or an optional section (``azimuth_histograms``,
        ``truth``, ``windows``, ``health``, ``selection``) is malformed. The
        message is one line that names the key.

    Examples
    --------
    >>> check_summary({"passes": 3}, file="s.json")
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: s.json: not an eascal summary: missing key 'characteristic_plane'
    """
    try:
        _check(json_ready(summary))
    except _Bad as bad:
        raise InputError(f"not an eascal summary: {bad}", file=file) from None


def load_summary(path) -> dict:
    """Read a summary JSON (``eascal calibrate --summary``) and check it.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    dict

    Raises
    ------
    InputError
        For a missing or unreadable file, text that is not JSON (the message
        gives the line and column), or JSON that is not an eascal summary
        (:func:`check_summary`).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = pathlib.Path(tmp) / "summary.json"
    ...     _ = path.write_text('{"passes": 3,')
    ...     load_summary(path)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: .../summary.json: is not valid JSON: Expecting property name enclosed in double quotes at line 1 column 14
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", file=path)
    if path.is_dir():
        raise InputError("is a directory, expected a summary JSON file", file=path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError("is not UTF-8 text, expected a summary JSON file", file=path) from None
    except OSError as err:
        raise InputError(f"cannot read: {err.strerror or err}", file=path) from None
    try:
        summary = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(f"is not valid JSON: {err.msg} at line {err.lineno} column {err.colno}",
                         file=path) from None
    check_summary(summary, file=path)
    return summary


class Detectors:
    """The detector columns of a checked summary as arrays.

    Parameters
    ----------
    summary : dict
        A summary that :func:`check_summary` accepts (only ``detectors`` and
        ``health.excluded`` are read).

    Attributes
    ----------
    ids : list
        The detector ids as the summary gives them.
    n : int
    x, y, offset, sigma, rms : ndarray
        Position (m), offset and its σ (ns), residual RMS (ns); NaN where
        the summary has none.
    true : ndarray or None
        The simulated true offsets in the gauge of the found ones (ns,
        ``truth.true_offsets_ns``); None without them.
    status : list of str
    excluded : ndarray of bool
        Not calibrated (status other than ``ok``, or no offset) or listed in
        ``health.excluded``: drawn as grey crosses and greyed in the table.
    position, position_label
        Where each detector goes on a horizontal axis: its id when the ids
        are numbers, else its row.

    Examples
    --------
    >>> det = Detectors({"detectors": {"detector_id": [1, 2], "x": [0, 10], "y": [0, 0],
    ...                                "offset_ns": [0.5, None]}})
    >>> det.n, det.excluded.tolist(), det.position_label
    (2, [False, True], 'detector id')
    """

    def __init__(self, summary: dict):
        d = summary["detectors"]
        self.ids = list(d["detector_id"])
        self.n = len(self.ids)
        nan = [None] * self.n
        self.x = float_array(d["x"], "x")
        self.y = float_array(d["y"], "y")
        self.offset = float_array(d["offset_ns"], "offset_ns")
        self.sigma = float_array(d.get("sigma_ns", nan), "sigma_ns")
        self.rms = float_array(d.get("residual_rms_ns", nan), "residual_rms_ns")
        true = (summary.get("truth") or {}).get("true_offsets_ns")
        self.true = None if true is None else float_array(true, "truth.true_offsets_ns")
        self.status = [str(s) for s in d.get("status", ["ok"] * self.n)]
        excluded = {e.get("detector_id") for e in ((summary.get("health") or {}).get("excluded") or [])
                    if isinstance(e, dict)}
        self.excluded = np.array([(s != "ok") or (i in excluded) or not np.isfinite(o)
                                  for i, s, o in zip(self.ids, self.status, self.offset)], dtype=bool)
        numeric = all(isinstance(i, (int, float)) and not isinstance(i, bool) for i in self.ids)
        self.position = np.asarray(self.ids, dtype=float) if numeric else np.arange(self.n, dtype=float)
        self.position_label = "detector id" if numeric else "detector (row of the table)"
