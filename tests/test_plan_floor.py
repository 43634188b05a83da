"""``eascal plan`` against simulation: the floor it predicts from a quick
simulation holds on seeded realistic showers with noise (issue 14, item 2).

A KM2A-like array cut to 60 detectors (15 m triangular grid), realistic
showers (NKG hits by core distance, cores 100 m beyond the array, 5-hit
trigger) with a plane, thin front, 2 kHz noise per detector in the 1 µs
readout, 1 ns jitter, calibrated with ``--noise-window 300``. The plan
(from a quick simulation of 20,000 showers, seed 1000) is compared with 8
seeded simulate + calibrate runs of 20,000 showers each, in the mean
gauge, against their true offsets.

Statistics. Per run, RMS² = (CP part) + (non-planar part), the
decomposition of the floor (docs/conventions.md §4): the CP part is a plane
from the 2 CP coordinates, ≈ cp²·χ²₂/2; the non-planar part has the D − 3
remaining degrees of freedom, ≈ res²·χ²_ν/ν with ν = D − 3. Over K runs
the mean of RMS² then has the variance (cp⁴ + 2 res⁴/ν)/K, and the mean of
the non-planar part 2 res⁴/(ν K). Both are checked to 3.5 σ (a false
failure 1 in 2,000). The non-planar check is the sharp one: the closed form
with the sample's mean hit probability predicts a residual term 8 times too
small (it knows neither the noise nor the hit pattern of showers), ≫ 3.5 σ
off, which the test asserts too, so that it can fail.

Measured (this setup): floor 0.367 ns (cp 0.342, residual 0.134 ns),
mean non-planar RMS² 0.0168 against 0.0178 ns² (−0.9 σ), mean RMS² 0.223
against 0.135 ns² (+2.1 σ: runs 1, 7 and 8 drew sample-mean skies 2–2.6 σ
off, which the CP part is: their planes follow the true ⟨l⟩, ⟨m⟩).
"""

import json

import numpy as np
import pytest

from eascal import io
from eascal.arrays import km2a_like
from eascal.calib.config import CalibrationConfig
from eascal.calib.driver import calibrate
from eascal.calib.truth import offset_differences
from eascal.cli import main
from eascal.physics.floor import expected_floor
from eascal.reco.selection import EventSelection
from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate

N_EVENTS, SEEDS, SIGMAS = 20_000, range(1, 9), 3.5
REALISM = ShowerRealism(front="plane", thickness_ns=0.0, noise_rate_hz=2000.0)
WINDOW_NS = 300.0


def _non_planar(diff, x, y):
    """What is left of ``diff`` after its least-squares plane over (x, y)."""
    design = np.column_stack((np.ones(x.size), x, y))
    return diff - design @ np.linalg.lstsq(design, diff, rcond=None)[0]


@pytest.fixture(scope="module")
def runs():
    """(mean RMS², mean non-planar RMS², detectors) over the seeded runs."""
    geometry = km2a_like(n_target=60, spacing=15.0)
    selection = EventSelection(noise_window_ns=WINDOW_NS)
    total, rest = [], []
    for seed in SEEDS:
        sim = simulate(geometry, SimulationConfig(n_events=N_EVENTS, jitter_ns=1.0,
                                                  realism=REALISM, seed=seed))
        result = calibrate(sim.hits, geometry, CalibrationConfig(selection=selection))
        assert result.converged and result.ok.all()
        diff, rms = offset_differences(sim.true_offsets_ns, result.offsets_ns, result.ok)
        total.append(rms ** 2)
        rest.append(np.mean(_non_planar(diff, geometry.x, geometry.y) ** 2))
    return float(np.mean(total)), float(np.mean(rest)), geometry


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    """The JSON of ``eascal plan`` for the runs' setup, at their N."""
    d = tmp_path_factory.mktemp("plan")
    io.write_geometry(km2a_like(n_target=60, spacing=15.0), d / "g.csv")
    assert main(["plan", "--geometry", str(d / "g.csv"), "--target", "0.1", "--realistic",
                 "--front", "plane", "--front-thickness", "0", "--noise-rate", "2000",
                 "--noise-window", str(WINDOW_NS), "--seed", "1000",
                 "--json", str(d / "plan.json")]) == 0
    return json.loads((d / "plan.json").read_text())


def _floor_terms_at(plan, n):
    """(floor, cp, residual) of the plan scaled to n showers (all ∝ 1/√N)."""
    p = plan["prediction"]
    scale = np.sqrt(p["n_events"] / n)
    return p["floor_ns"] * scale, p["cp_ns"] * scale, p["residual_ns"] * scale


def test_plan_says_it_used_the_quick_simulation(plan):
    path = plan["path"]
    assert path["kind"] == "quick simulation"
    assert (path["quick_events"], path["seed"]) == (20_000, 1000)
    measured = path["measured"]
    assert 0.9 < measured["fitted_fraction"] <= 1.0
    # the noise the window keeps widens the times far beyond the 1 ns jitter
    assert measured["time_rms_ns"] > 3.0


def test_predicted_floor_holds_against_simulation(runs, plan):
    mean_total, mean_rest, geometry = runs
    floor, cp, res = _floor_terms_at(plan, N_EVENTS)
    k, nu = len(SEEDS), geometry.n_detectors - 3
    sd_total = np.sqrt((cp ** 4 + 2 * res ** 4 / nu) / k)
    sd_rest = res ** 2 * np.sqrt(2.0 / (nu * k))
    assert abs(mean_rest - res ** 2) < SIGMAS * sd_rest, (mean_rest, res ** 2, sd_rest)
    assert abs(mean_total - floor ** 2) < SIGMAS * sd_total, (mean_total, floor ** 2, sd_total)
    # The closed form, given the sample's mean hit probability, misses the
    # noise and the hit pattern: the same check refutes it.
    p = np.asarray(plan["prediction"]["detectors"]["expected_hits"]) / plan["prediction"]["n_events"]
    closed = expected_floor(geometry, N_EVENTS, jitter_ns=1.0, hit_probability=float(p.mean()))
    assert abs(mean_rest - closed.residual_ns ** 2) > SIGMAS * sd_rest


def test_plan_predicts_the_floor_of_the_sincos_premodulation_step(tmp_path):
    """``plan --premodulation-shape sincos`` plans by a quick simulation the
    floor of the step calibrate then makes: the fixed point of the sincos
    condition (eascal.calib.premodulation) costs ~1.8× the flat one's on this
    sky (a 6 × 6 grid of 75 m at Yangbajing), which the closed form cannot say.

    Statistics: the CP term is a variance estimated from 10⁵ showers whose
    sincos influence has heavy tails (1/sinθ): over the plan's seeds 1–6 it
    scattered by 4 % (95.0–105.8 ns/√N, mean 97.8); calibrate's own floor of
    an independent sample scatters alike, so their ratio is checked to
    3.5 × √2 × 4 % = 20 %. Measured: plan 95.0, calibrate 96.4 ns/√N
    (seed 7); the flat shape's plan 53.0 ns/√N, a ratio of 1.84 (sd ~0.1),
    checked above 1.4."""
    n = 100_000
    common = ["plan", "--grid", "6x6:75", "--target", "0.5", "--premodulation", "auto",
              "--site", "yangbajing", "--seed", "1", "--quick-events", str(n), "--quiet"]
    assert main([*common, "--premodulation-shape", "sincos", "--json",
                 str(tmp_path / "sincos.json")]) == 0
    assert main([*common, "--json", str(tmp_path / "flat.json")]) == 0
    sincos = json.loads((tmp_path / "sincos.json").read_text())
    flat = json.loads((tmp_path / "flat.json").read_text())
    assert sincos["path"]["kind"] == "quick simulation"
    assert sincos["path"]["premodulation_shape"] == "sincos"
    ratio = sincos["floor_per_sqrt_event_ns"] / flat["floor_per_sqrt_event_ns"]
    assert ratio > 1.4, ratio
    run = tmp_path / "run"
    assert main(["simulate", "--grid", "6x6:75", "--site", "yangbajing", "--events", str(n),
                 "--seed", "7", "--output", str(run), "--quiet"]) == 0
    assert main(["calibrate", str(run / "hits.parquet"), "--geometry", str(run / "geometry.csv"),
                 "--premodulation", "auto", "--premodulation-shape", "sincos", "--output",
                 str(tmp_path / "o.csv"), "--summary", str(tmp_path / "s.json"),
                 "--quiet"]) in (0, 3)
    floor = json.loads((tmp_path / "s.json").read_text())["statistical_floor_ns"]["total"]
    assert abs(floor * np.sqrt(n) / sincos["floor_per_sqrt_event_ns"] - 1) < 0.20
