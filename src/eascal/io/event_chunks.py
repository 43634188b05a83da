"""Checked blocks of hit rows cut into ``Hits`` chunks of whole events.

A reader that checks whole blocks of rows at once (a Parquet row group
through :mod:`eascal.kernels.validate`) hands each block's hit columns and
the events that start in it to :class:`EventChunks`, which packs whole
events into chunks as :func:`eascal.io.iter_hits` cuts them: each chunk as
full as the next event allows, at most ``chunk_hits`` hits, unless one event
alone has more (it is then a chunk of its own), across blocks and files. The
partial last event of a block waits for the blocks that complete it, so the
rows held are those of the chunk being filled and of the blocks it reaches
into.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from eascal.hits import Hits

__all__ = ["EventChunks"]


class EventChunks:
    """Cuts consecutive checked blocks of hit rows into chunks of whole events.

    Parameters
    ----------
    chunk_hits : int
        Most hits per chunk (an event with more is a chunk of its own).

    Examples
    --------
    Events of 2, 3 and 2 hits in blocks of 4 and 3 rows, chunks of 5 hits:

    >>> cut = EventChunks(5)
    >>> block = lambda n: (np.zeros(n, np.int32), np.arange(n * 1.0), None)
    >>> first = list(cut.add(block(4), np.array([0, 2]), np.array([7, 8])))
    >>> rest = list(cut.add(block(3), np.array([1]), np.array([9]))) + list(cut.finish())
    >>> [(c.event_id.tolist(), c.event_offsets.tolist()) for c in first + rest]
    [([7, 8], [0, 2, 5]), ([9], [0, 2])]
    """

    def __init__(self, chunk_hits: int):
        self.chunk_hits = int(chunk_hits)
        self._blocks: deque = deque()  # (first row, columns) of the blocks not yet cut
        self._filled = 0  # rows added
        self._start = 0   # the first row not yet in a chunk: where an event starts
        self._starts = np.zeros(0, dtype=np.int64)  # the events from _start on
        self._ids = np.zeros(0, dtype=np.int64)

    def add(self, columns, starts: np.ndarray, ids: np.ndarray):
        """Add the next block and yield the chunks it completes.

        ``columns``: its ``(detector_index, time_ns, charge or None)``;
        ``starts``, ``ids``: the row in the block and the id of each event
        that starts in it (an event begun in an earlier block goes on
        through its first rows).
        """
        self._blocks.append((self._filled, columns))
        self._starts = np.concatenate((self._starts, starts + self._filled))
        self._ids = np.concatenate((self._ids, ids))
        self._filled += len(columns[0])
        yield from self._cut(end=False)

    def finish(self):
        """Yield the last chunks, once every block was added."""
        yield from self._cut(end=True)

    def _cut(self, end: bool):
        while self._filled > self._start:
            limit = self._start + self.chunk_hits
            # An event ending at or below `limit` may still start in a later
            # block only while no more than `limit` rows were added.
            if not end and self._filled <= limit:
                return
            ends = self._starts[1:]  # where each event but the last one added ends
            if end:
                ends = np.append(ends, self._filled)
            k = int(np.searchsorted(ends, limit, side="right"))
            if k == 0:
                if ends.size == 0:
                    return  # one event larger than a chunk, not ended yet
                k = 1  # one event larger than a chunk: a chunk of its own
            yield self._chunk(int(ends[k - 1]), k)

    def _chunk(self, stop: int, n_events: int) -> Hits:
        """The rows ``_start:stop`` (``n_events`` whole events) as one Hits."""
        start, n = self._start, stop - self._start
        offsets = np.empty(n_events + 1, dtype=np.int64)
        offsets[:n_events] = self._starts[:n_events] - start
        offsets[n_events] = n
        event_id = self._ids[:n_events].copy()
        with_charge = self._blocks[0][1][2] is not None
        out = [np.empty(n, dtype=np.int32), np.empty(n, dtype=np.float64),
               np.empty(n, dtype=np.float64) if with_charge else None]
        for first, columns in self._blocks:
            a, b = max(first, start), min(first + len(columns[0]), stop)
            if a >= b:
                break
            for column, values in zip(out, columns):
                if column is not None:
                    column[a - start:b - start] = values[a - first:b - first]
        while self._blocks and self._blocks[0][0] + len(self._blocks[0][1][0]) <= stop:
            self._blocks.popleft()  # wholly in chunks now
        self._starts, self._ids = self._starts[n_events:], self._ids[n_events:]
        self._start = stop
        return Hits(offsets, out[0], out[1], event_id, out[2])
