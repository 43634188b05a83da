"""Calibration passes on a ``dask.distributed`` cluster.

:class:`DaskSource` is a pass source (:mod:`eascal.sources`) whose data are
the *partitions* of a hits dataset: the files of a directory, or ranges of
row groups of one Parquet file cut only where no event straddles them
(:func:`plan_partitions`). Each pass maps one task per partition onto the
cluster; a task fits its partition chunk by chunk
(:func:`~eascal.reco.passes.calibration_pass`) and returns the partition's
:class:`~eascal.reco.passes.PassStatistics`; the client merges them in
partition order, so that the result does not depend on which worker ran
what, nor on the number of workers. By default (``persist=True``) every
partition is read once, checked as :func:`eascal.io.read_hits` checks it,
and kept in its worker's memory between passes; ``persist=False`` reads it
again on every pass (a cluster with less memory than the data).

Install with ``pip install 'eascal[dask]'``. Importing this module does not
import dask: that happens when a source or a cluster is made.

Example::

    from dask.distributed import Client, LocalCluster
    from eascal.sources.distributed import DaskSource

    with LocalCluster(n_workers=2, threads_per_worker=1) as cluster, Client(cluster) as client:
        result = calibrate(DaskSource("hits/", geometry, client=client), geometry, config)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eascal import io
from eascal.errors import InputError
from eascal.io import DEFAULT_CHUNK_HITS, hits_cache
from eascal.io.parquet import (ParquetHitsSource, check_hits_schema, hits_directory_files,
                               open_parquet)
from eascal.sources.stream import (HitRows, PassArguments, check_stream_config, chunk_weights,
                                   pass_of_chunk, reduce_in_order)

DASK_INSTALL = "pip install 'eascal[dask]'"


def import_distributed():
    """The ``distributed`` module, or an InputError naming the install command.

    >>> import pytest; _ = pytest.importorskip("distributed")  # the [dask] extra
    >>> import_distributed().__name__
    'distributed'
    """
    try:
        import dask  # noqa: F401
        import distributed
    except ImportError as err:
        missing = getattr(err, "name", None) or "dask"
        raise InputError(f"the Dask backend needs dask and distributed ({missing} is not "
                         f"installed): install eascal[dask] ({DASK_INSTALL})") from None
    return distributed


def local_client(n_workers: int):
    """A Client of a new LocalCluster on loopback: ``n_workers`` processes of
    one thread, its HTTP server (dashboard) on a free port. Close the client,
    then ``client.cluster``.

    >>> import pytest; _ = pytest.importorskip("distributed")  # the [dask] extra
    >>> client = local_client(1)  # a worker process starts: a few seconds
    >>> len(client.scheduler_info()["workers"])
    1
    >>> client.close(); client.cluster.close()
    """
    distributed = import_distributed()
    # ":0", any free port: None would mean the fixed default 8787, which a
    # second cluster on the machine (another calibration) already holds, and
    # distributed then warns that the port is in use.
    cluster = distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1,
                                       processes=True, host="127.0.0.1",
                                       dashboard_address=":0")
    return distributed.Client(cluster)


def connect_client(address: str, timeout_s: float = 20.0):
    """A Client of the Dask scheduler at ``address``, or an InputError of one line.

    The Client retries a refused connection until ``timeout_s``; a plain TCP
    connect first makes an address where nothing listens fail at once.

    >>> import socket
    >>> with socket.socket() as s:  # a port nobody listens on
    ...     _ = s.bind(("127.0.0.1", 0))
    ...     port = s.getsockname()[1]
    >>> try:
    ...     connect_client(f"tcp://127.0.0.1:{port}")
    ... except InputError as err:
    ...     print(err)
    cannot connect to the Dask scheduler at tcp://127.0.0.1:...: ...Connection refused
    """
    import socket

    distributed = import_distributed()
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(address)
        if scheme in ("tcp", "tls"):
            socket.create_connection(parse_host_port(location), timeout=timeout_s).close()
        return distributed.Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError, ValueError) as err:
        raise InputError(f"cannot connect to the Dask scheduler at {address}: {err}") from None


# ============================================================ partitions
@dataclass(frozen=True)
class Partition:
    """A part of a hits dataset made of whole events.

    ``rows`` None: the whole file (any format :func:`eascal.io.iter_hits`
    reads); else the rows ``[start, stop)`` of a Parquet file, read through
    the row groups that hold them, ``start`` and ``stop`` at event starts.

    >>> Partition("hits/part-01.parquet", (0, 1000)).name
    'part-01.parquet (rows 0-999)'
    """

    file: str
    rows: tuple[int, int] | None = None

    @property
    def first_row(self) -> int:
        return 0 if self.rows is None else self.rows[0]

    @property
    def name(self) -> str:
        if self.rows is None:
            return Path(self.file).name
        a, b = self.rows
        return f"{Path(self.file).name} (rows {a}-{b - 1})"


def _next_event_start(pf, row: int, group_starts: list[int]) -> int | None:
    """First row at or after ``row`` where a new event starts (None: none)."""
    import bisect

    k = bisect.bisect_right(group_starts, row) - 1
    previous = None
    if row > 0:
        j = bisect.bisect_right(group_starts, row - 1) - 1
        ids = pf.read_row_group(j, columns=["event_id"]).column(0).to_numpy()
        previous = ids[row - 1 - group_starts[j]]
    for g in range(k, len(group_starts) - 1):
        ids = pf.read_row_group(g, columns=["event_id"]).column(0).to_numpy()
        local = max(0, row - group_starts[g])
        ids = ids[local:]
        before = np.concatenate(([previous], ids[:-1])) if previous is not None else None
        if before is None:
            return group_starts[g] + local
        change = np.flatnonzero(ids != before)
        if change.size:
            return group_starts[g] + local + int(change[0])
        previous = ids[-1] if ids.size else previous
    return None


def plan_partitions(path, *, partition_hits: int | None = None) -> list[Partition]:
    """The partitions of a hits path.

    A directory: its ``*.parquet`` files in name order (as :func:`eascal.io.read_hits`),
    each one partition, or, with ``partition_hits``, each cut into row
    ranges of about that many rows, every cut moved forward to the start of
    the next event (an event is never split; finding it reads the
    ``event_id`` column of a row group or two per cut). A single Parquet
    file: likewise. A ``.root`` or ``.csv`` file: one partition.

    Examples
    --------
    Three events of 2, 3 and 2 hits, cut after about 3 rows (so after the
    first two events, the cut moved forward to where the third starts):

    >>> import tempfile
    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.hits import Hits
    >>> geometry = ArrayGeometry.square_grid(3, side=30.0)
    >>> hits = Hits(np.array([0, 2, 5, 7]), np.array([0, 1, 0, 1, 2, 0, 1], np.int32),
    ...             np.zeros(7), np.array([1, 2, 3]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     io.write_hits(hits, geometry, Path(d) / "h.parquet")
    ...     print([p.rows for p in plan_partitions(Path(d) / "h.parquet", partition_hits=3)])
    [(0, 5), (5, 7)]
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file or directory", file=path)
    if io.hits_file_format(path) != "parquet":
        return [Partition(str(path))]
    if partition_hits is not None and int(partition_hits) < 1:
        raise InputError(f"partition_hits must be at least 1, not {partition_hits}")
    files = hits_directory_files(path) if path.is_dir() else [path]
    out = []
    for file in files:
        with open_parquet(file) as pf:
            meta = pf.metadata
            n = meta.num_rows
            if partition_hits is None or n <= partition_hits:
                out.append(Partition(str(file)))
                continue
            group_starts = [0]
            for k in range(meta.num_row_groups):
                group_starts.append(group_starts[-1] + meta.row_group(k).num_rows)
            start = 0
            while start < n:
                cut = (_next_event_start(pf, start + int(partition_hits), group_starts)
                       if start + partition_hits < n else None)
                stop = n if cut is None else cut
                out.append(Partition(str(file), (start, stop)))
                start = stop
    return out


def _partition_stream(partition: Partition, geometry, chunk_hits: int, use_charge: bool,
                      layout=None, hit_filter=None):
    """The io stream of a partition's chunks, where its rows are, its first row."""
    file = Path(partition.file)
    # Hits a filter dropped leave no row of the file to name: the hit of the stream then.
    filtered = hit_filter is not None and hit_filter.active
    if partition.rows is None:
        stream = io.iter_hits(file, geometry, chunk_hits=chunk_hits, use_charge=use_charge,
                              layout=layout, hit_filter=hit_filter)
        rows = (HitRows(file) if filtered
                else HitRows(file, stream.source.files, stream.source.rows_per_file))
        return stream, rows, 0
    source = _RowRangeParquet(file, partition.rows)
    stream = io.HitsStream(source, geometry, int(chunk_hits), use_charge, hit_filter)
    if filtered:
        return stream, HitRows(file), 0
    return stream, HitRows(file, [file], [source.file_rows]), partition.first_row


class _RowRangeParquet(ParquetHitsSource):
    """Rows [a, b) of one Parquet file as an io source: the checks of
    :func:`eascal.io.iter_hits`, rows numbered in the file (the row-group
    reader reads the row groups that hold them)."""

    def __init__(self, file: Path, rows):
        self.path = file
        self.files = [file]
        self.rows = rows
        with open_parquet(file) as pf:
            self.has_charge = [check_hits_schema(pf, file)]
            meta = pf.metadata
            self.file_rows = meta.num_rows
            self.largest_row_group = max(meta.row_group(k).num_rows
                                         for k in range(meta.num_row_groups))
        self.n_rows = [rows[1] - rows[0]]

    def record_batches(self, pf, file, columns, batch_rows):
        meta = pf.metadata
        a, b = self.rows
        groups, pos, first = [], 0, None
        for k in range(meta.num_row_groups):
            n = meta.row_group(k).num_rows
            if pos + n > a and pos < b:
                groups.append(k)
                first = pos if first is None else first
            pos += n
        pos = first
        for batch in ParquetHitsSource.record_batches(pf, file, columns, batch_rows,
                                                      row_groups=groups):
            lo, hi = max(a - pos, 0), min(b - pos, batch.num_rows)
            pos += batch.num_rows
            if hi > lo:
                yield batch.slice(lo, hi - lo)
            if pos >= b:
                return

    def batches(self, file, with_charge, batch_rows, extra=None):
        offset = self.rows[0]
        try:
            for raw in super().batches(file, with_charge, batch_rows, extra):
                raw.first_row += offset
                yield raw
        except InputError as err:
            if err.row is None:
                raise
            raise InputError(err.reason, file=err.file, column=err.column,
                             row=err.row + offset) from None


# ================================================================= tasks
@dataclass(frozen=True)
class _Failed:
    """An InputError of a task, carried back whole (file, column, row): a
    pickled exception keeps only its message; the worker it failed on, and
    whether that worker saw no file at the error's path."""

    reason: str
    file: str | None
    column: str | None
    row: int | None
    worker: str | None = None
    missing: bool = False

    def error(self) -> InputError:
        reason = _worker_view(self.reason, self.file, self.worker) if self.missing else self.reason
        return InputError(reason, file=self.file, column=self.column, row=self.row)


def _task_worker() -> str | None:
    """The address of the worker running this task (None outside a worker)."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return None


def _worker_view(reason: str, file: str, worker: str | None) -> str:
    """The reason of a task that found no ``file``, naming its ``worker``, and
    saying so when this process (the client) sees the file: the path is
    then not one the workers share.

    >>> _worker_view("not a readable Parquet file: …", "/no/h.parquet", "tcp://10.0.0.2:4000")
    'no such file or directory on the worker tcp://10.0.0.2:4000'
    >>> import tempfile
    >>> with tempfile.NamedTemporaryFile() as f:
    ...     print(_worker_view("not a readable Parquet file: …", f.name, "tcp://10.0.0.2:4000"))
    no such file or directory on the worker tcp://10.0.0.2:4000, though this machine has it: the workers must read the data at the same path (a shared file system)
    """
    where = f" on the worker {worker}" if worker else " on a worker"
    if Path(file).exists():
        return (f"no such file or directory{where}, though this machine has it: the workers "
                "must read the data at the same path (a shared file system)")
    return f"no such file or directory{where}"


def _guarded(fn):
    """``fn`` returning a _Failed instead of raising an InputError, and
    passing a _Failed input on."""
    @functools.wraps(fn)
    def task(data, *args, **kwargs):
        if isinstance(data, _Failed):
            return data
        try:
            return fn(data, *args, **kwargs)
        except InputError as err:
            missing = err.file is not None and not Path(err.file).exists()
            return _Failed(err.reason, err.file, err.column, err.row, _task_worker(), missing)
    return task


def _gathered(client, futures):
    """The results of ``futures``; a task that killed every worker it was
    given (as often as the scheduler's ``allowed-failures`` allows: out of
    memory, a crash in a library) is an OSError of one line, the machine's
    fault and not the input's (exit 1, no output written)."""
    killed = import_distributed().KilledWorker
    try:
        return client.gather(futures)
    except killed as err:
        task = err.args[0] if err.args else "a task"
        task = task[0] if isinstance(task, tuple) else task
        raise OSError(f"the Dask workers died running {task} as many times as the scheduler "
                      "allows (distributed.scheduler.allowed-failures): out of memory? the "
                      "workers' logs say why") from None


def _raise_failed(results) -> None:
    """Raise the InputError of the first failed partition, in partition order
    (the one a reader going through the dataset would meet first)."""
    for r in results:
        if isinstance(r, _Failed):
            raise r.error()


@dataclass(eq=False)
class _Loaded:
    """A partition in a worker's memory: its chunks with their first rows."""

    partition: Partition
    chunks: list
    rows: HitRows
    tally: object = None  # the HitTally of the hit filter


def _chunks_of(data, geometry, chunk_hits, use_charge, layout, hit_filter=None, tally=None,
               cache_dir=None):
    """(first row, chunk) pairs of a loaded partition, or read from its file
    (through the worker's columnar cache of the partition in ``cache_dir``,
    when given: :func:`eascal.io.hits_cache.read_through`); what the hit
    filter dropped is added to ``tally`` (when given) at the end."""
    if isinstance(data, _Loaded):
        yield from data.chunks
        if tally is not None and data.tally is not None:
            tally.add(data.tally)
        return
    stream, _, first = _partition_stream(data, geometry, chunk_hits, use_charge, layout,
                                         hit_filter)
    with stream:
        key = None if cache_dir is None else _partition_key(data, stream, geometry, layout,
                                                             chunk_hits)
        read, _ = yield from hits_cache.read_through(
            stream, cache_dir, key, chunk_hits, len(geometry), first=first,
            still_valid=lambda: _partition_key(data, stream, geometry, layout,
                                               chunk_hits) == key)
    if tally is not None:
        tally.add(read)


def _partition_key(partition: Partition, stream, geometry, layout, chunk_hits):
    """The cache key of a partition's hits: its files and row range."""
    return hits_cache.cache_key(getattr(stream.source, "files", [partition.file]),
                                path=partition.file, detector_id=geometry.detector_id,
                                with_charge=stream.has_charge, hit_filter=stream.hit_filter,
                                layout=layout, rows=partition.rows, chunk_hits=chunk_hits)


def _rows_of(data, geometry, chunk_hits, use_charge, layout, hit_filter=None):
    if isinstance(data, _Loaded):
        return data.rows
    stream, rows, _ = _partition_stream(data, geometry, chunk_hits, use_charge, layout,
                                        hit_filter)
    stream.close()
    return rows


@_guarded
def _load_task(partition, geometry, chunk_hits, use_charge, layout, hit_filter=None,
               cache_dir=None):
    tally = io.HitTally.empty(len(geometry))
    chunks = list(_chunks_of(partition, geometry, chunk_hits, use_charge, layout, hit_filter,
                             tally, cache_dir))
    return _Loaded(partition, chunks,
                   _rows_of(partition, geometry, chunk_hits, use_charge, layout, hit_filter),
                   tally)


def _event_runs(event_ids: list) -> np.ndarray:
    """The distinct ids as runs of consecutive integers, shape (n, 2): [lo, hi]."""
    ids = np.unique(np.concatenate(event_ids)) if event_ids else np.zeros(0, np.int64)
    if ids.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    breaks = np.flatnonzero(np.diff(ids) != 1)
    lo = np.concatenate(([ids[0]], ids[breaks + 1]))
    hi = np.concatenate((ids[breaks], [ids[-1]]))
    return np.column_stack((lo, hi))


@_guarded
def _map_task(data, geometry, chunk_hits, use_charge, layout, kind, args, extra, with_ids,
              hit_filter=None, cache_dir=None):
    """One partition's statistics of a pass ('pass'), of the solver's
    operator ('operator') or normal matrix ('normal'); with ``with_ids``,
    also its event id runs (for the check across partitions); and what the
    hit filter dropped in it."""
    rows = _rows_of(data, geometry, chunk_hits, use_charge, layout, hit_filter)
    if kind == "pass":
        def fn(c, w):
            return pass_of_chunk(c, geometry, args, w, extra)
    else:
        from eascal.reco import normal

        function = normal.operator_products if kind == "operator" else normal.normal_matrix

        def fn(c, w):
            return function(c, geometry, args.offsets, args.used, w, args.selection, extra)
    results, ids, n_events, n_hits = [], [], 0, 0
    tally = io.HitTally.empty(len(geometry))
    for first, chunk in _chunks_of(data, geometry, chunk_hits, use_charge, layout, hit_filter,
                                   tally, cache_dir):
        results.append(fn(chunk, chunk_weights(chunk, args, rows, first)))
        if with_ids:
            ids.append(chunk.event_id)
        n_events += chunk.n_events
        n_hits += chunk.n_hits
    total = reduce_in_order(results) if results else None
    return total, (_event_runs(ids) if with_ids else None), n_events, n_hits, tally


@_guarded
def _directions_task(data, geometry, chunk_hits, use_charge, layout, passes, hit_filter=None,
                     cache_dir=None):
    from eascal.reco.passes import calibration_pass

    rows = _rows_of(data, geometry, chunk_hits, use_charge, layout, hit_filter)
    out = []
    for first, chunk in _chunks_of(data, geometry, chunk_hits, use_charge, layout, hit_filter,
                                   cache_dir=cache_dir):
        fits = []
        for args in passes:
            w = chunk_weights(chunk, args, rows, first)
            s = calibration_pass(chunk, geometry, args.offsets, args.used, w, None,
                                 args.selection, args.shape)
            fits.append((s.status, s.l, s.m))
        out.append((chunk.event_id, fits))
    return out


# ================================================================ source
class DaskSource:
    """Passes over the partitions of a hits dataset on a Dask cluster.

    Parameters
    ----------
    path_or_partitions : path or list of Partition
        A Parquet file or directory of them (partitioned by
        :func:`plan_partitions`; a ``.root`` or ``.csv`` file is one
        partition), or the partitions themselves.
    geometry : ArrayGeometry
    client : distributed.Client, optional
        The cluster's client (default: the current one, ``distributed.get_client()``).
    chunk_hits : int, optional
        Most hits per chunk within a partition (as :class:`~eascal.sources.ParquetSource`):
        what one fit call holds.
    partition_hits : int, optional
        Cut Parquet files into partitions of about this many rows (whole
        events, :func:`plan_partitions`). None (default): one partition per
        file of a directory; a single Parquet file is cut into two partitions
        per worker of the cluster (at least ``chunk_hits`` rows each).
    use_charge : bool, optional
        Read the charge column when present.
    persist : bool, optional
        Keep each partition's hits in its worker's memory between passes
        (default); False reads them again on every pass.
    layout : eascal.io.RootLayout, optional
        For a ROOT file.
    cache_dir : str or os.PathLike, optional
        A directory every worker sees at this path (its own disk or a shared
        one) for the columnar cache of the partitions it reads
        (:mod:`eascal.io.hits_cache`, keyed by the file and the row range):
        with ``persist`` the load of a later run on the same data reads it,
        without ``persist`` every pass after the first. Default None: no
        cache.

    Attributes
    ----------
    partitions : list of Partition
    n_events, n_hits : int or None
        Of the dataset, once a pass went through it.
    first_pass, last_pass : PassArguments or None
        As :class:`~eascal.sources.ParquetSource`.

    Raises
    ------
    InputError
        For a missing file, a bad schema, files of a directory that disagree on
        having a charge, or (here or on the first pass) dask not installed.

    Examples
    --------
    A vertical shower (every detector of a 3 × 3 grid hit at the same time)
    on a cluster in this process:

    >>> import pytest; distributed = pytest.importorskip("distributed")  # the [dask] extra
    >>> import tempfile
    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.hits import Hits
    >>> from eascal.reco.selection import EventSelection
    >>> geometry = ArrayGeometry.square_grid(3, side=30.0)
    >>> hits = Hits(np.array([0, 9]), np.arange(9, dtype=np.int32), np.zeros(9), np.array([1]))
    >>> with tempfile.TemporaryDirectory() as d, distributed.Client(
    ...         processes=False, n_workers=1, threads_per_worker=1,
    ...         dashboard_address=":0") as client:
    ...     io.write_hits(hits, geometry, Path(d) / "h.parquet")
    ...     with DaskSource(Path(d) / "h.parquet", geometry, client=client) as source:
    ...         stats = source.run_pass(geometry, np.zeros(9), np.ones(9, bool), None,
    ...                                 EventSelection(), "flat")
    >>> int(stats.count.sum()), source.n_events, len(source.partitions)
    (9, 1, 1)
    """

    def __init__(self, path_or_partitions, geometry, *, client=None,
                 chunk_hits: int = DEFAULT_CHUNK_HITS, partition_hits: int | None = None,
                 use_charge: bool = True, persist: bool = True, layout=None,
                 hit_filter=None, cache_dir=None):
        distributed = import_distributed()
        if int(chunk_hits) < 1:
            raise InputError(f"chunk_hits must be at least 1, not {chunk_hits}")
        self.client = client if client is not None else distributed.get_client()
        if isinstance(path_or_partitions, (str, Path)):
            self.path = Path(path_or_partitions)
            if partition_hits is None and self.path.is_file():
                partition_hits = self._auto_partition_hits(int(chunk_hits))
            self.partitions = plan_partitions(self.path, partition_hits=partition_hits)
        else:
            self.partitions = [p if isinstance(p, Partition) else Partition(str(p))
                               for p in path_or_partitions]
            if not self.partitions:
                raise InputError("no partitions to calibrate")
            self.path = Path(self.partitions[0].file)
        self.geometry = geometry
        self.chunk_hits = int(chunk_hits)
        self.use_charge = bool(use_charge)
        self.persist = bool(persist)
        self.layout = layout
        self.hit_filter = hit_filter
        self.cache_dir = None if cache_dir is None else str(cache_dir)
        # The schemas, on the client: every file's columns and whether all
        # have a charge (the files of a directory must agree, as in io).
        charges = {}
        for file in dict.fromkeys(p.file for p in self.partitions):
            stream = io.iter_hits(file, geometry, chunk_hits=1, use_charge=use_charge,
                                  layout=layout, hit_filter=hit_filter)
            charges[file] = stream.has_charge
            stream.close()
        self.has_charge = all(charges.values())
        if self.use_charge and any(charges.values()) and not self.has_charge:
            lacking = next(f for f, c in charges.items() if not c)
            having = next(f for f, c in charges.items() if c)
            raise InputError(f"missing column, which {Path(having).name} has: the files of a "
                             "dataset must share their columns (or use_charge=False)",
                             file=lacking, column="charge")
        self._detector_id = geometry.detector_id.copy()
        self._data = None
        self._ids_checked = False
        self.n_events = self.n_hits = None
        self.tally = None  # what the hit filter dropped, once a pass went through the data
        self.first_pass = self.last_pass = None

    def _auto_partition_hits(self, chunk_hits: int) -> int | None:
        """Rows per partition of a single Parquet file: two partitions per
        worker, of at least one chunk (None: not Parquet, one partition)."""
        if io.hits_file_format(self.path) != "parquet":
            return None
        with open_parquet(self.path) as pf:
            rows = pf.metadata.num_rows
        workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        return max(chunk_hits, -(-rows // (2 * workers)))

    def __repr__(self) -> str:
        return (f"DaskSource({str(self.path)!r}, {len(self.partitions)} partitions, "
                f"persist={self.persist})")

    # ------------------------------------------------------------ data
    def _options(self) -> dict:
        return {"geometry": self.geometry, "chunk_hits": self.chunk_hits,
                "use_charge": self.use_charge, "layout": self.layout,
                "hit_filter": self.hit_filter, "cache_dir": self.cache_dir}

    def _items(self):
        """What the tasks take: the futures of the loaded partitions, or the partitions."""
        if not self.persist:
            return self.partitions
        if self._data is None:
            self._data = self.client.map(_load_task, self.partitions, pure=False,
                                         **self._options())
        return self._data

    def release(self) -> None:
        """Drop the partitions kept in the workers' memory."""
        self._data = None

    def __enter__(self) -> "DaskSource":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def check(self, geometry, config) -> None:
        """Fail early, from the schemas alone, on what every pass would fail on;
        with ``persist``, start reading the partitions into the workers."""
        check_stream_config(geometry, config, path=self.path, has_charge=self.has_charge,
                            detector_id=self._detector_id)
        self._items()

    def _map(self, kind, args: PassArguments, extra=None):
        with_ids = not self._ids_checked
        futures = self.client.map(_map_task, self._items(), pure=False, kind=kind, args=args,
                                  extra=extra, with_ids=with_ids, **self._options())
        # Gathered and merged in partition order: the same bits for any
        # number of workers and any scheduling.
        results = _gathered(self.client, futures)
        _raise_failed(results)
        if with_ids:
            self._check_ids([r[1] for r in results])
            self._ids_checked = True
        self.n_events = sum(r[2] for r in results)
        self.n_hits = sum(r[3] for r in results)
        self.tally = io.HitTally.empty(len(self.geometry))
        for r in results:
            self.tally.add(r[4])
        return reduce_in_order(r[0] for r in results if r[0] is not None)

    def _check_ids(self, runs: list) -> None:
        """An event id in two partitions (split, or repeated) is an error."""
        table = [(int(lo), int(hi), k) for k, r in enumerate(runs) for lo, hi in r]
        table.sort()
        for (lo0, hi0, k0), (lo1, hi1, k1) in zip(table, table[1:]):
            if lo1 <= hi0:
                a, b = sorted((k0, k1))
                eid = lo1
                first, later = self.partitions[a], self.partitions[b]
                raise InputError(
                    f"event_id {eid} is also in {first.name}: an event must lie in one "
                    "partition and event ids must be unique across the partitions",
                    file=later.file, column="event_id", row=_locate(later, eid))

    # ---------------------------------------------------------- passes
    def run_pass(self, geometry, offsets, used, weights, selection, shape, vectors=None):
        args = PassArguments.of(offsets, used, weights, selection, shape)
        if self.first_pass is None:
            self.first_pass = args
        self.last_pass = args
        return self._map("pass", args, vectors)

    def apply_operator(self, geometry, offsets, used, weights, selection, vectors):
        args = PassArguments.of(offsets, used, weights, selection, "flat")
        return self._map("operator", args, vectors)

    def normal_matrix(self, geometry, offsets, used, weights, selection, variance):
        args = PassArguments.of(offsets, used, weights, selection, "flat")
        return self._map("normal", args, variance)

    def directions(self, passes):
        """As :meth:`eascal.sources.ParquetSource.directions`, partition by
        partition (one partition's fits on the client at a time)."""
        futures = self.client.map(_directions_task, self._items(), pure=False,
                                  passes=list(passes), **self._options())
        for future in futures:
            result = future.result()
            future.release()
            _raise_failed([result])
            yield from result


def _locate(partition: Partition, event_id: int):
    """First row of ``event_id`` in a Parquet partition (None elsewhere)."""
    file = Path(partition.file)
    if io.hits_file_format(file) != "parquet":
        return None
    with open_parquet(file, streaming=True) as pf:
        a, b = partition.rows if partition.rows is not None else (0, pf.metadata.num_rows)
        start = 0
        for batch in pf.iter_batches(columns=["event_id"]):
            ids = batch.column(0).to_numpy(zero_copy_only=False)
            found = np.flatnonzero(ids == event_id) + start
            found = found[(found >= a) & (found < b)]
            if found.size:
                return int(found[0])
            start += batch.num_rows
            if start >= b:
                break
    return None
