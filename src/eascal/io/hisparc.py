"""HiSPARC event summary data (ESD): the hits of one station's ``events`` table.

HiSPARC stations write their events as HDF5 files made by PyTables, one
group per station (``/hisparc/cluster_amsterdam/station_501/events``, as
``sapphire.esd`` downloads them, or ``/station_501/events``). Each row of
``events`` is one event: ``event_id``, ``timestamp`` (s), ``nanoseconds``,
``ext_timestamp`` (ns since the epoch), ``t1``…``t4`` (arrival time in ns
after the trigger; −999 no data or no such detector, −1 no signal),
``n1``…``n4`` (particle counts), ``pulseheights``, ``integrals``,
``t_trigger``.

When to use what
----------------
- :class:`HisparcHitsSource`: the :class:`~eascal.io.formats.HitsSource` of
  ``.h5`` / ``.hdf5`` paths, read-only. A hit is each ``t_i >= 0`` of an
  event: detector id ``i`` (1–4, sapphire's numbering), time ``t_i`` ns,
  charge ``n_i``; the event id is ``event_id``.
- :class:`HisparcInput`: which station of the file (:func:`station_tables`
  lists them); a file of one station needs none.
- :func:`event_timestamps`: ``ext_timestamp`` of each event, for ``--window``.
- :func:`station_geometry`: the station's detector positions at a date,
  from sapphire's offline layout data (no network).
- :func:`hisparc_offsets`, :func:`write_detector_offsets_table`: offsets
  as sapphire's detector-offset table (relative to detector 2).

PyTables and sapphire are an optional extra: :func:`import_tables` and
:func:`import_sapphire` fail with one line naming ``pip install 'eascal[hisparc]'``.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.io.formats import HitsFormat, HitsWriter, register_format
from eascal.io.validate import RawBatch, first_line

__all__ = [
    "HISPARC_INSTALL", "HISPARC_DETECTORS", "REFERENCE_DETECTOR", "OFFSETS_TABLE_COLUMNS",
    "import_tables", "import_sapphire", "HisparcInput", "station_tables", "HisparcHitsSource",
    "event_timestamps", "data_timestamp", "station_geometry", "hisparc_offsets",
    "write_detector_offsets_table",
]

HISPARC_INSTALL = "pip install 'eascal[hisparc]'"
#: The detectors a HiSPARC station can have, as sapphire numbers them.
HISPARC_DETECTORS = (1, 2, 3, 4)
#: The detector HiSPARC's published offsets are relative to.
REFERENCE_DETECTOR = 2
#: The columns of sapphire's detector_timing_offsets table, in its order.
OFFSETS_TABLE_COLUMNS = ("timestamp", "offset1", "offset2", "offset3", "offset4")
#: The columns an events table must have to give hits.
_REQUIRED = ("event_id", "ext_timestamp", "t1", "t2", "t3", "t4")
#: A station's group, as sapphire names it.
_STATION_GROUP = re.compile(r"station_(\d+)$")


def import_tables():
    """PyTables, or an InputError naming the install command.

    >>> import_tables().__name__
    'tables'
    """
    try:
        import tables
    except ImportError:
        raise InputError(f"HiSPARC files need PyTables (tables is not installed): "
                         f"{HISPARC_INSTALL}") from None
    return tables


def import_sapphire():
    """sapphire's ``api``, ``utils`` and ``transformations.axes`` modules, or an
    InputError naming the install command.

    >>> [m.__name__ for m in import_sapphire()]
    ['sapphire.api', 'sapphire.utils', 'sapphire.transformations.axes']
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # sapphire warns at import about its data
            from sapphire import api, utils
            from sapphire.transformations import axes
    except ImportError:
        raise InputError("HiSPARC station layouts need hisparc-sapphire (sapphire is not "
                         f"installed): {HISPARC_INSTALL}") from None
    return api, utils, axes


@dataclass(frozen=True)
class HisparcInput:
    """Which station of a HiSPARC file to read (the layout of the format).

    Parameters
    ----------
    station : int or None
        The station number (``501``); None: the file's only station.

    >>> HisparcInput(501).station
    501
    """

    station: int | None = None


def _open(path: Path):
    tables = import_tables()
    try:
        return tables.open_file(str(path), mode="r")
    except Exception as err:  # HDF5 raises many kinds on bad bytes
        raise InputError(f"not a readable HDF5 file: {type(err).__name__}: {first_line(err)}",
                         file=path) from None


def station_tables(h5) -> dict[int | None, object]:
    """The ``events`` tables of an open file, by station number (None for a
    table outside any ``station_N`` group).

    >>> import tempfile, tables
    >>> with tempfile.TemporaryDirectory() as d, tables.open_file(f"{d}/e.h5", "w") as h5:
    ...     g = h5.create_group("/hisparc/cluster_amsterdam", "station_501", createparents=True)
    ...     _ = h5.create_table(g, "events", {"event_id": tables.UInt32Col()})
    ...     sorted(station_tables(h5))
    [501]
    """
    found: dict[int | None, object] = {}
    for node in h5.walk_nodes("/", "Table"):
        if node.name != "events":
            continue
        match = _STATION_GROUP.search(node._v_parent._v_name)
        found[int(match.group(1)) if match else None] = node
    return found


def _station_table(h5, path: Path, station: int | None):
    """The events table of ``station`` (or of the only one) in an open file."""
    found = station_tables(h5)
    if not found:
        raise InputError("no 'events' table: not HiSPARC event summary data", file=path)
    names = ", ".join(str(n) for n in found if n is not None)
    if station is not None:
        if station not in found:
            raise InputError(f"no station {station} in the file (it holds station "
                             f"{names or 'none named'})", file=path)
        return station, found[station]
    if len(found) > 1:
        raise InputError(f"the file holds stations {names}: choose one with "
                         "--hisparc-station", file=path)
    return next(iter(found.items()))


def _check_columns(table, path: Path) -> None:
    for name in _REQUIRED:
        if name not in table.colnames:
            raise InputError(f"the events table {table._v_pathname} has no column '{name}'",
                             file=path, column=name)


class HisparcHitsSource:
    """The hits of one station of a HiSPARC ESD file (a
    :class:`~eascal.io.formats.HitsSource`; a row is an event).

    Parameters
    ----------
    path : pathlib.Path
    selection : HisparcInput or None
        The station; None as ``HisparcInput()``.

    Raises
    ------
    InputError
        For a file HDF5 cannot read, no events table, an unknown station,
        several stations and none chosen, or a column missing.

    Examples
    --------
    >>> import tempfile
    >>> from eascal.io.hisparc_esd import write_esd
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "s.h5"
    ...     write_esd(path, 501, np.array([1, 2]), np.array([10**18, 10**18 + 5]),
    ...               np.array([[0.0, 2.5, -1.0, -999.0], [5.0, 0.0, 7.5, -999.0]]),
    ...               np.ones((2, 4)))
    ...     source = HisparcHitsSource(path, HisparcInput(501))
    ...     batch = next(source.batches(path, with_charge=True, batch_rows=100))
    ...     print(source.station, source.count(read=True), batch.detector_id, batch.rows)
    501 5 [1 2 1 2 3] [0 0 1 1 1]
    """

    format = "hisparc"
    jagged = True
    rows_per_file = None  # a row is an event of several hits

    def __init__(self, path: Path, selection: HisparcInput | None = None):
        if selection is not None and not isinstance(selection, HisparcInput):
            raise InputError("a ROOT layout was given but this is a HiSPARC file", file=path)
        self.path = Path(path)
        self.files = [self.path]
        with _open(self.path) as h5:
            self.station, table = _station_table(h5, self.path, selection and selection.station)
            _check_columns(table, self.path)
            self.table_path = table._v_pathname
            self.has_charge = all(f"n{i}" in table.colnames for i in HISPARC_DETECTORS)
            self.n_events = table.nrows
        self.names = {"event_id": "event_id", "detector_id": "t1…t4", "time_ns": "t1…t4",
                      "charge": "n1…n4"}

    def with_charge(self, use_charge: bool) -> bool:
        return use_charge and self.has_charge

    def count(self, *, read: bool = False) -> int | None:
        if not read:
            return None
        return sum(int(b.time_ns.size) for b in self.batches(self.path, False, 1 << 18))

    def batches(self, file: Path, with_charge: bool, batch_rows: int):
        # An event gives up to 4 hits: read batch_rows / 4 events at a time.
        step = max(1, batch_rows // len(HISPARC_DETECTORS))
        with _open(file) as h5:
            table = h5.get_node(self.table_path)
            for start in range(0, table.nrows, step):
                stop = min(start + step, table.nrows)
                yield self._batch(table, start, stop, with_charge)

    @staticmethod
    def _batch(table, start: int, stop: int, with_charge: bool) -> RawBatch:
        times = np.column_stack([table.read(start, stop, field=f"t{i}").astype(np.float64)
                                 for i in HISPARC_DETECTORS])
        # -999 (no data, no detector) and -1 (no signal) are no hit; NaN neither.
        event, column = np.nonzero(times >= 0)
        event_id = table.read(start, stop, field="event_id").astype(np.int64)
        charge = None
        if with_charge:
            counts = np.column_stack([table.read(start, stop, field=f"n{i}")
                                      for i in HISPARC_DETECTORS]).astype(np.float64)
            charge = counts[event, column]
        return RawBatch(event_id[event], np.asarray(HISPARC_DETECTORS, np.int64)[column],
                        times[event, column], charge, start, start + event.astype(np.int64))

    def locate(self, event_id: int):  # pragma: no cover - one file: repeats are in-file
        raise AssertionError("a HiSPARC source is one file")


class HisparcWriter(HitsWriter):
    """HiSPARC files are read, never written: :meth:`check_available` refuses.

    >>> HisparcWriter.check_available()
    Traceback (most recent call last):
    eascal.errors.InputError: HiSPARC ESD files are read only: write .parquet, .root or .csv
    """

    format = "hisparc"

    @classmethod
    def check_available(cls) -> None:
        raise InputError("HiSPARC ESD files are read only: write .parquet, .root or .csv")


def event_timestamps(path, selection: HisparcInput | None = None):
    """``event_id`` and ``ext_timestamp`` (int64 ns since the epoch) of every event.

    >>> import tempfile
    >>> from eascal.io.hisparc_esd import write_esd
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_esd(f"{d}/s.h5", 501, np.array([4]), np.array([10**18]),
    ...               np.zeros((1, 4)), np.ones((1, 4)))
    ...     event_timestamps(f"{d}/s.h5")
    (array([4]), array([1000000000000000000]))
    """
    source = HisparcHitsSource(Path(path), selection)
    with _open(source.path) as h5:
        table = h5.get_node(source.table_path)
        return (table.col("event_id").astype(np.int64),
                table.col("ext_timestamp").astype(np.int64))


def data_timestamp(path, selection: HisparcInput | None = None) -> tuple[int | None, int]:
    """The station number and the data's date: the first event's time, in
    whole seconds since the epoch (a station layout is chosen for it).

    >>> import tempfile
    >>> from eascal.io.hisparc_esd import write_esd
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_esd(f"{d}/s.h5", 501, np.array([4]), np.array([1_400_000_000 * 10**9 + 7]),
    ...               np.zeros((1, 4)), np.ones((1, 4)))
    ...     data_timestamp(f"{d}/s.h5")
    (501, 1400000000)
    """
    source = HisparcHitsSource(Path(path), selection)
    _, ext = event_timestamps(path, selection)
    if ext.size == 0:
        raise InputError("the events table is empty: no date to take a station layout at",
                         file=path)
    return source.station, int(ext.min() // 10**9)


def station_geometry(station: int, timestamp_s: int) -> ArrayGeometry:
    """The detectors of a HiSPARC station at a date, from sapphire's offline data.

    The layout is the row of sapphire's station layout history
    (``sapphire.api.Station.station_layouts``) active at ``timestamp_s``;
    each detector's (r, α, z) relative to the GPS antenna becomes East,
    North, Up metres with sapphire's own ``compass_to_cartesian`` (the
    frame of docs/conventions.md §1, origin at the GPS antenna), detector
    ids 1–4 in sapphire's order. (``sapphire.clusters.HiSPARCStations``
    would give the same positions but sizes every station by its *current*
    number of detectors: 501 has two today and four in its older data.)

    Raises
    ------
    InputError
        For a station or a date that sapphire's offline data have no layout of.

    Examples
    --------
    >>> g = station_geometry(501, 1_457_568_000)
    >>> g.detector_id.tolist(), [round(float(v), 2) for v in g.x]
    ([1, 2, 3, 4], [-2.28, 4.79, 14.44, 7.38])
    """
    api, utils, axes = import_sapphire()
    fix = "give the detector positions with --geometry G.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # sapphire warns when it uses its offline data
        try:
            layouts = np.atleast_1d(api.Station(int(station), force_stale=True).station_layouts)
        except Exception:
            raise InputError(f"sapphire's offline data have no layout of station {station}: "
                             f"{fix}") from None
    if timestamp_s < layouts["timestamp"].min():
        raise InputError(f"sapphire's layouts of station {station} begin after the data "
                         f"({int(timestamp_s)} s): {fix}")
    row = layouts[utils.get_active_index(layouts["timestamp"], int(timestamp_s))]
    ids, enu = [], []
    for i in HISPARC_DETECTORS:
        r, alpha, z = (float(row[f"{name}{i}"]) for name in ("radius", "alpha", "height"))
        if np.isfinite([r, alpha, z]).all():
            ids.append(i)
            enu.append(axes.compass_to_cartesian(r, alpha, z))
    enu = np.array(enu, dtype=np.float64)
    return ArrayGeometry(np.array(ids), enu[:, 0], enu[:, 1], enu[:, 2])


def hisparc_offsets(detector_id, offsets_ns) -> np.ndarray:
    """The offsets of detectors 1–4 relative to detector 2, as HiSPARC publishes them.

    ``t − offset`` corrects a time in both eascal and sapphire
    (``sapphire.analysis.event_utils.detector_arrival_times``), so the
    shift to detector 2 is all there is; NaN for a detector without an
    offset (or all NaN when detector 2 has none).

    >>> hisparc_offsets([1, 2, 3], [1.5, 0.5, -1.0])
    array([ 1. ,  0. , -1.5,  nan])
    """
    ids = np.asarray(detector_id)
    offsets = np.asarray(offsets_ns, dtype=np.float64)
    by_id = {int(i): float(o) for i, o in zip(ids, offsets)}
    reference = by_id.get(REFERENCE_DETECTOR, np.nan)
    return np.array([by_id.get(i, np.nan) - reference for i in HISPARC_DETECTORS])


def write_detector_offsets_table(path, timestamps_s, offsets) -> None:
    """Write sapphire's detector-offset table: tab-separated
    ``timestamp offset1 offset2 offset3 offset4``, one row per calibration.

    A first comment line names the columns; sapphire's reader
    (``numpy.genfromtxt`` with ``names``) skips it. Written atomically.

    Parameters
    ----------
    path : str or os.PathLike
    timestamps_s : sequence of int
        From when each row is valid, in seconds since the epoch.
    offsets : array, shape (n_rows, 4)
        From :func:`hisparc_offsets`, ns.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_detector_offsets_table(f"{d}/o.tsv", [1400000000], [[1.0, 0.0, -1.5, np.nan]])
    ...     print(Path(f"{d}/o.tsv").read_text(), end="")
    # timestamp	offset1	offset2	offset3	offset4
    1400000000	1.000	0.000	-1.500	nan
    """
    from eascal.io.atomic import atomic_output

    lines = ["# " + "\t".join(OFFSETS_TABLE_COLUMNS)]
    for t, row in zip(timestamps_s, np.asarray(offsets, dtype=np.float64).reshape(-1, 4)):
        lines.append("\t".join([str(int(t)), *("nan" if not np.isfinite(v) else f"{v:.3f}"
                                               for v in row)]))
    with atomic_output(path) as temp:
        Path(temp).write_text("\n".join(lines) + "\n", encoding="utf-8")


register_format(HitsFormat("hisparc", (".h5", ".hdf5"), HisparcHitsSource, HisparcWriter,
                           takes_layout=True, writable=False))
