"""The kernels' first compilation is announced, once, on stderr (eascal.progress.compile_note).

A command that runs kernels prints "compiling kernels (first run only)…"
when numba starts compiling the first of them, and their time at the end;
with numba's cache warm (every kernel loaded) it prints nothing of it, nor
under --quiet. The cold cache is an empty NUMBA_CACHE_DIR: numba then keeps
its cache there, the package's own is not touched.
"""

import io
import os
import subprocess
import sys

from numba import njit

from eascal.progress import COMPILING, compile_note


def _simulate(tmp_path, cache, *extra):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, "-m", "eascal.cli", "simulate", "--output",
                          str(tmp_path / "run"), "--overwrite", "--events", "200", *extra],
                         capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    return out.stderr


def test_a_cold_cache_is_announced_once_and_a_warm_one_not(tmp_path):
    cache = tmp_path / "numba-cache"
    cold = _simulate(tmp_path, cache)
    assert cold.count(COMPILING) == 1
    assert cold.count("kernels compiled in ") == 1
    assert any(cache.rglob("*.nbi"))
    warm = _simulate(tmp_path, cache)
    assert COMPILING not in warm and "kernels compiled" not in warm


def test_quiet_says_nothing_of_the_compilation(tmp_path):
    err = _simulate(tmp_path, tmp_path / "cold-again", "--quiet")
    assert err == ""


def test_the_note_follows_the_progress_mode():
    for enabled, lines in ((False, 0), (True, 2)):
        out = io.StringIO()
        with compile_note(enabled, file=out) as watch:
            njit(lambda x: 2 * x)(3.0)  # a new function: compiled, its callees within
        assert watch.kernels == 1 and watch.seconds > 0
        assert len(out.getvalue().splitlines()) == lines


def test_no_time_after_a_failure():
    # The error's one line is the run's last word: no "kernels compiled" after it.
    import pytest

    out = io.StringIO()
    with pytest.raises(ValueError), compile_note(True, file=out):
        njit(lambda x: x - 1)(3)
        raise ValueError("bad input")
    assert out.getvalue() == COMPILING + "\n"
