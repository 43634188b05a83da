"""The calibration report: one self-contained HTML page from a summary JSON.

When to use what
----------------
- :func:`load_summary`: read and check the summary JSON that
  ``eascal calibrate --summary`` writes (raises :class:`~eascal.errors.InputError`
  naming the file).
- :func:`render_report`: the HTML text of the report of a summary dict, for
  example ``calibrate(...).summary()``.
- :func:`write_report`: render and write it so that the file appears whole or
  not at all (:func:`eascal.io.atomic_output`).

The page is one file with nothing outside it: every figure is a PNG embedded
as base64, the style sheet is inline, there are no scripts, and a
Content-Security-Policy forbids loading anything but ``data:`` images, so that
the report opens offline, can be mailed, and shows the same everywhere.

It shows the headline numbers (CP, floor, passes, pre-modulation, counts), the
offsets on the array layout, the offsets with their errors, the residual RMS,
the azimuth distributions before and after with the harmonic model of Eq. 8,
and the tables of the summary. Optional sections of the summary are rendered
when present and left out when absent: ``truth`` (space angles against the
simulated truth), ``windows`` (offsets per time window and their jumps),
``health`` and ``selection``. Every text taken from the summary is
HTML-escaped.

matplotlib is imported only when a report is rendered, with the Agg backend
(:func:`eascal.report.plotting.figure`).
"""

from __future__ import annotations

import base64
import html
import io as _bytes_io
import json
import math
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from eascal import __version__
from eascal.errors import InputError
from eascal.io import json_ready as _json_ready

__all__ = ["REQUIRED_KEYS", "check_summary", "load_summary", "render_report", "write_report"]

#: Keys every summary of :meth:`eascal.calib.calibration.CalibrationResult.summary` has.
REQUIRED_KEYS = ("characteristic_plane", "premodulation", "passes", "converged",
                 "harmonics_before", "harmonics_after", "statistical_floor_ns",
                 "event_counts", "detector_counts", "config", "detectors")

_DETECTOR_COLUMNS = ("detector_id", "x", "y", "offset_ns")
_CP_KEYS = ("a", "b", "theta0_rad", "phi0_rad")
_HARMONIC_KEYS = ("order", "amplitude", "phase")
_N_HIGHLIGHT = 10  # detectors with the largest jumps drawn in colour
_DPI = 110
_MINUS = "\u2212"

_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"


# ============================================================ the summary
class _Bad(Exception):
    """A malformed summary, with the key path of the problem."""


def _require(mapping, key, where):
    if not isinstance(mapping, dict):
        raise _Bad(f"'{where}' is not an object")
    if key not in mapping:
        raise _Bad(f"missing key '{where + '.' if where else ''}{key}'")
    return mapping[key]


def _as_float(values, where) -> np.ndarray:
    """A list of numbers (JSON null for NaN) as a float array."""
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
            _as_float(detectors[key], f"detectors.{key}")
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
        edges = _as_float(_require(hist, "edges_rad", "azimuth_histograms"), "azimuth_histograms.edges_rad")
        for key in ("before", "after"):
            counts = _require(hist, key, "azimuth_histograms")
            if len(counts) != edges.size - 1:
                raise _Bad(f"'azimuth_histograms.{key}' needs {edges.size - 1} counts, "
                           "one per bin of edges_rad")
            _as_float(counts, f"azimuth_histograms.{key}")
    truth = summary.get("truth")
    if truth is not None:
        space = _require(truth, "space_angle_deg", "truth")
        edges = _as_float(_require(space, "edges", "truth.space_angle_deg"), "truth.space_angle_deg.edges")
        for key in ("before", "after"):
            counts = _require(space, key, "truth.space_angle_deg")
            if len(counts) != edges.size - 1:
                raise _Bad(f"'truth.space_angle_deg.{key}' needs {edges.size - 1} counts")
            _as_float(counts, f"truth.space_angle_deg.{key}")
    windows = summary.get("windows")
    if windows is not None:
        start = _as_float(_require(windows, "start_ns", "windows"), "windows.start_ns")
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
                _as_float(r, f"windows.{key}")
        for jump in windows.get("jumps") or []:
            for key in ("detector_id", "window", "delta_ns"):
                _require(jump, key, "windows.jumps")
    for key in ("health", "selection"):
        if key in summary and summary[key] is not None and not isinstance(summary[key], dict):
            raise _Bad(f"'{key}' is not an object")
    excluded = (summary.get("health") or {}).get("excluded")
    if excluded is not None and not (isinstance(excluded, list)
                                     and all(isinstance(e, dict) for e in excluded)):
        raise _Bad("'health.excluded' must be a list of objects")


def check_summary(summary, file=None) -> None:
    """Raise :class:`~eascal.errors.InputError` unless ``summary`` is an eascal summary.

    Parameters
    ----------
    summary : object
        Normally the dict of :meth:`~eascal.calib.calibration.CalibrationResult.summary`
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
    """
    try:
        _check(_json_ready(summary))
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


# ============================================================ formatting
def _esc(value) -> str:
    return html.escape(str(value), quote=True)


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _sci(mantissa: str, exponent: int) -> str:
    sign = _MINUS if exponent < 0 else ""
    return f"{mantissa}\u2009×\u200910<sup>{sign}{abs(exponent)}</sup>"


def _num(value, digits: int = 4) -> str:
    """A number as HTML: ints with thousands separators, floats with
    ``digits`` significant digits (powers of ten outside 1e-3 … 1e5), a
    true minus sign, and an em dash for null/NaN."""
    if value is None:
        return '<span class="na">—</span>'
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:,}".replace("-", _MINUS)
    if not isinstance(value, float):
        return _esc(value)
    if not math.isfinite(value):
        return '<span class="na">—</span>' if math.isnan(value) else ("∞" if value > 0 else f"{_MINUS}∞")
    if value == 0:
        return "0"
    if 1e-3 <= abs(value) < 1e5:
        return f"{value:.{digits}g}".replace("-", _MINUS)
    mantissa, exponent = f"{value:.{digits - 1}e}".split("e")
    return _sci(mantissa.replace("-", _MINUS), int(exponent))


def _fixed(value, decimals: int) -> str:
    if not _finite(value):
        return _num(None)
    return f"{value:.{decimals}f}".replace("-", _MINUS)


def _pm(value, sigma, unit: str = "") -> str:
    """``value ± sigma`` rounded to two significant digits of sigma, with a
    common power of ten when the numbers are small or large."""
    unit_html = f"\u2009{_esc(unit)}" if unit else ""
    if not _finite(value):
        return _num(None)
    if not _finite(sigma) or sigma <= 0:
        return _num(float(value)) + unit_html
    exponent = int(math.floor(math.log10(max(abs(value), sigma))))
    scale = 0
    if exponent < -2 or exponent > 4:
        scale = exponent
    v, s = value / 10.0 ** scale, sigma / 10.0 ** scale
    decimals = max(0, 1 - int(math.floor(math.log10(s))))
    text = f"{v:.{decimals}f} ± {s:.{decimals}f}".replace("-", _MINUS)
    if scale:
        return f"({text})\u2009×\u200910<sup>{_MINUS if scale < 0 else ''}{abs(scale)}</sup>{unit_html}"
    return text + unit_html


def _probability(p) -> str:
    if not _finite(p):
        return _num(None)
    if p < 1e-300:
        return "&lt;\u200910<sup>−300</sup>"
    return _num(float(p), 2)


def _plain_probability(p) -> str:
    """The same for matplotlib text (no HTML)."""
    if not _finite(p):
        return "n/a"
    if p < 1e-300:
        return "<1e-300"
    return f"{p:.2g}"


def _value_html(value) -> str:
    """Any JSON value as HTML: nested objects as tables, lists of objects as
    tables with one row each, other lists joined."""
    if isinstance(value, dict):
        return _kv_table(value, nested=True) if value else '<span class="na">(empty)</span>'
    if isinstance(value, list):
        if value and all(isinstance(v, dict) for v in value):
            return _records_table(value)
        if not value:
            return '<span class="na">(none)</span>'
        shown = ", ".join(_value_html(v) for v in value[:20])
        more = f" … ({len(value):,} values)" if len(value) > 20 else ""
        return shown + more
    if isinstance(value, str):
        return _esc(value)
    return _num(value)


def _kv_table(mapping: dict, nested: bool = False) -> str:
    rows = "".join(f"<tr><th scope=\"row\">{_esc(k)}</th><td>{_value_html(v)}</td></tr>"
                   for k, v in mapping.items())
    return f'<table class="kv{" nested" if nested else ""}"><tbody>{rows}</tbody></table>'


def _records_table(records: list) -> str:
    columns: list = []
    for record in records:
        for key in record:
            if key not in columns:
                columns.append(key)
    head = "".join(f"<th scope=\"col\">{_esc(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{_value_html(r.get(c))}</td>" for c in columns) + "</tr>"
                   for r in records)
    return f'<table class="grid"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _utc(ns) -> str | None:
    """An int64 ns timestamp as UTC text, None when it is not a plausible epoch time."""
    if not _finite(ns) or ns < 1e15:
        return None
    try:
        return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    except (OverflowError, OSError, ValueError):
        return None


def _time_unit(span_ns: float) -> tuple[str, float]:
    for unit, ns in (("d", 86400e9), ("h", 3600e9), ("min", 60e9), ("s", 1e9), ("ms", 1e6)):
        if span_ns >= 2 * ns:
            return unit, ns
    return "µs", 1e3


def _mpl_text(value) -> str:
    """Text from the summary made safe for matplotlib (no mathtext)."""
    return str(value).replace("$", r"\$")


# ============================================================ physics
def harmonic_model(phi, harmonics) -> np.ndarray:
    """The azimuth density of Eq. 8 from a summary's harmonics.

    f(φ) = 1/2π [1 + Σ_n g_n cos(nφ + φ_n)], from the unbinned estimates
    (``order``, ``amplitude`` g_n, ``phase`` φ_n of each dict).

    Parameters
    ----------
    phi : array_like
        Azimuths, rad.
    harmonics : list of dict

    Returns
    -------
    ndarray
        f(φ) in 1/rad.

    References
    ----------
    He et al., Astropart. Phys. 27 (2007) 528, Eq. 8.
    """
    phi = np.asarray(phi, dtype=np.float64)
    f = np.ones_like(phi)
    for h in harmonics:
        if _finite(h["amplitude"]) and _finite(h["phase"]):
            f += h["amplitude"] * np.cos(h["order"] * phi + h["phase"])
    return f / (2.0 * np.pi)


def cp_angle_errors(cp: dict) -> tuple[float, float]:
    """σ(θ0) and σ(φ0) of the CP, rad.

    Taken from the summary when it has ``sigma_theta0_rad`` and
    ``sigma_phi0_rad``; otherwise propagated linearly from σ(a), σ(b) of
    θ0 = arcsin√(a² + b²), φ0 = atan2(b, a) (Eq. 4), neglecting the a–b
    covariance, which the summary does not hold (it is small for a near-uniform
    azimuth: the covariance of the mean cosines is ∝ ⟨sin²θ sinφ cosφ⟩).
    """
    a, b = cp["a"], cp["b"]
    sa, sb = cp.get("sigma_a"), cp.get("sigma_b")
    s_theta, s_phi = cp.get("sigma_theta0_rad"), cp.get("sigma_phi0_rad")
    if _finite(s_theta) and _finite(s_phi):
        return float(s_theta), float(s_phi)
    if not (_finite(a) and _finite(b) and _finite(sa) and _finite(sb)):
        return math.nan, math.nan
    s = math.hypot(a, b)
    if s == 0 or s >= 1:
        return math.nan, math.nan
    sigma_s = math.sqrt((a * sa) ** 2 + (b * sb) ** 2) / s
    return sigma_s / math.sqrt(1 - s * s), math.sqrt((b * sa) ** 2 + (a * sb) ** 2) / (s * s)


# ============================================================ figures
_RC = {"font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10, "legend.fontsize": 8.5,
       "axes.spines.top": False, "axes.spines.right": False, "axes.grid": True,
       "grid.alpha": 0.3, "grid.linewidth": 0.6, "figure.facecolor": "white",
       "savefig.facecolor": "white"}


def _png(fig) -> tuple[str, int, int]:
    """The figure as base64 PNG and its pixel size; closes it."""
    import matplotlib.pyplot as plt

    buffer = _bytes_io.BytesIO()
    try:
        fig.savefig(buffer, format="png", dpi=_DPI)
    finally:
        plt.close(fig)
    data = buffer.getvalue()
    width, height = (int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big"))
    return base64.b64encode(data).decode("ascii"), width, height


def _figure_html(fig, alt: str, caption: str) -> str:
    data, width, height = _png(fig)
    return (f'<figure><img src="data:image/png;base64,{data}" width="{width}" height="{height}" '
            f'alt="{_esc(alt)}"><figcaption>{caption}</figcaption></figure>')


class _Detectors:
    """The detector columns of a summary as arrays."""

    def __init__(self, summary: dict):
        d = summary["detectors"]
        self.ids = list(d["detector_id"])
        self.n = len(self.ids)
        nan = [None] * self.n
        self.x = _as_float(d["x"], "x")
        self.y = _as_float(d["y"], "y")
        self.offset = _as_float(d["offset_ns"], "offset_ns")
        self.sigma = _as_float(d.get("sigma_ns", nan), "sigma_ns")
        self.rms = _as_float(d.get("residual_rms_ns", nan), "residual_rms_ns")
        self.status = [str(s) for s in d.get("status", ["ok"] * self.n)]
        excluded = {e.get("detector_id") for e in ((summary.get("health") or {}).get("excluded") or [])
                    if isinstance(e, dict)}
        self.excluded = np.array([(s != "ok") or (i in excluded) or not np.isfinite(o)
                                  for i, s, o in zip(self.ids, self.status, self.offset)], dtype=bool)
        numeric = all(isinstance(i, (int, float)) and not isinstance(i, bool) for i in self.ids)
        self.position = np.asarray(self.ids, dtype=float) if numeric else np.arange(self.n, dtype=float)
        self.position_label = "detector id" if numeric else "detector (row of the table)"


def _marker_size(n: int) -> float:
    """Marker area (pt²) that keeps the detectors of a regular array of ``n``
    apart on a ~4 in map."""
    return float(np.clip(9000.0 / max(n, 1), 6.0, 260.0))


def _array_map(ax, det: _Detectors, values, cmap, label, symmetric: bool, fig):
    import matplotlib.colors as mcolors

    good = ~det.excluded & np.isfinite(values)
    size = _marker_size(det.n)
    if good.any():
        v = values[good]
        if symmetric:
            vmax = float(np.max(np.abs(v))) or 1.0
            norm = mcolors.Normalize(-vmax, vmax)
        else:
            lo, hi = float(v.min()), float(v.max())
            norm = mcolors.Normalize(lo, hi if hi > lo else lo + 1.0)
    else:
        norm = mcolors.Normalize(-1.0, 1.0)
    sc = ax.scatter(det.x[good], det.y[good], c=values[good], cmap=cmap, norm=norm, s=size,
                    marker="s" if det.n <= 400 else "o", edgecolors="0.3", linewidths=0.4)
    bad = det.excluded
    if bad.any():
        ax.scatter(det.x[bad], det.y[bad], marker="x", s=size * 0.6, color="0.55", linewidths=1.5,
                   label=f"excluded or not calibrated ({int(bad.sum())})")
        ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.13), frameon=False)
    fig.colorbar(sc, ax=ax, label=label, shrink=0.9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m, East)")
    ax.set_ylabel("y (m, North)")
    ax.grid(False)


def _offset_maps(det: _Detectors) -> str:
    from eascal.report.plotting import figure

    fig, (ax1, ax2) = figure(2, width=5.6, height=4.6)
    _array_map(ax1, det, det.offset, "RdBu_r", "offset Δ (ns)", True, fig)
    ax1.set_title("time offsets on the array")
    _array_map(ax2, det, det.rms, "viridis", "residual RMS (ns)", False, fig)
    ax2.set_title("RMS of the time residuals, last pass")
    n_bad = int(det.excluded.sum())
    caption = ("Left: the offset found for each detector (subtract it from the measured times), "
               "at its position; the colour scale is symmetric about 0. Right: the RMS of each "
               "detector's time residuals in the last pass.")
    if n_bad:
        caption += f" Grey crosses: {n_bad} detector(s) excluded or not calibrated."
    return _figure_html(fig, "map of the detector offsets and residual RMS", caption)


def _offset_errorbars(det: _Detectors) -> str:
    from eascal.report.plotting import figure

    fig, (ax,) = figure(1, width=11.2, height=3.8)
    good = ~det.excluded & np.isfinite(det.offset)
    x = det.position
    ax.errorbar(x[good], det.offset[good], yerr=np.where(np.isfinite(det.sigma[good]), det.sigma[good], 0),
                fmt="o", ms=3.2, lw=0.9, capsize=1.5, color="C0", label="offset ± σ (statistical)")
    ax.axhline(0.0, color="0.4", lw=0.8)
    bad = det.excluded
    if bad.any():
        ax.plot(x[bad], np.zeros(int(bad.sum())), "x", color="0.55", ms=6, mew=1.5,
                label="excluded or not calibrated")
    ax.set_xlabel(det.position_label)
    ax.set_ylabel("offset Δ (ns)")
    ax.set_title("offset of each detector with its statistical error")
    ax.legend(loc="best")
    caption = ("The offsets with their total statistical errors σ (CP, residual and, with "
               "pre-modulation 'auto', the pre-modulation terms added in quadrature). The "
               "common shift is unobservable: the gauge fixes the mean (or a reference detector) to 0.")
    return _figure_html(fig, "offsets with error bars per detector", caption)


def _harmonic_label(harmonics) -> str:
    if not harmonics:
        return "harmonic model"
    orders = ", ".join(str(h["order"]) for h in harmonics)
    first = next((h for h in harmonics if h["order"] == 1), None)
    text = f"model (Eq. 8), n = {orders}"
    if first is not None:
        g = first["amplitude"]
        sg = first.get("sigma_amplitude")
        g_text = f"{g:.4f}" + (f" ± {sg:.4f}" if _finite(sg) else "")
        text += f"\ng1 = {g_text}, P_Rayleigh = {_plain_probability(first.get('rayleigh_probability'))}"
    return text


def _azimuth_figure(summary: dict) -> str:
    from eascal.report.plotting import figure

    hist = summary["azimuth_histograms"]
    edges = _as_float(hist["edges_rad"], "edges_rad")
    centres = 0.5 * (edges[1:] + edges[:-1])
    width = np.diff(edges)
    grid = np.linspace(edges[0], edges[-1], 721)
    fig, axes = figure(2, width=5.6, height=4.3)
    stages = (("before", "harmonics_before", "before calibration (first pass)"),
              ("after", "harmonics_after", "after calibration (last pass)"))
    lows, highs = [], []
    for ax, (key, hkey, title) in zip(axes, stages):
        counts = _as_float(hist[key], key)
        total = float(np.nansum(counts))
        norm = 2 * np.pi / (max(total, 1.0) * width)
        ax.errorbar(np.degrees(centres), counts * norm, yerr=np.sqrt(np.maximum(counts, 1)) * norm,
                    fmt=".", ms=3.5, lw=0.8, color="k", label=f"data, N = {total:,.0f}")
        model = harmonic_model(grid, summary[hkey]) * 2 * np.pi
        ax.plot(np.degrees(grid), model, color="C3", lw=1.6, label=_harmonic_label(summary[hkey]))
        if key == "after" and summary.get("harmonics_after_cp_step"):
            ax.plot(np.degrees(grid), harmonic_model(grid, summary["harmonics_after_cp_step"]) * 2 * np.pi,
                    "--", color="C0", lw=1.1,
                    label=_harmonic_label(summary["harmonics_after_cp_step"]).replace(
                        "model (Eq. 8)", "model after the first CP step (L = M = 0)"))
        ax.axhline(1.0, color="0.5", lw=0.7, ls=":")
        ax.set_xlabel("reconstructed azimuth φ (deg, from East towards North)")
        ax.set_ylabel("2π · dN / (N dφ)")
        ax.set_xlim(np.degrees(edges[0]), np.degrees(edges[-1]))
        ax.set_xticks(range(0, 361, 60))
        ax.set_title(title)
        lo, hi = ax.get_ylim()
        lows.append(lo)
        highs.append(hi)
    lo, hi = min(lows), max(highs)
    for ax in axes:
        ax.set_ylim(lo, hi + 0.45 * (hi - lo))  # room for the legend above the data
        ax.legend(loc="upper right")
    caption = ("Azimuth distributions of the reconstructed showers, normalised so that a uniform "
               "distribution is 1, with Poisson errors. The curves are the harmonic model "
               "f(φ) = 1/2π [1 + Σ g<sub>n</sub> cos(nφ + φ<sub>n</sub>)] (Eq. 8) with the "
               "unbinned amplitudes and phases of the summary; P<sub>Rayleigh</sub> is the chance "
               "that an isotropic sample shows an amplitude ≥ g<sub>1</sub>.")
    return _figure_html(fig, "azimuth distributions before and after calibration", caption)


def _space_angle_figure(truth: dict) -> str:
    from eascal.report.plotting import figure

    space = truth["space_angle_deg"]
    edges = _as_float(space["edges"], "edges")
    fig, (ax,) = figure(1, width=7.0, height=4.0)
    for key, colour, label in (("before", "C3", "before calibration"),
                               ("after", "C0", "after calibration")):
        counts = _as_float(space[key], key)
        centres = 0.5 * (edges[1:] + edges[:-1])
        mean = float(np.nansum(counts * centres) / max(np.nansum(counts), 1.0))
        ax.stairs(np.nan_to_num(counts), edges, color=colour, lw=1.6,
                  label=f"{label} (mean ≈ {mean:.3g}°)")
    ax.set_xlabel("space angle between true and reconstructed direction (deg)")
    ax.set_ylabel("showers per bin")
    ax.set_xlim(edges[0], edges[-1])
    ax.set_title("direction error against the simulated truth")
    ax.legend(loc="upper right")
    caption = ("Histograms of the angle between the true and the reconstructed arrival direction, "
               "with the uncalibrated times and with the offsets found (means from the bin centres).")
    return _figure_html(fig, "space-angle histograms before and after calibration", caption)


def _jump_ranking(windows: dict) -> list:
    """Detector ids of the jumps, the most significant first (|Δ| where no significance)."""
    best: dict = {}
    for jump in windows.get("jumps") or []:
        score = jump.get("significance")
        score = abs(score) if _finite(score) else abs(jump["delta_ns"]) if _finite(jump["delta_ns"]) else 0.0
        key = jump["detector_id"]
        best[key] = max(best.get(key, 0.0), score)
    return sorted(best, key=lambda k: -best[k])


def _windows_figure(windows: dict, det: _Detectors) -> str:
    from eascal.report.plotting import figure

    start = _as_float(windows["start_ns"], "start_ns")
    stop = _as_float(windows["stop_ns"], "stop_ns") if "stop_ns" in windows else start
    mid = 0.5 * (start + stop)
    t0 = float(np.nanmin(start))
    unit, scale = _time_unit(float(np.nanmax(stop) - t0))
    t = (mid - t0) / scale
    offsets = np.array([_as_float(r, "offsets_ns") for r in windows["offsets_ns"]]).reshape(len(start), det.n)
    sigma = (np.array([_as_float(r, "sigma_ns") for r in windows["sigma_ns"]]).reshape(len(start), det.n)
             if windows.get("sigma_ns") is not None else None)
    ranking = [i for i in _jump_ranking(windows) if i in det.ids][:_N_HIGHLIGHT]
    highlighted = [det.ids.index(i) for i in ranking]
    fig, (ax,) = figure(1, width=11.2, height=4.8)
    for j in range(det.n):
        if j not in highlighted:
            ax.plot(t, offsets[:, j], color="0.6", lw=0.7, alpha=0.55, marker="." if len(t) < 30 else None,
                    ms=2, zorder=1)
    jumps_by_det: dict = {}
    for jump in windows.get("jumps") or []:
        jumps_by_det.setdefault(jump["detector_id"], []).append(jump["window"])
    for rank, j in enumerate(highlighted):
        colour = f"C{rank % 10}"
        yerr = None if sigma is None else np.nan_to_num(sigma[:, j])
        ax.errorbar(t, offsets[:, j], yerr=yerr, color=colour, lw=1.5, marker="o", ms=3, capsize=1.5,
                    label=f"detector {_mpl_text(det.ids[j])}", zorder=3)
        for k in jumps_by_det.get(det.ids[j], []):
            if isinstance(k, int) and 0 <= k < len(t):
                ax.plot(t[k], offsets[k, j], marker="v", ms=9, color=colour, mec="k", mew=0.6, zorder=4)
    ax.set_xlabel(f"time since the start of the first window ({unit})")
    ax.set_ylabel("offset Δ (ns)")
    ax.set_title("offsets per time window")
    if highlighted:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), title="largest jumps", frameon=False)
    first = _utc(t0)
    caption = (f"The offset of every detector in each of the {len(start)} time windows (at the window "
               "centres), grey; " + (f"the {len(highlighted)} detector(s) with the most significant jumps "
                                     "in colour, with their errors, ▼ at the window where the jump was found."
                                     if highlighted else "no jumps were found.")
               + (f" The first window starts at {_esc(first)}." if first else ""))
    return _figure_html(fig, "offsets versus time per detector", caption)


# ============================================================ sections
def _section(anchor: str, title: str, body: str) -> str:
    return f'<section id="{anchor}"><h2>{_esc(title)}</h2>{body}</section>'


def _card(title: str, main: str, rows: list[tuple[str, str]], state: str = "") -> str:
    items = "".join(f"<dt>{name}</dt><dd>{value}</dd>" for name, value in rows)
    return (f'<div class="card {state}"><h3>{title}</h3><p class="big">{main}</p>'
            f'<dl>{items}</dl></div>')


def _headline(summary: dict, det: _Detectors) -> str:
    cp = summary["characteristic_plane"]
    s_theta, s_phi = cp_angle_errors(cp)
    theta, phi = cp["theta0_rad"], cp["phi0_rad"]
    theta_mrad = _pm(theta * 1e3, s_theta * 1e3 if _finite(s_theta) else None, "mrad")
    cards = [_card("Characteristic plane", f"θ<sub>0</sub> = {theta_mrad}", [
        ("a", _pm(cp["a"], cp.get("sigma_a"))),
        ("b", _pm(cp["b"], cp.get("sigma_b"))),
        ("θ<sub>0</sub>", _pm(math.degrees(theta), math.degrees(s_theta) if _finite(s_theta) else None, "°")),
        ("φ<sub>0</sub>", _pm(phi, s_phi, "rad") + " = " +
         _pm(math.degrees(phi), math.degrees(s_phi) if _finite(s_phi) else None, "°")),
    ])]

    floor = summary["statistical_floor_ns"]
    floor = floor if isinstance(floor, dict) else {"total": floor}
    floor_rows = [(_esc(k), _num(v) + " ns") for k, v in floor.items() if k != "total"]
    truth = summary.get("truth")
    if truth is not None and "rms_true_minus_found_ns" in truth:
        rms = truth["rms_true_minus_found_ns"]
        ratio = rms / floor["total"] if _finite(rms) and _finite(floor.get("total")) and floor["total"] else None
        floor_rows.append(("RMS(true − found)", _num(rms) + " ns"
                           + (f" = {_num(ratio, 3)} × floor" if ratio is not None else "")))
    cards.append(_card("Statistical floor", f"{_num(floor.get('total'))} ns", floor_rows))

    changes = summary.get("max_change_ns") or []
    tolerance = (summary.get("config") or {}).get("tolerance_ns")
    converged = bool(summary["converged"])
    pass_rows = [("converged", '<span class="ok">yes</span>' if converged else '<span class="bad">NO</span>')]
    if changes:
        pass_rows.append(("last change", _num(changes[-1], 3) + " ns"
                          + (f" (tolerance {_num(tolerance, 3)} ns)" if tolerance is not None else "")))
    if "wall_time_s" in summary:
        pass_rows.append(("wall time", _num(summary["wall_time_s"], 3) + " s"))
    cards.append(_card("Passes", _num(summary["passes"]), pass_rows, "" if converged else "alert"))

    pm = summary["premodulation"] or {}
    pm_rows = [("L", _pm(pm.get("L"), pm.get("sigma_L"))), ("M", _pm(pm.get("M"), pm.get("sigma_M")))]
    for key, label, unit in (("g1", "g<sub>1</sub>", ""), ("phi1_rad", "φ<sub>1</sub>", "rad"),
                             ("k", "k (Eq. 10)", ""), ("steps", "steps", "")):
        if key in pm:
            pm_rows.append((label, _num(pm[key]) + (f"\u2009{unit}" if unit else "")))
    cards.append(_card("Pre-modulation", _esc(pm.get("mode", "—")), pm_rows))

    ev = summary["event_counts"]
    total, fitted = ev.get("total"), ev.get("fitted")
    ev_rows = [("fitted", _num(fitted) + (f" ({100 * fitted / total:.1f} %)"
                                          if _finite(fitted) and _finite(total) and total else ""))]
    ev_rows += [(_esc(k.removeprefix("skipped_").replace("_", " ")), _num(v))
                for k, v in ev.items() if k.startswith("skipped_")]
    cards.append(_card("Events", _num(total), ev_rows))

    dc = summary["detector_counts"]
    dc_rows = [(_esc(k.replace("_", " ")), _num(v)) for k, v in dc.items()]
    n_ok = dc.get("ok")
    cards.append(_card("Detectors calibrated", f"{_num(n_ok)} / {_num(det.n)}", dc_rows,
                       "" if n_ok == det.n else "warn"))

    windows = summary.get("windows")
    if windows is not None:
        jumps = windows.get("jumps") or []
        big = max(jumps, key=lambda j: abs(j["delta_ns"]) if _finite(j["delta_ns"]) else 0, default=None)
        rows = [("jumps", _num(len(jumps)))]
        if big is not None:
            rows.append(("largest", f"{_num(big['delta_ns'], 3)} ns, detector {_esc(big['detector_id'])}"))
        cards.append(_card("Time windows", _num(len(windows["start_ns"])), rows,
                           "warn" if jumps else ""))
    return _section("headline", "Summary", f'<div class="cards">{"".join(cards)}</div>')


def _offsets_section(det: _Detectors) -> str:
    return _section("offsets", "Offsets", _offset_maps(det) + _offset_errorbars(det))


def _azimuth_section(summary: dict) -> str:
    if summary.get("azimuth_histograms") is None:
        return ""
    return _section("azimuth", "Azimuth distribution", _azimuth_figure(summary))


def _truth_section(summary: dict) -> str:
    truth = summary.get("truth")
    if truth is None:
        return ""
    rest = {k: v for k, v in truth.items() if k != "space_angle_deg"}
    return _section("truth", "Against the simulated truth",
                    _space_angle_figure(truth) + (_kv_table(rest) if rest else ""))


def _windows_section(summary: dict, det: _Detectors) -> str:
    windows = summary.get("windows")
    if windows is None:
        return ""
    body = _windows_figure(windows, det)
    start = windows["start_ns"]
    t0 = min((s for s in start if _finite(s)), default=0)
    unit, scale = _time_unit(float(max((s for s in windows.get("stop_ns", start) if _finite(s)), default=t0) - t0))
    jumps = sorted(windows.get("jumps") or [],
                   key=lambda j: -(abs(j["significance"]) if _finite(j.get("significance")) else 0.0))
    if jumps:
        rows = []
        for j in jumps:
            k = j["window"]
            at = (_fixed((start[k] - t0) / scale, 2) + f"\u2009{unit}"
                  if isinstance(k, int) and 0 <= k < len(start) and _finite(start[k]) else _num(None))
            split = j.get("at_split")
            rows.append(f"<tr><td>{_esc(j['detector_id'])}</td><td>{_esc(k)}</td><td>{at}</td>"
                        f"<td>{_fixed(j['delta_ns'], 3)}</td><td>{_fixed(j.get('sigma_ns'), 3)}</td>"
                        f"<td>{_num(j.get('significance'), 3)}</td>"
                        f"<td class=\"text\">{'' if split is None else _num(split)}</td></tr>")
        body += ('<h3>Jumps</h3><table class="grid num"><thead><tr><th>detector</th><th>window</th>'
                 '<th>window start</th><th>Δ (ns)</th><th>σ<sub>Δ</sub> (ns)</th>'
                 '<th>significance (σ)</th><th>at a split point</th></tr></thead>'
                 f'<tbody>{"".join(rows)}</tbody></table>'
                 '<p class="note">Δ: change of the offset from the previous calibrated window to '
                 'this one, both gauged to zero mean over the detectors they share.</p>')
    else:
        body += "<p>No jumps between windows.</p>"
    rows = []
    stops = windows.get("stop_ns")
    counts = windows.get("n_events")
    for k, s in enumerate(start):
        stop = stops[k] if stops is not None else None
        rows.append(f"<tr><td>{k}</td><td>{_esc(_utc(s) or _num(s))}</td>"
                    f"<td>{_esc(_utc(stop) or _num(stop)) if stop is not None else _num(None)}</td>"
                    f"<td>{_num(counts[k]) if counts is not None else _num(None)}</td></tr>")
    body += ('<details><summary>Windows</summary><table class="grid num"><thead><tr><th>window</th>'
             '<th>start</th><th>stop</th><th>events</th></tr></thead>'
             f'<tbody>{"".join(rows)}</tbody></table></details>')
    rest = {k: v for k, v in windows.items()
            if k not in ("start_ns", "stop_ns", "n_events", "offsets_ns", "sigma_ns", "jumps")}
    if rest:
        body += _kv_table(rest)
    return _section("windows", "Offsets in time windows", body)


def _harmonics_section(summary: dict) -> str:
    stages = [("before (first pass)", summary["harmonics_before"])]
    if summary.get("harmonics_after_cp_step"):
        stages.append(("after the first CP step (L = M = 0)", summary["harmonics_after_cp_step"]))
    stages.append(("after (last pass)", summary["harmonics_after"]))
    rows = []
    for name, harmonics in stages:
        for i, h in enumerate(harmonics):
            label = f'<th scope="rowgroup" rowspan="{len(harmonics)}">{_esc(name)}</th>' if i == 0 else ""
            rows.append(f"<tr>{label}<td>{_esc(h['order'])}</td>"
                        f"<td>{_pm(h['amplitude'], h.get('sigma_amplitude'))}</td>"
                        f"<td>{_pm(h['phase'], h.get('sigma_phase'))}</td>"
                        f"<td>{_num(h.get('A'))}</td><td>{_num(h.get('B'))}</td>"
                        f"<td>{_probability(h.get('rayleigh_probability'))}</td>"
                        f"<td>{_num(h.get('n_events'))}</td></tr>")
    table = ('<table class="grid num"><thead><tr><th>stage</th><th>n</th><th>g<sub>n</sub></th>'
             '<th>φ<sub>n</sub> (rad)</th><th>A<sub>n</sub></th><th>B<sub>n</sub></th>'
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


def _detector_table(summary: dict, det: _Detectors) -> str:
    d = summary["detectors"]
    columns = [c for c in _TABLE_COLUMNS if c[0] in d]
    if "z" in d and not any(_finite(z) and z != 0 for z in d["z"]):
        columns = [c for c in columns if c[0] != "z"]  # a flat array: z is no information
    known = {c[0] for c in _TABLE_COLUMNS}
    columns += [(k, _esc(k), None) for k in d if k not in known]
    head = "".join(f"<th>{label}</th>" for _, label, _ in columns)
    rows = []
    for j in range(det.n):
        cells = []
        for key, _, decimals in columns:
            v = d[key][j]
            if decimals is not None:
                cells.append(f"<td>{_fixed(v, decimals)}</td>")
            elif key == "status" or isinstance(v, str):
                cells.append(f'<td class="text">{_esc(v)}</td>')
            elif key == "detector_id":
                cells.append(f"<td>{_esc(v)}</td>")
            else:
                cells.append(f"<td>{_num(v)}</td>")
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
                 + ", ".join(_num(v, 3) for v in summary["max_change_ns"]) + "</p>")
    if summary.get("inputs"):
        body += '<h3 id="inputs">Inputs</h3>' + _kv_table(summary["inputs"])
    return _section("configuration", "Configuration and inputs", body)


def _optional_table(summary: dict, key: str, title: str) -> str:
    value = summary.get(key)
    if value is None:
        return ""
    return _section(key, title, _kv_table(value) if value else "<p>(empty)</p>")


_STYLE = """
:root{--ink:#1d2330;--muted:#5c6675;--line:#d9dee6;--bg:#f5f7fa;--accent:#1f5fa8;
--ok:#1c7c3c;--bad:#b3261e;--warn:#9a6700}
*{box-sizing:border-box}
html{background:var(--bg)}
body{margin:0;color:var(--ink);font:15px/1.5 -apple-system,BlinkMacSystemFont,"Segoe UI",
"Helvetica Neue",Helvetica,Arial,"DejaVu Sans",sans-serif;font-feature-settings:"tnum"}
header{background:#15243b;color:#fff;padding:28px 0 18px}
header .wrap,main,footer{max-width:1260px;margin:0 auto;padding:0 28px}
h1{margin:0;font-size:28px;font-weight:650;letter-spacing:-.01em}
.meta{margin:6px 0 14px;color:#c7d3e3;font-size:14px}
nav a{color:#e6edf6;text-decoration:none;margin-right:16px;font-size:13.5px;
border-bottom:1px solid transparent}
nav a:hover{border-bottom-color:#e6edf6}
section{background:#fff;border:1px solid var(--line);border-radius:10px;padding:18px 24px 22px;
margin:22px 0}
h2{margin:0 0 14px;font-size:20px;font-weight:640;color:#15243b}
h3{font-size:15px;margin:18px 0 8px;color:#2b3648}
.cards{display:grid;grid-template-columns:repeat(auto-fill,minmax(270px,1fr));gap:14px}
.card{border:1px solid var(--line);border-left:4px solid var(--accent);border-radius:8px;
padding:12px 14px;background:#fbfcfe}
.card.warn{border-left-color:var(--warn)}.card.alert{border-left-color:var(--bad)}
.card h3{margin:0;font-size:12.5px;text-transform:uppercase;letter-spacing:.06em;color:var(--muted)}
.card .big{margin:4px 0 8px;font-size:22px;font-weight:600}
.card dl{display:grid;grid-template-columns:auto 1fr;gap:2px 12px;margin:0;font-size:13.5px}
.card dt{color:var(--muted)}.card dd{margin:0}
.ok{color:var(--ok);font-weight:600}.bad{color:var(--bad);font-weight:700}
.na{color:#9aa3af}
figure{margin:8px 0 22px}
figure img{display:block;max-width:100%;height:auto;margin:0 auto}
figcaption{color:var(--muted);font-size:13.5px;margin-top:6px;max-width:980px}
table{border-collapse:collapse;font-size:13.5px;margin:4px 0 10px}
th,td{padding:4px 10px;border-bottom:1px solid var(--line);text-align:left;vertical-align:top}
thead th{background:#eef2f7;font-weight:600;position:sticky;top:0}
table.grid tbody tr:nth-child(even){background:#f8fafc}
table.num td{text-align:right;font-variant-numeric:tabular-nums}
table.num td.text{text-align:left}
table.kv th{color:var(--muted);font-weight:500;white-space:nowrap}
table.nested{margin:0;font-size:13px}
table.nested th,table.nested td{padding:2px 8px}
tr.excluded td{color:#8a94a3;background:#fdf3f2}
details summary{cursor:pointer;color:var(--accent);margin:8px 0}
.note{color:var(--muted);font-size:13.5px}
footer{color:var(--muted);font-size:12.5px;padding-bottom:30px}
@media print{html{background:#fff}section{break-inside:avoid;border:none}header{color:#000;
background:#fff}nav{display:none}}
"""


# ============================================================ the report
def render_report(summary: dict, *, generated_at: datetime | None = None) -> str:
    """The calibration report of a summary, as one self-contained HTML page.

    Parameters
    ----------
    summary : dict
        The summary JSON of ``eascal calibrate --summary`` (parsed) or
        :meth:`~eascal.calib.calibration.CalibrationResult.summary`. The sections
        ``truth``, ``windows``, ``health`` and ``selection`` are shown when
        present.
    generated_at : datetime, optional
        The time printed as "generated" (default: now, UTC).

    Returns
    -------
    str
        The HTML; figures are embedded PNGs, there are no scripts and no
        external resources.

    Raises
    ------
    InputError
        When ``summary`` is not an eascal summary (:func:`check_summary`).
    """
    import matplotlib

    summary = _json_ready(summary)  # numpy arrays of the API, NaN as None, as in the JSON
    check_summary(summary)
    matplotlib.use("Agg")
    generated = (generated_at or datetime.now(timezone.utc)).astimezone(timezone.utc)
    det = _Detectors(summary)
    with matplotlib.rc_context(_RC):
        sections = [
            _headline(summary, det),
            _offsets_section(det),
            _azimuth_section(summary),
            _truth_section(summary),
            _windows_section(summary, det),
            _harmonics_section(summary),
            _detector_table(summary, det),
            _settings_section(summary),
            _optional_table(summary, "health", "Detector health"),
            _optional_table(summary, "selection", "Event selection"),
        ]
    titles = {"headline": "Summary", "offsets": "Offsets", "azimuth": "Azimuth", "truth": "Truth",
              "windows": "Windows", "harmonics": "Harmonics", "detectors": "Detectors",
              "configuration": "Configuration", "health": "Health", "selection": "Selection"}
    nav = "".join(f'<a href="#{a}">{t}</a>' for a, t in titles.items()
                  if any(s.startswith(f'<section id="{a}"') for s in sections))

    version = summary.get("eascal_version")
    version_text = f"eascal {_esc(version)}" if version is not None else "eascal version not recorded"
    inputs = summary.get("inputs") or {}
    hits = inputs.get("hits")
    meta = [version_text, f"generated {generated:%Y-%m-%d %H:%M:%S} UTC"]
    if hits is not None:
        meta.append(f"hits {_esc(hits)}")
    if inputs.get("geometry") is not None:
        meta.append(f"geometry {_esc(inputs['geometry'])}")
    title = "eascal calibration report" + (f" — {_esc(Path(str(hits)).name)}" if hits is not None else "")
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f'<meta name="generator" content="eascal {_esc(__version__)}">\n'
        f"<title>{title}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n"
        f'<header><div class="wrap"><h1>Time-offset calibration report</h1>'
        f'<p class="meta">{" · ".join(meta)}</p><nav>{nav}</nav></div></header>\n<main>\n'
        + "\n".join(s for s in sections if s)
        + "\n</main>\n<footer>Characteristic Plane method of H.H. He, P. Bernardini, "
        "A.K. Calabrese Melcarne and S.Z. Chen, Astropart. Phys. 27 (2007) 528 "
        f"(arXiv:physics/0701291). Report rendered by eascal {_esc(__version__)}.</footer>\n"
        "</body>\n</html>\n")


def write_report(summary: dict, path, *, generated_at: datetime | None = None) -> None:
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

    Raises
    ------
    InputError
        When the directory of ``path`` cannot take the file (checked before
        rendering) or ``summary`` is not an eascal summary.
    """
    from eascal.io import atomic_output

    with atomic_output(path) as temp:
        temp.write_text(render_report(summary, generated_at=generated_at), encoding="utf-8")
