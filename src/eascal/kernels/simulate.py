"""Kernels of the fast geometrical simulation (the paper's Sec. 2.1 and 3.1).

Streams per event (see :mod:`.rng`): 0 direction and reference time,
1 which detectors are hit, 2 timing jitter.

The second half holds the kernels of the optional shower realism (core,
NKG lateral density, curved and thick front, noise, trigger):
:func:`count_realistic_hits` and :func:`fill_realistic_hits`, the two passes
that make the hit arrays exact-size; their streams are listed there.

The kernels take the records of eascal.kernels.records: the law of the
directions (DirectionLaw), the detectors (SimulatedDetectors) and, for the
realism, the showers (ShowerModel) and the detectors' quadtree (Quadtree).
"""

import math

import numpy as np
from numba import njit, prange

from .constants import C_M_PER_NS
from .records import FRONT_CONE, FRONT_PARABOLA
from .rng import next_uniform, stream_key, uniform_at

_TWO_PI = 2.0 * np.pi


@njit(cache=True, inline="always")
def lookup_efficiency(table, dtheta, dphi, theta, phi):
    """Bilinear lookup of ε(θ, φ) in the table of a DirectionLaw,
    ``table[i, j] = ε(i Δθ, j Δφ)`` (the uniform grids of
    eascal.physics.efficiency.efficiency_grid, both ends included; the
    formula of efficiency_table), θ in [0, θmax], φ in [0, 2π)."""
    x = theta / dtheta
    i = min(np.int64(x), table.shape[0] - 2)
    t = min(x - i, 1.0)
    y = phi / dphi
    j = min(np.int64(y), table.shape[1] - 2)
    w = min(y - j, 1.0)
    return ((1.0 - t) * (1.0 - w) * table[i, j] + t * (1.0 - w) * table[i + 1, j]
            + (1.0 - t) * w * table[i, j + 1] + t * w * table[i + 1, j + 1])


@njit(cache=True, nogil=True, inline="always")
def sample_direction(seed, event, law):
    """Arrival direction (l, m, n) and reference time t0 of one event, drawn
    from ``law`` (a DirectionLaw).

    Zenith: pdf ∝ cos^p θ sinθ on [0, θmax], by the exact inverse cdf in cosθ.
    Azimuth: uniform, or 1/2π[1 + Σ g_k cos(n_k φ + φ_k)] (paper Eq. 8) by
    rejection under the bound 1 + Σ|g_k|.
    Detection efficiency (when its table has at least 2 × 2 entries; an
    empty table: none): the drawn (θ, φ) is kept with probability ε(θ, φ)
    (:func:`lookup_efficiency`, bound 1), else both θ and φ are drawn again,
    so the directions have density ∝ p(θ) f(φ) ε(θ, φ). All from the event's
    stream 0; without a table the draws are those of no efficiency at all.
    """
    return _sample_direction(seed, event, *_law_arguments(law))


@njit(cache=True, nogil=True, inline="always")
def _law_arguments(law):
    """The fields of a DirectionLaw in the order of :func:`_sample_direction`.
    A parallel loop takes them once, before it starts: a field read in the
    loop costs a reference count per event (12 % of sample_directions'
    time, measured)."""
    return (law.zenith_index, law.cos_theta_max, law.t0_span, law.harmonic_order,
            law.harmonic_amplitude, law.harmonic_phase, law.harmonic_bound,
            law.efficiency_table, law.efficiency_dtheta, law.efficiency_dphi)


@njit(cache=True, nogil=True)
def _sample_direction(seed, event, zenith_index, cos_theta_max, t0_span, harm_order, harm_amp,
                      harm_phase, harm_bound, eff_table, eff_dtheta, eff_dphi):
    """:func:`sample_direction` on the fields of the law."""
    s = stream_key(seed, event, 0)
    use_eff = eff_table.shape[0] >= 2 and eff_table.shape[1] >= 2
    q = zenith_index + 1.0
    lo = cos_theta_max ** q
    while True:
        u, s = next_uniform(s)
        cos_t = (lo + u * (1.0 - lo)) ** (1.0 / q)
        sin_t = np.sqrt(max(0.0, 1.0 - cos_t * cos_t))
        u, s = next_uniform(s)
        phi = _TWO_PI * u
        if harm_order.size > 0:
            while True:
                f = 1.0
                for k in range(harm_order.size):
                    f += harm_amp[k] * np.cos(harm_order[k] * phi + harm_phase[k])
                u, s = next_uniform(s)
                if u * harm_bound < f:
                    break
                u, s = next_uniform(s)
                phi = _TWO_PI * u
        if not use_eff:
            break
        eps = lookup_efficiency(eff_table, eff_dtheta, eff_dphi, math.atan2(sin_t, cos_t), phi)
        u, s = next_uniform(s)
        if u < eps:
            break
    u, s = next_uniform(s)
    return sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t, t0_span * u


@njit(parallel=True, cache=True)
def sample_directions(seed, n_events, law, l, m, n, t0):
    """Fill l, m, n, t0 for events 0 … n_events − 1 (:func:`sample_direction`)."""
    zi, ctm, t0s, ho, ha, hp, hb, et, ed, ep = _law_arguments(law)
    for e in prange(n_events):
        # prange's index is uint64: as int64 every caller shares one signature.
        l[e], m[e], n[e], t0[e] = _sample_direction(seed, np.int64(e), zi, ctm, t0s, ho, ha, hp,
                                                    hb, et, ed, ep)


@njit(parallel=True, cache=True)
def count_hits(seed, n_events, hit_probability, counts):
    """Number of hit detectors of each event (stream 1)."""
    n_det = hit_probability.size
    for e in prange(n_events):
        s = stream_key(seed, e, 1)
        c = 0
        for j in range(n_det):
            u, s = next_uniform(s)
            if u < hit_probability[j]:
                c += 1
        counts[e] = c


@njit(parallel=True, cache=True)
def fill_hits(seed, first_event, event_offsets, law, detectors, all_hit, jitter,
              detector_index, time_ns, l, m, n, t0):
    """Times of the hits of events ``first_event`` … ``first_event`` +
    ``event_offsets.size`` − 2 on a plane front (docs/conventions.md §1):

        t_j = t0 − (l x_j + m y_j + n z_j)/c + Δ_j + σ_t·N(0, 1)

    Directions from ``law`` (a DirectionLaw); ``detectors`` (SimulatedDetectors)
    hit with their ``hit_probability`` (every one when ``all_hit``); σ_t =
    ``jitter``. The hits of event first_event + e go to rows
    event_offsets[e]:event_offsets[e + 1], ordered by detector index, its
    direction to l[e], m[e], n[e], t0[e]. Every event draws from its own
    streams (seed, event), so a run filled a chunk of events at a time has
    the bits of one filled whole.
    """
    # The records' fields once, before the parallel loop (see _law_arguments).
    zi, ctm, t0s, ho, ha, hp, hb, et, ed, ep = _law_arguments(law)
    x, y, z, offsets = detectors.x, detectors.y, detectors.z, detectors.offsets
    hit_probability = detectors.hit_probability
    n_det = x.size
    inv_c = 1.0 / C_M_PER_NS
    for e in prange(event_offsets.size - 1):
        event = first_event + np.int64(e)  # int64 (uint64 + int64 would be a float)
        le, me, ne, te = _sample_direction(seed, event, zi, ctm, t0s, ho, ha, hp, hb, et, ed,
                                           ep)
        l[e] = le
        m[e] = me
        n[e] = ne
        t0[e] = te
        s_hit = stream_key(seed, event, 1)
        h0 = event_offsets[e]
        h = h0
        for j in range(n_det):
            if not all_hit:
                u, s_hit = next_uniform(s_hit)
                if u >= hit_probability[j]:
                    continue
            detector_index[h] = j
            time_ns[h] = te - (le * x[j] + me * y[j] + ne * z[j]) * inv_c + offsets[j]
            h += 1
        if jitter > 0.0:
            add_jitter(stream_key(seed, event, 2), jitter, time_ns, h0, h)


@njit(cache=True, nogil=True)
def add_jitter(key, sigma, time_ns, start, stop):
    """Add σ·N(0, 1) to time_ns[start:stop] by Marsaglia's polar method: a
    pair of deviates per accepted point of the unit disc, no trigonometry."""
    k = 0
    h = start
    while h < stop:
        v1 = 2.0 * uniform_at(key, k) - 1.0
        v2 = 2.0 * uniform_at(key, k + 1) - 1.0
        k += 2
        q = v1 * v1 + v2 * v2
        if q >= 1.0 or q == 0.0:
            continue
        f = sigma * np.sqrt(-2.0 * np.log(q) / q)
        time_ns[h] += f * v1
        if h + 1 < stop:
            time_ns[h + 1] += f * v2
        h += 2


# ---------------------------------------------------------------------------
# Shower realism (eascal.simulation.ShowerRealism): core, NKG lateral density,
# curved and thick front, noise hits, trigger. The showers' parameters are a
# ShowerModel (eascal.kernels.records, filled by eascal.sim.simulation).
#
# Streams per *attempt* a (a shower proposed before the trigger; see .rng):
# 0 direction and t0 (sample_direction), 1 which detectors the shower hits,
# 2 timing jitter, 3 core and size, 4 particle counts, 5 first-particle
# delays, 6 which detectors have noise, 7 noise times. The count and the fill
# pass replay the same streams, so they agree hit for hit.
#
# The detectors are held in a quadtree (a Quadtree record, kernels below:
# ``tree``): square leaf cells of side h over their bounding box, on a
# 2^L × 2^L grid from the corner (x0, y0); the detectors sorted by the Morton
# (Z-order) code of their leaf, code = interleaved bits of (cx, cy), x in the
# even bits. The node (level λ, ix, iy) then holds the leaves
# [code·4^λ, (code + 1)·4^λ), i.e. the detectors at positions
# leaf_start[code·4^λ]:leaf_start[(code + 1)·4^λ]. zspan = max |z_j − z_core|.

_R_FLOOR = 0.1  # m: the NKG density diverges at r → 0 (s < 2); evaluated at max(r, 0.1 m)
_SPLIT = 4.0  # a node whose bound gives more candidates than this is split in four


@njit(cache=True, inline="always")
def nkg_mean_particles(r, scale, age, inv_rm):
    """Mean number of particles μ = scale · x^(s−2) (1 + x)^(s−4.5),
    x = max(r, 0.1 m)/r_M, where scale = N_e cosθ A C(s)/r_M² (NKG)."""
    x = max(r, _R_FLOOR) * inv_rm
    return scale * np.exp((age - 2.0) * np.log(x) + (age - 4.5) * np.log1p(x))


# Upper bounds of x^(s−2)(1 + x)^(s−4.5) by a table on r: entry k holds its
# value at r_k = 2^e (1/2 + j/32), k = 16 (e − _E_MIN) + j, the lower edge of
# the bin of every r with frexp(r) = (mantissa, e), j = ⌊32 (mantissa − 1/2)⌋;
# the NKG density falls with r (s ≤ 2), so the entry bounds every r of its
# bin. A bound costs a frexp instead of two logarithms and an exponential.
_E_MIN = -3  # frexp(0.1 m) = (0.8, −3)
_BOUND_OCTAVES = 28  # r up to 2^24 m; beyond, the last entry (a valid, looser bound)


@njit(cache=True)
def nkg_bound_table(age, inv_rm):
    """The table of upper bounds of the NKG shape (see above)."""
    table = np.empty(16 * _BOUND_OCTAVES)
    for k in range(table.size):
        e = _E_MIN + k // 16
        r_k = 2.0 ** e * (0.5 + (k % 16) / 32.0)
        table[k] = nkg_mean_particles(r_k, 1.0, age, inv_rm)
    return table


@njit(cache=True, inline="always")
def nkg_bound(r, table):
    """An upper bound of x^(s−2)(1 + x)^(s−4.5) for every axis distance ≥ r."""
    if r <= _R_FLOOR:
        return table[0]
    mant, e = math.frexp(r)
    k = (e - _E_MIN) * 16 + np.int64((mant - 0.5) * 32.0)
    if k >= table.size:
        k = table.size - 1
    return table[k]


@njit(cache=True, inline="always")
def geometric_skip(u, log_q, limit):
    """Failures before the first success of Bernoulli(p) trials, log_q = log(1 − p),
    from one uniform u; capped at ``limit`` (past the end of any list)."""
    if log_q == -np.inf:
        return 0
    g = np.log(u) / log_q
    if g >= limit:
        return limit
    return np.int64(g)


@njit(cache=True, nogil=True)
def zero_truncated_poisson(mu, s):
    """(k, new_state): k ~ Poisson(μ) conditioned on k ≥ 1, exactly.

    μ < 10: inversion of the truncated law, P(k) = e^−μ μ^k / (k! (1 − e^−μ)).
    μ ≥ 10: Hörmann's PTRS transformed rejection (Insurance Math. Econom. 12
    (1993) 39; the algorithm NumPy uses), redrawn on k = 0 (P < 5e-5).
    """
    if mu < 10.0:
        u, s = next_uniform(s)
        p = mu / np.expm1(mu)  # P(1) = μ e^−μ / (1 − e^−μ)
        k = 1
        cdf = p
        while u > cdf and p > 0.0:
            k += 1
            p *= mu / k
            cdf += p
        return k, s
    slam = np.sqrt(mu)
    loglam = np.log(mu)
    b = 0.931 + 2.53 * slam
    a = -0.059 + 0.02483 * b
    invalpha = 1.1239 + 1.1328 / (b - 3.4)
    vr = 0.9277 - 3.6224 / (b - 2.0)
    while True:
        u, s = next_uniform(s)
        v, s = next_uniform(s)
        u -= 0.5
        us = 0.5 - abs(u)
        k = np.int64(np.floor((2.0 * a / us + b) * u + mu + 0.43))
        if k < 1:
            continue
        if us >= 0.07 and v <= vr:
            return k, s
        if us < 0.013 and v > us:
            continue
        if (np.log(v) + np.log(invalpha) - np.log(a / (us * us) + b)
                <= -mu + k * loglam - math.lgamma(k + 1.0)):
            return k, s


@njit(cache=True, nogil=True)
def realistic_event_setup(seed, attempt, law, shower):
    """(l, m, n, t0, core_x, core_y, size) of one attempt: the direction
    from ``law`` (:func:`sample_direction`), the core and the size from
    ``shower`` (a ShowerModel).

    Core uniform in the rectangle; size N_e from dN/dN_e ∝ N_e^−γ on
    [N_min, N_max] by the exact inverse cdf (stream 3).
    """
    le, me, ne, te = sample_direction(seed, attempt, law)
    s = stream_key(seed, attempt, 3)
    u, s = next_uniform(s)
    xc = shower.core_x_lo + u * (shower.core_x_hi - shower.core_x_lo)
    u, s = next_uniform(s)
    yc = shower.core_y_lo + u * (shower.core_y_hi - shower.core_y_lo)
    u, s = next_uniform(s)
    size = shower.size_min * (1.0 - u * (1.0 - shower.size_tail)) ** (
        -1.0 / (shower.size_index - 1.0))
    return le, me, ne, te, xc, yc, size


@njit(cache=True, inline="always")
def _axis_distance(dx, dy, dz, l, m, n):
    t = l * dx + m * dy + n * dz
    return np.sqrt(max(dx * dx + dy * dy + dz * dz - t * t, 0.0))


@njit(cache=True, nogil=True)
def shower_hits(key, core, axis, size, shower, bound_table, tree, stack, out_pos, out_r,
                out_mu):
    """Detectors hit by the particles of the shower of ``core`` = (xc, yc, zc),
    ``axis`` = (l, m, n) and size N_e = ``size`` (``shower``: the ShowerModel;
    ``tree``: the Quadtree; ``stack``: its walk's scratch): detector j is hit
    with probability ε_j (1 − exp(−μ_j)), μ_j = ρ_NKG(r_j) A cosθ, independently.

    Exact thinning at a cost per hit rather than per detector. A node of the
    quadtree whose detectors all lie at ground distance ≥ d from the core
    lies at axis distance ≥ r_lb = d cosθ − zspan sinθ (|d_h × u| ≥ |d_h| cosθ
    and the heights add at most zspan sinθ), so p_j ≤ p_node = 1 − exp(−μ(r_lb))
    for all of them (μ falls with r for s ≤ 2); the node uses μ from the
    table bound, nkg_bound(r_lb) ≥ the NKG shape at r_lb, cheaper to compute.
    Walking the tree from the root, a node is split in four while it would
    give more than ``_SPLIT`` candidates; otherwise its detectors are
    candidates with probability
    p_node, drawn by geometric skips (one uniform per candidate), and each
    candidate is kept with probability ε_j p_j / p_node. Every detector's hit
    probability is then exactly ε_j p_j: no radius is cut. Far from the core
    one draw covers a large node; near it the leaves are visited.

    Fills out_pos (positions in tree order), out_r (axis distance) and out_mu
    (μ) for the hits; returns their number. Stream ``key`` (1).
    """
    xc, yc, zc = core
    l, m, n = axis
    px, py, pz, peff, leaf_start = tree.x, tree.y, tree.z, tree.efficiency, tree.leaf_start
    levels = tree.levels
    n_det = px.size
    x0 = tree.x0
    y0 = tree.y0
    h = tree.side
    zspan = tree.zspan
    cos_t = n
    sin_t = np.sqrt(max(0.0, 1.0 - n * n))
    scale = size * cos_t * shower.density
    age = shower.age
    inv_rm = shower.inv_moliere_radius
    limit = np.int64(n_det + 1)
    s = key
    count = 0
    stack[0, 0] = levels
    stack[0, 1] = 0
    stack[0, 2] = 0
    stack[0, 3] = 0
    top = 1
    while top > 0:
        top -= 1
        lev = stack[top, 0]
        ix = stack[top, 1]
        iy = stack[top, 2]
        code = stack[top, 3]
        a = leaf_start[code << (2 * lev)]
        b = leaf_start[(code + 1) << (2 * lev)]
        if a == b:
            continue
        side = h * (1 << lev)
        xlo = x0 + ix * side
        ylo = y0 + iy * side
        dx = max(xlo - xc, 0.0, xc - (xlo + side))
        dy = max(ylo - yc, 0.0, yc - (ylo + side))
        r_lb = max(np.sqrt(dx * dx + dy * dy) * cos_t - zspan * sin_t, 0.0)
        pc = -np.expm1(-scale * nkg_bound(r_lb, bound_table))
        if pc <= 0.0:
            continue  # μ underflows: no detector of the node can be hit
        if lev > 0 and (b - a) * pc > _SPLIT:
            for child in range(3, -1, -1):
                stack[top, 0] = lev - 1
                stack[top, 1] = 2 * ix + (child & 1)
                stack[top, 2] = 2 * iy + (child >> 1)
                stack[top, 3] = 4 * code + child
                top += 1
            continue
        log_q = -np.inf if pc >= 1.0 else np.log1p(-pc)
        q = a - 1
        while True:
            u, s = next_uniform(s)
            q += 1 + geometric_skip(u, log_q, limit)
            if q >= b:
                break
            r = _axis_distance(px[q] - xc, py[q] - yc, pz[q] - zc, l, m, n)
            mu = nkg_mean_particles(r, scale, age, inv_rm)
            u, s = next_uniform(s)
            if u * pc < peff[q] * -np.expm1(-mu):
                out_pos[count] = q
                out_r[count] = r
                out_mu[count] = mu
                count += 1
    return count


@njit(cache=True, nogil=True)
def noise_detectors(key, p_noise, n_det, out):
    """Detectors (indices, increasing) with at least one noise pulse in the
    window, each with probability p_noise, by geometric skips (stream 6)."""
    if p_noise <= 0.0:
        return 0
    log_q = -np.inf if p_noise >= 1.0 else np.log1p(-p_noise)
    s = key
    j = np.int64(-1)
    count = 0
    while True:
        u, s = next_uniform(s)
        j += 1 + geometric_skip(u, log_q, np.int64(n_det + 1))
        if j >= n_det:
            break
        out[count] = j
        count += 1
    return count


@njit(cache=True, nogil=True)
def noise_only_hits(seed, attempt, p_noise, noise, mark):
    """Detectors with noise pulses (stream 6, :func:`noise_detectors`) that
    the shower did not hit (``mark[j] != attempt``): the noise-only hits the
    count pass adds. ``noise`` is scratch of one entry per detector."""
    nn = noise_detectors(stream_key(seed, attempt, 6), p_noise, noise.size, noise)
    extra = 0
    for k in range(nn):
        if mark[noise[k]] != attempt:
            extra += 1
    return extra


@njit(cache=True)
def event_buffers(n_det):
    """Scratch for one event's hits, one entry per detector: (detector,
    time, particles, is noise)."""
    return (np.empty(n_det, dtype=np.int64), np.empty(n_det), np.empty(n_det, dtype=np.int64),
            np.empty(n_det, dtype=np.bool_))


@njit(cache=True, nogil=True)
def add_noise_hits(seed, attempt, rate, window, rank, t_centre, offsets, ns, ev, noise, mark,
                   where, trig):
    """Add the noise of attempt ``attempt`` to its ``ns`` shower hits in
    ``ev`` (:func:`event_buffers`; shower hit i of detector j has
    ``mark[j] == attempt`` and ``where[j] == i``); returns the event's hits.

    A detector with noise pulses (Poisson, rate ν over the readout window W
    centred on the trigger time t_trig; stream 6 says which, stream 7 when)
    gets the time of its first pulse, t_trig − W/2 + T + Δ_j, T ~ Exp(ν)
    truncated to [0, W) (uniform when ν W ≪ 1); a detector also hit by the
    shower keeps the earlier of the two times. t_trig is the time of the
    K-th earliest shower hit, K = ``rank`` (the times as measured: jitter
    and offsets included), or ``t_centre`` without shower hits."""
    ev_det, ev_time, ev_k, ev_noise = ev
    p_noise = -np.expm1(-rate * window)
    nn = noise_detectors(stream_key(seed, attempt, 6), p_noise, noise.size, noise)
    s_t = stream_key(seed, attempt, 7)
    if ns > 0:
        trig[:ns] = ev_time[:ns]
        trig[:ns].sort()
        t_trig = trig[min(rank, ns) - 1]
    else:
        t_trig = t_centre
    t_open = t_trig - 0.5 * window
    total = ns
    for i in range(nn):
        j = noise[i]
        u, s_t = next_uniform(s_t)
        # first pulse of a Poisson process of rate ν, given one in [0, W)
        t = t_open - np.log1p(-u * p_noise) / rate + offsets[j]
        if mark[j] == attempt:
            w = where[j]
            if t < ev_time[w]:
                ev_time[w] = t
                ev_noise[w] = True
        else:
            ev_det[total] = j
            ev_time[total] = t
            ev_k[total] = 0
            ev_noise[total] = True
            total += 1
    return total


@njit(cache=True, nogil=True)
def emit_event_hits(ev, total, h0, key_sort, out):
    """Write the ``total`` hits of ``ev`` (:func:`event_buffers`) to rows
    h0 … of ``out`` (a ShowerHits) in detector order; charge = particles,
    1 for a noise-only hit. ``key_sort`` is scratch of one entry per detector."""
    ev_det, ev_time, ev_k, ev_noise = ev
    # order by detector index: sort (detector << 32 | row) in place
    for i in range(total):
        key_sort[i] = (ev_det[i] << 32) | i
    key_sort[:total].sort()
    for i in range(total):
        o = key_sort[i] & 0xFFFFFFFF
        out.detector_index[h0 + i] = ev_det[o]
        out.time_ns[h0 + i] = ev_time[o]
        out.particles[h0 + i] = ev_k[o]
        out.charge[h0 + i] = ev_k[o] if ev_k[o] > 0 else 1.0
        out.is_noise[h0 + i] = ev_noise[o]


@njit(parallel=True, cache=True)
def count_realistic_hits(seed, attempt0, law, shower, tree, min_hits, shower_counts,
                         total_counts):
    """Count pass over attempts attempt0 … attempt0 + len(shower_counts) − 1
    (directions from ``law``, showers from ``shower``, detectors in ``tree``):
    the shower hits of each, and, for those with at least ``min_hits``, the
    hits once the noise-only detectors are added."""
    bound_table = nkg_bound_table(shower.age, shower.inv_moliere_radius)
    n_att = shower_counts.size
    chunk = 256  # fixed: the scratch is per chunk, the results per attempt
    for ci in prange((n_att + chunk - 1) // chunk):
        _count_chunk(seed, attempt0, law, shower, tree, bound_table, min_hits, ci * chunk,
                     min((ci + 1) * chunk, n_att), shower_counts, total_counts)


@njit(cache=True, nogil=True)
def _count_chunk(seed, attempt0, law, shower, tree, bound_table, min_hits, lo, hi,
                 shower_counts, total_counts):
    """Attempts attempt0 + lo … attempt0 + hi − 1 of :func:`count_realistic_hits`."""
    tree_det, levels = tree.detector, tree.levels
    n_det = tree_det.size
    p_noise = -np.expm1(-shower.noise_rate * shower.noise_window)
    pos = np.empty(n_det, dtype=np.int64)
    rr = np.empty(n_det)
    mu = np.empty(n_det)
    noise = np.empty(n_det, dtype=np.int64)
    mark = np.full(n_det, -1, dtype=np.int64)
    stack = np.empty((4 * levels + 4, 4), dtype=np.int64)
    for i in range(lo, hi):
        a = attempt0 + i
        le, me, ne, _t0, xc, yc, size = realistic_event_setup(seed, a, law, shower)
        ns = shower_hits(stream_key(seed, a, 1), (xc, yc, shower.core_z), (le, me, ne),
                         size, shower, bound_table, tree, stack, pos, rr, mu)
        shower_counts[i] = ns
        total = ns
        if ns >= min_hits and p_noise > 0.0:
            for k in range(ns):
                mark[tree_det[pos[k]]] = a
            total += noise_only_hits(seed, a, p_noise, noise, mark)
        total_counts[i] = total


@njit(parallel=True, cache=True)
def fill_realistic_hits(seed, attempts, event_offsets, law, shower, tree, detectors, out,
                        truth):
    """Fill pass: the hits of event e (attempt ``attempts[e]``) go to rows
    event_offsets[e]:event_offsets[e + 1] of ``out`` (a ShowerHits), ordered
    by detector index, its shower to row e of ``truth`` (a ShowerTruth).
    Directions from ``law``, showers from ``shower``, the detectors'
    positions and true offsets from ``detectors`` (SimulatedDetectors),
    their efficiencies from ``tree``.

    Shower hit of detector j at axis distance r with k particles:

        t_j = t0 − (l x_j + m y_j + n z_j)/c + D(r) + δ + Δ_j + σ_t·N(0, 1)

    D(r) = 0, α r or β r² (front shape); δ ~ Exp(mean τ(r)/k), the first of
    k particles whose delays are Exp(τ(r)), τ(r) = τ0 (1 + r/r_τ)^b.
    Noise (:func:`add_noise_hits`): in a readout window centred on the time
    of the K-th earliest shower hit, K = max(1, shower.trigger_hits), when a
    K-fold multiplicity trigger fires; an event without shower hits takes
    the plane-front time at the centre point. charge = k (shower
    particles), 1 for a noise-only hit; particles = k (0 for a noise-only
    hit); is_noise: the time is a noise pulse's.
    """
    bound_table = nkg_bound_table(shower.age, shower.inv_moliere_radius)
    ne_all = attempts.size
    chunk = 64
    for ci in prange((ne_all + chunk - 1) // chunk):
        _fill_chunk(seed, attempts, event_offsets, law, shower, tree, detectors, out, truth,
                    bound_table, ci * chunk, min((ci + 1) * chunk, ne_all))


@njit(cache=True, nogil=True)
def _fill_chunk(seed, attempts, event_offsets, law, shower, tree, detectors, out, truth,
                bound_table, lo, hi):
    """Events lo … hi − 1 of :func:`fill_realistic_hits`."""
    x, y, z, offsets = detectors.x, detectors.y, detectors.z, detectors.offsets
    l, m, n, t0 = truth.l, truth.m, truth.n, truth.t0
    core_x, core_y, size = truth.core_x, truth.core_y, truth.size
    tree_det, levels = tree.detector, tree.levels
    n_det = tree_det.size
    inv_c = 1.0 / C_M_PER_NS
    rate = shower.noise_rate
    window = shower.noise_window
    p_noise = -np.expm1(-rate * window)
    front = shower.front
    coef = shower.front_coef
    tau0 = shower.tau0
    inv_rtau = shower.inv_tau_radius
    tau_b = shower.tau_index
    jitter = shower.jitter
    pos = np.empty(n_det, dtype=np.int64)
    rr = np.empty(n_det)
    mu = np.empty(n_det)
    noise = np.empty(n_det, dtype=np.int64)
    mark = np.full(n_det, -1, dtype=np.int64)
    stack = np.empty((4 * levels + 4, 4), dtype=np.int64)
    where = np.empty(n_det, dtype=np.int64)
    ev = event_buffers(n_det)
    ev_det, ev_time, ev_k, ev_noise = ev
    key_sort = np.empty(n_det, dtype=np.int64)
    trig = np.empty(n_det)
    rank = max(int(shower.trigger_hits), 1)
    for e in range(lo, hi):
        a = attempts[e]
        le, me, nz, te, xc, yc, ne_size = realistic_event_setup(seed, a, law, shower)
        l[e] = le
        m[e] = me
        n[e] = nz
        t0[e] = te
        core_x[e] = xc
        core_y[e] = yc
        size[e] = ne_size
        ns = shower_hits(stream_key(seed, a, 1), (xc, yc, shower.core_z), (le, me, nz),
                         ne_size, shower, bound_table, tree, stack, pos, rr, mu)
        s_k = stream_key(seed, a, 4)
        s_d = stream_key(seed, a, 5)
        for i in range(ns):
            j = tree_det[pos[i]]
            r = rr[i]
            k, s_k = zero_truncated_poisson(mu[i], s_k)
            t = te - (le * x[j] + me * y[j] + nz * z[j]) * inv_c + offsets[j]
            if front == FRONT_CONE:
                t += coef * r
            elif front == FRONT_PARABOLA:
                t += coef * r * r
            if tau0 > 0.0:
                growth = 1.0 + r * inv_rtau
                tau = tau0 * (growth if tau_b == 1.0 else growth ** tau_b)
                u, s_d = next_uniform(s_d)
                t -= tau / k * np.log(u)
            ev_det[i] = j
            ev_time[i] = t
            ev_k[i] = k
            ev_noise[i] = False
            mark[j] = a
            where[j] = i
        if jitter > 0.0:
            add_jitter(stream_key(seed, a, 2), jitter, ev_time, 0, ns)
        total = ns
        if p_noise > 0.0:
            t_centre = te - (le * shower.centre_x + me * shower.centre_y
                             + nz * shower.centre_z) * inv_c
            total = add_noise_hits(seed, a, rate, window, rank, t_centre, offsets, ns,
                                   ev, noise, mark, where, trig)
        emit_event_hits(ev, total, event_offsets[e], key_sort, out)
