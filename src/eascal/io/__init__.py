"""Files of the data contract (docs/conventions.md §5): read them, check them, write them.

When to use what
----------------
- :func:`read_geometry` / :func:`write_geometry`: the detector positions, a
  CSV with header ``detector_id,x,y[,z]``.
- :func:`read_hits`: the shower hits as one :class:`~eascal.hits.Hits`, from
  a Parquet file or a directory of ``*.parquet`` files, a ROOT file (``.root``,
  a flat or jagged tree described by a :class:`RootLayout`; needs
  ``pip install 'eascal[root]'``), a CSV file (``.csv``, for small files) or
  a HiSPARC ESD file (``.h5``, one station's events; ``pip install 'eascal[hisparc]'``).
- :func:`iter_hits`: the same hits in chunks of whole events, for inputs
  larger than memory; :func:`read_hits` is their concatenation, with the
  same checks. :func:`count_hits` counts hits without reading them where the
  format allows. A :class:`HitFilter` (``hit_filter=``) cuts hits and
  resolves repeated detectors while reading, :class:`HitTally` counts what
  it dropped.
- :func:`write_hits` (Parquet), :func:`write_hits_root`, :func:`write_hits_csv`:
  write one :class:`~eascal.hits.Hits`; :func:`open_hits_writer`: write chunk
  by chunk, in the format of the file's suffix (:func:`hits_file_format`).
- :func:`read_events` / :func:`write_events`: the optional per-event Parquet
  file (``event_id``, ``timestamp_ns`` and free columns such as truth directions).
- :func:`write_offsets` / :func:`read_offsets`: the calibration result, a CSV
  with one row per detector; reading it back gives one offset per geometry index,
  ready for ``time_ns − offset_ns``.
- :func:`write_json`: the machine-readable summary (strict JSON, no NaN).
- :func:`atomic_output` / :func:`atomic_outputs`: write any other output so
  that it appears whole or not at all; every writer here uses them.

Every reader raises :class:`~eascal.errors.InputError` with a one-line message
naming the file and, where there is one, the column and the row. Rows are
always **0-based data rows**: row 0 is the first row of a Parquet file, and in
a CSV the first line after the header (line 2 of the file; blank lines count).
Within a directory of hits files the row is counted in the file named. In a
ROOT file the column is the branch and the row the entry (for a jagged tree,
the message adds which hit of the entry).

Modules
-------
One concern each; this package re-exports their public API.

- :mod:`~eascal.io.atomic`: outputs that appear whole or not at all.
- :mod:`~eascal.io.validate`: the checks every format shares.
- :mod:`~eascal.io.formats`: what a hits format provides (a reader, a
  writer) and which format a path gets.
- :mod:`~eascal.io.parquet`, :mod:`~eascal.io.root`, :mod:`~eascal.io.csvhits`:
  the hits formats (and the events file, in Parquet).
- :mod:`~eascal.io.hisparc`: HiSPARC ESD files read (one station's events,
  its layout from sapphire, offsets as sapphire's table);
  :mod:`~eascal.io.hisparc_esd` writes files of that schema.
- :mod:`~eascal.io.parquet_integrity`: page checksums, footers, row counts and
  decoded values of Parquet files checked.
- :mod:`~eascal.io.parquet_read`: Parquet files opened, their row groups read
  ahead in threads as numpy columns.
- :mod:`~eascal.io.run_id`: the run id of a simulation in its files.
- :mod:`~eascal.io.csvfiles`: the geometry and offsets CSV files.
- :mod:`~eascal.io.chunks`: hits read in chunks of whole events.
- :mod:`~eascal.io.event_chunks`: checked blocks of rows cut into chunks of
  whole events (the row-group reader's).
- :mod:`~eascal.io.hitfilter`: the hit cuts and repeats resolved at read time.
- :mod:`~eascal.io.jsonfiles`: the JSON summaries.
"""

from __future__ import annotations

from eascal.io.atomic import atomic_output, atomic_outputs
from eascal.io.chunks import DEFAULT_CHUNK_HITS, HitsStream, count_hits, iter_hits, read_hits
from eascal.io.csvfiles import (GEOMETRY_COLUMNS, OFFSETS_COLUMNS, read_geometry, read_offsets,
                                write_geometry, write_offsets)
from eascal.io.csvhits import HITS_CSV_HEADER, write_hits_csv
from eascal.io.formats import HIT_FIELDS, HitsWriter, hits_file_format, open_hits_writer
from eascal.io.hisparc import HISPARC_INSTALL, HisparcInput  # registers the .h5 format
from eascal.io.hitfilter import HitFilter, HitTally, parse_hit_cut
from eascal.io.jsonfiles import json_ready, write_json
from eascal.io.parquet import read_events, write_events, write_hits
from eascal.io.root import ROOT_INSTALL, RootLayout, root_branches, write_hits_root

__all__ = [
    "atomic_output", "atomic_outputs",
    "read_geometry", "write_geometry", "GEOMETRY_COLUMNS",
    "read_hits", "write_hits",
    "iter_hits", "HitsStream", "count_hits", "hits_file_format", "HIT_FIELDS",
    "HitFilter", "HitTally", "parse_hit_cut",
    "RootLayout", "root_branches", "write_hits_root", "ROOT_INSTALL",
    "HisparcInput", "HISPARC_INSTALL",
    "write_hits_csv", "HITS_CSV_HEADER",
    "open_hits_writer", "HitsWriter", "DEFAULT_CHUNK_HITS",
    "read_events", "write_events",
    "read_offsets", "write_offsets", "OFFSETS_COLUMNS",
    "write_json", "json_ready",
]
