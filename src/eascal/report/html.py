"""The report page: its sections, cards and tables, rendered and written.

- :func:`render_report`: the HTML text of the report of a summary dict.
- :func:`write_report`: render it and write it atomically.

The page is built from sections (``<section id=…>``), one per part of the
summary; the optional ones are left out when the summary lacks them. The
figures come from :mod:`eascal.report.figures`, the numbers are formatted by
:mod:`eascal.report.formatting`, and the style sheet is the package file
``report/report.css``, put inline.
"""

from __future__ import annotations

import functools
import math
from datetime import datetime, timezone
from importlib import resources
from pathlib import Path

from eascal import __version__
from eascal.frame import cp_angle_errors
from eascal.io import json_ready
from eascal.report.figure_output import figure_files, report_style
from eascal.report.figures import (azimuth_figure, front_profile_figure, offset_errorbars,
                                   offset_maps, space_angle_figure)
from eascal.report.truth_figures import difference_histograms, found_vs_true_figure, plane_figure
from eascal.report.window_figures import windows_figure
from eascal.report.formatting import (escape, fixed, is_finite, number, probability, time_unit,
                                      utc_text, with_error)
from eascal.report.labels import check_title, label_html, value_html
from eascal.report.schema import Detectors, check_summary, failed_windows

__all__ = ["render_report", "write_report"]

# Nothing may be loaded from outside the page but the embedded images.
_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"


@functools.cache
def _style_sheet() -> str:
    return resources.files("eascal.report").joinpath("report.css").read_text(encoding="utf-8")


# ------------------------------------------------------------- tables
def _value_html(value, key=None) -> str:
    """Any JSON value as HTML: in the format of its key (:mod:`eascal.report.labels`)
    where that applies, nested objects as tables, lists of objects as tables
    with one row each, other lists joined."""
    formatted = value_html(key, value)
    if formatted is not None:
        return formatted
    if isinstance(value, dict):
        return _kv_table(value, nested=True) if value else '<span class="na">(empty)</span>'
    if isinstance(value, list):
        if value and all(isinstance(v, dict) for v in value):
            return _records_table(value)
        if not value:
            return '<span class="na">(none)</span>'
        shown = ", ".join(_value_html(v) for v in value[:20])
        more = f" … ({number(len(value))} values)" if len(value) > 20 else ""
        return shown + more
    if isinstance(value, str):
        return escape(value)
    return number(value)


def _kv_table(mapping: dict, nested: bool = False) -> str:
    rows = "".join(f"<tr><th scope=\"row\">{label_html(k)}</th><td>{_value_html(v, k)}</td></tr>"
                   for k, v in mapping.items())
    return f'<table class="kv{" nested" if nested else ""}"><tbody>{rows}</tbody></table>'


def _records_table(records: list) -> str:
    columns: list = []
    for record in records:
        for key in record:
            if key not in columns:
                columns.append(key)
    head = "".join(f"<th scope=\"col\">{label_html(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{_value_html(r.get(c), c)}</td>" for c in columns) + "</tr>"
                   for r in records)
    return f'<table class="grid"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


# ------------------------------------------------------------- sections
def _section(anchor: str, title: str, body: str) -> str:
    return f'<section id="{anchor}"><h2>{escape(title)}</h2>{body}</section>'


def _card(title: str, main: str, rows: list[tuple[str, str]], state: str = "") -> str:
    items = "".join(f"<dt>{name}</dt><dd>{value}</dd>" for name, value in rows)
    return (f'<div class="card {state}"><h3>{title}</h3><p class="big">{main}</p>'
            f'<dl>{items}</dl></div>')


#: The banner's class and headline of each verdict (eascal.calib.verdict).
_VERDICT_TEXT = {"ok": ("verdict-ok", "Verdict: ok — no check says the result is not to be trusted"),
                 "warning": ("verdict-warning", "Verdict: warning — check the reasons below"),
                 "failed": ("verdict-failed", "Verdict: failed — the result is very likely wrong")}


def _verdict_banner(summary: dict) -> str:
    """The verdict banner at the top of the report: the status and, per
    reason, what it means in plain words, the check's own sentence, and the
    value against its threshold; none for a summary written before the
    verdict existed.

    >>> html = _verdict_banner({"verdict": {"status": "warning", "reasons": [
    ...     {"check": "not_converged", "level": "warning", "value": 0.3, "threshold": 1e-3,
    ...      "message": "no convergence in 50 passes"}]}})
    >>> 'class="verdict verdict-warning"' in html, "The iteration did not converge" in html
    (True, True)
    >>> _verdict_banner({})
    ''
    """
    verdict = summary.get("verdict")
    if verdict is None:
        return ""
    css, headline = _VERDICT_TEXT[verdict["status"]]
    items = "".join(
        f'<li><span class="{"bad" if r["level"] == "failed" else "warn"}">{escape(r["level"])}'
        f'</span> <strong>{check_title(r["check"])}</strong>: {escape(r["message"])} '
        f'<span class="na">(measured {number(r["value"])} against the threshold '
        f'{number(r["threshold"])}; check <code>{escape(r["check"])}</code>)</span></li>'
        for r in verdict["reasons"])
    checked = ("<p>Checked: " + "; ".join(t.lower() if i else t for i, t in
                                          enumerate(_CHECKS_DONE)) + ".</p>")
    return (f'<section id="verdict" class="verdict {css}"><h2>{escape(headline)}</h2>'
            + (f"<ul>{items}</ul>" if items else checked) + "</section>")


#: What the checks of eascal.calib.verdict look at, for a verdict without reasons.
_CHECKS_DONE = ("Convergence of the offsets and the pre-modulation",
                "Offsets no longer moving beyond their errors",
                "Time residuals as wide as the time resolution",
                "No pattern of the offsets with the distance to the array's centre",
                "Enough detectors calibrated")


def _cp_errors(cp: dict) -> tuple[float, float]:
    """σ(θ0), σ(φ0) of the CP: the summary's own when it has both, else
    propagated from σ(a), σ(b) (:func:`eascal.frame.cp_angle_errors`)."""
    s_theta, s_phi = cp.get("sigma_theta0_rad"), cp.get("sigma_phi0_rad")
    if is_finite(s_theta) and is_finite(s_phi):
        return float(s_theta), float(s_phi)
    values = [cp.get(key) for key in ("a", "b", "sigma_a", "sigma_b")]
    if not all(is_finite(v) for v in values):
        return math.nan, math.nan
    return cp_angle_errors(*values)


def _headline(summary: dict, det: Detectors) -> str:
    cp = summary["characteristic_plane"]
    s_theta, s_phi = _cp_errors(cp)
    theta, phi = cp["theta0_rad"], cp["phi0_rad"]
    theta_mrad = with_error(theta * 1e3, s_theta * 1e3 if is_finite(s_theta) else None, "mrad")
    cards = [_card("Characteristic plane", f"θ<sub>0</sub> = {theta_mrad}", [
        ("a", with_error(cp["a"], cp.get("sigma_a"))),
        ("b", with_error(cp["b"], cp.get("sigma_b"))),
        ("θ<sub>0</sub>", with_error(math.degrees(theta),
                                     math.degrees(s_theta) if is_finite(s_theta) else None, "°")),
        ("φ<sub>0</sub>", with_error(phi, s_phi, "rad") + " = " +
         with_error(math.degrees(phi), math.degrees(s_phi) if is_finite(s_phi) else None, "°")),
    ])]

    floor = summary["statistical_floor_ns"]
    floor = floor if isinstance(floor, dict) else {"total": floor}
    floor_rows = [(escape(k), number(v) + " ns") for k, v in floor.items() if k != "total"]
    truth = summary.get("truth")
    if truth is not None and "rms_true_minus_found_ns" in truth:
        rms = truth["rms_true_minus_found_ns"]
        ratio = (rms / floor["total"] if is_finite(rms) and is_finite(floor.get("total")) and floor["total"]
                 else None)
        floor_rows.append(("RMS(true − found)", number(rms) + " ns"
                           + (f" = {number(ratio, 3)} × floor" if ratio is not None else "")))
    cards.append(_card("Statistical floor", f"{number(floor.get('total'))} ns", floor_rows))

    changes = summary.get("max_change_ns") or []
    tolerance = (summary.get("config") or {}).get("tolerance_ns")
    converged = bool(summary["converged"])
    pass_rows = [("converged", '<span class="ok">yes</span>' if converged else '<span class="bad">NO</span>')]
    if changes:
        pass_rows.append(("last change", number(changes[-1], 3) + " ns"
                          + (f" (tolerance {number(tolerance, 3)} ns)" if tolerance is not None else "")))
    if "wall_time_s" in summary:
        pass_rows.append(("wall time", number(summary["wall_time_s"], 3) + " s"))
    cards.append(_card("Passes", number(summary["passes"]), pass_rows, "" if converged else "alert"))

    pm = summary["premodulation"] or {}
    pm_rows = [("L", with_error(pm.get("L"), pm.get("sigma_L"))),
               ("M", with_error(pm.get("M"), pm.get("sigma_M")))]
    for key, label in (("g1", "g<sub>1</sub>"), ("phi1_rad", "φ<sub>1</sub>"),
                       ("k", "k (Eq. 10)"), ("steps", "steps")):
        if key in pm:  # φ1 in degrees with its radians (labels.value_html)
            pm_rows.append((label, value_html(key, pm[key]) or number(pm[key])))
    cards.append(_card("Pre-modulation", escape(pm.get("mode", "—")), pm_rows))

    ev = summary["event_counts"]
    total, fitted = ev.get("total"), ev.get("fitted")
    ev_rows = [("fitted", number(fitted) + (f" ({100 * fitted / total:.1f} %)"
                                            if is_finite(fitted) and is_finite(total) and total else ""))]
    ev_rows += [(escape(k.removeprefix("skipped_").replace("_", " ")), number(v))
                for k, v in ev.items() if k.startswith("skipped_")]
    cards.append(_card("Events", number(total), ev_rows))

    dc = summary["detector_counts"]
    dc_rows = [(escape(k.replace("_", " ")), number(v)) for k, v in dc.items()]
    n_ok = dc.get("ok")
    cards.append(_card("Detectors calibrated", f"{number(n_ok)} / {number(det.n)}", dc_rows,
                       "" if n_ok == det.n else "warn"))

    windows = summary.get("windows")
    if windows is not None:
        jumps = windows.get("jumps") or []
        big = max(jumps, key=lambda j: abs(j["delta_ns"]) if is_finite(j["delta_ns"]) else 0, default=None)
        rows = [("jumps", number(len(jumps)))]
        if big is not None:
            rows.append(("largest", f"{number(big['delta_ns'], 3)} ns, detector {escape(big['detector_id'])}"))
        failed = failed_windows(windows)
        if "failures" in windows:
            rows.append(("failed", f'<span class="bad">{number(len(failed))}</span>' if failed else "0"))
        cards.append(_card("Time windows", number(len(windows["start_ns"])), rows,
                           "warn" if jumps or failed else ""))
    return _section("headline", "Summary", f'<div class="cards">{"".join(cards)}</div>')


def _floor_total(summary: dict):
    """The statistical floor (ns): the total of ``statistical_floor_ns``."""
    floor = summary["statistical_floor_ns"]
    return floor.get("total") if isinstance(floor, dict) else floor


def _offsets_section(summary: dict, det: Detectors) -> str:
    return _section("offsets", "Offsets",
                    offset_maps(det) + offset_errorbars(det, _floor_total(summary)))


def _azimuth_section(summary: dict) -> str:
    if summary.get("azimuth_histograms") is None:
        return ""
    return _section("azimuth", "Azimuth distribution", azimuth_figure(summary))


def _profile_section(summary: dict) -> str:
    profile = summary.get("front_profile")
    if not profile:
        return ""
    return _section("profile", "Front profile", front_profile_figure(profile))


def _truth_section(summary: dict, det: Detectors) -> str:
    truth = summary.get("truth")
    if truth is None:
        return ""
    rest = {k: v for k, v in truth.items()
            if k not in ("space_angle_deg", "true_offsets_ns", "characteristic_plane")}
    body = ""
    if det.true is not None:
        body += found_vs_true_figure(det) + difference_histograms(det, _floor_total(summary))
    found, true = summary.get("characteristic_plane") or {}, truth.get("characteristic_plane") or {}
    if all(is_finite(cp.get(k)) for cp in (found, true) for k in ("a", "b")):
        # A two-detector station has no plane (a, b): its CP is one baseline's.
        body += "<h3>The Characteristic Plane, found and true</h3>" + _plane_table(found, true)
        body += plane_figure(found, true)
    space = truth["space_angle_deg"]
    rest.update({k: space[k] for k in ("median_before", "median_after") if k in space})
    return _section("truth", "Against the simulated truth",
                    body + space_angle_figure(truth) + (_kv_table(rest) if rest else ""))


def _plane_table(found: dict, true: dict) -> str:
    """The found and the true CP side by side: a, b, θ0, φ0 with errors, and
    found − true in units of the found σ (its error against the true CP)."""
    s_found, s_true = _cp_errors(found), _cp_errors(true)
    rows = []
    for label, key, sigma_key, scale, unit, i in (
            ("a", "a", "sigma_a", 1.0, "", None), ("b", "b", "sigma_b", 1.0, "", None),
            ("θ<sub>0</sub>", "theta0_rad", None, 180 / math.pi, "°", 0),
            ("φ<sub>0</sub>", "phi0_rad", None, 180 / math.pi, "°", 1)):
        def value(cp, errors):
            sigma = cp.get(sigma_key) if sigma_key else errors[i]
            return cp.get(key), sigma

        (vf, sf), (vt, st) = value(found, s_found), value(true, s_true)
        diff = vf - vt if is_finite(vf) and is_finite(vt) else None
        if diff is not None and key == "phi0_rad":
            diff = (diff + math.pi) % (2 * math.pi) - math.pi  # azimuths: the short way round
        pull = diff / sf if diff is not None and is_finite(sf) and sf > 0 else None
        scaled = [None if v is None or not is_finite(v) else v * scale for v in (vf, sf, vt, st, diff)]
        rows.append(f"<tr><th scope=\"row\">{label}{f' ({unit})' if unit else ''}</th>"
                    f"<td>{with_error(scaled[0], scaled[1])}</td><td>{with_error(scaled[2], scaled[3])}</td>"
                    f"<td>{number(scaled[4], 3)}</td><td>{number(pull, 3)}</td></tr>")
    return ('<table class="grid num"><thead><tr><th></th><th>found</th><th>true</th>'
            '<th>found − true</th><th>(found − true)/σ<sub>found</sub></th></tr></thead>'
            f'<tbody>{"".join(rows)}</tbody></table>')


def _windows_section(summary: dict, det: Detectors) -> str:
    windows = summary.get("windows")
    if windows is None:
        return ""
    body = windows_figure(windows, det)
    start = windows["start_ns"]
    stops = windows.get("stop_ns")
    counts = windows.get("n_events")

    def when(k: int, times) -> str:
        ns = None if times is None else times[k]
        return number(None) if ns is None else escape(utc_text(ns) or number(ns))

    failed = failed_windows(windows)
    if failed:
        rows = "".join(f"<tr><td>{k}</td><td>{when(k, start)}</td><td>{when(k, stops)}</td>"
                       f"<td>{number(counts[k]) if counts is not None else number(None)}</td>"
                       f'<td class="text">{escape(reason)}</td></tr>' for k, reason in failed)
        body += (f'<h3>Failed windows</h3><p><span class="bad">{len(failed)} of {len(start)} '
                 "windows could not be calibrated</span>: they have no offsets, and the jumps are "
                 "taken across them, between the calibrated windows on either side.</p>"
                 '<table class="grid num failures"><thead><tr><th>window</th><th>start</th>'
                 "<th>stop</th><th>events</th><th>reason</th></tr></thead>"
                 f"<tbody>{rows}</tbody></table>")
    elif "failures" in windows:
        body += f"<p>All {len(start)} windows were calibrated.</p>"
    t0 = min((s for s in start if is_finite(s)), default=0)
    unit, scale = time_unit(float(max((s for s in windows.get("stop_ns", start) if is_finite(s)),
                                      default=t0) - t0))
    jumps = sorted(windows.get("jumps") or [],
                   key=lambda j: -(abs(j["significance"]) if is_finite(j.get("significance")) else 0.0))
    if jumps:
        rows = []
        for j in jumps:
            k = j["window"]
            at = (fixed((start[k] - t0) / scale, 2) + f"\u2009{unit}"
                  if isinstance(k, int) and 0 <= k < len(start) and is_finite(start[k]) else number(None))
            split = j.get("at_split")
            rows.append(f"<tr><td>{escape(j['detector_id'])}</td><td>{escape(k)}</td><td>{at}</td>"
                        f"<td>{fixed(j['delta_ns'], 3)}</td><td>{fixed(j.get('sigma_ns'), 3)}</td>"
                        f"<td>{number(j.get('significance'), 3)}</td>"
                        f"<td class=\"text\">{'' if split is None else number(split)}</td></tr>")
        body += ('<h3>Jumps</h3><table class="grid num"><thead><tr><th>detector</th><th>window</th>'
                 '<th>window start</th><th>Δ (ns)</th><th>σ<sub>Δ</sub> (ns)</th>'
                 '<th>significance (σ)</th><th>at a split point</th></tr></thead>'
                 f'<tbody>{"".join(rows)}</tbody></table>'
                 '<p class="note">Δ: change of the offset from the previous calibrated window to '
                 'this one, both gauged to zero mean over the detectors they share.</p>')
    else:
        body += "<p>No jumps between windows.</p>"
    rows = []
    failed_at = {k for k, _ in failed}
    for k in range(len(start)):
        row_class = ' class="excluded"' if k in failed_at else ""  # greyed like a failed detector
        rows.append(f"<tr{row_class}><td>{k}</td><td>{when(k, start)}</td><td>{when(k, stops)}</td>"
                    f"<td>{number(counts[k]) if counts is not None else number(None)}</td></tr>")
    body += ('<details><summary>Windows</summary><table class="grid num"><thead><tr><th>window</th>'
             '<th>start</th><th>stop</th><th>events</th></tr></thead>'
             f'<tbody>{"".join(rows)}</tbody></table></details>')
    rest = {k: v for k, v in windows.items()
            if k not in ("start_ns", "stop_ns", "n_events", "offsets_ns", "sigma_ns", "jumps", "failures")}
    if rest:
        body += _kv_table(rest)
    return _section("windows", "Offsets in time windows", body)


def _degrees(phase, sigma):
    """A phase and its error (rad, either may be None) in degrees, as the
    report gives every angle (the summary keeps radians).

    >>> _degrees(math.pi / 2, None)
    (90.0, None)
    """
    return tuple(None if v is None else math.degrees(v) for v in (phase, sigma))


def _harmonics_section(summary: dict) -> str:
    stages = [("before (first pass)", summary["harmonics_before"])]
    if summary.get("harmonics_after_cp_step"):
        stages.append(("after the first CP step (L = M = 0)", summary["harmonics_after_cp_step"]))
    stages.append(("after (last pass)", summary["harmonics_after"]))
    rows = []
    for name, harmonics in stages:
        for i, h in enumerate(harmonics):
            label = f'<th scope="rowgroup" rowspan="{len(harmonics)}">{escape(name)}</th>' if i == 0 else ""
            rows.append(f"<tr>{label}<td>{escape(h['order'])}</td>"
                        f"<td>{with_error(h['amplitude'], h.get('sigma_amplitude'))}</td>"
                        f"<td>{with_error(*_degrees(h['phase'], h.get('sigma_phase')))}</td>"
                        f"<td>{number(h.get('A'))}</td><td>{number(h.get('B'))}</td>"
                        f"<td>{probability(h.get('rayleigh_probability'))}</td>"
                        f"<td>{number(h.get('n_events'))}</td></tr>")
    table = ('<table class="grid num"><thead><tr><th>stage</th><th>n</th><th>g<sub>n</sub></th>'
             '<th>φ<sub>n</sub> (°)</th><th>A<sub>n</sub></th><th>B<sub>n</sub></th>'
             '<th>P<sub>Rayleigh</sub></th><th>events</th></tr></thead>'
             f'<tbody>{"".join(rows)}</tbody></table>')
    note = ("<p class=\"note\">Unbinned estimates of Eq. 8, f(φ) = 1/2π [1 + Σ g<sub>n</sub> "
            "cos(nφ + φ<sub>n</sub>)]; a harmonic peaks at φ = −φ<sub>n</sub>/n.</p>")
    return _section("harmonics", "Azimuthal harmonics", table + note)


_TABLE_COLUMNS = (("detector_id", "id", None), ("x", "x (m)", 2), ("y", "y (m)", 2),
                  ("z", "z (m)", 2), ("offset_ns", "offset (ns)", 3), ("sigma_ns", "σ (ns)", 3),
                  ("sigma_cp_ns", "σ<sub>CP</sub> (ns)", 3),
                  ("sigma_residual_ns", "σ<sub>res</sub> (ns)", 4), ("n_hits", "hits", None),
                  ("residual_rms_ns", "residual RMS (ns)", 3),
                  ("rejected_hits", "rejected hits", None), ("status", "status", None))


def _detector_table(summary: dict, det: Detectors) -> str:
    d = summary["detectors"]
    columns = [c for c in _TABLE_COLUMNS if c[0] in d]
    if "z" in d and not any(is_finite(z) and z != 0 for z in d["z"]):
        columns = [c for c in columns if c[0] != "z"]  # a flat array: z is no information
    known = {c[0] for c in _TABLE_COLUMNS}
    columns += [(k, escape(k), None) for k in d if k not in known]
    head = "".join(f"<th>{label}</th>" for _, label, _ in columns)
    rows = []
    for j in range(det.n):
        cells = []
        for key, _, decimals in columns:
            v = d[key][j]
            if decimals is not None:
                cells.append(f"<td>{fixed(v, decimals)}</td>")
            elif key == "status" or isinstance(v, str):
                cells.append(f'<td class="text">{escape(v)}</td>')
            elif key == "detector_id":
                cells.append(f"<td>{escape(v)}</td>")
            else:
                cells.append(f"<td>{number(v)}</td>")
        row_class = ' class="excluded"' if det.excluded[j] else ""
        rows.append(f"<tr{row_class}>{''.join(cells)}</tr>")
    return _section("detectors", "Detectors",
                    f'<table class="grid num detectors"><thead><tr>{head}</tr></thead>'
                    f'<tbody>{"".join(rows)}</tbody></table>')


def _settings_section(summary: dict) -> str:
    body = "<h3>Configuration</h3>" + _kv_table(summary["config"])
    body += "<h3>Pre-modulation</h3>" + _kv_table(summary["premodulation"] or {})
    if summary.get("max_change_ns"):
        body += ("<h3>Largest offset change per pass (ns)</h3><p>"
                 + ", ".join(number(v, 3) for v in summary["max_change_ns"]) + "</p>")
    if summary.get("inputs"):
        body += '<h3 id="inputs">Inputs</h3>' + _kv_table(summary["inputs"])
    return _section("configuration", "Configuration and inputs", body)


def _optional_table(summary: dict, key: str, title: str) -> str:
    value = summary.get(key)
    if value is None:
        return ""
    return _section(key, title, _kv_table(value) if value else "<p>(empty)</p>")


# ------------------------------------------------------------- the page
_NAV = {"verdict": "Verdict", "headline": "Summary", "offsets": "Offsets", "azimuth": "Azimuth",
        "profile": "Profile", "truth": "Truth",
        "windows": "Windows", "harmonics": "Harmonics", "detectors": "Detectors",
        "configuration": "Configuration", "health": "Health", "selection": "Selection"}


def render_report(summary: dict, *, generated_at: datetime | None = None, figures=None) -> str:
    """The calibration report of a summary, as one self-contained HTML page.

    Parameters
    ----------
    summary : dict
        The summary JSON of ``eascal calibrate --summary`` (parsed) or
        :meth:`~eascal.calib.CalibrationResult.summary`. The sections
        ``truth``, ``windows``, ``health`` and ``selection`` are shown when
        present.
    generated_at : datetime, optional
        The time printed as "generated" (default: now, UTC).
    figures : str or os.PathLike, optional
        An existing folder: every figure of the page is also written there as
        ``NAME.png`` and ``NAME.pdf``, each file atomically (default: none).

    Returns
    -------
    str
        The HTML; figures are embedded PNGs, there are no scripts and no
        external resources.

    Raises
    ------
    InputError
        When ``summary`` is not an eascal summary (:func:`check_summary`).

    Examples
    --------
    The smallest summary: three detectors, no optional section.

    >>> summary = {"characteristic_plane": {"a": 4e-3, "b": 7e-3, "theta0_rad": 8.1e-3,
    ...                                     "phi0_rad": 1.05},
    ...            "premodulation": None, "passes": 3, "converged": True,
    ...            "harmonics_before": [], "harmonics_after": [], "statistical_floor_ns": 0.12,
    ...            "event_counts": {"total": 1000, "fitted": 990}, "detector_counts": {"ok": 3},
    ...            "config": {}, "detectors": {"detector_id": [1, 2, 3], "x": [0, 10, 0],
    ...                                        "y": [0, 0, 10], "offset_ns": [-1.0, 0.5, 0.5]}}
    >>> page = render_report(summary)
    >>> page.startswith("<!DOCTYPE html>"), page.count("<img "), "3 / 3" in page
    (True, 2, True)
    """
    summary = json_ready(summary)  # numpy arrays of the API, NaN as None, as in the JSON
    check_summary(summary)
    generated = (generated_at or datetime.now(timezone.utc)).astimezone(timezone.utc)
    det = Detectors(summary)
    with report_style(), figure_files(figures):
        sections = [
            _verdict_banner(summary),
            _headline(summary, det),
            _offsets_section(summary, det),
            _azimuth_section(summary),
            _profile_section(summary),
            _truth_section(summary, det),
            _windows_section(summary, det),
            _harmonics_section(summary),
            _detector_table(summary, det),
            _settings_section(summary),
            _optional_table(summary, "health", "Detector health"),
            _optional_table(summary, "selection", "Event selection"),
        ]
    nav = "".join(f'<a href="#{a}">{t}</a>' for a, t in _NAV.items()
                  if any(s.startswith(f'<section id="{a}"') for s in sections))

    version = summary.get("eascal_version")
    version_text = f"eascal {escape(version)}" if version is not None else "eascal version not recorded"
    inputs = summary.get("inputs") or {}
    hits = inputs.get("hits")
    meta = [version_text, f"generated {generated:%Y-%m-%d %H:%M:%S} UTC"]
    if hits is not None:
        meta.append(f"hits {escape(hits)}")
    if inputs.get("geometry") is not None:
        meta.append(f"geometry {escape(inputs['geometry'])}")
    title = "eascal calibration report" + (f" — {escape(Path(str(hits)).name)}" if hits is not None else "")
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f'<meta name="generator" content="eascal {escape(__version__)}">\n'
        f"<title>{title}</title>\n<style>\n{_style_sheet()}</style>\n</head>\n<body>\n"
        f'<header><div class="wrap"><h1>Time-offset calibration report</h1>'
        f'<p class="meta">{" · ".join(meta)}</p><nav>{nav}</nav></div></header>\n<main>\n'
        + "\n".join(s for s in sections if s)
        + "\n</main>\n<footer>Characteristic Plane method of H.H. He, P. Bernardini, "
        "A.K. Calabrese Melcarne and S.Z. Chen, Astropart. Phys. 27 (2007) 528 "
        f"(arXiv:physics/0701291). Report rendered by eascal {escape(__version__)}.</footer>\n"
        "</body>\n</html>\n")


def write_report(summary: dict, path, *, generated_at: datetime | None = None,
                 figures=None) -> None:
    """Render the report of ``summary`` and write it to ``path``, atomically.

    Parameters
    ----------
    summary : dict
        As for :func:`render_report`.
    path : str or os.PathLike
        The HTML file. It appears whole or not at all
        (:func:`eascal.io.atomic_output`): if rendering fails, an existing
        file is left as it was.
    generated_at : datetime, optional
    figures : str or os.PathLike, optional
        As for :func:`render_report`.

    Raises
    ------
    InputError
        When the directory of ``path`` cannot take the file (checked before
        rendering) or ``summary`` is not an eascal summary.

    Examples
    --------
    A summary that fails the check leaves no file behind:

    >>> import pathlib, tempfile
    >>> from eascal.errors import InputError
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     try:
    ...         write_report({"passes": 3}, pathlib.Path(tmp) / "report.html")
    ...     except InputError as err:
    ...         print(err)
    ...     print(list(pathlib.Path(tmp).iterdir()))
    not an eascal summary: missing key 'characteristic_plane'
    []
    """
    from eascal.io import atomic_output

    with atomic_output(path) as temp:
        temp.write_text(render_report(summary, generated_at=generated_at, figures=figures),
                        encoding="utf-8")
