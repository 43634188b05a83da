"""The ``eascal`` command.

Subcommands, one module each, with ``HELP``, ``add_parser(subparsers)`` and
``run(args) -> int``: :mod:`~eascal.cli.simulate`,
:mod:`~eascal.cli.reconstruct`, :mod:`~eascal.cli.calibrate`,
:mod:`~eascal.cli.convert`, :mod:`~eascal.cli.plan`,
:mod:`~eascal.cli.report`, :mod:`~eascal.cli.history`, :mod:`~eascal.cli.paper`,
:mod:`~eascal.cli.demo`, :mod:`~eascal.cli.cache`.
What they share: :mod:`~eascal.cli.types` (the value types of the options),
:mod:`~eascal.cli.arguments` (the options of the configurations, built from
their declarations in :mod:`eascal.options`), :mod:`~eascal.cli.inputs`
(reading the hits), :mod:`~eascal.cli.selection` (the fit and event-selection
options), :mod:`~eascal.cli.sources` (the passes over data larger than
memory), :mod:`~eascal.cli.paths` (no output is an input: the paths resolved
and compared), :mod:`~eascal.cli.preflight` (each command's checks before any
data are read) and :mod:`~eascal.cli.exit_codes`.

Exit codes (docs/conventions.md §5): 0 success; 2 bad input or usage, with one line
on stderr that names the file, column or row, and no output left behind; 3
``calibrate --strict`` and a verdict that is not ok; 1 anything else (an
internal error: one line, its traceback in a file of its own, see
:func:`crash_report`); 130 and 143 when SIGINT or SIGTERM ended the run. This module
holds the parser, the dispatch and the one place that turns every failure
into its exit code and one line. The process's entry, that installs the
signal handlers before anything heavy is imported, is
:mod:`~eascal.cli.entry`.
"""

from __future__ import annotations

# Only light imports here: this module comes before the signal handlers
# (eascal.cli.entry); argparse, importlib and warnings are imported on use.
import os
import sys

from eascal import __version__, interrupts
from eascal.cli.exit_codes import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_OK, exit_code_of_signal
from eascal.errors import InputError

__all__ = ["main", "build_parser", "interrupted", "crash_report", "COMMANDS", "EXIT_OK", "EXIT_FAILURE",
           "EXIT_BAD_INPUT"]

#: The subcommands, in the order of ``eascal --help``; each the module of its name.
COMMANDS = ("simulate", "reconstruct", "calibrate", "convert", "plan", "report", "history",
            "paper", "demo", "cache")
#: The subcommands that run numba kernels: on a cold cache they announce the
#: compilation (:func:`eascal.progress.compile_note`); the others import no numba.
KERNEL_COMMANDS = ("simulate", "reconstruct", "calibrate", "convert", "plan", "paper", "demo")


_PARSER_CLASS = []


def _parser_class():
    """argparse with one-line usage errors (exit code 2), defined on first use."""
    if not _PARSER_CLASS:
        import argparse

        class _Parser(argparse.ArgumentParser):
            def error(self, message):
                raise InputError(f"{message} (see '{self.prog} --help')")

        _PARSER_CLASS.append(_Parser)
    return _PARSER_CLASS[0]


def build_parser(command: str | None = None) -> argparse.ArgumentParser:  # noqa: F821 - lazy
    """The parser of ``eascal``.

    Parameters
    ----------
    command : str, optional
        Build only this subcommand's options (the others get their name and
        help): a command then imports only what it needs. Default: all.

    Examples
    --------
    >>> args = build_parser("report").parse_args(["report", "s.json", "--output", "r.html"])
    >>> args.command, str(args.output)
    ('report', 'r.html')
    >>> build_parser().parse_args(["plan"])
    Traceback (most recent call last):
    eascal.errors.InputError: the following arguments are required: --target (see 'eascal plan --help')
    """
    import importlib

    parser_class = _parser_class()
    parser = parser_class(prog="eascal", description="Off-line timing calibration of EAS "
                          "arrays with the Characteristic Plane method (He et al. 2007).")
    parser.add_argument("--version", action="version", version=f"eascal {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=parser_class)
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


def main(argv=None, *, progress_lines: bool = False) -> int:
    """Run ``eascal`` with ``argv``; the exit code.

    ``argv=None`` runs the process's command, ``sys.argv[1:]``, with the
    signal handlers of :mod:`eascal.cli.entry` (the console script of an
    install older than that entry point lands here). ``progress_lines``:
    the progress off a terminal as lines on stderr (the command's own
    process); by default only a bar on a terminal, the stderr of a Python
    caller being its own.

    >>> main(["calibrate"])
    2
    """
    if argv is None:
        from eascal.cli.entry import main as entry

        return entry()
    argv = list(argv)
    interrupts.begin_run()
    prog = "eascal"
    try:
        args = build_parser(_command_of(argv)).parse_args(argv)
        prog = f"eascal {args.command}"
        args.progress_lines = progress_lines
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("always")
            # Python's own note of a file left open (e.g. by an import a signal
            # cut short) is for developers, as Python's default has it.
            warnings.simplefilter("ignore", ResourceWarning)
            warnings.showwarning = _show_warning
            with _compile_note(args):
                code = args.run(args)
        # A signal whose exception a library swallowed still ends the run.
        interrupts.check()
        return code
    except KeyboardInterrupt as err:
        return interrupted(prog, err)
    except InputError as err:
        if interrupts.received() is not None:
            return interrupted(prog)
        print(f"{prog}: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as err:
        if interrupts.received() is not None:
            return interrupted(prog)
        # The machine, not the input: a full disk, a vanished mount. Outputs
        # are written atomically, so nothing partial is left.
        where = f"{err.filename}: " if err.filename else ""
        print(f"{prog}: error: {where}{err.strerror or err}; no output written", file=sys.stderr)
        return EXIT_FAILURE
    except Exception as err:  # noqa: BLE001 - the one place that turns any failure into exit 1
        if interrupts.received() is not None:
            # A library that turned the signal's exception into its own.
            return interrupted(prog)
        report = crash_report(err)
        where = f"; the traceback is in {report} (please report it)" if report else ""
        print(f"{prog}: internal error: {type(err).__name__}: {' '.join(str(err).split())}{where}",
              file=sys.stderr)
        return EXIT_FAILURE


def _without_numba_extensions() -> None:
    """Do not load numba's extension entry points in the command's process.

    numba loads every installed ``numba_extensions`` entry point before its
    first compilation or cache load; awkward (installed for the ROOT reader)
    registers one, whose import costs ~0.5 s of every command's start.
    eascal's kernels take numpy arrays only (the ROOT reader converts
    uproot's arrays before any kernel sees them), so the command, which owns
    its process, marks numba's extensions as loaded. The library never does
    this: a user's own process keeps every extension. If numba renames the
    flag, this does nothing and the extensions load as before.
    """
    try:
        from numba.core import entrypoints
    except ImportError:  # pragma: no cover - numba is a dependency
        return
    if hasattr(entrypoints, "_already_initialized"):
        entrypoints._already_initialized = True


def _compile_note(args):
    """The compilation's note of a command that runs kernels, in its progress
    mode; nothing for the others."""
    import contextlib

    if args.command not in KERNEL_COMMANDS:
        return contextlib.nullcontext()
    _without_numba_extensions()
    from eascal.cli.arguments import progress_mode
    from eascal.progress import compile_note

    return compile_note(progress_mode(args))


def crash_report(err: BaseException) -> str | None:
    """Write the traceback of an internal error to a file of its own in the
    system's temporary folder; its name (None when it cannot be written).

    The user sees one line; the traceback, for a bug report, is kept apart
    from the outputs (none is written) and from the user's folders.

    >>> from pathlib import Path
    >>> try:
    ...     raise RuntimeError("a bug")
    ... except RuntimeError as err:
    ...     path = Path(crash_report(err))
    >>> text = path.read_text(); path.unlink()
    >>> text.splitlines()[0], text.splitlines()[-1]
    ('Traceback (most recent call last):', 'RuntimeError: a bug')
    """
    import tempfile
    import traceback

    try:
        fd, path = tempfile.mkstemp(prefix="eascal-crash-", suffix=".txt")
        with os.fdopen(fd, "w") as f:
            f.write("".join(traceback.format_exception(type(err), err, err.__traceback__)))
    except OSError:
        return None
    return path


def interrupted(prog: str, err: BaseException | None = None) -> int:
    """Print the one line of a run that a signal ended; its exit code.

    The signal is ``err``'s (:class:`eascal.interrupts.Interrupted`), else the
    first one received; a plain ``KeyboardInterrupt`` (no handler installed)
    counts as SIGINT. The line says which outputs stand: none, or those
    published before the signal was raised (docs/conventions.md §5).

    >>> import contextlib, io
    >>> interrupts.begin_run()      # a new run: nothing published yet
    >>> with contextlib.redirect_stderr(io.StringIO()) as err:
    ...     code = interrupted("eascal calibrate", KeyboardInterrupt())
    >>> code, err.getvalue()
    (130, 'eascal calibrate: interrupted (SIGINT); no output written\\n')
    """
    err = err if isinstance(err, interrupts.Interrupted) else None
    signum = err.signum if err else interrupts.received() or interrupts.SIGINT
    name = interrupts.Interrupted(signum).name
    written = interrupts.written()
    outputs = (f"the outputs written before it stand complete: {', '.join(written)}" if written
               else "no output written")
    print(f"{prog}: interrupted ({name}); {outputs}", file=sys.stderr)
    return exit_code_of_signal(signum)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"eascal: warning: {message}", file=sys.stderr)


