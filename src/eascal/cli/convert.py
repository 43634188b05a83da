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
so a conversion, and a conversion back, keeps them bit for bit.

:func:`add_arguments` and :func:`run` make the ``eascal convert``
subcommand (registered by :mod:`eascal.cli`).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from eascal import io
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.cli.types import positive_int

__all__ = ["Conversion", "convert", "add_arguments", "run", "HELP", "DESCRIPTION"]

HELP = "convert hits between Parquet, ROOT (flat or jagged) and CSV"
DESCRIPTION = """\
Convert a hits file between Parquet, ROOT and CSV, streaming it chunk by chunk
with every check of the readers. The output format follows the suffix of DST:
.root, .csv, else Parquet. The output appears whole or not at all."""
EPILOG = """\
examples:
  eascal convert hits.parquet hits.root --geometry geometry.csv
  eascal convert hits.parquet events.root --geometry geometry.csv --out-layout jagged
  eascal convert daq.root hits.parquet --geometry geometry.csv --tree T --layout jagged \\
      --branch event_id=evt --branch detector_id=pmt --branch time_ns=t --branch charge=q
  eascal convert run1/ small.csv --geometry geometry.csv --no-charge
"""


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
    """

    source: Path
    output: Path
    source_format: str
    output_format: str
    n_events: int
    n_hits: int
    n_chunks: int
    has_charge: bool


def convert(src, dst, geometry: ArrayGeometry, *, src_layout: io.RootLayout | None = None,
            dst_layout: io.RootLayout | None = None,
            chunk_hits: int = io.DEFAULT_CHUNK_HITS, use_charge: bool = True) -> Conversion:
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
    """
    src, dst = Path(src), Path(dst)
    out_format = io.hits_file_format(dst)
    if dst_layout is not None and out_format != "root":
        raise InputError("a ROOT layout was given for the output but it is not a .root file",
                         file=dst)
    stream = io.iter_hits(src, geometry, chunk_hits=chunk_hits, use_charge=use_charge,
                          layout=src_layout)
    with stream:
        if dst_layout is not None and dst_layout.charge is not None and not stream.has_charge:
            why = "is read without its charge (use_charge=False)" if not use_charge \
                else "has no charge"
            raise InputError(f"the output layout names a charge branch '{dst_layout.charge}' "
                             f"but the input {why}", file=src)
        n_chunks = 0
        with io.open_hits_writer(dst, geometry, layout=dst_layout) as writer:
            for chunk in stream:
                writer.write(chunk)
                n_chunks += 1
    return Conversion(src, dst, stream.format, out_format, writer.n_events, writer.n_hits,
                      n_chunks, stream.has_charge)


# ---------------------------------------------------------------- command
def _field_branch(text: str) -> tuple[str, str]:
    """``FIELD=NAME`` → (field, branch name)."""
    field, sep, name = text.partition("=")
    field, name = field.strip(), name.strip()
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"'{text}' is not FIELD=NAME, e.g. time_ns=t")
    if field not in io.HIT_FIELDS:
        raise argparse.ArgumentTypeError(
            f"'{field}' is not a field of a hit ({', '.join(io.HIT_FIELDS)})")
    return field, name


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``eascal convert`` to ``parser``."""
    if parser.epilog is None:
        parser.epilog = EPILOG
        parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("src", type=Path, metavar="SRC",
                        help="hits to read: a Parquet file or a directory of *.parquet files, "
                        "a .root file or a .csv file")
    parser.add_argument("dst", type=Path, metavar="DST",
                        help="file to write; its suffix sets the format: .root (ROOT), .csv "
                        "(CSV), anything else Parquet")
    parser.add_argument("--geometry", required=True, type=Path, metavar="G.csv",
                        help="geometry CSV: every detector id of SRC must be in it")
    add_root_input_arguments(parser, "SRC")
    dst = parser.add_argument_group("ROOT output (DST is a .root file)")
    dst.add_argument("--out-tree", metavar="NAME",
                     help="TTree to write (default hits)")
    dst.add_argument("--out-layout", choices=("flat", "jagged"),
                     help="layout to write, as --layout; a jagged tree sizes its arrays with "
                     "one counter branch n_hits (default flat)")
    dst.add_argument("--out-branch", type=_field_branch, action="append", default=[],
                     metavar="FIELD=NAME",
                     help="write FIELD to branch NAME; repeatable (default: the field's name)")
    parser.add_argument("--no-charge", action="store_true",
                        help="leave the charge out of DST (default: carry it over when SRC "
                        "has one)")
    parser.add_argument("--chunk-hits", type=positive_int, default=io.DEFAULT_CHUNK_HITS,
                        metavar="N",
                        help="hits read, checked and written at a time; memory grows with it "
                        f"(~30 bytes a hit; default {io.DEFAULT_CHUNK_HITS})")


def add_root_input_arguments(parser: argparse.ArgumentParser, what: str = "HITS") -> None:
    """The options that describe a ROOT input (``--tree``, ``--layout``,
    ``--branch``), shared by every command that reads hits."""
    src = parser.add_argument_group(f"ROOT input ({what} is a .root file)")
    src.add_argument("--tree", metavar="NAME",
                     help="TTree to read (default hits)")
    src.add_argument("--layout", choices=("flat", "jagged"),
                     help="flat: one entry per hit, scalar branches; jagged: one entry per "
                     "event, event_id a scalar and the other branches arrays of one value "
                     "per hit (default flat)")
    src.add_argument("--branch", type=_field_branch, action="append", default=[],
                     metavar="FIELD=NAME",
                     help="read FIELD (event_id, detector_id, time_ns or charge) from branch "
                     "NAME; repeatable (default: the branch named as the field; the charge "
                     "from a branch 'charge' when there is one)")


def input_layout(path: Path, args) -> io.RootLayout | None:
    """The ROOT layout of the input options of :func:`add_root_input_arguments`."""
    return _layout_from_options(path, args.tree, args.layout, args.branch,
                                "--tree, --layout and --branch")


def _layout_from_options(path: Path, tree, kind, branches, options: str) -> io.RootLayout | None:
    """The ROOT layout the options give, None when they give none."""
    given = tree is not None or kind is not None or bool(branches)
    if io.hits_file_format(path) != "root":
        if given:
            raise InputError(f"{options} apply to a .root file only", file=path)
        return None
    if not given:
        return None
    fields: dict[str, str] = {}
    for field, name in branches:
        if field in fields:
            raise InputError(f"two branches given for {field}: '{fields[field]}' and '{name}'",
                             file=path)
        fields[field] = name
    return io.RootLayout(tree="hits" if tree is None else tree,
                         kind="flat" if kind is None else kind, **fields)


def run(args) -> Conversion:
    """Run ``eascal convert`` with the parsed ``args``.

    Raises
    ------
    InputError
        For a bad input, geometry, option or output (the CLI exits with 2).
    """
    src_layout = input_layout(args.src, args)
    dst_layout = _layout_from_options(args.dst, args.out_tree, args.out_layout, args.out_branch,
                                      "--out-tree, --out-layout and --out-branch")
    geometry = io.read_geometry(args.geometry)
    done = convert(args.src, args.dst, geometry, src_layout=src_layout, dst_layout=dst_layout,
                   chunk_hits=args.chunk_hits, use_charge=not args.no_charge)
    charge = "with" if done.has_charge else "without"
    print(f"converted {done.n_events} events, {done.n_hits} hits ({charge} charge): "
          f"{done.source} ({done.source_format}) → {done.output} ({done.output_format})")
    return done
