"""Benchmark of eascal on the paper's Sec. 3.1 scenario (``make bench``).

Usage::

    .venv/bin/python bench/run.py [--events N] [--json PATH] [--scaling …] [--sapphire …] [--out-of-core …]

Prints a table on stdout (progress goes to stderr) and, with ``--json``, the
same figures as JSON. See ``bench/README.md`` for what each figure means.
Figures are either *warm kernel* (memory already faulted in, JIT excluded:
what the code itself costs) or *end-to-end* (as a user calls it, JIT
excluded, fresh allocations included: on this VM the first touch of settled
memory is slow, see :mod:`measure`), or *bound* (memory bandwidth over the
bytes a kernel must stream per hit). Each timed figure also reports how many
CPUs other processes kept busy meanwhile: the machine may be shared.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numba
import numpy as np
import pyarrow

import eascal
from eascal import reference
from eascal.calib import calibrate, CalibrationConfig
from eascal.reco.passes import calibration_pass
from eascal.io import write_hits, write_json
from eascal.kernels import simulate as simulate_kernels
from eascal.sim.scenarios import paper_config, paper_geometry
from eascal.kernels.records import SimulatedDetectors
from eascal.sim.directions import direction_law
from eascal.sim.simulation import simulate

import bandwidth
import numpy_baseline
import compile as compiling
import read as reading
import scaling
from measure import (BUSY_CPUS, SETTLE_S, CpuMeter, Timings, memory_status, quiet,
                     repeat_timed, reset_peak_rss)

BENCH_DIR = Path(__file__).resolve().parent

#: Timed repetitions of every eascal figure (the median is reported).
REPEATS = 3
#: Seconds a NumPy baseline may take: fewer repetitions when one is slow.
BASELINE_BUDGET_S = 45.0
#: Largest estimated peak of the NumPy reference pass; a slice of the events beyond.
REFERENCE_MEMORY_BUDGET = 16e9
#: Bytes streamed from memory per hit by a pass: int32 detector index + float64
#: time, read once (the second loop over an event's hits hits the L1 cache).
PASS_BYTES_PER_HIT = 12
#: Bytes written per hit by the simulator: the same two columns.
SIMULATOR_BYTES_PER_HIT = 12

TARGET_PASS_MHITS = 150.0
TARGET_FAST_PASS_MHITS = 250.0
TARGET_CALIBRATE_S = 3.0
TARGET_MEMORY_RATIO = 2.5
TARGET_SIMULATOR_MHITS = 100.0


def progress(message: str) -> None:
    """One line of progress on stderr."""
    print(f"[bench {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


@dataclass
class Row:
    """One figure of the table.

    Attributes
    ----------
    id : str
        Label of the row (1, 1b, 2, 3a, …; see bench/README.md).
    figure : str
    kind : str
        'warm kernel', 'end-to-end' or 'bound'.
    value : float
    unit : str
        'Mhit/s', 's' or 'x' (a ratio).
    target : float or None
        Minimum for Mhit/s, maximum for seconds and ratios.
    baseline : float or None
        The NumPy figure beside it, same unit.
    note : str
        Printed under the table.
    other_cpus, baseline_other_cpus : float or None
        Mean CPUs other processes kept busy during the timed calls of the
        figure and of its baseline, None when too short to resolve: above
        :data:`measure.BUSY_CPUS` the figure is disturbed.
    """

    id: str
    figure: str
    kind: str
    value: float
    unit: str
    target: float | None = None
    baseline: float | None = None
    note: str = ""
    other_cpus: float | None = None
    baseline_other_cpus: float | None = None

    @property
    def higher_is_better(self) -> bool:
        return self.unit == "Mhit/s"

    @property
    def passed(self) -> bool | None:
        if self.target is None:
            return None
        return self.value >= self.target if self.higher_is_better else self.value <= self.target

    @property
    def speedup(self) -> float | None:
        if self.baseline is None or not self.higher_is_better:
            return None
        return self.value / self.baseline

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(target_kind=None if self.target is None else
                 (">=" if self.higher_is_better else "<="),
                 passed=self.passed, speedup=self.speedup)
        return d


# ================================================================= machine
def machine_info() -> dict:
    """CPU, memory, thread count and versions (run after a parallel kernel,
    so that numba's threading layer is known)."""
    cpu = "unknown"
    with open("/proc/cpuinfo", encoding="utf-8") as f:
        for line in f:
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    with open("/proc/meminfo", encoding="ascii") as f:
        mem_total = next(int(line.split()[1]) * 1024 for line in f if line.startswith("MemTotal"))
    return {"cpu": cpu, "logical_cpus": os.cpu_count(), "memory_bytes": mem_total,
            "numba_threads": numba.get_num_threads(), "threading_layer": numba.threading_layer(),
            "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "pyarrow": pyarrow.__version__,
            "eascal": eascal.__version__, "load_average": os.getloadavg()}


def warm_up_jit(geometry) -> None:
    """Compile (or load from the cache) every kernel the timings call."""
    sim = simulate(geometry, paper_config(n_events=2_000))
    calibrate(sim.hits, geometry, CalibrationConfig())


def mhits(n_hits: int, seconds: float) -> float:
    return n_hits / seconds / 1e6


def settle_time(n_hits: int) -> float:
    """Seconds to wait before an end-to-end call: :data:`measure.SETTLE_S`
    for a gigabyte of hits or more, proportionally less below."""
    return min(SETTLE_S, SETTLE_S * n_hits * SIMULATOR_BYTES_PER_HIT / 1e9)


# =============================================================== simulator
def fill_hits_arguments(geometry, config, sim, outputs) -> tuple:
    """Arguments of the ``fill_hits`` kernel, built as ``simulate()`` builds
    them, with the offsets of ``sim`` and the given output arrays."""
    probability = np.full(geometry.n_detectors, config.hit_probability)
    detectors = SimulatedDetectors(geometry.x, geometry.y, geometry.z, sim.true_offsets_ns,
                                   probability)
    return (config.seed, 0, sim.hits.event_offsets, direction_law(config), detectors,
            bool(np.all(probability >= 1.0)), float(config.jitter_ns), *outputs)


def bench_simulator(geometry, config, bw, settle_s):
    """Rows 4a-4c: simulate() end-to-end, the kernel on warm buffers, the
    NumPy baseline both ways and the write-bandwidth bound.

    Returns the rows, the raw timings and the last simulation, which the
    later rows use.
    """
    progress(f"simulate() end-to-end x{REPEATS}, each on settled memory")
    e2e = repeat_timed(lambda: simulate(geometry, config), REPEATS, settle_s=settle_s)
    sim = e2e.result
    n_hits, ne = sim.hits.n_hits, sim.hits.n_events

    progress("fill_hits kernel on warm buffers")
    outputs = (np.empty(n_hits, dtype=np.int32), np.empty(n_hits),
               *(np.empty(ne) for _ in range(4)))
    args = fill_hits_arguments(geometry, config, sim, outputs)
    simulate_kernels.fill_hits(*args)  # faults the buffers in
    if not np.array_equal(outputs[1], sim.hits.time_ns):
        raise RuntimeError("fill_hits called as here does not reproduce simulate()")
    kernel = repeat_timed(lambda: simulate_kernels.fill_hits(*args), REPEATS)

    progress("NumPy simulator on the same warm buffers, then end-to-end")
    numpy_warm = repeat_timed(
        lambda: numpy_baseline.fill_hits(config, geometry, sim.true_offsets_ns, *outputs),
        REPEATS, BASELINE_BUDGET_S)
    del outputs, args
    numpy_e2e = repeat_timed(lambda: numpy_baseline.simulate(geometry, config),
                             REPEATS, BASELINE_BUDGET_S, settle_s=settle_s)

    hit_bytes = sim.hits.detector_index.nbytes + sim.hits.time_ns.nbytes
    bound = bw["write"] / SIMULATOR_BYTES_PER_HIT / 1e6
    kernel_rate = mhits(n_hits, kernel.median)
    rows = [
        Row("4a", "simulate()", "end-to-end", mhits(n_hits, e2e.median), "Mhit/s",
            TARGET_SIMULATOR_MHITS, mhits(n_hits, numpy_e2e.median),
            f"median of {len(e2e.seconds)} calls, {e2e.median:.2f} s each; includes allocating "
            f"the {hit_bytes / 1e9:.2f} GB of hit columns, whose first touch alone takes "
            f"~{hit_bytes / bw['first_touch']:.2f} s here; NumPy end-to-end: median of "
            f"{len(numpy_e2e.seconds)}",
            e2e.contention, numpy_e2e.contention),
        Row("4b", "simulate: fill_hits kernel", "warm kernel", kernel_rate, "Mhit/s",
            TARGET_SIMULATOR_MHITS, mhits(n_hits, numpy_warm.median),
            f"median of {len(kernel.seconds)} on buffers already faulted in; NumPy "
            f"(numpy_baseline, 1 thread, chunks of {numpy_baseline.CHUNK_EVENTS} events) "
            f"into the same buffers, median of {len(numpy_warm.seconds)}",
            kernel.contention, numpy_warm.contention),
        Row("4c", "  bound: 12 B/hit written", "bound", bound, "Mhit/s",
            note=f"write bandwidth {bw['write'] / 1e9:.1f} GB/s / {SIMULATOR_BYTES_PER_HIT} B "
                 f"(int32 index + float64 time); the kernel runs at "
                 f"{100 * kernel_rate / bound:.0f} % of it"),
    ]
    details = {"simulate": e2e.to_dict(), "fill_hits": kernel.to_dict(),
               "numpy_fill_hits": numpy_warm.to_dict(), "numpy_simulate": numpy_e2e.to_dict()}
    return rows, details, sim


# =================================================== simulate end to end
#: Row 4d's baseline in a fresh process: the path of ``eascal simulate`` before
#: it wrote hits as they were made: the whole simulation in memory
#: (``simulate()``), then ``write_hits`` and the events' truth.
SIMULATE_WHOLE_SCRIPT = """
import sys
from pathlib import Path
from eascal import io
from eascal.sim.scenarios import paper_config, paper_geometry
from eascal.sim.simulation import simulate
out = Path(sys.argv[2])
out.mkdir()
geometry = paper_geometry()
sim = simulate(geometry, paper_config(n_events=int(sys.argv[1])))
io.write_hits(sim.hits, geometry, out / "hits.parquet")
io.write_events(out / "truth_events.parquet", sim.truth_events())
"""


#: Runs ``sys.argv[1:]`` and prints its wall time (spawn to exit) and peak
#: RSS. Measured from this small process, not from the benchmark: a child
#: forked from a process counts that process's resident memory in its peak
#: (Linux keeps the high-water mark of the memory it had before exec).
_TIMED_CHILD = """
import os, subprocess, sys, time
start = time.perf_counter()
child = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL)
_, status, usage = os.wait4(child.pid, 0)
print(time.perf_counter() - start, usage.ru_maxrss * 1024,  # kB on Linux
      os.waitstatus_to_exitcode(status))
"""


def fresh_process(argv: list[str]) -> tuple[float, int]:
    """Wall time (spawn to exit, s) and peak RSS (bytes) of a fresh process."""
    out = subprocess.run([sys.executable, "-c", _TIMED_CHILD, *argv], capture_output=True,
                         text=True, check=True)
    seconds, rss, code = out.stdout.split()
    if int(code) != 0:
        raise RuntimeError(f"{' '.join(argv)} failed:\n{out.stderr}")
    return float(seconds), int(rss)


def parquet_encoding_seconds(sim, geometry, path: Path) -> float:
    """Seconds pyarrow's ParquetWriter spends on the hits of ``sim`` as
    ``write_hits`` lays them out (row groups, the options of every column of
    ``eascal.io.parquet_integrity.write_options``, page checksums), the columns
    of each row group made before its clock starts: encoding, compression,
    checksums and writing, nothing of eascal's."""
    import pyarrow.parquet as pq

    from eascal.io.formats import ROW_GROUP_ROWS, event_of_rows, file_detector_ids
    from eascal.io.parquet_integrity import write_options

    hits, ids = sim.hits, file_detector_ids(geometry)
    schema = pyarrow.schema([pyarrow.field(name, kind, nullable=False) for name, kind in
                             (("event_id", pyarrow.int64()), ("detector_id", pyarrow.int32()),
                              ("time_ns", pyarrow.float64()))])
    seconds = 0.0
    with pq.ParquetWriter(path, schema, **write_options(schema)) as writer:
        for start in range(0, hits.n_hits, ROW_GROUP_ROWS):
            stop = min(start + ROW_GROUP_ROWS, hits.n_hits)
            table = pyarrow.Table.from_arrays(
                [event_of_rows(hits, start, stop), ids[hits.detector_index[start:stop]],
                 hits.time_ns[start:stop]], schema=schema)
            t = time.perf_counter()
            writer.write_table(table, row_group_size=ROW_GROUP_ROWS)
            seconds += time.perf_counter() - t
    return seconds


def bench_simulate_command(sim, geometry, settle_s):
    """Rows 4d and 4e: ``eascal simulate`` end to end against the whole
    simulation then written, both fresh processes, best of :data:`REPEATS`
    interleaved; and pyarrow's encoding of the same hits, its bound."""
    n_events, n_hits = sim.hits.n_events, sim.hits.n_hits
    runs = {"command": Timings(), "whole": Timings()}
    peak = {"command": 0, "whole": 0}
    with tempfile.TemporaryDirectory(prefix="eascal-bench-simulate-") as tmp:
        def argv(name: str, k: int) -> tuple[list[str], Path]:
            out = Path(tmp) / f"{name}{k}"
            if name == "command":
                return [sys.executable, "-m", "eascal.cli", "simulate", "--output", str(out),
                        "--events", str(n_events), "--quiet"], out
            return [sys.executable, "-c", SIMULATE_WHOLE_SCRIPT, str(n_events), str(out)], out

        progress(f"eascal simulate end to end vs simulate() + write_hits, fresh processes, "
                 f"best of {REPEATS} interleaved")
        for k in range(REPEATS):
            for name, timings in runs.items():
                command, out = argv(name, k)
                quiet.wait(settle_s)
                with CpuMeter() as meter:
                    _, rss = fresh_process(command)
                timings.add(meter)
                peak[name] = max(peak[name], rss)
                # The next run's file must not share the page cache with this one.
                subprocess.run(["rm", "-rf", str(out)], check=True)
        progress("pyarrow's encoding of the same hits")
        quiet.wait(settle_s)
        encode = min(parquet_encoding_seconds(sim, geometry, Path(tmp) / f"bound{k}.parquet")
                     for k in range(REPEATS))
    best = {name: min(t.seconds) for name, t in runs.items()}
    rate = mhits(n_hits, best["command"])
    bound = mhits(n_hits, encode)
    rows = [
        Row("4d", "eascal simulate, end to end", "end-to-end", rate, "Mhit/s",
            TARGET_SIMULATOR_MHITS, mhits(n_hits, best["whole"]),
            f"`eascal simulate --events {n_events}` (the four files of a run), spawn to exit, "
            f"best of {REPEATS}: {best['command']:.2f} s, peak RSS "
            f"{peak['command'] / 1e6:.0f} MB; baseline: the same showers by simulate() then "
            f"write_hits and the truth, in a fresh process: {best['whole']:.2f} s, peak RSS "
            f"{peak['whole'] / 1e6:.0f} MB; {100 * rate / bound:.0f} % of 4e",
            runs["command"].contention, runs["whole"].contention),
        Row("4e", "  bound: pyarrow encoding the hits", "bound", bound, "Mhit/s",
            note=f"ParquetWriter.write_table of the same columns in write_hits's layout "
                 f"(2**20-row groups, plain pages, LZ4 ids, uncompressed times, statistics, "
                 f"page checksums), the columns made before the clock: {encode:.2f} s, best "
                 f"of {REPEATS}, one thread (pyarrow encodes a file's row groups one after the "
                 f"other and the columns of one row group one after the other)"),
    ]
    details = {name: t.to_dict() for name, t in runs.items()}
    details.update(peak_rss=peak, pyarrow_encoding_s=encode)
    return rows, details


# ==================================================================== pass
def reference_pass(hits, geometry, n_events):
    """The NumPy reference pass on the first ``n_events`` events."""
    nd = geometry.n_detectors
    event_offsets = hits.event_offsets[:n_events + 1]
    n_hits = int(event_offsets[-1])
    return reference.calibration_pass(event_offsets, hits.detector_index[:n_hits],
                                      hits.time_ns[:n_hits], geometry.x, geometry.y,
                                      geometry.z, np.zeros(nd), np.ones(nd, dtype=bool))


def reference_slice(hits, geometry) -> tuple[int, float]:
    """Events the NumPy reference pass may take within the memory budget.

    Runs it on ~1 % of the events (at least 10⁴) and measures its peak
    memory per hit.

    Returns
    -------
    n_events : int
    bytes_per_hit : float
        Peak memory of its temporaries, per hit.
    """
    ne = hits.n_events
    probe = min(ne, max(10_000, ne // 100))
    rss = memory_status()["rss"]
    reset_peak_rss()
    reference_pass(hits, geometry, probe)
    bytes_per_hit = (memory_status()["hwm"] - rss) / hits.event_offsets[probe]
    hits_per_event = hits.n_hits / ne
    fitting = int(REFERENCE_MEMORY_BUDGET / (bytes_per_hit * hits_per_event))
    return min(ne, fitting), bytes_per_hit


def bench_pass(sim, geometry, bw, settle_s):
    """Rows 1, 1b and 1c: one calibration pass with the general kernel, numba
    and NumPy, its bound, and the fast pass (eascal.kernels.fastpass, the
    default selection's kernel) beside the general one, their calls interleaved."""
    hits = sim.hits
    ne, nd = hits.n_events, geometry.n_detectors
    offsets, used = np.zeros(nd), np.ones(nd, dtype=bool)
    buffers = (np.empty(ne, dtype=np.int8), np.empty(ne), np.empty(ne))

    def general_pass():
        return calibration_pass(hits, geometry, offsets, used, None, buffers, fast=False)

    def fast_pass():
        return calibration_pass(hits, geometry, offsets, used, None, buffers)

    progress(f"calibration pass (numba), general and fast kernels x{REPEATS}, interleaved, "
             "after a warm-up")
    general_pass()
    fast_pass()
    timed, fast = Timings(), Timings()
    for _ in range(REPEATS):
        for timings, fn in ((timed, general_pass), (fast, fast_pass)):
            quiet.wait()
            with CpuMeter() as meter:
                fn()
            timings.add(meter)
    rate = mhits(hits.n_hits, timed.median)
    fast_rate = mhits(hits.n_hits, fast.median)

    n_ref, bytes_per_hit = reference_slice(hits, geometry)
    n_ref_hits = int(hits.event_offsets[n_ref])
    progress(f"calibration pass (NumPy reference) on {n_ref} events")
    ref = repeat_timed(lambda: reference_pass(hits, geometry, n_ref), REPEATS,
                       BASELINE_BUDGET_S, settle_s=settle_s)
    scope = ("all events" if n_ref == ne else
             f"a slice of {n_ref} events, {n_ref_hits:.3g} hits: the whole would need "
             f"~{bytes_per_hit * hits.n_hits / 1e9:.0f} GB")
    bound = bw["read"] / PASS_BYTES_PER_HIT / 1e6
    rows = [
        Row("1", "calibration pass (numba, general kernel)", "warm kernel", rate, "Mhit/s",
            TARGET_PASS_MHITS,
            mhits(n_ref_hits, ref.median),
            f"median of {len(timed.seconds)} after a warm-up pass, {numba.get_num_threads()} "
            f"threads; NumPy reference (eascal.reference, 1 thread) on {scope}, median of "
            f"{len(ref.seconds)} ({ref.median:.1f} s each); it allocates ~{bytes_per_hit:.0f} "
            "B/hit of temporaries per call, so its figure includes their first touch",
            timed.contention, ref.contention),
        Row("1b", "  bound: 12 B/hit read", "bound", bound, "Mhit/s",
            note=f"read bandwidth {bw['read'] / 1e9:.1f} GB/s / {PASS_BYTES_PER_HIT} B "
                 f"(int32 index + float64 time, read once per hit); the pass runs at "
                 f"{100 * rate / bound:.0f} % of it, the fast pass at "
                 f"{100 * fast_rate / bound:.0f} %"),
        Row("1c", "fast pass (default selection)", "warm kernel", fast_rate, "Mhit/s",
            TARGET_FAST_PASS_MHITS, rate,
            f"calibration_pass(…) with the default selection: eascal.kernels.fastpass, the "
            f"same bits as the general kernel; baseline: the general kernel of row 1 "
            f"(fast=False), calls interleaved, median of {len(fast.seconds)} each",
            fast.contention, timed.contention),
    ]
    details = {"pass": timed.to_dict(), "fast_pass": fast.to_dict(),
               "reference_pass": ref.to_dict(),
               "reference_events": n_ref, "reference_hits": n_ref_hits,
               "reference_bytes_per_hit": bytes_per_hit}
    return rows, details


# =============================================================== calibrate
def bench_calibrate(sim, geometry, settle_s):
    """Rows 2, 3a and 3b: calibrate() end-to-end, its time and peak memory."""
    hits = sim.hits
    timed = Timings()
    resident, process, passes = [], [], []
    progress(f"calibrate() end-to-end x{REPEATS}, each on settled memory")
    for _ in range(REPEATS):
        quiet.wait(settle_s)
        rss = memory_status()["rss"]
        reset_peak_rss()
        with CpuMeter() as meter:
            result = calibrate(hits, geometry, CalibrationConfig())
        peak = memory_status()["hwm"]
        timed.add(meter)
        resident.append((peak - rss + hits.nbytes) / hits.nbytes)
        process.append(peak / hits.nbytes)
        passes.append(result.passes)
        del result
    wall = timed.median
    rows = [
        Row("2", "calibrate(), Sec. 3.1", "end-to-end", wall, "s", TARGET_CALIBRATE_S,
            note=f"median of {len(timed.seconds)}; {passes[-1]} passes ({wall / passes[-1]:.2f} s "
                 "per pass, result included); simulation and JIT excluded",
            other_cpus=timed.contention),
        Row("3a", "calibrate peak / hits", "end-to-end", max(resident), "x",
            TARGET_MEMORY_RATIO,
            note=f"(VmHWM - RSS before + hits.nbytes) / hits.nbytes, worst of "
                 f"{len(timed.seconds)}; hits.nbytes = {hits.nbytes / 1e9:.3f} GB"),
        Row("3b", "calibrate process VmHWM / hits", "end-to-end", max(process), "x",
            TARGET_MEMORY_RATIO,
            note="whole benchmark process (interpreter, numba, the simulation's truth "
                 "arrays) at its peak during calibrate(), over hits.nbytes"),
    ]
    details = dict(timed.to_dict(), passes=passes, peak_resident_ratio=resident,
                   peak_process_ratio=process, hits_nbytes=hits.nbytes)
    return rows, details


def bench_parquet(sim, geometry, settle_s):
    """Row 3c: read the hits from Parquet and calibrate, in a fresh process."""
    with tempfile.TemporaryDirectory(prefix="eascal-bench-") as tmp:
        path = Path(tmp) / "hits.parquet"
        progress("writing the hits to Parquet")
        start = time.perf_counter()
        write_hits(sim.hits, geometry, path)
        write_s = time.perf_counter() - start
        file_bytes = path.stat().st_size
        progress("reading and calibrating them in a subprocess")
        quiet.wait(settle_s)
        with CpuMeter() as meter:
            worker = subprocess.run(
                [sys.executable, str(BENCH_DIR / "parquet_worker.py"), str(path)],
                capture_output=True, text=True)
    if worker.returncode != 0:
        raise RuntimeError(f"parquet_worker.py failed:\n{worker.stderr}")
    w = json.loads(worker.stdout)
    nbytes = w["hits_nbytes"]
    rows = [
        Row("3c", "Parquet read + calibrate, VmHWM / hits", "end-to-end",
            w["process_peak"] / nbytes, "x", TARGET_MEMORY_RATIO,
            note=f"fresh process: VmHWM {w['read_peak'] / 1e9:.2f} GB after read_hits() "
                 f"({w['read_s']:.1f} s), {w['calibrate_peak'] / 1e9:.2f} GB during calibrate() "
                 f"({w['calibrate_s']:.2f} s, {w['passes']} passes; RSS before it "
                 f"{w['rss_before_calibrate'] / 1e9:.2f} GB); hits.nbytes {nbytes / 1e9:.3f} GB, "
                 f"RSS after start-up {w['rss_start'] / 1e9:.2f} GB; file {file_bytes / 1e9:.2f} GB "
                 f"(in the page cache), written in {write_s:.1f} s, then deleted",
            other_cpus=meter.other_cpus),
    ]
    return rows, dict(w, write_s=write_s, file_bytes=file_bytes)


def bench_read(sim, geometry, settle_s):
    """Rows 5a-5c: read_hits and eascal calibrate against pyarrow's read_table
    of the same file, as fresh processes (bench/read.py)."""
    quiet.wait(settle_s)
    with CpuMeter() as meter:
        out = reading.run(sim.hits, geometry, progress=progress)
    gb = 1e9

    def read_note(r: dict, written: str) -> str:
        return (f"file written by {written} ({r['file_bytes'] / gb:.2f} GB, in the page cache): "
                f"read_hits {r['eascal_s']:.2f} s, read_table {r['pyarrow_s']:.2f} s, best of "
                f"{r['repeats']} interleaved fresh processes; peak RSS {r['eascal_peak_rss'] / gb:.2f}"
                f" GB vs {r['pyarrow_peak_rss'] / gb:.2f} GB")

    c = out["calibrate"]
    rows = [
        Row("5a", "read_hits / read_table, pyarrow-written file", "end-to-end",
            out["plain"]["ratio"], "x", reading.TARGET_READ_RATIO,
            note=read_note(out["plain"], "pq.write_table defaults"), other_cpus=meter.other_cpus),
        Row("5b", "read_hits / read_table, eascal-written file", "end-to-end",
            out["eascal_file"]["ratio"], "x", reading.TARGET_READ_RATIO,
            note=read_note(out["eascal_file"], "eascal.io.write_hits (page checksums)"),
            other_cpus=meter.other_cpus),
        Row("5c", "eascal calibrate / read_table, processes", "end-to-end", c["ratio"], "x",
            reading.TARGET_CALIBRATE_RATIO,
            note=f"`eascal calibrate` of the pyarrow-written file {c['eascal_s']:.2f} s, a process "
                 f"that only runs read_table {c['pyarrow_s']:.2f} s, spawn to exit, best of "
                 f"{c['repeats']} interleaved", other_cpus=meter.other_cpus),
    ]
    return rows, out


# =================================================================== table
def format_value(value: float | None, unit: str) -> str:
    if value is None:
        return "-"
    if unit == "Mhit/s":
        return f"{value:.1f} Mhit/s" if value < 1000 else f"{value:.0f} Mhit/s"
    if unit == "s":
        return f"{value:.2f} s"
    return f"{value:.2f}x"


def format_load(cpus: float | None) -> str:
    return "-" if cpus is None else f"{cpus:.2f}"


def format_loads(row: Row) -> str:
    """'figure' or 'figure / baseline' loads of other processes."""
    if row.baseline is None:
        return format_load(row.other_cpus)
    return f"{format_load(row.other_cpus)} / {format_load(row.baseline_other_cpus)}"


def format_target(row: Row) -> str:
    if row.target is None:
        return "-"
    return ("≥ " if row.higher_is_better else "≤ ") + format_value(row.target, row.unit)


def print_report(scenario: dict, machine: dict, bw: dict, rows: list[Row],
                 settle_s: float) -> None:
    """The header, the table and its notes, on stdout."""
    print("eascal benchmark: paper Sec. 3.1 scenario, "
          f"{scenario['n_detectors']} detectors, {scenario['n_events']} events, "
          f"{scenario['n_hits']:.3g} hits, jitter {scenario['jitter_ns']} ns")
    print(f"CPU {machine['cpu']}, {machine['logical_cpus']} logical CPUs, "
          f"{machine['memory_bytes'] / 2**30:.1f} GiB; numba {machine['numba']} "
          f"({machine['numba_threads']} threads, {machine['threading_layer']}), "
          f"numpy {machine['numpy']}, pyarrow {machine['pyarrow']}, "
          f"Python {machine['python']}, eascal {machine['eascal']}")
    print("load average at start: " + ", ".join(f"{v:.2f}" for v in machine["load_average"]))
    print(f"memory bandwidth ({bw['n_bytes'] / 2**30:.0f} GiB float64 array, warm, median of 5): "
          f"read {bw['read'] / 1e9:.1f} GB/s (numba parallel sum), "
          f"{bw['read_numpy'] / 1e9:.1f} GB/s (numpy a.sum(), 1 thread); "
          f"write {bw['write'] / 1e9:.1f} GB/s (numba parallel fill); "
          f"first touch of fresh memory {bw['first_touch'] / 1e9:.2f} GB/s "
          f"(other CPUs {format_load(bw['other_cpus'])})")
    print()
    header = ("#", "figure", "kind", "measured", "target", "result", "NumPy baseline",
              "speed-up", "other CPUs")
    table = [header]
    for r in rows:
        result = {True: "PASS", False: "FAIL", None: "-"}[r.passed]
        speedup = "-" if r.speedup is None else f"{r.speedup:.1f}x"
        table.append((r.id, r.figure, r.kind, format_value(r.value, r.unit), format_target(r),
                      result, format_value(r.baseline, r.unit), speedup, format_loads(r)))
    widths = [max(len(line[i]) for line in table) for i in range(len(header))]
    right = {3, 4, 6, 7, 8}
    for k, line in enumerate(table):
        print("  ".join(cell.rjust(w) if i in right else cell.ljust(w)
                        for i, (cell, w) in enumerate(zip(line, widths))).rstrip())
        if k == 0:
            print("  ".join("-" * w for w in widths))
    print()
    print("warm kernel: memory already faulted in, JIT excluded. end-to-end: as a user calls "
          f"it, JIT excluded, each call started {settle_s:.1f} s after the previous one's "
          "memory was freed, so that fresh allocations pay the full first touch. bound: "
          "memory bandwidth / bytes per hit. other CPUs: mean CPUs that other processes "
          "(kernel threads included) kept busy during the timed calls, of the figure / of its "
          f"baseline ('-': under 1 s in all); the calls waited {quiet.waited_s:.0f} s in all "
          "for a quiet machine.")
    for r in rows:
        print(f"{r.id:>3}: {r.note}")
    disturbed = [r.id for r in rows
                 if max(r.other_cpus or 0.0, r.baseline_other_cpus or 0.0) > BUSY_CPUS]
    bandwidth_disturbed = (bw["other_cpus"] or 0.0) > BUSY_CPUS
    if disturbed or bandwidth_disturbed:
        print(f"WARNING: other processes used more than {BUSY_CPUS} CPUs during rows "
              f"{', '.join(disturbed) or '-'}"
              + (" and the bandwidth measurement" if bandwidth_disturbed else "")
              + ": those figures are pessimistic; run again on a quiet machine.")


# ==================================================================== main
def load_sapphire_bench():
    """bench/sapphire.py as a module named ``bench_sapphire``: under its own
    name it would shadow the sapphire package it compares with."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_sapphire", BENCH_DIR / "sapphire.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module        # its dataclass looks its module up
    spec.loader.exec_module(module)
    return module


def bench_compile():
    """Rows 6a-6b: a command with numba's cache empty against the same command
    warm, fresh processes side by side (bench/compile.py)."""
    with CpuMeter() as meter:
        out = compiling.run(progress=progress)

    def row(rid, name):
        r = out[name]
        return Row(rid, f"first-run compile: eascal {name}, cold cache (warm beside)", "end-to-end",
                   r["cold_s"], "s", baseline=r["warm_s"],
                   note=f"`eascal {' '.join(r['argv'])}`: {r['cold_s']:.1f} s with NUMBA_CACHE_DIR "
                        f"empty, {r['warm_s']:.1f} s warm ({r['cache_files']} cache files); "
                        f"compiling line shown cold {r['cold_announced']}, warm "
                        f"{r['warm_announced']}", other_cpus=meter.other_cpus)

    return [row("6a", "simulate"), row("6b", "calibrate")], out


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--events", type=int, default=1_000_000,
                        help="showers to simulate (default 1e6, the paper's; scale down "
                             "for a quick check)")
    parser.add_argument("--json", type=Path, metavar="PATH",
                        help="also write the figures as JSON to PATH")
    parser.add_argument("--scaling", choices=("full", "quick", "none"), default=None,
                        help="then the scaling benchmark and the KM2A solver comparison "
                             "(bench/scaling.py): full sizes (default with the default "
                             "--events), small sizes (default otherwise), or none")
    parser.add_argument("--out-of-core", choices=("full", "quick", "none"), default=None,
                        help="then calibrate out of core, every pass reading Parquet against "
                             "the columnar cache (bench/out_of_core.py --cache): 1e8 hits "
                             "(full, default with the default --events) or 1e6 (quick, "
                             "default otherwise)")
    parser.add_argument("--sapphire", choices=("full", "quick", "none"), default=None,
                        help="then eascal against sapphire, HiSPARC's method (bench/sapphire.py; "
                             "needs hisparc-sapphire): 10 seeds of 5e4 showers per case "
                             "(default with the default --events), of 5e3 (default otherwise), "
                             "or none")
    args = parser.parse_args(argv)
    if args.scaling is None:
        args.scaling = "full" if args.events == 1_000_000 else "quick"
    if args.sapphire is None:
        args.sapphire = "full" if args.events == 1_000_000 else "quick"
    if args.out_of_core is None:
        args.out_of_core = "full" if args.events == 1_000_000 else "quick"
    if args.events < 1:
        parser.error("--events must be at least 1")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    geometry = paper_geometry()
    config = paper_config(n_events=args.events)
    numpy_baseline.check_supported(config)

    progress("compiling kernels")
    bandwidth.compile_kernels()
    warm_up_jit(geometry)
    machine = machine_info()
    progress("memory bandwidth")
    bw = bandwidth.measure()

    settle_s = settle_time(config.n_events * geometry.n_detectors)
    sim_rows, sim_details, sim = bench_simulator(geometry, config, bw, settle_s)
    command_rows, sim_details["command"] = bench_simulate_command(sim, geometry, settle_s)
    sim_rows += command_rows
    pass_rows, pass_details = bench_pass(sim, geometry, bw, settle_s)
    cal_rows, cal_details = bench_calibrate(sim, geometry, settle_s)
    pq_rows, pq_details = bench_parquet(sim, geometry, settle_s)
    read_rows, read_details = bench_read(sim, geometry, settle_s)
    compile_rows, compile_details = bench_compile()
    rows = pass_rows + cal_rows + pq_rows + sim_rows + read_rows + compile_rows

    scenario = {"n_events": config.n_events, "n_detectors": geometry.n_detectors,
                "n_hits": sim.hits.n_hits, "jitter_ns": config.jitter_ns,
                "simulation_config": config.to_dict()}
    print_report(scenario, machine, bw, rows, settle_s)
    elapsed = time.perf_counter() - start
    print(f"\nbenchmark wall time {elapsed:.0f} s")
    scaling_out = None
    if args.scaling != "none":
        sim = None  # its 1.2 GB of hits: the scaling workers are fresh processes
        progress(f"scaling benchmark ({args.scaling})")
        sys.stdout.flush()
        scaling_out = scaling.run(quick=args.scaling == "quick")
        print(f"\nmake bench wall time {time.perf_counter() - start:.0f} s")
    sapphire_out = None
    if args.sapphire != "none":
        progress(f"eascal vs sapphire ({args.sapphire})")
        sys.stdout.flush()
        side_by_side = load_sapphire_bench()
        n_events = side_by_side.DAY["n_events"] if args.sapphire == "full" else 5_000
        sapphire_out = [r.to_dict() for r in side_by_side.run(seeds=10, n_events=n_events)]
        print(f"\nmake bench wall time {time.perf_counter() - start:.0f} s")
    out_of_core_out = None
    if args.out_of_core != "none":
        # Its own fresh processes (bench/out_of_core.py --cache): cold passes
        # against the columnar cache, on eascal's and plain pyarrow's files.
        sim = None  # its hits: the workers are fresh processes
        hits = "1e8" if args.out_of_core == "full" else "1e6"
        progress(f"out of core, cold and cached ({hits} hits)")
        sys.stdout.flush()
        with tempfile.TemporaryDirectory() as tmp:
            out_json = Path(tmp) / "out_of_core.json"
            subprocess.run([sys.executable, str(BENCH_DIR / "out_of_core.py"), "--cache",
                            "--hits", hits, "--json", str(out_json)], check=True)
            out_of_core_out = json.loads(out_json.read_text())
        print(f"\nmake bench wall time {time.perf_counter() - start:.0f} s")
    if args.json is not None:
        write_json(args.json, {
            "scenario": scenario, "machine": machine, "bandwidth_bytes_per_s": bw,
            "settle_s": settle_s, "rows": [r.to_dict() for r in rows],
            "details": {"simulator": sim_details, "pass": pass_details,
                        "calibrate": cal_details, "parquet": pq_details,
                        "read": read_details, "compile": compile_details},
            "wall_time_s": elapsed, "scaling": scaling_out, "sapphire": sapphire_out,
            "out_of_core": out_of_core_out})
    return 0


if __name__ == "__main__":
    sys.exit(main())
