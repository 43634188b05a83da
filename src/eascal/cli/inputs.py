"""Reading the hits a subcommand is given: the ROOT layout options and the
checks of the charges that the options need.

- :func:`add_root_input_arguments`, :func:`input_layout`: ``--tree``,
  ``--layout``, ``--branch`` of every command that reads hits;
  :func:`layout_from_options` also serves ``convert``'s output options.
- :func:`add_hit_filter_arguments`, :func:`hit_filter_of`: ``--duplicates``,
  ``--min-charge``, ``--hit-cut`` of every command that reads hits (the
  :class:`eascal.io.HitFilter` applied while reading).
- :func:`read_hits`: the hits of ``HITS`` in memory, with the charges the
  fit options need checked.
- :func:`charge_flags`, :func:`check_source_charge`: the same checks for a
  pass source that reads the hits later.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from eascal.errors import InputError

__all__ = ["add_root_input_arguments", "input_layout", "layout_from_options", "uses_charge",
           "charge_flags", "read_hits", "check_source_charge", "add_hit_filter_arguments",
           "hit_cut", "hit_filter_of"]


def add_root_input_arguments(parser: argparse.ArgumentParser, what: str = "HITS") -> None:
    """The options that describe a ROOT input (``--tree``, ``--layout``,
    ``--branch``), shared by every command that reads hits.

    >>> p = argparse.ArgumentParser()
    >>> add_root_input_arguments(p)
    >>> p.parse_args(["--branch", "time_ns=t"]).branch
    [('time_ns', 't')]
    """
    from eascal.cli.arguments import field_defaults
    from eascal.cli.types import field_branch
    from eascal.io.root import RootLayout

    layout = field_defaults(RootLayout)
    src = parser.add_argument_group(f"ROOT input ({what} is a .root file)")
    src.add_argument("--tree", metavar="NAME",
                     help=f"TTree to read (default: {layout['tree']})")
    src.add_argument("--layout", choices=("flat", "jagged"),
                     help="flat: one entry per hit, scalar branches; jagged: one entry per "
                     "event, event_id a scalar and the other branches arrays of one value "
                     "per hit, plain or the members of a split object collection "
                     "(TClonesArray or std::vector<Hit>: Event/HitsE/HitsE.time) "
                     f"(default: {layout['kind']})")
    src.add_argument("--branch", type=field_branch, action="append", default=[],
                     metavar="FIELD=NAME",
                     help="read FIELD (event_id, detector_id, time_ns or charge) from branch "
                     "NAME, a name or a path as uproot's (Event/HitsE/HitsE.id); "
                     "event_id=@entry: the entry number of a jagged tree; repeatable "
                     "(default: the branch named as the field; the charge from a branch "
                     "'charge' when there is one)")


def hit_cut(text: str):
    """The value type of ``--hit-cut``: COLUMN OP NUMBER (:func:`eascal.io.parse_hit_cut`).

    >>> hit_cut("quality==1")
    HitCut(column='quality', op='==', value=1.0)
    >>> hit_cut("status>=three")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: 'status>=three' is not COLUMN OP NUMBER (OP one of == != < <= > >=, e.g. status>=3)
    """
    from eascal.io.hitfilter import parse_hit_cut

    try:
        return parse_hit_cut(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_hit_filter_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of the hit filter (:class:`eascal.io.HitFilter`), shared by
    every command that reads hits.

    >>> p = argparse.ArgumentParser()
    >>> add_hit_filter_arguments(p)
    >>> hit_filter_of(p.parse_args(["--duplicates", "first", "--min-charge", "1e-3"]))
    HitFilter(duplicates='first', min_charge=0.001, cut=None)
    """
    from eascal.cli.types import non_negative_float
    from eascal.io.hitfilter import DUPLICATE_MODES

    g = parser.add_argument_group("hit filter, applied while reading, before any fit "
                                  "(docs/conventions.md §5)")
    g.add_argument("--min-charge", type=non_negative_float, metavar="Q",
                   help="drop hits with a charge below Q (needs a charge column) "
                   "(default: keep all)")
    g.add_argument("--hit-cut", type=hit_cut, metavar="EXPR",
                   help="keep only the hits that pass COLUMN OP NUMBER on one more column or "
                   "branch (OP one of == != < <= > >=), e.g. 'status>=3', 'quality==1' "
                   "(default: no cut)")
    g.add_argument("--duplicates", choices=DUPLICATE_MODES, default=DUPLICATE_MODES[0],
                   help="a detector hit more than once in one event (after the cuts): error, "
                   "keep the first (earliest) pulse, or the largest (largest charge; ties: "
                   "the earliest) (default: %(default)s)")


def hit_filter_of(args):
    """The :class:`eascal.io.HitFilter` of the options of
    :func:`add_hit_filter_arguments` (the default filter when a command has none).

    >>> hit_filter_of(argparse.Namespace()).active
    False
    """
    from eascal.io.hitfilter import HitFilter

    return HitFilter(duplicates=getattr(args, "duplicates", "error"),
                     min_charge=getattr(args, "min_charge", None),
                     cut=getattr(args, "hit_cut", None))


def input_layout(path: Path, args):
    """The :class:`eascal.io.RootLayout` of the input options of
    :func:`add_root_input_arguments`, None when they give none; for a
    HiSPARC input, its station (:func:`eascal.cli.hisparc.hisparc_input`).

    >>> args = argparse.Namespace(tree="T", layout=None, branch=[])
    >>> input_layout(Path("hits.root"), args).tree
    'T'
    """
    from eascal.cli.hisparc import hisparc_input

    layout = layout_from_options(path, args.tree, args.layout, args.branch,
                                 "--tree, --layout and --branch")
    return hisparc_input(path, args) if layout is None else layout


def layout_from_options(path: Path, tree, kind, branches, options: str):
    """The ROOT layout the options give, None when they give none.

    Raises
    ------
    InputError
        For options given for a file that is not ROOT, or two branches for
        one field.

    Examples
    --------
    >>> layout_from_options(Path("h.root"), None, "jagged", [("charge", "q")], "--x").charge
    'q'
    >>> layout_from_options(Path("h.csv"), "T", None, [], "--tree")
    Traceback (most recent call last):
    eascal.errors.InputError: h.csv: --tree apply to a .root file only
    """
    from eascal import io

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
    # None: the option not given, so the layout's own default.
    chosen = {k: v for k, v in (("tree", tree), ("kind", kind)) if v is not None}
    return io.RootLayout(**chosen, **fields)


def uses_charge(args) -> bool:
    """Whether the options read the charges: they weight the fit
    (``--weights charge``), the centroid core of a cone and the LDF core.

    >>> uses_charge(argparse.Namespace(weights=None, front_slope=0.05))
    True
    """
    return (args.weights == "charge" or bool(args.front_slope)
            or getattr(args, "front_profile", None) is not None)


def charge_flags(args) -> list[str]:
    """The front options given that read the charges as particle counts.

    >>> charge_flags(argparse.Namespace(front_slope=0.05, core="ldf", front_thickness=None))
    ['--core ldf']
    """
    if not args.front_slope and getattr(args, "front_profile", None) is None:
        return []
    return [flag for flag, given in (("--core ldf", getattr(args, "core", "centroid") == "ldf"),
                                     ("--front-thickness", getattr(args, "front_thickness", None)))
            if given]


def read_hits(args, geometry, tally=None):
    """The hits of ``args.hits`` (Parquet, ROOT or CSV) with the input options
    (the hit filter's counts added to ``tally``, an :class:`eascal.io.HitTally`).

    Raises
    ------
    InputError
        For a bad file, or charges missing or unfit for the options given
        (naming the first bad row).

    Examples
    --------
    >>> import tempfile
    >>> from eascal import ArrayGeometry
    >>> geometry = ArrayGeometry.square_grid(2, side=10.0)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = Path(tmp) / "hits.csv"
    ...     _ = path.write_text("event_id,detector_id,time_ns,charge\\n1,0,0.5,0\\n1,1,1.5,2\\n")
    ...     args = argparse.Namespace(hits=path, weights="charge", front_slope=None, tree=None,
    ...                               layout=None, branch=[])
    ...     read_hits(args, geometry)
    Traceback (most recent call last):
    eascal.errors.InputError: ...hits.csv, column 'charge', row 0: charge 0.0 cannot weight a fit (--weights charge needs charges > 0)
    """
    import numpy as np

    from eascal import io

    from eascal.cli.arguments import progress_mode

    hit_filter = hit_filter_of(args)
    hits = io.read_hits(args.hits, geometry, use_charge=uses_charge(args),
                        layout=input_layout(args.hits, args), progress=progress_mode(args),
                        hit_filter=hit_filter, tally=tally)
    where = _hit_row if not hit_filter.active else _hit_after_filter
    for flag in charge_flags(args):
        if hits.charge is None:
            raise InputError(f"{flag} needs a 'charge' column (the particle counts)",
                             file=args.hits)
        bad = np.flatnonzero(~(hits.charge >= 0))
        if bad.size:
            row, note = where(int(bad[0]))
            raise InputError(f"charge {hits.charge[bad[0]]}{note} is not a particle count "
                             f"({flag} needs charges >= 0)", file=args.hits, column="charge",
                             row=row)
    if args.weights == "charge":
        if hits.charge is None:
            raise InputError("--weights charge needs a 'charge' column", file=args.hits)
        bad = np.flatnonzero(~(hits.charge > 0))
        if bad.size:
            row, note = where(int(bad[0]))
            raise InputError(f"charge {hits.charge[bad[0]]}{note} cannot weight a fit "
                             "(--weights charge needs charges > 0)", file=args.hits,
                             column="charge", row=row)
    return hits


def _hit_row(i: int):
    return i, ""


def _hit_after_filter(i: int):
    # The hits the filter dropped shift the rows: name the hit kept instead.
    return None, f" (hit {i} after the hit filter)"


def check_source_charge(args, has_charge: bool) -> None:
    """The messages of :func:`read_hits` for a pass source that has no
    charge column (``has_charge`` False).

    >>> check_source_charge(argparse.Namespace(hits="h.parquet", weights="charge",
    ...                                        front_slope=None), False)
    Traceback (most recent call last):
    eascal.errors.InputError: h.parquet: --weights charge needs a 'charge' column
    """
    if args.weights == "charge" and not has_charge:
        raise InputError("--weights charge needs a 'charge' column", file=args.hits)
    for flag in charge_flags(args):
        if not has_charge:
            raise InputError(f"{flag} needs a 'charge' column (the particle counts)",
                             file=args.hits)
