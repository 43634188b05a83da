"""``eascal demo``: the paper's scenarios simulated, calibrated and compared
with the truth in one table.

Rows: Sec. 3.1 (uniform azimuth), and Sec. 3.2 (pre-modulated azimuth)
calibrated without and with the pre-modulation step. For each: the true CP of
the uncalibrated data and the one found, the RMS over detectors of the true
minus found offsets (both with zero mean) beside the statistical floor, the
first harmonic of the reconstructed azimuth before and after, the passes and
the wall time of the calibration.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np

from eascal.calib import calibrate, CalibrationConfig, CalibrationResult
from eascal.sim.scenarios import PAPER_GRID, paper_config, paper_geometry
from eascal.sim.simulation import Simulation, simulate
from eascal.calib.truth import offset_differences
from eascal.textformat import count, deg


@dataclass(frozen=True)
class Comparison:
    """A calibration compared with the truth of its simulation.

    With the RMS and the floor of the paper's Sec. 3.1, 0.023 and 0.018 ns:

    >>> c = Comparison(true_cp=(0.0032, 1.1), found_cp=(0.0031, 1.1), rms_ns=0.023, floor_ns=0.018)
    >>> round(c.rms_ns / c.floor_ns, 2)
    1.28
    """

    true_cp: tuple[float, float]     # θ0, φ0 (rad) of the uncalibrated data
    found_cp: tuple[float, float]
    rms_ns: float                    # RMS(true − found), both gauged to zero mean
    floor_ns: float


def compare(sim: Simulation, result: CalibrationResult) -> Comparison:
    """Truth against result: offsets over the calibrated detectors, CP over
    the events fitted in the first pass (a_true = ⟨l' − l⟩, Eq. 4).

    >>> from eascal import ArrayGeometry, SimulationConfig
    >>> geometry = ArrayGeometry.square_grid(3, side=20.0)
    >>> sim = simulate(geometry, SimulationConfig(n_events=2_000, seed=2))
    >>> c = compare(sim, calibrate(sim.hits, geometry, CalibrationConfig(min_hits=10)))
    >>> round(c.true_cp[0] * 1e3, 1), round(c.found_cp[0] * 1e3, 1)     # θ0, mrad
    (18.3, 19.4)
    >>> round(c.rms_ns, 3), round(c.floor_ns, 3)
    (0.211, 0.191)
    """
    _, rms = offset_differences(sim.true_offsets_ns, result.offsets_ns, result.ok)
    sel = result.ok_before
    a = float(np.mean(result.l_before[sel] - sim.l[sel]))
    b = float(np.mean(result.m_before[sel] - sim.m[sel]))
    cp = result.characteristic_plane
    return Comparison(true_cp=(float(np.arcsin(np.hypot(a, b))), float(np.mod(np.arctan2(b, a), 2 * np.pi))),
                      found_cp=(cp["theta0_rad"], cp["phi0_rad"]),
                      rms_ns=rms, floor_ns=result.floor_ns)


def _cp(cp) -> str:
    """θ0 in mrad and φ0 in degrees, each with its unit, 19 columns."""
    theta0, phi0 = cp
    return f"{theta0 * 1e3:6.2f} mrad {deg(math.degrees(phi0), 4):>7}"


def _harmonic(h) -> str:
    return f"{h.amplitude:.4f}±{h.sigma_amplitude:.4f} (P={h.rayleigh_probability:.2g})"


def run_demo(n_events: int = 1_000_000, seed: int = 1, out=print) -> list[tuple]:
    """Run the three calibrations and print the table; returns its rows.

    Each row is (scenario, :class:`Comparison`, CalibrationResult, wall time):

    >>> lines = []
    >>> rows = run_demo(n_events=2_000, out=lines.append)
    >>> [(label, result.passes) for label, _, result, _ in rows]
    [('Sec. 3.1 uniform φ', 2), ('Sec. 3.2 pre-modulated, none', 2), ('Sec. 3.2 pre-modulated, auto', 5)]
    >>> print(lines[0])
    eascal demo: 2,000 showers on 10 × 10 units over 40 × 40 m², ..., seed 1
    """
    geometry = paper_geometry()
    rows = []
    # The scenario as paper_config declares it, not re-typed.
    (units, side), config = PAPER_GRID, paper_config(n_events=n_events, seed=seed)
    power = f"{config.zenith_index:g}".translate(str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻"))
    out(f"eascal demo: {count(n_events)} showers on {units} × {units} units over {side:g} × "
        f"{side:g} m², zenith pdf ∝ cos{power}θ sinθ, "
        f"{config.offset_distribution.capitalize()} offsets (RMS {config.offset_spread_ns:g} ns), "
        f"{config.jitter_ns:g} ns jitter, seed {seed}")
    # Compile the kernels on a small sample first (cached on disk: only the
    # first run on a machine pays), so that the times below are the work.
    t = time.perf_counter()
    small = simulate(geometry, paper_config(premodulated=True, n_events=2000, seed=seed))
    with warnings.catch_warnings():  # a 2000-shower sample says nothing worth a warning
        warnings.simplefilter("ignore")
        calibrate(small.hits, geometry, CalibrationConfig(premodulation="auto", min_events=2))
    out(f"  kernels ready in {time.perf_counter() - t:.1f} s (compiled once, then cached)")
    runs = [("Sec. 3.1 uniform φ", False, "none"),
            ("Sec. 3.2 pre-modulated, none", True, "none"),
            ("Sec. 3.2 pre-modulated, auto", True, "auto")]
    sims = {}
    for label, premodulated, mode in runs:
        if premodulated not in sims:
            t = time.perf_counter()
            sims[premodulated] = simulate(geometry, paper_config(premodulated=premodulated,
                                                                 n_events=n_events, seed=seed))
            out(f"  simulated {'Sec. 3.2' if premodulated else 'Sec. 3.1'}: "
                f"{count(sims[premodulated].hits.n_hits)} hits in {time.perf_counter() - t:.1f} s")
        sim = sims[premodulated]
        t = time.perf_counter()
        result = calibrate(sim.hits, geometry, CalibrationConfig(premodulation=mode))
        elapsed = time.perf_counter() - t
        c = compare(sim, result)
        rows.append((label, c, result, elapsed))

    header = (f"{'scenario':<30} {'CP true θ0, φ0':>19} {'CP found θ0, φ0':>19} "
              f"{'RMS(true−found)':>16} {'floor':>9} {'g1 before':>26} {'g1 after':>26} "
              f"{'passes':>6} {'time':>7}")
    out("")
    out(header)
    out("-" * len(header))
    for label, c, r, elapsed in rows:
        out(f"{label:<30} {_cp(c.true_cp)} {_cp(c.found_cp)} "
            f"{c.rms_ns:13.4f} ns {c.floor_ns:6.4f} ns {_harmonic(r.harmonics_before[0]):>26} "
            f"{_harmonic(r.harmonics_after[0]):>26} {r.passes:>6} {elapsed:5.1f} s")
    out("")
    out("RMS(true−found) is over detectors, both offset sets with zero mean; floor = RMS of the "
        "per-detector σ (docs/conventions.md §4). When the CP term dominates, RMS/floor is distributed as "
        "√(χ²₂/2): it exceeds 1.27 (the paper's 0.023 vs 0.018 ns) in 20% of samples, 2 in 2%.")
    out("With pre-modulation, g1 after calibration is the true g1 = 0.05 (the azimuth is "
        "physically modulated); with 'none' the CP step wrongly removes ⟨l⟩, ⟨m⟩ (Eq. 9) and "
        "the offsets are biased.")
    return rows
