"""``eascal calibrate DIR --workers 2`` on the 10⁹-hit dataset of bench/out_of_core.py: time and memory.

Reproduces README.md ("Data larger than memory, and clusters") and bench/README.md ("Out of
core"): "with --workers 2 (persisted: ~13 GB over the two workers) in 121 s". The dataset is
the one bench/out_of_core.py writes (the paper's 10 × 10 array, each detector hit with
probability 0.8, one set of 3 ns offsets, files of 2·10⁷ hits), made by its ``generate``, or
an existing one given with ``--reuse``. The script runs the command line as a user does,

    eascal calibrate DIR --geometry DIR-geometry.csv --output O.csv --summary S.json --workers 2

in a child process, and samples every 0.2 s the summed RSS of that process and all its
descendants (the client, the nannies and the Dask workers). It prints the calibration's wall
time (``wall_time_s`` of the summary: the passes, the cluster already started), the wall time
of the whole command, the passes, the peak summed RSS, and RMS(true − found) beside the floor.
``--out-of-core`` also times ``eascal calibrate DIR --out-of-core`` on the same files
(bench/README.md: 150 s, peak RSS 563 MiB).

Run::

    .venv/bin/python studies/dask_workers.py                      # 10⁹ hits: ~9 GB written, ~13 GB of RAM, ~7 min
    .venv/bin/python studies/dask_workers.py --hits 4e7           # quick check (~1 min)
    .venv/bin/python bench/out_of_core.py --hits 1e9 --dir D --keep
    .venv/bin/python studies/dask_workers.py --reuse D/eascal-ooc-*/hits-1e+09

Needs ``pip install 'eascal[dask]'``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BENCH_DIR = Path(__file__).resolve().parent.parent / "bench"


def run_and_sample(cmd: list[str]) -> tuple[float, int, subprocess.CompletedProcess]:
    """Run ``cmd``; return its wall time, the peak summed RSS of its process
    tree (bytes) and the finished process."""
    import psutil  # a dependency of dask.distributed

    start = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    root = psutil.Process(child.pid)
    peak = 0
    while child.poll() is None:
        total = 0
        try:
            procs = [root] + root.children(recursive=True)
        except psutil.NoSuchProcess:
            break
        for proc in procs:
            try:
                total += proc.memory_info().rss
            except psutil.NoSuchProcess:
                pass
        peak = max(peak, total)
        time.sleep(0.2)
    out, err = child.communicate()
    return (time.perf_counter() - start, peak,
            subprocess.CompletedProcess(cmd, child.returncode, out, err))


def true_offsets(n_detectors: int) -> np.ndarray:
    """The offsets bench/out_of_core.py puts into every file."""
    sys.path.insert(0, str(BENCH_DIR))
    from out_of_core import SEED

    from eascal.sim.simulation import draw_offsets

    return draw_offsets(n_detectors, 3.0, "gaussian", SEED)


def calibrate_cli(directory: Path, options: list[str], label: str, work: Path) -> None:
    geometry_csv = directory.parent / f"{directory.name}-geometry.csv"
    summary = work / f"summary-{label}.json"
    cmd = [sys.executable, "-m", "eascal.cli", "calibrate", str(directory),
           "--geometry", str(geometry_csv), "--output", str(work / f"offsets-{label}.csv"),
           "--summary", str(summary), *options]
    wall, peak, done = run_and_sample(cmd)
    if done.returncode != 0:
        sys.stderr.write(done.stderr)
        raise SystemExit(f"{' '.join(cmd)} exited with {done.returncode}")
    s = json.loads(summary.read_text())
    found = np.array([np.nan if v is None else v for v in s["detectors"]["offset_ns"]])
    ok = np.array(s["detectors"]["status"]) == "ok"
    d = true_offsets(found.size)[ok] - found[ok]
    d -= d.mean()
    print(f"{label:>12}: calibration {s['wall_time_s']:.0f} s for {s['passes']} passes, "
          f"{wall:.0f} s for the whole command; peak RSS {peak / 1e9:.2f} GB summed over the "
          f"process and its children; {s['inputs']['n_hits']:.3e} hits; "
          f"RMS(true - found) {np.sqrt(np.mean(d ** 2)):.4f} ns, floor "
          f"{s['statistical_floor_ns']['total']:.4f} ns", flush=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hits", type=float, default=1e9, help="hits of the dataset (default 1e9)")
    p.add_argument("--workers", type=int, default=2, help="Dask workers (default 2)")
    p.add_argument("--out-of-core", action="store_true",
                   help="also time 'eascal calibrate DIR --out-of-core' on the same files")
    p.add_argument("--reuse", type=Path, default=None,
                   help="a dataset directory written by bench/out_of_core.py --keep")
    p.add_argument("--dir", type=Path, default=None, help="where to write the dataset")
    p.add_argument("--keep", action="store_true", help="keep the dataset")
    args = p.parse_args(argv)

    base = Path(tempfile.mkdtemp(prefix="eascal-dask-", dir=args.dir))
    try:
        if args.reuse is not None:
            directory = args.reuse
        else:
            sys.path.insert(0, str(BENCH_DIR))
            from out_of_core import generate

            directory = base / f"hits-{args.hits:.0e}"
            gen = generate(directory, int(args.hits))
            print(f"dataset: {gen['hits']:.3e} hits in {gen['files']} files, "
                  f"{gen['bytes_on_disk'] / 1e9:.2f} GB, written in {gen['generate_s']:.0f} s "
                  f"→ {directory}", flush=True)
        calibrate_cli(directory, ["--workers", str(args.workers)], f"--workers {args.workers}",
                      base)
        if args.out_of_core:
            calibrate_cli(directory, ["--out-of-core"], "--out-of-core", base)
    finally:
        if args.keep:
            print(f"kept {base}")
        else:
            shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
