"""The pre-modulation step on a geomagnetic sky, flat against sinθ cosθ shape, over seeds.

Reproduces docs/geomagnetic.md §5 ("What to do instead", item 3), docs/method.md §5
("A zenith shape") and docs/realism.md (iv″): on the paper's array (10 × 10 units on
40 × 40 m²) with the Yangbajing geomagnetic efficiency (η = 0.08, p = 2, field of
2026-01-01), 10⁶ detected showers, 1 ns jitter, seeds 3–6, ``calibrate`` with
``premodulation='auto'`` and each ``premodulation_shape``. For each seed and shape it
prints RMS(true − found) over the detectors (both offset sets with zero mean), the
statistical floor, their ratio, the M found against the true mean ⟨m⟩ of the detected
showers, and that difference in units of the reported σ_M.

Run (about 1 min at the documented size on 2 cores; needs ppigrf,
``pip install 'eascal[geomagnetic]'``)::

    .venv/bin/python studies/geomagnetic_sincos_seeds.py
    .venv/bin/python studies/geomagnetic_sincos_seeds.py --events 200000 --seeds 3 4   # quick check
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from eascal.physics import geomagnetic as gm
from eascal.calib import calibrate, CalibrationConfig
from eascal.geometry import ArrayGeometry
from eascal.sim.simulation import SimulationConfig, simulate
from eascal.calib.truth import offset_differences

SHAPES = ("flat", "sincos")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--events", type=int, default=1_000_000,
                   help="detected showers per seed (default 1000000)")
    p.add_argument("--seeds", type=int, nargs="+", default=[3, 4, 5, 6],
                   help="simulation seeds (default 3 4 5 6)")
    p.add_argument("--date", default="2026-01-01", help="date of the IGRF field")
    args = p.parse_args(argv)

    start = time.perf_counter()
    geometry = ArrayGeometry.square_grid(10, side=40.0)
    efficiency = gm.GeomagneticEfficiency.at_site(gm.YANGBAJING, args.date)
    print(f"paper's array, Yangbajing efficiency (eta {efficiency.eta:g}), "
          f"{args.events:,} showers, 1 ns jitter, premodulation auto")
    print(f"{'seed':>4} {'shape':>6} {'RMS ns':>8} {'floor ns':>9} {'RMS/floor':>9} "
          f"{'M found':>10} {'true <m>':>10} {'(M-<m>)/sigma_M':>15} {'passes':>6}")
    rows = {shape: [] for shape in SHAPES}
    for seed in args.seeds:
        sim = simulate(geometry, SimulationConfig(n_events=args.events, jitter_ns=1.0,
                                                  efficiency=efficiency, seed=seed))
        true_m = float(sim.m.mean())
        for shape in SHAPES:
            r = calibrate(sim.hits, geometry,
                          CalibrationConfig(premodulation="auto", premodulation_shape=shape))
            _, rms = offset_differences(sim.true_offsets_ns, r.offsets_ns, r.ok)
            pm = r.premodulation
            pull_m = (pm["M"] - true_m) / pm["sigma_M"]
            rows[shape].append((rms, r.floor_ns, pull_m))
            print(f"{seed:>4} {shape:>6} {rms:8.4f} {r.floor_ns:9.4f} {rms / r.floor_ns:9.3f} "
                  f"{pm['M']:10.5f} {true_m:10.5f} {pull_m:15.2f} {r.passes:>6}", flush=True)
        del sim

    print()
    for shape in SHAPES:
        rms, floor, pull_m = (np.array(v) for v in zip(*rows[shape]))
        ratio = rms / floor
        print(f"{shape}: RMS/floor {', '.join(f'{x:.3f}' for x in ratio)} "
              f"(mean {ratio.mean():.2f}); RMS {', '.join(f'{x:.4f}' for x in rms)} ns; "
              f"mean floor {floor.mean():.3f} ns; "
              f"mean RMS / mean floor {rms.mean() / floor.mean():.2f}; "
              f"largest |M - <m>|/sigma_M {np.max(np.abs(pull_m)):.2f}")
    print(f"wall time {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
