"""HiSPARC ESD files written: the ``events`` table of a station, in the
schema of ``sapphire.esd`` (to test the reader, and to try eascal on
simulated HiSPARC data).

:func:`write_esd` writes one station's events; :func:`esd_from_hits` turns
eascal hits of a four-detector station into its ``t_i`` / ``n_i`` columns
(−999 where a detector has no hit, as HiSPARC writes no data).
"""

from __future__ import annotations

import numpy as np

from eascal.io.hisparc import HISPARC_DETECTORS, import_tables

__all__ = ["NO_DATA", "NO_SIGNAL", "write_esd", "esd_from_hits"]

#: ``t_i`` of a detector without data (or no such detector), as HiSPARC writes it.
NO_DATA = -999.0
#: ``t_i`` of a detector without a signal.
NO_SIGNAL = -1.0


def _description(tables) -> dict:
    """The columns of a HiSPARC ESD events table, as sapphire.esd makes them."""
    columns = {"event_id": tables.UInt32Col(pos=0), "timestamp": tables.Time32Col(pos=1),
               "nanoseconds": tables.UInt32Col(pos=2), "ext_timestamp": tables.UInt64Col(pos=3),
               "pulseheights": tables.Int16Col(pos=4, shape=4),
               "integrals": tables.Int32Col(pos=5, shape=4)}
    for k, name in enumerate(("n", "t")):
        for i in HISPARC_DETECTORS:
            columns[f"{name}{i}"] = tables.Float32Col(pos=6 + 4 * k + i - 1)
    columns["t_trigger"] = tables.Float32Col(pos=14)
    return columns


def write_esd(path, station: int, event_id, ext_timestamp, t, n, *,
              cluster: str = "amsterdam") -> None:
    """Write one station's events as HiSPARC ESD (PyTables HDF5).

    The table is ``/hisparc/cluster_<cluster>/station_<station>/events``
    (as ``sapphire.esd.download_data`` stores it); ``timestamp`` and
    ``nanoseconds`` are split off ``ext_timestamp``; ``pulseheights``,
    ``integrals`` and ``t_trigger`` are left 0.

    Parameters
    ----------
    path : str or os.PathLike
        Created or appended to (another station's group).
    station : int
    event_id, ext_timestamp : array of int, shape (n_events,)
    t, n : array, shape (n_events, 4)
        Arrival times (ns after the trigger; :data:`NO_DATA`, :data:`NO_SIGNAL`)
        and particle counts of detectors 1–4.

    Examples
    --------
    >>> import tempfile, tables
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_esd(f"{d}/s.h5", 501, [7], [10**18], [[0.0, 2.5, -1, -999]], [[1, 2, 0, 0]])
    ...     with tables.open_file(f"{d}/s.h5") as h5:
    ...         h5.root.hisparc.cluster_amsterdam.station_501.events.col("t2").tolist()
    [2.5]
    """
    tables = import_tables()
    ext = np.asarray(ext_timestamp, dtype=np.uint64)
    rows = np.zeros(ext.size, dtype=tables.description.dtype_from_descr(_description(tables)))
    rows["event_id"] = event_id
    rows["ext_timestamp"] = ext
    rows["timestamp"] = ext // np.uint64(10**9)
    rows["nanoseconds"] = ext % np.uint64(10**9)
    for k, i in enumerate(HISPARC_DETECTORS):
        rows[f"t{i}"] = np.asarray(t, dtype=np.float64)[:, k]
        rows[f"n{i}"] = np.asarray(n, dtype=np.float64)[:, k]
    with tables.open_file(str(path), mode="a") as h5:
        group = h5.create_group(f"/hisparc/cluster_{cluster}", f"station_{station}",
                                createparents=True)
        h5.create_table(group, "events", _description(tables), expectedrows=max(ext.size, 1)
                        ).append(rows)


def esd_from_hits(hits, geometry):
    """The ``t_i``, ``n_i`` columns (shape (n_events, 4)) of the hits of a
    four-detector station whose detector ids are 1–4; times relative to the
    event's first hit, as a station's trigger makes them (up to a constant
    per event, which a plane fit does not see).

    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.hits import Hits
    >>> g = ArrayGeometry([1, 2, 3, 4], [0.0, 1, 2, 3], [0.0] * 4)
    >>> h = Hits(np.array([0, 2]), np.array([0, 2], np.int32), np.array([10.0, 12.5]),
    ...          np.array([5]), charge=np.array([1.0, 3.0]))
    >>> t, n = esd_from_hits(h, g)
    >>> t.tolist(), n.tolist()
    ([[0.0, -999.0, 2.5, -999.0]], [[1.0, 0.0, 3.0, 0.0]])
    """
    ids = np.asarray(geometry.detector_id)
    if sorted(ids.tolist()) != list(HISPARC_DETECTORS):
        raise ValueError("a HiSPARC station has detectors 1-4")
    column = np.searchsorted(np.asarray(HISPARC_DETECTORS), ids[hits.detector_index])
    event = np.repeat(np.arange(hits.n_events), np.diff(hits.event_offsets))
    first = np.zeros(hits.n_events)
    filled = np.diff(hits.event_offsets) > 0  # reduceat needs no empty segment
    if filled.any():
        first[filled] = np.minimum.reduceat(hits.time_ns, hits.event_offsets[:-1][filled])
    t = np.full((hits.n_events, 4), NO_DATA)
    n = np.zeros((hits.n_events, 4))
    t[event, column] = hits.time_ns - first[event]
    if hits.charge is not None:
        n[event, column] = hits.charge
    return t, n
