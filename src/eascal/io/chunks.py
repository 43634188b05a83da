"""Hits read in chunks of whole events, with every check of the data contract.

When to use what
----------------
- :func:`read_hits`: all the hits of a file or directory as one
  :class:`~eascal.hits.Hits`.
- :func:`iter_hits`: the same hits as a :class:`HitsStream` of chunks of
  whole events, for inputs larger than memory; :func:`read_hits` is their
  concatenation (:func:`concatenate_hits`), with the same checks.
- :func:`count_hits`: the number of hits, without reading them where the
  format allows.

How a read flows: a *source* (:mod:`eascal.io.formats`, one per format)
checks the schema of its file(s) at once, then yields raw batches of rows
(nulls and types checked, ids as int64).
:func:`~eascal.io.validate.checked_segment` maps detector ids to geometry
indices and checks the times and charges of a batch. A chunker (``_Chunker``)
gathers the segments of one file, cuts them at event boundaries into pieces,
checks the event structure of each piece (contiguous events, one hit per
detector and event, event ids unique across chunks and files) and packs
pieces into ``Hits`` chunks of at most ``chunk_hits`` hits.

Without a hit filter, Parquet takes a shorter way: whole row groups, every
check in one numba kernel (:mod:`eascal.kernels.validate`), written straight
into the result for :func:`read_hits`
(:meth:`~eascal.io.parquet.ParquetHitsSource.read_whole`) or cut into the
same chunks for :func:`iter_hits` where no row group is larger than a chunk
(:meth:`~eascal.io.parquet.ParquetHitsSource.stream_whole`,
:mod:`eascal.io.event_chunks`). It words no error: on any fault the input is
read again the way above, which names the file, row group, column and row
as it always has (for :func:`iter_hits`, the chunks already handed out
skipped).
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from eascal import interrupts
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits, first_repeated_run
from eascal.io import formats
from eascal.io.formats import hits_source
from eascal.io.hitfilter import HitFilter, HitTally, filter_event_hits
from eascal.io.validate import (DetectorLookup, EventIdSet, Segment, checked_segment,
                                duplicate_hit_message)
from eascal.progress import LINE_EVERY_S, progress_bar

if TYPE_CHECKING:
    from eascal.io.root import RootLayout

__all__ = [
    "DEFAULT_CHUNK_HITS", "concatenate_hits", "HitsStream", "iter_hits", "count_hits",
    "read_hits",
]

#: Hits of one chunk of :func:`iter_hits` by default: 4·10⁶ hits hold 48 MB of
#: hit columns (80 MB with a charge; ~110 MB while a chunk is built). A
#: calibration out of core (:class:`eascal.sources.ParquetSource`) then peaks
#: at ~0.35 GB above the interpreter whatever the dataset size, 10⁹ hits
#: included (bench/out_of_core.py: ~100 MB fixed + ~60 B per chunk hit, the
#: reader's int64 ids and the copies made while cutting chunks; ~30 MB more
#: with Parquet's row-group reader, the row groups decoded ahead). Larger
#: chunks are no faster on 2 cores.
DEFAULT_CHUNK_HITS = 4_000_000
#: Chunk size :func:`read_hits` streams with: its extra memory over the result.
_READ_CHUNK_HITS = 1 << 20
#: The filter of the data contract: nothing dropped, a repeated detector an error.
DEFAULT_FILTER = HitFilter()


class _Pending:
    """Checked segments of one file not yet cut into pieces, with the
    positions where a new event (a run of equal event ids) starts."""

    def __init__(self):
        self.segments: list[Segment] = []
        self.n = 0
        self._boundaries: list[np.ndarray] = []
        self._last_id = None

    def append(self, segment: Segment) -> None:
        ids = segment.event_id
        if ids.size == 0:
            return
        change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
        if self.n and ids[0] != self._last_id:
            change = np.concatenate(([0], change))
        if change.size:
            self._boundaries.append(change + self.n)
        self.segments.append(segment)
        self.n += ids.size
        self._last_id = ids[-1]

    def boundaries(self) -> np.ndarray:
        """Starts of every event after the first, in pending coordinates."""
        if len(self._boundaries) != 1:
            self._boundaries = [np.concatenate(self._boundaries) if self._boundaries
                                else np.zeros(0, dtype=np.int64)]
        return self._boundaries[0]

    def take(self, cut: int) -> tuple[list[tuple[int, Segment]], np.ndarray]:
        """Remove the first ``cut`` rows (whole events): their segments with
        their offsets in the piece, and the start of every event in it."""
        b = self.boundaries()
        k = int(np.searchsorted(b, cut, side="left"))
        starts = np.concatenate(([0], b[:k])).astype(np.int64)
        rest = b[k:] - cut
        self._boundaries = [rest[rest > 0]]
        taken, done, offset = [], 0, 0
        for j, segment in enumerate(self.segments):
            if offset + segment.n <= cut:
                taken.append((offset, segment))
                offset += segment.n
                done = j + 1
                continue
            if offset < cut:
                taken.append((offset, segment.slice(0, cut - offset)))
                self.segments[j] = segment.slice(cut - offset, segment.n)
            break
        del self.segments[:done]
        self.n -= cut
        return taken, starts


class _Chunker:
    """Cuts the checked segments of a stream into ``Hits`` chunks of whole
    events and checks the event structure on the way.

    A chunk holds at most ``chunk_hits`` hits, unless one event alone has
    more (it is then a chunk of its own); it is as full as the next event
    allows, across the files of a directory too.
    """

    def __init__(self, source, n_detectors: int, chunk_hits: int,
                 hit_filter: HitFilter = DEFAULT_FILTER, emit_charge: bool = True):
        self.source = source
        self.hit_filter = hit_filter
        self.tally = HitTally.empty(n_detectors)
        self.emit_charge = emit_charge  # False: the charge was read for the filter only
        self.names = source.names
        self.jagged = source.jagged
        self.n_detectors = n_detectors
        self.chunk_hits = chunk_hits
        self.buffer: list[Hits] = []
        self.buffered = 0
        self.emitted = 0
        self.past = EventIdSet()      # ids of the files finished
        self.current = EventIdSet()   # ids of the file being read
        self.previous_file: Path | None = None
        self.previous_last_id = None
        self.file: Path | None = None
        self.first_piece = True
        self.last_id_in_file = None

    # ------------------------------------------------------------ flow
    def read_file(self, path: Path, segments) -> Iterator[Hits]:
        self.file, self.first_piece = path, True
        pending = _Pending()
        for segment in segments:
            pending.append(segment)
            yield from self._cut(pending, eof=False)
        yield from self._cut(pending, eof=True)
        self.past.absorb(self.current)
        self.previous_file, self.previous_last_id = path, self.last_id_in_file

    def finish(self) -> Iterator[Hits]:
        if self.buffer:
            yield self._emit()
        if self.emitted == 0:
            if self.hit_filter.active:
                raise InputError(f"no hits left after the hit filter ({self.tally.line()})",
                                 file=self.source.path)
            raise InputError("no hits", file=self.source.path)

    def _cut(self, pending: _Pending, eof: bool) -> Iterator[Hits]:
        while pending.n:
            room = self.chunk_hits - self.buffered
            # A boundary at or below `room` can still come in a later batch
            # only while fewer than `room` rows are pending.
            if not eof and pending.n <= room:
                return
            ends = pending.boundaries()
            if eof:
                ends = np.append(ends, pending.n)
            k = int(np.searchsorted(ends, room, side="right"))
            if k:
                cut = int(ends[k - 1])
            elif self.buffered:
                yield self._emit()
                continue
            elif ends.size:
                cut = int(ends[0])  # one event larger than a chunk
            else:
                return  # the first event goes on in the next batch
            self._add_piece(*pending.take(cut))
            if self.buffered >= self.chunk_hits:
                yield self._emit()

    def _emit(self) -> Hits:
        parts, self.buffer, self.buffered = self.buffer, [], 0
        self.emitted += 1
        if len(parts) == 1:
            return parts[0]
        return concatenate_hits(parts)

    # ----------------------------------------------------------- checks
    def _where(self, segments, i: int) -> tuple[int, str]:
        offsets = [offset for offset, _ in segments]
        j = bisect.bisect_right(offsets, i) - 1
        offset, segment = segments[j]
        return segment.where(i - offset, self.jagged)

    def _add_piece(self, segments: list[tuple[int, Segment]], starts: np.ndarray) -> None:
        path = self.file
        parts = [s for _, s in segments]
        n = sum(s.n for s in parts)
        run_ids = np.empty(starts.size, dtype=np.int64)
        for offset, segment in segments:
            a, b = np.searchsorted(starts, (offset, offset + segment.n))
            run_ids[a:b] = segment.event_id[starts[a:b] - offset]

        # The first event that repeats an earlier one: in this piece, earlier
        # in this file, or in an earlier file; the smallest row wins, as a
        # reader going through the file would meet it.
        increasing = bool(np.all(run_ids[1:] > run_ids[:-1]))
        in_piece = -1 if increasing else first_repeated_run(run_ids, starts)
        k_file = self.current.first_member(run_ids)
        k_past = self.past.first_member(run_ids)
        candidates = [(in_piece, "file")] if in_piece >= 0 else []
        candidates += [(int(starts[k]), where) for k, where in ((k_file, "file"), (k_past, "past"))
                       if k >= 0]
        if candidates:
            i, where = min(candidates)
            eid = int(run_ids[np.searchsorted(starts, i)])
            row, _ = self._where(segments, i)
            column = self.names["event_id"]
            if where == "past":
                split = self.first_piece and i == 0 and eid == self.previous_last_id
                raise self._repeat_across_files(eid, row, split)
            if self.jagged:
                raise InputError(f"event_id {eid} is in an earlier entry too: a jagged tree "
                                 "holds one entry per event", file=path, column=column, row=row)
            raise InputError(f"rows of event_id {eid} are not contiguous "
                             "(the event appears again after other events)",
                             file=path, column=column, row=row)

        from eascal.kernels.hits import first_duplicate_hit  # numba: loaded on first use

        offsets = np.append(starts, n).astype(np.int64)
        detector_index = np.concatenate([s.detector_index for s in parts])
        time_ns = np.concatenate([s.time_ns for s in parts])
        charge = (None if parts[0].charge is None
                  else np.concatenate([s.charge for s in parts]))
        # The event structure above is the file's; the filter acts on whole events.
        kept = None
        if self.hit_filter.active:
            extra = None if parts[0].extra is None else np.concatenate([s.extra for s in parts])
            keep, tally = filter_event_hits(self.hit_filter, offsets, detector_index, time_ns,
                                            charge, extra, self.n_detectors)
            self.tally.add(tally)
            if not keep.all():
                kept = np.flatnonzero(keep)
        if kept is not None:
            hits_left = np.bincount(np.searchsorted(starts, kept, side="right") - 1,
                                    minlength=starts.size)
            offsets = np.concatenate(([0], np.cumsum(hits_left))).astype(np.int64)
            detector_index, time_ns = detector_index[kept], time_ns[kept]
            charge = None if charge is None else charge[kept]
        dup = first_duplicate_hit(offsets, detector_index, self.n_detectors)
        if dup >= 0:
            i = int(dup if kept is None else kept[dup])
            eid = int(run_ids[np.searchsorted(starts, i, side="right") - 1])
            row, hit = self._where(segments, i)
            raise InputError(duplicate_hit_message(eid, hit), file=path,
                             column=self.names["detector_id"], row=row)

        self.current.add(run_ids)  # every id of the file, also of events the filter emptied
        self.first_piece = False
        self.last_id_in_file = int(run_ids[-1])
        event_id = run_ids
        if kept is not None:
            nonempty = hits_left > 0  # events left without hits are dropped
            event_id = run_ids[nonempty]
            offsets = np.append(offsets[:-1][nonempty], offsets[-1]).astype(np.int64)
            if event_id.size == 0:
                return
        hits = Hits(offsets, detector_index, time_ns, event_id,
                    charge if self.emit_charge else None)
        self.buffer.append(hits)
        self.buffered += hits.n_hits

    def _repeat_across_files(self, eid: int, row: int, split: bool) -> InputError:
        column = self.names["event_id"]
        if split:
            why = (f"continues the last event of {self.previous_file.name}: an event must not "
                   "be split across files")
        else:
            earlier, earlier_row = self.source.locate(eid)
            why = (f"is also in {earlier.name} (row {earlier_row}): event ids must be unique "
                   "across the files of a directory")
        return InputError(f"event_id {eid} {why}", file=self.file, column=column, row=row)


def concatenate_hits(parts: list[Hits]) -> Hits:
    """One ``Hits`` from consecutive ones (their events are all distinct).

    >>> a = Hits(np.array([0, 2]), np.array([0, 1], np.int32), np.zeros(2), np.array([7]))
    >>> b = Hits(np.array([0, 1]), np.array([1], np.int32), np.ones(1), np.array([8]))
    >>> both = concatenate_hits([a, b])
    >>> both.event_offsets, both.event_id
    (array([0, 2, 3]), array([7, 8]))
    """
    starts = np.cumsum([0] + [p.n_hits for p in parts[:-1]])
    offsets = np.concatenate([p.event_offsets[:-1] + s for p, s in zip(parts, starts)]
                             + [np.array([sum(p.n_hits for p in parts)], dtype=np.int64)])
    charge = None if parts[0].charge is None else np.concatenate([p.charge for p in parts])
    return Hits(offsets.astype(np.int64), np.concatenate([p.detector_index for p in parts]),
                np.concatenate([p.time_ns for p in parts]),
                np.concatenate([p.event_id for p in parts]), charge)


def _checked_chunks(source, geometry: ArrayGeometry, chunker: _Chunker, with_charge: bool):
    """The checked chunks of a source: through its row-group reader where it
    has one (``stream_whole``: Parquet), no hit filter acts and no row group
    is larger than a chunk (it holds a few row groups: memory stays bounded
    by the chunk); else, or after a fault the row-group reader found,
    through the batch reader.

    The row-group reader words no error; the batch reader reads the input
    again from its start to word it, its chunks up to the fault skipped:
    they are those already handed out, cut the same way.
    """
    stream_whole = getattr(source, "stream_whole", None)
    handed_out = 0
    if (stream_whole is not None and not chunker.hit_filter.active
            and source.largest_row_group <= chunker.chunk_hits):
        chunks = stream_whole(DetectorLookup(geometry), with_charge, chunker.n_detectors,
                              chunker.chunk_hits)
        try:
            for chunk in chunks:
                if chunk is None:
                    break
                handed_out += 1
                yield chunk
            else:
                if handed_out:
                    return
        finally:
            chunks.close()  # its files and threads, also when the reader stops early
    for k, chunk in enumerate(_stream_hits(source, geometry, chunker, with_charge)):
        if k >= handed_out:
            yield chunk


def _stream_hits(source, geometry: ArrayGeometry, chunker: _Chunker, with_charge: bool):
    """The checked chunks of a source read batch by batch, file after file."""
    lookup = DetectorLookup(geometry)
    batch_rows = max(1, min(chunker.chunk_hits, formats.BATCH_ROWS))
    extra = chunker.hit_filter.extra_column
    # Only with a cut: a source that knows no `extra` reads as before.
    more = {} if extra is None else {"extra": extra}
    names = source.names if extra is None else {**source.names, "extra": extra}
    for file in source.files:
        raws = source.batches(file, with_charge, batch_rows, **more)
        try:
            segments = (checked_segment(file, raw, lookup, names, source.jagged)
                        for raw in raws)
            yield from chunker.read_file(file, segments)
        finally:
            raws.close()  # closes the file now, also when the reader stops early
    yield from chunker.finish()


class HitsStream(Iterator[Hits]):
    """The chunks :func:`iter_hits` yields, with what is known before reading.

    Iterate over it (once) for :class:`~eascal.hits.Hits` chunks; use it as a
    context manager, or call :meth:`close`, to release the file when stopping
    early.

    Attributes
    ----------
    path : pathlib.Path
        The input.
    format : str
        ``"parquet"``, ``"root"`` or ``"csv"``.
    has_charge : bool
        Whether the chunks carry a charge.
    columns : dict of str to str
        The column (Parquet, CSV) or branch (ROOT) read for each field.
    source : eascal.io.formats.HitsSource
        The format's reader: its ``files`` and, where a hit is a row,
        ``rows_per_file``.
    hit_filter : eascal.io.hitfilter.HitFilter
        What is dropped while reading.
    tally : eascal.io.hitfilter.HitTally
        What the filter dropped in the chunks read so far (all, once the
        stream is exhausted).

    Examples
    --------
    >>> import tempfile
    >>> from eascal.io.parquet import write_hits
    >>> geometry = ArrayGeometry([10, 11], [0.0, 5.0], [0.0, 0.0])
    >>> hits = Hits(np.array([0, 2, 3, 5]), np.array([1, 0, 0, 0, 1], np.int32),
    ...             np.arange(5.0), np.array([7, 8, 9]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_hits(hits, geometry, Path(d) / "h.parquet")
    ...     with iter_hits(Path(d) / "h.parquet", geometry, chunk_hits=3) as stream:
    ...         print(stream.format, stream.has_charge, [chunk.event_id for chunk in stream])
    parquet False [array([7, 8]), array([9])]
    """

    def __init__(self, source, geometry: ArrayGeometry, chunk_hits: int, use_charge: bool,
                 hit_filter: HitFilter | None = None):
        self.source = source
        self.path = source.path
        self.format = source.format
        self.hit_filter = DEFAULT_FILTER if hit_filter is None else hit_filter
        self.has_charge = source.with_charge(use_charge)
        read_charge = self.has_charge
        if self.hit_filter.needs_charge:
            read_charge = source.with_charge(True)
            self.hit_filter.check_charge(read_charge, self.path)
        self.columns = {k: v for k, v in source.names.items()
                        if k != "charge" or self.has_charge}
        chunker = _Chunker(source, len(geometry), chunk_hits, self.hit_filter,
                           emit_charge=self.has_charge)
        self.tally = chunker.tally
        self._chunks = _checked_chunks(source, geometry, chunker, read_charge)

    def __iter__(self) -> "HitsStream":
        return self

    def __next__(self) -> Hits:
        return next(self._chunks)

    def close(self) -> None:
        self._chunks.close()

    def __enter__(self) -> "HitsStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def iter_hits(path, geometry: ArrayGeometry, *, chunk_hits: int = DEFAULT_CHUNK_HITS,
              use_charge: bool = True, layout: RootLayout | None = None,
              hit_filter: HitFilter | None = None) -> HitsStream:
    """Read shower hits chunk by chunk, each chunk whole events.

    The format follows the path (:func:`~eascal.io.hits_file_format`): a Parquet file
    or a directory of them, a ROOT file (``.root``, laid out as ``layout``
    says), or a CSV file (``.csv``). Every check of :func:`read_hits` is made,
    and an error names the file and the row within it (for ROOT, the branch
    as the column and the entry as the row), whichever chunk it falls in.
    The schema (columns, branches, types) is checked when this is called;
    the rows as they are read.

    Memory stays bounded by the chunk size, whatever the size of the input:
    one Arrow or uproot batch of at most ``min(chunk_hits, 2**18)`` rows (for
    ROOT, with the baskets it overlaps), the rows of the event that
    straddles two batches, one chunk being built and the chunk handed out;
    plus, for the check that an event id is never repeated, at most 8 bytes
    per event (nothing while the ids are consecutive numbers). Parquet
    without a hit filter, its row groups no larger than a chunk, is read a
    row group at a time instead (:meth:`~eascal.io.parquet.ParquetHitsSource.stream_whole`):
    the chunk being filled, the row groups it reaches into and two more
    being decoded.

    Parameters
    ----------
    path : str or os.PathLike
        Hits file or directory (see :func:`read_hits` for the columns).
    geometry : ArrayGeometry
        Maps the detector ids of the file to indices.
    chunk_hits : int, optional
        Most hits per chunk. A chunk is filled with whole events up to this
        size (across the files of a directory too); an event with more hits
        than this is a chunk of its own.
    use_charge : bool, optional
        Read the charge when the input has one (default).
    layout : RootLayout, optional
        Tree, layout and branch names of a ROOT file; default
        ``RootLayout()`` (a flat tree ``hits``). Only for ``.root`` files.
    hit_filter : eascal.io.hitfilter.HitFilter, optional
        Hit cuts and the handling of repeated detectors, applied to whole
        events after the checks (default: none, a repeat is an error); the
        stream's ``tally`` counts what it drops. The charge is read for it
        when it needs one, also with ``use_charge`` False (the chunks then
        carry none).

    Returns
    -------
    HitsStream
        An iterator of :class:`~eascal.hits.Hits`; each has
        ``timestamp_ns`` None and ``charge`` set when ``has_charge``.

    Raises
    ------
    InputError
        As :func:`read_hits`; schema errors at the call, row errors while
        iterating.
    ValueError
        For ``chunk_hits`` < 1.

    Examples
    --------
    >>> import tempfile
    >>> geometry = ArrayGeometry([10, 11], [0.0, 5.0], [0.0, 0.0])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.csv"
    ...     _ = path.write_text("event_id,detector_id,time_ns\\n7,10,0.5\\n7,11,1.5\\n8,11,2.5\\n")
    ...     print([chunk.n_hits for chunk in iter_hits(path, geometry, chunk_hits=2)])
    [2, 1]
    """
    if chunk_hits < 1:
        raise ValueError("chunk_hits must be at least 1")
    return HitsStream(hits_source(path, layout), geometry, int(chunk_hits), use_charge,
                      hit_filter)


def count_hits(path, *, layout: RootLayout | None = None) -> int:
    """Number of hits in a hits file or directory, without checking them.

    From the metadata for Parquet and flat ROOT trees (instant); for a jagged
    tree by reading its counter branch; for CSV by reading the file.

    Parameters
    ----------
    path : str or os.PathLike
    layout : RootLayout, optional
        For ROOT files, as in :func:`iter_hits`.

    Raises
    ------
    InputError
        For a missing or unreadable file or a bad schema, as :func:`iter_hits`.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.csv"
    ...     _ = path.write_text("event_id,detector_id,time_ns\\n7,10,0.5\\n7,11,1.5\\n8,99,2.5\\n")
    ...     print(count_hits(path))  # detector 99 is not checked against any geometry
    3
    """
    return hits_source(path, layout).count(read=True)


def read_hits(path, geometry: ArrayGeometry, *, use_charge: bool = True,
              layout: RootLayout | None = None, progress: bool | str | None = False,
              hit_filter: HitFilter | None = None, tally: HitTally | None = None) -> Hits:
    """Read shower hits from a Parquet, ROOT or CSV file, or a directory of Parquet files.

    Columns (docs/conventions.md §5): ``event_id`` (any integer type), ``detector_id``
    (any integer type, ids of ``geometry``), ``time_ns`` (float64 only) and
    optionally ``charge`` (any float or integer type); others are ignored.
    The rows of one event must be contiguous. A directory is read as the
    concatenation of its ``*.parquet`` files in the order of their names
    (plain string order: zero-pad numbers, ``part-02`` before ``part-10``;
    hidden files are skipped); an event must lie in one file. A ``.root``
    file holds the same fields as branches of a tree (:class:`~eascal.io.RootLayout`:
    flat, one entry per hit; or jagged, one entry per event); a ``.csv``
    file has the header ``event_id,detector_id,time_ns[,charge]``.

    This is the concatenation of the chunks of :func:`iter_hits`: the same
    checks, and a memory peak of the result plus about one chunk of 2**20
    hits (the hit columns are allocated once, from :func:`count_hits`).
    Parquet without a hit filter is read a row group at a time with pyarrow's
    threads, checked by one kernel and written into the result (the peak:
    the result plus two row groups in Arrow); a fault is then worded by
    reading the input again as :func:`iter_hits` does.

    Parameters
    ----------
    path : str or os.PathLike
        A Parquet file or a directory of them, a ``.root`` or a ``.csv`` file.
    geometry : ArrayGeometry
        Maps the detector ids of the files to indices.
    use_charge : bool, optional
        Read the ``charge`` column when present (default). With False it is
        not read, which saves memory.
    layout : RootLayout, optional
        Tree, layout and branches of a ROOT file (default: a flat tree
        ``hits`` with branches named as the columns). Only for ``.root``.
    progress : bool, None or "auto", optional
        Report the hits read (:func:`eascal.progress.progress_bar`, its
        total from the Parquet footers or the ROOT metadata); default none.
    hit_filter : eascal.io.hitfilter.HitFilter, optional
        As in :func:`iter_hits`.
    tally : eascal.io.hitfilter.HitTally, optional
        Receives the counts of what ``hit_filter`` dropped.

    Returns
    -------
    Hits
        ``charge`` is None when not read or absent; ``timestamp_ns`` is None
        (event times live in the events file, :func:`~eascal.io.read_events`).

    Raises
    ------
    InputError
        For a path that does not exist, a directory without Parquet files, a
        file that is not readable Parquet or ROOT (truncated, corrupt: the
        message quotes the reader's first line), a missing column or branch
        (the message lists those present), a ROOT tree that is missing, a
        column of the wrong type (``time_ns`` as float32 or integers; a flat
        branch where an array is needed or the reverse), a file without
        rows, a null or an empty CSV cell, a detector id not in the geometry,
        a non-finite time or charge, an event whose rows are not contiguous
        (or, in a jagged tree, an event in two entries), a detector hit twice
        in one event, arrays of one jagged entry of different lengths, files
        of one directory that disagree on having a charge, or an event id
        found in two files of a directory (both files are named). Rows are
        0-based rows of the file named (entries for ROOT, data rows for CSV).
        Where a file has several faults, the first one met in reading order
        is reported (within one batch of rows: nulls and types, then unknown
        detectors, times, charges, then the event structure).

    Examples
    --------
    >>> import tempfile
    >>> geometry = ArrayGeometry([10, 11], [0.0, 5.0], [0.0, 0.0])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.csv"
    ...     _ = path.write_text("event_id,detector_id,time_ns\\n7,10,0.5\\n7,11,1.5\\n8,11,2.5\\n")
    ...     hits = read_hits(path, geometry)
    >>> hits, hits.event_id, hits.detector_index
    (Hits(2 events, 3 hits), array([7, 8]), array([0, 1, 1], dtype=int32))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.csv"
    ...     _ = path.write_text("event_id,detector_id,time_ns\\n7,10,0.5\\n7,11,1.5\\n7,10,2.5\\n")
    ...     read_hits(path, geometry)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: ...h.csv, column 'detector_id', row 2: detector hit twice in event_id 7 (duplicate (event_id, detector_id)); give --duplicates first|largest to keep one
    >>> with tempfile.TemporaryDirectory() as d:  # the earliest pulse of each detector
    ...     path = Path(d) / "h.csv"
    ...     _ = path.write_text("event_id,detector_id,time_ns\\n7,10,0.5\\n7,11,1.5\\n7,10,0.2\\n")
    ...     read_hits(path, geometry, hit_filter=HitFilter(duplicates="first")).time_ns
    array([1.5, 0.2])
    """
    stream = iter_hits(path, geometry, chunk_hits=_READ_CHUNK_HITS, use_charge=use_charge,
                       layout=layout, hit_filter=hit_filter)
    hits = _read_whole(stream, geometry, progress)
    if hits is None:  # the chunks, checked and worded batch by batch
        hits = _gathered(stream, progress)
    if tally is not None:
        tally.add(stream.tally)
    return hits


def _read_whole(stream: HitsStream, geometry: ArrayGeometry, progress) -> Hits | None:
    """The hits of a source that reads its whole input at once with every check
    (``read_whole``: Parquet), or None: no such source, a hit filter (which
    acts on the chunks), or a fault, which the chunks then word."""
    read_whole = getattr(stream.source, "read_whole", None)
    if read_whole is None or stream.hit_filter.active:
        return None
    bar = progress_bar("reading hits", total=stream.source.count(), unit="hits",
                       enabled=progress, line_every_s=LINE_EVERY_S)
    try:
        return read_whole(DetectorLookup(geometry), stream.has_charge, len(geometry),
                          progress=bar.update)
    finally:
        bar.close()


def _gathered(stream: HitsStream, progress) -> Hits:
    """The chunks of ``stream`` as one Hits."""
    with stream:
        # Where counting costs a read (CSV files, which are small): gather the chunks.
        total = stream.source.count()
        first = next(stream)
        if total is None or first.n_hits == total:
            rest = list(stream)
            return first if not rest else concatenate_hits([first] + rest)
        # Fill columns allocated once: the peak is the result plus one chunk.
        detector_index = np.empty(total, dtype=np.int32)
        time_ns = np.empty(total, dtype=np.float64)
        charge = np.empty(total, dtype=np.float64) if stream.has_charge else None
        event_ids, starts, filled = [], [], 0
        chunk = first
        bar = progress_bar("reading hits", total=total, unit="hits", enabled=progress,
                           line_every_s=LINE_EVERY_S)
        while chunk is not None:
            stop = filled + chunk.n_hits
            if stop > total:
                raise InputError("the file changed while being read", file=stream.path)
            detector_index[filled:stop] = chunk.detector_index
            time_ns[filled:stop] = chunk.time_ns
            if charge is not None:
                charge[filled:stop] = chunk.charge
            event_ids.append(chunk.event_id)
            starts.append(chunk.event_offsets[:-1] + filled)
            bar.update(chunk.n_hits)
            interrupts.check()  # a signal a library swallowed (eascal.interrupts)
            filled = stop
            chunk = None  # let it go before the next one is built
            chunk = next(stream, None)
        bar.close()
    if filled != total:
        if not stream.hit_filter.active:  # a filter drops hits: fewer than the file has
            raise InputError("the file changed while being read", file=stream.path)
        detector_index, time_ns = detector_index[:filled], time_ns[:filled]
        charge = None if charge is None else charge[:filled]
        total = filled
    offsets = np.concatenate(starts + [np.array([total], dtype=np.int64)])
    return Hits(offsets, detector_index, time_ns, np.concatenate(event_ids), charge)
