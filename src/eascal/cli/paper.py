"""``eascal paper``: every figure and number of He et al. (2007) reproduced
into one directory, atomically."""

from __future__ import annotations

import time
from pathlib import Path

from eascal.cli.exit_codes import EXIT_OK
from eascal.textformat import count
from eascal.errors import InputError

__all__ = ["HELP", "add_parser", "run"]

HELP = "reproduce every figure and number of the paper"


def add_parser(subparsers):
    """Add ``paper`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> args = p.parse_args(["--output", "paper"])
    >>> args.events, args.seed
    (1000000, 1)
    """
    from eascal.cli.arguments import REQUIRED, add_options, add_quiet_option
    from eascal.sim.scenarios import DEMO_SEED, PAPER_EVENTS
    from eascal.sim.simulation import SimulationConfig

    p = subparsers.add_parser("paper", help=HELP,
                              description="Regenerate Fig. 1-5 of He et al. (2007) as PNG and "
                              "PDF and write numbers.md / numbers.json: each number of the paper "
                              "beside the reproduced one, its statistical tolerance, and agree "
                              "or disagree.")
    p.add_argument("--output", required=True, type=Path, metavar="DIR",
                   help=f"the folder to write the figures and numbers into {REQUIRED}")
    add_options(p, SimulationConfig, ("n_events", "seed"),
                defaults={"n_events": PAPER_EVENTS, "seed": DEMO_SEED})
    add_quiet_option(p)
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    """Run ``eascal paper`` with the parsed ``args``; the exit code.

    Raises
    ------
    InputError
        For an output that is no directory or cannot be written (the
        command exits with 2), found before any work.

    Examples
    --------
    >>> import argparse, tempfile
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> with tempfile.NamedTemporaryFile() as f:
    ...     run(p.parse_args(["--output", f.name]))
    Traceback (most recent call last):
    eascal.errors.InputError: ...: exists and is not a directory
    """
    import shutil
    import tempfile

    from eascal.cli.arguments import progress_mode
    from eascal.progress import progress_note
    from eascal.studies.paper import reproduce

    progress = progress_mode(args)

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
        numbers = reproduce(tmp, n_events=args.events, seed=args.seed,
                            log=lambda line: progress_note(f"paper: {line.strip()}", progress))
        out.mkdir(exist_ok=True)
        for f in sorted(tmp.iterdir()):
            f.replace(out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    n_agree = sum(c["agree"] for c in numbers["checks"])
    print(f"reproduced Fig. 1-5 and {count(len(numbers['checks']))} numbers ({count(n_agree)} "
          "agree) in "
          f"{time.perf_counter() - t:.0f} s → {out}/numbers.md")
    return EXIT_OK
