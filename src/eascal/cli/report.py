"""``eascal report``: the self-contained HTML report of a summary JSON."""

from __future__ import annotations

from pathlib import Path

from eascal.cli.exit_codes import EXIT_OK

__all__ = ["HELP", "add_parser", "add_figures_option", "run"]

HELP = "the calibration report of a summary JSON, as HTML"


def add_parser(subparsers):
    """Add ``report`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> args = p.parse_args(["s.json", "--output", "r.html"])
    >>> str(args.output), args.figures
    ('r.html', None)
    """
    p = subparsers.add_parser("report", help=HELP,
                              description="Write one self-contained HTML report (figures "
                              "embedded) of the summary that 'eascal calibrate --summary' wrote.")
    p.add_argument("summary", type=Path, metavar="SUMMARY.json",
                   help="the summary JSON of 'eascal calibrate --summary' (required)")
    p.add_argument("--output", type=Path, required=True, metavar="R.html",
                   help="the HTML file to write, replaced atomically (required)")
    add_figures_option(p)
    p.set_defaults(run=run)
    return p


def add_figures_option(p, page: str = "the page") -> None:
    """``--figures DIR``, of ``report`` and of ``calibrate --report`` (``page``
    names the page the figures are of).

    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> add_figures_option(p)
    >>> str(p.parse_args(["--figures", "f"]).figures)
    'f'
    """
    p.add_argument("--figures", type=Path, default=None, metavar="DIR",
                   help=f"also write every figure of {page} as DIR/NAME.png and DIR/NAME.pdf "
                   "(for slides; DIR is made if missing) (default: not written)")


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
    summary = load_summary(args.summary)
    if args.figures is not None:
        args.figures.mkdir(parents=True, exist_ok=True)
    write_report(summary, args.output, figures=args.figures)
    print(f"report → {args.output}" + (f"; figures → {args.figures}/" if args.figures else ""))
    return EXIT_OK
