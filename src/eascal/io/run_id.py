"""The run id of a simulation in its files: written, read back, compared.

``eascal simulate`` stamps the id (:func:`eascal.sim.run_id.run_id`) into
the key-value metadata of ``hits.parquet`` and ``truth_events.parquet``
(:func:`run_id_metadata`, key :data:`RUN_ID_KEY`) and as a ``run_id``
column of ``truth_offsets.csv`` (:func:`stamp_csv`). A column, because every
reader of an offsets CSV ignores the columns it does not know (eascal's
:func:`~eascal.io.read_offsets`, a spreadsheet, pandas), while a comment
line would break them and a sidecar file can be parted from its file.

- :func:`parquet_run_id`: the id of a Parquet file or directory, from the
  footers alone (no data read).
- :func:`csv_run_id`: the id of a CSV with a ``run_id`` column.
- :func:`hits_run_id`: the id of any hits input (None for ROOT and CSV,
  which keep no metadata).
"""

from __future__ import annotations

import csv
from pathlib import Path

from eascal.errors import InputError

__all__ = ["RUN_ID_KEY", "run_id_metadata", "stamp_csv", "parquet_run_id", "csv_run_id",
           "hits_run_id"]

#: Key of the run id in the key-value metadata of a Parquet file.
RUN_ID_KEY = "eascal.run_id"
#: Column of the run id in a CSV.
RUN_ID_COLUMN = "run_id"


def run_id_metadata(run_id: str | None) -> dict[str, str]:
    """The key-value metadata that carries ``run_id`` (none for None).

    >>> run_id_metadata("3f2a"), run_id_metadata(None)
    ({'eascal.run_id': '3f2a'}, {})
    """
    return {} if run_id is None else {RUN_ID_KEY: str(run_id)}


def stamp_csv(path, run_id: str) -> None:
    """Append a ``run_id`` column holding ``run_id`` to every row of a CSV, in place.

    For the temporary file of an output (:func:`~eascal.io.atomic_outputs`),
    before it is renamed.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "o.csv"
    ...     _ = path.write_text("detector_id,offset_ns\\n7,1.5\\n")
    ...     stamp_csv(path, "3f2a")
    ...     print(path.read_text(), end="")
    ...     print(csv_run_id(path))
    detector_id,offset_ns,run_id
    7,1.5,3f2a
    3f2a
    """
    path = Path(path)
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    with open(path, "w", newline="", encoding="utf-8") as f:
        out = csv.writer(f, lineterminator="\n")
        for k, row in enumerate(rows):
            out.writerow(row + [RUN_ID_COLUMN if k == 0 else run_id])


def _one_id(ids: dict[str, str | None], what: str) -> str | None:
    """The id shared by every part ({name: id}); parts that disagree are an InputError."""
    distinct = sorted(set(ids.values()), key=str)
    if len(distinct) > 1:
        names = {}
        for name, value in ids.items():
            names.setdefault(value, name)
        first, second = (names[v] for v in distinct[:2])
        raise InputError(f"{what} come from different runs: {first} has run id {ids[first]}, "
                         f"{second} has {ids[second] or 'none'}")
    return distinct[0] if distinct else None


def parquet_run_id(path) -> str | None:
    """The run id of a Parquet file, or shared by the files of a directory
    (None where there is none); reads the footers only.

    Raises
    ------
    InputError
        For an unreadable file, or files of a directory with different ids.

    Examples
    --------
    >>> import tempfile
    >>> import pyarrow as pa, pyarrow.parquet as pq
    >>> with tempfile.TemporaryDirectory() as d:
    ...     pq.write_table(pa.table({"event_id": [1]}, metadata=run_id_metadata("3f2a")),
    ...                    Path(d) / "a.parquet")
    ...     print(parquet_run_id(Path(d) / "a.parquet"), parquet_run_id(Path(d)))
    3f2a 3f2a
    """
    from eascal.io.parquet import hits_directory_files, open_parquet

    path = Path(path)
    files = hits_directory_files(path) if path.is_dir() else [path]
    ids = {}
    for file in files:
        with open_parquet(file) as pf:
            meta = pf.schema_arrow.metadata or {}
        value = meta.get(RUN_ID_KEY.encode())
        ids[file.name] = None if value is None else value.decode("utf-8", "replace")
    return _one_id(ids, f"the files of {path}")


def csv_run_id(path) -> str | None:
    """The run id in the ``run_id`` column of a CSV (None without the column).

    Raises
    ------
    InputError
        For an unreadable file or rows with different ids.
    """
    from eascal.io.csvfiles import CsvReader

    path = Path(path)
    with CsvReader(path, (), RUN_ID_COLUMN) as reader:
        if RUN_ID_COLUMN not in reader.columns:
            return None
        j = reader.columns[RUN_ID_COLUMN]
        ids = {f"row {row}": cells[j] or None for row, cells in reader.rows()}
    return _one_id(ids, f"the rows of {path}")


def hits_run_id(path) -> str | None:
    """The run id of a hits input: a Parquet file or directory carries one
    in its metadata; ROOT and CSV files keep none (None).

    >>> hits_run_id("hits.csv") is None
    True
    """
    from eascal.io.formats import hits_file_format

    if hits_file_format(Path(path)) != "parquet":
        return None
    return parquet_run_id(path)
