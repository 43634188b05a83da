"""CSV files: the detector positions and the offsets, and how any CSV is read.

- :func:`read_geometry` / :func:`write_geometry`: ``detector_id,x,y[,z]``.
- :func:`read_offsets` / :func:`write_offsets`: the calibration result,
  ``detector_id,offset_ns,sigma_ns,n_hits,status``.

:class:`CsvReader` reads a CSV one record at a time, :func:`parse_int`,
:func:`parse_finite`, :func:`parse_ints` and :func:`parse_floats` read its
cells; :mod:`eascal.io.csvhits` uses them for hits files. Rows are 0-based
data rows: row N is line N + 2 of the file (blank lines count).
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.io.atomic import atomic_output
from eascal.io.validate import INT64_MAX, existing_file, first_rows_by_id

__all__ = [
    "GEOMETRY_COLUMNS", "OFFSETS_COLUMNS", "CsvReader", "parse_int", "parse_finite",
    "parse_ints", "parse_floats", "read_geometry", "write_geometry", "read_offsets",
    "write_offsets",
]

GEOMETRY_COLUMNS = ("detector_id", "x", "y", "z")
OFFSETS_COLUMNS = ("detector_id", "offset_ns", "sigma_ns", "n_hits", "status")
_INTEGER = re.compile(r"[+-]?[0-9]+")


# ================================================================= reading
class CsvReader:
    """A CSV read one record at a time: its header, then its data rows.

    Use as a context manager::

        with CsvReader(path, required, expected) as reader:
            reader.columns            # {column: field index}
            for row, cells in reader.rows(): ...

    ``row`` is the 0-based data row and ``cells`` are stripped of surrounding
    blanks. Empty lines are skipped but keep their row number, so that row N is
    always line N + 2 of the file. Every problem is an InputError naming the file.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "g.csv"
    ...     _ = path.write_text("x, detector_id\\n1.5, 7\\n\\n2.5, 8\\n")
    ...     with CsvReader(path, ("detector_id",), "detector_id,x") as reader:
    ...         print(reader.columns, list(reader.rows()))
    {'x': 0, 'detector_id': 1} [(0, ['1.5', '7']), (2, ['2.5', '8'])]
    """

    def __init__(self, path: Path, required: tuple[str, ...], expected: str):
        self.path = path
        self.expected = expected
        self.required = required

    def __enter__(self) -> "CsvReader":
        try:
            # utf-8-sig: spreadsheets often start a CSV with a byte-order mark.
            self._file = open(self.path, newline="", encoding="utf-8-sig")
        except OSError as err:
            raise InputError(f"cannot read: {err.strerror or err}", file=self.path) from None
        try:
            self._records = csv.reader(self._file)
            header = next(self._guarded(), None)
            if header is None or not any(c.strip() for c in header):
                raise InputError(f"empty file, expected a header line '{self.expected}'",
                                 file=self.path)
            self.header = [c.strip() for c in header]
            self.columns: dict[str, int] = {}
            for i, name in enumerate(self.header):
                if name in self.columns:
                    raise InputError("appears twice in the header", file=self.path, column=name)
                self.columns[name] = i
            for name in self.required:
                if name not in self.columns:
                    raise InputError(f"missing column (header is '{','.join(self.header)}', "
                                     f"expected '{self.expected}')", file=self.path, column=name)
        except BaseException:
            self._file.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self._file.close()

    def _guarded(self):
        """The records, with decoding and CSV errors turned into InputError."""
        while True:
            try:
                record = next(self._records)
            except StopIteration:
                return
            except UnicodeDecodeError:
                raise InputError("not a UTF-8 text file", file=self.path) from None
            except csv.Error as err:
                raise InputError(f"malformed CSV: {err}", file=self.path) from None
            except OSError as err:
                raise InputError(f"cannot read: {err.strerror or err}", file=self.path) from None
            yield record

    def rows(self):
        """Yield ``(row, cells)`` for every data row."""
        n_fields = len(self.header)
        for row, record in enumerate(self._guarded()):
            if len(record) <= 1 and not "".join(record).strip():
                continue
            if len(record) != n_fields:
                raise InputError(f"{len(record)} fields where the header has {n_fields}",
                                 file=self.path, row=row)
            yield row, [c.strip() for c in record]


def _read_csv(path: Path, required: tuple[str, ...], expected: str):
    """Header of a CSV as {column: field index} and its data rows.

    Returns ``(columns, rows)`` where ``rows`` is a list of ``(row, cells)``
    as :meth:`CsvReader.rows` yields them.
    """
    with CsvReader(path, required, expected) as reader:
        rows = list(reader.rows())
    if not rows:
        raise InputError("no data rows after the header", file=path)
    return reader.columns, rows


def parse_int(text: str, *, file, column, row) -> int:
    """The integer of a cell, or an InputError naming the cell.

    >>> parse_int("+42", file="g.csv", column="detector_id", row=0)
    42
    >>> parse_int("4.2", file="g.csv", column="detector_id", row=3)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: g.csv, column 'detector_id', row 3: '4.2' is not an integer
    """
    if not _INTEGER.fullmatch(text):
        what = "is empty" if not text else f"'{text}' is not an integer"
        raise InputError(what, file=file, column=column, row=row)
    value = int(text)
    if not -INT64_MAX - 1 <= value <= INT64_MAX:
        raise InputError(f"{value} does not fit a 64-bit integer", file=file, column=column, row=row)
    return value


def _not_a_number(text: str) -> str:
    return "is empty" if not text else f"'{text}' is not a number"


def parse_finite(text: str, *, file, column, row) -> float:
    """The finite number of a cell, or an InputError naming the cell.

    >>> parse_finite("1e3", file="g.csv", column="x", row=0)
    1000.0
    >>> parse_finite("inf", file="g.csv", column="x", row=1)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: g.csv, column 'x', row 1: 'inf' is not a finite number
    """
    try:
        value = float(text)
    except ValueError:
        raise InputError(_not_a_number(text), file=file, column=column, row=row) from None
    if not math.isfinite(value):
        raise InputError(f"'{text}' is not a finite number", file=file, column=column, row=row)
    return value


def parse_ints(texts, rows, *, file, column) -> np.ndarray:
    """The integers of a column of cells (``rows``: their rows), as :func:`parse_int`.

    >>> parse_ints(["1", "-2"], [0, 1], file="h.csv", column="event_id")
    array([ 1, -2])
    """
    if all(map(_INTEGER.fullmatch, texts)):
        try:
            return np.array([int(t) for t in texts], dtype=np.int64)
        except OverflowError:
            pass
    for text, row in zip(texts, rows):
        parse_int(text, file=file, column=column, row=row)
    raise AssertionError("unreachable: a cell failed as a batch but not alone")  # pragma: no cover


def parse_floats(texts, rows, *, file, column) -> np.ndarray:
    """The numbers of a column of cells (``rows``: their rows); unlike
    :func:`parse_finite`, NaN and infinities pass (the checks common to every
    hits format name them).

    >>> parse_floats(["0.5", "nan"], [0, 1], file="h.csv", column="time_ns")
    array([0.5, nan])
    """
    try:
        return np.array([float(t) for t in texts], dtype=np.float64)
    except ValueError:
        pass
    for text, row in zip(texts, rows):
        try:
            float(text)
        except ValueError:
            raise InputError(_not_a_number(text), file=file, column=column, row=row) from None
    raise AssertionError("unreachable: a cell failed as a batch but not alone")  # pragma: no cover



# ================================================================ geometry
def read_geometry(path) -> ArrayGeometry:
    """Read detector positions from a CSV ``detector_id,x,y[,z]``.

    ``z`` is optional (0 when the column is absent); other columns are
    allowed and ignored; the order of the columns is free.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    ArrayGeometry
        Detectors in the order of the file.

    Raises
    ------
    InputError
        For a missing, unreadable or empty file, a missing column, a row
        whose number of fields differs from the header's, an id that is not
        an integer, a position that is not a finite number, or a repeated id
        (the message names both rows). Rows are 0-based data rows: row 0 is
        line 2 of the file.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (Path(d) / "g.csv").write_text("detector_id,y,x\\n7,0.5,1.5\\n8,2,3\\n")
    ...     geometry = read_geometry(Path(d) / "g.csv")
    >>> geometry.detector_id, geometry.x, geometry.z
    (array([7, 8]), array([1.5, 3. ]), array([0., 0.]))
    """
    path = existing_file(path)
    columns, rows = _read_csv(path, ("detector_id", "x", "y"), "detector_id,x,y[,z]")
    axes = [name for name in ("x", "y", "z") if name in columns]
    ids, positions, row_numbers = [], {name: [] for name in axes}, []
    for row, cells in rows:
        ids.append(parse_int(cells[columns["detector_id"]], file=path, column="detector_id", row=row))
        for name in axes:
            positions[name].append(parse_finite(cells[columns[name]], file=path, column=name, row=row))
        row_numbers.append(row)
    first_rows_by_id(ids, row_numbers, file=path)
    return ArrayGeometry(np.array(ids, dtype=np.int64), positions["x"], positions["y"],
                         positions.get("z"))


def write_geometry(geometry: ArrayGeometry, path) -> None:
    """Write detector positions as a CSV ``detector_id,x,y,z``.

    Positions are written with ``repr``, the shortest text that reads back to
    the same float64, so :func:`read_geometry` returns them bit for bit.

    Parameters
    ----------
    geometry : ArrayGeometry
    path : str or os.PathLike
        Written atomically (:func:`~eascal.io.atomic_output`).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_geometry(ArrayGeometry([7, 8], [0.1, 2.0], [0.0, 1.0]), Path(d) / "g.csv")
    ...     print((Path(d) / "g.csv").read_text(), end="")
    detector_id,x,y,z
    7,0.1,0.0,0.0
    8,2.0,1.0,0.0
    """
    lines = [",".join(GEOMETRY_COLUMNS)]
    for d, x, y, z in zip(geometry.detector_id.tolist(), geometry.x.tolist(),
                          geometry.y.tolist(), geometry.z.tolist()):
        lines.append(f"{d},{x!r},{y!r},{z!r}")
    with atomic_output(path) as temp:
        temp.write_text("\n".join(lines) + "\n", encoding="utf-8")


# ================================================================= offsets
def write_offsets(path, detector_id, offset_ns, sigma_ns, n_hits, status) -> None:
    """Write the calibration result, one CSV row per detector.

    Columns are exactly ``detector_id,offset_ns,sigma_ns,n_hits,status``
    (docs/conventions.md §5). Where ``status`` is not ``"ok"`` the offset and sigma
    are left empty; a non-finite sigma is left empty too. Numbers are written
    with ``repr`` (full float64 precision).

    Parameters
    ----------
    path : str or os.PathLike
        Written atomically (:func:`~eascal.io.atomic_output`).
    detector_id : array_like of int
    offset_ns, sigma_ns : array_like of float
        Offset of each detector and its statistical uncertainty, ns.
    n_hits : array_like of int
        Hits used for each detector.
    status : sequence of str
        ``"ok"`` or a short reason such as ``"no_hits"``, ``"too_few_hits"``.

    Raises
    ------
    ValueError
        For arrays of different lengths, a status that is empty or holds a
        comma, quote or line break, or a non-finite offset whose status is ``"ok"``.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_offsets(Path(d) / "o.csv", [7, 8], [1.25, np.nan], [0.5, np.nan], [40, 0],
    ...                   ["ok", "no_hits"])
    ...     print((Path(d) / "o.csv").read_text(), end="")
    detector_id,offset_ns,sigma_ns,n_hits,status
    7,1.25,0.5,40,ok
    8,,,0,no_hits
    """
    ids = np.asarray(detector_id, dtype=np.int64)
    offset = np.asarray(offset_ns, dtype=np.float64)
    sigma = np.asarray(sigma_ns, dtype=np.float64)
    counts = np.asarray(n_hits, dtype=np.int64)
    status = [str(s) for s in status]
    if not (ids.shape == offset.shape == sigma.shape == counts.shape == (len(status),)):
        raise ValueError("detector_id, offset_ns, sigma_ns, n_hits and status must be 1-D "
                         "and of the same length")
    lines = [",".join(OFFSETS_COLUMNS)]
    for d, o, s, n, st in zip(ids.tolist(), offset.tolist(), sigma.tolist(), counts.tolist(), status):
        if not st or any(ch in st for ch in ',"\r\n'):
            raise ValueError(f"status {st!r} of detector {d} must be a short word without commas")
        if st != "ok":
            lines.append(f"{d},,,{n},{st}")
            continue
        if not math.isfinite(o):
            raise ValueError(f"detector {d} has status 'ok' but offset {o}")
        lines.append(f"{d},{o!r},{s!r},{n},ok" if math.isfinite(s) else f"{d},{o!r},,{n},ok")
    with atomic_output(path) as temp:
        temp.write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_offsets(path, geometry: ArrayGeometry) -> np.ndarray:
    """Read an offsets CSV back as one offset per detector of ``geometry``.

    Parameters
    ----------
    path : str or os.PathLike
        CSV with columns ``detector_id,offset_ns,sigma_ns,n_hits,status``
        (other columns are ignored).
    geometry : ArrayGeometry

    Returns
    -------
    ndarray of float64, shape (len(geometry),)
        Offset (ns) of each detector, in geometry order; NaN for detectors
        absent from the file, whose status is not ``"ok"`` or whose offset
        is empty. Apply it as ``time_ns − offset[detector_index]``.

    Raises
    ------
    InputError
        For a missing, unreadable or empty file, a missing column, an id that
        is not an integer, not in the geometry or repeated, a non-empty
        ``offset_ns`` or ``sigma_ns`` that is not a finite number, an
        ``n_hits`` that is not a non-negative integer, or an empty status.
        Rows are 0-based data rows: row 0 is line 2 of the file.

    Examples
    --------
    >>> import tempfile
    >>> geometry = ArrayGeometry([6, 7, 8], [0.0, 1.0, 2.0], [0.0, 0.0, 0.0])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_offsets(Path(d) / "o.csv", [8, 7], [1.25, 0.0], [0.5, 0.5], [40, 0],
    ...                   ["ok", "no_hits"])
    ...     print(read_offsets(Path(d) / "o.csv", geometry))
    [ nan  nan 1.25]
    """
    path = existing_file(path)
    columns, rows = _read_csv(path, OFFSETS_COLUMNS, ",".join(OFFSETS_COLUMNS))
    index = {int(d): i for i, d in enumerate(geometry.detector_id)}
    offsets = np.full(len(geometry), np.nan)
    ids, row_numbers = [], []
    for row, cells in rows:
        cell = {name: cells[columns[name]] for name in OFFSETS_COLUMNS}
        d = parse_int(cell["detector_id"], file=path, column="detector_id", row=row)
        if d not in index:
            raise InputError(f"detector_id {d} is not in the geometry",
                             file=path, column="detector_id", row=row)
        numbers = {name: parse_finite(cell[name], file=path, column=name, row=row)
                   for name in ("offset_ns", "sigma_ns") if cell[name]}
        if parse_int(cell["n_hits"], file=path, column="n_hits", row=row) < 0:
            raise InputError("is negative", file=path, column="n_hits", row=row)
        if not cell["status"]:
            raise InputError("is empty (expected 'ok' or a short reason)",
                             file=path, column="status", row=row)
        if cell["status"] == "ok" and "offset_ns" in numbers:
            offsets[index[d]] = numbers["offset_ns"]
        ids.append(d)
        row_numbers.append(row)
    first_rows_by_id(ids, row_numbers, file=path)
    return offsets
