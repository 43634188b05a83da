"""Opening Parquet files and reading whole row groups of them as numpy columns.

- :func:`open_parquet` opens a file with its page checksums verified and
  its footer checked (:mod:`eascal.io.parquet_integrity`).
- :func:`row_groups_ahead` goes through the row groups of a list of files,
  the next :data:`ROW_GROUPS_AHEAD` decoded (and checked, by the caller's
  ``work``) in threads while the caller goes on with the current one.
- :func:`row_group_columns` is one row group's columns as numpy arrays, for
  the kernel of :mod:`eascal.kernels.validate`; :func:`numpy_type` and
  :func:`numpy_view` map Arrow's numbers to numpy's without pandas.

The readers of hits (:mod:`eascal.io.parquet`: ``read_whole`` and
``stream_whole``) are built on these.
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
from eascal.io.parquet_integrity import READ_OPTIONS, DecodedCheck, check_footer
from eascal.io.validate import first_line

__all__ = [
    "PARQUET_BUFFER_BYTES", "ROW_GROUPS_AHEAD", "open_parquet", "numpy_type", "numpy_view",
    "row_groups_ahead", "row_group_columns",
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
