"""Fault matrix, ``eascal report``: summaries it cannot draw, outputs it cannot write.

Each row of CASES is a command line (``{good}``: a folder with a valid
summary ``s.json`` and a plain file ``a_file``; ``{bad}``: the faulty
summaries the fixture writes, each lacking or spoiling one part; ``{out}``:
an empty output folder), the exit code and a fragment of the one line on
stderr. Every case also checks that nothing is written (no page, no figures
folder), that no input is changed and that no traceback reaches the user.
"""

import copy
import json

import pytest

from eascal.cli.exit_codes import EXIT_BAD_INPUT
from helpers import assert_refused

R = "report %s --output {out}/r.html"
GOOD = R % "{good}/s.json"

#: (command line, exit code, fragment of the one-line message)
CASES = [
    ("report {good}/s.json", EXIT_BAD_INPUT, "the following arguments are required: --output"),
    (GOOD + " --figures {good}/a_file", EXIT_BAD_INPUT, "--figures names a file"),
    (GOOD + " --figures {good}/a_file/figures", EXIT_BAD_INPUT, "is not a directory"),
    (GOOD + " --figures", EXIT_BAD_INPUT, "--figures: expected one argument"),
    (GOOD + " --figures {out}/r.html", EXIT_BAD_INPUT, "--figures and --output name the same path"),
    ("report {good}/s.json --output {out}/r.png", EXIT_BAD_INPUT, "its name must end in .html"),
    (R % "{good}" + " --figures {out}/f", EXIT_BAD_INPUT, "is a directory, expected a file"),
    (R % "{bad}/no_detectors.json" + " --figures {out}/f", EXIT_BAD_INPUT,
     "not an eascal summary: missing key 'detectors'"),
    (R % "{bad}/no_floor.json", EXIT_BAD_INPUT, "missing key 'statistical_floor_ns'"),
    (R % "{bad}/truth_short.json", EXIT_BAD_INPUT,
     "'truth.true_offsets_ns' must be a list of 2 values, one per detector"),
    (R % "{bad}/truth_plane.json", EXIT_BAD_INPUT, "missing key 'truth.characteristic_plane.b'"),
    (R % "{bad}/truth_no_angles.json", EXIT_BAD_INPUT, "missing key 'truth.space_angle_deg'"),
    (R % "{bad}/windows_shape.json", EXIT_BAD_INPUT,
     "'windows.offsets_ns' must be 2 lists (one per window) of 2 values"),
    (R % "{bad}/verdict_status.json", EXIT_BAD_INPUT, "'verdict.status' must be one of"),
    (R % "{bad}/corrupt.json", EXIT_BAD_INPUT, "corrupt.json: is not valid JSON"),
]

SUMMARY = {
    "characteristic_plane": {"a": 4e-3, "b": 7e-3, "sigma_a": 1e-3, "sigma_b": 1e-3,
                             "theta0_rad": 8.1e-3, "phi0_rad": 1.05},
    "premodulation": None, "passes": 3, "converged": True, "harmonics_before": [],
    "harmonics_after": [], "statistical_floor_ns": 0.1,
    "event_counts": {"total": 1000, "fitted": 990}, "detector_counts": {"ok": 2}, "config": {},
    "detectors": {"detector_id": [1, 2], "x": [0.0, 10.0], "y": [0.0, 0.0],
                  "offset_ns": [-0.5, 0.5], "sigma_ns": [0.1, 0.1]},
    "truth": {"rms_true_minus_found_ns": 0.1, "true_offsets_ns": [-0.45, 0.45],
              "characteristic_plane": {"a": 4e-3, "b": 7e-3, "theta0_rad": 8.1e-3, "phi0_rad": 1.05},
              "space_angle_deg": {"edges": [0.0, 1.0], "before": [5], "after": [5]}},
    "windows": {"start_ns": [0, 3_600_000_000_000], "offsets_ns": [[-0.5, 0.5], [-0.4, 0.4]]},
    "verdict": {"status": "ok", "reasons": []},
}


def spoiled(change):
    summary = copy.deepcopy(SUMMARY)
    change(summary)
    return summary


BAD = {
    "no_detectors.json": spoiled(lambda s: s.pop("detectors")),
    "no_floor.json": spoiled(lambda s: s.pop("statistical_floor_ns")),
    "truth_short.json": spoiled(lambda s: s["truth"].update(true_offsets_ns=[0.1])),
    "truth_plane.json": spoiled(lambda s: s["truth"]["characteristic_plane"].pop("b")),
    "truth_no_angles.json": spoiled(lambda s: s["truth"].pop("space_angle_deg")),
    "windows_shape.json": spoiled(lambda s: s["windows"].update(offsets_ns=[[0.0], [0.0]])),
    "verdict_status.json": spoiled(lambda s: s["verdict"].update(status="fine")),
}


@pytest.fixture
def folders(tmp_path):
    good, bad, out = tmp_path / "in" / "good", tmp_path / "in" / "bad", tmp_path / "out"
    for folder in (good, bad, out):
        folder.mkdir(parents=True)
    (good / "s.json").write_text(json.dumps(SUMMARY))
    (good / "a_file").write_text("not a folder")
    for name, summary in BAD.items():
        (bad / name).write_text(json.dumps(summary))
    (bad / "corrupt.json").write_text('{"passes": 3,')
    return {"good": good, "bad": bad, "out": out, "inputs": tmp_path / "in"}


def test_the_good_summary_renders(folders, capsys):
    """The rows fail for their fault alone: the summary they spoil renders."""
    from eascal.cli import main

    out = folders["out"]
    assert main(["report", str(folders["good"] / "s.json"), "--output", str(out / "r.html"),
                 "--figures", str(out / "f")]) == 0
    assert (out / "r.html").is_file() and (out / "f" / "offsets_found_vs_true.pdf").is_file()


@pytest.mark.parametrize("command, code, fragment", CASES)
def test_bad_report_input(folders, capsys, command, code, fragment):
    assert_refused(capsys, command, code, fragment, folders["out"], folders["inputs"],
                   good=folders["good"], bad=folders["bad"])
