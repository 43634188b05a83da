"""The figures of the time windows: deviations from the whole-data offsets.

- :func:`window_deviations`: each window's offset minus the all-data offset
  of the same detector, re-gauged to zero mean in each window.
- :func:`windows_heat_map`: those deviations as a detector × window heat map
  with the jumps marked, readable at thousands of detectors (rows of
  :func:`largest_of_groups` beyond :data:`MAX_ROWS`).
- :func:`windows_lines`: the deviations with their errors against time for
  the few detectors with the largest jumps.
- :func:`windows_figure`: both, as the page shows them.

A jump of 1 ns on offsets spread over ±8 ns is lost in a plot of absolute
offsets; against the detector's own all-data offset it is the only colour in
its row.
"""

from __future__ import annotations

import numpy as np

from eascal.report.figure_output import figure_html
from eascal.report.formatting import escape, is_finite, mpl_text, time_unit, utc_text
from eascal.report.plotting import deviation_heat_map, figure
from eascal.report.schema import Detectors, float_array
from eascal.textformat import count

__all__ = ["MAX_ROWS", "N_LINES", "largest_of_groups", "window_deviations", "windows_figure", "windows_heat_map", "windows_lines"]

#: Detectors drawn as lines against time: the largest jumps first.
N_LINES = 6

#: Rows of the heat map at most: about the pixel rows the page gives it.
MAX_ROWS = 600


def _matrix(windows: dict, key: str, n: int) -> np.ndarray:
    rows = windows[key]
    return np.array([float_array(r, f"windows.{key}") for r in rows]).reshape(len(rows), n)


def window_deviations(windows: dict, det: Detectors) -> np.ndarray:
    """(window − all-data offset) of each detector in each window, ns.

    Each window's offsets and the all-data offsets are both gauged to zero
    mean, but over different detectors when some lack an offset in a window;
    the deviations of each window are therefore re-gauged to zero mean over
    the detectors that have both, so that no common shift (unobservable)
    colours a whole window.

    Parameters
    ----------
    windows : dict
        The ``windows`` section of a checked summary.
    det : Detectors
        Its detectors (the columns of ``offsets_ns``).

    Returns
    -------
    ndarray, shape (n_windows, n_detectors)
        NaN where either offset is missing.

    Examples
    --------
    >>> det = Detectors({"detectors": {"detector_id": [1, 2, 3], "x": [0, 10, 0],
    ...                                "y": [0, 0, 10], "offset_ns": [-1.0, 0.0, 1.0]}})
    >>> window_deviations({"start_ns": [0, 1], "offsets_ns": [[-1.0, 0.0, 1.0],
    ...                                                       [-2.0, 1.0, 1.0]]}, det).tolist()
    [[0.0, 0.0, 0.0], [-1.0, 1.0, 0.0]]
    """
    dev = _matrix(windows, "offsets_ns", det.n) - np.where(det.excluded, np.nan, det.offset)
    with np.errstate(invalid="ignore"):
        shared = np.isfinite(dev)
        mean = np.where(shared.any(axis=1), np.nansum(dev, axis=1) / np.maximum(shared.sum(axis=1), 1), 0.0)
    return dev - mean[:, None]


def _order(det: Detectors) -> np.ndarray:
    """The rows of the heat map: detectors by id (by row when the ids are not numbers)."""
    return np.argsort(det.position, kind="stable")


def _jump_cells(windows: dict, det: Detectors, order: np.ndarray, group: int) -> list:
    row_of = {det.ids[j]: r // group for r, j in enumerate(order)}
    return [(j["window"], row_of[j["detector_id"]]) for j in windows.get("jumps") or []
            if j["detector_id"] in row_of and isinstance(j["window"], int)]


def largest_of_groups(deviations: np.ndarray, group: int) -> np.ndarray:
    """Of each ``group`` consecutive detectors (columns), the deviation of
    largest magnitude, with its sign; NaN where all of them are NaN.

    More detectors than pixel rows would otherwise be drawn by picking one
    row in ``group``, and a jump could fall between the rows picked.

    >>> dev = np.array([[0.1, -0.5, 0.2, np.nan, np.nan]])
    >>> largest_of_groups(dev, 2).tolist()
    [[-0.5, 0.2, nan]]
    """
    n_windows, n = deviations.shape
    groups = -(-n // group)
    padded = np.full((n_windows, groups * group), np.nan)
    padded[:, :n] = deviations
    padded = padded.reshape(n_windows, groups, group)
    magnitude = np.where(np.isfinite(padded), np.abs(padded), -1.0)
    pick = np.argmax(magnitude, axis=2)
    return np.take_along_axis(padded, pick[..., None], axis=2)[..., 0]


def windows_heat_map(windows: dict, det: Detectors) -> str:
    """The deviations of :func:`window_deviations` as a detector × window heat map.

    Returns
    -------
    str
        An HTML ``<figure>`` (file name ``windows_deviation_heatmap``).

    Examples
    --------
    >>> det = Detectors({"detectors": {"detector_id": [1, 2], "x": [0, 10], "y": [0, 0],
    ...                                "offset_ns": [-0.5, 0.5]}})
    >>> windows = {"start_ns": [0, 3_600_000_000_000], "offsets_ns": [[-0.5, 0.5], [-1.5, 1.5]],
    ...            "jumps": [{"detector_id": 2, "window": 1, "delta_ns": 1.0}]}
    >>> "▶ marks the 1 jump(s)" in windows_heat_map(windows, det)
    True
    """
    order = _order(det)
    group = -(-det.n // MAX_ROWS)
    dev = window_deviations(windows, det)
    in_sigma = windows.get("sigma_ns") is not None
    if in_sigma:
        # In σ the noise of every detector looks alike (|z| ≲ 3) whatever its
        # hits, and a jump beyond the threshold saturates the colour.
        with np.errstate(invalid="ignore", divide="ignore"):
            dev = dev / _matrix(windows, "sigma_ns", det.n)
        dev[~np.isfinite(dev)] = np.nan
    dev = largest_of_groups(dev[:, order], group)
    fig, (ax,) = figure(1, width=11.2, height=min(2.5 + 0.04 * det.n, 9.0))
    cells = _jump_cells(windows, det, order, group)
    threshold = windows.get("jump_sigma")
    scale = max(float(threshold), 5.0) if in_sigma and is_finite(threshold) else 5.0 if in_sigma else None
    scale = deviation_heat_map(
        fig, ax, dev, cells, column_label="window (in time order)", scale=scale,
        unit_label="(window − all-data offset) / σ" if in_sigma else "window − all-data offset (ns)")
    ids = [det.ids[j] for j in order]
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(nbins=8, integer=True))
    ax.yaxis.set_major_formatter(FuncFormatter(
        lambda v, _: mpl_text(ids[int(round(v)) * group]) if 0 <= round(v) * group < len(ids) else ""))
    ax.set_ylabel("detector id" if det.position_label == "detector id" else "detector")
    ax.set_title("offsets per time window, as deviations from the all-data offsets")
    clip = (f"in units of the window's σ, clipped at ±{scale:.3g} σ" if in_sigma else
            f"in ns, clipped at ±{scale:.3g} ns (the 99th percentile of |deviation|)")
    caption = (f"Each detector's offset in each of the {dev.shape[0]} windows (columns) minus its "
               f"offset from all the data, rows sorted by detector id, {clip}; white: no offset. "
               f"▶ marks the {len(cells)} jump(s) found, at the start of the window after the jump. "
               "The deviations of each window are re-gauged to zero mean.")
    if group > 1:
        caption += (f" With {count(det.n)} detectors each row is a group of {group} consecutive ones "
                    "and shows the deviation of largest magnitude among them, so that no jump "
                    "falls between the rows drawn.")
    return figure_html(fig, "windows_deviation_heatmap",
                       "detector by window heat map of the offset deviations", caption)


def _ranking(windows: dict, det: Detectors, dev: np.ndarray, sigma) -> tuple[list, bool]:
    """Rows of the detectors to draw as lines, and whether they are the jumps'."""
    best: dict = {}
    for jump in windows.get("jumps") or []:
        score = jump.get("significance")
        score = abs(score) if is_finite(score) else abs(jump["delta_ns"]) if is_finite(jump["delta_ns"]) else 0.0
        if jump["detector_id"] in det.ids:
            j = det.ids.index(jump["detector_id"])
            best[j] = max(best.get(j, 0.0), score)
    if best:
        return sorted(best, key=lambda j: -best[j])[:N_LINES], True
    # No jump: the detectors that deviate most, in σ where the errors are known.
    with np.errstate(invalid="ignore", divide="ignore"):
        score = np.abs(dev / sigma) if sigma is not None else np.abs(dev)
    score = np.nanmax(np.where(np.isfinite(score), score, -np.inf), axis=0)
    ranked = [int(j) for j in np.argsort(-score, kind="stable") if np.isfinite(score[j])]
    return ranked[:N_LINES], False


def windows_lines(windows: dict, det: Detectors) -> str:
    """The deviations against time, with their errors, for a handful of detectors:
    those with the largest jumps, or without jumps those that deviate most.

    Returns
    -------
    str
        An HTML ``<figure>`` (file name ``windows_largest_jumps``).

    Examples
    --------
    >>> det = Detectors({"detectors": {"detector_id": [1, 2], "x": [0, 10], "y": [0, 0],
    ...                                "offset_ns": [-0.5, 0.5]}})
    >>> windows = {"start_ns": [0, 3_600_000_000_000], "offsets_ns": [[-0.5, 0.5], [-1.5, 1.5]],
    ...            "jumps": [{"detector_id": 2, "window": 1, "delta_ns": 1.0}]}
    >>> "the 1 detector(s) with the most significant jumps" in windows_lines(windows, det)
    True
    """
    start = float_array(windows["start_ns"], "start_ns")
    stop = float_array(windows["stop_ns"], "stop_ns") if "stop_ns" in windows else start
    t0 = float(np.nanmin(start))
    unit, scale = time_unit(float(np.nanmax(stop) - t0))
    t = (0.5 * (start + stop) - t0) / scale
    dev = window_deviations(windows, det)
    sigma = _matrix(windows, "sigma_ns", det.n) if windows.get("sigma_ns") is not None else None
    shown, are_jumps = _ranking(windows, det, dev, sigma)
    jumps_at: dict = {}
    for jump in windows.get("jumps") or []:
        jumps_at.setdefault(jump["detector_id"], []).append(jump["window"])
    fig, (ax,) = figure(1, width=11.2, height=3.8)
    for rank, j in enumerate(shown):
        colour = f"C{rank % 10}"
        yerr = None if sigma is None else np.nan_to_num(sigma[:, j])
        ax.errorbar(t, dev[:, j], yerr=yerr, color=colour, lw=1.4, marker="o", ms=3, capsize=2,
                    label=f"detector {mpl_text(det.ids[j])}")
        for k in jumps_at.get(det.ids[j], []):
            if isinstance(k, int) and 0 <= k < len(t):
                ax.plot(t[k], dev[k, j], marker="v", ms=9, color=colour, mec="k", mew=0.6, zorder=4)
    ax.axhline(0.0, color="0.4", lw=0.8)
    ax.set_xlabel(f"time since the start of the first window ({unit})")
    ax.set_ylabel("window − all-data offset (ns)")
    ax.set_title("largest jumps" if are_jumps else "largest deviations (no jump was found)")
    if shown:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    first = utc_text(t0)
    which = (f"the {len(shown)} detector(s) with the most significant jumps, ▼ at the window where "
             "the jump was found" if are_jumps else
             f"no jump was found: the {len(shown)} detector(s) that deviate most from their "
             "all-data offsets" + (" in units of their σ" if sigma is not None else ""))
    caption = (f"The deviations of the heat map against time (window centres) for {which}; error "
               "bars: the window's 1 σ statistical error."
               + (f" The first window starts at {escape(first)}." if first else ""))
    return figure_html(fig, "windows_largest_jumps", "offset deviations against time", caption)


def windows_figure(windows: dict, det: Detectors) -> str:
    """The heat map of all detectors and the lines of a handful (HTML).

    Examples
    --------
    >>> det = Detectors({"detectors": {"detector_id": [1, 2], "x": [0, 10], "y": [0, 0],
    ...                                "offset_ns": [-0.5, 0.5]}})
    >>> windows = {"start_ns": [0, 3_600_000_000_000], "offsets_ns": [[-0.5, 0.5], [-1.5, 1.5]]}
    >>> windows_figure(windows, det).count("<img ")
    2
    """
    return windows_heat_map(windows, det) + windows_lines(windows, det)
