"""Passes on a Dask cluster (eascal.sources.distributed.DaskSource) against the in-memory ones.

Each partition's statistics are summed chunk by chunk on a worker and the
client merges the partitions in order: the same sums as in memory up to the
order of the additions, so the offsets agree to 1e-9 ns (rounding, see
tests/test_sources.py), and the result does not depend on the number of
workers at all (the same bits with 1 and 2).

One LocalCluster per worker count for the whole module, on loopback, with
processes (as ``eascal calibrate --workers`` starts it): each start costs a
few seconds.
"""

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from eascal import io
from eascal.calib import calibrate, CalibrationConfig
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.reco.reconstruction import EventSelection
from eascal.sim.simulation import SimulationConfig, simulate

from helpers import assert_input_error
from test_sources import TOL_NS, assert_same_result

distributed = pytest.importorskip("distributed")

from eascal.sources.distributed import (DaskSource, Partition, import_distributed,  # noqa: E402
                                        local_client, plan_partitions)

#: Hits per chunk within a partition: several chunks per partition.
CHUNK = 10_000


@pytest.fixture(scope="module", params=[1, 2], ids=lambda n: f"{n}workers")
def client(request):
    client = local_client(request.param)
    yield client
    client.close()
    client.cluster.close()


@pytest.fixture(scope="module")
def geometry():
    return ArrayGeometry.square_grid(6, side=30.0)


def _split(hits, cuts):
    """Hits of the events [a, b) for consecutive cuts."""
    for a, b in zip(cuts[:-1], cuts[1:]):
        lo, hi = hits.event_offsets[a], hits.event_offsets[b]
        yield replace(hits, event_offsets=hits.event_offsets[a:b + 1] - lo,
                      detector_index=hits.detector_index[lo:hi], time_ns=hits.time_ns[lo:hi],
                      event_id=hits.event_id[a:b],
                      charge=None if hits.charge is None else hits.charge[lo:hi],
                      timestamp_ns=None)


@pytest.fixture(scope="module")
def data(geometry, tmp_path_factory):
    """A premodulated simulation with charges, as one file (row groups of
    4000 rows, cut inside events) and as a directory of 3 files."""
    root = tmp_path_factory.mktemp("dask")
    config = SimulationConfig(n_events=4_000, jitter_ns=1.0, hit_probability=0.6, seed=21,
                              harmonics=((1, 0.1, 0.3),))
    hits = simulate(geometry, config).hits
    hits = replace(hits, charge=np.random.default_rng(2).uniform(0.5, 5.0, hits.n_hits))
    one = root / "one.parquet"
    io.write_hits(hits, geometry, one, row_group_size=4_000)
    directory = root / "dir"
    directory.mkdir()
    for k, part in enumerate(_split(hits, np.linspace(0, hits.n_events, 4).astype(int))):
        io.write_hits(part, geometry, directory / f"part-{k}.parquet")
    return {"hits": io.read_hits(one, geometry), "one": one, "dir": directory, "root": root}


CASES = {
    "directory, persisted": ("dir", {}, {}),
    "one file in row ranges, read every pass": ("one", {"partition_hits": 20_000,
                                                        "persist": False}, {}),
    "weights charge, premodulation auto": ("dir", {}, {"weights": "charge",
                                                       "premodulation": "auto"}),
    "rejection, reference detector": ("one", {"partition_hits": 15_000}, {
        "selection": EventSelection(reject_sigma=2.5), "reference_detector": 8}),
    "direct solver (normal_matrix on the workers)": ("dir", {}, {"solver": "direct"}),
    "cg solver (products fused into the pass)": ("one", {"partition_hits": 20_000},
                                                 {"solver": "cg"}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_dask_equals_in_memory(client, data, geometry, case):
    where, options, config_options = CASES[case]
    config = CalibrationConfig(min_hits=50, **config_options)
    source = DaskSource(data[where], geometry, client=client, chunk_hits=CHUNK, **options)
    if "partition_hits" in options:
        assert len(source.partitions) > 3
    result = calibrate(source, geometry, config)
    assert_same_result(calibrate(data["hits"], geometry, config), result)
    assert (source.n_events, source.n_hits) == (data["hits"].n_events, data["hits"].n_hits)


_BITS = {}


def test_the_result_does_not_depend_on_the_workers(client, data, geometry):
    """The same bits with 1 and 2 workers, and from one run to the next."""
    config = CalibrationConfig(min_hits=50)
    source = DaskSource(data["one"], geometry, client=client, chunk_hits=CHUNK,
                        partition_hits=15_000)
    offsets = calibrate(source, geometry, config).offsets_ns
    again = calibrate(source, geometry, config).offsets_ns
    assert offsets.tobytes() == again.tobytes()
    _BITS.setdefault("offsets", offsets)
    assert _BITS["offsets"].tobytes() == offsets.tobytes()


def test_partitions_hold_whole_events_and_every_row(data):
    hits = data["hits"]
    parts = plan_partitions(data["one"], partition_hits=17_000)
    assert len(parts) > 5
    rows = [p.rows for p in parts]
    assert rows[0][0] == 0 and rows[-1][1] == hits.n_hits
    assert all(a[1] == b[0] for a, b in zip(rows, rows[1:]))
    starts = set(hits.event_offsets.tolist())
    assert all(a in starts for a, _ in rows)  # every cut at an event start
    # A directory: one partition per file by default.
    assert [Path_name(p) for p in plan_partitions(data["dir"])] == \
        ["part-0.parquet", "part-1.parquet", "part-2.parquet"]


def test_a_single_file_is_cut_in_two_partitions_per_worker(client, data, geometry):
    workers = len(client.scheduler_info()["workers"])
    source = DaskSource(data["one"], geometry, client=client, chunk_hits=CHUNK)
    assert len(source.partitions) == 2 * workers
    assert len(DaskSource(data["dir"], geometry, client=client).partitions) == 3
    # Never below one chunk per partition.
    assert len(DaskSource(data["one"], geometry, client=client).partitions) == 1


def Path_name(p: Partition) -> str:  # noqa: N802 - a tiny helper
    assert p.rows is None
    return p.name


def test_bad_row_in_a_partition_names_the_file_and_row(client, data, geometry, tmp_path):
    """A non-finite time in the 3rd partition of a file: the io message of
    read_hits, the row counted in the file; persisted or not."""
    table = pq.read_table(data["one"])
    time_ns = table.column("time_ns").to_numpy().copy()
    time_ns[47_000] = np.nan
    bad = tmp_path / "bad.parquet"
    pq.write_table(table.set_column(2, "time_ns", pa.array(time_ns)), bad, row_group_size=4_000)
    with pytest.raises(InputError) as expected:
        io.read_hits(bad, geometry)
    for persist in (True, False):
        source = DaskSource(bad, geometry, client=client, chunk_hits=CHUNK,
                            partition_hits=20_000, persist=persist)
        with pytest.raises(InputError) as info:
            calibrate(source, geometry, CalibrationConfig(min_hits=50))
        assert_input_error(info, bad, column="time_ns", row=47_000)
        assert str(info.value) == str(expected.value)


def test_an_event_in_two_partitions_is_refused(client, data, geometry, tmp_path):
    """The files of a directory are checked against each other as io does:
    an event id in two files names both."""
    hits = data["hits"]
    directory = tmp_path / "dir"
    directory.mkdir()
    # Cut inside event 2000: its first hits in part-0, the rest in part-1.
    cut = int(hits.event_offsets[2000]) + 2
    table = pq.read_table(data["one"])
    pq.write_table(table.slice(0, cut), directory / "part-0.parquet")
    pq.write_table(table.slice(cut), directory / "part-1.parquet")
    source = DaskSource(directory, geometry, client=client, chunk_hits=CHUNK)
    with pytest.raises(InputError) as info:
        calibrate(source, geometry, CalibrationConfig(min_hits=50))
    eid = int(hits.event_id[2000])
    assert_input_error(info, directory / "part-1.parquet", column="event_id", row=0,
                       text=f"event_id {eid} is also in part-0.parquet")


def test_check_fails_from_the_schema_alone(client, data, geometry, tmp_path):
    path = tmp_path / "nocharge.parquet"
    io.write_hits(replace(data["hits"], charge=None), geometry, path)
    source = DaskSource(path, geometry, client=client)
    with pytest.raises(InputError) as info:
        source.check(geometry, CalibrationConfig(weights="charge"))
    assert_input_error(info, path, text="'charge' column")
    assert source._data is None  # nothing was sent to the cluster


def test_local_client_does_not_take_port_8787():
    # The bug: the cluster of `eascal calibrate --workers` put its HTTP server
    # on the fixed default port 8787, so that a second cluster on the machine
    # warned "Port 8787 is already in use" (an error under these tests' config).
    import socket
    import warnings

    holder = socket.socket()
    try:
        holder.bind(("127.0.0.1", 8787))
        holder.listen()
    except OSError:
        pass  # already held (by another cluster): the case itself
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            client = local_client(1)
        try:
            assert ":8787/" not in client.dashboard_link
            assert len(client.scheduler_info()["workers"]) == 1
        finally:
            client.close()
            client.cluster.close()
    finally:
        holder.close()


# ============================================================ without dask
def test_importing_eascal_does_not_import_dask():
    code = ("import sys, eascal, eascal.sources, eascal.sources.distributed, eascal.cli; "
            "sys.exit('dask' in sys.modules or 'distributed' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_missing_dask_is_one_actionable_line(monkeypatch, capsys, data, tmp_path):
    from eascal.cli import main

    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    with pytest.raises(InputError, match=r"install eascal\[dask\]"):
        import_distributed()
    io.write_geometry(ArrayGeometry.square_grid(6, side=30.0), tmp_path / "g.csv")
    code = main(["calibrate", str(data["dir"]), "--geometry", str(tmp_path / "g.csv"),
                 "--output", str(tmp_path / "o.csv"), "--workers", "2"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "install eascal[dask]" in err
    assert not (tmp_path / "o.csv").exists()


# =================================================================== CLI
def test_cli_scheduler_and_workers_equal_in_memory(client, data, geometry, tmp_path, capsys):
    """--scheduler ADDRESS (the fixture's cluster) and, once, --workers 1 (a
    LocalCluster of its own): the offsets of the in-memory calibration."""
    import json

    from eascal.cli import main

    io.write_geometry(geometry, tmp_path / "g.csv")
    runs = [("memory", [])]
    runs.append(("scheduler", ["--scheduler", client.scheduler.address, "--partition-hits",
                               "20000", "--chunk-hits", str(CHUNK)]))
    if len(client.scheduler_info()["workers"]) == 1:
        runs.append(("workers", ["--workers", "1", "--no-persist"]))
    found = {}
    for name, extra in runs:
        out = tmp_path / f"{name}.csv"
        summary = tmp_path / f"{name}.json"
        assert main(["calibrate", str(data["one"]), "--geometry", str(tmp_path / "g.csv"),
                     "--output", str(out), "--summary", str(summary), "--min-hits", "50",
                     *extra]) == 0, capsys.readouterr().err
        found[name] = (np.genfromtxt(out, delimiter=",", names=True)["offset_ns"],
                       json.loads(summary.read_text())["inputs"]["source"])
    for name, (offsets, source) in found.items():
        np.testing.assert_allclose(offsets, found["memory"][0], rtol=0, atol=TOL_NS)
        assert source["kind"] == ("memory" if name == "memory" else "dask")
    assert found["scheduler"][1]["partitions"] > 3


# ------------------------------------- the noise window and the front profile
@pytest.fixture(scope="module")
def realistic(geometry, tmp_path_factory):
    """Realistic showers with cores spread over the array (so that a profile
    can be learned) and 2 kHz of noise over a 10 µs readout window (about
    0.7 noise hits per event on 36 detectors), as one file cut inside
    events; charges from the simulation's LDF."""
    from eascal.sim.simulation import ShowerRealism
    realism = ShowerRealism(front="cone", thickness_ns=0.0, core_margin_m=10.0,
                            noise_rate_hz=2_000.0, noise_window_ns=10_000.0)
    sim = simulate(geometry, SimulationConfig(n_events=6_000, jitter_ns=1.0, seed=5,
                                              realism=realism))
    path = tmp_path_factory.mktemp("dask_realistic") / "noisy.parquet"
    io.write_hits(sim.hits, geometry, path, row_group_size=5_000)
    return {"hits": io.read_hits(path, geometry), "path": path}


REALISTIC_CASES = {
    "noise window and robust rejection": EventSelection(noise_window_ns=300.0, reject_sigma=4.0),
    "learned front profile, centroid cores": EventSelection(front_profile="learn"),
    "learned front profile, tilt mode, in a noise window": EventSelection(
        front_profile="learn", front_profile_mode="tilt", noise_window_ns=300.0),
}


@pytest.mark.parametrize("case", list(REALISTIC_CASES))
def test_dask_equals_in_memory_on_noisy_curved_fronts(client, realistic, geometry, case):
    """The noise window's dropped hits, the robust rejection and the profile's
    sums are merged like every other statistic: the same result as in
    memory to the rounding (TOL_NS), the same learned profile."""
    import warnings
    config = CalibrationConfig(min_hits=50, selection=REALISTIC_CASES[case])
    source = DaskSource(realistic["path"], geometry, client=client, chunk_hits=CHUNK,
                        partition_hits=12_000)
    assert len(source.partitions) > 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # an unconverged run must still agree
        memory = calibrate(realistic["hits"], geometry, config)
        result = calibrate(source, geometry, config)
    assert_same_result(memory, result)
    if config.selection.noise_window_ns is not None:
        # The window acted: it dropped noise hits (about 0.7 an event,
        # Poisson: thousands), counted per detector, the same on the workers.
        assert memory.dropped_hits.sum() > 1_000
        np.testing.assert_array_equal(result.dropped_hits, memory.dropped_hits)
    if config.selection.front_profile == "learn":
        assert memory.front_profile is not None and result.front_profile is not None
        np.testing.assert_allclose(result.front_profile.delay_ns, memory.front_profile.delay_ns,
                                   rtol=0, atol=TOL_NS)
        # The cone's delay rises with ρ: the profile learned something.
        assert np.max(memory.front_profile.delay_ns) > 1.0
