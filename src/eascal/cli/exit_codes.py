"""Exit codes of the ``eascal`` command (docs/conventions.md §5).

0 success; 2 bad input or usage (one line on stderr that names the file,
column or row, and no output left behind); 3 ``calibrate --strict`` and a
verdict that is not 'ok' (the outputs are written, the verdict in them);
1 anything else.
"""

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2

#: ``calibrate --strict``: the calibration's verdict is 'warning' or 'failed'
#: (eascal.calib.verdict).
EXIT_NOT_TRUSTED = 3
