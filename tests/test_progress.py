"""Progress of the long commands (eascal.progress): lines off a terminal, a
bar with a total and an ETA on one, nothing with --quiet, stdout unchanged."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import pytest

from eascal import ArrayGeometry, SimulationConfig, io, simulate
from eascal.progress import AUTO, COMPILING, ProgressLines, progress_bar

ENTRY = [sys.executable, "-c", "import sys; from eascal.cli.entry import main; sys.exit(main())"]
#: A pass line, as ProgressLines writes it for the calibration's bar.
PASS_LINE = re.compile(r"^calibrating: pass (\d+)/(\d+), largest change \S+ ns, "
                       r"RMS change \S+ ns, \d+\.\d s$")
#: The result line's wall time: the one part of stdout that differs from run to run.
WALL_TIME = re.compile(r"\d+\.\d s")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A small simulated run, written by the command (quietly)."""
    base = tmp_path_factory.mktemp("progress")
    done = subprocess.run([*ENTRY, "simulate", "--output", str(base / "run"), "--events", "3000",
                           "--grid", "5x5:100", "--seed", "2", "--quiet"],
                          capture_output=True, text=True)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    return base


def _progress(stderr: str) -> str:
    """stderr without the kernels' compilation note (a cold numba cache only)."""
    return "".join(line for line in stderr.splitlines(keepends=True)
                   if not line.startswith((COMPILING, "kernels compiled in ")))


def _calibrate(base, *extra):
    out = base / "o.csv"
    return subprocess.run([*ENTRY, "calibrate", str(base / "run" / "hits.parquet"),
                           "--geometry", str(base / "run" / "geometry.csv"), "--output",
                           str(out), "--tolerance", "1e-6", *extra],
                          capture_output=True, text=True)


def test_pass_lines_off_a_terminal_and_none_with_quiet(run):
    loud, quiet = _calibrate(run), _calibrate(run, "--quiet")
    assert loud.returncode == quiet.returncode == 0, loud.stderr + quiet.stderr
    passes = [PASS_LINE.match(line) for line in _progress(loud.stderr).splitlines()]
    assert passes and all(passes), loud.stderr
    # one line per update of the offsets, counting up to at most --max-passes (50)
    numbers = [int(m.group(1)) for m in passes]
    assert numbers == sorted(numbers) and {int(m.group(2)) for m in passes} == {50}
    assert int(re.search(r"in (\d+) passes", loud.stdout).group(1)) >= numbers[-1]
    assert quiet.stderr == ""
    # stdout, which scripts parse, is the same with or without progress
    assert WALL_TIME.sub("", loud.stdout) == WALL_TIME.sub("", quiet.stdout)
    assert loud.stdout.count("\n") == 1 and "calibrating:" not in loud.stdout


def test_simulate_reports_its_stage_and_quiet_silences_it(tmp_path):
    args = ["simulate", "--events", "200", "--grid", "3x3:50", "--seed", "1", "--output"]
    loud = subprocess.run([*ENTRY, *args, str(tmp_path / "a")], capture_output=True, text=True)
    quiet = subprocess.run([*ENTRY, *args, str(tmp_path / "b"), "--quiet"],
                           capture_output=True, text=True)
    assert loud.returncode == quiet.returncode == 0
    assert _progress(loud.stderr) == "simulating: 200 events on 9 detectors\n"
    assert quiet.stderr == ""
    assert WALL_TIME.sub("", loud.stdout).replace("/a/", "/b/") == \
        WALL_TIME.sub("", quiet.stdout)


def test_bar_with_total_and_eta_on_a_terminal(run):
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    # a terminal of 24 × 100 (a new pty has 0 columns, where tqdm draws nothing)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    try:
        proc = subprocess.Popen([*ENTRY, "calibrate", str(run / "run" / "hits.parquet"),
                                 "--geometry", str(run / "run" / "geometry.csv"), "--output",
                                 str(run / "tty.csv"), "--max-passes", "7"],
                                stdout=subprocess.DEVNULL, stderr=slave)
        os.close(slave)
        seen = b""
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:       # the child closed the terminal: EIO
                break
            if not chunk:
                break
            seen += chunk
        proc.wait(timeout=120)
    finally:
        os.close(master)
    text = seen.decode(errors="replace")
    assert proc.returncode == 0, text
    # tqdm's bar: the total is --max-passes, the ETA follows '<' in [elapsed<eta]
    assert re.search(r"calibrating: .*\| ?\d/7 \[\d\d:\d\d<", text), text
    assert "calibrating: pass" not in text    # no plain lines on a terminal


def test_reading_lines_name_rows_total_and_rate(tmp_path, monkeypatch, capsys):
    import eascal.io.chunks as chunks

    geometry = ArrayGeometry.square_grid(3, side=30.0)
    sim = simulate(geometry, SimulationConfig(n_events=500, seed=4))
    path = tmp_path / "hits.parquet"
    # Several row groups (the reader counts whole row groups) and chunks, and
    # a line at every one (the interval made 0 s for the test).
    io.write_hits(sim.hits, geometry, path, row_group_size=1000)
    monkeypatch.setattr(chunks, "_READ_CHUNK_HITS", 1000)
    monkeypatch.setattr(chunks, "LINE_EVERY_S", 0.0)
    hits = io.read_hits(path, geometry, progress=AUTO)
    lines = capsys.readouterr().err.splitlines()
    total = sim.hits.n_hits
    assert hits.n_hits == total and len(lines) >= 2
    pattern = re.compile(rf"^reading hits: ([\d,]+)/{total:,} hits \((\d+)%\), \S+ hits/s, "
                         r"\d+\.\d s$")
    counts = [int(pattern.match(line).group(1).replace(",", "")) for line in lines]
    assert counts == sorted(counts) and counts[-1] == total
    # Without progress (the library's default): nothing.
    io.read_hits(path, geometry)
    assert capsys.readouterr().err == ""


def test_reading_lines_come_at_most_every_interval(capsys):
    # 1000 updates in well under the interval: no line at all, not one per chunk.
    lines = ProgressLines("reading hits", total=10**6, unit="hits", every_s=5.0)
    start = time.perf_counter()
    for _ in range(1000):
        lines.update(1000)
    assert time.perf_counter() - start < 5.0
    assert capsys.readouterr().err == ""


def test_convert_reports_the_hits_converted(tmp_path, monkeypatch, capsys):
    import eascal.io.convert as convert_module

    geometry = ArrayGeometry.square_grid(3, side=30.0)
    sim = simulate(geometry, SimulationConfig(n_events=300, seed=6))
    src = tmp_path / "hits.parquet"
    io.write_hits(sim.hits, geometry, src)
    monkeypatch.setattr(convert_module, "LINE_EVERY_S", 0.0)
    done = convert_module.convert(src, tmp_path / "hits.csv", geometry, chunk_hits=500,
                                  progress=AUTO)
    lines = capsys.readouterr().err.splitlines()
    assert done.n_hits == sim.hits.n_hits and lines
    assert lines[-1].startswith(f"converting hits: {done.n_hits:,}/{done.n_hits:,} hits (100%)")


def test_disabled_and_legacy_modes_print_nothing_off_a_terminal(capsys):
    for enabled in (False, None):
        bar = progress_bar("calibrating", total=3, unit="pass", enabled=enabled)
        bar.update(1)
        bar.set_postfix({"largest change": "1 ns"})
        bar.close()
    assert capsys.readouterr().err == ""
