"""``eascal reconstruct``: the arrival direction (and, with a cone, the core
and the slope) of every event, written as an events file."""

from __future__ import annotations

from pathlib import Path

from eascal.cli.exit_codes import EXIT_OK
from eascal.textformat import count

__all__ = ["HELP", "add_parser", "run"]

HELP = "fit the shower front (plane, or cone with --front-slope) of every event"


def add_parser(subparsers):
    """Add ``reconstruct`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> args = p.parse_args(["h.parquet", "--geometry", "g.csv", "--output", "e.parquet",
    ...                      "--weights", "charge"])
    >>> args.weights, args.min_event_hits
    ('charge', 3)
    """
    from eascal.calib.config import CalibrationConfig
    from eascal.cli.arguments import REQUIRED, add_options, add_quiet_option
    from eascal.cli.hisparc import GEOMETRY_HELP, add_hisparc_arguments
    from eascal.cli.inputs import add_hit_filter_arguments, add_root_input_arguments
    from eascal.cli.selection import add_profile_output, add_selection_options

    p = subparsers.add_parser("reconstruct", help=HELP,
                              description="Reconstruct the arrival direction of every event.")
    p.add_argument("hits", type=Path, metavar="HITS",
                   help="hits: a Parquet file or directory, a .root, .csv or HiSPARC .h5 file")
    p.add_argument("--geometry", required=True, type=Path, metavar="G.csv",
                   help=f"{GEOMETRY_HELP} {REQUIRED}")
    p.add_argument("--offsets", type=Path, metavar="O.csv",
                   help="offsets CSV to subtract (detectors without an offset are left out) "
                   "(default: none, the times as read)")
    add_options(p, CalibrationConfig, ("weights",))
    p.add_argument("--output", required=True, type=Path, metavar="EVENTS.parquet",
                   help=f"the events Parquet file to write, one row per event {REQUIRED}")
    p.add_argument("--events", type=Path, metavar="E.parquet",
                   help="events file with the int64 timestamp_ns of each event_id (e.g. "
                   "truth_events.parquet): carried into the output, so that it can be the "
                   "--events of 'calibrate --window' (default: none; a HiSPARC input "
                   "brings its own)")
    add_selection_options(p)
    add_profile_output(p)
    add_root_input_arguments(p)
    add_hisparc_arguments(p)
    add_hit_filter_arguments(p)
    add_quiet_option(p)
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    """Run ``eascal reconstruct`` with the parsed ``args``; the exit code.

    Raises
    ------
    InputError
        For a bad input, option or output (the command exits with 2).

    Examples
    --------
    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> run(p.parse_args(["h.parquet", "--geometry", "g.csv", "--output", "e.parquet",
    ...                   "--fit-front-slope"]))
    Traceback (most recent call last):
    eascal.errors.InputError: --fit-front-slope needs a conical front: give --front-slope NS/M > 0
    """
    import numpy as np

    from eascal import io
    from eascal.cli.hisparc import command_geometry, hisparc_paths, write_hisparc_outputs
    from eascal.cli.inputs import hit_filter_of, read_hits
    from eascal.cli.preflight import check_reconstruct
    from eascal.cli.selection import selection_from_args
    from eascal.reco.reconstruction import STATUS_NAMES, reconstruct

    selection = selection_from_args(args)
    check_reconstruct(args)
    geometry = command_geometry(args, args.hits)
    offsets = None if args.offsets is None else io.read_offsets(args.offsets, geometry)
    tally = io.HitTally.empty(len(geometry))
    hits = read_hits(args, geometry, tally)
    if selection.front_profile == "learn":
        selection = _learned(args, geometry, hits, offsets, selection)
    hits = _with_timestamps(args, hits)
    fits = reconstruct(hits, geometry, offsets, weights=args.weights, selection=selection)
    columns = {"event_id": hits.event_id,
               **({} if hits.timestamp_ns is None else {"timestamp_ns": hits.timestamp_ns}),
               "theta": fits.theta, "phi": fits.phi, "l": fits.l,
               "m": fits.m, "n": fits.n, "t0_ns": fits.t0_ns, "chi2": fits.chi2,
               "n_hits": fits.n_hits, "n_rejected": fits.n_rejected,
               "status": np.asarray(STATUS_NAMES)[fits.status]}
    for name in ("front_slope_ns_per_m", "core_x", "core_y", "core_size"):
        if getattr(fits, name) is not None:
            columns[name] = getattr(fits, name)
    # The events and the profile together, all or none.
    paths = [args.output] + ([] if args.front_profile_output is None
                             else [args.front_profile_output]) + hisparc_paths(args)
    with io.atomic_outputs(paths) as temps:
        write_hisparc_outputs(dict(zip(paths, temps)), args, geometry)
        io.write_events(temps[0], columns)
        if args.front_profile_output is not None:
            from eascal.reco.profile import write_profile_csv

            write_profile_csv(selection.front_profile, temps[1])
    counts = ", ".join(f"{count(v)} {k}" for k, v in fits.status_counts().items() if v)
    print(f"reconstructed {count(hits.n_events)} events ({counts}) → {args.output}")
    if hit_filter_of(args).active:
        print(tally.line())
    return EXIT_OK


def _with_timestamps(args, hits):
    """``hits`` with the timestamps of ``--events`` (matched by event id) or
    of a HiSPARC input, as in ``eascal calibrate``; as they are otherwise."""
    from eascal import io
    from eascal.calib.windows import attach_timestamps
    from eascal.cli.hisparc import hisparc_event_times
    from eascal.errors import InputError

    hisparc_times = hisparc_event_times(args)
    if hisparc_times is not None:
        return attach_timestamps(hits, *hisparc_times, file=args.hits)
    if args.events is None:
        return hits

    events = io.read_events(args.events)
    if "timestamp_ns" not in events:
        raise InputError("missing column 'timestamp_ns'", file=args.events)
    return attach_timestamps(hits, events["event_id"], events["timestamp_ns"], file=args.events)


def _learned(args, geometry, hits, offsets, selection):
    """``selection`` with the front profile learned from ``hits`` at the
    given offsets (0 without --offsets): eascal.calib.profile.learn_profile."""
    from dataclasses import replace

    import numpy as np

    from eascal.calib.config import CalibrationConfig
    from eascal.calib.profile import learn_profile
    from eascal.sources import as_source

    n = geometry.n_detectors
    off = np.zeros(n) if offsets is None else np.asarray(offsets, dtype=np.float64)
    used = np.isfinite(off)
    defaults = CalibrationConfig()
    profile, passes, converged = learn_profile(
        as_source(hits), geometry, off, used, args.weights, selection,
        tolerance_ns=defaults.tolerance_ns, max_passes=defaults.max_passes)
    print(f"learned the front profile in {passes} passes"
          + ("" if converged else " (NOT converged)"))
    return replace(selection, front_profile=profile)
