"""Tests of the streaming reader eascal.io.iter_hits (Parquet and CSV inputs).

What is checked: the chunks concatenate to exactly what read_hits returns
(and to the hits written), whatever the chunk size and the batch size the
files are read with; a chunk never splits an event and is as full as the
next event allows; every validation error names the file and the row of the
fault when the fault lies in a later chunk or a later file; memory stays
bounded by the chunk size. Row numbers asserted are those where the test put
the fault (0-based rows of the file named).
"""

from __future__ import annotations

import gc
import tracemalloc

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from eascal import io
from eascal.io import chunks as io_chunks
from eascal.io import csvhits, formats
from eascal.io.validate import EventIdSet
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits

from helpers import assert_hits_equal, assert_input_error


# ---------------------------------------------------------------- helpers
@pytest.fixture
def geometry():
    # 12 detectors with ids 100..111, so that an index passed for an id fails.
    n = 12
    return ArrayGeometry(100 + np.arange(n), np.arange(n) * 4.0, np.zeros(n))


def random_hits(rng, n_events, geometry, *, max_hits=6, charge=True, ids="shuffled"):
    """Events of 1..max_hits hits on distinct detectors, built in the test."""
    counts = rng.integers(1, max_hits + 1, n_events)
    if ids == "shuffled":  # not monotonic: exercises the cross-chunk uniqueness check
        event_id = rng.permutation(10 * n_events)[:n_events] - 3 * n_events
    else:  # consecutive numbers, the common case
        event_id = np.arange(n_events) + 1000
    rows_id = np.repeat(event_id, counts)
    detector_index = np.concatenate([rng.permutation(len(geometry))[:c] for c in counts])
    time_ns = rng.normal(0.0, 100.0, counts.sum())
    q = rng.exponential(2.0, counts.sum()) if charge else None
    return Hits.from_rows(rows_id, detector_index, time_ns, q, n_detectors=len(geometry))



def concatenated(chunks) -> Hits:
    chunks = list(chunks)
    starts = np.cumsum([0] + [c.n_hits for c in chunks[:-1]])
    offsets = np.concatenate([c.event_offsets[:-1] + s for c, s in zip(chunks, starts)]
                             + [[sum(c.n_hits for c in chunks)]]).astype(np.int64)
    charge = None if chunks[0].charge is None else np.concatenate([c.charge for c in chunks])
    return Hits(offsets, np.concatenate([c.detector_index for c in chunks]),
                np.concatenate([c.time_ns for c in chunks]),
                np.concatenate([c.event_id for c in chunks]), charge)



def write_columns(path, row_group_size=None, **columns):
    """Write a Parquet file column by column, exactly as given (no checks)."""
    pq.write_table(pa.table(columns), path, row_group_size=row_group_size)
    return path


def hit_columns(hits, geometry):
    """The raw columns of a hits file for ``hits``, to be spoilt by a test."""
    return dict(event_id=np.repeat(hits.event_id, hits.hits_per_event()),
                detector_id=geometry.detector_id[hits.detector_index].astype(np.int32),
                time_ns=hits.time_ns.copy())


@pytest.fixture(params=[1, 5, 64], ids=lambda b: f"batch{b}")
def batch_rows(request, monkeypatch):
    """Rows read from the file at a time, small so that batches, row groups
    and chunks all end at different places."""
    monkeypatch.setattr(formats, "BATCH_ROWS", request.param)
    monkeypatch.setattr(csvhits, "_CSV_BATCH_ROWS", request.param)
    return request.param


# ============================================================ equivalence
@pytest.mark.parametrize("ids", ["shuffled", "consecutive"])
@pytest.mark.parametrize("chunk_hits", [1, 2, 7, 23, 100, 10**6])
def test_chunks_concatenate_to_read_hits(tmp_path, geometry, batch_rows, chunk_hits, ids):
    hits = random_hits(np.random.default_rng(chunk_hits), 60, geometry, ids=ids)
    path = tmp_path / "h.parquet"
    io.write_hits(hits, geometry, path, row_group_size=13)  # row groups end elsewhere too
    chunks = list(io.iter_hits(path, geometry, chunk_hits=chunk_hits))
    # Concatenation equal to the original: an event split across two chunks
    # would appear twice in event_id.
    assert_hits_equal(concatenated(chunks), hits)
    assert_hits_equal(io.read_hits(path, geometry), hits)


def test_chunks_are_whole_events_and_as_full_as_possible(tmp_path, geometry, batch_rows):
    rng = np.random.default_rng(11)
    hits = random_hits(rng, 200, geometry, max_hits=12)
    path = tmp_path / "h.parquet"
    io.write_hits(hits, geometry, path, row_group_size=50)
    chunk_hits = 20
    sizes = dict(zip(hits.event_id.tolist(), hits.hits_per_event().tolist()))
    chunks = list(io.iter_hits(path, geometry, chunk_hits=chunk_hits))
    for k, chunk in enumerate(chunks):
        # Each event of the chunk has all its hits.
        assert chunk.hits_per_event().tolist() == [sizes[e] for e in chunk.event_id.tolist()]
        assert chunk.n_hits <= chunk_hits
        if k + 1 < len(chunks):  # greedy: the next event would not have fitted
            assert chunk.n_hits + chunks[k + 1].hits_per_event()[0] > chunk_hits


def test_event_larger_than_a_chunk_is_a_chunk_of_its_own(tmp_path, geometry, batch_rows):
    # Events of 2, 12 and 3 hits with chunks of 5: the 12-hit event alone.
    counts = [2, 12, 3]
    detector_index = np.concatenate([np.arange(c) for c in counts])
    hits = Hits.from_rows(np.repeat([1, 2, 3], counts), detector_index,
                          np.arange(17.0), n_detectors=len(geometry))
    path = tmp_path / "h.parquet"
    io.write_hits(hits, geometry, path)
    chunks = list(io.iter_hits(path, geometry, chunk_hits=5))
    assert [c.event_id.tolist() for c in chunks] == [[1], [2], [3]]
    assert [c.n_hits for c in chunks] == counts


def split_into_files(hits, geometry, directory, cuts):
    directory.mkdir()
    bounds = [0, *cuts, hits.n_events]
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        mask = np.zeros(hits.n_events, dtype=bool)
        mask[a:b] = True
        io.write_hits(hits.select_events(mask), geometry, directory / f"part-{k:02d}.parquet",
                      row_group_size=7)


@pytest.mark.parametrize("chunk_hits", [1, 9, 40, 10**6])
def test_directory_chunks_span_files(tmp_path, geometry, batch_rows, chunk_hits):
    hits = random_hits(np.random.default_rng(5), 80, geometry)
    split_into_files(hits, geometry, tmp_path / "d", [1, 2, 30, 31, 79])
    chunks = list(io.iter_hits(tmp_path / "d", geometry, chunk_hits=chunk_hits))
    assert_hits_equal(concatenated(chunks), hits)
    for k, chunk in enumerate(chunks):
        assert chunk.n_hits <= chunk_hits or chunk.n_events == 1
        if k + 1 < len(chunks):  # filled across file boundaries as well
            assert chunk.n_hits + chunks[k + 1].hits_per_event()[0] > chunk_hits


def test_use_charge_false_and_charge_flag(tmp_path, geometry):
    hits = random_hits(np.random.default_rng(2), 10, geometry)
    io.write_hits(hits, geometry, tmp_path / "h.parquet")
    stream = io.iter_hits(tmp_path / "h.parquet", geometry, use_charge=False)
    assert not stream.has_charge and stream.format == "parquet"
    assert all(c.charge is None for c in stream)
    stream = io.iter_hits(tmp_path / "h.parquet", geometry)
    assert stream.has_charge
    assert all(c.charge is not None for c in stream)


def test_chunk_hits_must_be_positive(tmp_path, geometry):
    hits = random_hits(np.random.default_rng(2), 3, geometry)
    io.write_hits(hits, geometry, tmp_path / "h.parquet")
    with pytest.raises(ValueError, match="chunk_hits"):
        io.iter_hits(tmp_path / "h.parquet", geometry, chunk_hits=0)


def test_schema_errors_raise_at_the_call(tmp_path, geometry):
    path = write_columns(tmp_path / "h.parquet", event_id=np.array([1]), time_ns=np.array([0.0]))
    with pytest.raises(InputError) as info:
        io.iter_hits(path, geometry)  # no iteration needed
    assert_input_error(info, path, column="detector_id", text="missing column")


def test_stopping_early_closes_the_file(tmp_path, geometry):
    # A file left open would raise a ResourceWarning, an error under
    # filterwarnings=error, when the stream is collected.
    hits = random_hits(np.random.default_rng(3), 50, geometry)
    io.write_hits(hits, geometry, tmp_path / "h.parquet")
    with io.iter_hits(tmp_path / "h.parquet", geometry, chunk_hits=5) as stream:
        first = next(stream)
    assert first.n_hits <= 5
    with pytest.raises(StopIteration):
        next(stream)
    gc.collect()


def test_count_hits(tmp_path, geometry):
    hits = random_hits(np.random.default_rng(4), 30, geometry)
    split_into_files(hits, geometry, tmp_path / "d", [10])
    assert io.count_hits(tmp_path / "d") == hits.n_hits  # sum of the two files' metadata
    io.write_hits_csv(hits, geometry, tmp_path / "h.csv")
    assert io.count_hits(tmp_path / "h.csv") == hits.n_hits


# ========================================== errors in a later chunk or file
N_EVENTS = 40
BAD_EVENT = 33  # far beyond the first chunk of 6 hits


def faulty_file(tmp_path, geometry, column, value):
    """A file of consecutive events with one value spoilt in event BAD_EVENT;
    returns the path and the row of the fault."""
    hits = random_hits(np.random.default_rng(8), N_EVENTS, geometry, charge=False,
                       ids="consecutive")
    columns = {k: v.tolist() for k, v in hit_columns(hits, geometry).items()}
    row = int(hits.event_offsets[BAD_EVENT]) + hits.hits_per_event()[BAD_EVENT] - 1
    if column == "event_id" and value == "earlier":
        value = columns["event_id"][0]  # the first event comes back
    if column == "detector_id" and value == "same":
        # The last hit of the event on the detector of its first hit; a
        # one-hit event gets a second hit first.
        value = columns["detector_id"][int(hits.event_offsets[BAD_EVENT])]
        if hits.hits_per_event()[BAD_EVENT] == 1:
            row += 1
            for name in columns:
                columns[name].insert(row, columns[name][row - 1])
    columns[column][row] = value
    types = dict(event_id=pa.int64(), detector_id=pa.int32(), time_ns=pa.float64())
    path = write_columns(tmp_path / "h.parquet", row_group_size=5,
                         **{k: pa.array(v, types[k]) for k, v in columns.items()})
    return path, row


ROW_FAULTS = [
    # (column, value put at the fault's row, words of the message)
    ("event_id", None, "null"),
    ("detector_id", None, "null"),
    ("time_ns", None, "null"),
    ("detector_id", 99, "detector_id 99 is not in the geometry"),
    ("time_ns", np.nan, "time is nan"),
    ("time_ns", np.inf, "time is inf"),
    ("event_id", "earlier", "not contiguous"),
    ("detector_id", "same", "detector hit twice"),
]


@pytest.mark.parametrize("chunk_hits", [6, 10**6])
@pytest.mark.parametrize("column, value, words", ROW_FAULTS)
def test_fault_in_a_later_chunk_names_its_row(tmp_path, geometry, batch_rows, chunk_hits,
                                              column, value, words):
    path, row = faulty_file(tmp_path, geometry, column, value)
    with pytest.raises(InputError) as info:
        for _ in io.iter_hits(path, geometry, chunk_hits=chunk_hits):
            pass
    assert_input_error(info, path, column=column, row=row, text=words)
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, column=column, row=row, text=words)


def test_chunks_before_the_fault_are_yielded(tmp_path, geometry):
    path, row = faulty_file(tmp_path, geometry, "time_ns", np.nan)
    seen = 0
    with pytest.raises(InputError):
        for chunk in io.iter_hits(path, geometry, chunk_hits=6):
            seen += chunk.n_hits
    assert 0 < seen <= row  # the rows before the fault came out in whole events


def test_nan_charge_in_a_later_chunk(tmp_path, geometry, batch_rows):
    hits = random_hits(np.random.default_rng(1), 30, geometry)
    columns = hit_columns(hits, geometry)
    charge = hits.charge.copy()
    charge[hits.n_hits - 2] = np.nan
    path = write_columns(tmp_path / "h.parquet", **columns, charge=charge)
    with pytest.raises(InputError) as info:
        list(io.iter_hits(path, geometry, chunk_hits=4))
    assert_input_error(info, path, column="charge", row=hits.n_hits - 2, text="charge is nan")


def test_event_id_beyond_int64_in_a_later_batch(tmp_path, geometry, batch_rows):
    event_id = pa.array([1, 1, 2, 3, 4, 5, 2**64 - 1], pa.uint64())
    path = write_columns(tmp_path / "h.parquet", event_id=event_id,
                         detector_id=np.array([100, 101, 100, 100, 100, 100, 100]),
                         time_ns=np.zeros(7))
    with pytest.raises(InputError) as info:
        list(io.iter_hits(path, geometry, chunk_hits=2))
    assert_input_error(info, path, column="event_id", row=6, text="does not fit int64")


@pytest.mark.parametrize("ids", ["shuffled", "consecutive"])
def test_event_coming_back_many_chunks_later(tmp_path, geometry, batch_rows, ids):
    # The uniqueness check across chunks, with shuffled ids (sorted arrays)
    # and consecutive ones (ranges): the first event comes back at the end.
    hits = random_hits(np.random.default_rng(9), 50, geometry, charge=False, ids=ids)
    columns = hit_columns(hits, geometry)
    first = int(hits.event_offsets[1])  # the hits of event 0
    columns = {k: np.concatenate([v, v[:first]]) for k, v in columns.items()}
    path = write_columns(tmp_path / "h.parquet", **columns)
    with pytest.raises(InputError) as info:
        list(io.iter_hits(path, geometry, chunk_hits=3))
    assert_input_error(info, path, column="event_id", row=hits.n_hits, text="not contiguous")


def test_directory_fault_in_a_later_file(tmp_path, geometry, batch_rows):
    hits = random_hits(np.random.default_rng(6), 30, geometry, charge=False)
    split_into_files(hits, geometry, tmp_path / "d", [10, 20])
    bad = hit_columns(hits.select_events(np.arange(30) >= 20), geometry)
    bad["detector_id"][7] = 42
    write_columns(tmp_path / "d" / "part-02.parquet", **bad)
    with pytest.raises(InputError) as info:
        list(io.iter_hits(tmp_path / "d", geometry, chunk_hits=4))
    assert_input_error(info, tmp_path / "d" / "part-02.parquet", column="detector_id", row=7,
                       text="42 is not in the geometry")


def test_directory_event_split_across_files_with_small_chunks(tmp_path, geometry, batch_rows):
    d = tmp_path / "d"
    d.mkdir()
    # Event 7 ends part-0 (rows 3-4) and goes on at row 0 of part-1.
    write_columns(d / "part-0.parquet", event_id=np.array([5, 5, 6, 7, 7]),
                  detector_id=np.array([100, 101, 100, 100, 101]), time_ns=np.zeros(5))
    write_columns(d / "part-1.parquet", event_id=np.array([7, 8]),
                  detector_id=np.array([102, 100]), time_ns=np.zeros(2))
    with pytest.raises(InputError) as info:
        list(io.iter_hits(d, geometry, chunk_hits=2))
    assert_input_error(info, d / "part-1.parquet", column="event_id", row=0,
                       text="event_id 7 continues the last event of part-0.parquet")


def test_directory_event_id_in_two_files_with_small_chunks(tmp_path, geometry, batch_rows):
    d = tmp_path / "d"
    d.mkdir()
    # Event 6 is rows 2-3 of a.parquet and row 3 of c.parquet.
    write_columns(d / "a.parquet", event_id=np.array([5, 5, 6, 6, 9]),
                  detector_id=np.array([100, 101, 100, 101, 100]), time_ns=np.zeros(5))
    write_columns(d / "b.parquet", event_id=np.array([10]), detector_id=np.array([100]),
                  time_ns=np.zeros(1))
    write_columns(d / "c.parquet", event_id=np.array([11, 12, 13, 6]),
                  detector_id=np.array([100, 100, 100, 100]), time_ns=np.zeros(4))
    with pytest.raises(InputError) as info:
        list(io.iter_hits(d, geometry, chunk_hits=1))
    assert_input_error(info, d / "c.parquet", column="event_id", row=3,
                       text="event_id 6 is also in a.parquet (row 2)")


def test_corrupt_data_page_is_an_input_error(tmp_path, geometry):
    hits = random_hits(np.random.default_rng(7), 200, geometry, charge=False)
    path = tmp_path / "h.parquet"
    io.write_hits(hits, geometry, path, row_group_size=50)
    data = bytearray(path.read_bytes())
    # Overwrite the middle of the data (the footer, at the end, stays intact).
    middle = len(data) // 2
    data[middle - 200:middle + 200] = b"\xff" * 400
    path.write_bytes(bytes(data))
    with pytest.raises(InputError) as info:
        list(io.iter_hits(path, geometry, chunk_hits=10))
    assert_input_error(info, path)


# ======================================================== event-id registry
def test_event_id_set_agrees_with_a_python_set():
    # The registry against the obvious model, on a mix of consecutive runs
    # (kept as ranges), sparse blocks (sorted arrays, merged) and repeats.
    rng = np.random.default_rng(12)
    registry, model = EventIdSet(), set()
    pool = rng.permutation(np.arange(-5000, 5000))
    used = 0
    for step in range(200):
        if step % 3 == 0:
            start = int(rng.integers(10**6, 10**7)) + 10**4 * step
            block = np.arange(start, start + int(rng.integers(1, 50)))
        else:
            block = pool[used:used + int(rng.integers(1, 40))]
            used += block.size
        probe = np.concatenate([block, rng.choice(pool, 5), [start]])
        first = registry.first_member(probe)
        expected = next((i for i, v in enumerate(probe.tolist()) if v in model), -1)
        assert first == expected
        if registry.first_member(block) == -1 and len(set(block.tolist()) & model) == 0:
            registry.add(block)
            model.update(block.tolist())
    assert registry.nbytes <= 8 * len(model) + 16 * 200  # at most 8 B an id, plus ranges


def test_event_id_set_consecutive_ids_cost_nothing():
    registry = EventIdSet()
    for start in range(0, 10**6, 1000):
        registry.add(np.arange(start, start + 1000))
    assert registry.nbytes == 16  # one range
    assert registry.first_member(np.array([10**6, 999_999])) == 1


# ================================================================ memory
def warm_up(tmp_path, geometry):
    """Read a tiny file first, so that loading the numba kernel (tens of MB
    of compiler objects on first use) is not counted as reading."""
    io.write_hits(random_hits(np.random.default_rng(0), 3, geometry), geometry,
                  tmp_path / "warm.parquet")
    io.read_hits(tmp_path / "warm.parquet", geometry)


def test_memory_is_bounded_by_the_chunk(tmp_path, geometry, monkeypatch):
    # 2**20 hits; chunks of 2**15. The numpy memory the reader allocates must
    # stay within a few chunks: a pending batch and the rows of the event
    # straddling it (≤ chunk + batch rows of 8+8+4+8+8 bytes), the piece being
    # built and the chunk handed out (28 bytes a hit each), so ≤ ~130 bytes
    # × chunk_hits; the whole file would be 28 MiB. Arrow's own memory is
    # bounded by reading batches (no whole-file reads, checked by the spies).
    rng = np.random.default_rng(13)
    n_events, per_event = 2**17, 8
    detector_index = np.argsort(rng.random((n_events, len(geometry))), axis=1)[:, :per_event]
    hits = Hits(np.arange(0, n_events * per_event + 1, per_event, dtype=np.int64),
                detector_index.ravel().astype(np.int32), rng.normal(0, 100, n_events * per_event),
                np.arange(n_events, dtype=np.int64), rng.exponential(1.0, n_events * per_event))
    path = tmp_path / "h.parquet"
    io.write_hits(hits, geometry, path, row_group_size=2**16)
    chunk_hits = 2**15

    def no_whole_reads(*args, **kwargs):
        raise AssertionError("the streaming reader must read batches only")

    batch_sizes = []
    original = pq.ParquetFile.iter_batches

    def spy(self, *args, **kwargs):
        batch_sizes.append(kwargs.get("batch_size"))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(pq.ParquetFile, "read", no_whole_reads)
    monkeypatch.setattr(pq.ParquetFile, "read_row_group", no_whole_reads)
    monkeypatch.setattr(pq.ParquetFile, "iter_batches", spy)
    warm_up(tmp_path, geometry)
    batch_sizes.clear()
    tracemalloc.start()
    try:
        n = 0
        for chunk in io.iter_hits(path, geometry, chunk_hits=chunk_hits):
            assert chunk.n_hits <= chunk_hits
            n += chunk.n_hits
            del chunk
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert n == hits.n_hits
    assert batch_sizes == [chunk_hits]
    assert peak < 130 * chunk_hits + 2**20, peak  # ~5 MiB, against 28 MiB for the file


def test_read_hits_peak_is_result_plus_one_chunk(tmp_path, geometry, monkeypatch):
    # read_hits fills columns allocated once: its numpy peak is the result
    # plus the working memory of one chunk (as above), not twice the result
    # (which gathering the chunks and concatenating them would cost).
    rng = np.random.default_rng(14)
    n_events, per_event = 2**16, 8
    detector_index = np.argsort(rng.random((n_events, len(geometry))), axis=1)[:, :per_event]
    hits = Hits(np.arange(0, n_events * per_event + 1, per_event, dtype=np.int64),
                detector_index.ravel().astype(np.int32), rng.normal(0, 100, n_events * per_event),
                rng.permutation(n_events).astype(np.int64))
    path = tmp_path / "h.parquet"
    io.write_hits(hits, geometry, path, row_group_size=2**15)
    chunk_hits = 2**14
    monkeypatch.setattr(io_chunks, "_READ_CHUNK_HITS", chunk_hits)
    warm_up(tmp_path, geometry)
    tracemalloc.start()
    try:
        back = io.read_hits(path, geometry)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert_hits_equal(back, hits)
    # Shuffled ids: the uniqueness check keeps 8 bytes an event, twice while merging.
    bound = back.nbytes + 130 * chunk_hits + 16 * n_events + 2**20
    assert peak < bound, (peak, back.nbytes)
    assert peak < 1.5 * back.nbytes  # far from the 2× of a concatenation
