"""The optional shower realism of the simulator (eascal.sim.simulation.ShowerRealism).

Every law is checked against a formula computed here, independently of the
code: the NKG density from its definition with scipy's Γ, the zero-truncated
Poisson from scipy's pmf, the minimum of k exponentials, the truncated
exponential of the first noise pulse. Statistical tolerances are stated at
each test; the seeds are fixed.
"""

from dataclasses import replace

import numpy as np
import pytest
from scipy import special, stats

from eascal import C_M_PER_NS, ArrayGeometry, InputError
from eascal.kernels.hits import first_duplicate_hit
from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate

#: No noise, no thickness, plane front: the hits alone, for the law tests.
BARE = dict(front="plane", thickness_ns=0.0, noise_rate_hz=0.0)


def triangular_grid(n_rows: int, n_cols: int, spacing: float) -> ArrayGeometry:
    """Detectors on a triangular grid (rows spacing·√3/2 apart, every other
    row shifted by half a spacing), centred on the origin: a small KM2A."""
    rows, cols = np.meshgrid(np.arange(n_rows), np.arange(n_cols), indexing="ij")
    x = (cols + 0.5 * (rows % 2)) * spacing
    y = rows * spacing * np.sqrt(3) / 2
    x, y = x.ravel() - x.mean(), y.ravel() - y.mean()
    return ArrayGeometry(np.arange(x.size), x, y)


@pytest.fixture(scope="module")
def small_km2a():
    """400 detectors on a 15 m triangular grid (300 m × 250 m)."""
    return triangular_grid(20, 20, 15.0)


@pytest.fixture(scope="module")
def hillside(small_km2a):
    """The small KM2A on a 25 % slope: heights over ±37 m, so that the
    heights matter in the bound of the axis distance."""
    g = small_km2a
    return ArrayGeometry(g.detector_id, g.x, g.y, 0.25 * g.x)


def event_of_hit(hits):
    return np.repeat(np.arange(hits.n_events), hits.hits_per_event())


def axis_distance(sim, event, detector):
    """Distance (m) from detector to the shower axis, in the shower plane,
    for arrays of (event, detector) pairs; the core is at the mean height."""
    g = sim.geometry
    dx = g.x[detector] - sim.core_x[event]
    dy = g.y[detector] - sim.core_y[event]
    dz = g.z[detector] - g.z.mean()
    along = sim.l[event] * dx + sim.m[event] * dy + sim.n[event] * dz
    return np.sqrt(np.maximum(dx ** 2 + dy ** 2 + dz ** 2 - along ** 2, 0.0))


def nkg_mean_particles(r, size, cos_theta, realism):
    """μ = N_e C(s)/r_M² (r/r_M)^(s−2) (1 + r/r_M)^(s−4.5) · A cosθ, from the
    definition (Greisen 1960); r floored at 0.1 m as the simulation does."""
    s, rm = realism.age, realism.moliere_radius_m
    c_s = special.gamma(4.5 - s) / (2 * np.pi * special.gamma(s) * special.gamma(4.5 - 2 * s))
    x = np.maximum(r, 0.1) / rm
    return (size * c_s / rm ** 2 * x ** (s - 2) * (1 + x) ** (s - 4.5)
            * realism.detector_area_m2 * cos_theta)


def plane_times(sim, event, detector):
    """t0 − (u·r_j)/c + Δ_j: the plane front of docs/conventions.md §1."""
    g = sim.geometry
    return (sim.t0_ns[event] - (sim.l[event] * g.x[detector] + sim.m[event] * g.y[detector]
                                + sim.n[event] * g.z[detector]) / C_M_PER_NS
            + sim.true_offsets_ns[detector])


# ---------------------------------------------------------------- hit law
@pytest.mark.parametrize("geometry_name", ["small_km2a", "tilted_geometry", "hillside"])
def test_hit_probability_follows_the_nkg_law(geometry_name, request):
    # Every (event, detector) pair is hit with probability ε_j (1 − e^−μ),
    # μ from the NKG formula. trigger_hits = 0 keeps every shower, so that the
    # trigger does not select on the hits. Cores up to 250 m off the array
    # make the quadtree thin whole far nodes. In each bin (of axis distance,
    # then of the predicted probability) the number of hits is a sum of
    # independent Bernoullis: mean Σp, variance Σp(1 − p); pulls within 4σ
    # and a χ² below its 0.999 quantile.
    g = request.getfixturevalue(geometry_name)
    realism = ShowerRealism(core_margin_m=250.0, trigger_hits=0, **BARE)
    efficiency = np.where(np.arange(g.n_detectors) % 3 == 0, 0.5, 1.0)
    sim = simulate(g, SimulationConfig(n_events=6000, realism=realism, seed=21),
                   hit_probability=efficiency)
    h = sim.hits
    hit = np.zeros((h.n_events, g.n_detectors), dtype=bool)
    hit[event_of_hit(h), h.detector_index] = True
    ev, det = np.meshgrid(np.arange(h.n_events), np.arange(g.n_detectors), indexing="ij")
    r = axis_distance(sim, ev, det)
    mu = nkg_mean_particles(r, sim.size[ev], sim.n[ev], realism)
    p = efficiency[det] * -np.expm1(-mu)
    for key, edges in ((r, [0, 5, 10, 20, 40, 80, 160, 320, 640, np.inf]),
                       (p, [0, 1e-3, 1e-2, 0.05, 0.2, 0.5, 0.8, 0.99, 1.0])):
        b = np.digitize(key.ravel(), edges[1:-1])
        observed = np.bincount(b, weights=hit.ravel(), minlength=len(edges) - 1)
        expected = np.bincount(b, weights=p.ravel(), minlength=len(edges) - 1)
        var = np.bincount(b, weights=(p * (1 - p)).ravel(), minlength=len(edges) - 1)
        ok = var > 0
        pulls = (observed[ok] - expected[ok]) / np.sqrt(var[ok])
        assert np.all(np.abs(pulls) < 4), pulls
        assert np.sum(pulls ** 2) < stats.chi2.ppf(0.999, ok.sum())


def test_particle_counts_are_zero_truncated_poisson(small_km2a):
    # A hit's k is Poisson(μ) given k ≥ 1: E[k] = μ/(1 − e^−μ),
    # Var[k] = (μ + μ²)/(1 − e^−μ) − E[k]²; in bins of μ the sum of k has a
    # pull within 4σ (the central limit theorem with thousands of hits).
    realism = ShowerRealism(trigger_hits=1, **BARE)
    sim = simulate(small_km2a, SimulationConfig(n_events=3000, realism=realism, seed=22))
    h = sim.hits
    ev = event_of_hit(h)
    mu = nkg_mean_particles(axis_distance(sim, ev, h.detector_index), sim.size[ev],
                            sim.n[ev], realism)
    k = sim.hit_particles
    assert np.all(k >= 1) and not np.any(sim.hit_is_noise)
    np.testing.assert_array_equal(h.charge, k)
    norm = -np.expm1(-mu)
    mean = mu / norm
    var = (mu + mu ** 2) / norm - mean ** 2
    b = np.digitize(mu, [0.1, 1, 3, 10, 30, 100])
    for i in np.unique(b):
        sel = b == i
        pull = (k[sel].sum() - mean[sel].sum()) / np.sqrt(var[sel].sum())
        assert abs(pull) < 4, (i, pull)


def test_zero_truncated_poisson_sampler_against_scipy():
    # Both branches of the sampler (inversion below μ = 10, PTRS above):
    # χ² of 40 000 draws against the exact pmf P(k)/(1 − P(0)), classes of
    # expected count ≥ 5 (tail pooled); p-value > 1e-3.
    from numba import njit

    from eascal.kernels.rng import stream_key
    from eascal.kernels.simulate import zero_truncated_poisson

    @njit
    def draw(mu, n, seed):
        s = stream_key(seed, 0, 0)
        out = np.empty(n, dtype=np.int64)
        for i in range(n):
            out[i], s = zero_truncated_poisson(mu, s)
        return out

    n = 40_000
    for i, mu in enumerate((0.01, 0.7, 4.0, 9.99, 10.0, 37.0, 2500.0)):
        k = draw(mu, n, 100 + i)
        assert k.min() >= 1
        support = np.arange(1, int(mu + 12 * np.sqrt(mu) + 15))
        pmf = stats.poisson.pmf(support, mu) / stats.poisson.sf(0, mu)
        counts = np.bincount(k - 1, minlength=support.size)[: support.size]
        expected = n * pmf
        keep = expected >= 5
        obs = np.append(counts[keep], n - counts[keep].sum())
        exp = np.append(expected[keep], n - expected[keep].sum())
        obs, exp = (obs, exp) if exp[-1] >= 5 else (obs[:-1], exp[:-1])
        if obs.size < 2:  # μ = 0.01: k = 1 with probability 0.995
            assert abs(np.mean(k == 1) - pmf[0]) < 5 * np.sqrt(pmf[0] * (1 - pmf[0]) / n)
            continue
        chi2 = np.sum((obs - exp) ** 2 / exp)
        assert stats.chi2.sf(chi2, obs.size - 1) > 1e-3, (mu, chi2)


def test_nkg_bound_table_bounds_the_density():
    # The quadtree's cheap bound must exceed the NKG shape at every r' ≥ r
    # (the shape falls with r for s ≤ 2), or hits would be lost.
    from eascal.kernels.simulate import nkg_bound, nkg_bound_table, nkg_mean_particles as kf

    for age in (0.3, 1.2, 2.0):
        table = nkg_bound_table(age, 1 / 120.0)
        r = np.concatenate(([0.0, 0.05, 0.1], np.geomspace(0.1, 1e8, 3000)))
        bound = np.array([nkg_bound(v, table) for v in r])
        exact = np.array([kf(v, 1.0, age, 1 / 120.0) for v in r])
        assert np.all(bound >= exact)
        # And not much looser: within a bin r/r_k ≤ 1 + 1/16, so the shape
        # x^(s−2)(1 + x)^(s−4.5) changes by at most (17/16)^(6.5 − 2s)
        # (up to the last bin of the table, 2^24 m).
        inside = (r > 1) & (r < 2.0 ** 24)
        assert np.all(bound[inside] <= exact[inside] * (17 / 16) ** (6.5 - 2 * age))


# ---------------------------------------------------------------- front
@pytest.mark.parametrize("front, law", [
    ("cone", lambda r: 0.07 * r),
    ("parabola", lambda r: 3e-4 * r ** 2),
    ("plane", lambda r: 0.0 * r),
])
def test_front_delay_recovered_from_noiseless_times(tilted_geometry, front, law):
    # No jitter, no thickness, no noise: t_j − (t0 − u·r_j/c + Δ_j) is the
    # front delay D(r) exactly (to rounding, 1e-9 ns); a straight-line fit of
    # the delay against r (cone) gives back α.
    realism = ShowerRealism(front=front, front_slope_ns_per_m=0.07,
                            front_curvature_ns_per_m2=3e-4, thickness_ns=0.0,
                            noise_rate_hz=0.0)
    sim = simulate(tilted_geometry, SimulationConfig(n_events=500, realism=realism, seed=23))
    h = sim.hits
    ev = event_of_hit(h)
    r = axis_distance(sim, ev, h.detector_index)
    delay = h.time_ns - plane_times(sim, ev, h.detector_index)
    np.testing.assert_allclose(delay, law(r), rtol=0, atol=1e-9)
    if front == "cone":
        assert np.polyfit(r, delay, 1)[0] == pytest.approx(0.07, abs=1e-12)


@pytest.mark.parametrize("index", [1.0, 1.65])
def test_first_particle_delay_is_the_minimum_of_k(small_km2a, index):
    # δ, the time after the front, is the first of k exponential delays of
    # mean τ(r) = τ0 (1 + r/r_τ)^b: P(δ ≤ t) = 1 − exp(−k t/τ(r)). Its
    # probability transform must be uniform: KS p > 1e-3. b = 1.65 is
    # Linsley's exponent (the pow branch).
    realism = ShowerRealism(front="cone", thickness_ns=1.5, thickness_radius_m=30.0,
                            thickness_index=index, noise_rate_hz=0.0)
    sim = simulate(small_km2a, SimulationConfig(n_events=2000, realism=realism, seed=24))
    h = sim.hits
    ev = event_of_hit(h)
    r = axis_distance(sim, ev, h.detector_index)
    delta = h.time_ns - plane_times(sim, ev, h.detector_index) - 0.05 * r
    tau = 1.5 * (1 + r / 30.0) ** index
    k = sim.hit_particles
    assert delta.min() > -1e-9
    assert stats.kstest(-np.expm1(-k * delta / tau), "uniform").pvalue > 1e-3
    # And not merely the single-particle law: with k ≥ 2 the mean is τ/k.
    many = k >= 2
    z = delta[many] * k[many] / tau[many]
    assert abs(z.mean() - 1) < 5 / np.sqrt(many.sum())  # Exp(1): σ = 1


# ---------------------------------------------------------------- noise
def test_noise_hits_are_poisson_in_the_window(small_km2a):
    # Each detector not hit by the shower has a noise hit with probability
    # 1 − exp(−ν W) (at least one Poisson pulse in W): binomial, 5σ. The
    # first pulse lies at T after the window opens, P(T ≤ t) =
    # (1 − e^−νt)/(1 − e^−νW), the window centred on the trigger: the time of
    # the earliest shower hit (trigger_hits = 0 → the 1st), taken from the
    # same showers without noise (the shower streams do not depend on it);
    # an event without shower hits centres it on the plane front at the
    # array's centroid. KS p > 1e-3.
    rate, window = 2e5, 2000.0  # ν W = 0.4
    realism = ShowerRealism(noise_rate_hz=rate, noise_window_ns=window, trigger_hits=0)
    g = small_km2a
    sim = simulate(g, SimulationConfig(n_events=2000, realism=realism, seed=25))
    clean = simulate(g, SimulationConfig(n_events=2000, seed=25,
                                         realism=replace(realism, noise_rate_hz=0.0)))
    h = sim.hits
    ev = event_of_hit(h)
    shower = sim.hit_particles > 0
    noise_only = ~shower
    assert np.all(sim.hit_is_noise[noise_only])
    free = h.n_events * g.n_detectors - shower.sum()
    p = -np.expm1(-rate * 1e-9 * window)
    assert abs(noise_only.sum() - p * free) < 5 * np.sqrt(free * p * (1 - p))
    cx, cy, cz = g.centroid()
    trigger = sim.t0_ns - (sim.l * cx + sim.m * cy + sim.n * cz) / C_M_PER_NS
    ch = clean.hits
    has_hits = np.diff(ch.event_offsets) > 0
    trigger[has_hits] = np.minimum.reduceat(ch.time_ns, ch.event_offsets[:-1][has_hits])
    opens = trigger - window / 2
    t = (h.time_ns - opens[ev] - sim.true_offsets_ns[h.detector_index])[noise_only]
    assert t.min() >= 0 and t.max() < window
    nu = rate * 1e-9
    assert stats.kstest(t, lambda v: -np.expm1(-nu * v) / p).pvalue > 1e-3
    assert np.all(h.charge[noise_only] == 1)


def test_noise_keeps_the_first_time_and_one_hit_per_detector(small_km2a):
    # The shower streams do not depend on the noise, and the trigger counts
    # shower hits only: with and without noise the same showers come out,
    # and a detector hit by both keeps the earlier time (a noise time only
    # if it came first, the shower time exactly otherwise).
    base = dict(noise_window_ns=1000.0, trigger_hits=5)
    cfg = SimulationConfig(n_events=1500, jitter_ns=1.0, seed=26,
                           realism=ShowerRealism(noise_rate_hz=0.0, **base))
    clean = simulate(small_km2a, cfg)
    noisy = simulate(small_km2a, replace(cfg, realism=ShowerRealism(noise_rate_hz=3e5, **base)))
    np.testing.assert_array_equal(clean.core_x, noisy.core_x)
    assert clean.n_attempts == noisy.n_attempts
    n_det = small_km2a.n_detectors
    hn = noisy.hits
    assert first_duplicate_hit(hn.event_offsets, hn.detector_index, n_det) == -1
    key_clean = event_of_hit(clean.hits) * n_det + clean.hits.detector_index
    key_noisy = event_of_hit(hn) * n_det + hn.detector_index
    at = np.searchsorted(key_noisy, key_clean)  # hits are sorted by (event, detector)
    np.testing.assert_array_equal(key_noisy[at], key_clean)
    t_clean, t_noisy = clean.hits.time_ns, hn.time_ns[at]
    replaced = noisy.hit_is_noise[at]
    assert 0 < replaced.sum() < replaced.size
    assert np.all(t_noisy[replaced] < t_clean[replaced])
    np.testing.assert_array_equal(t_noisy[~replaced], t_clean[~replaced])
    np.testing.assert_array_equal(noisy.hit_particles[at], clean.hit_particles)


# ---------------------------------------------------------------- trigger
def test_trigger_keeps_exactly_the_showers_with_trigger_hits(paper_geometry):
    # Showers are numbered by attempt and their streams depend on it alone:
    # with trigger_hits = 0 every attempt is kept, so the run with trigger_hits = 8
    # must keep exactly those of them with ≥ 8 shower hits, in order, and
    # report efficiency = kept / attempts.
    common = dict(front="cone", noise_rate_hz=1e5)
    n = 4000
    every = simulate(paper_geometry, SimulationConfig(
        n_events=n, seed=27, realism=ShowerRealism(trigger_hits=0, **common)))
    assert every.n_attempts == n and every.trigger_efficiency == 1.0
    shower_hits = np.bincount(event_of_hit(every.hits), weights=every.hit_particles > 0,
                              minlength=n)
    passing = np.flatnonzero(shower_hits >= 8)
    kept = simulate(paper_geometry, SimulationConfig(
        n_events=passing.size, seed=27, realism=ShowerRealism(trigger_hits=8, **common)))
    np.testing.assert_array_equal(kept.core_x, every.core_x[passing])
    np.testing.assert_array_equal(kept.size, every.size[passing])
    np.testing.assert_array_equal(kept.l, every.l[passing])
    assert kept.n_attempts == passing[-1] + 1
    assert kept.trigger_efficiency == pytest.approx(passing.size / (passing[-1] + 1))
    per_event = np.bincount(event_of_hit(kept.hits), weights=kept.hit_particles > 0)
    assert per_event.min() >= 8


def test_trigger_efficiency_matches_the_nkg_prediction(paper_geometry):
    # The chance that a shower fires ≥ 5 detectors is a Poisson-binomial
    # tail over its per-detector NKG probabilities, computed here exactly
    # (dynamic programming) for an unbiased sample of showers (trigger_hits = 0,
    # seed 28). Its mean is the efficiency; the triggered run (seed 29) must
    # agree within 5σ of its binomial error and the sample's error.
    g = paper_geometry
    realism = ShowerRealism()
    sample = simulate(g, SimulationConfig(n_events=4000, seed=28,
                                          realism=replace(realism, trigger_hits=0)))
    ev, det = np.meshgrid(np.arange(4000), np.arange(g.n_detectors), indexing="ij")
    p = -np.expm1(-nkg_mean_particles(axis_distance(sample, ev, det), sample.size[ev],
                                      sample.n[ev], realism))
    below = np.zeros((4000, realism.trigger_hits))  # P(n hits so far), n < trigger_hits
    below[:, 0] = 1.0
    for j in range(g.n_detectors):
        pj = p[:, j:j + 1]
        below = below * (1 - pj) + np.pad(below[:, :-1], ((0, 0), (1, 0))) * pj
    fires = 1 - below.sum(axis=1)
    predicted = fires.mean()
    kept = simulate(g, SimulationConfig(n_events=4000, seed=29, realism=realism))
    eff = kept.trigger_efficiency
    sigma = np.hypot(np.sqrt(eff * (1 - eff) / kept.n_attempts), fires.std() / np.sqrt(4000))
    assert abs(eff - predicted) < 5 * sigma, (eff, predicted, sigma)


# ---------------------------------------------------------------- cores, sizes
def test_cores_and_sizes_follow_their_laws(paper_geometry):
    # Without a trigger: core uniform over the bounding box (±18 m) grown by
    # 60 m; size from dN/dN_e ∝ N_e^−γ on [N_min, N_max],
    # cdf (1 − (N/N_min)^(1−γ)) / (1 − (N_max/N_min)^(1−γ)). KS p > 1e-3.
    realism = ShowerRealism(core_margin_m=60.0, size_min=2e4, size_max=2e6, size_index=2.2,
                            trigger_hits=0, **BARE)
    sim = simulate(paper_geometry, SimulationConfig(n_events=20_000, realism=realism, seed=30))
    lo, hi = -18.0 - 60.0, 18.0 + 60.0
    for c in (sim.core_x, sim.core_y):
        assert lo <= c.min() and c.max() <= hi
        assert stats.kstest(c, stats.uniform(lo, hi - lo).cdf).pvalue > 1e-3
    tail = (2e6 / 2e4) ** (1 - 2.2)
    cdf = lambda v: (1 - (v / 2e4) ** (1 - 2.2)) / (1 - tail)  # noqa: E731
    assert 2e4 <= sim.size.min() and sim.size.max() <= 2e6
    assert stats.kstest(sim.size, cdf).pvalue > 1e-3
    truth = sim.truth_events()
    for name in ("core_x", "core_y", "size"):
        np.testing.assert_array_equal(truth[name], getattr(sim, name))


# ---------------------------------------------------------------- determinism
def test_results_do_not_depend_on_the_number_of_threads(small_km2a, one_thread):
    cfg = SimulationConfig(n_events=3000, jitter_ns=1.0, harmonics=((1, 0.05, 0.3),), seed=31,
                           realism=ShowerRealism(noise_rate_hz=1e5, thickness_index=1.3))
    many = simulate(small_km2a, cfg)
    with one_thread:
        single = simulate(small_km2a, cfg)
    for name in ("event_offsets", "detector_index", "time_ns", "charge", "timestamp_ns"):
        np.testing.assert_array_equal(getattr(many.hits, name), getattr(single.hits, name))
    for name in ("l", "m", "n", "t0_ns", "core_x", "core_y", "size", "hit_particles",
                 "hit_is_noise", "n_attempts"):
        np.testing.assert_array_equal(getattr(many, name), getattr(single, name))


def test_seed_controls_everything(paper_geometry):
    r = ShowerRealism(noise_rate_hz=1e5)
    a = simulate(paper_geometry, SimulationConfig(n_events=500, jitter_ns=1.0, seed=3, realism=r))
    b = simulate(paper_geometry, SimulationConfig(n_events=500, jitter_ns=1.0, seed=3, realism=r))
    c = simulate(paper_geometry, SimulationConfig(n_events=500, jitter_ns=1.0, seed=4, realism=r))
    np.testing.assert_array_equal(a.hits.time_ns, b.hits.time_ns)
    np.testing.assert_array_equal(a.core_x, b.core_x)
    assert not np.array_equal(a.core_x, c.core_x)
    assert not np.array_equal(a.true_offsets_ns, c.true_offsets_ns)


def test_realism_is_off_by_default(paper_geometry):
    cfg = SimulationConfig(n_events=10)
    assert cfg.realism is None and "realism" not in cfg.to_dict()
    sim = simulate(paper_geometry, cfg)
    assert sim.core_x is None and sim.trigger_efficiency is None
    assert "core_x" not in sim.truth_events()
    assert SimulationConfig(realism=ShowerRealism()).to_dict()["realism"]["age"] == 1.2


@pytest.mark.parametrize("kwargs, message", [
    ({"age": 2.2}, "age"),
    ({"front": "sphere"}, "front"),
    ({"size_index": 1.0}, "size_index"),
    ({"size_max": 10.0}, "size_max"),
    ({"trigger_hits": -1}, "trigger_hits"),
    ({"noise_window_ns": 0.0}, "noise_window_ns"),
])
def test_bad_realism(kwargs, message):
    with pytest.raises(InputError, match=message):
        ShowerRealism(**kwargs)


def test_a_trigger_no_shower_can_pass_is_an_error():
    g = ArrayGeometry.square_grid(2, side=4.0)
    with pytest.raises(InputError, match="trigger_hits"):
        simulate(g, SimulationConfig(n_events=5, realism=ShowerRealism(trigger_hits=5)))
