"""Reading hits from Parquet: eascal against pyarrow's own read, as fresh processes.

Rows 5a-5c of ``bench/run.py`` (see bench/README.md), or alone::

    .venv/bin/python bench/read.py HITS.parquet GEOMETRY.csv [--repeats N]

- 5a/5b: :func:`eascal.io.read_hits` (every check of the data contract and
  of the file's integrity) over ``pyarrow.parquet.read_table`` (no check) of
  the same file, on a file written by plain ``pq.write_table`` defaults (5a)
  and by ``eascal.io.write_hits`` (5b, with page checksums); targets ≤ 1.2.
- 5c: ``eascal calibrate HITS --geometry G`` end to end (interpreter start,
  imports, read, calibration, outputs) over a process that only runs
  ``read_table``, both timed from spawn to exit; target ≤ 1.6.

Each figure is the best of N fresh processes, eascal and pyarrow
interleaved (so that a busy neighbour slows both alike), as a ratio. In a
read worker (``--worker``) the one-time costs are paid before the clock
starts: eascal's numba kernels are loaded from their on-disk cache by a
tiny read, pyarrow's pandas (which ``read_table`` imports) is imported; the peak
RSS is that of the process (``resource.getrusage``), the file in the page
cache.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent

#: Fresh processes per figure (the best is kept).
REPEATS = 3
TARGET_READ_RATIO = 1.2
TARGET_CALIBRATE_RATIO = 1.6


def _peak_rss() -> int:
    """Peak RSS of this process in bytes (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def worker(reader: str, path: str, geometry_csv: str) -> dict:
    """Time one read of ``path`` in this (fresh) process: ``reader`` is
    ``"pyarrow"`` or ``"eascal"``. Returns seconds, peak RSS and hits."""
    if reader == "pyarrow":
        import pyarrow.parquet as pq

        # read_table imports pandas on first use (for the pandas metadata of a
        # file): 0.25-0.8 s here, which is no reading; imported before the clock.
        try:
            import pandas  # noqa: F401
        except ImportError:  # pragma: no cover - pyarrow reads without it
            pass
        start = time.perf_counter()
        table = pq.read_table(path)
        seconds = time.perf_counter() - start
        return {"seconds": seconds, "peak_rss": _peak_rss(), "n_hits": table.num_rows}
    import numpy as np

    from eascal.hits import Hits
    from eascal.io import read_geometry, read_hits, write_hits

    geometry = read_geometry(geometry_csv)
    with tempfile.TemporaryDirectory() as tmp:  # load the kernels: not the read's cost
        warm = Path(tmp) / "warm.parquet"
        write_hits(Hits(np.array([0, 1]), np.zeros(1, np.int32), np.zeros(1), np.array([1])),
                   geometry, warm)
        read_hits(warm, geometry)
    start = time.perf_counter()
    hits = read_hits(path, geometry)
    seconds = time.perf_counter() - start
    return {"seconds": seconds, "peak_rss": _peak_rss(), "n_hits": hits.n_hits}


def _read_in_process(reader: str, path: Path, geometry_csv: Path) -> dict:
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", reader,
                          str(path), str(geometry_csv)], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"bench/read.py --worker {reader} failed:\n{out.stderr}")
    return json.loads(out.stdout)


def _process_seconds(argv: list[str]) -> float:
    """Wall time of a fresh process, from spawn to exit."""
    start = time.perf_counter()
    out = subprocess.run(argv, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed:\n{out.stderr}")
    return seconds


def compare_reads(path: Path, geometry_csv: Path, repeats: int = REPEATS) -> dict:
    """read_hits against read_table on ``path``: best of ``repeats`` each, interleaved."""
    runs = {"pyarrow": [], "eascal": []}
    for _ in range(repeats):
        for reader in runs:
            runs[reader].append(_read_in_process(reader, path, geometry_csv))
    best = {reader: min(r["seconds"] for r in rs) for reader, rs in runs.items()}
    peak = {reader: max(r["peak_rss"] for r in rs) for reader, rs in runs.items()}
    return {"eascal_s": best["eascal"], "pyarrow_s": best["pyarrow"],
            "ratio": best["eascal"] / best["pyarrow"], "eascal_peak_rss": peak["eascal"],
            "pyarrow_peak_rss": peak["pyarrow"], "n_hits": runs["eascal"][0]["n_hits"],
            "file_bytes": path.stat().st_size, "repeats": repeats,
            "eascal_all_s": [r["seconds"] for r in runs["eascal"]],
            "pyarrow_all_s": [r["seconds"] for r in runs["pyarrow"]]}


def compare_calibrate(path: Path, geometry_csv: Path, repeats: int = REPEATS) -> dict:
    """``eascal calibrate`` end to end against a process that runs read_table,
    both from spawn to exit: best of ``repeats`` each, interleaved."""
    read_argv = [sys.executable, "-c",
                 f"import pyarrow.parquet as pq; pq.read_table({str(path)!r})"]
    with tempfile.TemporaryDirectory(prefix="eascal-bench-") as tmp:
        def calibrate_argv(k: int) -> list[str]:
            return [sys.executable, "-m", "eascal.cli", "calibrate", str(path), "--geometry",
                    str(geometry_csv), "--output", str(Path(tmp) / f"offsets{k}.csv"), "-q"]

        _process_seconds(calibrate_argv(-1))  # fills the numba caches if they are cold
        runs = {"pyarrow": [], "eascal": []}
        for k in range(repeats):
            runs["pyarrow"].append(_process_seconds(read_argv))
            runs["eascal"].append(_process_seconds(calibrate_argv(k)))
    return {"eascal_s": min(runs["eascal"]), "pyarrow_s": min(runs["pyarrow"]),
            "ratio": min(runs["eascal"]) / min(runs["pyarrow"]), "repeats": repeats,
            "eascal_all_s": runs["eascal"], "pyarrow_all_s": runs["pyarrow"]}


def _to_stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def run(hits, geometry, repeats: int = REPEATS, progress=_to_stderr) -> dict:
    """Figures 5a-5c on ``hits``: written once by plain pyarrow defaults and
    once by eascal, in a temporary directory deleted afterwards.

    Returns ``{"plain": …, "eascal_file": …}`` of :func:`compare_reads` and
    ``{"calibrate": …}`` of :func:`compare_calibrate`; ``progress`` gets a
    line before each step."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from eascal.io import write_geometry, write_hits
    from eascal.io.formats import event_of_rows, file_detector_ids

    with tempfile.TemporaryDirectory(prefix="eascal-bench-") as tmp:
        plain, written = Path(tmp) / "plain.parquet", Path(tmp) / "eascal.parquet"
        geometry_csv = Path(tmp) / "geometry.csv"
        write_geometry(geometry, geometry_csv)
        progress("writing the hits with plain pyarrow defaults and with eascal")
        table = pa.table({"event_id": event_of_rows(hits, 0, hits.n_hits),
                          "detector_id": file_detector_ids(geometry)[hits.detector_index],
                          "time_ns": hits.time_ns})
        pq.write_table(table, plain)
        del table
        write_hits(hits, geometry, written)
        progress(f"read_hits vs read_table, fresh processes, best of {repeats}")
        out = {"plain": compare_reads(plain, geometry_csv, repeats),
               "eascal_file": compare_reads(written, geometry_csv, repeats)}
        progress(f"eascal calibrate vs read_table, fresh processes, best of {repeats}")
        out["calibrate"] = compare_calibrate(plain, geometry_csv, repeats)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("hits", type=Path)
    parser.add_argument("geometry", type=Path)
    parser.add_argument("--repeats", type=int, default=REPEATS)
    parser.add_argument("--worker", choices=("pyarrow", "eascal"), help=argparse.SUPPRESS)
    parser.add_argument("--no-calibrate", action="store_true",
                        help="time the reads only")
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker, str(args.hits), str(args.geometry))))
        return 0
    out = {"read": compare_reads(args.hits, args.geometry, args.repeats)}
    if not args.no_calibrate:
        out["calibrate"] = compare_calibrate(args.hits, args.geometry, args.repeats)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
