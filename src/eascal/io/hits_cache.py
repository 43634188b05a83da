"""The columnar cache of a hits dataset: what the passes read, checked once.

A calibration out of core (:class:`eascal.sources.ParquetSource`) reads its
input once per pass. Its first pass can write what the passes need of the
checked hits — per hit the int32 detector index and the float64 time
(12 B; + 8 B for a float64 charge when the source reads one), per event the
int64 offset and the int64 id (16 B) — as raw column files with a JSON header,
in a directory of their own (an *entry*) of a cache directory. Later passes
and later runs memory-map the columns and hand out chunks as slices of them:
no Parquet decoding, no checks again, memory bounded by the chunk (the pages of
a chunk, which the kernel drops under pressure).

When to use what
----------------
- :func:`cache_key`: what an entry is valid for — the resolved path, size and
  modification time (ns) of every file of the dataset, the geometry's detector
  ids (the index mapping depends on them), the hit filter, the charge, the ROOT
  layout, the row range of a partition and :data:`FORMAT_VERSION`.
- :func:`open_cached`: the valid entry of a key, or None (a missing, corrupt,
  truncated or stale entry is removed, never trusted).
- :class:`CacheWriter`: writes an entry chunk by chunk during a pass, under a
  hidden temporary name renamed at the end (:meth:`CacheWriter.commit`): an
  interrupted pass leaves nothing that looks valid.
- :func:`clear_cache`, :func:`list_cache`: what ``eascal cache`` does.
- :func:`reap_partials`: removes the partial entries of processes of this
  host that have ended without cleaning up (killed); a :class:`CacheWriter`
  calls it before it writes, so such leftovers do not pile up.
- :func:`default_cache_dir`: ``$XDG_CACHE_HOME/eascal``, else ``~/.cache/eascal``.

The chunks of an entry are those :func:`eascal.io.iter_hits` would make for the
same ``chunk_hits`` (whole events, each chunk as full as the next event allows;
an event larger than a chunk alone), so that a calibration gives the same bits
with and without the cache. Without a hit filter they follow from the event
offsets for any chunk size; with one they depend on the hits before the cut,
so the entry records the chunk ends of the pass that wrote it and its key
holds that chunk size.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import socket
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from eascal.hits import Hits
from eascal.options import option

__all__ = [
    "FORMAT_VERSION", "HitsCacheOptions", "default_cache_dir", "cache_key", "cache_bytes",
    "CachedHits", "open_cached", "CacheWriter", "greedy_chunk_ends", "clear_cache",
    "list_cache", "orphaned", "reap_partials",
]

#: Version of the entry layout; an entry of another version is stale.
FORMAT_VERSION = 1
#: Column files of an entry and their dtypes (little-endian, fixed).
COLUMNS = {"detector_index": "<i4", "time_ns": "<f8", "charge": "<f8",
           "event_offsets": "<i8", "event_id": "<i8", "chunk_ends": "<i8"}
#: Per-hit and per-event bytes of an entry (the README's figures).
HIT_BYTES, CHARGE_BYTES, EVENT_BYTES = 12, 8, 16
_HEADER = "header.json"
_PARTIAL = ".partial-"
_ENTRY_NAME = re.compile("[0-9a-f]{32}")
# A partial entry's name: the entry, then the host and pid of the process
# writing it (a cache directory may be shared by hosts), then a random tag.
_PARTIAL_NAME = re.compile(r"\.partial-[0-9a-f]{32}-(?P<host>.+)-(?P<pid>\d+)-[0-9a-f]{8}")
#: Free disk kept beyond an entry's size before one is written.
_DISK_MARGIN_BYTES = 64 << 20


@dataclass(frozen=True)
class HitsCacheOptions:
    """The command-line options of the cache (``eascal calibrate --out-of-core``).

    >>> HitsCacheOptions().directory() == default_cache_dir()
    True
    >>> HitsCacheOptions(no_cache=True).directory() is None
    True
    >>> HitsCacheOptions(cache_dir="c", no_cache=True)
    Traceback (most recent call last):
    eascal.errors.InputError: --cache-dir and --no-cache exclude each other
    """

    cache_dir: str | None = field(default=None, metadata=option(
        "--cache-dir", "the columnar cache of calibrate --out-of-core (and of the Dask "
        "workers, at the same path on each): the first read writes the checked hits there, "
        "later passes and runs read them (12 B/hit + 16 B/event; 'eascal cache clear' "
        "removes them)", metavar="DIR",
        default_text="$XDG_CACHE_HOME/eascal, else ~/.cache/eascal"))
    no_cache: bool = field(default=False, metadata=option(
        "--no-cache", "with --out-of-core, --workers or --scheduler: read and check the "
        "input on every read, without the columnar cache"))

    def __post_init__(self):
        if self.no_cache and self.cache_dir is not None:
            from eascal.errors import InputError

            raise InputError("--cache-dir and --no-cache exclude each other")

    def directory(self) -> Path | None:
        """The cache directory to use, or None for no cache."""
        if self.no_cache:
            return None
        return default_cache_dir() if self.cache_dir is None else Path(self.cache_dir)


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/eascal``, else ``~/.cache/eascal`` (the XDG default).

    >>> default_cache_dir().name
    'eascal'
    """
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "eascal"


def cache_bytes(n_hits: int, n_events: int, with_charge: bool) -> int:
    """Disk taken by an entry of ``n_hits`` hits in ``n_events`` events.

    >>> cache_bytes(100, 1, False), cache_bytes(100, 1, True)
    (1224, 2024)
    """
    return n_hits * (HIT_BYTES + (CHARGE_BYTES if with_charge else 0)) + n_events * EVENT_BYTES + 8


def cache_key(files, *, path, detector_id, with_charge: bool, hit_filter=None, layout=None,
              rows=None, chunk_hits: int | None = None) -> dict:
    """What an entry is valid for (JSON-able; equal keys, same hits).

    ``chunk_hits`` is part of it only with an active ``hit_filter`` (see the
    module docstring); ``rows`` is the row range of a partition.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     f = Path(d) / "h.parquet"
    ...     _ = f.write_bytes(b"1234")
    ...     key = cache_key([f], path=f, detector_id=[10, 11], with_charge=False)
    ...     os.utime(f, ns=(0, 1))
    ...     touched = cache_key([f], path=f, detector_id=[10, 11], with_charge=False)
    >>> key["files"][0][1], key == touched
    (4, False)
    """
    stats = []
    for file in files:
        st = os.stat(file)
        stats.append([str(Path(file).resolve()), int(st.st_size), int(st.st_mtime_ns)])
    ids = np.ascontiguousarray(detector_id, dtype=np.int64)
    filtered = hit_filter is not None and hit_filter.active
    return {"version": FORMAT_VERSION, "path": str(Path(path).resolve()), "files": stats,
            "detector_id_sha256": hashlib.sha256(ids.tobytes()).hexdigest(),
            "n_detectors": int(ids.size), "charge": bool(with_charge),
            "hit_filter": repr(hit_filter) if filtered else None,
            "layout": None if layout is None else repr(layout),
            "rows": None if rows is None else [int(r) for r in rows],
            "chunk_hits": int(chunk_hits) if filtered else None}


def _digest(data) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _entry_name(key: dict) -> str:
    """The entry's directory: a digest of what the key says of the data asked
    for, not of the files' state, so that a changed input meets its stale
    entry (and removes it) instead of leaving it behind."""
    return _digest({k: v for k, v in key.items() if k not in ("files", "version")})[:32]


def greedy_chunk_ends(event_offsets: np.ndarray, chunk_hits: int) -> np.ndarray:
    """The event index at the end of each chunk, as :func:`eascal.io.iter_hits`
    cuts chunks without a hit filter: whole events, as many as fit in
    ``chunk_hits``; an event larger than that alone.

    >>> greedy_chunk_ends(np.array([0, 2, 4, 9, 10]), 4).tolist()
    [2, 3, 4]
    """
    ends, e, n_events = [], 0, event_offsets.size - 1
    while e < n_events:
        stop = int(np.searchsorted(event_offsets, event_offsets[e] + chunk_hits,
                                   side="right")) - 1
        e = max(stop, e + 1)
        ends.append(min(e, n_events))
    return np.array(ends, dtype=np.int64)


# ================================================================ reading
class CachedHits:
    """A valid entry: its columns memory-mapped, handed out as chunks.

    Attributes
    ----------
    n_hits, n_events : int
    has_charge : bool
    tally : dict or None
        The counts of the hit filter of the pass that wrote it
        (:class:`~eascal.io.hitfilter.HitTally` fields).
    """

    def __init__(self, directory: Path, header: dict):
        self.directory = directory
        self.n_hits = int(header["n_hits"])
        self.n_events = int(header["n_events"])
        self.has_charge = bool(header["key"]["charge"])
        self.tally = header.get("tally")
        self._columns = {name: self._map(name, spec) for name, spec in header["columns"].items()}

    def _map(self, name: str, spec: dict) -> np.ndarray:
        n = int(spec["length"])
        if n == 0:
            return np.zeros(0, dtype=spec["dtype"])
        # Copy-on-write: the pages are read from the file, never written back;
        # writable views, so that the kernels run the specialisations they
        # compiled for the reader's arrays (a read-only array is another numba
        # type, compiled again: tens of seconds).
        return np.memmap(self.directory / f"{name}.bin", dtype=spec["dtype"], mode="c",
                         shape=(n,))

    def chunks(self, chunk_hits: int):
        """``(first hit, Hits)`` of every chunk, in order: views of the
        mapped columns, the offsets rebased per chunk.

        A change to a chunk stays in this process's memory; the entry is not
        written."""
        offsets = self._columns["event_offsets"]
        ends = self._columns.get("chunk_ends")
        if ends is None:
            ends = greedy_chunk_ends(np.asarray(offsets), int(chunk_hits))
        columns = self._columns
        start = 0
        for end in ends.tolist():
            a, b = int(offsets[start]), int(offsets[end])
            chunk = Hits(np.asarray(offsets[start:end + 1]) - a,
                         np.asarray(columns["detector_index"][a:b]),
                         np.asarray(columns["time_ns"][a:b]),
                         np.asarray(columns["event_id"][start:end]),
                         np.asarray(columns["charge"][a:b]) if self.has_charge else None)
            yield a, chunk
            start = end


def _valid_header(directory: Path, key: dict) -> dict | None:
    """The header of the entry if it is whole and made for ``key``, else None."""
    try:
        header = json.loads((directory / _HEADER).read_text())
        checksum = header.pop("checksum")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    if checksum != _digest(header) or header.get("key") != key:
        return None
    try:
        for name, spec in header["columns"].items():
            size = np.dtype(spec["dtype"]).itemsize * int(spec["length"])
            if os.stat(directory / f"{name}.bin").st_size != size:
                return None
    except (OSError, KeyError, TypeError, ValueError):
        return None
    return header


def open_cached(cache_dir, key: dict) -> CachedHits | None:
    """The entry of ``key`` in ``cache_dir``, or None when there is none.

    An entry that is not whole (a column shorter or longer than its header
    says, a header whose checksum fails) or not made for ``key`` (the input
    changed) is removed: it is rebuilt, never read.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     print(open_cached(d, {"version": FORMAT_VERSION}))
    None
    """
    directory = Path(cache_dir) / _entry_name(key)
    if not directory.exists():
        return None
    header = _valid_header(directory, key)
    if header is not None:
        cached = CachedHits(directory, header)
        offsets = cached._columns["event_offsets"]
        if offsets.size == cached.n_events + 1 and offsets[0] == 0 and \
                offsets[-1] == cached.n_hits:
            return cached
    shutil.rmtree(directory, ignore_errors=True)
    return None


# ================================================================ writing
class CacheWriter:
    """Writes the entry of ``key`` from the chunks of one pass.

    :meth:`add` each chunk in order, then :meth:`commit` with the stream's
    tally once the pass went through the whole input; :meth:`abort` (or a
    missing commit) leaves nothing. A disk too small or full gives one
    warning and the pass goes on without a cache (``active`` False,
    ``failed`` True).

    Examples
    --------
    >>> import tempfile
    >>> hits = Hits(np.array([0, 2, 3]), np.array([0, 1, 1], np.int32), np.arange(3.0),
    ...             np.array([7, 8]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     key = {"version": FORMAT_VERSION, "charge": False}
    ...     writer = CacheWriter(d, key, expected_hits=3, with_charge=False)
    ...     writer.add(hits)
    ...     _ = writer.commit()
    ...     cached = open_cached(d, key)
    ...     print([c.event_id.tolist() for _, c in cached.chunks(2)])
    [[7], [8]]
    """

    def __init__(self, cache_dir, key: dict, *, expected_hits: int, with_charge: bool,
                 record_chunks: bool = False):
        self.key = key
        self.cache_dir = Path(cache_dir)
        self.target = self.cache_dir / _entry_name(key)
        self.with_charge = bool(with_charge)
        self.active = False
        self.failed = False  # the disk had no room (warned)
        self._files = {}
        self._lengths = {}
        self._temp = None
        names = ["detector_index", "time_ns", "event_offsets", "event_id"]
        names += ["charge"] if self.with_charge else []
        names += ["chunk_ends"] if record_chunks else []
        need = cache_bytes(int(expected_hits), 0, self.with_charge)
        try:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
            free = shutil.disk_usage(self.cache_dir).free
            if free < need + _DISK_MARGIN_BYTES:
                self._warn(f"{free / 1e9:.2f} GB free, {need / 1e9:.2f} GB needed")
                return
            reap_partials(self.cache_dir)
            self._temp = self.cache_dir / (f"{_PARTIAL}{self.target.name}-{_host()}-"
                                           f"{os.getpid()}-{os.urandom(4).hex()}")
            self._temp.mkdir()
            for name in names:
                self._files[name] = open(self._temp / f"{name}.bin", "wb")
                self._lengths[name] = 0
        except OSError as err:
            self._warn(err.strerror or str(err))
            self.abort()
            return
        self.active = True
        self._n_hits = self._n_events = 0
        self._write("event_offsets", np.zeros(1, dtype=np.int64))

    def _warn(self, why: str) -> None:
        self.failed = True
        warnings.warn(f"{self.cache_dir}: no columnar cache written ({why}); the passes read "
                      "the input each time", UserWarning, stacklevel=3)

    def _write(self, name: str, values: np.ndarray) -> None:
        values = np.ascontiguousarray(values, dtype=COLUMNS[name])
        self._files[name].write(memoryview(values).cast("B"))
        self._lengths[name] += values.size

    def add(self, chunk: Hits) -> None:
        """Append one chunk (the next in the pass)."""
        if not self.active:
            return
        try:
            self._write("detector_index", chunk.detector_index)
            self._write("time_ns", chunk.time_ns)
            if self.with_charge:
                self._write("charge", chunk.charge)
            self._write("event_offsets", chunk.event_offsets[1:] + self._n_hits)
            self._write("event_id", chunk.event_id)
            self._n_hits += chunk.n_hits
            self._n_events += chunk.n_events
            if "chunk_ends" in self._files:
                self._write("chunk_ends", np.array([self._n_events]))
        except OSError as err:  # a full disk: the pass goes on without
            self._warn(err.strerror or str(err))
            self.abort()

    def commit(self, tally=None) -> bool:
        """Finish the entry under its name; whether it was written.

        ``tally`` (a :class:`~eascal.io.hitfilter.HitTally`) is stored so that
        a pass read from the entry reports the same counts.
        """
        if not self.active:
            return False
        header = {"key": self.key, "n_hits": self._n_hits, "n_events": self._n_events,
                  "columns": {name: {"dtype": COLUMNS[name], "length": n}
                              for name, n in self._lengths.items()},
                  "tally": None if tally is None else {
                      **{name: getattr(tally, name).tolist() for name in tally.columns},
                      "events_dropped": int(tally.events_dropped)}}
        header["checksum"] = _digest(header)
        try:
            for f in self._files.values():
                f.flush()
                os.fsync(f.fileno())
                f.close()
            (self._temp / _HEADER).write_text(json.dumps(header, sort_keys=True))
            if self.target.exists():  # stale, or written meanwhile by another run
                shutil.rmtree(self.target, ignore_errors=True)
            os.rename(self._temp, self.target)
        except OSError as err:
            self._warn(err.strerror or str(err))
            self.abort()
            return False
        self.active = False
        return True

    def abort(self) -> None:
        """Remove what was written."""
        self.active = False
        for f in self._files.values():
            f.close()
        self._files = {}
        if self._temp is not None:
            shutil.rmtree(self._temp, ignore_errors=True)


def read_through(stream, cache_dir, key, chunk_hits: int, n_detectors: int, *,
                 first: int = 0, still_valid=None):
    """``(first hit, chunk)`` of one read of ``stream`` (an
    :class:`eascal.io.HitsStream`) through the cache entry of ``key``.

    With a valid entry its chunks are handed out and the stream is closed
    unread; else the stream's, writing the entry on the way (``key`` None:
    no cache), committed only once the whole stream was read and
    ``still_valid()`` (when given) says the input did not change meanwhile.
    ``first`` numbers the first hit (a partition's first row);
    ``n_detectors`` sizes the tally of an entry without one. The
    generator's return value: (the hit filter's
    :class:`~eascal.io.hitfilter.HitTally` of the read, whether the cache
    had no room, so that the caller stops trying).

    Examples
    --------
    >>> import tempfile
    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.io import iter_hits, write_hits
    >>> g = ArrayGeometry.square_grid(2, side=10.0)
    >>> hits = Hits(np.array([0, 4, 8]), np.tile(np.arange(4, dtype=np.int32), 2), np.zeros(8),
    ...             np.array([1, 2]))
    >>> def read(d):
    ...     with iter_hits(Path(d) / "h.parquet", g, chunk_hits=4) as stream:
    ...         key = cache_key([Path(d) / "h.parquet"], path=Path(d) / "h.parquet",
    ...                         detector_id=g.detector_id, with_charge=stream.has_charge)
    ...         return [(f, c.n_hits) for f, c in read_through(stream, Path(d) / "c", key, 4, 4)]
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_hits(hits, g, Path(d) / "h.parquet")
    ...     written, cached = read(d), read(d)
    ...     entries = len(list_cache(Path(d) / "c"))
    >>> written == cached == [(0, 4), (4, 4)], entries
    (True, 1)
    """
    from eascal.io.hitfilter import HitTally

    cached = None if key is None else open_cached(cache_dir, key)
    if cached is not None:
        stream.close()
        for a, chunk in cached.chunks(chunk_hits):
            yield first + a, chunk
        counts = cached.tally
        if counts is None:
            return HitTally.empty(n_detectors), False
        return HitTally(*(np.array(counts[name], dtype=np.int64) for name in HitTally.columns),
                        int(counts["events_dropped"])), False
    writer = None
    if key is not None:
        writer = CacheWriter(cache_dir, key,
                             # None (CSV: counting is a read): the disk's room
                             # is then found on the way.
                             expected_hits=stream.source.count() or 0,
                             with_charge=stream.has_charge,
                             record_chunks=stream.hit_filter.active)
    try:
        for chunk in stream:
            if writer is not None:
                writer.add(chunk)
            yield first, chunk
            first += chunk.n_hits
        if writer is not None and (still_valid is None or still_valid()):
            writer.commit(stream.tally)
    finally:
        if writer is not None:
            writer.abort()  # nothing left of an entry not committed
    return stream.tally, writer is not None and writer.failed


# ============================================================== managing
def _entries(cache_dir: Path):
    if not cache_dir.is_dir():
        return []
    # Only what this module names: an entry (its key's digest) or a partial one.
    return sorted(p for p in cache_dir.iterdir() if p.is_dir() and (
        p.name.startswith(_PARTIAL) or _ENTRY_NAME.fullmatch(p.name)))


def _size(directory: Path) -> tuple[int, int]:
    files = [p for p in directory.iterdir() if p.is_file()]
    return len(files), sum(p.stat().st_size for p in files)


def list_cache(cache_dir) -> list[dict]:
    """The entries of ``cache_dir``: name, input path, hits, bytes, whether
    partial (a pass that was cut short, or is running) and whether
    :func:`orphaned` (cut short: the next entry written removes it).

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     print(list_cache(d))
    []
    """
    out = []
    for entry in _entries(Path(cache_dir)):
        n_files, n_bytes = _size(entry)
        try:
            header = json.loads((entry / _HEADER).read_text())
            path, n_hits = header["key"]["path"], int(header["n_hits"])
        except (OSError, ValueError, KeyError, TypeError):
            path, n_hits = None, None
        out.append({"name": entry.name, "path": path, "n_hits": n_hits, "files": n_files,
                    "bytes": n_bytes, "partial": entry.name.startswith(_PARTIAL),
                    "orphaned": orphaned(entry.name)})
    return out


def _host() -> str:
    """This host's name as it goes into a partial entry's name."""
    return re.sub(r"[^A-Za-z0-9.-]", "_", socket.gethostname()) or "localhost"


def _alive(pid: int) -> bool:
    """Whether a process ``pid`` runs on this host (another user's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def orphaned(entry_name: str) -> bool:
    """Whether ``entry_name`` is a partial entry left by a process of this
    host that no longer runs: a pass killed before it could clean up. A
    partial entry of a running process, or of another host (whose processes
    cannot be seen from here), is not.

    >>> orphaned(f".partial-{'0' * 32}-{_host()}-{os.getpid()}-0123abcd")
    False
    >>> orphaned(f".partial-{'0' * 32}-{_host()}-{2**22 + 1}-0123abcd")   # above pid_max
    True
    >>> orphaned(f".partial-{'0' * 32}-elsewhere-{2**22 + 1}-0123abcd")
    False
    """
    match = _PARTIAL_NAME.fullmatch(entry_name)
    return bool(match and match["host"] == _host() and not _alive(int(match["pid"])))


def reap_partials(cache_dir) -> int:
    """Remove the :func:`orphaned` partial entries of ``cache_dir``; how many.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     for pid in (os.getpid(), 2**22 + 1):
    ...         os.mkdir(Path(d) / f".partial-{'0' * 32}-{_host()}-{pid}-0123abcd")
    ...     print(reap_partials(d), len(os.listdir(d)))
    1 1
    """
    n = 0
    for entry in _entries(Path(cache_dir)):
        if orphaned(entry.name):
            shutil.rmtree(entry, ignore_errors=True)
            n += 1
    return n


def clear_cache(cache_dir) -> tuple[int, int]:
    """Remove every entry of ``cache_dir`` (whole or partial); the files and
    bytes removed. Nothing else in the directory is touched.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     key = {"version": FORMAT_VERSION, "charge": False}
    ...     writer = CacheWriter(d, key, expected_hits=1, with_charge=False)
    ...     writer.add(Hits(np.array([0, 1]), np.zeros(1, np.int32), np.zeros(1), np.array([7])))
    ...     _ = writer.commit()
    ...     print(clear_cache(d), os.listdir(d))
    (5, ...) []
    """
    n_files = n_bytes = 0
    for entry in _entries(Path(cache_dir)):
        files, size = _size(entry)
        shutil.rmtree(entry)
        n_files += files
        n_bytes += size
    return n_files, n_bytes
