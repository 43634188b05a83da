"""The calibration options on real shower fronts: hits from CORSIKA ground particles.

Reproduces docs/realism.md, "Real CORSIKA fronts": the case of issue 11, 10 × 10 detectors
of 1 m² on a 15 m grid, showers sampled from the ground particles of a CORSIKA shower (by
default sapphire's test shower 1_2, a vertical 100 TeV proton with 38,710 ground particles,
7,035 of them charged), turned about their axis, tilted to a cos⁶θ sky, cores uniform over
the array grown by 100 m, the earliest charged particle in each detector's footprint, 1 ns
jitter, Gaussian offsets of RMS 3 ns, 10⁵ triggered showers (≥ 5 hits)
(``eascal.sim.scenarios.corsika_scenario``). Each variant is a set of ``eascal calibrate``
flags, parsed by the command's own parser, so that a row of the table is the command::

    eascal simulate --output run --corsika DAT000000 --grid 10x10:150 --events 100000 --seed S
    eascal calibrate run/hits.parquet --geometry run/geometry.csv --output o.csv --truth run FLAGS

The control "plane front" takes the same hits and charges with every delay set to 0
(``CorsikaShowers(plane_front=True)``; no command-line flag). The script prints, per
variant, RMS(true − found)/floor (floor = the result's ``floor_ns``, RMS over the detectors
the health check kept, ``eascal.calib.truth.offset_differences``) as the mean ± the standard
deviation over the seeds and each seed's value; then the front itself: the median delay,
behind the shower's earliest ground particle, of the file's particles (all, as issue 11
quotes them, and the charged ones) and of the earliest charged particle of the sampled hits,
in bins of the distance to the axis.

The ``--core ldf`` variants run on the first ``--ldf-seeds`` seeds only (1 by default): an
LDF-core calibration of 10⁵ of these showers takes ~10 min on the project's machine.

Run (about 8 min without the LDF rows, ``--ldf-seeds 0``, on the project's machine)::

    .venv/bin/python studies/corsika_fronts.py --ldf-seeds 0
    .venv/bin/python studies/corsika_fronts.py --seeds 1 --only LDF     # the LDF rows
    .venv/bin/python studies/corsika_fronts.py --events 20000 --seeds 2   # quick check
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import time
import warnings
from pathlib import Path

import numpy as np

from eascal.calib import calibrate
from eascal.calib.truth import offset_differences
from eascal.cli import build_parser
from eascal.cli.calibrate import calibration_config
from eascal.errors import ConvergenceWarning
from eascal.reco.selection import EventSelection
from eascal.sim.corsika import PROFILE_EDGES_M, delay_profile, read_corsika
from eascal.sim.corsika_showers import simulate_corsika
from eascal.sim.scenarios import corsika_scenario

#: (label, calibrate flags); "plane front" rows calibrate the control's hits.
VARIANTS = (
    ("default", ()),
    ("cone 0.05 ns/m", ("--front-slope", "0.05")),
    ("cone 0.05, fitted slope", ("--front-slope", "0.05", "--fit-front-slope")),
    ("cone 0.05, LDF core", ("--front-slope", "0.05", "--core", "ldf")),
    ("cone 0.05, fitted slope, LDF core",
     ("--front-slope", "0.05", "--fit-front-slope", "--core", "ldf")),
    ("cone 0.05, thickness 1:30:1", ("--front-slope", "0.05", "--front-thickness", "1:30:1")),
    ("reject 3σ", ("--reject-sigma", "3")),
    ("charge weights, cone 0.05, fitted slope",
     ("--weights", "charge", "--front-slope", "0.05", "--fit-front-slope")),
    ("cg solver, cone 0.05, fitted slope",
     ("--solver", "cg", "--front-slope", "0.05", "--fit-front-slope")),
    ("chi2 cut 5, cone 0.05, fitted slope",
     ("--max-chi2-ndf", "5", "--front-slope", "0.05", "--fit-front-slope")),
    ("pre-modulation auto", ("--premodulation", "auto")),
)
#: The learned front profile (branch ``profile``): measured when EventSelection has it.
PROFILE_VARIANTS = (("front profile learned", ("--front-profile", "learn")),
                    ("front profile learned, LDF core", ("--front-profile", "learn", "--core", "ldf")),
                    ("front profile learned, LDF core, tilt mode",
                     ("--front-profile", "learn", "--core", "ldf", "--front-profile-mode", "tilt")),
                    ("front profile learned, LDF core, learned weights",
                     ("--front-profile", "learn", "--core", "ldf", "--front-profile-weights",
                      "learned")),
                    ("front profile learned, LDF core, tilt mode, learned weights",
                     ("--front-profile", "learn", "--core", "ldf", "--front-profile-mode", "tilt",
                      "--front-profile-weights", "learned")))
CONTROLS = (("plane front (control), default", ()),
            ("plane front (control), cone 0.05, fitted slope",
             ("--front-slope", "0.05", "--fit-front-slope")))


def sapphire_shower() -> Path:
    """sapphire's CORSIKA test shower 1_2 (``pip install hisparc-sapphire``)."""
    spec = importlib.util.find_spec("sapphire")
    if spec is None:
        raise SystemExit("no sapphire: give --corsika FILE or pip install hisparc-sapphire")
    return Path(spec.origin).parent / "tests" / "corsika" / "test_data" / "1_2" / "DAT000000"


def config_of(flags):
    """The CalibrationConfig of ``eascal calibrate … FLAGS``."""
    args = build_parser().parse_args(["calibrate", "HITS", "--geometry", "G", "--output", "O",
                                      *flags])
    return calibration_config(args)


def ratio(sim, geometry, config):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        r = calibrate(sim.hits, geometry, config)
    _, rms = offset_differences(sim.true_offsets_ns, r.offsets_ns, r.ok)
    return rms / r.floor_ns, int(np.count_nonzero(~np.asarray(r.ok))), bool(r.converged)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corsika", nargs="+", type=Path, metavar="FILE",
                   help="CORSIKA particle files (default: sapphire's test shower 1_2)")
    p.add_argument("--events", type=int, default=100_000, help="showers per run (default 100000)")
    p.add_argument("--seeds", type=int, default=5, help="runs, seeds 1..SEEDS (default 5)")
    p.add_argument("--ldf-seeds", type=int, default=1,
                   help="runs of the --core ldf variants, seeds 1..N (default 1: an LDF "
                   "calibration of 10^5 of these showers takes ~10 min here)")
    p.add_argument("--only", nargs="+", metavar="TEXT",
                   help="run only the variants whose label contains one of the TEXTs (e.g. LDF)")
    args = p.parse_args(argv)

    def picked(label):
        return not args.only or any(text in label for text in args.only)

    start = time.perf_counter()
    files = args.corsika or [sapphire_shower()]
    library = read_corsika(files)
    has_profile = "front_profile" in {f.name for f in dataclasses.fields(EventSelection)}
    variants = VARIANTS + (PROFILE_VARIANTS if has_profile else ())
    rows = {label: [] for label, _ in variants + CONTROLS}
    notes = {label: [0, 0] for label in rows}  # runs with exclusions, runs not converged
    for seed in range(1, args.seeds + 1):
        for plane, table in ((False, variants), (True, CONTROLS)):
            if args.only and not any(picked(label) for label, _ in table):
                continue
            geometry, config, corsika = corsika_scenario(files, n_events=args.events, seed=seed,
                                                         plane_front=plane)
            sim = simulate_corsika(geometry, config, corsika, library=library)
            for label, flags in table:
                if ("ldf" in flags and seed > args.ldf_seeds) or not picked(label):
                    continue
                value, excluded, converged = ratio(sim, geometry, config_of(flags))
                rows[label].append(value)
                notes[label][0] += excluded > 0
                notes[label][1] += not converged
        print(f"seed {seed} done ({time.perf_counter() - start:.0f} s)", flush=True)

    print(f"\n{', '.join(map(str, files))}: {library.n_showers} shower(s); "
          f"{args.events:,} showers per run, seeds 1-{args.seeds}")
    print("RMS(true - found)/floor: mean ± std over the seeds [each seed]")
    for label, values in rows.items():
        v = np.array(values)
        if v.size == 0:
            continue
        flags = dict(variants + CONTROLS)[label]
        extra = "".join([f", {notes[label][0]} run(s) with exclusions" if notes[label][0] else "",
                         f", {notes[label][1]} not converged" if notes[label][1] else ""])
        print(f"  {label:45s} {v.mean():6.2f} ± {v.std(ddof=1) if v.size > 1 else 0:5.2f}  "
              f"[{', '.join(f'{x:.2f}' for x in v)}]  {' '.join(flags) or '(defaults)'}{extra}")
    if not has_profile:
        print("  front profile learned: --front-profile is not on this branch (not measured)")

    bins = ", ".join(f"{a:g}-{b:g}" for a, b in zip(PROFILE_EDGES_M[:-1], PROFILE_EDGES_M[1:]))
    print(f"\nmedian delay (ns) behind the earliest ground particle, axis distance bins {bins} m:")
    print("  file, all particles      ", np.round(delay_profile(library, particles="all"), 2))
    print("  file, charged particles  ", np.round(delay_profile(library), 2))
    geometry, config, corsika = corsika_scenario(files, n_events=args.events, seed=1)
    sim = simulate_corsika(geometry, dataclasses.replace(config, jitter_ns=0.0,
                                                         offset_spread_ns=0.0),
                           corsika, library=library)
    delay, rho = sim.front_delays()   # no offsets, no jitter in this run
    which = np.digitize(rho, PROFILE_EDGES_M) - 1
    medians = [float(np.median(delay[which == b])) if np.any(which == b) else np.nan
               for b in range(len(PROFILE_EDGES_M) - 1)]
    counts = [int(np.count_nonzero(which == b)) for b in range(len(PROFILE_EDGES_M) - 1)]
    print("  sampled hits, earliest charged particle per detector", np.round(medians, 2),
          f"(hits per bin {counts})")
    print(f"wall time {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
