"""Fault matrix, verdict part (issue 12 item 5): ``eascal calibrate`` on runs
whose science fails, with and without ``--strict``.

Each row: the command line (``{run}``: a pre-modulated plane-front run of
``eascal simulate``, the paper's 10 × 10 grid; ``{noisy}``: 1 kHz of noise
per detector over a 10 µs readout, calibrated without a noise window;
``{out}``: an empty output folder), the expected exit code and a fragment of
what the command prints (stderr, or the stdout success line).
"""

import shlex

import pytest

from eascal.cli import main
from eascal.cli.exit_codes import EXIT_BAD_INPUT, EXIT_NOT_TRUSTED, EXIT_OK

CAL = "calibrate {run}/hits.parquet --geometry {run}/geometry.csv --output {out}/o.csv"
NOISY = "calibrate {noisy}/hits.parquet --geometry {noisy}/geometry.csv --output {out}/o.csv"

#: (command, exit code, fragment of the output)
CASES = [
    (f"{CAL} --strict", EXIT_OK, "verdict ok"),
    (f"{CAL} --max-passes 1", EXIT_OK,
     "eascal calibrate: warning: no convergence in 1 passes"),
    (f"{CAL} --max-passes 1 --strict", EXIT_NOT_TRUSTED,
     "eascal calibrate: failed: the offsets still move"),
    (f"{CAL} --premodulation auto --max-premodulation-steps 1 --strict", EXIT_NOT_TRUSTED,
     "eascal calibrate: warning: the pre-modulation step did not settle in 1 updates"),
    (f"{NOISY} --strict", EXIT_NOT_TRUSTED, "eascal calibrate: failed: the model does not fit"),
    (f"{NOISY}", EXIT_OK, "verdict failed"),
    # The window takes most of the noise out: still 7× the resolution, but the
    # offsets are within their floor (docs/method.md §11): a warning.
    (f"{NOISY} --noise-window 300 --strict", EXIT_NOT_TRUSTED,
     "eascal calibrate: warning: the model does not fit"),
    (f"{CAL} --strict --max-passes 0", EXIT_BAD_INPUT, "--max-passes"),
]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("faults_verdict")
    run, noisy = root / "run", root / "noisy"
    assert main(["simulate", "--output", str(run), "--events", "20000", "--jitter", "1",
                 "--harmonic", "1:0.05:0.3", "--seed", "5"]) == 0
    assert main(["simulate", "--output", str(noisy), "--events", "5000", "--grid",
                 "10x10:121.5", "--realistic", "--front", "plane", "--noise-rate", "1000",
                 "--readout-window", "10000", "--seed", "1"]) == 0
    return {"run": run, "noisy": noisy}


@pytest.mark.parametrize("command, code, fragment", CASES)
def test_verdict_fault(runs, tmp_path, capsys, command, code, fragment):
    capsys.readouterr()
    argv = shlex.split(command.format(out=tmp_path, **runs))
    assert main(argv) == code
    out, err = capsys.readouterr()
    assert fragment in out + err, out + err
    assert "Traceback" not in err
    if code == EXIT_BAD_INPUT:
        assert len(err.strip().splitlines()) == 1 and not (tmp_path / "o.csv").exists()
    else:
        # --strict says the result is not to be trusted; it still writes it,
        # with the verdict in the summary, for the diagnosis.
        assert (tmp_path / "o.csv").exists()
        lines = [line for line in err.splitlines() if line.startswith("eascal calibrate: ")]
        assert all(line.split(": ")[1] in ("warning", "failed") for line in lines), err


def test_each_window_has_its_verdict(runs, tmp_path, capsys):
    # Two windows split at the 10,000th event's time, each of 10⁴ showers: both ok.
    import json

    import numpy as np

    from eascal import io

    run = runs["run"]
    events = io.read_events(run / "truth_events.parquet")
    split = int(np.sort(events["timestamp_ns"])[10_000])
    summary = tmp_path / "s.json"
    argv = shlex.split(f"{CAL.format(out=tmp_path, run=run)} --events {run}/truth_events.parquet "
                       f"--window run --split-at {split} --summary {summary}")
    assert main(argv) == EXIT_OK, capsys.readouterr().err
    assert json.loads(summary.read_text())["windows"]["verdicts"] == ["ok", "ok"]
