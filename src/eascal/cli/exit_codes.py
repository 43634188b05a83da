"""Exit codes of the ``eascal`` command (docs/conventions.md §5).

0 success; 2 bad input or usage (one line on stderr that names the file,
column or row, and no output left behind); 1 anything else.
"""

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2
