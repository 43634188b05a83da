"""The noisy KM2A-like preset: convergence, RMS(true − found)/floor and the angular resolution.

Issue 11's case: ``eascal.arrays.km2a_like()`` (5,216 detectors 15 m apart), eascal's
realistic showers (``ShowerRealism`` with its defaults: a 0.05 ns/m cone behind which the
earliest of k particles arrives, NKG densities, cores over the array plus 100 m), 1 ns
jitter, true offsets RMS 3 ns, and noise at RATE Hz per detector uniform over a 10 µs
readout window centred on the trigger (``eascal simulate --realistic --noise-rate RATE
--readout-window 10000``). Each seed is simulated with and without the noise (the same
seed: the same offsets, other showers) and calibrated with every recipe of ``RECIPES``
(or those of ``--only``) at the same settings; each run prints RMS(true − found) against
result.floor_ns (eascal.calib.truth.offset_differences), whether it converged and in how
many passes, the pass its decisions were frozen at (eascal.calib.steps.freeze_decisions),
the 68 % containment of the space angle between the directions reconstructed with the
found offsets (and the learned profile, the same selection) and the true ones, and its
wall time; then the means over the seeds with their standard errors, and the noisy run's
angular resolution over the noiseless one's with the same recipe.

Run time on the project's machine (2 cores shared with other jobs): at 5·10⁴ showers a
noisy run takes 3–3.5 min and a noiseless one 1–1.5 min, so the four runs of docs/realism.md
(one seed, two recipes) 9 min; at 2·10⁵ about four times that::

    .venv/bin/python studies/km2a_noise.py --events 50000 --seeds 1 --only 'profile tilt' cone
    .venv/bin/python studies/km2a_noise.py --events 200000 --seeds 2 --only 'profile tilt'
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from eascal import arrays
from eascal.calib import CalibrationConfig, calibrate
from eascal.calib.truth import offset_differences
from eascal.frame import space_angle
from eascal.reco.reconstruction import reconstruct
from eascal.reco.selection import EventSelection
from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate

READOUT_NS = 10_000.0
OFFSETS_RMS_NS = 3.0

#: The noise handling of every recipe: the densest 400 ns of the readout (KM2A's
#: trigger window; it holds a 120 m footprint at any zenith), a 4σ robust rejection
#: (up to 20 rounds) of the ~4 noise hits left in it, and a χ²/ndf ≤ 10 cut at the
#: front's time resolution of ~3 ns (1 ns jitter and the first-particle delay) for the
#: events whose fit the noise still spoils (released once the offsets stall).
NOISE = {"noise_window_ns": 400.0, "reject_sigma": 4.0, "reject_iterations": 20,
         "max_chi2_ndf": 10.0, "time_resolution_ns": 3.0}

#: name → EventSelection keywords besides NOISE (eascal calibrate's flags).
RECIPES = {
    "cone": {"front_slope_ns_per_m": 0.05},                               # --front-slope 0.05
    "profile": {"front_profile": "learn"},                                # --front-profile learn
    "profile tilt": {"front_profile": "learn", "front_profile_mode": "tilt"},
}


def run(geometry, realism, n_events, seed, selection):
    """One simulation and calibration: a dict of the numbers printed."""
    start = time.perf_counter()
    sim = simulate(geometry, SimulationConfig(n_events=n_events, jitter_ns=1.0, seed=seed,
                                              offset_spread_ns=OFFSETS_RMS_NS, realism=realism))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(sim.hits, geometry, CalibrationConfig(selection=selection))
    _, rms = offset_differences(sim.true_offsets_ns, result.offsets_ns, result.ok)
    applied = selection
    if result.front_profile is not None:
        from dataclasses import replace

        applied = replace(selection, front_profile=result.front_profile)
    fits = reconstruct(sim.hits, geometry, np.nan_to_num(result.offsets_ns), used=result.ok,
                       selection=applied)
    ok = fits.ok
    angle = np.degrees(space_angle(fits.l[ok], fits.m[ok], fits.n[ok], sim.l[ok], sim.m[ok],
                                   sim.n[ok]))
    return {"floors": rms / result.floor_ns, "rms_ns": rms, "floor_ns": result.floor_ns,
            "converged": result.converged, "passes": result.passes,
            "frozen": result.decisions_frozen_at, "angle68_deg": float(np.quantile(angle, 0.68)),
            "seconds": time.perf_counter() - start}


def mean_error(values):
    values = np.asarray(values, dtype=float)
    error = values.std(ddof=1) / np.sqrt(values.size) if values.size > 1 else np.nan
    return f"{values.mean():.3f} ± {error:.3f}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--events", type=int, default=50_000)
    p.add_argument("--seeds", type=int, default=2, help="seeds 1..SEEDS")
    p.add_argument("--rate", type=float, default=2000.0, help="noise, Hz per detector")
    p.add_argument("--only", nargs="+", choices=tuple(RECIPES), help="these recipes only")
    p.add_argument("--no-reference", action="store_true", help="skip the noiseless runs")
    args = p.parse_args(argv)

    geometry = arrays.km2a_like()
    cases = {"noisy": ShowerRealism(noise_rate_hz=args.rate, noise_window_ns=READOUT_NS)}
    if not args.no_reference:
        cases["noiseless"] = ShowerRealism()
    rows = {}
    for name in args.only or RECIPES:
        selection = EventSelection(**NOISE, **RECIPES[name])
        for seed in range(1, args.seeds + 1):
            for case, realism in cases.items():
                r = run(geometry, realism, args.events, seed, selection)
                rows.setdefault((name, case), []).append(r)
                print(f"{name:17s} {case:9s} seed {seed}: {r['floors']:.2f} floors "
                      f"({r['rms_ns']:.3f} ns, floor {r['floor_ns']:.3f}), converged "
                      f"{r['converged']} in {r['passes']} passes (frozen at {r['frozen']}), "
                      f"68% angle {r['angle68_deg']:.3f} deg, {r['seconds']:.0f} s", flush=True)
    print(f"\n{args.events} showers, {args.rate:g} Hz over {READOUT_NS:g} ns, seeds 1-{args.seeds}")
    for (name, case), r in rows.items():
        print(f"{name:17s} {case:9s}: floors {mean_error([x['floors'] for x in r])}, "
              f"RMS {mean_error([x['rms_ns'] for x in r])} ns, converged "
              f"{sum(x['converged'] for x in r)}/{len(r)}, 68% angle "
              f"{mean_error([x['angle68_deg'] for x in r])} deg, "
              f"{np.mean([x['seconds'] for x in r]):.0f} s a run")
        if case == "noisy" and (name, "noiseless") in rows:
            ratio = [a["angle68_deg"] / b["angle68_deg"]
                     for a, b in zip(r, rows[(name, "noiseless")])]
            print(f"{'':27s} angular resolution noisy/noiseless {mean_error(ratio)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
