"""Hits as CSV files, ``event_id,detector_id,time_ns[,charge]``: the CSV hits format.

:class:`CsvHitsSource` and :class:`CsvHitsWriter` are the reader and the
writer :mod:`eascal.io.formats` uses for ``.csv`` paths;
:func:`write_hits_csv` writes one :class:`~eascal.hits.Hits`. For small
files: a CSV is ~3× larger and ~50× slower to read than Parquet.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.io import formats
from eascal.io.csvfiles import CsvReader, parse_floats, parse_ints
from eascal.io.formats import (HIT_FIELDS, HitsFormat, HitsWriter, event_of_rows, hit_fields,
                               open_hits_writer, register_format)
from eascal.io.validate import RawBatch

__all__ = ["HITS_CSV_HEADER", "CsvHitsSource", "CsvHitsWriter", "write_hits_csv"]

HITS_CSV_HEADER = "event_id,detector_id,time_ns[,charge]"

#: Rows of a CSV parsed at a time: Python strings take ~100 bytes a cell.
_CSV_BATCH_ROWS = 1 << 16


class CsvHitsSource:
    """A hits CSV with the header ``event_id,detector_id,time_ns[,charge]``
    (a :class:`~eascal.io.formats.HitsSource`).

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "h.csv"
    ...     _ = path.write_text("event_id,detector_id,time_ns\\n7,10,0.5\\n\\n7,11,1.5\\n")
    ...     source = CsvHitsSource(path)
    ...     batch = next(source.batches(path, with_charge=False, batch_rows=10))
    ...     print(source.count(), source.count(read=True), batch.rows)
    None 2 [0 2]
    """

    format = "csv"
    jagged = False
    names = {name: name for name in HIT_FIELDS}
    rows_per_file = None  # blank lines keep their row number: a row is not a hit

    def __init__(self, path: Path):
        self.path = path
        self.files = [path]
        with CsvReader(path, HIT_FIELDS[:3], HITS_CSV_HEADER) as reader:
            self.columns = reader.columns
        self.has_charge = "charge" in self.columns

    def with_charge(self, use_charge: bool) -> bool:
        return use_charge and self.has_charge

    def count(self, *, read: bool = False) -> int | None:
        # Only by reading the file: CSV files are small, read_hits gathers the chunks.
        if not read:
            return None
        with CsvReader(self.path, HIT_FIELDS[:3], HITS_CSV_HEADER) as reader:
            return sum(1 for _ in reader.rows())

    def batches(self, file: Path, with_charge: bool, batch_rows: int, extra: str | None = None):
        names = hit_fields(with_charge)
        batch_rows = min(batch_rows, _CSV_BATCH_ROWS)
        with CsvReader(file, HIT_FIELDS[:3], HITS_CSV_HEADER) as reader:
            columns = reader.columns
            if extra is not None:  # the column of a hit cut, read in addition
                if extra not in columns:
                    raise InputError(f"missing column (header is '{','.join(reader.header)}')",
                                     file=file, column=extra)
                names.append(extra)
            rows, cells, any_rows = [], [], False
            for row, record in reader.rows():
                rows.append(row)
                cells.append(record)
                if len(rows) == batch_rows:
                    yield self._parse(file, names, columns, rows, cells, extra)
                    rows, cells, any_rows = [], [], True
            if rows:
                yield self._parse(file, names, columns, rows, cells, extra)
            elif not any_rows:
                raise InputError("no data rows after the header", file=file)

    @staticmethod
    def _parse(file, names, columns, rows, cells, extra=None) -> RawBatch:
        values = {}
        for name in names:
            texts = [record[columns[name]] for record in cells]
            if name in ("event_id", "detector_id"):
                values[name] = parse_ints(texts, rows, file=file, column=name)
            else:
                values[name] = parse_floats(texts, rows, file=file, column=name)
        contiguous = rows[-1] - rows[0] + 1 == len(rows)
        return RawBatch(values["event_id"], values["detector_id"], values["time_ns"],
                        values.get("charge"), rows[0],
                        None if contiguous else np.array(rows, dtype=np.int64),
                        None if extra is None else values[extra])

    def locate(self, event_id: int):  # pragma: no cover - one file: repeats are in-file
        raise AssertionError("a CSV source is one file")


class CsvHitsWriter(HitsWriter):
    """The :class:`~eascal.io.formats.HitsWriter` of CSV: one line per hit.

    >>> CsvHitsWriter.format
    'csv'
    """

    format = "csv"

    def __init__(self, temp, geometry):
        super().__init__(temp, geometry)
        self._file = open(temp, "w", encoding="utf-8", newline="")

    def _start(self) -> None:
        self._file.write("event_id,detector_id,time_ns" + (",charge" if self.with_charge else "")
                         + "\n")

    def _write(self, hits: Hits) -> None:
        # repr: the shortest text that reads back to the same float64.
        batch = formats.BATCH_ROWS
        for start in range(0, hits.n_hits, batch):
            stop = min(start + batch, hits.n_hits)
            columns = [event_of_rows(hits, start, stop).tolist(),
                       self._ids[hits.detector_index[start:stop]].tolist(),
                       [repr(t) for t in hits.time_ns[start:stop].tolist()]]
            if self.with_charge:
                columns.append([repr(q) for q in hits.charge[start:stop].tolist()])
            self._file.write("".join(",".join(map(str, cells)) + "\n" for cells in zip(*columns)))

    def _close(self) -> None:
        self._file.close()


def write_hits_csv(hits: Hits, geometry: ArrayGeometry, path) -> None:
    """Write hits as a CSV ``event_id,detector_id,time_ns[,charge]``.

    One line per hit, in the order of ``hits``; times and charges with
    ``repr`` (the shortest text that reads back to the same float64), so
    :func:`~eascal.io.read_hits` returns them bit for bit. For small files: a
    CSV is ~3× larger and ~50× slower to read than Parquet.

    Parameters
    ----------
    hits : Hits
    geometry : ArrayGeometry
    path : str or os.PathLike
        Written atomically (:func:`~eascal.io.atomic_output`).

    Raises
    ------
    ValueError
        For a detector index outside the geometry.

    Examples
    --------
    >>> import tempfile
    >>> geometry = ArrayGeometry([10, 11], [0.0, 5.0], [0.0, 0.0])
    >>> hits = Hits(np.array([0, 2]), np.array([1, 0], np.int32), np.array([0.0, 1.5]),
    ...             np.array([7]), charge=np.array([3.0, 4.5]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_hits_csv(hits, geometry, Path(d) / "h.csv")
    ...     print((Path(d) / "h.csv").read_text(), end="")
    event_id,detector_id,time_ns,charge
    7,11,0.0,3.0
    7,10,1.5,4.5
    """
    with open_hits_writer(path, geometry, format="csv") as w:
        w.write(hits)


register_format(HitsFormat("csv", (".csv",), CsvHitsSource, CsvHitsWriter))
