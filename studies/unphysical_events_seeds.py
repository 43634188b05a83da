"""Does the CP estimate of a small station gain from the "unphysical" events?

An event whose linear plane fit gives l² + m² > 1 gets the status
'unphysical' and is left out of the calibration's sums. Its linear fit
(l', m') still exists; this study asks whether ⟨l'⟩, ⟨m'⟩ over all fitted
events would be a better CP estimate than over the physical ones.

On a HiSPARC-like 4-detector station (eascal.arrays.hisparc_like), 5·10⁴
showers per seed, P = 0.8, 2.5 ns jitter, each event is fitted by linear
least squares with the *true* offsets removed, so that the true CP is
(0, 0). The calibration's CP estimate is its fixed point: the plane (a, b)
for which the mean of (l' − a, m' − b) over the events it keeps vanishes.
Keeping every fitted event, that is the plain mean; dropping the events with
(l' − a)² + (m' − b)² > 1, as ``calibrate`` does, it is found by iteration
(the truncated mean at a = 0 alone would understate its error: a shift of
the plane moves events across the unit circle, so the truncated mean follows
a by less than a, and the fixed point amplifies its noise). Prints, over the
seeds, the mean and RMS of (a, b) both ways, the paired difference of their
squared errors, and the fraction of unphysical events.

    .venv/bin/python studies/unphysical_events_seeds.py [--seeds 100] [--events 50000]
"""

from __future__ import annotations

import argparse

import numpy as np

from eascal.arrays import hisparc_like
from eascal.frame import C_M_PER_NS
from eascal.sim.simulation import SimulationConfig, simulate


def linear_directions(hits, geometry, offsets):
    """(l', m') of the linear plane fit of every event with ≥ 3 hits, times
    less ``offsets`` (one hit per detector and event, as the simulator writes)."""
    event = np.repeat(np.arange(hits.n_events), np.diff(hits.event_offsets))
    t = np.full((hits.n_events, geometry.n_detectors), np.nan)
    t[event, hits.detector_index] = hits.time_ns - offsets[hits.detector_index]
    hit = np.isfinite(t)
    fitted = hit.sum(axis=1) >= 3
    ls, ms = [], []
    for pattern in np.unique(hit[fitted], axis=0):
        rows = fitted & (hit == pattern).all(axis=1)
        design = np.column_stack((np.ones(pattern.sum()), geometry.x[pattern], geometry.y[pattern]))
        # c t = c t0 − l x − m y (flat array)
        coef = np.linalg.lstsq(design, (C_M_PER_NS * t[rows][:, pattern]).T, rcond=None)[0]
        ls.append(-coef[1])
        ms.append(-coef[2])
    return np.concatenate(ls), np.concatenate(ms)


def truncated_fixed_point(l, m, tolerance=1e-12, max_steps=200):
    """The (a, b) at which the mean of (l − a, m − b) over the events with
    (l − a)² + (m − b)² ≤ 1 vanishes: the CP step iterated to its fixed point."""
    a = b = 0.0
    for _ in range(max_steps):
        dl, dm = l - a, m - b
        kept = dl * dl + dm * dm <= 1.0
        step_a, step_b = dl[kept].mean(), dm[kept].mean()
        a, b = a + step_a, b + step_b
        if abs(step_a) + abs(step_b) < tolerance:
            break
    return a, b


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--events", type=int, default=50_000)
    args = parser.parse_args(argv)
    g = hisparc_like(4)
    estimates = {"dropped": [], "kept": []}
    fractions = []
    for seed in range(1, args.seeds + 1):
        sim = simulate(g, SimulationConfig(n_events=args.events, hit_probability=0.8,
                                           jitter_ns=2.5, seed=seed))
        l, m = linear_directions(sim.hits, g, sim.true_offsets_ns)
        fractions.append(1.0 - np.mean(l * l + m * m <= 1.0))
        estimates["dropped"].append(truncated_fixed_point(l, m))
        estimates["kept"].append((l.mean(), m.mean()))
    print(f"{args.seeds} seeds of {args.events} showers; unphysical fraction of the fitted "
          f"events {np.mean(fractions):.4f}")
    squared = {}
    for name, values in estimates.items():
        v = np.array(values)
        se = v.std(axis=0, ddof=1) / np.sqrt(len(v))
        squared[name] = (v ** 2).sum(axis=1)
        print(f"unphysical {name:7s}: mean (a, b) = ({v[:, 0].mean():+.5f} ± {se[0]:.5f}, "
              f"{v[:, 1].mean():+.5f} ± {se[1]:.5f}), RMS over both {np.sqrt(np.mean(v ** 2)):.6f}")
    d = squared["dropped"] - squared["kept"]
    print(f"paired: (a² + b²) dropped − kept = {d.mean():.3g} ± {d.std(ddof=1) / np.sqrt(d.size):.2g}"
          f" (of {squared['kept'].mean():.3g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
