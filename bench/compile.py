"""First-run compile: a command in a fresh process with numba's cache empty, then warm.

numba compiles each kernel on its first call and caches the machine code on
disk (``cache=True``), keyed by the kernel's source file (path and
modification time). A fresh install pays the compilation once; every later
run loads the cache. Each figure here is one command as a user runs it
(``python -m eascal.cli …``, spawn to exit) twice, side by side in the same
run: first with ``NUMBA_CACHE_DIR`` an empty temporary directory (numba
writes and reads its cache there instead of beside the sources: the cold
cache of a fresh install, without touching the package's own), then again
with the same directory (the warm cache). The cold run's stderr holds the
command's "compiling kernels (first run only)…" line; the warm one must not.

Alone::

    .venv/bin/python bench/compile.py [--small]
    .venv/bin/python bench/compile.py --kernels -- calibrate HITS --geometry G --output O

``--kernels`` runs one command cold in this process and lists, per kernel,
its specialisations (signatures) and the time spent compiling each, its
callees' excluded (the parallel ones marked): what a first run pays for.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from eascal.progress import COMPILING

#: The commands timed by ``make bench``: calibrate on a small simulated run
#: (the kernels of a default calibration), simulate (the simulator's).
EVENTS = 20_000
#: The small mode's (tests/test_bench.py): simulate alone, a few seconds cold.
SMALL_EVENTS = 200


def _process(argv: list[str], cache_dir: str, cwd: str) -> dict:
    """Wall time of a fresh ``eascal`` process, spawn to exit, with numba's
    cache in ``cache_dir``; whether it announced a compilation."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "eascal.cli", *argv], capture_output=True,
                         text=True, env=env, cwd=cwd)
    seconds = time.perf_counter() - t
    if out.returncode != 0:
        raise RuntimeError(f"eascal {' '.join(argv)} failed: {out.stderr.strip()}")
    return {"seconds": seconds, "announced": COMPILING in out.stderr}


def cold_and_warm(argv: list[str], cwd: str) -> dict:
    """``argv`` with an empty cache, then with the cache the first run left."""
    with tempfile.TemporaryDirectory(prefix="eascal-numba-cache-") as cache:
        cold = _process(argv, cache, cwd)
        warm = _process(argv, cache, cwd)
        n_files = sum(len(files) for _, _, files in os.walk(cache))
    return {"argv": argv, "cold_s": cold["seconds"], "warm_s": warm["seconds"],
            "ratio": cold["seconds"] / warm["seconds"], "cache_files": n_files,
            "cold_announced": cold["announced"], "warm_announced": warm["announced"]}


def run(small: bool = False, progress=lambda message: None) -> dict:
    """The cold and warm runs of each command (simulate; and calibrate
    unless ``small``), in a temporary directory."""
    events = SMALL_EVENTS if small else EVENTS
    out = {}
    with tempfile.TemporaryDirectory(prefix="eascal-bench-compile-") as d:
        # Not --quiet: the cold run's stderr must hold the compilation's line.
        simulate = ["simulate", "--output", "run", "--overwrite", "--events", str(events)]
        progress(f"first-run compile: eascal simulate --events {events}, cold then warm")
        out["simulate"] = cold_and_warm(simulate, d)
        if not small:
            progress("first-run compile: eascal calibrate, cold then warm")
            out["calibrate"] = cold_and_warm(["calibrate", "run/hits.parquet", "--geometry",
                                              "run/geometry.csv", "--output", "o.csv"], d)
    return out


def kernel_profile(command: list[str]) -> dict:
    """Run ``eascal COMMAND`` in this process, timing every kernel's
    compilation or cache load: {kernel: [(signature, compiled, seconds), …]},
    seconds excluding the kernels it compiled within (its callees)."""
    import numba.core.dispatcher as nd

    from eascal.cli import main as eascal_main

    records, stack, original = [], [], nd.Dispatcher.compile

    def timed(self, sig):
        misses, n_before = sum(self._cache_misses.values()), len(self.overloads)
        t = time.perf_counter()
        stack.append(0.0)
        try:
            return original(self, sig)
        finally:
            dt, inner = time.perf_counter() - t, stack.pop()
            if stack:
                stack[-1] += dt
            if len(self.overloads) > n_before:
                name = f"{self.py_func.__module__}.{self.py_func.__qualname__}"
                if self.targetoptions.get("parallel"):
                    name += " (parallel)"
                records.append((name, str(sig), sum(self._cache_misses.values()) > misses,
                                dt - inner))

    nd.Dispatcher.compile = timed
    try:
        t = time.perf_counter()
        code = eascal_main(command, progress_lines=True)
        wall = time.perf_counter() - t
    finally:
        nd.Dispatcher.compile = original
    kernels = {}
    for name, sig, compiled, seconds in records:
        kernels.setdefault(name, []).append((sig, compiled, seconds))
    return {"code": code, "wall_s": wall, "kernels": kernels}


def _print_profile(out: dict) -> None:
    rows = sorted(out["kernels"].items(), key=lambda kv: -sum(s for _, _, s in kv[1]))
    compiled = [s for v in out["kernels"].values() for _, c, s in v if c]
    print(f"wall {out['wall_s']:.1f} s, exit {out['code']}: {len(compiled)} specialisations "
          f"compiled in {sum(compiled):.1f} s")
    for name, sigs in rows:
        how = "compiled" if all(c for _, c, _ in sigs) else "loaded"
        print(f"{sum(s for _, _, s in sigs):7.2f} s  {len(sigs)} sig  {how:8s}  {name}")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--kernels" in argv:  # the rest is the command (after an optional "--")
        command = argv[argv.index("--kernels") + 1:]
        _print_profile(kernel_profile(command[1:] if command[:1] == ["--"] else command))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--small", action="store_true", help="simulate only, 200 showers")
    parser.add_argument("--kernels", metavar="COMMAND", help="profile the kernels of one eascal "
                        "command in this process (with NUMBA_CACHE_DIR an empty directory: cold)")
    args = parser.parse_args(argv)
    out = run(args.small, progress=lambda m: print(m, file=sys.stderr, flush=True))
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
