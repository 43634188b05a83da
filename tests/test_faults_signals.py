"""Faults: SIGINT and SIGTERM at instants spread over whole runs (docs/conventions.md §5).

Each row of ``SIGNAL_CASES`` is one case of the fault matrix: the command
line, the signal, the exit code and the fragment of the one line on stderr.
Every command is first run once to measure its duration T on this machine;
the signal is then sent at instants spread from the end of the
interpreter's own start-up to a little past T: during the imports, the
argument parsing, the reading, the numba kernels (loaded from the cache or
compiled), the passes, the writing, the commit and after the exit. Whatever
the instant, the rule of §5 holds:

- exit 130 (SIGINT) or 143 (SIGTERM), one line on stderr (after the lines of
  progress that came before the signal), no traceback;
- either no output at all ("no output written": the signal came before the
  commit), or every output complete ("… stand complete": it came during or
  after the renames of the commit, which a signal does not split);
- or exit 0 with every output complete and the result line on stdout: the
  run had ended before the signal came;
- never a temporary file (``.NAME.tmp-XXXXXXXX``) and never a process of the
  run's session alive afterwards.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from eascal import interrupts
from eascal.cli.exit_codes import EXIT_SIGINT, EXIT_SIGTERM
from eascal.io import atomic_outputs

#: What the console script runs (pyproject's [project.scripts]): the entry that
#: installs the handlers before any heavy import.
ENTRY = [sys.executable, "-c", "import sys; from eascal.cli.entry import main; sys.exit(main())"]
#: The lines of progress (eascal.progress) that may precede the interrupt's one line.
PROGRESS = ("calibrating: ", "reading hits: ", "simulating: ")
#: The run simulated once for the commands that read one, and each simulate.
SIMULATE = ["simulate", "--events", "2000", "--grid", "5x5:100", "--seed", "3"]
N_DETECTORS = 25

CALIBRATE = ["calibrate", "{run}/hits.parquet", "--geometry", "{run}/geometry.csv",
             "--output", "{out}/o.csv", "--summary", "{out}/s.json"]
OUT_OF_CORE = ["calibrate", "{run}/hits.parquet", "--geometry", "{run}/geometry.csv",
               "--output", "{out}/o.csv", "--out-of-core", "--chunk-hits", "10000"]
SIMULATE_INTO = [*SIMULATE, "--output", "{out}/run"]

#: (command line, signal, exit code, fragment of the one line, instants)
SIGNAL_CASES = [
    pytest.param(CALIBRATE, signal.SIGINT, EXIT_SIGINT, "interrupted (SIGINT)", 8,
                 id="calibrate-SIGINT"),
    pytest.param(CALIBRATE, signal.SIGTERM, EXIT_SIGTERM, "interrupted (SIGTERM)", 3,
                 id="calibrate-SIGTERM"),
    pytest.param(OUT_OF_CORE, signal.SIGINT, EXIT_SIGINT, "interrupted (SIGINT)", 4,
                 id="calibrate-out-of-core-SIGINT"),
    pytest.param(OUT_OF_CORE, signal.SIGTERM, EXIT_SIGTERM, "interrupted (SIGTERM)", 1,
                 id="calibrate-out-of-core-SIGTERM"),
    pytest.param(SIMULATE_INTO, signal.SIGINT, EXIT_SIGINT, "interrupted (SIGINT)", 4,
                 id="simulate-SIGINT"),
    pytest.param(SIMULATE_INTO, signal.SIGTERM, EXIT_SIGTERM, "interrupted (SIGTERM)", 1,
                 id="simulate-SIGTERM"),
]


def _fill(command, run: Path, out: Path) -> list[str]:
    return [word.format(run=run, out=out) for word in command]


def _living_in_session(session: int) -> list[str]:
    """The processes of ``session`` still alive (zombies are dead: here the
    VM's init may not reap an orphan at once)."""
    alive = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[3]) == session and fields[0] != "Z":
            alive.append(stat)
    return alive


def _run(command, *, cwd: Path, delay_s: float | None = None, signum=None):
    """Run the console script's entry with ``command``; the signal ``signum``
    after ``delay_s``. The exit code, stdout, stderr and the duration."""
    start = time.perf_counter()
    proc = subprocess.Popen([*ENTRY, *command], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    if delay_s is not None:
        time.sleep(max(0.0, delay_s - (time.perf_counter() - start)))
        proc.send_signal(signum)
    out, err = proc.communicate(timeout=300)
    duration = time.perf_counter() - start
    deadline = time.monotonic() + 10.0   # the session's children leave after the parent
    while _living_in_session(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _living_in_session(proc.pid), f"{command}: processes left behind"
    return proc.returncode, out, err, duration


def _outputs(command, out: Path) -> list[Path]:
    if command[0] == "simulate":
        run = out / "run"
        return [run / name for name in ("hits.parquet", "geometry.csv", "truth_offsets.csv",
                                        "truth_events.parquet")]
    return [out / "o.csv"] + ([out / "s.json"] if "--summary" in command else [])


def _assert_complete(outputs: list[Path]) -> None:
    import pyarrow.parquet as pq

    for path in outputs:
        assert path.is_file(), f"{path} missing from a complete set"
        if path.name == "o.csv":
            # a header and one row per detector: the file of a whole run
            assert len(path.read_text().splitlines()) == 1 + N_DETECTORS
        elif path.suffix == ".json":
            assert json.loads(path.read_text())["passes"] >= 1
        elif path.suffix == ".parquet":
            assert pq.read_metadata(path).num_rows > 0


def _temporaries(directory: Path) -> list[str]:
    return [p.name for p in directory.rglob(".*.tmp-*")]


@pytest.fixture(scope="module")
def timings(tmp_path_factory):
    """The simulated run, and the duration of each command on this machine:
    the start-up before the handlers (the entry imported in a bare
    interpreter) and each command's whole run (the second of two, the first
    having loaded or compiled the numba kernels; the streamed calibrate
    shares them)."""
    base = tmp_path_factory.mktemp("signals")
    start = time.perf_counter()
    subprocess.run([*ENTRY[:2], "import eascal.cli.entry"], check=True)
    ready = time.perf_counter() - start
    durations = {}
    for k in range(2):   # the second: with the kernels in numba's cache
        code, _, err, durations["simulate"] = _run([*SIMULATE, "--output", f"run{k}"], cwd=base)
        assert code == 0, err
    (base / "run1").rename(base / "run")
    for key, command in (("calibrate", CALIBRATE), ("calibrate", CALIBRATE),
                         ("out_of_core", OUT_OF_CORE)):
        out = base / f"measure-{key}"
        out.mkdir(exist_ok=True)
        code, _, err, durations[key] = _run(_fill(command, base / "run", out), cwd=base)
        assert code == 0, err
    return base, ready, durations


def _key(command) -> str:
    return ("simulate" if command[0] == "simulate"
            else "out_of_core" if "--out-of-core" in command else "calibrate")


@pytest.mark.parametrize("command, signum, code, fragment, n_instants", SIGNAL_CASES)
def test_signal_at_any_instant(timings, command, signum, code, fragment, n_instants):
    base, ready, durations = timings
    total = durations[_key(command)]
    # From the end of the start-up that precedes the handlers (with a margin
    # for this machine's load) to past the end of the run (1.15 T: after the
    # commit, and after the exit).
    first = 1.5 * ready
    instants = [first + (total * 1.15 - first) * (k + 0.5) / n_instants
                for k in range(n_instants)]
    if signum == signal.SIGINT:
        instants[0] = first   # the earliest instant: the heavy imports
    seen = set()
    for k, instant in enumerate(instants):
        out = base / f"{_key(command)}-{signum}-{k}"
        out.mkdir()
        filled = _fill(command, base / "run", out)
        rc, stdout, stderr, _ = _run(filled, cwd=base, delay_s=instant, signum=signum)
        where = f"signal at {instant:.2f} s of {total:.2f} s: exit {rc}, stderr {stderr!r}"
        assert "Traceback" not in stderr, where
        assert not _temporaries(out), where
        outputs = _outputs(filled, out)
        if rc == 0:
            # the run had ended: its outputs and its result line
            _assert_complete(outputs)
            assert stdout.strip(), where
            seen.add("finished")
            continue
        assert rc == code, where
        lines = [line for line in stderr.strip().splitlines() if not line.startswith(PROGRESS)]
        assert len(lines) == 1 and fragment in lines[0], where
        if lines[0].endswith("no output written"):
            assert not any(p.exists() for p in outputs), where
            assert [p.name for p in out.rglob("*") if p.is_file()] == [], where
            seen.add("nothing")
        else:
            assert "stand complete" in lines[0], where
            _assert_complete(outputs)
            seen.add("complete")
    # At least one instant fell inside the run (so that the sweep tested
    # something), whatever the machine's load did to the others.
    assert "nothing" in seen, seen


# The rule of the commit, in process (atomic_outputs under installed handlers).

@pytest.fixture
def handlers():
    """The command's handlers installed in this process, restored afterwards."""
    previous = {s: signal.getsignal(s) for s in interrupts.SIGNALS}
    interrupts.install()
    yield
    interrupts.install()   # forgets what the test received and wrote
    for s, h in previous.items():
        signal.signal(s, h)


def _deliver(signum) -> None:
    """Send ``signum`` to this process and let its Python handler run."""
    os.kill(os.getpid(), signum)
    for _ in range(10**6):
        pass


def test_signal_swallowed_by_a_library_publishes_nothing(tmp_path, handlers):
    # The bug: pyarrow's to_numpy imports pandas lazily and swallows a
    # KeyboardInterrupt raised during that import; the run went on and
    # wrote everything with exit 0.
    targets = [tmp_path / "o.csv", tmp_path / "s.json"]
    with pytest.raises(interrupts.Interrupted):
        with atomic_outputs(targets) as temps:
            for temp in temps:
                temp.write_text("x")
            try:
                _deliver(signal.SIGINT)
            except KeyboardInterrupt:
                pass          # what the library did
    assert list(tmp_path.iterdir()) == []


def test_signal_during_the_renames_leaves_every_output(tmp_path, handlers, monkeypatch):
    import eascal.io.atomic as atomic

    replace = os.replace

    def replace_then_signal(src, dst):
        replace(src, dst)
        _deliver(signal.SIGTERM)   # between the first and the second rename

    monkeypatch.setattr(atomic.os, "replace", replace_then_signal)
    targets = [tmp_path / "o.csv", tmp_path / "s.json"]
    with pytest.raises(interrupts.Interrupted) as err:
        with atomic_outputs(targets) as temps:
            for temp, text in zip(temps, ("offsets", "summary")):
                temp.write_text(text)
    assert err.value.signum == signal.SIGTERM
    assert [t.read_text() for t in targets] == ["offsets", "summary"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.csv", "s.json"]
    assert interrupts.written() == [str(t) for t in targets]


def test_keyboardinterrupt_exits_130_not_1(tmp_path):
    # The bug: an interrupt was exit 1, like an internal error; a shell or a
    # batch system tells a Ctrl-C from a failure by 130 (143 for SIGTERM).
    from eascal.cli import interrupted

    assert interrupted("eascal calibrate", KeyboardInterrupt()) == EXIT_SIGINT
    assert interrupted("eascal calibrate", interrupts.Interrupted(signal.SIGTERM)) == EXIT_SIGTERM


def test_a_signal_inside_a_finalizer_prints_nothing_and_still_ends_the_run():
    # Regression: a SIGINT that came while a finalizer ran (llvmlite's
    # objects' __del__, while numba compiles) printed Python's "Exception
    # ignored in … Traceback" before the run's one line.
    code = "\n".join([
        "import os, signal, sys",
        "from eascal import interrupts",
        "interrupts.install()",
        "class Slow:",
        "    def __del__(self):",
        "        os.kill(os.getpid(), signal.SIGINT)",
        "        for _ in range(10**6): pass",
        "Slow()",
        "try:",
        "    interrupts.check()",
        "except interrupts.Interrupted as err:",
        "    sys.exit(f'ended by {err.name}')",
    ])
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stderr == "ended by SIGINT\n", done.stderr


def test_a_file_left_open_by_a_cut_import_is_not_a_users_warning(capsys, monkeypatch):
    # Regression: a SIGINT that cut pandas' import short left a .pyc open,
    # and the command printed Python's ResourceWarning beside its one line.
    import argparse

    from eascal import cli

    def run(args):
        import warnings

        warnings.warn("unclosed file <_io.BufferedReader name='x.pyc'>", ResourceWarning)
        warnings.warn("a warning for the user")
        return 0

    class Parser:
        def parse_args(self, argv):
            return argparse.Namespace(command="demo", run=run)

    monkeypatch.setattr(cli, "build_parser", lambda command=None: Parser())
    assert cli.main(["demo"]) == 0
    assert capsys.readouterr().err == "eascal: warning: a warning for the user\n"
