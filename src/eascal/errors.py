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

    >>> err = InputError("time is nan", file="hits.csv", column="time_ns", row=3)
    >>> str(err), err.reason
    ("hits.csv, column 'time_ns', row 3: time is nan", 'time is nan')
    >>> str(InputError("a message over\\n    two lines"))             # always one line
    'a message over two lines'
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
    """The passes or the pre-modulation updates ran out before convergence.

    Two passes are not enough for 3 × 3 detectors whose offsets start 3 ns off:

    >>> import warnings
    >>> from eascal import ArrayGeometry, CalibrationConfig, SimulationConfig, calibrate, simulate
    >>> geometry = ArrayGeometry.square_grid(3, side=20.0)
    >>> sim = simulate(geometry, SimulationConfig(n_events=2_000, seed=1))
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     result = calibrate(sim.hits, geometry, CalibrationConfig(max_passes=2, min_hits=10))
    >>> result.converged, caught[0].category.__name__
    (False, 'ConvergenceWarning')
    >>> print(caught[0].message)
    no convergence in 2 passes: the largest offset change of the last pass was 0.0337 ns (tolerance 0.001 ns)
    """


class IllConditionedWarning(UserWarning):
    """The pre-modulation step amplifies the noise by 1/|k| with |k| < 0.1.

    A UserWarning of its own, so that it can be filtered apart:

    >>> import warnings
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("error", IllConditionedWarning)
    ...     warnings.warn("k = 0.05", IllConditionedWarning)
    Traceback (most recent call last):
        ...
    eascal.errors.IllConditionedWarning: k = 0.05
    """
