"""``eascal simulate``: showers on an array (the paper's fast geometrical
simulation, realistic showers with ``--realistic``, or the ground particles of
CORSIKA showers with ``--corsika FILE …``) written as the four files of a run."""

from __future__ import annotations

import math
import time
from pathlib import Path

from eascal.cli.exit_codes import EXIT_OK
from eascal.errors import InputError
from eascal.textformat import count

__all__ = ["HELP", "ARRAYS", "SITES", "REALISM_FIELDS", "SIMULATE_CHUNK_HITS", "add_parser",
           "add_realistic_options", "add_site_option", "corsika_showers", "offset_changes", "run",
           "simulation_config", "site_efficiency", "simulation_geometry", "write_hits_as_made"]

#: ``--array`` name → the preset of eascal.arrays.PRESETS it builds.
ARRAYS = {"argo": "argo-ybj", "km2a": "km2a", "hawc": "hawc", "grapes3": "grapes3"}

#: ``--site`` name → the site of eascal.physics.magnetic_field.
SITES = ("yangbajing", "haizishan")

HELP = "simulate showers (the paper's fast geometrical simulation)"

#: Bytes of hits.parquet per hit, for the size that ``--events`` gives in the
#: help: measured, the default run (10⁶ showers on the 10 × 10 grid, 10⁸ hits)
#: writes ~816 MB in the layout of eascal.io.parquet_integrity.write_options.
_HITS_FILE_BYTES_PER_HIT = 8.2

#: Hits filled and written at a time by ``eascal simulate``: four row groups
#: (eascal.io.formats.ROW_GROUP_ROWS), ~80 MB of columns per chunk, twice.
SIMULATE_CHUNK_HITS = 1 << 22


#: The options of ``--realistic`` (fields of ShowerRealism), simulate's and plan's.
REALISM_FIELDS = ("front", "front_slope_ns_per_m", "front_curvature_ns_per_m2", "thickness_ns",
                  "noise_rate_hz", "noise_window_ns", "core_margin_m", "size_min", "size_max",
                  "size_index", "moliere_radius_m", "age", "trigger_hits")

def add_parser(subparsers):
    """Add ``simulate`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> args = p.parse_args(["--output", "run", "--harmonic", "1:0.05:0.3"])
    >>> config = simulation_config(args)
    >>> config.harmonics, config.jitter_ns, config.realism
    (((1, 0.05, 0.3),), 1.0, None)
    """
    from eascal.cli.arguments import (
        REQUIRED,
        add_options,
        add_quiet_option,
        field_defaults,
    )
    from eascal.cli.types import non_negative_float, positive_float
    from eascal.runfolder import RUN_FILES
    from eascal.sim.scenarios import DEMO_JITTER_NS, PAPER_GRID
    from eascal.sim.simulation import SimulationConfig
    from eascal.textformat import count

    p = subparsers.add_parser("simulate", help=HELP,
                              description="Simulate plane-front showers on an array and write "
                              + ", ".join(f"DIR/{n}" for n in RUN_FILES[:-1])
                              + f" and DIR/{RUN_FILES[-1]}.")
    p.add_argument("--output", required=True, type=Path, metavar="DIR",
                   help=f"the run folder to write {REQUIRED}")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run in DIR, a folder that holds only the files of a run "
                   "(default: DIR must be new or empty)")
    where = p.add_mutually_exclusive_group()
    n, side = PAPER_GRID
    grid = f"{n}x{n}:{side:g}"
    # No argparse default: the preflight tells a given --grid from --array.
    where.add_argument("--grid", metavar="NXxNY:SIDE",
                       help=f"square grid of units on a SIDE × SIDE m² area (default: {grid} "
                       "when neither --geometry nor --array is given)")
    where.add_argument("--geometry", type=Path, metavar="G.csv",
                       help="geometry CSV (default: the --grid)")
    p.add_argument("--array", choices=tuple(ARRAYS),
                   help="a preset array of eascal.arrays (ARGO-YBJ pads, KM2A, HAWC, GRAPES-3), "
                   "instead of --grid or --geometry (default: none)")
    # The command adds the demo's typical 1 ns resolution where the API adds none.
    n_events = field_defaults(SimulationConfig)["n_events"]
    hits = n_events * n * n
    size = (f"{count(hits)} hits on the default grid, "
            f"~{hits * _HITS_FILE_BYTES_PER_HIT / 1e6:,.0f} MB")
    add_options(p, SimulationConfig, ("n_events", "offset_spread_ns", "offset_distribution",
                                      "jitter_ns", "hit_probability", "harmonics",
                                      "zenith_index", "theta_max_deg", "seed"),
                defaults={"jitter_ns": DEMO_JITTER_NS}, notes={"n_events": size})
    add_site_option(p)
    t = p.add_argument_group("time: event timestamps and offsets that change")
    add_options(t, SimulationConfig, ("event_rate_hz", "start_time_ns"), given_only=True)
    t.add_argument("--duration", type=positive_float, metavar="S",
                   help="spread the events over about S seconds from --start: the rate is "
                   "--events/S (instead of --rate): the N Poisson times end at S ± S/√N "
                   "(default: none)")
    t.add_argument("--offset-jump", action="append", default=[], metavar="T:DETECTORS:NS",
                   help="at time T (ns or ISO 8601) the offsets of DETECTORS (ids, ranges "
                   "like 3-7, comma-separated, or all) jump by NS; repeatable (default: none)")
    t.add_argument("--offset-drift", type=non_negative_float, default=0.0,
                   metavar="NS_PER_DAY",
                   help="the offsets drift from --start with per-detector slopes, Gaussian "
                   "of this RMS, ns per day, seeded by --seed (default: %(default)g)")
    add_realistic_options(p, "All off by default: a plane front hits detectors with "
                          "--hit-probability, as in the paper.")
    _add_corsika_options(p)
    add_quiet_option(p)
    p.set_defaults(run=run)
    return p


def add_realistic_options(p, description: str, note: str = "") -> None:
    """Add the group of ``--realistic`` and its options (:data:`REALISM_FIELDS`)
    to the parser ``p``, ``description`` under its title and ``note`` after
    the flag's help: simulate's and plan's."""
    from eascal.cli.arguments import add_options
    from eascal.sim.simulation import ShowerRealism

    g = p.add_argument_group("realistic showers", description)
    g.add_argument("--realistic", action="store_true",
                   help="cores spread over the array, NKG lateral density, curved and thick "
                   "front, trigger (simulation.ShowerRealism with its defaults, changed by "
                   f"the options below){note}")
    add_options(g, ShowerRealism, REALISM_FIELDS, given_only=True)


def add_site_option(p, note: str = "", date: str = "the date of --start") -> None:
    """Add ``--site`` (the geomagnetic pre-modulation of the azimuths) to the
    parser ``p``, its help followed by ``note``, ``date`` the default DATE:
    simulate's and plan's."""
    p.add_argument("--site", metavar="yangbajing|haizishan|LAT,LON,ALT_M[@DATE]",
                   help="pre-modulate the azimuths by the geomagnetic detection efficiency "
                   f"at this site (IGRF field on DATE, default {date}; "
                   f"docs/geomagnetic.md; needs 'eascal[geomagnetic]'){note} (default: none)")


def simulation_config(args):
    """The SimulationConfig of the parsed options.

    Raises
    ------
    InputError
        For a realistic-shower option without ``--realistic``, options that
        exclude each other, or values the configurations refuse.

    Examples
    --------
    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> config = simulation_config(p.parse_args(["--output", "run", "--events", "500",
    ...                                          "--realistic", "--front", "plane",
    ...                                          "--front-thickness", "2:40", "--duration", "5"]))
    >>> config.n_events, config.realism.front, config.realism.thickness_ns, config.event_rate_hz
    (500, 'plane', 2.0, 100.0)
    """
    from eascal.cli.arguments import option_values
    from eascal.cli.preflight import check_simulate_options
    from eascal.sim.corsika_showers import CorsikaShowers
    from eascal.sim.simulation import ShowerRealism, SimulationConfig

    check_simulate_options(args)
    given = option_values(ShowerRealism, args)
    if not args.realistic and given and getattr(args, "corsika", None) is None:
        raise InputError("the realistic-shower options need --realistic")
    if args.realistic:
        # --detector-area is one option for the model and the CORSIKA showers.
        given.update({k: v for k, v in option_values(CorsikaShowers, args).items()
                      if k == "detector_area_m2"})
    realism = ShowerRealism(**given) if args.realistic else None
    values = option_values(SimulationConfig, args)
    if args.duration is not None:
        values["event_rate_hz"] = values["n_events"] / args.duration
    start = values.get("start_time_ns", SimulationConfig().start_time_ns)
    return SimulationConfig(**values, realism=realism, efficiency=site_efficiency(args, start))


def site_efficiency(args, start_time_ns: int):
    """The geomagnetic efficiency of ``--site`` (None without it), the IGRF
    field on its date, or on the UTC date of ``start_time_ns``.

    Raises
    ------
    InputError
        For a site that is neither a name of :data:`SITES` nor
        ``LAT,LON,ALT_M[@DATE]``.

    Examples
    --------
    >>> import argparse
    >>> start = 1_767_225_600_000_000_000
    >>> model = site_efficiency(argparse.Namespace(site="yangbajing"), start)
    >>> round(math.degrees(model.inclination), 1)
    47.8
    >>> site_efficiency(argparse.Namespace(site="30,90"), start)
    Traceback (most recent call last):
    eascal.errors.InputError: --site '30,90': not yangbajing, haizishan or LAT,LON,ALT_M[@DATE]
    """
    import datetime as dt

    from eascal.physics import magnetic_field
    from eascal.physics.efficiency import GeomagneticEfficiency

    text = getattr(args, "site", None)
    if text is None:
        return None
    place, _, date = text.partition("@")
    if not date:
        date = dt.datetime.fromtimestamp(start_time_ns // 10**9, dt.timezone.utc).date()
    if place.strip().lower() in SITES:
        site = getattr(magnetic_field, place.strip().upper())
        return GeomagneticEfficiency.at_site(site, date)
    try:
        lat, lon, alt = (float(v) for v in place.split(","))
    except ValueError:
        raise InputError(f"--site '{text}': not {', '.join(SITES)} or LAT,LON,ALT_M[@DATE]") from None
    if not (math.isfinite(alt) and -90 <= lat <= 90 and -180 <= lon <= 360):
        raise InputError(f"--site '{text}': latitude in [-90, 90], longitude in [-180, 360] "
                         "degrees and a finite altitude in metres")
    return GeomagneticEfficiency.from_igrf(lat, lon, alt, date)


def simulation_geometry(args):
    """The geometry of ``--array``, ``--geometry`` or ``--grid`` (the paper's
    grid when none is given).

    >>> import argparse
    >>> simulation_geometry(argparse.Namespace(array="hawc", geometry=None, grid=None)).n_detectors
    300
    """
    from eascal import io
    from eascal.arrays import preset
    from eascal.geometry import ArrayGeometry
    from eascal.sim.scenarios import PAPER_GRID

    if args.array is not None:
        return preset(ARRAYS[args.array])
    if args.geometry is not None:
        return io.read_geometry(args.geometry)
    n, side = PAPER_GRID
    return ArrayGeometry.from_grid_spec(args.grid or f"{n}x{n}:{side:g}")


def offset_changes(args, geometry):
    """The OffsetChanges of ``--offset-jump`` and ``--offset-drift``, checked
    against ``geometry``.

    Raises
    ------
    InputError
        For a jump that is not ``T:DETECTORS:NS`` or names a detector the
        geometry lacks.

    Examples
    --------
    >>> import argparse
    >>> from eascal.geometry import ArrayGeometry
    >>> args = argparse.Namespace(offset_jump=["1767229200000000000:0-1:2"], offset_drift=0.5)
    >>> ch = offset_changes(args, ArrayGeometry.square_grid(2, side=10.0))
    >>> ch.jumps[0].detectors, ch.drift_ns_per_day
    ((0, 1), 0.5)
    """
    from eascal.calib.windows import parse_time_ns
    from eascal.sim.offset_changes import OffsetChanges, parse_offset_jump

    jumps = tuple(parse_offset_jump(text, parse_time_ns) for text in args.offset_jump)
    changes = OffsetChanges(jumps, args.offset_drift)
    changes.jump_masks(geometry.detector_id)  # an unknown detector: before any work
    return changes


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
    from eascal.io.run_id import run_id_metadata, stamp_csv
    from eascal.progress import progress_note
    from eascal.runfolder import RUN_FILES, TRUTH_OFFSET_CHANGES_FILE
    from eascal.sim.offset_changes import write_offset_changes
    from eascal.sim.run_id import run_id
    from eascal.sim.simulation import draw_showers

    config = simulation_config(args)
    corsika = corsika_showers(args)
    check_simulate(args)
    geometry = simulation_geometry(args)
    changes = offset_changes(args, geometry)
    out = args.output
    t = time.perf_counter()
    progress_note(f"simulating: {count(config.n_events)} events on "
                  f"{count(geometry.n_detectors)} detectors",
                  progress_mode(args))
    if corsika is None:
        draws = draw_showers(geometry, config)
    else:
        from eascal.sim.corsika_showers import draw_corsika_showers

        draws = draw_corsika_showers(geometry, config, corsika)
    check_run_folder(out, args.overwrite)  # again: the folder may have changed meanwhile
    run = run_id(geometry, config, corsika, changes)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create the directory: {err.strerror}", file=out) from None
    changes_path = out / TRUTH_OFFSET_CHANGES_FILE
    paths = [out / n for n in RUN_FILES] + ([changes_path] if changes.active else [])
    try:
        with io.atomic_outputs(paths) as (hits_p, geo_p, off_p, ev_p, *changes_p):
            hit_counts, run_means = write_hits_as_made(draws, config, changes, hits_p,
                                                       metadata=run_id_metadata(run))
            io.write_geometry(geometry, geo_p)
            n = geometry.n_detectors
            io.write_offsets(off_p, geometry.detector_id, draws.true_offsets_ns,
                             [0.0] * n, hit_counts, ["ok"] * n)
            stamp_csv(off_p, run)
            io.write_events(ev_p, draws.truth_events(), metadata=run_id_metadata(run))
            if changes_p:
                write_offset_changes(changes_p[0], changes, geometry.detector_id, config.seed,
                                     run_mean_ns=run_means)
                stamp_csv(changes_p[0], run)
    except BaseException:
        if created:
            _remove_empty_dir(out)
        raise
    if not changes.active and changes_path.exists():
        changes_path.unlink()  # an overwritten run's changes are not this run's truth
    print(f"simulated {count(draws.n_events)} events, {count(draws.n_hits)} hits on "
          f"{count(geometry.n_detectors)} detectors in {time.perf_counter() - t:.1f} s → {out}/ "
          f"(run id {run})")
    return EXIT_OK


def write_hits_as_made(draws, config, changes, path, *, metadata=None,
                       chunk_hits: int = SIMULATE_CHUNK_HITS):
    """Fill the hits of ``draws`` (:class:`~eascal.sim.draws.ShowerDraws`) a
    chunk of events at a time, move them by the offset ``changes`` and write
    them to the hits file ``path`` (:func:`eascal.io.open_hits_writer`: the
    file of :func:`eascal.io.write_hits` of the whole simulation, byte for
    byte); (hits per detector, run-mean offset change per detector).

    Two sets of chunk columns, allocated once, take turns: a thread encodes
    one chunk (pyarrow releases the GIL) while the kernels fill the next, so
    the memory is that of two chunks and a row group, whatever the run, and
    both cores work (the kernels on numba's threads, the encoding on its
    own: pyarrow encodes a file's row groups, and a row group's columns, one
    after the other on one thread). The file's layout
    (:func:`eascal.io.parquet_integrity.write_options`) is what lets that
    thread keep up: the hits read back are those of
    :func:`eascal.sim.simulation.simulate`, bit for bit.

    >>> import tempfile
    >>> import numpy as np
    >>> from eascal import io
    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.sim.offset_changes import OffsetChanges
    >>> from eascal.sim.simulation import SimulationConfig, draw_showers, simulate
    >>> g, config = ArrayGeometry.square_grid(3, side=10.0), SimulationConfig(n_events=40)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     counts, _ = write_hits_as_made(draw_showers(g, config), config, OffsetChanges(),
    ...                                    Path(d) / "h.parquet", chunk_hits=50)
    ...     bool(np.array_equal(io.read_hits(Path(d) / "h.parquet", g).time_ns,
    ...                         simulate(g, config).hits.time_ns)), counts.tolist()[:3]
    (True, [40, 40, 40])
    """
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np

    from eascal import io
    from eascal.sim.offset_changes import RunOffsetChanges

    geometry = draws.geometry
    n = geometry.n_detectors
    hit_counts = np.zeros(n, dtype=np.int64)
    moved = RunOffsetChanges(changes, geometry, config.seed, config.start_time_ns)
    # The pool exits first: no chunk is being written when the file is closed or removed.
    with io.open_hits_writer(path, geometry, format="parquet", metadata=metadata) as writer, \
            ThreadPoolExecutor(1, thread_name_prefix="eascal-hits-writer") as pool:
        pending = None
        for hits in draws.chunks(chunk_hits, buffers=2):
            moved.move(hits)
            if pending is not None:
                pending.result()  # the chunk before: its columns are filled next
            pending = pool.submit(writer.write, hits)
            # Counted while the writer encodes the chunk (both only read it):
            # the writer, the slower of the two, never waits for the count.
            hit_counts += np.bincount(hits.detector_index, minlength=n)
        if pending is not None:
            pending.result()
    return hit_counts, moved.run_means()


def _add_corsika_options(p) -> None:
    """The options of ``--corsika`` (eascal.sim.corsika_showers.CorsikaShowers)."""
    from eascal.cli.arguments import add_options
    from eascal.sim.corsika_showers import CorsikaShowers

    g = p.add_argument_group("CORSIKA showers", "Real fronts: the hits of the ground "
                             "particles of CORSIKA showers, rotated, tilted to the zenith law, "
                             "cores over the array; --core-margin and --trigger-hits apply too.")
    g.add_argument("--corsika", nargs="+", type=Path, metavar="FILE",
                   help="CORSIKA particle files (DATnnnnnn, thinned or not); needs corsikaio: "
                   "pip install 'eascal[corsika]' (default: none, the model showers)")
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
        if args.realistic:
            given.pop("detector_area_m2", None)  # the model showers' detector area
        if given:
            flags = ", ".join(declared_options(CorsikaShowers)[name].flag for name in given)
            raise InputError(f"{flags}: the CORSIKA options need --corsika")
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
