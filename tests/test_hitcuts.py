"""The hit filter at read time (eascal.io.hitfilter): --min-charge, --hit-cut, --duplicates.

The data are a readout window as experiments record it, made from a clean
simulation (`eascal simulate` keeps one pulse per detector, as a single-hit
TDC: it writes no repeats, so they are added here):

- every true hit: status 5, charge in [1, 5];
- after-pulses behind 19 % of the true hits (the fraction of repeated
  (event, detector) pairs the issue reports), 200–600 ns later, at a
  fraction 0.05–0.9 of the charge, status 5;
- noise: zero-charge pulses on random detectors at random times in a
  ±2 µs window (earlier than the true hit or not), status 5; and events of
  noise only;
- glitches: status 1, a charge of 10 (larger than any true hit), 50 ns
  before a true hit.

The rows of each event are shuffled, so that "first" means the earliest
pulse, not the first row. With ``--min-charge 1e-3 --hit-cut status>=3
--duplicates first`` (or ``largest``) exactly the clean hits remain, and
what was dropped is known hit by hit: the tests compare with that exactly,
not with a tolerance.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from eascal import io
from eascal.calib import CalibrationConfig, calibrate
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.io import HitFilter, parse_hit_cut
from eascal.io.hitfilter import filter_event_hits
from eascal.sim.simulation import SimulationConfig, simulate
from eascal.sources import ParquetSource
from eascal.textformat import count

CLEAN = HitFilter("first", 1e-3, parse_hit_cut("status>=3"))
#: Offsets from sums taken in another order agree to rounding (tests/test_sources.py).
TOL_NS = 1e-9


@pytest.fixture(scope="module")
def geometry():
    return ArrayGeometry.square_grid(6, side=30.0)


def _dirty(clean: Hits, n_detectors: int, seed: int):
    """The readout-window rows of ``clean`` (module docstring) and the
    expected counts: {column: per-hit array}, counts."""
    rng = np.random.default_rng(seed)
    n = clean.n_hits
    event = np.repeat(np.arange(clean.n_events), clean.hits_per_event())
    det, t, q = clean.detector_index, clean.time_ns, clean.charge
    parts = [(event, det, t, q, np.full(n, 5), np.zeros(n, int))]  # kind 0: true
    after = np.flatnonzero(rng.random(n) < 0.19)
    parts.append((event[after], det[after], t[after] + rng.uniform(200, 600, after.size),
                  q[after] * rng.uniform(0.05, 0.9, after.size), np.full(after.size, 5),
                  np.ones(after.size, int)))
    n_noise = 2 * clean.n_events
    noise_event = rng.integers(0, clean.n_events, n_noise)
    centre = t[clean.event_offsets[noise_event]]
    parts.append((noise_event, rng.integers(0, n_detectors, n_noise),
                  centre + rng.uniform(-2000, 2000, n_noise), np.zeros(n_noise),
                  np.full(n_noise, 5), np.full(n_noise, 2, int)))
    glitch = np.flatnonzero(rng.random(n) < 0.05)
    parts.append((event[glitch], det[glitch], t[glitch] - 50.0, np.full(glitch.size, 10.0),
                  np.ones(glitch.size, int), np.full(glitch.size, 3, int)))
    # Events of noise only, between the others (ids not used by clean).
    n_empty = 40
    empty_event = clean.n_events + np.arange(n_empty)
    parts.append((np.repeat(empty_event, 3), rng.integers(0, n_detectors, 3 * n_empty),
                  rng.uniform(0, 1000, 3 * n_empty), np.zeros(3 * n_empty),
                  np.full(3 * n_empty, 5), np.full(3 * n_empty, 2, int)))
    ev, d, tt, qq, status, kind = (np.concatenate(c) for c in zip(*parts))
    event_ids = np.concatenate((clean.event_id, clean.event_id.max() + 1 + np.arange(n_empty)))
    # Place the empty events among the others, and shuffle the rows within each event.
    place = rng.permutation(event_ids.size)
    order = np.lexsort((rng.random(ev.size), place[ev]))
    rows = {"event_id": event_ids[ev[order]], "detector_id": d[order].astype(np.int32),
            "time_ns": tt[order], "charge": qq[order], "status": status[order].astype(np.int16)}
    kind = kind[order]
    count = {k: np.bincount(d[order][kind == k], minlength=n_detectors) for k in range(4)}
    expected = {"repeats_dropped": count[1], "cut_charge": count[2], "cut_hit_cut": count[3],
                "events_dropped": n_empty}
    return rows, expected


@pytest.fixture(scope="module")
def data(geometry, tmp_path_factory):
    """The clean hits, the dirty rows as Parquet, CSV and ROOT files, the
    expected counts."""
    root = tmp_path_factory.mktemp("hitcuts")
    config = SimulationConfig(n_events=1_500, jitter_ns=1.0, hit_probability=0.7, seed=31)
    clean = simulate(geometry, config).hits
    clean = replace(clean, charge=np.random.default_rng(4).uniform(1.0, 5.0, clean.n_hits))
    rows, expected = _dirty(clean, len(geometry), seed=5)
    rows["detector_id"] = geometry.detector_id[rows["detector_id"]].astype(np.int32)
    paths = {"parquet": root / "hits.parquet", "csv": root / "hits.csv"}
    pq.write_table(pa.table(rows), paths["parquet"], row_group_size=3_000)
    with open(paths["csv"], "w") as f:
        f.write(",".join(rows) + "\n")
        np.savetxt(f, np.column_stack([rows[k] for k in rows]), delimiter=",",
                   fmt=["%d", "%d", "%.17g", "%.17g", "%d"])
    try:
        import awkward as ak
        import uproot
    except ImportError:  # pragma: no cover - eascal[root] not installed
        return {"clean": clean, "rows": rows, "expected": expected, "paths": paths}
    paths["root"] = root / "hits.root"
    with uproot.recreate(paths["root"]) as f:
        f.mktree("hits", {k: v.dtype for k, v in rows.items()})
        f["hits"].extend(rows)
    # Jagged: one entry per event, the hits' columns as arrays.
    paths["root_jagged"] = root / "jagged.root"
    starts = np.flatnonzero(np.diff(rows["event_id"], prepend=-1) != 0)
    counts = np.diff(np.append(starts, rows["event_id"].size))
    jagged = {"event_id": rows["event_id"][starts]}
    jagged.update({k: ak.unflatten(v, counts) for k, v in rows.items() if k != "event_id"})
    with uproot.recreate(paths["root_jagged"]) as f:
        f.mktree("hits", {k: (v.type.content if isinstance(v, ak.Array) else v.dtype)
                          for k, v in jagged.items()})
        f["hits"].extend(jagged)
    return {"clean": clean, "rows": rows, "expected": expected, "paths": paths}


def _by_pair(hits: Hits):
    """The hits sorted by (event id, detector): comparable whatever their order in an event."""
    eid = np.repeat(hits.event_id, hits.hits_per_event())
    order = np.lexsort((hits.detector_index, eid))
    return (eid[order], hits.detector_index[order], hits.time_ns[order],
            None if hits.charge is None else hits.charge[order])


def _assert_same_hits(got: Hits, want: Hits):
    assert sorted(got.event_id.tolist()) == sorted(want.event_id.tolist())  # events shuffled
    for a, b in zip(_by_pair(got), _by_pair(want)):
        np.testing.assert_array_equal(a, b)


def _assert_counts(tally, expected):
    for name in ("repeats_dropped", "cut_charge", "cut_hit_cut"):
        np.testing.assert_array_equal(getattr(tally, name), expected[name], err_msg=name)
    assert tally.events_dropped == expected["events_dropped"]


# ============================================================ every reader
@pytest.mark.parametrize("fmt", ["parquet", "csv", "root", "root_jagged"])
@pytest.mark.parametrize("duplicates", ["first", "largest"])
def test_filter_leaves_the_clean_hits_in_every_reader(geometry, data, fmt, duplicates):
    if fmt not in data["paths"]:
        pytest.skip("uproot not installed")
    tally = io.HitTally.empty(len(geometry))
    layout = io.RootLayout(kind="jagged") if fmt == "root_jagged" else None
    hits = io.read_hits(data["paths"][fmt], geometry, tally=tally, layout=layout,
                        hit_filter=replace(CLEAN, duplicates=duplicates))
    _assert_same_hits(hits, data["clean"])
    _assert_counts(tally, data["expected"])


def test_without_cuts_first_keeps_the_earliest_pulse(geometry, data):
    """No cut: a noise pulse or a glitch earlier than the true hit wins."""
    rows = data["rows"]
    hits = io.read_hits(data["paths"]["parquet"], geometry, hit_filter=HitFilter("first"))
    eid, det, t, _ = _by_pair(hits)
    index = {d: i for i, d in enumerate(geometry.detector_id)}
    earliest = {}
    for e, d, tt in zip(rows["event_id"], rows["detector_id"], rows["time_ns"]):
        key = (int(e), index[int(d)])
        earliest[key] = min(earliest.get(key, np.inf), tt)
    want = np.array([earliest[(int(e), int(d))] for e, d in zip(eid, det)])
    np.testing.assert_array_equal(t, want)
    assert hits.n_hits == len(earliest)  # one hit per (event, detector), no event lost


def test_without_hit_cut_largest_keeps_the_glitch(geometry, data):
    """Without the status cut the glitches (charge 10, 50 ns early) are the largest pulses."""
    clean = data["clean"]
    hits = io.read_hits(data["paths"]["parquet"], geometry,
                        hit_filter=HitFilter("largest", min_charge=1e-3))
    _, _, t, q = _by_pair(hits)
    _, _, t_clean, _ = _by_pair(clean)
    glitched = q == 10.0
    assert glitched.sum() == data["expected"]["cut_hit_cut"].sum()
    np.testing.assert_array_equal(t[glitched], t_clean[glitched] - 50.0)
    np.testing.assert_array_equal(t[~glitched], t_clean[~glitched])


def test_min_charge_alone_keeps_repeats_an_error(geometry, data):
    with pytest.raises(InputError, match=r"give --duplicates first\|largest to keep one"):
        io.read_hits(data["paths"]["parquet"], geometry, hit_filter=HitFilter(min_charge=1e-3))


def test_duplicate_message_names_the_option(tmp_path, geometry):
    """Regression: the message of a repeated detector gave no way out."""
    path = tmp_path / "h.csv"
    path.write_text("event_id,detector_id,time_ns\n7,0,0.5\n7,1,1.5\n7,0,2.5\n")
    with pytest.raises(InputError) as info:
        io.read_hits(path, geometry)
    assert str(info.value).endswith("row 2: detector hit twice in event_id 7 (duplicate "
                                    "(event_id, detector_id)); give --duplicates "
                                    "first|largest to keep one")


# ======================================================= single events
def _filter(hit_filter, det, t, q, extra=None):
    offsets = np.array([0, len(det)])
    keep, tally = filter_event_hits(hit_filter, offsets, np.array(det), np.array(t, float),
                                    None if q is None else np.array(q, float),
                                    None if extra is None else np.array(extra, float), 3)
    return keep.tolist(), tally


def test_first_is_the_earliest_not_the_first_row():
    assert _filter(HitFilter("first"), [1, 0, 1], [5.0, 1.0, 2.0], None)[0] == [
        False, True, True]


def test_largest_ties_go_to_the_earliest_then_the_first_row():
    keep, _ = _filter(HitFilter("largest"), [1, 1, 1, 1], [5.0, 3.0, 3.0, 1.0],
                      [4.0, 4.0, 4.0, 2.0])
    assert keep == [False, True, False, False]


def test_a_cut_hit_is_no_repeat():
    keep, tally = _filter(HitFilter("error", cut=parse_hit_cut("quality==1")), [2, 2],
                          [0.0, 1.0], None, extra=[0, 1])
    assert keep == [False, True]
    assert tally.totals()["repeats_dropped"] == 0 and tally.cut_hit_cut.tolist() == [0, 0, 1]


@pytest.mark.parametrize("text, passes", [
    ("s==1", [False, True, False]), ("s!=1", [True, False, True]), ("s<1", [True, False, False]),
    ("s<=1", [True, True, False]), ("s>1", [False, False, True]), ("s>=1", [False, True, True]),
    ("s >= -1.5e0", [True, True, True]),
])
def test_hit_cut_operators(text, passes):
    assert parse_hit_cut(text).passes(np.array([0.0, 1.0, 2.0])).tolist() == passes


@pytest.mark.parametrize("text", ["status", "status>=", ">=3", "status=>3", "status>=3 or 1",
                                  "os.system('x')>1", "status>=3;", "status in 1"])
def test_hit_cut_parser_refuses_anything_else(text):
    with pytest.raises(ValueError, match="COLUMN OP NUMBER"):
        parse_hit_cut(text)


# ============================================ in memory = streamed = Dask
@pytest.mark.parametrize("chunk_hits", [1, 97, 5_000])
def test_chunking_changes_nothing(geometry, data, chunk_hits):
    """Chunks hold whole events: the filter sees the same events whatever their size."""
    whole = io.read_hits(data["paths"]["parquet"], geometry, hit_filter=CLEAN)
    with io.iter_hits(data["paths"]["parquet"], geometry, chunk_hits=chunk_hits,
                      hit_filter=CLEAN) as stream:
        chunks = list(stream)
    joined = io.chunks.concatenate_hits(chunks)
    np.testing.assert_array_equal(joined.event_offsets, whole.event_offsets)
    np.testing.assert_array_equal(joined.detector_index, whole.detector_index)
    np.testing.assert_array_equal(joined.time_ns, whole.time_ns)
    np.testing.assert_array_equal(joined.charge, whole.charge)
    _assert_counts(stream.tally, data["expected"])


def test_memory_streamed_and_dask_calibrate_alike(geometry, data):
    config = CalibrationConfig()
    path = data["paths"]["parquet"]
    memory = calibrate(io.read_hits(path, geometry, hit_filter=CLEAN), geometry, config)
    clean = calibrate(data["clean"], geometry, config)
    streamed_source = ParquetSource(path, geometry, chunk_hits=2_000, hit_filter=CLEAN)
    streamed = calibrate(streamed_source, geometry, config)
    _assert_counts(streamed_source.tally, data["expected"])
    for other in (clean, streamed):
        np.testing.assert_allclose(other.offsets_ns, memory.offsets_ns, rtol=0, atol=TOL_NS)
    pytest.importorskip("distributed")
    from eascal.sources.distributed import DaskSource, local_client

    client = local_client(1)
    try:
        source = DaskSource(path, geometry, client=client, chunk_hits=2_000,
                            partition_hits=4_000, hit_filter=CLEAN)
        assert len(source.partitions) > 1
        dask = calibrate(source, geometry, config)
        source.release()
    finally:
        client.close()
        client.cluster.close()
    np.testing.assert_allclose(dask.offsets_ns, memory.offsets_ns, rtol=0, atol=TOL_NS)
    _assert_counts(source.tally, data["expected"])


# ============================================================= commands
def _cli(*words):
    from eascal.cli import main

    return main([str(w) for w in words])


@pytest.fixture(scope="module")
def geometry_csv(geometry, tmp_path_factory):
    path = tmp_path_factory.mktemp("geometry") / "geometry.csv"
    io.write_geometry(geometry, path)
    return path


OPTIONS = ["--min-charge", "1e-3", "--hit-cut", "status>=3", "--duplicates", "first"]


@pytest.mark.parametrize("source", [[], ["--out-of-core", "--chunk-hits", "3000"]],
                         ids=["memory", "out_of_core"])
def test_calibrate_summary_counts_per_detector(geometry, geometry_csv, data, tmp_path, capsys,
                                               source):
    import json

    summary = tmp_path / "s.json"
    assert _cli("calibrate", data["paths"]["parquet"], "--geometry", geometry_csv, "--output",
                tmp_path / "o.csv", "--summary", summary, *OPTIONS, *source) == 0
    section = json.loads(summary.read_text())["hit_filter"]
    expected = data["expected"]
    assert section["duplicates"] == "first" and section["hit_cut"] == "status>=3"
    assert section["per_detector"]["detector_id"] == geometry.detector_id.tolist()
    for name in ("repeats_dropped", "cut_charge", "cut_hit_cut"):
        assert section["per_detector"][name] == expected[name].tolist()
        assert section["totals"][name] == int(expected[name].sum())
    assert section["totals"]["events_dropped"] == expected["events_dropped"]
    out = capsys.readouterr().out
    assert f"{count(int(expected['repeats_dropped'].sum()))} repeats dropped" in out


def test_reconstruct_and_convert_print_the_totals(geometry_csv, data, tmp_path, capsys):
    repeats = f"{count(int(data['expected']['repeats_dropped'].sum()))} repeats dropped"
    assert _cli("reconstruct", data["paths"]["csv"], "--geometry", geometry_csv, "--output",
                tmp_path / "e.parquet", *OPTIONS) == 0
    assert repeats in capsys.readouterr().out
    assert _cli("convert", data["paths"]["csv"], tmp_path / "clean.parquet", "--geometry",
                geometry_csv, *OPTIONS) == 0
    assert repeats in capsys.readouterr().out
    geometry = io.read_geometry(geometry_csv)
    _assert_same_hits(io.read_hits(tmp_path / "clean.parquet", geometry), data["clean"])


def test_without_options_nothing_changes(geometry, tmp_path):
    """The default filter reads the clean hits exactly as before (no summary section)."""
    hits = simulate(geometry, SimulationConfig(n_events=50, seed=2)).hits
    io.write_hits(hits, geometry, tmp_path / "h.parquet")
    stream = io.iter_hits(tmp_path / "h.parquet", geometry)
    read = io.chunks.concatenate_hits(list(stream))
    np.testing.assert_array_equal(read.time_ns, hits.time_ns)
    assert not stream.hit_filter.active and stream.tally.totals()["repeats_dropped"] == 0


def test_without_options_no_summary_section_and_no_line(geometry, geometry_csv, tmp_path,
                                                        capsys):
    import json

    hits = simulate(geometry, SimulationConfig(n_events=300, jitter_ns=1.0, seed=3)).hits
    io.write_hits(hits, geometry, tmp_path / "h.parquet")
    summary = tmp_path / "s.json"
    assert _cli("calibrate", tmp_path / "h.parquet", "--geometry", geometry_csv, "--output",
                tmp_path / "o.csv", "--summary", summary) == 0
    assert "hit_filter" not in json.loads(summary.read_text())
    assert "hit filter" not in capsys.readouterr().out
