"""What each command checks before it reads any data.

Every check that does not need the hits runs first, so that a fault costs
well under a second whatever the size of the data: the paths of the inputs
and outputs (:func:`eascal.cli.paths.check_paths`: no output is an input,
lies inside an input directory, collides with another output or has the
wrong suffix, and each can be created), the inputs exist, and the small
inputs that must agree with the geometry (the ``--truth`` offsets) do. The
options that exclude or need each other are checked where they are parsed
(:mod:`eascal.cli.sources`, :mod:`eascal.cli.selection`,
:func:`eascal.cli.calibrate.window_config`), before these.

One function per command: :func:`check_calibrate` (then :func:`check_truth`
once the geometry is read), :func:`check_reconstruct`, :func:`check_convert`,
:func:`check_report`, :func:`check_plan`, :func:`check_simulate`,
:func:`check_history`. :func:`check_option_parents` refuses an option given
without the option it refines (``--reject-iterations`` without
``--reject-sigma``, …: :data:`OPTION_PARENTS`), which it would otherwise leave
silently unused; :func:`eascal.cli.selection.selection_from_args` (calibrate,
reconstruct) and :func:`check_simulate_options` call it first.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from eascal.cli.hisparc import geometry_input, hisparc_outputs
from eascal.cli.paths import (Input, Output, check_paths, existing_input, resolved,
                               writable_directory)
from eascal.errors import InputError
from eascal.runfolder import (OPTIONAL_RUN_FILES, RUN_FILES, TRUTH_EVENTS_FILE,
                              TRUTH_OFFSETS_FILE)

__all__ = ["check_calibrate", "check_truth", "truth_files", "check_reconstruct",
           "check_convert", "check_report", "check_plan", "check_simulate", "check_simulate_options",
           "check_run_folder", "check_history", "OptionParent", "OPTION_PARENTS",
           "check_option_parents"]

CSV, JSON, HTML, PARQUET = (".csv",), (".json",), (".html",), (".parquet",)


@dataclass(frozen=True)
class OptionParent:
    """An option that only refines another: without its parent it would do
    nothing, so it is refused rather than silently unused.

    Attributes
    ----------
    config : str
        The configuration class that declares the option,
        ``"module:Class"`` (its default, and the flag, come from there).
    field : str
        The field of the option.
    parent : str
        The parent option as the message names it (``--reject-sigma``).
    present : callable
        ``present(args)``: whether the parent is given.
    unused : str
        What the option's value would be left to (the message's reason).
    applies : callable
        ``applies(args)``: whether the rule holds for this command's options.
    """

    config: str
    field: str
    parent: str
    present: object
    unused: str
    applies: object = lambda args: True


_SELECTION = "eascal.reco.selection:EventSelection"
_CALIBRATION = "eascal.calib.config:CalibrationConfig"
_REALISM = "eascal.sim.simulation:ShowerRealism"

#: The options that refine another one: the rows :func:`check_option_parents`
#: checks. (calibrate's ``--events`` without ``--window`` is not one: it gives
#: the summary its time span and dates ``--hisparc-offsets-output``.)
OPTION_PARENTS = (
    OptionParent(_SELECTION, "reject_iterations", "--reject-sigma",
                 lambda a: a.reject_sigma is not None, "no hit is rejected"),
    OptionParent(_SELECTION, "ldf_age", "--core ldf", lambda a: a.core == "ldf",
                 "the core is the centroid, no LDF is fitted"),
    OptionParent(_SELECTION, "ldf_moliere_radius_m", "--core ldf", lambda a: a.core == "ldf",
                 "the core is the centroid, no LDF is fitted"),
    OptionParent(_SELECTION, "front_profile_mode", "--front-profile learn",
                 lambda a: getattr(a, "front_profile", None) == "learn",
                 "no profile is learned"),
    OptionParent(_SELECTION, "front_profile_weights", "--front-profile learn",
                 lambda a: getattr(a, "front_profile", None) == "learn",
                 "no profile is learned"),
    OptionParent(_CALIBRATION, "premodulation_shape", "--premodulation auto",
                 lambda a: a.premodulation == "auto", "no pre-modulation is inferred"),
    OptionParent(_CALIBRATION, "max_premodulation_steps", "--premodulation auto",
                 lambda a: a.premodulation == "auto", "no pre-modulation is inferred"),
    OptionParent("eascal.calib.windows:WindowConfig", "jump_sigma", "--window",
                 lambda a: a.window is not None, "there are no windows to compare",
                 applies=lambda a: hasattr(a, "window")),
    # calibrate: the columnar cache serves the passes that stream the hits.
    *(OptionParent("eascal.io.hits_cache:HitsCacheOptions", name,
                   "--out-of-core, --workers or --scheduler",
                   lambda a: (a.out_of_core or a.chunk_hits is not None
                              or a.workers is not None or a.scheduler is not None),
                   "the hits are read once, into memory, and no cache is used",
                   applies=lambda a: hasattr(a, "out_of_core"))
      for name in ("cache_dir", "no_cache")),
    # simulate: the realism's options (given only when given, argparse SUPPRESS).
    OptionParent(_REALISM, "front_slope_ns_per_m", "--front cone",
                 lambda a: getattr(a, "front", "cone") == "cone", "the front is no cone",
                 applies=lambda a: hasattr(a, "realistic")),
    OptionParent(_REALISM, "front_curvature_ns_per_m2", "--front parabola",
                 lambda a: getattr(a, "front", "cone") == "parabola",
                 "the front is no parabola", applies=lambda a: hasattr(a, "realistic")),
    OptionParent(_REALISM, "noise_window_ns", "--noise-rate HZ > 0",
                 lambda a: getattr(a, "noise_rate", 0.0) > 0, "there is no noise",
                 applies=lambda a: hasattr(a, "realistic")),
)


def check_option_parents(args) -> None:
    """Refuse an option of :data:`OPTION_PARENTS` given (a value other than
    its default) without its parent: one line naming both.

    Raises
    ------
    InputError
        The first such option (exit 2).

    Examples
    --------
    >>> import argparse
    >>> check_option_parents(argparse.Namespace(reject_sigma=None, reject_iterations=5))
    Traceback (most recent call last):
    eascal.errors.InputError: --reject-iterations needs --reject-sigma: without it no hit is rejected
    >>> check_option_parents(argparse.Namespace(reject_sigma=3.0, reject_iterations=5))
    """
    import importlib

    from eascal.options import declared_options

    for rule in OPTION_PARENTS:
        module, name = rule.config.split(":")
        config = getattr(importlib.import_module(module), name)
        opt = declared_options(config)[rule.field]
        if not hasattr(args, opt.dest) or not rule.applies(args):
            continue
        default = next(f.default for f in dataclasses.fields(config) if f.name == rule.field)
        if getattr(args, opt.dest) != default and not rule.present(args):
            raise InputError(f"{opt.flag} needs {rule.parent}: without it {rule.unused}")


def _front_profile(args) -> Input:
    """The ``--front-profile P.csv`` input; no path for ``learn`` or none."""
    profile = getattr(args, "front_profile", None)
    return Input("--front-profile", None if profile in (None, "learn") else Path(profile))


def truth_files(directory) -> tuple[Path, Path]:
    """The true offsets and the true events of a ``--truth`` directory.

    >>> [p.name for p in truth_files("run1")]
    ['truth_offsets.csv', 'truth_events.parquet']
    """
    directory = Path(directory)
    return directory / TRUTH_OFFSETS_FILE, directory / TRUTH_EVENTS_FILE


def _inputs_exist(items) -> None:
    """Each (Input, kind) with a path exists as its kind."""
    for item, kind in items:
        if item.path is not None:
            existing_input(item, kind)


def check_calibrate(args) -> None:
    """The paths of ``eascal calibrate``; the inputs exist.

    The ``--truth`` directory gives two inputs, its files: eascal reads
    nothing else there, so outputs may lie beside them (a run folder holds
    the calibration of its run); a directory of hits gives all of its files.

    Raises
    ------
    InputError
        The first fault (exit 2).

    Examples
    --------
    >>> import argparse
    >>> args = argparse.Namespace(hits=Path("s/hits.parquet"), geometry=Path("s/g.csv"),
    ...                           events=None, truth=None, front_profile=None,
    ...                           output=Path("s/hits.parquet"), summary=None, report=None,
    ...                           windows_output=None, front_profile_output=None)
    >>> check_calibrate(args)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: s/hits.parquet: --output and HITS name the same file (an input is never written)
    """
    truth_inputs = ([] if args.truth is None else
                    [Input("--truth", f) for f in truth_files(args.truth)])
    inputs = [Input("HITS", args.hits), geometry_input(args),
              Input("--events", args.events), _front_profile(args), *truth_inputs]
    check_paths(inputs, [
        Output("--output", args.output, "the offsets CSV", CSV),
        Output("--summary", args.summary, "the summary JSON", JSON),
        Output("--report", args.report, "the HTML report", HTML),
        Output("--windows-output", args.windows_output, "the windows CSV", CSV),
        Output("--front-profile-output", args.front_profile_output, "the front profile CSV",
               CSV), *hisparc_outputs(args)])
    if args.truth is not None:
        existing_input(Input("--truth", args.truth), "directory")
    figures = getattr(args, "figures", None)
    if figures is not None and args.report is None:
        raise InputError("--figures needs --report: without it no page is drawn")
    check_figures(figures, args.report, "--report")
    _inputs_exist([(inputs[0], "any"), *((i, "file") for i in inputs[1:])])


def check_truth(directory, geometry) -> None:
    """The ``--truth`` offsets cover the geometry's detectors: a truth of
    another array, or with detectors missing, gives no meaningful RMS.

    Raises
    ------
    InputError
        For a detector of the truth not in the geometry, or one of the
        geometry without a true offset.

    Examples
    --------
    >>> import tempfile
    >>> from eascal import ArrayGeometry, io
    >>> geometry = ArrayGeometry.square_grid(2, side=10.0)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     io.write_offsets(Path(d) / "truth_offsets.csv", [0, 1, 2], [0.5, -0.5, 0.1],
    ...                      [0.0] * 3, [10] * 3, ["ok"] * 3)
    ...     check_truth(d, geometry)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: .../truth_offsets.csv: no true offset of detector 3 of the geometry (--truth of another array?)
    """
    import numpy as np

    from eascal import io

    if directory is None:
        return
    offsets_file, _ = truth_files(directory)
    true = io.read_offsets(offsets_file, geometry)
    missing = np.flatnonzero(~np.isfinite(true))
    if missing.size:
        raise InputError(f"no true offset of detector {geometry.detector_id[missing[0]]} of "
                         "the geometry (--truth of another array?)", file=offsets_file)


def check_reconstruct(args) -> None:
    """The paths of ``eascal reconstruct``; the inputs exist.

    >>> import argparse
    >>> check_reconstruct(argparse.Namespace(
    ...     hits=Path("h.parquet"), geometry=Path("g.csv"), offsets=Path("o.csv"),
    ...     front_profile=None, output=Path("o.csv"), front_profile_output=None))
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: o.csv: --output and --offsets name the same file (an input is never written)
    """
    inputs = [Input("HITS", args.hits), geometry_input(args),
              Input("--offsets", args.offsets), _front_profile(args),
              Input("--events", getattr(args, "events", None))]
    check_paths(inputs, [
        Output("--output", args.output, "the events Parquet file", PARQUET),
        Output("--front-profile-output", args.front_profile_output, "the front profile CSV",
               CSV), *hisparc_outputs(args)])
    _inputs_exist([(inputs[0], "any"), *((i, "file") for i in inputs[1:])])


def check_convert(args) -> None:
    """The paths of ``eascal convert``: DST's suffix chooses its format,
    one of the hits formats.

    >>> import argparse
    >>> check_convert(argparse.Namespace(src=Path("h.csv"), dst=Path("h.txt"),
    ...                                  geometry=Path("g.csv")))
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: h.txt: DST writes hits in the format of its suffix: its name must end in .parquet, .csv or .root
    """
    from eascal.io.formats import DEFAULT_FORMAT, hits_formats

    names = sorted((name for name, fmt in hits_formats().items() if fmt.writable),
                   key=lambda name: (name != DEFAULT_FORMAT, name))
    suffixes = tuple(s for name in names for s in hits_formats()[name].suffixes)
    inputs = [Input("SRC", args.src), geometry_input(args)]
    check_paths(inputs, [Output("DST", args.dst, "hits in the format of its suffix",
                                suffixes), *hisparc_outputs(args)])
    _inputs_exist([(inputs[0], "any"), (inputs[1], "file")])


def check_report(args) -> None:
    """The paths of ``eascal report``: the summary exists, the HTML is not it,
    and ``--figures`` (when given) is a folder that exists or can be made.

    >>> import argparse, tempfile
    >>> check_report(argparse.Namespace(summary=Path("s.json"), output=Path("s.json"), figures=None))
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: s.json: --output and SUMMARY.json name the same file (an input is never written)
    >>> with tempfile.NamedTemporaryFile(suffix=".json") as f:
    ...     check_report(argparse.Namespace(summary=Path(f.name), output=Path("r.html"),
    ...                                     figures=Path(f.name)))
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: ...json: --figures names a file: it must be a folder (made if missing) for the PNG and PDF of each figure
    """
    summary = Input("SUMMARY.json", args.summary)
    check_paths([summary], [Output("--output", args.output, "the HTML report", HTML)])
    existing_input(summary)
    check_figures(getattr(args, "figures", None), args.output, "--output")


def check_figures(figures, page, page_option: str) -> None:
    """``--figures`` (None: not asked for) is a folder that exists or can be
    made, and not the page's own path (``page``, given by ``page_option``).

    >>> check_figures(Path("r.html"), Path("r.html"), "--report")
    Traceback (most recent call last):
    eascal.errors.InputError: r.html: --figures and --report name the same path
    """
    if figures is None:
        return
    # Only NAME.png and NAME.pdf are written there: a folder that holds
    # the summary or other files is fine.
    if figures.exists() and not figures.is_dir():
        raise InputError("--figures names a file: it must be a folder (made if missing) for "
                         "the PNG and PDF of each figure", file=figures)
    if resolved(figures) == resolved(page):
        raise InputError(f"--figures and {page_option} name the same path", file=figures)
    writable_directory(figures)


def check_plan(args) -> None:
    """The options and paths of ``eascal plan``, before any work (the quick
    simulation can take a minute).

    Raises
    ------
    InputError
        The first fault (exit 2).

    Examples
    --------
    >>> import argparse
    >>> from eascal.cli.plan import add_parser
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> check_plan(p.parse_args(["--grid", "3x3:20", "--target", "1", "--json", "plan.txt"]))
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: plan.txt: --json writes the plan JSON: its name must end in .json
    >>> check_plan(p.parse_args(["--array", "hawc", "--target", "1", "--quick-events", "0"]))
    Traceback (most recent call last):
    eascal.errors.InputError: --quick-events must be a whole number >= 1, not 0
    """
    import math

    if args.premodulation not in ("none", "auto"):
        raise InputError(f"--premodulation must be none or auto, not '{args.premodulation}'")
    check_option_parents(args)
    checks = [
        (math.isfinite(args.target) and args.target > 0, f"--target must be > 0 ns, not {args.target}"),
        (math.isfinite(args.zenith_index) and args.zenith_index > -1,
         f"--zenith-index must be > -1, not {args.zenith_index}"),
        (math.isfinite(args.theta_max) and 0 < args.theta_max <= 90,
         f"--theta-max must be in (0, 90] degrees, not {args.theta_max}"),
        (math.isfinite(args.jitter) and args.jitter >= 0, f"--jitter must be >= 0 ns, not {args.jitter}"),
        (math.isfinite(args.hit_probability) and 0 < args.hit_probability <= 1,
         f"--hit-probability must be in (0, 1], not {args.hit_probability}"),
        (args.quick_events is None or args.quick_events >= 1,
         f"--quick-events must be a whole number >= 1, not {args.quick_events}"),
    ]
    for ok, message in checks:
        if not ok:
            raise InputError(message)
    geometry = Input("--geometry", None if args.geometry is None else Path(args.geometry))
    check_paths([geometry], [Output("--json", None if args.json is None else Path(args.json),
                                    "the plan JSON", JSON)])
    _inputs_exist([(geometry, "file")])


def check_simulate(args) -> None:
    """The paths of ``eascal simulate``: the output folder holds no input,
    can be written, and is new, empty, or (with ``--overwrite``) a run.

    >>> import argparse, tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (Path(d) / "geometry.csv").write_text("detector_id,x,y\\n")
    ...     check_simulate(argparse.Namespace(output=Path(d), geometry=Path(d) / "geometry.csv",
    ...                                       corsika=None, overwrite=True))
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: .../geometry.csv: the input --geometry lies inside the output directory of --output (...)
    """
    inputs = [Input("--geometry", args.geometry),
              *(Input("--corsika", Path(f)) for f in (getattr(args, "corsika", None) or ()))]
    check_paths(inputs, [Output("--output", args.output, directory=True)])
    _inputs_exist((i, "file") for i in inputs)
    check_run_folder(args.output, args.overwrite)


def check_simulate_options(args) -> None:
    """The options of ``eascal simulate`` that exclude each other: ``--array``
    and ``--grid``/``--geometry``, ``--rate`` and ``--duration``.

    >>> import argparse
    >>> check_simulate_options(argparse.Namespace(array="km2a", grid="5x5:40", geometry=None,
    ...                                           duration=None))
    Traceback (most recent call last):
    eascal.errors.InputError: --array and --grid exclude each other: the preset is the array
    """
    if getattr(args, "array", None) is not None:
        for flag, value in (("--grid", args.grid), ("--geometry", args.geometry)):
            if value is not None:
                raise InputError(f"--array and {flag} exclude each other: the preset is the "
                                 "array")
    if getattr(args, "duration", None) is not None and hasattr(args, "rate"):
        raise InputError("--rate and --duration exclude each other: the duration sets the "
                         "rate to --events/S")
    check_option_parents(args)


def check_history(args) -> None:
    """The paths of ``eascal history``: every RUN exists as a file, no
    output is a RUN or another output, the suffixes fit.

    Raises
    ------
    InputError
        The first fault (exit 2).

    Examples
    --------
    >>> import argparse
    >>> args = argparse.Namespace(runs=[Path("a.json"), Path("b.json")], output=Path("a.json"),
    ...                           jumps=None, report=None)
    >>> check_history(args)
    Traceback (most recent call last):
    eascal.errors.InputError: a.json: --output and RUN name the same file (an input is never written)
    """
    inputs = [Input("RUN", path) for path in args.runs]
    check_paths(inputs, [Output("--output", args.output, "the history CSV", CSV),
                         Output("--jumps", args.jumps, "the jumps CSV", CSV),
                         Output("--report", args.report, "the history page", HTML)])
    _inputs_exist((i, "file") for i in inputs)


def check_run_folder(directory: Path, overwrite: bool) -> None:
    """Refuse to simulate into a folder that holds anything, unless
    ``overwrite`` and it holds only the files of a run (:data:`RUN_FILES`),
    which are then all replaced: no file of the old run is left beside the
    new ones, and no file eascal did not write there is ever deleted.

    Raises
    ------
    InputError
        For a folder that is not empty (without ``overwrite``), or that
        holds anything but the files of a run (with it).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     for name in RUN_FILES:
    ...         _ = (Path(d) / name).write_bytes(b"")
    ...     check_run_folder(Path(d), overwrite=True)
    ...     check_run_folder(Path(d), overwrite=False)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: ...: the output folder is not empty (4 entries): give --overwrite to replace the run in it, or another folder
    """
    directory = Path(directory)
    if not directory.exists():
        return
    if not directory.is_dir():
        raise InputError("exists and is not a directory", file=directory)
    entries = sorted(directory.iterdir(), key=lambda p: p.name)
    if not entries:
        return
    if not overwrite:
        raise InputError(f"the output folder is not empty ({len(entries)} entries): give "
                         "--overwrite to replace the run in it, or another folder",
                         file=directory)
    foreign = [p.name for p in entries
               if p.name not in RUN_FILES + OPTIONAL_RUN_FILES or not p.is_file()]
    if foreign:
        more, them = (f" and {len(foreign) - 1} more", "them") if len(foreign) > 1 else ("", "it")
        raise InputError(f"--overwrite replaces only the files of a run ({', '.join(RUN_FILES)}), "
                         f"and the folder also holds '{foreign[0]}'{more}: eascal deletes no "
                         f"file it did not write; move {them} away or give another folder",
                         file=directory)
