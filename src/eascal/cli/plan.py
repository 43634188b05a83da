"""``eascal plan``: the statistical floor a calibration will reach and the
showers a target precision needs, printed as a table: in closed form for
plane fronts (:mod:`eascal.physics.floor`), from the terms measured in a
quick simulation where no closed form applies
(:mod:`eascal.studies.plan_simulation`)."""

from __future__ import annotations

import math

import numpy as np

from eascal.calib.config import CalibrationConfig
from eascal.cli.exit_codes import EXIT_OK
from eascal.geometry import ArrayGeometry
from eascal.physics.floor import FloorPrediction, plan_summary
from eascal.physics.zenith import ZenithLaw
from eascal.sim.scenarios import DEMO_JITTER_NS
from eascal.textformat import count

__all__ = ["HELP", "add_parser", "quick_simulation_needed", "run",
           "plan_table", "format_plan"]

HELP = "events needed to reach a target precision"


def add_parser(subparsers):
    """Add ``plan`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> args = p.parse_args(["--grid", "10x10:40", "--target", "0.02"])
    >>> args.target, args.zenith_index, args.jitter, args.quick_events, args.realistic
    (0.02, 6.0, 1.0, None, False)
    >>> p.parse_args(["--array", "km2a", "--target", "0.1", "--realistic",
    ...               "--noise-rate", "1000"]).noise_rate
    1000.0
    """
    from eascal.calib.windows import format_time_ns
    from eascal.cli.arguments import add_options, add_quiet_option, field_defaults
    from eascal.cli.simulate import ARRAYS, add_realistic_options, add_site_option
    from eascal.reco.selection import EventSelection
    from eascal.sim.simulation import SimulationConfig
    from eascal.studies.plan_simulation import DEFAULT_QUICK_EVENTS

    p = subparsers.add_parser("plan", help=HELP,
                              description="Predict the statistical floor of a calibration "
                              "(docs/conventions.md §4) and the number of showers needed to "
                              "reach a target RMS precision: in closed form for plane fronts, "
                              "from a quick simulation where no closed form applies "
                              "(--realistic, --site, --noise-window).")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--grid", metavar="NXxNY:SIDE",
                       help="square grid of units on a SIDE × SIDE m² area, e.g. 10x10:40 "
                       "(one of --grid, --geometry, --array is required)")
    where.add_argument("--geometry", metavar="G.csv",
                       help="geometry CSV (one of --grid, --geometry, --array is required)")
    where.add_argument("--array", choices=tuple(ARRAYS),
                       help="a preset array of eascal.arrays (ARGO-YBJ pads, KM2A, HAWC, "
                       "GRAPES-3), as simulate --array builds it (one of --grid, --geometry, "
                       "--array is required)")
    p.add_argument("--target", required=True, type=float, metavar="NS",
                   help="target floor (RMS over detectors of σ), ns (required)")
    add_options(p, SimulationConfig, ("zenith_index", "theta_max_deg", "jitter_ns",
                                      "hit_probability", "seed"),
                defaults={"jitter_ns": DEMO_JITTER_NS})
    add_site_option(p, "; planned by a quick simulation",
                    date=f"{format_time_ns(field_defaults(SimulationConfig)['start_time_ns'])[:10]}, "
                    "simulate's default start")
    p.add_argument("--premodulation", default="none", metavar="none|auto",
                   help="without (none) or with (auto) the pre-modulation step "
                   "(default: none)")
    planned = p.add_argument_group("the calibration planned")
    add_options(planned, CalibrationConfig, ("premodulation_shape",))
    add_options(planned, EventSelection, ("noise_window_ns",))
    q = p.add_argument_group("the quick simulation (where no closed form applies)")
    q.add_argument("--quick-events", type=int, metavar="N",
                   help="showers of the quick simulation; given, it replaces the closed form "
                   f"also for plane fronts (default: {count(DEFAULT_QUICK_EVENTS)}, used only where "
                   "no closed form applies)")
    add_realistic_options(p, "As simulate --realistic; all off by default: a plane front hits "
                          "detectors with --hit-probability.",
                          "; planned by a quick simulation (default: off, plane fronts)")
    p.add_argument("--json", metavar="PATH",
                   help="also write the plan, its path and inputs, as JSON (default: not written)")
    add_quiet_option(p)
    # simulate's options that plan lacks: simulation_config reads them.
    p.set_defaults(run=run, duration=None)
    return p


def quick_simulation_needed(args) -> bool:
    """Whether the plan of ``args`` needs the quick simulation: realistic
    showers, a site's pre-modulation, a noise window, a pre-modulation shape
    other than flat, or ``--quick-events`` given.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> [quick_simulation_needed(p.parse_args(["--grid", "3x3:20", "--target", "1", *extra]))
    ...  for extra in ([], ["--realistic"], ["--quick-events", "100"])]
    [False, True, True]
    """
    from eascal.cli.arguments import field_defaults

    return (args.realistic or args.site is not None or args.noise_window is not None
            or args.quick_events is not None
            or args.premodulation_shape != field_defaults(CalibrationConfig)["premodulation_shape"])


def run(args) -> int:
    """Run ``eascal plan`` with the parsed ``args``: print the table (and
    write the JSON); the exit code.

    Raises
    ------
    InputError
        For a bad option or geometry (the command exits with 2).

    Examples
    --------
    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> run(p.parse_args(["--grid", "10x10:40", "--target", "-1"]))
    Traceback (most recent call last):
    eascal.errors.InputError: --target must be > 0 ns, not -1.0
    """
    from eascal import io
    from eascal.cli.arguments import progress_mode
    from eascal.cli.preflight import check_plan
    from eascal.cli.simulate import simulation_config, simulation_geometry
    from eascal.progress import progress_note
    from eascal.reco.selection import EventSelection
    from eascal.studies.plan_simulation import DEFAULT_QUICK_EVENTS, measure_floor_terms

    check_plan(args)
    sim_config = simulation_config(args)      # the realistic options, --site: before any work
    geometry = simulation_geometry(args)
    law = ZenithLaw(p=args.zenith_index, theta_max=math.radians(args.theta_max))
    config = CalibrationConfig()
    path = {"kind": "closed form"}
    measured = None
    if quick_simulation_needed(args):
        n_quick = DEFAULT_QUICK_EVENTS if args.quick_events is None else args.quick_events
        selection = EventSelection(noise_window_ns=args.noise_window)
        progress_note(f"plan: simulating {count(n_quick)} showers on "
                      f"{count(geometry.n_detectors)} detectors for the floor",
                      progress_mode(args))
        measured, seconds = measure_floor_terms(geometry, sim_config, n_showers=n_quick,
                                                selection=selection,
                                                premodulation=args.premodulation,
                                                premodulation_shape=args.premodulation_shape)
        path = {"kind": "quick simulation", "quick_events": n_quick, "seed": sim_config.seed,
                "seconds": seconds, "premodulation_shape": args.premodulation_shape,
                "measured": measured.to_dict()}
        if measured.k is not None and abs(measured.k / law.premodulation_k - 1) > 0.5:
            path["note"] = (f"the measured pre-modulation response k = {measured.k:.3g} is far "
                            f"from the zenith law's {law.premodulation_k:.3g}: the fits are too "
                            "noisy for the pre-modulation step (a narrower --noise-window?)")
        if args.site is not None and args.premodulation == "none":
            path["note"] = ("--site pre-modulates the azimuths: without --premodulation auto "
                            "the CP comes out biased by ½ g1 ⟨sinθ⟩ (Eq. 9), which no floor holds")
    plan = plan_summary(geometry, args.target, min_hits=config.min_hits, zenith_law=law,
                        jitter_ns=args.jitter, hit_probability=args.hit_probability,
                        premodulation=args.premodulation, measured=measured)
    text = format_plan(plan, config.min_events, path=path)
    if args.json is not None:
        data = dict(plan)
        data["prediction"] = plan["prediction"].to_dict()
        data["path"] = path
        data["inputs"] = {"grid": args.grid, "geometry": args.geometry, "array": args.array,
                          "simulation": _simulation_inputs(sim_config) if measured else None,
                          "noise_window_ns": args.noise_window,
                          "premodulation_shape": args.premodulation_shape}
        io.write_json(args.json, data)
    print(text)
    return EXIT_OK


def _simulation_inputs(config) -> dict:
    """The showers of the quick simulation, plain (its ``n_events`` is the
    quick events')."""
    return {"jitter_ns": config.jitter_ns, "hit_probability": config.hit_probability,
            "zenith_index": config.zenith_index, "theta_max_deg": config.theta_max_deg,
            "seed": config.seed,
            "realism": None if config.realism is None else config.realism.to_dict(),
            "site": None if config.efficiency is None else repr(config.efficiency)}


def plan_table(geometry: ArrayGeometry, target_ns, *, other_targets=None,
               zenith_law: ZenithLaw = ZenithLaw(), jitter_ns: float = DEMO_JITTER_NS,
               hit_probability=1.0, premodulation: str = "none",
               config: CalibrationConfig = CalibrationConfig()) -> str:
    """A short table: the events needed for ``target_ns``, the terms of the
    floor there, the events for a few other targets, and warnings where the
    calibration's ``min_hits`` or ``min_events`` (of ``config``) would bite.

    >>> from eascal import ArrayGeometry
    >>> text = plan_table(ArrayGeometry.square_grid(10, side=40.0), 0.02)
    >>> "→  818,419 showers" in text     # the paper's array: 0.0181 ns at 10⁶ (Sec. 3.1)
    True
    """
    plan = plan_summary(geometry, target_ns, min_hits=config.min_hits,
                        other_targets=other_targets, zenith_law=zenith_law,
                        jitter_ns=jitter_ns, hit_probability=hit_probability,
                        premodulation=premodulation)
    return format_plan(plan, config.min_events)


def format_plan(plan: dict, min_events: int, path: dict | None = None) -> str:
    """The table of a :func:`~eascal.physics.floor.plan_summary`, warning below
    ``min_events`` fitted events (see :func:`plan_table` for an example);
    ``path`` says how it was predicted (``run``'s: the closed form when None).

    Examples
    --------
    >>> from eascal import ArrayGeometry
    >>> plan = plan_summary(ArrayGeometry.square_grid(3, side=20.0), 0.1, min_hits=10)
    >>> text = format_plan(plan, min_events=10_000)
    >>> "→  7,415 showers" in text, "warning: only ~7,415 fitted events" in text
    (True, True)
    >>> "predicted in closed form" in text
    True
    """
    pr: FloorPrediction = plan["prediction"]
    path = path or {"kind": "closed form"}
    law = pr.zenith_law
    prob = pr.hit_probability[pr.calibrated]
    p_text = (f"{prob[0]:g}" if np.all(prob == prob[0])
              else f"{prob.min():g}-{prob.max():g} (mean {prob.mean():.3g})")
    imax = int(np.nanargmax(pr.sigma_ns))
    lines = [
        f"eascal plan: {count(pr.calibrated.sum())} detectors, zenith pdf ∝ cos^{law.p:g}θ sinθ "
        f"on [0°, {math.degrees(law.theta_max):g}°], jitter {pr.jitter_ns:g} ns, "
        f"hit probability {p_text} ({pr.hits_per_event:.3g} hits per fitted event), "
        f"premodulation {pr.premodulation}"
        + (f" ({path['premodulation_shape']} zenith shape)"
           if path.get("premodulation_shape", "flat") != "flat" else ""),
        _path_line(path),
        "",
        f"target floor {plan['target_ns']:.4g} ns  →  {count(plan['events_needed'])} "
        f"showers  (floor = {plan['floor_per_sqrt_event_ns']:.4g} ns/√N)",
        "",
        f"  at N = {count(pr.n_events)}:",
        f"    {'floor (RMS over detectors)':<34}{pr.total_ns:10.4g} ns",
        f"    {'CP term':<34}{pr.cp_ns:10.4g} ns   σ_a = {math.sqrt(pr.cp_covariance[0, 0]):.3g}, "
        f"σ_b = {math.sqrt(pr.cp_covariance[1, 1]):.3g}",
        f"    {'residual term':<34}{pr.residual_ns:10.4g} ns",
        f"    {'largest σ (detector ' + str(int(pr.geometry.detector_id[imax])) + ')':<34}"
        f"{pr.sigma_ns[imax]:10.4g} ns",
    ]
    if path["kind"] != "closed form":
        lines.append(f"    {'time RMS of a hit (measured)':<34}"
                     f"{path['measured']['time_rms_ns']:10.4g} ns")
    if pr.k is not None:
        lines.append(f"    {'pre-modulation k':<34}{pr.k:10.4g}      (CP term × "
                     f"{pr.coordinate_sd[0] / math.sqrt(0.5 * law.mean_sin2):.3g} vs none)")
    if pr.fitted_fraction < 0.999:
        label = "events with ≥ 3 hits" if path["kind"] == "closed form" else "events fitted"
        lines.append(f"    {label:<34}{100 * pr.fitted_fraction:10.4g} %")
    lines += ["", f"  {'target (ns)':>12}  {'showers':>15}"]
    rows = sorted([(plan["target_ns"], plan["events_needed"])]
                  + [(o["target_ns"], o["events_needed"]) for o in plan["other_targets"]])
    for t, n in rows:
        lines.append(f"  {t:12.4g}  {count(n):>15}")
    fitted = pr.n_events * pr.fitted_fraction
    if fitted < min_events:
        lines += ["", f"  warning: only ~{count(round(fitted))} fitted events at this N: the CP "
                  "rests on a "
                  f"mean over events, and calibrate refuses fewer than {min_events}"]
    low = plan["detectors_below_min_hits"]
    if low:
        lines += ["", f"  warning: {len(low)} detector(s) expect fewer than {plan['min_hits']} "
                  f"hits at this N (first: {low[0]}); calibrate's --min-hits would drop them"]
    lines += ["", "  The floor is E[RMS²]^½ of one calibration's error, not a bound: when the CP "
              "term dominates, RMS/floor ~ √(χ²₂/2), above 1.27 in 20 % of runs."]
    if path["kind"] != "closed form":
        lines += ["  It holds no bias of the front model: a plane fit of curved or thick fronts "
                  "adds one (docs/realism.md)."]
    if "note" in path:
        lines += ["", f"  warning: {path['note']}"]
    return "\n".join(lines)


def _path_line(path: dict) -> str:
    """How the plan was predicted, and how long the quick simulation took.

    >>> _path_line({"kind": "quick simulation", "quick_events": 20000, "seed": 1,
    ...             "seconds": 12.34})
    'predicted from a quick simulation of 20,000 showers, seed 1 (12.3 s)'
    """
    if path["kind"] == "closed form":
        return "predicted in closed form (plane fronts, hit probabilities independent of the shower)"
    return (f"predicted from a quick simulation of {count(path['quick_events'])} showers, "
            f"seed {path['seed']} ({path['seconds']:.1f} s)")
