"""eascal against HiSPARC's own detector-offset method, side by side (``make bench``).

Usage::

    .venv/bin/python bench/sapphire.py [--seeds N] [--events N] [--json PATH]

The field's tool is sapphire's ``determine_detector_timing_offset(dt, dz)``
(``sapphire.analysis.calibration``; PyPI ``hisparc-sapphire``), HiSPARC's
daily method: a Gaussian fit to the histogram (2.5 ns bins) of
dt = t_j − t_ref over the events where both detectors have a hit, corrected
for the height difference. It is used here as HiSPARC's
``determine_detector_timing_offsets`` uses it: the reference is the detector
with the most coincidences (``determine_best_reference``), every other
detector fitted against it.

Both methods get the same simulated hits of each seed: HiSPARC-like 2- and
4-detector stations (:func:`eascal.arrays.hisparc_like`) and a 10 × 10 array
on a 15 m grid, 5·10⁴ showers (a station's day), P = 0.8, 2.5 ns jitter, a
cos⁶θ sky, true offsets of RMS 3 ns; eascal at its default settings. The
error of a calibration is the RMS over the detectors of (found − true),
both mean-subtracted (the common shift is unobservable); the table gives
its mean over the seeds with the standard error, eascal's reported floor,
and the wall time of one calibration (the kernels compiled beforehand).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from eascal import ArrayGeometry, SimulationConfig, calibrate, simulate
from eascal.arrays import hisparc_like
from eascal.frame import C_M_PER_NS

#: How to get the field's tool.
SAPPHIRE_INSTALL = "pip install -e '.[bench]' (or: pip install hisparc-sapphire; make bench does it)"

#: The cases: name → geometry builder.
CASES = {
    "hisparc-2": lambda: hisparc_like(2),
    "hisparc-4": lambda: hisparc_like(4),
    "grid-10x10": lambda: ArrayGeometry.square_grid(10, side=150.0),   # 15 m spacing
}

#: A HiSPARC station's day (issue 11): showers, hit probability, jitter.
DAY = dict(n_events=50_000, hit_probability=0.8, jitter_ns=2.5)


def sapphire_calibration():
    """sapphire's calibration module, or SystemExit with how to install it.

    This file is bench/sapphire.py: run as a script, bench/ is first on
    sys.path and ``import sapphire`` would find this file. The package is
    imported with bench/ (and a copy of this file under that name) out of
    the way.
    """
    here = Path(__file__).resolve().parent
    mine = sys.modules.get("sapphire")
    if mine is not None and Path(getattr(mine, "__file__", "") or "").resolve().parent == here:
        del sys.modules["sapphire"]
    saved = sys.path[:]
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != here]
    try:
        with warnings.catch_warnings():
            # sapphire warns that astropy (its celestial transformations,
            # not used here) is missing.
            warnings.simplefilter("ignore", ImportWarning)
            from sapphire.analysis import calibration
    except ImportError:
        raise SystemExit(f"bench/sapphire.py needs hisparc-sapphire: {SAPPHIRE_INSTALL}") from None
    finally:
        sys.path[:] = saved
    return calibration


def time_matrix(hits, n_detectors: int) -> np.ndarray:
    """Times per (detector, event), NaN where the detector has no hit (the
    first hit when it has several), as HiSPARC's event table holds them."""
    event = np.repeat(np.arange(hits.n_events), np.diff(hits.event_offsets))
    t = np.full((n_detectors, hits.n_events), np.nan)
    order = np.arange(hits.n_hits)[::-1]          # the first hit written last
    t[hits.detector_index[order], event[order]] = hits.time_ns[order]
    return t


def sapphire_offsets(hits, geometry) -> np.ndarray:
    """Every detector's offset against sapphire's best reference, ns (NaN
    where its fit fails), as ``determine_detector_timing_offsets`` does."""
    cal = sapphire_calibration()
    t = time_matrix(hits, geometry.n_detectors)
    filters = [np.isfinite(row) for row in t]
    ref = 1 if geometry.n_detectors == 2 else int(cal.determine_best_reference(filters))
    offsets = np.zeros(geometry.n_detectors)
    for j in range(geometry.n_detectors):
        if j == ref:
            continue
        both = filters[j] & filters[ref]
        dt = (t[j] - t[ref])[both]
        # sapphire's dz is in metres with its c in m/ns: the same units as ours.
        assert abs(cal.c - C_M_PER_NS) < 1e-3
        offsets[j], _ = cal.determine_detector_timing_offset(dt, geometry.z[j] - geometry.z[ref])
    return offsets


def rms_error(found, true) -> float:
    """RMS over the detectors found by the method of (found − true), each
    mean-subtracted over those detectors (NaN: not calibrated, left out)."""
    ok = np.isfinite(found)
    d = (found[ok] - found[ok].mean()) - (true[ok] - true[ok].mean())
    return float(np.sqrt(np.mean(d ** 2)))


@dataclass
class CaseResult:
    """One case over its seeds."""

    case: str
    n_detectors: int
    seeds: int
    n_events: int
    eascal_error_ns: float      # mean over the seeds
    eascal_error_se_ns: float   # standard error of that mean
    sapphire_error_ns: float
    sapphire_error_se_ns: float
    floor_ns: float             # eascal's reported floor, mean over the seeds
    eascal_s: float             # wall time of one calibration, median over the seeds
    sapphire_s: float
    eascal_excluded: int        # detectors not calibrated, summed over the seeds
    sapphire_failed: int

    def to_dict(self) -> dict:
        return asdict(self)


def mean_se(values) -> tuple[float, float]:
    """Mean and its standard error (0 for one value)."""
    v = np.asarray(values, dtype=float)
    se = float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else 0.0
    return float(v.mean()), se


def run_case(name: str, seeds: int, n_events: int) -> CaseResult:
    """Both methods on the same hits of ``seeds`` seeds of case ``name``."""
    geometry = CASES[name]()
    errors = {"eascal": [], "sapphire": []}
    times = {"eascal": [], "sapphire": []}
    floors, excluded, failed = [], 0, 0
    for seed in range(1, seeds + 1):
        sim = simulate(geometry, SimulationConfig(seed=seed, **{**DAY, "n_events": n_events}))
        start = time.perf_counter()
        result = calibrate(sim.hits, geometry)
        times["eascal"].append(time.perf_counter() - start)
        start = time.perf_counter()
        theirs = sapphire_offsets(sim.hits, geometry)
        times["sapphire"].append(time.perf_counter() - start)
        errors["eascal"].append(rms_error(result.offsets_ns, sim.true_offsets_ns))
        errors["sapphire"].append(rms_error(theirs, sim.true_offsets_ns))
        floors.append(result.floor_ns)
        excluded += int((~result.ok).sum())
        failed += int(np.isnan(theirs).sum())
    ours, theirs = mean_se(errors["eascal"]), mean_se(errors["sapphire"])
    return CaseResult(name, geometry.n_detectors, seeds, n_events, *ours, *theirs,
                      float(np.mean(floors)), float(np.median(times["eascal"])),
                      float(np.median(times["sapphire"])), excluded, failed)


def warm_up() -> None:
    """Compile eascal's kernels (and import sapphire) before any timing."""
    sapphire_calibration()
    g = hisparc_like(4)
    calibrate(simulate(g, SimulationConfig(n_events=2_000, hit_probability=0.8, jitter_ns=2.5)).hits,
              g)


def format_table(results) -> str:
    """The side-by-side table (Markdown)."""
    lines = ["| case | detectors | seeds | showers | eascal error, ns | sapphire error, ns "
             "| sapphire / eascal | eascal floor, ns | eascal s/cal | sapphire s/cal "
             "| eascal excluded | sapphire failed |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in results:
        lines.append(
            f"| {r.case} | {r.n_detectors} | {r.seeds} | {r.n_events:,} "
            f"| {r.eascal_error_ns:.4f} ± {r.eascal_error_se_ns:.4f} "
            f"| {r.sapphire_error_ns:.4f} ± {r.sapphire_error_se_ns:.4f} "
            f"| {r.sapphire_error_ns / r.eascal_error_ns:.2f} | {r.floor_ns:.4f} "
            f"| {r.eascal_s:.3f} | {r.sapphire_s:.3f} | {r.eascal_excluded} | {r.sapphire_failed} |")
    return "\n".join(lines)


def run(seeds: int = 10, n_events: int = DAY["n_events"], cases=tuple(CASES),
        out=sys.stdout) -> list[CaseResult]:
    """Every case; prints the table to ``out`` and returns the results."""
    warm_up()
    results = []
    for name in cases:
        print(f"[bench sapphire {time.strftime('%H:%M:%S')}] {name}: {seeds} seeds",
              file=sys.stderr, flush=True)
        results.append(run_case(name, seeds, n_events))
    print("\neascal vs sapphire (HiSPARC's determine_detector_timing_offset), "
          f"P = {DAY['hit_probability']}, {DAY['jitter_ns']} ns jitter:\n", file=out)
    print(format_table(results), file=out, flush=True)
    return results


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=10, help="seeds per case (default 10)")
    parser.add_argument("--events", type=int, default=DAY["n_events"],
                        help=f"showers per seed (default {DAY['n_events']:,}, a station's day)")
    parser.add_argument("--cases", nargs="+", choices=tuple(CASES), default=list(CASES),
                        help="the cases to run (default all)")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.events < 100:
        parser.error("--seeds must be at least 1 and --events at least 100")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    results = run(args.seeds, args.events, args.cases)
    if args.json is not None:
        from eascal.io import write_json

        write_json(args.json, {"day": DAY, "results": [r.to_dict() for r in results]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
