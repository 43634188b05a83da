"""The zenith-resolved first harmonic and its CP / physical decomposition
(eascal.studies.realism). Seeds fixed; tolerances are stated in units of the errors
the functions report."""

import numpy as np
import pytest

from eascal import ArrayGeometry
from eascal.calib import calibrate
from eascal.studies.realism import decompose_first_harmonic, harmonics_by_zenith
from eascal.sim.simulation import SimulationConfig, simulate, toy_characteristic_plane

EDGES = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 70.0)


def test_toy_cp_follows_inverse_sine_per_bin():
    theta0, phi0 = 0.02, 0.7
    toy = toy_characteristic_plane(1_000_000, theta0, phi0, seed=3)
    # Binned by the true zenith, Eq. 6 holds bin by bin: A1 = sinθ0 cosφ0 ⟨1/sinθ⟩.
    bz = harmonics_by_zenith(toy.l_reconstructed, toy.m_reconstructed, EDGES,
                             theta=toy.theta)
    s0 = np.sin(theta0)
    pull_a = (bz["A1"] - s0 * np.cos(phi0) * bz["mean_inv_sin"]) / bz["sigma_A1"]
    pull_b = (bz["B1"] - s0 * np.sin(phi0) * bz["mean_inv_sin"]) / bz["sigma_B1"]
    assert np.all(np.abs(pull_a) < 3.5) and np.all(np.abs(pull_b) < 3.5)
    chi2 = float(np.sum(pull_a ** 2 + pull_b ** 2))
    assert chi2 < 2 * len(EDGES) + 4 * np.sqrt(len(EDGES))  # 16 dof
    np.testing.assert_array_equal(bz["cp_shape"], bz["mean_inv_sin"])
    # Binned by the reconstructed zenith, the edge-corrected shape holds instead.
    br = harmonics_by_zenith(toy.l_reconstructed, toy.m_reconstructed, EDGES)
    assert br["binned_by"] == "reconstructed"
    pull = (br["A1"] - s0 * np.cos(phi0) * br["cp_shape"]) / br["sigma_A1"]
    assert np.all(np.abs(pull) < 4)
    naive = (br["A1"] - s0 * np.cos(phi0) * br["mean_inv_sin"]) / br["sigma_A1"]
    assert np.max(np.abs(naive)) > 10  # the plain ⟨1/sinθ⟩ fails there


@pytest.mark.parametrize("binned_by_true", [True, False])
def test_decomposition_recovers_cp_shift_and_flat_premodulation(binned_by_true):
    theta0, phi0, g1, phi1 = 0.015, -2.0, 0.05, 0.3
    toy = toy_characteristic_plane(1_000_000, theta0, phi0, harmonics=((1, g1, phi1),),
                                   seed=5)
    bz = harmonics_by_zenith(toy.l_reconstructed, toy.m_reconstructed, EDGES,
                             theta=toy.theta if binned_by_true else None)
    fit = decompose_first_harmonic(bz, "flat")
    s0 = np.sin(theta0)
    for key, want in (("cp_x", s0 * np.cos(phi0)), ("cp_y", s0 * np.sin(phi0)),
                      ("physical_x", g1 * np.cos(phi1)), ("physical_y", -g1 * np.sin(phi1))):
        assert abs(fit[key] - want) < 3.5 * fit[f"sigma_{key}"], (key, fit[key], want)
    assert fit["chi2_x"] < fit["ndof"] + 5 * np.sqrt(2 * fit["ndof"])


def test_after_calibration_cp_part_is_zero():
    geo = ArrayGeometry.square_grid(10, side=40.0)
    sim = simulate(geo, SimulationConfig(n_events=200_000, jitter_ns=1.0, seed=7))
    res = calibrate(sim.hits, geo)
    ok = res.ok_after
    fit = decompose_first_harmonic(
        harmonics_by_zenith(res.l_after[ok], res.m_after[ok], EDGES), "flat")
    assert abs(fit["cp_x"]) < 3.5 * fit["sigma_cp_x"]
    assert abs(fit["cp_y"]) < 3.5 * fit["sigma_cp_y"]
    # Before the calibration the same fit sees the CP of the raw offsets.
    okb = res.ok_before
    before = decompose_first_harmonic(
        harmonics_by_zenith(res.l_before[okb], res.m_before[okb], EDGES), "flat")
    true_x = float(np.mean(res.l_before[okb] - sim.l[okb]))
    true_y = float(np.mean(res.m_before[okb] - sim.m[okb]))
    assert np.hypot(true_x, true_y) > 5 * before["sigma_cp_x"]
    assert abs(before["cp_x"] - true_x) < 4 * before["sigma_cp_x"]
    assert abs(before["cp_y"] - true_y) < 4 * before["sigma_cp_y"]


def test_bad_input():
    from eascal import InputError

    with pytest.raises(InputError):
        harmonics_by_zenith([0.1], [0.1], (10.0, 5.0))
    bz = harmonics_by_zenith(np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.1, 0.0]), EDGES)
    with pytest.raises(InputError):
        decompose_first_harmonic(bz, "cubic")
