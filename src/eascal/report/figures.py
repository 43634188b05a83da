"""The figures of the report, each an HTML ``<figure>`` with its PNG embedded.

- :func:`offset_maps`: the offsets and the residual RMS on the array layout.
- :func:`offset_errorbars`: the offset of each detector with its error.
- :func:`azimuth_figure`: the azimuth histograms before and after, with the
  harmonic model of Eq. 8 (:func:`eascal.physics.harmonics.harmonic_pdf`).
- :func:`space_angle_figure`: the direction error against the simulated truth.
- :func:`windows_figure`: the offsets per time window as deviations from the
  all-data offsets (:mod:`eascal.report.window_figures`).
- The figures against the truth: :mod:`eascal.report.truth_figures`.

Draw them inside :func:`report_style` (the Agg backend and the page's
matplotlib style); matplotlib is imported only then. Each figure is closed
once it is encoded (:func:`eascal.report.figure_output.figure_html`, which also
writes it for ``--figures``).
"""

from __future__ import annotations

import numpy as np

from eascal.physics.harmonics import harmonic_pdf
from eascal.report.figure_output import REPORT_RC, figure_html, report_style
from eascal.report.formatting import is_finite, probability_text
from eascal.report.plotting import figure
from eascal.report.schema import Detectors, float_array
from eascal.textformat import count
from eascal.report.window_figures import windows_figure

__all__ = ["REPORT_RC", "azimuth_figure", "offset_errorbars", "offset_maps", "report_style",
           "space_angle_figure", "windows_figure"]

def _marker_size(n: int) -> float:
    """Marker area (pt²) that keeps the detectors of a regular array of ``n``
    apart on a ~4 in map."""
    return float(np.clip(9000.0 / max(n, 1), 6.0, 260.0))


def _array_map(ax, det: Detectors, values, cmap, label, symmetric: bool, fig):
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


def offset_maps(det: Detectors) -> str:
    """The offsets and the residual RMS of each detector at its position.

    Parameters
    ----------
    det : Detectors

    Returns
    -------
    str
        An HTML ``<figure>`` with the PNG embedded and its caption.

    Examples
    --------
    >>> det = Detectors({"detectors": {"detector_id": [1, 2, 3], "x": [0, 10, 0],
    ...                                "y": [0, 0, 10], "offset_ns": [-1.0, 0.5, None]}})
    >>> page = offset_maps(det)
    >>> page.startswith('<figure id="figure-offsets_map"><img src="data:image/png;base64,'), "Grey crosses: 1" in page
    (True, True)
    """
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
    return figure_html(fig, "offsets_map", "map of the detector offsets and residual RMS", caption)


def offset_errorbars(det: Detectors, floor_ns=None) -> str:
    """The offset of each detector with its statistical error, by detector id,
    over a panel where the errors are visible: with the truth, found − true
    with the error bars and the ±floor band; without it, the errors σ
    themselves beside the floor.

    Parameters
    ----------
    det : Detectors
    floor_ns : float, optional
        The statistical floor (the summary's ``statistical_floor_ns`` total).

    Returns
    -------
    str
        An HTML ``<figure>`` (file name ``offsets_with_errors``).

    Examples
    --------
    >>> det = Detectors({"detectors": {"detector_id": [1, 2], "x": [0, 10], "y": [0, 0],
    ...                                "offset_ns": [-0.5, 0.5], "sigma_ns": [0.1, 0.1]}})
    >>> html = offset_errorbars(det, 0.1)
    >>> html.count("<img "), "Lower panel: the error σ" in html
    (1, True)
    """
    fig, axes = _stacked(2, width=11.2, heights=(3.4, 2.6))
    ax = axes[0]
    good = ~det.excluded & np.isfinite(det.offset)
    x = det.position
    sigma = np.where(np.isfinite(det.sigma), det.sigma, 0.0)
    many = good.sum() > 1000  # thousands of error bars: rasterised in the PDF
    ax.errorbar(x[good], det.offset[good], yerr=sigma[good], fmt="o", ms=3.2 if not many else 1.5,
                lw=0.9, capsize=1.5 if not many else 0, color="C0", label="offset ± σ (statistical)",
                rasterized=many)
    ax.axhline(0.0, color="0.4", lw=0.8)
    bad = det.excluded
    if bad.any():
        ax.plot(x[bad], np.zeros(int(bad.sum())), "x", color="0.55", ms=6, mew=1.5,
                label="excluded or not calibrated")
    ax.set_ylabel("offset Δ (ns)")
    ax.set_title("offset of each detector with its statistical error")
    ax.legend(loc="best")
    ax = axes[1]
    caption = ("Upper panel: the offsets with their total statistical errors σ (CP, residual and, "
               "with pre-modulation 'auto', the pre-modulation terms added in quadrature). The "
               "common shift is unobservable: the gauge fixes the mean (or a reference detector) "
               "to 0. ")
    if det.true is not None:
        ok = good & np.isfinite(det.true)
        ax.errorbar(x[ok], det.offset[ok] - det.true[ok], yerr=sigma[ok], fmt="o",
                    ms=3.0 if not many else 1.5, lw=0.9, capsize=1.5 if not many else 0, color="C0",
                    label="found − true ± σ", rasterized=many)
        ax.set_ylabel("found − true (ns)")
        caption += ("Lower panel: the error of each offset, found − true (the truth in the gauge "
                    "of the offsets found), with the same error bars")
    else:
        ax.plot(x[good], det.sigma[good], "o", ms=3.0 if not many else 1.5, color="C0",
                label="σ of each offset", rasterized=many)
        ax.set_ylim(bottom=0.0)
        ax.set_ylabel("σ (ns)")
        caption += "Lower panel: the error σ of each offset, the error bars above at their own scale"
    if is_finite(floor_ns) and floor_ns > 0:
        if det.true is not None:
            ax.axhspan(-floor_ns, floor_ns, color="C3", alpha=0.12, lw=0,
                       label=f"± floor {floor_ns:.3g} ns")
        else:
            ax.axhline(floor_ns, color="C3", ls="--", lw=1.0, label=f"floor {floor_ns:.3g} ns")
        caption += "; red: the statistical floor (the RMS of σ over the calibrated detectors)"
    ax.axhline(0.0, color="0.4", lw=0.8)
    ax.set_xlabel(det.position_label)
    ax.legend(loc="upper right")
    return figure_html(fig, "offsets_with_errors", "offsets with error bars per detector",
                       caption + ".")


def _stacked(nrows: int, width: float, heights):
    """A figure with ``nrows`` axes one above the other, sharing x."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, 1, figsize=(width, sum(heights)), sharex=True, squeeze=False,
                             constrained_layout=True, gridspec_kw={"height_ratios": heights})
    return fig, list(axes[:, 0])


def front_profile_figure(profile: dict) -> str:
    """The front profile of the summary: delay vs distance to the axis with
    its errors, one line per zenith band.

    Parameters
    ----------
    profile : dict
        The summary's ``front_profile`` (FrontProfile.to_dict).

    Returns
    -------
    str
        An HTML ``<figure>``.

    Examples
    --------
    >>> profile = {"nodes_m": [0, 10, 30], "bands": [{"cos_lo": 0, "cos_hi": 1,
    ...            "delay_ns": [0, 0.5, 2.0], "error_ns": [0, 0.1, None]}]}
    >>> front_profile_figure(profile).count("<img ")
    1
    """
    fig, (ax,) = figure(1, width=7.0, height=3.6)
    rho = np.asarray(profile["nodes_m"], dtype=float)
    for b, band in enumerate(profile["bands"]):
        delay = np.asarray(band["delay_ns"], dtype=float)
        error = np.array([np.nan if e is None else e for e in band["error_ns"]], dtype=float)
        label = f"cos θ {band['cos_lo']:.2f} … {band['cos_hi']:.2f}"
        ax.errorbar(rho, delay, yerr=np.where(np.isfinite(error), error, 0.0), fmt="o-",
                    ms=3.2, lw=0.9, capsize=1.5, color=f"C{b % 10}", label=label)
    ax.axhline(0.0, color="0.4", lw=0.8)
    ax.set_xlabel("distance from the shower axis ρ (m)")
    ax.set_ylabel("front delay P(ρ) (ns)")
    ax.set_title("front profile")
    ax.legend(loc="best")
    caption = ("The mean delay of the front behind the plane against the distance from the "
               "axis, learned with the offsets (or applied), per zenith band, with its "
               "statistical errors; P(0) = 0 (a constant delay is t0's), linear between the "
               "nodes and constant beyond the last.")
    return figure_html(fig, "front_profile", "front profile: delay against distance from the axis",
                       caption)


def _harmonic_label(harmonics) -> str:
    if not harmonics:
        return "harmonic model"
    orders = ", ".join(str(h["order"]) for h in harmonics)
    first = next((h for h in harmonics if h["order"] == 1), None)
    text = f"model (Eq. 8), n = {orders}"
    if first is not None:
        g = first["amplitude"]
        sg = first.get("sigma_amplitude")
        g_text = f"{g:.4f}" + (f" ± {sg:.4f}" if is_finite(sg) else "")
        text += f"\ng1 = {g_text}, P_Rayleigh = {probability_text(first.get('rayleigh_probability'))}"
    return text


def _model(phi, harmonics) -> np.ndarray:
    """2π f(φ) of Eq. 8 with a summary's harmonics, 1 for a uniform azimuth."""
    # A harmonic without an estimate (null in the JSON) is left out of the
    # curve; the series of estimates is drawn as it is, even where it dips below 0.
    known = [h for h in harmonics if is_finite(h["amplitude"]) and is_finite(h["phase"])]
    return harmonic_pdf(phi, harmonics=known, check=False) * 2 * np.pi


def azimuth_figure(summary: dict) -> str:
    """The azimuth histograms before and after calibration with the model of Eq. 8.

    Parameters
    ----------
    summary : dict
        A checked summary with ``azimuth_histograms``; the curves are drawn
        from ``harmonics_before``, ``harmonics_after`` and, when present,
        ``harmonics_after_cp_step``.

    Returns
    -------
    str
        An HTML ``<figure>``.

    Examples
    --------
    >>> hist = {"edges_rad": np.linspace(0, 2 * np.pi, 5).tolist(),
    ...         "before": [30, 20, 10, 20], "after": [20, 21, 19, 20]}
    >>> h1 = {"order": 1, "amplitude": 0.4, "phase": -0.8, "rayleigh_probability": 1e-3}
    >>> azimuth_figure({"azimuth_histograms": hist, "harmonics_before": [h1],
    ...                 "harmonics_after": []}).count("<img ")
    1
    """
    hist = summary["azimuth_histograms"]
    edges = float_array(hist["edges_rad"], "edges_rad")
    centres = 0.5 * (edges[1:] + edges[:-1])
    width = np.diff(edges)
    grid = np.linspace(edges[0], edges[-1], 721)
    fig, axes = figure(2, width=5.6, height=4.3)
    stages = (("before", "harmonics_before", "before calibration (first pass)"),
              ("after", "harmonics_after", "after calibration (last pass)"))
    lows, highs = [], []
    for ax, (key, hkey, title) in zip(axes, stages):
        counts = float_array(hist[key], key)
        total = float(np.nansum(counts))
        norm = 2 * np.pi / (max(total, 1.0) * width)
        ax.errorbar(np.degrees(centres), counts * norm, yerr=np.sqrt(np.maximum(counts, 1)) * norm,
                    fmt=".", ms=3.5, lw=0.8, color="k", label=f"data, N = {count(total)}")
        ax.plot(np.degrees(grid), _model(grid, summary[hkey]), color="C3", lw=1.6,
                label=_harmonic_label(summary[hkey]))
        if key == "after" and summary.get("harmonics_after_cp_step"):
            ax.plot(np.degrees(grid), _model(grid, summary["harmonics_after_cp_step"]),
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
    return figure_html(fig, "azimuth_before_after", "azimuth distributions before and after calibration",
                       caption)


def space_angle_figure(truth: dict) -> str:
    """Histograms of the space angle between true and reconstructed directions.

    Parameters
    ----------
    truth : dict
        The ``truth`` section of a checked summary (``space_angle_deg`` with
        ``edges``, ``before`` and ``after``).

    Returns
    -------
    str
        An HTML ``<figure>``.

    Examples
    --------
    >>> space = {"edges": [0.0, 0.5, 1.0], "before": [5, 9], "after": [12, 2]}
    >>> space_angle_figure({"space_angle_deg": space}).count("<img ")
    1
    """
    space = truth["space_angle_deg"]
    edges = float_array(space["edges"], "edges")
    fig, (ax,) = figure(1, width=7.0, height=4.0)
    for key, colour, label in (("before", "C3", "before calibration"),
                               ("after", "C0", "after calibration")):
        counts = float_array(space[key], key)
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
    return figure_html(fig, "truth_space_angle", "space-angle histograms before and after calibration",
                       caption)
