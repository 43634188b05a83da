"""Global least-squares solution of the offsets (``CalibrationConfig(solver=...)``).

The residual step of the paper (docs/conventions.md §3) moves each offset by the mean
residual of its detector: a Jacobi iteration on the normal equations of all
events at once. Eliminating each event's (t0, l, m) leaves, for the offsets,

    A Δ = b,   A = Σ_e Pᵀ (W − U G⁻¹ Uᵀ) P,   b = Σ_e Pᵀ W r_e(Δ̂)

(:mod:`eascal.kernels.solver`; r_e the residuals of the fit with the current
offsets). A is symmetric and positive semi-definite. On a flat array its null
space is exactly {1, x, y}: the common shift and the Characteristic Plane
(Eq. 3 seen as linear algebra). With height differences only 1 stays exactly
null: a plane a x shifts every l by a, which the fit can follow only by also
changing n = √(1 − l² − m²), and that shows in the times as δn·z. So x and y
become *nearly* null, with eigenvalues ∝ the height spread² (measured on the
paper's array with 0.5 m and 2 m RMS heights: 4.6 and 66 against a median
eigenvalue of 9,700; tests/test_solver.py). z itself is not nearly null for
this fit, whose n is tied to (l, m): an offset pattern κ z cannot be absorbed
by any direction (its Rayleigh quotient is that of a generic pattern); it
would be exactly null for a fit with a free fourth parameter n.

eascal fixes the unobservable or nearly unobservable directions the paper's
way: the solution is sought in the complement of span{1, x, y} (positions
about the centroid of the calibrated detectors), the plane is then set by
the CP condition ⟨l'⟩ = L, ⟨m'⟩ = M (docs/conventions.md §3, with the pre-modulation
(L, M)) and the mean by the gauge. z is left to the data; should its part
outside span{1, x, y} be undetermined (Rayleigh quotient below ``NULL_RTOL``
of A's median diagonal), it joins the gauge directions.

Two solvers:

- ``'cg'``: conjugate gradients on the projected system with the Jacobi
  preconditioner Σw, matrix-free: one data pass per product A v
  (:func:`eascal.reco.normal.operator_products`). A residual iteration needs of the order of the
  condition number κ of A passes where the showers light only a patch of
  the array (KM2A); CG needs of the order of √κ.
- ``'direct'``: A accumulated dense in one pass (:func:`eascal.reco.normal.normal_matrix`,
  O(n_det²) memory; a few thousand detectors) and solved by Cholesky. It
  also gives the covariance of the offsets: A⁺ B A⁺, with B the covariance
  of the residual sums accumulated in the same pass, plus the CP term.

Both are Gauss-Newton steps: the fixed point is where the residual sums of a
regular pass vanish, as for the residual iteration, and the outer loop of
:func:`eascal.calib.calibrate` repeats the step until the offsets stop
changing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eascal.geometry import ArrayGeometry

#: Solvers of CalibrationConfig.
SOLVERS = ("iterate", "cg", "direct")
#: A direction whose Rayleigh quotient is below this fraction of the median
#: diagonal of A is treated as unobservable (joins the gauge).
NULL_RTOL = 1e-9
#: Largest total degree of the polynomials deflated by the 'cg' solver (42
#: patterns beyond the plane; see cg_step).
COARSE_DEGREE = 8


def gauge_basis(geometry: ArrayGeometry, used, diagonal=None, apply=None) -> np.ndarray:
    """Orthonormal basis (n_used × k) of the directions the solvers leave to
    the gauge and the CP condition: 1, x, y about the centroid of the used
    detectors, and z when it is not determined (see the module docstring;
    needs ``apply``, a function v ↦ A v on the used detectors, and A's
    ``diagonal`` to decide; without them z is not tested).

    On the corners of a square only the saddle pattern is left to the data:
    a detector 1 ns late shows as ±¼ ns.

    >>> q = gauge_basis(ArrayGeometry.square_grid(2, side=10.0), np.ones(4, bool))
    >>> q.shape, np.allclose(q.T @ q, np.eye(3))
    ((4, 3), True)
    >>> late = np.array([0.0, 0.0, 0.0, 1.0])
    >>> (late - q @ (q.T @ late)).round(6).tolist()
    [0.25, -0.25, -0.25, 0.25]
    """
    xc, yc, zc = geometry.centroid(used)
    cols = [np.ones(int(used.sum())), geometry.x[used] - xc, geometry.y[used] - yc]
    q, _ = np.linalg.qr(np.column_stack(cols))
    z = geometry.z[used] - zc
    z_perp = z - q @ (q.T @ z)
    norm = np.linalg.norm(z_perp)
    if norm > 1e-9 * max(np.linalg.norm(z), 1.0) and apply is not None:
        z_perp /= norm
        quotient = float(z_perp @ apply(z_perp))
        if quotient < NULL_RTOL * float(np.median(diagonal)):
            q = np.column_stack((q, z_perp))
    return q


def _project(q, v):
    return v - q @ (q.T @ v)


# ----------------------------------------------------------------- solvers
@dataclass(frozen=True)
class Step:
    """A solver step: the change of the offsets (all detectors; 0 where not
    used), the change of the mean fitted (l, m) it causes, the data passes it
    took, and (direct only) the covariance of the non-plane part of the
    offsets of the used detectors.

    >>> step = Step(delta=np.array([0.5, -0.5, 0.0]), mean_dl=0.0, mean_dm=0.0, passes=1, iterations=1)
    >>> float(np.abs(step.delta).max()), step.covariance is None
    (0.5, True)
    """

    delta: np.ndarray
    mean_dl: float
    mean_dm: float
    passes: int
    iterations: int
    covariance: "OffsetCovariance | None" = None
    diagonal: np.ndarray | None = None


def coarse_basis(geometry: ArrayGeometry, used, q, degree: int = None) -> np.ndarray:
    """Smooth offset patterns for the deflation of :func:`cg_step`: the 2-D
    polynomials of total degree ≤ ``degree`` in the used detectors' positions
    (scaled to [−1, 1]), with the gauge directions ``q`` projected out,
    orthonormal (n_used × k).

    On 10 × 10 detectors, the 45 polynomials of degree ≤ 8 less 1, x and y:

    >>> geometry, used = ArrayGeometry.square_grid(10, side=40.0), np.ones(100, bool)
    >>> q = gauge_basis(geometry, used)
    >>> z = coarse_basis(geometry, used, q)
    >>> z.shape, np.allclose(z.T @ z, np.eye(42)), np.allclose(q.T @ z, 0.0)
    ((100, 42), True, True)
    """
    degree = COARSE_DEGREE if degree is None else degree
    x = geometry.x[used]
    y = geometry.y[used]
    u = (x - 0.5 * (x.max() + x.min())) / max(0.5 * (x.max() - x.min()), 1e-9)
    v = (y - 0.5 * (y.max() + y.min())) / max(0.5 * (y.max() - y.min()), 1e-9)
    from numpy.polynomial import legendre

    cols = []
    for total in range(2, degree + 1):
        for i in range(total + 1):
            ci = np.zeros(total - i + 1)
            ci[-1] = 1.0
            cj = np.zeros(i + 1)
            cj[-1] = 1.0
            cols.append(legendre.legval(u, ci) * legendre.legval(v, cj))
    if not cols:
        return np.zeros((x.size, 0))
    projected = _project(q, np.column_stack(cols))
    z, r = np.linalg.qr(projected)
    keep = np.abs(np.diag(r)) > 1e-8 * np.sqrt(x.size)
    if keep.all():
        return z
    # More patterns than the array resolves (a few detectors): the columns of
    # an unpivoted QR past a dependent one are not confined to the projected
    # space, so take its orthonormal basis from the singular vectors instead.
    u, sv, _ = np.linalg.svd(projected, full_matrices=False)
    return u[:, sv > 1e-8 * np.sqrt(x.size) * max(float(sv.max(initial=0.0)), 1.0)]


def cg_step(source, geometry, offsets, used, weights, selection, b, precondition,
            tolerance_ns: float, max_iterations: int, on_iteration=None,
            coarse_degree: int = COARSE_DEGREE, coarse=None, coarse_products=None) -> Step:
    """Projected, Jacobi-preconditioned, deflated conjugate gradients for A δ = b.

    The smooth patterns of :func:`coarse_basis` (the slowest modes of a
    residual iteration where showers light a patch of the array) are solved
    exactly on their own subspace — A applied to all of them in one data
    pass, or given as ``coarse_products`` for the basis ``coarse`` when the
    pass that measured b computed them too — and deflated from the iteration
    (Saad, Yeung, Erhel & Guyomarc'h, SIAM J. Sci. Comput. 21 (2000) 1909);
    ``coarse_degree`` 0 or 1 turns that off. Stops when the preconditioned residual P M⁻¹ r, the
    step a residual iteration would still take, is below ``tolerance_ns``/10
    everywhere, or after ``max_iterations`` data passes. ``on_iteration``, if
    given, is called after each product with the :class:`Step` so far.

    Half the detectors hit per shower, no jitter: the step finds the true
    offsets, up to the gauge and the plane, within the tolerance. On 5 × 5
    detectors the deflation polynomials span every pattern outside the gauge,
    so the coarse solve alone is exact: one pass, no CG iteration.

    >>> from eascal import SimulationConfig, simulate
    >>> from eascal.reco.selection import EventSelection
    >>> from eascal.sources import as_source
    >>> grid = ArrayGeometry.square_grid(5, side=30.0)
    >>> sim = simulate(grid, SimulationConfig(n_events=3_000, hit_probability=0.5, seed=4))
    >>> source, args = as_source(sim.hits), (np.zeros(25), np.ones(25, bool), None, EventSelection())
    >>> first = source.run_pass(grid, *args, "flat")
    >>> step = cg_step(source, grid, *args, first.sum_wr, first.sum_w, 1e-3, 50)
    >>> error, q = step.delta - sim.true_offsets_ns, gauge_basis(grid, args[1])
    >>> float(np.abs(error - q @ (q.T @ error)).max()) < 1e-3, step.passes, step.iterations
    (True, 1, 0)
    """
    nd = geometry.n_detectors
    idx = np.flatnonzero(used)

    def apply(vectors):
        vectors = np.atleast_2d(vectors)
        full = np.zeros((vectors.shape[0], nd))
        full[:, idx] = vectors
        out = source.apply_operator(geometry, offsets, used, weights, selection, full)
        return out.product[:, idx], out.directions, out.n_ok

    q = gauge_basis(geometry, used)
    m_inv = 1.0 / precondition[idx]
    threshold = 0.1 * tolerance_ns
    r = _project(q, b[idx])
    x = np.zeros(idx.size)
    dir_x = np.zeros(2)
    n_ok = 0
    it = 0
    passes = 0
    z = _project(q, m_inv * r)
    if np.max(np.abs(z)) < threshold or max_iterations < 1:
        return _cg_result(nd, idx, x, dir_x, n_ok, 0, 0)
    if coarse is None or coarse_products is None:
        coarse_products = None
        coarse = coarse_basis(geometry, used, q, coarse_degree) if max_iterations > 1 else None
    deflate = coarse is not None and coarse.shape[1] > 0

    if deflate:
        if coarse_products is None:
            az, dir_z, n_ok = apply(coarse.T)
            passes += 1
        else:
            az = coarse_products.product[:, idx]
            dir_z, n_ok = coarse_products.directions, coarse_products.n_ok
        az = _project(q, az.T)                  # n_used × k
        e = coarse.T @ az
        e = 0.5 * (e + e.T)
        e_inv = np.linalg.inv(e)
        y0 = e_inv @ (coarse.T @ r)
        x += coarse @ y0
        dir_x += dir_z.T @ y0
        r -= az @ y0
        z = _project(q, m_inv * r)
        if on_iteration is not None:
            on_iteration(_cg_result(nd, idx, x, dir_x, n_ok, it, passes))

        def remove_coarse(v):
            return v - coarse @ (e_inv @ (az.T @ v))
    else:
        def remove_coarse(v):
            return v

    p = remove_coarse(z)
    rz = float(r @ z)
    while passes < max_iterations and np.max(np.abs(z)) >= threshold:
        ap, dir_p, n_ok = apply(p)
        ap = _project(q, ap[0])
        dir_p = dir_p[0]
        it += 1
        passes += 1
        pap = float(p @ ap)
        if not pap > 0.0:
            break
        alpha = rz / pap
        x += alpha * p
        dir_x += alpha * dir_p
        r -= alpha * ap
        z = _project(q, m_inv * r)
        rz_new = float(r @ z)
        p = remove_coarse(z) + (rz_new / rz) * p
        rz = rz_new
        if on_iteration is not None:
            on_iteration(_cg_result(nd, idx, x, dir_x, n_ok, it, passes))
    return _cg_result(nd, idx, x, dir_x, n_ok, it, passes)


def _cg_result(nd, idx, x, dir_x, n_ok, it, passes) -> Step:
    delta = np.zeros(nd)
    delta[idx] = x
    if n_ok == 0:
        return Step(delta, 0.0, 0.0, passes, it)
    return Step(delta, float(dir_x[0] / n_ok), float(dir_x[1] / n_ok), passes, it)


@dataclass(frozen=True, eq=False)
class OffsetCovariance:
    """Covariance A⁺ B A⁺ of the non-plane part of the offsets of the used
    detectors (mean gauge), kept as its factors: C = K B K with K = (PAP)⁺.

    Two independent offsets of variance 4 and 9: their difference has 13.

    >>> covariance = OffsetCovariance(k=np.eye(2), kb=np.diag([4.0, 9.0]))
    >>> covariance.variances().tolist(), covariance.variances(ref=0).tolist()
    ([4.0, 9.0], [0.0, 13.0])
    """

    k: np.ndarray
    kb: np.ndarray          # K B

    def variances(self, ref: int | None = None) -> np.ndarray:
        """Var(Δ_j) in the mean gauge, or Var(Δ_j − Δ_ref) with ``ref`` (an
        index among the used detectors)."""
        diag = np.einsum("ij,ij->i", self.kb, self.k)
        if ref is None:
            return diag
        col = self.kb @ self.k[:, ref]
        return diag - 2.0 * col + diag[ref]


def direct_step(source, geometry, offsets, used, weights, selection, b, variance) -> Step:
    """Dense Cholesky solution of the projected A δ = b; with ``variance``
    (of one time per detector) also the covariance A⁺ B A⁺ of the non-plane
    part of the offsets (:class:`OffsetCovariance`).

    Without jitter one step is exact, up to the gauge and the plane:

    >>> from eascal import SimulationConfig, simulate
    >>> from eascal.reco.selection import EventSelection
    >>> from eascal.sources import as_source
    >>> geometry = ArrayGeometry.square_grid(3, side=20.0)
    >>> sim = simulate(geometry, SimulationConfig(n_events=2_000, seed=3))
    >>> source, args = as_source(sim.hits), (np.zeros(9), np.ones(9, bool), None, EventSelection())
    >>> step = direct_step(source, geometry, *args, source.run_pass(geometry, *args, "flat").sum_wr, None)
    >>> error = step.delta - sim.true_offsets_ns
    >>> q = gauge_basis(geometry, args[1])
    >>> float(np.abs(error - q @ (q.T @ error)).max()) < 1e-9, step.passes, step.covariance
    (True, 1, None)
    """
    from scipy.linalg import cho_factor, cho_solve, lapack

    nd = geometry.n_detectors
    idx = np.flatnonzero(used)
    normal = source.normal_matrix(geometry, offsets, used, weights, selection, variance)
    a = normal.matrix[np.ix_(idx, idx)]
    diag = np.diag(a).copy()
    q = gauge_basis(geometry, used, diag, lambda v: a @ v)
    # P A P + s Q Qᵀ, P = I − Q Qᵀ, in O(n² k): its inverse is (PAP)⁺ + Q Qᵀ/s.
    aq = a @ q
    qaq = q.T @ aq
    k_mat = a - q @ aq.T - aq @ q.T + q @ qaq @ q.T
    scale = float(np.trace(k_mat)) / idx.size
    k_mat += scale * (q @ q.T)
    factor = cho_factor(k_mat, overwrite_a=True)
    rhs = _project(q, b[idx])
    x = _project(q, cho_solve(factor, rhs))
    delta = np.zeros(nd)
    delta[idx] = x
    covariance = None
    if normal.covariance is not None:
        inv, info = lapack.dpotri(factor[0], lower=factor[1])
        if info != 0:
            raise np.linalg.LinAlgError(f"dpotri failed ({info})")
        inv = np.triu(inv) + np.triu(inv, 1).T if not factor[1] else np.tril(inv) + np.tril(inv, -1).T
        inv -= (q @ q.T) / scale                          # (PAP)⁺
        bmat = normal.covariance[np.ix_(idx, idx)]
        covariance = OffsetCovariance(inv, inv @ bmat)
    dl, dm = normal.response @ delta / max(normal.n_ok, 1)
    return Step(delta, float(dl), float(dm), 1, 1, covariance, np.diag(normal.matrix).copy())
