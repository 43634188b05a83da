"""The figures against the simulated truth (a summary of ``calibrate --truth``).

- :func:`found_vs_true_figure`: the offset found for each detector against its
  true offset, with its error bar, and the line y = x.
- :func:`difference_histograms`: found − true in ns with the statistical floor
  marked (the RMS the errors predict) and, with the errors, the pulls
  (found − true)/σ against N(0, 1).
- :func:`plane_figure`: the true and the found CP (a, b) with the found one's
  error ellipses.

The true offsets of the summary are in the gauge of the found ones
(:func:`eascal.calib.truth.gauged_truth`): found − true is each detector's
error. The floor is the RMS over the calibrated detectors of σ
(docs/conventions.md §4), so the RMS of found − true should be about it.
"""

from __future__ import annotations

import math

import numpy as np

from eascal.report.figure_output import figure_html
from eascal.report.plotting import figure
from eascal.report.schema import Detectors
from eascal.textformat import count

__all__ = ["difference_histograms", "found_vs_true_figure", "plane_figure"]

_PULL_RANGE = 5.0  # the pull histogram spans ±5 σ; pulls beyond are counted in the end bins


def _calibrated(det: Detectors) -> np.ndarray:
    return ~det.excluded & np.isfinite(det.offset) & np.isfinite(det.true)


def _gaussian(ax, edges, n, sigma, **style) -> None:
    """n · N(0, σ²) integrated per bin, as a smooth curve."""
    x = np.linspace(edges[0], edges[-1], 400)
    width = float(np.mean(np.diff(edges)))
    ax.plot(x, n * width * np.exp(-0.5 * (x / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi)),
            **style)


def found_vs_true_figure(det: Detectors) -> str:
    """Found against true offset per detector, with error bars and y = x.

    Examples
    --------
    >>> det = Detectors({"detectors": {"detector_id": [1, 2], "x": [0, 10], "y": [0, 0],
    ...                                "offset_ns": [-0.5, 0.5], "sigma_ns": [0.1, 0.1]},
    ...                  "truth": {"true_offsets_ns": [-0.45, 0.45]}})
    >>> found_vs_true_figure(det).count("<img ")
    1
    """
    good = _calibrated(det)
    fig, (ax,) = figure(1, width=5.8, height=5.0)
    sigma = np.where(np.isfinite(det.sigma), det.sigma, 0.0)
    many = good.sum() > 1000  # thousands of error bars: rasterised in the PDF
    ax.errorbar(det.true[good], det.offset[good], yerr=sigma[good], fmt="o", ms=2.5, lw=0.8,
                capsize=0, color="C0", label="detector, offset ± σ", rasterized=many)
    lo = float(np.nanmin(np.r_[det.true[good], det.offset[good]])) if good.any() else -1.0
    hi = float(np.nanmax(np.r_[det.true[good], det.offset[good]])) if good.any() else 1.0
    ax.plot([lo, hi], [lo, hi], color="C3", lw=1.0, label="found = true")
    ax.set_xlabel("true offset (ns, in the gauge of the found ones)")
    ax.set_ylabel("offset found (ns)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("offsets found against the true offsets")
    ax.legend(loc="upper left")
    caption = (f"The offset found for each of the {count(good.sum())} calibrated detectors against its "
               "simulated true offset, with its 1 σ error; on the red line found = true. The "
               "errors are too small to see at this scale: the deviations from the line are in "
               "the offsets figure and the histograms below.")
    return figure_html(fig, "offsets_found_vs_true", "offsets found against true offsets", caption)


def difference_histograms(det: Detectors, floor_ns) -> str:
    """Histograms of found − true (ns) with the floor, and of the pulls.

    Parameters
    ----------
    det : Detectors
        With ``true`` offsets.
    floor_ns : float or None
        The statistical floor, drawn as ±floor and as N(0, floor²).

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> true = rng.normal(0, 3, 200)
    >>> det = Detectors({"detectors": {"detector_id": list(range(200)), "x": [0.0] * 200,
    ...                                "y": [0.0] * 200, "sigma_ns": [0.1] * 200,
    ...                                "offset_ns": (true + rng.normal(0, 0.1, 200)).tolist()},
    ...                  "truth": {"true_offsets_ns": true.tolist()}})
    >>> html = difference_histograms(det, 0.1)
    >>> html.count("<img "), "pulls" in html
    (1, True)
    """
    good = _calibrated(det)
    diff = det.offset[good] - det.true[good]
    pulls_known = bool(np.isfinite(det.sigma[good]).all() and (det.sigma[good] > 0).all()
                       and diff.size)
    fig, axes = figure(2 if pulls_known else 1, width=5.6, height=4.0)
    ax = axes[0]
    rms = float(np.sqrt(np.mean(diff ** 2))) if diff.size else math.nan
    span = max(float(np.max(np.abs(diff))) if diff.size else 1.0,
               4.0 * floor_ns if floor_ns else 0.0)
    edges = np.linspace(-span, span, int(np.clip(np.sqrt(max(diff.size, 1)) * 2, 10, 60)) + 1)
    ax.hist(diff, bins=edges, histtype="stepfilled", color="C0", alpha=0.45,
            label=f"found − true, RMS {rms:.3g} ns")
    if floor_ns:
        for sign in (-1, 1):
            ax.axvline(sign * floor_ns, color="C3", ls="--", lw=1.1,
                       label=f"± floor {floor_ns:.3g} ns" if sign > 0 else None)
        _gaussian(ax, edges, diff.size, floor_ns, color="C3", lw=1.3, label="N(0, floor²)")
    ax.set_xlabel("offset found − true offset (ns)")
    ax.set_ylabel("detectors per bin")
    ax.set_title("errors of the offsets")
    ax.legend(loc="upper right")
    caption = ("Left: the difference found − true of each calibrated detector, in ns; dashed the "
               "± statistical floor (the RMS of the errors σ over the detectors), the curve the "
               "histogram expected if every error were the floor.")
    if pulls_known:
        pulls = np.clip(diff / det.sigma[good], -_PULL_RANGE, _PULL_RANGE)
        edges = np.linspace(-_PULL_RANGE, _PULL_RANGE, 21)
        ax = axes[1]
        ax.hist(pulls, bins=edges, histtype="stepfilled", color="C2", alpha=0.45,
                label=f"pulls, mean {np.mean(diff / det.sigma[good]):+.2f}, "
                      f"SD {np.std(diff / det.sigma[good]):.2f}")
        _gaussian(ax, edges, pulls.size, 1.0, color="k", lw=1.2, label="N(0, 1)")
        ax.set_xlabel("(found − true) / σ")
        ax.set_ylabel("detectors per bin")
        ax.set_title("pulls")
        ax.legend(loc="upper right")
        caption += (f" Right: the pulls (found − true)/σ against N(0, 1); pulls beyond "
                    f"±{_PULL_RANGE:g} are counted in the end bins. The errors are correlated "
                    "through the CP term and the gauge, so the pulls are only roughly independent.")
    return figure_html(fig, "offsets_found_minus_true_histogram",
                       "histograms of found minus true offsets and of the pulls", caption)


def _ellipse(ax, a, b, sa, sb, k, **style) -> None:
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(1e3 * (a + k * sa * np.cos(t)), 1e3 * (b + k * sb * np.sin(t)), **style)


def plane_figure(found: dict, true: dict) -> str:
    """The found and the true CP in the (a, b) plane, with the found one's
    1 σ and 2 σ error ellipses (axis-aligned: the summary has no covariance).

    Examples
    --------
    >>> plane_figure({"a": 4e-3, "b": 7e-3, "sigma_a": 2e-4, "sigma_b": 2e-4},
    ...              {"a": 4.1e-3, "b": 7.2e-3}).count("<img ")
    1
    """
    fig, (ax,) = figure(1, width=5.4, height=4.8)
    sa, sb = found.get("sigma_a"), found.get("sigma_b")
    if sa is not None and sb is not None:
        for k, ls in ((1, "-"), (2, "--")):
            _ellipse(ax, found["a"], found["b"], sa, sb, k, color="C0", lw=1.0, ls=ls,
                     label=f"found, {k} σ")
    ax.plot(1e3 * found["a"], 1e3 * found["b"], "o", color="C0", ms=6, label="found CP")
    ax.plot(1e3 * true["a"], 1e3 * true["b"], "*", color="C3", ms=11,
            label="true CP ⟨l′ − l⟩, ⟨m′ − m⟩")
    ax.plot(0, 0, "+", color="0.4", ms=10)
    ax.set_xlabel("a = sin θ₀ cos φ₀ (10⁻³)")
    ax.set_ylabel("b = sin θ₀ sin φ₀ (10⁻³)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("the Characteristic Plane, true and found")
    ax.legend(loc="best")
    caption = ("The CP (Eq. 4) found (dot, with its 1 σ and 2 σ error ellipses) and the true one "
               "(star): the mean tilt l′ − l, m′ − m that the true offsets give the events of "
               "the first pass; +: no tilt.")
    return figure_html(fig, "characteristic_plane_true_vs_found",
                       "true and found characteristic plane", caption)
