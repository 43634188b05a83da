"""``eascal report``: the self-contained HTML report of a summary JSON."""

from __future__ import annotations

from pathlib import Path

from eascal.cli.exit_codes import EXIT_OK

__all__ = ["HELP", "add_parser", "run"]

HELP = "the calibration report of a summary JSON, as HTML"


def add_parser(subparsers):
    """Add ``report`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> str(p.parse_args(["s.json"]).output)
    'report.html'
    """
    p = subparsers.add_parser("report", help=HELP,
                              description="Write one self-contained HTML report (figures "
                              "embedded) of the summary that 'eascal calibrate --summary' wrote.")
    p.add_argument("summary", type=Path, metavar="SUMMARY.json")
    p.add_argument("--output", type=Path, default=Path("report.html"), metavar="R.html",
                   help="the HTML file to write (default report.html)")
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    """Run ``eascal report`` with the parsed ``args``; the exit code.

    Raises
    ------
    InputError
        For a summary that cannot be read (the command exits with 2).

    Examples
    --------
    >>> import argparse, tempfile
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     run(p.parse_args([f"{tmp}/missing.json", "--output", f"{tmp}/r.html"]))
    Traceback (most recent call last):
    eascal.errors.InputError: .../missing.json: ...
    """
    from eascal.cli.preflight import check_report
    from eascal.report import load_summary, write_report

    check_report(args)
    write_report(load_summary(args.summary), args.output)
    print(f"report → {args.output}")
    return EXIT_OK
