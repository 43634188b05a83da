"""The process's entry: the ``eascal`` console script and ``python -m eascal.cli``.

It installs the signal handlers (:mod:`eascal.interrupts`) before anything
heavy is imported, so that a SIGINT or SIGTERM at any instant of a run, its
imports included, ends it with one line and exit 130 or 143 (docs/conventions.md
§5); then it runs :func:`eascal.cli.main`. Only the interpreter's own start-up
comes before the handlers: a signal then ends the process as the signal's
default does (the shell reports 130 or 143), before eascal has read or written
anything. Importing this module imports nothing but :mod:`eascal.interrupts`
and the light :mod:`eascal.cli` package module.
"""

from __future__ import annotations

import sys

from eascal import interrupts

__all__ = ["main"]


def main() -> int:
    """Run the command of ``sys.argv``; the exit code.

    Once the command has returned, the signals are ignored: the run is over
    and its outputs stand; what is left is the interpreter's exit.

    >>> import subprocess
    >>> subprocess.run([sys.executable, "-m", "eascal.cli", "calibrate"],
    ...                capture_output=True).returncode
    2
    """
    interrupts.install()
    prog = "eascal"
    try:
        from eascal.cli import main as run_command

        code = run_command(sys.argv[1:], progress_lines=True)
        interrupts.ignore()
    except KeyboardInterrupt as err:
        # Between the handlers and the command's own guard, or just after it.
        interrupts.ignore()
        from eascal.cli import interrupted

        code = interrupted(prog, err)
    return code
