"""Realism study: the calibration on realistic showers and a zenith-resolved
check of the Characteristic Plane (CP) and of the Sec. 3.2 correction.

- :func:`harmonics_by_zenith`: the first azimuthal harmonic (A1, B1) per zenith
  bin, with the shapes a CP shift and a physical pre-modulation give there.
- :func:`decompose_first_harmonic`: a weighted least-squares split of those
  per-bin harmonics into a CP part (∝ ⟨1/sinθ⟩, Eq. 6) and a physical part of
  an assumed zenith shape (flat, as Sec. 3.2 assumes, or sinθ cosθ, the
  geomagnetic shape of docs/geomagnetic.md).
- :func:`study`: the figures of docs/realism.md and their numbers;
  :func:`harmonics_study` its part (b) alone, drawn by :func:`harmonics_figure`.

References
----------
H.H. He, P. Bernardini, A.K. Calabrese Melcarne, S.Z. Chen, Astropart. Phys. 27
(2007) 528, arXiv:physics/0701291, Eq. 6, 7 and Sec. 3.2.
"""

from __future__ import annotations

import math
import time

import numpy as np

from eascal.errors import InputError
from eascal.textformat import count

__all__ = ["DEFAULT_EDGES_DEG", "HARMONICS_PANELS", "harmonics_by_zenith",
           "decompose_first_harmonic", "study", "harmonics_study", "harmonics_figure"]

#: Zenith bins (deg) of the study. They start at 5°: below, sinθ is no longer
#: large against a CP of sinθ0 ~ 0.01 and Eq. 6 (first order in sinθ0/sinθ)
#: fails; the cos⁶θ law puts only ~3 % of the showers there.
DEFAULT_EDGES_DEG = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 50.0, 70.0)

_SHAPES = ("flat", "sincos")


def _edge_density(s, edge, h):
    """Number density dN/ds of the sample s at ``edge`` (counts in a window of
    width h around it, one-sided at s = 0 and s = 1)."""
    lo, hi = max(edge - 0.5 * h, 0.0), min(edge + 0.5 * h, 1.0)
    if hi <= lo:
        return 0.0
    return float(np.count_nonzero((s >= lo) & (s < hi))) / (hi - lo)


def harmonics_by_zenith(l, m, edges_deg=DEFAULT_EDGES_DEG, *, theta=None) -> dict:
    """First azimuthal harmonic of directions (l, m) in zenith bins.

    Parameters
    ----------
    l, m : array_like
        Direction cosines (East, North) of the events, e.g. reconstructed.
    edges_deg : sequence of float
        Zenith bin edges, degrees, increasing in [0, 90].
    theta : array_like, optional
        Zenith (rad) to bin by, e.g. the true one in a simulation. By default
        the zenith of (l, m) itself, θ = arcsin √(l² + m²), as in real data.

    Returns
    -------
    dict of ndarray (one entry per bin)
        ``theta_lo_deg``, ``theta_hi_deg``, ``theta_mean_deg``, ``n_events``;
        ``A1``, ``B1``, ``sigma_A1``, ``sigma_B1``, ``amplitude``,
        ``sigma_amplitude`` (:func:`eascal.physics.harmonics.harmonics_of_directions`
        of the bin); ``mean_inv_sin`` = ⟨1/sinθ⟩ and ``mean_sin_cos`` =
        ⟨sinθ cosθ⟩ of the bin; ``cp_shape``, the first harmonic per unit CP
        shift (see Notes), and ``binned_by`` ('reconstructed' or 'given').
        Bins with fewer than 2 events hold NaN.

    Notes
    -----
    A CP shift e = (e_x, e_y) of the direction cosines turns a uniform azimuth
    at fixed zenith into the first harmonic A1 = e_x/sinθ, B1 = e_y/sinθ
    (Eq. 6 in the components A1 = g1 cos φ1, B1 = −g1 sin φ1). Binned by the
    *true* zenith (``theta`` given) a bin therefore has A1 = e_x⟨1/sinθ⟩:
    ``cp_shape`` = ``mean_inv_sin``. Binned by the zenith of the shifted
    directions themselves, the shift also moves events across the bin edges,
    more of them on the side of e: with p(s) the density of s = sinθ, the bin
    [s1, s2] holding P of it gets, to first order in e,

        A1 = e_x [⟨1/s⟩ − (p(s2) − p(s1))/P],

    and ``cp_shape`` is that bracket, with p(s_edge)/P estimated from the
    sample (counts in a window of 0.2 × the narrowest bin width, at most
    0.01, in s). The edge term is not small (for the cos⁶θ law it changes
    the sign of the slope with θ); summed over all bins it vanishes. Its
    sampling noise is neglected in the fit.

    Examples
    --------
    A uniform azimuth at θ = 30° shifted by e_x = 0.01: A1 = e_x/sinθ = 0.02.

    >>> phi = np.linspace(0.0, 2 * np.pi, 1000, endpoint=False)
    >>> l, m = 0.5 * np.cos(phi) + 0.01, 0.5 * np.sin(phi)
    >>> bins = harmonics_by_zenith(l, m, (25.0, 35.0), theta=np.full(1000, np.pi / 6))
    >>> bins["n_events"].tolist(), bins["A1"].round(4).tolist(), bins["cp_shape"].round(9).tolist()
    ([1000], [0.02], [2.0])
    """
    from eascal.physics.harmonics import harmonics_of_directions

    l = np.asarray(l, dtype=float).ravel()
    m = np.asarray(m, dtype=float).ravel()
    if l.shape != m.shape:
        raise InputError("l and m must have the same length")
    edges = np.asarray(edges_deg, dtype=float)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0) \
            or edges[0] < 0 or edges[-1] > 90:
        raise InputError("edges_deg must be at least two increasing angles in [0, 90]")
    s_dir = np.hypot(l, m)
    if theta is None:
        s = np.minimum(s_dir, 1.0)
        binned_by = "reconstructed"
    else:
        theta = np.asarray(theta, dtype=float).ravel()
        if theta.shape != l.shape:
            raise InputError("theta must have one zenith per direction")
        s = np.sin(theta)
        binned_by = "given"
    s_edges = np.sin(np.radians(edges))
    h = min(0.01, 0.2 * float(np.min(np.diff(s_edges))))
    th = np.degrees(np.arcsin(s))
    nb = edges.size - 1
    keys = ("theta_mean_deg", "n_events", "A1", "B1", "sigma_A1", "sigma_B1", "amplitude",
            "sigma_amplitude", "mean_inv_sin", "mean_sin_cos", "cp_shape")
    out = {k: np.full(nb, np.nan) for k in keys}
    out["n_events"] = np.zeros(nb, dtype=np.int64)
    for i in range(nb):
        sel = (s >= s_edges[i]) & (s < s_edges[i + 1]) & (s_dir > 0)
        n = int(np.count_nonzero(sel))
        out["n_events"][i] = n
        if n < 2:
            continue
        est = harmonics_of_directions(l[sel], m[sel], (1,))[0]
        si = s[sel]
        inv = float(np.mean(1.0 / si))
        out["theta_mean_deg"][i] = float(np.mean(th[sel]))
        out["A1"][i], out["B1"][i] = est.A, est.B
        out["sigma_A1"][i], out["sigma_B1"][i] = est.sigma_A, est.sigma_B
        out["amplitude"][i], out["sigma_amplitude"][i] = est.amplitude, est.sigma_amplitude
        out["mean_inv_sin"][i] = inv
        out["mean_sin_cos"][i] = float(np.mean(si * np.sqrt(1.0 - si * si)))
        if binned_by == "given":
            out["cp_shape"][i] = inv
        else:
            edge_term = (_edge_density(s, s_edges[i + 1], h) - _edge_density(s, s_edges[i], h)) / n
            out["cp_shape"][i] = inv - edge_term
    out["theta_lo_deg"] = edges[:-1].copy()
    out["theta_hi_deg"] = edges[1:].copy()
    out["binned_by"] = binned_by
    return out


def decompose_first_harmonic(by_zenith: dict, shape: str = "flat") -> dict:
    """Split the zenith-resolved first harmonic into a CP part and a physical part.

    Fits, by weighted least squares (weights 1/σ² of each bin), separately for
    the two components,

        A1_bin = c_x · cp_shape_bin + p_x · s_bin,
        B1_bin = c_y · cp_shape_bin + p_y · s_bin,

    where cp_shape is ⟨1/sinθ⟩ of the bin (Eq. 6; with the edge correction of
    :func:`harmonics_by_zenith` when binned by the reconstructed zenith) and
    s(θ) the assumed shape of the true pre-modulation: 1 (``'flat'``, the
    paper's Sec. 3.2 assumption, so (p_x, p_y) = (g1 cos φ1, −g1 sin φ1)) or
    ⟨sinθ cosθ⟩ of the bin (``'sincos'``, the geomagnetic shape of
    docs/geomagnetic.md §2).

    Why this checks the Sec. 3.2 correction: a calibration moves every
    reconstructed direction by the same residual CP shift (c_x, c_y), the
    difference between the (L, M) it assumed or inferred and the true mean
    cosines. In each zenith bin that shift adds c/sinθ to the first harmonic
    (Eq. 6), a part that grows towards the zenith, while a physical
    pre-modulation of the assumed shape does not. The zenith-integrated
    correction of Sec. 3.2 only makes the *total* g1 consistent with a flat
    true modulation; the zenith-resolved fit separates the two parts, and
    after a correct calibration the 1/sinθ part is zero (c consistent with 0
    within its error). A CP step with L = M = 0 on a pre-modulated sky leaves
    c = −(⟨l⟩, ⟨m⟩) of the true directions, which the fit measures directly.
    The fit is only as good as the assumed shape: a true modulation of
    another zenith dependence (the geomagnetic sinθ cosθ fitted as flat)
    leaks into c.

    Parameters
    ----------
    by_zenith : dict
        Output of :func:`harmonics_by_zenith` (bins with NaN are skipped).
    shape : {'flat', 'sincos'}

    Returns
    -------
    dict
        ``cp_x``, ``cp_y`` (the CP-shift estimate, direction cosines) with
        ``sigma_cp_x``, ``sigma_cp_y``; ``physical_x``, ``physical_y`` with
        ``sigma_physical_x``, ``sigma_physical_y``; ``corr_x``, ``corr_y``
        (correlation of c and p); ``chi2_x``, ``chi2_y``, ``ndof`` (per
        component); ``shape``; and the per-bin model parts ``cp_part_A``,
        ``cp_part_B``, ``physical_part_A``, ``physical_part_B``.

    Examples
    --------
    Three bins of A1 = 0.01 ⟨1/sinθ⟩ + 0.03, B1 = −0.002 ⟨1/sinθ⟩, exactly:

    >>> inv_sin, sigma = np.array([4.0, 2.0, 1.5]), np.full(3, 1e-3)
    >>> bins = {"cp_shape": inv_sin, "A1": 0.01 * inv_sin + 0.03, "B1": -0.002 * inv_sin,
    ...         "sigma_A1": sigma, "sigma_B1": sigma}
    >>> fit = decompose_first_harmonic(bins)
    >>> [round(fit[k], 9) for k in ("cp_x", "physical_x", "cp_y")], fit["ndof"]
    ([0.01, 0.03, -0.002], 1)
    """
    if shape not in _SHAPES:
        raise InputError(f"shape must be one of {_SHAPES}, not {shape!r}")
    cp_shape = np.asarray(by_zenith["cp_shape"], dtype=float)
    s = (np.ones_like(cp_shape) if shape == "flat"
         else np.asarray(by_zenith["mean_sin_cos"], dtype=float))
    design = np.column_stack([cp_shape, s])
    out = {"shape": shape}
    good = np.all(np.isfinite(design), axis=1)
    for comp, key in (("x", "A1"), ("y", "B1")):
        y = np.asarray(by_zenith[key], dtype=float)
        sig = np.asarray(by_zenith[f"sigma_{key}"], dtype=float)
        ok = good & np.isfinite(y) & np.isfinite(sig) & (sig > 0)
        if np.count_nonzero(ok) < 2:
            raise InputError("the decomposition needs at least two filled zenith bins")
        w = 1.0 / sig[ok] ** 2
        x = design[ok]
        normal = x.T @ (w[:, None] * x)
        cov = np.linalg.inv(normal)
        beta = cov @ (x.T @ (w * y[ok]))
        resid = y[ok] - x @ beta
        out[f"cp_{comp}"] = float(beta[0])
        out[f"physical_{comp}"] = float(beta[1])
        out[f"sigma_cp_{comp}"] = float(math.sqrt(cov[0, 0]))
        out[f"sigma_physical_{comp}"] = float(math.sqrt(cov[1, 1]))
        out[f"corr_{comp}"] = float(cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1]))
        out[f"chi2_{comp}"] = float(np.sum(w * resid ** 2))
        out["ndof"] = int(np.count_nonzero(ok) - 2)
        part = "A" if comp == "x" else "B"
        out[f"cp_part_{part}"] = beta[0] * cp_shape
        out[f"physical_part_{part}"] = beta[1] * s
    return out


# -------------------------------------------------------------------- study
def _true_shift(result, sim, which="after"):
    """Mean (reconstructed − true) direction cosines: the CP shift actually
    left in the calibrated (``after``) or raw (``before``) directions."""
    l = getattr(result, f"l_{which}")
    m = getattr(result, f"m_{which}")
    ok = getattr(result, f"ok_{which}")
    return float(np.mean(l[ok] - sim.l[ok])), float(np.mean(m[ok] - sim.m[ok]))


def _scenario(result, sim, edges, which="after"):
    l = getattr(result, f"l_{which}")
    m = getattr(result, f"m_{which}")
    ok = getattr(result, f"ok_{which}")
    bz = harmonics_by_zenith(l[ok], m[ok], edges)
    flat = decompose_first_harmonic(bz, "flat")
    sincos = decompose_first_harmonic(bz, "sincos")
    tx, ty = _true_shift(result, sim, which)
    return bz, {"true_cp_x": tx, "true_cp_y": ty,
                "flat": {k: v for k, v in flat.items() if not k.endswith(("_A", "_B"))},
                "sincos": {k: v for k, v in sincos.items() if not k.endswith(("_A", "_B"))},
                "_fits": (flat, sincos)}


def harmonics_study(output_dir, n_events: int = 1_000_000, seed: int = 1, *,
                    edges_deg=DEFAULT_EDGES_DEG) -> dict:
    """Part (b) of :func:`study` alone: ``harmonics_by_zenith.png`` in
    ``output_dir`` and its numbers (``paper_rms_ns``, ``scenarios``; the
    figure's path under ``figure``), the same as :func:`study` gives them.

    Examples
    --------
    >>> import os, tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     numbers = harmonics_study(tmp, n_events=3_000)
    ...     os.listdir(tmp), sorted(numbers["scenarios"])[:2]
    (['harmonics_by_zenith.png'], ['i_before', 'ii_after'])
    """
    from pathlib import Path

    from eascal.calib import CalibrationConfig, calibrate
    from eascal.calib.truth import offset_differences
    from eascal.geometry import ArrayGeometry
    from eascal.physics.geomagnetic import YANGBAJING, GeomagneticEfficiency
    from eascal.sim.simulation import SimulationConfig, simulate

    Path(output_dir).mkdir(parents=True, exist_ok=True)
    numbers: dict = {}
    paper = ArrayGeometry.square_grid(10, side=40.0)
    base = dict(n_events=n_events, jitter_ns=1.0)
    scen = {}
    sim_u = simulate(paper, SimulationConfig(**base, seed=seed))
    res_u = calibrate(sim_u.hits, paper)
    scen["i_before"] = _scenario(res_u, sim_u, edges_deg, "before")
    scen["ii_after"] = _scenario(res_u, sim_u, edges_deg, "after")
    sim_h = simulate(paper, SimulationConfig(**base, harmonics=((1, 0.05, 0.3),), seed=seed + 1))
    res_h = calibrate(sim_h.hits, paper)
    scen["iii_premodulated"] = _scenario(res_h, sim_h, edges_deg)
    eff = GeomagneticEfficiency.at_site(YANGBAJING, "2026-01-01")
    sim_g = simulate(paper, SimulationConfig(**base, efficiency=eff, seed=seed + 2))
    res_g = calibrate(sim_g.hits, paper)
    scen["iv_geomagnetic"] = _scenario(res_g, sim_g, edges_deg)
    res_ga = calibrate(sim_g.hits, paper, CalibrationConfig(premodulation="auto"))
    scen["iv_geomagnetic_auto"] = _scenario(res_ga, sim_g, edges_deg)
    scen["iv_geomagnetic_auto"][1]["premodulation_LM"] = [
        float(res_ga.premodulation["L"]), float(res_ga.premodulation["M"])]
    res_gs = calibrate(sim_g.hits, paper, CalibrationConfig(premodulation="auto",
                                                            premodulation_shape="sincos"))
    scen["iv_geomagnetic_auto_sincos"] = _scenario(res_gs, sim_g, edges_deg)
    scen["iv_geomagnetic_auto_sincos"][1]["premodulation_LM"] = [
        float(res_gs.premodulation["L"]), float(res_gs.premodulation["M"])]
    _, rms_gs = offset_differences(sim_g.true_offsets_ns, res_gs.offsets_ns, res_gs.ok)
    _, rms_ga = offset_differences(sim_g.true_offsets_ns, res_ga.offsets_ns, res_ga.ok)
    _, rms_g = offset_differences(sim_g.true_offsets_ns, res_g.offsets_ns, res_g.ok)
    _, rms_h = offset_differences(sim_h.true_offsets_ns, res_h.offsets_ns, res_h.ok)
    _, rms_u = offset_differences(sim_u.true_offsets_ns, res_u.offsets_ns, res_u.ok)
    numbers["paper_rms_ns"] = {"uniform": rms_u, "premodulated_none": rms_h,
                               "geomagnetic_none": rms_g, "geomagnetic_auto": rms_ga,
                               "geomagnetic_auto_sincos": rms_gs,
                               "floor_uniform": res_u.floor_ns,
                               "floor_geomagnetic_auto": res_ga.floor_ns,
                               "floor_geomagnetic_auto_sincos": res_gs.floor_ns}

    path = harmonics_figure(scen, Path(output_dir) / "harmonics_by_zenith.png")
    numbers["scenarios"] = {}
    for key, (bz, summary) in scen.items():
        entry = {k: v for k, v in summary.items() if k != "_fits"}
        entry["bins"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                         for k, v in bz.items()}
        numbers["scenarios"][key] = entry
    numbers["figure"] = path
    return numbers


#: The panels of harmonics_by_zenith.png: scenario → title.
HARMONICS_PANELS = {
    "i_before": "(i) before calibration",
    "ii_after": "(ii) after calibration",
    "iii_premodulated": "(iii) Sec. 3.2 sky, CP step with L = M = 0",
    "iv_geomagnetic": "(iv) Yangbajing geomagnetic, L = M = 0",
    "iv_geomagnetic_auto": "(iv′) geomagnetic, premodulation auto",
    "iv_geomagnetic_auto_sincos": "(iv″) geomagnetic, auto, sinθ cosθ shape"}


def harmonics_figure(scenarios: dict, path) -> str:
    """Draw the per-bin first harmonics of the scenarios of
    :func:`harmonics_study` as a 2 × 3 grid, legend and fit numbers outside
    the data (titles and one legend below the grid), fonts ≥ 9 pt; the path.

    Parameters
    ----------
    scenarios : dict
        Scenario (the keys of :data:`HARMONICS_PANELS`) → (bins of
        :func:`harmonics_by_zenith`, summary of the decomposition).
    path : path
        The PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    with plt.rc_context({"font.size": 10, "axes.titlesize": 10, "axes.labelsize": 10,
                         "xtick.labelsize": 9, "ytick.labelsize": 9, "legend.fontsize": 10}):
        fig, grid = plt.subplots(2, 3, figsize=(14.0, 8.6), constrained_layout=True)
        for ax, (key, title) in zip(grid.ravel(), HARMONICS_PANELS.items()):
            bz, summary = scenarios[key]
            flat, sincos = summary["_fits"]
            fit = sincos if key.startswith("iv") else flat
            th = bz["theta_mean_deg"]
            for comp, colour, dx in (("A", "C3", -0.4), ("B", "C0", 0.4)):
                ax.errorbar(th + dx, bz[f"{comp}1"], yerr=bz[f"sigma_{comp}1"], fmt="o",
                            ms=4, color=colour)
                ax.plot(th, fit[f"cp_part_{comp}"] + fit[f"physical_part_{comp}"], "-",
                        color=colour, lw=1.2)
                ax.plot(th, fit[f"cp_part_{comp}"], ":", color=colour, lw=1.2)
                ax.plot(th, fit[f"physical_part_{comp}"], "--", color=colour, lw=1.2)
            ax.axhline(0.0, color="k", lw=0.5)
            # The fit's numbers in the title, above the data, not over it.
            ax.set_title(f"{title}\nCP fit ({fit['shape']}): ({fit['cp_x']:+.4f} ± "
                         f"{fit['sigma_cp_x']:.4f}, {fit['cp_y']:+.4f} ± "
                         f"{fit['sigma_cp_y']:.4f})\ntrue CP: ({summary['true_cp_x']:+.4f}, "
                         f"{summary['true_cp_y']:+.4f})", loc="left")
        for ax in grid[1]:
            ax.set_xlabel("zenith θ (°, bin mean, reconstructed)")
        for ax in grid[:, 0]:
            ax.set_ylabel("first harmonic A1, B1")
        handles = [Line2D([], [], color="C3", marker="o", ls="none", label="A1 (x component)"),
                   Line2D([], [], color="C0", marker="o", ls="none", label="B1 (y component)"),
                   Line2D([], [], color="0.3", ls="-", label="fit: CP + physical part"),
                   Line2D([], [], color="0.3", ls=":", label="CP part (∝ ⟨1/sinθ⟩, Eq. 6)"),
                   Line2D([], [], color="0.3", ls="--", label="physical part")]
        fig.legend(handles=handles, loc="outside lower center", ncol=5, frameon=False)
        return _save_png(fig, path)


def _save_png(fig, path):
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def study(output_dir, n_events: int = 1_000_000, seed: int = 1, *,
          n_realistic: int = 300_000, edges_deg=DEFAULT_EDGES_DEG) -> dict:
    """Make the figures of docs/realism.md in ``output_dir`` and return their numbers.

    (a) ``bias_vs_distance.png``: per-detector found − true offset (both with
    zero mean) against the distance from the array centre, for
    ``n_realistic`` triggered :class:`~eascal.sim.simulation.ShowerRealism`
    showers (defaults: conical front 0.05 ns/m, thickness, NKG hits) on a
    10 × 10 grid over 150 × 150 m² with 1 ns jitter, calibrated with the plane
    fit and with the conical fit of the true slope, its core at the centroid
    and from the LDF fit (``core='ldf'``), and the latter with the thickness
    correction τ(ρ)/k (``front_thickness_ns``); the band is ± the floor. (a′) The
    same three calibrations (numbers only) without the front thickness.

    (b) ``harmonics_by_zenith.png``: A1, B1 per zenith bin on the paper's
    array (10 × 10 over 40 × 40 m², cos⁶θ, 1 ns jitter, ``n_events`` showers
    each) for (i) the raw data, (ii) after calibration, (iii) the Sec. 3.2
    sky (g1 = 0.05, φ1 = 0.3) after the CP step with L = M = 0 and (iv) the
    Yangbajing geomagnetic efficiency (IGRF, 2026-01-01; needs ``ppigrf``)
    after the same step, then with ``premodulation='auto'`` for the flat
    (iv′) and the sinθ cosθ shape (iv″), with the fitted CP and physical parts.

    Returns
    -------
    dict
        RMS(true − found), floor, bias slope, passes and wall time for plane,
        cone and cone with the LDF core (``realistic``; ``realistic_thin``
        without thickness); per scenario the
        decomposition (flat and sinθ cosθ shapes) beside the true CP shift
        (mean reconstructed − true cosines); the figure paths; wall time.

    Examples
    --------
    A small run (several seconds): the plane fit of conical fronts leaves a
    bias that grows with the distance from the centre.

    >>> import os, tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     numbers = study(tmp, n_events=1_000, n_realistic=1_000)
    ...     sorted(os.listdir(tmp))
    ['bias_vs_distance.png', 'harmonics_by_zenith.png']
    >>> plane = numbers["realistic"]["plane"]
    >>> plane["converged"], plane["n_calibrated"], round(plane["bias_slope_ns_per_m"], 2)
    (True, 100, 0.04)
    """
    from pathlib import Path

    from eascal.calib import calibrate, CalibrationConfig
    from eascal.geometry import ArrayGeometry
    from eascal.report.plotting import figure
    from eascal.reco.reconstruction import EventSelection
    from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate
    from eascal.calib.truth import offset_differences

    start = time.perf_counter()
    out_dir = Path(output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    numbers: dict = {"n_events": int(n_events), "n_realistic": int(n_realistic),
                     "seed": int(seed), "edges_deg": [float(e) for e in edges_deg]}

    # (a) realistic showers: plane against cone.
    geo = ArrayGeometry.square_grid(10, side=150.0)
    sim = simulate(geo, SimulationConfig(n_events=n_realistic, jitter_ns=1.0,
                                         realism=ShowerRealism(), seed=seed))
    xc, yc, _ = geo.centroid()
    dist = np.hypot(geo.x - xc, geo.y - yc)
    fig, (ax,) = figure(1, width=6.4, height=4.4)
    real = {"trigger_efficiency": sim.trigger_efficiency}

    def calibrated(sim_, sel):
        t = time.perf_counter()
        res = calibrate(sim_.hits, geo, CalibrationConfig(selection=sel))
        wall = time.perf_counter() - t
        diff, rms = offset_differences(sim_.true_offsets_ns, res.offsets_ns, res.ok)
        bias = -diff  # found − true, zero mean
        r = dist[res.ok]
        slope = float(np.polyfit(r, bias, 1)[0])
        return res, r, bias, {"rms_true_minus_found_ns": rms, "floor_ns": res.floor_ns,
                              "bias_slope_ns_per_m": slope, "passes": res.passes,
                              "converged": bool(res.converged),
                              "n_calibrated": int(res.ok.sum()), "wall_time_s": wall,
                              "wall_time_per_pass_s": wall / res.passes}

    cone = EventSelection(front_slope_ns_per_m=0.05)
    ldf = EventSelection(front_slope_ns_per_m=0.05, core="ldf")
    thick = EventSelection(front_slope_ns_per_m=0.05, core="ldf", front_thickness_ns=1.0)
    for name, sel, colour, marker in (("plane", EventSelection(), "C3", "o"),
                                      ("cone", cone, "C0", "s"),
                                      ("cone_ldf", ldf, "C2", "^"),
                                      ("cone_ldf_thickness", thick, "C4", "D")):
        res, r, bias, real[name] = calibrated(sim, sel)
        rms = real[name]["rms_true_minus_found_ns"]
        label = {"plane": "plane", "cone": "cone, centroid core", "cone_ldf": "cone, LDF core",
                 "cone_ldf_thickness": "cone, LDF core, thickness τ(ρ)/k"}
        ax.plot(r, bias, marker, ms=4, color=colour, alpha=0.75, ls="none",
                label=f"{label[name]}: RMS {rms:.3f} ns, floor {res.floor_ns:.3f} ns")
        if name == "cone":
            floor = res.floor_ns
    ax.axhspan(-floor, floor, color="0.8", alpha=0.7, label="± statistical floor (cone)")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("distance of the detector from the array centre (m)")
    ax.set_ylabel("found − true offset, zero mean (ns)")
    ax.set_title(f"ShowerRealism() defaults, 10×10 over 150×150 m², 1 ns jitter, "
                 f"{count(n_realistic)} showers", fontsize=9)
    ax.legend(fontsize=8)
    numbers["realistic"] = real
    path_a = _save_png(fig, out_dir / "bias_vs_distance.png")

    # (a') the same without the front thickness: the cone is then the exact
    # front, and what is left is the core's error.
    thin_realism = ShowerRealism(thickness_ns=0.0)
    sim_t = simulate(geo, SimulationConfig(n_events=n_realistic, jitter_ns=1.0,
                                           realism=thin_realism, seed=seed))
    numbers["realistic_thin"] = {name: calibrated(sim_t, sel)[3] for name, sel in (
        ("plane", EventSelection()), ("cone", cone), ("cone_ldf", ldf))}

    # (b) zenith-resolved first harmonic on the paper's array.
    harmonics = harmonics_study(out_dir, n_events, seed, edges_deg=edges_deg)
    path_b = harmonics.pop("figure")
    numbers.update(harmonics)
    numbers["figures"] = [path_a, path_b]
    numbers["wall_time_s"] = time.perf_counter() - start
    return numbers
