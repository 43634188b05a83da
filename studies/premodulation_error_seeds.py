"""The error of the pre-modulation step's (L, M) over seeded runs, against its two predictions.

Reproduces docs/method.md §6 ("Pre-modulation term"): the paper's Sec. 3.2 scenario
(10 × 10 units on 40 × 40 m², cos⁶θ, g1 = 0.05, φ1 = 0.3 rad, g2 = 0.02, φ2 = 1.2 rad,
3 ns Gaussian offsets, 1 ns jitter) with 2·10⁵ showers, seeds 1–40, calibrated with
``premodulation='auto'``. The error of a run is (L − ⟨l⟩, M − ⟨m⟩), with ⟨l⟩, ⟨m⟩ the mean
true direction cosines of that run's showers: the CP step makes the mean calibrated cosines
equal (L, M), so this is the error that becomes the offset plane. The script prints its RMS
over the runs per coordinate beside

- the delta-method σ that ``calibrate`` reports (``premodulation['sigma_L']``,
  ``['sigma_M']``, from ``mean_cosines_covariance``), averaged over the runs, and
- the naive propagation of σ(g1') = √(2/N) and σ(φ1) = √(2/N)/g1' through
  g1 = g1'/k and Eq. 9 alone: σ_L = σ_M = ⟨sinθ⟩ √(2/N) / (2k), with the run's
  ⟨sinθ⟩ and Eq. 10's k.

Run (about 1 min of CPU at the documented size)::

    .venv/bin/python studies/premodulation_error_seeds.py
    .venv/bin/python studies/premodulation_error_seeds.py --events 50000 --seeds 10   # quick check
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from eascal.calib import calibrate, CalibrationConfig
from eascal.sim.scenarios import paper_config, paper_geometry
from eascal.sim.simulation import simulate


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--events", type=int, default=200_000, help="showers per run (default 200000)")
    p.add_argument("--seeds", type=int, default=40,
                   help="number of runs, seeds 1..SEEDS (default 40)")
    args = p.parse_args(argv)

    start = time.perf_counter()
    geometry = paper_geometry()
    err, delta, naive = [], [], []
    for seed in range(1, args.seeds + 1):
        sim = simulate(geometry, paper_config(premodulated=True, n_events=args.events, seed=seed))
        r = calibrate(sim.hits, geometry, CalibrationConfig(premodulation="auto"))
        pm = r.premodulation
        err.append((pm["L"] - sim.l.mean(), pm["M"] - sim.m.mean()))
        delta.append((pm["sigma_L"], pm["sigma_M"]))
        n = r.event_counts["fitted"]
        naive.append(pm["mean_sin_theta"] * math.sqrt(2.0 / n) / (2.0 * abs(pm["k"])))
    err, delta, naive = np.array(err), np.array(delta), np.array(naive)

    rms = np.sqrt(np.mean(err ** 2, axis=0))
    pooled = float(np.sqrt(np.mean(err ** 2)))
    # A Gaussian RMS from ν values has a relative standard error 1/√(2ν).
    print(f"Sec. 3.2 scenario, {args.events:,} showers, seeds 1-{args.seeds}, premodulation auto")
    print(f"RMS error over the runs: L {rms[0]:.3g}, M {rms[1]:.3g}, both coordinates "
          f"{pooled:.3g} ± {pooled / math.sqrt(2 * err.size):.2g}")
    print(f"delta method (sigma_L, sigma_M reported by calibrate), mean over the runs: "
          f"{delta[:, 0].mean():.3g}, {delta[:, 1].mean():.3g}")
    print(f"naive propagation of sigma(g1'), sigma(phi1) through g1 = g1'/k: {naive.mean():.3g} "
          f"({naive.mean() / delta.mean():.2f} x the delta method)")
    print(f"wall time {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
