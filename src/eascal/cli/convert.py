"""``eascal convert``: a hits file from one format into another (Parquet,
ROOT flat or jagged, CSV; HiSPARC ESD read only), streamed chunk by chunk by
:func:`eascal.io.convert.convert`."""

from __future__ import annotations

import argparse
from pathlib import Path

from eascal.cli.exit_codes import EXIT_OK
from eascal.textformat import count

__all__ = ["HELP", "DESCRIPTION", "EPILOG", "add_parser", "run"]

HELP = "convert hits between Parquet, ROOT (flat or jagged) and CSV"
DESCRIPTION = """\
Convert a hits file between Parquet, ROOT and CSV, streaming it chunk by chunk
with every check of the readers. The output format follows the suffix of DST:
.parquet, .root or .csv (any other is refused). The output appears whole or not
at all."""
EPILOG = """\
examples:
  eascal convert hits.parquet hits.root --geometry geometry.csv
  eascal convert hits.parquet events.root --geometry geometry.csv --out-layout jagged
  eascal convert daq.root hits.parquet --geometry geometry.csv --tree T --layout jagged \\
      --branch event_id=evt --branch detector_id=pmt --branch time_ns=t --branch charge=q
  eascal convert run1/ small.csv --geometry geometry.csv --no-charge
  eascal convert esd.h5 hits.parquet --geometry hisparc --hisparc-station 501 \\
      --geometry-output station501.csv
"""


def add_parser(subparsers):
    """Add ``convert`` to the subcommands; its parser.

    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> p.parse_args(["a.root", "b.parquet", "--geometry", "g.csv", "--chunk-hits", "1e3"]).chunk_hits
    1000
    """
    from eascal.cli.arguments import (
        REQUIRED,
        add_quiet_option,
        field_defaults,
        show_default,
    )
    from eascal.cli.hisparc import GEOMETRY_HELP, add_hisparc_arguments
    from eascal.cli.inputs import add_hit_filter_arguments, add_root_input_arguments
    from eascal.cli.types import field_branch, positive_int
    from eascal.io import DEFAULT_CHUNK_HITS
    from eascal.io.root import RootLayout

    parser = subparsers.add_parser("convert", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("src", type=Path, metavar="SRC",
                        help="hits to read: a Parquet file or a directory of *.parquet files, "
                        "a .root, .csv or HiSPARC .h5 file")
    parser.add_argument("dst", type=Path, metavar="DST",
                        help="file to write; its suffix sets the format: .parquet (Parquet), "
                        ".root (ROOT) or .csv (CSV)")
    parser.add_argument("--geometry", required=True, type=Path, metavar="G.csv",
                        help=f"{GEOMETRY_HELP}; every detector id of SRC must be in it {REQUIRED}")
    add_root_input_arguments(parser, "SRC")
    add_hisparc_arguments(parser, "SRC")
    add_hit_filter_arguments(parser)
    dst = parser.add_argument_group("ROOT output (DST is a .root file)")
    layout = field_defaults(RootLayout)
    dst.add_argument("--out-tree", metavar="NAME",
                     help=f"TTree to write (default: {layout['tree']})")
    dst.add_argument("--out-layout", choices=("flat", "jagged"),
                     help="layout to write, as --layout; a jagged tree sizes its arrays with "
                     f"one counter branch n_hits (default: {layout['kind']})")
    dst.add_argument("--out-branch", type=field_branch, action="append", default=[],
                     metavar="FIELD=NAME",
                     help="write FIELD to branch NAME; repeatable (default: the field's name)")
    parser.add_argument("--no-charge", action="store_true",
                        help="leave the charge out of DST (default: carry it over when SRC "
                        "has one)")
    parser.add_argument("--chunk-hits", type=positive_int, default=DEFAULT_CHUNK_HITS,
                        metavar="N",
                        help="hits read, checked and written at a time; memory grows with it "
                        f"(~30 bytes a hit) (default: {show_default(DEFAULT_CHUNK_HITS)})")
    add_quiet_option(parser)
    parser.set_defaults(run=run)
    return parser


def run(args) -> int:
    """Run ``eascal convert`` with the parsed ``args``; the exit code.

    Raises
    ------
    InputError
        For a bad input, geometry, option or output (the command exits with 2).

    Examples
    --------
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> run(p.parse_args(["in.parquet", "out.csv", "--geometry", "g.csv", "--tree", "T"]))
    Traceback (most recent call last):
    eascal.errors.InputError: in.parquet: --tree, --layout and --branch apply to a .root file only
    """
    from eascal import io
    from eascal.cli.arguments import progress_mode
    from eascal.cli.hisparc import (
        command_geometry,
        hisparc_paths,
        write_hisparc_outputs,
    )
    from eascal.cli.inputs import hit_filter_of, input_layout, layout_from_options
    from eascal.cli.preflight import check_convert
    from eascal.io.convert import convert

    src_layout = input_layout(args.src, args)
    dst_layout = layout_from_options(args.dst, args.out_tree, args.out_layout, args.out_branch,
                                     "--out-tree, --out-layout and --out-branch")
    check_convert(args)
    geometry = command_geometry(args, args.src)
    done = convert(args.src, args.dst, geometry, src_layout=src_layout, dst_layout=dst_layout,
                   chunk_hits=args.chunk_hits, use_charge=not args.no_charge,
                   progress=progress_mode(args), hit_filter=hit_filter_of(args))
    # After the hits: a bad SRC leaves no geometry behind either.
    with io.atomic_outputs(hisparc_paths(args)) as temps:
        write_hisparc_outputs(dict(zip(hisparc_paths(args), temps)), args, geometry)
    charge = "with" if done.has_charge else "without"
    print(f"converted {count(done.n_events)} events, {count(done.n_hits)} hits ({charge} charge): "
          f"{done.source} ({done.source_format}) → {done.output} ({done.output_format})")
    if done.tally is not None:
        print(done.tally.line())
    return EXIT_OK
