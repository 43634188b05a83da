"""Tests of eascal.physics.geomagnetic: the IGRF field in the array frame, the
geomagnetic efficiency and East-West models, their predicted harmonics and
mean direction cosines against sampled sets, the efficiency table, and the
bias of the Sec. 3.2 pre-modulation step when g1 depends on θ."""

import datetime as dt
import math
import subprocess
import sys

import numpy as np
import pytest

from eascal.physics import geomagnetic as gm
from eascal.calib.premodulation import first_harmonic_mismatch, mean_cosines_covariance, premodulation_update
from eascal.errors import InputError
from eascal.frame import wrap_phase
from eascal.physics.harmonics import azimuthal_harmonics
from eascal.sim.simulation import simulate_directions
from eascal.physics.zenith import ZenithLaw

LAW = ZenithLaw()  # the paper's cos⁶θ sinθ law on [0, π/2]
DATE = "2026-01-01"


@pytest.fixture(scope="module")
def ybj_field():
    return gm.YANGBAJING.field_enu(DATE)


@pytest.fixture(scope="module")
def ybj_model(ybj_field):
    return gm.GeomagneticEfficiency(*ybj_field)


@pytest.fixture(scope="module")
def ybj_sample(ybj_model):
    # 2e6 detected showers: σ(A_n) = σ(B_n) ≈ √(2/N) = 1.0e-3.
    return gm.sample_detected_directions(2_000_000, ybj_model, LAW, rng=20260101)


def pull(value, expected, sigma):
    return (value - expected) / sigma


# ------------------------------------------------------------------ the field
# References. WMM2025 (NOAA/BGS World Magnetic Model, an independent model and
# code) evaluated with NOAA NCEI's `wmm-calculator` 1.4.4, wmm_calc().setup_time
# (2026, 1, 1), setup_env(lat, lon, alt_km) at the sites of eascal.physics.geomagnetic;
# pygeomag 1.1.0 with WMM_2025.COF gives the same to 1e-6 nT. X north, Y east,
# Z down (nT), D and I in degrees. IGRF-14 and WMM2025 are separate fits to the
# same satellite and observatory data; at their common epoch they differ by a
# few tens of nT at most, hence 40 nT on a component and 0.1° on an angle
# (0.1° of the 34 µT horizontal field is 59 nT).
WMM2025 = {
    "Yangbajing": dict(X=34058.66, Y=21.96, Z=37516.46, F=50670.28, D=0.0369, I=47.7658),
    "Haizishan": dict(X=34687.04, Y=-927.07, Z=36635.08, F=50459.68, D=-1.5310, I=46.5543),
}


@pytest.mark.parametrize("site", [gm.YANGBAJING, gm.HAIZISHAN], ids=lambda s: s.name)
def test_igrf_at_the_sites_matches_wmm2025(site):
    ref = WMM2025[site.name]
    b_east, b_north, b_up = site.field_enu(DATE)
    assert b_north == pytest.approx(ref["X"], abs=40.0)
    assert b_east == pytest.approx(ref["Y"], abs=40.0)
    assert -b_up == pytest.approx(ref["Z"], abs=40.0)  # WMM's Z is down, ours is Up
    assert gm.total_intensity(b_east, b_north, b_up) == pytest.approx(ref["F"], abs=40.0)
    assert gm.declination_deg(b_east, b_north, b_up) == pytest.approx(ref["D"], abs=0.1)
    assert gm.inclination_deg(b_east, b_north, b_up) == pytest.approx(ref["I"], abs=0.1)


def test_igrf_yangbajing_is_not_the_rough_guesses():
    # The issue guessed F ~ 48 µT, I ~ +43°, D ~ −0.5° for Yangbajing. IGRF-14
    # and WMM2025 (above) agree on 50.7 µT, +47.8°, +0.05°: the guesses are off
    # by 5 %, 5° and 0.5°, far beyond either model's error.
    b = gm.YANGBAJING.field_enu(DATE)
    assert abs(gm.total_intensity(*b) - 48_000.0) > 2000.0
    assert abs(gm.inclination_deg(*b) - 43.0) > 4.0
    assert gm.declination_deg(*b) > 0.0


def test_igrf_matches_lanzhou_observatory_means():
    # Measured data: Lanzhou observatory (IAGA LZH, CEA/IPGP; geodetic 36.087 N,
    # 103.845 E, 1560 m), BCMT quasi-definitive monthly mean of 2019-01
    # (file lzh2019qmon.mon, centred 2019-01-16 12:00): H = 30469.82 nT,
    # D = −153.40′, Z = 44342.06 nT (down), F = 53801.71 nT. The IGRF leaves out
    # the crustal field, a few hundred nT at an observatory, and the mean
    # keeps tens of nT of external field: 300 nT on intensities, 0.15° on D.
    b_east, b_north, b_up = gm.field_enu(36.087, 103.845, 1560.0, dt.datetime(2019, 1, 16, 12))
    assert math.hypot(b_east, b_north) == pytest.approx(30469.82, abs=300.0)
    assert -b_up == pytest.approx(44342.06, abs=300.0)
    assert gm.total_intensity(b_east, b_north, b_up) == pytest.approx(53801.71, abs=300.0)
    assert gm.declination_deg(b_east, b_north) == pytest.approx(-153.40 / 60.0, abs=0.15)


def test_field_points_down_in_the_north_and_up_in_the_south():
    # Frame of docs/conventions.md §1: z is Up, so a field dipping into the ground has
    # B_up < 0 and inclination > 0 (northern hemisphere), and the reverse in
    # the south; the horizontal field points North at both (D small).
    north = gm.field_enu(30.10, 90.52, 0.0, DATE)
    south = gm.field_enu(-30.10, 90.52, 0.0, DATE)
    assert north[2] < 0.0 and gm.inclination_deg(*north) > 40.0
    assert south[2] > 0.0 and gm.inclination_deg(*south) < -40.0
    assert north[1] > 0.0 and south[1] > 0.0
    # The frame azimuth of the horizontal field is π/2 − D (magnetic North).
    d = math.radians(gm.declination_deg(*north))
    assert gm.field_azimuth(north[0], north[1]) == pytest.approx(math.pi / 2 - d, abs=1e-12)


# ppigrf's helper calls np.divide(where=...) without out=, which NumPy ≥ 2.3
# warns about (its masked entries are unused); eascal's helpers do not use it.
@pytest.mark.filterwarnings("ignore:'where' used without 'out':UserWarning")
def test_field_enu_agrees_with_ppigrf_own_elements(ybj_field):
    import ppigrf

    inc, dec = ppigrf.get_inclination_declination(*(np.array([v]) for v in ybj_field))
    assert gm.inclination_deg(*ybj_field) == pytest.approx(float(inc[0]), abs=1e-10)
    assert gm.declination_deg(*ybj_field) == pytest.approx(float(dec[0]), abs=1e-10)


def test_altitude_is_in_metres():
    # Going up 4.3 km weakens the field by (n + 2) F_n h / r for each degree n:
    # 3 F h / r = 102 nT for the dipole, a little more with the rest. Passing
    # the metres to ppigrf as km would put the site 4300 km up (F ≈ 8 µT).
    low = gm.total_intensity(*gm.field_enu(30.10, 90.52, 0.0, DATE))
    high = gm.total_intensity(*gm.field_enu(30.10, 90.52, 4300.0, DATE))
    assert 80.0 < low - high < 160.0


def test_field_enu_broadcasts_and_accepts_every_date_form():
    ref = gm.field_enu(30.10, 90.52, 4300.0, dt.datetime(2026, 1, 1))
    for date in (dt.date(2026, 1, 1), "2026-01-01", "2026-01-01T08:00:00+08:00",
                 np.datetime64("2026-01-01T00:00"),
                 dt.datetime(2026, 1, 1, 8, tzinfo=dt.timezone(dt.timedelta(hours=8)))):
        assert gm.field_enu(30.10, 90.52, 4300.0, date) == pytest.approx(ref, abs=1e-9)
    be, bn, bu = gm.field_enu([30.10, -30.10], 90.52, 4300.0, DATE)
    assert be.shape == (2,) and bn[0] == pytest.approx(ref[1], abs=1e-9)


@pytest.mark.parametrize("bad", [
    dict(latitude_deg=91.0), dict(latitude_deg=float("nan")), dict(altitude_m=-2e4),
    dict(date="2031-01-01"), dict(date="1899-12-31"), dict(date="not a date"), dict(date=2026.0),
])
def test_field_enu_rejects_bad_input(bad):
    args = dict(latitude_deg=30.1, longitude_deg=90.52, altitude_m=4300.0, date=DATE)
    args.update(bad)
    with pytest.raises(InputError):
        gm.field_enu(**args)


def test_missing_ppigrf_names_the_install_command(monkeypatch):
    # A None entry in sys.modules makes `import ppigrf` raise ImportError.
    monkeypatch.setitem(sys.modules, "ppigrf", None)
    with pytest.raises(InputError) as err:
        gm.field_enu(30.10, 90.52, 4300.0, DATE)
    assert "pip install 'eascal[geomagnetic]'" in str(err.value)
    assert "\n" not in str(err.value)
    with pytest.raises(InputError, match=r"eascal\[geomagnetic\]"):
        gm.GeomagneticEfficiency.at_site(gm.YANGBAJING, DATE)


def test_importing_the_module_does_not_import_ppigrf():
    code = "import sys, eascal.physics.geomagnetic; print('ppigrf' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ------------------------------------------------------- the efficiency model
def test_efficiency_is_one_minus_eta_sin_chi_to_the_p():
    # Independent: the cross product B × û written with numpy.
    b = np.array([30.0, 34050.0, -37512.0])
    model = gm.GeomagneticEfficiency(*b, eta=0.3, power=1.5)
    rng = np.random.default_rng(1)
    theta, phi = rng.uniform(0, np.pi / 2, 1000), rng.uniform(0, 2 * np.pi, 1000)
    u = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)
    sin_chi = np.linalg.norm(np.cross(b, u), axis=1) / np.linalg.norm(b)
    np.testing.assert_allclose(model.efficiency(theta, phi), 1 - 0.3 * sin_chi**1.5, atol=1e-12)
    # Along the field (θ = 90° − I, from magnetic South) nothing is lost.
    inc, phi_b = model.inclination, model.azimuth
    assert model.efficiency(np.pi / 2 - inc, phi_b + np.pi) == pytest.approx(1.0, abs=1e-12)


def test_closed_form_harmonics_at_fixed_zenith_match_quadrature(ybj_model):
    # harmonics_at_zenith is the p = 2 expansion of the class docstring; a
    # 0.02°-wide zenith bin of the numerical prediction is fixed θ to ~1e-7.
    for deg in (10.0, 22.2, 45.0, 70.0):
        th = math.radians(deg)
        closed = ybj_model.harmonics_at_zenith(th)
        num = gm.predicted_harmonics(ybj_model, LAW, (1, 2, 3),
                                     theta_range=(th - 1.7e-4, th + 1.7e-4))
        assert num.amplitudes[0] == pytest.approx(closed["g1"], rel=1e-5)
        assert num.amplitudes[1] == pytest.approx(closed["g2"], rel=1e-5)
        assert num.amplitudes[2] < 1e-12  # p = 2 has no third harmonic
        assert wrap_phase(num.phases[0] - closed["phi1"]) == pytest.approx(0.0, abs=1e-9)
        assert wrap_phase(num.phases[1] - closed["phi2"]) == pytest.approx(0.0, abs=1e-9)


def test_first_harmonic_points_to_magnetic_south_in_the_north(ybj_model):
    # Derived in the class docstring: peak at φ_B + π when the field dips
    # down (I > 0), i.e. φ1 = −(φ_B + π) in Eq. 8; Eq. 9 then gives ⟨m⟩ < 0.
    h = gm.predicted_harmonics(ybj_model, LAW)
    peak = -h.phases[0]
    assert wrap_phase(peak - (ybj_model.azimuth + np.pi)) == pytest.approx(0.0, abs=1e-9)
    assert math.degrees(ybj_model.azimuth) == pytest.approx(90.0, abs=0.5)  # D ≈ 0
    assert gm.predicted_mean_cosines(ybj_model, LAW)[1] < 0.0
    # Southern hemisphere: the field points up, the peak moves to magnetic North.
    flipped = gm.GeomagneticEfficiency(ybj_model.b_east, ybj_model.b_north, -ybj_model.b_up)
    peak_s = -gm.predicted_harmonics(flipped, LAW).phases[0]
    assert wrap_phase(peak_s - flipped.azimuth) == pytest.approx(0.0, abs=1e-9)


def test_integrated_harmonics_match_cos6_closed_form(ybj_model):
    # For p = 2 and cos⁶θ: g1 = η|sin2I|⟨sinθcosθ⟩/⟨ε̄⟩, g2 = ½η cos²I⟨sin²θ⟩/⟨ε̄⟩
    # with ⟨sinθcosθ⟩ = 7·½B(3/2, 4) = 16/45, ⟨sin²θ⟩ = 2/9, ⟨cos²θ⟩ = 7/9.
    eta, inc = ybj_model.eta, ybj_model.inclination
    mean_eps = 1 - eta + eta * (math.sin(inc) ** 2 * 7 / 9 + 0.5 * math.cos(inc) ** 2 * 2 / 9)
    h = gm.predicted_harmonics(ybj_model, LAW)
    assert h.amplitudes[0] == pytest.approx(eta * abs(math.sin(2 * inc)) * 16 / 45 / mean_eps, rel=1e-9)
    assert h.amplitudes[1] == pytest.approx(0.5 * eta * math.cos(inc) ** 2 * (2 / 9) / mean_eps, rel=1e-9)
    assert h.detected_fraction == pytest.approx(mean_eps, rel=1e-9)
    # The default η gives the "few percent" of Sec. 3.3.
    assert 0.02 < h.amplitudes[0] < 0.04


def test_predicted_harmonics_match_a_sampled_set(ybj_model, ybj_sample):
    # Pulls of the unbinned A_n, B_n (not g_n, which is biased near 0) against
    # the quadrature; σ from the sample (docs/conventions.md §2).
    pred = gm.predicted_harmonics(ybj_model, LAW, (1, 2, 3))
    for est, a, b in zip(azimuthal_harmonics(ybj_sample.phi, (1, 2, 3)), pred.A, pred.B):
        assert abs(pull(est.A, a, est.sigma_A)) < 4.0
        assert abs(pull(est.B, b, est.sigma_B)) < 4.0
    # Acceptance: binomial.
    acc = ybj_sample.theta.size / ybj_sample.n_drawn
    sigma = math.sqrt(pred.detected_fraction * (1 - pred.detected_fraction) / ybj_sample.n_drawn)
    assert abs(pull(acc, pred.detected_fraction, sigma)) < 4.0


def test_predicted_harmonics_of_a_strong_odd_power_model_match_sampling():
    # p = 1 has every harmonic and no closed form; a large η makes them big.
    model = gm.GeomagneticEfficiency(0.0, 30000.0, -40000.0, eta=0.5, power=1.0)
    law = ZenithLaw(p=4.0, theta_max=math.radians(60.0))
    sample = gm.sample_detected_directions(500_000, model, law, rng=7)
    pred = gm.predicted_harmonics(model, law, (1, 2, 3, 4))
    assert pred.amplitudes[2] > 0.005  # a third harmonic that sampling resolves
    for est, a, b in zip(azimuthal_harmonics(sample.phi, (1, 2, 3, 4)), pred.A, pred.B):
        assert abs(pull(est.A, a, est.sigma_A)) < 4.0
        assert abs(pull(est.B, b, est.sigma_B)) < 4.0


def test_first_harmonic_depends_on_zenith(ybj_model, ybj_sample):
    # The zenith-resolved check: per bin, sampled A1, B1 against the prediction,
    # and g1 ∝ sinθcosθ grows several-fold from near-vertical to 35-50°.
    edges = np.radians([0.0, 10.0, 20.0, 30.0, 45.0, 90.0])
    pred = gm.predicted_harmonics_by_zenith(ybj_model, LAW, edges, (1, 2))
    bins = np.digitize(ybj_sample.theta, edges) - 1
    for i, p in enumerate(pred):
        est1, est2 = azimuthal_harmonics(ybj_sample.phi[bins == i], (1, 2))
        assert abs(pull(est1.A, p.A[0], est1.sigma_A)) < 4.0
        assert abs(pull(est1.B, p.B[0], est1.sigma_B)) < 4.0
        assert abs(pull(est2.B, p.B[1], est2.sigma_B)) < 4.0
    g1 = [p.amplitudes[0] for p in pred]
    assert g1[3] > 4.0 * g1[0]
    assert sum(p.detected_fraction for p in pred) == pytest.approx(
        gm.predicted_harmonics(ybj_model, LAW).detected_fraction, rel=1e-9)


def test_predicted_mean_cosines_match_a_sampled_set(ybj_model, ybj_sample):
    mean_l, mean_m = gm.predicted_mean_cosines(ybj_model, LAW)
    n = ybj_sample.theta.size
    l, m = ybj_sample.l, ybj_sample.m
    assert abs(pull(l.mean(), mean_l, l.std() / math.sqrt(n))) < 4.0
    assert abs(pull(m.mean(), mean_m, m.std() / math.sqrt(n))) < 4.0
    # ⟨m⟩ ≈ −7e-3 is 20 σ away from 0 with this sample: the test has teeth.
    assert abs(mean_m) > 20 * m.std() / math.sqrt(n)


# ------------------------------------------------------------- East-West
def test_east_west_second_harmonic_leaves_mean_cosines_unchanged_analytically():
    # A pure cos(2φ + φ_EW) term integrates to 0 against cosφ and sinφ, at
    # every θ: ⟨l⟩ = ⟨m⟩ = 0 up to the rounding of the quadrature.
    model = gm.EastWestModulation(amplitude=0.05, phase=0.7)
    mean_l, mean_m = gm.predicted_mean_cosines(model, LAW)
    assert abs(mean_l) < 1e-14 and abs(mean_m) < 1e-14
    h = gm.predicted_harmonics(model, LAW, (1, 2, 3))
    assert h.amplitudes[0] < 1e-14 and h.amplitudes[2] < 1e-14
    assert h.amplitudes[1] == pytest.approx(0.05, rel=1e-12)
    assert h.phases[1] == pytest.approx(0.7, abs=1e-12)
    assert gm.east_west_harmonics(0.05, 0.7) == ((2, 0.05, 0.7),) == model.harmonics
    bias = gm.predicted_premodulation_bias(model, LAW)
    assert abs(bias.bias_l) < 1e-14 and abs(bias.bias_m) < 1e-14


def test_east_west_second_harmonic_leaves_mean_cosines_unchanged_sampled():
    # Sampled two ways: by accept-reject here and by the simulator's own
    # harmonic rejection (SimulationConfig.harmonics); both ⟨l⟩, ⟨m⟩ within
    # 4σ of 0, σ = std/√N. A first harmonic of the same size would move ⟨m⟩ by
    # ½·0.05·⟨sinθ⟩ = 0.011, ~30 σ (σ = √(⟨sin²θ⟩/2N) = 3.3e-4).
    model = gm.EastWestModulation(amplitude=0.05, phase=0.7)
    n = 1_000_000
    sample = gm.sample_detected_directions(n, model, LAW, rng=11)
    l_sim, m_sim, _ = simulate_directions(n, harmonics=gm.east_west_harmonics(0.05, 0.7), seed=12)
    for l, m, phi in ((sample.l, sample.m, sample.phi), (l_sim, m_sim, np.arctan2(m_sim, l_sim))):
        assert abs(l.mean()) < 4.0 * l.std() / math.sqrt(n)
        assert abs(m.mean()) < 4.0 * m.std() / math.sqrt(n)
        est = azimuthal_harmonics(phi, (2,))[0]
        assert abs(pull(est.amplitude, 0.05, est.sigma_amplitude)) < 4.0


# --------------------------------------------------------------- the table
def kernel_lookup(table, theta_max, theta, phi):
    """The bilinear lookup of efficiency_table's docstring, written as a
    kernel would, on the uniform grids of efficiency_grid."""
    n_t, n_p = table.shape
    x = theta / (theta_max / (n_t - 1))
    i = np.minimum(x.astype(int), n_t - 2)
    t = x - i
    y = phi / (2 * np.pi / (n_p - 1))
    j = np.minimum(y.astype(int), n_p - 2)
    s = y - j
    return ((1 - t) * (1 - s) * table[i, j] + t * (1 - s) * table[i + 1, j]
            + (1 - t) * s * table[i, j + 1] + t * s * table[i + 1, j + 1])


def test_efficiency_table_layout_and_lookup(ybj_model):
    theta_grid, phi_grid = gm.efficiency_grid()
    assert theta_grid.size == 91 and phi_grid.size == 361 and phi_grid[-1] == 2 * np.pi
    table = gm.efficiency_table(ybj_model, theta_grid, phi_grid)
    assert table.shape == (91, 361) and table.dtype == np.float64 and table.flags.c_contiguous
    i, j = 37, 123
    assert table[i, j] == ybj_model.efficiency(theta_grid[i], phi_grid[j])
    np.testing.assert_array_equal(table[:, -1], table[:, 0])  # φ = 2π repeats φ = 0
    assert table.min() >= 1 - ybj_model.eta and table.max() <= 1.0
    rng = np.random.default_rng(3)
    theta, phi = rng.uniform(0, np.pi / 2, 100_000), rng.uniform(0, 2 * np.pi, 100_000)
    ref = gm.interpolate_efficiency(table, theta_grid, phi_grid, theta, phi)
    np.testing.assert_allclose(kernel_lookup(table, np.pi / 2, theta, phi), ref, atol=1e-14)
    # Bilinear error on 1° steps: ≤ (Δ²/8)·|∂²ε| ≈ (0.0175²/8)·4η ≈ 1.2e-5.
    assert np.max(np.abs(ref - ybj_model.efficiency(theta, phi))) < 3e-5


def test_efficiency_table_of_several_models_is_their_product(ybj_model):
    ew = gm.EastWestModulation(0.02, 0.3)
    theta_grid, phi_grid = gm.efficiency_grid(19, 73)
    both = gm.efficiency_table((ybj_model, ew), theta_grid, phi_grid)
    np.testing.assert_allclose(
        both, gm.efficiency_table(ybj_model, theta_grid, phi_grid)
        * gm.efficiency_table(ew, theta_grid, phi_grid), rtol=1e-15)


# ------------------------------------------------ bias of the Sec. 3.2 step
def test_premodulation_bias_for_small_eta_is_the_cos6_closed_form(ybj_field):
    # For η → 0, g1(θ) ∝ sinθcosθ and the step's relative error is
    # (⟨sinθ⟩⟨sinθcosθ⟩/⟨sin²θcosθ⟩ − 1)/k with ⟨sinθ⟩ = 35π/256,
    # ⟨sinθcosθ⟩ = 16/45, ⟨sin²θcosθ⟩ = 7·½B(2, 4) = 7/40 and k = 0.2621.
    model = gm.GeomagneticEfficiency(*ybj_field, eta=1e-4)
    bias = gm.predicted_premodulation_bias(model, LAW)
    expected = ((35 * math.pi / 256) * (16 / 45) / (7 / 40) - 1) / LAW.premodulation_k
    assert bias.bias_m / bias.mean_m == pytest.approx(expected, rel=1e-3)
    assert expected == pytest.approx(-0.486, abs=1e-3)


def test_premodulation_bias_matches_the_mismatch_of_sampled_directions(ybj_model, ybj_sample):
    # D = ⟨sinθ⟩⟨cosφ⟩ − ⟨l⟩ on the true detected directions, which the
    # calibration's first_harmonic_mismatch measures; σ by the delta method,
    # influence s_i⟨cosφ⟩ + ⟨s⟩cosφ_i − l_i.
    pred = gm.predicted_premodulation_bias(ybj_model, LAW)
    l, m = ybj_sample.l, ybj_sample.m
    d_l, d_m = first_harmonic_mismatch(l, m)
    s, c, sn = np.sin(ybj_sample.theta), np.cos(ybj_sample.phi), np.sin(ybj_sample.phi)
    n = l.size
    sig_l = np.std(s * c.mean() + s.mean() * c - l) / math.sqrt(n)
    sig_m = np.std(s * sn.mean() + s.mean() * sn - m) / math.sqrt(n)
    assert abs(pull(d_l, pred.eq9_l - pred.mean_l, sig_l)) < 4.0
    assert abs(pull(d_m, pred.eq9_m - pred.mean_m, sig_m)) < 4.0
    assert abs(pred.eq9_m - pred.mean_m) > 5 * sig_m  # a real mismatch


def test_iterated_premodulation_step_ends_at_the_predicted_biased_point(ybj_model, ybj_sample):
    # The calibration's step on a toy: after a CP step that assumed (L, M), the
    # reconstructed cosines are the true ones shifted so that their means are
    # (L, M); premodulation_update moves (L, M) until the mismatch vanishes.
    # The fixed point is the prediction, not the true ⟨l⟩, ⟨m⟩; σ of the fixed
    # point from mean_cosines_covariance with the measured response.
    pred = gm.predicted_premodulation_bias(ybj_model, LAW)
    l_true, m_true = ybj_sample.l, ybj_sample.m
    big_l = big_m = 0.0
    for _ in range(10):
        l_rec = l_true - l_true.mean() + big_l
        m_rec = m_true - m_true.mean() + big_m
        upd = premodulation_update(l_rec, m_rec)
        big_l += upd.delta_l
        big_m += upd.delta_m
        if math.hypot(upd.delta_l, upd.delta_m) < 1e-7:
            break
    cov = mean_cosines_covariance(l_rec, m_rec, response=(upd.k_l, upd.k_m))
    assert abs(pull(big_l, pred.estimated_l, math.sqrt(cov[0, 0]))) < 4.0
    assert abs(pull(big_m, pred.estimated_m, math.sqrt(cov[1, 1]))) < 4.0
    # ... and far from the truth: the step recovers about half of ⟨m⟩.
    assert abs(big_m - m_true.mean()) > 3.0 * math.sqrt(cov[1, 1])


@pytest.mark.parametrize("shape", ["flat", "sincos"])
def test_sincos_shape_step_ends_at_the_true_mean_cosines(ybj_model, ybj_sample, shape):
    # The same toy with the zenith shape of the geomagnetic first harmonic,
    # g1(θ) ∝ sinθ cosθ (docs/geomagnetic.md §4): its fixed point,
    # ⟨l⟩ = ⟨cosφ⟩⟨sinθ h⟩/⟨h⟩, is the true one to within σ (the model's exact
    # shape is sinθ cosθ/ε̄(θ); ε̄ varies by < 1 % here), while the flat step
    # ends at the predicted biased point (test above).
    l_true, m_true = ybj_sample.l, ybj_sample.m
    big_l = big_m = 0.0
    for _ in range(10):
        l_rec = l_true - l_true.mean() + big_l
        m_rec = m_true - m_true.mean() + big_m
        upd = premodulation_update(l_rec, m_rec, shape=shape)
        big_l += upd.delta_l
        big_m += upd.delta_m
        if math.hypot(upd.delta_l, upd.delta_m) < 1e-7:
            break
    cov = mean_cosines_covariance(l_rec, m_rec, response=(upd.k_l, upd.k_m), shape=shape)
    pull_m = pull(big_m, m_true.mean(), math.sqrt(cov[1, 1]))
    if shape == "sincos":
        assert abs(pull(big_l, l_true.mean(), math.sqrt(cov[0, 0]))) < 4.0
        assert abs(pull_m) < 4.0
    else:
        assert abs(pull_m) > 4.0


@pytest.mark.slow
def test_calibration_with_the_sincos_shape_is_at_the_floor_on_a_geomagnetic_sky():
    # End to end on the paper's array with the Yangbajing efficiency (10⁶
    # showers, seed 4: not chosen; seeds 3-6 give RMS/floor 1.45, 0.80, 1.05,
    # 0.79 with sincos and 4.5 ± 0.5 with flat). The floor with sincos is
    # larger (k = 0.15 instead of 0.26 amplifies the noise of the step).
    from eascal.calib import calibrate, CalibrationConfig
    from eascal.geometry import ArrayGeometry
    from eascal.sim.simulation import SimulationConfig, simulate
    from eascal.calib.truth import offset_differences

    geometry = ArrayGeometry.square_grid(10, side=40.0)
    eff = gm.GeomagneticEfficiency.at_site(gm.YANGBAJING, "2026-01-01")
    sim = simulate(geometry, SimulationConfig(n_events=1_000_000, jitter_ns=1.0, efficiency=eff,
                                              seed=4))
    found = {}
    for shape in ("flat", "sincos"):
        r = calibrate(sim.hits, geometry,
                      CalibrationConfig(premodulation="auto", premodulation_shape=shape))
        _, rms = offset_differences(sim.true_offsets_ns, r.offsets_ns, r.ok)
        found[shape] = (r, rms)
    r, rms = found["sincos"]
    assert r.premodulation["shape"] == "sincos"
    # The floor's RMS ratio scatters like √(χ²₂/2) (docs/method.md §6): < 2
    # fails in 2 % of seeds.
    assert rms < 2.0 * r.floor_ns
    assert abs(r.premodulation["M"] - sim.m.mean()) < 4 * r.premodulation["sigma_M"]
    r_flat, rms_flat = found["flat"]
    assert rms_flat > 3.0 * r_flat.floor_ns
    assert rms_flat > 2.0 * rms


# --------------------------------------------------------------- validation
@pytest.mark.parametrize("kwargs", [
    dict(b_east=0.0, b_north=0.0, b_up=0.0), dict(eta=1.0), dict(eta=-0.1),
    dict(power=0.0), dict(b_up=float("inf")),
])
def test_geomagnetic_efficiency_rejects_bad_parameters(kwargs):
    args = dict(b_east=0.0, b_north=34000.0, b_up=-37000.0)
    args.update(kwargs)
    with pytest.raises(InputError):
        gm.GeomagneticEfficiency(**args)


def test_bad_tables_and_models_are_input_errors(ybj_model):
    with pytest.raises(InputError):
        gm.efficiency_table(ybj_model, [0.0, 0.0, 1.0], [0.0, 1.0])
    with pytest.raises(InputError):
        gm.efficiency_table(ybj_model, [0.0, 2.0], [0.0, 1.0])
    with pytest.raises(InputError):
        gm.efficiency_table(object(), [0.0, 1.0], [0.0, 1.0])
    with pytest.raises(InputError):
        gm.EastWestModulation(amplitude=1.5)
    with pytest.raises(InputError):
        ybj_model.__class__(0.0, 1.0, -1.0, power=1.0).harmonics_at_zenith(0.3)
    with pytest.raises(InputError):
        gm.predicted_harmonics_by_zenith(ybj_model, LAW, [0.5, 0.2])
