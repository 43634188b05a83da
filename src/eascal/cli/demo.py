"""``eascal demo``: the paper's Sec. 3.1 and 3.2 scenarios simulated,
calibrated and compared with the truth in one table
(:func:`eascal.studies.demo.run_demo`)."""

from __future__ import annotations

from eascal.cli.exit_codes import EXIT_OK

__all__ = ["HELP", "add_parser", "run"]

HELP = "the paper's Sec. 3.1 and 3.2 scenarios, simulated and calibrated"


def add_parser(subparsers):
    """Add ``demo`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> p.parse_args(["--events", "2e4"]).events
    20000
    """
    from eascal.cli.arguments import add_options
    from eascal.sim.scenarios import DEMO_SEED, PAPER_EVENTS
    from eascal.sim.simulation import SimulationConfig

    p = subparsers.add_parser("demo", help=HELP,
                              description="Simulate the paper's scenarios (10 × 10 units on "
                              "40 × 40 m², uniform and pre-modulated azimuth), calibrate them "
                              "and print a table.")
    add_options(p, SimulationConfig, ("n_events", "seed"),
                defaults={"n_events": PAPER_EVENTS, "seed": DEMO_SEED})
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    """Run ``eascal demo`` with the parsed ``args``: print the table; the
    exit code.

    Examples
    --------
    >>> import argparse, contextlib, io
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> with contextlib.redirect_stdout(io.StringIO()) as out:
    ...     code = run(p.parse_args(["--events", "300"]))
    >>> code, "Sec. 3.2 pre-modulated, auto" in out.getvalue()
    (0, True)
    """
    from eascal.studies.demo import run_demo

    run_demo(n_events=args.events, seed=args.seed)
    return EXIT_OK
