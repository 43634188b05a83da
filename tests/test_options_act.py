"""Options that do what they say: for each option that the summary echoes,
changing it changes the result in the direction the physics says.

Every test injects with a seeded simulation (eascal.sim.simulation) and
recovers; each number compared with comes from the simulation's truth, from
a closed form computed here, or from an independent computation in the test,
and each tolerance says where it comes from. The options, by where they act:

- EventSelection: ``ldf_age``, ``ldf_moliere_radius_m`` (the NKG core fit,
  ``core='ldf'``), ``front_thickness_radius_m``, ``front_thickness_index``
  (the thickness correction τ0 (1 + ρ/R)^B / k), ``reject_iterations``,
  ``zenith_min_deg``, ``min_event_hits`` (``--min-event-hits``),
  ``time_resolution_ns`` (``--time-resolution``, the σ_t of the χ² cut);
- CalibrationConfig: ``rate_factor``, ``width_factor`` (the health checks);
- calib.windows: ``jump_sigma`` (``--jump-sigma``).
"""

import numpy as np
import pytest
from scipy import stats

from eascal import ArrayGeometry, Hits
from eascal.calib import calibrate, CalibrationConfig
from eascal.calib.windows import WindowConfig, calibrate_windows
from eascal.reco.reconstruction import STATUS_NAMES, EventSelection, reconstruct
from eascal.sim.simulation import DEFAULT_START_NS, ShowerRealism, SimulationConfig, simulate

ALPHA = 0.05  # ns/m, the cone of the realistic showers (ShowerRealism's default)
HOUR = 3600 * 10**9


#: Side of the square of the wide grid, m (its detectors 15 m apart, ±67.5 m).
SIDE_M = 150.0


@pytest.fixture(scope="module")
def wide_grid():
    """10 × 10 detectors on 150 m × 150 m; realistic cores up to 100 m beyond."""
    return ArrayGeometry.square_grid(10, side=SIDE_M)


def inside_array(sim, grid):
    """Events whose true core lies inside the grid's 150 m square."""
    return np.maximum(np.abs(sim.core_x - grid.x.mean()),
                      np.abs(sim.core_y - grid.y.mean())) < SIDE_M / 2


def axis_distance(sim, grid, hits=None):
    """ρ of every detector (shape (events, detectors)), or of every hit of
    ``hits``: the distance from the true shower axis in the shower plane,
    through the true core at the mean detector height."""
    if hits is None:
        ev, det = np.indices((sim.hits.n_events, grid.n_detectors))
    else:
        ev, det = np.repeat(np.arange(hits.n_events), hits.hits_per_event()), hits.detector_index
    dx = grid.x[det] - sim.core_x[ev]
    dy = grid.y[det] - sim.core_y[ev]
    dz = grid.z[det] - grid.z.mean()
    along = sim.l[ev] * dx + sim.m[ev] * dy + sim.n[ev] * dz
    return np.sqrt(np.maximum(dx * dx + dy * dy + dz * dz - along * along, 0.0))


# ============================================================ LDF core fit
#: (ldf_age, ldf_moliere_radius_m) of the fits below; the first is the truth
#: of ShowerRealism (s = 1.2, r_M = 120 m).
LDF_MODELS = ((1.2, 120.0), (0.6, 120.0), (0.9, 120.0), (1.5, 120.0), (2.0, 120.0),
              (1.2, 30.0), (1.2, 60.0), (1.2, 240.0), (1.2, 480.0))


@pytest.fixture(scope="module")
def ldf_fits(wide_grid):
    """2000 realistic showers (thin cone, so that only the core matters, 1 ns
    jitter, no offsets) and their LDF-core fits with each of LDF_MODELS."""
    realism = ShowerRealism(front="cone", front_slope_ns_per_m=ALPHA, thickness_ns=0.0)
    sim = simulate(wide_grid, SimulationConfig(n_events=2000, jitter_ns=1.0, offset_spread_ns=0.0,
                                               realism=realism, seed=3))
    fits = {}
    for age, radius in LDF_MODELS:
        sel = EventSelection(front_slope_ns_per_m=ALPHA, core="ldf", ldf_age=age,
                             ldf_moliere_radius_m=radius)
        fits[age, radius] = reconstruct(sim.hits, wide_grid, selection=sel)
    return sim, fits


def test_ldf_with_the_true_age_and_radius_finds_the_cores_closest(ldf_fits, wide_grid):
    """Median distance of the fitted from the true core, for the ~640 cores
    inside the array (where the fit is well constrained). Measured (seed 3):
    4.8 m with the true s = 1.2, r_M = 120 m; 7.8 m with s = 0.6, 7.0 m with
    s = 2.0, 7.7 m with r_M = 30 m: a shape wrong by a factor 2 misplaces the
    core. Bootstrap errors of the ratios of the medians 0.026-0.038: the
    bound 0.85 is ≥ 6σ above the ratios measured (0.61, 0.68, 0.63) and
    ≥ 4σ below 1.
    (r_M ≫ 120 m is not tested here: within the array, ~100 m, it changes
    the shape far less, and the core not at all, measured 4.6 m at 480 m.)"""
    sim, fits = ldf_fits
    inside = inside_array(sim, wide_grid)
    assert inside.sum() > 550

    def median_error(model):
        f = fits[model]
        keep = inside & f.ok
        assert keep.mean() > 0.99 * inside.mean()
        return np.median(np.hypot(f.core_x - sim.core_x, f.core_y - sim.core_y)[keep])

    true = median_error((1.2, 120.0))
    assert true < 6.0  # the NKG fit of tests/test_core_fit.py: 4.7 m there
    for wrong in ((0.6, 120.0), (2.0, 120.0), (1.2, 30.0)):
        assert true < 0.85 * median_error(wrong), wrong


def test_ldf_age_and_radius_scale_the_fitted_size_as_the_nkg_density(ldf_fits, wide_grid):
    """The profiled size N̂ = Σ k_j / Σ_j μ1_j over every used detector (k = 0
    for those not hit; μ1 the mean count of a unit size): at a fixed core and
    direction the charges cancel from the ratio of two models' sizes,

        N̂' / N̂ = Σ_j ρ_{s,r_M}(r_j) / Σ_j ρ_{s',r_M'}(r_j),

    ρ the NKG density (ShowerRealism.lateral_density) flat inside the fit's
    5 m, r_j from the true core and direction. A larger r_M spreads the same
    particles wider, so more of them are needed for the densities seen: N̂
    grows with r_M (∝ r_M^s for r ≪ r_M) and with s. Per event, the measured
    ratio over this prediction, median over the cores inside the array:
    measured 1.002-1.005 for r_M = 60, 240, 480 m, 1.005-1.03 for s = 0.9,
    1.5, 2.0 (the cores of the two fits differ by ~5 m); bound 5 %, against
    predicted ratios from 0.75 to 7.8."""
    sim, fits = ldf_fits
    inside = inside_array(sim, wide_grid)
    r = np.maximum(axis_distance(sim, wide_grid), EventSelection().ldf_min_radius_m)

    def density_sum(age, radius):
        return ShowerRealism(age=age, moliere_radius_m=radius).lateral_density(r, 1.0).sum(axis=1)

    base = fits[1.2, 120.0]
    predicted = {}
    for model in ((0.9, 120.0), (1.5, 120.0), (2.0, 120.0), (1.2, 60.0), (1.2, 240.0),
                  (1.2, 480.0)):
        f = fits[model]
        keep = inside & base.ok & f.ok
        ratio = density_sum(1.2, 120.0) / density_sum(*model)
        measured = f.core_size / base.core_size
        assert np.median(measured[keep] / ratio[keep]) == pytest.approx(1.0, abs=0.05), model
        predicted[model] = np.median(ratio[keep])
    # The direction: the size grows with the radius and with the age.
    assert predicted[1.2, 60.0] < 1.0 < predicted[1.2, 240.0] < predicted[1.2, 480.0]
    assert predicted[0.9, 120.0] < 1.0 < predicted[1.5, 120.0] < predicted[2.0, 120.0]


# ============================================================ front thickness
TAU0_NS = 2.0


@pytest.fixture(scope="module")
def thick_front(wide_grid):
    """2000 realistic showers whose first particle lags the cone by an
    exponential of mean τ(ρ)/k, τ = 2 ns (1 + ρ/30 m)^1; 0.5 ns jitter."""
    realism = ShowerRealism(front="cone", front_slope_ns_per_m=ALPHA, thickness_ns=TAU0_NS,
                            thickness_radius_m=30.0, thickness_index=1.0)
    return simulate(wide_grid, SimulationConfig(n_events=2000, jitter_ns=0.5,
                                                offset_spread_ns=0.0, realism=realism, seed=8))


def _plane_projection_residual(u, event, x, y, used, n_events):
    """u − its least-squares fit by a + b x + c y within each event (over the
    used hits): what a plane fit on a flat array leaves of a change u of the
    times."""
    w = used.astype(float)
    u = np.where(used, u, 0.0)
    columns = (np.ones_like(x), x, y)
    a = np.empty((n_events, 3, 3))
    b = np.empty((n_events, 3))
    for i, ci in enumerate(columns):
        b[:, i] = np.bincount(event, w * ci * u, minlength=n_events)
        for j, cj in enumerate(columns):
            a[:, i, j] = np.bincount(event, w * ci * cj, minlength=n_events)
    coef = np.linalg.solve(a, b[..., None])[..., 0]
    return u - (coef[event, 0] + coef[event, 1] * x + coef[event, 2] * y)


def test_front_thickness_radius_and_index_move_the_residuals_as_the_delay(thick_front,
                                                                          wide_grid):
    """Times corrected by τ0 (1 + ρ/R)^B / k, the true cores given (so only
    the thickness model differs between the fits).

    With the simulated R = 30 m, B = 1 the corrected residuals are flat in ρ:
    mean(ρ > 100 m) − mean(ρ < 40 m) measured −0.06 ± 0.10 ns (hits taken as
    independent), asserted within 4σ of 0. A larger R or a smaller B
    predicts less delay far out: the far hits are under-corrected, their
    residuals rise against the near ones; a smaller R or a larger B the
    opposite. Hit by hit, the change of a residual is −(δ − Pδ), δ = the
    change of the correction, P the plane fit's projection (computed here):
    measured RMS of (measured − predicted) 1-3 % of the RMS of the change
    (the direction, and with it ρ, moves too), bound 10 %."""
    sim = thick_front
    h = sim.hits
    rho = axis_distance(sim, wide_grid, h)
    k = np.maximum(h.charge, 1.0)
    event = np.repeat(np.arange(h.n_events), h.hits_per_event())
    near, far = rho < 40.0, rho > 100.0

    def residuals(radius, index):
        sel = EventSelection(front_slope_ns_per_m=ALPHA, core="given",
                             front_thickness_ns=TAU0_NS, front_thickness_radius_m=radius,
                             front_thickness_index=index)
        f = reconstruct(h, wide_grid, selection=sel, cores=(sim.core_x, sim.core_y),
                        residuals=True)
        assert f.ok.mean() > 0.99
        return f.residuals_ns

    true = residuals(30.0, 1.0)
    used = np.isfinite(true)
    a, b = true[near & used], true[far & used]
    assert min(a.size, b.size) > 5000
    step = b.mean() - a.mean()
    assert abs(step) < 4 * np.hypot(a.std() / np.sqrt(a.size), b.std() / np.sqrt(b.size))

    def tau(radius, index):
        return TAU0_NS * (1.0 + rho / radius) ** index / k

    for radius, index, sign in ((60.0, 1.0, +1), (30.0, 0.5, +1), (15.0, 1.0, -1),
                                (30.0, 1.5, -1)):
        change = residuals(radius, index) - true
        ok = used & np.isfinite(change)
        predicted = -_plane_projection_residual(tau(radius, index) - tau(30.0, 1.0), event,
                                                wide_grid.x[h.detector_index],
                                                wide_grid.y[h.detector_index], ok, h.n_events)
        assert np.sqrt(np.mean((change - predicted)[ok] ** 2)) < \
            0.1 * np.sqrt(np.mean(predicted[ok] ** 2)), (radius, index)
        far_minus_near = change[far & ok].mean() - change[near & ok].mean()
        assert sign * far_minus_near > 0, (radius, index, far_minus_near)


# ============================================================ hit rejection
def test_more_reject_iterations_reject_more_late_hits(paper_geometry):
    """5 % of the hits 20-200 ns late (the true offsets subtracted, 1 ns
    jitter), rejected when their deletion residual r/(1 − h) exceeds 4 × the
    event's robust width (1.4826 MAD √(n/(n − 3)), at least σ_t = 1 ns;
    eascal.kernels.eventfit), decided afresh every round against the latest
    fit.

    A round's cut is never below half the worst deviation of the fitted
    hits, so round 1 rejects exactly what a plain fit's residuals and
    leverages predict with that bound (computed here): the worst late hits
    first, not the good hits the late ones displaced. Measured: 9 449,
    13 948, 14 907 and 14 918 of the 14 918 late hits of the fitted events
    after 1, 2, 3 and 10 rounds, and 1, 4, 6, 9 good hits. Bounds: more
    rounds catch more late hits; from 3 rounds >= 99.5 % of them and <= 200
    good ones (2 Phi(-4) x 2.8e5 = 18 from the jitter alone, plus those still
    displaced)."""
    g = paper_geometry
    sim = simulate(g, SimulationConfig(n_events=3000, jitter_ns=1.0, seed=60))
    h = sim.hits
    rng = np.random.default_rng(61)
    late = rng.random(h.n_hits) < 0.05
    spoiled = Hits(h.event_offsets, h.detector_index,
                   h.time_ns + np.where(late, rng.uniform(20.0, 200.0, h.n_hits), 0.0), h.event_id)
    event = np.repeat(np.arange(h.n_events), h.hits_per_event())

    plain = reconstruct(spoiled, g, sim.true_offsets_ns, residuals=True)
    first_round = np.zeros(h.n_events, dtype=np.int64)
    for e in range(h.n_events):
        a, b = h.event_offsets[e], h.event_offsets[e + 1]
        d = h.detector_index[a:b]
        xi = np.stack([g.x[d] - g.x[d].mean(), g.y[d] - g.y[d].mean()])
        lever = 1.0 / (b - a) + np.einsum("in,ij,jn->n", xi, np.linalg.inv(xi @ xi.T), xi)
        dr = plain.residuals_ns[a:b] / (1.0 - lever)
        width = max(1.4826 * np.median(np.abs(dr - np.median(dr))) * np.sqrt((b - a) / (b - a - 3)),
                    1.0)
        first_round[e] = np.sum(np.abs(dr) > max(4.0 * width, 0.5 * np.abs(dr).max()))

    good, caught = {}, {}
    for rounds in (1, 2, 3, 10):
        f = reconstruct(spoiled, g, sim.true_offsets_ns, residuals=True,
                        selection=EventSelection(reject_sigma=4.0, reject_iterations=rounds))
        fitted = f.ok[event]
        rejected = np.isnan(f.residuals_ns) & fitted
        good[rounds] = (rejected & ~late).sum()
        caught[rounds] = (rejected & late).sum()
        if rounds == 1:
            ok = f.ok & plain.ok
            np.testing.assert_array_equal(f.n_rejected[ok], first_round[ok])
        if rounds >= 3:
            assert (rejected & late).sum() >= 0.995 * (late & fitted).sum()
            assert good[rounds] <= 200
    # Each round more of the late hits: the worst go first.
    assert caught[1] < caught[2] < caught[3] <= caught[10]


# ============================================================ zenith cut
def test_zenith_min_cuts_the_fraction_of_the_zenith_law(paper_geometry):
    """zenith pdf ∝ cos⁶θ sinθ on [0, 90°] (SimulationConfig's default):
    P(θ < θmin) = 1 − cos⁷θmin = 0.353 for 20°. Of 10 000 showers the
    calibration cuts that fraction within 4 binomial σ (±48 events); and
    the cut events are those with a true θ < 20°, up to the events within
    0.5° of the edge (the fitted zenith errs by ≈ 0.13°: σ_t c / (√100 ×
    13 m RMS position))."""
    g = paper_geometry
    n_events = 10_000
    sim = simulate(g, SimulationConfig(n_events=n_events, jitter_ns=1.0, seed=70))
    counts = {}
    for theta_min in (0.0, 20.0):
        r = calibrate(sim.hits, g, CalibrationConfig(
            tolerance_ns=1e-4, selection=EventSelection(zenith_min_deg=theta_min)))
        assert r.converged and r.ok.all()
        counts[theta_min] = r.event_counts
    assert counts[0.0]["fitted"] == n_events and counts[0.0]["skipped_cut_zenith"] == 0
    p = 1.0 - np.cos(np.radians(20.0)) ** 7
    cut = counts[20.0]["skipped_cut_zenith"]
    assert counts[20.0]["fitted"] == n_events - cut
    assert abs(cut - n_events * p) < 4 * np.sqrt(n_events * p * (1 - p))
    theta_deg = np.degrees(sim.theta)
    assert abs(cut - (theta_deg < 20.0).sum()) <= (np.abs(theta_deg - 20.0) < 0.5).sum()


# ============================================================ health checks
def test_rate_and_width_factors_decide_the_health_exclusions(paper_geometry):
    """Detector 9 hit with probability 0.75 where the others have 0.3: 2.5 ×
    the median hit count (to ±0.01: binomial counts of 7500 and 3000).
    Detector 55 with √3 ns of extra Gaussian noise on the 1 ns jitter: a
    residual RMS √(1 + 3) = 2 × the others' (measured 2.05; the fits' leverage
    differs slightly; against its own geometry's σ √(1 − λ) 2.0). Both are
    far beyond the evidence thresholds (σ ≈ √(3000 + 7500) counts; the RMS to
    ~1 %), so the factors alone decide:
    rate_factor 2 and width_factor 1.5 exclude them, 3 and 3 keep them."""
    g = paper_geometry
    prob = np.full(g.n_detectors, 0.3)
    prob[9] = 0.75
    sim = simulate(g, SimulationConfig(n_events=10_000, jitter_ns=1.0, seed=80),
                   hit_probability=prob)
    h = sim.hits
    extra = np.random.default_rng(81).normal(0.0, np.sqrt(3.0), h.n_hits)
    noisy = Hits(h.event_offsets, h.detector_index,
                 h.time_ns + np.where(h.detector_index == 55, extra, 0.0), h.event_id)
    strict = calibrate(noisy, g, CalibrationConfig(tolerance_ns=1e-4, rate_factor=2.0,
                                                   width_factor=1.5))
    assert strict.status[9] == "high_rate" and strict.status[55] == "wide_residuals"
    assert (strict.status == "ok").sum() == 98
    # The high rate against the others' median; the width against what the
    # detector's own geometry predicts, σ √(1 − λ) (the health entry's 'expected').
    reference = {"high_rate": "median", "wide_residuals": "expected"}
    found = {e["reason"]: e["value"] / e[reference[e["reason"]]] for e in strict.health}
    assert found["high_rate"] == pytest.approx(0.75 / 0.3, abs=0.06)  # 4σ
    assert found["wide_residuals"] == pytest.approx(2.0, rel=0.1)
    lenient = calibrate(noisy, g, CalibrationConfig(tolerance_ns=1e-4, rate_factor=3.0,
                                                    width_factor=3.0))
    assert (lenient.status == "ok").all() and lenient.health == []


# ============================================================ event hit cut
def test_min_event_hits_cuts_the_events_the_hit_probability_predicts(paper_geometry):
    """Each of the 100 detectors hit with probability 0.3: the hits of an
    event are Binomial(100, 0.3), P(n < 30) = 0.462. min_event_hits = 30 cuts
    (status cut_hits: the selection's cut; too_few_hits is for events a
    plane cannot fit at all, < 3 hits) exactly the events with fewer than
    30 hits, and their number is 5000 × 0.462 within 4 binomial σ (±141)."""
    g = paper_geometry
    n_events = 5000
    sim = simulate(g, SimulationConfig(n_events=n_events, jitter_ns=1.0, hit_probability=0.3,
                                       seed=71))
    fits = reconstruct(sim.hits, g, sim.true_offsets_ns, selection=EventSelection(min_event_hits=30))
    counts = fits.status_counts()
    few = sim.hits.hits_per_event() < 30
    np.testing.assert_array_equal(fits.status == STATUS_NAMES.index("cut_hits"), few)
    assert counts["too_few_hits"] == 0 and counts["ok"] == n_events - few.sum()
    p = stats.binom.cdf(29, 100, 0.3)
    assert abs(counts["cut_hits"] - n_events * p) < 4 * np.sqrt(n_events * p * (1 - p))
    assert reconstruct(sim.hits, g, sim.true_offsets_ns).status_counts()["ok"] == n_events


# ============================================================ jumps
def test_jump_sigma_reports_a_jump_only_below_its_significance(paper_geometry):
    """Two runs of 10 000 showers; in the second, detectors 3 and 17 are 4 ns
    later. The jumps are tested beyond the plane fitted to the changes (the
    windows' CP errors; its constant is the gauge), so each has moved by
    4 ns; its expected significance is that over the residual part of the
    calibrations' σ of the difference, ≈ 290 (σ_res ≈ 0.014 ns where the
    total σ, nearly all CP, is 0.24 ns); the plane's own error adds ~3/100
    of σ_res² and the measured value scatters by ±1: within 5 % of it. A
    threshold at half of it reports both (and no other detector: a false
    alarm at ≳ 140σ is impossible), one at 1.5 times none."""
    g = paper_geometry
    first = simulate(g, SimulationConfig(n_events=10_000, jitter_ns=1.0, seed=90,
                                         event_rate_hz=20.0))
    offsets = first.true_offsets_ns.copy()
    offsets[[3, 17]] += 4.0
    start = DEFAULT_START_NS + HOUR
    second = simulate(g, SimulationConfig(n_events=10_000, jitter_ns=1.0, seed=91,
                                          event_rate_hz=20.0, start_time_ns=start),
                      offsets_ns=offsets)
    a, b = first.hits, second.hits
    assert a.timestamp_ns[-1] < start
    hits = Hits(np.concatenate((a.event_offsets, b.event_offsets[1:] + a.n_hits)),
                np.concatenate((a.detector_index, b.detector_index)),
                np.concatenate((a.time_ns, b.time_ns)),
                np.concatenate((a.event_id, b.event_id + a.n_events)), None,
                np.concatenate((a.timestamp_ns, b.timestamp_ns)))
    config = CalibrationConfig(tolerance_ns=1e-4)

    def windows(jump_sigma):
        return calibrate_windows(hits, g, config, WindowConfig(split_at_ns=(start,),
                                                               jump_sigma=jump_sigma))

    w = windows(5.0)
    assert w.n_events.tolist() == [10_000, 10_000]
    sigma_res = np.hypot(*(r.sigma_residual_ns for r in w.results))[[3, 17]]
    expected = 4.0 / sigma_res
    assert expected.min() > 100.0
    low = windows(0.5 * expected.min())
    assert sorted(j["detector_id"] for j in low.jumps) == [3, 17]
    for j, e in zip(sorted(low.jumps, key=lambda j: j["detector_id"]), expected):
        assert j["at_split"] and j["delta_ns"] == pytest.approx(4.0, abs=5 * j["sigma_ns"])
        assert j["significance"] == pytest.approx(e, rel=0.05)
    assert windows(1.5 * expected.max()).jumps == []


# ============================================================ χ² cut
def test_time_resolution_scales_the_chi2_cut(paper_geometry):
    """All 100 detectors hit, 1 ns jitter, the true offsets subtracted: the
    χ² of an event is σ_jitter² χ²₉₇ / σ_t² with σ_t = time_resolution_ns,
    so max_chi2_ndf = 1 keeps the fraction P(χ²₉₇ < 97 σ_t²): 0.085 for
    σ_t = 0.9 ns, 0.52 for 1 ns, 0.92 for 1.1 ns. A larger σ_t keeps more;
    each count within 4 binomial σ of 5000 × that fraction."""
    g = paper_geometry
    n_events = 5000
    sim = simulate(g, SimulationConfig(n_events=n_events, jitter_ns=1.0, seed=72))
    kept = []
    for sigma_t in (0.9, 1.0, 1.1):
        fits = reconstruct(sim.hits, g, sim.true_offsets_ns, selection=EventSelection(
            max_chi2_ndf=1.0, time_resolution_ns=sigma_t))
        counts = fits.status_counts()
        assert counts["ok"] + counts["cut_chi2"] == n_events
        p = stats.chi2.cdf(97 * sigma_t ** 2, 97)
        assert abs(counts["ok"] - n_events * p) < 4 * np.sqrt(n_events * p * (1 - p)), sigma_t
        kept.append(counts["ok"])
    assert kept[0] < kept[1] < kept[2]
