"""Hits made a chunk of events at a time (eascal.sim.draws) and written as they
are made (eascal simulate): the same bits as the whole simulation in memory.

Every comparison here is exact: each event draws from its own counter-based
streams (eascal.kernels.rng), so no chunking may change a single bit."""

import hashlib
import importlib.util
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from eascal import io
from eascal.cli.simulate import write_hits_as_made
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.io.formats import event_of_rows
from eascal.sim.draws import hit_columns
from eascal.sim.offset_changes import (OffsetChanges, OffsetJump, RunOffsetChanges,
                                       apply_offset_changes, run_mean_changes)
from eascal.sim.simulation import ShowerRealism, SimulationConfig, draw_showers, simulate

GRID = ArrayGeometry.square_grid(5, side=40.0)

CONFIGS = {
    "plane": SimulationConfig(n_events=300, jitter_ns=1.0, seed=3),
    "hit_probability": SimulationConfig(n_events=300, jitter_ns=1.0, hit_probability=0.6,
                                        seed=4),
    "realistic_noise": SimulationConfig(n_events=150, jitter_ns=1.0, seed=5, realism=ShowerRealism(
        noise_rate_hz=5e4, core_margin_m=20.0, trigger_hits=3)),
}


def columns_of(sim):
    h = sim.hits
    return [h.event_offsets, h.detector_index, h.time_ns, h.event_id, h.charge, h.timestamp_ns,
            sim.hit_particles, sim.hit_is_noise]


def concatenated(draws, chunk_hits):
    """The columns of draws.chunks(chunk_hits) joined (copies: the chunks reuse columns)."""
    parts, particles, noise = [], [], []
    for h in draws.chunks(chunk_hits):
        parts.append([h.event_offsets[1:] + (parts[-1][0][-1] if parts else 0),
                      h.detector_index.copy(), h.time_ns.copy(), h.event_id.copy(),
                      None if h.charge is None else h.charge.copy(), h.timestamp_ns.copy()])
    joined = [np.concatenate([[0]] + [p[0] for p in parts])]
    for k in range(1, 6):
        joined.append(None if parts[0][k] is None else np.concatenate([p[k] for p in parts]))
    return joined


@pytest.mark.parametrize("name", list(CONFIGS))
@pytest.mark.parametrize("chunk_hits", [1, 7, 60, 10**6])
def test_chunks_have_the_bits_of_the_whole_simulation(name, chunk_hits):
    config = CONFIGS[name]
    whole = simulate(GRID, config)
    draws = draw_showers(GRID, config)
    got = concatenated(draws, chunk_hits)
    for a, b in zip(columns_of(whole)[:6], got):
        if a is None:
            assert b is None
        else:
            np.testing.assert_array_equal(a, b)
    # The truth, filled as the chunks were: every column, bit for bit.
    for key, value in whole.truth_events().items():
        np.testing.assert_array_equal(draws.truth_events()[key], value, err_msg=key)


@pytest.mark.parametrize("name", list(CONFIGS))
def test_a_chunk_of_events_filled_on_its_own_has_its_bits_in_the_whole_run(name):
    # Events 41 ... 96 alone, into fresh columns, before and without any other.
    config = CONFIGS[name]
    whole = simulate(GRID, config)
    draws = draw_showers(GRID, config)
    e0, e1 = 41, 97
    rows = slice(whole.hits.event_offsets[e0], whole.hits.event_offsets[e1])
    columns = hit_columns(rows.stop - rows.start, draws.shower_hits)
    h = draws.fill(e0, e1, columns)
    np.testing.assert_array_equal(h.time_ns, whole.hits.time_ns[rows])
    np.testing.assert_array_equal(h.detector_index, whole.hits.detector_index[rows])
    np.testing.assert_array_equal(draws.truth.l[e0:e1], whole.l[e0:e1])
    if whole.hit_particles is not None:
        np.testing.assert_array_equal(columns.particles, whole.hit_particles[rows])
        np.testing.assert_array_equal(columns.is_noise, whole.hit_is_noise[rows])


def test_chunk_columns_are_allocated_once_and_bounded_by_the_chunk():
    draws = draw_showers(GRID, CONFIGS["hit_probability"])
    bases = {id(h.time_ns.base): h.time_ns.base.size for h in draws.chunks(100)}
    assert len(bases) == 2                     # two sets of columns taking turns
    assert max(bases.values()) <= 100          # no more rows than a chunk


def test_an_event_larger_than_the_chunk_is_a_chunk_of_its_own():
    draws = draw_showers(GRID, CONFIGS["plane"])        # 25 hits per event
    assert [h.n_events for h in draws.chunks(10)][:3] == [1, 1, 1]
    with pytest.raises(ValueError, match="chunk_hits"):
        draws.chunk_bounds(0)


def _sha1(path):
    table = pq.read_table(path)
    return {name: hashlib.sha1(table.column(name).to_numpy().tobytes()).hexdigest()
            for name in table.column_names}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_written_as_made_is_the_file_of_write_hits_byte_for_byte(tmp_path, name):
    config = CONFIGS[name]
    sim = simulate(GRID, config)
    changes = OffsetChanges((OffsetJump(int(sim.hits.timestamp_ns[120]), (2, 3), 1.5),), 0.8)
    moved = apply_offset_changes(sim, changes)
    io.write_hits(moved.hits, GRID, tmp_path / "whole.parquet", metadata={"run": "x"})
    counts, run_means = write_hits_as_made(draw_showers(GRID, config), config, changes,
                                           tmp_path / "made.parquet", metadata={"run": "x"},
                                           chunk_hits=97)
    assert (tmp_path / "whole.parquet").read_bytes() == (tmp_path / "made.parquet").read_bytes()
    assert _sha1(tmp_path / "whole.parquet") == _sha1(tmp_path / "made.parquet")
    np.testing.assert_array_equal(counts, sim.hits.detector_hit_counts(GRID.n_detectors))
    # The run means summed hit by hit over the chunks: the bits of the whole run's.
    assert run_means.tobytes() == run_mean_changes(sim, changes).tobytes()


def test_run_offset_changes_without_changes_leave_the_hits():
    config = CONFIGS["plane"]
    run = RunOffsetChanges(OffsetChanges(), GRID, config.seed, config.start_time_ns)
    h = next(draw_showers(GRID, config).chunks(100))
    before = h.time_ns.copy()
    assert run.move(h) is h and np.array_equal(h.time_ns, before)
    assert run.run_means().tolist() == [0.0] * GRID.n_detectors


def test_chunked_parquet_row_groups_do_not_depend_on_the_chunks(tmp_path):
    # Before, every chunk began a row group: a file written chunk by chunk
    # (eascal convert, eascal simulate) had other row groups than one written
    # whole. Now its bytes are those of write_hits of all the hits.
    sim = simulate(GRID, CONFIGS["realistic_noise"])
    io.write_hits(sim.hits, GRID, tmp_path / "whole.parquet", row_group_size=500)
    draws = draw_showers(GRID, CONFIGS["realistic_noise"])
    with io.open_hits_writer(tmp_path / "chunks.parquet", GRID, row_group_size=500) as w:
        for h in draws.chunks(333):
            w.write(h)
    assert (tmp_path / "whole.parquet").read_bytes() == (tmp_path / "chunks.parquet").read_bytes()
    groups = pq.ParquetFile(tmp_path / "chunks.parquet").metadata
    assert [groups.row_group(k).num_rows for k in range(groups.num_row_groups - 1)] == \
        [500] * (groups.num_row_groups - 1)


def test_a_failed_write_in_the_writer_thread_is_raised_and_leaves_no_file(tmp_path,
                                                                          monkeypatch):
    from eascal.io.parquet import ParquetHitsWriter

    calls = []
    original = ParquetHitsWriter._write

    def failing(self, hits):
        calls.append(hits.n_hits)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        original(self, hits)

    monkeypatch.setattr(ParquetHitsWriter, "_write", failing)
    config = CONFIGS["plane"]
    with pytest.raises(OSError, match="No space"):
        write_hits_as_made(draw_showers(GRID, config), config, OffsetChanges(),
                           tmp_path / "h.parquet", chunk_hits=1000)
    assert list(tmp_path.iterdir()) == []


def test_event_of_rows_is_the_last_event_starting_at_or_before_each_row():
    # Independent definition: one search per row (events without hits stepped over).
    rng = np.random.default_rng(11)
    for _ in range(200):
        counts = rng.integers(0, 4, rng.integers(1, 20))
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        n = int(offsets[-1])
        hits = Hits(offsets, np.zeros(n, np.int32), np.zeros(n), rng.integers(0, 99, counts.size))
        start = int(rng.integers(0, n + 1))
        stop = int(rng.integers(start, n + 1))
        expected = hits.event_id[np.searchsorted(offsets, np.arange(start, stop),
                                                 side="right") - 1]
        got = event_of_rows(hits, start, stop)
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, expected)


_SAPPHIRE = importlib.util.find_spec("sapphire")


@pytest.mark.skipif(_SAPPHIRE is None or importlib.util.find_spec("corsikaio") is None,
                    reason="needs corsikaio and hisparc-sapphire (its CORSIKA test files)")
def test_corsika_chunks_have_the_bits_of_simulate_corsika():
    from eascal.sim.corsika import read_corsika
    from eascal.sim.corsika_showers import (CorsikaShowers, draw_corsika_showers,
                                            simulate_corsika)

    data = Path(_SAPPHIRE.origin).parent / "tests" / "corsika" / "test_data"
    library = read_corsika([data / "1_2" / "DAT000000", data / "3_4" / "DAT000000"])
    geometry = ArrayGeometry.square_grid(10, side=135.0)
    config = SimulationConfig(n_events=200, jitter_ns=1.0, seed=6)
    corsika = CorsikaShowers(noise_rate_hz=1e4)
    whole = simulate_corsika(geometry, config, corsika, library=library)
    draws = draw_corsika_showers(geometry, config, corsika, library=library)
    for a, b in zip(columns_of(whole)[:6], concatenated(draws, 50)):
        np.testing.assert_array_equal(a, b)
    for key, value in whole.truth_events().items():
        np.testing.assert_array_equal(draws.truth_events()[key], value, err_msg=key)


def test_bench_bound_of_simulate_encodes_the_layout_of_write_hits(tmp_path):
    # Row 4e times pyarrow on the file write_hits makes: the same bytes.
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    try:
        spec = importlib.util.spec_from_file_location(
            "eascal_bench_run_stream", Path(__file__).resolve().parents[1] / "bench" / "run.py")
        bench = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = bench
        spec.loader.exec_module(bench)
    finally:
        sys.path.pop(0)
    sim = simulate(GRID, CONFIGS["hit_probability"])
    assert bench.parquet_encoding_seconds(sim, GRID, tmp_path / "bound.parquet") > 0
    io.write_hits(sim.hits, GRID, tmp_path / "h.parquet")
    assert (tmp_path / "bound.parquet").read_bytes() == (tmp_path / "h.parquet").read_bytes()


@pytest.mark.parametrize("ids", [[0, 1, 2, 3], [7, 3, 11, 5], [0, 1, 2, 2**40]])
def test_detector_ids_are_written_as_the_geometry_names_them(tmp_path, ids):
    # Ids 0 ... n - 1 are written from the indices without a lookup; any other
    # ids (int64 ones too) through the geometry.
    geometry = ArrayGeometry(ids, [0.0, 10.0, 0.0, 10.0], [0.0, 0.0, 10.0, 10.0])
    config = SimulationConfig(n_events=40, hit_probability=0.7, seed=2)
    sim = simulate(geometry, config)
    with io.open_hits_writer(tmp_path / "h.parquet", geometry, row_group_size=9) as w:
        for h in draw_showers(geometry, config).chunks(10):
            w.write(h)
    table = pq.read_table(tmp_path / "h.parquet")
    np.testing.assert_array_equal(table.column("detector_id").to_numpy(),
                                  np.asarray(ids)[sim.hits.detector_index])
    assert str(table.schema.field("detector_id").type) == ("int64" if max(ids) > 2**31 else
                                                           "int32")
