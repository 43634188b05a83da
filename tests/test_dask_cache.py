"""The columnar cache on a Dask cluster (eascal.sources.distributed with
``cache_dir``; eascal.io.hits_cache).

Each worker caches the partitions it reads, keyed by the file and the row
range: the calibration gives the same bits with and without the cache; a
second run reads the entries (they are not rewritten: the same inodes); a
changed input is read again and its entries rebuilt.
"""

import json
import os

import numpy as np
import pytest

from eascal import io
from eascal.calib import CalibrationConfig, calibrate
from eascal.geometry import ArrayGeometry
from eascal.io.hits_cache import list_cache
from eascal.sim.simulation import SimulationConfig, simulate

distributed = pytest.importorskip("distributed")

from eascal.sources.distributed import DaskSource  # noqa: E402

CHUNK, PARTITION = 10_000, 20_000


@pytest.fixture
def data(tmp_path):
    geometry = ArrayGeometry.square_grid(6, side=30.0)
    config = SimulationConfig(n_events=3_000, jitter_ns=1.0, hit_probability=0.7, seed=8)
    hits = simulate(geometry, config).hits
    path = tmp_path / "hits.parquet"
    io.write_hits(hits, geometry, path, row_group_size=5_000)
    return {"path": path, "geometry": geometry, "hits": hits}


def _calibrate(client, data, **options):
    with DaskSource(data["path"], data["geometry"], client=client, chunk_hits=CHUNK,
                    partition_hits=PARTITION, **options) as source:
        result = calibrate(source, data["geometry"], CalibrationConfig(min_hits=50))
        return result, len(source.partitions)


def _same(a, b):
    for name in ("offsets_ns", "sigma_ns", "n_hits", "status", "l_after", "m_after"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.characteristic_plane == b.characteristic_plane


def _headers(cache):
    """Each entry's header: the key it holds and when it was written (ns);
    an entry rewritten has a later one (not its inode: a directory removed
    and made again may get the same inode number)."""
    out = {}
    for e in list_cache(cache):
        header = cache / e["name"] / "header.json"
        out[e["name"]] = (os.stat(header).st_mtime_ns,
                          json.loads(header.read_text())["key"]["files"][0][2])
    return out


@pytest.mark.parametrize("persist", [False, True])
def test_the_workers_cache_their_partitions(client, data, tmp_path, persist):
    plain, n_partitions = _calibrate(client, data, persist=persist)
    cache = tmp_path / "cache"
    first, _ = _calibrate(client, data, persist=persist, cache_dir=cache)
    _same(plain, first)
    written = _headers(cache)
    assert len(written) == n_partitions >= 2
    assert sum(e["n_hits"] for e in list_cache(cache)) == data["hits"].n_hits
    again, _ = _calibrate(client, data, persist=persist, cache_dir=cache)
    _same(plain, again)
    assert _headers(cache) == written          # read, not rewritten


def test_a_changed_input_rebuilds_the_partitions_entries(client, data, tmp_path):
    cache = tmp_path / "cache"
    _calibrate(client, data, persist=False, cache_dir=cache)
    written = _headers(cache)
    assert all(mtime != 1 for _, mtime in written.values())
    os.utime(data["path"], ns=(1, 1))          # the same bytes, another modification time
    plain, _ = _calibrate(client, data, persist=False)
    rebuilt, _ = _calibrate(client, data, persist=False, cache_dir=cache)
    _same(plain, rebuilt)
    after = _headers(cache)
    assert set(after) == set(written)          # the same entries (file and rows) ...
    assert all(after[e][1] == 1 and after[e][0] > written[e][0] for e in after)  # ... rewritten
