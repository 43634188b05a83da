"""Exit codes of the ``eascal`` command (docs/conventions.md §5).

0 success; 2 bad input or usage (one line on stderr that names the file,
column or row, and no output left behind); 3 ``calibrate --strict`` and a
verdict that is not 'ok' (the outputs are written, the verdict in them);
1 anything else; 128 + the signal's number when SIGINT (130) or SIGTERM
(143) ended the run, the shells' convention for a process that a signal ended.
"""

from eascal.interrupts import SIGINT, SIGTERM

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2

#: ``calibrate --strict``: the calibration's verdict is 'warning' or 'failed'
#: (eascal.calib.verdict).
EXIT_NOT_TRUSTED = 3
#: What the shells add to a signal's number for the status of a process it ended.
EXIT_SIGNAL_BASE = 128


def exit_code_of_signal(signum: int) -> int:
    """The exit code of a run that the signal ``signum`` ended.

    >>> import signal
    >>> exit_code_of_signal(signal.SIGINT), exit_code_of_signal(signal.SIGTERM)
    (130, 143)
    """
    return EXIT_SIGNAL_BASE + int(signum)


#: The exit codes of a run ended by SIGINT (Ctrl-C) and by SIGTERM.
EXIT_SIGINT, EXIT_SIGTERM = exit_code_of_signal(SIGINT), exit_code_of_signal(SIGTERM)
