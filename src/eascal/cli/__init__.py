"""The ``eascal`` command.

Subcommands: ``simulate``, ``convert``, ``reconstruct``, ``calibrate``, ``plan``,
``report``, ``paper``, ``demo``. Exit codes
(CONVENTIONS §5): 0 success; 2 bad input or usage, with one line on stderr
that names the file, column or row, and no output left behind; 1 anything
else.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
import warnings
from pathlib import Path

from eascal import __version__
from eascal.errors import InputError
from eascal.cli.types import non_negative_float, positive_int

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit code 2)."""

    def error(self, message):
        raise InputError(f"{message} (see '{self.prog} --help')")


# ----------------------------------------------------------------- parsing
def _harmonic(text):
    """``n:g:phi`` → (order, amplitude, phase in rad)."""
    try:
        n, g, phi = text.split(":")
        return int(n), float(g), float(phi)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"'{text}' is not n:g:phi (order, amplitude, phase in rad), e.g. 1:0.05:0.3") from None


def _premodulation(text):
    if text in ("none", "auto"):
        return text
    try:
        big_l, big_m = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not none, auto or L,M") from None
    return (big_l, big_m)


def _zenith_range(text):
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not MIN:MAX in degrees, e.g. 0:60") from None
    return lo, hi


def _add_selection_arguments(p) -> None:
    """Options of the robust fit and the event cuts (reconstruction.EventSelection)."""
    g = p.add_argument_group("robust fit and event selection")
    g.add_argument("--reject-sigma", type=float, metavar="K",
                   help="reject, iteratively, hits with |residual| > K × the event's residual "
                   "RMS, and refit (default: keep all hits)")
    g.add_argument("--reject-iterations", type=positive_int, default=3, metavar="N",
                   help="rejection rounds per event (default 3)")
    g.add_argument("--min-event-hits", type=positive_int, default=3, metavar="N",
                   help="cut events with fewer hits left (default 3)")
    g.add_argument("--max-chi2-ndf", type=float, metavar="X",
                   help="cut events with χ²/ndf above X, χ² in units of --time-resolution")
    g.add_argument("--time-resolution", type=float, default=1.0, metavar="NS",
                   help="σ_t of the χ² cut, ns (default 1)")
    g.add_argument("--zenith-range", type=_zenith_range, default=(0.0, 90.0), metavar="MIN:MAX",
                   help="keep events with a fitted zenith in this range, degrees (default 0:90)")
    g.add_argument("--front-slope", type=non_negative_float, metavar="NS/M",
                   help="fit a conical front with this delay per metre from the shower axis "
                   "(default: plane); the core is set by --core")
    g.add_argument("--core", choices=("centroid", "ldf"), default="centroid",
                   help="core of the conical front: the charge-weighted centroid of the fitted "
                   "hits (unit weights without a charge column), or ldf: the NKG "
                   "lateral-distribution likelihood fit of the charges as particle counts, "
                   "detectors not hit counting 0 (needs --front-slope and a charge column; "
                   "default centroid)")
    g.add_argument("--fit-front-slope", action="store_true",
                   help="fit the cone's slope per event as a 4th parameter, --front-slope "
                   "its starting value; events with fewer than 5 hits get the status "
                   "too_few_hits")
    g.add_argument("--ldf-age", type=float, default=1.2, metavar="S",
                   help="shower age of the --core ldf fit, 0 < S <= 2 (default 1.2)")
    g.add_argument("--ldf-moliere-radius", type=float, default=120.0, metavar="M",
                   help="Molière radius of the --core ldf fit, m (default 120)")
    g.add_argument("--front-thickness", type=_thickness, default=None, metavar="TAU0[:R[:B]]",
                   help="correct each time by the mean delay of the first of its k particles "
                   "(k = the charge), TAU0 (1 + rho/R)^B / k ns, rho the distance from the axis "
                   "(R default 30 m, B default 1; needs --front-slope and a charge column)")


def _thickness(text):
    """TAU0[:R[:B]] of --front-thickness."""
    parts = text.split(":")
    try:
        values = [float(v) for v in parts]
    except ValueError:
        values = []
    if not 1 <= len(values) <= 3 or len(values) != len(parts):
        raise argparse.ArgumentTypeError(f"'{text}' is not TAU0[:R[:B]]")
    return tuple(values) + (30.0, 1.0)[len(values) - 1:]


def _add_root_input_arguments(p) -> None:
    from eascal.cli.convert import add_root_input_arguments

    add_root_input_arguments(p)


def _add_source_arguments(p) -> None:
    """Where the passes of ``calibrate`` read the hits (eascal.sources)."""
    g = p.add_argument_group("data larger than memory (default: read all hits into memory)")
    g.add_argument("--out-of-core", action="store_true",
                   help="read the hits again on every pass, in chunks of whole events: memory "
                   "bounded by the chunk, not the data (--window, --events need the hits in "
                   "memory)")
    g.add_argument("--chunk-hits", type=positive_int, metavar="N",
                   help="hits per chunk of --out-of-core, --workers, --scheduler (default "
                   "4000000: ~0.35 GB); alone, it implies --out-of-core")
    where = g.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, metavar="N",
                       help="run the passes on a local Dask cluster of N processes (loopback; "
                       "needs eascal[dask]); one task per partition, kept in the workers' memory")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the passes on the Dask cluster at ADDRESS (e.g. "
                       "tcp://host:8786); its workers must read HITS at the same path (give "
                       "an absolute one) and have eascal installed")
    g.add_argument("--partition-hits", type=positive_int, metavar="N",
                   help="with --workers/--scheduler: cut the Parquet files into partitions of "
                   "about N hits, whole events (default: one partition per file of a "
                   "directory; a single file in two partitions per worker)")
    g.add_argument("--no-persist", action="store_true",
                   help="with --workers/--scheduler: read the partitions again on every pass "
                   "instead of keeping them in the workers' memory")


def _streamed(args) -> str | None:
    """'dask', 'out_of_core' or None (in memory) from the source options."""
    if args.workers is not None or args.scheduler is not None:
        return "dask"
    if args.out_of_core or args.chunk_hits is not None:
        if args.partition_hits is not None or args.no_persist:
            raise InputError("--partition-hits and --no-persist need --workers or --scheduler")
        return "out_of_core"
    if args.partition_hits is not None or args.no_persist:
        raise InputError("--partition-hits and --no-persist need --workers or --scheduler")
    return None


@contextlib.contextmanager
def _open_source(args, geometry, kind):
    """The pass source of the source options (closes a cluster it starts)."""
    from eascal.cli.convert import input_layout
    from eascal.sources import DEFAULT_CHUNK_HITS, ParquetSource

    chunk = args.chunk_hits or DEFAULT_CHUNK_HITS
    use_charge = args.weights == "charge" or bool(args.front_slope)
    layout = input_layout(args.hits, args)
    if kind == "out_of_core":
        source = ParquetSource(args.hits, geometry, chunk_hits=chunk, use_charge=use_charge,
                               layout=layout)
        source.description = {"kind": "out_of_core", "chunk_hits": chunk}
        _check_source_charge(args, source)
        yield source
        return
    from eascal.sources.distributed import DaskSource, connect_client, local_client

    with contextlib.ExitStack() as stack:
        if args.workers is not None:
            client = local_client(args.workers)
            stack.callback(client.cluster.close)
            where = f"LocalCluster of {args.workers} workers"
        else:
            client = connect_client(args.scheduler)
            where = args.scheduler
        stack.callback(client.close)
        source = DaskSource(args.hits, geometry, client=client, chunk_hits=chunk,
                            partition_hits=args.partition_hits, use_charge=use_charge,
                            persist=not args.no_persist, layout=layout)
        stack.callback(source.release)
        source.description = {"kind": "dask", "cluster": where, "chunk_hits": chunk,
                              "partitions": len(source.partitions),
                              "persist": source.persist}
        _check_source_charge(args, source)
        yield source


def _check_source_charge(args, source) -> None:
    """The messages of _read_hits for a source that has no charge column."""
    if args.weights == "charge" and not source.has_charge:
        raise InputError("--weights charge needs a 'charge' column", file=args.hits)
    for flag in _charge_flags(args):
        if not source.has_charge:
            raise InputError(f"{flag} needs a 'charge' column (the particle counts)",
                             file=args.hits)


def _charge_flags(args) -> list:
    """The front options given that read the charges as particle counts."""
    if not args.front_slope:
        return []
    return [flag for flag, given in (("--core ldf", getattr(args, "core", "centroid") == "ldf"),
                                     ("--front-thickness", getattr(args, "front_thickness", None)))
            if given]


def _read_hits(args, geometry):
    """The hits of HITS (Parquet, ROOT or CSV) with the input options."""
    import numpy as np

    from eascal import io
    from eascal.cli.convert import input_layout

    # The charges weight the fit (--weights charge), the centroid core of a
    # cone and the LDF core.
    use_charge = args.weights == "charge" or bool(args.front_slope)
    hits = io.read_hits(args.hits, geometry, use_charge=use_charge,
                        layout=input_layout(args.hits, args))
    for flag in _charge_flags(args):
        if hits.charge is None:
            raise InputError(f"{flag} needs a 'charge' column (the particle counts)",
                             file=args.hits)
        bad = np.flatnonzero(~(hits.charge >= 0))
        if bad.size:
            raise InputError(f"charge {hits.charge[bad[0]]} is not a particle count ({flag} "
                             "needs charges >= 0)", file=args.hits, column="charge",
                             row=int(bad[0]))
    if args.weights == "charge":
        if hits.charge is None:
            raise InputError("--weights charge needs a 'charge' column", file=args.hits)
        bad = np.flatnonzero(~(hits.charge > 0))
        if bad.size:
            raise InputError(f"charge {hits.charge[bad[0]]} cannot weight a fit (--weights "
                             "charge needs charges > 0)", file=args.hits, column="charge",
                             row=int(bad[0]))
    return hits


def _selection(args):
    from eascal.reco.reconstruction import EventSelection

    if not args.front_slope:
        for flag, given in (("--core ldf", args.core == "ldf"),
                            ("--fit-front-slope", args.fit_front_slope),
                            ("--front-thickness", args.front_thickness)):
            if given:
                raise InputError(f"{flag} needs a conical front: give --front-slope NS/M > 0")
    return EventSelection(reject_sigma=args.reject_sigma, reject_iterations=args.reject_iterations,
                          min_hits=args.min_event_hits, max_chi2_ndf=args.max_chi2_ndf,
                          time_resolution_ns=args.time_resolution,
                          zenith_min_deg=args.zenith_range[0], zenith_max_deg=args.zenith_range[1],
                          front_slope_ns_per_m=args.front_slope, core=args.core,
                          fit_front_slope=args.fit_front_slope, ldf_age=args.ldf_age,
                          ldf_moliere_radius_m=args.ldf_moliere_radius,
                          **_thickness_fields(args.front_thickness))


def _thickness_fields(values) -> dict:
    if values is None:
        return {}
    tau0, radius, index = values
    return {"front_thickness_ns": tau0, "front_thickness_radius_m": radius,
            "front_thickness_index": index}


def _health_sigma(text):
    if text == "off":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number or 'off'") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"'{text}' must be > 0")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="eascal", description="Off-line timing calibration of EAS arrays "
                     "with the Characteristic Plane method (He et al. 2007).")
    parser.add_argument("--version", action="version", version=f"eascal {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("simulate", help="simulate showers (the paper's fast geometrical simulation)",
                       description="Simulate plane-front showers on an array and write "
                       "DIR/hits.parquet, DIR/geometry.csv, DIR/truth_offsets.csv and "
                       "DIR/truth_events.parquet.")
    p.add_argument("--output", required=True, type=Path, metavar="DIR")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--grid", default="10x10:40", metavar="NXxNY:SIDE",
                       help="square grid of units on a SIDE × SIDE m² area (default 10x10:40)")
    where.add_argument("--geometry", type=Path, metavar="G.csv", help="geometry CSV")
    p.add_argument("--events", type=positive_int, default=1_000_000, metavar="N")
    p.add_argument("--offset-spread", type=non_negative_float, default=3.0, metavar="NS",
                   help="RMS of the drawn detector offsets, ns (default 3)")
    p.add_argument("--offset-distribution", choices=("gaussian", "uniform"), default="gaussian")
    p.add_argument("--jitter", type=non_negative_float, default=1.0, metavar="NS",
                   help="Gaussian time resolution per hit, ns (default 1)")
    p.add_argument("--hit-probability", type=float, default=1.0, metavar="P",
                   help="probability that a detector is hit in an event (default 1)")
    p.add_argument("--harmonic", type=_harmonic, action="append", default=[], metavar="n:g:phi",
                   help="pre-modulate the true azimuth by g cos(nφ + phi) (Eq. 8); repeatable")
    p.add_argument("--zenith-index", type=float, default=6.0, metavar="P",
                   help="zenith pdf ∝ cos^P θ sinθ (default 6)")
    p.add_argument("--theta-max", type=float, default=90.0, metavar="DEG")
    p.add_argument("--seed", type=int, default=1)
    g = p.add_argument_group("realistic showers (all off by default: a plane front hits "
                             "detectors with --hit-probability, as in the paper)")
    g.add_argument("--realistic", action="store_true",
                   help="cores spread over the array, NKG lateral density, curved and thick "
                   "front, trigger (simulation.ShowerRealism with its defaults, changed by "
                   "the options below)")
    g.add_argument("--front", choices=("plane", "cone", "parabola"),
                   help="front shape (default cone)")
    g.add_argument("--front-slope", type=non_negative_float, metavar="NS/M",
                   help="delay of the cone per metre from the axis (default 0.05)")
    g.add_argument("--noise-rate", type=non_negative_float, metavar="HZ",
                   help="random noise hits per detector and second (default 0)")
    g.add_argument("--core-margin", type=non_negative_float, metavar="M",
                   help="cores uniform over the array's bounding box grown by this (default 100)")
    g.add_argument("--size-min", type=float, metavar="NE",
                   help="smallest shower size of the N_e^-2.5 spectrum (default 1e4)")
    g.add_argument("--trigger-hits", type=int, metavar="N",
                   help="keep showers with at least N shower hits (default 5)")
    p.set_defaults(run=_simulate)

    p = sub.add_parser("reconstruct", help="fit the shower front (plane, or cone with --front-slope) of every event",
                       description="Reconstruct the arrival direction of every event.")
    p.add_argument("hits", type=Path, metavar="HITS",
                   help="hits: a Parquet file or directory, a .root file or a .csv file")
    p.add_argument("--geometry", required=True, type=Path, metavar="G.csv")
    p.add_argument("--offsets", type=Path, metavar="O.csv",
                   help="offsets CSV to subtract (detectors without an offset are left out)")
    p.add_argument("--weights", choices=("charge",), default=None)
    p.add_argument("--output", required=True, type=Path, metavar="EVENTS.parquet")
    _add_selection_arguments(p)
    _add_root_input_arguments(p)
    p.set_defaults(run=_reconstruct)

    p = sub.add_parser("calibrate", help="find the detector time offsets",
                       description="Calibrate the detector time offsets with the residual "
                       "and Characteristic Plane steps (CONVENTIONS §3).")
    p.add_argument("hits", type=Path, metavar="HITS",
                   help="hits: a Parquet file or directory, a .root file or a .csv file")
    p.add_argument("--geometry", required=True, type=Path, metavar="G.csv")
    p.add_argument("--output", required=True, type=Path, metavar="OFFSETS.csv")
    p.add_argument("--summary", type=Path, metavar="S.json", help="also write the summary JSON")
    p.add_argument("--premodulation", type=_premodulation, default="none", metavar="none|auto|L,M",
                   help="mean true direction cosines: zero (none), inferred from the first "
                   "harmonic (auto, Sec. 3.2) or given (default none)")
    p.add_argument("--premodulation-shape", choices=("flat", "sincos"), default="flat",
                   help="zenith dependence of the true first harmonic that --premodulation auto "
                   "assumes: flat (the paper's Sec. 3.2) or sinθ cosθ (geomagnetic; "
                   "docs/geomagnetic.md) (default flat)")
    p.add_argument("--solver", choices=("iterate", "cg", "direct"), default="iterate",
                   help="offset update of a pass: the paper's residual step (iterate), or the "
                   "global least-squares solution by conjugate gradients (cg: one data pass per "
                   "iteration) or dense Cholesky (direct: a few thousand detectors; also gives "
                   "the offsets' covariance) (default iterate)")
    p.add_argument("--tolerance", type=float, default=1e-3, metavar="NS",
                   help="stop when no offset changes by more than this (default 1e-3)")
    p.add_argument("--max-passes", type=positive_int, default=50, metavar="N")
    p.add_argument("--min-hits", type=positive_int, default=100, metavar="N",
                   help="detectors with fewer hits get no offset (default 100)")
    p.add_argument("--min-events", type=positive_int, default=100, metavar="N",
                   help="fail (exit 2) when fewer events pass the fit and the cuts (default 100)")
    p.add_argument("--reference-detector", type=int, metavar="ID",
                   help="fix this detector's offset to 0 (default: mean offset 0)")
    p.add_argument("--weights", choices=("charge",), default=None)
    p.add_argument("--report", type=Path, metavar="R.html",
                   help="also write the calibration report (one self-contained HTML file)")
    p.add_argument("--truth", type=Path, metavar="DIR",
                   help="simulation truth (truth_offsets.csv, truth_events.parquet of "
                   "'eascal simulate') to compare with, in the summary and the report")
    g = p.add_argument_group("time windows and drift")
    g.add_argument("--events", type=Path, metavar="EVENTS.parquet",
                   help="events file with the int64 timestamp_ns of each event_id")
    g.add_argument("--window", metavar="1h|1d|30min|run",
                   help="also calibrate per time window (UTC-aligned) or per run between "
                   "--split-at points; needs --events")
    g.add_argument("--split-at", default="", metavar="T[,T…]",
                   help="hardware changes (ns since the epoch or ISO 8601 UTC): no window "
                   "straddles one")
    g.add_argument("--jump-sigma", type=float, default=5.0, metavar="N",
                   help="report offset changes between windows above N σ (default 5)")
    g.add_argument("--windows-output", type=Path, metavar="W.csv",
                   help="offsets against time, one row per window and detector")
    p.add_argument("--health-sigma", type=_health_sigma, default=5.0, metavar="S|off",
                   help="exclude detectors whose hit count or residual RMS is more than S robust "
                   "σ above the array's median (and 3× / 1.5× the median); 'off' keeps all "
                   "(default 5)")
    _add_source_arguments(p)
    _add_selection_arguments(p)
    _add_root_input_arguments(p)
    p.set_defaults(run=_calibrate)

    from eascal.cli import convert
    from eascal.physics import floor

    p = sub.add_parser("convert", help=convert.HELP, description=convert.DESCRIPTION)
    convert.add_arguments(p)
    p.set_defaults(run=convert.run)

    p = sub.add_parser("plan", help="events needed to reach a target precision",
                       description="Predict the statistical floor of a calibration (CONVENTIONS "
                       "§4) and the number of showers needed to reach a target RMS precision.")
    floor.add_arguments(p)
    p.set_defaults(run=floor.run)

    p = sub.add_parser("report", help="the calibration report of a summary JSON, as HTML",
                       description="Write one self-contained HTML report (figures embedded) "
                       "of the summary that 'eascal calibrate --summary' wrote.")
    p.add_argument("summary", type=Path, metavar="SUMMARY.json")
    p.add_argument("--output", type=Path, default=Path("report.html"), metavar="R.html",
                   help="the HTML file to write (default report.html)")
    p.set_defaults(run=_report)

    p = sub.add_parser("paper", help="reproduce every figure and number of the paper",
                       description="Regenerate Fig. 1-5 of He et al. (2007) as PNG and PDF and "
                       "write numbers.md / numbers.json: each number of the paper beside the "
                       "reproduced one, its statistical tolerance, and agree or disagree.")
    p.add_argument("--output", required=True, type=Path, metavar="DIR")
    p.add_argument("--events", type=positive_int, default=1_000_000, metavar="N")
    p.add_argument("--seed", type=int, default=1)
    p.set_defaults(run=_paper)

    p = sub.add_parser("demo", help="the paper's Sec. 3.1 and 3.2 scenarios, simulated and calibrated",
                       description="Simulate the paper's scenarios (10 × 10 units on 40 × 40 m², "
                       "uniform and pre-modulated azimuth), calibrate them and print a table.")
    p.add_argument("--events", type=positive_int, default=1_000_000, metavar="N")
    p.add_argument("--seed", type=int, default=1)
    p.set_defaults(run=_demo)
    return parser


# ---------------------------------------------------------------- commands
def _simulate(args) -> None:
    from eascal import io
    from eascal.geometry import ArrayGeometry
    from eascal.sim.simulation import SimulationConfig, simulate

    geometry = (io.read_geometry(args.geometry) if args.geometry is not None
                else ArrayGeometry.from_grid_spec(args.grid))
    config = SimulationConfig(n_events=args.events, zenith_index=args.zenith_index,
                              realism=_realism(args),
                              theta_max_deg=args.theta_max, harmonics=tuple(args.harmonic),
                              offset_spread_ns=args.offset_spread,
                              offset_distribution=args.offset_distribution,
                              jitter_ns=args.jitter, hit_probability=args.hit_probability,
                              seed=args.seed)
    out = args.output
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a directory", file=out)
    t = time.perf_counter()
    sim = simulate(geometry, config)
    names = ("hits.parquet", "geometry.csv", "truth_offsets.csv", "truth_events.parquet")
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create the directory: {err.strerror}", file=out) from None
    try:
        with io.atomic_outputs([out / n for n in names]) as (hits_p, geo_p, off_p, ev_p):
            io.write_hits(sim.hits, geometry, hits_p)
            io.write_geometry(geometry, geo_p)
            n = geometry.n_detectors
            io.write_offsets(off_p, geometry.detector_id, sim.true_offsets_ns,
                             [0.0] * n, sim.hits.detector_hit_counts(n), ["ok"] * n)
            io.write_events(ev_p, sim.truth_events())
    except BaseException:
        if created:
            _remove_empty_dir(out)
        raise
    print(f"simulated {sim.hits.n_events} events, {sim.hits.n_hits} hits on "
          f"{geometry.n_detectors} detectors in {time.perf_counter() - t:.1f} s → {out}/")


def _realism(args):
    """The ShowerRealism of the simulate options, or None."""
    from eascal.sim.simulation import ShowerRealism

    given = {"front": args.front, "front_slope_ns_per_m": args.front_slope,
             "noise_rate_hz": args.noise_rate, "core_margin_m": args.core_margin,
             "size_min": args.size_min, "min_hits": args.trigger_hits}
    given = {k: v for k, v in given.items() if v is not None}
    if not args.realistic:
        if given:
            raise InputError("the realistic-shower options need --realistic")
        return None
    return ShowerRealism(**given)


def _remove_empty_dir(path: Path) -> None:
    try:
        path.rmdir()
    except OSError:
        pass


def _reconstruct(args) -> None:
    import numpy as np

    from eascal import io
    from eascal.reco.reconstruction import STATUS_NAMES, reconstruct

    selection = _selection(args)
    geometry = io.read_geometry(args.geometry)
    offsets = None if args.offsets is None else io.read_offsets(args.offsets, geometry)
    hits = _read_hits(args, geometry)
    fits = reconstruct(hits, geometry, offsets, weights=args.weights, selection=selection)
    columns = {"event_id": hits.event_id, "theta": fits.theta, "phi": fits.phi, "l": fits.l,
               "m": fits.m, "n": fits.n, "t0_ns": fits.t0_ns, "chi2": fits.chi2,
               "n_hits": fits.n_hits, "n_rejected": fits.n_rejected,
               "status": np.asarray(STATUS_NAMES)[fits.status]}
    for name in ("front_slope_ns_per_m", "core_x", "core_y", "core_size"):
        if getattr(fits, name) is not None:
            columns[name] = getattr(fits, name)
    io.write_events(args.output, columns)
    counts = ", ".join(f"{v} {k}" for k, v in fits.status_counts().items() if v)
    print(f"reconstructed {hits.n_events} events ({counts}) → {args.output}")


def _calibrate(args) -> None:
    from eascal import io
    from eascal.calib import CalibrationConfig

    config = CalibrationConfig(premodulation=args.premodulation,
                               premodulation_shape=args.premodulation_shape,
                               solver=args.solver,
                               tolerance_ns=args.tolerance,
                               max_passes=args.max_passes, min_hits=args.min_hits,
                               reference_detector=args.reference_detector, weights=args.weights,
                               selection=_selection(args), health_sigma=args.health_sigma,
                               min_events=args.min_events)
    windows = _window_config(args)
    _distinct_outputs(args, ("output", "summary", "report", "windows_output"))
    streamed = _streamed(args)
    if streamed is not None:
        if args.window is not None or args.events is not None:
            raise InputError("--window and --events need the hits in memory: leave out "
                             "--out-of-core, --chunk-hits, --workers and --scheduler")
        geometry = io.read_geometry(args.geometry)
        with _open_source(args, geometry, streamed) as source:
            _calibrate_from(args, config, geometry, source, None)
        return
    geometry = io.read_geometry(args.geometry)
    hits = _read_hits(args, geometry)
    if args.events is not None:
        from eascal.calib.windows import attach_timestamps

        events = io.read_events(args.events)
        if "timestamp_ns" not in events:
            raise InputError("missing column 'timestamp_ns'", file=args.events)
        hits = attach_timestamps(hits, events["event_id"], events["timestamp_ns"],
                                 file=args.events)
    _calibrate_from(args, config, geometry, hits, windows)


def _calibrate_from(args, config, geometry, hits, windows) -> None:
    """Calibrate ``hits`` (Hits, or a pass source) and write the outputs."""
    from eascal import io
    from eascal.calib import calibrate
    from eascal.hits import Hits

    in_memory = isinstance(hits, Hits)
    t = time.perf_counter()
    result = calibrate(hits, geometry, config, progress=None)
    windowed = None
    if windows is not None:
        from eascal.calib.windows import calibrate_windows

        windowed = calibrate_windows(hits, geometry, config, windows, progress=None,
                                     log=lambda line: print(line, file=sys.stderr))
    elapsed = time.perf_counter() - t
    summary = result.summary()
    summary["inputs"] = {"hits": str(args.hits), "geometry": str(args.geometry),
                         "events": None if args.events is None else str(args.events),
                         "n_events": hits.n_events, "n_hits": hits.n_hits,
                         "n_detectors": geometry.n_detectors,
                         "source": ({"kind": "memory"} if in_memory else hits.description)}
    if windowed is not None:
        summary["windows"] = windowed.summary()
    if args.truth is not None:
        summary["truth"] = _truth(args.truth, geometry, hits, result)
    summary["eascal_version"] = __version__
    summary["wall_time_s"] = elapsed
    paths = [args.output]
    if args.summary is not None:
        paths.append(args.summary)
    if args.report is not None:
        paths.append(args.report)
    if args.windows_output is not None:
        paths.append(args.windows_output)
    with io.atomic_outputs(paths) as temps:
        temps = dict(zip(paths, temps))
        io.write_offsets(temps[args.output], geometry.detector_id, result.offsets_ns,
                         result.sigma_ns, result.n_hits, result.status)
        if args.summary is not None:
            io.write_json(temps[args.summary], summary)
        if args.report is not None:
            from eascal.report import write_report

            write_report(summary, temps[args.report])
        if args.windows_output is not None:
            from eascal.calib.windows import write_window_table

            write_window_table(temps[args.windows_output], windowed, geometry)
    cp = result.characteristic_plane
    state = "converged" if result.converged else "NOT converged"
    print(f"calibrated {int(result.ok.sum())}/{geometry.n_detectors} detectors in "
          f"{result.passes} passes ({state}, {elapsed:.1f} s); CP θ0 = {cp['theta0_rad']:.3g} rad, "
          f"φ0 = {cp['phi0_rad']:.3f} rad; floor {result.floor_ns:.3g} ns → {args.output}")
    if windowed is not None:
        from eascal.calib.windows import format_time_ns

        print(f"{windowed.n_events.size} windows, {len(windowed.jumps)} jumps above "
              f"{windows.jump_sigma:g} σ")
        for j in windowed.jumps:
            print(f"  jump: detector {j['detector_id']} at window {j['window']} "
                  f"({format_time_ns(windowed.edges_ns[j['window']])}): "
                  f"{j['delta_ns']:+.3f} ± {j['sigma_ns']:.3f} ns ({j['significance']:.1f} σ)"
                  + (", at a split point" if j["at_split"] else ""))


def _truth(directory: Path, geometry, hits, result) -> dict:
    """The summary's ``truth`` section from the files of ``eascal simulate``."""
    from eascal import io
    from eascal.calib.truth import truth_section

    offsets_file = directory / "truth_offsets.csv"
    events_file = directory / "truth_events.parquet"
    true_offsets = io.read_offsets(offsets_file, geometry)
    events = io.read_events(events_file)
    for column in ("l", "m", "n"):
        if column not in events:
            raise InputError(f"missing column '{column}'", file=events_file)
    if result.l_before is None:
        # Streamed passes keep no per-event directions: one more read fits
        # every event with the arguments of the first and the last pass.
        from eascal.calib.truth import truth_section_of_chunks

        chunks = hits.directions((hits.first_pass, hits.last_pass))
        return truth_section_of_chunks(result, chunks, true_offsets, events["event_id"],
                                       events["l"], events["m"], events["n"], file=events_file)
    return truth_section(result, hits.event_id, true_offsets, events["event_id"], events["l"],
                         events["m"], events["n"], file=events_file)


def _report(args) -> None:
    from eascal.report import load_summary, write_report

    write_report(load_summary(args.summary), args.output)
    print(f"report → {args.output}")


def _distinct_outputs(args, names) -> None:
    """Two options naming the same output file is a usage error (exit 2),
    found before any work is done."""
    seen = {}
    for name in names:
        path = getattr(args, name)
        if path is None:
            continue
        key = path.resolve()
        if key in seen:
            raise InputError(f"--{seen[key].replace('_', '-')} and --{name.replace('_', '-')} "
                             "name the same file", file=path)
        seen[key] = name


def _window_config(args):
    """The WindowConfig of the calibrate options, or None without --window."""
    from eascal.calib.windows import WindowConfig, parse_time_ns, parse_window

    if args.window is None:
        if args.windows_output is not None or args.split_at:
            raise InputError("--windows-output and --split-at need --window")
        return None
    if args.events is None:
        raise InputError("--window needs --events (the timestamps of the events)")
    if args.windows_output is None and args.summary is None:
        raise InputError("--window needs --windows-output or --summary to write the windows to")
    splits = tuple(parse_time_ns(t) for t in args.split_at.split(",") if t.strip())
    return WindowConfig(length_ns=parse_window(args.window), split_at_ns=splits,
                        jump_sigma=args.jump_sigma)


def _paper(args) -> None:
    import shutil
    import tempfile

    from eascal.studies.paper import reproduce

    out = args.output
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a directory", file=out)
    parent = out.resolve().parent
    if not parent.is_dir():
        raise InputError("the parent directory does not exist", file=out)
    # Build everything in a sibling temporary directory, then move the files
    # into place: an interrupted run leaves no partial set of figures.
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    except OSError as err:
        raise InputError(f"cannot write here: {err.strerror}", file=out) from None
    try:
        t = time.perf_counter()
        numbers = reproduce(tmp, n_events=args.events, seed=args.seed)
        out.mkdir(exist_ok=True)
        for f in sorted(tmp.iterdir()):
            f.replace(out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    n_agree = sum(c["agree"] for c in numbers["checks"])
    print(f"reproduced Fig. 1-5 and {len(numbers['checks'])} numbers ({n_agree} agree) in "
          f"{time.perf_counter() - t:.0f} s → {out}/numbers.md")


def _demo(args) -> None:
    from eascal.studies.demo import run_demo

    run_demo(n_events=args.events, seed=args.seed)


# -------------------------------------------------------------------- main
def main(argv=None) -> int:
    parser = build_parser()
    prog = "eascal"
    try:
        args = parser.parse_args(argv)
        prog = f"eascal {args.command}"
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = _show_warning
            args.run(args)
        return EXIT_OK
    except InputError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; no output written", file=sys.stderr)
        return EXIT_FAILURE
    except OSError as err:
        # The machine, not the input: a full disk, a vanished mount. Outputs
        # are written atomically, so nothing partial is left.
        where = f"{err.filename}: " if err.filename else ""
        print(f"{prog}: error: {where}{err.strerror or err}; no output written", file=sys.stderr)
        return EXIT_FAILURE
    except Exception as err:  # noqa: BLE001 - the one place that turns any failure into exit 1
        import traceback

        traceback.print_exc()
        print(f"{prog}: internal error: {type(err).__name__}: {err}", file=sys.stderr)
        return EXIT_FAILURE


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"eascal: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
