"""Opening Parquet files and reading whole row groups of them as numpy columns.

- :func:`open_parquet` opens a file with its page checksums verified and
  its footer checked (:mod:`eascal.io.parquet_integrity`).
- :func:`row_groups_ahead` goes through the row groups of a list of files,
  the next :data:`ROW_GROUPS_AHEAD` decoded (and checked, by the caller's
  ``work``) in threads while the caller goes on with the current one.
- :func:`row_group_columns` is one row group's columns as numpy arrays, for
  the kernel of :mod:`eascal.kernels.validate`; :func:`numpy_type` and
  :func:`numpy_view` map Arrow's numbers to numpy's without pandas;
  :func:`agrees_with_footer` compares a row group's extremes (the kernel's,
  or :func:`row_group_extremes`) with the footer's statistics.
- :class:`EventsInOrder`: the event structure of row groups checked in
  order (the kernel's state carried), shared by the two readers below.
- The row-group readers of hits, behind
  :class:`~eascal.io.parquet.ParquetHitsSource`: :func:`read_whole_hits`
  (every hit as one Hits, for :func:`~eascal.io.read_hits`) and
  :func:`stream_whole_hits` (chunks of whole events, for
  :func:`~eascal.io.iter_hits`). They word no error: on a fault the batch
  reader (:mod:`eascal.io.chunks`) reads the input again and words it.
"""

from __future__ import annotations

import contextlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from eascal.errors import InputError
from eascal.hits import Hits
from eascal.io.formats import hit_fields
from eascal.io.parquet_integrity import READ_OPTIONS, DecodedCheck, check_footer
from eascal.io.validate import DetectorLookup, EventIdSet, first_line

__all__ = [
    "PARQUET_BUFFER_BYTES", "ROW_GROUPS_AHEAD", "open_parquet", "numpy_type", "numpy_view",
    "row_groups_ahead", "row_group_columns", "row_group_extremes", "agrees_with_footer",
    "EventsInOrder", "read_whole_hits", "stream_whole_hits",
]

#: Read buffer of a streamed Parquet file.
PARQUET_BUFFER_BYTES = 1 << 20
#: Row groups read_hits decodes ahead, each in a thread of its own, while the
#: kernel checks the current one: with two, pyarrow decodes two row groups'
#: time columns at once (a row group's columns are decoded in parallel, but
#: its time column is most of the work).
ROW_GROUPS_AHEAD = 2


def open_parquet(path: Path, *, streaming: bool = False) -> pq.ParquetFile:
    """Open a Parquet file; a missing, truncated or corrupt one is an InputError.

    Its page checksums, where it has them, are verified as pages are read,
    and its footer is checked at once (:func:`~eascal.io.parquet_integrity.check_footer`).

    ``streaming`` reads the column chunks through a small buffer instead of
    pre-buffering whole row groups, so that :meth:`~pyarrow.parquet.ParquetFile.iter_batches`
    holds about one batch (pre-buffering, the default, holds whole row groups
    of every column read: ~90 MB for 2**20-row groups of hits).

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (Path(d) / "bad.parquet").write_bytes(b"PAR1 not really")
    ...     open_parquet(Path(d) / "bad.parquet")
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: ...bad.parquet: not a readable Parquet file: ...
    """
    try:
        if streaming:
            pf = pq.ParquetFile(path, pre_buffer=False, buffer_size=PARQUET_BUFFER_BYTES,
                                **READ_OPTIONS)
        else:
            pf = pq.ParquetFile(path, **READ_OPTIONS)
    except (pa.ArrowException, OSError) as err:
        raise InputError(f"not a readable Parquet file: {first_line(err)}", file=path) from None
    try:
        check_footer(pf, path)
    except BaseException:
        pf.close()
        raise
    return pf


def numpy_type(arrow_type: pa.DataType) -> np.dtype | None:
    """The numpy type of an Arrow integer or float type (None for any other)."""
    if pa.types.is_integer(arrow_type) or pa.types.is_floating(arrow_type):
        return np.dtype(arrow_type.to_pandas_dtype())
    return None


def row_groups_ahead(files: list[Path], names: list[str], work):
    """``(file, None, check, None)`` at the start of each file, then
    ``(file, k, check, work(reader, k, first, rows))`` for each of its row
    groups with rows (``check``: the file's :class:`DecodedCheck`; ``first``:
    the row group's first row over all the files, from the footers).

    The next :data:`ROW_GROUPS_AHEAD` row groups are worked on in threads
    while the caller goes on with this one: pyarrow and the numba kernels
    release the GIL, so that the decoding, the checks and the first touch of
    the output columns (slow on a VM) of several row groups overlap.
    """
    first = 0
    with ThreadPoolExecutor(max_workers=ROW_GROUPS_AHEAD,
                            thread_name_prefix="eascal-read") as pool:
        for file in files:
            # A ParquetFile must not read in two threads at once: one reader
            # per read in flight, row group j on reader j % ROW_GROUPS_AHEAD
            # (whose previous read has ended by the time j is submitted).
            with contextlib.ExitStack() as stack:
                readers = [stack.enter_context(open_parquet(file))
                           for _ in range(ROW_GROUPS_AHEAD)]
                meta = readers[0].metadata
                check = DecodedCheck(readers[0], file, names)
                yield file, None, check, None
                groups, starts = [], []
                for k in range(meta.num_row_groups):
                    if meta.row_group(k).num_rows:
                        groups.append(k)
                        starts.append(first)
                        first += meta.row_group(k).num_rows

                def submit(j):
                    k = groups[j]
                    return pool.submit(work, readers[j % ROW_GROUPS_AHEAD], k, starts[j],
                                       meta.row_group(k).num_rows)

                ahead = deque(submit(j) for j in range(min(ROW_GROUPS_AHEAD, len(groups))))
                try:
                    for j, k in enumerate(groups):
                        done = ahead.popleft().result()
                        if j + ROW_GROUPS_AHEAD < len(groups):
                            ahead.append(submit(j + ROW_GROUPS_AHEAD))
                        yield file, k, check, done
                finally:
                    for read in ahead:  # stopped early: let the reads end before closing
                        read.cancel() or read.exception()


def row_group_columns(pf: pq.ParquetFile, k: int, names: list[str]) -> list[np.ndarray] | None:
    """The columns ``names`` of row group ``k`` as numpy arrays, for the kernel
    (ids of any integer type, the time and charge as float64); None for a
    read error, a null or a uint64 id (which may not fit int64): the batch
    reader then words what is wrong."""
    try:
        table = pf.read_row_groups([k], columns=names, use_threads=True)
    except (pa.ArrowException, OSError):
        return None
    arrays = []
    for name in names:
        column = table.column(name)
        if column.null_count:
            return None
        if name == "charge" and column.type != pa.float64():
            # As the batch reader casts it: an integer charge beyond 2^53 may round.
            column = column.cast(pa.float64(), safe=False)
        values = numpy_view(column.chunk(0) if column.num_chunks == 1
                             else column.combine_chunks())
        if values.dtype == np.uint64:
            return None
        arrays.append(values)
    return arrays


def numpy_view(array: pa.Array) -> np.ndarray:
    """A numeric Arrow array without nulls as a (read-only) numpy view of its buffer.

    The same values as ``array.to_numpy()``, which imports pandas on first
    use (~0.5 s of a process that reads one file).
    """
    dtype = numpy_type(array.type)
    return np.frombuffer(array.buffers()[1], dtype=dtype, count=len(array),
                         offset=array.offset * dtype.itemsize)


def row_group_extremes(columns: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``(int_extremes, float_extremes)`` of the columns of :func:`~eascal.io.parquet_read.row_group_columns`
    (event and detector ids, time, charge if there), as the kernel gives them.

    >>> ints, floats = row_group_extremes([np.array([7, 5]), np.array([3, 4]), np.array([0.5, -1.0])])
    >>> ints.tolist(), floats.tolist()
    ([5, 7, 3, 4], [-1.0, 0.5, 0.0, 0.0])
    """
    ints, floats = np.zeros(4, dtype=np.int64), np.zeros(4, dtype=np.float64)
    for j, values in enumerate(columns):
        lo_hi = (values.min(), values.max())
        if j < 2:
            ints[2 * j:2 * j + 2] = lo_hi
        else:
            floats[2 * (j - 2):2 * (j - 2) + 2] = lo_hi
    return ints, floats


def agrees_with_footer(check: DecodedCheck, k: int, names: list[str], int_extremes: np.ndarray,
                       float_extremes: np.ndarray) -> bool:
    """Whether row group ``k``'s extremes, as the kernel found them, agree
    with the footer's statistics (:meth:`~eascal.io.parquet_integrity.DecodedCheck.agrees`).

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.parquet"
    ...     pq.write_table(pa.table({"time_ns": [0.5, 2.5]}), path)
    ...     with pq.ParquetFile(path) as pf:
    ...         check = DecodedCheck(pf, path, ["time_ns"])
    ...         print(agrees_with_footer(check, 0, ["time_ns"], np.zeros(4, np.int64),
    ...                                  np.array([0.5, 2.5, 0.0, 0.0])))
    True
    """
    extremes = {"event_id": int_extremes[:2].tolist(),
                "detector_id": int_extremes[2:].tolist(),
                "time_ns": float_extremes[:2].tolist(),
                "charge": float_extremes[2:].tolist()}
    return all(check.agrees(name, k, *extremes[name]) for name in names)


class EventsInOrder:
    """The event structure of row groups checked one after the other
    (:func:`eascal.kernels.validate.check_events`, its state carried from
    one to the next): where events start, no detector twice in one; an
    event goes on across row groups, never across files (:meth:`new_file`).

    >>> events = EventsInOrder(2)
    >>> starts, ids = events.add(np.array([7, 7, 8]), np.array([0, 1, 0], np.int32), 0,
    ...                          np.zeros(4, np.int64))
    >>> starts.tolist(), ids.tolist(), events.add(np.array([8]), np.array([0], np.int32), 0,
    ...                                           np.zeros(4, np.int64))
    ([0, 2], [7, 8], None)
    """

    def __init__(self, n_detectors: int):
        from eascal.kernels import validate as kernel  # numba: loaded on first use

        self._kernel = kernel
        self._state = kernel.new_state()
        self._last_event = np.full(n_detectors, -1, dtype=np.int64)
        self._starts = self._ids = np.zeros(0, dtype=np.int64)  # reused, an event per row

    def new_file(self) -> None:
        """The next row group starts a file: no event continues into it."""
        self._state[self._kernel.HAS_LAST] = 0

    @property
    def increasing(self) -> bool:
        """Whether every event id so far is larger than the one before."""
        return bool(self._state[self._kernel.INCREASING])

    def add(self, event_id: np.ndarray, index: np.ndarray, first: int,
            int_extremes: np.ndarray):
        """The next row group: its event ids and the detector indices at rows
        ``first…`` of ``index``; ``int_extremes[0:2]`` receive the ids'
        extremes. ``(starts, ids)`` of the events that start in it (rows of
        ``index``, copies), or None for a fault."""
        kernel, rows = self._kernel, len(event_id)
        if self._starts.size < rows:
            self._starts = np.empty(rows, dtype=np.int64)
            self._ids = np.empty(rows, dtype=np.int64)
        n_before = int(self._state[kernel.N_EVENTS])
        fault, _ = kernel.check_events(event_id, index, first, self._starts, self._ids,
                                       self._state, self._last_event, int_extremes)
        if fault != kernel.CLEAN:
            return None
        new = int(self._state[kernel.N_EVENTS]) - n_before
        return self._starts[:new].copy(), self._ids[:new].copy()


def read_whole_hits(source, lookup: DetectorLookup, with_charge: bool, n_detectors: int,
                    progress=None) -> Hits | None:
    """Every hit of a :class:`~eascal.io.parquet.ParquetHitsSource` (its
    ``files``, ``count()``) as one Hits, read a row group at a time and
    checked by one kernel (:func:`eascal.kernels.validate.check_hit_rows`),
    or None when the input breaks the contract anywhere.

    This is what :func:`~eascal.io.read_hits` does without a hit filter:
    the same checks as the batch reader (the source's ``batches`` and the
    chunker of :mod:`eascal.io.chunks`), with pyarrow's threads and
    pre-buffering over whole row groups and the hits written straight into
    the output columns. It words no error: on None, read the input again
    with the batch reader for the message of its first fault (a bad file
    costs a second read, a good one none).

    ``progress``, when given, is called with the rows of each row group read.

    >>> import tempfile
    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.io.parquet import ParquetHitsSource
    >>> geometry = ArrayGeometry([3, 4], [0.0, 5.0], [0.0, 0.0])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.parquet"
    ...     pq.write_table(pa.table({"event_id": [1, 1, 2], "detector_id": [3, 4, 3],
    ...                              "time_ns": [0.5, 1.5, 2.5]}), path)
    ...     hits = read_whole_hits(ParquetHitsSource(path), DetectorLookup(geometry), False, 2)
    ...     pq.write_table(pa.table({"event_id": [1, 1], "detector_id": [3, 3],
    ...                              "time_ns": [0.5, 1.5]}), path)
    ...     twice = read_whole_hits(ParquetHitsSource(path), DetectorLookup(geometry), False, 2)
    >>> hits.event_offsets, hits.detector_index, twice
    (array([0, 2, 3]), array([0, 1, 0], dtype=int32), None)
    """
    from eascal import interrupts
    from eascal.kernels import validate as kernel  # numba: loaded on first use

    names = hit_fields(with_charge)
    total = source.count()
    out_index = np.empty(total, dtype=np.int32)
    out_time = np.empty(total, dtype=np.float64)
    out_charge = np.empty(total if with_charge else 0, dtype=np.float64)
    tables = lookup.tables()

    def decoded_and_checked(pf, k, first, rows):
        """Row group k decoded and its columns checked into the output
        (in a thread); None where the batch reader must word a fault."""
        columns = row_group_columns(pf, k, names)
        if columns is None or len(columns[0]) != rows or first + rows > total:
            return None
        int_extremes = np.zeros(4, dtype=np.int64)
        float_extremes = np.zeros(4, dtype=np.float64)
        charge = columns[3] if with_charge else out_charge
        fault, _ = kernel.check_columns(columns[1], columns[2], charge, *tables, out_index,
                                        out_time, out_charge, first, int_extremes,
                                        float_extremes)
        if fault != kernel.CLEAN:
            return None
        return first, columns[0], int_extremes, float_extremes

    events = EventsInOrder(n_detectors)
    starts, ids, filled = [], [], 0
    for file, k, check, done in row_groups_ahead(source.files, names, decoded_and_checked):
        if k is None:
            events.new_file()
            continue
        if done is None:
            return None
        first, event_id, int_extremes, float_extremes = done
        rows = len(event_id)
        if first != filled:
            return None
        found = events.add(event_id, out_index, first, int_extremes)
        if found is None or not agrees_with_footer(check, k, names, int_extremes,
                                                   float_extremes):
            return None
        starts.append(found[0])
        ids.append(found[1])
        filled += rows
        if progress is not None:
            progress(rows)
        interrupts.check()  # a signal a library swallowed (eascal.interrupts)
    if filled != total:
        return None
    event_id = np.concatenate(ids)
    if not events.increasing:
        ordered = np.sort(event_id)
        if np.any(ordered[1:] == ordered[:-1]):
            return None  # an event repeated, or split across files
    offsets = np.concatenate(starts + [np.array([total], dtype=np.int64)])
    return Hits(offsets, out_index, out_time, event_id, out_charge if with_charge else None)


def stream_whole_hits(source, lookup: DetectorLookup, with_charge: bool, n_detectors: int,
                      chunk_hits: int):
    """The chunks of :func:`~eascal.io.iter_hits` (whole events, at most
    ``chunk_hits`` hits) of a :class:`~eascal.io.parquet.ParquetHitsSource`
    (its ``files``; its ``rows`` only, when set), read a row group at a time
    and checked by the kernel of :func:`read_whole_hits`, then None where
    the input breaks the contract (nothing after it).

    The same chunks as the batch reader's, the same checks: each row
    group is decoded (pyarrow's threads, the next ones while this one is
    cut) and its columns checked into arrays of its own
    (:func:`eascal.kernels.validate.check_columns`, in its thread), its
    events found and checked in order (``check_events``, the state
    carried over row groups: an event goes on across them, never across
    files), its event ids checked unique against those before
    (:class:`~eascal.io.validate.EventIdSet`, once they stop increasing),
    and its rows cut into chunks (:class:`~eascal.io.event_chunks.EventChunks`,
    which holds the partial last event until the row groups that end it).
    Memory: the chunk being filled, the row groups it reaches into and
    :data:`ROW_GROUPS_AHEAD` being decoded. It words no error: on None,
    read the input again with the batch reader for the message of the
    fault (the chunks before it are the same).

    >>> import tempfile
    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.io.parquet import ParquetHitsSource
    >>> geometry = ArrayGeometry([3, 4], [0.0, 5.0], [0.0, 0.0])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.parquet"
    ...     pq.write_table(pa.table({"event_id": [1, 1, 2, 3], "detector_id": [3, 4, 3, 4],
    ...                              "time_ns": [0.5, 1.5, 2.5, 3.5]}), path, row_group_size=3)
    ...     chunks = list(stream_whole_hits(ParquetHitsSource(path), DetectorLookup(geometry),
    ...                                     False, 2, chunk_hits=3))
    ...     pq.write_table(pa.table({"event_id": [1, 2, 1], "detector_id": [3, 3, 4],
    ...                              "time_ns": [0.5, 1.5, 2.5]}), path, row_group_size=2)
    ...     split = list(stream_whole_hits(ParquetHitsSource(path), DetectorLookup(geometry),
    ...                                    False, 2, chunk_hits=3))
    >>> [c.event_id.tolist() for c in chunks], split
    ([[1, 2], [3]], [None])
    """
    from eascal import interrupts
    from eascal.io.event_chunks import EventChunks
    from eascal.kernels import validate as kernel  # numba: loaded on first use

    names = hit_fields(with_charge)
    tables = lookup.tables()
    no_charge = np.zeros(0, dtype=np.float64)

    def decoded_and_checked(pf, k, first, rows):
        """Row group k decoded and its columns (those in ``source.rows``)
        checked into arrays of its own (in a thread), with the extremes
        of the whole row group for its statistics where only a part is
        read; None where the batch reader must word a fault, () for a
        row group outside ``source.rows``."""
        a, b = (0, rows) if source.rows is None else (max(source.rows[0] - first, 0),
                                                      min(source.rows[1] - first, rows))
        if b <= a:
            return ()
        columns = row_group_columns(pf, k, names)
        if columns is None or len(columns[0]) != rows:
            return None
        whole = None
        if b - a != rows:  # the statistics are those of every row of the group
            whole = row_group_extremes(columns)
            columns = [c[a:b] for c in columns]
            rows = b - a
        index, time_ns = np.empty(rows, dtype=np.int32), np.empty(rows, dtype=np.float64)
        charge = np.empty(rows, dtype=np.float64) if with_charge else no_charge
        int_extremes = np.zeros(4, dtype=np.int64)
        float_extremes = np.zeros(4, dtype=np.float64)
        fault, _ = kernel.check_columns(columns[1], columns[2],
                                        columns[3] if with_charge else no_charge, *tables,
                                        index, time_ns, charge, 0, int_extremes,
                                        float_extremes)
        if fault != kernel.CLEAN:
            return None
        return (columns[0], (index, time_ns, charge if with_charge else None), int_extremes,
                float_extremes, whole)

    events = EventsInOrder(n_detectors)
    seen = EventIdSet()  # ranges while the ids are consecutive: nothing to hold
    cut = EventChunks(chunk_hits)
    for _, k, check, done in row_groups_ahead(source.files, names, decoded_and_checked):
        if k is None:
            events.new_file()
            continue
        if done is None:
            yield None
            return
        if done == ():
            continue  # outside the rows read
        event_id, columns, int_extremes, float_extremes, whole = done
        found = events.add(event_id, columns[0], 0, int_extremes)
        if found is None or not agrees_with_footer(check, k, names, *(whole or (
                int_extremes, float_extremes))):
            yield None
            return
        starts, ids = found
        # While the ids increase (across files too) none can repeat.
        if not events.increasing and (np.unique(ids).size < ids.size
                                      or seen.first_member(ids) >= 0):
            yield None  # an event repeated, not contiguous or split across files
            return
        seen.add(ids)
        yield from cut.add(columns, starts, ids)
        interrupts.check()  # a signal a library swallowed (eascal.interrupts)
    yield from cut.finish()
