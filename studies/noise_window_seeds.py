"""Readout-window noise: RMS(true − found)/floor and the angular resolution over seeds.

Reproduces docs/realism.md, "Readout-window noise". Each run simulates realistic showers
(``--front plane`` on the 10 × 10 grid, 15 m apart, or the KM2A-like preset's cone with
``--km2a``) with noise at RATE Hz per detector uniform over a 10 µs readout window centred on
the trigger, calibrates with the given options and prints, per seed and as a mean over the
seeds, RMS(true − found)/result.floor_ns (eascal.calib.truth.offset_differences), whether it
converged (and the pass at which a stall froze its hit selection:
eascal.calib.steps.freeze_decisions), and the 68 % containment of the space angle between
the reconstructed (with the found offsets and the same selection) and the true directions. ``--reference`` also runs the
same showers without noise, calibrated and reconstructed with ``--reference-options``.

Run (about 1 min for the grid at the documented size)::

    .venv/bin/python studies/noise_window_seeds.py --rate 1000 --noise-window 300
    .venv/bin/python studies/noise_window_seeds.py --rate 10000 --noise-window 300 --reject-sigma 4
    .venv/bin/python studies/noise_window_seeds.py --km2a --rate 2000 --events 50000 \\
        --noise-window 1000 --reject-sigma 3 --reject-iterations 20 --front-slope 0.05 \\
        --min-event-hits 20 --max-chi2-ndf 10 --time-resolution 3 --reference
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from eascal import ArrayGeometry, arrays
from eascal.calib import CalibrationConfig, calibrate
from eascal.calib.truth import offset_differences
from eascal.frame import space_angle
from eascal.reco.reconstruction import reconstruct
from eascal.reco.selection import EventSelection
from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate

READOUT_NS = 10_000.0


def run(geometry, realism, n_events, seed, selection, solver):
    """(RMS/floor, converged, 68 % space angle (deg), passes, flagged, RMS (ns),
    floor (ns), the pass the decisions were frozen at or None) of one run."""
    sim = simulate(geometry, SimulationConfig(n_events=n_events, jitter_ns=1.0, seed=seed,
                                              realism=realism))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(sim.hits, geometry, CalibrationConfig(selection=selection,
                                                                 solver=solver))
    _, rms = offset_differences(sim.true_offsets_ns, result.offsets_ns, result.ok)
    fits = reconstruct(sim.hits, geometry, np.nan_to_num(result.offsets_ns), used=result.ok,
                       selection=selection, weights=None)
    ok = fits.ok
    angle = np.degrees(space_angle(fits.l[ok], fits.m[ok], fits.n[ok], sim.l[ok], sim.m[ok],
                                   sim.n[ok]))
    return (rms / result.floor_ns, result.converged, float(np.quantile(angle, 0.68)),
            result.passes, len(result.flagged), rms, result.floor_ns, result.decisions_frozen_at)


def selection_of(text):
    return EventSelection(**eval(f"dict({text})")) if text else EventSelection()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--km2a", action="store_true", help="the KM2A-like preset, cone fronts")
    p.add_argument("--rate", type=float, default=1000.0, help="noise, Hz per detector")
    p.add_argument("--events", type=int, default=20_000)
    p.add_argument("--seeds", type=int, default=3, help="seeds 1..SEEDS")
    p.add_argument("--noise-window", type=float)
    p.add_argument("--reject-sigma", type=float)
    p.add_argument("--reject-iterations", type=int, default=3)
    p.add_argument("--front-slope", type=float)
    p.add_argument("--min-event-hits", type=int, default=3)
    p.add_argument("--max-chi2-ndf", type=float)
    p.add_argument("--time-resolution", type=float, default=1.0)
    p.add_argument("--solver", default="iterate")
    p.add_argument("--thickness", type=float, default=1.0,
                   help="τ0 of the simulated front thickness, ns (ShowerRealism's default 1; "
                   "0: a thin plane front)")
    p.add_argument("--reference", action="store_true",
                   help="also the same showers without noise")
    p.add_argument("--reference-options", default="",
                   help="EventSelection keywords of the noiseless reference, e.g. "
                   "'front_slope_ns_per_m=0.05' (default: the same as the noisy runs')")
    args = p.parse_args(argv)

    selection = EventSelection(
        noise_window_ns=args.noise_window, reject_sigma=args.reject_sigma,
        reject_iterations=args.reject_iterations, front_slope_ns_per_m=args.front_slope,
        min_event_hits=args.min_event_hits, max_chi2_ndf=args.max_chi2_ndf,
        time_resolution_ns=args.time_resolution)
    reference = selection_of(args.reference_options) if args.reference_options else selection
    if args.km2a:
        geometry, front = arrays.km2a_like(), {}
    else:
        geometry, front = ArrayGeometry.square_grid(10, side=135.0), {"front": "plane"}
    front["thickness_ns"] = args.thickness
    noisy = ShowerRealism(noise_rate_hz=args.rate, noise_window_ns=READOUT_NS, **front)
    clean = ShowerRealism(noise_rate_hz=0.0, **front)
    rows = {"noisy": []}
    if args.reference:
        rows["noiseless"] = []
    start = time.perf_counter()
    for seed in range(1, args.seeds + 1):
        rows["noisy"].append(run(geometry, noisy, args.events, seed, selection, args.solver))
        print(f"seed {seed} noisy:     RMS/floor {rows['noisy'][-1][0]:.2f} converged "
              f"{rows['noisy'][-1][1]} 68% angle {rows['noisy'][-1][2]:.3f} deg passes "
              f"{rows['noisy'][-1][3]} noisy flags {rows['noisy'][-1][4]} frozen at "
              f"{rows['noisy'][-1][7]}", flush=True)
        if args.reference:
            rows["noiseless"].append(run(geometry, clean, args.events, seed, reference,
                                         args.solver))
            print(f"seed {seed} noiseless: RMS/floor {rows['noiseless'][-1][0]:.2f} converged "
                  f"{rows['noiseless'][-1][1]} 68% angle {rows['noiseless'][-1][2]:.3f} deg",
                  flush=True)
    for name, r in rows.items():
        ratio = np.array([x[0] for x in r])
        angle = np.array([x[2] for x in r])
        print(f"{name}: mean RMS/floor {ratio.mean():.2f} ± {ratio.std(ddof=1) / np.sqrt(ratio.size):.2f} (seeds: "
              f"{', '.join(f'{v:.2f}' for v in ratio)}), converged "
              f"{sum(x[1] for x in r)}/{len(r)}, mean 68% angle {angle.mean():.3f} deg, "
              f"RMS {np.mean([x[5] for x in r]):.3f} ns, floor {np.mean([x[6] for x in r]):.3f} ns")
    if args.reference:
        ratio = np.mean([x[2] for x in rows["noisy"]]) / np.mean([x[2] for x in rows["noiseless"]])
        print(f"angular resolution noisy/noiseless: {ratio:.2f}")
        clean = np.array([x[5] / y[6] for x, y in zip(rows["noisy"], rows["noiseless"])])
        print(f"noisy RMS / noiseless floor: mean {clean.mean():.2f}")
    print(f"{time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
