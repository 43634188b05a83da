"""Convert hits files between the formats eascal reads: Parquet, ROOT, CSV.

:func:`convert` streams the hits of any input :func:`eascal.io.iter_hits`
reads (a Parquet file or directory, a ROOT tree flat or jagged, a CSV) into
one output file whose format follows its suffix (``.root``, ``.csv``, else
Parquet), chunk by chunk, so that memory stays bounded by the chunk size
whatever the size of the input. Every check of the readers applies: a bad
input stops the conversion with an :class:`~eascal.errors.InputError` that
names the file and the row, and the output is written atomically, so an
error, a full disk or Ctrl-C leaves no output file behind (nor an old one
changed).

Times are float64 in every format and written exactly (CSV with ``repr``),
so a conversion, and a conversion back, keeps them bit for bit. The run id
of a simulated Parquet input (:mod:`eascal.io.run_id`) is carried into a
Parquet output, so that ``--truth`` still matches it; ROOT and CSV keep none.

``eascal convert`` (:mod:`eascal.cli.convert`) is its command line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from eascal import io
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.io.run_id import hits_run_id, run_id_metadata
from eascal.progress import LINE_EVERY_S, progress_bar

__all__ = ["Conversion", "convert"]


@dataclass(frozen=True)
class Conversion:
    """What :func:`convert` wrote.

    Attributes
    ----------
    source, output : pathlib.Path
    source_format, output_format : str
        ``"parquet"``, ``"root"`` or ``"csv"``.
    n_events, n_hits, n_chunks : int
    has_charge : bool
        Whether the output has a charge.
    tally : eascal.io.HitTally or None
        What the hit filter dropped (None without one).

    Examples
    --------
    A CSV of two events with a charge, converted to another CSV:

    >>> import tempfile
    >>> geometry = ArrayGeometry.square_grid(2, side=10.0)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     src = Path(tmp) / "in.csv"
    ...     _ = src.write_text("event_id,detector_id,time_ns,charge\\n1,0,0.5,2\\n2,1,1.5,3\\n")
    ...     done = convert(src, Path(tmp) / "out.csv", geometry)
    >>> done.source_format, done.output_format, done.n_events, done.n_hits, done.has_charge
    ('csv', 'csv', 2, 2, True)
    """

    source: Path
    output: Path
    source_format: str
    output_format: str
    n_events: int
    n_hits: int
    n_chunks: int
    has_charge: bool
    tally: io.HitTally | None = None


def _source_run_id(src: Path) -> str | None:
    """The run id to carry over: that of a simulated Parquet input (None
    for other inputs, and for files of a directory from different runs)."""
    try:
        return hits_run_id(src)
    except InputError:
        return None  # the files disagree: no one id describes the output


def convert(src, dst, geometry: ArrayGeometry, *, src_layout: io.RootLayout | None = None,
            dst_layout: io.RootLayout | None = None,
            chunk_hits: int = io.DEFAULT_CHUNK_HITS, use_charge: bool = True,
            progress: bool | str | None = False,
            hit_filter: io.HitFilter | None = None) -> Conversion:
    """Stream the hits of ``src`` into ``dst``, in the format of its suffix.

    Parameters
    ----------
    src : str or os.PathLike
        Any input :func:`eascal.io.iter_hits` reads: a Parquet file or a
        directory of them, a ``.root`` or a ``.csv`` file.
    dst : str or os.PathLike
        The file to write: ``.root`` (ROOT), ``.csv`` (CSV), anything else
        Parquet. Written atomically: no output at all on any error.
    geometry : ArrayGeometry
        Checks the detector ids of ``src`` (and maps them to indices and back).
    src_layout, dst_layout : RootLayout, optional
        Tree, layout and branch names of a ROOT input or output (default
        ``RootLayout()``: a flat tree ``hits``, the charge as ``charge``).
        Only for ROOT files.
    chunk_hits : int, optional
        Most hits in memory at a time (see :func:`eascal.io.iter_hits`).
    use_charge : bool, optional
        Carry the charge over when ``src`` has one (default).
    progress : bool, None or "auto", optional
        Report the hits converted (:func:`eascal.progress.progress_bar`);
        default none.
    hit_filter : eascal.io.HitFilter, optional
        Hit cuts and repeats resolved while reading (:func:`eascal.io.iter_hits`).

    Returns
    -------
    Conversion

    Raises
    ------
    InputError
        For any fault of ``src`` (as :func:`eascal.io.read_hits`), an output
        that cannot be created, a layout given for a file that is not ROOT,
        or a ``dst_layout`` naming a charge branch when no charge is carried;
        nothing is written.

    Examples
    --------
    >>> import tempfile
    >>> geometry = ArrayGeometry.square_grid(2, side=10.0)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     src = Path(tmp) / "hits.csv"
    ...     _ = src.write_text("event_id,detector_id,time_ns\\n1,0,0.5\\n1,1,1.5\\n1,2,2.5\\n")
    ...     done = convert(src, Path(tmp) / "hits.parquet", geometry)
    >>> done.n_events, done.n_hits, done.output_format, done.has_charge
    (1, 3, 'parquet', False)
    """
    src, dst = Path(src), Path(dst)
    out_format = io.hits_file_format(dst)
    if dst_layout is not None and out_format != "root":
        raise InputError("a ROOT layout was given for the output but it is not a .root file",
                         file=dst)
    stream = io.iter_hits(src, geometry, chunk_hits=chunk_hits, use_charge=use_charge,
                          layout=src_layout, hit_filter=hit_filter)
    with stream:
        if dst_layout is not None and dst_layout.charge is not None and not stream.has_charge:
            why = "is read without its charge (use_charge=False)" if not use_charge \
                else "has no charge"
            raise InputError(f"the output layout names a charge branch '{dst_layout.charge}' "
                             f"but the input {why}", file=src)
        n_chunks = 0
        bar = progress_bar("converting hits", total=stream.source.count(), unit="hits",
                           enabled=progress, line_every_s=LINE_EVERY_S)
        with io.open_hits_writer(dst, geometry, layout=dst_layout,
                                 metadata=run_id_metadata(_source_run_id(src))) as writer:
            for chunk in stream:
                writer.write(chunk)
                n_chunks += 1
                bar.update(chunk.n_hits)
        bar.close()
    return Conversion(src, dst, stream.format, out_format, writer.n_events, writer.n_hits,
                      n_chunks, stream.has_charge,
                      stream.tally if stream.hit_filter.active else None)
