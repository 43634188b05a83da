"""Fault matrix, options without the option they refine (issue 14): each
would be silently unused, so it is refused with one line naming both
options (exit 2), before any data are read (eascal.cli.preflight,
check_option_parents and the checks where the options are parsed).

Each row of CASES is a command line (``{run}``: a small run of ``eascal
simulate``; ``{out}``: an empty output folder), the exit code and a fragment
of the one line on stderr. Every case also checks that nothing is written,
that the run is unchanged and that no traceback reaches the user.
"""

import argparse
from pathlib import Path

import pytest

from helpers import assert_refused

from eascal.cli import main
from eascal.cli.exit_codes import EXIT_BAD_INPUT

CAL = "calibrate {run}/hits.parquet --geometry {run}/geometry.csv --output {out}/o.csv"
REC = "reconstruct {run}/hits.parquet --geometry {run}/geometry.csv --output {out}/e.parquet"
CONV = "convert {run}/hits.parquet {out}/h.csv --geometry {run}/geometry.csv"
SIM = "simulate --output {out}/s --events 100"

#: (command line, exit code, fragment of the one-line message)
CASES = [
    (REC + " --reject-iterations 5", EXIT_BAD_INPUT, "--reject-iterations needs --reject-sigma"),
    (CAL + " --reject-iterations 5", EXIT_BAD_INPUT, "--reject-iterations needs --reject-sigma"),
    (REC + " --ldf-age 1.0", EXIT_BAD_INPUT, "--ldf-age needs --core ldf"),
    (CAL + " --ldf-moliere-radius 80", EXIT_BAD_INPUT, "--ldf-moliere-radius needs --core ldf"),
    (REC + " --front-profile-mode tilt", EXIT_BAD_INPUT,
     "--front-profile-mode needs --front-profile learn"),
    (CAL + " --front-profile-weights learned", EXIT_BAD_INPUT,
     "--front-profile-weights needs --front-profile learn"),
    (CAL + " --front-profile-output {out}/p.csv", EXIT_BAD_INPUT,
     "--front-profile-output needs --front-profile"),
    (REC + " --fit-front-slope", EXIT_BAD_INPUT, "--fit-front-slope needs a conical front"),
    (CAL + " --premodulation-shape sincos", EXIT_BAD_INPUT,
     "--premodulation-shape needs --premodulation auto"),
    (CAL + " --max-premodulation-steps 3", EXIT_BAD_INPUT,
     "--max-premodulation-steps needs --premodulation auto"),
    (CAL + " --jump-sigma 3", EXIT_BAD_INPUT, "--jump-sigma needs --window"),
    (CAL + " --split-at 2026-01-01T01:00:00Z", EXIT_BAD_INPUT, "--split-at need --window"),
    (CAL + " --windows-output {out}/w.csv", EXIT_BAD_INPUT,
     "--windows-output and --split-at need --window"),
    (CAL + " --hisparc-station 501", EXIT_BAD_INPUT,
     "--hisparc-station applies to a HiSPARC .h5 file only"),
    (CAL + " --hisparc-offsets-output {out}/o.tsv", EXIT_BAD_INPUT,
     "--hisparc-offsets-output needs the events' times"),
    (CAL + " --partition-hits 1000", EXIT_BAD_INPUT, "--partition-hits"),
    (CAL + " --no-persist", EXIT_BAD_INPUT, "--no-persist"),
    (CAL + " --tree T", EXIT_BAD_INPUT,
     "--tree, --layout and --branch apply to a .root file only"),
    (CONV + " --out-layout jagged", EXIT_BAD_INPUT,
     "--out-layout and --out-branch apply to a .root"),
    (SIM + " --realistic --readout-window 500", EXIT_BAD_INPUT,
     "--readout-window needs --noise-rate"),
    (SIM + " --realistic --front plane --front-slope 0.1", EXIT_BAD_INPUT,
     "--front-slope needs --front cone"),
    (SIM + " --realistic --front-curvature 0.001", EXIT_BAD_INPUT,
     "--front-curvature needs --front parabola"),
    (SIM + " --detector-area 2", EXIT_BAD_INPUT,
     "--detector-area: the CORSIKA options need --corsika"),
    (SIM + " --corsika-particles all", EXIT_BAD_INPUT,
     "--corsika-particles: the CORSIKA options need --corsika"),
    ("plan --grid 3x3:20 --target 1 --premodulation-shape sincos", EXIT_BAD_INPUT,
     "--premodulation-shape needs --premodulation auto"),
    (CAL + " --figures {out}/f", EXIT_BAD_INPUT, "--figures needs --report"),
    (CAL + " --cache-dir {out}/c", EXIT_BAD_INPUT, "--cache-dir needs --out-of-core"),
    (CAL + " --no-cache", EXIT_BAD_INPUT, "--no-cache needs --out-of-core"),
    (CAL + " --out-of-core --no-cache --cache-dir {out}/c", EXIT_BAD_INPUT,
     "--cache-dir and --no-cache exclude each other"),
]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A run of 300 events on the paper's grid."""
    folder = tmp_path_factory.mktemp("faults_options") / "run"
    assert main(["simulate", "--output", str(folder), "--events", "300", "--seed", "4",
                 "-q"]) == 0
    return folder


@pytest.mark.parametrize("command, code, fragment", CASES)
def test_option_without_its_parent(run, tmp_path, capsys, command, code, fragment):
    assert_refused(capsys, command, code, fragment, tmp_path, run, run=run)


@pytest.mark.parametrize("command", [
    REC + " --reject-sigma 4 --reject-iterations 5",
    CAL + " --premodulation auto --premodulation-shape sincos --max-premodulation-steps 3",
    CAL + " --out-of-core --cache-dir {out}/c",
    CAL + " --chunk-hits 5000 --no-cache",
    SIM + " --realistic --front parabola --front-curvature 0.001 --trigger-hits 3",
    SIM + " --realistic --noise-rate 100 --readout-window 500",
])
def test_option_with_its_parent_runs(run, tmp_path, capsys, command):
    """The same options beside their parents are accepted (the documented use)."""
    import shlex

    assert main(shlex.split(command.format(out=tmp_path, run=run)) + ["-q"]) == 0


def test_calibrate_report_figures_are_those_of_eascal_report(run, tmp_path):
    """``calibrate --report R --figures DIR`` writes the figures of its page,
    the same files ``eascal report --figures`` writes from its summary."""
    import shlex

    command = CAL + " --summary {out}/s.json --report {out}/r.html --figures {out}/f"
    assert main(shlex.split(command.format(out=tmp_path, run=run)) + ["-q"]) == 0
    assert main(["report", str(tmp_path / "s.json"), "--output", str(tmp_path / "r2.html"),
                 "--figures", str(tmp_path / "f2")]) == 0
    names = sorted(f.name for f in (tmp_path / "f").iterdir())
    assert names == sorted(f.name for f in (tmp_path / "f2").iterdir())
    assert "offsets_with_errors.png" in names and "offsets_with_errors.pdf" in names
    assert all((tmp_path / "f" / n).stat().st_size > 1000 for n in names)


def test_the_default_value_given_is_no_fault():
    """An option given at its default changes nothing, so it is not refused."""
    from eascal.cli.preflight import check_option_parents

    check_option_parents(argparse.Namespace(reject_sigma=None, reject_iterations=3))


def test_history_checks_its_runs_in_the_preflight_regression_duplicate_loop(tmp_path):
    """``eascal history`` had its own copy of the preflight's input loop; its
    checks are now :func:`eascal.cli.preflight.check_history`."""
    import inspect

    import eascal.cli.history
    from eascal.cli.preflight import check_history
    from eascal.errors import InputError

    assert "existing_input" not in inspect.getsource(eascal.cli.history)
    (tmp_path / "a.json").write_text("{}")
    args = argparse.Namespace(runs=[tmp_path / "a.json", tmp_path / "b.json"],
                              output=tmp_path / "h.csv", jumps=None, report=None)
    with pytest.raises(InputError, match="no such file"):
        check_history(args)
    assert not Path(args.output).exists()
