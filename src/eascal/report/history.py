"""The history page: offsets of many runs against time, one self-contained HTML file.

:func:`render_history_page` draws a :class:`eascal.calib.history.History`
in the report's style (:mod:`eascal.report.html`: the same style sheet,
Content-Security-Policy and embedded PNGs, no scripts): each detector's
offsets as deviations from its mean over the runs, so that changes of a
fraction of a nanosecond show beside their errors; a detector × run heat map
of the same deviations, readable at thousands of detectors; the split points
as vertical lines; and the table of the jumps.
"""

from __future__ import annotations

import numpy as np

from eascal import __version__
from eascal.report.figure_output import figure_html, report_style
from eascal.report.formatting import escape, time_unit
from eascal.report.html import _CSP, _records_table, _section, _style_sheet
from eascal.report.plotting import deviation_heat_map, figure

__all__ = ["render_history_page", "write_history_page"]

_N_LINES = 12  # detectors drawn as lines with their errors: the largest jumps first


def _times(history):
    start = np.array([r.start_ns for r in history.runs], dtype=np.float64)
    stop = np.array([r.stop_ns for r in history.runs], dtype=np.float64)
    t0 = start.min()
    unit, scale = time_unit(max(stop.max() - t0, 1.0))
    return 0.5 * (start + stop - 2 * t0) / scale, t0, unit, scale


def _lines_figure(history) -> str:
    t, t0, unit, scale = _times(history)
    dev = history.deviations_ns()
    ranked = list(dict.fromkeys(j["detector_id"] for j in
                                sorted(history.jumps, key=lambda j: -j["significance"])))
    ids = history.detector_id.tolist()
    shown = [ids.index(d) for d in ranked][:_N_LINES]
    fig, (ax,) = figure(1, width=11.2, height=4.6)
    for j in range(len(ids)):
        if j not in shown:
            ax.plot(t, dev[:, j], color="0.65", lw=0.7, alpha=0.5, zorder=1)
    for rank, j in enumerate(shown):
        ax.errorbar(t, dev[:, j], yerr=np.nan_to_num(history.sigma_ns[:, j]), color=f"C{rank % 10}",
                    lw=1.4, marker="o", ms=3, capsize=2, label=f"detector {ids[j]}", zorder=3)
    for split in history.split_at_ns:
        ax.axvline((split - t0) / scale, color="k", ls="--", lw=0.9)
    ax.set_xlabel(f"time since the start of the first run ({unit})")
    ax.set_ylabel("offset − its mean over the runs (ns)")
    ax.set_title("offsets against time")
    if shown:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), title="largest jumps",
                  frameon=False)
    caption = (f"Each detector's offset in each of the {len(t)} runs minus its mean over the runs "
               "(grey); " + (f"the {len(shown)} detector(s) with the most significant jumps in "
                             "colour, with their 1 σ errors." if shown else "no jump was found.")
               + (" Dashed: the split points (hardware changes)." if history.split_at_ns else ""))
    return figure_html(fig, "history_offsets", "offset deviations against time", caption)


def _heat_map(history) -> str:
    dev = history.deviations_ns()
    n_det = dev.shape[1]
    fig, (ax,) = figure(1, width=11.2, height=min(2.5 + 0.04 * n_det, 9.0))
    ids = history.detector_id.tolist()
    scale = deviation_heat_map(fig, ax, dev, [(j["run"], ids.index(j["detector_id"]))
                                              for j in history.jumps],
                               column_label="run (in time order)",
                               unit_label="offset − its mean (ns)")
    ax.set_title("offset deviations, detector × run")
    caption = ("The offset of every detector (rows, by id) in every run (columns) minus its mean "
               f"over the runs, clipped at ±{scale:.3g} ns (the 99th percentile); ▶ marks a jump "
               "between a run and the one before; white: no offset.")
    return figure_html(fig, "history_heatmap", "detector by run heat map of the offset deviations",
                       caption)


def _runs_table(history) -> str:
    from eascal.calib.windows import format_time_ns

    ok = np.isfinite(history.offsets_ns)
    return _records_table([{"run": k, "source": r.source, "start (UTC)": format_time_ns(r.start_ns),
                            "stop (UTC)": format_time_ns(r.stop_ns),
                            "calibrated detectors": int(ok[k].sum())}
                           for k, r in enumerate(history.runs)])


def _jumps_table(history) -> str:
    if not history.jumps:
        return f"<p>No change between consecutive runs above {history.jump_sigma:g} σ.</p>"
    rows = [{"run": j["run"], "start (UTC)": j["start_utc"], "detector": j["detector_id"],
             "change (ns)": f"{j['delta_ns']:+.3f} ± {j['sigma_ns']:.3f}",
             "significance (σ)": f"{j['significance']:.1f}",
             "at a split": "yes" if j["at_split"] else "no"} for j in history.jump_rows()]
    return _records_table(rows)


def render_history_page(history) -> str:
    """The history page of ``history``, as one self-contained HTML page.

    Examples
    --------
    >>> from eascal.calib.history import Run, combine_runs
    >>> def run(day, offsets):
    ...     return Run(f"day{day}.json", day * 86400 * 10**9, day * 86400 * 10**9 + 3600 * 10**9,
    ...                np.arange(4), np.array(offsets), np.full(4, 0.1), ["ok"] * 4)
    >>> history = combine_runs([run(1, [0, 0, 0, 0]), run(2, [0, 0, 0, 0]), run(3, [7, 7, 7, 8])])
    >>> page = render_history_page(history)
    >>> page.startswith("<!DOCTYPE html>"), page.count("<img "), "<script" in page
    (True, 2, False)
    """
    with report_style():
        figures = _lines_figure(history) + _heat_map(history)
    sections = [
        _section("history", "Offsets against time", figures),
        _section("jumps", f"Jumps above {history.jump_sigma:g} σ", _jumps_table(history)),
        _section("runs", "Runs", _runs_table(history)),
    ]
    gauge = ("Each run is put on the gauge of the one before: the mean change over the detectors "
             "calibrated in both is zero (or the reference detector is 0 in every run).")
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f'<meta name="generator" content="eascal {escape(__version__)}">\n'
        f"<title>eascal history — {len(history.runs)} runs</title>\n"
        f"<style>\n{_style_sheet()}</style>\n</head>\n<body>\n"
        f'<header><div class="wrap"><h1>Time-offset history</h1><p class="meta">'
        f"{len(history.runs)} runs · {history.detector_id.size} detectors · {escape(gauge)}</p>"
        '<nav><a href="#history">History</a><a href="#jumps">Jumps</a><a href="#runs">Runs</a>'
        "</nav></div></header>\n<main>\n" + "\n".join(sections)
        + f"\n</main>\n<footer>Rendered by eascal {escape(__version__)}.</footer>\n</body>\n</html>\n")


def write_history_page(history, path) -> None:
    """Render the history page and write it to ``path``, atomically.

    >>> import pathlib, tempfile
    >>> from eascal.calib.history import Run, combine_runs
    >>> runs = [Run(f"d{k}.json", k, k, np.arange(3), np.zeros(3), np.full(3, 0.1), ["ok"] * 3)
    ...         for k in range(2)]
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     write_history_page(combine_runs(runs), pathlib.Path(tmp) / "h.html")
    ...     print(sorted(p.name for p in pathlib.Path(tmp).iterdir()))
    ['h.html']
    """
    from eascal.io import atomic_output

    with atomic_output(path) as temp:
        temp.write_text(render_history_page(history), encoding="utf-8")
