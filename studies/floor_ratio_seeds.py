"""How RMS(true − found)/floor scatters from run to run, over seeded runs.

Reproduces docs/method.md §6 ("One run's RMS is a random number"): the paper's Sec. 3.1
scenario (10 × 10 units on 40 × 40 m², cos⁶θ, uniform azimuth, 3 ns Gaussian offsets,
1 ns jitter, every unit hit) with 10⁵ showers, seeds 1–100, calibrated with the defaults.
When the CP term dominates the floor, RMS/floor is distributed as √(χ²₂/2): E[RMS²/floor²]
= 1, P(RMS/floor > 1.27) = exp(−1.27²) = 20 % and P(RMS/floor > 2) = exp(−4) = 1.8 %. The
script prints the mean of RMS²/floor² with its standard error, and the share of runs above
1.27 and above 2 with their binomial errors.

Run (about 1 min of CPU at the documented size)::

    .venv/bin/python studies/floor_ratio_seeds.py
    .venv/bin/python studies/floor_ratio_seeds.py --events 20000 --seeds 20   # quick check
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from eascal.calib import calibrate, CalibrationConfig
from eascal.sim.scenarios import paper_config, paper_geometry
from eascal.sim.simulation import simulate
from eascal.calib.truth import offset_differences


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--events", type=int, default=100_000, help="showers per run (default 100000)")
    p.add_argument("--seeds", type=int, default=100,
                   help="number of runs, seeds 1..SEEDS (default 100)")
    args = p.parse_args(argv)

    start = time.perf_counter()
    geometry = paper_geometry()
    ratio2 = []
    for seed in range(1, args.seeds + 1):
        sim = simulate(geometry, paper_config(n_events=args.events, seed=seed))
        r = calibrate(sim.hits, geometry, CalibrationConfig())
        _, rms = offset_differences(sim.true_offsets_ns, r.offsets_ns, r.ok)
        ratio2.append((rms / r.floor_ns) ** 2)
    ratio2 = np.array(ratio2)
    n = ratio2.size

    def share(t):
        f = float(np.mean(ratio2 > t * t))
        return f"{f:.0%} ± {math.sqrt(f * (1 - f) / n):.0%} (expected {math.exp(-t * t):.1%})"

    print(f"Sec. 3.1 scenario, {args.events:,} showers, seeds 1-{args.seeds}")
    print(f"mean RMS²/floor² {ratio2.mean():.2f} ± {ratio2.std(ddof=1) / math.sqrt(n):.2f} "
          f"(expected 1)")
    print(f"runs with RMS/floor > 1.27: {share(1.27)}")
    print(f"runs with RMS/floor > 2: {share(2.0)}")
    print(f"wall time {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
