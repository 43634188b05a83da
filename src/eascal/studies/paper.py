"""``eascal paper``: every figure and number of He et al. (2007), regenerated
with the package's own simulator, reconstruction and calibration.

- Fig. 1 (Sec. 2.1): toy CPs (θ0, φ0) = (0.02, 0.4) and (0.20, 1.2) rad.
- Fig. 2 (Sec. 3.1): injected offsets, and offset − calibration with its RMS.
- Fig. 3: azimuth before calibration with the Eq. 7 fit, and after.
- Fig. 4: space angle between true and reconstructed directions, before/after.
- Fig. 5 (Sec. 3.2): the true pre-modulated azimuth with its fit, and the
  azimuth after the first calibration step fitted with Eq. 10-11.
- ``numbers.md`` / ``numbers.json``: each number the paper states beside the
  reproduced one, and agree/disagree.

The Sec. 3.1 offsets are Gaussian (RMS 3 ns) with their plane replaced by the
paper's CP, a = 3.97e-3, b = 7.34e-3, so that Fig. 3 can be compared number
for number.

Verdicts
--------
A row is of one of two kinds.

- *arithmetic*: a closed form evaluated on the paper's own constants (the
  zenith law's mode and ⟨1/sinθ⟩, θ0 and φ0 from a, b, p1 from the CP). It is
  deterministic; it agrees when it rounds to the digits the paper prints.
- *reproduced*: a number measured on a simulation. Each has a null
  distribution, the sampling distribution of the number when the
  implementation is right (an :class:`eascal.studies.verdicts.Null`), and disagrees
  when its p-value under that distribution is below
  :data:`~eascal.studies.verdicts.FALSE_ALARM_RATE`, i.e. when it falls outside the
  acceptance region the row reports. A correct
  implementation therefore disagrees on a given row with probability
  FALSE_ALARM_RATE, whatever the number of showers.

The nulls (:mod:`eascal.studies.verdicts`) are Gaussian (two-sided z), Rice and the
offset-normal angle for harmonic amplitudes and phases (Gaussian harmonic
vectors, right at any signal-to-noise ratio), Rayleigh for a first harmonic
that should vanish, a generalised χ² for RMS(true − found) against the
statistical floor, and the exact law of the sample mean of the heavy-tailed
1/sinθ. Use :func:`paper_checks` for the verdicts alone (no figures) and
:func:`reproduce` for everything.
"""

from __future__ import annotations

import functools
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from eascal.calib import calibrate, CalibrationConfig
from eascal.frame import C_M_PER_NS, space_angle, wrap_azimuth
from eascal.physics.cp_modulation import (cp_azimuth_pdf_integrated,
                                          cp_azimuth_pdf_integrated_first_order)
from eascal.physics.harmonics import azimuthal_harmonics, fit_harmonics_binned
from eascal.sim.scenarios import PAPER_EVENTS, PAPER_PREMODULATION, paper_config, paper_geometry
from eascal.sim.simulation import draw_offsets, simulate, toy_characteristic_plane
from eascal.textformat import count
from eascal.calib.truth import offset_differences
from eascal.studies.verdicts import (FALSE_ALARM_RATE, FloorRms, Gaussian, HarmonicPhase, InverseSineMean,
                       Null, Rayleigh, Rice, first_harmonic_sigma_after_cp_step)
from eascal.physics.zenith import ZenithLaw

#: The CP of the paper's Sec. 3.1 simulation (mean reconstructed cosines).
PAPER_CP = (3.97e-3, 7.34e-3)
TOY_CPS = ((0.02, 0.4), (0.20, 1.2))
#: The paper's zenith law (Sec. 2.1): pdf ∝ cos⁶θ sinθ on [0, π/2].
PAPER_LAW = ZenithLaw(p=6.0)


@dataclass(frozen=True)
class Rounding:
    """An arithmetic row: the value agrees when it rounds to the paper's
    printed number, i.e. lies within half a unit of its last digit.

    Examples
    --------
    >>> Rounding(3.44, 0.005).describe()
    "rounds to the paper's digits (± 0.005)"
    """

    printed: float
    half_unit: float

    def describe(self):
        return f"rounds to the paper's digits (± {self.half_unit:.2g})"


# -------------------------------------------------------- rows of the table
@dataclass
class Check:
    """One number of the paper beside its reproduction and the verdict.

    Examples
    --------
    An arithmetic row agrees within half a unit; a reproduced one at 3.5 σ
    of a Gaussian null does not (p < FALSE_ALARM_RATE):

    >>> row = Check("x", "1.0", 1.04, 1.0, Rounding(1.0, 0.05), "closed form")
    >>> row.kind, row.agree, row.low, row.high
    ('arithmetic', True, 0.95, 1.05)
    >>> row = Check("y", "0", 3.5, 0.0, Gaussian(0.0, 1.0), "simulated")
    >>> row.kind, row.agree, round(row.p_value, 6), row.to_dict()["distribution"]
    ('reproduced', False, 0.000465, 'Gaussian, σ = 1')
    """

    quantity: str
    paper: str
    reproduced: float
    expected: float
    null: Null | Rounding = field(repr=False)
    source: str
    kind: str = field(init=False)
    low: float = field(init=False)
    high: float = field(init=False)
    p_value: float | None = field(init=False)
    agree: bool = field(init=False)

    def __post_init__(self):
        if isinstance(self.null, Rounding):
            self.kind, self.p_value = "arithmetic", None
            self.low = self.null.printed - self.null.half_unit
            self.high = self.null.printed + self.null.half_unit
            self.agree = bool(self.low <= self.reproduced <= self.high)
        else:
            self.kind = "reproduced"
            self.p_value = self.null.p_value(self.reproduced)
            self.low, self.high = (float(v) for v in self.null.acceptance())
            self.agree = bool(self.p_value >= FALSE_ALARM_RATE)

    def to_dict(self) -> dict:
        return {"quantity": self.quantity, "kind": self.kind, "paper": self.paper,
                "reproduced": float(self.reproduced), "expected": float(self.expected),
                "low": None if np.isinf(self.low) else self.low, "high": self.high,
                "p_value": self.p_value, "distribution": self.null.describe(),
                "agree": self.agree, "source": self.source}


# ----------------------------------------------------------------- Fig. 1
def offsets_with_plane(geometry, a, b, seed, spread_ns=3.0):
    """Gaussian offsets whose least-squares plane over the detectors is the CP
    (a, b): with every unit hit, this is the CP of every event (Eq. 3).

    Examples
    --------
    The fitted slopes are −(a, b)/c:

    >>> g = paper_geometry()
    >>> off = offsets_with_plane(g, 3.97e-3, 7.34e-3, seed=1)
    >>> design = np.column_stack([np.ones_like(g.x), g.x, g.y])
    >>> (np.linalg.lstsq(design, off, rcond=None)[0][1:] * C_M_PER_NS).round(9).tolist()
    [-0.00397, -0.00734]
    """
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


def _phase_null(mean, g_true, fit, i=0) -> HarmonicPhase:
    """Phase null of harmonic i of a binned fit: κ = g_true/σ, with σ the
    tangential error σ(φ) g of the fit."""
    return HarmonicPhase(mean, g_true / (fit.sigma_phases[i] * fit.amplitudes[i]))


@dataclass
class ToyRun:
    """One Sec. 2.1 toy: the CP, the harmonic orders fitted and the fit.

    Examples
    --------
    >>> run = run_toys(2000, seed=1)[1]
    >>> run.theta0, run.phi0, run.orders, run.fit.n_events
    (0.2, 1.2, (1, 2, 3), 2000)
    """

    theta0: float
    phi0: float
    orders: tuple
    toy: object
    fit: object


def run_toys(n_events: int, seed: int) -> list[ToyRun]:
    """The two toy CPs of Fig. 1, fitted with harmonic 1 and 1-3.

    Examples
    --------
    >>> [(run.theta0, run.orders) for run in run_toys(2000, seed=1)]
    [(0.02, (1,)), (0.2, (1, 2, 3))]
    """
    runs = []
    for (theta0, phi0), orders in zip(TOY_CPS, ((1,), (1, 2, 3))):
        toy = toy_characteristic_plane(n_events, theta0, phi0, seed=seed)
        runs.append(ToyRun(theta0, phi0, orders, toy,
                           fit_harmonics_binned(toy.phi_reconstructed, orders=orders)))
    return runs


def toy_exact_pdf(run: ToyRun, law: ZenithLaw = PAPER_LAW):
    """Eq. 5 integrated over the zenith law for the toy's CP.

    Examples
    --------
    A density: its mean over [0, 2π) is 1/2π.

    >>> pdf = toy_exact_pdf(run_toys(2000, seed=1)[0])
    >>> round(float(np.mean(pdf(np.linspace(0, 2 * np.pi, 720, endpoint=False)))) * 2 * np.pi, 6)
    1.0
    """
    return lambda phi: cp_azimuth_pdf_integrated(phi, run.theta0, run.phi0, law)


@functools.cache
def toy_exact_harmonics(theta0: float, phi0: float, orders: tuple, law: ZenithLaw = PAPER_LAW):
    """g_n of Eq. 5 integrated over the law for a toy CP (deterministic, so
    computed once per CP however many seeds are checked).

    Examples
    --------
    For the small CP, close to Eq. 7's sinθ0⟨1/sinθ⟩ = 0.0687:

    >>> [round(g, 4) for g in toy_exact_harmonics(0.02, 0.4, (1,))]
    [0.0687]
    """
    return _harmonics_of_pdf(lambda phi: cp_azimuth_pdf_integrated(phi, theta0, phi0, law), orders)


def toy_checks(runs, law: ZenithLaw = PAPER_LAW) -> list[Check]:
    """Fig. 1: each fitted harmonic against the exact Eq. 5, the phase
    against φ0, and for the small CP the first-order Eq. 7.

    Examples
    --------
    >>> rows = toy_checks(run_toys(2000, seed=1))
    >>> len(rows), rows[0].quantity, all(row.kind == "reproduced" for row in rows)
    (7, 'Fig. 1, CP (0.02, 0.4): g1', True)
    """
    checks = []
    for run in runs:
        fit, cp = run.fit, f"CP ({run.theta0}, {run.phi0})"
        g_exact = toy_exact_harmonics(run.theta0, run.phi0, run.orders, law)
        for i, (n, g, sg, g_ex) in enumerate(zip(run.orders, fit.amplitudes,
                                                  fit.sigma_amplitudes, g_exact)):
            checks.append(Check(f"Fig. 1, {cp}: g{n}",
                                "Eq. 7 for g1" if n == 1 else "\"higher harmonics needed\"",
                                g, g_ex, Rice(g_ex, sg), "binned fit vs Eq. 5 integrated (exact)"))
        checks.append(Check(f"Fig. 1, {cp}: phase −φ1 = φ0", f"{run.phi0}", -fit.phases[0],
                            run.phi0, _phase_null(run.phi0, g_exact[0], fit), "binned fit"))
        if run.theta0 == TOY_CPS[0][0]:
            eq7 = np.sin(run.theta0) * law.mean_inv_sin
            checks.append(Check(f"Fig. 1, {cp}: g1 vs Eq. 7", "fit agrees with Eq. 7",
                                fit.amplitudes[0], eq7, Rice(eq7, fit.sigma_amplitudes[0]),
                                "Eq. 7 with ⟨1/sinθ⟩ = 35π/32"))
    return checks


# ---------------------------------------------------- zenith-law numbers
def arithmetic_checks(law: ZenithLaw = PAPER_LAW) -> list[Check]:
    """The numbers that are closed forms on the paper's own constants.

    Examples
    --------
    >>> rows = arithmetic_checks()
    >>> len(rows), all(row.agree for row in rows), round(float(rows[1].reproduced), 4)   # 35π/32
    (5, True, 3.4361)
    """
    a_p, b_p = PAPER_CP
    return [
        Check("mode of the zenith pdf ∝ cos⁶θ sinθ (deg)", "~22", float(np.degrees(law.mode)),
              22.0, Rounding(22.0, 0.5), "exact: arctan(1/√6)"),
        Check("⟨1/sinθ⟩ of cos⁶θ sinθ", "3.44", law.mean_inv_sin, 3.44, Rounding(3.44, 0.005),
              "exact: 35π/32"),
        Check("θ0 from a = 3.97e-3, b = 7.34e-3 (Eq. 4)", "8.3e-3 rad",
              float(np.arcsin(np.hypot(a_p, b_p))), 8.3e-3, Rounding(8.3e-3, 0.05e-3), "Eq. 4"),
        Check("φ0 from a, b (Eq. 4)", "1.07 rad", float(np.arctan2(b_p, a_p)), 1.07,
              Rounding(1.07, 0.005), "Eq. 4"),
        Check("p1 = sinθ0⟨1/sinθ⟩ for the paper's CP", "0.029",
              float(np.hypot(a_p, b_p) * law.mean_inv_sin), 0.029, Rounding(0.029, 0.0005),
              "Eq. 7"),
    ]


# ---------------------------------------------------------- Sec. 3.1
@dataclass
class Sec31Run:
    """The Sec. 3.1 simulation with the paper's CP, calibrated.

    Examples
    --------
    >>> run = run_sec31(2000, seed=1)
    >>> run.phi_before.size, run.fit_before.orders, run.space_angle_after.size
    (2000, (1,), 2000)
    """

    geometry: object
    offsets: np.ndarray
    sim: object
    result: object
    phi_before: np.ndarray
    phi_after: np.ndarray
    fit_before: object
    fit_after: object
    space_angle_before: np.ndarray
    space_angle_after: np.ndarray


def _space_angles(l, m, ok, sim):
    n = np.sqrt(np.maximum(1 - l ** 2 - m ** 2, 0))
    return space_angle(l, m, n, sim.l, sim.m, sim.n)[ok]


def run_sec31(n_events: int, seed: int) -> Sec31Run:
    """Simulate Sec. 3.1 (offsets with the paper's CP) and calibrate.

    Examples
    --------
    The CP found is the injected one within its error:

    >>> cp = run_sec31(2000, seed=1).result.characteristic_plane
    >>> [bool(abs(cp[k] - v) < 4 * cp[f"sigma_{k}"]) for k, v in zip("ab", PAPER_CP)]
    [True, True]
    """
    geometry = paper_geometry()
    offsets = offsets_with_plane(geometry, *PAPER_CP, seed)
    sim = simulate(geometry, paper_config(n_events=n_events, seed=seed), offsets_ns=offsets)
    r = calibrate(sim.hits, geometry, CalibrationConfig())
    phi_before = wrap_azimuth(np.arctan2(r.m_before, r.l_before)[r.ok_before])
    phi_after = wrap_azimuth(np.arctan2(r.m_after, r.l_after)[r.ok_after])
    return Sec31Run(geometry, offsets, sim, r, phi_before, phi_after,
                    fit_harmonics_binned(phi_before, orders=(1,)),
                    fit_harmonics_binned(phi_after, orders=(1,)),
                    _space_angles(r.l_before, r.m_before, r.ok_before, sim),
                    _space_angles(r.l_after, r.m_after, r.ok_after, sim))


def _rms_check(quantity, paper, result, true_offsets, source) -> Check:
    """RMS(true − found) against the floor of the result (its CP and
    residual terms), under :class:`FloorRms`."""
    _, rms = offset_differences(true_offsets, result.offsets_ns, result.ok)
    terms = result.floor_terms_ns()
    null = FloorRms(terms["cp"], terms["residual"], int(result.ok.sum()) - 3)
    return Check(quantity, paper, rms, terms["total"], null, source)


def sec31_checks(run: Sec31Run, law: ZenithLaw = PAPER_LAW) -> list[Check]:
    """Sec. 3.1 and Fig. 2-4: the simulated zenith law, the CP, the RMS
    against the floor, the azimuth before and after, the space angle.

    Examples
    --------
    >>> rows = sec31_checks(run_sec31(2000, seed=1))
    >>> len(rows), all(row.agree for row in rows)
    (8, True)
    """
    a_p, b_p = PAPER_CP
    r, sim = run.result, run.sim
    checks = [Check("⟨1/sinθ⟩ of the simulated showers", "3.44",
                    float(np.mean(1 / np.sin(sim.theta))), law.mean_inv_sin,
                    InverseSineMean(sim.theta.size, law.p, law.mean_inv_sin),
                    "sample mean vs 35π/32")]
    cp = r.characteristic_plane
    for name, cosine, paper in (("a", "l", a_p), ("b", "m", b_p)):
        checks.append(Check(f"CP {name} = ⟨{cosine}'⟩ of the uncalibrated data", f"{paper:.3g}",
                            cp[name], paper, Gaussian(paper, cp[f"sigma_{name}"]),
                            f"injected CP; σ = std({cosine}')/√N"))

    scale = np.sqrt(PAPER_EVENTS / sim.theta.size)  # the floor scales as 1/√N
    rms = _rms_check("RMS of offset − calibration (ns)", "< 2.3e-2 for 10⁶ showers", r,
                     run.offsets, "")
    rms.source = (f"floor of this run; the paper's 0.023 ns scaled by √(10⁶/N) = {scale:.2f} "
                  f"is exceeded with probability {rms.null.sf(0.023 * scale):.2f}")
    checks.append(rms)

    p1 = np.hypot(a_p, b_p) * law.mean_inv_sin
    fit = run.fit_before
    checks.append(Check("Fig. 3: p1 before calibration", "compatible with 0.029",
                        fit.amplitudes[0], p1, Rice(p1, fit.sigma_amplitudes[0]),
                        "Eq. 7 with the injected CP and ⟨1/sinθ⟩ = 35π/32"))
    phi0 = float(np.arctan2(b_p, a_p))
    checks.append(Check("Fig. 3: p2 before calibration (rad)", "compatible with φ0 = 1.07",
                        -fit.phases[0], phi0, _phase_null(phi0, p1, fit), "φ0 of the injected CP"))
    h_after = azimuthal_harmonics(run.phi_after, orders=(1,))[0]
    sigma_after = first_harmonic_sigma_after_cp_step(r.l_after[r.ok_after], r.m_after[r.ok_after])
    checks.append(Check("Fig. 3: g1 after calibration", "modulation disappears",
                        h_after.amplitude, 0.0, Rayleigh(sigma_after),
                        "unbinned g1; σ of a CP-stepped azimuth, std(2cosφ − ⟨1/sinθ⟩l)/√N"))

    # Fig. 4 as a number: after calibration the directions are shifted from
    # the truth by the error of the CP alone. A CP step sets the mean
    # calibrated cosines to (L, M) = 0, so that shift is minus the sample
    # mean of the true (l, m): Gaussian per component with the CP error.
    ok = r.ok_after
    shift = np.hypot(np.mean(r.l_after[ok] - sim.l[ok]), np.mean(r.m_after[ok] - sim.m[ok]))
    ratio = np.median(run.space_angle_after) / np.median(run.space_angle_before)
    checks.append(Check("Fig. 4: direction shift left after calibration (rad)",
                        "much closer after", float(shift), 0.0,
                        Rayleigh(float(np.hypot(cp["sigma_a"], cp["sigma_b"]) / np.sqrt(2))),
                        f"|⟨(l, m) − (l, m)_true⟩| after; before it is θ0 = "
                        f"{np.hypot(a_p, b_p):.2g}; median space angle after / before = "
                        f"{ratio:.3f}"))
    return checks


# ---------------------------------------------------------- Sec. 3.2
@dataclass
class Sec32Run:
    """The Sec. 3.2 pre-modulated simulation, calibrated with the first CP
    step alone and with the pre-modulation step.

    Examples
    --------
    >>> run = run_sec32(2000, 1, offsets_with_plane(paper_geometry(), *PAPER_CP, seed=1))
    >>> run.fit_true.orders, run.phi_step.size, round(run.k, 1)     # k ≈ 0.26 (Eq. 11)
    ((1, 2), 2000, 0.3)
    """

    sim: object
    offsets: np.ndarray
    first_step: object
    auto: object
    phi_step: np.ndarray
    fit_true: object
    fit_step: object
    k: float


def run_sec32(n_events: int, seed: int, offsets) -> Sec32Run:
    """Simulate Sec. 3.2 (seed + 1, the Sec. 3.1 offsets) and calibrate
    without and with the pre-modulation step.

    Examples
    --------
    >>> run = run_sec32(2000, 1, offsets_with_plane(paper_geometry(), *PAPER_CP, seed=1))
    >>> run.first_step.config.premodulation, run.auto.config.premodulation
    ('none', 'auto')
    """
    geometry = paper_geometry()
    sim = simulate(geometry, paper_config(premodulated=True, n_events=n_events, seed=seed + 1),
                   offsets_ns=offsets)
    first_step = calibrate(sim.hits, geometry, CalibrationConfig(premodulation="none"))
    auto = calibrate(sim.hits, geometry, CalibrationConfig(premodulation="auto"))
    phi_true = wrap_azimuth(np.arctan2(sim.m, sim.l))
    phi_step = wrap_azimuth(np.arctan2(first_step.m_after, first_step.l_after)[first_step.ok_after])
    s = np.sin(sim.theta)
    return Sec32Run(sim, offsets, first_step, auto, phi_step,
                    fit_harmonics_binned(phi_true, orders=(1, 2)),
                    fit_harmonics_binned(phi_step, orders=(1, 2)),
                    float(1 - 0.5 * s.mean() * (1 / s).mean()))


def sec32_checks(run: Sec32Run) -> list[Check]:
    """Sec. 3.2 and Fig. 5: the harmonics after the first step against
    Eq. 10-11 for the injected sky, and the RMS with the pre-modulation step.

    Examples
    --------
    >>> run = run_sec32(2000, 1, offsets_with_plane(paper_geometry(), *PAPER_CP, seed=1))
    >>> rows = sec32_checks(run)
    >>> len(rows), all(row.agree for row in rows)
    (4, True)
    """
    (_, g1, phi1), (_, g2, _) = PAPER_PREMODULATION
    fit, step = run.fit_step, run.first_step
    # The step removes the sample mean of (l, m), and with it most of the
    # sampling noise of the first harmonic (see first_harmonic_sigma_after_cp_step);
    # the second harmonic keeps its own.
    sigma1 = first_harmonic_sigma_after_cp_step(step.l_after[step.ok_after],
                                                step.m_after[step.ok_after])
    g1_step = run.k * g1
    checks = [Check("Fig. 5: g1' after the first step", "g1' = g1[1 − ½⟨sinθ⟩⟨1/sinθ⟩]",
                    fit.amplitudes[0], g1_step, Rice(g1_step, sigma1),
                    f"Eq. 11 for the injected g1 = {g1}, k of the sample; σ of a CP-stepped "
                    "azimuth"),
              Check("Fig. 5: g2 after the first step", "g2 unchanged", fit.amplitudes[1], g2,
                    Rice(g2, fit.sigma_amplitudes[1]), f"injected g2 = {g2}; σ of the fit"),
              Check("Fig. 5: φ1 after the first step (rad)", "same phase φ1", fit.phases[0], phi1,
                    HarmonicPhase(phi1, g1_step / sigma1), f"injected φ1 = {phi1}")]
    checks.append(_rms_check("Sec. 3.2: RMS of offset − calibration with pre-modulation step (ns)",
                             "results very similar to Sec. 3.1", run.auto, run.offsets,
                             "floor of this run, with the pre-modulation term"))
    return checks


def paper_checks(n_events: int = PAPER_EVENTS, seed: int = 1) -> list[Check]:
    """Every row of ``numbers.json``, without the figures.

    Examples
    --------
    >>> rows = paper_checks(2000, seed=1)
    >>> len(rows), sorted({row.kind for row in rows})
    (24, ['arithmetic', 'reproduced'])
    """
    checks = toy_checks(run_toys(n_events, seed)) + arithmetic_checks()
    sec31 = run_sec31(n_events, seed)
    checks += sec31_checks(sec31)
    offsets = sec31.offsets
    del sec31  # the hits of one simulation at a time
    return checks + sec32_checks(run_sec32(n_events, seed, offsets))


# ----------------------------------------------------------------- figures
def _fig1(out, runs, law):
    from eascal.report.plotting import azimuth_panel, figure, fit_text, save

    fig, axes = figure(2)
    for ax, run in zip(axes, runs):
        predicted_g1 = np.sin(run.theta0) * law.mean_inv_sin
        azimuth_panel(ax, run.fit, f"Sec. 2.1 toy: θ0 = {run.theta0} rad, φ0 = {run.phi0} rad",
                      label="reconstructed azimuth",
                      prediction=toy_exact_pdf(run, law),
                      prediction_label="Eq. 5 integrated over θ (exact)",
                      text=fit_text(run.fit) + f"\nEq. 7: g1 = sinθ0⟨1/sinθ⟩ = {predicted_g1:.4f}, "
                      f"φ1 = −φ0 = {-run.phi0:+.3f} rad")
    save(fig, out / "fig1_toy_cp")


def _fig2(out, run: Sec31Run):
    from eascal.report.plotting import figure, save

    r, offsets = run.result, run.offsets
    ok = r.ok
    truth = offsets - offsets[ok].mean()
    diff_ok, rms = offset_differences(offsets, r.offsets_ns, ok)
    diff = np.full(offsets.size, np.nan)
    diff[ok] = diff_ok
    fig, (ax1, ax2) = figure(2)
    ids = run.geometry.detector_id
    ax1.bar(ids, truth, width=0.8, color="C0")
    ax1.set_xlabel("detector id")
    ax1.set_ylabel("injected offset Δ (ns, mean 0)")
    ax1.set_title("Sec. 3.1: systematic offsets put into the times", fontsize=10)
    ax2.bar(ids[ok], diff[ok] * 1e3, width=0.8, color="C2")
    ax2.axhline(0, color="k", lw=0.5)
    ax2.set_xlabel("detector id")
    ax2.set_ylabel("offset − calibration (ps)")
    ax2.set_title(f"RMS = {rms * 1e3:.1f} ps, floor {r.floor_ns * 1e3:.1f} ps "
                  f"({run.sim.theta.size:.0e} showers)", fontsize=10)
    save(fig, out / "fig2_offsets")


def _fig3(out, run: Sec31Run, law):
    from eascal.report.plotting import azimuth_panel, figure, save

    cp = run.result.characteristic_plane
    fit_before, fit_after = run.fit_before, run.fit_after
    h_after = azimuthal_harmonics(run.phi_after, orders=(1,))[0]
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


def _fig4(out, run: Sec31Run):
    from eascal.report.plotting import figure, save

    fig, (ax1, ax2) = figure(2)
    for ax, angles, title in ((ax1, run.space_angle_before, "before calibration"),
                              (ax2, run.space_angle_after, "after calibration")):
        deg = np.degrees(angles)
        ax.hist(deg, bins=100, range=(0, np.quantile(deg, 0.995)), color="C0")
        ax.set_xlabel("space angle true–reconstructed (deg)")
        ax.set_ylabel("showers per bin")
        ax.set_title(f"{title}: median {np.median(deg):.3f}°", fontsize=10)
    save(fig, out / "fig4_space_angle")


def _fig5(out, run: Sec32Run):
    from eascal.report.plotting import azimuth_panel, figure, fit_text, save

    k = run.k
    (g1, g2), (p1, p2) = run.fit_true.amplitudes, run.fit_true.phases
    eq10 = lambda phi: (1 + k * g1 * np.cos(phi + p1) + g2 * np.cos(2 * phi + p2)) / (2 * np.pi)
    fig, (ax1, ax2) = figure(2)
    azimuth_panel(ax1, run.fit_true, "Sec. 3.2: true pre-modulated azimuth", label="true azimuth",
                  text=fit_text(run.fit_true))
    azimuth_panel(ax2, run.fit_step, "after the first calibration step (CP with ⟨l⟩ = ⟨m⟩ = 0)",
                  prediction=eq10, prediction_label="Eq. 10-11 from the true fit",
                  text=fit_text(run.fit_step) + f"\nEq. 11: g1' = k g1 = {k * g1:.4f} (k = {k:.3f})")
    save(fig, out / "fig5_premodulation")


def reproduce(output, n_events: int = PAPER_EVENTS, seed: int = 1, log=print) -> dict:
    """Regenerate Fig. 1-5 and the numbers of the paper into ``output``.

    Parameters
    ----------
    output : path-like
        Directory for the figures (PNG and PDF), ``numbers.json`` and
        ``numbers.md``; created if missing.
    n_events : int, optional
        Showers of each simulation (the paper's 10⁶ by default).
    seed : int, optional
        Seed of the toys and of Sec. 3.1; Sec. 3.2 uses seed + 1.
    log : callable, optional
        Receives progress lines.

    Returns
    -------
    dict
        The numbers as written to ``numbers.json``.

    Examples
    --------
    >>> import os, tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     numbers = reproduce(tmp, 2000, log=lambda line: None)
    ...     files = sorted(os.listdir(tmp))
    >>> len(files), files[-2:], numbers["n_events"]
    (12, ['numbers.json', 'numbers.md'], 2000)
    """
    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    law = PAPER_LAW

    toys = run_toys(n_events, seed)
    _fig1(out, toys, law)
    checks = toy_checks(toys, law) + arithmetic_checks(law)
    del toys
    log(f"  Fig. 1 done ({time.perf_counter() - t_start:.0f} s)")

    sec31 = run_sec31(n_events, seed)
    log(f"  Sec. 3.1 simulated and calibrated in {sec31.result.passes} passes "
        f"({time.perf_counter() - t_start:.0f} s)")
    _fig2(out, sec31)
    _fig3(out, sec31, law)
    _fig4(out, sec31)
    checks += sec31_checks(sec31, law)
    offsets = sec31.offsets
    del sec31
    log(f"  Fig. 2-4 done ({time.perf_counter() - t_start:.0f} s)")

    sec32 = run_sec32(n_events, seed, offsets)
    _fig5(out, sec32)
    checks += sec32_checks(sec32)
    del sec32
    log(f"  Fig. 5 done ({time.perf_counter() - t_start:.0f} s)")

    numbers = {"n_events": n_events, "seed": seed, "wall_time_s": time.perf_counter() - t_start,
               "false_alarm_rate": FALSE_ALARM_RATE,
               "premodulation": [list(h) for h in PAPER_PREMODULATION],
               "checks": [c.to_dict() for c in checks]}
    (out / "numbers.json").write_text(json.dumps(numbers, indent=2, allow_nan=False))
    (out / "numbers.md").write_text(_markdown(numbers))
    return numbers


def _interval(c) -> str:
    if c["low"] is None:
        return f"≤ {c['high']:.4g}"
    if c["kind"] == "arithmetic":
        return f"{0.5 * (c['low'] + c['high']):.4g} ± {0.5 * (c['high'] - c['low']):.2g}"
    return f"[{c['low']:.4g}, {c['high']:.4g}]"


def _markdown(numbers) -> str:
    alpha = numbers["false_alarm_rate"]
    verdict = lambda c: "agree" if c["agree"] else "**disagree**"
    reproduced = [c for c in numbers["checks"] if c["kind"] == "reproduced"]
    arithmetic = [c for c in numbers["checks"] if c["kind"] == "arithmetic"]
    lines = [f"# The paper's numbers, reproduced ({count(numbers['n_events'])} showers, seed "
             f"{numbers['seed']})", "",
             "## Reproduced on the simulations", "",
             f"Each number is compared with the paper's, or with the statistical floor, under its "
             f"sampling distribution when the implementation is right (column distribution). It "
             f"disagrees when its p-value is below the false-alarm rate α = {alpha:g}, i.e. "
             f"outside the acceptance region: a correct implementation disagrees on a row with "
             f"probability {alpha:g}, on one of the {len(reproduced)} with probability "
             f"{1 - (1 - alpha) ** len(reproduced):.2g}.", "",
             "| quantity | paper | reproduced | expected | acceptance | p-value | distribution "
             "| agree | source |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in reproduced:
        lines.append(f"| {c['quantity']} | {c['paper']} | {c['reproduced']:.5g} | "
                     f"{c['expected']:.5g} | {_interval(c)} | {c['p_value']:.2g} | "
                     f"{c['distribution']} | {verdict(c)} | {c['source']} |")
    lines += ["", "## Arithmetic on the paper's own constants", "",
              "Closed forms evaluated exactly; no sampling. Each agrees when it rounds to the "
              "digits the paper prints.", "",
              "| quantity | paper | computed | agrees within | agree | source |",
              "| --- | --- | --- | --- | --- | --- |"]
    for c in arithmetic:
        lines.append(f"| {c['quantity']} | {c['paper']} | {c['reproduced']:.5g} | "
                     f"{_interval(c)} | {verdict(c)} | {c['source']} |")
    n_rep = sum(c["agree"] for c in reproduced)
    n_ari = sum(c["agree"] for c in arithmetic)
    lines += ["", f"{n_rep} of {len(reproduced)} reproduced and {n_ari} of {len(arithmetic)} "
              "arithmetic numbers agree.", ""]
    return "\n".join(lines)
