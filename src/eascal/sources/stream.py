"""Passes that stream a hits dataset from disk: :class:`ParquetSource`, and
the pieces every pass source over chunks of hits shares.

:class:`ParquetSource` reads the dataset again on every pass with
:func:`eascal.io.iter_hits` (any format it reads), in chunks of whole events,
memory bounded by the chunk size (out-of-core), or, with ``cache_dir``, the
columnar cache of its first pass (:mod:`eascal.io.hits_cache`). For
:mod:`eascal.sources.distributed` too: :class:`PassArguments` (the arguments
of a pass), :func:`chunk_weights` (the weights of a chunk, with the checks of
the charges that depend on their use), :class:`HitRows` (where a hit of a
stream is, for those messages), :func:`check_stream_config`,
:func:`pass_of_chunk`, :func:`reduce_in_order` and :func:`prefetched`.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from eascal.errors import InputError
from eascal.hits import Hits
from eascal.io import DEFAULT_CHUNK_HITS, hits_cache, iter_hits

__all__ = [
    "DEFAULT_CHUNK_HITS", "PassArguments", "HitRows", "chunk_weights", "check_stream_config",
    "reduce_in_order", "pass_of_chunk", "prefetched", "ParquetSource",
]


@dataclass(frozen=True)
class PassArguments:
    """The arguments of one pass, as :func:`~eascal.calib.calibrate`
    gave them (copies, so that a later pass cannot change them).

    >>> args = PassArguments.of([0, 1.5], [True, False], None, None, "flat")
    >>> args.offsets, args.used
    (array([0. , 1.5]), array([ True, False]))
    """

    offsets: np.ndarray
    used: np.ndarray
    weights: str | None
    selection: object
    shape: str

    @classmethod
    def of(cls, offsets, used, weights, selection, shape) -> "PassArguments":
        return cls(np.array(offsets, dtype=np.float64), np.array(used, dtype=bool), weights,
                   selection, shape)


class HitRows:
    """Where hit ``i`` of a stream is: (file, row) where every hit is a row
    (``rows_per_file``, the files in order: Parquet, flat ROOT), else
    (path, None) and the hit index for the message.

    >>> rows = HitRows(Path("hits"), [Path("a.parquet"), Path("b.parquet")], [3, 5])
    >>> rows.where(4)
    (PosixPath('b.parquet'), 1, '')
    >>> HitRows(Path("h.csv")).where(4)
    (PosixPath('h.csv'), None, ' (hit 4)')
    """

    def __init__(self, path: Path, files=None, rows_per_file=None):
        self.path = path
        self.files = files
        self.starts = None if rows_per_file is None else np.cumsum([0] + list(rows_per_file))

    def where(self, i: int) -> tuple[Path, int | None, str]:
        """File, row (or None) and a note for the message, of hit ``i``."""
        if self.starts is None:
            return self.path, None, f" (hit {i})"
        k = int(np.searchsorted(self.starts, i, side="right")) - 1
        return self.files[k], int(i - self.starts[k]), ""


def chunk_weights(chunk: Hits, args: "PassArguments", rows: HitRows, first_hit: int):
    """Per-hit weights of a chunk as the kernels take them (None: unit
    weights), after the checks of the charges that :func:`eascal.io.iter_hits`
    cannot make (they depend on the use): a charge that cannot weight a fit,
    or a negative particle count of the LDF core, names its file and row.

    >>> chunk = Hits(np.array([0, 2]), np.zeros(2, np.int32), np.zeros(2), np.array([7]),
    ...              charge=np.array([2.0, 0.0]))
    >>> args = PassArguments.of([0.0], [True], "charge", None, "flat")
    >>> chunk_weights(chunk, args, HitRows(Path("h.parquet"), [Path("h.parquet")], [2]), 0)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: h.parquet, column 'charge', row 1: charge 0.0 cannot weight a fit (weights 'charge' needs charges > 0)
    """
    charge = chunk.charge
    if getattr(args.selection, "core", "centroid") == "ldf" and charge is not None:
        bad = np.flatnonzero(~(charge >= 0))
        if bad.size:
            file, row, hit = rows.where(first_hit + int(bad[0]))
            raise InputError(f"charge {charge[bad[0]]}{hit} is not a particle count (the core "
                             "'ldf' needs charges >= 0)", file=file, column="charge", row=row)
    mode = args.weights
    if mode is None:
        return None
    if mode != "charge":
        raise InputError(f"weights '{mode}' is not None or 'charge'")
    bad = np.flatnonzero(~(charge > 0))
    if bad.size:
        file, row, hit = rows.where(first_hit + int(bad[0]))
        raise InputError(f"charge {charge[bad[0]]}{hit} cannot weight a fit (weights 'charge' "
                         "needs charges > 0)", file=file, column="charge", row=row)
    return np.ascontiguousarray(charge, dtype=np.float64)


def check_stream_config(geometry, config, *, path, has_charge: bool, detector_id) -> None:
    """What every pass over a stream of chunks would fail on, from the schema.

    >>> from eascal.calib.config import CalibrationConfig
    >>> from eascal.geometry import ArrayGeometry
    >>> geometry = ArrayGeometry([1, 2], [0.0, 1.0], [0.0, 0.0])
    >>> check_stream_config(geometry, CalibrationConfig(weights="charge"), path="h.parquet",
    ...                     has_charge=False, detector_id=[1, 2])
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: h.parquet: weights 'charge' needs a 'charge' column (or the source was opened with use_charge=False)
    """
    if not np.array_equal(np.asarray(detector_id), geometry.detector_id):
        raise ValueError("the source was opened with another geometry than the one calibrated")
    if config.weights == "charge" and not has_charge:
        raise InputError("weights 'charge' needs a 'charge' column (or the source was opened "
                         "with use_charge=False)", file=path)
    selection = config.selection
    core = getattr(selection, "core", "centroid")
    if core == "given":
        raise InputError("the core 'given' needs per-event cores: a calibration has none")
    if core == "ldf" and not has_charge:
        raise InputError("the core 'ldf' needs a 'charge' column (the particle counts)",
                         file=path)


def reduce_in_order(statistics):
    """Merge PassStatistics (or any ``.merge``-able objects) left to right.

    The order is fixed, so that the sums have the same bits whatever ran
    where.

    >>> class Sum(int):
    ...     def merge(self, other):
    ...         return Sum(self + other)
    >>> reduce_in_order([Sum(1), Sum(2), Sum(3)])
    6
    """
    total = None
    for s in statistics:
        total = s if total is None else total.merge(s)
    if total is None:
        raise InputError("no hits")
    return total


def pass_of_chunk(chunk: Hits, geometry, args: PassArguments, weights, vectors=None):
    """The PassStatistics of one chunk, without its per-event arrays; with
    ``vectors``, the solver's products in the same sweep (calibration_pass).

    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.reco.selection import EventSelection
    >>> geometry = ArrayGeometry.square_grid(3, side=30.0)
    >>> chunk = Hits(np.array([0, 9]), np.arange(9, dtype=np.int32), np.zeros(9), np.array([1]))
    >>> args = PassArguments.of(np.zeros(9), np.ones(9, bool), None, EventSelection(), "flat")
    >>> stats = pass_of_chunk(chunk, geometry, args, None)
    >>> int(stats.count.sum()), stats.status is None
    (9, True)
    """
    from eascal.reco.passes import calibration_pass

    stats = calibration_pass(chunk, geometry, args.offsets, args.used, weights, None,
                             args.selection, args.shape, vectors)
    return replace(stats, status=None, l=None, m=None)


def prefetched(iterator, depth: int):
    """``iterator`` run ``depth`` items ahead in a thread (0: as it is).

    Reading (pyarrow, the checks of :mod:`eascal.io`) and the fits (numba,
    GIL released) then overlap. Exceptions are re-raised in order, where
    the item would have been; closing stops the thread at the next item.

    >>> list(prefetched(iter(range(5)), depth=2))
    [0, 1, 2, 3, 4]
    """
    if depth <= 0:
        yield from iterator
        return
    import queue

    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    end = object()

    def run():
        try:
            for item in iterator:
                if stop.is_set():
                    return
                q.put((item, None))
            q.put((end, None))
        except BaseException as err:  # noqa: BLE001 - handed to the consumer
            q.put((end, err))
        finally:
            close = getattr(iterator, "close", None)
            if close is not None:
                close()

    thread = threading.Thread(target=run, name="eascal-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            item, err = q.get()
            if item is end:
                if err is not None:
                    raise err
                return
            yield item
            item = None
    finally:
        stop.set()
        while thread.is_alive():
            try:  # unblock a put()
                q.get_nowait()
            except queue.Empty:
                pass
            thread.join(timeout=0.05)


# =========================================================== out of core
class ParquetSource:
    """Passes that stream a hits dataset from disk, one chunk at a time.

    Every pass reads the dataset with :func:`eascal.io.iter_hits` in chunks
    of whole events, fits each chunk with
    :func:`~eascal.reco.passes.calibration_pass` and merges the statistics in
    chunk order. Memory is bounded by the chunk size, not the dataset:
    about ``chunk_hits`` × 12 B (20 B with a charge) of hit columns for the
    chunk being fitted, as much for each one read ahead (``prefetch``), and
    the reader's buffers and copies (:func:`eascal.io.iter_hits`): measured,
    ~100 MB + ~60 B × ``chunk_hits``, so ~0.35 GB above the interpreter with
    the default 4·10⁶, whatever the dataset size (bench/out_of_core.py; ~30 MB
    more where Parquet is read a row group at a time). The input is checked on
    every pass as :func:`eascal.io.read_hits` checks it: bad rows raise the
    same :class:`~eascal.errors.InputError`, naming the file and the row.

    Parameters
    ----------
    path : str or os.PathLike
        A hits Parquet file or a directory of them (or a ``.root`` / ``.csv``
        file: every format :func:`eascal.io.iter_hits` reads).
    geometry : ArrayGeometry
        The geometry of the calibration (maps detector ids to indices).
    chunk_hits : int, optional
        Most hits per chunk (an event with more is a chunk of its own).
    use_charge : bool, optional
        Read the charge column when present (needed by ``weights='charge'``
        and by the conical-front fit's core).
    layout : eascal.io.RootLayout, optional
        Tree and branches of a ROOT file.
    hit_filter : eascal.io.HitFilter, optional
        Hit cuts and repeats resolved while reading (:func:`eascal.io.iter_hits`).
    prefetch : int, optional
        Chunks read ahead in a thread while the current one is fitted
        (default 0: read and fit in turn. On 2 cores numba already uses both and
        read-ahead gained nothing; it may on more, for one more chunk of memory).
    cache_dir : str or os.PathLike, optional
        Where the first pass writes the columnar cache of the checked hits
        (:mod:`eascal.io.hits_cache`: 12 B/hit + 16 B/event, + 8 B/hit with a
        charge) that later passes, and later sources on the same data, read
        instead of the input: the same chunks, the same bits, no decoding and
        no checks again. An entry of a changed input is rebuilt. Default None:
        every pass reads the input (``eascal calibrate --out-of-core`` gives
        one, :func:`eascal.io.hits_cache.default_cache_dir`).

    Attributes
    ----------
    n_events, n_hits : int or None
        Of the dataset, once a pass went through it (None before).
    tally : eascal.io.HitTally or None
        What the hit filter dropped, once a pass went through the dataset.
    first_pass, last_pass : PassArguments or None
        The arguments of the first and of the latest pass, to repeat them
        (:meth:`directions`).

    Raises
    ------
    InputError
        At construction, for a missing file or a bad schema (as
        :func:`eascal.io.iter_hits`).

    Examples
    --------
    A vertical shower (every detector of a 3 × 3 grid hit at the same time),
    read from a file on each pass:

    >>> import tempfile
    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.io import write_hits
    >>> from eascal.reco.selection import EventSelection
    >>> geometry = ArrayGeometry.square_grid(3, side=30.0)
    >>> hits = Hits(np.array([0, 9]), np.arange(9, dtype=np.int32), np.zeros(9), np.array([1]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_hits(hits, geometry, Path(d) / "h.parquet")
    ...     source = ParquetSource(Path(d) / "h.parquet", geometry, chunk_hits=4)
    ...     stats = source.run_pass(geometry, np.zeros(9), np.ones(9, bool), None,
    ...                             EventSelection(), "flat")
    >>> int(stats.count.sum()), source.n_events, source.format
    (9, 1, 'parquet')
    """

    def __init__(self, path, geometry, *, chunk_hits: int = DEFAULT_CHUNK_HITS,
                 use_charge: bool = True, layout=None, prefetch: int = 0, hit_filter=None,
                 cache_dir=None):
        if int(chunk_hits) < 1:
            raise InputError(f"chunk_hits must be at least 1, not {chunk_hits}")
        self.path = Path(path)
        self.geometry = geometry
        self.chunk_hits = int(chunk_hits)
        self.use_charge = bool(use_charge)
        self.layout = layout
        self.hit_filter = hit_filter
        self.prefetch = int(prefetch)
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self._cache_failed = False  # no room for it: said once, not tried again
        stream = self._stream()  # the schema is checked here
        try:
            self.has_charge = stream.has_charge
            self.format = stream.format
            # Hits a filter dropped leave no file row to name: the hit of the stream then.
            self._rows = (HitRows(self.path) if stream.hit_filter.active else
                          HitRows(self.path, stream.source.files, stream.source.rows_per_file))
        finally:
            stream.close()
        self._detector_id = geometry.detector_id.copy()
        self.n_events = self.n_hits = None
        self.tally = None
        self.first_pass = self.last_pass = None

    def __repr__(self) -> str:
        return f"ParquetSource({str(self.path)!r}, chunk_hits={self.chunk_hits})"

    def _stream(self):
        return iter_hits(self.path, self.geometry, chunk_hits=self.chunk_hits,
                         use_charge=self.use_charge, layout=self.layout,
                         hit_filter=self.hit_filter)

    def chunks(self):
        """(first hit, chunk) of one read of the dataset, in order: from the
        columnar cache when ``cache_dir`` holds a valid entry of the dataset,
        else from the input (writing the entry on the way, with ``cache_dir``)."""
        def located():
            with self._stream() as stream:
                key = self._cache_key(stream)
                self.tally, failed = yield from hits_cache.read_through(
                    stream, self.cache_dir, key, self.chunk_hits, len(self.geometry),
                    still_valid=lambda: self._cache_key(stream) == key)
                self._cache_failed |= failed  # no room: said once, not tried again
        return prefetched(located(), self.prefetch)

    def _cache_key(self, stream):
        """The key of the dataset's cache entry, or None without a cache."""
        if self.cache_dir is None or self._cache_failed:
            return None
        return hits_cache.cache_key(getattr(stream.source, "files", [self.path]), path=self.path,
                                    detector_id=self._detector_id, with_charge=self.has_charge,
                                    hit_filter=stream.hit_filter, layout=self.layout,
                                    chunk_hits=self.chunk_hits)

    def check(self, geometry, config) -> None:
        """Fail early, from the schema alone, on what every pass would fail on."""
        check_stream_config(geometry, config, path=self.path, has_charge=self.has_charge,
                            detector_id=self._detector_id)

    def _map(self, fn, args: PassArguments):
        """fn(chunk, weights) over the chunks, counting events and hits."""
        n_events = n_hits = 0
        for first, chunk in self.chunks():
            weights = chunk_weights(chunk, args, self._rows, first)
            yield fn(chunk, weights)
            n_events += chunk.n_events
            n_hits += chunk.n_hits
        self.n_events, self.n_hits = n_events, n_hits

    def run_pass(self, geometry, offsets, used, weights, selection, shape, vectors=None):
        args = PassArguments.of(offsets, used, weights, selection, shape)
        if self.first_pass is None:
            self.first_pass = args
        self.last_pass = args
        return reduce_in_order(self._map(
            lambda c, w: pass_of_chunk(c, geometry, args, w, vectors), args))

    def apply_operator(self, geometry, offsets, used, weights, selection, vectors):
        from eascal.reco.normal import operator_products

        args = PassArguments.of(offsets, used, weights, selection, "flat")
        return reduce_in_order(self._map(
            lambda c, w: operator_products(c, geometry, args.offsets, args.used, w, selection,
                                           vectors), args))

    def normal_matrix(self, geometry, offsets, used, weights, selection, variance):
        from eascal.reco.normal import normal_matrix

        args = PassArguments.of(offsets, used, weights, selection, "flat")
        return reduce_in_order(self._map(
            lambda c, w: normal_matrix(c, geometry, args.offsets, args.used, w, selection,
                                       variance), args))

    def directions(self, passes):
        """Per-event fits of one more read: for each chunk, ``(event_id,
        [(status, l, m) for each PassArguments in passes])``; with
        ``(source.first_pass, source.last_pass)`` the directions a
        calibration in memory keeps (``l_before``, ``l_after``, …)."""
        from eascal.reco.passes import calibration_pass

        for first, chunk in self.chunks():
            fits = []
            for args in passes:
                w = chunk_weights(chunk, args, self._rows, first)
                s = calibration_pass(chunk, self.geometry, args.offsets, args.used, w, None,
                                     args.selection, args.shape)
                fits.append((s.status, s.l, s.m))
            yield chunk.event_id, fits
