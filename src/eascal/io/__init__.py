"""Files of the data contract (CONVENTIONS §5): read them, check them, write them.

When to use what
----------------
- :func:`read_geometry` / :func:`write_geometry`: the detector positions, a
  CSV with header ``detector_id,x,y[,z]``.
- :func:`read_hits`: the shower hits as one :class:`~eascal.hits.Hits`, from
  a Parquet file or a directory of ``*.parquet`` files, a ROOT file (``.root``,
  a flat or jagged tree described by a :class:`RootLayout`; needs
  ``pip install 'eascal[root]'``) or a CSV file (``.csv``, for small files).
- :func:`iter_hits`: the same hits in chunks of whole events, for inputs
  larger than memory; :func:`read_hits` is their concatenation, with the
  same checks. :func:`count_hits` counts hits without reading them where the
  format allows.
- :func:`write_hits` (Parquet), :func:`write_hits_root`, :func:`write_hits_csv`:
  write one :class:`~eascal.hits.Hits`; :func:`open_hits_writer`: write chunk
  by chunk, in the format of the file's suffix (:mod:`eascal.cli.convert` uses it).
- :func:`read_events` / :func:`write_events`: the optional per-event Parquet
  file (``event_id``, ``timestamp_ns`` and free columns such as truth directions).
- :func:`write_offsets` / :func:`read_offsets`: the calibration result, a CSV
  with one row per detector; reading it back gives one offset per geometry index,
  ready for ``time_ns − offset_ns``.
- :func:`write_json`: the machine-readable summary (strict JSON, no NaN).
- :func:`atomic_output` / :func:`atomic_outputs`: write any other output so
  that it appears whole or not at all; every writer here uses them.

Every reader raises :class:`~eascal.errors.InputError` with a one-line message
naming the file and, where there is one, the column and the row. Rows are
always **0-based data rows**: row 0 is the first row of a Parquet file, and in
a CSV the first line after the header (line 2 of the file; blank lines count).
Within a directory of hits files the row is counted in the file named. In a
ROOT file the column is the branch and the row the entry (for a jagged tree,
the message adds which hit of the entry).
"""

from __future__ import annotations

import bisect
import contextlib
import csv
import json
import math
import os
import re
import secrets
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits, first_repeated_run

__all__ = [
    "atomic_output", "atomic_outputs",
    "read_geometry", "write_geometry",
    "read_hits", "write_hits",
    "iter_hits", "HitsStream", "count_hits", "hits_file_format",
    "RootLayout", "root_branches", "write_hits_root", "write_hits_csv",
    "open_hits_writer", "HitsWriter", "DEFAULT_CHUNK_HITS",
    "read_events", "write_events",
    "read_offsets", "write_offsets",
    "write_json",
]

GEOMETRY_COLUMNS = ("detector_id", "x", "y", "z")
OFFSETS_COLUMNS = ("detector_id", "offset_ns", "sigma_ns", "n_hits", "status")

_INT64_MAX = np.iinfo(np.int64).max
_INTEGER = re.compile(r"[+-]?[0-9]+")


# =========================================================== atomic outputs
def _check_writable_target(path: Path) -> None:
    """Raise InputError unless ``path`` can be created in its directory."""
    directory = path.parent
    if not directory.exists():
        reason = f"directory '{directory}' does not exist"
    elif not directory.is_dir():
        reason = f"'{directory}' is not a directory"
    elif path.is_dir():
        reason = "the path is an existing directory"
    else:
        return
    raise InputError(f"cannot write here: {reason}", file=path)


def _reserve_temp(path: Path) -> Path:
    """Create an empty temporary file next to ``path`` and return its name.

    Creating it (rather than only checking permissions) is the one test of
    writability that also holds for root, read-only mounts and full inodes.
    The mode 0o666 lets the umask decide, as for any file the user creates.
    """
    _check_writable_target(path)
    while True:
        temp = path.with_name(f".{path.name}.tmp-{secrets.token_hex(4)}")
        try:
            fd = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as err:
            raise InputError(f"cannot write here: {err.strerror or err}", file=path) from None
        os.close(fd)
        return temp


def _sync(path: Path) -> None:
    """Flush a finished file to disk, so that the rename never publishes a
    file whose data is still only in the page cache when the machine stops."""
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def _remove_quietly(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)


@contextlib.contextmanager
def atomic_output(path):
    """Write one file so that it appears whole or not at all.

    Yields a temporary path in the directory of ``path`` (named
    ``.{name}.tmp-XXXXXXXX``, already created and empty); write the output
    there. On normal exit the temporary file is flushed and renamed onto
    ``path`` (``os.replace``: atomic on POSIX, an old file is replaced). On any
    exception, including ``KeyboardInterrupt`` and ``OSError`` such as a full
    disk, the temporary file is removed, ``path`` is left as it was, and the
    exception propagates.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.

    Yields
    ------
    pathlib.Path
        The temporary file to write into.

    Raises
    ------
    InputError
        Before anything is written, when the directory of ``path`` does not
        exist, is not a directory, or does not accept a new file.

    Examples
    --------
    >>> with atomic_output("offsets.csv") as tmp:          # doctest: +SKIP
    ...     tmp.write_text("detector_id,offset_ns\\n")
    """
    target = Path(path)
    temp = _reserve_temp(target)
    try:
        yield temp
        _sync(temp)
        os.replace(temp, target)
    except BaseException:
        _remove_quietly(temp)
        raise


@contextlib.contextmanager
def atomic_outputs(paths):
    """Write several files all-or-nothing, like :func:`atomic_output`.

    Yields one temporary path per target, in the same order. The targets are
    replaced only if the block finishes; otherwise every temporary file is
    removed and no target is touched. Should a rename itself fail (the block
    having succeeded), the targets already renamed are removed too, so that
    no incomplete set of outputs is left behind.

    Parameters
    ----------
    paths : iterable of str or os.PathLike
        The files to write; they must be distinct.

    Yields
    ------
    list of pathlib.Path

    Raises
    ------
    InputError
        Before anything is written, when one of the targets cannot be created.
    """
    targets = [Path(p) for p in paths]
    if len({os.path.abspath(t) for t in targets}) != len(targets):
        raise ValueError("atomic_outputs needs distinct paths")
    temps: list[Path] = []
    renamed: list[Path] = []
    try:
        for target in targets:
            temps.append(_reserve_temp(target))
        yield list(temps)
        for temp in temps:
            _sync(temp)
        for temp, target in zip(temps, targets):
            os.replace(temp, target)
            renamed.append(target)
    except BaseException:
        for temp in temps:
            _remove_quietly(temp)
        for target in renamed:
            _remove_quietly(target)
        raise


# ==================================================================== CSV
def _existing_file(path) -> Path:
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", file=path)
    if path.is_dir():
        raise InputError("is a directory, expected a file", file=path)
    return path


class _CsvReader:
    """A CSV read one record at a time: its header, then its data rows.

    Use as a context manager::

        with _CsvReader(path, required, expected) as reader:
            reader.columns            # {column: field index}
            for row, cells in reader.rows(): ...

    ``row`` is the 0-based data row and ``cells`` are stripped of surrounding
    blanks. Empty lines are skipped but keep their row number, so that row N is
    always line N + 2 of the file. Every problem is an InputError naming the file.
    """

    def __init__(self, path: Path, required: tuple[str, ...], expected: str):
        self.path = path
        self.expected = expected
        self.required = required

    def __enter__(self) -> "_CsvReader":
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
    as :meth:`_CsvReader.rows` yields them.
    """
    with _CsvReader(path, required, expected) as reader:
        rows = list(reader.rows())
    if not rows:
        raise InputError("no data rows after the header", file=path)
    return reader.columns, rows


def _parse_int(text: str, *, file, column, row) -> int:
    if not _INTEGER.fullmatch(text):
        what = "is empty" if not text else f"'{text}' is not an integer"
        raise InputError(what, file=file, column=column, row=row)
    value = int(text)
    if not -_INT64_MAX - 1 <= value <= _INT64_MAX:
        raise InputError(f"{value} does not fit a 64-bit integer", file=file, column=column, row=row)
    return value


def _parse_finite(text: str, *, file, column, row) -> float:
    try:
        value = float(text)
    except ValueError:
        what = "is empty" if not text else f"'{text}' is not a number"
        raise InputError(what, file=file, column=column, row=row) from None
    if not math.isfinite(value):
        raise InputError(f"'{text}' is not a finite number", file=file, column=column, row=row)
    return value


def _first_rows_by_id(ids, rows, *, file, column="detector_id") -> dict[int, int]:
    """{id: row} of every id, or InputError naming both rows of a repeated id."""
    first: dict[int, int] = {}
    for value, row in zip(ids, rows):
        if value in first:
            raise InputError(f"{column} {value} appears twice (rows {first[value]} and {row})",
                             file=file, column=column, row=row)
        first[value] = row
    return first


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
    """
    path = _existing_file(path)
    columns, rows = _read_csv(path, ("detector_id", "x", "y"), "detector_id,x,y[,z]")
    axes = [name for name in ("x", "y", "z") if name in columns]
    ids, positions, row_numbers = [], {name: [] for name in axes}, []
    for row, cells in rows:
        ids.append(_parse_int(cells[columns["detector_id"]], file=path, column="detector_id", row=row))
        for name in axes:
            positions[name].append(_parse_finite(cells[columns[name]], file=path, column=name, row=row))
        row_numbers.append(row)
    _first_rows_by_id(ids, row_numbers, file=path)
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
        Written atomically (:func:`atomic_output`).
    """
    lines = [",".join(GEOMETRY_COLUMNS)]
    for d, x, y, z in zip(geometry.detector_id.tolist(), geometry.x.tolist(),
                          geometry.y.tolist(), geometry.z.tolist()):
        lines.append(f"{d},{x!r},{y!r},{z!r}")
    with atomic_output(path) as temp:
        temp.write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_offsets(path, detector_id, offset_ns, sigma_ns, n_hits, status) -> None:
    """Write the calibration result, one CSV row per detector.

    Columns are exactly ``detector_id,offset_ns,sigma_ns,n_hits,status``
    (CONVENTIONS §5). Where ``status`` is not ``"ok"`` the offset and sigma
    are left empty; a non-finite sigma is left empty too. Numbers are written
    with ``repr`` (full float64 precision).

    Parameters
    ----------
    path : str or os.PathLike
        Written atomically (:func:`atomic_output`).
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
    """
    path = _existing_file(path)
    columns, rows = _read_csv(path, OFFSETS_COLUMNS, ",".join(OFFSETS_COLUMNS))
    index = {int(d): i for i, d in enumerate(geometry.detector_id)}
    offsets = np.full(len(geometry), np.nan)
    ids, row_numbers = [], []
    for row, cells in rows:
        cell = {name: cells[columns[name]] for name in OFFSETS_COLUMNS}
        d = _parse_int(cell["detector_id"], file=path, column="detector_id", row=row)
        if d not in index:
            raise InputError(f"detector_id {d} is not in the geometry",
                             file=path, column="detector_id", row=row)
        numbers = {name: _parse_finite(cell[name], file=path, column=name, row=row)
                   for name in ("offset_ns", "sigma_ns") if cell[name]}
        if _parse_int(cell["n_hits"], file=path, column="n_hits", row=row) < 0:
            raise InputError("is negative", file=path, column="n_hits", row=row)
        if not cell["status"]:
            raise InputError("is empty (expected 'ok' or a short reason)",
                             file=path, column="status", row=row)
        if cell["status"] == "ok" and "offset_ns" in numbers:
            offsets[index[d]] = numbers["offset_ns"]
        ids.append(d)
        row_numbers.append(row)
    _first_rows_by_id(ids, row_numbers, file=path)
    return offsets


# ================================================================ Parquet
def _first_line(err: BaseException) -> str:
    lines = str(err).strip().splitlines()
    return lines[0] if lines else type(err).__name__


def _open_parquet(path: Path, *, streaming: bool = False) -> pq.ParquetFile:
    """Open a Parquet file; a missing, truncated or corrupt one is an InputError.

    ``streaming`` reads the column chunks through a small buffer instead of
    pre-buffering whole row groups, so that :meth:`~pyarrow.parquet.ParquetFile.iter_batches`
    holds about one batch (pre-buffering, the default, holds whole row groups
    of every column read: ~90 MB for 2**20-row groups of hits).
    """
    try:
        if streaming:
            return pq.ParquetFile(path, pre_buffer=False, buffer_size=_PARQUET_BUFFER_BYTES)
        return pq.ParquetFile(path)
    except (pa.ArrowException, OSError) as err:
        raise InputError(f"not a readable Parquet file: {_first_line(err)}", file=path) from None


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


def _require_integer(field: pa.Field, path: Path) -> None:
    if not pa.types.is_integer(field.type):
        raise InputError(f"is {_type_name(field.type)}, expected an integer type",
                         file=path, column=field.name)


def _check_hits_schema(pf: pq.ParquetFile, path: Path) -> bool:
    """Check the column types of a hits file; return whether it has a charge."""
    fields = _schema_fields(pf, path, ("event_id", "detector_id", "time_ns"))
    _require_integer(fields["event_id"], path)
    _require_integer(fields["detector_id"], path)
    time_type = fields["time_ns"].type
    if time_type == pa.float32():
        # float32 has a 24-bit mantissa: at 1 ms it resolves only 2^-4 ns.
        raise InputError("is float32, but float32 cannot hold ns times "
                         "(0.06 ns steps at 1 ms); write float64", file=path, column="time_ns")
    if time_type != pa.float64():
        raise InputError(f"is {_type_name(time_type)}, expected float64 ns",
                         file=path, column="time_ns")
    if "charge" not in fields:
        return False
    charge_type = fields["charge"].type
    if not (pa.types.is_floating(charge_type) or pa.types.is_integer(charge_type)):
        raise InputError(f"is {_type_name(charge_type)}, expected a float or integer type",
                         file=path, column="charge")
    return True


def _first_null_row(column: pa.ChunkedArray) -> int:
    start = 0
    for chunk in column.chunks:
        if chunk.null_count:
            return start + int(np.flatnonzero(chunk.is_null().to_numpy(zero_copy_only=False))[0])
        start += len(chunk)
    return -1


def _read_column(pf: pq.ParquetFile, path: Path, name: str, dtype=None, *, safe=True) -> np.ndarray:
    """One column as a numpy array, checked for nulls and cast to ``dtype``
    (with ``safe``, a value that does not fit is an InputError naming its row).

    Reading one column at a time keeps at most one column in Arrow memory
    next to the numpy arrays already made. A column of one chunk without
    nulls becomes a zero-copy (read-only) view; several chunks are joined by
    one copy.
    """
    try:
        column = pf.read(columns=[name], use_threads=True).column(0)
    except (pa.ArrowException, OSError) as err:
        raise InputError(f"cannot read the column: {_first_line(err)}", file=path, column=name) from None
    if column.null_count:
        raise InputError("missing value (null)", file=path, column=name, row=_first_null_row(column))
    if dtype is not None and column.type != dtype:
        try:
            column = column.cast(dtype, safe=safe)
        except pa.ArrowInvalid as err:
            # Among the integer types accepted, only uint64 can overflow int64.
            values = column.to_numpy(zero_copy_only=False)
            too_big = np.flatnonzero(values > _INT64_MAX) if values.dtype == np.uint64 else []
            raise InputError(f"does not fit {dtype}: {_first_line(err)}", file=path, column=name,
                             row=int(too_big[0]) if len(too_big) else None) from None
    return column.to_numpy(zero_copy_only=False)


def _hits_directory_files(directory: Path) -> list[Path]:
    # Hidden files are skipped as the shell's glob does: they are not data
    # (editor backups, temporary files of a writer still at work).
    files = sorted((p for p in directory.iterdir()
                    if p.suffix == ".parquet" and not p.name.startswith(".") and p.is_file()),
                   key=lambda p: p.name)
    if not files:
        raise InputError("no *.parquet files in this directory", file=directory)
    return files


def read_events(path) -> dict[str, np.ndarray]:
    """Read the events Parquet file.

    Parameters
    ----------
    path : str or os.PathLike
        Parquet file with ``event_id`` (any integer type, unique) and
        optionally ``timestamp_ns`` (int64 ns, CONVENTIONS §1) and any other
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
    """
    path = _existing_file(path)
    with _open_parquet(path) as pf:
        fields = _schema_fields(pf, path, ("event_id",))
        _require_integer(fields["event_id"], path)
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
                try:
                    columns[name] = pf.read(columns=[name]).column(0).to_numpy(zero_copy_only=False)
                except (pa.ArrowException, OSError) as err:
                    raise InputError(f"cannot read the column: {_first_line(err)}",
                                     file=path, column=name) from None
    event_id = columns["event_id"]
    order = np.argsort(event_id, kind="stable")
    repeat = np.flatnonzero(event_id[order][1:] == event_id[order][:-1])
    if repeat.size:
        k = repeat[np.argmin(order[repeat + 1])]
        first, second = int(order[k]), int(order[k + 1])
        raise InputError(f"event_id {event_id[second]} appears twice (rows {first} and {second})",
                         file=path, column="event_id", row=second)
    return columns


def write_events(path, columns: dict[str, np.ndarray]) -> None:
    """Write the events Parquet file.

    Parameters
    ----------
    path : str or os.PathLike
        Written atomically (:func:`atomic_output`).
    columns : dict of str to array_like
        1-D columns of one length; ``event_id`` (integers, written as int64)
        is required, ``timestamp_ns`` must be int64 ns when present.

    Raises
    ------
    ValueError
        For a missing ``event_id``, columns of different lengths or not 1-D,
        a non-integer ``event_id`` or a ``timestamp_ns`` that is not int64.
    """
    arrays = {name: np.asarray(values) for name, values in columns.items()}
    if "event_id" not in arrays:
        raise ValueError("the events need an 'event_id' column")
    if not np.issubdtype(arrays["event_id"].dtype, np.integer):
        raise ValueError(f"event_id must be integers, not {arrays['event_id'].dtype}")
    arrays["event_id"] = arrays["event_id"].astype(np.int64, copy=False)
    if "timestamp_ns" in arrays and arrays["timestamp_ns"].dtype != np.int64:
        raise ValueError(f"timestamp_ns must be int64 ns (CONVENTIONS §1), "
                         f"not {arrays['timestamp_ns'].dtype}")
    n = arrays["event_id"].shape
    for name, values in arrays.items():
        if values.ndim != 1 or values.shape != n:
            raise ValueError(f"column {name!r} must be 1-D with one entry per event")
    table = pa.table(arrays)
    with atomic_output(path) as temp:
        pq.write_table(table, temp)


# ============================================================ hits files
# Formats, layouts and the streaming reader.
#
# How a read flows: a *source* (one per format) checks the schema of its
# file(s) at once, then yields raw batches of rows (``_RawBatch``: nulls and
# types checked, ids as int64). ``_checked_segment`` maps detector ids to
# geometry indices and checks the times and charges of a batch. A
# ``_Chunker`` gathers the segments of one file, cuts them at event
# boundaries into pieces, checks the event structure of each piece
# (contiguous events, one hit per detector and event, event ids unique across
# chunks and files) and packs pieces into ``Hits`` chunks of at most
# ``chunk_hits`` hits. ``read_hits`` is the concatenation of those chunks.

#: Hits of one chunk of :func:`iter_hits` by default (~110 MB with a charge).
DEFAULT_CHUNK_HITS = 4_000_000
#: Rows read from a file at a time (fewer when the chunk is smaller).
_BATCH_ROWS = 1 << 18
#: Rows of a CSV parsed at a time: Python strings take ~100 bytes a cell.
_CSV_BATCH_ROWS = 1 << 16
#: Read buffer of a streamed Parquet file.
_PARQUET_BUFFER_BYTES = 1 << 20
#: Chunk size :func:`read_hits` streams with: its extra memory over the result.
_READ_CHUNK_HITS = 1 << 20
#: Hits per ROOT basket written (one ``extend`` call).
_ROOT_BASKET_HITS = 1 << 20
#: Bytes one hit takes in a jagged ROOT tree, to size the read steps.
_ROOT_JAGGED_BYTES_PER_HIT = 24
#: The fields of a hit and what a file may hold for each.
HIT_FIELDS = ("event_id", "detector_id", "time_ns", "charge")
HITS_CSV_HEADER = "event_id,detector_id,time_ns[,charge]"
ROOT_INSTALL = "pip install 'eascal[root]'"


@dataclass(frozen=True)
class RootLayout:
    """Where the hits are in a ROOT file: the tree, its layout, its branches.

    Parameters
    ----------
    tree : str
        Name of the TTree (``dir/name`` for a tree in a sub-directory).
    kind : {"flat", "jagged"}
        ``"flat"``: one entry per hit, every branch a scalar, the entries of
        an event contiguous (as the rows of a Parquet file). ``"jagged"``: one
        entry per event, ``event_id`` a scalar and the other branches
        variable-length arrays of one value per hit, of equal length within an
        entry (entries without hits are skipped).
    event_id, detector_id, time_ns : str
        Branch names of the three fields of a hit. Types as in Parquet:
        integers of any width for the ids, float64 (``double``) for the
        time; float32 is rejected.
    charge : str or None
        Branch of the charge (any integer or float type). None: the branch
        ``charge`` when the tree has one, as for a Parquet column; pass
        ``use_charge=False`` to the readers to leave it out. When writing,
        None writes the charge (if the hits have one) as ``charge``.

    Raises
    ------
    InputError
        For an unknown kind, an empty or non-string name, or two fields
        given the same branch.
    """

    tree: str = "hits"
    kind: str = "flat"
    event_id: str = "event_id"
    detector_id: str = "detector_id"
    time_ns: str = "time_ns"
    charge: str | None = None

    def __post_init__(self):
        if self.kind not in ("flat", "jagged"):
            raise InputError(f"ROOT layout kind '{self.kind}' is neither 'flat' nor 'jagged'")
        names = {"tree": self.tree, **self.branches()}
        for field, name in names.items():
            if not isinstance(name, str) or not name.strip():
                raise InputError(f"the ROOT layout's {field} must be a non-empty name, "
                                 f"not {name!r}")
        branches = [v for k, v in names.items() if k != "tree"]
        for name in branches:
            if branches.count(name) > 1:
                raise InputError(f"the ROOT layout gives branch '{name}' to two fields")

    def branches(self, *, charge: str | None = None) -> dict[str, str]:
        """{field: branch name} of the fields that have a branch; ``charge``
        is the charge branch to use when the layout names none (ignored if
        another field has that branch)."""
        names = {"event_id": self.event_id, "detector_id": self.detector_id,
                 "time_ns": self.time_ns}
        if self.charge is not None:
            names["charge"] = self.charge
        elif charge is not None and charge not in names.values():
            names["charge"] = charge
        return names


def hits_file_format(path) -> str:
    """The format of a hits path: ``"parquet"``, ``"root"`` or ``"csv"``.

    A directory, a ``.parquet`` file and any other suffix are Parquet (as
    :func:`read_hits` has always read them); ``.root`` is ROOT and ``.csv`` is
    CSV, in any letter case.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".root" and not path.is_dir():
        return "root"
    if suffix == ".csv" and not path.is_dir():
        return "csv"
    return "parquet"


def _import_root():
    """uproot and awkward, or an InputError naming the install command."""
    try:
        import awkward
        import uproot
    except ImportError as err:
        missing = getattr(err, "name", None) or "uproot"
        raise InputError(f"ROOT files need uproot and awkward ({missing} is not installed): "
                         f"{ROOT_INSTALL}") from None
    return uproot, awkward


# ---------------------------------------------------------- raw batches
@dataclass(eq=False)
class _RawBatch:
    """Rows of one file as read, nulls and types checked.

    ``rows`` is None when the rows are ``first_row, first_row + 1, …``
    (Parquet, flat ROOT); else the file row of every hit (CSV with blank
    lines; jagged ROOT, where the row is the entry of the event).
    """

    event_id: np.ndarray      # int64, per hit
    detector_id: np.ndarray   # int64, per hit
    time_ns: np.ndarray       # float64, per hit
    charge: np.ndarray | None  # float64, per hit
    first_row: int
    rows: np.ndarray | None = None


@dataclass(eq=False)
class _Segment:
    """A checked batch: detector indices instead of ids."""

    event_id: np.ndarray
    detector_index: np.ndarray
    time_ns: np.ndarray
    charge: np.ndarray | None
    first_row: int
    rows: np.ndarray | None

    @property
    def n(self) -> int:
        return int(self.event_id.size)

    def slice(self, a: int, b: int) -> "_Segment":
        return _Segment(self.event_id[a:b], self.detector_index[a:b], self.time_ns[a:b],
                        None if self.charge is None else self.charge[a:b],
                        self.first_row + a, None if self.rows is None else self.rows[a:b])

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


def _also(*notes: str) -> str:
    """`` (a, b)`` of the notes that are not empty, or ""."""
    notes = [n for n in notes if n]
    return f" ({', '.join(notes)})" if notes else ""


class _DetectorLookup:
    """Detector ids → geometry indices, sorted once for the whole stream."""

    def __init__(self, geometry: ArrayGeometry):
        self.order = np.argsort(geometry.detector_id, kind="stable")
        self.sorted_ids = geometry.detector_id[self.order]

    def index(self, ids: np.ndarray) -> tuple[np.ndarray, int]:
        """(indices as int32, position of the first unknown id or -1)."""
        pos = np.searchsorted(self.sorted_ids, ids)
        np.minimum(pos, self.sorted_ids.size - 1, out=pos)
        unknown = np.flatnonzero(self.sorted_ids[pos] != ids)
        if unknown.size:
            return None, int(unknown[0])
        return self.order[pos].astype(np.int32), -1


def _checked_segment(path: Path, raw: _RawBatch, lookup: _DetectorLookup,
                     names: dict[str, str], jagged: bool) -> _Segment:
    """Map the detector ids of a batch and check its times and charges."""
    segment = _Segment(raw.event_id, None, raw.time_ns, raw.charge, raw.first_row, raw.rows)
    index, bad = lookup.index(raw.detector_id)
    if bad >= 0:
        row, hit = segment.where(bad, jagged)
        raise InputError(f"detector_id {raw.detector_id[bad]} is not in the geometry"
                         f"{_also(hit)}", file=path, column=names["detector_id"], row=row)
    segment.detector_index = index
    columns = [("time_ns", "time", raw.time_ns)]
    if raw.charge is not None:
        columns.append(("charge", "charge", raw.charge))
    for field, label, values in columns:
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            i = int(bad[0])
            row, hit = segment.where(i, jagged)
            context = _also(f"event_id {raw.event_id[i]}", hit) if field == "time_ns" else _also(hit)
            raise InputError(f"{label} is {values[i]}{context}", file=path, column=names[field],
                             row=row)
    return segment


# ----------------------------------------------------- event-id registry
class _EventIdSet:
    """Event ids already seen, to check uniqueness across chunks.

    At most 8 bytes per id: runs of consecutive ids (the usual numbering)
    are kept as ranges and cost nothing; other ids are kept in a few sorted
    arrays, merged as a binary counter so that there are O(log n) of them.
    The check is free while the ids keep increasing (each chunk starts above
    the largest id seen).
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

    def absorb(self, other: "_EventIdSet") -> None:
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


# -------------------------------------------------------------- chunker
class _Pending:
    """Checked segments of one file not yet cut into pieces, with the
    positions where a new event (a run of equal event ids) starts."""

    def __init__(self):
        self.segments: list[_Segment] = []
        self.n = 0
        self._boundaries: list[np.ndarray] = []
        self._last_id = None

    def append(self, segment: _Segment) -> None:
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

    def take(self, cut: int) -> tuple[list[tuple[int, _Segment]], np.ndarray]:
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

    def __init__(self, source, n_detectors: int, chunk_hits: int):
        self.source = source
        self.names = source.names
        self.jagged = source.jagged
        self.n_detectors = n_detectors
        self.chunk_hits = chunk_hits
        self.buffer: list[Hits] = []
        self.buffered = 0
        self.emitted = 0
        self.past = _EventIdSet()      # ids of the files finished
        self.current = _EventIdSet()   # ids of the file being read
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
        return _concatenate_hits(parts)

    # ----------------------------------------------------------- checks
    def _where(self, segments, i: int) -> tuple[int, str]:
        offsets = [offset for offset, _ in segments]
        j = bisect.bisect_right(offsets, i) - 1
        offset, segment = segments[j]
        return segment.where(i - offset, self.jagged)

    def _add_piece(self, segments: list[tuple[int, _Segment]], starts: np.ndarray) -> None:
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
        dup = first_duplicate_hit(offsets, detector_index, self.n_detectors)
        if dup >= 0:
            eid = int(run_ids[np.searchsorted(starts, dup, side="right") - 1])
            row, hit = self._where(segments, int(dup))
            raise InputError(f"detector hit twice in event_id {eid}"
                             f"{_also('duplicate (event_id, detector_id)', hit)}",
                             file=path, column=self.names["detector_id"], row=row)

        self.current.add(run_ids)
        charge = (None if parts[0].charge is None
                  else np.concatenate([s.charge for s in parts]))
        hits = Hits(offsets, detector_index, np.concatenate([s.time_ns for s in parts]),
                    run_ids, charge)
        self.buffer.append(hits)
        self.buffered += hits.n_hits
        self.first_piece = False
        self.last_id_in_file = int(run_ids[-1])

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


def _concatenate_hits(parts: list[Hits]) -> Hits:
    """One ``Hits`` from consecutive ones (their events are all distinct)."""
    starts = np.cumsum([0] + [p.n_hits for p in parts[:-1]])
    offsets = np.concatenate([p.event_offsets[:-1] + s for p, s in zip(parts, starts)]
                             + [np.array([sum(p.n_hits for p in parts)], dtype=np.int64)])
    charge = None if parts[0].charge is None else np.concatenate([p.charge for p in parts])
    return Hits(offsets.astype(np.int64), np.concatenate([p.detector_index for p in parts]),
                np.concatenate([p.time_ns for p in parts]),
                np.concatenate([p.event_id for p in parts]), charge)


# ------------------------------------------------------------ sources
def _int64_values(values: np.ndarray, *, file, column, first_row: int, rows=None) -> np.ndarray:
    """Integers of any width as int64; a uint64 beyond int64 names its row."""
    if values.dtype == np.uint64:
        too_big = np.flatnonzero(values > _INT64_MAX)
        if too_big.size:
            i = int(too_big[0])
            row = first_row + i if rows is None else int(rows[i])
            raise InputError(f"{values[i]} does not fit int64", file=file, column=column, row=row)
    return values.astype(np.int64, copy=False)


class _ParquetSource:
    """A hits Parquet file, or a directory of them read in name order."""

    jagged = False
    names = {name: name for name in HIT_FIELDS}

    def __init__(self, path: Path):
        self.path = path
        self.files = _hits_directory_files(path) if path.is_dir() else [path]
        # Check every schema (footers only) before reading any data, so that
        # a bad last file fails in a second rather than after the others.
        self.has_charge, self.n_rows = [], []
        for file in self.files:
            with _open_parquet(file) as pf:
                self.has_charge.append(_check_hits_schema(pf, file))
                self.n_rows.append(pf.metadata.num_rows)

    def with_charge(self, use_charge: bool) -> bool:
        with_charge = use_charge and any(self.has_charge)
        if with_charge and not all(self.has_charge):
            lacking = self.files[self.has_charge.index(False)]
            having = self.files[self.has_charge.index(True)]
            raise InputError(f"missing column, which {having.name} has: the files of a directory "
                             "must share their columns (or read with use_charge=False)",
                             file=lacking, column="charge")
        return with_charge

    def count(self) -> int:
        return int(sum(self.n_rows))

    @staticmethod
    def _record_batches(pf, file: Path, columns: list[str], batch_rows: int):
        batches = pf.iter_batches(batch_size=batch_rows, columns=columns, use_threads=True)
        while True:
            try:
                batch = next(batches)
            except StopIteration:
                return
            except (pa.ArrowException, OSError) as err:
                raise InputError(f"not a readable Parquet file: {_first_line(err)}",
                                 file=file) from None
            yield batch

    def batches(self, file: Path, with_charge: bool, batch_rows: int):
        names = ["detector_id", "event_id", "time_ns"] + (["charge"] if with_charge else [])
        with _open_parquet(file, streaming=True) as pf:
            start = 0
            for batch in self._record_batches(pf, file, names, batch_rows):
                values = {}
                for name in names:  # in this order, as read_hits has always checked them
                    array = batch.column(name)
                    if array.null_count:
                        row = start + int(np.flatnonzero(
                            array.is_null().to_numpy(zero_copy_only=False))[0])
                        raise InputError("missing value (null)", file=file, column=name, row=row)
                    if name == "charge" and array.type != pa.float64():
                        # An integer charge beyond 2^53 may round, which is harmless.
                        array = array.cast(pa.float64(), safe=False)
                    values[name] = array.to_numpy(zero_copy_only=False)
                    if name in ("event_id", "detector_id"):
                        values[name] = _int64_values(values[name], file=file, column=name,
                                                     first_row=start)
                yield _RawBatch(values["event_id"], values["detector_id"], values["time_ns"],
                                values.get("charge"), start)
                start += batch.num_rows

    def locate(self, event_id: int) -> tuple[Path, int]:
        """File and row where ``event_id`` first appears (for an error message)."""
        for file in self.files:
            with _open_parquet(file, streaming=True) as pf:
                start = 0
                for batch in self._record_batches(pf, file, ["event_id"], _BATCH_ROWS):
                    ids = batch.column(0).to_numpy(zero_copy_only=False)
                    found = np.flatnonzero(ids == event_id)
                    if found.size:
                        return file, start + int(found[0])
                    start += batch.num_rows
        raise AssertionError(f"event_id {event_id} was seen but is in no file")  # pragma: no cover


class _CsvSource:
    """A hits CSV: header ``event_id,detector_id,time_ns[,charge]``."""

    jagged = False
    names = {name: name for name in HIT_FIELDS}

    def __init__(self, path: Path):
        self.path = path
        self.files = [path]
        with _CsvReader(path, HIT_FIELDS[:3], HITS_CSV_HEADER) as reader:
            self.columns = reader.columns
        self.has_charge = "charge" in self.columns

    def with_charge(self, use_charge: bool) -> bool:
        return use_charge and self.has_charge

    def count(self) -> None:
        return None  # only by reading it: CSV files are small, read_hits concatenates

    def batches(self, file: Path, with_charge: bool, batch_rows: int):
        names = ["event_id", "detector_id", "time_ns"] + (["charge"] if with_charge else [])
        batch_rows = min(batch_rows, _CSV_BATCH_ROWS)
        with _CsvReader(file, HIT_FIELDS[:3], HITS_CSV_HEADER) as reader:
            columns = reader.columns
            rows, cells, any_rows = [], [], False
            for row, record in reader.rows():
                rows.append(row)
                cells.append(record)
                if len(rows) == batch_rows:
                    yield self._parse(file, names, columns, rows, cells)
                    rows, cells, any_rows = [], [], True
            if rows:
                yield self._parse(file, names, columns, rows, cells)
            elif not any_rows:
                raise InputError("no data rows after the header", file=file)

    @staticmethod
    def _parse(file, names, columns, rows, cells) -> _RawBatch:
        values = {}
        for name in names:
            texts = [record[columns[name]] for record in cells]
            if name in ("event_id", "detector_id"):
                values[name] = _csv_integers(texts, rows, file=file, column=name)
            else:
                values[name] = _csv_floats(texts, rows, file=file, column=name)
        contiguous = rows[-1] - rows[0] + 1 == len(rows)
        return _RawBatch(values["event_id"], values["detector_id"], values["time_ns"],
                         values.get("charge"), rows[0],
                         None if contiguous else np.array(rows, dtype=np.int64))


def _csv_integers(texts, rows, *, file, column) -> np.ndarray:
    if all(map(_INTEGER.fullmatch, texts)):
        try:
            return np.array([int(t) for t in texts], dtype=np.int64)
        except OverflowError:
            pass
    for text, row in zip(texts, rows):
        _parse_int(text, file=file, column=column, row=row)
    raise AssertionError("unreachable: a cell failed as a batch but not alone")  # pragma: no cover


def _csv_floats(texts, rows, *, file, column) -> np.ndarray:
    # Non-finite values parse here; the checks common to every format name them.
    try:
        return np.array([float(t) for t in texts], dtype=np.float64)
    except ValueError:
        pass
    for text, row in zip(texts, rows):
        try:
            float(text)
        except ValueError:
            what = "is empty" if not text else f"'{text}' is not a number"
            raise InputError(what, file=file, column=column, row=row) from None
    raise AssertionError("unreachable: a cell failed as a batch but not alone")  # pragma: no cover


def _root_error(path: Path, err: BaseException) -> InputError:
    return InputError(f"not a readable ROOT file: {type(err).__name__}: {_first_line(err)}",
                      file=path)


def _guarded_root(iterator, path: Path):
    """Items of an uproot iterator; what uproot raises on bad bytes (its own
    errors, OSError, zlib.error, ValueError, …) becomes an InputError. Only
    uproot's own calls are guarded, never the code that uses the items."""
    while True:
        try:
            item = next(iterator)
        except StopIteration:
            return
        except (MemoryError, InputError):
            raise
        except Exception as err:  # noqa: BLE001 - any decoding failure means a corrupt file
            raise _root_error(path, err) from None
        yield item


@contextlib.contextmanager
def _open_root_tree(path: Path, tree_name: str):
    """The file's TTree ``tree_name``; the file is closed on exit."""
    uproot, _ = _import_root()
    try:
        file = uproot.open(path, array_cache=None)
    except Exception as err:  # noqa: BLE001 - see _guarded_root
        if isinstance(err, MemoryError):
            raise
        raise _root_error(path, err) from None
    with file:
        try:
            trees = file.keys(filter_classname="TTree", cycle=False)
            found = file.get(tree_name)
        except KeyError:
            found = None
        except Exception as err:  # noqa: BLE001 - see _guarded_root
            if isinstance(err, MemoryError):
                raise
            raise _root_error(path, err) from None
        if found is None:
            there = ", ".join(trees) if trees else "none"
            raise InputError(f"no tree '{tree_name}' in the file (its trees: {there})", file=path)
        if not isinstance(found, uproot.TTree):
            raise InputError(f"'{tree_name}' is a {found.classname}, not a TTree", file=path)
        yield found


def root_branches(path, tree: str = "hits") -> list[str]:
    """Names of the branches of a TTree, to see which layout a file has.

    Raises
    ------
    InputError
        For a missing file, a file that is not ROOT, a missing tree, or
        uproot not installed.
    """
    path = _existing_file(path)
    with _open_root_tree(path, tree) as t:
        return list(t.keys())


def _root_dtype(branch, path: Path, kind: str, *, per_hit_array: bool) -> np.dtype:
    """The stored numpy type of a branch, checking that it has the shape the
    layout needs: one value per entry, or a variable-length array per entry."""
    uproot, _ = _import_root()
    interpretation = branch.interpretation
    jagged = isinstance(interpretation, uproot.interpretation.jagged.AsJagged)
    inner = interpretation.content if jagged else interpretation
    if not isinstance(inner, uproot.interpretation.numerical.AsDtype) or inner.from_dtype.shape:
        raise InputError(f"has type {branch.typename}, expected plain numbers "
                         f"({'an array of one per hit' if per_hit_array else 'one per entry'})",
                         file=path, column=branch.name)
    if jagged and not per_hit_array:
        need = ("a flat tree has one value per entry (is the tree jagged?)" if kind == "flat"
                else "a jagged tree has one event_id per entry")
        raise InputError(f"is a variable-length array ({branch.typename}), but {need}",
                         file=path, column=branch.name)
    if per_hit_array and not jagged:
        raise InputError(f"holds one value per entry ({branch.typename}), but a jagged tree "
                         "has an array of one value per hit (is the tree flat?)",
                         file=path, column=branch.name)
    return np.dtype(inner.from_dtype).newbyteorder("=")


def _check_root_types(dtypes: dict[str, np.dtype], names: dict[str, str], path: Path) -> None:
    """The types the data contract asks for, as in Parquet."""
    for field in ("event_id", "detector_id"):
        if dtypes[field].kind not in "iu":
            raise InputError(f"is {dtypes[field].name}, expected an integer type",
                             file=path, column=names[field])
    time = dtypes["time_ns"]
    if time == np.float32:
        raise InputError("is float32, but float32 cannot hold ns times "
                         "(0.06 ns steps at 1 ms); write float64", file=path,
                         column=names["time_ns"])
    if time != np.float64:
        raise InputError(f"is {time.name}, expected float64 ns", file=path,
                         column=names["time_ns"])
    if "charge" in dtypes and dtypes["charge"].kind not in "iuf":
        raise InputError(f"is {dtypes['charge'].name}, expected a float or integer type",
                         file=path, column=names["charge"])


class _RootSource:
    """The hits of one TTree of a ROOT file, flat or jagged (:class:`RootLayout`)."""

    def __init__(self, path: Path, layout: RootLayout | None):
        self.path = path
        self.files = [path]
        self.layout = layout = RootLayout() if layout is None else layout
        self.jagged = layout.kind == "jagged"
        with _open_root_tree(path, layout.tree) as tree:
            present = tree.keys()
            default_charge = "charge" if "charge" in present else None
            self.names = layout.branches(charge=default_charge)
            self.has_charge = "charge" in self.names
            dtypes = {}
            for field, name in self.names.items():
                if name not in present:
                    raise InputError(f"missing branch in tree '{layout.tree}' (its branches: "
                                     f"{', '.join(present) or 'none'})", file=path, column=name)
                dtypes[field] = _root_dtype(tree[name], path, layout.kind,
                                            per_hit_array=self.jagged and field != "event_id")
            _check_root_types(dtypes, self.names, path)
            if tree.num_entries == 0:
                raise InputError(f"no entries (tree '{layout.tree}' is empty)", file=path)
            self.num_entries = int(tree.num_entries)

    def with_charge(self, use_charge: bool) -> bool:
        return use_charge and self.has_charge

    def count(self) -> int:
        if not self.jagged:
            return self.num_entries
        _, ak = _import_root()
        with _open_root_tree(self.path, self.layout.tree) as tree:
            branch = tree[self.names["time_ns"]]
            counter = branch.count_branch
            total = 0
            what = counter if counter is not None else branch
            wanted = {id(what)}
            for arrays in _guarded_root(tree.iterate(filter_branch=lambda b: id(b) in wanted,
                                                     step_size=_BATCH_ROWS, library="ak"),
                                        self.path):
                values = arrays[what.name]
                total += int(np.sum(ak.to_numpy(values)) if counter is not None
                             else np.sum(ak.to_numpy(ak.num(values))))
            return total

    def batches(self, file: Path, with_charge: bool, batch_rows: int):
        fields = ["event_id", "detector_id", "time_ns"] + (["charge"] if with_charge else [])
        names = {field: self.names[field] for field in fields}
        with _open_root_tree(file, self.layout.tree) as tree:
            wanted = {id(tree[name]) for name in names.values()}
            only = lambda b: id(b) in wanted  # noqa: E731 - the exact branches, by identity
            if self.jagged:
                step = max(1, tree.num_entries_for(batch_rows * _ROOT_JAGGED_BYTES_PER_HIT,
                                                   filter_branch=only))
                steps = tree.iterate(filter_branch=only, step_size=step, library="ak",
                                     report=True)
                yield from self._jagged_batches(file, names, _guarded_root(steps, file))
            else:
                steps = tree.iterate(filter_branch=only, step_size=batch_rows, library="np",
                                     report=True)
                for arrays, report in _guarded_root(steps, file):
                    start = int(report.tree_entry_start)
                    yield _RawBatch(
                        _int64_values(arrays[names["event_id"]], file=file,
                                      column=names["event_id"], first_row=start),
                        _int64_values(arrays[names["detector_id"]], file=file,
                                      column=names["detector_id"], first_row=start),
                        arrays[names["time_ns"]],
                        (arrays[names["charge"]].astype(np.float64, copy=False)
                         if with_charge else None),
                        start)

    def _jagged_batches(self, file: Path, names: dict[str, str], steps):
        _, ak = _import_root()
        last_id, last_entry = None, None
        for arrays, report in steps:
            start = int(report.tree_entry_start)
            counts = ak.to_numpy(ak.num(arrays[names["time_ns"]])).astype(np.int64)
            for field in ("detector_id", "charge"):
                if field not in names:
                    continue
                other = ak.to_numpy(ak.num(arrays[names[field]]))
                bad = np.flatnonzero(other != counts)
                if bad.size:
                    i = int(bad[0])
                    raise InputError(f"has {other[i]} values where '{names['time_ns']}' has "
                                     f"{counts[i]}: the arrays of one entry must have one value "
                                     "per hit", file=file, column=names[field], row=start + i)
            entries = np.flatnonzero(counts > 0)  # an entry without hits holds no event
            event_id = _int64_values(ak.to_numpy(arrays[names["event_id"]]), file=file,
                                     column=names["event_id"], first_row=start)[entries]
            if entries.size == 0:
                continue
            # Two entries of one event next to each other would read as one event.
            same = np.flatnonzero(event_id[1:] == event_id[:-1])
            if last_id is not None and event_id[0] == last_id:
                i, earlier = 0, last_entry
            elif same.size:
                i, earlier = int(same[0]) + 1, start + int(entries[same[0]])
            else:
                i = -1
            if i >= 0:
                raise InputError(f"event_id {event_id[i]} is also in entry {earlier}: a jagged "
                                 "tree holds one entry per event", file=file,
                                 column=names["event_id"], row=start + int(entries[i]))
            last_id, last_entry = event_id[-1], start + int(entries[-1])
            hits = counts[entries]
            rows = np.repeat(start + entries, hits)  # the entry of every hit
            values = {field: ak.to_numpy(ak.flatten(arrays[names[field]]))
                      for field in names if field != "event_id"}
            yield _RawBatch(
                np.repeat(event_id, hits),
                _int64_values(values["detector_id"], file=file, column=names["detector_id"],
                              first_row=start, rows=rows),
                values["time_ns"].astype(np.float64, copy=False),
                values["charge"].astype(np.float64, copy=False) if "charge" in values else None,
                start, rows)

    def locate(self, event_id: int):  # pragma: no cover - one file: repeats are in-file
        raise AssertionError("a ROOT source is one file")


def _hits_source(path, layout: RootLayout | None):
    """The source of a hits path; its schema is checked now."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such file or directory", file=path)
    fmt = hits_file_format(path)
    if layout is not None and fmt != "root":
        raise InputError("a ROOT layout was given but this is not a .root file", file=path)
    if fmt == "root":
        return _RootSource(path, layout)
    if fmt == "csv":
        return _CsvSource(path)
    return _ParquetSource(path)


# ----------------------------------------------------------- reading
def _stream_hits(source, geometry: ArrayGeometry, chunk_hits: int, with_charge: bool):
    lookup = _DetectorLookup(geometry)
    chunker = _Chunker(source, len(geometry), chunk_hits)
    batch_rows = max(1, min(chunk_hits, _BATCH_ROWS))
    for file in source.files:
        raws = source.batches(file, with_charge, batch_rows)
        try:
            segments = (_checked_segment(file, raw, lookup, source.names, source.jagged)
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
    """

    def __init__(self, source, geometry: ArrayGeometry, chunk_hits: int, use_charge: bool):
        self._source = source
        self.path = source.path
        self.format = hits_file_format(source.path)
        self.has_charge = source.with_charge(use_charge)
        self.columns = {k: v for k, v in source.names.items()
                        if k != "charge" or self.has_charge}
        self._chunks = _stream_hits(source, geometry, chunk_hits, self.has_charge)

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
              use_charge: bool = True, layout: RootLayout | None = None) -> HitsStream:
    """Read shower hits chunk by chunk, each chunk whole events.

    The format follows the path (:func:`hits_file_format`): a Parquet file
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
    per event (nothing while the ids are consecutive numbers).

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
    """
    if chunk_hits < 1:
        raise ValueError("chunk_hits must be at least 1")
    return HitsStream(_hits_source(path, layout), geometry, int(chunk_hits), use_charge)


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
    """
    source = _hits_source(path, layout)
    if isinstance(source, _CsvSource):
        with _CsvReader(source.path, HIT_FIELDS[:3], HITS_CSV_HEADER) as reader:
            return sum(1 for _ in reader.rows())
    return source.count()


def read_hits(path, geometry: ArrayGeometry, *, use_charge: bool = True,
              layout: RootLayout | None = None) -> Hits:
    """Read shower hits from a Parquet, ROOT or CSV file, or a directory of Parquet files.

    Columns (CONVENTIONS §5): ``event_id`` (any integer type), ``detector_id``
    (any integer type, ids of ``geometry``), ``time_ns`` (float64 only) and
    optionally ``charge`` (any float or integer type); others are ignored.
    The rows of one event must be contiguous. A directory is read as the
    concatenation of its ``*.parquet`` files in the order of their names
    (plain string order: zero-pad numbers, ``part-02`` before ``part-10``;
    hidden files are skipped); an event must lie in one file. A ``.root``
    file holds the same fields as branches of a tree (:class:`RootLayout`:
    flat, one entry per hit; or jagged, one entry per event); a ``.csv``
    file has the header ``event_id,detector_id,time_ns[,charge]``.

    This is the concatenation of the chunks of :func:`iter_hits`: the same
    checks, and a memory peak of the result plus about one chunk of 2**20
    hits (the hit columns are allocated once, from :func:`count_hits`).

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

    Returns
    -------
    Hits
        ``charge`` is None when not read or absent; ``timestamp_ns`` is None
        (event times live in the events file, :func:`read_events`).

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
    """
    stream = iter_hits(path, geometry, chunk_hits=_READ_CHUNK_HITS, use_charge=use_charge,
                       layout=layout)
    with stream:
        source = stream._source
        # CSV files are small and counting them costs a read: gather the chunks.
        total = None if isinstance(source, _CsvSource) else source.count()
        first = next(stream)
        if total is None or first.n_hits == total:
            rest = list(stream)
            return first if not rest else _concatenate_hits([first] + rest)
        # Fill columns allocated once: the peak is the result plus one chunk.
        detector_index = np.empty(total, dtype=np.int32)
        time_ns = np.empty(total, dtype=np.float64)
        charge = np.empty(total, dtype=np.float64) if stream.has_charge else None
        event_ids, starts, filled = [], [], 0
        chunk = first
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
            filled = stop
            chunk = None  # let it go before the next one is built
            chunk = next(stream, None)
    if filled != total:
        raise InputError("the file changed while being read", file=stream.path)
    offsets = np.concatenate(starts + [np.array([total], dtype=np.int64)])
    return Hits(offsets, detector_index, time_ns, np.concatenate(event_ids), charge)


# ----------------------------------------------------------- writing
def _detector_ids_for_files(geometry: ArrayGeometry) -> np.ndarray:
    """The geometry's ids as int32 when they all fit, else int64."""
    ids = geometry.detector_id
    int32 = np.iinfo(np.int32)
    if int32.min <= ids.min() and ids.max() <= int32.max:
        return ids.astype(np.int32)
    return ids


def _event_of_rows(hits: Hits, start: int, stop: int) -> np.ndarray:
    """Event id of the hits ``start:stop``."""
    # The event of a row is the last one starting at or before it
    # (side="right" steps over events without hits).
    event = np.searchsorted(hits.event_offsets, np.arange(start, stop), side="right") - 1
    return hits.event_id[event].astype(np.int64, copy=False)


class HitsWriter:
    """Writes :class:`~eascal.hits.Hits` chunk by chunk into one hits file.

    Made by :func:`open_hits_writer`; call :meth:`write` once per chunk. The
    first chunk fixes whether the file has a charge: every chunk must agree.

    Attributes
    ----------
    n_events, n_hits : int
        What was written so far.
    """

    format = ""

    def __init__(self, temp: Path, geometry: ArrayGeometry):
        self._temp = temp
        self._n_detectors = len(geometry)
        self._ids = _detector_ids_for_files(geometry)
        self.with_charge: bool | None = None
        self.n_events = 0
        self.n_hits = 0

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


class _ParquetHitsWriter(HitsWriter):
    format = "parquet"

    def __init__(self, temp, geometry, *, row_group_size: int):
        super().__init__(temp, geometry)
        self._row_group_size = row_group_size
        self._writer = None

    def _start(self) -> None:
        id_type = pa.int32() if self._ids.dtype == np.int32 else pa.int64()
        fields = [pa.field("event_id", pa.int64(), nullable=False),
                  pa.field("detector_id", id_type, nullable=False),
                  pa.field("time_ns", pa.float64(), nullable=False)]
        if self.with_charge:
            fields.append(pa.field("charge", pa.float64(), nullable=False))
        self._schema = pa.schema(fields)
        self._writer = pq.ParquetWriter(self._temp, self._schema)

    def _write(self, hits: Hits) -> None:
        for start in range(0, hits.n_hits, self._row_group_size):
            stop = min(start + self._row_group_size, hits.n_hits)
            columns = [_event_of_rows(hits, start, stop),
                       self._ids[hits.detector_index[start:stop]],
                       hits.time_ns[start:stop]]
            if self.with_charge:
                columns.append(hits.charge[start:stop])
            self._writer.write_table(pa.Table.from_arrays(columns, schema=self._schema),
                                     row_group_size=self._row_group_size)

    def _close(self) -> None:
        if self._writer is not None:
            self._writer.close()


class _CsvHitsWriter(HitsWriter):
    format = "csv"

    def __init__(self, temp, geometry):
        super().__init__(temp, geometry)
        self._file = open(temp, "w", encoding="utf-8", newline="")

    def _start(self) -> None:
        self._file.write("event_id,detector_id,time_ns" + (",charge" if self.with_charge else "")
                         + "\n")

    def _write(self, hits: Hits) -> None:
        # repr: the shortest text that reads back to the same float64.
        for start in range(0, hits.n_hits, _BATCH_ROWS):
            stop = min(start + _BATCH_ROWS, hits.n_hits)
            columns = [_event_of_rows(hits, start, stop).tolist(),
                       self._ids[hits.detector_index[start:stop]].tolist(),
                       [repr(t) for t in hits.time_ns[start:stop].tolist()]]
            if self.with_charge:
                columns.append([repr(q) for q in hits.charge[start:stop].tolist()])
            self._file.write("".join(",".join(map(str, cells)) + "\n" for cells in zip(*columns)))

    def _close(self) -> None:
        self._file.close()


def _counter_name(names) -> str:
    """Name of the counter branch of a jagged tree, distinct from ``names``."""
    name = "n_hits"
    while name in names:
        name = "n_" + name
    return name


class _RootHitsWriter(HitsWriter):
    format = "root"

    def __init__(self, temp, geometry, *, layout: RootLayout | None):
        uproot, self._ak = _import_root()
        super().__init__(temp, geometry)
        self._layout = RootLayout() if layout is None else layout
        self._file = uproot.recreate(temp)
        self._tree = None

    def _start(self) -> None:
        layout = self._layout
        if layout.charge is not None and not self.with_charge:
            raise ValueError(f"the layout names a charge branch '{layout.charge}' "
                             "but the hits have no charge")
        self._names = layout.branches(charge="charge" if self.with_charge else None)
        if self.with_charge and "charge" not in self._names:
            raise ValueError("the hits have a charge but its default branch 'charge' holds "
                             "another field: name the charge branch in the layout")
        n = self._names
        if layout.kind == "flat":
            types = {n["event_id"]: np.int64, n["detector_id"]: self._ids.dtype,
                     n["time_ns"]: np.float64}
            if self.with_charge:
                types[n["charge"]] = np.float64
            self._tree = self._file.mktree(layout.tree, types)
            return
        # Jagged: one counter branch for the arrays of every entry, as a C++
        # tree with `Int_t n_hits; Double_t time_ns[n_hits];` has.
        self._counter = _counter_name(n.values())
        empty = np.zeros(0, dtype=np.int64)
        example = self._hit_record(np.zeros(0, self._ids.dtype), np.zeros(0),
                                   np.zeros(0) if self.with_charge else None, empty)
        # The record's own name makes no branch: its fields keep their names
        # (field_name) and it names the counter (counter_name).
        self._record = "_" + self._counter
        counter = self._counter
        self._tree = self._file.mktree(layout.tree, {n["event_id"]: np.int64,
                                                     self._record: example.type.content},
                                       field_name=lambda outer, inner: inner,
                                       counter_name=lambda counted: counter)

    def _hit_record(self, detector_id, time_ns, charge, counts):
        ak, n = self._ak, self._names
        fields = {n["detector_id"]: detector_id, n["time_ns"]: time_ns}
        if charge is not None:
            fields[n["charge"]] = charge
        return ak.zip({k: ak.unflatten(v, counts) for k, v in fields.items()})

    def _write(self, hits: Hits) -> None:
        n = self._names
        if self._layout.kind == "flat":
            for start in range(0, hits.n_hits, _ROOT_BASKET_HITS):
                stop = min(start + _ROOT_BASKET_HITS, hits.n_hits)
                data = {n["event_id"]: _event_of_rows(hits, start, stop),
                        n["detector_id"]: self._ids[hits.detector_index[start:stop]],
                        n["time_ns"]: hits.time_ns[start:stop]}
                if self.with_charge:
                    data[n["charge"]] = hits.charge[start:stop]
                self._tree.extend(data)
            return
        offsets = hits.event_offsets
        event = 0
        while event < hits.n_events:
            # Whole events of about one basket, at least one event.
            last = int(np.searchsorted(offsets, offsets[event] + _ROOT_BASKET_HITS, side="right"))
            stop = min(max(last - 1, event + 1), hits.n_events)
            a, b = int(offsets[event]), int(offsets[stop])
            counts = np.diff(offsets[event:stop + 1])
            record = self._hit_record(self._ids[hits.detector_index[a:b]], hits.time_ns[a:b],
                                      None if not self.with_charge else hits.charge[a:b], counts)
            self._tree.extend({n["event_id"]: hits.event_id[event:stop].astype(np.int64),
                               self._record: record})
            event = stop

    def _close(self) -> None:
        self._file.close()


@contextlib.contextmanager
def open_hits_writer(path, geometry: ArrayGeometry, *, format: str | None = None,
                     layout: RootLayout | None = None, row_group_size: int = 1_048_576):
    """Write a hits file chunk by chunk, atomically (:func:`atomic_output`).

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

    Raises
    ------
    InputError
        When the file cannot be created, or a layout is given for a file that
        is not ROOT.
    ValueError
        For an unknown format or a row group size < 1.
    """
    fmt = hits_file_format(path) if format is None else format
    if fmt not in ("parquet", "root", "csv"):
        raise ValueError(f"unknown hits format {fmt!r}")
    if row_group_size < 1:
        raise ValueError("row_group_size must be at least 1")
    if layout is not None and fmt != "root":
        raise InputError("a ROOT layout was given but the output is not a ROOT file", file=path)
    if fmt == "root":
        _import_root()  # before creating anything
    with atomic_output(path) as temp:
        if fmt == "parquet":
            writer = _ParquetHitsWriter(temp, geometry, row_group_size=row_group_size)
        elif fmt == "csv":
            writer = _CsvHitsWriter(temp, geometry)
        else:
            writer = _RootHitsWriter(temp, geometry, layout=layout)
        try:
            yield writer
        except BaseException:
            writer._abort()
            raise
        writer._finish()


def write_hits(hits: Hits, geometry: ArrayGeometry, path, *, row_group_size: int = 1_048_576) -> None:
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
        Written atomically (:func:`atomic_output`), as Parquet whatever its suffix.
    row_group_size : int, optional
        Rows per Parquet row group.

    Raises
    ------
    ValueError
        For a detector index outside the geometry or a row group size < 1.
    """
    with open_hits_writer(path, geometry, format="parquet", row_group_size=row_group_size) as w:
        w.write(hits)


def write_hits_csv(hits: Hits, geometry: ArrayGeometry, path) -> None:
    """Write hits as a CSV ``event_id,detector_id,time_ns[,charge]``.

    One line per hit, in the order of ``hits``; times and charges with
    ``repr`` (the shortest text that reads back to the same float64), so
    :func:`read_hits` returns them bit for bit. For small files: a CSV is
    ~3× larger and ~50× slower to read than Parquet.

    Parameters
    ----------
    hits : Hits
    geometry : ArrayGeometry
    path : str or os.PathLike
        Written atomically (:func:`atomic_output`).

    Raises
    ------
    ValueError
        For a detector index outside the geometry.
    """
    with open_hits_writer(path, geometry, format="csv") as w:
        w.write(hits)


def write_hits_root(hits: Hits, geometry: ArrayGeometry, path,
                    layout: RootLayout | None = None) -> None:
    """Write hits as a TTree of a ROOT file (needs ``eascal[root]``).

    Flat layout: one entry per hit, scalar branches ``event_id`` (int64),
    ``detector_id`` (int32 when every id of the geometry fits, else int64),
    ``time_ns`` (double) and ``charge`` (double, when the hits have one).
    Jagged layout: one entry per event, ``event_id`` a scalar and the others
    arrays sized by one counter branch ``n_hits`` (as a C++
    ``Double_t time_ns[n_hits]``). Branch names are those of ``layout``.
    Written with uproot, ZLIB-compressed, in baskets of about 2**20 hits.

    Parameters
    ----------
    hits : Hits
    geometry : ArrayGeometry
    path : str or os.PathLike
        Written atomically (:func:`atomic_output`).
    layout : RootLayout, optional
        Default ``RootLayout()``: flat tree ``hits``; the charge, if any, as
        ``charge``.

    Raises
    ------
    InputError
        When uproot is not installed (the message names ``pip install 'eascal[root]'``).
    ValueError
        For a detector index outside the geometry, or a layout that names a
        charge branch for hits without a charge.
    """
    with open_hits_writer(path, geometry, format="root", layout=layout) as w:
        w.write(hits)


# =================================================================== JSON
def _json_ready(obj):
    """``obj`` with numpy scalars and arrays turned into Python numbers and
    lists, tuples into lists, paths into strings, and NaN and ±inf into None.

    A ``default=`` hook alone cannot do this: ``json`` calls it only for
    objects it cannot encode, and a float NaN (``np.float64`` included, a
    subclass of float) is encoded, as the invalid token ``NaN``, without it.
    """
    if isinstance(obj, dict):
        return {(k.item() if isinstance(k, np.generic) else k): _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_ready(obj.tolist())
    if isinstance(obj, np.generic):
        return _json_ready(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def write_json(path, obj) -> None:
    """Write ``obj`` as strict JSON (indent 2), atomically.

    Numpy scalars and arrays become numbers and lists; NaN and ±inf, which
    JSON cannot hold, become ``null``.

    Parameters
    ----------
    path : str or os.PathLike
        Written atomically (:func:`atomic_output`).
    obj : dict, list or scalar
        Made of dicts, lists, tuples, strings, numbers, booleans, None,
        numpy scalars and arrays, and paths.

    Raises
    ------
    TypeError
        For an object JSON cannot represent; nothing is written.
    """
    text = json.dumps(_json_ready(obj), indent=2, allow_nan=False)
    with atomic_output(path) as temp:
        temp.write_text(text + "\n", encoding="utf-8")
