"""``eascal paper``: every figure and number of He et al. (2007), regenerated
with the package's own simulator, reconstruction and calibration.

- Fig. 1 (Sec. 2.1): toy CPs (θ0, φ0) = (0.02, 0.4) and (0.20, 1.2) rad.
- Fig. 2 (Sec. 3.1): injected offsets, and offset − calibration with its RMS.
- Fig. 3: azimuth before calibration with the Eq. 7 fit, and after.
- Fig. 4: space angle between true and reconstructed directions, before/after.
- Fig. 5 (Sec. 3.2): the true pre-modulated azimuth with its fit, and the
  azimuth after the first calibration step fitted with Eq. 10-11.
- ``numbers.md`` / ``numbers.json``: each number the paper states beside the
  reproduced one, the tolerance the statistics give, and agree/disagree.

The Sec. 3.1 offsets are Gaussian (RMS 3 ns) with their plane replaced by the
paper's CP, a = 3.97e-3, b = 7.34e-3, so that Fig. 3 can be compared number
for number.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from eascal.calib import calibrate, CalibrationConfig
from eascal.frame import C_M_PER_NS, space_angle, wrap_azimuth
from eascal.physics.harmonics import (azimuthal_harmonics, cp_azimuth_pdf_integrated,
                        cp_azimuth_pdf_integrated_first_order, fit_harmonics_binned)
from eascal.sim.scenarios import PAPER_EVENTS, PAPER_PREMODULATION, paper_config, paper_geometry
from eascal.sim.simulation import draw_offsets, simulate, toy_characteristic_plane
from eascal.calib.truth import offset_differences
from eascal.physics.zenith import ZenithLaw

#: The CP of the paper's Sec. 3.1 simulation (mean reconstructed cosines).
PAPER_CP = (3.97e-3, 7.34e-3)
TOY_CPS = ((0.02, 0.4), (0.20, 1.2))


@dataclass
class Check:
    """One number of the paper beside its reproduction."""

    quantity: str
    paper: str
    reproduced: float
    expected: float
    tolerance: float
    source: str
    agree: bool = field(init=False)
    upper_bound: bool = False

    def __post_init__(self):
        if self.upper_bound:
            self.agree = bool(self.reproduced < self.expected)
        else:
            self.agree = bool(abs(self.reproduced - self.expected) <= self.tolerance)

    def to_dict(self) -> dict:
        return {"quantity": self.quantity, "paper": self.paper, "reproduced": self.reproduced,
                "expected": self.expected, "tolerance": self.tolerance,
                "upper_bound": self.upper_bound, "agree": self.agree, "source": self.source}


def offsets_with_plane(geometry, a, b, seed, spread_ns=3.0):
    """Gaussian offsets whose least-squares plane over the detectors is the CP
    (a, b): with every unit hit, this is the CP of every event (Eq. 3)."""
    off = draw_offsets(geometry.n_detectors, spread_ns, "gaussian", seed)
    design = np.column_stack([np.ones_like(geometry.x), geometry.x, geometry.y])
    coef, *_ = np.linalg.lstsq(design, off, rcond=None)
    return off - design @ coef - (a * geometry.x + b * geometry.y) / C_M_PER_NS


def _harmonics_of_pdf(pdf, orders):
    """g_n of a density on [0, 2π) by quadrature (for the exact Eq. 5 curve)."""
    phi = np.linspace(0, 2 * np.pi, 4096, endpoint=False)
    f = pdf(phi)
    f = f / f.mean()
    return [float(np.hypot(2 * np.mean(f * np.cos(n * phi)), 2 * np.mean(f * np.sin(n * phi))))
            for n in orders]


def reproduce(output, n_events: int = PAPER_EVENTS, seed: int = 1, log=print) -> dict:
    """Regenerate Fig. 1-5 and the numbers of the paper into ``output``.

    Returns the numbers as written to ``numbers.json``.
    """
    from eascal.report.plotting import azimuth_panel, figure, fit_text, save

    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    law = ZenithLaw(p=6.0)
    checks: list[Check] = []
    scale = np.sqrt(PAPER_EVENTS / n_events)  # statistical errors scale as 1/√N

    # ---------------------------------------------------------------- Fig. 1
    fig, axes = figure(2)
    for ax, (theta0, phi0), orders in zip(axes, TOY_CPS, ((1,), (1, 2, 3))):
        toy = toy_characteristic_plane(n_events, theta0, phi0, seed=seed)
        fit = fit_harmonics_binned(toy.phi_reconstructed, orders=orders)
        predicted_g1 = np.sin(theta0) * law.mean_inv_sin
        exact = lambda phi, t0=theta0, p0=phi0: cp_azimuth_pdf_integrated(phi, t0, p0, law)
        azimuth_panel(ax, fit, f"Sec. 2.1 toy: θ0 = {theta0} rad, φ0 = {phi0} rad",
                      label="reconstructed azimuth",
                      prediction=exact, prediction_label="Eq. 5 integrated over θ (exact)",
                      text=fit_text(fit) + f"\nEq. 7: g1 = sinθ0⟨1/sinθ⟩ = {predicted_g1:.4f}, "
                      f"φ1 = −φ0 = {-phi0:+.3f}")
        g_exact = _harmonics_of_pdf(exact, orders)
        for n, g, sg, g_ex in zip(orders, fit.amplitudes, fit.sigma_amplitudes, g_exact):
            checks.append(Check(f"Fig. 1, CP ({theta0}, {phi0}): g{n}",
                                "Eq. 7 for g1" if n == 1 else "\"higher harmonics needed\"",
                                g, g_ex, 3 * sg, "binned fit vs Eq. 5 integrated (exact)"))
        checks.append(Check(f"Fig. 1, CP ({theta0}, {phi0}): phase −φ1 = φ0", f"{phi0}",
                            -fit.phases[0], phi0, 3 * fit.sigma_phases[0], "binned fit"))
        if theta0 == TOY_CPS[0][0]:
            checks.append(Check("Fig. 1, CP (0.02, 0.4): g1 vs Eq. 7", "fit agrees with Eq. 7",
                                fit.amplitudes[0], predicted_g1, 3 * fit.sigma_amplitudes[0],
                                "Eq. 7 with ⟨1/sinθ⟩ = 35π/32"))
    save(fig, out / "fig1_toy_cp")
    log(f"  Fig. 1 done ({time.perf_counter() - t_start:.0f} s)")

    # ---------------------------------------------------- zenith-law numbers
    mode_deg = float(np.degrees(law.mode))
    checks.append(Check("mode of the zenith pdf ∝ cos⁶θ sinθ (deg)", "~22", mode_deg, 22.0, 0.5,
                        "exact: arctan(1/√6); paper rounds to 22"))
    checks.append(Check("⟨1/sinθ⟩ of cos⁶θ sinθ", "3.44", law.mean_inv_sin, 3.44, 0.005,
                        "exact: 35π/32; paper rounds to 3 digits"))
    a_p, b_p = PAPER_CP
    checks.append(Check("θ0 from a = 3.97e-3, b = 7.34e-3 (Eq. 4)", "8.3e-3 rad",
                        float(np.arcsin(np.hypot(a_p, b_p))), 8.3e-3, 0.05e-3, "Eq. 4"))
    checks.append(Check("φ0 from a, b (Eq. 4)", "1.07 rad", float(np.arctan2(b_p, a_p)), 1.07,
                        0.005, "Eq. 4"))
    checks.append(Check("p1 = sinθ0⟨1/sinθ⟩ for the paper's CP", "0.029",
                        float(np.hypot(a_p, b_p) * law.mean_inv_sin), 0.029, 0.0005, "Eq. 7"))

    # ---------------------------------------------------------- Sec. 3.1
    geometry = paper_geometry()
    offsets = offsets_with_plane(geometry, a_p, b_p, seed)
    sim = simulate(geometry, paper_config(n_events=n_events, seed=seed), offsets_ns=offsets)
    result = calibrate(sim.hits, geometry, CalibrationConfig())
    log(f"  Sec. 3.1 simulated and calibrated in {result.passes} passes "
        f"({time.perf_counter() - t_start:.0f} s)")
    ok = result.ok
    truth = offsets - offsets[ok].mean()
    diff_ok, rms = offset_differences(offsets, result.offsets_ns, ok)
    diff = np.full(offsets.size, np.nan)
    diff[ok] = diff_ok
    s_theta = np.sin(sim.theta)
    checks.append(Check("⟨1/sinθ⟩ of the simulated showers", "3.44", float((1 / s_theta).mean()),
                        law.mean_inv_sin, 4 * float((1 / s_theta).std()) / np.sqrt(n_events),
                        "sample mean vs 35π/32; 4 sample σ (the variance is infinite: "
                        "σ grows slowly with N)"))
    cp = result.characteristic_plane
    for name, value, sigma, paper in (("a", cp["a"], cp["sigma_a"], a_p),
                                      ("b", cp["b"], cp["sigma_b"], b_p)):
        checks.append(Check(f"CP {name} = ⟨{'l' if name == 'a' else 'm'}'⟩ of the uncalibrated "
                            "data", f"{paper:.3g}", value, paper, 3 * sigma,
                            "injected CP; σ = std(l')/√N (CONVENTIONS §4)"))
    checks.append(Check("RMS of offset − calibration (ns)", "< 2.3e-2 for 10⁶ showers", rms,
                        0.023 * scale, 0.0, f"floor here {result.floor_ns:.4f} ns; bound "
                        f"scaled by √(10⁶/N) = {scale:.2f}", upper_bound=True))

    fig, (ax1, ax2) = figure(2)
    ids = geometry.detector_id
    ax1.bar(ids, truth, width=0.8, color="C0")
    ax1.set_xlabel("detector id")
    ax1.set_ylabel("injected offset Δ (ns, mean 0)")
    ax1.set_title("Sec. 3.1: systematic offsets put into the times", fontsize=10)
    ax2.bar(ids[ok], diff[ok] * 1e3, width=0.8, color="C2")
    ax2.axhline(0, color="k", lw=0.5)
    ax2.set_xlabel("detector id")
    ax2.set_ylabel("offset − calibration (ps)")
    ax2.set_title(f"RMS = {rms * 1e3:.1f} ps, floor {result.floor_ns * 1e3:.1f} ps "
                  f"({n_events:.0e} showers)", fontsize=10)
    save(fig, out / "fig2_offsets")

    # ---------------------------------------------------------------- Fig. 3
    phi_before = wrap_azimuth(np.arctan2(result.m_before, result.l_before)[result.ok_before])
    phi_after = wrap_azimuth(np.arctan2(result.m_after, result.l_after)[result.ok_after])
    fit_before = fit_harmonics_binned(phi_before, orders=(1,))
    fit_after = fit_harmonics_binned(phi_after, orders=(1,))
    h_after = azimuthal_harmonics(phi_after, orders=(1,))[0]
    s0 = np.hypot(cp["a"], cp["b"])
    fig, (ax1, ax2) = figure(2)
    eq7 = lambda phi: cp_azimuth_pdf_integrated_first_order(phi, np.arcsin(s0), cp["phi0_rad"],
                                                             law.mean_inv_sin)
    azimuth_panel(ax1, fit_before, "before calibration", prediction=eq7,
                  prediction_label="Eq. 7 with the measured CP",
                  text=f"p1 = {fit_before.amplitudes[0]:.4f} ± {fit_before.sigma_amplitudes[0]:.4f}"
                  f"\np2 = φ0 = {-fit_before.phases[0]:.3f} ± {fit_before.sigma_phases[0]:.3f} rad"
                  f"\nχ²/ndof = {fit_before.chi2:.1f}/{fit_before.ndof}")
    azimuth_panel(ax2, fit_after, "after calibration",
                  text=f"g1 = {h_after.amplitude:.4f} ± {h_after.sigma_amplitude:.4f}"
                  f"\nRayleigh P = {h_after.rayleigh_probability:.2f}")
    save(fig, out / "fig3_azimuth")
    p1_expected = s0 * (1 / s_theta).mean()
    checks.append(Check("Fig. 3: p1 before calibration", "compatible with 0.029",
                        fit_before.amplitudes[0], p1_expected,
                        3 * fit_before.sigma_amplitudes[0],
                        "Eq. 7 with the measured CP and the sample ⟨1/sinθ⟩"))
    checks.append(Check("Fig. 3: p2 before calibration (rad)", "compatible with φ0 = 1.07",
                        -fit_before.phases[0], float(np.arctan2(b_p, a_p)),
                        3 * fit_before.sigma_phases[0], "φ0 of the injected CP"))
    checks.append(Check("Fig. 3: Rayleigh probability of g1 after calibration",
                        "modulation disappears", h_after.rayleigh_probability, 1.0, 0.999,
                        "agree when P > 1e-3 (no significant first harmonic)"))

    # ---------------------------------------------------------------- Fig. 4
    before = space_angle(result.l_before, result.m_before,
                         np.sqrt(np.maximum(1 - result.l_before ** 2 - result.m_before ** 2, 0)),
                         sim.l, sim.m, sim.n)[result.ok_before]
    after = space_angle(result.l_after, result.m_after,
                        np.sqrt(np.maximum(1 - result.l_after ** 2 - result.m_after ** 2, 0)),
                        sim.l, sim.m, sim.n)[result.ok_after]
    fig, (ax1, ax2) = figure(2)
    for ax, angles, title in ((ax1, before, "before calibration"), (ax2, after, "after calibration")):
        deg = np.degrees(angles)
        ax.hist(deg, bins=100, range=(0, np.quantile(deg, 0.995)), color="C0")
        ax.set_xlabel("space angle true–reconstructed (deg)")
        ax.set_ylabel("showers per bin")
        ax.set_title(f"{title}: median {np.median(deg):.3f}°", fontsize=10)
    save(fig, out / "fig4_space_angle")
    checks.append(Check("Fig. 4: median space angle after / before", "much closer after",
                        float(np.median(after) / np.median(before)), 0.0, 0.5,
                        "agree when the median shrinks by more than half"))
    del sim, result
    log(f"  Fig. 2-4 done ({time.perf_counter() - t_start:.0f} s)")

    # ---------------------------------------------------------------- Fig. 5
    sim = simulate(geometry, paper_config(premodulated=True, n_events=n_events, seed=seed + 1),
                   offsets_ns=offsets)
    first_step = calibrate(sim.hits, geometry, CalibrationConfig(premodulation="none"))
    auto = calibrate(sim.hits, geometry, CalibrationConfig(premodulation="auto"))
    phi_true = wrap_azimuth(np.arctan2(sim.m, sim.l))
    phi_step = wrap_azimuth(np.arctan2(first_step.m_after, first_step.l_after)[first_step.ok_after])
    fit_true = fit_harmonics_binned(phi_true, orders=(1, 2))
    fit_step = fit_harmonics_binned(phi_step, orders=(1, 2))
    s = np.sin(sim.theta)
    k = 1 - 0.5 * s.mean() * (1 / s).mean()
    (g1, g2), (p1, p2) = fit_true.amplitudes, fit_true.phases
    eq10 = lambda phi: (1 + k * g1 * np.cos(phi + p1) + g2 * np.cos(2 * phi + p2)) / (2 * np.pi)
    fig, (ax1, ax2) = figure(2)
    azimuth_panel(ax1, fit_true, "Sec. 3.2: true pre-modulated azimuth", label="true azimuth",
                  text=fit_text(fit_true))
    azimuth_panel(ax2, fit_step, "after the first calibration step (CP with ⟨l⟩ = ⟨m⟩ = 0)",
                  prediction=eq10, prediction_label="Eq. 10-11 from the true fit",
                  text=fit_text(fit_step) + f"\nEq. 11: g1' = k g1 = {k * g1:.4f} (k = {k:.3f})")
    save(fig, out / "fig5_premodulation")
    # g1' and k·g1 are measured on the same showers: their difference is the
    # fluctuation of the CP shift left by the first step, ⟨1/sinθ⟩·std(l)/√N.
    shift_sigma = float((1 / s).mean() * np.std(sim.l) / np.sqrt(n_events))
    for label, i, expected, paper in (("g1' after the first step", 0, k * g1,
                                       "g1' = g1[1 − ½⟨sinθ⟩⟨1/sinθ⟩]"),
                                      ("g2 after the first step", 1, g2, "g2 unchanged")):
        checks.append(Check(f"Fig. 5: {label}", paper, fit_step.amplitudes[i], expected,
                            3 * np.hypot(fit_step.sigma_amplitudes[i], shift_sigma),
                            "fit after the first step vs Eq. 10-11 from the fit of the true "
                            "azimuth; 3σ of the fit ⊕ the CP-shift fluctuation"))
    checks.append(Check("Fig. 5: φ1 after the first step (rad)", "same phase φ1",
                        fit_step.phases[0], p1,
                        3 * np.hypot(fit_step.sigma_phases[0], shift_sigma / (k * g1)),
                        "fit after the first step vs the fit of the true azimuth"))
    _, rms_auto = offset_differences(offsets, auto.offsets_ns, auto.ok)
    checks.append(Check("Sec. 3.2: RMS of offset − calibration with pre-modulation step (ns)",
                        "results very similar to Sec. 3.1", rms_auto, 2.63 * auto.floor_ns, 0.0,
                        f"floor {auto.floor_ns:.4f} ns; bound 2.63 floor: P(√(χ²₂/2) > 2.63) "
                        "= 1e-3", upper_bound=True))
    log(f"  Fig. 5 done ({time.perf_counter() - t_start:.0f} s)")

    numbers = {"n_events": n_events, "seed": seed, "wall_time_s": time.perf_counter() - t_start,
               "premodulation": [list(h) for h in PAPER_PREMODULATION],
               "checks": [c.to_dict() for c in checks]}
    (out / "numbers.json").write_text(json.dumps(numbers, indent=2, allow_nan=False))
    (out / "numbers.md").write_text(_markdown(numbers))
    return numbers


def _markdown(numbers) -> str:
    lines = [f"# The paper's numbers, reproduced ({numbers['n_events']:,} showers, seed "
             f"{numbers['seed']})", "",
             "| quantity | paper | reproduced | expected | tolerance | agree | source |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for c in numbers["checks"]:
        tol = f"< {c['expected']:.4g}" if c["upper_bound"] else f"± {c['tolerance']:.2g}"
        lines.append(f"| {c['quantity']} | {c['paper']} | {c['reproduced']:.5g} | "
                     f"{c['expected']:.5g} | {tol} | {'agree' if c['agree'] else '**disagree**'} | "
                     f"{c['source']} |")
    n_agree = sum(c["agree"] for c in numbers["checks"])
    lines += ["", f"{n_agree} of {len(numbers['checks'])} agree. Tolerances are 3 standard "
              "errors of the reproduced value unless the row says otherwise; rounding of the "
              "paper's printed digits where the comparison is exact.", ""]
    return "\n".join(lines)
