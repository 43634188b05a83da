"""Why the LDF core is pulled inwards on real CORSIKA showers (docs/method.md §10).

Issue 11's CORSIKA case (``eascal.sim.scenarios.corsika_scenario``: sapphire's
shower 1_2, 10 × 10 detectors of 1 m² on 15 m, cores over the array plus
100 m), fitted at the true offsets with ``--core ldf`` (a cone of 0.05 ns/m:
the core comes from the plane fit's direction, whatever the front model).
Prints

1. the shower's lateral distribution: the mean number of charged particles
   in 1 m² against the distance from the axis, beside the NKG (s = 1.2,
   r_M = 120 m) that the fit assumes, scaled to the same 7,035 particles;
2. the core's signed radial error (+ outwards from the array's centre) by
   where the true core fell, median ± its standard error;
3. the pull that biases the learned profile's 'tilt' condition:
   S = Σ δ·X̂ / Σ |X̂|² (δ the core's error, X̂ the fitted core less the
   array's centre, both less their means) over the events that enter the
   direction–core sums, for the cut on the core's own error
   (σ, the larger axis of the profile Fisher matrix's inverse) and without;
   a core pulled 10 %
   towards the centre has S = −0.11, an unbiased one 0 (the Berkson
   condition E[true | fit] = fit).

Run (~1 min; ``--global-max`` ~1 more)::

    .venv/bin/python studies/ldf_core_bias.py --events 3000 --seed 1 --global-max
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from corsika_fronts import sapphire_shower

from eascal.reco.reconstruction import reconstruct
from eascal.reco.selection import (
    NKG_AGE,
    NKG_MOLIERE_RADIUS_M,
    EventSelection,
    nkg_normalisation,
)
from eascal.sim.corsika import read_corsika
from eascal.sim.corsika_showers import simulate_corsika
from eascal.sim.scenarios import corsika_scenario

EDGES_M = (0, 1, 2, 3, 5, 7, 10, 15, 20, 30, 40, 50, 70, 100, 150, 200, 300, 500, 1000)


def lateral_table(library) -> None:
    r, w = library.axis_distance_m, library.weight
    edges = np.asarray(EDGES_M, float)
    count = np.histogram(r, edges, weights=w)[0]
    density = count / (np.pi * (edges[1:] ** 2 - edges[:-1] ** 2))
    s, rm = NKG_AGE, NKG_MOLIERE_RADIUS_M
    print(f"lateral distribution: {w.sum():.0f} charged particles; NKG s = {s}, r_M = {rm:g} m")
    print("   r (m)     particles/m²   NKG     ratio")
    for lo, hi, d in zip(edges[:-1], edges[1:], density):
        x = np.sqrt(max(lo, 0.5) * hi) / rm
        nkg = w.sum() * nkg_normalisation(s) / rm ** 2 * x ** (s - 2) * (1 + x) ** (s - 4.5)
        print(f"  {lo:4.0f}–{hi:<5.0f} {d:10.4f} {nkg:10.4f} {d / nkg:7.2f}")


def pull(delta_x, delta_y, fit_x, fit_y, keep) -> str:
    xm, ym = fit_x[keep] - fit_x[keep].mean(), fit_y[keep] - fit_y[keep].mean()
    v = delta_x[keep] * xm + delta_y[keep] * ym
    d = np.sum(xm ** 2 + ym ** 2)
    return f"S = {v.sum() / d:+.3f} ± {np.sqrt(np.sum((v - v.mean()) ** 2)) / d:.3f}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--events", type=int, default=3000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--global-max", action="store_true",
                   help="also search the likelihood's maximum on a grid (outside cores; ~1 min)")
    a = p.parse_args(argv)
    files = [sapphire_shower()]
    library = read_corsika(files)
    lateral_table(library.of_kinds("charged"))
    geometry, config, corsika = corsika_scenario(files, n_events=a.events, seed=a.seed)
    sim = simulate_corsika(geometry, config, corsika, library=library)
    fits = reconstruct(sim.hits, geometry, np.asarray(sim.true_offsets_ns),
                       selection=EventSelection(front_slope_ns_per_m=0.05, core="ldf"))
    ok = np.asarray(fits.status) == 0
    cx, cy = np.asarray(sim.core_x), np.asarray(sim.core_y)
    fx, fy = np.asarray(fits.core_x), np.asarray(fits.core_y)
    ex, ey = fx - cx, fy - cy
    x0, y0 = geometry.x.mean(), geometry.y.mean()
    half = 0.5 * (geometry.x.max() - geometry.x.min())
    spacing = float(geometry.x[1] - geometry.x[0])
    big = np.maximum(np.abs(cx - x0), np.abs(cy - y0))
    radius = np.hypot(cx - x0, cy - y0)
    radial = (ex * (cx - x0) + ey * (cy - y0)) / radius
    print(f"\ncore errors, {ok.sum()} fitted events (seed {a.seed}); radial + outwards")
    for name, m in (("inside by a spacing", big <= half - spacing),
                    ("at the edge (± a spacing)",
                     (big > half - spacing) & (big <= half + spacing)),
                    ("outside by a spacing", big > half + spacing)):
        m = m & ok
        se = 1.2533 * np.std(radial[m]) / np.sqrt(m.sum())
        print(f"  {name:26s} n = {m.sum():5d}  median radial {np.median(radial[m]):+6.1f} ± "
              f"{se:.1f} m, median |error| {np.median(np.hypot(ex, ey)[m]):5.1f} m")

    # The direction–core sums' events (fitted core one spacing inside), and
    # those whose core's own error is below half a spacing.
    sigma = core_errors(sim.hits, geometry, fits, ok)
    box = ok & (np.abs(fx - x0) <= half - spacing) & (np.abs(fy - y0) <= half - spacing)
    located = sigma <= 0.5 * spacing
    outside = big > half + spacing
    print("\npull S of the direction–core sums' cores (0: unbiased; −0.11: 10 % inwards)")
    for name, m in (("every event", ok), ("fitted core in the box", box),
                    ("every event, error ≤ half a spacing", ok & located),
                    ("box and error ≤ half a spacing", box & located),
                    ("box and largest charge ≥ 3", box & (largest_charge(sim.hits) >= 3))):
        print(f"  {name:36s} {pull(ex, ey, fx - x0, fy - y0, m)}  n = {m.sum():5d}, "
              f"true core outside {np.mean(outside[m]):.3f}")
    if a.global_max:
        global_maxima(geometry, sim, fits, ok & outside, half)
    return 0


def largest_charge(hits) -> np.ndarray:
    return np.maximum.reduceat(hits.charge, hits.event_offsets[:-1])


def global_maxima(geometry, sim, fits, pick, half, n_max=150) -> None:
    """For the first ``n_max`` events of ``pick``: the fit's likelihood
    against that of the true core and of the maximum on a 5 m grid over the
    array ± 300 m (the fit's own NKG shape and direction)."""
    s, rm, r_min = NKG_AGE, NKG_MOLIERE_RADIUS_M, EventSelection().ldf_min_radius_m
    x0, y0 = geometry.x.mean(), geometry.y.mean()
    g = np.arange(-300.0, 301.0, 5.0)
    grid = np.array([(x0 + u, y0 + v) for u in g for v in g])
    eo, di, q = sim.hits.event_offsets, sim.hits.detector_index, sim.hits.charge

    def loglike(cores, e):
        l, m = fits.l[e], fits.m[e]
        dx, dy = geometry.x[None, :] - cores[:, :1], geometry.y[None, :] - cores[:, 1:]
        along = l * dx + m * dy
        x = np.maximum(np.sqrt(np.maximum(dx * dx + dy * dy - along * along, 0.0)), r_min) / rm
        lf = (s - 2) * np.log(x) + (s - 4.5) * np.log1p(x)
        k = q[eo[e]:eo[e + 1]]
        return lf[:, di[eo[e]:eo[e + 1]]] @ k - k.sum() * np.log(np.exp(lf).sum(axis=1))

    rows = []
    for e in np.flatnonzero(pick)[:n_max]:
        ll = loglike(grid, e)
        best = grid[np.argmax(ll)]
        fit = np.array([fits.core_x[e], fits.core_y[e]])
        true = np.array([sim.core_x[e], sim.core_y[e]])
        out = (true - (x0, y0)) / np.hypot(*(true - (x0, y0)))
        rows.append((ll.max() - loglike(fit[None], e)[0], (fit - true) @ out, (best - true) @ out))
    rows = np.array(rows)
    print(f"\n{len(rows)} events with the core outside: the grid's maximum beats the fit by "
          f"> 0.5 in {np.mean(rows[:, 0] > 0.5):.2f}; median radial error of the fit "
          f"{np.median(rows[:, 1]):+.1f} m, of the grid's maximum {np.median(rows[:, 2]):+.1f} m")


def core_errors(hits, geometry, fits, ok) -> np.ndarray:
    """The largest standard error (m) of each fitted event's LDF core: √ of
    the larger eigenvalue of the inverse profile Fisher matrix of
    ``eascal.kernels.ldf.ldf_moments`` at the fitted core and direction, the
    NKG shape of the fit (s, r_M, flat inside 5 m), the size profiled out."""
    s, rm, r_min = NKG_AGE, NKG_MOLIERE_RADIUS_M, EventSelection().ldf_min_radius_m
    eo, q = hits.event_offsets, hits.charge
    out = np.full(hits.n_events, np.inf)
    for e in np.flatnonzero(ok):
        l, m = fits.l[e], fits.m[e]
        dx, dy = geometry.x - fits.core_x[e], geometry.y - fits.core_y[e]
        along = l * dx + m * dy
        r = np.sqrt(np.maximum(dx * dx + dy * dy - along * along, 0.0))
        px, py = dx - along * l, dy - along * m
        rr = np.maximum(r, r_min)
        f = (rr / rm) ** (s - 2) * (1 + rr / rm) ** (s - 4.5)
        dlf = np.where(r > r_min, (s - 2) / rr + (s - 4.5) / (rm + rr), 0.0)
        gx, gy = -dlf * px / rr, -dlf * py / rr
        big_f, big_k = f.sum(), q[eo[e]:eo[e + 1]].sum()
        w = big_k / big_f
        mx, my = (f * gx).sum() / big_f, (f * gy).sum() / big_f
        ixx = w * (f * gx * gx).sum() - big_k * mx * mx
        ixy = w * (f * gx * gy).sum() - big_k * mx * my
        iyy = w * (f * gy * gy).sum() - big_k * my * my
        det = ixx * iyy - ixy * ixy
        if det > 0 and ixx > 0:
            out[e] = np.sqrt((0.5 * (ixx + iyy) + np.hypot(0.5 * (ixx - iyy), ixy)) / det)
    return out


if __name__ == "__main__":
    raise SystemExit(main())
