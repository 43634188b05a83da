"""The learned front profile with unit and with learned hit weights on eascal's own curved fronts.

docs/realism.md, "Learned hit weights": 8 × 8 detectors on 15 m, the realistic
simulator's cone and parabola fronts (its defaults: thickness 1 ns at the axis),
2·10⁴ showers, 1 ns jitter, 3 ns offsets, ``--front-profile learn --core ldf``,
RMS(true − found)/floor per seed, unit against ``--front-profile-weights learned``.

Run (about 3 min)::

    .venv/bin/python studies/profile_weights_realistic.py
"""
import argparse
import warnings

import numpy as np

from eascal import ArrayGeometry, CalibrationConfig, calibrate
from eascal.reco.selection import EventSelection
from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--events", type=int, default=20_000)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--fronts", nargs="+", default=["cone", "parabola"])
    a = p.parse_args(argv)
    grid = ArrayGeometry.square_grid(8, side=105.0)
    for front in a.fronts:
        ratios = {"unit": [], "learned": []}
        for seed in range(1, a.seeds + 1):
            real = ShowerRealism(front=front, core_margin_m=20.0)
            sim = simulate(grid, SimulationConfig(n_events=a.events, jitter_ns=1.0, seed=seed,
                                                  offset_spread_ns=3.0, realism=real))
            row = []
            for weights in ratios:
                sel = EventSelection(front_profile="learn", core="ldf",
                                     front_profile_weights=weights)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    r = calibrate(sim.hits, grid, CalibrationConfig(selection=sel))
                err = r.offsets_ns[r.ok] - sim.true_offsets_ns[r.ok]
                err -= err.mean()
                ratios[weights].append(float(np.sqrt(np.mean(err ** 2)) / r.floor_ns))
                row.append(f"{weights}={ratios[weights][-1]:.3f} (converged {r.converged})")
            print(front, seed, *row, flush=True)
        for weights, values in ratios.items():
            v = np.array(values)
            print(f"{front} {weights}: {v.mean():.3f} ± {v.std(ddof=1) / np.sqrt(v.size):.3f}")
        d = np.array(ratios["learned"]) - np.array(ratios["unit"])
        print(f"{front} learned − unit: {d.mean():+.3f} ± {d.std(ddof=1) / np.sqrt(d.size):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
