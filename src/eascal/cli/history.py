"""``eascal history``: the offsets of many runs against time, and their jumps.

Each RUN is a summary JSON (``eascal calibrate --summary``; calibrated with
``--events``, it records the run's first and last event time) or an offsets
CSV (``eascal calibrate --output``), which records no time: ``--times``
then gives the start of every RUN, in the order given (it overrides the
summaries' own). The runs are sorted by start (with a warning when they were
not), put on one gauge (:func:`eascal.calib.history.combine_runs`) and
compared run to run.
"""

from __future__ import annotations

from pathlib import Path

from eascal.cli.exit_codes import EXIT_OK
from eascal.errors import InputError
from eascal.textformat import count

__all__ = ["HELP", "add_parser", "run", "read_runs"]

HELP = "offsets against time over many runs, and the jumps between them"


def add_parser(subparsers):
    """Add ``history`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> args = p.parse_args(["a.json", "b.json", "--output", "h.csv"])
    >>> len(args.runs), args.jump_sigma, args.jumps, args.reference_detector
    (2, 5.0, None, None)
    """
    from eascal.calib.config import CalibrationConfig
    from eascal.calib.windows import WindowConfig
    from eascal.cli.arguments import NOT_WRITTEN, REQUIRED, add_options

    p = subparsers.add_parser("history", help=HELP,
                              description="Combine the calibrations of many runs into offsets "
                              "against time per detector, each run on the gauge of the one "
                              "before (zero mean change over the detectors calibrated in both), "
                              "and report the changes between consecutive runs above "
                              "--jump-sigma.")
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN",
                   help="a summary JSON of 'eascal calibrate --summary' (its time span needs "
                   "calibrate's --events) or an offsets CSV of 'eascal calibrate --output' "
                   "(then --times); at least 2")
    p.add_argument("--output", required=True, type=Path, metavar="H.csv",
                   help=f"the history CSV to write: one row per run and detector {REQUIRED}")
    p.add_argument("--jumps", type=Path, metavar="J.csv",
                   help=f"also write the jumps, one row each {NOT_WRITTEN}")
    p.add_argument("--report", type=Path, metavar="H.html",
                   help=f"also write the history page, one self-contained HTML file {NOT_WRITTEN}")
    p.add_argument("--times", default="", metavar="T[,T…]",
                   help="the start of each RUN in the order given (ns since the epoch or "
                   "ISO 8601 UTC); needed for offsets CSVs and summaries without a time span "
                   "(default: the summaries' own)")
    p.add_argument("--split-at", default="", metavar="T[,T…]",
                   help="hardware changes (ns since the epoch or ISO 8601 UTC): a jump across "
                   "one is flagged 'at split' (default: none)")
    add_options(p, WindowConfig, ("jump_sigma",))
    add_options(p, CalibrationConfig, ("reference_detector",))
    p.set_defaults(run=run)
    return p


def _times(text: str, option: str) -> list[int]:
    from eascal.calib.windows import parse_time_ns

    try:
        return [parse_time_ns(t) for t in text.split(",") if t.strip()]
    except InputError as err:
        raise InputError(f"{option}: {err.reason}") from None


def read_runs(paths, times=()) -> list:
    """The runs of summary JSONs and offsets CSVs (by suffix).

    Parameters
    ----------
    paths : sequence of path
    times : sequence of int
        The start of each run, in the order of ``paths``; empty to take the
        summaries' own.

    Raises
    ------
    InputError
        A file that is neither, corrupt, or without a time.

    Examples
    --------
    >>> read_runs([Path("a.txt"), Path("b.json")])
    Traceback (most recent call last):
    eascal.errors.InputError: a.txt: is neither a summary JSON (.json) nor an offsets CSV (.csv)
    """
    from eascal.calib.history import read_offsets_run, run_of_summary
    from eascal.report import load_summary

    if times and len(times) != len(paths):
        raise InputError(f"--times gives {len(times)} time(s) for {len(paths)} runs")
    runs = []
    for k, path in enumerate(paths):
        start = times[k] if times else None
        suffix = Path(path).suffix.lower()
        if suffix == ".json":
            summary = load_summary(path)
            if not isinstance(summary.get("detectors"), dict):
                raise InputError("not an eascal summary: missing key 'detectors'", file=path)
            runs.append(run_of_summary(summary, path, start))
        elif suffix == ".csv":
            if start is None:
                raise InputError("an offsets CSV holds no time: give the start of every run "
                                 "with --times", file=path)
            runs.append(read_offsets_run(path, start))
        else:
            raise InputError("is neither a summary JSON (.json) nor an offsets CSV (.csv)",
                             file=path)
    return runs


def run(args) -> int:
    """Run ``eascal history`` with the parsed ``args``; the exit code.

    Raises
    ------
    InputError
        For bad input (the command exits with 2).

    Examples
    --------
    >>> import argparse, tempfile
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     run(p.parse_args([f"{tmp}/a.json", "--output", f"{tmp}/h.csv"]))
    Traceback (most recent call last):
    eascal.errors.InputError: a history needs at least 2 runs, got 1
    """
    from eascal import io
    from eascal.calib.history import combine_runs, write_history, write_jumps
    from eascal.calib.windows import WindowConfig, format_time_ns
    from eascal.cli.preflight import check_history

    if len(args.runs) < 2:
        raise InputError(f"a history needs at least 2 runs, got {len(args.runs)}")
    windows = WindowConfig(split_at_ns=_times(args.split_at, "--split-at"),
                           jump_sigma=args.jump_sigma)
    times = _times(args.times, "--times")
    check_history(args)
    runs = read_runs(args.runs, times)
    history = combine_runs(runs, jump_sigma=windows.jump_sigma, split_at_ns=windows.split_at_ns,
                           reference_detector=args.reference_detector)
    paths = [p for p in (args.output, args.jumps, args.report) if p is not None]
    with io.atomic_outputs(paths) as temps:
        temps = dict(zip(paths, temps))
        write_history(temps[args.output], history)
        if args.jumps is not None:
            write_jumps(temps[args.jumps], history)
        if args.report is not None:
            from eascal.report.history import write_history_page

            write_history_page(history, temps[args.report])
    first, last = history.runs[0], history.runs[-1]
    print(f"history of {count(len(history.runs))} runs, {format_time_ns(first.start_ns)} to "
          f"{format_time_ns(last.stop_ns)}, {count(history.detector_id.size)} detectors → "
          f"{args.output}; {count(len(history.jumps))} jump(s) above {windows.jump_sigma:g} σ")
    for jump in history.jump_rows():
        split = " (at a split)" if jump["at_split"] else ""
        print(f"  jump at run {jump['run']} ({jump['start_utc']}, {jump['source']}): detector "
              f"{jump['detector_id']} {jump['delta_ns']:+.3f} ± {jump['sigma_ns']:.3f} ns "
              f"({jump['significance']:.1f} σ){split}")
    return EXIT_OK
