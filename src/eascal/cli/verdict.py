"""The verdict of ``eascal calibrate`` on the command line: one stderr line
per reason, the status in the success line, and ``--strict`` (exit 3 when
the verdict is not 'ok'). The checks themselves are :mod:`eascal.calib.verdict`'s.
"""

from __future__ import annotations

import contextlib
import sys
import warnings

from eascal.cli.exit_codes import EXIT_NOT_TRUSTED, EXIT_OK

__all__ = ["add_strict_argument", "reported_by_verdict", "print_reasons", "exit_code"]


def add_strict_argument(parser) -> None:
    """Add ``--strict`` to ``parser``.

    >>> import argparse
    >>> p = argparse.ArgumentParser(); add_strict_argument(p)
    >>> p.parse_args(["--strict"]).strict, p.parse_args([]).strict
    (True, False)
    """
    parser.add_argument("--strict", action="store_true",
                        help=f"exit with {EXIT_NOT_TRUSTED} when the calibration's verdict is "
                        "not ok (warning or failed; the outputs are still written, with the "
                        "verdict in the summary and the report)")


@contextlib.contextmanager
def reported_by_verdict():
    """Hold back the convergence and pre-modulation warnings of the
    calibration, which the verdict reports as its reasons (one line each,
    not two).

    >>> from eascal.errors import ConvergenceWarning
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     with reported_by_verdict():
    ...         warnings.warn("no convergence", ConvergenceWarning)
    >>> caught
    []
    """
    from eascal.errors import ConvergenceWarning, IllConditionedWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        warnings.simplefilter("ignore", IllConditionedWarning)
        yield


def print_reasons(verdict: dict, command: str = "calibrate", file=None) -> None:
    """One line per reason of ``verdict`` on stderr: ``eascal calibrate:
    warning: …`` (or ``failed:``).

    >>> print_reasons({"status": "warning", "reasons": [
    ...     {"check": "not_converged", "level": "warning", "message": "no convergence"}]},
    ...     file=sys.stdout)
    eascal calibrate: warning: no convergence
    """
    for reason in verdict["reasons"]:
        print(f"eascal {command}: {reason['level']}: {reason['message']}",
              file=sys.stderr if file is None else file)


def exit_code(verdict: dict, strict: bool) -> int:
    """The exit code of a calibration that wrote its outputs.

    >>> exit_code({"status": "ok"}, True), exit_code({"status": "failed"}, False)
    (0, 0)
    >>> exit_code({"status": "warning"}, True)
    3
    """
    return EXIT_NOT_TRUSTED if strict and verdict["status"] != "ok" else EXIT_OK
