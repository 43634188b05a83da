"""The residual term of the floor with partial hits, over seeded runs: std(r)/√n against A⁺BA⁺.

Reproduces docs/method.md §6, known limit (a): the paper's array (10 × 10 units on
40 × 40 m²), each detector hit with probability 0.3, 2·10⁴ showers per run, 1 ns jitter,
the same offsets in every run, 40 seeded runs: the pull runs of tests/test_floor.py
("P=0.3, none": the same seeds, offsets and settings), so the numbers are those the test
computes. For each run the error of the offsets (found − true, both with zero mean) is
split into its least-squares plane a + b x + c y over the detectors and the rest, the
non-planar part, which the residual step determines. The script prints the width (RMS
about 0) of the non-planar pulls against the residual term that ``calibrate`` reports,

- with the default solver: σ_res,j = std(r_j)/√n_j, and
- with ``solver='direct'``: the diagonal of the global least-squares covariance A⁺BA⁺,

each with two standard errors: the one the test uses, 1/√(2νR) with ν = D²/tr(ρ²) the
independent values per run (ρ the correlation of the non-planar part), and the one from
the scatter of the per-run widths, and the ratio RMS(non-planar error)/RMS(σ) over all
detectors and runs. It also prints the first-order prediction
√((1 + h/P − 2h)/(1 − h/P)) with h the leverage of a detector in the full array.

Run (under 1 min of CPU at the documented size)::

    .venv/bin/python studies/residual_term_partial_hits.py
    .venv/bin/python studies/residual_term_partial_hits.py --events 10000 --seeds 8   # quick check
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from eascal.calib import calibrate, CalibrationConfig
from eascal.geometry import ArrayGeometry
from eascal.sim.simulation import SimulationConfig, simulate

HIT_PROBABILITY = 0.3
# As tests/test_floor.py: one set of offsets for every run, seeds 13000 + run.
OFFSETS = np.random.default_rng(20070528).normal(0.0, 3.0, 100)
SEED0 = 10_000 + 1000 * int(10 * HIT_PROBABILITY)


def plane_projector(g):
    a = np.column_stack((np.ones(g.n_detectors), g.x, g.y))
    return a @ np.linalg.pinv(a)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--events", type=int, default=20_000, help="showers per run (default 20000)")
    p.add_argument("--seeds", type=int, default=40,
                   help="number of runs, seeds 13000..13000+SEEDS-1 (default 40)")
    args = p.parse_args(argv)

    start = time.perf_counter()
    g = ArrayGeometry.square_grid(10, side=40.0)
    proj = plane_projector(g)
    q = np.eye(g.n_detectors) - proj
    rho = q / np.sqrt(np.outer(np.diag(q), np.diag(q)))
    nu = g.n_detectors ** 2 / np.sum(rho * rho)

    pulls = {"iterate": [], "direct": []}
    errors = {"iterate": [], "direct": []}
    sigmas = {"iterate": [], "direct": []}
    for rep in range(args.seeds):
        sim = simulate(g, SimulationConfig(n_events=args.events, jitter_ns=1.0,
                                           hit_probability=HIT_PROBABILITY, seed=SEED0 + rep),
                       offsets_ns=OFFSETS)
        for solver in pulls:
            r = calibrate(sim.hits, g, CalibrationConfig(tolerance_ns=1e-4, solver=solver))
            d = r.offsets_ns - sim.true_offsets_ns
            d -= d.mean()
            pulls[solver].append((d - proj @ d) / r.sigma_residual_ns)
            errors[solver].append(d - proj @ d)
            sigmas[solver].append(r.sigma_residual_ns)

    print(f"paper's array, hit probability {HIT_PROBABILITY}, {args.events:,} showers, "
          f"{args.seeds} runs (seeds {SEED0}-{SEED0 + args.seeds - 1}); nu = {nu:.1f} per run")
    for solver, label in (("iterate", "std(r)/sqrt(n) (default solver)"),
                          ("direct", "A+ B A+ (solver='direct')")):
        x = np.array(pulls[solver])
        per_run = np.mean(x ** 2, axis=1)
        w = float(np.sqrt(per_run.mean()))
        se_test = 1.0 / math.sqrt(2 * nu * x.shape[0])
        se_runs = per_run.std(ddof=1) / math.sqrt(x.shape[0]) / (2 * w)
        print(f"non-planar pull width against {label}: {w:.3f} ± {se_test:.3f} "
              f"(1/sqrt(2 nu R)), ± {se_runs:.3f} (scatter of the runs); "
              f"one run scatters by ± {np.sqrt(per_run).std(ddof=1):.3f}; "
              f"RMS(non-planar error)/RMS(sigma) "
              f"{np.sqrt(np.mean(np.square(errors[solver])) / np.mean(np.square(sigmas[solver]))):.3f}")
    h = 1 / g.n_detectors + (g.x - g.x.mean()) ** 2 / np.sum((g.x - g.x.mean()) ** 2) \
        + (g.y - g.y.mean()) ** 2 / np.sum((g.y - g.y.mean()) ** 2)
    pr = HIT_PROBABILITY

    def first_order(hh):
        return (1 + hh / pr - 2 * hh) / (1 - hh / pr)

    print(f"first order: sqrt((1 + h/P - 2h)/(1 - h/P)) = {math.sqrt(first_order(0.03)):.3f} "
          f"at h = 3/100, {math.sqrt(np.mean(first_order(h))):.3f} as the RMS over the "
          f"detectors' own h")
    print(f"wall time {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
