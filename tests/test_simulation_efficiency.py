"""Tests of the tabulated detection efficiency in the simulator
(``SimulationConfig(efficiency=...)``): the detected directions against the
quadrature predictions of eascal.physics.geomagnetic, the East-West model, thread
independence, and the unchanged output without an efficiency."""

import json
import math

import numpy as np
import pytest

from eascal import InputError
from eascal.physics import geomagnetic as gm
from eascal.physics.harmonics import azimuthal_harmonics
from eascal.sim.simulation import (
    ShowerRealism,
    SimulationConfig,
    harmonic_density,
    simulate,
    simulate_directions,
)
from eascal.physics.zenith import ZenithLaw

LAW = ZenithLaw()  # cos⁶θ sinθ on [0, π/2], the simulator's default
DATE = "2026-01-01"
N = 200_000  # σ(A_n) = σ(B_n) ≈ √(2/N) = 3.2e-3


@pytest.fixture(scope="module")
def ybj_model():
    return gm.GeomagneticEfficiency.at_site(gm.YANGBAJING, DATE)


@pytest.fixture(scope="module")
def ybj_directions(ybj_model):
    return simulate_directions(N, efficiency=ybj_model, seed=20260101)


def pull(value, expected, sigma):
    return (value - expected) / sigma


def _angles(l, m):
    return np.arcsin(np.clip(np.hypot(l, m), 0, 1)), np.arctan2(m, l)


# ------------------------------------------------------------ the physics
def test_geomagnetic_harmonics_match_the_prediction(ybj_model, ybj_directions):
    l, m, _ = ybj_directions
    _, phi = _angles(l, m)
    pred = gm.predicted_harmonics(ybj_model, LAW, (1, 2))
    est1, est2 = azimuthal_harmonics(phi, (1, 2))
    assert 0.02 < pred.amplitudes[0] < 0.04  # a real signal, ~10 σ
    for est, a, b in ((est1, pred.A[0], pred.B[0]), (est2, pred.A[1], pred.B[1])):
        assert abs(pull(est.A, a, est.sigma_A)) < 4.0
        assert abs(pull(est.B, b, est.sigma_B)) < 4.0
    assert abs(pull(est1.amplitude, pred.amplitudes[0], est1.sigma_amplitude)) < 4.0
    dphi = math.remainder(est1.phase - pred.phases[0], 2 * math.pi)
    assert abs(dphi / est1.sigma_phase) < 4.0
    # g2 ≈ 1σ: its amplitude is biased up by ≲ σ (Rice), still within 4σ.
    assert abs(pull(est2.amplitude, pred.amplitudes[1], est2.sigma_amplitude)) < 4.0


def test_geomagnetic_mean_cosines_match_the_prediction(ybj_model, ybj_directions):
    l, m, _ = ybj_directions
    pred_l, pred_m = gm.predicted_mean_cosines(ybj_model, LAW)
    assert pred_m < -3 * m.std() / math.sqrt(N)  # leans South, measurably
    assert abs(pull(l.mean(), pred_l, l.std(ddof=1) / math.sqrt(N))) < 4.0
    assert abs(pull(m.mean(), pred_m, m.std(ddof=1) / math.sqrt(N))) < 4.0


def test_rejection_redraws_the_zenith_too():
    # A strongly θ-dependent model: the detected zenith law is p(θ) ε̄(θ),
    # which a φ-only redraw would miss. ⟨cosθ⟩ against the quadrature.
    model = gm.GeomagneticEfficiency(0.0, 0.0, -1.0, eta=0.9, power=2.0)  # vertical B
    _, _, n = simulate_directions(N, efficiency=model, seed=5)
    th = np.linspace(0, math.pi / 2, 20001)
    w = LAW.pdf(th) * model.efficiency(th, 0.0)
    expected = np.trapezoid(w * np.cos(th), th) / np.trapezoid(w, th)
    assert abs(pull(n.mean(), expected, n.std(ddof=1) / math.sqrt(N))) < 4.0


def test_east_west_leaves_the_mean_cosines_at_zero():
    model = gm.EastWestModulation(0.05, 0.4)
    l, m, _ = simulate_directions(N, efficiency=model, seed=11)
    for x in (l, m):
        assert abs(x.mean()) < 4.0 * x.std(ddof=1) / math.sqrt(N)
    est = azimuthal_harmonics(_angles(l, m)[1], (2,))[0]
    assert abs(pull(est.amplitude, 0.05, est.sigma_amplitude)) < 4.0


class _Harmonics:
    """The harmonics pre-modulation as an efficiency model (for the product)."""

    def __init__(self, harmonics):
        self.harmonics = harmonics
        self.bound = 1 + sum(g for _, g, _ in harmonics)

    def efficiency(self, theta, phi):
        return np.broadcast_to(harmonic_density(np.asarray(phi, float), self.harmonics)
                               / self.bound, np.broadcast_shapes(np.shape(theta),
                                                                 np.shape(phi)))


def test_harmonics_and_efficiency_multiply(ybj_model):
    harm = ((1, 0.05, 0.7),)
    l, m, _ = simulate_directions(N, harmonics=harm, efficiency=(ybj_model,), seed=3)
    pred = gm.predicted_harmonics((_Harmonics(harm), ybj_model), LAW, (1, 2))
    est1, est2 = azimuthal_harmonics(_angles(l, m)[1], (1, 2))
    for est, a, b in ((est1, pred.A[0], pred.B[0]), (est2, pred.A[1], pred.B[1])):
        assert abs(pull(est.A, a, est.sigma_A)) < 4.0
        assert abs(pull(est.B, b, est.sigma_B)) < 4.0


def test_array_and_realistic_paths_use_the_efficiency(paper_geometry, ybj_model):
    # The same direction stream feeds simulate(): its true directions are
    # those of simulate_directions, event for event, without realism.
    cfg = SimulationConfig(n_events=5000, efficiency=ybj_model, seed=4)
    sim = simulate(paper_geometry, cfg)
    l, m, n = simulate_directions(5000, efficiency=ybj_model, seed=4)
    np.testing.assert_array_equal(sim.l, l)
    np.testing.assert_array_equal(sim.n, n)
    # With realism, the trigger comes after the efficiency: a strong model
    # still shows up in the kept directions (South-leaning ⟨m⟩ ≪ 0).
    strong = gm.GeomagneticEfficiency(ybj_model.b_east, ybj_model.b_north, ybj_model.b_up,
                                      eta=0.9)
    real = simulate(paper_geometry, SimulationConfig(
        n_events=4000, efficiency=strong, realism=ShowerRealism(), seed=6))
    pred_l, pred_m = gm.predicted_mean_cosines(strong, LAW)
    assert pred_m < -0.02
    assert real.m.mean() < pred_m / 2


# ---------------------------------------------------- reproducibility
def test_thread_independence(paper_geometry, ybj_model, one_thread):
    cfg = SimulationConfig(n_events=20_000, jitter_ns=1.0, hit_probability=0.5,
                           harmonics=((1, 0.05, 0.3),),
                           efficiency=(ybj_model, gm.EastWestModulation(0.02)), seed=9)
    rcfg = SimulationConfig(n_events=1000, efficiency=ybj_model, realism=ShowerRealism(),
                            seed=10)
    many, rmany = simulate(paper_geometry, cfg), simulate(paper_geometry, rcfg)
    with one_thread:
        single, rsingle = simulate(paper_geometry, cfg), simulate(paper_geometry, rcfg)
    for a, b in ((many, single), (rmany, rsingle)):
        for x, y in ((a.hits.time_ns, b.hits.time_ns), (a.hits.event_offsets, b.hits.event_offsets),
                     (a.l, b.l), (a.m, b.m), (a.t0_ns, b.t0_ns)):
            np.testing.assert_array_equal(x, y)


def test_no_efficiency_output_is_unchanged(paper_geometry):
    # Fingerprints computed with eascal BEFORE the efficiency was added to the
    # kernels (same configurations, paper_geometry = square_grid(10, side=40)):
    # float(sim.hits.time_ns.sum()), float(sim.l.sum()), float(sim.m.sum()) and
    # the number of hits, printed with repr(). Any change of a draw moves them.
    plain = simulate(paper_geometry, SimulationConfig(
        n_events=20_000, jitter_ns=1.0, hit_probability=0.7, harmonics=((1, 0.05, 0.3),),
        seed=7, theta_max_deg=60.0))
    assert plain.hits.time_ns.size == 1399907
    assert float(plain.hits.time_ns.sum()) == pytest.approx(70222546.12951632, rel=1e-13)
    assert float(plain.l.sum()) == pytest.approx(222.76408452298287, rel=1e-12)
    assert float(plain.m.sum()) == pytest.approx(-115.67306488779299, rel=1e-12)
    real = simulate(paper_geometry, SimulationConfig(
        n_events=3_000, jitter_ns=1.0, harmonics=((2, 0.03, 0.1),), seed=11,
        realism=ShowerRealism(noise_rate_hz=1000.0)))
    assert real.hits.time_ns.size == 67904
    # The noise pulses' window is centred on the trigger time since issue 11
    # (kernels/simulate.py; was the plane-front time at the array centre):
    # the same draws, the noise times shifted; fingerprint recomputed then.
    assert float(real.hits.time_ns.sum()) == pytest.approx(3719880.7097636415, rel=1e-13)
    assert float(real.l.sum()) == pytest.approx(12.328784993739426, rel=1e-12)
    assert float(real.m.sum()) == pytest.approx(8.521305038990757, rel=1e-12)
    l, m, _ = simulate_directions(10_000, seed=3, harmonics=((1, 0.1, 0.0),))
    assert float(l.sum()) == pytest.approx(248.74923619565485, rel=1e-12)
    assert float(m.sum()) == pytest.approx(16.062171287602446, rel=1e-12)


# ------------------------------------------------------------ the config
def test_config_dictionary_describes_the_model(ybj_model):
    assert "efficiency" not in SimulationConfig().to_dict()
    d = SimulationConfig(efficiency=ybj_model).to_dict()
    assert d["efficiency"] == ybj_model.to_dict()
    d = SimulationConfig(efficiency=[ybj_model, gm.EastWestModulation()]).to_dict()
    assert [e["model"] for e in d["efficiency"]] == ["geomagnetic_efficiency", "east_west"]
    json.dumps(d)
    json.dumps(SimulationConfig(efficiency=_Harmonics(((1, 0.1, 0.0),))).to_dict())


@pytest.mark.parametrize("bad", [object(), (), ("not a model",)])
def test_bad_efficiency(bad):
    with pytest.raises(InputError, match="efficiency"):
        SimulationConfig(efficiency=bad)
