"""Scaling benchmark and solver comparison (part of ``make bench``).

Usage::

    .venv/bin/python bench/scaling.py            # the full scaling tables (~6-8 min)
    .venv/bin/python bench/scaling.py --quick    # small sizes, to check it runs (~2-3 min)
    .venv/bin/python bench/scaling.py --only solvers   # just the KM2A solver comparison

``bench/run.py`` calls :func:`main` after its own table (``--no-scaling``
skips it). Every configuration runs in a fresh process (``--worker SPEC``):
it compiles (or loads from the cache) the kernels on a tiny calibration,
makes or opens its hits, waits for the memory to settle and for a quiet
machine, resets VmHWM (``/proc/self/clear_refs``) and times one full
``calibrate()``; it prints one JSON line. See bench/README.md, "Scaling".

Three sweeps, the paper's plane-front showers (``paper_config``):

- **hits**: 10⁶, 10⁷, 10⁸ hits of the Sec. 3.1 scenario (10 × 10 detectors,
  every detector hit) in memory (``MemorySource``, i.e. ``calibrate(hits, ...)``)
  and out of core (``eascal.sources.ParquetSource`` on a directory of Parquet
  files written beforehand); the 10⁹ out-of-core row is read from the output of
  ``bench/out_of_core.py`` (``--out-of-core-json``), not run here.
- **detectors**: ``km2a_like(n_target=N)`` for N = 100 … 5000, 10⁵ showers of
  ~100 hits each (each detector hit with probability min(1, 100/N)), so ~10⁷
  hits and ~100 hits per event whatever N, for the 'iterate', 'cg' and
  (N ≤ 2000) 'direct' solvers.
- **workers**: numba threads 1 vs 2 (``NUMBA_NUM_THREADS`` of the worker
  process) on 10⁸ hits in memory, and a ``dask.distributed`` LocalCluster of
  1 and 2 worker processes (``eascal.sources.distributed.DaskSource``, each worker one
  numba thread) on the 10⁸-hit Parquet dataset (first call apart: it reads
  and persists the partitions).

And the solver comparison on a KM2A-like array (:func:`solver_comparison`).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

BENCH_DIR = Path(__file__).resolve().parent
RESULTS_DIR = BENCH_DIR / "results"
if str(BENCH_DIR) not in sys.path:
    sys.path.insert(0, str(BENCH_DIR))

from measure import (BUSY_CPUS, SETTLE_S, CpuMeter, QuietGate, memory_status,  # noqa: E402
                     reset_peak_rss)

#: Hits of the paper's scenario per event (10 × 10 detectors, all hit).
PAPER_HITS_PER_EVENT = 100
#: Hits per event of the detector sweep.
DETECTOR_SWEEP_HITS_PER_EVENT = 100
#: Largest hits the NumPy reference pass is timed on (its temporaries are
#: ~110 B/hit): above, it runs on the first events holding this many hits.
NUMPY_MAX_HITS = 2_000_000
#: Timed calls per configuration (the median is reported): fewer when the
#: calls so far plus one more would exceed REPEAT_BUDGET_S seconds.
REPEATS = 3
REPEAT_BUDGET_S = 6.0
#: Hits per Parquet file of the out-of-core datasets.
PARQUET_FILE_HITS = 25_000_000
#: 'direct' solver on the detector sweep only up to this many detectors.
DIRECT_MAX_DETECTORS = 2000
#: The KM2A comparison runs 'direct' only if it finishes within this many seconds.
DIRECT_KM2A_BUDGET_S = 120.0
#: Why 'direct' is not in the KM2A comparison with --no-km2a-direct.
DIRECT_KM2A_SKIPPED = "'direct' left out of the KM2A comparison (--no-km2a-direct)."
#: Thresholds of the solver comparison besides the run's residual floor, ns.
THRESHOLDS_NS = (1e-3, 1e-4, 1e-5)
#: Seconds all the waits for a quiet machine may take in all, before the
#: workers start (the parent) and inside each worker before its timed call.
PARENT_QUIET_BUDGET_S = 20.0
WORKER_QUIET_BUDGET_S = 3.0

#: The parent's gate (bench/measure.py); each worker makes its own.
quiet = QuietGate(budget_s=PARENT_QUIET_BUDGET_S)

FULL = {"hits": [1e6, 1e7, 1e8], "parquet_hits": [1e6, 1e7, 1e8],
        "detectors": [100, 500, 1000, 2000, 5000], "detector_hits": 1e7,
        "threads_hits": 1e8, "dask_hits": 1e8, "km2a_events": 100_000}
QUICK = {"hits": [1e5, 1e6], "parquet_hits": [1e5, 1e6], "detectors": [100, 500],
         "detector_hits": 1e6, "threads_hits": 1e6, "dask_hits": 1e6, "km2a_events": 10_000}

KM2A_REALISM = dict(core_margin_m=0.0, front="plane", thickness_ns=0.0, size_min=1e5,
                    size_max=3e5, trigger_hits=20)


def progress(message: str) -> None:
    print(f"[scaling {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


# ================================================================ helpers
def centred(values) -> np.ndarray:
    """``values`` minus their mean (over the finite entries; NaN stay NaN)."""
    v = np.asarray(values, dtype=np.float64)
    return v - np.nanmean(v)


def rms_error(offsets, reference) -> float:
    """RMS over the detectors calibrated in both of (offsets − reference),
    each mean-subtracted over those detectors first."""
    a = np.asarray(offsets, dtype=np.float64)
    b = np.asarray(reference, dtype=np.float64)
    ok = np.isfinite(a) & np.isfinite(b)
    d = (a[ok] - a[ok].mean()) - (b[ok] - b[ok].mean())
    return float(np.sqrt(np.mean(d ** 2)))


def error_history(history, reference) -> list[tuple[int, float]]:
    """[(passes, RMS error)] of a history [(passes, offsets)] against ``reference``."""
    return [(int(p), rms_error(o, reference)) for p, o in history]


def passes_to_threshold(errors, threshold: float):
    """The first entry of ``errors`` [(passes, error)] whose error is below
    ``threshold``: its passes (or whatever the first element is, e.g. seconds);
    None if no error is below it."""
    for passes, err in errors:
        if err < threshold:
            return passes
    return None


def loglog_slope(x, y) -> float | None:
    """Least-squares slope of log y against log x (None under 2 points)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2 or np.ptp(np.log(x[ok])) == 0:
        return None
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def load_out_of_core(path) -> list[dict]:
    """The rows bench/out_of_core.py printed or wrote: its ``--json`` file (a
    list of row objects, or one), or a text log whose lines of
    ``key=value`` pairs (with ``hits=`` and ``calibrate_s=``) are its rows.
    Missing file: []."""
    path = Path(path)
    if not path.is_file():
        return []
    text = path.read_text(encoding="utf-8")
    try:
        data = json.loads(text)
    except ValueError:
        data = None
    if isinstance(data, dict):
        data = [data]
    if isinstance(data, list):
        return [r for r in data if isinstance(r, dict) and "hits" in r]
    rows = []
    for line in text.splitlines():
        pairs = [w.split("=", 1) for w in line.split() if "=" in w]
        if not pairs:
            continue
        row = {}
        for k, v in pairs:
            try:
                row[k] = int(v)
            except ValueError:
                try:
                    row[k] = float(v)
                except ValueError:
                    row[k] = {"True": True, "False": False}.get(v, v)
        if "hits" in row and "calibrate_s" in row:
            rows.append(row)
    return rows


def settle_time(n_hits: float) -> float:
    """As bench/run.py: SETTLE_S for a GB of hits or more, proportionally less."""
    return min(SETTLE_S, SETTLE_S * n_hits * 12 / 1e9)


# ================================================================= worker
def _geometry(spec):
    from eascal.arrays import km2a_like
    from eascal.sim.scenarios import paper_geometry

    if spec["geometry"] == "paper":
        return paper_geometry()
    return km2a_like(n_target=int(spec["detectors"]))


def _sim_config(spec, n_events=None):
    from eascal.sim.scenarios import paper_config

    if n_events is None:
        n_events = spec["events"]
    return paper_config(n_events=int(n_events), hit_probability=float(spec["hit_probability"]),
                        seed=int(spec.get("seed", 1)))


def _numpy_pass_s(hits, geometry) -> tuple[float, int]:
    """Seconds of one NumPy reference pass (eascal.reference) and its hits."""
    from eascal import reference

    eo = hits.event_offsets
    ne = int(np.searchsorted(eo, NUMPY_MAX_HITS, side="right")) - 1
    ne = max(1, min(ne, hits.n_events))
    n = int(eo[ne])
    nd = geometry.n_detectors
    start = time.perf_counter()
    reference.calibration_pass(eo[:ne + 1], hits.detector_index[:n], hits.time_ns[:n],
                               geometry.x, geometry.y, geometry.z, np.zeros(nd),
                               np.ones(nd, dtype=bool))
    return time.perf_counter() - start, n


def _dask_cpu_seconds(client) -> float:
    def cpu():
        t = os.times()
        return t.user + t.system
    return float(sum(client.run(cpu).values()))


def _dask_peaks(client) -> int:
    def peak():
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
        return 0
    return int(sum(client.run(peak).values()))


def _dask_rss(client) -> int:
    def rss():
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
        return 0
    return int(sum(client.run(rss).values()))


def _dask_warm(client) -> None:
    """Load eascal and its kernels in every cluster worker (a tiny in-memory
    calibration), as this process did: the timed call then excludes them."""
    def warm():
        from eascal.calib import calibrate, CalibrationConfig
        from eascal.sim.scenarios import paper_config, paper_geometry
        from eascal.sim.simulation import simulate

        geometry = paper_geometry()
        calibrate(simulate(geometry, paper_config(n_events=2000)).hits, geometry,
                  CalibrationConfig())
        return True
    client.run(warm)


def _dask_reset(client) -> None:
    def reset():
        with open("/proc/self/clear_refs", "w", encoding="ascii") as f:
            f.write("5")
    client.run(reset)


def worker(spec: dict) -> list[dict]:
    """The configurations of ``spec`` in this (fresh) process: one set of
    hits, one timed ``calibrate()`` per solver of ``spec["solvers"]`` (in that
    order, VmHWM reset before each); returns their figures."""
    import gc

    import numba

    from eascal.calib import calibrate, CalibrationConfig
    from eascal.sim.simulation import simulate

    geometry = _geometry(spec)
    solvers = spec["solvers"]
    # Enough hits per detector (min_hits = 100) for the warm-up to run every step.
    per_event = geometry.n_detectors * float(spec["hit_probability"])
    warm = simulate(geometry, _sim_config(spec, n_events=max(2000, int(
        200 * geometry.n_detectors / per_event))))
    for solver in solvers:
        calibrate(warm.hits, geometry, CalibrationConfig(solver=solver))
    del warm
    gate = QuietGate(budget_s=WORKER_QUIET_BUDGET_S)
    client = None
    if spec["source"] == "memory":
        sim = simulate(geometry, _sim_config(spec))
        hits = sim.hits
        del sim
        data = hits
        n_hits, nbytes, resident = hits.n_hits, hits.nbytes, hits.nbytes
    elif spec["source"] == "parquet":
        from eascal.sources import ParquetSource

        data = ParquetSource(spec["path"], geometry)
        n_hits, nbytes, resident = int(spec["n_hits"]), int(spec["nbytes"]), 0
    elif spec["source"] == "dask":
        from eascal.sources.distributed import DaskSource, local_client

        client = local_client(int(spec["workers"]))
        _dask_warm(client)
        data = DaskSource(spec["path"], geometry, client=client,
                          partition_hits=int(spec["partition_hits"]))
        n_hits, nbytes, resident = int(spec["n_hits"]), int(spec["nbytes"]), 0
    else:
        raise ValueError(spec["source"])
    outs = []
    for solver in solvers:
        calls = []
        min_calls = int(spec.get("min_calls", 1))
        while len(calls) < max(REPEATS, min_calls) and (
                len(calls) < min_calls or sum(c["wall_s"] for c in calls)
                + calls[-1]["wall_s"] <= REPEAT_BUDGET_S):
            gc.collect()
            gate.wait(settle_time(n_hits))
            rss = memory_status()["rss"]
            reset_peak_rss()
            if client is not None:
                _dask_reset(client)
                rss += _dask_rss(client)
                workers_cpu = _dask_cpu_seconds(client)
            with CpuMeter() as meter:
                result = calibrate(data, geometry, CalibrationConfig(solver=solver))
            peak = memory_status()["hwm"]
            call = {"other_cpu_s": meter.other_cpu_s}
            if client is not None:
                # The cluster's processes are not this one's waited-for children:
                # take their CPU time out of the "other processes" figure.
                call["other_cpu_s"] = max(0.0, meter.other_cpu_s
                                          - (_dask_cpu_seconds(client) - workers_cpu))
                call["client_peak"] = peak
                peak += _dask_peaks(client)
            call.update(wall_s=meter.seconds, peak=int(peak), rss_before=int(rss),
                        passes=int(result.passes), converged=bool(result.converged))
            calls.append(call)
            del result
        median = sorted(calls, key=lambda c: c["wall_s"])[(len(calls) - 1) // 2]
        worst = max(calls, key=lambda c: c["peak"] - c["rss_before"])
        out = {"numba_threads": numba.get_num_threads(), "solver": solver,
               "calls": len(calls), "call_wall_s": [c["wall_s"] for c in calls],
               "wall_s": median["wall_s"], "passes": median["passes"],
               "converged": median["converged"],
               # the load over all the calls, the worst memory of them
               "other_cpu_s": sum(c["other_cpu_s"] for c in calls) * median["wall_s"]
               / sum(c["wall_s"] for c in calls),
               "peak": worst["peak"], "rss_before": worst["rss_before"],
               "n_hits": int(n_hits), "nbytes": int(nbytes), "resident": int(resident),
               "n_detectors": int(geometry.n_detectors),
               "n_events": int(getattr(data, "n_events", None) or 0),
               "call_details": calls}
        if client is not None:
            out["partitions"] = len(data.partitions)
            out["client_peak"] = worst["client_peak"]
        outs.append(out)
    if client is not None:
        client.close()
        client.cluster.close()
    if spec.get("numpy") and spec["source"] == "memory":
        seconds, n = _numpy_pass_s(hits, geometry)
        outs[0].update(numpy_pass_s=seconds, numpy_hits=n)
    return outs


def run_worker(spec: dict, *, threads: int | None = None, settle_s: float = 0.0,
               timeout: float | None = None) -> list[dict]:
    """:func:`worker` in a fresh process (``NUMBA_NUM_THREADS=threads`` if
    given): one dict per solver of ``spec["solvers"]``."""
    env = dict(os.environ)
    if threads is not None:
        env["NUMBA_NUM_THREADS"] = str(threads)
    quiet.wait(settle_s)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(spec)]
    n = len(spec["solvers"])
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    except subprocess.TimeoutExpired:
        return [{"error": f"timed out after {timeout:.0f} s"}] * n
    if done.returncode != 0:
        tail = "\n".join(done.stderr.strip().splitlines()[-15:])
        return [{"error": f"worker failed (exit {done.returncode}): {tail}"}] * n
    return json.loads(done.stdout.strip().splitlines()[-1])


# ============================================================= datasets
def write_parquet_dataset(directory: Path, n_hits: float) -> dict:
    """The paper's scenario with ``n_hits`` hits (seed 1, as the in-memory rows)
    as Parquet files of at most PARQUET_FILE_HITS hits (event ids consecutive)."""
    from eascal import io
    from eascal.sim.scenarios import paper_config, paper_geometry
    from eascal.sim.simulation import simulate

    geometry = paper_geometry()
    n_events = int(round(n_hits / PAPER_HITS_PER_EVENT))
    sim = simulate(geometry, paper_config(n_events=n_events))
    hits = sim.hits
    del sim
    directory.mkdir(parents=True)
    per_file = max(1, PARQUET_FILE_HITS // PAPER_HITS_PER_EVENT)
    start = time.perf_counter()
    for k, first in enumerate(range(0, n_events, per_file)):
        last = min(n_events, first + per_file)
        a, b = int(hits.event_offsets[first]), int(hits.event_offsets[last])
        part = replace(hits, event_offsets=hits.event_offsets[first:last + 1] - a,
                       detector_index=hits.detector_index[a:b], time_ns=hits.time_ns[a:b],
                       event_id=hits.event_id[first:last],
                       charge=None if hits.charge is None else hits.charge[a:b],
                       timestamp_ns=None if hits.timestamp_ns is None
                       else hits.timestamp_ns[first:last])
        io.write_hits(part, geometry, directory / f"part-{k:05d}.parquet")
    return {"path": str(directory), "n_hits": hits.n_hits, "nbytes": hits.nbytes,
            "write_s": time.perf_counter() - start,
            "bytes_on_disk": sum(p.stat().st_size for p in directory.iterdir())}


# ================================================================ sweeps
def _row(group, label, spec, result, **extra) -> dict:
    row = {"group": group, "config": label, "spec": dict(spec, solver=spec["solvers"][0]),
           **extra}
    row.update(result)
    if "solver" in result:
        row["spec"]["solver"] = result["solver"]
    return row


def sweep(sizes: dict, tmp: Path, ooc_rows: list[dict], have_parquet: bool,
          have_dask: bool) -> list[dict]:
    """Every configuration of the three sweeps, in fresh processes."""
    rows = []
    paper = {"geometry": "paper", "detectors": 100, "hit_probability": 1.0,
             "solvers": ["iterate"]}
    # -- hits, in memory
    for n in sizes["hits"]:
        spec = dict(paper, source="memory", events=int(n // PAPER_HITS_PER_EVENT), numpy=True)
        progress(f"hits {n:.0e} in memory")
        (r,) = run_worker(spec, settle_s=settle_time(n))
        rows.append(_row("hits", "memory", spec, r, workers="2 thr"))
    # -- hits, out of core
    datasets = {}
    if have_parquet:
        for n in sorted(set(sizes["parquet_hits"]) | {sizes["dask_hits"]}):
            progress(f"writing {n:.0e} hits as Parquet")
            datasets[n] = write_parquet_dataset(tmp / f"hits-{n:.0e}", n)
        for n in sizes["parquet_hits"]:
            d = datasets[n]
            spec = dict(paper, source="parquet", events=0, path=d["path"], n_hits=d["n_hits"],
                        nbytes=d["nbytes"])
            progress(f"hits {n:.0e} out of core (ParquetSource)")
            (r,) = run_worker(spec, settle_s=settle_time(n))
            rows.append(_row("hits", "ParquetSource", spec, r, workers="2 thr",
                             write_s=d["write_s"], bytes_on_disk=d["bytes_on_disk"]))
        for r in ooc_rows:
            rows.append({"group": "hits", "config": "ParquetSource (out_of_core.py)",
                         "spec": {"solver": "iterate"}, "workers": "2 thr", "external": True,
                         "wall_s": r.get("calibrate_s"), "passes": r.get("passes"),
                         "n_hits": r.get("hits"), "n_detectors": 100,
                         "peak": r.get("peak_rss_MiB", 0) * 2 ** 20 or None,
                         "rss_before": r.get("rss_start_MiB", 0) * 2 ** 20 or None,
                         "nbytes": (r.get("hits") or 0) * 12, "resident": 0,
                         "other_cpu_s": None, "chunk_hits": r.get("chunk_hits")})
    # -- detectors: one process per array, the solvers in turn on the same hits
    n_hits = sizes["detector_hits"]
    events = int(n_hits // DETECTOR_SWEEP_HITS_PER_EVENT)
    by_solver = {"iterate": [], "cg": [], "direct": []}
    for nd in sizes["detectors"]:
        solvers = ["iterate", "cg"] + (["direct"] if nd <= DIRECT_MAX_DETECTORS else [])
        spec = {"geometry": "km2a", "detectors": nd, "solvers": solvers, "source": "memory",
                "events": events, "numpy": True,
                "hit_probability": min(1.0, DETECTOR_SWEEP_HITS_PER_EVENT / nd)}
        progress(f"detectors {nd}: {', '.join(solvers)}")
        for solver, r in zip(solvers, run_worker(spec, settle_s=settle_time(n_hits))):
            by_solver[solver].append(_row("detectors", f"km2a_like({nd})", spec,
                                          dict(r, solver=solver), workers="2 thr"))
    rows += by_solver["iterate"] + by_solver["cg"] + by_solver["direct"]
    # -- workers: numba threads, back to back
    n = sizes["threads_hits"]
    spec = dict(paper, source="memory", events=int(n // PAPER_HITS_PER_EVENT))
    for threads in (1, 2):
        progress(f"numba threads {threads}, {n:.0e} hits in memory")
        (r,) = run_worker(spec, threads=threads, settle_s=settle_time(n))
        rows.append(_row("workers", f"memory, NUMBA_NUM_THREADS={threads}", spec, r,
                         workers=f"{threads} thr"))
    # -- workers: dask; the first call reads the partitions into the workers
    # (persist=True), the later ones find them there: two rows
    if have_parquet and have_dask:
        n = sizes["dask_hits"]
        d = datasets[n]
        for workers in (1, 2):
            spec = dict(paper, source="dask", events=0, path=d["path"], n_hits=d["n_hits"],
                        nbytes=d["nbytes"], workers=workers, min_calls=2,
                        partition_hits=max(1, d["n_hits"] // 4))
            progress(f"dask LocalCluster, {workers} workers, {n:.0e} hits")
            (r,) = run_worker(spec, threads=1, settle_s=settle_time(n))
            label = f"{workers} dask x 1 thr"
            if "error" in r:
                rows.append(_row("workers", "DaskSource, LocalCluster", spec, r, workers=label))
                continue
            first, *later = r["call_details"]
            median = sorted(later, key=lambda c: c["wall_s"])[(len(later) - 1) // 2]
            # Once persisted, the hits are resident in the workers before the call.
            for name, calls, pick, resident in (
                    ("DaskSource, 1st call (reads)", [first], first, 0),
                    ("DaskSource, data persisted", later, median, r["nbytes"])):
                x = dict(r, calls=len(calls), call_wall_s=[c["wall_s"] for c in calls],
                         wall_s=pick["wall_s"], passes=pick["passes"], peak=pick["peak"],
                         rss_before=pick["rss_before"], other_cpu_s=pick["other_cpu_s"],
                         resident=resident)
                rows.append(_row("workers", name, spec, x, workers=label))
    return rows


def finish_rows(rows: list[dict]) -> None:
    """Derived columns: memory over the hit data, Mhit/s per pass, the
    in-memory iterate baseline and the other processes' load."""
    def key(r):
        return (r.get("n_hits"), r.get("n_detectors"), r.get("spec", {}).get("geometry"))

    base = {}
    for r in rows:
        if (r.get("config") in ("memory",) or r["group"] == "detectors") \
                and r.get("spec", {}).get("solver") == "iterate" and "error" not in r:
            base[key(r)] = r["wall_s"]
    for r in rows:
        if "error" in r or r.get("wall_s") is None:
            continue
        if r["group"] == "workers" and r["spec"]["source"] == "memory":
            b = next((x["wall_s"] for x in rows if x.get("config") == "memory"
                      and x.get("n_hits") == r["n_hits"] and "error" not in x), None)
        else:
            b = base.get(key(r))
        r["vs_baseline"] = None if b is None else r["wall_s"] / b
        if r.get("peak") and r.get("rss_before") is not None and r.get("nbytes"):
            r["memory_ratio"] = (r["peak"] - r["rss_before"] + r["resident"]) / r["nbytes"]
        else:
            r["memory_ratio"] = None
        r["mhits_per_pass"] = (r["n_hits"] * r["passes"] / r["wall_s"] / 1e6
                               if r.get("passes") else None)
        r["numpy_mhits"] = (r["numpy_hits"] / r["numpy_pass_s"] / 1e6
                            if r.get("numpy_pass_s") else None)
        r["other_cpus"] = (r["other_cpu_s"] / r["wall_s"]
                           if r.get("other_cpu_s") is not None and r["wall_s"] >= 1.0 else None)


def fits(rows: list[dict]) -> dict:
    """Log-log slopes of the sweeps."""
    out = {}

    def pick(pred):
        return [r for r in rows if "error" not in r and r.get("wall_s") and pred(r)]

    for name, pred in (("memory", lambda r: r["config"] == "memory"),
                       ("parquet", lambda r: r["config"] == "ParquetSource"),
                       ("parquet+out_of_core.py", lambda r: r["config"].startswith("Parquet"))):
        if name.endswith("out_of_core.py") and not any(r.get("external") for r in rows):
            continue
        sel = pick(lambda r, pred=pred: r["group"] == "hits" and pred(r))
        if len(sel) >= 2:
            n = [r["n_hits"] for r in sel]
            out[f"hits/{name}/wall"] = loglog_slope(n, [r["wall_s"] for r in sel])
            out[f"hits/{name}/wall_per_pass"] = loglog_slope(
                n, [r["wall_s"] / r["passes"] for r in sel])
            out[f"hits/{name}/peak_rss"] = loglog_slope(n, [r["peak"] for r in sel])
            out[f"hits/{name}/calibration_memory"] = loglog_slope(
                n, [r["peak"] - r["rss_before"] + r["resident"] for r in sel])
    for solver in ("iterate", "cg", "direct"):
        sel = pick(lambda r, s=solver: r["group"] == "detectors" and r["spec"]["solver"] == s)
        if len(sel) >= 2:
            nd = [r["n_detectors"] for r in sel]
            out[f"detectors/{solver}/wall"] = loglog_slope(nd, [r["wall_s"] for r in sel])
            out[f"detectors/{solver}/wall_per_pass"] = loglog_slope(
                nd, [r["wall_s"] / r["passes"] for r in sel])
            out[f"detectors/{solver}/calibration_memory"] = loglog_slope(
                nd, [r["peak"] - r["rss_before"] for r in sel])
    return out


# =================================================================== KM2A
def km2a_worker(spec: dict) -> dict:
    """The solver comparison on a KM2A-like array, in this process: one
    calibration per solver, each with its history of offsets."""
    from eascal import io  # noqa: F401 - same imports as a user
    from eascal.arrays import km2a_like
    from eascal.calib import calibrate, CalibrationConfig
    from eascal.hits import Hits
    from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate

    geometry = km2a_like()
    warm = simulate(geometry, SimulationConfig(n_events=2000, jitter_ns=1.0,
                                               realism=ShowerRealism(**KM2A_REALISM), seed=4))
    for s in {"cg" if s == "reference" else s for s in spec["solvers"]}:
        calibrate(warm.hits, geometry, CalibrationConfig(solver=s, max_passes=3,
                                                         health_sigma=None))
    del warm
    out = {"n_detectors": geometry.n_detectors}
    cache = Path(spec["cache"])
    if cache.is_file():
        with np.load(cache) as z:
            hits = Hits(event_offsets=z["event_offsets"], detector_index=z["detector_index"],
                        time_ns=z["time_ns"], event_id=z["event_id"])
        out["simulate_s"] = None
    else:
        start = time.perf_counter()
        sim = simulate(geometry, SimulationConfig(n_events=int(spec["events"]), jitter_ns=1.0,
                                                  realism=ShowerRealism(**KM2A_REALISM),
                                                  seed=3))
        out["simulate_s"] = time.perf_counter() - start
        hits = replace(sim.hits, charge=None, timestamp_ns=None)
        del sim
        np.savez(cache, event_offsets=hits.event_offsets, detector_index=hits.detector_index,
                 time_ns=hits.time_ns, event_id=hits.event_id)
    out.update(n_hits=hits.n_hits, n_events=hits.n_events)
    runs = {}
    gate = QuietGate(budget_s=WORKER_QUIET_BUDGET_S)
    for name in spec["solvers"]:
        solver, tol = ("cg", 1e-8) if name == "reference" else (name, 1e-6)
        history, stamps = [], []
        config = CalibrationConfig(solver=solver, max_passes=3000, tolerance_ns=tol,
                                   health_sigma=None)

        def on_update(passes, offsets, history=history, stamps=stamps):
            history.append((passes, offsets.copy()))
            stamps.append(time.perf_counter())

        gate.wait(0.0)
        with CpuMeter() as meter:
            t0 = time.perf_counter()
            result = calibrate(hits, geometry, config, on_update=on_update)
        runs[name] = {"wall_s": meter.seconds, "other_cpu_s": meter.other_cpu_s,
                      "passes": int(result.passes), "converged": bool(result.converged),
                      "residual_floor_ns": result.floor_terms_ns()["residual"],
                      "offsets": result.offsets_ns.tolist(),
                      "history_passes": [int(p) for p, _ in history],
                      "history_s": [t - t0 for t in stamps],
                      "history": [o.tolist() for _, o in history]}
        progress(f"  KM2A {name}: {result.passes} passes, {meter.seconds:.1f} s")
    out["runs"] = runs
    return out


def run_km2a_worker(spec: dict, timeout=None) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--km2a-worker", json.dumps(spec)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    if done.returncode != 0:
        tail = "\n".join(done.stderr.strip().splitlines()[-15:])
        return {"error": f"worker failed (exit {done.returncode}): {tail}"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def solver_comparison(events: int, tmp: Path, with_direct: bool = True) -> dict:
    """cg (tolerance 1e-8, the reference), cg and iterate (1e-6) on
    ``km2a_like()``; 'direct' in a second process, dropped if it takes more
    than DIRECT_KM2A_BUDGET_S (its simulation is cached in ``tmp``)."""
    cache = tmp / "km2a_hits.npz"
    progress(f"KM2A solver comparison: simulating {events} showers, reference cg 1e-8, "
             "cg, iterate")
    main = run_km2a_worker({"events": events, "cache": str(cache),
                            "solvers": ["reference", "cg", "iterate"]})
    if "error" in main:
        return main
    direct_note = None
    if with_direct:
        progress(f"KM2A solver comparison: direct (at most {DIRECT_KM2A_BUDGET_S:.0f} s)")
        start = time.perf_counter()
        d = run_km2a_worker({"events": events, "cache": str(cache), "solvers": ["direct"]},
                            timeout=DIRECT_KM2A_BUDGET_S + 60.0)
        if "error" in d:
            direct_note = (f"'direct' left out: {d['error']} (budget {DIRECT_KM2A_BUDGET_S:.0f} s "
                           "for the calibration, +60 s start-up)")
        elif d["runs"]["direct"]["wall_s"] > DIRECT_KM2A_BUDGET_S:
            direct_note = (f"'direct' took {d['runs']['direct']['wall_s']:.0f} s, over the "
                           f"{DIRECT_KM2A_BUDGET_S:.0f} s limit; shown anyway")
            main["runs"]["direct"] = d["runs"]["direct"]
        else:
            direct_note = (f"'direct' ran in a second process on the same hits: "
                           f"{d['runs']['direct']['wall_s']:.0f} s, within the "
                           f"{DIRECT_KM2A_BUDGET_S:.0f} s limit (past it, or past "
                           f"{DIRECT_KM2A_BUDGET_S + 60:.0f} s for the whole process, it is "
                           "marked or left out)")
            main["runs"]["direct"] = d["runs"]["direct"]
        main["direct_process_s"] = time.perf_counter() - start
    else:
        direct_note = DIRECT_KM2A_SKIPPED
    main["direct_note"] = direct_note
    return summarise_comparison(main)


def summarise_comparison(data: dict) -> dict:
    """Errors against the reference and passes to each threshold."""
    runs = data["runs"]
    reference = np.asarray(runs["reference"]["offsets"], dtype=np.float64)
    floor = runs["reference"]["residual_floor_ns"]
    thresholds = [("residual floor", floor)] + [(f"{t:g} ns", t) for t in THRESHOLDS_NS]
    data["thresholds"] = thresholds
    for name, run in runs.items():
        if name == "reference":
            continue
        history = list(zip(run["history_passes"],
                           (np.asarray(o, dtype=np.float64) for o in run["history"])))
        errors = error_history(history, reference)
        run["errors"] = errors
        run["final_error_ns"] = rms_error(run["offsets"], reference)
        run["passes_to"] = [passes_to_threshold(errors, t) for _, t in thresholds]
        timed = list(zip(run["history_s"], (e for _, e in errors)))
        run["seconds_to"] = [passes_to_threshold(timed, t) for _, t in thresholds]
        del run["history"]

    def ratio(key):
        a = runs.get("cg", {}).get(key) or []
        b = runs.get("iterate", {}).get(key) or []
        return [None if x is None or y is None else x / y for x, y in zip(a, b)]

    data["cg_over_iterate"] = ratio("passes_to")
    data["cg_over_iterate_seconds"] = ratio("seconds_to")
    for run in runs.values():
        run.pop("offsets", None)
        run.pop("history", None)
    return data


# ================================================================== output
def _fmt(v, spec="{:.2f}") -> str:
    return "-" if v is None else spec.format(v)


def print_tables(rows: list[dict], slopes: dict, comparison: dict | None, notes: list[str],
                 plot_path: Path | None) -> None:
    if rows:
        print_scaling(rows, slopes, notes)
    else:
        for n in notes:
            print(n)
    if comparison is not None:
        print_comparison(comparison)
    if plot_path is not None:
        print(f"\nplot: {plot_path}")


def print_scaling(rows: list[dict], slopes: dict, notes: list[str]) -> None:
    """The scaling table, its notes and the fitted slopes."""
    print()
    print("Scaling: full calibrate() calls, median of up to "
          f"{REPEATS} (fewer past {REPEAT_BUDGET_S:.0f} s), each configuration in a fresh "
          "process (kernels compiled beforehand, memory settled, VmHWM reset right before each "
          "call; the worst call's memory)")
    header = ("configuration", "hits", "detectors", "workers", "solver", "passes", "calls",
              "wall s", "x baseline", "peak RSS MB", "x hit-data", "Mhit/s per pass", "NumPy Mhit/s",
              "other CPUs")
    table = [header]
    for r in rows:
        if "error" in r:
            table.append((r["config"], "-", str(r["spec"].get("detectors", "-")),
                          r.get("workers", "-"), r["spec"].get("solver", "-"), "-", "-",
                          "FAILED", "-", "-", "-", "-", "-", "-"))
            continue
        label = r["config"]
        table.append((label, f"{r['n_hits']:.2e}", str(r["n_detectors"]), r["workers"],
                      r["spec"]["solver"], str(r["passes"]), str(r.get("calls", "-")),
                      _fmt(r["wall_s"]),
                      _fmt(r.get("vs_baseline")),
                      _fmt(r["peak"] / 2 ** 20 if r.get("peak") else None, "{:.0f}"),
                      _fmt(r.get("memory_ratio")), _fmt(r.get("mhits_per_pass"), "{:.0f}"),
                      _fmt(r.get("numpy_mhits"), "{:.1f}"), _fmt(r.get("other_cpus"))))
    widths = [max(len(line[i]) for line in table) for i in range(len(header))]
    for k, line in enumerate(table):
        print("  ".join(c.ljust(w) if i in (0, 3, 4) else c.rjust(w)
                        for i, (c, w) in enumerate(zip(line, widths))).rstrip())
        if k == 0:
            print("  ".join("-" * w for w in widths))
    for r in rows:
        if "error" in r:
            print(f"FAILED {r['config']} {r['spec']}: {r['error']}")
    print()
    print("calls: timed calls of the row. x baseline: wall time over the in-memory 'iterate' row of the same hits and "
          "detectors (2 numba threads). peak RSS: VmHWM of the worker process during "
          "calibrate() (DaskSource: client + cluster workers). x hit-data: (VmHWM - RSS "
          "before calibrate() + hit bytes resident before it) / hit bytes (Hits.nbytes; "
          "out of core nothing is resident). Mhit/s per pass: hits x passes / wall. NumPy: "
          f"one eascal.reference pass (1 thread) on the row's hits, or on the first "
          f"{NUMPY_MAX_HITS:.0e} of them; '-' where not run. other CPUs: mean CPUs other "
          f"processes kept busy during the call ('-' under 1 s); above {BUSY_CPUS} that row "
          "is pessimistic.")
    for n in notes:
        print(n)
    print()
    print("Growth (least-squares slope of log cost against log size):")
    for k, v in slopes.items():
        print(f"  {k}: {_fmt(v)}")
    print("  " + growth_sentence(slopes))
    busy = [r["config"] + f" {r['n_hits']:.0e}/{r['n_detectors']}/{r['spec']['solver']}"
            for r in rows if (r.get("other_cpus") or 0) > BUSY_CPUS]
    if busy:
        print(f"WARNING: other processes used more than {BUSY_CPUS} CPUs during {len(busy)} of "
              f"{len(rows)} rows: those times are pessimistic; run again on a quiet machine.")


def growth_sentence(slopes: dict) -> str:
    parts = []
    s = slopes.get("hits/memory/wall")
    if s is not None:
        parts.append(f"in memory, time grows as hits^{s:.2f} and the calibration's memory as "
                     f"hits^{_fmt(slopes.get('hits/memory/calibration_memory'))}")
    s = slopes.get("hits/parquet/wall")
    if s is not None:
        parts.append(f"out of core, time as hits^{s:.2f}, peak RSS as "
                     f"hits^{_fmt(slopes.get('hits/parquet/peak_rss'))} (bounded by the chunk)")
    s = slopes.get("hits/parquet+out_of_core.py/wall_per_pass")
    if s is not None:
        parts.append(f"with the 10^9 row of out_of_core.py, time per pass as hits^{s:.2f} and "
                     "peak RSS as hits^"
                     f"{_fmt(slopes.get('hits/parquet+out_of_core.py/peak_rss'))}")
    for solver in ("iterate", "cg", "direct"):
        s = slopes.get(f"detectors/{solver}/wall_per_pass")
        if s is not None:
            parts.append(f"at fixed hits, {solver}'s time per pass as n_det^{s:.2f}, its memory "
                         f"above the hits as n_det^"
                         f"{_fmt(slopes.get(f'detectors/{solver}/calibration_memory'))}")
    return "; ".join(parts) + "." if parts else ""


def print_comparison(c: dict) -> None:
    print()
    if "error" in c:
        print(f"KM2A solver comparison FAILED: {c['error']}")
        return
    runs = c["runs"]
    ref = runs["reference"]
    print(f"Solver comparison on km2a_like(): {c['n_detectors']} detectors, {c['n_events']} "
          f"showers, {c['n_hits']:.3g} hits ({c['n_hits'] / c['n_events']:.0f} per event); "
          f"reference: cg, tolerance 1e-8 ns ({ref['passes']} passes, {ref['wall_s']:.1f} s); "
          "the others tolerance 1e-6 ns, max_passes 3000, health_sigma None")
    names = [n for n in ("iterate", "cg", "direct") if n in runs]
    labels = [f"{lab} ({t:.2g} ns)" if lab == "residual floor" else lab
              for lab, t in c["thresholds"]]
    header = ("solver", "passes", "wall s", "s/pass", "final error ns",
              *[f"passes to < {lab}" for lab in labels], "other CPUs")
    table = [header]
    for n in names:
        r = runs[n]
        load = r["other_cpu_s"] / r["wall_s"] if r["wall_s"] >= 1 else None
        table.append((n, str(r["passes"]), _fmt(r["wall_s"], "{:.1f}"),
                      _fmt(r["wall_s"] / r["passes"], "{:.3f}"), f"{r['final_error_ns']:.1e}",
                      *[_fmt(p, "{}") if p is not None else "not reached" for p in r["passes_to"]],
                      _fmt(load)))
    table.append(("cg / iterate", "-", "-", "-", "-",
                  *[_fmt(v, "{:.2f}") for v in c["cg_over_iterate"]], "-"))
    for n in names:
        table.append((f"{n}: s to it", "-", "-", "-", "-",
                      *[_fmt(v, "{:.2f}") for v in runs[n]["seconds_to"]], "-"))
    table.append(("cg / iterate, s", "-", "-", "-", "-",
                  *[_fmt(v, "{:.2f}") for v in c["cg_over_iterate_seconds"]], "-"))
    widths = [max(len(line[i]) for line in table) for i in range(len(header))]
    for k, line in enumerate(table):
        print("  ".join(cell.ljust(w) if i == 0 else cell.rjust(w)
                        for i, (cell, w) in enumerate(zip(line, widths))).rstrip())
        if k == 0:
            print("  ".join("-" * w for w in widths))
    print("error: RMS over detectors of (offsets - reference), both mean-subtracted, after each "
          "update (cg: after each of its iterations too); passes: data passes so far; "
          "'s to it': wall seconds from the start of calibrate() to that update. A cg pass "
          "costs more than a residual pass (one applies A to the smooth deflation patterns of "
          "eascal.calib.solver.coarse_basis, all at once; the others to one vector each), hence "
          "the two ratios.")
    if c.get("direct_note"):
        print(c["direct_note"])


def plot(rows: list[dict], comparison: dict | None, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if "error" not in r and r.get("wall_s")]
    fig, ax = plt.subplots(2, 3, figsize=(15, 8.5))

    def series(sel, xkey, ykey):
        sel = sorted(sel, key=lambda r: r[xkey])
        return [r[xkey] for r in sel], [ykey(r) for r in sel]

    mem = [r for r in ok if r["group"] == "hits" and r["config"] == "memory"]
    pq = [r for r in ok if r["group"] == "hits" and r["config"] == "ParquetSource"]
    ext = [r for r in ok if r["group"] == "hits" and r.get("external")]
    for sel, lab, mk in ((mem, "in memory", "o-"), (pq, "ParquetSource", "s-"),
                         (ext, "ParquetSource, out_of_core.py", "C1*")):
        if sel:
            ax[0, 0].loglog(*series(sel, "n_hits", lambda r: r["wall_s"]), mk, label=lab)
            ax[0, 1].loglog(*series(sel, "n_hits", lambda r: r["peak"] / 2 ** 20), mk,
                            label=f"{lab}: peak RSS")
    if mem:
        x, y = series(mem, "n_hits", lambda r: r["nbytes"] / 2 ** 20)
        ax[0, 1].loglog(x, y, "k:", label="hit data (Hits.nbytes)")
    ax[0, 0].set(xlabel="hits", ylabel="calibrate() wall time, s", title="time vs hits (iterate)")
    ax[0, 1].set(xlabel="hits", ylabel="MB", title="memory vs hits (iterate)")
    colours = {"iterate": "C0", "cg": "C1", "direct": "C2"}
    for solver in ("iterate", "cg", "direct"):
        sel = [r for r in ok if r["group"] == "detectors" and r["spec"]["solver"] == solver]
        if not sel:
            continue
        ax[1, 0].loglog(*series(sel, "n_detectors", lambda r: r["wall_s"]), "o-",
                        color=colours[solver], label=solver)
        ax[1, 2].loglog(*series(sel, "n_detectors", lambda r: r["wall_s"] / r["passes"]), "o-",
                        color=colours[solver], label=solver)
        ax[1, 1].loglog(*series(sel, "n_detectors", lambda r: r["peak"] / 2 ** 20), "o-",
                        color=colours[solver], label=solver)
    ax[1, 0].set(xlabel="detectors (km2a_like, ~1e7 hits)", ylabel="calibrate() wall time, s",
                 title="time vs detectors")
    ax[1, 1].set(xlabel="detectors", ylabel="peak RSS, MB", title="memory vs detectors")
    ax[1, 2].set(xlabel="detectors", ylabel="s per data pass", title="time per pass vs detectors")
    a = ax[0, 2]
    if comparison is not None and "error" not in comparison:
        for name, run in comparison["runs"].items():
            if name == "reference" or not run.get("errors"):
                continue
            p, e = zip(*run["errors"])
            a.semilogy(p, e, ".-", color=colours.get(name), label=name)
        floor = comparison["runs"]["reference"]["residual_floor_ns"]
        a.axhline(floor, color="k", ls=":", label=f"residual floor {floor:.2g} ns")
        a.set_xlim(0, max(80, 1.2 * max((r.get("passes_to") or [0])[1] or 0
                                        for n, r in comparison["runs"].items()
                                        if n != "reference")))
        a.set(xlabel="data passes", ylabel="RMS(offsets - reference), ns",
              title=f"solvers on km2a_like() ({comparison['n_detectors']} det.)")
    for axis in ax.flat:
        if axis.get_legend_handles_labels()[0]:
            axis.legend(fontsize=8)
        axis.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ==================================================================== main
def available() -> tuple[bool, bool]:
    """Whether eascal.sources.ParquetSource and eascal.sources.distributed.DaskSource exist."""
    try:
        from eascal.sources import ParquetSource  # noqa: F401
        have_parquet = True
    except ImportError:
        have_parquet = False
    try:
        from eascal.sources.distributed import DaskSource, local_client  # noqa: F401
        import distributed  # noqa: F401
        have_dask = True
    except ImportError:
        have_dask = False
    return have_parquet, have_dask


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small sizes (a check that it runs)")
    p.add_argument("--only", choices=("scaling", "solvers"), default=None)
    p.add_argument("--out-of-core-json", type=Path, default=RESULTS_DIR / "out_of_core.json",
                   help="rows of bench/out_of_core.py (its --json file or its printed lines) "
                        "to add to the hits sweep (default bench/results/out_of_core.json)")
    p.add_argument("--no-km2a-direct", dest="km2a_direct", action="store_false",
                   help="leave solver='direct' out of the KM2A comparison (by default it runs, "
                        "marked past 120 s, dropped past 180 s)")
    p.add_argument("--plot", type=Path, default=RESULTS_DIR / "scaling.png")
    p.add_argument("--json", type=Path, default=RESULTS_DIR / "scaling.json")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--km2a-worker", help=argparse.SUPPRESS)
    return p.parse_args(argv)


def run(*, quick: bool = False, only: str | None = None,
        out_of_core_json: Path | None = RESULTS_DIR / "out_of_core.json",
        plot_path: Path | None = RESULTS_DIR / "scaling.png",
        json_path: Path | None = RESULTS_DIR / "scaling.json",
        km2a_direct: bool = True) -> dict:
    """Run the sweeps (``only='scaling'``) and/or the KM2A solver comparison
    (``only='solvers'``), print the tables, write the plot and the JSON;
    return what the JSON holds."""
    start = time.perf_counter()
    sizes = QUICK if quick else FULL
    if quick:  # never overwrite the full run's figures (bench/results/.gitignore)
        plot_path, json_path = (None if p is None else
                                p.with_name(p.stem + "-quick" + p.suffix)
                                for p in (plot_path, json_path))
    have_parquet, have_dask = available()
    notes = []
    if not have_parquet:
        notes.append("eascal.sources.ParquetSource not available: out-of-core rows left out.")
    if not have_dask:
        notes.append("eascal.sources.distributed.DaskSource (or dask.distributed) not available: "
                     "Dask rows left out.")
    ooc_rows = [] if quick or out_of_core_json is None else load_out_of_core(out_of_core_json)
    if not quick and only != "solvers":
        if ooc_rows:
            notes.append(f"row(s) 'ParquetSource (out_of_core.py)': read from "
                         f"{out_of_core_json} (written by bench/out_of_core.py on its own "
                         "dataset: hit probability 0.8, its chunk size), not run here; peak "
                         "RSS is that process's VmHWM; other CPUs not recorded.")
        else:
            notes.append(f"no 10^9-hit row: {out_of_core_json} not found (run bench/out_of_core.py "
                         "--hits 1e9 --json THAT_PATH to add it).")
    load_start = os.getloadavg()
    print("\nload average at start of the scaling benchmark: "
          + ", ".join(f"{v:.2f}" for v in load_start), flush=True)
    rows, slopes, comparison = [], {}, None
    tmp = Path(tempfile.mkdtemp(prefix="eascal-scaling-"))
    try:
        if only in (None, "scaling"):
            rows = sweep(sizes, tmp, ooc_rows, have_parquet, have_dask)
            finish_rows(rows)
            slopes = fits(rows)
        if only in (None, "solvers"):
            comparison = solver_comparison(sizes["km2a_events"], tmp, km2a_direct)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    notes.append(f"the sweeps waited {quiet.waited_s:.0f} s in all for a quiet machine "
                 f"(budget {PARENT_QUIET_BUDGET_S:.0f} s; each worker at most "
                 f"{WORKER_QUIET_BUDGET_S:.0f} s more).")
    if plot_path is not None:
        plot(rows, comparison, plot_path)
    print_tables(rows, slopes, comparison, notes, plot_path)
    elapsed = time.perf_counter() - start
    load_end = os.getloadavg()
    print(f"scaling benchmark wall time {elapsed:.0f} s; load average at end: "
          + ", ".join(f"{v:.2f}" for v in load_end))
    out = {"sizes": sizes, "rows": rows, "slopes": slopes, "comparison": comparison,
           "notes": notes, "load_average_start": load_start, "load_average_end": load_end,
           "wall_time_s": elapsed}
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(out, indent=1, default=str))
    return out


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return 0
    if args.km2a_worker:
        print(json.dumps(km2a_worker(json.loads(args.km2a_worker))))
        return 0
    run(quick=args.quick, only=args.only, out_of_core_json=args.out_of_core_json,
        plot_path=args.plot, json_path=args.json, km2a_direct=args.km2a_direct)
    return 0


if __name__ == "__main__":
    sys.exit(main())
