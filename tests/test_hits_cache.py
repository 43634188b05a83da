"""The columnar cache of out-of-core passes (eascal.io.hits_cache).

What is compared is exact: the cache holds the very chunks the reader hands
out (the same columns, the same cuts), so a calibration from it must give the
same bits as one from the input, not merely close offsets.
"""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from eascal import io
from eascal.calib import CalibrationConfig, calibrate
from eascal.geometry import ArrayGeometry
from eascal.io import hits_cache
from eascal.io.hitfilter import HitFilter
from eascal.sim.simulation import SimulationConfig, simulate
from eascal.sources import ParquetSource

#: Chunks small enough that the data are read in several of them.
CHUNK = 7_000


@pytest.fixture(scope="module")
def geometry():
    return ArrayGeometry.square_grid(6, side=30.0)


@pytest.fixture(scope="module")
def hits(geometry):
    return simulate(geometry, SimulationConfig(n_events=3000, seed=3)).hits


@pytest.fixture()
def data(hits, geometry, tmp_path):
    path = tmp_path / "h.parquet"
    io.write_hits(hits, geometry, path, row_group_size=5_000)
    return path


def _offsets(path, geometry, cache_dir, chunk=CHUNK, **kw):
    source = ParquetSource(path, geometry, chunk_hits=chunk, cache_dir=cache_dir, **kw)
    result = calibrate(source, geometry, CalibrationConfig())
    return result.offsets_ns.copy(), source


def _entries(cache_dir):
    return [e for e in hits_cache.list_cache(cache_dir) if not e["partial"]]


def _read_from_input_fails(monkeypatch):
    """Reading the input from here on is an error: the passes must use the cache."""
    from eascal.io.chunks import HitsStream

    def refuse(self):
        raise AssertionError("the input was read again")
    monkeypatch.setattr(HitsStream, "__next__", refuse)


@pytest.mark.parametrize("chunk", [CHUNK, 1, 10**9])
def test_offsets_from_the_cache_have_the_bits_of_the_input(data, geometry, tmp_path, chunk):
    reference, _ = _offsets(data, geometry, None, chunk)
    first, _ = _offsets(data, geometry, tmp_path / "c", chunk)   # writes the entry
    later, _ = _offsets(data, geometry, tmp_path / "c", chunk)   # reads it only
    assert first.tobytes() == reference.tobytes() == later.tobytes()
    assert len(_entries(tmp_path / "c")) == 1


def test_chunks_from_the_cache_are_the_readers_chunks(data, geometry, tmp_path):
    source = ParquetSource(data, geometry, chunk_hits=CHUNK, cache_dir=tmp_path / "c")
    read = list(source.chunks())
    cached = list(source.chunks())
    assert len(read) == len(cached) > 1
    for (a, x), (b, y) in zip(read, cached):
        assert a == b
        for name in ("event_offsets", "detector_index", "time_ns", "event_id"):
            assert getattr(x, name).tobytes() == getattr(y, name).tobytes()
            assert getattr(y, name).flags.writeable  # the kernels' own specialisation


def test_a_plain_pyarrow_file_with_a_charge(hits, geometry, tmp_path):
    path = tmp_path / "plain.parquet"
    charge = np.random.default_rng(1).uniform(0.5, 5.0, hits.n_hits)
    table = pq.read_table(_written(hits, geometry, tmp_path))
    pq.write_table(table.append_column("charge", [charge]), path)
    reference, _ = _offsets(path, geometry, None)
    _offsets(path, geometry, tmp_path / "c")
    later, source = _offsets(path, geometry, tmp_path / "c")
    assert later.tobytes() == reference.tobytes() and source.has_charge
    entry = _entries(tmp_path / "c")[0]
    # 12 B/hit + 8 B/hit of charge + 16 B/event (+ the header).
    expected = hits_cache.cache_bytes(hits.n_hits, hits.n_events, True)
    assert expected < entry["bytes"] < expected + 4096


def _written(hits, geometry, tmp_path):
    path = tmp_path / "eascal.parquet"
    io.write_hits(hits, geometry, path)
    return path


def test_a_hit_filter_gives_the_same_bits_and_tally(hits, geometry, tmp_path):
    # Repeat one hit of every 50th event: --duplicates first drops them again.
    rows = pq.read_table(_written(hits, geometry, tmp_path))
    starts = hits.event_offsets[:-1][::50]
    order = np.sort(np.concatenate([np.arange(hits.n_hits), starts]))
    path = tmp_path / "repeats.parquet"
    pq.write_table(rows.take(order), path)
    hit_filter = HitFilter(duplicates="first")
    reference, plain = _offsets(path, geometry, None, hit_filter=hit_filter)
    _offsets(path, geometry, tmp_path / "c", hit_filter=hit_filter)
    later, source = _offsets(path, geometry, tmp_path / "c", hit_filter=hit_filter)
    assert later.tobytes() == reference.tobytes()
    assert source.tally.totals() == plain.tally.totals()
    assert source.tally.totals()["repeats_dropped"] == starts.size


def test_later_passes_and_runs_do_not_read_the_input(data, geometry, tmp_path, monkeypatch):
    _offsets(data, geometry, tmp_path / "c")
    _read_from_input_fails(monkeypatch)
    _offsets(data, geometry, tmp_path / "c")


@pytest.mark.parametrize("change", ["append", "truncate", "touch", "geometry"])
def test_a_changed_input_invalidates_the_entry(hits, data, geometry, tmp_path, change):
    reference, _ = _offsets(data, geometry, tmp_path / "c")
    (before,) = _entries(tmp_path / "c")
    if change in ("append", "truncate"):
        n = hits.n_events + 200 if change == "append" else hits.n_events // 2
        more = simulate(geometry, SimulationConfig(n_events=max(n, 1), seed=3)).hits
        io.write_hits(more, geometry, data, row_group_size=5_000)
    elif change == "touch":
        st = os.stat(data)
        os.utime(data, ns=(st.st_atime_ns, st.st_mtime_ns + 1))
    else:
        # Two detectors swap their ids: the same file maps to other indices.
        ids = geometry.detector_id.copy()
        ids[[0, 1]] = ids[[1, 0]]
        geometry = ArrayGeometry(ids, geometry.x, geometry.y, geometry.z)
    expected, _ = _offsets(data, geometry, None)
    got, _ = _offsets(data, geometry, tmp_path / "c")
    assert got.tobytes() == expected.tobytes()
    if change == "geometry":  # another key of the same file: both entries are valid
        assert len(_entries(tmp_path / "c")) == 2
        return
    (after,) = _entries(tmp_path / "c")  # the stale entry is gone, not left beside
    assert after["n_hits"] == pq.ParquetFile(data).metadata.num_rows
    if change == "append":
        assert after["n_hits"] > before["n_hits"]


@pytest.mark.parametrize("damage", ["truncate_column", "header_edited", "header_garbage",
                                    "column_missing"])
def test_a_corrupt_entry_is_rebuilt_not_trusted(data, geometry, tmp_path, damage):
    reference, _ = _offsets(data, geometry, tmp_path / "c")
    (entry,) = _entries(tmp_path / "c")
    directory = tmp_path / "c" / entry["name"]
    if damage == "truncate_column":
        with open(directory / "time_ns.bin", "r+b") as f:
            f.truncate(os.path.getsize(directory / "time_ns.bin") - 8)
    elif damage == "header_edited":
        header = json.loads((directory / "header.json").read_text())
        header["n_hits"] -= 1
        (directory / "header.json").write_text(json.dumps(header))
    elif damage == "header_garbage":
        (directory / "header.json").write_text("{not json")
    else:
        os.remove(directory / "detector_index.bin")
    got, _ = _offsets(data, geometry, tmp_path / "c")
    assert got.tobytes() == reference.tobytes()
    (rebuilt,) = _entries(tmp_path / "c")
    assert rebuilt["n_hits"] == entry["n_hits"] and rebuilt["bytes"] == entry["bytes"]


def test_an_interrupted_first_pass_leaves_no_entry(data, geometry, tmp_path):
    source = ParquetSource(data, geometry, chunk_hits=CHUNK, cache_dir=tmp_path / "c")
    chunks = source.chunks()
    next(chunks)
    chunks.close()  # the pass stopped after its first chunk
    assert hits_cache.list_cache(tmp_path / "c") == []


def test_a_killed_first_pass_leaves_only_a_partial_entry(data, geometry, tmp_path):
    """A process killed mid-pass cannot clean up: what it leaves is never read
    as an entry, and ``clear`` removes it."""
    source = ParquetSource(data, geometry, chunk_hits=CHUNK, cache_dir=tmp_path / "c")
    chunks = source.chunks()
    next(chunks)
    partial = [p for p in (tmp_path / "c").iterdir()]
    assert len(partial) == 1 and partial[0].name.startswith(".partial-")
    kept = tmp_path / "kept"
    shutil.copytree(partial[0], kept)
    chunks.close()
    shutil.copytree(kept, partial[0])  # as a kill would have left it
    reference, _ = _offsets(data, geometry, None)
    got, _ = _offsets(data, geometry, tmp_path / "c")
    assert got.tobytes() == reference.tobytes()
    listed = hits_cache.list_cache(tmp_path / "c")
    assert sorted(e["partial"] for e in listed) == [False, True]
    n_files, n_bytes = hits_cache.clear_cache(tmp_path / "c")
    assert n_files > 0 and n_bytes == sum(e["bytes"] for e in listed)
    assert list((tmp_path / "c").iterdir()) == []


_KILLED_MID_PASS = """
import os, sys
from eascal.geometry import ArrayGeometry
from eascal.sources import ParquetSource
source = ParquetSource(sys.argv[1], ArrayGeometry.square_grid(6, side=30.0), chunk_hits=7000,
                       cache_dir=sys.argv[2])
chunks = source.chunks()
next(chunks)
os._exit(0)  # as a kill: no clean-up runs
"""


def test_a_killed_pass_leaves_a_partial_entry_the_next_writer_removes(data, geometry,
                                                                     tmp_path):
    """What a killed process left does not pile up: the next entry written on
    this host removes it; a partial entry of another host is left alone (its
    process cannot be seen from here), as is the running process's own."""
    cache = tmp_path / "c"
    subprocess.run([sys.executable, "-c", _KILLED_MID_PASS, str(data), str(cache)], check=True)
    left = hits_cache.list_cache(cache)
    assert [(e["partial"], e["orphaned"]) for e in left] == [(True, True)]
    other_host = cache / left[0]["name"].replace(hits_cache._host(), "elsewhere-host")
    shutil.copytree(cache / left[0]["name"], other_host)
    reference, _ = _offsets(data, geometry, None)
    got, _ = _offsets(data, geometry, cache)
    assert got.tobytes() == reference.tobytes()
    after = hits_cache.list_cache(cache)
    assert sorted((e["name"], e["partial"], e["orphaned"]) for e in after) == sorted(
        [(other_host.name, True, False), (_entries(cache)[0]["name"], False, False)])


def test_too_little_disk_is_one_warning_and_the_pass_goes_on(data, geometry, tmp_path,
                                                            monkeypatch):
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(hits_cache.shutil, "disk_usage",
                        lambda p: usage._replace(free=1000))
    reference, _ = _offsets(data, geometry, None)
    with pytest.warns(UserWarning, match="no columnar cache written") as caught:
        got, _ = _offsets(data, geometry, tmp_path / "c")
    assert got.tobytes() == reference.tobytes()
    assert len(caught) == 1  # once: a later pass finds no room either, but says it once
    assert hits_cache.list_cache(tmp_path / "c") == []


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "eascal.cli", *map(str, args)],
                          capture_output=True, text=True, env=env)


def test_cli_offsets_with_and_without_the_cache_are_the_same_file(data, geometry, tmp_path):
    geometry_csv = tmp_path / "g.csv"
    io.write_geometry(geometry, geometry_csv)
    common = [data, "--geometry", geometry_csv, "--out-of-core", "--chunk-hits", CHUNK]
    cache = tmp_path / "cache"
    runs = [["--no-cache"], ["--cache-dir", cache], ["--cache-dir", cache]]
    outputs = []
    for k, extra in enumerate(runs):
        out = tmp_path / f"o{k}.csv"
        done = _cli("calibrate", *common, "--output", out, *extra)
        assert done.returncode == 0, done.stderr
        outputs.append(out.read_bytes())
    assert outputs[0] == outputs[1] == outputs[2]
    listed = _cli("cache", "list", "--cache-dir", cache)
    assert listed.returncode == 0 and "1 entries" in listed.stdout
    cleared = _cli("cache", "clear", "--cache-dir", cache)
    assert cleared.returncode == 0 and cleared.stdout.startswith("removed 5 files (")
    assert list(cache.iterdir()) == []


def test_the_default_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert hits_cache.default_cache_dir() == tmp_path / "eascal"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert hits_cache.default_cache_dir() == hits_cache.Path.home() / ".cache" / "eascal"


def test_a_csv_input_is_cached_too(hits, geometry, tmp_path):
    """CSV has no row count without a read: the entry is written all the same."""
    path = tmp_path / "h.csv"
    small = simulate(geometry, SimulationConfig(n_events=300, seed=4)).hits
    io.write_hits_csv(small, geometry, path)
    reference, _ = _offsets(path, geometry, None, 1_000)
    _offsets(path, geometry, tmp_path / "c", 1_000)
    later, _ = _offsets(path, geometry, tmp_path / "c", 1_000)
    assert later.tobytes() == reference.tobytes()
    assert _entries(tmp_path / "c")[0]["n_hits"] == small.n_hits
