"""The benchmark calls the simulator kernel directly: pin that call to what
simulate() does, so that a change of the kernel's arguments fails here and
not at `make bench` time."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from eascal.kernels import simulate as simulate_kernels
from eascal.sim.scenarios import paper_config, paper_geometry
from eascal.sim.simulation import simulate


def _load_bench(name):
    """bench/NAME.py as a module (bench/ is not a package)."""
    path = Path(__file__).resolve().parents[1] / "bench" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"eascal_bench_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    sys.path.insert(0, str(path.parent))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(path.parent))
    return module


def _bench_module():
    return _load_bench("run")


def test_bench_kernel_call_reproduces_simulate():
    bench = _bench_module()
    geometry, config = paper_geometry(), paper_config(n_events=500)
    sim = simulate(geometry, config)
    n_hits, ne = sim.hits.n_hits, sim.hits.n_events
    outputs = (np.empty(n_hits, dtype=np.int32), np.empty(n_hits),
               *(np.empty(ne) for _ in range(4)))
    simulate_kernels.fill_hits(*bench.fill_hits_arguments(geometry, config, sim, outputs))
    np.testing.assert_array_equal(outputs[1], sim.hits.time_ns)
    np.testing.assert_array_equal(outputs[0], sim.hits.detector_index)


# ------------------------------------------------ bench/scaling.py helpers
def _scaling_module():
    return _load_bench("scaling")


def test_scaling_rms_error_is_mean_subtracted_over_common_detectors():
    scaling = _scaling_module()
    reference = np.array([0.0, 1.0, 2.0, 3.0])
    # A common shift is no error; a NaN detector is left out of both.
    assert scaling.rms_error(reference + 5.0, reference) == 0.0
    offsets = np.array([0.0, 1.0, 2.0, np.nan]) + np.array([1.0, -1.0, 0.0, 0.0])
    # On detectors 0-2: d = (1, -1, 0) - mean 0 -> RMS sqrt(2/3).
    assert np.isclose(scaling.rms_error(offsets, reference), np.sqrt(2.0 / 3.0))


def test_scaling_passes_to_threshold_on_a_hand_made_history():
    scaling = _scaling_module()
    reference = np.zeros(3)
    history = [(1, np.array([1.0, -1.0, 0.0])),      # RMS sqrt(2/3) = 0.816
               (3, np.array([0.1, -0.1, 0.0])),      # 0.0816
               (4, np.array([0.01, -0.01, 0.0])),    # 0.00816
               (7, np.array([1e-4, -1e-4, 0.0]))]    # 8.2e-5
    errors = scaling.error_history(history, reference)
    assert [p for p, _ in errors] == [1, 3, 4, 7]
    assert np.allclose([e for _, e in errors], np.sqrt(2 / 3) * np.array([1, 0.1, 0.01, 1e-4]))
    assert scaling.passes_to_threshold(errors, 1.0) == 1
    assert scaling.passes_to_threshold(errors, 0.5) == 3
    assert scaling.passes_to_threshold(errors, 1e-2) == 4
    assert scaling.passes_to_threshold(errors, 1e-3) == 7
    assert scaling.passes_to_threshold(errors, 1e-5) is None
    assert scaling.passes_to_threshold([], 1.0) is None


def test_scaling_summary_counts_passes_and_ratios():
    scaling = _scaling_module()
    ref = [0.0, 0.0, 0.0]

    def run(passes, scales):
        return {"offsets": [scales[-1] * v for v in (1.0, -1.0, 0.0)],
                "history_passes": passes, "history_s": [0.5 * p for p in passes],
                "history": [[s, -s, 0.0] for s in scales], "residual_floor_ns": 0.05}

    data = {"runs": {"reference": {"offsets": ref, "residual_floor_ns": 0.05},
                     "iterate": run([1, 10, 20, 30, 40], [1.0, 1e-2, 1e-3, 1e-4, 1e-5]),
                     "cg": run([1, 2, 3, 4], [1.0, 1e-2, 1e-4, 1e-6])}}
    out = scaling.summarise_comparison(data)
    assert [t for _, t in out["thresholds"]] == [0.05, 1e-3, 1e-4, 1e-5]
    # error = 0.816 * scale: below 0.05 from scale 1e-2, below 1e-3 from 1e-3, ...
    assert out["runs"]["iterate"]["passes_to"] == [10, 20, 30, 40]
    assert out["runs"]["cg"]["passes_to"] == [2, 3, 3, 4]
    assert np.allclose(out["cg_over_iterate"], [0.2, 0.15, 0.1, 0.1])
    assert out["runs"]["cg"]["seconds_to"] == [1.0, 1.5, 1.5, 2.0]
    assert np.allclose(out["cg_over_iterate_seconds"], [0.2, 0.15, 0.1, 0.1])
    assert "history" not in out["runs"]["cg"] and "offsets" not in out["runs"]["cg"]


def test_scaling_loglog_slope_and_out_of_core_rows(tmp_path):
    scaling = _scaling_module()
    x = np.array([1e6, 1e7, 1e8])
    assert np.isclose(scaling.loglog_slope(x, 3.0 * x ** 2), 2.0)
    assert np.isclose(scaling.loglog_slope(x, np.full(3, 7.0)), 0.0)
    assert scaling.loglog_slope([1e6], [1.0]) is None
    assert scaling.load_out_of_core(tmp_path / "missing.json") == []
    log = tmp_path / "ooc.log"
    log.write_text("[out_of_core 19:00:00] generating\n"
                   "hits=1000000000 events=12500000 calibrate_s=321.5 passes=3 "
                   "peak_rss_MiB=812.3 converged=True\n")
    (row,) = scaling.load_out_of_core(log)
    assert row["hits"] == 1_000_000_000 and row["passes"] == 3
    assert row["calibrate_s"] == 321.5 and row["converged"] is True
    js = tmp_path / "ooc.json"
    js.write_text('[{"hits": 1e9, "calibrate_s": 300.0, "passes": 3}]')
    assert scaling.load_out_of_core(js)[0]["calibrate_s"] == 300.0


# ------------------------------------------------ bench/sapphire.py
def _sapphire_module():
    """bench/sapphire.py, loaded as bench/run.py does (under its own name it
    would shadow the sapphire package)."""
    return _bench_module().load_sapphire_bench()


def test_sapphire_bench_runs_at_tiny_size():
    """Every case, 2 seeds of 2,000 showers: eascal calibrates every
    detector, sapphire those of the stations (on the 10 × 10 array a few of
    its fits fail at this size), and the table has a row per case."""
    import io

    side_by_side = _sapphire_module()
    out = io.StringIO()
    results = side_by_side.run(seeds=2, n_events=2_000, out=out)
    assert [r.case for r in results] == list(side_by_side.CASES)
    for r in results:
        assert r.eascal_excluded == 0
        assert r.sapphire_failed == 0 or r.case == "grid-10x10"
        assert np.isfinite([r.eascal_error_ns, r.sapphire_error_ns, r.floor_ns]).all()
        assert r.eascal_s > 0 and r.sapphire_s > 0
    table = out.getvalue()
    assert all(f"| {name} |" in table for name in side_by_side.CASES)


def test_sapphire_offsets_recover_a_known_difference():
    """Vertical showers on a 2-detector station, 2 ns jitter, detector 1
    (the reference of a pair, as HiSPARC's) 5 ns early: sapphire's fit
    finds 5 ns for detector 0 (σ of the mean 2√2/√2000 = 0.06 ns: within
    0.25 ns)."""
    from eascal import Hits
    from eascal.arrays import hisparc_like

    side_by_side = _sapphire_module()
    rng = np.random.default_rng(1)
    n = 2_000
    t0 = rng.normal(0.0, 1.0, n)
    times = (np.column_stack((t0, t0 - 5.0)) + rng.normal(0.0, 2.0, (n, 2))).ravel()
    hits = Hits(np.arange(0, 2 * n + 1, 2), np.tile([0, 1], n).astype(np.int32), times,
                np.arange(n))
    offsets = side_by_side.sapphire_offsets(hits, hisparc_like(2))
    assert offsets[1] == 0.0 and offsets[0] == pytest.approx(5.0, abs=0.25)


def test_sapphire_bench_without_sapphire_names_the_install(monkeypatch):
    side_by_side = _sapphire_module()
    for name in ("sapphire", "sapphire.analysis", "sapphire.analysis.calibration"):
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(SystemExit, match=r"pip install -e '\.\[bench\]'"):
        side_by_side.sapphire_calibration()


# ------------------------------------------------------ bench/read.py
def test_read_bench_runs_at_tiny_size():
    # Rows 5a-5c on 2000 showers, one fresh process of each kind: the
    # workers run, read the same hits and the ratios are of their times.
    reading = _load_bench("read")
    geometry = paper_geometry()
    sim = simulate(geometry, paper_config(n_events=2_000))
    out = reading.run(sim.hits, geometry, repeats=1, progress=lambda message: None)
    for key in ("plain", "eascal_file"):
        r = out[key]
        assert r["n_hits"] == sim.hits.n_hits
        assert r["ratio"] == r["eascal_s"] / r["pyarrow_s"] > 0
        assert r["eascal_peak_rss"] > 0 and r["pyarrow_peak_rss"] > 0
    assert out["calibrate"]["ratio"] == out["calibrate"]["eascal_s"] / out["calibrate"]["pyarrow_s"]


# ------------------------------------------------------ bench/compile.py
def test_compile_bench_small_mode_cold_then_warm():
    # Row 6a at 200 showers: the cold process (an empty NUMBA_CACHE_DIR)
    # compiles and says so, the warm one loads the cache and says nothing.
    compiling = _load_bench("compile")
    out = compiling.run(small=True)["simulate"]
    assert out["cold_announced"] and not out["warm_announced"]
    assert out["cache_files"] > 0
    assert out["ratio"] == out["cold_s"] / out["warm_s"] > 0
