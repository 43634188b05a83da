"""Kernels of the simulation from CORSIKA ground particles (eascal.sim.corsika).

A library of showers holds every kept ground particle of every shower in the
shower's own frame: its position (u, v) in the shower plane (m, the core at
the origin), its delay behind the plane front (ns) and its thinning weight w.
The particles sit in a hashed grid (:class:`ParticleGrid`): square cells of
side h, key = (shower · K + iy + K/2) · K + ix + K/2 with K = 2^21, the
entries sorted by key. A particle of weight w covers the disc of area w·A0
around it (A0 the detector area; see eascal.sim.corsika for why) and is
entered in every cell that this disc's bounding square overlaps, so that a
detector needs to look in the one cell that holds its centre.

Streams per *attempt* a (a shower proposed before the trigger; see .rng):
0 direction and t0 (eascal.kernels.simulate.sample_direction), 1 detector
efficiencies, 2 timing jitter, 3 shower, rotation and core, 6 which
detectors have noise and 7 noise times (both in
eascal.kernels.simulate.add_noise_hits, as for the model showers). The
count and the fill pass replay the same streams, so they agree hit for hit.
"""

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .constants import C_M_PER_NS
from .rng import next_uniform, stream_key
from .simulate import (add_jitter, add_noise_hits, emit_event_hits, event_buffers,
                       noise_only_hits, sample_direction)

#: Cells per side of a shower's key space (±K/2 cells around its core).
GRID_K = 1 << 21
_TWO_PI = 2.0 * np.pi


class ParticleGrid(NamedTuple):
    """The particles of the showers and their hashed grid (see the module)."""

    u: np.ndarray               # float64 per particle: shower-plane position, m
    v: np.ndarray               # float64 per particle
    delay: np.ndarray           # float64 per particle: ns behind the plane front
    weight: np.ndarray          # float64 per particle: thinning weight (1: none)
    keys: np.ndarray            # int64 per entry, sorted
    entry: np.ndarray           # int64 per entry: its particle
    side: float                 # h, m
    area: float                 # A0: detector area, m²
    n_showers: int


class CorsikaSampling(NamedTuple):
    """How the showers are put on the array (eascal.sim.corsika.CorsikaShowers)."""

    core_x_lo: float
    core_x_hi: float
    core_y_lo: float
    core_y_hi: float
    core_z: float
    jitter: float
    noise_rate: float = 0.0     # ν, noise pulses per ns and detector
    noise_window: float = 1000.0  # W, ns: the readout window about the trigger
    trigger_rank: int = 1       # K: the trigger fires at the K-th earliest hit


@njit(cache=True)
def count_grid_entries(u, v, weight, side, radius0):
    """Number of (cell, particle) entries of :func:`fill_grid`."""
    total = 0
    for p in range(u.size):
        r = radius0 * np.sqrt(weight[p])
        nx = np.int64(np.floor((u[p] + r) / side)) - np.int64(np.floor((u[p] - r) / side)) + 1
        ny = np.int64(np.floor((v[p] + r) / side)) - np.int64(np.floor((v[p] - r) / side)) + 1
        total += nx * ny
    return total


@njit(cache=True)
def fill_grid(u, v, weight, shower, side, radius0, keys, entry):
    """Enter particle p, of shower ``shower[p]``, in every cell that the
    bounding square of its disc (radius radius0·√w) overlaps; unsorted."""
    half = GRID_K // 2
    k = 0
    for p in range(u.size):
        r = radius0 * np.sqrt(weight[p])
        ix0 = np.int64(np.floor((u[p] - r) / side))
        ix1 = np.int64(np.floor((u[p] + r) / side))
        iy0 = np.int64(np.floor((v[p] - r) / side))
        iy1 = np.int64(np.floor((v[p] + r) / side))
        for iy in range(iy0, iy1 + 1):
            for ix in range(ix0, ix1 + 1):
                keys[k] = (shower[p] * GRID_K + iy + half) * GRID_K + ix + half
                entry[k] = p
                k += 1


@njit(cache=True, nogil=True, inline="always")
def cell_key(shower, u, v, side):
    """The key of the cell that holds the point (u, v) of ``shower``; −1
    outside the key space."""
    half = GRID_K // 2
    ix = np.int64(np.floor(u / side)) + half
    iy = np.int64(np.floor(v / side)) + half
    if ix < 0 or ix >= GRID_K or iy < 0 or iy >= GRID_K:
        return np.int64(-1)
    return (shower * GRID_K + iy) * GRID_K + ix


@njit(cache=True, nogil=True)
def footprint(grid_u, grid_v, grid_delay, grid_weight, keys, entry, side, shower, u, v, r2):
    """(k, δ): the particles of ``shower`` whose disc of area w·π r2 holds
    the point (u, v), and the smallest of their delays (inf when k = 0)."""
    key = cell_key(shower, u, v, side)
    k = 0
    first = np.inf
    if key < 0:
        return k, first
    i = np.searchsorted(keys, key)
    while i < keys.size and keys[i] == key:
        p = entry[i]
        du = grid_u[p] - u
        dv = grid_v[p] - v
        if du * du + dv * dv < r2 * grid_weight[p]:
            k += 1
            if grid_delay[p] < first:
                first = grid_delay[p]
        i += 1
    return k, first


@njit(cache=True, nogil=True)
def attempt_setup(seed, attempt, law, sampling, n_showers):
    """(l, m, n, t0, core_x, core_y, shower, cos α, sin α) of one attempt:
    the direction from ``law`` (stream 0), then (stream 3) the shower uniform
    over the library, the rotation α about the axis uniform in [0, 2π) and the
    core uniform over the rectangle of ``sampling``."""
    le, me, ne, te = sample_direction(seed, attempt, law)
    s = stream_key(seed, attempt, 3)
    u, s = next_uniform(s)
    shower = min(np.int64(u * n_showers), n_showers - 1)
    u, s = next_uniform(s)
    alpha = _TWO_PI * u
    u, s = next_uniform(s)
    xc = sampling.core_x_lo + u * (sampling.core_x_hi - sampling.core_x_lo)
    u, s = next_uniform(s)
    yc = sampling.core_y_lo + u * (sampling.core_y_hi - sampling.core_y_lo)
    return le, me, ne, te, xc, yc, shower, np.cos(alpha), np.sin(alpha)


@njit(cache=True, nogil=True)
def event_hits(seed, attempt, law, sampling, grid, x, y, z, efficiency, offsets, out_det,
               out_time, out_k):
    """The hits of one attempt; returns (n_hits, l, m, n, t0, core_x, core_y, shower).

    The shower plane has the basis e1 = (−sinφ, cosφ, 0), e2 = u × e1 (u the
    arrival direction); detector j, d_j from the core, is at (d_j·e1, d_j·e2)
    in it, and at that point rotated by −α in the shower's own frame. Its
    footprint is the disc of area A0 cosθ (its area seen along the axis);
    with k ≥ 1 particles in it (:func:`footprint`) it is hit with its
    efficiency (a uniform of stream 1 when below 1) at

        t_j = t0 − (l x_j + m y_j + n z_j)/c + δ_min + Δ_j

    (the jitter is added by the caller). Hits in detector order.
    """
    le, me, ne, te, xc, yc, sh, ca, sa = attempt_setup(seed, attempt, law, sampling,
                                                      grid.n_showers)
    sin_t = np.sqrt(max(0.0, 1.0 - ne * ne))
    if sin_t > 0.0:
        cphi = le / sin_t
        sphi = me / sin_t
    else:
        cphi = 1.0
        sphi = 0.0
    # e1 = (−sinφ, cosφ, 0); e2 = u × e1 = (−n cosφ, −n sinφ, sinθ)
    r2 = grid.area * ne / np.pi
    inv_c = 1.0 / C_M_PER_NS
    s_eff = stream_key(seed, attempt, 1)
    gu, gv, gd, gw, keys, entry, side = (grid.u, grid.v, grid.delay, grid.weight, grid.keys,
                                         grid.entry, grid.side)
    zc = sampling.core_z
    count = 0
    for j in range(x.size):
        dx = x[j] - xc
        dy = y[j] - yc
        dz = z[j] - zc
        a1 = -sphi * dx + cphi * dy
        a2 = -ne * cphi * dx - ne * sphi * dy + sin_t * dz
        su = ca * a1 + sa * a2
        sv = -sa * a1 + ca * a2
        k, first = footprint(gu, gv, gd, gw, keys, entry, side, sh, su, sv, r2)
        if k == 0:
            continue
        if efficiency[j] < 1.0:
            u, s_eff = next_uniform(s_eff)
            if u >= efficiency[j]:
                continue
        out_det[count] = j
        out_time[count] = te - (le * x[j] + me * y[j] + ne * z[j]) * inv_c + first + offsets[j]
        out_k[count] = k
        count += 1
    return count, le, me, ne, te, xc, yc, sh


@njit(parallel=True, cache=True)
def count_corsika_hits(seed, attempt0, law, sampling, grid, detectors, min_hits, shower_counts,
                       total_counts):
    """Count pass over attempts attempt0 … attempt0 + len(shower_counts) − 1:
    the shower hits of each (what the trigger counts), and, for those with
    at least ``min_hits``, the hits once the noise-only detectors are added."""
    n_att = shower_counts.size
    chunk = 256  # fixed: the scratch is per chunk, the results per attempt
    for ci in prange((n_att + chunk - 1) // chunk):
        _count_chunk(seed, attempt0, law, sampling, grid, detectors, min_hits, ci * chunk,
                     min((ci + 1) * chunk, n_att), shower_counts, total_counts)


@njit(cache=True, nogil=True)
def _count_chunk(seed, attempt0, law, sampling, grid, detectors, min_hits, lo, hi,
                 shower_counts, total_counts):
    x, y, z = detectors.x, detectors.y, detectors.z
    eff, offsets = detectors.hit_probability, detectors.offsets
    n_det = x.size
    det, time, k, _noise = event_buffers(n_det)
    p_noise = -np.expm1(-sampling.noise_rate * sampling.noise_window)
    noise = np.empty(n_det, dtype=np.int64)
    mark = np.full(n_det, -1, dtype=np.int64)
    for i in range(lo, hi):
        a = attempt0 + i
        ns = event_hits(seed, a, law, sampling, grid, x, y, z, eff, offsets, det, time, k)[0]
        shower_counts[i] = ns
        total = ns
        if ns >= min_hits and p_noise > 0.0:
            for h in range(ns):
                mark[det[h]] = a
            total += noise_only_hits(seed, a, p_noise, noise, mark)
        total_counts[i] = total


@njit(parallel=True, cache=True)
def fill_corsika_hits(seed, attempts, event_offsets, law, sampling, grid, detectors, out,
                      truth, shower):
    """Fill pass: the hits of event e (attempt ``attempts[e]``) go to rows
    event_offsets[e]:event_offsets[e + 1] of ``out`` (a ShowerHits; charge =
    particles = k), its truth to row e of ``truth`` (a ShowerTruth; size left
    to the caller) and its shower's index to shower[e]; Gaussian jitter σ =
    ``sampling.jitter`` from stream 2; with ``sampling.noise_rate`` > 0 the
    noise of a readout window about the trigger
    (:func:`eascal.kernels.simulate.add_noise_hits`; is_noise marks it,
    charge 1 and particles 0 for a noise-only hit)."""
    ne_all = attempts.size
    chunk = 64
    for ci in prange((ne_all + chunk - 1) // chunk):
        _fill_chunk(seed, attempts, event_offsets, law, sampling, grid, detectors, out, truth,
                    shower, ci * chunk, min((ci + 1) * chunk, ne_all))


@njit(cache=True, nogil=True)
def _fill_chunk(seed, attempts, event_offsets, law, sampling, grid, detectors, out, truth,
                shower, lo, hi):
    x, y, z = detectors.x, detectors.y, detectors.z
    eff, offsets = detectors.hit_probability, detectors.offsets
    n_det = x.size
    ev = event_buffers(n_det)
    det, time, k, is_noise = ev
    noise = np.empty(n_det, dtype=np.int64)
    mark = np.full(n_det, -1, dtype=np.int64)
    where = np.empty(n_det, dtype=np.int64)
    key_sort = np.empty(n_det, dtype=np.int64)
    trig = np.empty(n_det)
    jitter = sampling.jitter
    rate, window = sampling.noise_rate, sampling.noise_window
    inv_c = 1.0 / C_M_PER_NS
    for e in range(lo, hi):
        a = attempts[e]
        nh, le, me, ne, te, xc, yc, sh = event_hits(seed, a, law, sampling, grid, x, y, z, eff,
                                                    offsets, det, time, k)
        truth.l[e] = le
        truth.m[e] = me
        truth.n[e] = ne
        truth.t0[e] = te
        truth.core_x[e] = xc
        truth.core_y[e] = yc
        shower[e] = sh
        if jitter > 0.0:
            add_jitter(stream_key(seed, a, 2), jitter, time, 0, nh)
        for i in range(nh):
            is_noise[i] = False
            mark[det[i]] = a
            where[det[i]] = i
        total = nh
        if rate > 0.0:
            # Without shower hits the window opens about the plane front at the core.
            t_core = te - (le * xc + me * yc + ne * sampling.core_z) * inv_c
            total = add_noise_hits(seed, a, rate, window, sampling.trigger_rank, t_core,
                                   offsets, nh, ev, noise, mark, where, trig)
        emit_event_hits(ev, total, event_offsets[e], key_sort, out)
