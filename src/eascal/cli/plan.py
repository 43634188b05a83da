"""``eascal plan``: the statistical floor a calibration will reach and the
showers a target precision needs, predicted without simulating
(:mod:`eascal.physics.floor`, which declares the options)."""

from __future__ import annotations

from eascal.cli.exit_codes import EXIT_OK

__all__ = ["HELP", "add_parser", "run"]

HELP = "events needed to reach a target precision"


def add_parser(subparsers):
    """Add ``plan`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> p.parse_args(["--grid", "10x10:40", "--target", "0.02"]).target
    0.02
    """
    from eascal.physics import floor

    p = subparsers.add_parser("plan", help=HELP,
                              description="Predict the statistical floor of a calibration "
                              "(CONVENTIONS §4) and the number of showers needed to reach a "
                              "target RMS precision.")
    floor.add_arguments(p)
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    """Run ``eascal plan`` with the parsed ``args``: print the table (and
    write the JSON); the exit code.

    Raises
    ------
    InputError
        For a bad option or geometry (the command exits with 2).

    Examples
    --------
    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> run(p.parse_args(["--grid", "10x10:40", "--target", "-1"]))
    Traceback (most recent call last):
    eascal.errors.InputError: --target must be > 0 ns, not -1.0
    """
    from eascal.physics import floor

    floor.run(args)
    return EXIT_OK
