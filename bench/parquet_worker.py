"""Read a hits Parquet file and calibrate it, in a fresh process; print JSON.

Run by ``bench/run.py`` as ``python bench/parquet_worker.py HITS.parquet``,
so that the process's peak RSS (VmHWM) is that of reading and calibrating
alone. The numba kernels are loaded (from the on-disk cache) by a tiny
calibration before the file is read, so that the timings exclude the JIT.

Printed on stdout, one JSON object, sizes in bytes and times in seconds:
``rss_start`` (after the warm-up), ``read_s``, ``read_peak`` (VmHWM after
the read), ``rss_before_calibrate``, ``calibrate_s``, ``calibrate_peak``
(VmHWM of the calibration alone, after a reset), ``process_peak``
(the larger of the two: the whole process), ``hits_nbytes``, ``passes``.
"""

from __future__ import annotations

import json
import sys
import time

from eascal.calib import calibrate, CalibrationConfig
from eascal.io import read_hits
from eascal.sim.scenarios import paper_config, paper_geometry
from eascal.sim.simulation import simulate

from measure import memory_status, reset_peak_rss


def main(path: str) -> dict:
    """Warm up, read ``path``, calibrate it and return the figures."""
    geometry = paper_geometry()
    warm = simulate(geometry, paper_config(n_events=2_000))
    calibrate(warm.hits, geometry, CalibrationConfig())
    del warm
    out = {"rss_start": memory_status()["rss"]}

    start = time.perf_counter()
    hits = read_hits(path, geometry)
    out["read_s"] = time.perf_counter() - start
    out["read_peak"] = memory_status()["hwm"]

    out["rss_before_calibrate"] = memory_status()["rss"]
    reset_peak_rss()
    start = time.perf_counter()
    result = calibrate(hits, geometry, CalibrationConfig())
    out["calibrate_s"] = time.perf_counter() - start
    out["calibrate_peak"] = memory_status()["hwm"]
    out["process_peak"] = max(out["read_peak"], out["calibrate_peak"])
    out["hits_nbytes"] = hits.nbytes
    out["passes"] = result.passes
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1])))
