"""The folder of a simulated run: the files ``eascal simulate`` writes.

A run folder holds :data:`RUN_FILES`: the hits, the geometry, the true
offsets and the true events (docs/conventions.md §5). It can be given where a
directory of hits is expected (:func:`is_run_folder`: its hits are
:data:`HITS_FILE` alone, not every ``*.parquet`` beside it) and as the
``--truth`` of ``eascal calibrate``. It sits beside :mod:`eascal.hits`, below
:mod:`eascal.io` (which reads a run folder as hits) and :mod:`eascal.cli`
(which writes and checks it), and imports nothing of the package.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["HITS_FILE", "GEOMETRY_FILE", "TRUTH_OFFSETS_FILE", "TRUTH_EVENTS_FILE", "RUN_FILES",
           "TRUTH_OFFSET_CHANGES_FILE", "OPTIONAL_RUN_FILES", "is_run_folder"]

HITS_FILE = "hits.parquet"
GEOMETRY_FILE = "geometry.csv"
TRUTH_OFFSETS_FILE = "truth_offsets.csv"
TRUTH_EVENTS_FILE = "truth_events.parquet"
#: The files of a simulated run, in the order ``eascal simulate`` writes them.
RUN_FILES = (HITS_FILE, GEOMETRY_FILE, TRUTH_OFFSETS_FILE, TRUTH_EVENTS_FILE)
#: The jumps and drifts of the offsets (``simulate --offset-jump/--offset-drift``).
TRUTH_OFFSET_CHANGES_FILE = "truth_offset_changes.csv"
#: Files a run holds only when its options ask for them.
OPTIONAL_RUN_FILES = (TRUTH_OFFSET_CHANGES_FILE,)


def is_run_folder(directory) -> bool:
    """Whether ``directory`` is the folder of a simulated run.

    It is when it holds both :data:`HITS_FILE` and :data:`TRUTH_EVENTS_FILE`:
    the pair that no plain directory of hits files has, since the events file
    is no hits file.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     before = is_run_folder(d)
    ...     for name in RUN_FILES:
    ...         _ = (Path(d) / name).write_bytes(b"")
    ...     print(before, is_run_folder(d))
    False True
    """
    directory = Path(directory)
    return (directory / HITS_FILE).is_file() and (directory / TRUTH_EVENTS_FILE).is_file()
