"""Parquet files: the hits (a file or a directory of them) and the events file.

- :func:`write_hits` writes one :class:`~eascal.hits.Hits`;
  :class:`ParquetHitsWriter` is the writer :func:`~eascal.io.open_hits_writer`
  makes for Parquet, :class:`ParquetHitsSource` the reader behind
  :func:`~eascal.io.read_hits` and :func:`~eascal.io.iter_hits`.
  :meth:`ParquetHitsSource.read_whole` (for :func:`~eascal.io.read_hits`)
  and :meth:`ParquetHitsSource.stream_whole` (for :func:`~eascal.io.iter_hits`:
  chunks of whole events, :mod:`eascal.io.event_chunks`) read whole row
  groups (pyarrow's threads, the next ones decoded while this one is
  checked, :mod:`eascal.io.parquet_read`) through one kernel
  (:mod:`eascal.kernels.validate`); they word no error.
  :meth:`ParquetHitsSource.batches` yields the batches of the batch reader
  (:mod:`eascal.io.chunks`), which reads the input where they do not (a hit
  filter, row groups larger than a chunk) and words their faults.
- :func:`read_events` / :func:`write_events`: the optional per-event file.
- :func:`check_hits_schema` and :func:`hits_directory_files` (with
  :func:`~eascal.io.parquet_read.open_parquet`, importable from here too)
  open and check hits files for other readers (the partitions of
  :mod:`eascal.sources.distributed`).

Every file is written with page checksums and opened with their
verification, its footer checked and its decoded values checked against
the footer's statistics (:mod:`eascal.io.parquet_integrity`); the files
of ``eascal simulate`` carry a run id in their key-value metadata
(:mod:`eascal.io.run_id`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.io import formats
from eascal.io.atomic import atomic_output
from eascal.io.formats import (HIT_FIELDS, ROW_GROUP_ROWS, HitsFormat, HitsWriter,
                               event_of_rows, open_hits_writer, register_format)
from eascal.io.parquet_integrity import DecodedCheck, read_failure, write_options
from eascal.io.parquet_read import (numpy_type, open_parquet, read_whole_hits,
                                    stream_whole_hits)
from eascal.runfolder import HITS_FILE, is_run_folder
from eascal.io.validate import (INT64_MAX, DetectorLookup, RawBatch, check_cut_type,
                                check_hit_types, existing_file, first_line, int64_values)

__all__ = [
    "open_parquet", "check_hits_schema", "hits_directory_files",
    "ParquetHitsSource", "ParquetHitsWriter", "write_hits", "read_events", "write_events",
]




def _type_name(arrow_type: pa.DataType) -> str:
    """Arrow type named the numpy way (Arrow says 'double' for float64)."""
    names = {pa.float16(): "float16", pa.float32(): "float32", pa.float64(): "float64"}
    return names.get(arrow_type, str(arrow_type))


def _schema_fields(pf: pq.ParquetFile, path: Path, required: tuple[str, ...]) -> dict[str, pa.Field]:
    """{name: field} of the top-level columns, checking that ``required``
    exist and that the file has rows."""
    schema = pf.schema_arrow
    fields: dict[str, pa.Field] = {}
    for field in schema:
        if field.name in fields:
            raise InputError("appears twice in the schema", file=path, column=field.name)
        fields[field.name] = field
    for name in required:
        if name not in fields:
            raise InputError(f"missing column (the file has: {', '.join(schema.names)})",
                             file=path, column=name)
    if pf.metadata.num_rows == 0:
        raise InputError("no rows (empty file)", file=path)
    return fields


def check_hits_schema(pf: pq.ParquetFile, path: Path) -> bool:
    """Check the columns and their types of a hits file; return whether it has a charge.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.parquet"
    ...     pq.write_table(pa.table({"event_id": [1], "detector_id": [3], "time_ns": [0.5]}),
    ...                    path)
    ...     with open_parquet(path) as pf:
    ...         print(check_hits_schema(pf, path))
    False
    """
    fields = _schema_fields(pf, path, HIT_FIELDS[:3])
    present = [name for name in HIT_FIELDS if name in fields]
    check_hit_types({name: numpy_type(fields[name].type) for name in present},
                    {name: _type_name(fields[name].type) for name in present},
                    {name: name for name in present}, path)
    return "charge" in fields


def _first_null_row(column: pa.ChunkedArray) -> int:
    start = 0
    for chunk in column.chunks:
        if chunk.null_count:
            return start + int(np.flatnonzero(chunk.is_null().to_numpy(zero_copy_only=False))[0])
        start += len(chunk)
    return -1


def _checked_column(pf: pq.ParquetFile, path: Path, name: str) -> pa.ChunkedArray:
    """One whole column, its decoded values checked against the footer."""
    try:
        column = pf.read(columns=[name], use_threads=True).column(0)
    except (pa.ArrowException, OSError) as err:
        raise read_failure(path, err, [name]) from None
    check = DecodedCheck(pf, path, [name])
    check.check(name, column, 0)
    check.finish()
    return column


def _read_column(pf: pq.ParquetFile, path: Path, name: str, dtype=None, *, safe=True) -> np.ndarray:
    """One column as a numpy array, checked for nulls and cast to ``dtype``
    (with ``safe``, a value that does not fit is an InputError naming its row).

    Reading one column at a time keeps at most one column in Arrow memory
    next to the numpy arrays already made. A column of one chunk without
    nulls becomes a zero-copy (read-only) view; several chunks are joined by
    one copy.
    """
    column = _checked_column(pf, path, name)
    if column.null_count:
        raise InputError("missing value (null)", file=path, column=name, row=_first_null_row(column))
    if dtype is not None and column.type != dtype:
        try:
            column = column.cast(dtype, safe=safe)
        except pa.ArrowInvalid as err:
            # Among the integer types accepted, only uint64 can overflow int64.
            values = column.to_numpy(zero_copy_only=False)
            too_big = np.flatnonzero(values > INT64_MAX) if values.dtype == np.uint64 else []
            raise InputError(f"does not fit {dtype}: {first_line(err)}", file=path, column=name,
                             row=int(too_big[0]) if len(too_big) else None) from None
    return column.to_numpy(zero_copy_only=False)


def hits_directory_files(directory: Path) -> list[Path]:
    """The ``*.parquet`` files of a directory, in the order of their names;
    of the folder of a simulated run (:func:`eascal.runfolder.is_run_folder`),
    its hits file alone.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     for name in ("part-10.parquet", "part-02.parquet", ".part-03.parquet", "notes.txt"):
    ...         _ = (Path(d) / name).write_bytes(b"")
    ...     print([p.name for p in hits_directory_files(Path(d))])
    ['part-02.parquet', 'part-10.parquet']
    >>> with tempfile.TemporaryDirectory() as d:
    ...     for name in ("hits.parquet", "truth_events.parquet", "events.parquet"):
    ...         _ = (Path(d) / name).write_bytes(b"")
    ...     print([p.name for p in hits_directory_files(Path(d))])
    ['hits.parquet']
    """
    if is_run_folder(directory):
        # The truth events beside the hits are no hits file.
        return [directory / HITS_FILE]
    # Hidden files are skipped as the shell's glob does: they are not data
    # (editor backups, temporary files of a writer still at work).
    files = sorted((p for p in directory.iterdir()
                    if p.suffix == ".parquet" and not p.name.startswith(".") and p.is_file()),
                   key=lambda p: p.name)
    if not files:
        raise InputError("no *.parquet files in this directory", file=directory)
    return files


# ================================================================= events
def read_events(path) -> dict[str, np.ndarray]:
    """Read the events Parquet file.

    Parameters
    ----------
    path : str or os.PathLike
        Parquet file with ``event_id`` (any integer type, unique) and
        optionally ``timestamp_ns`` (int64 ns, docs/conventions.md §1) and any other
        columns (truth directions, energies, …).

    Returns
    -------
    dict of str to ndarray
        Every column, in file order; ``event_id`` as int64.

    Raises
    ------
    InputError
        For a missing or unreadable file, a missing ``event_id``, a column
        of the wrong type (a float ``timestamp_ns`` included), an empty file,
        a null in ``event_id`` or ``timestamp_ns``, or a repeated event id
        (the message names both rows). Rows are 0-based rows of the file.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_events(Path(d) / "events.parquet", {"event_id": [7, 8], "theta": [0.1, 0.2]})
    ...     events = read_events(Path(d) / "events.parquet")
    >>> events["event_id"], events["theta"]
    (array([7, 8]), array([0.1, 0.2]))
    """
    path = existing_file(path)
    with open_parquet(path) as pf:
        fields = _schema_fields(pf, path, ("event_id",))
        if not pa.types.is_integer(fields["event_id"].type):
            raise InputError(f"is {_type_name(fields['event_id'].type)}, expected an integer type",
                             file=path, column="event_id")
        if "timestamp_ns" in fields and fields["timestamp_ns"].type != pa.int64():
            raise InputError(f"is {_type_name(fields['timestamp_ns'].type)}; absolute times "
                             "must be int64 ns (a float64 resolves only ~0.24 µs at 1.7e9 s)",
                             file=path, column="timestamp_ns")
        columns = {}
        for name in fields:
            strict = name in ("event_id", "timestamp_ns")
            if strict:
                columns[name] = _read_column(pf, path, name, pa.int64())
            else:
                columns[name] = _checked_column(pf, path, name).to_numpy(zero_copy_only=False)
    event_id = columns["event_id"]
    order = np.argsort(event_id, kind="stable")
    repeat = np.flatnonzero(event_id[order][1:] == event_id[order][:-1])
    if repeat.size:
        k = repeat[np.argmin(order[repeat + 1])]
        first, second = int(order[k]), int(order[k + 1])
        raise InputError(f"event_id {event_id[second]} appears twice (rows {first} and {second})",
                         file=path, column="event_id", row=second)
    return columns


def write_events(path, columns: dict[str, np.ndarray], *, metadata=None) -> None:
    """Write the events Parquet file.

    Parameters
    ----------
    path : str or os.PathLike
        Written atomically (:func:`~eascal.io.atomic_output`).
    columns : dict of str to array_like
        1-D columns of one length; ``event_id`` (integers, written as int64)
        is required, ``timestamp_ns`` must be int64 ns when present.
    metadata : dict of str to str, optional
        Key-value metadata of the file (the run id of a simulation).

    Raises
    ------
    ValueError
        For a missing ``event_id``, columns of different lengths or not 1-D,
        a non-integer ``event_id`` or a ``timestamp_ns`` that is not int64.

    Examples
    --------
    >>> write_events("events.parquet", {"event_id": [1, 2], "timestamp_ns": [1.5, 2.5]})
    Traceback (most recent call last):
    ...
    ValueError: timestamp_ns must be int64 ns (docs/conventions.md §1), not float64
    """
    arrays = {name: np.asarray(values) for name, values in columns.items()}
    if "event_id" not in arrays:
        raise ValueError("the events need an 'event_id' column")
    if not np.issubdtype(arrays["event_id"].dtype, np.integer):
        raise ValueError(f"event_id must be integers, not {arrays['event_id'].dtype}")
    arrays["event_id"] = arrays["event_id"].astype(np.int64, copy=False)
    if "timestamp_ns" in arrays and arrays["timestamp_ns"].dtype != np.int64:
        raise ValueError(f"timestamp_ns must be int64 ns (docs/conventions.md §1), "
                         f"not {arrays['timestamp_ns'].dtype}")
    n = arrays["event_id"].shape
    for name, values in arrays.items():
        if values.ndim != 1 or values.shape != n:
            raise ValueError(f"column {name!r} must be 1-D with one entry per event")
    table = pa.table({name: _arrow_array(values) for name, values in arrays.items()},
                     metadata=metadata or None)
    with atomic_output(path) as temp:
        pq.write_table(table, temp, **write_options(table.schema))


# ============================================================ hits source
class ParquetHitsSource:
    """A hits Parquet file, or a directory of them read in name order
    (a :class:`~eascal.io.formats.HitsSource`).

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.parquet"
    ...     pq.write_table(pa.table({"event_id": [1, 1], "detector_id": [3, 4],
    ...                              "time_ns": [0.5, 1.5], "charge": [2, 3]}), path)
    ...     source = ParquetHitsSource(path)
    ...     batch = next(source.batches(path, with_charge=True, batch_rows=10))
    >>> source.count(), source.rows_per_file, batch.charge
    (2, [2], array([2., 3.]))
    """

    format = "parquet"
    jagged = False
    names = {name: name for name in HIT_FIELDS}
    #: ``(a, b)``: only the rows a…b − 1 of the one file are read (None: all).
    rows = None

    def __init__(self, path: Path):
        self.path = path
        self.files = hits_directory_files(path) if path.is_dir() else [path]
        # Check every schema (footers only) before reading any data, so that
        # a bad last file fails in a second rather than after the others.
        self.has_charge, self.n_rows = [], []
        #: Rows of the largest row group (what :meth:`stream_whole` holds of each).
        self.largest_row_group = 0
        for file in self.files:
            with open_parquet(file) as pf:
                self.has_charge.append(check_hits_schema(pf, file))
                meta = pf.metadata
                self.n_rows.append(meta.num_rows)
                self.largest_row_group = max([self.largest_row_group] + [
                    meta.row_group(k).num_rows for k in range(meta.num_row_groups)])

    @property
    def rows_per_file(self) -> list[int]:
        return self.n_rows

    def with_charge(self, use_charge: bool) -> bool:
        with_charge = use_charge and any(self.has_charge)
        if with_charge and not all(self.has_charge):
            lacking = self.files[self.has_charge.index(False)]
            having = self.files[self.has_charge.index(True)]
            raise InputError(f"missing column, which {having.name} has: the files of a directory "
                             "must share their columns (or read with use_charge=False)",
                             file=lacking, column="charge")
        return with_charge

    def count(self, *, read: bool = False) -> int:
        return int(sum(self.n_rows))

    @staticmethod
    def record_batches(pf, file: Path, columns: list[str], batch_rows: int, row_groups=None):
        """Arrow record batches of ``pf`` (of ``row_groups`` only, when given),
        their values checked against the footer; a read error is an InputError."""
        batches = pf.iter_batches(batch_size=batch_rows, row_groups=row_groups, columns=columns,
                                  use_threads=True)
        check = DecodedCheck(pf, file, columns, row_groups)
        start = 0
        while True:
            try:
                batch = next(batches)
            except StopIteration:
                check.finish()
                return
            except (pa.ArrowException, OSError) as err:
                raise read_failure(file, err, columns, row_groups) from None
            for name in columns:
                check.check(name, batch.column(name), start)
            start += batch.num_rows
            yield batch

    def batches(self, file: Path, with_charge: bool, batch_rows: int, extra: str | None = None):
        names = ["detector_id", "event_id", "time_ns"] + (["charge"] if with_charge else [])
        with open_parquet(file, streaming=True) as pf:
            if extra is not None:  # the column of a hit cut, read in addition
                fields = _schema_fields(pf, file, [extra])
                kind = fields[extra].type
                check_cut_type(np.dtype(bool) if pa.types.is_boolean(kind) else numpy_type(kind),
                               _type_name(kind), extra, file)
                names.append(extra)
            start = 0
            for batch in self.record_batches(pf, file, names, batch_rows):
                values = {}
                for name in names:  # in this order, as read_hits has always checked them
                    array = batch.column(name)
                    if array.null_count:
                        row = start + int(np.flatnonzero(
                            array.is_null().to_numpy(zero_copy_only=False))[0])
                        raise InputError("missing value (null)", file=file, column=name, row=row)
                    if name in ("charge", extra) and array.type != pa.float64():
                        # An integer charge beyond 2^53 may round, which is harmless.
                        array = array.cast(pa.float64(), safe=False)
                    values[name] = array.to_numpy(zero_copy_only=False)
                    if name in ("event_id", "detector_id"):
                        values[name] = int64_values(values[name], file=file, column=name,
                                                    first_row=start)
                yield RawBatch(values["event_id"], values["detector_id"], values["time_ns"],
                               values.get("charge"), start,
                               extra=None if extra is None else values[extra])
                start += batch.num_rows

    def read_whole(self, lookup: DetectorLookup, with_charge: bool, n_detectors: int,
                   progress=None) -> Hits | None:
        """Every hit as one Hits through the row-group reader, or None on a
        fault (:func:`~eascal.io.parquet_read.read_whole_hits`).

        >>> import tempfile
        >>> geometry = ArrayGeometry([3, 4], [0.0, 5.0], [0.0, 0.0])
        >>> with tempfile.TemporaryDirectory() as d:
        ...     path = Path(d) / "h.parquet"
        ...     pq.write_table(pa.table({"event_id": [1, 1], "detector_id": [3, 4],
        ...                              "time_ns": [0.5, 1.5]}), path)
        ...     print(ParquetHitsSource(path).read_whole(DetectorLookup(geometry), False, 2))
        Hits(1 events, 2 hits)
        """
        return read_whole_hits(self, lookup, with_charge, n_detectors, progress)

    def stream_whole(self, lookup: DetectorLookup, with_charge: bool, n_detectors: int,
                     chunk_hits: int):
        """The chunks of :func:`~eascal.io.iter_hits` through the row-group
        reader, then None on a fault (:func:`~eascal.io.parquet_read.stream_whole_hits`).

        >>> import tempfile
        >>> geometry = ArrayGeometry([3, 4], [0.0, 5.0], [0.0, 0.0])
        >>> with tempfile.TemporaryDirectory() as d:
        ...     path = Path(d) / "h.parquet"
        ...     pq.write_table(pa.table({"event_id": [1, 1, 2], "detector_id": [3, 4, 4],
        ...                              "time_ns": [0.5, 1.5, 2.5]}), path)
        ...     source = ParquetHitsSource(path)
        ...     print(list(source.stream_whole(DetectorLookup(geometry), False, 2, 2)))
        [Hits(1 events, 2 hits), Hits(1 events, 1 hits)]
        """
        return stream_whole_hits(self, lookup, with_charge, n_detectors, chunk_hits)

    def locate(self, event_id: int) -> tuple[Path, int]:
        """File and row where ``event_id`` first appears (for an error message)."""
        for file in self.files:
            with open_parquet(file, streaming=True) as pf:
                start = 0
                for batch in self.record_batches(pf, file, ["event_id"], formats.BATCH_ROWS):
                    ids = batch.column(0).to_numpy(zero_copy_only=False)
                    found = np.flatnonzero(ids == event_id)
                    if found.size:
                        return file, start + int(found[0])
                    start += batch.num_rows
        raise AssertionError(f"event_id {event_id} was seen but is in no file")  # pragma: no cover


# ============================================================ hits writer
def _arrow_array(values: np.ndarray) -> pa.Array:
    """A 1-D numpy array as an Arrow array: a zero-copy view of a contiguous
    integer or float one, ``pa.array`` of any other.

    The same array as ``pa.array(values)``, which imports pandas on first use
    (~0.5-1 s of a process that only writes).

    >>> _arrow_array(np.arange(3.0)).equals(pa.array([0.0, 1.0, 2.0]))
    True
    """
    if (values.ndim == 1 and values.flags.c_contiguous
            and values.dtype.kind in "iuf" and values.dtype.isnative):
        return pa.Array.from_buffers(pa.from_numpy_dtype(values.dtype), values.size,
                                     [None, pa.py_buffer(values)])
    return pa.array(values)


class ParquetHitsWriter(HitsWriter):
    """The :class:`~eascal.io.formats.HitsWriter` of Parquet: row groups of
    ``row_group_size`` rows whatever the chunks.

    The rows of a chunk that do not fill a row group wait in a buffer of one
    row group (allocated once) for the next chunk, so a file written chunk
    by chunk has the row groups, and the bytes, of one written at once; a
    full row group inside a chunk is encoded from the chunk's own columns.
    The writer holds no reference to a chunk once :meth:`write` returns: its
    columns may be filled again at once.

    >>> import tempfile
    >>> g = ArrayGeometry([10, 11], [0.0, 5.0], [0.0, 0.0])
    >>> hits = Hits(np.array([0, 2, 3]), np.array([1, 0, 1], np.int32), np.arange(3.0),
    ...             np.array([7, 8]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     with open_hits_writer(Path(d) / "h.parquet", g, row_group_size=4) as w:
    ...         w.write(hits)
    ...         w.write(hits)
    ...     print(ParquetHitsWriter.format, pq.ParquetFile(Path(d) / "h.parquet").metadata.num_row_groups)
    parquet 2
    """

    format = "parquet"

    def __init__(self, temp, geometry, *, row_group_size: int):
        super().__init__(temp, geometry)
        self._row_group_size = row_group_size
        self._writer = None
        self._waiting = 0  # rows in the row-group buffer

    @classmethod
    def open(cls, temp, geometry, *, layout, row_group_size: int):
        return cls(temp, geometry, row_group_size=row_group_size)

    def _start(self) -> None:
        id_type = pa.int32() if self._ids.dtype == np.int32 else pa.int64()
        fields = [pa.field("event_id", pa.int64(), nullable=False),
                  pa.field("detector_id", id_type, nullable=False),
                  pa.field("time_ns", pa.float64(), nullable=False)]
        if self.with_charge:
            fields.append(pa.field("charge", pa.float64(), nullable=False))
        self._schema = pa.schema(fields)
        if self.metadata:
            self._schema = self._schema.with_metadata(self.metadata)
        self._writer = pq.ParquetWriter(self._temp, self._schema,
                                        **write_options(self._schema))
        # np.empty touches no page: a small file costs only what it uses.
        rows = self._row_group_size
        self._buffer = [np.empty(rows, np.int64), np.empty(rows, self._ids.dtype),
                        np.empty(rows)] + ([np.empty(rows)] if self.with_charge else [])
        self._ids_of_rows = np.empty(rows, self._ids.dtype)
        # Ids 0 … n − 1 in int32 are the detector indices themselves: no lookup.
        self._ids_are_indices = (self._ids.dtype == np.int32 and np.array_equal(
            self._ids, np.arange(self._ids.size)))

    def _columns(self, hits: Hits, start: int, stop: int, ids: np.ndarray) -> list[np.ndarray]:
        """The file's columns of the hits ``start:stop``, the detector ids into ``ids``."""
        index = hits.detector_index[start:stop]
        columns = [event_of_rows(hits, start, stop),
                   index if self._ids_are_indices else np.take(self._ids, index,
                                                               out=ids[:stop - start]),
                   hits.time_ns[start:stop]]
        if self.with_charge:
            columns.append(hits.charge[start:stop])
        return columns

    def _write_row_group(self, columns: list[np.ndarray]) -> None:
        self._writer.write_table(pa.Table.from_arrays([_arrow_array(c) for c in columns],
                                                      schema=self._schema),
                                 row_group_size=self._row_group_size)

    def _write(self, hits: Hits) -> None:
        rows, n, start = self._row_group_size, hits.n_hits, 0
        if self._waiting:  # first complete the row group the last chunk began
            start = min(rows - self._waiting, n)
            self._keep(hits, 0, start)
            if self._waiting == rows:
                self._flush()
        while n - start >= rows:
            self._write_row_group(self._columns(hits, start, start + rows, self._ids_of_rows))
            start += rows
        if start < n:
            self._keep(hits, start, n)

    def _keep(self, hits: Hits, start: int, stop: int) -> None:
        """Copy the hits ``start:stop`` into the row-group buffer."""
        at = self._waiting
        stop_at = at + stop - start
        for buffer, column in zip(self._buffer, self._columns(hits, start, stop,
                                                              self._ids_of_rows)):
            buffer[at:stop_at] = column
        self._waiting = stop_at

    def _flush(self) -> None:
        if self._waiting:
            self._write_row_group([b[:self._waiting] for b in self._buffer])
            self._waiting = 0

    def _close(self) -> None:
        if self._writer is not None:
            self._flush()
            self._writer.close()

    def _abort(self) -> None:
        self._waiting = 0  # an interrupted file is removed: nothing more to encode
        super()._abort()


def write_hits(hits: Hits, geometry: ArrayGeometry, path, *,
               row_group_size: int = ROW_GROUP_ROWS, metadata=None) -> None:
    """Write hits as one Parquet file of the data contract.

    Columns: ``event_id`` int64 (repeated on every hit of the event),
    ``detector_id`` (the geometry's ids; int32 when every id of the geometry
    fits, else int64), ``time_ns`` float64 and ``charge`` float64 when
    ``hits.charge`` is set. Rows follow ``hits``, so the rows of an event are
    contiguous. The file is written one row group at a time, so the extra
    memory is that of one row group whatever the size of ``hits``.

    Parameters
    ----------
    hits : Hits
    geometry : ArrayGeometry
        The geometry that ``hits.detector_index`` refers to.
    path : str or os.PathLike
        Written atomically (:func:`~eascal.io.atomic_output`), as Parquet
        whatever its suffix.
    row_group_size : int, optional
        Rows per Parquet row group.
    metadata : dict of str to str, optional
        Key-value metadata of the file (the run id of a simulation).

    Raises
    ------
    ValueError
        For a detector index outside the geometry or a row group size < 1.

    Examples
    --------
    >>> import tempfile
    >>> geometry = ArrayGeometry([10, 11], [0.0, 5.0], [0.0, 0.0])
    >>> hits = Hits(np.array([0, 2]), np.array([1, 0], np.int32), np.array([0.0, 1.5]),
    ...             np.array([7]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_hits(hits, geometry, Path(d) / "h.parquet")
    ...     print(pq.read_table(Path(d) / "h.parquet").to_pydict())
    {'event_id': [7, 7], 'detector_id': [11, 10], 'time_ns': [0.0, 1.5]}
    """
    with open_hits_writer(path, geometry, format="parquet", row_group_size=row_group_size,
                          metadata=metadata) as w:
        w.write(hits)


register_format(HitsFormat("parquet", (".parquet",), ParquetHitsSource, ParquetHitsWriter))
