"""The statistical-floor planner (eascal.physics.floor) against closed forms, against
``calibrate`` on simulations of the planned size, and the errors that
``calibrate`` reports against repeated simulations (pulls).

Pull tests, and how wide their bands are
----------------------------------------
R seeded simulations of the paper's array (20 000 showers each, the same
offsets every time) are calibrated, and each error is divided by the σ that
``calibrate`` reports for it. If the σ are right the pulls have mean 0 and
width 1. The standard error of a width estimated from ν independent
Gaussian pulls is 1/√(2ν); the bands are 4 of those.

- (a) CP pulls (a_found − a_true)/σ_a and the same for b, R runs each. a and
  b are independent (cov(l, m) = 0 for an isotropic sky on a symmetric
  grid), so the 2R pulls are pooled: ν = 2R.
- (b) Per-detector pulls (found_j − true_j)/σ_j, both offset sets with zero
  mean, pooled over the D = 100 detectors and the R runs. The detectors of
  one run are *not* independent: the CP term, which dominates, is one plane
  −(ε_a x̃ + ε_b ỹ)/c per run, i.e. two Gaussian numbers shared by all
  detectors. For Gaussian pulls with correlation matrix ρ within a run, the
  per-run mean of pull² has variance 2 tr(ρ²)/D², so the pooled width has
  standard error 1/√(2νR) with ν = D²/tr(ρ²) independent samples per run:
  ν = 2 for a pure CP plane on this grid, a little more with the residual
  term (computed below from the planner's covariance: 2.0 to 2.3). Hence ν ≈ 2R,
  not DR: at R = 40 the band is ±0.32, not ±0.04.
- (c) The part of each run's error that is not a plane (the error minus its
  least-squares fit a + b x + c y over the detectors) is what the residual
  step determines; its pulls against the residual term σ_res,j have
  ν ≈ D − 3 per run: the band is ±4/√(2 · 97 R) = ±0.045. They must have
  width 1 with every unit hit and with partial hits (P = 0.3 and 0.1), where
  the residual term accounts for the coupling of the detectors through the
  event fits (docs/method.md §6, known limit (a)); there the width must also
  be that of the direct solver's exact covariance on the same runs.
"""

import argparse
import json
import math

import numpy as np
import pytest

from eascal import C_M_PER_NS, ArrayGeometry, InputError
from eascal.physics import floor
from eascal.calib import calibrate, CalibrationConfig
from eascal.cli import plan
from eascal.cli.plan import plan_table
from eascal.textformat import count
from eascal.physics.floor import events_needed, expected_floor
from eascal.sim.simulation import SimulationConfig, simulate
from eascal.physics.zenith import ZenithLaw

PREMODULATION = ((1, 0.05, 0.3), (2, 0.02, 1.2))  # Sec. 3.2
R = 40                 # repetitions of each pull configuration
PULL_EVENTS = 20_000   # showers per repetition
OFFSETS = np.random.default_rng(20070528).normal(0.0, 3.0, 100)  # same in every run


# ----------------------------------------------------------- closed forms
def test_paper_scenario_numbers(paper_geometry):
    """docs/method.md §6 (docs/conventions.md §4): 10 × 10 units on 40 × 40 m², cos⁶θ,
    10⁶ showers, 1 ns jitter, every unit hit → 0.0181 ns, and 0.0284 ns with
    the pre-modulation step. ``eascal demo`` (seed 1) measures 0.0181 and
    0.0285 (the sample k and std(q) of one run)."""
    n = 1_000_000
    none = expected_floor(paper_geometry, n)
    auto = expected_floor(paper_geometry, n, premodulation="auto")
    assert round(none.total_ns, 4) == 0.0181
    assert round(auto.total_ns, 4) == 0.0284
    # The measured values of the demo, to their sample fluctuation (< 1 %).
    assert none.total_ns == pytest.approx(0.0181, rel=0.01)
    assert auto.total_ns == pytest.approx(0.0285, rel=0.01)
    # CP term: std(l) = 1/3, RMS radius √264 m; the jitter's fit noise of l,
    # (0.3 m)²/13200 m², adds 3e-5 relative.
    cp = (1 / 3) / math.sqrt(n) * math.sqrt(264.0) / C_M_PER_NS
    assert none.cp_ns == pytest.approx(cp, rel=1e-4)
    assert none.cp_ns > cp
    law = ZenithLaw()
    ratio = math.sqrt((law.mean_sin2 - law.mean_sin ** 2) / law.mean_sin2) / law.premodulation_k
    assert ratio == pytest.approx(1.572, abs=1e-3)
    assert auto.cp_ns == pytest.approx(cp * ratio, rel=1e-3)
    # Residual term, every unit hit: RMS over detectors σ_t √(1 − 3/100)/√N exactly.
    assert none.residual_ns == pytest.approx(math.sqrt(1 - 0.03) / 1e3, rel=1e-12)
    assert auto.residual_ns == none.residual_ns
    assert none.total_ns == pytest.approx(math.hypot(none.cp_ns, none.residual_ns), rel=1e-12)
    assert auto.k == pytest.approx(0.262, abs=1e-3) and none.k is None
    assert none.fitted_fraction == 1.0 and none.hits_per_event == pytest.approx(100.0)


def test_per_detector_terms_with_every_unit_hit(paper_geometry):
    g, n, jitter = paper_geometry, 50_000, 2.0
    f = expected_floor(g, n, jitter_ns=jitter)
    x, y = g.x - g.x.mean(), g.y - g.y.mean()
    # Residual term: σ_t²(1 − h_jj)/N with the exact hat matrix of (1, x, y).
    h = 1 / g.n_detectors + x ** 2 / np.sum(x ** 2) + y ** 2 / np.sum(y ** 2)
    assert np.allclose(f.sigma_residual_ns, jitter * np.sqrt((1 - h) / n), rtol=1e-12)
    # CP term: isotropic, so ∝ the distance from the centroid.
    r = np.hypot(x, y)
    assert np.allclose(f.sigma_cp_ns / r, f.sigma_cp_ns[0] / r[0], rtol=1e-12)
    assert np.allclose(f.sigma_ns, np.hypot(f.sigma_cp_ns, f.sigma_residual_ns))
    assert f.total_ns == pytest.approx(np.sqrt(np.mean(f.sigma_ns ** 2)))
    assert np.all(f.expected_hits == n)


def test_floor_scales_as_one_over_root_n_and_events_needed_round_trip(paper_geometry):
    g = paper_geometry
    for options in ({}, {"premodulation": "auto"}, {"hit_probability": 0.3, "jitter_ns": 5.0},
                    {"zenith_law": ZenithLaw(2.0, math.radians(60))}):
        f1 = expected_floor(g, 1, **options).total_ns
        assert expected_floor(g, 40_000, **options).total_ns == pytest.approx(f1 / 200, rel=1e-12)
        for target in (0.5, 0.1, 0.0181, 0.003):
            n = events_needed(g, target, **options)
            assert n == max(1, math.ceil((f1 / target) ** 2 * (1 - 1e-12)))
            assert expected_floor(g, n, **options).total_ns <= target
            if n > 1:
                assert expected_floor(g, n - 1, **options).total_ns > target
            # Round trip: the floor at n, as a target, needs n events again.
            assert events_needed(g, expected_floor(g, n, **options).total_ns, **options) == n
    assert events_needed(g, 1e3) == 1


def test_hit_statistics_against_enumeration():
    """P(≥ 3 hits) and P(j hit, ≥ 3 hits) by enumerating all 2⁶ hit patterns."""
    p = np.array([0.9, 0.05, 0.3, 1.0, 0.5, 0.0])
    fitted, hit_fit = floor._hit_statistics(p)
    want_fitted, want_hit = 0.0, np.zeros(p.size)
    for pattern in range(2 ** p.size):
        hit = np.array([(pattern >> j) & 1 for j in range(p.size)], dtype=bool)
        prob = np.prod(np.where(hit, p, 1 - p))
        if hit.sum() >= 3:
            want_fitted += prob
            want_hit += prob * hit
    assert fitted == pytest.approx(want_fitted, abs=1e-15)
    assert np.allclose(hit_fit, want_hit, atol=1e-15)


def test_residual_term_is_the_projected_diagonal(paper_geometry):
    """floor.residual_term_variance against Q⊥ diag(c) Q⊥ built densely, in
    both gauges, and exact with every unit hit: s²(1 − H_jj)/n."""
    g = paper_geometry
    rng = np.random.default_rng(3)
    s2, n = rng.uniform(0.5, 2.0, 100), rng.uniform(500, 5000, 100)
    n2, lam, p = n * rng.uniform(1.0, 1.5, 100), rng.uniform(0.02, 0.3, 100), n / 6000
    c = s2 * n2 / (n * n * (1 - (1 - p) * lam))
    q_perp = np.eye(100) - _plane_projector(g)
    cov = q_perp @ np.diag(c) @ q_perp
    got = floor.residual_term_variance(s2, n, n2, lam, p, g.x, g.y)
    np.testing.assert_allclose(got, np.diag(cov), rtol=1e-12)
    ref = floor.residual_term_variance(s2, n, n2, lam, p, g.x, g.y, ref=42)
    np.testing.assert_allclose(ref, np.diag(cov) - 2 * cov[:, 42] + cov[42, 42], rtol=1e-9,
                               atol=1e-15)
    assert ref[42] == 0.0
    every = floor.residual_term_variance(np.ones(100), np.full(100, 1e4), np.full(100, 1e4),
                                         np.diag(_plane_projector(g)), np.ones(100), g.x, g.y)
    np.testing.assert_allclose(every, np.diag(q_perp) / 1e4, rtol=1e-12)


def test_partial_and_per_detector_hit_probability(paper_geometry):
    g = paper_geometry
    p = np.full(g.n_detectors, 0.3)
    p[:10] = 0.0            # the first row is never hit: not calibrated
    f = expected_floor(g, 100_000, hit_probability=p)
    assert np.all(np.isnan(f.sigma_ns[:10])) and np.all(np.isfinite(f.sigma_ns[10:]))
    assert not f.calibrated[:10].any() and f.calibrated[10:].all()
    # Positions from the centroid of the calibrated 90: the CP term is smallest there.
    xc, yc = g.x[10:].mean(), g.y[10:].mean()
    j = 10 + int(np.argmin(np.hypot(g.x[10:] - xc, g.y[10:] - yc)))
    assert int(np.nanargmin(f.sigma_cp_ns)) == j
    assert f.hits_per_event == pytest.approx(27.0, rel=1e-6)
    # Residual term ≈ σ_t √((1 − 3/D)/(N P (1 − (1 − P) 3/n̄))) for a uniform
    # probability (the mean leverage 3/n̄ of a hit in its fit, 3/D with all D hit).
    u = expected_floor(g, 100_000, hit_probability=0.3)
    assert u.residual_ns == pytest.approx(
        math.sqrt((1 - 3 / 100) / (0.3 * 100_000 * (1 - 0.7 * 3 / 30))), rel=0.01)
    # Few hits per event: only events with ≥ 3 hits are fitted.
    sparse = expected_floor(g, 100_000, hit_probability=0.03)
    assert sparse.fitted_fraction == pytest.approx(0.58, abs=0.01)  # ≈ Poisson(3): 0.577
    assert sparse.total_ns > u.total_ns


@pytest.mark.parametrize("kwargs, message", [
    ({"jitter_ns": -1.0}, "jitter"),
    ({"jitter_ns": float("nan")}, "jitter"),
    ({"hit_probability": 1.5}, "hit probability"),
    ({"hit_probability": [0.5] * 7}, "one per detector"),
    ({"hit_probability": np.r_[np.ones(2), np.zeros(98)]}, "at least 3"),
    ({"premodulation": "sometimes"}, "premodulation"),
    ({"premodulation": (0.01, 0.0)}, "premodulation"),
    ({"zenith_law": "cos6"}, "ZenithLaw"),
])
def test_bad_options_are_input_errors(paper_geometry, kwargs, message):
    with pytest.raises(InputError, match=message):
        expected_floor(paper_geometry, 1000, **kwargs)


def test_bad_counts_targets_and_geometries(paper_geometry):
    for n in (0, 1.5, float("inf"), "many"):
        with pytest.raises(InputError, match="events"):
            expected_floor(paper_geometry, n)
    for t in (0.0, -1.0, float("nan"), "small"):
        with pytest.raises(InputError, match="target"):
            events_needed(paper_geometry, t)
    with pytest.raises(InputError, match="1e18"):
        events_needed(paper_geometry, 1e-12)
    line = ArrayGeometry(np.arange(5), np.arange(5.0) * 4, np.zeros(5))
    with pytest.raises(InputError, match="line"):
        expected_floor(line, 1000)


def test_plan_table(paper_geometry):
    text = plan_table(paper_geometry, 0.02, premodulation="auto")
    n = events_needed(paper_geometry, 0.02, premodulation="auto")
    assert count(n) in text
    assert "CP term" in text and "residual term" in text and "k" in text
    for other in (0.01, 0.04, 0.1):
        m = events_needed(paper_geometry, other, premodulation="auto")
        assert count(m) in text
    sparse = plan_table(paper_geometry, 0.5, hit_probability=0.03)
    assert "fewer than 100 hits" in sparse and "≥ 3 hits" in sparse
    assert "fitted events" in plan_table(paper_geometry, 5.0)          # N = 14


# ------------------------------------------------------------------ CLI
def _parse(argv):
    return plan.add_parser(argparse.ArgumentParser(prog="eascal").add_subparsers()).parse_args(argv)


def test_cli_run_prints_and_writes_json(tmp_path, capsys, paper_geometry):
    out = tmp_path / "plan.json"
    plan.run(_parse(["--grid", "10x10:40", "--target", "0.05", "--hit-probability", "0.5",
                      "--premodulation", "auto", "--json", str(out)]))
    n = events_needed(paper_geometry, 0.05, hit_probability=0.5, premodulation="auto")
    assert count(n) in capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["events_needed"] == n
    assert data["prediction"]["floor_ns"] <= 0.05
    assert data["prediction"]["inputs"]["premodulation"] == "auto"
    assert len(data["prediction"]["detectors"]["sigma_ns"]) == 100
    assert data["path"] == {"kind": "closed form"}

    geo = tmp_path / "g.csv"
    geo.write_text("detector_id,x,y\n1,0,0\n2,30,0\n3,0,30\n4,30,30\n")
    plan.run(_parse(["--geometry", str(geo), "--target", "0.2", "--zenith-index", "4",
                      "--theta-max", "60", "--jitter", "2"]))
    want = events_needed(ArrayGeometry([1, 2, 3, 4], [0, 30, 0, 30], [0, 0, 30, 30]), 0.2,
                         zenith_law=ZenithLaw(4.0, math.radians(60)), jitter_ns=2.0)
    assert count(want) in capsys.readouterr().out


@pytest.mark.parametrize("argv", [
    ["--grid", "10x10:40", "--target", "0"],
    ["--grid", "10x10:40", "--target", "nan"],
    ["--grid", "10x10:40", "--target", "0.1", "--theta-max", "95"],
    ["--grid", "10x10:40", "--target", "0.1", "--zenith-index", "-1"],
    ["--grid", "10x10:40", "--target", "0.1", "--jitter", "-0.5"],
    ["--grid", "10x10:40", "--target", "0.1", "--hit-probability", "0"],
    ["--grid", "10x10:40", "--target", "0.1", "--premodulation", "L,M"],
    ["--grid", "ten:40", "--target", "0.1"],
    ["--geometry", "/nonexistent/g.csv", "--target", "0.1"],
])
def test_cli_bad_options_are_input_errors(tmp_path, argv, capsys):
    from eascal.cli import main

    out = tmp_path / "plan.json"
    assert main(["plan", *argv, "--json", str(out)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.iterdir())


def test_quick_simulation_agrees_with_the_closed_form_on_plane_fronts(capsys):
    """Where the closed form holds (plane fronts, P = 0.5 on 5 × 5 units), the
    terms measured on 10,000 simulated showers give its floor: the CP term
    rests on the sample variance of l (relative error ~0.4/√N = 0.4 %), the
    residual term on ~10⁵ hits; 3 % is ≫ 4σ of both, and well below the
    factor the realistic showers of tests/test_plan_floor.py make."""
    from eascal.sim.simulation import SimulationConfig
    from eascal.studies.plan_simulation import measure_floor_terms

    g = ArrayGeometry.square_grid(5, side=40.0)
    terms, seconds = measure_floor_terms(
        g, SimulationConfig(jitter_ns=1.0, hit_probability=0.5, seed=3), n_showers=10_000)
    quick = expected_floor(g, 50_000, measured=terms)
    closed = expected_floor(g, 50_000, hit_probability=0.5)
    assert abs(quick.total_ns / closed.total_ns - 1) < 0.03, (quick.total_ns, closed.total_ns)
    assert abs(quick.residual_ns / closed.residual_ns - 1) < 0.05
    assert abs(quick.hits_per_event / closed.hits_per_event - 1) < 0.02
    assert seconds > 0
    # and the CLI says which path it took
    plan.run(_parse(["--grid", "5x5:40", "--target", "0.1", "--hit-probability", "0.5",
                     "--quick-events", "2000"]))
    assert "predicted from a quick simulation of 2,000 showers, seed 1 (" in capsys.readouterr().out


def test_cli_registered_command(tmp_path, capsys):
    from eascal import cli

    try:
        cli.build_parser().parse_args(["plan", "--grid", "10x10:40", "--target", "0.1"])
    except InputError:
        pytest.skip("'eascal plan' is not registered in cli.py yet")
    assert cli.main(["plan", "--grid", "10x10:40", "--target", "0.1"]) == 0
    assert "showers" in capsys.readouterr().out
    assert cli.main(["plan", "--grid", "10x10:40", "--target", "-1"]) == 2
    assert cli.main(["plan", "--grid", "10x10:40", "--target", "x"]) == 2
    assert cli.main(["plan", "--target", "0.1"]) == 2


# ------------------------------------------- against calibrate, planned N
@pytest.mark.slow
@pytest.mark.parametrize("hit_probability, premodulation, target_ns, tolerance", [
    # Without pre-modulation the reported floor rests on the sample std of l
    # (relative spread 0.4/√N = 0.2 % here) and the hit counts: 2 % is ≫ 4σ.
    (1.0, "none", 0.10, 0.02),
    (0.3, "none", 0.10, 0.02),
    # With it, also on the sample k = 1 − ½⟨sinθ⟩⟨1/sinθ⟩, where ⟨1/sinθ⟩ has
    # an infinite variance (spread ~2-3 % at 3.6e4 showers, from the pull
    # runs below): 8 %.
    (1.0, "auto", 0.15, 0.08),
    (0.3, "auto", 0.15, 0.08),
])
def test_planned_floor_matches_calibrate(paper_geometry, hit_probability, premodulation,
                                         target_ns, tolerance):
    g = paper_geometry
    options = dict(jitter_ns=1.0, hit_probability=hit_probability, premodulation=premodulation)
    n = events_needed(g, target_ns, **options)
    assert 25_000 < n < 50_000
    sim = simulate(g, SimulationConfig(
        n_events=n, jitter_ns=1.0, hit_probability=hit_probability,
        harmonics=PREMODULATION if premodulation == "auto" else (),
        seed=int(4000 + 100 * hit_probability) + (premodulation == "auto")), offsets_ns=OFFSETS)
    r = calibrate(sim.hits, g, CalibrationConfig(tolerance_ns=1e-4, premodulation=premodulation))
    assert r.converged and r.ok.all()
    plan = expected_floor(g, n, **options)
    terms = r.floor_terms_ns()
    assert terms["total"] == pytest.approx(plan.total_ns, rel=tolerance)
    assert terms["cp"] == pytest.approx(plan.cp_ns, rel=tolerance)
    # The residual term: what calibrate reports, std(r_j)/√n_j (1/√(2n_j) each).
    assert terms["residual"] == pytest.approx(plan.residual_ns, rel=0.02)
    assert np.allclose(r.sigma_residual_ns, plan.sigma_residual_ns, rtol=0.1)
    assert np.allclose(r.n_hits, plan.expected_hits, rtol=0.05)


# ---------------------------------------------------------------- pulls
PULL_CONFIGS = {"P=1, none": (1.0, "none"), "P=1, auto": (1.0, "auto"),
                "P=0.3, none": (0.3, "none"), "P=0.1, none": (0.1, "none")}


def _plane_projector(g):
    """Projector onto {1, x, y} over the detectors (the hat matrix with every unit hit)."""
    a = np.column_stack((np.ones(g.n_detectors), g.x, g.y))
    return a @ np.linalg.pinv(a)


def simulate_pulls(geometry, hit_probability, premodulation, repetitions=R, seed0=0):
    """Calibrate ``repetitions`` seeded simulations; return the pulls and the floors."""
    harmonics = PREMODULATION if premodulation == "auto" else ()
    proj = _plane_projector(geometry)
    out = {"cp": [], "detector": [], "non_plane": [], "floor": [], "non_plane_direct": []}
    for rep in range(repetitions):
        seed = seed0 + 10_000 + 1000 * int(10 * hit_probability) + 100 * (premodulation == "auto") + rep
        sim = simulate(geometry, SimulationConfig(
            n_events=PULL_EVENTS, jitter_ns=1.0, hit_probability=hit_probability,
            harmonics=harmonics, seed=seed), offsets_ns=OFFSETS)
        r = calibrate(sim.hits, geometry, CalibrationConfig(tolerance_ns=1e-4,
                                                            premodulation=premodulation))
        assert r.converged and r.ok.all()
        # (a) The true CP of the uncalibrated data, as eascal.studies.demo.compare: ⟨l' − l⟩.
        sel = r.ok_before
        cp = r.characteristic_plane
        a_true = np.mean(r.l_before[sel] - sim.l[sel])
        b_true = np.mean(r.m_before[sel] - sim.m[sel])
        out["cp"].append(((cp["a"] - a_true) / cp["sigma_a"], (cp["b"] - b_true) / cp["sigma_b"]))
        # (b) Offsets, both with zero mean (found ones already are: mean gauge).
        d = r.offsets_ns - sim.true_offsets_ns
        d -= d.mean()
        out["detector"].append(d / r.sigma_ns)
        # (c) The part that is not a plane, against the residual term.
        out["non_plane"].append((d - proj @ d) / r.sigma_residual_ns)
        out["floor"].append(r.floor_ns)
        if hit_probability < 1.0:
            # The direct solver's covariance, A⁺ B A⁺ (eascal.calib.solver), of the
            # same run: the same offsets (to the tolerance), exact errors.
            rd = calibrate(sim.hits, geometry, CalibrationConfig(
                tolerance_ns=1e-4, premodulation=premodulation, solver="direct"))
            dd = rd.offsets_ns - sim.true_offsets_ns
            dd -= dd.mean()
            out["non_plane_direct"].append((dd - proj @ dd) / rd.sigma_residual_ns)
    return {k: np.array(v) for k, v in out.items()}


def independent_per_run(geometry, prediction):
    """ν = D²/tr(ρ²) for the errors of one run: ρ from the planner's CP
    covariance (a plane shared by all detectors) plus its residual term
    (taken as independent between detectors)."""
    x = geometry.x - geometry.x.mean()
    y = geometry.y - geometry.y.mean()
    d = np.column_stack((x, y))
    cov = d @ prediction.cp_covariance @ d.T / C_M_PER_NS ** 2
    cov += np.diag(prediction.sigma_residual_ns ** 2)
    rho = cov / np.outer(prediction.sigma_ns, prediction.sigma_ns)
    return geometry.n_detectors ** 2 / np.sum(rho * rho)


def non_plane_independent_per_run(geometry):
    """ν for the non-plane part: ρ = (I − H) normalised, H the plane projector."""
    q = np.eye(geometry.n_detectors) - _plane_projector(geometry)
    rho = q / np.sqrt(np.outer(np.diag(q), np.diag(q)))
    return geometry.n_detectors ** 2 / np.sum(rho * rho)


@pytest.fixture(scope="module", params=list(PULL_CONFIGS))
def pull_runs(request, paper_geometry):
    p, mode = PULL_CONFIGS[request.param]
    runs = simulate_pulls(paper_geometry, p, mode)
    plan = expected_floor(paper_geometry, PULL_EVENTS, hit_probability=p, premodulation=mode)
    return request.param, p, mode, runs, plan


def width(pulls):
    """RMS about the known centre 0 (the width a correct σ gives 1)."""
    return float(np.sqrt(np.mean(np.asarray(pulls) ** 2)))


@pytest.mark.slow
def test_cp_pulls(pull_runs):
    name, _, _, runs, _ = pull_runs
    pulls = runs["cp"].ravel()                       # a and b pooled: ν = 2R
    n = pulls.size
    assert abs(pulls.mean()) < 4 / math.sqrt(n), (name, pulls.mean())
    assert abs(pulls.std(ddof=1) - 1) < 4 / math.sqrt(2 * n), (name, pulls.std(ddof=1))


@pytest.mark.slow
def test_detector_pulls(pull_runs, paper_geometry):
    name, _, _, runs, plan = pull_runs
    nu = independent_per_run(paper_geometry, plan)
    # CP-dominated: ~2 per run; the residual term adds 0.34 at P = 0.1.
    assert 2.0 <= nu < 2.4
    w = width(runs["detector"])
    assert abs(w - 1) < 4 / math.sqrt(2 * nu * R), (name, w, 1 / math.sqrt(2 * nu * R))


@pytest.mark.slow
def test_reported_floor_matches_plan(pull_runs):
    """The floor calibrate reports, averaged over the runs, is the planned one."""
    name, _, mode, runs, plan = pull_runs
    floors = runs["floor"]
    spread = floors.std(ddof=1) / plan.total_ns
    # Sample std(l): 0.4/√N = 0.3 %; with 'auto' the sample k adds a few %.
    assert spread < (0.01 if mode == "none" else 0.06), (name, spread)
    assert floors.mean() == pytest.approx(plan.total_ns, abs=4 * floors.std(ddof=1) / math.sqrt(R)
                                          + 0.002 * plan.total_ns)


@pytest.mark.slow
def test_non_plane_pulls_against_the_residual_term(pull_runs, paper_geometry):
    """The residual term against the non-planar part of the errors (docs/method.md §6)."""
    name, p, _, runs, _ = pull_runs
    nu = non_plane_independent_per_run(paper_geometry)
    # A width from ν R Gaussian pulls (ν ≈ 97 per run) has the standard error
    # 1/√(2νR) = 0.011; the band is 4 of them, ±0.045.
    band = 4 / math.sqrt(2 * nu * R)
    w = width(runs["non_plane"])
    assert abs(w - 1) < band, (name, w, band)
    if p < 1.0:
        # The direct solver's exact covariance A⁺ B A⁺ of the same runs: the
        # same errors, so the two widths differ by the residual term's
        # first-order model alone (+0.7 % at P = 0.1, 10 hits per event).
        w_direct = width(runs["non_plane_direct"])
        assert abs(w_direct - 1) < band, (name, w_direct, band)
        assert w / w_direct == pytest.approx(1.0, abs=0.015), (name, w, w_direct)
