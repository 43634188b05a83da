"""Fault matrix, simulate's array, site, time and offset-change options
(issue 14): options that exclude each other or that eascal cannot read.

Each row of CASES is a command line (``{out}``: an empty output folder), the
exit code and a fragment of the one line on stderr. Every case also checks
that nothing is written and that no traceback reaches the user.
"""

import shlex

import pytest

from eascal.cli import main
from eascal.cli.exit_codes import EXIT_BAD_INPUT

SIM = "simulate --output {out}/s --events 100"

#: (command line, exit code, fragment of the one-line message)
CASES = [
    (SIM + " --array km2a --grid 5x5:40", EXIT_BAD_INPUT, "--array and --grid exclude"),
    (SIM + " --array hawc --geometry g.csv", EXIT_BAD_INPUT, "--array and --geometry exclude"),
    (SIM + " --array lhaaso", EXIT_BAD_INPUT, "--array"),
    (SIM + " --rate 10 --duration 60", EXIT_BAD_INPUT, "--rate and --duration exclude"),
    (SIM + " --rate 0", EXIT_BAD_INPUT, "--rate"),
    (SIM + " --duration -5", EXIT_BAD_INPUT, "--duration"),
    (SIM + " --start yesterday", EXIT_BAD_INPUT, "neither integer ns nor ISO 8601"),
    (SIM + " --site mars", EXIT_BAD_INPUT, "--site 'mars'"),
    (SIM + " --site 95,90,4300", EXIT_BAD_INPUT, "latitude in [-90, 90]"),
    (SIM + " --offset-jump 2026-01-01T01:00:00Z:3-7", EXIT_BAD_INPUT, "T:DETECTORS:NS"),
    (SIM + " --offset-jump 1767229200000000000:7-3:2", EXIT_BAD_INPUT, "T:DETECTORS:NS"),
    (SIM + " --offset-jump soon:all:2", EXIT_BAD_INPUT, "T:DETECTORS:NS"),
    (SIM + " --grid 3x3:20 --offset-jump 1767229200000000000:42:2", EXIT_BAD_INPUT,
     "detector 42 is not in the geometry"),
    (SIM + " --offset-drift -1", EXIT_BAD_INPUT, "--offset-drift"),
    (SIM + " --front-thickness 1:x", EXIT_BAD_INPUT, "TAU0[:R[:B]]"),
    (SIM + " --front-thickness 1", EXIT_BAD_INPUT, "--realistic"),
    (SIM + " --realistic --size-index 0.5", EXIT_BAD_INPUT, "size_index must be > 1"),
    (SIM + " --realistic --age 3", EXIT_BAD_INPUT, "age"),
    ("reconstruct h.parquet --geometry g.csv --output {out}/e.parquet --events {out}/e.parquet",
     EXIT_BAD_INPUT, "--events"),
]


@pytest.mark.parametrize("command, code, fragment", CASES)
def test_bad_simulate_option(tmp_path, capsys, command, code, fragment):
    capsys.readouterr()
    assert main(shlex.split(command.format(out=tmp_path))) == code
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    assert fragment in err, err
    assert list(tmp_path.iterdir()) == []                       # nothing written
