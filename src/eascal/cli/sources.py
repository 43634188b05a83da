"""Where the passes of ``eascal calibrate`` read the hits when they do not
fit in memory (:mod:`eascal.sources`): the options and the source they open."""

from __future__ import annotations

import contextlib
import sys

from eascal import interrupts
from eascal.cli.inputs import check_source_charge, hit_filter_of, input_layout, uses_charge
from eascal.errors import InputError

__all__ = ["add_source_arguments", "streamed", "open_source", "silence_distributed_logs"]


def add_source_arguments(parser) -> None:
    """The options of the pass sources, in a group of their own.

    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> add_source_arguments(p)
    >>> streamed(p.parse_args(["--chunk-hits", "1e6"]))
    'out_of_core'
    """
    from eascal.cli.types import positive_int
    from eascal.sources import DEFAULT_CHUNK_HITS
    from eascal.textformat import count

    g = parser.add_argument_group("data larger than memory (default: read all hits into memory)")
    g.add_argument("--out-of-core", action="store_true",
                   help="read the hits again on every pass, in chunks of whole events: memory "
                   "bounded by the chunk, not the data (--window, --events need the hits in "
                   "memory)")
    g.add_argument("--chunk-hits", type=positive_int, metavar="N",
                   help="hits per chunk of --out-of-core, --workers, --scheduler; alone, it "
                   f"implies --out-of-core (default: {count(DEFAULT_CHUNK_HITS)}, ~0.35 GB, "
                   "see eascal.sources)")
    where = g.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, metavar="N",
                       help="run the passes on a local Dask cluster of N processes (loopback; "
                       "needs eascal[dask]); one task per partition, kept in the workers' memory "
                       "(default: none, the passes run in this process)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the passes on the Dask cluster at ADDRESS (e.g. "
                       "tcp://host:8786); its workers must read HITS at the same path (give "
                       "an absolute one) and have eascal installed (default: none)")
    g.add_argument("--partition-hits", type=positive_int, metavar="N",
                   help="with --workers/--scheduler: cut the Parquet files into partitions of "
                   "about N hits, whole events (default: one partition per file of a "
                   "directory; a single file in two partitions per worker)")
    g.add_argument("--no-persist", action="store_true",
                   help="with --workers/--scheduler: read the partitions again on every pass "
                   "instead of keeping them in the workers' memory")


def streamed(args) -> str | None:
    """'dask', 'out_of_core' or None (in memory) from the source options.

    Raises
    ------
    InputError
        For --partition-hits or --no-persist without a Dask cluster, or
        --out-of-core with one (they exclude each other).

    Examples
    --------
    >>> import argparse
    >>> streamed(argparse.Namespace(workers=2, scheduler=None, out_of_core=False))
    'dask'
    >>> streamed(argparse.Namespace(workers=2, scheduler=None, out_of_core=True))
    Traceback (most recent call last):
    eascal.errors.InputError: --out-of-core and --workers exclude each other: the workers hold the partitions in their memory (--no-persist reads them again on every pass)
    """
    cluster = "--workers" if args.workers is not None else (
        "--scheduler" if args.scheduler is not None else None)
    if cluster is not None:
        if args.out_of_core:
            raise InputError(f"--out-of-core and {cluster} exclude each other: the workers "
                             "hold the partitions in their memory (--no-persist reads them "
                             "again on every pass)")
        return "dask"
    if args.partition_hits is not None or args.no_persist:
        raise InputError("--partition-hits and --no-persist need --workers or --scheduler")
    if args.out_of_core or args.chunk_hits is not None:
        return "out_of_core"
    return None


@contextlib.contextmanager
def open_source(args, geometry, kind, cache_dir=None):
    """The pass source of the source options (closes a cluster it starts),
    its columnar cache in ``cache_dir`` (None: none).

    Examples
    --------
    >>> import argparse, tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from eascal import ArrayGeometry, Hits, io
    >>> geometry = ArrayGeometry.square_grid(2, side=10.0)
    >>> hits = Hits(np.array([0, 3]), np.array([0, 1, 2], dtype=np.int32),
    ...             np.array([0.0, 1.0, 2.0]), np.array([1]))
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = Path(tmp) / "hits.parquet"
    ...     io.write_hits(hits, geometry, path)
    ...     args = argparse.Namespace(hits=path, chunk_hits=None, weights=None,
    ...                               front_slope=None, tree=None, layout=None, branch=[])
    ...     with open_source(args, geometry, "out_of_core") as source:
    ...         print(source.description["kind"], source.has_charge)
    out_of_core False
    """
    from eascal.sources import DEFAULT_CHUNK_HITS, ParquetSource

    chunk = args.chunk_hits or DEFAULT_CHUNK_HITS
    use_charge = uses_charge(args)
    layout = input_layout(args.hits, args)
    if kind == "out_of_core":
        source = ParquetSource(args.hits, geometry, chunk_hits=chunk, use_charge=use_charge,
                               layout=layout, hit_filter=hit_filter_of(args),
                               cache_dir=cache_dir)
        source.description = {"kind": "out_of_core", "chunk_hits": chunk,
                              "cache_dir": None if cache_dir is None else str(cache_dir)}
        check_source_charge(args, source.has_charge)
        yield source
        return
    from eascal.sources.distributed import DaskSource, connect_client, local_client

    with contextlib.ExitStack() as stack:
        if args.workers is not None:
            # A cluster interrupted while it starts cannot be closed (and
            # distributed's own clean-up at exit then fails with a
            # traceback): a signal waits until it is up and closes it.
            with interrupts.held():
                client = local_client(args.workers)
                stack.callback(client.cluster.close)
                stack.callback(client.close)
            where = f"LocalCluster of {args.workers} workers"
        else:
            client = connect_client(args.scheduler)
            stack.callback(client.close)
            where = args.scheduler
        source = DaskSource(args.hits, geometry, client=client, chunk_hits=chunk,
                            partition_hits=args.partition_hits, use_charge=use_charge,
                            persist=not args.no_persist, layout=layout,
                            hit_filter=hit_filter_of(args), cache_dir=cache_dir)
        stack.callback(source.release)
        stack.push(_quiet_on_interrupt(client if args.workers is not None else None))
        source.description = {"kind": "dask", "cluster": where, "chunk_hits": chunk,
                              "partitions": len(source.partitions),
                              "persist": source.persist,
                              "cache_dir": None if cache_dir is None else str(cache_dir)}
        check_source_charge(args, source.has_charge)
        try:
            yield source
        except BaseException:
            # A second Ctrl-C while the cluster closes would leave it half
            # closed: its closing is a section that a signal does not split.
            with interrupts.held():
                stack.__exit__(*sys.exc_info())
            raise


def _quiet_on_interrupt(local_client):
    """The exit callback that, on an interrupt, silences distributed and
    asyncio here and in the workers of ``local_client`` (a cluster of this
    run; None for a shared one, whose workers are not ours to silence)
    before the cluster closes: the tasks it cancels log their cancellation
    (a traceback here, a warning there) on stderr, where the interrupt's one
    line must stand alone."""

    def quiet(exc_type, exc, tb) -> bool:
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):
            silence_distributed_logs()
            if local_client is not None:
                # The workers' loops answer while their threads compute.
                local_client.run(silence_distributed_logs, on_error="ignore")
        return False

    return quiet


def silence_distributed_logs() -> None:
    """No more log records from distributed and asyncio in this process.

    >>> import logging
    >>> silence_distributed_logs()
    >>> logging.getLogger("distributed.worker").isEnabledFor(logging.CRITICAL)
    False
    >>> for name in ("distributed", "asyncio"):
    ...     logging.getLogger(name).setLevel(logging.NOTSET)
    """
    import logging

    for name in ("distributed", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)
