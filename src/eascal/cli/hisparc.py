"""The HiSPARC options of the commands that read hits (``calibrate``,
``reconstruct``, ``convert``), and what they read and write.

- :func:`add_hisparc_arguments`: ``--hisparc-station``, ``--geometry-output``
  and (calibrate) ``--hisparc-offsets-output``; ``--geometry hisparc`` takes
  the station's detector positions from sapphire's offline layouts at the
  data's date (:data:`SAPPHIRE_GEOMETRY`).
- :func:`hisparc_input`: the station option as the input's layout.
- :func:`command_geometry`: the geometry of a command, from a CSV or sapphire.
- :func:`geometry_input`, :func:`hisparc_outputs`: the paths for the preflight.
- :func:`hisparc_event_times`: the events' ``ext_timestamp`` (for ``--window``).
- :func:`write_hisparc_outputs`: the geometry CSV and sapphire's offset table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from eascal.errors import InputError

__all__ = ["SAPPHIRE_GEOMETRY", "GEOMETRY_HELP", "add_hisparc_arguments", "hisparc_input", "command_geometry",
           "geometry_input", "hisparc_outputs", "hisparc_event_times", "hisparc_paths",
           "write_hisparc_outputs"]

#: The ``--geometry`` value that takes a HiSPARC station's layout from sapphire.
SAPPHIRE_GEOMETRY = "hisparc"
#: The help of ``--geometry`` in the commands that read hits.
GEOMETRY_HELP = (f"geometry CSV, or '{SAPPHIRE_GEOMETRY}' for a HiSPARC .h5 input: its station's "
                 "layout at the data's date from sapphire's offline data")
#: The suffix of sapphire's detector-offset tables.
_TSV = (".tsv",)


def add_hisparc_arguments(parser: argparse.ArgumentParser, what: str = "HITS", *,
                          offsets: bool = False) -> None:
    """The HiSPARC options of a command that reads hits.

    >>> p = argparse.ArgumentParser()
    >>> add_hisparc_arguments(p, offsets=True)
    >>> p.parse_args(["--hisparc-station", "501"]).hisparc_station
    501
    """
    from eascal.cli.arguments import NOT_WRITTEN
    from eascal.cli.types import positive_int

    g = parser.add_argument_group(f"HiSPARC input ({what} is a .h5 ESD file)")
    g.add_argument("--hisparc-station", type=positive_int, metavar="N",
                   help="station to read (its group station_N); needed when the file holds "
                   "several. Detectors 1-4 are eascal's detector ids 1-4; a hit is each "
                   "t_i >= 0, its charge n_i. Give --geometry hisparc for the station's "
                   "layout at the data's date from sapphire's offline data (default: the "
                   "file's one station)")
    g.add_argument("--geometry-output", type=Path, metavar="G.csv",
                   help="also write the geometry used (with --geometry hisparc: the "
                   f"station's detectors, East-North-Up metres from its GPS antenna) {NOT_WRITTEN}")
    if offsets:
        g.add_argument("--hisparc-offsets-output", type=Path, metavar="O.tsv",
                       help="also write the offsets as sapphire's detector-offset table "
                       "(timestamp offset1..offset4, ns relative to detector 2), one row per "
                       f"calibration, or per window with --window {NOT_WRITTEN}")


def _is_hisparc(path) -> bool:
    from eascal import io

    return io.hits_file_format(path) == "hisparc"


def _sapphire_geometry(args) -> bool:
    return str(args.geometry) == SAPPHIRE_GEOMETRY


def hisparc_input(path, args):
    """The :class:`eascal.io.HisparcInput` of a .h5 input, None for others.

    >>> hisparc_input(Path("s.h5"), argparse.Namespace(hisparc_station=501))
    HisparcInput(station=501)
    >>> hisparc_input(Path("h.csv"), argparse.Namespace(hisparc_station=501))
    Traceback (most recent call last):
    eascal.errors.InputError: h.csv: --hisparc-station applies to a HiSPARC .h5 file only
    """
    from eascal.io import HisparcInput

    station = getattr(args, "hisparc_station", None)
    if _is_hisparc(path):
        return HisparcInput(station)
    if station is not None:
        raise InputError("--hisparc-station applies to a HiSPARC .h5 file only", file=path)
    return None


def command_geometry(args, path):
    """The geometry of a command: ``--geometry G.csv``, or with
    ``--geometry hisparc`` the layout of the station of ``path`` at the
    date of its first event.

    Raises
    ------
    InputError
        For ``hisparc`` with an input that is not HiSPARC, a table in no
        station group, or a station sapphire has no layout of.

    Examples
    --------
    >>> command_geometry(argparse.Namespace(geometry=Path("hisparc")), Path("h.parquet"))
    Traceback (most recent call last):
    eascal.errors.InputError: h.parquet: --geometry hisparc needs a HiSPARC .h5 input (or give G.csv)
    """
    from eascal import io

    if not _sapphire_geometry(args):
        return io.read_geometry(args.geometry)
    if not _is_hisparc(path):
        raise InputError("--geometry hisparc needs a HiSPARC .h5 input (or give G.csv)",
                         file=path)
    from eascal.io.hisparc import data_timestamp, station_geometry

    station, timestamp_s = data_timestamp(path, hisparc_input(path, args))
    if station is None:
        raise InputError("the events table is in no station_N group: no station to take a "
                         "layout of; give --geometry G.csv", file=path)
    return station_geometry(station, timestamp_s)


def geometry_input(args):
    """The ``--geometry`` input of the preflight: no file for ``hisparc``.

    >>> geometry_input(argparse.Namespace(geometry=Path("hisparc"))).path is None
    True
    """
    from eascal.cli.paths import Input

    return Input("--geometry", None if _sapphire_geometry(args) else args.geometry)


def hisparc_outputs(args) -> list:
    """The outputs of the HiSPARC options, for the preflight.

    Raises
    ------
    InputError
        For ``--hisparc-offsets-output`` without the events' times (a
        HiSPARC input or ``--events``) to date its rows.

    Examples
    --------
    >>> [o.option for o in hisparc_outputs(argparse.Namespace(geometry_output=Path("g.csv")))]
    ['--geometry-output', '--hisparc-offsets-output']
    >>> hisparc_outputs(argparse.Namespace(hits=Path("h.csv"), events=None,
    ...                                    hisparc_offsets_output=Path("o.tsv")))
    Traceback (most recent call last):
    eascal.errors.InputError: o.tsv: --hisparc-offsets-output needs the events' times to date its rows: a HiSPARC .h5 input or --events
    """
    from eascal.cli.paths import Output

    table = getattr(args, "hisparc_offsets_output", None)
    if table is not None and args.events is None and not _is_hisparc(args.hits):
        raise InputError("--hisparc-offsets-output needs the events' times to date its rows: "
                         "a HiSPARC .h5 input or --events", file=table)

    return [Output("--geometry-output", getattr(args, "geometry_output", None),
                   "the geometry CSV", (".csv",)),
            Output("--hisparc-offsets-output", getattr(args, "hisparc_offsets_output", None),
                   "sapphire's detector-offset table", _TSV)]


def hisparc_event_times(args):
    """(event_id, ext_timestamp ns) of a HiSPARC input without ``--events``;
    None otherwise (the times then come from ``--events``).

    >>> hisparc_event_times(argparse.Namespace(hits=Path("h.parquet"), events=None)) is None
    True
    """
    if getattr(args, "events", None) is not None or not _is_hisparc(args.hits):
        return None
    from eascal.io.hisparc import event_timestamps

    return event_timestamps(args.hits, hisparc_input(args.hits, args))


def hisparc_paths(args) -> list[Path]:
    """The HiSPARC outputs asked for, to write with the command's others.

    >>> hisparc_paths(argparse.Namespace(geometry_output=Path("g.csv")))
    [PosixPath('g.csv')]
    """
    return [o.path for o in hisparc_outputs(args) if o.path is not None]


def write_hisparc_outputs(temps: dict, args, geometry, result=None, windowed=None,
                          timestamp_s: int | None = None) -> None:
    """Write the outputs of :func:`hisparc_paths` into their temporary files.

    Parameters
    ----------
    temps : dict
        Output path → the temporary path to write.
    result : CalibrationResult, optional
        Its offsets make the table's row (without ``windowed``), valid from
        ``timestamp_s``.
    windowed : WindowedCalibration, optional
        One row per window with events, valid from the window's start.

    Examples
    --------
    >>> import tempfile
    >>> from types import SimpleNamespace
    >>> from eascal import ArrayGeometry
    >>> g = ArrayGeometry([1, 2, 3, 4], [0.0, 1, 2, 3], [0.0] * 4)
    >>> done = SimpleNamespace(offsets_ns=[0.5, 1.5, 0.0, -1.0])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     o = Path(d) / "o.tsv"
    ...     write_hisparc_outputs({o: o}, argparse.Namespace(hisparc_offsets_output=o), g,
    ...                           done, timestamp_s=1400000000)
    ...     print(o.read_text().splitlines()[1])
    1400000000	-1.000	0.000	-1.500	-2.500
    """
    from eascal import io
    from eascal.io.hisparc import hisparc_offsets, write_detector_offsets_table

    out = getattr(args, "geometry_output", None)
    if out is not None:
        io.write_geometry(geometry, temps[out])
    table = getattr(args, "hisparc_offsets_output", None)
    if table is None:
        return
    if windowed is not None:
        keep = [k for k in range(windowed.n_events.size) if windowed.n_events[k]]
        stamps = [int(windowed.edges_ns[k] // 10**9) for k in keep]
        rows = [hisparc_offsets(geometry.detector_id, windowed.offsets_ns[k]) for k in keep]
    else:
        if timestamp_s is None:  # streamed: the hits kept no timestamps, the file has them
            from eascal.io.hisparc import data_timestamp

            timestamp_s = data_timestamp(args.hits, hisparc_input(args.hits, args))[1]
        stamps = [timestamp_s]
        rows = [hisparc_offsets(geometry.detector_id, result.offsets_ns)]
    write_detector_offsets_table(temps[table], stamps, rows)
