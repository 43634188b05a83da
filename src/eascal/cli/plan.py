"""``eascal plan``: the statistical floor a calibration will reach and the
showers a target precision needs, predicted without simulating
(:mod:`eascal.physics.floor`), printed as a table."""

from __future__ import annotations

import math

import numpy as np

from eascal.calib.config import CalibrationConfig
from eascal.cli.exit_codes import EXIT_OK
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.physics.floor import FloorPrediction, plan_summary
from eascal.physics.zenith import ZenithLaw
from eascal.sim.scenarios import DEMO_JITTER_NS

__all__ = ["HELP", "add_parser", "run", "plan_table", "format_plan"]

HELP = "events needed to reach a target precision"


def add_parser(subparsers):
    """Add ``plan`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> args = p.parse_args(["--grid", "10x10:40", "--target", "0.02"])
    >>> args.target, args.zenith_index, args.jitter
    (0.02, 6.0, 1.0)
    """
    from eascal.cli.arguments import add_options
    from eascal.sim.simulation import SimulationConfig

    p = subparsers.add_parser("plan", help=HELP,
                              description="Predict the statistical floor of a calibration "
                              "(docs/conventions.md §4) and the number of showers needed to "
                              "reach a target RMS precision, without simulating anything.")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--grid", metavar="NXxNY:SIDE",
                       help="square grid of units on a SIDE × SIDE m² area, e.g. 10x10:40")
    where.add_argument("--geometry", metavar="G.csv", help="geometry CSV")
    p.add_argument("--target", required=True, type=float, metavar="NS",
                   help="target floor (RMS over detectors of σ), ns")
    add_options(p, SimulationConfig, ("zenith_index", "theta_max_deg", "jitter_ns",
                                      "hit_probability"),
                defaults={"jitter_ns": DEMO_JITTER_NS})
    p.add_argument("--premodulation", default="none", metavar="none|auto",
                   help="without (none) or with (auto) the pre-modulation step "
                   "(default: none)")
    p.add_argument("--json", metavar="PATH", help="also write the plan as JSON")
    p.set_defaults(run=run)
    return p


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
    from eascal.cli.preflight import check_plan

    if args.premodulation not in ("none", "auto"):
        raise InputError(f"--premodulation must be none or auto, not '{args.premodulation}'")
    checks = [
        (math.isfinite(args.target) and args.target > 0, f"--target must be > 0 ns, not {args.target}"),
        (math.isfinite(args.zenith_index) and args.zenith_index > -1,
         f"--zenith-index must be > -1, not {args.zenith_index}"),
        (math.isfinite(args.theta_max) and 0 < args.theta_max <= 90,
         f"--theta-max must be in (0, 90] degrees, not {args.theta_max}"),
        (math.isfinite(args.jitter) and args.jitter >= 0, f"--jitter must be >= 0 ns, not {args.jitter}"),
        (math.isfinite(args.hit_probability) and 0 < args.hit_probability <= 1,
         f"--hit-probability must be in (0, 1], not {args.hit_probability}"),
    ]
    for ok, message in checks:
        if not ok:
            raise InputError(message)
    check_plan(args)
    geometry = (io.read_geometry(args.geometry) if args.geometry is not None
                else ArrayGeometry.from_grid_spec(args.grid))
    law = ZenithLaw(p=args.zenith_index, theta_max=math.radians(args.theta_max))
    config = CalibrationConfig()
    plan = plan_summary(geometry, args.target, min_hits=config.min_hits, zenith_law=law,
                        jitter_ns=args.jitter, hit_probability=args.hit_probability,
                        premodulation=args.premodulation)
    text = format_plan(plan, config.min_events)
    if args.json is not None:
        data = dict(plan)
        data["prediction"] = plan["prediction"].to_dict()
        data["inputs"] = {"grid": args.grid, "geometry": args.geometry}
        io.write_json(args.json, data)
    print(text)
    return EXIT_OK


def _format_events(n: int) -> str:
    return f"{n:,}".replace(",", " ")


def plan_table(geometry: ArrayGeometry, target_ns, *, other_targets=None,
               zenith_law: ZenithLaw = ZenithLaw(), jitter_ns: float = DEMO_JITTER_NS,
               hit_probability=1.0, premodulation: str = "none",
               config: CalibrationConfig = CalibrationConfig()) -> str:
    """A short table: the events needed for ``target_ns``, the terms of the
    floor there, the events for a few other targets, and warnings where the
    calibration's ``min_hits`` or ``min_events`` (of ``config``) would bite.

    >>> from eascal import ArrayGeometry
    >>> text = plan_table(ArrayGeometry.square_grid(10, side=40.0), 0.02)
    >>> "→  818 419 showers" in text     # the paper's array: 0.0181 ns at 10⁶ (Sec. 3.1)
    True
    """
    plan = plan_summary(geometry, target_ns, min_hits=config.min_hits,
                        other_targets=other_targets, zenith_law=zenith_law,
                        jitter_ns=jitter_ns, hit_probability=hit_probability,
                        premodulation=premodulation)
    return format_plan(plan, config.min_events)


def format_plan(plan: dict, min_events: int) -> str:
    """The table of a :func:`~eascal.physics.floor.plan_summary`, warning below
    ``min_events`` fitted events (see :func:`plan_table` for an example).

    Examples
    --------
    >>> from eascal import ArrayGeometry
    >>> plan = plan_summary(ArrayGeometry.square_grid(3, side=20.0), 0.1, min_hits=10)
    >>> text = format_plan(plan, min_events=10_000)
    >>> "→  7 415 showers" in text, "warning: only ~7415 fitted events" in text
    (True, True)
    """
    pr: FloorPrediction = plan["prediction"]
    law = pr.zenith_law
    prob = pr.hit_probability[pr.calibrated]
    p_text = (f"{prob[0]:g}" if np.all(prob == prob[0])
              else f"{prob.min():g}-{prob.max():g} (mean {prob.mean():.3g})")
    imax = int(np.nanargmax(pr.sigma_ns))
    lines = [
        f"eascal plan: {int(pr.calibrated.sum())} detectors, zenith pdf ∝ cos^{law.p:g}θ sinθ "
        f"on [0°, {math.degrees(law.theta_max):g}°], jitter {pr.jitter_ns:g} ns, "
        f"hit probability {p_text} ({pr.hits_per_event:.3g} hits per fitted event), "
        f"premodulation {pr.premodulation}",
        "",
        f"target floor {plan['target_ns']:.4g} ns  →  {_format_events(plan['events_needed'])} "
        f"showers  (floor = {plan['floor_per_sqrt_event_ns']:.4g} ns/√N)",
        "",
        f"  at N = {_format_events(pr.n_events)}:",
        f"    {'floor (RMS over detectors)':<34}{pr.total_ns:10.4g} ns",
        f"    {'CP term':<34}{pr.cp_ns:10.4g} ns   σ_a = {math.sqrt(pr.cp_covariance[0, 0]):.3g}, "
        f"σ_b = {math.sqrt(pr.cp_covariance[1, 1]):.3g}",
        f"    {'residual term':<34}{pr.residual_ns:10.4g} ns",
        f"    {'largest σ (detector ' + str(int(pr.geometry.detector_id[imax])) + ')':<34}"
        f"{pr.sigma_ns[imax]:10.4g} ns",
    ]
    if pr.k is not None:
        lines.append(f"    {'pre-modulation k':<34}{pr.k:10.4g}      (CP term × "
                     f"{pr.coordinate_sd[0] / math.sqrt(0.5 * law.mean_sin2):.3g} vs none)")
    if pr.fitted_fraction < 0.999:
        lines.append(f"    {'events with ≥ 3 hits':<34}{100 * pr.fitted_fraction:10.4g} %")
    lines += ["", f"  {'target (ns)':>12}  {'showers':>15}"]
    rows = sorted([(plan["target_ns"], plan["events_needed"])]
                  + [(o["target_ns"], o["events_needed"]) for o in plan["other_targets"]])
    for t, n in rows:
        lines.append(f"  {t:12.4g}  {_format_events(n):>15}")
    fitted = pr.n_events * pr.fitted_fraction
    if fitted < min_events:
        lines += ["", f"  warning: only ~{fitted:.0f} fitted events at this N: the CP rests on a "
                  f"mean over events, and calibrate refuses fewer than {min_events}"]
    low = plan["detectors_below_min_hits"]
    if low:
        lines += ["", f"  warning: {len(low)} detector(s) expect fewer than {plan['min_hits']} "
                  f"hits at this N (first: {low[0]}); calibrate's --min-hits would drop them"]
    lines += ["", "  The floor is E[RMS²]^½ of one calibration's error, not a bound: when the CP "
              "term dominates, RMS/floor ~ √(χ²₂/2), above 1.27 in 20 % of runs."]
    return "\n".join(lines)
