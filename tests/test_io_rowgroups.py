"""Tests of read_hits' row-group reader (ParquetHitsSource.read_whole) and its
kernel (eascal.kernels.validate.check_hit_rows).

What is checked: the kernel agrees with a plain NumPy version of it on clean
rows; each of its checks returns its fault code at the row where the test
put the fault; the reader gives bit for bit the hits of the batch reader
(iter_hits' path), and returns None (so that read_hits words the error
through the batch reader) on every fault, including those only the whole
input shows (an event id repeated, an event split across files); read_hits
then gives the batch reader's message.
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
from eascal.io.validate import DetectorLookup
from eascal.kernels import validate as kernel

from helpers import assert_hits_equal


@pytest.fixture
def geometry():
    # ids 100..111: an index passed for an id fails
    n = 12
    return ArrayGeometry(100 + np.arange(n), np.arange(n) * 4.0, np.zeros(n))


def random_hits(rng, n_events, geometry, charge=True):
    per_event = rng.integers(1, len(geometry) + 1, n_events)
    detector_index = np.concatenate([rng.permutation(len(geometry))[:k] for k in per_event])
    offsets = np.concatenate(([0], np.cumsum(per_event))).astype(np.int64)
    n = int(offsets[-1])
    return Hits(offsets, detector_index.astype(np.int32), rng.normal(0.0, 50.0, n),
                rng.permutation(10 * n_events)[:n_events].astype(np.int64) + 5,
                rng.exponential(2.0, n) if charge else None)


def rows_of(hits, geometry):
    """(event_id, detector_id, time_ns, charge) per row, as a file holds them."""
    event = np.repeat(hits.event_id, np.diff(hits.event_offsets))
    return event, geometry.detector_id[hits.detector_index], hits.time_ns, hits.charge


def run_kernel(event_id, detector_id, time_ns, charge, geometry, state=None):
    """One call of check_hit_rows on fresh outputs: (fault, row, outputs)."""
    n = event_id.size
    base, dense, sorted_ids, order = DetectorLookup(geometry).tables()
    out = dict(index=np.full(n, -7, np.int32), time=np.zeros(n),
               charge=np.zeros(n if charge is not None else 0),
               starts=np.zeros(n, np.int64), ids=np.zeros(n, np.int64),
               state=kernel.new_state() if state is None else state,
               last=np.full(len(geometry), -1, np.int64),
               ints=np.zeros(4, np.int64), floats=np.zeros(4))
    fault, row = kernel.check_hit_rows(
        event_id, detector_id, time_ns, np.zeros(0) if charge is None else charge, base, dense,
        sorted_ids, order, out["index"], out["time"], out["charge"], 0, out["starts"],
        out["ids"], out["state"], out["last"], out["ints"], out["floats"])
    return fault, row, out


def batch_read(path, geometry, use_charge=True):
    """What read_hits returned before the row-group reader: the chunks of iter_hits."""
    return concatenate_hits(list(io.iter_hits(path, geometry, use_charge=use_charge)))


# ================================================================= kernel
@pytest.mark.parametrize("span", ["dense", "sorted"])
def test_kernel_agrees_with_numpy_on_clean_rows(span):
    rng = np.random.default_rng(1)
    # A span of ids wider than DENSE_LOOKUP_SPAN makes the kernel search the sorted ids.
    ids = np.arange(12) * (1 if span == "dense" else 10**7) + 100
    geometry = ArrayGeometry(rng.permutation(ids), np.arange(12.0), np.zeros(12))
    hits = random_hits(rng, 300, geometry)
    event, detector, time, charge = rows_of(hits, geometry)
    fault, row, out = run_kernel(event, detector, time, charge, geometry)
    assert (fault, row) == (kernel.CLEAN, -1)
    # NumPy: index by searching the ids; events where the id changes.
    np.testing.assert_array_equal(out["index"], hits.detector_index)
    np.testing.assert_array_equal(out["time"], time)
    np.testing.assert_array_equal(out["charge"], charge)
    n_events = int(out["state"][kernel.N_EVENTS])
    starts = np.flatnonzero(np.concatenate(([True], event[1:] != event[:-1])))
    np.testing.assert_array_equal(out["starts"][:n_events], starts)
    np.testing.assert_array_equal(out["ids"][:n_events], event[starts])
    assert out["ints"].tolist() == [event.min(), event.max(), detector.min(), detector.max()]
    assert out["floats"].tolist() == [time.min(), time.max(), charge.min(), charge.max()]
    # The ids were drawn in random order: not increasing.
    assert out["state"][kernel.INCREASING] == 0


@pytest.mark.parametrize("fault", ["unknown", "nan_time", "inf_time", "nan_charge", "duplicate"])
def test_kernel_reports_each_fault_at_its_row(geometry, fault):
    event = np.array([7, 7, 7, 8, 8, 9], dtype=np.int64)
    detector = np.array([100, 101, 102, 100, 103, 104], dtype=np.int32)
    time = np.arange(6.0)
    charge = np.ones(6)
    row = 4
    if fault == "unknown":
        detector[row], code = 99, kernel.UNKNOWN_DETECTOR
    elif fault == "nan_time":
        time[row], code = np.nan, kernel.NOT_FINITE_TIME
    elif fault == "inf_time":
        time[row], code = np.inf, kernel.NOT_FINITE_TIME
    elif fault == "nan_charge":
        charge[row], code = np.nan, kernel.NOT_FINITE_CHARGE
    else:
        detector[row], code = 100, kernel.DUPLICATE_HIT  # detector 100 again in event 8
    assert run_kernel(event, detector, time, charge, geometry)[:2] == (code, row)


def test_kernel_same_detector_in_the_next_event_is_no_duplicate(geometry):
    event = np.array([7, 8, 9], dtype=np.int64)
    detector = np.full(3, 105, dtype=np.int64)
    assert run_kernel(event, detector, np.zeros(3), None, geometry)[:2] == (kernel.CLEAN, -1)


def test_kernel_state_carries_events_across_blocks_and_not_across_files(geometry):
    event = np.array([7, 7], dtype=np.int64)
    detector = np.array([100, 101], dtype=np.int64)
    state = kernel.new_state()
    run_kernel(event[:1], detector[:1], np.zeros(1), None, geometry, state)
    # The next block continues event 7: no new event.
    run_kernel(event[1:], detector[1:], np.zeros(1), None, geometry, state)
    assert state[kernel.N_EVENTS] == 1 and state[kernel.INCREASING] == 1
    # A new file starts a new event even with the same id, and the ids no longer increase.
    state[kernel.HAS_LAST] = 0
    run_kernel(event[1:], detector[1:], np.zeros(1), None, geometry, state)
    assert state[kernel.N_EVENTS] == 2 and state[kernel.INCREASING] == 0


def test_dense_lookup_table_maps_as_the_searched_one(geometry):
    base, dense, sorted_ids, order = DetectorLookup(geometry).tables()
    ids = np.arange(90, 120)
    known = (ids >= 100) & (ids <= 111)
    np.testing.assert_array_equal(dense[ids[known] - base], ids[known] - 100)
    assert base == 100 and dense.size == 12
    assert DetectorLookup(ArrayGeometry([0, 2**40], [0.0, 1.0], [0.0, 0.0])).tables()[1].size == 0


# ============================================================ the reader
def write_plain(path, hits, geometry, *, row_group_size=None, charge_type=None, id_type=None):
    event, detector, time, charge = rows_of(hits, geometry)
    columns = {"event_id": event if id_type is None else event.astype(id_type),
               "detector_id": detector, "time_ns": time}
    if charge is not None:
        columns["charge"] = charge if charge_type is None else np.round(charge).astype(charge_type)
    pq.write_table(pa.table(columns), path, row_group_size=row_group_size)


@pytest.mark.parametrize("layout", ["eascal", "plain", "int_charge", "uint8_ids", "no_charge"])
def test_row_group_reader_gives_the_batch_readers_hits_bit_for_bit(tmp_path, geometry, layout):
    rng = np.random.default_rng(2)
    hits = random_hits(rng, 2000, geometry, charge=layout != "no_charge")
    path = tmp_path / "h.parquet"
    if layout == "eascal":
        io.write_hits(hits, geometry, path, row_group_size=1000)
    else:
        ids = np.uint8 if layout == "uint8_ids" else None
        if ids:  # 200 events, their ids within uint8
            n = int(hits.event_offsets[200])
            hits = Hits(hits.event_offsets[:201], hits.detector_index[:n], hits.time_ns[:n],
                        np.arange(200) + 5, hits.charge[:n])
        write_plain(path, hits, geometry, row_group_size=777,
                    charge_type=np.int16 if layout == "int_charge" else None, id_type=ids)
    source = ParquetHitsSource(path)
    fast = source.read_whole(DetectorLookup(geometry), source.with_charge(True), len(geometry))
    assert fast is not None
    expected = batch_read(path, geometry)
    assert_hits_equal(fast, expected)
    assert fast.detector_index.dtype == expected.detector_index.dtype
    assert_hits_equal(io.read_hits(path, geometry), expected)


def test_row_group_reader_reads_a_directory_in_name_order(tmp_path, geometry):
    rng = np.random.default_rng(3)
    hits = random_hits(rng, 600, geometry)
    a, b = hits.event_offsets[300], hits.n_hits
    io.write_hits(Hits(hits.event_offsets[:301], hits.detector_index[:a], hits.time_ns[:a],
                       hits.event_id[:300], hits.charge[:a]), geometry, tmp_path / "p-1.parquet",
                  row_group_size=500)
    io.write_hits(Hits(hits.event_offsets[300:] - a, hits.detector_index[a:b],
                       hits.time_ns[a:b], hits.event_id[300:], hits.charge[a:b]), geometry,
                  tmp_path / "p-2.parquet", row_group_size=500)
    source = ParquetHitsSource(tmp_path)
    fast = source.read_whole(DetectorLookup(geometry), True, len(geometry))
    assert_hits_equal(fast, hits)


def faulty_inputs(tmp_path, geometry):
    """Inputs each with one fault: {name: path}."""
    rows = {"event_id": [1, 1, 2, 2], "detector_id": [100, 101, 100, 102],
            "time_ns": [0.0, 1.0, 2.0, 3.0]}
    out = {}

    def write(name, **change):
        path = tmp_path / f"{name}.parquet"
        table = {**rows, **change}
        pq.write_table(pa.table(table), path, row_group_size=2)
        out[name] = path

    write("unknown_detector", detector_id=[100, 101, 100, 99])
    write("nan_time", time_ns=[0.0, 1.0, np.nan, 3.0])
    write("duplicate_hit", detector_id=[100, 100, 100, 102])
    write("not_contiguous", event_id=[1, 2, 1, 3])
    write("null_time", time_ns=pa.array([0.0, None, 2.0, 3.0]))
    write("uint64_id", event_id=pa.array([1, 1, 2**63, 2**63], pa.uint64()))
    split = tmp_path / "split"
    split.mkdir()
    pq.write_table(pa.table({k: v[:3] for k, v in rows.items()}), split / "a.parquet")
    pq.write_table(pa.table({k: v[3:] for k, v in rows.items()}), split / "b.parquet")
    out["split_across_files"] = split
    return out


def test_row_group_reader_gives_up_on_every_fault_and_read_hits_words_it(tmp_path, geometry):
    for name, path in faulty_inputs(tmp_path, geometry).items():
        source = ParquetHitsSource(path)
        assert source.read_whole(DetectorLookup(geometry), False, len(geometry)) is None, name
        with pytest.raises(InputError) as batch:
            batch_read(path, geometry)
        with pytest.raises(InputError) as read:
            io.read_hits(path, geometry)
        assert str(read.value) == str(batch.value), name


def test_row_group_reader_gives_up_when_the_footer_statistics_disagree(tmp_path, geometry,
                                                                       monkeypatch):
    # A file whose decoded values do not reach its statistics' min and max:
    # the statistics of another file, spliced in by DecodedCheck's bounds.
    rng = np.random.default_rng(4)
    hits = random_hits(rng, 50, geometry)
    path = tmp_path / "h.parquet"
    io.write_hits(hits, geometry, path)
    source = ParquetHitsSource(path)
    from eascal.io import parquet_integrity

    original = parquet_integrity.DecodedCheck.__init__

    def widened(self, *args, **kwargs):
        original(self, *args, **kwargs)
        self.bounds["time_ns"][0].high = float(hits.time_ns.max()) + 1.0

    monkeypatch.setattr(parquet_integrity.DecodedCheck, "__init__", widened)
    assert source.read_whole(DetectorLookup(geometry), True, len(geometry)) is None
    with pytest.raises(InputError, match="row group 0: decoded values span"):
        io.read_hits(path, geometry)


def test_row_groups_read_ahead_in_threads_each_on_its_own_reader(tmp_path, geometry):
    # A pyarrow ParquetFile read by two threads at once can crash the process:
    # two row groups decoded ahead on one reader segfaulted in the bit-for-bit
    # tests above (3 runs of 3). Here many row groups are read ten times, two
    # reads in flight all along; every read must give the hits written. (A
    # race: this test alone does not reproduce the crash every time.)
    rng = np.random.default_rng(5)
    hits = random_hits(rng, 2000, geometry)
    path = tmp_path / "h.parquet"
    write_plain(path, hits, geometry, row_group_size=777)
    for _ in range(10):
        assert_hits_equal(io.read_hits(path, geometry), hits)
