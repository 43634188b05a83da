"""Shower hits held column-wise, one contiguous run of rows per event (CSR).

Event ``e`` owns the hits ``event_offsets[e]:event_offsets[e + 1]``. Each hit
has the *index* of its detector in an :class:`~eascal.geometry.ArrayGeometry`,
a measured time in ns (float64, relative to any per-event reference) and an
optional charge. Events carry their id and, optionally, an absolute int64
timestamp in ns.

Build :class:`Hits` from file rows with :meth:`Hits.from_rows`, which checks
the structure the data contract asks for (docs/conventions.md §5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eascal.errors import InputError


@dataclass(frozen=True, eq=False)
class Hits:
    """Hits of many showers.

    Attributes
    ----------
    event_offsets : ndarray of int64, shape (n_events + 1,)
    detector_index : ndarray of int32, shape (n_hits,)
    time_ns : ndarray of float64, shape (n_hits,)
    event_id : ndarray of int64, shape (n_events,)
    charge : ndarray of float64, shape (n_hits,), or None
    timestamp_ns : ndarray of int64, shape (n_events,), or None

    Two events, of 3 and 2 hits, on 3 detectors:

    >>> hits = Hits.from_rows([5, 5, 5, 8, 8], [0, 1, 2, 0, 2], [0.0, 1.0, 2.0, 0.0, 0.5],
    ...                       n_detectors=3)
    >>> hits, hits.event_offsets.tolist(), hits.event_id.tolist()
    (Hits(2 events, 5 hits), [0, 3, 5], [5, 8])
    >>> hits.hits_per_event().tolist(), hits.detector_hit_counts(3).tolist()
    ([3, 2], [2, 1, 2])
    """

    event_offsets: np.ndarray
    detector_index: np.ndarray
    time_ns: np.ndarray
    event_id: np.ndarray
    charge: np.ndarray | None = None
    timestamp_ns: np.ndarray | None = None

    def __post_init__(self):
        off = self.event_offsets
        if off.dtype != np.int64 or off.ndim != 1 or off.size < 1 or off[0] != 0:
            raise ValueError("event_offsets must be int64, start at 0 and have n_events + 1 entries")
        n_hits = int(off[-1])
        if self.detector_index.dtype != np.int32 or self.detector_index.shape != (n_hits,):
            raise ValueError("detector_index must be int32 with one entry per hit")
        if self.time_ns.dtype != np.float64 or self.time_ns.shape != (n_hits,):
            raise ValueError("time_ns must be float64 with one entry per hit")
        if self.event_id.shape != (off.size - 1,):
            raise ValueError("event_id must have one entry per event")
        if self.charge is not None and self.charge.shape != (n_hits,):
            raise ValueError("charge must have one entry per hit")
        if self.timestamp_ns is not None and (
            self.timestamp_ns.dtype != np.int64 or self.timestamp_ns.shape != (off.size - 1,)
        ):
            raise ValueError("timestamp_ns must be int64 with one entry per event")

    # -------------------------------------------------------------- sizes
    @property
    def n_events(self) -> int:
        return int(self.event_offsets.size - 1)

    @property
    def n_hits(self) -> int:
        return int(self.event_offsets[-1])

    def __len__(self) -> int:
        return self.n_events

    def hits_per_event(self) -> np.ndarray:
        return np.diff(self.event_offsets)

    @property
    def nbytes(self) -> int:
        """Bytes held by the hit columns and the event index."""
        arrays = [self.event_offsets, self.detector_index, self.time_ns, self.event_id,
                  self.charge, self.timestamp_ns]
        return int(sum(a.nbytes for a in arrays if a is not None))

    def detector_hit_counts(self, n_detectors: int) -> np.ndarray:
        return np.bincount(self.detector_index, minlength=n_detectors)

    def __repr__(self) -> str:
        return f"Hits({self.n_events} events, {self.n_hits} hits)"

    # -------------------------------------------------------------- build
    @classmethod
    def from_rows(cls, event_id, detector_index, time_ns, charge=None, *,
                  n_detectors: int, file=None, row_offset: int = 0) -> "Hits":
        """Group per-hit rows into events and check the data contract.

        Parameters
        ----------
        event_id : array_like of int
            Event id of each row; the rows of one event must be contiguous.
        detector_index : array_like of int
            Index of each row's detector in the geometry.
        time_ns : array_like of float64
            Measured times; must be finite.
        charge : array_like of float, optional
        n_detectors : int
            Size of the geometry, for the duplicate check.
        file, row_offset
            Where the rows come from, for error messages.

        Raises
        ------
        InputError
            For an empty input, a non-finite time, an event whose rows are not
            contiguous, or a detector hit twice in one event; the message
            names the file and the row.

        >>> Hits.from_rows([1, 2, 1], [0, 0, 1], [0.0, 0.0, 0.0], n_detectors=2, file="hits.csv")
        Traceback (most recent call last):
            ...
        eascal.errors.InputError: hits.csv, column 'event_id', row 2: rows of event_id 1 are not contiguous ...
        """
        from eascal.kernels.hits import first_duplicate_hit

        event_id = np.ascontiguousarray(event_id, dtype=np.int64)
        detector_index = np.ascontiguousarray(detector_index, dtype=np.int32)
        time_ns = np.ascontiguousarray(time_ns, dtype=np.float64)
        n = event_id.size
        if n == 0:
            raise InputError("no hits", file=file)
        bad = np.flatnonzero(~np.isfinite(time_ns))
        if bad.size:
            raise InputError(f"time is {time_ns[bad[0]]} (event_id {event_id[bad[0]]})",
                             file=file, column="time_ns", row=int(bad[0]) + row_offset)
        if charge is not None:
            charge = np.ascontiguousarray(charge, dtype=np.float64)
            bad = np.flatnonzero(~np.isfinite(charge))
            if bad.size:
                raise InputError(f"charge is {charge[bad[0]]}", file=file, column="charge",
                                 row=int(bad[0]) + row_offset)

        starts = np.flatnonzero(event_id[1:] != event_id[:-1]) + 1
        starts = np.concatenate(([0], starts)).astype(np.int64)
        run_ids = event_id[starts]
        row = first_repeated_run(run_ids, starts)
        if row >= 0:
            raise InputError(f"rows of event_id {event_id[row]} are not contiguous "
                             "(the event appears again after other events)",
                             file=file, column="event_id", row=row + row_offset)
        offsets = np.concatenate((starts, [n])).astype(np.int64)
        dup = first_duplicate_hit(offsets, detector_index, n_detectors)
        if dup >= 0:
            raise InputError(f"detector hit twice in event_id {event_id[dup]} "
                             "(duplicate (event_id, detector_id))",
                             file=file, column="detector_id", row=int(dup) + row_offset)
        return cls(offsets, detector_index, time_ns, run_ids.copy(), charge)

    def select_events(self, mask) -> "Hits":
        """The events where ``mask`` is true, as a new :class:`Hits`.

        >>> hits = Hits.from_rows([5, 5, 5, 8, 8, 8], [0, 1, 2, 0, 1, 2],
        ...                       [0.0, 1.0, 2.0, 0.0, 0.5, 1.0], n_detectors=3)
        >>> later = hits.select_events([False, True])
        >>> later.event_id.tolist(), later.time_ns.tolist()
        ([8], [0.0, 0.5, 1.0])
        """
        mask = np.asarray(mask, dtype=bool)
        counts = self.hits_per_event()[mask]
        offsets = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
        hit_mask = np.repeat(mask, self.hits_per_event())
        return Hits(
            offsets,
            self.detector_index[hit_mask],
            self.time_ns[hit_mask],
            self.event_id[mask],
            None if self.charge is None else self.charge[hit_mask],
            None if self.timestamp_ns is None else self.timestamp_ns[mask],
        )


def first_repeated_run(run_ids: np.ndarray, starts: np.ndarray) -> int:
    """First row of a run whose id was already used by an earlier run, or -1.

    Runs of ids 1, 2, 1 starting at rows 0, 3 and 5: event 1 comes back at row 5.

    >>> first_repeated_run(np.array([1, 2, 1]), np.array([0, 3, 5]))
    5
    >>> first_repeated_run(np.array([1, 2]), np.array([0, 3]))
    -1
    """
    if run_ids.size < 2:
        return -1
    order = np.argsort(run_ids, kind="stable")
    sorted_ids = run_ids[order]
    repeat = np.flatnonzero(sorted_ids[1:] == sorted_ids[:-1]) + 1
    if repeat.size == 0:
        return -1
    return int(starts[order[repeat].min()])
