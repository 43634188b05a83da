"""Integrity of Parquet files: page checksums, the footer, row counts and decoded values.

eascal writes every Parquet file with CRC-32 page checksums and the
statistics of every column (:data:`WRITE_OPTIONS`, and the layout of each
column, :func:`write_options`) and opens every one with their verification on
(:data:`READ_OPTIONS`): a page whose bytes changed is refused. A file written
by another tool may have no checksums; its footer's column statistics are
then the check. Everything here costs little: the footer is read anyway, and
a min/max of the decoded arrays is one pass over memory already read.

- :func:`check_footer` (when a file is opened; footer only): the rows of the
  row groups add up to the file's, every column chunk holds one value per
  row and lies inside the file, its statistics count the rows.
- :class:`DecodedCheck` (as the rows are decoded): per row group, the values
  lie within the statistics' min and max and reach them, the nulls are as
  many as the statistics say, and every row group yields its rows.
- :func:`read_failure`: the InputError of a read that failed (a checksum
  mismatch, a page that does not decode), naming its row group and column.

What no check sees: in a file without checksums, a value changed into
another one within its row group's min and max (a time zeroed in a row
group whose times straddle 0). Files eascal writes have checksums.
"""

from __future__ import annotations

import bisect
import math
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from eascal.errors import InputError
from eascal.io.validate import first_line

__all__ = ["WRITE_OPTIONS", "write_options", "READ_OPTIONS", "check_footer", "DecodedCheck",
           "read_failure"]

#: Options of every Parquet file eascal writes (pq.write_table, pq.ParquetWriter),
#: whatever its columns; :func:`write_options` adds the layout of each column.
WRITE_OPTIONS = {
    "write_page_checksum": True,
    # Values handed to the encoder at a time (pyarrow's default: 1024): fewer
    # calls per page; a page still ends after the batch that fills ~1 MB.
    "write_batch_size": 1 << 16,
}
#: Columns stored with a dictionary and LZ4: the charges of shower hits are
#: particle counts (few distinct values); a column with too many falls back
#: to plain pages by itself.
_DICTIONARY_COLUMNS = ("charge",)
#: The codec of every compressed column (pyarrow's "lz4" is the same codec).
_LZ4 = "lz4_raw"
#: Compression of the columns :func:`write_options` stores plain: integers
#: (event ids repeated on every hit, detector ids in a pattern that recurs
#: from event to event) shrink ~100-fold under LZ4 at ~3 ns a value;
#: floats (times: nearly unique) are left uncompressed, which no codec
#: shrinks by more than ~10 % and every codec slows.
_PLAIN_COMPRESSION = {"integer": _LZ4, "float": "none"}
#: Options of every Parquet file eascal opens (pq.ParquetFile): pages that
#: carry a checksum are verified; pages without one are read as they are.
READ_OPTIONS = {"page_checksum_verification": True}
#: Bytes at the end of a file that no column chunk can hold: the footer's
#: length (4) and the magic "PAR1" (4).
_TAIL_BYTES = 8
#: Physical types whose statistics are exact numbers that pyarrow decodes.
_NUMERIC_PHYSICAL = ("INT32", "INT64", "FLOAT", "DOUBLE")


def write_options(schema: pa.Schema) -> dict:
    """The options of ``pq.ParquetWriter`` / ``pq.write_table`` for a table of ``schema``:
    :data:`WRITE_OPTIONS` and the layout of each column.

    Every column is plain-encoded without a dictionary (a dictionary tried on
    nearly unique floats is filled, found too large and thrown away on every
    row group: most of the time of writing a hits file before), integers
    LZ4-compressed, floats uncompressed; the columns of
    :data:`_DICTIONARY_COLUMNS`, and any column neither integer nor float,
    keep a dictionary, with LZ4. Statistics and page checksums are written
    for every column (:func:`check_footer`, :class:`DecodedCheck` and
    :data:`READ_OPTIONS` rely on them). Plain ``pyarrow.parquet.read_table``
    reads the files; LZ4 is written as the format's LZ4_RAW codec (Parquet
    format 2.9 and later; pyarrow's metadata names it "LZ4").

    Examples
    --------
    >>> options = write_options(pa.schema({"event_id": pa.int64(), "time_ns": pa.float64(),
    ...                                    "charge": pa.float64()}))
    >>> options["use_dictionary"], options["compression"]
    (['charge'], {'event_id': 'lz4_raw', 'time_ns': 'none', 'charge': 'lz4_raw'})
    >>> options["write_page_checksum"]
    True
    """
    dictionary, compression = [], {}
    for field in schema:
        kind = field.type
        if field.name in _DICTIONARY_COLUMNS or not (pa.types.is_integer(kind)
                                                     or pa.types.is_floating(kind)):
            dictionary.append(field.name)
            compression[field.name] = _LZ4
        else:
            compression[field.name] = _PLAIN_COMPRESSION[
                "integer" if pa.types.is_integer(kind) else "float"]
    return {**WRITE_OPTIONS, "use_dictionary": dictionary, "compression": compression}


def _corrupt(group: int, what: str, file, column=None) -> InputError:
    return InputError(f"row group {group}: {what} (the file is corrupt)", file=file,
                      column=column)


def check_footer(pf: pq.ParquetFile, path: Path) -> None:
    """Check that the footer of an open Parquet file adds up.

    Raises
    ------
    InputError
        Naming the row group (and column) whose rows, values or byte range
        contradict the rest of the footer or the size of the file.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.parquet"
    ...     pq.write_table(pa.table({"event_id": [1, 2, 3]}), path, **WRITE_OPTIONS)
    ...     with pq.ParquetFile(path, **READ_OPTIONS) as pf:
    ...         check_footer(pf, path)
    ...         print(pf.metadata.num_rows)
    3
    """
    meta = pf.metadata
    size = Path(path).stat().st_size
    flat = [meta.schema.column(j).max_repetition_level == 0 for j in range(meta.num_columns)]
    total = 0
    for k in range(meta.num_row_groups):
        group = meta.row_group(k)
        total += group.num_rows
        for j in range(group.num_columns):
            chunk = group.column(j)
            name = chunk.path_in_schema
            # 0 stands for "no page" (pyarrow writes it for an empty row group).
            begin = min((o for o in (chunk.dictionary_page_offset, chunk.data_page_offset) if o),
                        default=4)
            end = begin + chunk.total_compressed_size
            if begin < 4 or end > size - _TAIL_BYTES:
                raise _corrupt(k, f"the footer puts the column chunk at bytes {begin}–{end} "
                               f"of a file of {size} bytes", path, name)
            if not flat[j]:
                continue  # a list column holds any number of values per row
            if chunk.num_values != group.num_rows:
                raise _corrupt(k, f"the footer gives {chunk.num_values} values for "
                               f"{group.num_rows} rows", path, name)
            stats = chunk.statistics
            if (stats is not None and stats.has_null_count
                    and stats.null_count + stats.num_values != group.num_rows):
                raise _corrupt(k, f"the statistics count {stats.num_values} values and "
                               f"{stats.null_count} nulls for {group.num_rows} rows", path, name)
    if total != meta.num_rows:
        raise InputError(f"the row groups hold {total} rows but the footer says "
                         f"{meta.num_rows} (the file is corrupt)", file=path)


class _Bounds:
    """The statistics of one column in one row group, and what was decoded."""

    __slots__ = ("low", "high", "nulls", "seen_low", "seen_high", "seen_nulls")

    def __init__(self, stats):
        exact = stats is not None and stats.has_min_max and stats.physical_type in _NUMERIC_PHYSICAL
        self.low, self.high = (stats.min, stats.max) if exact else (None, None)
        self.nulls = stats.null_count if stats is not None and stats.has_null_count else None
        self.seen_low = self.seen_high = None
        self.seen_nulls = 0


class DecodedCheck:
    """Decoded rows of a Parquet file checked against its footer, row group by row group.

    Call :meth:`check` with each decoded column piece and its first row (rows
    counted over the row groups read, in order), then :meth:`finish`. A value
    outside its row group's min/max is refused at once; whether the row
    group's values reach its min and max, and its null count, once all its
    rows were seen; :meth:`finish` checks that every row group gave its rows.

    Parameters
    ----------
    pf : pyarrow.parquet.ParquetFile
    path : pathlib.Path
        Named in the errors.
    columns : list of str
        The top-level columns read.
    row_groups : list of int, optional
        The row groups read, in order (default: all).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.parquet"
    ...     pq.write_table(pa.table({"t": [0.5, 2.5, 1.0]}), path, row_group_size=2)
    ...     with pq.ParquetFile(path) as pf:
    ...         check = DecodedCheck(pf, path, ["t"])
    ...         check.check("t", pa.array([0.5, 2.5, 1.0]), 0)
    ...         check.finish()
    ...         DecodedCheck(pf, path, ["t"]).check("t", pa.array([0.5, 0.0]), 0)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: ...h.parquet, column 't': row group 0: decoded minimum 0.0 below the footer's 0.5 (the file is corrupt)
    """

    def __init__(self, pf: pq.ParquetFile, path: Path, columns, row_groups=None):
        meta = pf.metadata
        self.path = path
        self.groups = list(range(meta.num_row_groups)) if row_groups is None else list(row_groups)
        self.ends, end = [], 0
        for k in self.groups:
            end += meta.row_group(k).num_rows
            self.ends.append(end)
        index = {meta.schema.column(j).path: j for j in range(meta.num_columns)}
        arrow = pf.schema_arrow
        self.bounds: dict[str, list[_Bounds]] = {}
        self.rows: dict[str, int] = {}
        for name in columns:
            if name not in index:
                continue  # a nested column: no statistics of its own
            kind = arrow.field(name).type
            numeric = (pa.types.is_integer(kind) or pa.types.is_floating(kind)) \
                and not pa.types.is_float16(kind)
            j = index[name]
            self.bounds[name] = [_Bounds(meta.row_group(k).column(j).statistics if numeric
                                         else None) for k in self.groups]
            self.rows[name] = 0

    def check(self, name: str, values, start: int) -> None:
        """Check the decoded ``values`` (an Arrow array) of rows ``start``… of column ``name``.

        Raises
        ------
        InputError
            For values outside the row group's statistics, or a null count or
            min/max that differs from them once the row group is complete.
        """
        if name not in self.bounds:
            return
        stop = start + len(values)
        pos = start
        g = bisect.bisect_right(self.ends, pos)
        while pos < stop and g < len(self.groups):
            end = min(stop, self.ends[g])
            self._tally(name, g, values.slice(pos - start, end - pos))
            pos = end
            if pos == self.ends[g]:
                self._close(name, g)
                g += 1
        self.rows[name] = max(self.rows[name], stop)

    def _tally(self, name: str, g: int, part) -> None:
        b = self.bounds[name][g]
        b.seen_nulls += part.null_count
        if b.low is None or len(part) == part.null_count:
            return
        extremes = pc.min_max(part)
        low, high = extremes["min"].as_py(), extremes["max"].as_py()
        # All NaN: no min or max (the statistics leave NaN out).
        if low is None or (isinstance(low, float) and math.isnan(low)):
            return
        if low < b.low:
            raise _corrupt(self.groups[g], f"decoded minimum {low!r} below the footer's "
                           f"{b.low!r}", self.path, name)
        if high > b.high:
            raise _corrupt(self.groups[g], f"decoded maximum {high!r} above the footer's "
                           f"{b.high!r}", self.path, name)
        b.seen_low = low if b.seen_low is None else min(b.seen_low, low)
        b.seen_high = high if b.seen_high is None else max(b.seen_high, high)

    def _close(self, name: str, g: int) -> None:
        b = self.bounds[name][g]
        group = self.groups[g]
        if b.nulls is not None and b.seen_nulls != b.nulls:
            raise _corrupt(group, f"decoded {b.seen_nulls} nulls where the footer counts "
                           f"{b.nulls}", self.path, name)
        if b.low is not None and b.seen_low is not None and (b.seen_low != b.low
                                                              or b.seen_high != b.high):
            raise _corrupt(group, f"decoded values span {b.seen_low!r}…{b.seen_high!r} where "
                           f"the footer says {b.low!r}…{b.high!r}", self.path, name)

    def rows_of(self, g: int) -> int:
        """Rows the footer gives the ``g``-th row group read.

        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     path = Path(d) / "h.parquet"
        ...     pq.write_table(pa.table({"t": [0.5, 2.5, 1.0]}), path, row_group_size=2)
        ...     with pq.ParquetFile(path) as pf:
        ...         print([DecodedCheck(pf, path, ["t"]).rows_of(g) for g in (0, 1)])
        [2, 1]
        """
        return self.ends[g] - (self.ends[g - 1] if g else 0)

    def agrees(self, name: str, g: int, low, high) -> bool:
        """Whether a whole row group of ``name`` decoded without nulls, its values
        spanning ``low``…``high``, agrees with the footer (``g``: its position in
        the row groups read). A reader that checks whole row groups at once
        calls this instead of :meth:`check`; it words no error: on False, read
        the file again with :meth:`check` for the message.

        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     path = Path(d) / "h.parquet"
        ...     pq.write_table(pa.table({"t": [0.5, 2.5, 1.0]}), path)
        ...     with pq.ParquetFile(path) as pf:
        ...         check = DecodedCheck(pf, path, ["t"])
        ...         print(check.agrees("t", 0, 0.5, 2.5), check.agrees("t", 0, 0.0, 2.5))
        True False
        """
        if name not in self.bounds:
            return True
        b = self.bounds[name][g]
        if b.nulls not in (None, 0):
            return False
        return b.low is None or (low == b.low and high == b.high)

    def finish(self) -> None:
        """Check that every row group read gave all its rows.

        Raises
        ------
        InputError
            Naming the first row group with rows missing.
        """
        total = self.ends[-1] if self.ends else 0
        for name, rows in self.rows.items():
            if rows != total:
                g = min(bisect.bisect_right(self.ends, rows), len(self.groups) - 1)
                begin = self.ends[g - 1] if g else 0
                raise _corrupt(self.groups[g], f"decoded {rows - begin} rows where the "
                               f"footer says {self.ends[g] - begin}", self.path, name)


def read_failure(path: Path, err: BaseException, columns, row_groups=None) -> InputError:
    """The InputError of a failed read of ``path``, naming the row group and column.

    ``err`` is what pyarrow raised while decoding ``columns``: the row groups
    are read again one column at a time (with the checksums verified) to
    find the first that fails; this costs a read, but only on the way out.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.parquet"
    ...     pq.write_table(pa.table({"t": [0.5, 2.5]}), path, **WRITE_OPTIONS)
    ...     print(read_failure(path, OSError("some error\\nmore"), ["t"]).reason)
    not a readable Parquet file: some error
    """
    try:
        with pq.ParquetFile(path, **READ_OPTIONS) as pf:
            groups = range(pf.metadata.num_row_groups) if row_groups is None else row_groups
            for k in groups:
                for name in columns:
                    try:
                        pf.read_row_group(k, columns=[name])
                    except (pa.ArrowException, OSError) as again:
                        return _corrupt(k, first_line(again), path, name)
    except (pa.ArrowException, OSError):
        pass
    return InputError(f"not a readable Parquet file: {first_line(err)}", file=path)
