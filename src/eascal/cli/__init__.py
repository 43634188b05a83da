"""The ``eascal`` command.

Subcommands, one module each, with ``HELP``, ``add_parser(subparsers)`` and
``run(args) -> int``: :mod:`~eascal.cli.simulate`,
:mod:`~eascal.cli.reconstruct`, :mod:`~eascal.cli.calibrate`,
:mod:`~eascal.cli.convert`, :mod:`~eascal.cli.plan`,
:mod:`~eascal.cli.report`, :mod:`~eascal.cli.paper`, :mod:`~eascal.cli.demo`.
What they share: :mod:`~eascal.cli.types` (the value types of the options),
:mod:`~eascal.cli.arguments` (the options of the configurations, built from
their declarations in :mod:`eascal.options`), :mod:`~eascal.cli.inputs`
(reading the hits), :mod:`~eascal.cli.selection` (the fit and event-selection
options), :mod:`~eascal.cli.sources` (the passes over data larger than
memory), :mod:`~eascal.cli.paths` (no output is an input: the paths resolved
and compared), :mod:`~eascal.cli.preflight` (each command's checks before any
data are read) and :mod:`~eascal.cli.exit_codes`.

Exit codes (docs/conventions.md §5): 0 success; 2 bad input or usage, with one line
on stderr that names the file, column or row, and no output left behind; 1
anything else. This module holds the parser, the dispatch and the one place
that turns every failure into its exit code and one line.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from eascal import __version__
from eascal.cli.exit_codes import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK
from eascal.errors import InputError

__all__ = ["main", "build_parser", "COMMANDS", "EXIT_OK", "EXIT_FAILURE", "EXIT_BAD_INPUT"]

#: The subcommands, in the order of ``eascal --help``; each the module of its name.
COMMANDS = ("simulate", "reconstruct", "calibrate", "convert", "plan", "report", "paper", "demo")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit code 2)."""

    def error(self, message):
        raise InputError(f"{message} (see '{self.prog} --help')")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of ``eascal``.

    Parameters
    ----------
    command : str, optional
        Build only this subcommand's options (the others get their name and
        help): a command then imports only what it needs. Default: all.

    Examples
    --------
    >>> args = build_parser("report").parse_args(["report", "s.json"])
    >>> args.command, str(args.output)
    ('report', 'report.html')
    >>> build_parser().parse_args(["plan"])
    Traceback (most recent call last):
    eascal.errors.InputError: the following arguments are required: --target (see 'eascal plan --help')
    """
    parser = _Parser(prog="eascal", description="Off-line timing calibration of EAS arrays "
                     "with the Characteristic Plane method (He et al. 2007).")
    parser.add_argument("--version", action="version", version=f"eascal {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS:
        module = importlib.import_module(f"eascal.cli.{name}")
        if command is None or command == name:
            module.add_parser(sub)
        else:
            sub.add_parser(name, help=module.HELP)
    return parser


def _command_of(argv) -> str | None:
    """The subcommand named in ``argv``: its first word that is no option
    (``eascal`` itself takes no option with a value)."""
    return next((word for word in argv if not word.startswith("-")), None)


def main(argv=None) -> int:
    """Run ``eascal`` with ``argv`` (default ``sys.argv[1:]``); the exit code.

    >>> main(["calibrate"])
    2
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    prog = "eascal"
    try:
        args = build_parser(_command_of(argv)).parse_args(argv)
        prog = f"eascal {args.command}"
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = _show_warning
            return args.run(args)
    except InputError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; no output written", file=sys.stderr)
        return EXIT_FAILURE
    except OSError as err:
        # The machine, not the input: a full disk, a vanished mount. Outputs
        # are written atomically, so nothing partial is left.
        where = f"{err.filename}: " if err.filename else ""
        print(f"{prog}: error: {where}{err.strerror or err}; no output written", file=sys.stderr)
        return EXIT_FAILURE
    except Exception as err:  # noqa: BLE001 - the one place that turns any failure into exit 1
        import traceback

        traceback.print_exc()
        print(f"{prog}: internal error: {type(err).__name__}: {err}", file=sys.stderr)
        return EXIT_FAILURE


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"eascal: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
