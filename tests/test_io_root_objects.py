"""Tests of ROOT object trees: the split event classes of C++ frameworks
(KM2A-style ``Event`` objects whose hits are a ``TClonesArray`` or a
``std::vector<Hit>``), read as jagged trees by path, by read_hits, iter_hits,
count_hits, ``convert``, ``--out-of-core`` and Dask, and every layout eascal
cannot read.

The files of tests/data/root/ were written by ROOT 6.40 itself
(tests/data/root/make_fixtures.py, run with the ``root`` wheel of PyPI in a
venv of its own; ROOT is never needed to run the tests): 300 events of a
small eascal simulation, with a charge ``pe`` and a status word added.
``km2a_hits.parquet`` holds the same hits of ``HitsE``, what eascal must read
from both trees.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

uproot = pytest.importorskip("uproot")
ak = pytest.importorskip("awkward")

from eascal import io  # noqa: E402 - after the skip
from eascal.cli import main  # noqa: E402
from eascal.cli.exit_codes import EXIT_BAD_INPUT  # noqa: E402
from eascal.errors import InputError  # noqa: E402
from eascal.io import formats  # noqa: E402
from eascal.io.chunks import concatenate_hits  # noqa: E402

from helpers import assert_hits_equal, assert_input_error  # noqa: E402

DATA = Path(__file__).resolve().parent / "data" / "root"
GEOMETRY = DATA / "source" / "geometry.csv"
TREES = {"clones": DATA / "km2a_clones.root", "vector": DATA / "km2a_vector.root"}
#: ``ev_n`` of the fixture's first event (make_fixtures.EV_N_BASE).
EV_N_BASE = 100_000
#: The branches of the issue's command line, and the charge.
BRANCHES = {"event_id": "Event/ev_n", "detector_id": "Event/HitsE/HitsE.id",
            "time_ns": "Event/HitsE/HitsE.time", "charge": "Event/HitsE/HitsE.pe"}
OPTIONS = ("--tree event --layout jagged --branch event_id=Event/ev_n "
           "--branch detector_id=Event/HitsE/HitsE.id --branch time_ns=Event/HitsE/HitsE.time")


def layout(**changes):
    return io.RootLayout(tree="event", kind="jagged", **{**BRANCHES, **changes})


@pytest.fixture(scope="module")
def geometry():
    return io.read_geometry(GEOMETRY)


@pytest.fixture(scope="module")
def expected(geometry):
    return io.read_hits(DATA / "km2a_hits.parquet", geometry)


@pytest.fixture(params=[1, 7, 1000], ids=lambda b: f"batch{b}")
def batch_rows(request, monkeypatch):
    monkeypatch.setattr(formats, "BATCH_ROWS", request.param)
    return request.param


# ====================================================== the fixtures
@pytest.mark.parametrize("name", list(TREES))
def test_fixtures_are_object_trees_written_by_root(name):
    with uproot.open(TREES[name]) as f:
        tree = f["event"]
        # TBranchElement: the branches of a class ROOT split; uproot writes none.
        assert tree["Event/HitsE/HitsE.time"].classname == "TBranchElement"
        assert tree["Event/HitsE"].typename == {"clones": "TClonesArray*",
                                                "vector": "vector<Hit>"}[name]
        assert tree["Event/HitsE/HitsE.time"].typename == "double[]"
        # The trap: uproot's count branch is the collection's first
        # member, itself an array, not a counter.
        assert tree["Event/HitsE/HitsE.time"].count_branch.name == "HitsE.fUniqueID"
        assert tree["Event/HitsE/HitsE.fUniqueID"].typename == "uint32_t[]"
    assert TREES[name].stat().st_size < 2**20


# ====================================================== reading
@pytest.mark.parametrize("name", list(TREES))
def test_reads_the_hits_of_the_collection(geometry, expected, name):
    hits = io.read_hits(TREES[name], geometry, layout=layout())
    assert_hits_equal(hits, expected)
    assert hits.event_id[0] == EV_N_BASE
    assert io.count_hits(TREES[name], layout=layout()) == expected.n_hits


@pytest.mark.parametrize("name", list(TREES))
def test_event_id_from_the_entry_number(geometry, expected, name):
    hits = io.read_hits(TREES[name], geometry, layout=layout(event_id="@entry"))
    # Every entry of the fixture has hits: the entry numbers are 0..n-1.
    np.testing.assert_array_equal(hits.event_id, np.arange(expected.n_events))
    np.testing.assert_array_equal(hits.event_offsets, expected.event_offsets)
    np.testing.assert_array_equal(hits.time_ns, expected.time_ns)


def test_entry_numbers_of_a_read_in_steps(geometry, expected, batch_rows):
    chunks = list(io.iter_hits(TREES["clones"], geometry, chunk_hits=50,
                               layout=layout(event_id="@entry")))
    np.testing.assert_array_equal(concatenate_hits(chunks).event_id,
                                  np.arange(expected.n_events))


@pytest.mark.parametrize("chunk_hits", [1, 33, 10**6])
def test_iter_hits_chunks_equal_read_hits(geometry, expected, batch_rows, chunk_hits):
    chunks = list(io.iter_hits(TREES["vector"], geometry, chunk_hits=chunk_hits,
                               layout=layout()))
    for chunk in chunks:
        assert chunk.n_hits <= chunk_hits or chunk.n_events == 1
    assert_hits_equal(concatenate_hits(chunks), expected)


def test_branches_by_their_own_names(geometry, expected):
    # uproot finds a nested branch by its own name too.
    hits = io.read_hits(TREES["clones"], geometry, layout=layout(
        event_id="ev_n", detector_id="HitsE.id", time_ns="HitsE.time", charge="HitsE.pe"))
    assert_hits_equal(hits, expected)


def test_no_charge_unless_named(geometry, expected):
    hits = io.read_hits(TREES["clones"], geometry, layout=layout(charge=None))
    assert hits.charge is None  # the tree has no branch 'charge'
    np.testing.assert_array_equal(hits.time_ns, expected.time_ns)


# ====================================================== what cannot be read
def _bad(tree, **changes):
    return io.RootLayout(**{"tree": tree, "kind": "jagged", **BRANCHES, "charge": None,
                            **changes})


UNREADABLE = {
    # (file, layout, the branch named, fragment)
    "flat layout given": (TREES["clones"], io.RootLayout(
        tree="event", **{k: v for k, v in BRANCHES.items() if k != "charge"}),
        "Event/HitsE/HitsE.id", "a flat tree has one value per entry (is the tree jagged?)"),
    "split collection": (TREES["clones"], _bad("event", time_ns="Event/HitsE"), "Event/HitsE",
                         "give the branch of one member, e.g. 'Event/HitsE/HitsE.id'"),
    "split event": (TREES["clones"], _bad("event", event_id="Event"), "Event",
                    "e.g. 'Event/ev_n'"),
    "members of two collections": (TREES["clones"], _bad("event", time_ns="Event/HitsM/HitsM.time"),
                                   "Event/HitsE/HitsE.id", "where 'Event/HitsM/HitsM.time' has"),
    "missing member": (TREES["vector"], _bad("event", time_ns="Event/HitsE/HitsE.t"),
                       "Event/HitsE/HitsE.t", "the closest: 'Event/HitsE/HitsE.time'"),
    "unsplit object": (DATA / "km2a_bad.root", _bad("unsplit"), "Event/ev_n",
                       "'Event' holds whole Event objects (stored unsplit)"),
    "unsplit object itself": (DATA / "km2a_bad.root", _bad("unsplit", event_id="Event"),
                              "Event", "holds whole Event objects (stored unsplit)"),
    "collection in a collection": (DATA / "km2a_bad.root", _bad(
        "nested", detector_id="Event/stations/stations.station",
        time_ns="Event/stations/stations.hits"), "Event/stations/stations.hits",
        "a collection inside a collection (std::vector<Hit>[])"),
    "member of a collection in a collection": (DATA / "km2a_bad.root", _bad(
        "nested", detector_id="Event/stations/stations.hits.id",
        time_ns="Event/stations/stations.hits.time"), "Event/stations/stations.hits.id",
        "'Event/stations/stations.hits' is a collection inside a collection"),
    "float32 time": (DATA / "km2a_bad.root", _bad("float32"), "Event/HitsE/HitsE.time",
                     "float32 cannot hold ns times"),
}


@pytest.mark.parametrize("case", list(UNREADABLE))
def test_unreadable_layouts_name_the_branch(geometry, case):
    path, bad_layout, column, fragment = UNREADABLE[case]
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry, layout=bad_layout)
    assert_input_error(info, path, column=column)
    assert fragment in str(info.value)
    assert len(str(info.value).splitlines()) == 1


def test_entry_number_needs_a_jagged_tree():
    with pytest.raises(InputError, match="needs the jagged layout"):
        io.RootLayout(event_id="@entry")
    with pytest.raises(InputError, match="can be the event_id only"):
        io.RootLayout(kind="jagged", time_ns="@entry")


def test_one_branch_for_two_fields(geometry):
    # One branch by two spellings: uproot keys the arrays of a read by the
    # branch's own name, so two fields would share one array.
    with pytest.raises(InputError, match="give each field a branch of its own name") as info:
        io.read_hits(TREES["clones"], geometry, layout=layout(detector_id="HitsE.id",
                                                               time_ns="Event/HitsE/HitsE.id"))
    assert_input_error(info, TREES["clones"], column="Event/HitsE/HitsE.id")


def test_entry_number_is_not_written(tmp_path, geometry, expected):
    with pytest.raises(InputError, match="names no branch to write"):
        io.write_hits_root(expected, geometry, tmp_path / "h.root",
                           io.RootLayout(kind="jagged", event_id="@entry"))
    assert list(tmp_path.iterdir()) == []


# ====================================================== the commands
def run(capsys, command: str, **paths) -> str:
    capsys.readouterr()
    words = shlex.split(command.format(data=DATA, geometry=GEOMETRY, **paths))
    code = main(words)
    err = capsys.readouterr().err
    assert code == 0, err
    return err


def test_bug_count_summed_a_jagged_count_branch(tmp_path, capsys):
    # The bug: the command of issue 13 ended in a traceback and exit 1, as
    # count() summed uproot's count branch of HitsE.time, HitsE.fUniqueID, an
    # array per entry. It reconstructs the events of the Parquet hits.
    run(capsys, "reconstruct {data}/km2a_clones.root " + OPTIONS
        + " --geometry {geometry} --output {out}/root.parquet -q", out=tmp_path)
    run(capsys, "reconstruct {data}/km2a_hits.parquet --geometry {geometry} "
        "--output {out}/parquet.parquet -q", out=tmp_path)
    a = pq.read_table(tmp_path / "root.parquet")
    b = pq.read_table(tmp_path / "parquet.parquet")
    assert a.num_rows == 300
    assert a.drop_columns([c for c in a.column_names if c == "run_id"]).equals(
        b.drop_columns([c for c in b.column_names if c == "run_id"]))


@pytest.mark.parametrize("name", list(TREES))
def test_convert_an_object_tree_to_parquet(tmp_path, capsys, geometry, expected, name):
    run(capsys, "convert {src} {out}/hits.parquet --geometry {geometry} " + OPTIONS
        + " --branch charge=Event/HitsE/HitsE.pe -q", src=TREES[name], out=tmp_path)
    assert_hits_equal(io.read_hits(tmp_path / "hits.parquet", geometry), expected)


#: Offsets of two calibrations of the same hits agree to this: the passes fit
#: the same events; only the order in which the per-detector sums are added
#: differs, ~1e-12 relative here (tests/test_documented_paths.py).
TOL_NS = 1e-9


def test_out_of_core_and_dask_give_the_in_memory_offsets(tmp_path, capsys):
    runs = {"parquet": "{data}/km2a_hits.parquet", "memory": "{data}/km2a_vector.root " + OPTIONS,
            "out_of_core": "{data}/km2a_vector.root " + OPTIONS + " --out-of-core --chunk-hits 500"}
    try:
        import distributed  # noqa: F401
        runs["workers"] = "{data}/km2a_vector.root " + OPTIONS + " --workers 2 --chunk-hits 500"
    except ImportError:
        pass
    found = {}
    for name, source in runs.items():
        run(capsys, f"calibrate {source} --geometry {{geometry}} -q --output {{out}}/{name}.csv "
            f"--summary {{out}}/{name}.json", out=tmp_path)
        found[name] = (np.genfromtxt(tmp_path / f"{name}.csv", delimiter=",", names=True,
                                     dtype=None, encoding="utf-8"),
                       json.loads((tmp_path / f"{name}.json").read_text()))
    # The ROOT file holds the Parquet file's hits bit for bit: the same offsets.
    assert (tmp_path / "memory.csv").read_bytes() == (tmp_path / "parquet.csv").read_bytes()
    reference, summary = found["memory"]
    assert (reference["status"] == "ok").all()
    for name, (offsets, s) in found.items():
        for column in ("offset_ns", "sigma_ns"):
            np.testing.assert_allclose(offsets[column], reference[column], rtol=0, atol=TOL_NS,
                                       err_msg=name)
        np.testing.assert_array_equal(offsets["n_hits"], reference["n_hits"])
        assert (s["inputs"]["n_events"], s["inputs"]["n_hits"]) == (300, 3829)
        assert s["passes"] == summary["passes"] and s["event_counts"] == summary["event_counts"]
    assert found["out_of_core"][1]["inputs"]["source"]["kind"] == "out_of_core"
    if "workers" in found:
        assert found["workers"][1]["inputs"]["source"]["kind"] == "dask"


def test_bad_layout_on_the_command_line_is_one_line(tmp_path, capsys):
    command = ("reconstruct {data}/km2a_clones.root --tree event --branch event_id=Event/ev_n "
               "--branch detector_id=Event/HitsE/HitsE.id --branch time_ns=Event/HitsE/HitsE.time "
               "--geometry {geometry} --output {out}/e.parquet")
    capsys.readouterr()
    code = main(shlex.split(command.format(data=DATA, geometry=GEOMETRY, out=tmp_path)))
    err = capsys.readouterr().err.strip()
    assert code == EXIT_BAD_INPUT
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "'Event/HitsE/HitsE.id'" in err and "is the tree jagged?" in err
    assert list(tmp_path.iterdir()) == []
