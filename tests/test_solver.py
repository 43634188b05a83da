"""The global least-squares solvers (eascal.calib.solver): the operator, its null
space, the agreement of the three solvers and their convergence."""

import dataclasses

import numpy as np
import pytest

from eascal import C_M_PER_NS, ArrayGeometry, InputError
from eascal.arrays import km2a_like
from eascal.calib import calibrate, CalibrationConfig
from eascal.reco.reconstruction import EventSelection
from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate
from eascal.calib.solver import gauge_basis
from eascal.reco.normal import normal_matrix, operator_products


@pytest.fixture(scope="module")
def partial_sim(paper_geometry):
    sim = simulate(paper_geometry, SimulationConfig(n_events=100_000, jitter_ns=1.0,
                                                    hit_probability=0.4, seed=41))
    # Charges for the weighted fits: any positive numbers.
    charge = np.random.default_rng(7).exponential(1.0, sim.hits.n_hits) + 0.1
    return dataclasses.replace(sim, hits=dataclasses.replace(sim.hits, charge=charge))


def _operator(sim, geometry, vectors, offsets=None, selection=EventSelection()):
    nd = geometry.n_detectors
    off = np.zeros(nd) if offsets is None else offsets
    return operator_products(sim.hits, geometry, off, np.ones(nd, bool), None, selection,
                             vectors)


def test_flat_null_space_is_one_x_y_and_planes_move_every_direction(paper_geometry):
    g = paper_geometry
    sim = simulate(g, SimulationConfig(n_events=5_000, jitter_ns=1.0, hit_probability=0.5,
                                       seed=42))
    rng = np.random.default_rng(0)
    a, b = 2e-3, -1e-3
    plane = -(a * (g.x - g.x.mean()) + b * (g.y - g.y.mean())) / C_M_PER_NS
    vectors = np.vstack((np.ones(g.n_detectors), g.x, g.y, plane,
                         rng.standard_normal(g.n_detectors)))
    out = _operator(sim, g, vectors)
    scale = np.abs(out.product[4]).max()
    # Rounding only: 1e-12 of a generic vector's image.
    for i in range(4):
        assert np.abs(out.product[i]).max() < 1e-12 * scale
    # The plane −(a x + b y)/c moves every fitted direction by exactly (−a, −b).
    assert out.directions[3] / out.n_ok == pytest.approx([-a, -b], rel=1e-9)


def test_dense_matrix_is_the_operator_and_symmetric(paper_geometry, partial_sim):
    g = paper_geometry
    nd = g.n_detectors
    rng = np.random.default_rng(1)
    v = rng.standard_normal((2, nd))
    out = _operator(partial_sim, g, v)
    nm = normal_matrix(partial_sim.hits, g, np.zeros(nd), np.ones(nd, bool), None,
                       EventSelection(), np.ones(nd))
    scale = np.abs(out.product).max()
    assert np.abs(nm.matrix @ v.T - out.product.T).max() < 1e-11 * scale
    assert np.abs(nm.matrix - nm.matrix.T).max() < 1e-11 * np.abs(nm.matrix).max()
    assert np.allclose(nm.response @ v.T, out.directions.T, rtol=1e-10, atol=0)
    assert np.allclose(np.diag(nm.matrix), out.diagonal, rtol=1e-12)
    # With unit weights and S = 1 for every detector, B = A (module docstring).
    assert np.abs(nm.covariance - nm.matrix).max() < 1e-10 * np.abs(nm.matrix).max()
    assert nm.n_ok == out.n_ok == partial_sim.hits.n_events


@pytest.mark.parametrize("z_rms", [0.5, 2.0])
def test_heights_make_x_y_nearly_null_but_not_z(paper_geometry, z_rms):
    # The numbers quoted in eascal.calib.solver's docstring: eigenvalues of the
    # plane directions ∝ the height spread², z like a generic pattern.
    g0 = paper_geometry
    z = z_rms * np.random.default_rng(0).standard_normal(g0.n_detectors)
    g = ArrayGeometry(g0.detector_id, g0.x, g0.y, z)
    sim = simulate(g, SimulationConfig(n_events=20_000, jitter_ns=1.0, hit_probability=0.5,
                                       seed=1), offsets_ns=np.zeros(g.n_detectors))
    nm = normal_matrix(sim.hits, g, np.zeros(100), np.ones(100, bool), None, EventSelection(),
                       np.ones(100))
    a = nm.matrix

    def quotient(v):
        v = v - v.mean()
        v = v / np.linalg.norm(v)
        return float(v @ a @ v)

    median = float(np.median(np.linalg.eigvalsh(a)))
    assert abs(a.sum(axis=1)).max() < 1e-12 * median                       # 1: exactly null
    qx, qy = quotient(g.x), quotient(g.y)
    assert 1e-5 * median < qx < 0.05 * median and 1e-5 * median < qy < 0.05 * median
    assert quotient(z) > 0.5 * median
    # Not null enough to join the gauge: only 1, x, y do.
    q = gauge_basis(g, np.ones(100, bool), np.diag(a), lambda v: a @ v)
    assert q.shape == (100, 3)


def test_an_undetermined_height_pattern_joins_the_gauge(paper_geometry):
    g = paper_geometry
    z = np.random.default_rng(2).standard_normal(g.n_detectors)
    geo = ArrayGeometry(g.detector_id, g.x, g.y, z)
    used = np.ones(g.n_detectors, bool)
    # An operator that cannot see that pattern.
    zc = z - z.mean()
    zc -= gauge_basis(geo, used) @ (gauge_basis(geo, used).T @ zc)
    zc /= np.linalg.norm(zc)
    a = np.eye(g.n_detectors) - np.outer(zc, zc)
    q = gauge_basis(geo, used, np.diag(a), lambda v: a @ v)
    assert q.shape == (g.n_detectors, 4)
    assert abs(q[:, 3] @ zc) == pytest.approx(1.0)


@pytest.mark.parametrize("config", [
    dict(),
    dict(weights="charge"),
    dict(premodulation="auto"),
    dict(selection=EventSelection(reject_sigma=4.0)),
    dict(reference_detector=17),
], ids=["plain", "charge", "auto", "reject", "reference"])
def test_cg_and_direct_find_the_iterations_fixed_point(paper_geometry, partial_sim, config):
    g = paper_geometry
    found = {}
    for solver in ("iterate", "cg", "direct"):
        r = calibrate(partial_sim.hits, g, CalibrationConfig(solver=solver, tolerance_ns=1e-5,
                                                             **config))
        assert r.converged
        found[solver] = r
    base = found["iterate"].offsets_ns
    # The three stop within their tolerance of one fixed point: the residual
    # sums vanish and the CP condition holds; 1e-5 ns per pass, and the
    # iteration's distance to its limit is its change over (1 − rate), a few
    # times that.
    for solver in ("cg", "direct"):
        assert np.nanmax(np.abs(found[solver].offsets_ns - base)) < 1e-4


def test_direct_covariance_is_the_sandwich_of_the_normal_equations(paper_geometry, partial_sim):
    r = calibrate(partial_sim.hits, paper_geometry, CalibrationConfig(solver="direct"))
    it = calibrate(partial_sim.hits, paper_geometry)
    res_direct = r.floor_terms_ns()["residual"]
    res_iter = it.floor_terms_ns()["residual"]
    # The sandwich A⁺ B A⁺ is exact; the default solver's residual term is
    # its first-order model from the pass's leverages (docs/method.md §6),
    # within 0.2 % at P = 0.4 (tests/test_floor.py checks both with pulls).
    assert res_iter == pytest.approx(res_direct, rel=0.01)
    assert r.floor_terms_ns()["cp"] == pytest.approx(it.floor_terms_ns()["cp"], rel=1e-6)


def test_solver_results_do_not_depend_on_the_number_of_threads(paper_geometry, partial_sim,
                                                               one_thread):
    def run():
        return [calibrate(partial_sim.hits, paper_geometry, CalibrationConfig(solver=s))
                for s in ("cg", "direct")]

    many = run()
    with one_thread:
        one = run()
    for a, b in zip(many, one):
        assert np.array_equal(a.offsets_ns, b.offsets_ns, equal_nan=True)
        assert np.array_equal(a.sigma_ns, b.sigma_ns, equal_nan=True)


def test_unknown_solver_is_an_input_error():
    with pytest.raises(InputError, match="solver"):
        CalibrationConfig(solver="gauss")


@pytest.mark.slow
def test_cg_needs_far_fewer_passes_on_a_patchy_array():
    # LHAASO-KM2A-like: 5,216 detectors on a 15 m triangular grid (radius
    # ≈ 575 m), showers lighting ≈ 110 m around a random core (≈ 190 hits).
    # The residual iteration's smooth modes die slowly there (≈ 0.85 per
    # pass); CG with the polynomial deflation does not. Error = RMS distance
    # to a CG solution converged to 1e-8 ns; passes = data reads (on_update).
    g = km2a_like()
    real = ShowerRealism(core_margin_m=0.0, front="plane", thickness_ns=0.0, size_min=1e5,
                         size_max=3e5, trigger_hits=20)
    sim = simulate(g, SimulationConfig(n_events=10_000, jitter_ns=1.0, realism=real, seed=3))
    config = dict(max_passes=500, health_sigma=None, min_hits=20)
    exact = calibrate(sim.hits, g, CalibrationConfig(solver="cg", tolerance_ns=1e-8,
                                                     **config)).offsets_ns
    passes = {}
    for solver in ("iterate", "cg"):
        history = []
        calibrate(sim.hits, g, CalibrationConfig(solver=solver, tolerance_ns=1e-6, **config),
                  on_update=lambda p, off: history.append((p, off.copy())))
        errors = []
        for p, off in history:
            d = off - exact
            errors.append((p, float(np.sqrt(np.nanmean((d - np.nanmean(d)) ** 2)))))
        passes[solver] = {t: min([p for p, e in errors if e < t], default=np.inf)
                          for t in (1e-3, 1e-4)}
    # Measured (seed 3): iterate 26 and 40 passes, cg 5 and 5.
    assert passes["cg"][1e-3] <= passes["iterate"][1e-3] / 4, passes
    assert passes["cg"][1e-4] <= passes["iterate"][1e-4] / 6, passes


@pytest.mark.parametrize("n_side", [2, 3, 4, 6, 10])
def test_coarse_basis_is_orthonormal_and_outside_the_gauge_on_small_arrays(n_side):
    """Regression: with more deflation polynomials than an array of a few
    detectors resolves (degree 8: 42 patterns beyond the plane), the unpivoted
    QR gave columns that leaked into the gauge directions (|qᵀz| up to 0.28
    on 3 × 3). The basis must be orthonormal, orthogonal to {1, x, y}, and
    span every polynomial of total degree ≤ 8 outside the gauge (monomials of
    the scaled positions here, an independent basis of the same space)."""
    from eascal.calib.solver import COARSE_DEGREE, coarse_basis

    g = ArrayGeometry.square_grid(n_side, side=30.0)
    used = np.ones(g.n_detectors, bool)
    q = gauge_basis(g, used)
    z = coarse_basis(g, used, q)
    assert np.abs(q.T @ z).max() < 1e-12
    assert np.abs(z.T @ z - np.eye(z.shape[1])).max() < 1e-12
    u, v = g.x / g.x.max(), g.y / g.y.max()
    monomials = np.column_stack([u ** i * v ** (d - i) for d in range(COARSE_DEGREE + 1)
                                 for i in range(d + 1)])
    outside = monomials - q @ (q.T @ monomials)
    assert np.abs(outside - z @ (z.T @ outside)).max() < 1e-8
