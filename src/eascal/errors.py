"""Exceptions of eascal.

:class:`InputError` is raised for anything wrong with what the user gave: a
file, a column, a row, an option. Its message is one line that names where the
problem is; the command line prints it and exits with code 2.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: a file, column, row or option that eascal cannot use.

    Parameters
    ----------
    message : str
        What is wrong, in one line.
    file : str, optional
        The file concerned.
    column : str, optional
        The column concerned.
    row : int, optional
        The 0-based row of the file concerned.
    """

    def __init__(self, message: str, *, file=None, column=None, row=None):
        self.file = None if file is None else str(file)
        self.column = column
        self.row = row
        self.reason = message
        where = []
        if self.file is not None:
            where.append(self.file)
        if column is not None:
            where.append(f"column '{column}'")
        if row is not None:
            where.append(f"row {row}")
        text = ": ".join([", ".join(where), message]) if where else message
        super().__init__(" ".join(text.split()))  # always a single line


class ConvergenceWarning(UserWarning):
    """The passes or the pre-modulation updates ran out before convergence."""


class IllConditionedWarning(UserWarning):
    """The pre-modulation step amplifies the noise by 1/|k| with |k| < 0.1."""
