"""Tests of eascal.io: round trips, every validation error, atomic outputs.

Row numbers asserted below are 0-based data rows (the convention of
eascal.io): for a CSV, row N is line N + 2 of the file; for Parquet, the N-th
row. Each one is the row where the test itself put the fault.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from eascal import io
from eascal.io import csvhits
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits

from helpers import assert_hits_equal, assert_input_error


# ---------------------------------------------------------------- helpers

def write_table(path, **columns):
    """Write a Parquet file column by column, exactly as given (no checks)."""
    pq.write_table(pa.table(columns), path)
    return path


@pytest.fixture
def geometry():
    # Ids 10..13 differ from the indices 0..3, so a mix-up cannot pass.
    return ArrayGeometry([10, 11, 12, 13], [0.0, 4.0, 0.0, 4.0], [0.0, 0.0, 4.0, 4.0],
                         [0.0, 0.5, -0.25, 1.0])


def small_hits(geometry, *, charge=True):
    """Three events of 2, 3 and 1 hits, built by hand."""
    event_id = [7, 7, 3, 3, 3, 100]
    detector_id = [10, 12, 11, 10, 13, 12]
    time_ns = [0.1, -2.5, 1e4 + 1.0 / 3.0, 0.0, 7.25, -1e-9]
    q = [1.0, 2.5, 0.0, 3.0, 1e6, 0.125] if charge else None
    return Hits.from_rows(event_id, geometry.index_of(detector_id), time_ns, q,
                          n_detectors=len(geometry))


def good_hit_columns():
    """Valid raw columns of a hits file for the ``geometry`` fixture."""
    return dict(event_id=np.array([1, 1, 2, 2, 2], dtype=np.int64),
                detector_id=np.array([10, 11, 10, 12, 13], dtype=np.int32),
                time_ns=np.array([0.0, 1.0, 2.0, 3.0, 4.0]))



def listing(directory):
    return sorted(p.name for p in Path(directory).iterdir())


# ========================================================= atomic_output
def test_atomic_output_replaces_target_and_leaves_no_temp(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with io.atomic_output(target) as temp:
        assert temp.parent == tmp_path
        assert temp.name.startswith(".out.txt.tmp-")
        temp.write_text("new")
        assert target.read_text() == "old"  # nothing visible before the block ends
    assert target.read_text() == "new"
    assert listing(tmp_path) == ["out.txt"]


@pytest.mark.parametrize("exception", [RuntimeError("boom"), KeyboardInterrupt(),
                                       OSError(errno.ENOSPC, "No space left on device")])
def test_atomic_output_leaves_nothing_when_block_raises(tmp_path, exception):
    target = tmp_path / "out.txt"
    with pytest.raises(type(exception)):
        with io.atomic_output(target) as temp:
            temp.write_text("partial")
            raise exception
    assert listing(tmp_path) == []


def test_atomic_output_keeps_old_target_when_block_raises(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with io.atomic_output(target) as temp:
            temp.write_text("partial")
            raise KeyboardInterrupt
    assert target.read_text() == "old"
    assert listing(tmp_path) == ["out.txt"]


def test_atomic_output_under_missing_directory(tmp_path):
    target = tmp_path / "no_such_dir" / "out.txt"
    with pytest.raises(InputError) as info:
        with io.atomic_output(target):
            pytest.fail("the block must not run")
    assert_input_error(info, target, text="cannot write here: directory")
    assert listing(tmp_path) == []


def test_atomic_output_under_regular_file(tmp_path):
    # A regular file used as a directory fails for every user, root included.
    (tmp_path / "plain").write_text("x")
    target = tmp_path / "plain" / "out.txt"
    with pytest.raises(InputError) as info:
        with io.atomic_output(target):
            pytest.fail("the block must not run")
    assert_input_error(info, target, text="is not a directory")


def test_atomic_output_onto_existing_directory(tmp_path):
    (tmp_path / "sub").mkdir()
    with pytest.raises(InputError) as info:
        with io.atomic_output(tmp_path / "sub"):
            pytest.fail("the block must not run")
    assert_input_error(info, tmp_path / "sub", text="cannot write here")


def test_atomic_output_in_read_only_directory(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes into a 0o500 directory; the regular-file variant covers root")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        with pytest.raises(InputError) as info:
            with io.atomic_output(locked / "out.txt"):
                pytest.fail("the block must not run")
        assert_input_error(info, locked / "out.txt", text="cannot write here")
        assert listing(locked) == []
    finally:
        locked.chmod(0o700)


def test_atomic_outputs_renames_all_on_success(tmp_path):
    targets = [tmp_path / f"f{i}.txt" for i in range(4)]
    with io.atomic_outputs(targets) as temps:
        assert len(temps) == 4
        for i, temp in enumerate(temps):
            temp.write_text(str(i))
        assert not any(t.exists() for t in targets)
    assert [t.read_text() for t in targets] == ["0", "1", "2", "3"]
    assert listing(tmp_path) == ["f0.txt", "f1.txt", "f2.txt", "f3.txt"]


@pytest.mark.parametrize("exception", [RuntimeError("boom"), KeyboardInterrupt()])
def test_atomic_outputs_all_or_nothing(tmp_path, exception):
    targets = [tmp_path / f"f{i}.txt" for i in range(4)]
    targets[2].write_text("old")
    with pytest.raises(type(exception)):
        with io.atomic_outputs(targets) as temps:
            for temp in temps[:3]:
                temp.write_text("new")
            raise exception
    assert listing(tmp_path) == ["f2.txt"]
    assert targets[2].read_text() == "old"


def test_atomic_outputs_unwritable_target_leaves_no_temp(tmp_path):
    targets = [tmp_path / "a.txt", tmp_path / "missing" / "b.txt"]
    with pytest.raises(InputError) as info:
        with io.atomic_outputs(targets):
            pytest.fail("the block must not run")
    assert_input_error(info, targets[1], text="cannot write here")
    assert listing(tmp_path) == []


# ============================================================== geometry
def test_geometry_round_trip_is_bit_exact_with_z(tmp_path):
    rng = np.random.default_rng(1)
    ids = rng.permutation(1000)[:50] - 300  # negative ids too
    x, y, z = rng.normal(0, 100, (3, 50))
    x[0], y[0], z[0] = 0.1 + 0.2, -0.0, 5e-324  # awkward float64s
    geometry = ArrayGeometry(ids, x, y, z)
    io.write_geometry(geometry, tmp_path / "g.csv")
    back = io.read_geometry(tmp_path / "g.csv")
    assert (tmp_path / "g.csv").read_text().splitlines()[0] == "detector_id,x,y,z"
    np.testing.assert_array_equal(back.detector_id, ids)
    for name, v in (("x", x), ("y", y), ("z", z)):
        assert getattr(back, name).tobytes() == v.tobytes(), name
    assert listing(tmp_path) == ["g.csv"]


def test_geometry_without_z_extra_columns_any_order(tmp_path):
    path = tmp_path / "g.csv"
    path.write_text("\ufeffname, y ,detector_id,x\nA,2.5,7,1.0\nB,-1,9,3e2\n\n")
    g = io.read_geometry(path)
    np.testing.assert_array_equal(g.detector_id, [7, 9])
    np.testing.assert_array_equal(g.x, [1.0, 300.0])
    np.testing.assert_array_equal(g.y, [2.5, -1.0])
    np.testing.assert_array_equal(g.z, [0.0, 0.0])  # absent z → 0 (docs/conventions.md §5)


GEOMETRY_ERRORS = [
    # (file text, column, row, words of the message); the row is where the text puts the fault
    ("", None, None, "empty file"),
    ("detector_id,x,y\n", None, None, "no data rows"),
    ("detector_id,x\n1,2\n", "y", None, "missing column"),
    ("detector_id,x,x,y\n1,2,3,4\n", "x", None, "twice"),
    ("detector_id,x,y\n1,0,0\nabc,1,1\n", "detector_id", 1, "'abc' is not an integer"),
    ("detector_id,x,y\n1,0,0\n2.0,1,1\n", "detector_id", 1, "not an integer"),
    ("detector_id,x,y\n1,0,0\n2,1,1\n3,east,1\n", "x", 2, "'east' is not a number"),
    ("detector_id,x,y\n1,0,0\n2,nan,1\n", "x", 1, "not a finite number"),
    ("detector_id,x,y,z\n1,0,0,0\n2,1,1,inf\n", "z", 1, "not a finite number"),
    ("detector_id,x,y\n1,0,\n", "y", 0, "is empty"),
    ("detector_id,x,y\n1,0,0\n2,1\n", None, 1, "2 fields where the header has 3"),
    ("detector_id,x,y\n5,0,0\n6,1,1\n5,2,2\n", "detector_id", 2, "rows 0 and 2"),
]


@pytest.mark.parametrize("text, column, row, words", GEOMETRY_ERRORS)
def test_read_geometry_errors(tmp_path, text, column, row, words):
    path = tmp_path / "geometry.csv"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        io.read_geometry(path)
    assert_input_error(info, path, column=column, row=row, text=words)


def test_read_geometry_missing_file_and_directory(tmp_path):
    with pytest.raises(InputError) as info:
        io.read_geometry(tmp_path / "nope.csv")
    assert_input_error(info, tmp_path / "nope.csv", text="no such file")
    with pytest.raises(InputError) as info:
        io.read_geometry(tmp_path)
    assert_input_error(info, tmp_path, text="is a directory")


def test_read_geometry_not_utf8(tmp_path):
    path = tmp_path / "g.csv"
    path.write_bytes(b"detector_id,x,y\n1,\xff\xfe,0\n")
    with pytest.raises(InputError) as info:
        io.read_geometry(path)
    assert_input_error(info, path, text="not a UTF-8 text file")


# ================================================================== hits
@pytest.mark.parametrize("charge", [True, False])
def test_hits_round_trip(tmp_path, geometry, charge):
    hits = small_hits(geometry, charge=charge)
    path = tmp_path / "hits.parquet"
    # row_group_size 4 cuts the event of 3 hits across two row groups.
    io.write_hits(hits, geometry, path, row_group_size=4)
    assert pq.ParquetFile(path).metadata.num_row_groups == 2  # ceil(6 / 4)
    assert_hits_equal(io.read_hits(path, geometry), hits)
    assert listing(tmp_path) == ["hits.parquet"]


def test_hits_file_layout(tmp_path, geometry):
    hits = small_hits(geometry)
    path = tmp_path / "hits.parquet"
    io.write_hits(hits, geometry, path)
    table = pq.read_table(path)
    assert table.schema.names == ["event_id", "detector_id", "time_ns", "charge"]
    assert [f.type for f in table.schema] == [pa.int64(), pa.int32(), pa.float64(), pa.float64()]
    # The rows of small_hits, as written there by hand: ids, not indices.
    assert table.column("event_id").to_pylist() == [7, 7, 3, 3, 3, 100]
    assert table.column("detector_id").to_pylist() == [10, 12, 11, 10, 13, 12]


def test_hits_detector_id_int64_when_ids_do_not_fit_int32(tmp_path):
    big = ArrayGeometry([2**40, 2**40 + 1], [0.0, 1.0], [0.0, 0.0])
    hits = Hits.from_rows([1, 1], [0, 1], [0.0, 1.0], n_detectors=2)
    io.write_hits(hits, big, tmp_path / "h.parquet")
    assert pq.read_schema(tmp_path / "h.parquet").field("detector_id").type == pa.int64()
    assert_hits_equal(io.read_hits(tmp_path / "h.parquet", big), hits)


def test_read_hits_use_charge_false_drops_charge(tmp_path, geometry):
    io.write_hits(small_hits(geometry), geometry, tmp_path / "h.parquet")
    assert io.read_hits(tmp_path / "h.parquet", geometry, use_charge=False).charge is None


def test_read_hits_accepts_other_integer_types(tmp_path, geometry):
    path = write_table(tmp_path / "h.parquet",
                       event_id=pa.array([4, 4, 9], pa.int32()),
                       detector_id=pa.array([13, 10, 11], pa.uint16()),
                       time_ns=pa.array([1.0, 2.0, 3.0]),
                       charge=pa.array([1, 2, 3], pa.int8()))
    hits = io.read_hits(path, geometry)
    np.testing.assert_array_equal(hits.event_id, [4, 9])
    np.testing.assert_array_equal(hits.event_offsets, [0, 2, 3])
    np.testing.assert_array_equal(hits.detector_index, [3, 0, 1])  # positions of 13, 10, 11
    assert hits.charge.dtype == np.float64
    np.testing.assert_array_equal(hits.charge, [1.0, 2.0, 3.0])


def split_into_files(hits, geometry, directory, cuts):
    """Write hits as one file per group of events, cut before the event indices."""
    directory.mkdir()
    bounds = [0, *cuts, hits.n_events]
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        mask = np.zeros(hits.n_events, dtype=bool)
        mask[a:b] = True
        io.write_hits(hits.select_events(mask), geometry, directory / f"part-{k:02d}.parquet")


def test_hits_directory_round_trip(tmp_path, geometry):
    rng = np.random.default_rng(7)
    n_events = 40
    counts = rng.integers(1, 5, n_events)
    event_id = np.repeat(rng.permutation(10_000)[:n_events], counts)
    detector_index = np.concatenate([rng.permutation(4)[:c] for c in counts])
    time_ns = rng.normal(0, 50, counts.sum())
    charge = rng.exponential(3.0, counts.sum())
    hits = Hits.from_rows(event_id, detector_index, time_ns, charge, n_detectors=4)
    directory = tmp_path / "hits"
    split_into_files(hits, geometry, directory, [13, 14, 30])
    # Neither a hidden file nor a file of another suffix is read.
    (directory / "README.txt").write_text("not data")
    (directory / ".part-99.parquet").write_bytes(b"junk")
    assert_hits_equal(io.read_hits(directory, geometry), hits)


def test_hits_directory_of_one_file(tmp_path, geometry):
    hits = small_hits(geometry)
    split_into_files(hits, geometry, tmp_path / "d", [])
    assert_hits_equal(io.read_hits(tmp_path / "d", geometry), hits)


HITS_TYPE_ERRORS = [
    # (column replaced, its new values, words of the message)
    ("time_ns", pa.array([0, 1, 2, 3, 4], pa.float32()), "float32 cannot hold ns times"),
    ("time_ns", pa.array([0, 1, 2, 3, 4], pa.int64()), "is int64, expected float64"),
    ("event_id", pa.array([1.0, 1.0, 2.0, 2.0, 2.0]), "is float64, expected an integer"),
    ("detector_id", pa.array(["10", "11", "10", "12", "13"]), "expected an integer"),
    ("charge", pa.array(["a", "b", "c", "d", "e"]), "expected a float or integer"),
]


@pytest.mark.parametrize("column, values, words", HITS_TYPE_ERRORS)
def test_read_hits_wrong_column_type(tmp_path, geometry, column, values, words):
    columns = good_hit_columns()
    columns[column] = values
    path = write_table(tmp_path / "h.parquet", **columns)
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, column=column, text=words)


@pytest.mark.parametrize("missing", ["event_id", "detector_id", "time_ns"])
def test_read_hits_missing_column(tmp_path, geometry, missing):
    columns = good_hit_columns()
    del columns[missing]
    path = write_table(tmp_path / "h.parquet", **columns)
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, column=missing, text="missing column")


HITS_ROW_ERRORS = [
    # (column, the value put at row 3 of good_hit_columns, words of the message)
    ("event_id", None, "null"),
    ("detector_id", None, "null"),
    ("time_ns", None, "null"),
    ("detector_id", 99, "detector_id 99 is not in the geometry"),
    ("time_ns", np.nan, "time is nan"),
    ("time_ns", -np.inf, "time is -inf"),
    ("event_id", 1, "not contiguous"),  # events 1, 1, 2, 1, 2: event 1 comes back at row 3
    ("detector_id", 10, "detector hit twice"),  # event 2 already hit detector 10 at row 2
]


@pytest.mark.parametrize("column, value, words", HITS_ROW_ERRORS)
def test_read_hits_bad_row(tmp_path, geometry, column, value, words):
    columns = {k: v.tolist() for k, v in good_hit_columns().items()}
    columns[column][3] = value
    types = dict(event_id=pa.int64(), detector_id=pa.int32(), time_ns=pa.float64())
    path = write_table(tmp_path / "h.parquet",
                       **{k: pa.array(v, types[k]) for k, v in columns.items()})
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, column=column, row=3, text=words)


def test_read_hits_nan_charge_names_row(tmp_path, geometry):
    path = write_table(tmp_path / "h.parquet", **good_hit_columns(),
                       charge=np.array([1.0, 1.0, np.nan, 1.0, 1.0]))
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, column="charge", row=2)  # the NaN put at index 2


def test_read_hits_event_id_beyond_int64(tmp_path, geometry):
    columns = good_hit_columns()
    columns["event_id"] = pa.array([1, 1, 2, 2, 2**64 - 1], pa.uint64())
    path = write_table(tmp_path / "h.parquet", **columns)
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, column="event_id", row=4, text="does not fit")


def test_read_hits_empty_file(tmp_path, geometry):
    columns = {k: v[:0] for k, v in good_hit_columns().items()}
    path = write_table(tmp_path / "h.parquet", **columns)
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, text="no rows")


def test_read_hits_missing_path_and_empty_directory(tmp_path, geometry):
    with pytest.raises(InputError) as info:
        io.read_hits(tmp_path / "nope.parquet", geometry)
    assert_input_error(info, tmp_path / "nope.parquet", text="no such file")
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no parquet here")
    with pytest.raises(InputError) as info:
        io.read_hits(tmp_path / "empty", geometry)
    assert_input_error(info, tmp_path / "empty", text="no *.parquet files")


def test_read_hits_garbage_bytes(tmp_path, geometry):
    path = tmp_path / "h.parquet"
    path.write_bytes(np.random.default_rng(3).bytes(1000))
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, text="not a readable Parquet file")


def test_read_hits_truncated_file(tmp_path, geometry):
    path = tmp_path / "h.parquet"
    io.write_hits(small_hits(geometry), geometry, path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, text="not a readable Parquet file")


def test_read_hits_directory_event_split_at_file_boundary(tmp_path, geometry):
    directory = tmp_path / "hits"
    directory.mkdir()
    # Event 2 starts at the end of part-0 and goes on at the start of part-1.
    write_table(directory / "part-0.parquet", event_id=np.array([1, 2]),
                detector_id=np.array([10, 10]), time_ns=np.array([0.0, 1.0]))
    write_table(directory / "part-1.parquet", event_id=np.array([2, 3]),
                detector_id=np.array([11, 10]), time_ns=np.array([2.0, 3.0]))
    with pytest.raises(InputError) as info:
        io.read_hits(directory, geometry)
    assert_input_error(info, directory / "part-1.parquet", column="event_id", row=0,
                       text="event_id 2 continues the last event of part-0.parquet")


def test_read_hits_directory_event_id_in_two_files(tmp_path, geometry):
    directory = tmp_path / "hits"
    directory.mkdir()
    # Event 5 is row 0 of a.parquet and rows 2-3 of c.parquet; b.parquet is clean.
    write_table(directory / "a.parquet", event_id=np.array([5, 6]),
                detector_id=np.array([10, 10]), time_ns=np.array([0.0, 1.0]))
    write_table(directory / "b.parquet", event_id=np.array([7]),
                detector_id=np.array([10]), time_ns=np.array([0.0]))
    write_table(directory / "c.parquet", event_id=np.array([8, 8, 5, 5]),
                detector_id=np.array([10, 11, 10, 11]), time_ns=np.zeros(4))
    with pytest.raises(InputError) as info:
        io.read_hits(directory, geometry)
    assert_input_error(info, directory / "c.parquet", column="event_id", row=2,
                       text="event_id 5 is also in a.parquet (row 0)")


def test_read_hits_directory_error_names_file_and_its_row(tmp_path, geometry):
    hits = small_hits(geometry, charge=False)  # as good_hit_columns: no charge
    directory = tmp_path / "hits"
    split_into_files(hits, geometry, directory, [1])
    bad = good_hit_columns()
    bad["detector_id"] = np.array([10, 11, 10, 12, 42], dtype=np.int32)  # 42 at row 4
    write_table(directory / "part-05.parquet", **bad)
    with pytest.raises(InputError) as info:
        io.read_hits(directory, geometry)
    assert_input_error(info, directory / "part-05.parquet", column="detector_id", row=4)


def test_read_hits_directory_mixed_charge(tmp_path, geometry):
    directory = tmp_path / "hits"
    directory.mkdir()
    io.write_hits(small_hits(geometry, charge=True), geometry, directory / "a.parquet")
    write_table(directory / "b.parquet", **good_hit_columns())
    with pytest.raises(InputError) as info:
        io.read_hits(directory, geometry)
    assert_input_error(info, directory / "b.parquet", column="charge", text="a.parquet")
    # Without the charge, the two files agree.
    assert io.read_hits(directory, geometry, use_charge=False).n_events == 5  # 3 + 2 events


def test_write_hits_disk_full_leaves_nothing(tmp_path, geometry, monkeypatch):
    path = tmp_path / "hits.parquet"
    original = pq.ParquetWriter.write_table
    calls = []

    def write_then_fail(self, table, *args, **kwargs):
        calls.append(len(table))
        if len(calls) == 2:  # the first row group reached the disk, the second does not fit
            raise OSError(errno.ENOSPC, "No space left on device")
        return original(self, table, *args, **kwargs)

    monkeypatch.setattr(pq.ParquetWriter, "write_table", write_then_fail)
    with pytest.raises(OSError) as info:
        io.write_hits(small_hits(geometry), geometry, path, row_group_size=2)
    assert info.value.errno == errno.ENOSPC
    assert calls == [2, 2]
    assert listing(tmp_path) == []


def test_write_hits_rejects_index_outside_geometry(tmp_path, geometry):
    hits = Hits.from_rows([1], [7], [0.0], n_detectors=8)
    with pytest.raises(ValueError, match="outside a geometry of 4"):
        io.write_hits(hits, geometry, tmp_path / "h.parquet")
    assert listing(tmp_path) == []


# ================================================================ events
def test_events_round_trip(tmp_path):
    columns = {
        "event_id": np.array([3, 1, 2], dtype=np.int64),
        # 1.7e18 ns + 1: a float64 would lose the last ns (docs/conventions.md §1).
        "timestamp_ns": np.array([1_700_000_000_000_000_001, 2, -5], dtype=np.int64),
        "theta_true": np.array([0.1, 0.2, np.pi / 3]),
    }
    io.write_events(tmp_path / "events.parquet", columns)
    back = io.read_events(tmp_path / "events.parquet")
    assert list(back) == ["event_id", "timestamp_ns", "theta_true"]
    for name, values in columns.items():
        assert back[name].dtype == values.dtype
        np.testing.assert_array_equal(back[name], values)
    assert listing(tmp_path) == ["events.parquet"]


def test_read_events_float_timestamp(tmp_path):
    path = write_table(tmp_path / "e.parquet", event_id=np.array([1, 2]),
                       timestamp_ns=np.array([1.7e18, 1.7e18]))
    with pytest.raises(InputError) as info:
        io.read_events(path)
    assert_input_error(info, path, column="timestamp_ns", text="must be int64 ns")


EVENTS_ERRORS = [
    # (columns of the file, column, row, words); rows are where the columns put the fault
    (dict(timestamp_ns=np.array([1, 2])), "event_id", None, "missing column"),
    (dict(event_id=np.array([1.0, 2.0])), "event_id", None, "expected an integer"),
    (dict(event_id=pa.array([1, 2, None], pa.int64())), "event_id", 2, "null"),
    (dict(event_id=np.array([1, 2]), timestamp_ns=pa.array([None, 5], pa.int64())),
     "timestamp_ns", 0, "null"),
    (dict(event_id=np.array([4, 8, 15, 8])), "event_id", 3, "rows 1 and 3"),
    (dict(event_id=np.array([], dtype=np.int64)), None, None, "no rows"),
]


@pytest.mark.parametrize("columns, column, row, words", EVENTS_ERRORS)
def test_read_events_errors(tmp_path, columns, column, row, words):
    path = write_table(tmp_path / "e.parquet", **columns)
    with pytest.raises(InputError) as info:
        io.read_events(path)
    assert_input_error(info, path, column=column, row=row, text=words)


def test_read_events_missing_and_corrupt(tmp_path):
    with pytest.raises(InputError) as info:
        io.read_events(tmp_path / "none.parquet")
    assert_input_error(info, tmp_path / "none.parquet", text="no such file")
    (tmp_path / "bad.parquet").write_text("event_id,timestamp_ns\n1,2\n")
    with pytest.raises(InputError) as info:
        io.read_events(tmp_path / "bad.parquet")
    assert_input_error(info, tmp_path / "bad.parquet", text="not a readable Parquet file")


def test_write_events_rejects_float_timestamp(tmp_path):
    with pytest.raises(ValueError, match="int64"):
        io.write_events(tmp_path / "e.parquet", {"event_id": np.array([1]),
                                                 "timestamp_ns": np.array([1.7e18])})
    assert listing(tmp_path) == []


def test_write_events_disk_full_leaves_nothing(tmp_path, monkeypatch):
    def write_half_then_fail(table, where, *args, **kwargs):
        Path(where).write_bytes(b"PAR1 partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pq, "write_table", write_half_then_fail)
    with pytest.raises(OSError) as info:
        io.write_events(tmp_path / "e.parquet", {"event_id": np.arange(3)})
    assert info.value.errno == errno.ENOSPC
    assert listing(tmp_path) == []


# =============================================================== offsets
def test_offsets_round_trip(tmp_path, geometry):
    path = tmp_path / "offsets.csv"
    # Written in another order than the geometry's; 13 has no hits.
    io.write_offsets(path, [12, 10, 13, 11], [1.0 / 3.0, -2.5, np.nan, 1e-12],
                     [0.01, 0.02, np.nan, np.nan], [100, 50, 0, 7],
                     ["ok", "ok", "no_hits", "ok"])
    assert path.read_text().splitlines() == [
        "detector_id,offset_ns,sigma_ns,n_hits,status",
        f"12,{1.0 / 3.0!r},0.01,100,ok",
        "10,-2.5,0.02,50,ok",
        "13,,,0,no_hits",
        "11,1e-12,,7,ok",
    ]
    offsets = io.read_offsets(path, geometry)
    # Geometry order 10, 11, 12, 13; the values written above, bit for bit.
    np.testing.assert_array_equal(offsets, [-2.5, 1e-12, 1.0 / 3.0, np.nan])
    assert listing(tmp_path) == ["offsets.csv"]


def test_read_offsets_not_ok_with_a_number_is_nan(tmp_path, geometry):
    path = tmp_path / "o.csv"
    path.write_text("detector_id,offset_ns,sigma_ns,n_hits,status\n10,1.5,,3,too_few_hits\n")
    assert np.isnan(io.read_offsets(path, geometry)).all()


OFFSETS_HEADER = "detector_id,offset_ns,sigma_ns,n_hits,status\n"
OFFSETS_ERRORS = [
    # (data lines, column, row, words); the row is where the lines put the fault
    ("10,0.5,0.1,3,ok\n99,0.5,0.1,3,ok\n", "detector_id", 1, "99 is not in the geometry"),
    ("10,0.5,0.1,3,ok\nten,0.5,0.1,3,ok\n", "detector_id", 1, "not an integer"),
    ("10,0.5,0.1,3,ok\n11,half,0.1,3,ok\n", "offset_ns", 1, "'half' is not a number"),
    ("10,nan,0.1,3,ok\n", "offset_ns", 0, "not a finite number"),
    ("10,0.5,x,3,ok\n", "sigma_ns", 0, "not a number"),
    ("10,0.5,0.1,3,ok\n11,0.5,0.1,3.5,ok\n", "n_hits", 1, "not an integer"),
    ("10,0.5,0.1,-1,ok\n", "n_hits", 0, "negative"),
    ("10,0.5,0.1,3,\n", "status", 0, "is empty"),
    ("10,0.5,0.1,3,ok\n11,0.5,0.1,3,ok\n10,0.5,0.1,3,ok\n", "detector_id", 2, "rows 0 and 2"),
]


@pytest.mark.parametrize("lines, column, row, words", OFFSETS_ERRORS)
def test_read_offsets_errors(tmp_path, geometry, lines, column, row, words):
    path = tmp_path / "offsets.csv"
    path.write_text(OFFSETS_HEADER + lines)
    with pytest.raises(InputError) as info:
        io.read_offsets(path, geometry)
    assert_input_error(info, path, column=column, row=row, text=words)


def test_read_offsets_missing_column(tmp_path, geometry):
    path = tmp_path / "offsets.csv"
    path.write_text("detector_id,offset_ns,n_hits,status\n10,0.5,3,ok\n")
    with pytest.raises(InputError) as info:
        io.read_offsets(path, geometry)
    assert_input_error(info, path, column="sigma_ns", text="missing column")


def test_write_offsets_rejects_ok_without_offset(tmp_path):
    with pytest.raises(ValueError, match="status 'ok' but offset nan"):
        io.write_offsets(tmp_path / "o.csv", [1], [np.nan], [0.1], [3], ["ok"])
    assert listing(tmp_path) == []


# ================================================================== json
def reject_constant(name):
    raise AssertionError(f"non-standard JSON constant {name}")


def test_write_json_numpy_and_nan(tmp_path):
    summary = {
        "a": np.float64(0.25),
        "passes": np.int64(3),
        "used": np.bool_(True),
        "harmonics": np.array([[1.0, np.nan], [np.inf, 2.0]]),
        "angles": (np.float32(0.5), float("nan")),
        np.int64(7): "numpy key",
        "path": tmp_path / "x",
    }
    io.write_json(tmp_path / "s.json", summary)
    text = (tmp_path / "s.json").read_text()
    assert text.startswith('{\n  "a": 0.25,')  # indent 2
    back = json.loads(text, parse_constant=reject_constant)
    assert back == {"a": 0.25, "passes": 3, "used": True,
                    "harmonics": [[1.0, None], [None, 2.0]], "angles": [0.5, None],
                    "7": "numpy key", "path": str(tmp_path / "x")}
    assert listing(tmp_path) == ["s.json"]


def test_write_json_unserialisable_writes_nothing(tmp_path):
    with pytest.raises(TypeError):
        io.write_json(tmp_path / "s.json", {"bad": object()})
    assert listing(tmp_path) == []


def test_text_writer_disk_full_leaves_nothing(tmp_path, geometry, monkeypatch):
    target = tmp_path / "g.csv"
    target.write_text("old")

    def write_half_then_fail(self, text, *args, **kwargs):
        with open(self, "w") as f:
            f.write(text[: len(text) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", write_half_then_fail)
    for write in (lambda: io.write_geometry(geometry, target),
                  lambda: io.write_json(target, {"a": 1}),
                  lambda: io.write_offsets(target, [10], [0.5], [0.1], [3], ["ok"])):
        with pytest.raises(OSError) as info:
            write()
        assert info.value.errno == errno.ENOSPC
    monkeypatch.undo()
    assert listing(tmp_path) == ["g.csv"]
    assert target.read_text() == "old"


# ============================================================= hits CSV
def test_hits_csv_round_trip_is_bit_exact(tmp_path, geometry):
    hits = small_hits(geometry)  # times 1e4 + 1/3 and -1e-9: repr must keep every bit
    io.write_hits_csv(hits, geometry, tmp_path / "h.csv")
    lines = (tmp_path / "h.csv").read_text().splitlines()
    assert lines[0] == "event_id,detector_id,time_ns,charge"
    assert lines[3] == f"3,11,{1e4 + 1.0 / 3.0!r},0.0"  # the third hit of small_hits
    back = io.read_hits(tmp_path / "h.csv", geometry)
    assert_hits_equal(back, hits)
    assert back.time_ns.tobytes() == hits.time_ns.tobytes()
    assert listing(tmp_path) == ["h.csv"]


def test_hits_csv_without_charge_extra_columns_any_order(tmp_path, geometry):
    path = tmp_path / "h.csv"
    path.write_text("\ufeffnote, time_ns ,event_id,detector_id\n"
                    "x,0.5,4,13\n\ny,-1e3,4,10\nz,2,9,11\n")
    hits = io.read_hits(path, geometry)
    assert hits.charge is None
    np.testing.assert_array_equal(hits.event_id, [4, 9])
    np.testing.assert_array_equal(hits.event_offsets, [0, 2, 3])
    np.testing.assert_array_equal(hits.detector_index, [3, 0, 1])  # positions of 13, 10, 11
    np.testing.assert_array_equal(hits.time_ns, [0.5, -1000.0, 2.0])
    io.write_hits_csv(hits, geometry, tmp_path / "out.csv")
    assert (tmp_path / "out.csv").read_text().splitlines()[0] == "event_id,detector_id,time_ns"


HITS_CSV_HEADER = "event_id,detector_id,time_ns,charge\n"
HITS_CSV_ERRORS = [
    # (data lines, column, row, words); the row is where the lines put the fault
    ("1,10,0.0,1\n1,11,x,1\n", "time_ns", 1, "'x' is not a number"),
    ("1,10,0.0,1\n1,11,,1\n", "time_ns", 1, "is empty"),
    ("1,10,0.0,1\n1,11,nan,1\n", "time_ns", 1, "time is nan"),
    ("1,10,0.0,1\n1,11,inf,1\n", "time_ns", 1, "time is inf"),
    ("1,10,0.0,1\n1.5,11,0.0,1\n", "event_id", 1, "'1.5' is not an integer"),
    ("1,10,0.0,1\n99999999999999999999,11,0.0,1\n", "event_id", 1, "does not fit a 64-bit"),
    ("1,10,0.0,1\n1,ten,0.0,1\n", "detector_id", 1, "not an integer"),
    ("1,10,0.0,1\n1,42,0.0,1\n", "detector_id", 1, "42 is not in the geometry"),
    ("1,10,0.0,1\n1,10,0.0,1\n", "detector_id", 1, "detector hit twice"),
    ("1,10,0.0,1\n2,10,0.0,1\n1,11,0.0,1\n", "event_id", 2, "not contiguous"),
    ("1,10,0.0,1\n1,11,0.0,nan\n", "charge", 1, "charge is nan"),
    ("1,10,0.0,1\n1,11,0.0\n", None, 1, "3 fields where the header has 4"),
    # A blank line keeps its row number: the fault is on line 5, data row 3.
    ("1,10,0.0,1\n\n1,11,0.0,1\n1,12,bad,1\n", "time_ns", 3, "'bad' is not a number"),
]


@pytest.mark.parametrize("lines, column, row, words", HITS_CSV_ERRORS)
def test_read_hits_csv_errors(tmp_path, geometry, lines, column, row, words):
    path = tmp_path / "h.csv"
    path.write_text(HITS_CSV_HEADER + lines)
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, column=column, row=row, text=words)


@pytest.mark.parametrize("text, column, words", [
    ("", None, "empty file, expected a header line 'event_id,detector_id,time_ns[,charge]'"),
    ("event_id,detector_id,time_ns\n", None, "no data rows after the header"),
    ("event_id,detector_id,t\n1,10,0.0\n", "time_ns", "missing column"),
    ("event_id,event_id,detector_id,time_ns\n", "event_id", "appears twice in the header"),
])
def test_read_hits_csv_file_errors(tmp_path, geometry, text, column, words):
    path = tmp_path / "h.csv"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, column=column, text=words)


def test_read_hits_csv_fault_in_a_later_batch(tmp_path, geometry, monkeypatch):
    # Batches of 3 rows, chunks of 2 hits: the bad row 10 is in the fourth batch.
    monkeypatch.setattr(csvhits, "_CSV_BATCH_ROWS", 3)
    rows = [f"{e},{10 + (e % 4)},{e}.5,1" for e in range(12)]
    rows[10] = "10,77,10.5,1"
    path = tmp_path / "h.csv"
    path.write_text(HITS_CSV_HEADER + "\n".join(rows) + "\n")
    with pytest.raises(InputError) as info:
        list(io.iter_hits(path, geometry, chunk_hits=2))
    assert_input_error(info, path, column="detector_id", row=10, text="77 is not in the geometry")


def test_read_hits_csv_not_utf8(tmp_path, geometry):
    path = tmp_path / "h.csv"
    path.write_bytes(b"event_id,detector_id,time_ns\n1,10,\xff\xfe\n")
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, text="not a UTF-8 text file")


def test_write_hits_csv_interrupted_leaves_nothing(tmp_path, geometry, monkeypatch):
    target = tmp_path / "h.csv"
    target.write_text("old")
    original = csvhits.CsvHitsWriter._write

    def write_then_interrupt(self, hits):
        self._file.write("1,10,0.0\n")  # something reached the temporary file
        raise KeyboardInterrupt

    monkeypatch.setattr(csvhits.CsvHitsWriter, "_write", write_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        io.write_hits_csv(small_hits(geometry), geometry, target)
    monkeypatch.setattr(csvhits.CsvHitsWriter, "_write", original)
    assert listing(tmp_path) == ["h.csv"]
    assert target.read_text() == "old"


def test_hits_file_format():
    assert io.hits_file_format("a/b.parquet") == "parquet"
    assert io.hits_file_format("run.ROOT") == "root"
    assert io.hits_file_format("x.csv") == "csv"
    assert io.hits_file_format("hits.pq") == "parquet"  # any other suffix, as always
