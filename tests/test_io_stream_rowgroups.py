"""Tests of iter_hits' row-group reader (ParquetHitsSource.stream_whole).

What is checked: its chunks are bit for bit those of the batch reader (the
chunks cut the same way, events carried across row groups and chunks,
directories whose files end anywhere in a chunk); it is the path taken
(no record batches read) when no row group is larger than a chunk; and
every fault of the kernel met in a chunk that is not the first (an event
that comes back after a chunk, row-group or file boundary, an unknown id
in the last row group, a NaN or a repeated detector in an event carried
over a row-group boundary) gives the batch reader's one-line message
naming file, column and row, after the same chunks; through the CLI out
of core, exit 2 and nothing written.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from eascal import io
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.io.chunks import concatenate_hits
from eascal.io.parquet import ParquetHitsSource

from helpers import assert_hits_equal, assert_input_error, assert_refused


@pytest.fixture
def geometry():
    n = 12
    return ArrayGeometry(100 + np.arange(n), np.arange(n) * 4.0, np.zeros(n))


def random_hits(rng, n_events, geometry, *, charge=True, ids="shuffled"):
    per_event = rng.integers(1, len(geometry) + 1, n_events)
    detector_index = np.concatenate([rng.permutation(len(geometry))[:k] for k in per_event])
    offsets = np.concatenate(([0], np.cumsum(per_event))).astype(np.int64)
    n = int(offsets[-1])
    event_id = (np.arange(n_events, dtype=np.int64) + 3 if ids == "increasing"
                else rng.permutation(10 * n_events)[:n_events].astype(np.int64) + 5)
    return Hits(offsets, detector_index.astype(np.int32), rng.normal(0.0, 50.0, n), event_id,
                rng.exponential(2.0, n) if charge else None)


def rows_of(hits, geometry):
    """The columns of a file holding ``hits``."""
    columns = {"event_id": np.repeat(hits.event_id, np.diff(hits.event_offsets)),
               "detector_id": geometry.detector_id[hits.detector_index],
               "time_ns": hits.time_ns}
    if hits.charge is not None:
        columns["charge"] = hits.charge
    return columns


def write_rows(path, row_group_size, **columns):
    pq.write_table(pa.table(columns), path, row_group_size=row_group_size)


def chunks_both_ways(path, geometry, chunk_hits, monkeypatch, use_charge=True):
    """(row-group reader's chunks, batch reader's chunks), checking that the
    first ones came through the row-group reader alone."""
    batches = []
    original = pq.ParquetFile.iter_batches

    def spy(self, *args, **kwargs):
        batches.append(kwargs)
        return original(self, *args, **kwargs)

    with monkeypatch.context() as m:
        m.setattr(pq.ParquetFile, "iter_batches", spy)
        fast = list(io.iter_hits(path, geometry, chunk_hits=chunk_hits, use_charge=use_charge))
    assert batches == []  # no record batch read: the row-group reader
    with monkeypatch.context() as m:
        m.setattr(ParquetHitsSource, "stream_whole", None)
        slow = list(io.iter_hits(path, geometry, chunk_hits=chunk_hits, use_charge=use_charge))
    return fast, slow


def assert_same_chunks(fast, slow):
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow):
        assert_hits_equal(a, b)


# ============================================================ same chunks
@pytest.mark.parametrize("row_group_size, chunk_hits", [(7, 7), (7, 40), (50, 64), (64, 64),
                                                        (13, 1000)])
@pytest.mark.parametrize("ids", ["shuffled", "increasing"])
def test_same_chunks_as_the_batch_reader(tmp_path, geometry, monkeypatch, row_group_size,
                                         chunk_hits, ids):
    hits = random_hits(np.random.default_rng(row_group_size + chunk_hits), 120, geometry, ids=ids)
    path = tmp_path / "h.parquet"
    write_rows(path, row_group_size, **rows_of(hits, geometry))
    fast, slow = chunks_both_ways(path, geometry, chunk_hits, monkeypatch)
    assert_same_chunks(fast, slow)
    assert_hits_equal(concatenate_hits(fast), io.read_hits(path, geometry))


def test_event_larger_than_a_chunk_is_a_chunk_of_its_own(tmp_path, geometry, monkeypatch):
    # 12-hit events in 3-row groups, chunks of 5: every event spans four row
    # groups and is a chunk alone.
    n_events = 6
    hits = Hits(np.arange(0, 12 * n_events + 1, 12, dtype=np.int64),
                np.tile(np.arange(12, dtype=np.int32), n_events), np.arange(12.0 * n_events),
                np.arange(n_events, dtype=np.int64) * 2)
    path = tmp_path / "h.parquet"
    write_rows(path, 3, **rows_of(hits, geometry))
    fast, slow = chunks_both_ways(path, geometry, 12, monkeypatch)
    assert [c.n_hits for c in fast] == [12] * n_events
    assert_same_chunks(fast, slow)


@pytest.mark.parametrize("use_charge", [True, False])
def test_directory_chunks_span_files(tmp_path, geometry, monkeypatch, use_charge):
    hits = random_hits(np.random.default_rng(5), 90, geometry)
    columns = rows_of(hits, geometry)
    starts = hits.event_offsets
    directory = tmp_path / "d"
    directory.mkdir()
    cuts = [0, int(starts[20]), int(starts[21]), int(starts[70]), hits.n_hits]
    for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        write_rows(directory / f"part-{k}.parquet", 9,
                   **{name: values[a:b] for name, values in columns.items()})
    fast, slow = chunks_both_ways(directory, geometry, 30, monkeypatch, use_charge)
    assert_same_chunks(fast, slow)
    assert (fast[0].charge is not None) == use_charge


def test_row_groups_larger_than_a_chunk_read_in_batches(tmp_path, geometry):
    # Memory stays bounded by the chunk: such row groups are read in batches.
    hits = random_hits(np.random.default_rng(6), 40, geometry)
    path = tmp_path / "h.parquet"
    write_rows(path, 100, **rows_of(hits, geometry))
    source = ParquetHitsSource(path)
    assert source.largest_row_group == 100
    stream = io.iter_hits(path, geometry, chunk_hits=99)
    assert_hits_equal(concatenate_hits(list(stream)), io.read_hits(path, geometry))


# ================================================================ faults
def fault_both_ways(path, geometry, chunk_hits, monkeypatch):
    """(chunks handed out, error) of the row-group reader and of the batch reader."""
    def run():
        got = []
        with pytest.raises(InputError) as info:
            for chunk in io.iter_hits(path, geometry, chunk_hits=chunk_hits):
                got.append(chunk)
        return got, info

    fast = run()
    with monkeypatch.context() as m:
        m.setattr(ParquetHitsSource, "stream_whole", None)
        slow = run()
    assert str(fast[1].value) == str(slow[1].value)
    assert_same_chunks(fast[0], slow[0])
    assert len(fast[0]) >= 1  # the fault is not in the first chunk
    return fast[1]


def clean_rows(geometry, n_events=60, seed=9):
    hits = random_hits(np.random.default_rng(seed), n_events, geometry, charge=True,
                       ids="increasing")
    return hits, rows_of(hits, geometry)


def test_event_split_across_a_row_group_boundary_comes_back_later(tmp_path, geometry,
                                                                  monkeypatch):
    hits, columns = clean_rows(geometry)
    # The event that straddles rows 199/200 (row groups of 50), its id again at a later event.
    k = int(np.searchsorted(hits.event_offsets, 200, side="right")) - 1
    later = k + 10
    a, b = hits.event_offsets[later], hits.event_offsets[later + 1]
    columns["event_id"][a:b] = hits.event_id[k]
    path = tmp_path / "h.parquet"
    write_rows(path, 50, **columns)
    info = fault_both_ways(path, geometry, 60, monkeypatch)
    assert_input_error(info, path, column="event_id", row=int(a),
                       text=f"rows of event_id {hits.event_id[k]} are not contiguous")


def test_event_split_across_a_chunk_boundary_comes_back_later(tmp_path, geometry, monkeypatch):
    hits, columns = clean_rows(geometry)
    chunks = list(io.iter_hits(_written(tmp_path / "ok.parquet", columns), geometry,
                               chunk_hits=40))
    first_of_second = int(chunks[1].event_id[0])  # an event that begins a chunk
    later = int(np.flatnonzero(hits.event_id == chunks[3].event_id[-1])[0])
    a, b = hits.event_offsets[later], hits.event_offsets[later + 1]
    columns["event_id"][a:b] = first_of_second
    path = _written(tmp_path / "h.parquet", columns)
    info = fault_both_ways(path, geometry, 40, monkeypatch)
    assert_input_error(info, path, column="event_id", row=int(a),
                       text=f"rows of event_id {first_of_second} are not contiguous")


def _written(path, columns, row_group_size=16):
    write_rows(path, row_group_size, **columns)
    return path


def test_unknown_detector_in_the_last_row_group(tmp_path, geometry, monkeypatch):
    hits, columns = clean_rows(geometry)
    row = hits.n_hits - 3
    columns["detector_id"][row] = 999
    path = _written(tmp_path / "h.parquet", columns, 32)
    info = fault_both_ways(path, geometry, 64, monkeypatch)
    assert_input_error(info, path, column="detector_id", row=row,
                       text="detector_id 999 is not in the geometry")


@pytest.mark.parametrize("column, value, text", [("time_ns", np.nan, "time is nan"),
                                                 ("charge", np.inf, "charge is inf")])
def test_not_finite_in_a_carried_partial_event(tmp_path, geometry, monkeypatch, column, value,
                                               text):
    # An event begun in one row group and ended in the next; the bad value
    # in the part carried into the next row group.
    hits, columns = clean_rows(geometry)
    k = next(e for e in range(20, hits.n_events)
             if hits.event_offsets[e] // 16 != (hits.event_offsets[e + 1] - 1) // 16)
    row = int(hits.event_offsets[k + 1] - 1)
    columns[column][row] = value
    path = _written(tmp_path / "h.parquet", columns)
    info = fault_both_ways(path, geometry, 48, monkeypatch)
    assert_input_error(info, path, column=column, row=row, text=text)


def test_detector_twice_in_an_event_over_a_row_group_boundary(tmp_path, geometry, monkeypatch):
    hits, columns = clean_rows(geometry)
    k = next(e for e in range(20, hits.n_events)
             if hits.event_offsets[e] // 16 != (hits.event_offsets[e + 1] - 1) // 16)
    a, b = int(hits.event_offsets[k]), int(hits.event_offsets[k + 1])
    columns["detector_id"][b - 1] = columns["detector_id"][a]
    path = _written(tmp_path / "h.parquet", columns)
    info = fault_both_ways(path, geometry, 48, monkeypatch)
    assert_input_error(info, path, column="detector_id", row=b - 1,
                       text=f"detector hit twice in event_id {hits.event_id[k]}")


def split_directory(tmp_path, geometry, columns, cuts, row_group_size=16):
    directory = tmp_path / "d"
    directory.mkdir()
    files = []
    for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        files.append(_written(directory / f"part-{k}.parquet",
                              {name: values[a:b] for name, values in columns.items()},
                              row_group_size))
    return directory, files


def test_event_split_across_files(tmp_path, geometry, monkeypatch):
    hits, columns = clean_rows(geometry)
    cut = int(hits.event_offsets[30]) + 1  # in the middle of event 30
    directory, files = split_directory(tmp_path, geometry, columns, [0, cut, hits.n_hits])
    info = fault_both_ways(directory, geometry, 40, monkeypatch)
    assert_input_error(info, files[1], column="event_id", row=0,
                       text="an event must not be split across files")


def test_event_id_in_two_files(tmp_path, geometry, monkeypatch):
    hits, columns = clean_rows(geometry)
    cut = int(hits.event_offsets[30])
    later = 45
    a, b = hits.event_offsets[later], hits.event_offsets[later + 1]
    columns["event_id"][a:b] = hits.event_id[3]
    directory, files = split_directory(tmp_path, geometry, columns, [0, cut, hits.n_hits])
    info = fault_both_ways(directory, geometry, 40, monkeypatch)
    assert_input_error(info, files[1], column="event_id", row=int(a - cut),
                       text="event ids must be unique across the files of a directory")


def test_out_of_core_fault_in_a_later_chunk_is_one_line_exit_2(tmp_path, geometry, capsys):
    hits, columns = clean_rows(geometry, n_events=200)
    row = hits.n_hits - 5
    columns["time_ns"][row] = np.nan
    data = tmp_path / "in"
    data.mkdir()
    path = _written(data / "h.parquet", columns, 64)
    io.write_geometry(geometry, data / "g.csv")
    out = tmp_path / "out"
    out.mkdir()
    assert_refused(capsys, "calibrate {hits} --geometry {g} --out-of-core --no-cache "
                   "--chunk-hits 256 --output {out}/o.csv", 2, f"row {row}: time is nan",
                   out, data, hits=path, g=data / "g.csv")


# ========================================================= row ranges (Dask)
def partition_chunks(path, rows, geometry, chunk_hits):
    from eascal.sources.distributed import Partition, _partition_stream

    stream, _, first = _partition_stream(Partition(str(path), rows), geometry, chunk_hits, True)
    with stream:
        return list(stream), first


@pytest.mark.parametrize("cut_events", [(0, 30), (17, 41), (41, 60)])
def test_row_range_partition_same_chunks_as_the_batch_reader(tmp_path, geometry, monkeypatch,
                                                             cut_events):
    # Partitions of a single file start and end inside row groups (of 16 rows).
    hits, columns = clean_rows(geometry)
    path = _written(tmp_path / "h.parquet", columns)
    rows = tuple(int(hits.event_offsets[e]) for e in cut_events)
    batches = []
    original = pq.ParquetFile.iter_batches
    monkeypatch.setattr(pq.ParquetFile, "iter_batches",
                        lambda self, *a, **k: batches.append(k) or original(self, *a, **k))
    fast, first = partition_chunks(path, rows, geometry, 40)
    assert batches == [] and first == rows[0]
    monkeypatch.setattr(ParquetHitsSource, "stream_whole", None)
    slow, _ = partition_chunks(path, rows, geometry, 40)
    assert_same_chunks(fast, slow)
    e0, e1 = cut_events
    assert concatenate_hits(fast).event_id.tolist() == hits.event_id[e0:e1].tolist()


def test_row_range_partition_fault_names_the_file_row(tmp_path, geometry, monkeypatch):
    hits, columns = clean_rows(geometry)
    rows = (int(hits.event_offsets[17]), int(hits.event_offsets[41]))
    bad = rows[1] - 2  # in the last, partial row group of the partition
    columns["time_ns"][bad] = np.nan
    path = _written(tmp_path / "h.parquet", columns)

    def error():
        with pytest.raises(InputError) as info:
            partition_chunks(path, rows, geometry, 40)
        return info

    fast = error()
    assert_input_error(fast, path, column="time_ns", row=bad, text="time is nan")
    monkeypatch.setattr(ParquetHitsSource, "stream_whole", None)
    assert str(error().value) == str(fast.value)
