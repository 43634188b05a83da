"""Fault matrix, ``eascal plan`` (issue 14): options it cannot plan with,
refused in the preflight before the quick simulation.

Each row of CASES is a command line (``{out}``: an empty folder, where a
``--json`` would go), the exit code and a fragment of the one line on
stderr. Every case also checks that nothing is written and that no
traceback reaches the user.
"""

import shlex

import pytest

from eascal.cli import main
from eascal.cli.exit_codes import EXIT_BAD_INPUT

PLAN = "plan --target 0.1 --json {out}/plan.json"

#: (command line, exit code, fragment of the one-line message)
CASES = [
    (PLAN + " --array lhaaso", EXIT_BAD_INPUT, "--array"),
    (PLAN + " --array km2a --grid 5x5:40", EXIT_BAD_INPUT, "not allowed with argument"),
    (PLAN + " --array hawc --quick-events 0", EXIT_BAD_INPUT,
     "--quick-events must be a whole number >= 1"),
    (PLAN + " --array hawc --quick-events -5", EXIT_BAD_INPUT, "--quick-events"),
    (PLAN + " --array hawc --quick-events many", EXIT_BAD_INPUT, "--quick-events"),
    (PLAN + " --grid 5x5:40 --noise-rate 1000", EXIT_BAD_INPUT, "need --realistic"),
    (PLAN + " --grid 5x5:40 --front-thickness 1", EXIT_BAD_INPUT, "need --realistic"),
    (PLAN + " --grid 5x5:40 --realistic --front-thickness 1:x", EXIT_BAD_INPUT,
     "TAU0[:R[:B]]"),
    (PLAN + " --grid 5x5:40 --realistic --age 3", EXIT_BAD_INPUT, "age"),
    (PLAN + " --grid 5x5:40 --realistic --noise-rate -1", EXIT_BAD_INPUT, "--noise-rate"),
    (PLAN + " --grid 5x5:40 --site mars", EXIT_BAD_INPUT, "--site 'mars'"),
    (PLAN + " --grid 5x5:40 --hit-probability 0", EXIT_BAD_INPUT,
     "--hit-probability must be in (0, 1]"),
    (PLAN + " --grid 5x5:40 --premodulation sometimes", EXIT_BAD_INPUT, "--premodulation"),
    (PLAN + " --grid 5x5:40 --noise-window 0", EXIT_BAD_INPUT, "--noise-window"),
    ("plan --grid 5x5:40 --target -1", EXIT_BAD_INPUT, "--target must be > 0 ns"),
    ("plan --grid 5x5:40 --target 0.1 --json {out}/plan.txt", EXIT_BAD_INPUT,
     "must end in .json"),
    ("plan --geometry {out}/missing.csv --target 0.1", EXIT_BAD_INPUT, "missing.csv"),
]


@pytest.mark.parametrize("command, code, fragment", CASES)
def test_bad_plan_option(tmp_path, capsys, command, code, fragment):
    capsys.readouterr()
    assert main(shlex.split(command.format(out=tmp_path))) == code
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    assert fragment in err, err
    assert list(tmp_path.iterdir()) == []                       # nothing written
