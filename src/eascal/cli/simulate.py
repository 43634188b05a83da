"""``eascal simulate``: showers on an array (the paper's fast geometrical
simulation, realistic showers with ``--realistic``, or the ground particles of
CORSIKA showers with ``--corsika FILE …``) written as the four files of a run."""

from __future__ import annotations

import time
from pathlib import Path

from eascal.cli.exit_codes import EXIT_OK
from eascal.errors import InputError

__all__ = ["HELP", "add_parser", "corsika_showers", "run", "simulation_config"]

HELP = "simulate showers (the paper's fast geometrical simulation)"


def add_parser(subparsers):
    """Add ``simulate`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> args = p.parse_args(["--output", "run", "--harmonic", "1:0.05:0.3"])
    >>> config = simulation_config(args)
    >>> config.harmonics, config.jitter_ns, config.realism
    (((1, 0.05, 0.3),), 1.0, None)
    """
    from eascal.cli.arguments import add_options, add_quiet_option
    from eascal.runfolder import RUN_FILES
    from eascal.sim.scenarios import DEMO_JITTER_NS, PAPER_GRID
    from eascal.sim.simulation import ShowerRealism, SimulationConfig

    p = subparsers.add_parser("simulate", help=HELP,
                              description="Simulate plane-front showers on an array and write "
                              + ", ".join(f"DIR/{n}" for n in RUN_FILES[:-1])
                              + f" and DIR/{RUN_FILES[-1]}.")
    p.add_argument("--output", required=True, type=Path, metavar="DIR")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run in DIR, a folder that holds only the files of a run "
                   "(default: DIR must be new or empty)")
    where = p.add_mutually_exclusive_group()
    n, side = PAPER_GRID
    grid = f"{n}x{n}:{side:g}"
    where.add_argument("--grid", default=grid, metavar="NXxNY:SIDE",
                       help=f"square grid of units on a SIDE × SIDE m² area (default {grid})")
    where.add_argument("--geometry", type=Path, metavar="G.csv", help="geometry CSV")
    # The command adds the demo's typical 1 ns resolution where the API adds none.
    add_options(p, SimulationConfig, ("n_events", "offset_spread_ns", "offset_distribution",
                                      "jitter_ns", "hit_probability", "harmonics",
                                      "zenith_index", "theta_max_deg", "seed"),
                defaults={"jitter_ns": DEMO_JITTER_NS})
    g = p.add_argument_group("realistic showers (all off by default: a plane front hits "
                             "detectors with --hit-probability, as in the paper)")
    g.add_argument("--realistic", action="store_true",
                   help="cores spread over the array, NKG lateral density, curved and thick "
                   "front, trigger (simulation.ShowerRealism with its defaults, changed by "
                   "the options below)")
    add_options(g, ShowerRealism, ("front", "front_slope_ns_per_m", "noise_rate_hz",
                                   "noise_window_ns", "core_margin_m", "size_min",
                                   "trigger_hits"), given_only=True)
    _add_corsika_options(p)
    add_quiet_option(p)
    p.set_defaults(run=run)
    return p


def simulation_config(args):
    """The SimulationConfig of the parsed options.

    Raises
    ------
    InputError
        For a realistic-shower option without ``--realistic``, or values the
        configurations refuse.

    Examples
    --------
    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> config = simulation_config(p.parse_args(["--output", "run", "--events", "500",
    ...                                          "--realistic", "--front", "plane"]))
    >>> config.n_events, config.realism.front
    (500, 'plane')
    """
    from eascal.cli.arguments import config_from_args, option_values
    from eascal.sim.simulation import ShowerRealism, SimulationConfig

    given = option_values(ShowerRealism, args)
    if not args.realistic and given and getattr(args, "corsika", None) is None:
        raise InputError("the realistic-shower options need --realistic")
    realism = ShowerRealism(**given) if args.realistic else None
    return config_from_args(SimulationConfig, args, realism=realism)


def run(args) -> int:
    """Run ``eascal simulate`` with the parsed ``args``; the exit code.

    Raises
    ------
    InputError
        For a bad option, geometry or output directory (the command exits
        with 2), found before anything is written.

    Examples
    --------
    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> run(p.parse_args(["--output", "run", "--noise-rate", "5"]))
    Traceback (most recent call last):
    eascal.errors.InputError: the realistic-shower options need --realistic
    """
    from eascal import io
    from eascal.cli.arguments import progress_mode
    from eascal.cli.preflight import check_run_folder, check_simulate
    from eascal.geometry import ArrayGeometry
    from eascal.io.run_id import run_id_metadata, stamp_csv
    from eascal.progress import progress_note
    from eascal.runfolder import RUN_FILES
    from eascal.sim.run_id import run_id
    from eascal.sim.simulation import simulate

    config = simulation_config(args)
    corsika = corsika_showers(args)
    check_simulate(args)
    geometry = (io.read_geometry(args.geometry) if args.geometry is not None
                else ArrayGeometry.from_grid_spec(args.grid))
    out = args.output
    t = time.perf_counter()
    progress_note(f"simulating: {config.n_events:,} events on {geometry.n_detectors} detectors",
                  progress_mode(args))
    if corsika is None:
        sim = simulate(geometry, config)
    else:
        from eascal.sim.corsika_showers import simulate_corsika

        sim = simulate_corsika(geometry, config, corsika)
    check_run_folder(out, args.overwrite)  # again: the folder may have changed meanwhile
    run = run_id(geometry, config, corsika)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create the directory: {err.strerror}", file=out) from None
    try:
        with io.atomic_outputs([out / n for n in RUN_FILES]) as (hits_p, geo_p, off_p, ev_p):
            io.write_hits(sim.hits, geometry, hits_p, metadata=run_id_metadata(run))
            io.write_geometry(geometry, geo_p)
            n = geometry.n_detectors
            io.write_offsets(off_p, geometry.detector_id, sim.true_offsets_ns,
                             [0.0] * n, sim.hits.detector_hit_counts(n), ["ok"] * n)
            stamp_csv(off_p, run)
            io.write_events(ev_p, sim.truth_events(), metadata=run_id_metadata(run))
    except BaseException:
        if created:
            _remove_empty_dir(out)
        raise
    print(f"simulated {sim.hits.n_events} events, {sim.hits.n_hits} hits on "
          f"{geometry.n_detectors} detectors in {time.perf_counter() - t:.1f} s → {out}/ "
          f"(run id {run})")
    return EXIT_OK


def _add_corsika_options(p) -> None:
    """The options of ``--corsika`` (eascal.sim.corsika_showers.CorsikaShowers)."""
    from eascal.cli.arguments import add_options
    from eascal.sim.corsika_showers import CorsikaShowers

    g = p.add_argument_group("CORSIKA showers (real fronts: the hits of the ground particles "
                             "of CORSIKA showers, rotated, tilted to the zenith law, cores "
                             "over the array; --core-margin and --trigger-hits apply too)")
    g.add_argument("--corsika", nargs="+", type=Path, metavar="FILE",
                   help="CORSIKA particle files (DATnnnnnn, thinned or not); needs corsikaio: "
                   "pip install 'eascal[corsika]'")
    add_options(g, CorsikaShowers, ("detector_area_m2", "particles"), given_only=True)


def corsika_showers(args):
    """The CorsikaShowers of the parsed options; None without ``--corsika``.

    Raises
    ------
    InputError
        For a CORSIKA option without ``--corsika``, ``--corsika`` with
        ``--realistic`` or with a model-shower option.

    Examples
    --------
    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> c = corsika_showers(p.parse_args(["--output", "run", "--corsika", "DAT000001",
    ...                                   "--core-margin", "50", "--detector-area", "4"]))
    >>> c.files, c.core_margin_m, c.detector_area_m2, c.particles
    (('DAT000001',), 50.0, 4.0, 'charged')
    >>> corsika_showers(p.parse_args(["--output", "run", "--corsika", "DAT000001",
    ...                               "--front", "cone"]))
    Traceback (most recent call last):
    eascal.errors.InputError: --front: not an option of --corsika (the CORSIKA showers bring ...)
    """
    from eascal.cli.arguments import option_values
    from eascal.options import declared_options
    from eascal.sim.corsika_showers import CorsikaShowers
    from eascal.sim.simulation import ShowerRealism

    given = option_values(CorsikaShowers, args)
    files = getattr(args, "corsika", None)
    if files is None:
        if given:
            raise InputError("the CORSIKA options need --corsika")
        return None
    if args.realistic:
        raise InputError("--corsika and --realistic exclude each other: the CORSIKA showers "
                         "replace the model showers")
    realism = option_values(ShowerRealism, args)
    shared = {name: realism.pop(name) for name in ("core_margin_m", "trigger_hits",
                                                  "noise_rate_hz", "noise_window_ns")
              if name in realism}
    if realism:
        flags = ", ".join(declared_options(ShowerRealism)[name].flag for name in realism)
        raise InputError(f"{flags}: not an option of --corsika (the CORSIKA showers bring their "
                         "own front and sizes)")
    return CorsikaShowers(tuple(str(f) for f in files), **given, **shared)


def _remove_empty_dir(path: Path) -> None:
    try:
        path.rmdir()
    except OSError:
        pass
