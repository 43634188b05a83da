"""The checks of the data contract (docs/conventions.md §5) that every format shares.

A hits reader (:mod:`eascal.io.formats`) turns its file into
:class:`RawBatch` es (nulls checked, ids as int64), after checking the column
types with :func:`check_hit_types`. :func:`checked_segment` maps the detector
ids of a batch to geometry indices (:class:`DetectorLookup`) and checks its
times and charges; :mod:`eascal.io.chunks` then checks the event structure,
with :class:`EventIdSet` for the uniqueness of event ids across chunks.
The small helpers here (:func:`existing_file`, :func:`first_line`,
:func:`int64_values`, :func:`first_rows_by_id`) word the errors alike in
every reader.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eascal.errors import InputError
from eascal.geometry import ArrayGeometry

__all__ = [
    "INT64_MAX", "DENSE_LOOKUP_SPAN", "existing_file", "first_line", "int64_values", "first_rows_by_id",
    "check_hit_types", "RawBatch", "Segment", "also", "DetectorLookup", "checked_segment",
    "EventIdSet", "DUPLICATE_HINT", "duplicate_hit_message", "check_cut_type",
]

INT64_MAX = np.iinfo(np.int64).max
#: Widest span of detector ids looked up in a dense table (4 MB of int32);
#: wider ones are searched in the sorted ids.
DENSE_LOOKUP_SPAN = 1 << 20


# ================================================================ messages
def existing_file(path) -> Path:
    """``path`` as a Path, or an InputError when it is missing or a directory.

    >>> existing_file("no/such/file.csv")
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: no/such/file.csv: no such file
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", file=path)
    if path.is_dir():
        raise InputError("is a directory, expected a file", file=path)
    return path


def first_line(err: BaseException) -> str:
    """The first line of an error's message (a reader's errors can run long).

    >>> first_line(ValueError("bad magic\\nat byte 4"))
    'bad magic'
    >>> first_line(OSError())
    'OSError'
    """
    lines = str(err).strip().splitlines()
    return lines[0] if lines else type(err).__name__


def also(*notes: str) -> str:
    """`` (a, b)`` of the notes that are not empty, or "".

    >>> also("event_id 7", ""), also("")
    (' (event_id 7)', '')
    """
    notes = [n for n in notes if n]
    return f" ({', '.join(notes)})" if notes else ""


# ================================================================== values
def int64_values(values: np.ndarray, *, file, column, first_row: int, rows=None) -> np.ndarray:
    """Integers of any width as int64; a uint64 beyond int64 names its row.

    ``rows`` (one file row per value) replaces ``first_row + i`` where the
    values are not one row each.

    >>> int64_values(np.array([1, 2], dtype=np.uint8), file="h.parquet", column="event_id",
    ...              first_row=0)
    array([1, 2])
    >>> int64_values(np.array([2**63], dtype=np.uint64), file="h.parquet", column="event_id",
    ...              first_row=10)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: h.parquet, column 'event_id', row 10: 9223372036854775808 does not fit int64
    """
    if values.dtype == np.uint64:
        too_big = np.flatnonzero(values > INT64_MAX)
        if too_big.size:
            i = int(too_big[0])
            row = first_row + i if rows is None else int(rows[i])
            raise InputError(f"{values[i]} does not fit int64", file=file, column=column, row=row)
    return values.astype(np.int64, copy=False)


def first_rows_by_id(ids, rows, *, file, column="detector_id") -> dict[int, int]:
    """{id: row} of every id, or InputError naming both rows of a repeated id.

    >>> first_rows_by_id([3, 4], [0, 1], file="g.csv")
    {3: 0, 4: 1}
    >>> first_rows_by_id([3, 3], [0, 2], file="g.csv")
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: g.csv, column 'detector_id', row 2: detector_id 3 appears twice (rows 0 and 2)
    """
    first: dict[int, int] = {}
    for value, row in zip(ids, rows):
        if value in first:
            raise InputError(f"{column} {value} appears twice (rows {first[value]} and {row})",
                             file=file, column=column, row=row)
        first[value] = row
    return first


def check_hit_types(dtypes: dict[str, np.dtype | None], type_names: dict[str, str],
                    columns: dict[str, str], path: Path) -> None:
    """The types the data contract asks of the fields of a hit, in any format.

    Integers of any width for the ids, float64 for the time (float32 is
    refused: it cannot hold ns times), any integer or float for the charge.

    Parameters
    ----------
    dtypes : dict of str to numpy.dtype or None
        The numpy type of each field present (None: not a number at all).
    type_names : dict of str to str
        How the format names each field's type, for the message.
    columns : dict of str to str
        The column (or branch) of each field, for the message.
    path : pathlib.Path

    Examples
    --------
    >>> names = {"event_id": "event_id", "detector_id": "detector_id", "time_ns": "time_ns"}
    >>> types = {"event_id": np.dtype(np.int64), "detector_id": np.dtype(np.int32),
    ...          "time_ns": np.dtype(np.float32)}
    >>> check_hit_types(types, {k: v.name for k, v in types.items()}, names, Path("h.root"))
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: h.root, column 'time_ns': is float32, but float32 cannot hold ns times (0.06 ns steps at 1 ms); write float64
    """
    for field in ("event_id", "detector_id"):
        dtype = dtypes[field]
        if dtype is None or dtype.kind not in "iu":
            raise InputError(f"is {type_names[field]}, expected an integer type",
                             file=path, column=columns[field])
    time = dtypes["time_ns"]
    if time == np.float32:
        # float32 has a 24-bit mantissa: at 1 ms it resolves only 2^-4 ns.
        raise InputError("is float32, but float32 cannot hold ns times "
                         "(0.06 ns steps at 1 ms); write float64", file=path,
                         column=columns["time_ns"])
    if time != np.float64:
        raise InputError(f"is {type_names['time_ns']}, expected float64 ns", file=path,
                         column=columns["time_ns"])
    if "charge" in dtypes and (dtypes["charge"] is None or dtypes["charge"].kind not in "iuf"):
        raise InputError(f"is {type_names['charge']}, expected a float or integer type",
                         file=path, column=columns["charge"])


def check_cut_type(dtype: np.dtype | None, type_name: str, column: str, path: Path) -> None:
    """The column of a hit cut (:mod:`eascal.io.hitfilter`) must hold numbers.

    >>> check_cut_type(np.dtype(np.uint8), "uint8", "status", Path("h.parquet"))
    >>> check_cut_type(None, "string", "status", Path("h.parquet"))
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: h.parquet, column 'status': is string, expected numbers for --hit-cut
    """
    if dtype is None or dtype.kind not in "biuf":
        raise InputError(f"is {type_name}, expected numbers for --hit-cut", file=path,
                         column=column)


# ================================================================= batches
@dataclass(eq=False)
class RawBatch:
    """Rows of one file as read, nulls and types checked.

    ``rows`` is None when the rows are ``first_row, first_row + 1, …``
    (Parquet, flat ROOT); else the file row of every hit (CSV with blank
    lines; jagged ROOT, where the row is the entry of the event).

    >>> RawBatch(np.array([7]), np.array([10]), np.array([0.5]), None, first_row=0).first_row
    0
    """

    event_id: np.ndarray      # int64, per hit
    detector_id: np.ndarray   # int64, per hit
    time_ns: np.ndarray       # float64, per hit
    charge: np.ndarray | None  # float64, per hit
    first_row: int
    rows: np.ndarray | None = None
    #: float64 per hit: the column a hit cut reads in addition (eascal.io.hitfilter), or None.
    extra: np.ndarray | None = None


@dataclass(eq=False)
class Segment:
    """A checked batch: detector indices instead of ids.

    >>> s = Segment(np.array([7, 7, 8]), np.array([0, 1, 0]), np.zeros(3), None, 5, None)
    >>> s.slice(1, 3).n, s.where(2, jagged=False)
    (2, (7, ''))
    """

    event_id: np.ndarray
    detector_index: np.ndarray
    time_ns: np.ndarray
    charge: np.ndarray | None
    first_row: int
    rows: np.ndarray | None
    extra: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.event_id.size)

    def slice(self, a: int, b: int) -> "Segment":
        return Segment(self.event_id[a:b], self.detector_index[a:b], self.time_ns[a:b],
                       None if self.charge is None else self.charge[a:b],
                       self.first_row + a, None if self.rows is None else self.rows[a:b],
                       None if self.extra is None else self.extra[a:b])

    def where(self, i: int, jagged: bool) -> tuple[int, str]:
        """File row of hit ``i`` and, for a jagged tree, ``"hit k of the entry"``
        (else "")."""
        if self.rows is None:
            return self.first_row + i, ""
        row = int(self.rows[i])
        if not jagged:
            return row, ""
        first = int(np.searchsorted(self.rows, row))
        return row, f"hit {i - first} of the entry"


class DetectorLookup:
    """Detector ids → geometry indices, sorted once for the whole stream.

    >>> lookup = DetectorLookup(ArrayGeometry([12, 10, 11], [0.0, 1.0, 2.0], [0.0, 0.0, 0.0]))
    >>> lookup.index(np.array([10, 12]))
    (array([1, 0], dtype=int32), -1)
    >>> lookup.index(np.array([10, 99]))[1]
    1
    """

    def __init__(self, geometry: ArrayGeometry):
        self.order = np.argsort(geometry.detector_id, kind="stable")
        self.sorted_ids = geometry.detector_id[self.order]
        self._tables = None

    def tables(self) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """The lookup as :func:`eascal.kernels.validate.check_hit_rows` takes it.

        ``(base, dense, sorted_ids, order)``: ``dense[d - base]`` is the
        index of id ``d`` (-1 for none) when the ids span at most
        :data:`DENSE_LOOKUP_SPAN` values; else ``dense`` is empty and the
        kernel searches ``sorted_ids``.

        >>> lookup = DetectorLookup(ArrayGeometry([12, 10], [0.0, 1.0], [0.0, 0.0]))
        >>> base, dense, _, _ = lookup.tables()
        >>> base, dense.tolist()
        (10, [1, -1, 0])
        """
        if self._tables is None:
            ids = self.sorted_ids.astype(np.int64)
            order = self.order.astype(np.int32)
            base = int(ids[0]) if ids.size else 0
            span = int(ids[-1]) - base + 1 if ids.size else 0
            dense = np.zeros(0, dtype=np.int32)
            if 0 < span <= DENSE_LOOKUP_SPAN:
                dense = np.full(span, -1, dtype=np.int32)
                # A repeated id (refused by the geometry readers) maps to its first index,
                # as a search of the sorted ids finds it.
                dense[(ids - base)[::-1]] = order[::-1]
            self._tables = base, dense, ids, order
        return self._tables

    def index(self, ids: np.ndarray) -> tuple[np.ndarray | None, int]:
        """(indices as int32, position of the first unknown id or -1)."""
        from eascal.kernels.validate import map_detector_ids  # numba: loaded on first use

        out = np.empty(ids.size, dtype=np.int32)
        if ids.size == 0:
            return out, -1
        unknown = map_detector_ids(ids, *self.tables(), out, 0, np.zeros(2, dtype=np.int64))
        if unknown >= 0:
            return None, int(unknown)
        return out, -1


def checked_segment(path: Path, raw: RawBatch, lookup: DetectorLookup,
                    names: dict[str, str], jagged: bool) -> Segment:
    """Map the detector ids of a batch and check its times and charges.

    >>> lookup = DetectorLookup(ArrayGeometry([10, 11], [0.0, 1.0], [0.0, 0.0]))
    >>> names = {"event_id": "event_id", "detector_id": "detector_id", "time_ns": "time_ns"}
    >>> raw = RawBatch(np.array([7, 7]), np.array([11, 10]), np.array([0.0, np.nan]), None, 0)
    >>> checked_segment(Path("h.parquet"), raw, lookup, names, jagged=False)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: h.parquet, column 'time_ns', row 1: time is nan (event_id 7)
    """
    segment = Segment(raw.event_id, None, raw.time_ns, raw.charge, raw.first_row, raw.rows,
                      raw.extra)
    index, bad = lookup.index(raw.detector_id)
    if bad >= 0:
        row, hit = segment.where(bad, jagged)
        raise InputError(f"detector_id {raw.detector_id[bad]} is not in the geometry"
                         f"{also(hit)}", file=path, column=names["detector_id"], row=row)
    segment.detector_index = index
    columns = [("time_ns", "time", raw.time_ns)]
    if raw.charge is not None:
        columns.append(("charge", "charge", raw.charge))
    if raw.extra is not None:  # the column of a hit cut: a nan would pass no comparison
        columns.append(("extra", "value", raw.extra))
    for field, label, values in columns:
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            i = int(bad[0])
            row, hit = segment.where(i, jagged)
            context = also(f"event_id {raw.event_id[i]}", hit) if field == "time_ns" else also(hit)
            raise InputError(f"{label} is {values[i]}{context}", file=path, column=names[field],
                             row=row)
    return segment


# =============================================================== repeats
#: How the message of a repeated detector ends: the way out (eascal.io.hitfilter).
DUPLICATE_HINT = "give --duplicates first|largest to keep one"


def duplicate_hit_message(event_id: int, hit: str = "") -> str:
    """The message of a detector hit twice in one event (``hit``: where in a jagged entry).

    >>> duplicate_hit_message(7)
    'detector hit twice in event_id 7 (duplicate (event_id, detector_id)); give --duplicates first|largest to keep one'
    """
    return (f"detector hit twice in event_id {event_id}"
            f"{also('duplicate (event_id, detector_id)', hit)}; {DUPLICATE_HINT}")


# ======================================================= event-id registry
class EventIdSet:
    """Event ids already seen, to check uniqueness across chunks.

    At most 8 bytes per id: runs of consecutive ids (the usual numbering)
    are kept as ranges and cost nothing; other ids are kept in a few sorted
    arrays, merged as a binary counter so that there are O(log n) of them.
    The check is free while the ids keep increasing (each chunk starts above
    the largest id seen).

    >>> seen = EventIdSet()
    >>> seen.add(np.arange(100, 200))
    >>> seen.add(np.array([5, 3]))
    >>> seen.first_member(np.array([1, 3, 150])), seen.first_member(np.array([200]))
    (1, -1)
    """

    def __init__(self):
        self._lo: list[int] = []
        self._hi: list[int] = []
        self._arrays: list[np.ndarray] = []
        self.max: int | None = None

    @property
    def nbytes(self) -> int:
        return 16 * len(self._lo) + sum(a.nbytes for a in self._arrays)

    def add(self, ids: np.ndarray) -> None:
        """Add ids that are unique and not yet in the set."""
        if ids.size == 0:
            return
        ordered = np.sort(ids)
        lo, hi = int(ordered[0]), int(ordered[-1])
        if hi - lo + 1 == ordered.size:
            if self._hi and self._hi[-1] + 1 == lo:
                self._hi[-1] = hi
            else:
                self._lo.append(lo)
                self._hi.append(hi)
        else:
            self._arrays.append(ordered)
            self._merge()
        self.max = hi if self.max is None else max(self.max, hi)

    def _merge(self) -> None:
        arrays = self._arrays
        while len(arrays) >= 2 and arrays[-1].size >= arrays[-2].size:
            b, a = arrays.pop(), arrays.pop()
            merged = np.concatenate((a, b))
            merged.sort(kind="stable")  # two sorted runs: a linear merge
            arrays.append(merged)

    def absorb(self, other: "EventIdSet") -> None:
        """Take over every id of ``other`` (which is left empty)."""
        self._lo += other._lo
        self._hi += other._hi
        for a in sorted(other._arrays, key=len, reverse=True):
            self._arrays.append(a)
            self._merge()
        if other.max is not None:
            self.max = other.max if self.max is None else max(self.max, other.max)
        other.__init__()

    def first_member(self, ids: np.ndarray) -> int:
        """Index of the first of ``ids`` already in the set, or -1."""
        if self.max is None or ids.size == 0:
            return -1
        low, high = ids.min(), ids.max()
        if low > self.max:
            return -1
        seen = np.zeros(ids.size, dtype=bool)
        if self._lo:
            lo, hi = np.array(self._lo, dtype=np.int64), np.array(self._hi, dtype=np.int64)
            order = np.argsort(lo)
            lo, hi = lo[order], hi[order]
            k = np.searchsorted(lo, ids, side="right") - 1
            seen |= (k >= 0) & (ids <= hi[np.maximum(k, 0)])
        for a in self._arrays:
            if a[0] > high or a[-1] < low:
                continue
            pos = np.minimum(np.searchsorted(a, ids), a.size - 1)
            seen |= a[pos] == ids
        found = np.flatnonzero(seen)
        return int(found[0]) if found.size else -1
