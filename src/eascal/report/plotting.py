"""Figures: azimuth distributions with harmonic fits, offsets, space angles.

matplotlib is imported inside each function with the non-interactive Agg
backend, so that importing eascal draws in no GUI toolkit.
"""

from __future__ import annotations

import numpy as np


def figure(ncols: int = 1, width: float = 5.2, height: float = 3.9):
    """A figure with ``ncols`` axes side by side (Agg backend).

    Examples
    --------
    >>> fig, axes = figure(2)
    >>> len(axes), fig.get_size_inches().tolist()
    (2, [10.4, 3.9])
    >>> import matplotlib.pyplot as plt; plt.close(fig)
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, ncols, figsize=(width * ncols, height), squeeze=False,
                             constrained_layout=True)
    return fig, list(axes[0])


def save(fig, stem) -> list:
    """Write ``stem.png`` and ``stem.pdf``; returns the paths.

    Examples
    --------
    >>> import os, tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     paths = save(figure()[0], os.path.join(tmp, "f"))
    ...     [os.path.basename(p) for p in paths], all(os.path.getsize(p) > 0 for p in paths)
    (['f.png', 'f.pdf'], True)
    """
    import matplotlib.pyplot as plt

    paths = []
    for ext in ("png", "pdf"):
        path = f"{stem}.{ext}"
        fig.savefig(path, dpi=150)
        paths.append(path)
    plt.close(fig)
    return paths


def azimuth_panel(ax, fit, title, label="data", prediction=None, prediction_label=None,
                  text=None):
    """Histogram of a :class:`~eascal.physics.harmonics.HarmonicFit` with the fitted
    model, an optional predicted density and a text box of parameters.

    Examples
    --------
    Data, the fit and a uniform prediction: three entries in the legend.

    >>> from eascal.physics.harmonics import fit_harmonics_binned
    >>> fit = fit_harmonics_binned(np.random.default_rng(2).uniform(0, 2 * np.pi, 2000), (1,), 36)
    >>> fig, (ax,) = figure()
    >>> azimuth_panel(ax, fit, "uniform", prediction=lambda phi: 0 * phi + 1 / (2 * np.pi),
    ...               prediction_label="uniform", text=fit_text(fit))
    >>> len(ax.get_legend().get_texts()), [float(x) for x in ax.get_xlim()]
    (3, [0.0, 360.0])
    >>> import matplotlib.pyplot as plt; plt.close(fig)
    """
    edges = fit.bin_edges
    width = np.diff(edges)
    centres = 0.5 * (edges[1:] + edges[:-1])
    density = fit.counts / (fit.n_events * width)
    err = np.sqrt(np.maximum(fit.counts, 1)) / (fit.n_events * width)
    ax.errorbar(np.degrees(centres), density * 2 * np.pi, yerr=err * 2 * np.pi, fmt=".",
                ms=3, color="k", label=label)
    grid = np.linspace(0, 2 * np.pi, 721)
    ax.plot(np.degrees(grid), fit.model(grid) * 2 * np.pi, color="C3",
            label=f"fit, harmonics {', '.join(map(str, fit.orders))}")
    if prediction is not None:
        ax.plot(np.degrees(grid), prediction(grid) * 2 * np.pi, "--", color="C0",
                label=prediction_label)
    ax.set_xlabel("azimuth φ (deg, from East towards North)")
    ax.set_ylabel("2π · dN/(N dφ)")
    ax.set_xlim(0, 360)
    ax.set_xticks(range(0, 361, 60))
    ax.set_title(title, fontsize=10)
    # Room below the data for the parameter box and above it for the legend.
    lo, hi = ax.get_ylim()
    span = hi - lo
    ax.set_ylim(lo - (0.07 + 0.06 * (text.count("\n") + 1 if text else 0)) * span, hi + 0.25 * span)
    if text:
        ax.text(0.02, 0.03, text, transform=ax.transAxes, fontsize=8, va="bottom",
                family="monospace", bbox={"facecolor": "white", "alpha": 0.85, "lw": 0})
    ax.legend(fontsize=8, loc="upper right")


def fit_text(fit, names=None) -> str:
    """'g1 = … ± …' lines of a harmonic fit (φ in rad) with χ²/ndof.

    Examples
    --------
    >>> from eascal.physics.harmonics import fit_harmonics_binned
    >>> fit = fit_harmonics_binned(np.random.default_rng(2).uniform(0, 2 * np.pi, 2000), (1, 2), 36)
    >>> lines = fit_text(fit).splitlines()
    >>> [line[:5] for line in lines], lines[-1].endswith(f"/{fit.ndof}")
    (['g1 = ', 'g2 = ', 'χ²/nd'], True)
    """
    lines = []
    for n, g, sg, p, sp in zip(fit.orders, fit.amplitudes, fit.sigma_amplitudes, fit.phases,
                               fit.sigma_phases):
        lines.append(f"g{n} = {g:.4f} ± {sg:.4f}   φ{n} = {p:+.3f} ± {sp:.3f} rad")
    lines.append(f"χ²/ndof = {fit.chi2:.1f}/{fit.ndof}")
    return "\n".join(lines)


def deviation_heat_map(fig, ax, deviations, jumps=(), *, column_label: str, unit_label: str,
                       scale=None):
    """A detector × column heat map of offset deviations, symmetric about 0.

    Parameters
    ----------
    fig, ax
        The figure and its axes.
    deviations : ndarray, shape (n_columns, n_detectors)
        NaN where a detector has no offset (drawn white).
    jumps : iterable of (column, row)
        Marked ▶ at the left edge of the column: a jump from the one before.
    column_label : str
        The x axis (runs, windows).
    unit_label : str
        The colour bar.
    scale : float, optional
        The clip of the colour scale (default: the 99th percentile of the
        absolute deviations).

    Returns
    -------
    float
        The clip of the colour scale.

    Examples
    --------
    >>> fig, (ax,) = figure()
    >>> dev = np.array([[0.1, -0.2, 0.0], [0.0, 0.3, np.nan]])
    >>> round(deviation_heat_map(fig, ax, dev, [(1, 1)], column_label="run",
    ...                          unit_label="ns"), 3)
    0.296
    >>> import matplotlib.pyplot as plt; plt.close(fig)
    """
    from matplotlib.ticker import MaxNLocator

    if scale is None:
        finite = deviations[np.isfinite(deviations)]
        scale = float(np.percentile(np.abs(finite), 99)) if finite.size else 1.0
    n_columns, n_det = deviations.shape
    # Rows are detectors: nearest keeps each shown row a real detector's colour
    # (no averaging of a jump away), and the jumps are marked on top.
    image = ax.imshow(deviations.T, aspect="auto", interpolation="nearest", cmap="RdBu_r",
                      vmin=-scale or -1.0, vmax=scale or 1.0, origin="lower",
                      extent=(-0.5, n_columns - 0.5, -0.5, n_det - 0.5))
    ax.grid(False)
    fig.colorbar(image, ax=ax, label=unit_label, extend="both")
    for column, row in jumps:
        ax.plot(column - 0.5, row, marker=">", ms=6, color="k")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # columns are whole numbers
    ax.set_xlabel(column_label)
    ax.set_ylabel("detector (sorted by id)")
    return scale
