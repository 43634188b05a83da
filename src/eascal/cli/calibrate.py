"""``eascal calibrate``: find the detector time offsets of a hits file, and
write them with the summary, the report and the offsets per time window."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from eascal import __version__
from eascal.errors import InputError
from eascal.textformat import count, ns

__all__ = ["HELP", "add_parser", "run", "calibration_config", "window_config"]

HELP = "find the detector time offsets"


def add_parser(subparsers):
    """Add ``calibrate`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> args = p.parse_args(["h.parquet", "--geometry", "g.csv", "--output", "o.csv",
    ...                      "--tolerance", "1e-4", "--zenith-range", "0:60"])
    >>> calibration_config(args).tolerance_ns, calibration_config(args).selection.zenith_max_deg
    (0.0001, 60.0)
    """
    from eascal.calib.config import CalibrationConfig
    from eascal.calib.windows import WindowConfig
    from eascal.cli.arguments import (
        NOT_WRITTEN,
        REQUIRED,
        add_options,
        add_quiet_option,
    )
    from eascal.cli.hisparc import GEOMETRY_HELP, add_hisparc_arguments
    from eascal.cli.inputs import add_hit_filter_arguments, add_root_input_arguments
    from eascal.cli.report import add_figures_option
    from eascal.cli.selection import add_profile_output, add_selection_options
    from eascal.cli.sources import add_source_arguments
    from eascal.cli.verdict import add_strict_argument
    from eascal.io.hits_cache import HitsCacheOptions

    p = subparsers.add_parser("calibrate", help=HELP,
                              description="Calibrate the detector time offsets with the residual "
                              "and Characteristic Plane steps (docs/conventions.md §3).")
    p.add_argument("hits", type=Path, metavar="HITS",
                   help="hits: a Parquet file or directory, a .root, .csv or HiSPARC .h5 file")
    p.add_argument("--geometry", required=True, type=Path, metavar="G.csv",
                   help=f"{GEOMETRY_HELP} {REQUIRED}")
    p.add_argument("--output", required=True, type=Path, metavar="OFFSETS.csv",
                   help=f"the offsets CSV to write, one row per detector {REQUIRED}")
    p.add_argument("--summary", type=Path, metavar="S.json",
                   help=f"also write the summary JSON {NOT_WRITTEN}")
    add_options(p, CalibrationConfig, ("premodulation", "premodulation_shape", "solver",
                                       "tolerance_ns", "max_passes", "min_hits", "min_events",
                                       "reference_detector", "weights"))
    p.add_argument("--report", type=Path, metavar="R.html",
                   help=f"also write the calibration report (one self-contained HTML file) "
                   f"{NOT_WRITTEN}")
    add_figures_option(p, "the --report page")
    p.add_argument("--truth", type=Path, metavar="DIR",
                   help="simulation truth (truth_offsets.csv, truth_events.parquet of "
                   "'eascal simulate') to compare with, in the summary and the report "
                   "(default: none)")
    g = p.add_argument_group("time windows and drift")
    g.add_argument("--events", type=Path, metavar="EVENTS.parquet",
                   help="events file with the int64 timestamp_ns of each event_id (default: "
                   "none; a HiSPARC input brings its own)")
    g.add_argument("--window", metavar="1h|1d|30min|run",
                   help="also calibrate per time window (UTC-aligned) or per run between "
                   "--split-at points; needs --events (a HiSPARC input has its own) "
                   "(default: none, one calibration of all the data)")
    g.add_argument("--split-at", default="", metavar="T[,T…]",
                   help="hardware changes (ns since the epoch or ISO 8601 UTC): no window "
                   "straddles one (default: none)")
    add_options(g, WindowConfig, ("jump_sigma",))
    g.add_argument("--windows-output", type=Path, metavar="W.csv",
                   help="also write the offsets against time, one row per window and "
                   f"detector {NOT_WRITTEN}")
    add_options(p, CalibrationConfig, ("health_sigma", "rate_factor", "width_factor",
                                       "max_premodulation_steps"))
    add_source_arguments(p)
    add_options(p, HitsCacheOptions)
    add_selection_options(p)
    add_profile_output(p)
    add_root_input_arguments(p)
    add_hisparc_arguments(p, offsets=True)
    add_hit_filter_arguments(p)
    add_strict_argument(p)
    add_quiet_option(p)
    p.set_defaults(run=run)
    return p


def calibration_config(args):
    """The CalibrationConfig of the parsed options (with its EventSelection).

    Raises
    ------
    InputError
        For options that CalibrationConfig or EventSelection refuse.

    Examples
    --------
    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> config = calibration_config(p.parse_args(["h", "--geometry", "g", "--output", "o",
    ...                                           "--min-hits", "7", "--premodulation", "auto"]))
    >>> config.min_hits, config.premodulation, type(config.selection).__name__
    (7, 'auto', 'EventSelection')
    """
    from eascal.calib.config import CalibrationConfig
    from eascal.cli.arguments import config_from_args
    from eascal.cli.selection import selection_from_args

    return config_from_args(CalibrationConfig, args, selection=selection_from_args(args))


def window_config(args):
    """The WindowConfig of the calibrate options, or None without --window.

    Raises
    ------
    InputError
        For window options without the ones they need, or a bad window or time.

    Examples
    --------
    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> window_config(p.parse_args(["h", "--geometry", "g", "--output", "o", "--window", "1h"]))
    Traceback (most recent call last):
    eascal.errors.InputError: --window needs --events (the timestamps of the events)
    """
    from eascal import io
    from eascal.calib.windows import WindowConfig, parse_time_ns, parse_window
    from eascal.cli.arguments import config_from_args

    if args.window is None:
        if args.windows_output is not None or args.split_at:
            raise InputError("--windows-output and --split-at need --window")
        return None
    if args.events is None and io.hits_file_format(args.hits) != "hisparc":
        raise InputError("--window needs --events (the timestamps of the events)")
    if args.windows_output is None and args.summary is None:
        raise InputError("--window needs --windows-output or --summary to write the windows to")
    splits = tuple(parse_time_ns(t) for t in args.split_at.split(",") if t.strip())
    return config_from_args(WindowConfig, args, length_ns=parse_window(args.window),
                            split_at_ns=splits)


def run(args) -> int:
    """Run ``eascal calibrate`` with the parsed ``args``; the exit code.

    Raises
    ------
    InputError
        For a bad input, option or output (the command exits with 2), found
        before any output is written.

    Examples
    --------
    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> run(p.parse_args(["h.parquet", "--geometry", "g.csv", "--output", "o.csv",
    ...                   "--summary", "o.csv"]))
    Traceback (most recent call last):
    eascal.errors.InputError: o.csv: --output and --summary name the same file
    """
    from eascal import io
    from eascal.cli.hisparc import command_geometry, hisparc_event_times
    from eascal.cli.inputs import read_hits
    from eascal.cli.preflight import check_calibrate, check_truth
    from eascal.cli.sources import open_source, streamed
    from eascal.cli.verdict import exit_code

    config = calibration_config(args)
    windows = window_config(args)
    kind = streamed(args)
    if kind is not None and (args.window is not None or args.events is not None):
        raise InputError("--window and --events need the hits in memory: leave out "
                         "--out-of-core, --chunk-hits, --workers and --scheduler")
    check_calibrate(args)
    geometry = command_geometry(args, args.hits)
    check_truth(args.truth, geometry)
    if args.truth is not None:
        from eascal.calib.truth import check_truth_run

        check_truth_run(args.hits, args.truth)  # footers only: a wrong truth costs no work
    if kind is not None:
        with open_source(args, geometry, kind, _cache_dir(args)) as source:
            verdict = _calibrate_from(args, config, geometry, source, None)
        return exit_code(verdict, args.strict)
    tally = io.HitTally.empty(len(geometry))
    hits = read_hits(args, geometry, tally)
    hisparc_times = hisparc_event_times(args)
    if hisparc_times is not None:
        from eascal.calib.windows import attach_timestamps

        hits = attach_timestamps(hits, *hisparc_times, file=args.hits)
    if args.events is not None:
        from eascal.calib.windows import attach_timestamps

        events = io.read_events(args.events)
        if "timestamp_ns" not in events:
            raise InputError("missing column 'timestamp_ns'", file=args.events)
        hits = attach_timestamps(hits, events["event_id"], events["timestamp_ns"],
                                 file=args.events)
    verdict = _calibrate_from(args, config, geometry, hits, windows, tally)
    return exit_code(verdict, args.strict)


def _cache_dir(args):
    """The cache directory of the options (None: --no-cache).

    >>> import argparse
    >>> _cache_dir(argparse.Namespace(cache_dir="/tmp/c", no_cache=False))
    PosixPath('/tmp/c')
    """
    from eascal.cli.arguments import config_from_args
    from eascal.io.hits_cache import HitsCacheOptions

    return config_from_args(HitsCacheOptions, args).directory()


def _calibrate_from(args, config, geometry, hits, windows, tally=None) -> dict:
    """Calibrate ``hits`` (Hits, or a pass source) and write the outputs;
    the verdict. ``tally``: what the hit filter dropped (a pass source keeps its own)."""
    from eascal import io
    from eascal.calib import calibrate
    from eascal.calib.result import time_span_ns
    from eascal.cli.arguments import progress_mode
    from eascal.cli.hisparc import hisparc_paths, write_hisparc_outputs
    from eascal.cli.inputs import hit_filter_of
    from eascal.cli.verdict import print_reasons, reported_by_verdict
    from eascal.hits import Hits

    in_memory = isinstance(hits, Hits)
    t = time.perf_counter()
    progress = progress_mode(args)
    with reported_by_verdict():
        result = calibrate(hits, geometry, config, progress=progress)
    windowed = None
    if windows is not None:
        from eascal.calib.windows import calibrate_windows

        # Off a terminal, no lines for the passes of every window.
        windowed = calibrate_windows(hits, geometry, config, windows,
                                     progress=False if progress is False else None,
                                     log=lambda line: print(line, file=sys.stderr))
    elapsed = time.perf_counter() - t
    summary = result.summary()
    summary["inputs"] = {"hits": str(args.hits), "geometry": str(args.geometry),
                         "events": None if args.events is None else str(args.events),
                         "n_events": hits.n_events, "n_hits": hits.n_hits,
                         "n_detectors": geometry.n_detectors,
                         "time_span_ns": time_span_ns(getattr(hits, "timestamp_ns", None)),
                         "source": ({"kind": "memory"} if in_memory else hits.description)}
    if windowed is not None:
        from eascal.calib.verdict import window_verdicts

        summary["windows"] = {**windowed.summary(), "verdicts": window_verdicts(windowed)}
    if args.truth is not None:
        summary["truth"] = _truth(args.truth, geometry, hits, result)
    hit_filter = hit_filter_of(args)
    if hit_filter.active:
        tally = hits.tally if tally is None else tally  # a pass source: of its last read
        summary["hit_filter"] = tally.summary(hit_filter, geometry.detector_id)
    summary["eascal_version"] = __version__
    summary["wall_time_s"] = elapsed
    paths = [args.output]
    if args.summary is not None:
        paths.append(args.summary)
    if args.report is not None:
        paths.append(args.report)
    if args.windows_output is not None:
        paths.append(args.windows_output)
    if args.front_profile_output is not None:
        paths.append(args.front_profile_output)
    paths += hisparc_paths(args)
    with io.atomic_outputs(paths) as temps:
        temps = dict(zip(paths, temps))
        io.write_offsets(temps[args.output], geometry.detector_id, result.offsets_ns,
                         result.sigma_ns, result.n_hits, result.status)
        if args.summary is not None:
            io.write_json(temps[args.summary], summary)
        if args.report is not None:
            from eascal.report import write_report

            if args.figures is not None:
                args.figures.mkdir(parents=True, exist_ok=True)
            write_report(summary, temps[args.report], figures=args.figures)
        if args.windows_output is not None:
            from eascal.calib.windows import write_window_table

            write_window_table(temps[args.windows_output], windowed, geometry)
        if args.front_profile_output is not None:
            from eascal.reco.profile import profile_csv_text

            Path(temps[args.front_profile_output]).write_text(
                profile_csv_text(result.front_profile))
        stamps = getattr(hits, "timestamp_ns", None) if in_memory else None
        write_hisparc_outputs(temps, args, geometry, result, windowed,
                              None if stamps is None else int(stamps.min() // 10**9))
    cp = result.characteristic_plane
    state = "converged" if result.converged else "NOT converged"
    print(f"calibrated {count(int(result.ok.sum()))}/{count(geometry.n_detectors)} detectors in "
          f"{result.passes} passes ({state}, {elapsed:.1f} s); "
          f"CP θ0 = {cp['theta0_rad']:.3g} rad, "
          f"φ0 = {cp['phi0_rad']:.3f} rad; floor {ns(result.floor_ns, 3)} → {args.output}; "
          f"verdict {summary['verdict']['status']}")
    print_reasons(summary["verdict"])
    if hit_filter.active:
        print(tally.line())
    if windowed is not None:
        _print_windows(windowed, windows)
    return summary["verdict"]


def _print_windows(windowed, windows) -> None:
    """The windows and their jumps on stdout; the failed windows on stderr."""
    from eascal.calib.windows import format_time_ns

    n, failed = windowed.n_events.size, len(windowed.failures)
    counted = f" ({count(n - failed)} calibrated, {count(failed)} failed)" if failed else ""
    print(f"{count(n)} windows{counted}, {count(len(windowed.jumps))} jumps above "
          f"{windows.jump_sigma:g} σ")
    for j in windowed.jumps:
        print(f"  jump: detector {j['detector_id']} at window {j['window']} "
              f"({format_time_ns(windowed.edges_ns[j['window']])}): "
              f"{j['delta_ns']:+.3f} ± {j['sigma_ns']:.3f} ns ({j['significance']:.1f} σ)"
              + (", at a split point" if j["at_split"] else ""))
    if windowed.failures:
        print(f"{count(len(windowed.failures))} of {count(windowed.n_events.size)} windows failed "
              "(no offsets; status window_failed):", file=sys.stderr)
        for k, reason in sorted(windowed.failures.items()):
            print(f"  window {k} ({format_time_ns(windowed.edges_ns[k])}, "
                  f"{count(windowed.n_events[k])} events): {' '.join(str(reason).split())}",
                  file=sys.stderr)


def _truth(directory: Path, geometry, hits, result) -> dict:
    """The summary's ``truth`` section from the files of ``eascal simulate``."""
    from eascal import io
    from eascal.calib.truth import truth_section
    from eascal.cli.preflight import truth_files
    from eascal.runfolder import TRUTH_OFFSET_CHANGES_FILE

    offsets_file, events_file = truth_files(directory)
    true_offsets = io.read_offsets(offsets_file, geometry)
    changes_file = directory / TRUTH_OFFSET_CHANGES_FILE
    if changes_file.is_file():
        # The offsets changed during the run: the calibration of the whole
        # run finds each detector's mean offset over its hits.
        import warnings

        from eascal.sim.offset_changes import read_run_mean_changes

        run_mean = read_run_mean_changes(changes_file, geometry)
        if run_mean is None:
            warnings.warn(f"{changes_file}: no run_mean rows (written by an older eascal): the "
                 "offsets found are compared with the offsets at the start of the run")
        else:
            true_offsets = true_offsets + run_mean
    events = io.read_events(events_file)
    for column in ("l", "m", "n"):
        if column not in events:
            raise InputError(f"missing column '{column}'", file=events_file)
    if result.l_before is None:
        # Streamed passes keep no per-event directions: one more read fits
        # every event with the arguments of the first and the last pass.
        from eascal.calib.truth import truth_section_of_chunks

        chunks = hits.directions((hits.first_pass, hits.last_pass))
        return truth_section_of_chunks(result, chunks, true_offsets, events["event_id"],
                                       events["l"], events["m"], events["n"], file=events_file)
    return truth_section(result, hits.event_id, true_offsets, events["event_id"], events["l"],
                         events["m"], events["n"], file=events_file)

