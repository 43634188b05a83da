"""Out-of-core calibration: a dataset far larger than a chunk, streamed each pass.

Usage::

    .venv/bin/python bench/out_of_core.py --hits 1e9      # the 10⁹-hit run (~9 GB on disk)
    .venv/bin/python bench/out_of_core.py --small         # bounded memory, 10⁶ and 10⁷ hits

The dataset is the paper's Sec. 3.1 scenario (10 × 10 detectors on
40 × 40 m², every detector hit, 1 ns jitter, one set of true offsets),
simulated file by file with ``eascal.sim.simulation.simulate`` (seed + file
number, event ids consecutive across files) and written with
``eascal.io.write_hits`` as ``part-NNNNN.parquet`` into a temporary
directory (``--dir`` to choose where), deleted at the end (``--keep`` to
keep it). Each calibration runs in a fresh process (``--worker``), so that its
peak RSS (VmHWM) is that of the calibration alone: the numba kernels are
loaded by a tiny in-memory calibration first, then VmHWM is reset
(``/proc/self/clear_refs``, bench/measure.py) and ``calibrate(ParquetSource(DIR,
geometry, chunk_hits=N), geometry, CalibrationConfig())`` timed.

``--cache`` compares, on the same dataset in the same run, the time per pass
cold (``--no-cache``: every pass reads and checks the Parquet files, whole
row groups through the validation kernel), cold through the batch reader
(``--batch-reader``: record batches checked in Python and the chunker, as
:func:`eascal.io.iter_hits` read Parquet before; its baseline) and with the
columnar cache (:mod:`eascal.io.hits_cache`): a first run that writes it while
it reads, and a second run, in a fresh process, that reads only the cache;
on the files as ``eascal.io.write_hits`` writes them and on a copy rewritten
by plain ``pyarrow.parquet.write_table`` (its defaults: one 2**20-row group
per ~10⁶ rows, snappy), as a user's own tools would write them. The offsets of
all runs must be the same bits. ``--data DIR`` runs on a directory of
Parquet files of the paper's geometry (``eascal simulate``'s hits file, for
one) instead of generating one.

``--small`` calibrates a 10⁶-hit and a 10⁷-hit dataset with the same chunk
size and checks that the peak RSS above the start grows by less than
``--tolerance`` (default 25 %) of the larger dataset's hit bytes, i.e. that it
is set by the chunk, not by the dataset (it prints both and the ratio).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

BENCH_DIR = Path(__file__).resolve().parent
#: Hits per file of the generated dataset (2·10⁷: 2·10⁵ showers of 100 hits).
FILE_HITS = 20_000_000
SEED = 20070101


def progress(message: str) -> None:
    print(f"[out_of_core {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def generate(directory: Path, n_hits: int, file_hits: int = FILE_HITS,
             hit_probability: float = 0.8) -> dict:
    """Write about ``n_hits`` hits of the paper's scenario (each detector hit
    with ``hit_probability``) into ``directory``."""
    from eascal import io
    from eascal.sim.scenarios import paper_config, paper_geometry
    from eascal.sim.simulation import draw_offsets, simulate

    geometry = paper_geometry()
    nd = geometry.n_detectors
    offsets = draw_offsets(nd, 3.0, "gaussian", SEED)
    per_event = nd * hit_probability
    events_per_file = max(1, int(file_hits / per_event))
    n_events = max(1, int(round(n_hits / per_event)))
    directory.mkdir(parents=True, exist_ok=True)
    io.write_geometry(geometry, directory.parent / f"{directory.name}-geometry.csv")
    start = time.perf_counter()
    written, n_written, k = 0, 0, 0
    while written < n_events:
        e = min(events_per_file, n_events - written)
        sim = simulate(geometry, paper_config(n_events=e, seed=SEED + k,
                                              hit_probability=hit_probability),
                       offsets_ns=offsets)
        hits = replace(sim.hits, event_id=sim.hits.event_id + written, timestamp_ns=None)
        io.write_hits(hits, geometry, directory / f"part-{k:05d}.parquet")
        written += e
        n_written += hits.n_hits
        k += 1
        if k % 10 == 0:
            progress(f"  {n_written / 1e9:.2f}e9 hits written")
    seconds = time.perf_counter() - start
    size = sum(p.stat().st_size for p in directory.iterdir())
    return {"files": k, "events": written, "hits": n_written, "bytes_on_disk": size,
            "generate_s": seconds, "true_offsets_ns": offsets.tolist()}


def plain_copy(directory: Path, base: Path) -> Path:
    """The files of ``directory`` rewritten by plain ``pyarrow.parquet.write_table``
    into the folder ``base``."""
    import pyarrow.parquet as pq

    out = base / f"{directory.name}-plain"
    out.mkdir()
    for f in sorted(directory.glob("*.parquet")):
        pq.write_table(pq.read_table(f), out / f.name)
    return out


def worker(directory: str, chunk_hits: int, prefetch: int, cache_dir: str | None = None,
           batch_reader: bool = False) -> dict:
    """In a fresh process: calibrate ``directory`` out of core, print figures
    (``batch_reader``: Parquet read in record batches, the baseline)."""
    sys.path.insert(0, str(BENCH_DIR))
    from measure import memory_status, reset_peak_rss

    if batch_reader:
        from eascal.io.parquet import ParquetHitsSource

        ParquetHitsSource.stream_whole = None  # iter_hits then reads batches, as before

    from eascal.calib import calibrate, CalibrationConfig
    from eascal.sim.scenarios import paper_config, paper_geometry
    from eascal.sim.simulation import simulate
    from eascal.sources import ParquetSource

    geometry = paper_geometry()
    warm = simulate(geometry, paper_config(n_events=2_000))
    calibrate(warm.hits, geometry, CalibrationConfig())
    del warm
    source = ParquetSource(directory, geometry, chunk_hits=chunk_hits, prefetch=prefetch,
                           cache_dir=cache_dir)
    pass_s = []
    run_pass = source.run_pass

    def timed(*args, **kwargs):
        t = time.perf_counter()
        try:
            return run_pass(*args, **kwargs)
        finally:
            pass_s.append(time.perf_counter() - t)
    source.run_pass = timed
    out = {"rss_start": memory_status()["rss"]}
    reset_peak_rss()
    start = time.perf_counter()
    result = calibrate(source, geometry, CalibrationConfig())
    out["calibrate_s"] = time.perf_counter() - start
    out["peak"] = memory_status()["hwm"]
    out.update(passes=result.passes, converged=result.converged, n_hits=source.n_hits,
               n_events=source.n_events, chunk_hits=chunk_hits, prefetch=prefetch,
               offsets_ns=result.offsets_ns.tolist(), floor_ns=result.floor_ns,
               pass_s=pass_s, offsets_hex=result.offsets_ns.tobytes().hex())
    # One more read alone, each chunk's times summed (its pages touched), no
    # fits: the reader's own speed, apart from the pass kernels'.
    start = time.perf_counter()
    for _, chunk in source.chunks():
        float(chunk.time_ns.sum())
    out["read_s"] = time.perf_counter() - start
    return out


def calibrate_in_subprocess(directory: Path, chunk_hits: int, prefetch: int,
                            cache_dir: Path | None = None, batch_reader: bool = False) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(directory),
           "--chunk-hits", str(chunk_hits), "--prefetch", str(prefetch)]
    if cache_dir is not None:
        cmd += ["--cache-dir", str(cache_dir)]
    if batch_reader:
        cmd += ["--batch-reader"]
    done = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def rms_true_minus_found(truth, found) -> float:
    d = np.asarray(truth) - np.asarray(found)
    d -= d.mean()
    return float(np.sqrt(np.mean(d ** 2)))


def report(gen: dict, run: dict) -> dict:
    mb = 1 / 2 ** 20
    extra = run["peak"] - run["rss_start"]
    row = {"hits": run["n_hits"], "events": run["n_events"], "files": gen["files"],
           "GB_on_disk": gen["bytes_on_disk"] / 1e9, "generate_s": gen["generate_s"],
           "chunk_hits": run["chunk_hits"], "prefetch": run["prefetch"],
           "calibrate_s": run["calibrate_s"], "passes": run["passes"],
           "s_per_pass": run["calibrate_s"] / run["passes"],
           "Mhit_per_s": run["n_hits"] * run["passes"] / run["calibrate_s"] / 1e6,
           "rss_start_MiB": run["rss_start"] * mb, "peak_rss_MiB": run["peak"] * mb,
           "peak_above_start_MiB": extra * mb,
           "hit_bytes_in_memory_GiB": run["n_hits"] * 12 / 2 ** 30,
           "rms_true_minus_found_ns": rms_true_minus_found(gen["true_offsets_ns"],
                                                           run["offsets_ns"]),
           "floor_ns": run["floor_ns"], "converged": run["converged"]}
    print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                   for k, v in row.items()), flush=True)
    return row


def load_average() -> float:
    """The 1-minute load average (other engineers' work on a shared machine)."""
    return float(Path("/proc/loadavg").read_text().split()[0])


def cache_rows(directory: Path, chunk: int, prefetch: int, base: Path) -> list[dict]:
    """Per pass cold, with the cache being written, and from the cache, on
    ``directory`` and on its plain-pyarrow copy; printed side by side."""
    rows, bits = [], set()
    for label, data in (("eascal", directory), ("plain pyarrow", plain_copy(directory, base))):
        cache = base / f"cache-{data.name}"
        runs = {"cold_batch": calibrate_in_subprocess(data, chunk, prefetch, None, True),
                "cold": calibrate_in_subprocess(data, chunk, prefetch, None),
                "writing": calibrate_in_subprocess(data, chunk, prefetch, cache),
                "cached": calibrate_in_subprocess(data, chunk, prefetch, cache)}
        row = {"file": label, "hits": runs["cold"]["n_hits"], "load": load_average()}
        for name, run in runs.items():
            bits.add(run["offsets_hex"])
            n = run["n_hits"]
            # The cold run's first pass is like its others; the writing run's
            # first pass writes the cache, its later passes read it.
            row[f"{name}_first_Mhit_s"] = n / run["pass_s"][0] / 1e6
            row[f"{name}_later_Mhit_s"] = n * (len(run["pass_s"]) - 1) / sum(run["pass_s"][1:]) \
                / 1e6 if len(run["pass_s"]) > 1 else float("nan")
            row[f"{name}_s"] = run["calibrate_s"]
            row[f"{name}_read_Mhit_s"] = n / run["read_s"] / 1e6
        row["cache_bytes"] = sum(p.stat().st_size for p in cache.rglob("*") if p.is_file())
        row["cold_over_batch"] = row["cold_later_Mhit_s"] / row["cold_batch_later_Mhit_s"]
        row["read_cold_over_batch"] = row["cold_read_Mhit_s"] / row["cold_batch_read_Mhit_s"]
        row["cached_over_cold"] = row["cached_later_Mhit_s"] / row["cold_later_Mhit_s"]
        row["read_cached_over_cold"] = row["cached_read_Mhit_s"] / row["cold_read_Mhit_s"]
        print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in row.items()), flush=True)
        rows.append(row)
    print(f"offsets of the {4 * len(rows)} runs: "
          f"{'the same bits' if len(bits) == 1 else 'DIFFER'}", flush=True)
    if len(bits) != 1:
        raise SystemExit(1)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hits", type=float, default=1e9, help="hits of the dataset (default 1e9)")
    p.add_argument("--chunk-hits", type=int, default=None,
                   help="ParquetSource chunk (default eascal.sources.DEFAULT_CHUNK_HITS; "
                   "--small: 1e6)")
    p.add_argument("--prefetch", type=int, default=0, help="ParquetSource prefetch (default 0)")
    p.add_argument("--hit-probability", type=float, default=0.8,
                   help="probability that a detector is hit in a shower (default 0.8: partial "
                   "hits, as in a real array; 1 is the paper's)")
    p.add_argument("--small", action="store_true",
                   help="bounded memory check on 2e6 and 1e7 hits")
    p.add_argument("--cache", action="store_true",
                   help="per pass cold against the columnar cache, on files of eascal and "
                   "of plain pyarrow (module docstring)")
    p.add_argument("--tolerance", type=float, default=0.10)
    p.add_argument("--dir", type=Path, default=None, help="where to write the dataset")
    p.add_argument("--keep", action="store_true", help="keep the dataset")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--data", type=Path, default=None,
                   help="a directory of Parquet hits of the paper's geometry to run on "
                   "(default: generate --hits of them)")
    p.add_argument("--batch-reader", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--worker", metavar="DIR", help=argparse.SUPPRESS)
    p.add_argument("--cache-dir", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker, args.chunk_hits, args.prefetch, args.cache_dir,
                                args.batch_reader)))
        return 0

    from eascal.sources import DEFAULT_CHUNK_HITS

    if args.data is not None and not args.cache:
        p.error("--data needs --cache (the other runs compare with the true offsets of "
                "the dataset they generate)")
    chunk = args.chunk_hits or (500_000 if args.small else DEFAULT_CHUNK_HITS)
    base = Path(tempfile.mkdtemp(prefix="eascal-ooc-", dir=args.dir))
    rows = []
    try:
        if args.data is not None:
            progress(f"calibrating {args.data} (chunk_hits={chunk})")
            rows += cache_rows(args.data, chunk, args.prefetch, base)
        sizes = [] if args.data is not None else [2e6, 1e7] if args.small else [args.hits]
        for n in sizes:
            directory = base / f"hits-{n:.0e}"
            progress(f"generating {n:.0e} hits into {directory}")
            # Files of 2e6 hits for the small check: several files, many chunks.
            gen = generate(directory, int(n), FILE_HITS if not args.small else 1_000_000,
                           args.hit_probability)
            progress(f"  {gen['files']} files, {gen['bytes_on_disk'] / 1e9:.2f} GB in "
                     f"{gen['generate_s']:.0f} s; calibrating (chunk_hits={chunk})")
            if args.cache:
                rows += cache_rows(directory, chunk, args.prefetch, base)
            else:
                rows.append(report(gen, calibrate_in_subprocess(directory, chunk,
                                                                args.prefetch)))
            if not args.keep:
                shutil.rmtree(directory)
    finally:
        if not args.keep:
            shutil.rmtree(base, ignore_errors=True)
    status = 0
    if args.small:
        small, large = rows
        growth = (large["peak_above_start_MiB"] - small["peak_above_start_MiB"]) * 2 ** 20
        share = growth / (large["hits"] * 12)
        ok = share < args.tolerance
        print(f"peak above start: {small['peak_above_start_MiB']:.0f} MiB at {small['hits']:.0e} "
              f"hits, {large['peak_above_start_MiB']:.0f} MiB at {large['hits']:.0e} hits: grows "
              f"by {share:.1%} of the larger dataset's hit bytes "
              f"({'PASS' if ok else 'FAIL'} < {args.tolerance:.0%})")
        status = 0 if ok else 1
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return status


if __name__ == "__main__":
    sys.exit(main())
