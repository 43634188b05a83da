"""Tests of ROOT hits files: eascal.io.RootLayout, write_hits_root, read_hits
and iter_hits on .root files (flat and jagged trees), and every ROOT error.

Files are written either by write_hits_root or, to test the reader against
trees eascal did not write (other branch types, one counter per branch, empty
entries), by uproot directly in the test. Rows asserted are entries of the
tree, where the test put the fault.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

uproot = pytest.importorskip("uproot")
ak = pytest.importorskip("awkward")

from eascal import io  # noqa: E402 - after the skip
from eascal.io import formats  # noqa: E402
from eascal.io import root as io_root  # noqa: E402
from eascal.io.chunks import concatenate_hits  # noqa: E402
from eascal.errors import InputError  # noqa: E402
from eascal.geometry import ArrayGeometry  # noqa: E402
from eascal.hits import Hits  # noqa: E402

from helpers import assert_hits_equal, assert_input_error


# ---------------------------------------------------------------- helpers
@pytest.fixture
def geometry():
    # Ids 20..29, different from the indices 0..9.
    return ArrayGeometry(20 + np.arange(10), np.arange(10.0), np.zeros(10))


def random_hits(seed, n_events, geometry, *, charge=True):
    rng = np.random.default_rng(seed)
    counts = rng.integers(1, 6, n_events)
    event_id = rng.permutation(5 * n_events)[:n_events]
    detector_index = np.concatenate([rng.permutation(len(geometry))[:c] for c in counts])
    time_ns = rng.normal(0.0, 100.0, counts.sum())
    time_ns[0] = 0.1 + 0.2  # float64s that a float32 would round
    time_ns[-1] = 1e4 + 1.0 / 3.0
    q = rng.exponential(2.0, counts.sum()) if charge else None
    return Hits.from_rows(np.repeat(event_id, counts), detector_index, time_ns, q,
                          n_detectors=len(geometry))




def write_tree(path, branches, tree="hits", **mktree):
    """Write one tree with uproot, exactly as given: {name: numpy or awkward array}."""
    with uproot.recreate(path) as f:
        types = {k: (v.type.content if isinstance(v, ak.Array)
                     else np.dtype((v.dtype, v.shape[1:])))  # a fixed-size array per entry
                 for k, v in branches.items()}
        f.mktree(tree, types, **mktree)
        f[tree].extend(branches)
    return path


def jagged(values, counts, dtype):
    return ak.unflatten(np.asarray(values, dtype=dtype), np.asarray(counts))


@pytest.fixture(params=[1, 4, 1000], ids=lambda b: f"batch{b}")
def batch_rows(request, monkeypatch):
    monkeypatch.setattr(formats, "BATCH_ROWS", request.param)
    return request.param


# ============================================================ round trips
LAYOUTS = {
    "flat": io.RootLayout(),
    "jagged": io.RootLayout(kind="jagged"),
    "flat-renamed": io.RootLayout(tree="T", event_id="evt", detector_id="pmt", time_ns="t",
                                  charge="q"),
    "jagged-renamed": io.RootLayout(tree="daq/T", kind="jagged", event_id="evt",
                                    detector_id="pmt", time_ns="t", charge="q"),
}


@pytest.mark.parametrize("charge", [True, False], ids=["charge", "no-charge"])
@pytest.mark.parametrize("name", list(LAYOUTS))
def test_round_trip(tmp_path, geometry, name, charge):
    layout = LAYOUTS[name]
    if layout.charge is not None and not charge:
        layout = io.RootLayout(**{**layout.__dict__, "charge": None})
    hits = random_hits(1, 40, geometry, charge=charge)
    path = tmp_path / "h.root"
    io.write_hits_root(hits, geometry, path, layout)
    assert_hits_equal(io.read_hits(path, geometry, layout=layout), hits)
    assert io.count_hits(path, layout=layout) == hits.n_hits
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.root"]


@pytest.mark.parametrize("kind", ["flat", "jagged"])
@pytest.mark.parametrize("chunk_hits", [1, 3, 17, 10**6])
def test_iter_hits_chunks_equal_read_hits(tmp_path, geometry, batch_rows, kind, chunk_hits):
    hits = random_hits(2, 50, geometry)
    layout = io.RootLayout(kind=kind)
    path = tmp_path / "h.root"
    io.write_hits_root(hits, geometry, path, layout)
    chunks = list(io.iter_hits(path, geometry, chunk_hits=chunk_hits, layout=layout))
    for chunk in chunks:
        assert chunk.n_hits <= chunk_hits or chunk.n_events == 1
    assert_hits_equal(concatenate_hits(chunks), hits)


def test_default_layout_reads_charge_branch_when_present(tmp_path, geometry):
    hits = random_hits(3, 10, geometry)
    io.write_hits_root(hits, geometry, tmp_path / "h.root")  # default layout: flat, charge
    assert io.root_branches(tmp_path / "h.root") == ["event_id", "detector_id", "time_ns",
                                                     "charge"]
    assert io.read_hits(tmp_path / "h.root", geometry).charge is not None
    assert io.read_hits(tmp_path / "h.root", geometry, use_charge=False).charge is None


def test_jagged_file_has_one_counter(tmp_path, geometry):
    hits = random_hits(4, 10, geometry)
    io.write_hits_root(hits, geometry, tmp_path / "h.root", io.RootLayout(kind="jagged"))
    with uproot.open(tmp_path / "h.root") as f:
        tree = f["hits"]
        assert tree.keys() == ["event_id", "n_hits", "detector_id", "time_ns", "charge"]
        assert tree.num_entries == hits.n_events  # one entry per event
        np.testing.assert_array_equal(tree["n_hits"].array(library="np"), hits.hits_per_event())
        assert tree["time_ns"].typename == "double[]"


def test_flat_file_types(tmp_path, geometry):
    io.write_hits_root(random_hits(5, 5, geometry), geometry, tmp_path / "h.root")
    with uproot.open(tmp_path / "h.root") as f:
        types = {k: b.typename for k, b in f["hits"].items()}
    # int32 ids (the geometry's fit), double times, as write_hits does in Parquet.
    assert types == {"event_id": "int64_t", "detector_id": "int32_t", "time_ns": "double",
                     "charge": "double"}


def test_reads_a_tree_eascal_did_not_write(tmp_path, geometry):
    # Jagged with one counter per branch (uproot's default), int16 ids,
    # uint8 event ids, float32 charge, an extra branch and an empty entry.
    counts = [2, 0, 3]
    path = write_tree(tmp_path / "other.root", {
        "evt": np.array([5, 6, 7], dtype=np.uint8),
        "pmt": jagged([20, 21, 22, 23, 29], counts, np.int16),
        "t": jagged([0.5, -1.0, 2.0, 3.0, 4.0], counts, np.float64),
        "q": jagged([1, 2, 3, 4, 5], counts, np.float32),
        "extra": jagged([9, 9, 9, 9, 9], counts, np.int32),
    }, tree="T")
    layout = io.RootLayout(tree="T", kind="jagged", event_id="evt", detector_id="pmt",
                           time_ns="t", charge="q")
    hits = io.read_hits(path, geometry, layout=layout)
    np.testing.assert_array_equal(hits.event_id, [5, 7])  # the empty entry holds no event
    np.testing.assert_array_equal(hits.event_offsets, [0, 2, 5])
    np.testing.assert_array_equal(hits.detector_index, [0, 1, 2, 3, 9])
    np.testing.assert_array_equal(hits.time_ns, [0.5, -1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(hits.charge, [1.0, 2.0, 3.0, 4.0, 5.0])
    assert io.count_hits(path, layout=layout) == 5


def test_write_hits_root_interrupted_leaves_nothing(tmp_path, geometry, monkeypatch):
    hits = random_hits(6, 50, geometry)
    target = tmp_path / "h.root"
    target.write_bytes(b"old")
    monkeypatch.setattr(io_root, "_ROOT_BASKET_HITS", 10)  # several baskets
    calls = []
    original = uproot.writing.writable.WritableTree.extend

    def extend_then_interrupt(self, data):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return original(self, data)

    monkeypatch.setattr(uproot.writing.writable.WritableTree, "extend", extend_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        io.write_hits_root(hits, geometry, target, io.RootLayout(kind="jagged"))
    assert len(calls) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.root"]
    assert target.read_bytes() == b"old"


def test_write_hits_root_layout_charge_without_charge(tmp_path, geometry):
    hits = random_hits(7, 5, geometry, charge=False)
    with pytest.raises(ValueError, match="no charge"):
        io.write_hits_root(hits, geometry, tmp_path / "h.root", io.RootLayout(charge="q"))
    assert list(tmp_path.iterdir()) == []


# ================================================================ layouts
@pytest.mark.parametrize("kwargs, words", [
    (dict(kind="ragged"), "neither 'flat' nor 'jagged'"),
    (dict(time_ns=""), "non-empty name"),
    (dict(tree=" "), "non-empty name"),
    (dict(detector_id="event_id"), "gives branch 'event_id' to two fields"),
    (dict(charge="time_ns"), "gives branch 'time_ns' to two fields"),
])
def test_bad_layout(kwargs, words):
    with pytest.raises(InputError, match=words):
        io.RootLayout(**kwargs)


def test_layout_for_a_file_that_is_not_root(tmp_path, geometry):
    io.write_hits(random_hits(8, 3, geometry), geometry, tmp_path / "h.parquet")
    with pytest.raises(InputError) as info:
        io.read_hits(tmp_path / "h.parquet", geometry, layout=io.RootLayout())
    assert_input_error(info, tmp_path / "h.parquet", text="not a .root file")


def test_missing_uproot_names_the_install_command(tmp_path, geometry, monkeypatch):
    io.write_hits_root(random_hits(9, 3, geometry), geometry, tmp_path / "h.root")
    monkeypatch.setitem(sys.modules, "uproot", None)  # import uproot now raises ImportError
    for call in (lambda: io.read_hits(tmp_path / "h.root", geometry),
                 lambda: io.write_hits_root(random_hits(9, 3, geometry), geometry,
                                            tmp_path / "new.root")):
        with pytest.raises(InputError, match=r"pip install 'eascal\[root\]'"):
            call()
    assert not (tmp_path / "new.root").exists()


# ================================================================= errors
def flat_branches(n=6):
    """Valid flat branches: events 1 (rows 0-1), 2 (rows 2-4), 3 (row 5)."""
    return {"event_id": np.array([1, 1, 2, 2, 2, 3][:n], dtype=np.int64),
            "detector_id": np.array([20, 21, 20, 22, 23, 20][:n], dtype=np.int32),
            "time_ns": np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0][:n])}


def test_not_a_root_file(tmp_path, geometry):
    path = tmp_path / "h.root"
    path.write_bytes(np.random.default_rng(3).bytes(1000))
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, text="not a readable ROOT file")


@pytest.mark.parametrize("keep", [0.0, 0.5, 0.95])
def test_truncated_root_file(tmp_path, geometry, keep):
    path = tmp_path / "h.root"
    io.write_hits_root(random_hits(10, 300, geometry), geometry, path)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, text="not a readable ROOT file")


def test_corrupt_basket(tmp_path, geometry, monkeypatch):
    # Baskets of 10 hits; garbage over the middle of the file, whose
    # directory (at the start and the end) is left intact.
    monkeypatch.setattr(io_root, "_ROOT_BASKET_HITS", 10)
    path = tmp_path / "h.root"
    io.write_hits_root(random_hits(11, 300, geometry), geometry, path)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle - 300:middle + 300] = b"\x5a" * 600
    path.write_bytes(bytes(data))
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path)


def test_missing_tree_lists_the_trees(tmp_path, geometry):
    path = write_tree(tmp_path / "h.root", flat_branches(), tree="events")
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, text="no tree 'hits' in the file (its trees: events)")


def test_object_that_is_not_a_tree(tmp_path, geometry):
    path = tmp_path / "h.root"
    with uproot.recreate(path) as f:
        f["hits"] = np.histogram(np.arange(10.0), bins=3)
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, text="'hits' is a TH1D, not a TTree")


def test_missing_branch_lists_the_branches(tmp_path, geometry):
    branches = flat_branches()
    del branches["time_ns"]
    path = write_tree(tmp_path / "h.root", branches)
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, column="time_ns",
                       text="missing branch in tree 'hits' (its branches: event_id, detector_id)")


def test_missing_renamed_charge_branch(tmp_path, geometry):
    path = write_tree(tmp_path / "h.root", flat_branches())
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry, layout=io.RootLayout(charge="q"))
    assert_input_error(info, path, column="q", text="missing branch")


BRANCH_TYPE_ERRORS = [
    # (branch, its new values, words of the message)
    ("time_ns", np.arange(6, dtype=np.float32), "float32 cannot hold ns times"),
    ("time_ns", np.arange(6, dtype=np.int64), "is int64, expected float64"),
    ("event_id", np.array([1.0, 1, 2, 2, 2, 3]), "is float64, expected an integer"),
    ("detector_id", np.array([20.0, 21, 20, 22, 23, 20]), "is float64, expected an integer"),
    ("detector_id", np.array([True] * 6), "is bool, expected an integer"),
    ("charge", np.array([True] * 6), "is bool, expected a float or integer"),
    ("time_ns", np.zeros((6, 3)), "expected plain numbers"),  # a fixed-size array per entry
]


@pytest.mark.parametrize("branch, values, words", BRANCH_TYPE_ERRORS)
def test_wrong_branch_type(tmp_path, geometry, branch, values, words):
    branches = flat_branches()
    branches[branch] = values
    path = write_tree(tmp_path / "h.root", branches)
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, column=branch, text=words)


def test_flat_layout_on_a_jagged_tree(tmp_path, geometry):
    path = tmp_path / "h.root"
    io.write_hits_root(random_hits(12, 5, geometry), geometry, path, io.RootLayout(kind="jagged"))
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)  # default layout: flat
    assert_input_error(info, path, column="detector_id", text="is the tree jagged?")


def test_jagged_layout_on_a_flat_tree(tmp_path, geometry):
    path = write_tree(tmp_path / "h.root", flat_branches())
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry, layout=io.RootLayout(kind="jagged"))
    assert_input_error(info, path, column="detector_id", text="is the tree flat?")


def test_jagged_event_id_must_be_a_scalar(tmp_path, geometry):
    counts = [2, 1]
    path = write_tree(tmp_path / "h.root", {
        "event_id": jagged([1, 1, 2], counts, np.int64),
        "detector_id": jagged([20, 21, 20], counts, np.int32),
        "time_ns": jagged([0.0, 1.0, 2.0], counts, np.float64)})
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry, layout=io.RootLayout(kind="jagged"))
    assert_input_error(info, path, column="event_id", text="one event_id per entry")


def test_empty_tree(tmp_path, geometry):
    path = write_tree(tmp_path / "h.root", {k: v[:0] for k, v in flat_branches().items()})
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, text="no entries")


def test_jagged_tree_of_empty_entries_has_no_hits(tmp_path, geometry):
    counts = [0, 0]
    path = write_tree(tmp_path / "h.root", {
        "event_id": np.array([1, 2]), "detector_id": jagged([], counts, np.int32),
        "time_ns": jagged([], counts, np.float64)})
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry, layout=io.RootLayout(kind="jagged"))
    assert_input_error(info, path, text="no hits")


FLAT_ROW_FAULTS = [
    # (branch, row of flat_branches spoilt, value, words); the row is the entry
    ("detector_id", 4, 99, "detector_id 99 is not in the geometry"),
    ("time_ns", 5, np.nan, "time is nan"),
    ("time_ns", 3, -np.inf, "time is -inf"),
    ("event_id", 5, 1, "not contiguous"),    # event 1 again after event 2
    ("detector_id", 4, 22, "detector hit twice"),  # event 2 already hit 22 at row 3
]


@pytest.mark.parametrize("chunk_hits", [2, 10**6])
@pytest.mark.parametrize("branch, row, value, words", FLAT_ROW_FAULTS)
def test_flat_fault_names_branch_and_entry(tmp_path, geometry, batch_rows, chunk_hits, branch,
                                           row, value, words):
    branches = flat_branches()
    branches[branch][row] = value
    path = write_tree(tmp_path / "h.root", branches)
    with pytest.raises(InputError) as info:
        list(io.iter_hits(path, geometry, chunk_hits=chunk_hits))
    assert_input_error(info, path, column=branch, row=row, text=words)


def test_flat_fault_with_renamed_branches(tmp_path, geometry):
    branches = flat_branches()
    branches["time_ns"][4] = np.nan
    path = write_tree(tmp_path / "h.root", {"evt": branches["event_id"],
                                            "pmt": branches["detector_id"],
                                            "t": branches["time_ns"]})
    layout = io.RootLayout(event_id="evt", detector_id="pmt", time_ns="t")
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry, layout=layout)
    assert_input_error(info, path, column="t", row=4, text="time is nan")


def test_flat_event_id_beyond_int64(tmp_path, geometry, batch_rows):
    branches = flat_branches()
    branches["event_id"] = np.array([1, 1, 2, 2, 2, 2**64 - 1], dtype=np.uint64)
    path = write_tree(tmp_path / "h.root", branches)
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert_input_error(info, path, column="event_id", row=5, text="does not fit int64")


def jagged_branches():
    """Valid jagged branches: 5 entries (events 10..14) of 2, 1, 3, 2, 2 hits."""
    counts = [2, 1, 3, 2, 2]
    return counts, {
        "event_id": np.array([10, 11, 12, 13, 14], dtype=np.int64),
        "detector_id": [20, 21, 20, 20, 22, 23, 21, 22, 24, 25],
        "time_ns": [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
    }


def write_jagged(path, counts, branches):
    return write_tree(path, {
        "event_id": np.asarray(branches["event_id"]),
        "detector_id": jagged(branches["detector_id"], counts, np.int32),
        "time_ns": jagged(branches["time_ns"], counts, np.float64)})


JAGGED_FAULTS = [
    # (branch, hit index in the flattened arrays, value, entry, words)
    ("time_ns", 5, np.nan, 2, "time is nan (event_id 12, hit 2 of the entry)"),
    ("detector_id", 8, 98, 4, "detector_id 98 is not in the geometry (hit 0 of the entry)"),
    ("detector_id", 5, 22, 2, "detector hit twice in event_id 12 (duplicate (event_id, "
                              "detector_id), hit 2 of the entry)"),
]


@pytest.mark.parametrize("chunk_hits", [2, 10**6])
@pytest.mark.parametrize("branch, hit, value, entry, words", JAGGED_FAULTS)
def test_jagged_fault_names_branch_and_entry(tmp_path, geometry, batch_rows, chunk_hits, branch,
                                             hit, value, entry, words):
    counts, branches = jagged_branches()
    branches[branch][hit] = value
    path = write_jagged(tmp_path / "h.root", counts, branches)
    with pytest.raises(InputError) as info:
        list(io.iter_hits(path, geometry, chunk_hits=chunk_hits,
                          layout=io.RootLayout(kind="jagged")))
    assert_input_error(info, path, column=branch, row=entry, text=words)


# Read steps are at most chunk_hits hits: with 2 the entries come in separate
# steps (checks across steps), with 10**6 in one step (checks within a step).
@pytest.mark.parametrize("chunk_hits", [2, 10**6])
@pytest.mark.parametrize("event_ids, entry, words", [
    ([10, 11, 12, 12, 14], 3, "event_id 12 is also in entry 2"),   # next to each other
    ([10, 11, 12, 13, 11], 4, "event_id 11 is in an earlier entry too"),
])
def test_jagged_event_in_two_entries(tmp_path, geometry, batch_rows, chunk_hits, event_ids,
                                     entry, words):
    counts, branches = jagged_branches()
    branches["event_id"] = np.array(event_ids)
    path = write_jagged(tmp_path / "h.root", counts, branches)
    with pytest.raises(InputError) as info:
        list(io.iter_hits(path, geometry, chunk_hits=chunk_hits,
                          layout=io.RootLayout(kind="jagged")))
    assert_input_error(info, path, column="event_id", row=entry, text=words)


def test_jagged_arrays_of_unequal_length(tmp_path, geometry, batch_rows):
    counts, branches = jagged_branches()
    path = write_tree(tmp_path / "h.root", {
        "event_id": branches["event_id"],
        "detector_id": jagged(branches["detector_id"], counts, np.int32),
        "time_ns": jagged(branches["time_ns"], counts, np.float64),
        # entry 3 has 1 charge for its 2 hits (and entry 4 one more)
        "charge": jagged(np.ones(10), [2, 1, 3, 1, 3], np.float64)})
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry, layout=io.RootLayout(kind="jagged"))
    assert_input_error(info, path, column="charge", row=3,
                       text="has 1 values where 'time_ns' has 2")


def test_default_charge_branch_never_takes_another_fields_branch(tmp_path, geometry):
    # The time is in a branch called "charge": it must not be read as the charge too.
    branches = flat_branches()
    path = write_tree(tmp_path / "h.root", {"event_id": branches["event_id"],
                                            "detector_id": branches["detector_id"],
                                            "charge": branches["time_ns"]})
    hits = io.read_hits(path, geometry, layout=io.RootLayout(time_ns="charge"))
    assert hits.charge is None
    np.testing.assert_array_equal(hits.time_ns, branches["time_ns"])
    with pytest.raises(ValueError, match="name the charge branch"):
        io.write_hits_root(random_hits(13, 3, geometry), geometry, tmp_path / "new.root",
                           io.RootLayout(time_ns="charge"))
    assert not (tmp_path / "new.root").exists()
