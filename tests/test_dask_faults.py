"""Faults of a Dask cluster in the middle of a calibration (eascal.sources.distributed).

- A worker process killed when it starts its k-th task of the second pass
  (a WorkerPlugin's task hook calls ``os._exit``; the starts are counted
  across the workers in files, so the kill is at one task of the run, the
  nanny's restarted worker running the plugin again):
  the scheduler reruns what was lost (the partitions that worker held are
  read again) and the calibration gives the same bits as without the kill:
  offsets, errors, the Characteristic Plane, compared exactly.
- The data path gone for the workers once the partitions are planned (a
  task hook moves the file away when the first pass task starts): one line
  naming the path, exit 2 through the command, no output written.

One LocalCluster of two process workers (as ``eascal calibrate --workers 2``
starts it) for the module; each test's hooks are unregistered after it.
"""

import os

import numpy as np
import pytest

from eascal import io
from eascal.calib import calibrate, CalibrationConfig
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.sim.simulation import SimulationConfig, simulate

distributed = pytest.importorskip("distributed")

from eascal.sources.distributed import DaskSource  # noqa: E402

#: Hits per chunk and per partition: 2 chunks in each of about 6 partitions.
CHUNK, PARTITION = 10_000, 20_000


class TaskHook(distributed.WorkerPlugin):
    """When the cluster starts its ``k``-th task whose key starts with
    ``prefix`` (counted across the workers and their restarts, by files in
    ``counter_dir`` created atomically), ``action`` in that worker: "kill"
    its process (``os._exit``: what a crash or the OOM killer does), "hide"
    the file ``path`` (moved aside: the data path gone for the workers once
    the client has planned the partitions)."""

    def __init__(self, prefix: str, k: int, counter_dir: str, action: str, path: str = ""):
        self.prefix, self.k, self.counter_dir = prefix, k, counter_dir
        self.action, self.path = action, path

    def transition(self, key, start, finish, **kwargs):
        name = key[0] if isinstance(key, tuple) else key
        if finish != "executing" or not str(name).startswith(self.prefix):
            return
        n = 1
        while True:  # this start's number: the first free one
            try:
                os.close(os.open(os.path.join(self.counter_dir, f"start-{n}"),
                                 os.O_CREAT | os.O_EXCL))
                break
            except FileExistsError:
                n += 1
        if n != self.k:
            return
        if self.action == "kill":
            os._exit(1)
        os.replace(self.path, self.path + ".hidden")


@pytest.fixture
def hooks(client):
    """Register TaskHooks on the cluster's workers for one test."""
    names = []

    def register(*args, **kwargs):
        names.append(f"task-hook-{len(names)}-{os.getpid()}-{id(names)}")
        client.register_plugin(TaskHook(*args, **kwargs), name=names[-1])

    yield register
    for name in names:
        client.unregister_worker_plugin(name)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A premodulated simulation of 3,000 events in one Parquet file of
    several row groups, its geometry, and the in-memory result."""
    root = tmp_path_factory.mktemp("faults")
    geometry = ArrayGeometry.square_grid(6, side=30.0)
    config = SimulationConfig(n_events=3_000, jitter_ns=1.0, hit_probability=0.7, seed=5,
                              harmonics=((1, 0.1, 0.3),))
    hits = simulate(geometry, config).hits
    path = root / "hits.parquet"
    io.write_hits(hits, geometry, path, row_group_size=5_000)
    io.write_geometry(geometry, root / "g.csv")
    return {"path": path, "geometry": geometry, "root": root, "n_hits": hits.n_hits}


def _calibrate(client, data, persist=True):
    config = CalibrationConfig(min_hits=50)
    with DaskSource(data["path"], data["geometry"], client=client, chunk_hits=CHUNK,
                    partition_hits=PARTITION, persist=persist) as source:
        result = calibrate(source, data["geometry"], config)
        return result, len(source.partitions), source.n_hits


def _assert_same_bits(a, b):
    for name in ("offsets_ns", "sigma_ns", "sigma_cp_ns", "n_hits", "status", "l_before",
                 "m_before", "l_after", "m_after"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.characteristic_plane == b.characteristic_plane
    assert a.passes == b.passes


@pytest.mark.parametrize("persist", [True, False], ids=["persist", "no-persist"])
def test_a_worker_killed_in_the_second_pass_changes_no_bit(client, hooks, data, tmp_path,
                                                           persist):
    reference, n_partitions, n_hits = _calibrate(client, data, persist)
    assert n_partitions >= 4 and n_hits == data["n_hits"]
    workers_before = set(client.scheduler_info()["workers"])
    counter, loads = tmp_path / "starts", tmp_path / "loads"
    counter.mkdir()
    loads.mkdir()
    # A pass's tasks start once the previous pass is gathered: the first
    # pass is the first n_partitions starts, the kill is at the second task
    # of the second pass (the first may be running on the other worker).
    kill_at = n_partitions + 2
    hooks("_map_task", kill_at, str(counter), "kill")
    hooks("_load_task", 0, str(loads), "kill")  # k = 0: counts, never acts
    result, _, n_hits_again = _calibrate(client, data, persist)
    starts = len(list(counter.iterdir()))
    # The killed task and whatever else that worker held or ran ran again.
    assert starts > kill_at and starts >= 2 * n_partitions + 1, starts
    # Every partition was loaded; one the killed worker held is read again
    # unless a copy of it lived on the other worker too (work stealing moves
    # a task and copies its partition), so more loads are not asserted.
    if persist:
        assert len(list(loads.iterdir())) >= n_partitions
    _assert_same_bits(result, reference)
    assert n_hits_again == n_hits
    # The nanny restarted the killed worker: a new process in its place.
    client.wait_for_workers(2, timeout=120)  # a busy machine starts a worker slowly
    assert set(client.scheduler_info()["workers"]) != workers_before


def test_a_data_path_the_workers_cannot_see_is_one_line(client, hooks, data, tmp_path):
    import shutil

    path = tmp_path / "hits.parquet"
    shutil.copy(data["path"], path)
    (tmp_path / "starts").mkdir()
    hooks("_map_task", 1, str(tmp_path / "starts"), "hide", str(path))
    with pytest.raises(InputError) as caught:
        _calibrate(client, {**data, "path": path}, persist=False)
    message = str(caught.value)
    assert str(path) in message and "\n" not in message
    assert "on the worker tcp://127.0.0.1:" in message


def test_cli_data_path_the_workers_cannot_see_exits_2(client, hooks, data, tmp_path, capsys):
    import shutil

    from eascal.cli import main

    path = tmp_path / "hits.parquet"
    shutil.copy(data["path"], path)
    out, summary = tmp_path / "offsets.csv", tmp_path / "s.json"
    (tmp_path / "starts").mkdir()
    hooks("_", 1, str(tmp_path / "starts"), "hide", str(path))
    code = main(["calibrate", str(path), "--geometry", str(data["root"] / "g.csv"),
                 "--output", str(out), "--summary", str(summary), "--min-hits", "50",
                 "--scheduler", client.scheduler.address, "--partition-hits", str(PARTITION),
                 "--chunk-hits", str(CHUNK), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and str(path) in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hits.parquet.hidden", "starts"]


def test_a_task_that_kills_every_worker_is_one_line(client, hooks, data, tmp_path):
    """A task whose worker dies as often as the scheduler allows (here once:
    allowed-failures 0 for this test) ends the calibration with one OSError
    line (the CLI's exit 1, "no output written"), not distributed's
    KilledWorker and its traceback."""
    def allowed(dask_scheduler, n=None):
        old = dask_scheduler.allowed_failures
        if n is not None:
            dask_scheduler.allowed_failures = n
        return old

    before = client.run_on_scheduler(allowed)
    counter = tmp_path / "counter"
    counter.mkdir()
    hooks("_map_task", 2, str(counter), "kill")
    client.run_on_scheduler(allowed, n=0)
    try:
        with pytest.raises(OSError, match=r"the Dask workers died running _map_task") as err:
            _calibrate(client, data)
        assert "\n" not in str(err.value)
    finally:
        client.run_on_scheduler(allowed, n=before)
