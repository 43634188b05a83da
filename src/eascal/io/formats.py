"""Hits file formats: what a reader and a writer of one do, and which a path gets.

Each format lives in one module (:mod:`eascal.io.parquet`,
:mod:`eascal.io.root`, :mod:`eascal.io.csvfiles`) that describes itself with
a :class:`HitsFormat` and hands it to :func:`register_format`:

- its *source*, a :class:`HitsSource`: opened on a path, it checks the
  schema (columns, branches, types) at once, then yields the rows as
  :class:`~eascal.io.validate.RawBatch` es; :mod:`eascal.io.chunks` does the
  rest of the checks, common to every format;
- its *writer*, a :class:`HitsWriter` subclass, which
  :func:`open_hits_writer` makes for a temporary file and renames when done.

:func:`hits_file_format` picks the format from the suffix of a path (a
directory and an unknown suffix are Parquet), :func:`hits_source` opens the
source of a path. A new format is one module that registers a
:class:`HitsFormat`, imported by :mod:`eascal.io`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.io.atomic import atomic_output
from eascal.io.validate import RawBatch

__all__ = [
    "HIT_FIELDS", "hit_fields", "BATCH_ROWS", "ROW_GROUP_ROWS", "DEFAULT_FORMAT",
    "HitsSource", "HitsWriter", "HitsFormat", "register_format", "hits_formats",
    "hits_file_format", "hits_source", "open_hits_writer", "file_detector_ids", "event_of_rows",
]

#: The fields of a hit and what a file may hold for each.
HIT_FIELDS = ("event_id", "detector_id", "time_ns", "charge")


def hit_fields(with_charge: bool) -> list[str]:
    """The fields a reader reads of each hit: :data:`HIT_FIELDS`, the charge
    only ``with_charge``.

    >>> hit_fields(False)
    ['event_id', 'detector_id', 'time_ns']
    """
    return list(HIT_FIELDS if with_charge else HIT_FIELDS[:3])


#: Rows read from a file at a time (fewer when the chunk is smaller).
BATCH_ROWS = 1 << 18
#: Rows per Parquet row group written by default.
ROW_GROUP_ROWS = 1_048_576
#: The format of a directory and of a path whose suffix no format claims.
DEFAULT_FORMAT = "parquet"


class HitsSource(Protocol):
    """The reader of one hits input, as a format module provides it.

    Attributes
    ----------
    format : str
        The name of its format.
    path : pathlib.Path
        The input; ``files`` the files it is read from, in order.
    names : dict of str to str
        The column (or branch) of each field of :data:`HIT_FIELDS` present.
    jagged : bool
        Whether a row is an event (a jagged ROOT tree) rather than a hit.
    rows_per_file : list of int or None
        Rows of each file when every hit is one row of its file, the rows
        counted from 0 (Parquet, flat ROOT); None otherwise.

    Examples
    --------
    The source of a CSV of three hits, from :func:`hits_source`:

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = Path(tmp) / "hits.csv"
    ...     _ = path.write_text("event_id,detector_id,time_ns\\n1,0,0.5\\n1,1,1.5\\n2,2,2.5\\n")
    ...     source = hits_source(path)
    ...     source.format, source.count(read=True), source.jagged, source.names["time_ns"]
    ('csv', 3, False, 'time_ns')
    """

    format: str
    path: Path
    files: list[Path]
    names: dict[str, str]
    jagged: bool

    @property
    def rows_per_file(self) -> list[int] | None: ...

    def with_charge(self, use_charge: bool) -> bool:
        """Whether the batches carry a charge when ``use_charge`` asks for one."""

    def count(self, *, read: bool = False) -> int | None:
        """Hits of the input; None when it takes reading the data and not ``read``."""

    def batches(self, file: Path, with_charge: bool, batch_rows: int,
                extra: str | None = None) -> Iterator[RawBatch]:
        """The rows of ``file`` in batches of at most ``batch_rows``.

        ``extra``: one more column (or branch) to read as float64, into
        :attr:`RawBatch.extra` (a hit cut, :mod:`eascal.io.hitfilter`); a
        missing or non-numeric one is an InputError naming it. Only passed
        when a cut is asked for, so a source may leave it out until then.
        """

    def locate(self, event_id: int) -> tuple[Path, int]:
        """File and row where ``event_id`` first is (for a message)."""


def file_detector_ids(geometry: ArrayGeometry) -> np.ndarray:
    """The geometry's ids as written into files: int32 when they all fit, else int64.

    >>> file_detector_ids(ArrayGeometry([1, 2], [0.0, 1.0], [0.0, 0.0])).dtype
    dtype('int32')
    """
    ids = geometry.detector_id
    int32 = np.iinfo(np.int32)
    if int32.min <= ids.min() and ids.max() <= int32.max:
        return ids.astype(np.int32)
    return ids


def event_of_rows(hits: Hits, start: int, stop: int) -> np.ndarray:
    """Event id of the hits ``start:stop``.

    >>> hits = Hits(np.array([0, 2, 2, 3]), np.zeros(3, np.int32), np.zeros(3),
    ...             np.array([7, 8, 9]))
    >>> event_of_rows(hits, 0, 3)
    array([7, 7, 9])
    """
    # Each event overlapping the rows repeated by its rows among them: one
    # pass over the rows (a search per row cost ~20x more).
    offsets = hits.event_offsets
    first = int(np.searchsorted(offsets, start, side="right")) - 1
    last = int(np.searchsorted(offsets, stop, side="left"))
    rows = np.diff(np.clip(offsets[first:last + 1], start, stop))
    return np.repeat(hits.event_id[first:last].astype(np.int64, copy=False), rows)


class HitsWriter:
    """Writes :class:`~eascal.hits.Hits` chunk by chunk into one hits file.

    Made by :func:`open_hits_writer`; call :meth:`write` once per chunk. The
    first chunk fixes whether the file has a charge: every chunk must agree.
    A format subclasses it with ``_start`` (the header or schema, once the
    charge is known), ``_write`` (one chunk) and ``_close``.

    Attributes
    ----------
    n_events, n_hits : int
        What was written so far.

    Examples
    --------
    >>> import tempfile
    >>> geometry = ArrayGeometry([10, 11], [0.0, 5.0], [0.0, 0.0])
    >>> hits = Hits(np.array([0, 2]), np.array([0, 1], np.int32), np.array([0.0, 1.5]),
    ...             np.array([7]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     with open_hits_writer(Path(d) / "h.csv", geometry) as writer:
    ...         writer.write(hits)
    ...         writer.write(hits)
    ...     print(writer.n_events, writer.n_hits)
    2 4
    """

    format = ""

    def __init__(self, temp: Path, geometry: ArrayGeometry):
        self._temp = temp
        self._n_detectors = len(geometry)
        self._ids = file_detector_ids(geometry)
        self.with_charge: bool | None = None
        #: Key-value metadata of the file, for the formats that keep it (Parquet).
        self.metadata: dict[str, str] = {}
        self.n_events = 0
        self.n_hits = 0

    @classmethod
    def check_available(cls) -> None:
        """Raise InputError, before any file is made, if the format cannot be written."""

    @classmethod
    def open(cls, temp: Path, geometry: ArrayGeometry, *, layout, row_group_size: int):
        """The writer of ``temp``; a format takes the options it has."""
        return cls(temp, geometry)

    def write(self, hits: Hits) -> None:
        """Append the events of ``hits``.

        Raises
        ------
        ValueError
            For a detector index outside the geometry, or a charge present in
            one chunk and not in another.
        """
        index = hits.detector_index
        if hits.n_hits and (index.min() < 0 or index.max() >= self._n_detectors):
            raise ValueError("hits refer to detector indices outside a geometry of "
                             f"{self._n_detectors} detectors")
        has_charge = hits.charge is not None
        if self.with_charge is None:
            self.with_charge = has_charge
            self._start()
        elif has_charge != self.with_charge:
            raise ValueError("every chunk written must have a charge, or none")
        self._write(hits)
        self.n_events += hits.n_events
        self.n_hits += hits.n_hits

    def _finish(self) -> None:
        if self.with_charge is None:  # nothing written: an empty file of the right schema
            self.with_charge = False
            self._start()
        self._close()

    def _abort(self) -> None:
        with contextlib.suppress(Exception):
            self._close()

    def _start(self) -> None:  # pragma: no cover - every format defines it
        raise NotImplementedError

    def _write(self, hits: Hits) -> None:  # pragma: no cover
        raise NotImplementedError

    def _close(self) -> None:  # pragma: no cover
        raise NotImplementedError


# =============================================================== registry
@dataclass(frozen=True)
class HitsFormat:
    """One hits file format, as its module registers it.

    Parameters
    ----------
    name : str
        ``"parquet"``, ``"root"``, ``"csv"``, …
    suffixes : tuple of str
        Lower-case suffixes of its files (``".root"``); a directory is
        always :data:`DEFAULT_FORMAT`.
    source : callable
        ``source(path)`` (``source(path, layout)`` with ``takes_layout``):
        the :class:`HitsSource` of a path, its schema checked.
    writer : type of HitsWriter
    takes_layout : bool
        Whether the format takes a layout (a :class:`~eascal.io.RootLayout`,
        the station of a HiSPARC file) to find its hits.
    writable : bool
        Whether ``eascal convert`` can write it (HiSPARC files are read only).

    Examples
    --------
    >>> hits_formats()["csv"].suffixes
    ('.csv',)
    """

    name: str
    suffixes: tuple[str, ...]
    source: Callable[..., HitsSource]
    writer: type[HitsWriter]
    takes_layout: bool = False
    writable: bool = True


_FORMATS: dict[str, HitsFormat] = {}


def register_format(fmt: HitsFormat) -> HitsFormat:
    """Make ``fmt`` known to :func:`hits_file_format`, the readers and the writers.

    >>> register_format(hits_formats()["csv"]).name  # registering again replaces it
    'csv'
    """
    _FORMATS[fmt.name] = fmt
    return fmt


def hits_formats() -> dict[str, HitsFormat]:
    """The formats registered, by name.

    >>> sorted(hits_formats())
    ['csv', 'hisparc', 'parquet', 'root']
    """
    return dict(_FORMATS)


def hits_file_format(path) -> str:
    """The format of a hits path: ``"parquet"``, ``"root"``, ``"csv"`` or ``"hisparc"``.

    A directory, a ``.parquet`` file and any other suffix are Parquet (as
    :func:`~eascal.io.read_hits` has always read them); ``.root`` is ROOT,
    ``.csv`` is CSV and ``.h5`` / ``.hdf5`` HiSPARC ESD, in any letter case.

    >>> hits_file_format("run1.ROOT"), hits_file_format("run1.csv"), hits_file_format("run1.pq")
    ('root', 'csv', 'parquet')
    """
    path = Path(path)
    suffix = path.suffix.lower()
    for fmt in _FORMATS.values():
        if fmt.name != DEFAULT_FORMAT and suffix in fmt.suffixes and not path.is_dir():
            return fmt.name
    return DEFAULT_FORMAT


def hits_source(path, layout=None) -> HitsSource:
    """The source of a hits path; its schema is checked now.

    Raises
    ------
    InputError
        For a path that does not exist, a layout for a format that takes
        none, or a bad schema (as :func:`~eascal.io.read_hits`).

    Examples
    --------
    >>> hits_source("no/such/hits.parquet")
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: no/such/hits.parquet: no such file or directory
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file or directory", file=path)
    fmt = _FORMATS[hits_file_format(path)]
    if fmt.takes_layout:
        return fmt.source(path, layout)
    if layout is not None:
        raise InputError("a ROOT layout was given but this is not a .root file", file=path)
    return fmt.source(path)


@contextlib.contextmanager
def open_hits_writer(path, geometry: ArrayGeometry, *, format: str | None = None,
                     layout=None, row_group_size: int = ROW_GROUP_ROWS, metadata=None):
    """Write a hits file chunk by chunk, atomically (:func:`~eascal.io.atomic_output`).

    Yields a :class:`HitsWriter`; the file appears when the block ends and
    not at all if it raises (an error, ``KeyboardInterrupt``, a full disk).

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.
    geometry : ArrayGeometry
        The geometry that the hits' detector indices refer to.
    format : {"parquet", "root", "csv"}, optional
        Default: from the suffix of ``path`` (:func:`hits_file_format`).
    layout : RootLayout, optional
        Tree, layout and branch names of a ROOT file (default
        ``RootLayout()``: a flat tree ``hits``). Only for ROOT.
    row_group_size : int, optional
        Rows per Parquet row group.
    metadata : dict of str to str, optional
        Key-value metadata of the file (such as the run id of a simulation,
        :mod:`eascal.io.run_id`); kept by Parquet, dropped by the other formats.

    Raises
    ------
    InputError
        When the file cannot be created, or a layout is given for a file that
        is not ROOT.
    ValueError
        For an unknown format or a row group size < 1.

    Examples
    --------
    >>> import tempfile
    >>> from eascal.io import read_hits
    >>> geometry = ArrayGeometry([10, 11], [0.0, 5.0], [0.0, 0.0])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     with open_hits_writer(Path(d) / "h.parquet", geometry) as writer:
    ...         writer.write(Hits(np.array([0, 2]), np.array([1, 0], np.int32),
    ...                           np.array([0.0, 1.5]), np.array([7])))
    ...     print(writer.format, read_hits(Path(d) / "h.parquet", geometry).time_ns)
    parquet [0.  1.5]
    """
    name = hits_file_format(path) if format is None else format
    if name not in _FORMATS:
        raise ValueError(f"unknown hits format {name!r}")
    if row_group_size < 1:
        raise ValueError("row_group_size must be at least 1")
    fmt = _FORMATS[name]
    if layout is not None and not fmt.takes_layout:
        raise InputError("a ROOT layout was given but the output is not a ROOT file", file=path)
    fmt.writer.check_available()  # before creating anything
    with atomic_output(path) as temp:
        writer = fmt.writer.open(temp, geometry, layout=layout, row_group_size=row_group_size)
        writer.metadata = dict(metadata or {})
        try:
            yield writer
        except BaseException:
            writer._abort()
            raise
        writer._finish()
