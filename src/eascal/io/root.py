"""ROOT files: hits as a TTree, flat (one entry per hit) or jagged (one per event,
plain arrays or the members of split object collections: :mod:`eascal.io.root_objects`).

:class:`RootLayout` says where the hits are in a file (the tree, its kind,
its branches); :func:`root_branches` lists a tree's branches, to find out.
:func:`write_hits_root` writes one :class:`~eascal.hits.Hits`;
:class:`RootHitsSource` and :class:`RootHitsWriter` are the reader and the
writer :mod:`eascal.io.formats` uses for ``.root`` paths.

ROOT needs uproot and awkward, an optional extra: :func:`import_root` imports
them, or fails with one line naming ``pip install 'eascal[root]'``.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.io import formats
from eascal.io.formats import (HitsFormat, HitsWriter, event_of_rows, open_hits_writer,
                               register_format)
from eascal.io.root_objects import ENTRY, find_branch, unsupported_branch
from eascal.io.validate import (RawBatch, check_cut_type, check_hit_types, existing_file,
                                first_line, int64_values)

__all__ = [
    "ROOT_INSTALL", "RootLayout", "import_root", "root_branches", "RootHitsSource",
    "RootHitsWriter", "write_hits_root",
]

ROOT_INSTALL = "pip install 'eascal[root]'"
#: Hits per ROOT basket written (one ``extend`` call).
_ROOT_BASKET_HITS = 1 << 20
#: Bytes one hit takes in a jagged ROOT tree, to size the read steps.
_ROOT_JAGGED_BYTES_PER_HIT = 24


@dataclass(frozen=True)
class RootLayout:
    """Where the hits are in a ROOT file: the tree, its layout, its branches.

    Parameters
    ----------
    tree : str
        Name of the TTree (``dir/name`` for a tree in a sub-directory).
    kind : {"flat", "jagged"}
        ``"flat"``: one entry per hit, every branch a scalar, the entries of
        an event contiguous (as the rows of a Parquet file). ``"jagged"``: one
        entry per event, ``event_id`` a scalar and the other branches
        variable-length arrays of one value per hit, of equal length within an
        entry (entries without hits are skipped). The arrays may be the
        members of a split object collection (a ``TClonesArray`` or
        ``std::vector<Hit>`` of an event class: ``Event/HitsE/HitsE.time``);
        the hits of an entry are counted from the arrays themselves, never
        from a counter branch.
    event_id, detector_id, time_ns : str
        Branch names of the three fields of a hit: a branch's name or its path
        in uproot's syntax (``Event/HitsE/HitsE.id``). Types as in Parquet:
        integers of any width for the ids, float64 (``double``) for the
        time; float32 is rejected. ``event_id="@entry"``
        (:data:`~eascal.io.root_objects.ENTRY`, jagged only, for reading):
        the entry number is the event id.
    charge : str or None
        Branch of the charge (any integer or float type). None: the branch
        ``charge`` when the tree has one, as for a Parquet column; pass
        ``use_charge=False`` to the readers to leave it out. When writing,
        None writes the charge (if the hits have one) as ``charge``.

    Raises
    ------
    InputError
        For an unknown kind, an empty or non-string name, or two fields
        given the same branch.

    Examples
    --------
    >>> RootLayout(tree="T", kind="jagged", time_ns="t").branches(charge="q")
    {'event_id': 'event_id', 'detector_id': 'detector_id', 'time_ns': 't', 'charge': 'q'}
    >>> RootLayout(event_id="id", detector_id="id")
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: the ROOT layout gives branch 'id' to two fields
    >>> RootLayout(event_id="@entry")
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: event_id '@entry' (the entry number) needs the jagged layout: an entry of a flat tree is a hit
    """

    tree: str = "hits"
    kind: str = "flat"
    event_id: str = "event_id"
    detector_id: str = "detector_id"
    time_ns: str = "time_ns"
    charge: str | None = None

    def __post_init__(self):
        if self.kind not in ("flat", "jagged"):
            raise InputError(f"ROOT layout kind '{self.kind}' is neither 'flat' nor 'jagged'")
        names = {"tree": self.tree, **self.branches()}
        for field, name in names.items():
            if not isinstance(name, str) or not name.strip():
                raise InputError(f"the ROOT layout's {field} must be a non-empty name, "
                                 f"not {name!r}")
        branches = [v for k, v in names.items() if k != "tree"]
        for name in branches:
            if branches.count(name) > 1:
                raise InputError(f"the ROOT layout gives branch '{name}' to two fields")
        if ENTRY in branches and self.event_id != ENTRY:
            raise InputError(f"'{ENTRY}' (the entry number) can be the event_id only")
        if self.event_id == ENTRY and self.kind != "jagged":
            raise InputError(f"event_id '{ENTRY}' (the entry number) needs the jagged layout: "
                             "an entry of a flat tree is a hit")

    def branches(self, *, charge: str | None = None) -> dict[str, str]:
        """{field: branch name} of the fields that have a branch; ``charge``
        is the charge branch to use when the layout names none (ignored if
        another field has that branch)."""
        names = {"event_id": self.event_id, "detector_id": self.detector_id,
                 "time_ns": self.time_ns}
        if self.charge is not None:
            names["charge"] = self.charge
        elif charge is not None and charge not in names.values():
            names["charge"] = charge
        return names


def import_root():
    """uproot and awkward, or an InputError naming the install command.

    >>> import pytest; _ = pytest.importorskip("uproot")  # the [root] extra
    >>> uproot, awkward = import_root()
    >>> uproot.__name__, awkward.__name__
    ('uproot', 'awkward')
    """
    try:
        import awkward
        import uproot
    except ImportError as err:
        missing = getattr(err, "name", None) or "uproot"
        raise InputError(f"ROOT files need uproot and awkward ({missing} is not installed): "
                         f"{ROOT_INSTALL}") from None
    return uproot, awkward


# ================================================================ reading
def _root_error(path: Path, err: BaseException) -> InputError:
    return InputError(f"not a readable ROOT file: {type(err).__name__}: {first_line(err)}",
                      file=path)


def _guarded_root(iterator, path: Path):
    """Items of an uproot iterator; what uproot raises on bad bytes (its own
    errors, OSError, zlib.error, ValueError, …) becomes an InputError. Only
    uproot's own calls are guarded, never the code that uses the items."""
    while True:
        try:
            item = next(iterator)
        except StopIteration:
            return
        except (MemoryError, InputError):
            raise
        except Exception as err:  # noqa: BLE001 - any decoding failure means a corrupt file
            raise _root_error(path, err) from None
        yield item


@contextlib.contextmanager
def _open_root_tree(path: Path, tree_name: str):
    """The file's TTree ``tree_name``; the file is closed on exit."""
    uproot, _ = import_root()
    try:
        file = uproot.open(path, array_cache=None)
    except Exception as err:  # noqa: BLE001 - see _guarded_root
        if isinstance(err, MemoryError):
            raise
        raise _root_error(path, err) from None
    with file:
        try:
            trees = file.keys(filter_classname="TTree", cycle=False)
            found = file.get(tree_name)
        except KeyError:
            found = None
        except Exception as err:  # noqa: BLE001 - see _guarded_root
            if isinstance(err, MemoryError):
                raise
            raise _root_error(path, err) from None
        if found is None:
            there = ", ".join(trees) if trees else "none"
            raise InputError(f"no tree '{tree_name}' in the file (its trees: {there})", file=path)
        if not isinstance(found, uproot.TTree):
            raise InputError(f"'{tree_name}' is a {found.classname}, not a TTree", file=path)
        yield found


def root_branches(path, tree: str = "hits") -> list[str]:
    """Names of the branches of a TTree, to see which layout a file has.

    Raises
    ------
    InputError
        For a missing file, a file that is not ROOT, a missing tree, or
        uproot not installed.

    Examples
    --------
    >>> import pytest; _ = pytest.importorskip("uproot")  # the [root] extra
    >>> import tempfile
    >>> geometry = ArrayGeometry([10, 11], [0.0, 5.0], [0.0, 0.0])
    >>> hits = Hits(np.array([0, 2]), np.array([1, 0], np.int32), np.array([0.0, 1.5]),
    ...             np.array([7]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_hits_root(hits, geometry, Path(d) / "h.root", RootLayout(kind="jagged"))
    ...     print(root_branches(Path(d) / "h.root"))
    ['event_id', 'n_hits', 'detector_id', 'time_ns']
    """
    path = existing_file(path)
    with _open_root_tree(path, tree) as t:
        return list(t.keys())


def _root_dtype(branch, path: Path, kind: str, *, per_hit_array: bool,
                column: str | None = None) -> np.dtype:
    """The stored numpy type of a branch, checking that it has the shape the
    layout needs: one value per entry, or a variable-length array per entry.
    ``column``: the branch as the layout names it (default its name)."""
    column = branch.name if column is None else column
    uproot, _ = import_root()
    why = unsupported_branch(branch, per_hit_array=per_hit_array, name=column)
    if why is not None:
        raise InputError(why, file=path, column=column)
    interpretation = branch.interpretation
    jagged = isinstance(interpretation, uproot.interpretation.jagged.AsJagged)
    inner = interpretation.content if jagged else interpretation
    if not isinstance(inner, uproot.interpretation.numerical.AsDtype) or inner.from_dtype.shape:
        raise InputError(f"has type {branch.typename}, expected plain numbers "
                         f"({'an array of one per hit' if per_hit_array else 'one per entry'})",
                         file=path, column=column)
    if jagged and not per_hit_array:
        need = ("a flat tree has one value per entry (is the tree jagged?)" if kind == "flat"
                else "a jagged tree has one event_id per entry")
        raise InputError(f"is a variable-length array ({branch.typename}), but {need}",
                         file=path, column=column)
    if per_hit_array and not jagged:
        raise InputError(f"holds one value per entry ({branch.typename}), but a jagged tree "
                         "has an array of one value per hit (is the tree flat?)",
                         file=path, column=column)
    return np.dtype(inner.from_dtype).newbyteorder("=")


class RootHitsSource:
    """The hits of one TTree of a ROOT file, flat or jagged (:class:`RootLayout`);
    a :class:`~eascal.io.formats.HitsSource`.

    >>> import pytest; _ = pytest.importorskip("uproot")  # the [root] extra
    >>> import tempfile
    >>> geometry = ArrayGeometry([10, 11], [0.0, 5.0], [0.0, 0.0])
    >>> hits = Hits(np.array([0, 2]), np.array([1, 0], np.int32), np.array([0.0, 1.5]),
    ...             np.array([7]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_hits_root(hits, geometry, Path(d) / "h.root", RootLayout(kind="jagged"))
    ...     source = RootHitsSource(Path(d) / "h.root", RootLayout(kind="jagged"))
    ...     print(source.count(), source.rows_per_file)
    2 None
    """

    format = "root"

    def __init__(self, path: Path, layout: RootLayout | None):
        self.path = path
        self.files = [path]
        self.layout = layout = RootLayout() if layout is None else layout
        self.jagged = layout.kind == "jagged"
        with _open_root_tree(path, layout.tree) as tree:
            present = tree.keys()
            default_charge = "charge" if "charge" in present else None
            self.names = layout.branches(charge=default_charge)
            self.has_charge = "charge" in self.names
            dtypes, own = {}, {}
            for field, name in self.names.items():
                if name == ENTRY:  # the entry number, counted as int64
                    dtypes[field] = np.dtype(np.int64)
                    continue
                branch = find_branch(tree, name, path=path, tree_name=layout.tree)
                if branch.name in own:
                    # uproot returns the arrays of a read keyed by the branch's own name.
                    raise InputError(f"is the same branch as '{own[branch.name]}' (or one of "
                                     f"the same name '{branch.name}'): give each field a "
                                     "branch of its own name", file=path, column=name)
                own[branch.name] = name
                dtypes[field] = _root_dtype(branch, path, layout.kind,
                                            per_hit_array=self.jagged and field != "event_id",
                                            column=name)
            check_hit_types(dtypes, {field: dtype.name for field, dtype in dtypes.items()},
                            self.names, path)
            if tree.num_entries == 0:
                raise InputError(f"no entries (tree '{layout.tree}' is empty)", file=path)
            self.num_entries = int(tree.num_entries)

    @property
    def rows_per_file(self) -> list[int] | None:
        return None if self.jagged else [self.num_entries]  # jagged: an entry is an event

    def with_charge(self, use_charge: bool) -> bool:
        return use_charge and self.has_charge

    def count(self, *, read: bool = False) -> int:
        if not self.jagged:
            return self.num_entries
        uproot, ak = import_root()
        with _open_root_tree(self.path, self.layout.tree) as tree:
            branch = tree[self.names["time_ns"]]
            counter = branch.count_branch
            if counter is not None and isinstance(counter.interpretation,
                                                  uproot.interpretation.jagged.AsJagged):
                # A member of a split collection: uproot names the collection's
                # first member (itself an array) as its counter; count the hits.
                counter = None
            total = 0
            what = counter if counter is not None else branch
            wanted = {id(what)}
            for arrays in _guarded_root(tree.iterate(filter_branch=lambda b: id(b) in wanted,
                                                     step_size=formats.BATCH_ROWS, library="ak"),
                                        self.path):
                values = arrays[what.name]
                total += int(np.sum(ak.to_numpy(values)) if counter is not None
                             else np.sum(ak.to_numpy(ak.num(values))))
            return total

    def batches(self, file: Path, with_charge: bool, batch_rows: int, extra: str | None = None):
        fields = formats.hit_fields(with_charge)
        names = {field: self.names[field] for field in fields}
        with _open_root_tree(file, self.layout.tree) as tree:
            if extra is not None:  # the branch of a hit cut, read in addition
                names["extra"] = self._extra_branch(tree, extra, file)
            branches = {name: tree[name] for name in names.values() if name != ENTRY}
            wanted = {id(b) for b in branches.values()}
            only = lambda b: id(b) in wanted  # noqa: E731 - the exact branches, by identity
            if self.jagged:
                step = max(1, tree.num_entries_for(batch_rows * _ROOT_JAGGED_BYTES_PER_HIT,
                                                   filter_branch=only))
                steps = tree.iterate(filter_branch=only, step_size=step, library="ak",
                                     report=True)
                yield from self._jagged_batches(file, names,
                                                _keyed(_guarded_root(steps, file), branches))
            else:
                steps = tree.iterate(filter_branch=only, step_size=batch_rows, library="np",
                                     report=True)
                for arrays, report in _guarded_root(steps, file):
                    start = int(report.tree_entry_start)
                    yield RawBatch(
                        int64_values(arrays[names["event_id"]], file=file,
                                     column=names["event_id"], first_row=start),
                        int64_values(arrays[names["detector_id"]], file=file,
                                     column=names["detector_id"], first_row=start),
                        arrays[names["time_ns"]],
                        (arrays[names["charge"]].astype(np.float64, copy=False)
                         if with_charge else None),
                        start, extra=(None if extra is None
                                      else arrays[extra].astype(np.float64, copy=False)))

    def _jagged_batches(self, file: Path, names: dict[str, str], steps):
        _, ak = import_root()
        last_id, last_entry = None, None
        for arrays, report in steps:
            start = int(report.tree_entry_start)
            if names["event_id"] == ENTRY:
                arrays[ENTRY] = np.arange(start, int(report.tree_entry_stop), dtype=np.int64)
            counts = ak.to_numpy(ak.num(arrays[names["time_ns"]])).astype(np.int64)
            for field in ("detector_id", "charge", "extra"):
                if field not in names:
                    continue
                other = ak.to_numpy(ak.num(arrays[names[field]]))
                bad = np.flatnonzero(other != counts)
                if bad.size:
                    i = int(bad[0])
                    raise InputError(f"has {other[i]} values where '{names['time_ns']}' has "
                                     f"{counts[i]}: the arrays of one entry must have one value "
                                     "per hit", file=file, column=names[field], row=start + i)
            entries = np.flatnonzero(counts > 0)  # an entry without hits holds no event
            event_id = int64_values(ak.to_numpy(arrays[names["event_id"]]), file=file,
                                    column=names["event_id"], first_row=start)[entries]
            if entries.size == 0:
                continue
            # Two entries of one event next to each other would read as one event.
            same = np.flatnonzero(event_id[1:] == event_id[:-1])
            if last_id is not None and event_id[0] == last_id:
                i, earlier = 0, last_entry
            elif same.size:
                i, earlier = int(same[0]) + 1, start + int(entries[same[0]])
            else:
                i = -1
            if i >= 0:
                raise InputError(f"event_id {event_id[i]} is also in entry {earlier}: a jagged "
                                 "tree holds one entry per event", file=file,
                                 column=names["event_id"], row=start + int(entries[i]))
            last_id, last_entry = event_id[-1], start + int(entries[-1])
            hits = counts[entries]
            rows = np.repeat(start + entries, hits)  # the entry of every hit
            values = {field: ak.to_numpy(ak.flatten(arrays[names[field]]))
                      for field in names if field != "event_id"}
            yield RawBatch(
                np.repeat(event_id, hits),
                int64_values(values["detector_id"], file=file, column=names["detector_id"],
                             first_row=start, rows=rows),
                values["time_ns"].astype(np.float64, copy=False),
                values["charge"].astype(np.float64, copy=False) if "charge" in values else None,
                start, rows,
                values["extra"].astype(np.float64, copy=False) if "extra" in values else None)

    def _extra_branch(self, tree, name: str, file: Path) -> str:
        """``name``, checked as the branch of a hit cut: present, numbers, one per hit."""
        present = tree.keys()
        if name not in present:
            raise InputError(f"missing branch in tree '{self.layout.tree}' (its branches: "
                             f"{', '.join(present) or 'none'})", file=file, column=name)
        dtype = _root_dtype(tree[name], file, self.layout.kind, per_hit_array=self.jagged)
        check_cut_type(dtype, dtype.name, name, file)
        return name

    def locate(self, event_id: int):  # pragma: no cover - one file: repeats are in-file
        raise AssertionError("a ROOT source is one file")


def _keyed(steps, branches: dict):
    """The steps of ``tree.iterate`` with their arrays keyed by the branch
    names of the layout, ``branches`` ({name: branch}): uproot keys them by a
    branch's own name, which a nested branch does not share with its path
    (``HitsE.time`` for ``Event/HitsE/HitsE.time``)."""
    keys = {name: branch.name for name, branch in branches.items()}
    for arrays, report in steps:
        yield {name: arrays[key] for name, key in keys.items()}, report


# ================================================================ writing
def _counter_name(names) -> str:
    """Name of the counter branch of a jagged tree, distinct from ``names``."""
    name = "n_hits"
    while name in names:
        name = "n_" + name
    return name


class RootHitsWriter(HitsWriter):
    """The :class:`~eascal.io.formats.HitsWriter` of ROOT, with uproot.

    >>> RootHitsWriter.format
    'root'
    """

    format = "root"

    def __init__(self, temp, geometry, *, layout: RootLayout | None):
        if layout is not None and ENTRY in layout.branches().values():
            raise InputError(f"'{ENTRY}' (the entry number) names no branch to write: "
                             "give the event_id branch a name")
        uproot, self._ak = import_root()
        super().__init__(temp, geometry)
        self._layout = RootLayout() if layout is None else layout
        self._file = uproot.recreate(temp)
        self._tree = None

    @classmethod
    def check_available(cls) -> None:
        import_root()

    @classmethod
    def open(cls, temp, geometry, *, layout, row_group_size: int):
        return cls(temp, geometry, layout=layout)

    def _start(self) -> None:
        layout = self._layout
        if layout.charge is not None and not self.with_charge:
            raise ValueError(f"the layout names a charge branch '{layout.charge}' "
                             "but the hits have no charge")
        self._names = layout.branches(charge="charge" if self.with_charge else None)
        if self.with_charge and "charge" not in self._names:
            raise ValueError("the hits have a charge but its default branch 'charge' holds "
                             "another field: name the charge branch in the layout")
        n = self._names
        if layout.kind == "flat":
            types = {n["event_id"]: np.int64, n["detector_id"]: self._ids.dtype,
                     n["time_ns"]: np.float64}
            if self.with_charge:
                types[n["charge"]] = np.float64
            self._tree = self._file.mktree(layout.tree, types)
            return
        # Jagged: one counter branch for the arrays of every entry, as a C++
        # tree with `Int_t n_hits; Double_t time_ns[n_hits];` has.
        self._counter = _counter_name(n.values())
        empty = np.zeros(0, dtype=np.int64)
        example = self._hit_record(np.zeros(0, self._ids.dtype), np.zeros(0),
                                   np.zeros(0) if self.with_charge else None, empty)
        # The record's own name makes no branch: its fields keep their names
        # (field_name) and it names the counter (counter_name).
        self._record = "_" + self._counter
        counter = self._counter
        self._tree = self._file.mktree(layout.tree, {n["event_id"]: np.int64,
                                                     self._record: example.type.content},
                                       field_name=lambda outer, inner: inner,
                                       counter_name=lambda counted: counter)

    def _hit_record(self, detector_id, time_ns, charge, counts):
        ak, n = self._ak, self._names
        fields = {n["detector_id"]: detector_id, n["time_ns"]: time_ns}
        if charge is not None:
            fields[n["charge"]] = charge
        return ak.zip({k: ak.unflatten(v, counts) for k, v in fields.items()})

    def _write(self, hits: Hits) -> None:
        n = self._names
        if self._layout.kind == "flat":
            for start in range(0, hits.n_hits, _ROOT_BASKET_HITS):
                stop = min(start + _ROOT_BASKET_HITS, hits.n_hits)
                data = {n["event_id"]: event_of_rows(hits, start, stop),
                        n["detector_id"]: self._ids[hits.detector_index[start:stop]],
                        n["time_ns"]: hits.time_ns[start:stop]}
                if self.with_charge:
                    data[n["charge"]] = hits.charge[start:stop]
                self._tree.extend(data)
            return
        offsets = hits.event_offsets
        event = 0
        while event < hits.n_events:
            # Whole events of about one basket, at least one event.
            last = int(np.searchsorted(offsets, offsets[event] + _ROOT_BASKET_HITS, side="right"))
            stop = min(max(last - 1, event + 1), hits.n_events)
            a, b = int(offsets[event]), int(offsets[stop])
            counts = np.diff(offsets[event:stop + 1])
            record = self._hit_record(self._ids[hits.detector_index[a:b]], hits.time_ns[a:b],
                                      None if not self.with_charge else hits.charge[a:b], counts)
            self._tree.extend({n["event_id"]: hits.event_id[event:stop].astype(np.int64),
                               self._record: record})
            event = stop

    def _close(self) -> None:
        self._file.close()


def write_hits_root(hits: Hits, geometry: ArrayGeometry, path,
                    layout: RootLayout | None = None) -> None:
    """Write hits as a TTree of a ROOT file (needs ``eascal[root]``).

    Flat layout: one entry per hit, scalar branches ``event_id`` (int64),
    ``detector_id`` (int32 when every id of the geometry fits, else int64),
    ``time_ns`` (double) and ``charge`` (double, when the hits have one).
    Jagged layout: one entry per event, ``event_id`` a scalar and the others
    arrays sized by one counter branch ``n_hits`` (as a C++
    ``Double_t time_ns[n_hits]``). Branch names are those of ``layout``.
    Written with uproot, ZLIB-compressed, in baskets of about 2**20 hits.

    Parameters
    ----------
    hits : Hits
    geometry : ArrayGeometry
    path : str or os.PathLike
        Written atomically (:func:`~eascal.io.atomic_output`).
    layout : RootLayout, optional
        Default ``RootLayout()``: flat tree ``hits``; the charge, if any, as
        ``charge``.

    Raises
    ------
    InputError
        When uproot is not installed (the message names ``pip install 'eascal[root]'``).
    ValueError
        For a detector index outside the geometry, or a layout that names a
        charge branch for hits without a charge.

    Examples
    --------
    >>> import pytest; _ = pytest.importorskip("uproot")  # the [root] extra
    >>> import tempfile
    >>> from eascal.io import read_hits
    >>> geometry = ArrayGeometry([10, 11], [0.0, 5.0], [0.0, 0.0])
    >>> hits = Hits(np.array([0, 2]), np.array([1, 0], np.int32), np.array([0.0, 1.5]),
    ...             np.array([7]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_hits_root(hits, geometry, Path(d) / "h.root")
    ...     print(read_hits(Path(d) / "h.root", geometry).detector_index)
    [1 0]
    """
    with open_hits_writer(path, geometry, format="root", layout=layout) as w:
        w.write(hits)


register_format(HitsFormat("root", (".root",), RootHitsSource, RootHitsWriter,
                           takes_layout=True))
