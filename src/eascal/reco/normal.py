"""The normal equations of the offsets, accumulated over the events of one pass.

Eliminating each event's (t0, l, m) from the least-squares fit of all events
leaves, for the offsets, A Δ = b with A = Σ_e Pᵀ (W − U G⁻¹ Uᵀ) P
(:mod:`eascal.calib.solver` explains the system and solves it). Over one set
of hits, :func:`operator_products` applies A to given vectors (matrix-free,
the 'cg' solver) and :func:`normal_matrix` accumulates A, and the covariance
B of the residual sums, densely (the 'direct' solver). Both add over disjoint
sets of events, like every statistic of a pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.reco.reconstruction import front_arrays, kernel_arrays, max_hits_per_event
from eascal.reco.selection import EventSelection

#: Memory for the dense blocks of normal_matrix (both matrices, all blocks).
DENSE_BYTES = 1 << 30


@dataclass(frozen=True, eq=False)
class OperatorProducts:
    """A v for each vector v (rows of ``product``), the summed change of the
    fitted (l, m) that each causes (``directions``), the diagonal of A and
    the number of fitted events. Adds over disjoint sets of events.

    >>> products = OperatorProducts(np.ones((1, 3)), np.zeros((1, 2)), np.ones(3), 10)
    >>> both = products.merge(products)
    >>> both.product.tolist(), both.n_ok
    ([[2.0, 2.0, 2.0]], 20)
    """

    product: np.ndarray
    directions: np.ndarray
    diagonal: np.ndarray
    n_ok: int

    def merge(self, other: "OperatorProducts") -> "OperatorProducts":
        return OperatorProducts(self.product + other.product,
                                self.directions + other.directions,
                                self.diagonal + other.diagonal, self.n_ok + other.n_ok)


@dataclass(frozen=True, eq=False)
class NormalMatrix:
    """A and B (see the module docstring), dense, and the fitted events.

    >>> normal = NormalMatrix(np.eye(2), None, np.zeros((2, 2)), 5)
    >>> both = normal.merge(normal)
    >>> both.matrix.tolist(), both.covariance, both.n_ok
    ([[2.0, 0.0], [0.0, 2.0]], None, 10)
    """

    matrix: np.ndarray
    covariance: np.ndarray | None    # None when no variance was given
    response: np.ndarray    # 2 × n_det: Σ_e (δl_e, δm_e)(v) = response @ v
    n_ok: int

    def merge(self, other: "NormalMatrix") -> "NormalMatrix":
        cov = (None if self.covariance is None or other.covariance is None
               else self.covariance + other.covariance)
        return NormalMatrix(self.matrix + other.matrix, cov,
                            self.response + other.response, self.n_ok + other.n_ok)


def _blocks(n_events: int, per_block_bytes: float, budget: float = 32e6) -> int:
    """Blocks of partial sums, fixed by the data size alone."""
    return int(max(1, min(n_events // 1024, max(1, int(budget // per_block_bytes)))))


def _kernel_inputs(hits, geometry, offsets, used, weights, selection):
    x, y, z, off, use = kernel_arrays(geometry, offsets, used)
    w = np.empty(0) if weights is None else np.ascontiguousarray(weights, dtype=np.float64)
    charge, cores = front_arrays(hits, selection)
    return (hits.event_offsets, hits.detector_index, hits.time_ns, w, x, y, z, off, use,
            selection.kernel_array(), max_hits_per_event(hits), charge, cores)


def operator_products(hits: Hits, geometry: ArrayGeometry, offsets, used, weights,
                      selection: EventSelection, vectors) -> OperatorProducts:
    """One data pass: fit every event with ``offsets`` and apply A to ``vectors``
    (k × n_detectors; entries of unused detectors are ignored).

    One shower on the corners of a square: A is the projector on the saddle
    pattern (1, −1, −1, 1)/2, and an offset of 1 ns on the last detector (its
    times taken 1 ns earlier) turns the fitted l and m by c × 0.05 ns/m:

    >>> geometry = ArrayGeometry.square_grid(2, side=20.0)
    >>> hits = Hits.from_rows([0, 0, 0, 0], [0, 1, 2, 3], np.zeros(4), n_detectors=4)
    >>> out = operator_products(hits, geometry, np.zeros(4), np.ones(4, bool), None,
    ...                         EventSelection(), [0.0, 0.0, 0.0, 1.0])
    >>> out.product.round(6).tolist(), out.diagonal.round(6).tolist(), out.n_ok
    ([[0.25, -0.25, -0.25, 0.25]], [0.25, 0.25, 0.25, 0.25], 1)
    >>> (out.directions / 0.05).round(9).tolist()
    [[0.299792458, 0.299792458]]
    """
    from eascal.kernels import solver as k

    vectors = np.ascontiguousarray(np.atleast_2d(vectors), dtype=np.float64)
    nd = geometry.n_detectors
    nv = vectors.shape[0]
    nb = _blocks(hits.n_events, 8.0 * nd * (nv + 1))
    prod = np.zeros((nb, nv, nd))
    dirs = np.zeros((nb, nv, 2))
    diag = np.zeros((nb, nd))
    n_ok = np.zeros(nb, dtype=np.int64)
    k.apply_operator(*_kernel_inputs(hits, geometry, offsets, used, weights, selection),
                     vectors, prod, dirs, diag, n_ok)
    return OperatorProducts(prod.sum(axis=0), dirs.sum(axis=0), diag.sum(axis=0),
                            int(n_ok.sum()))


def normal_matrix(hits: Hits, geometry: ArrayGeometry, offsets, used, weights,
                  selection: EventSelection, variance=None) -> NormalMatrix:
    """One data pass: A and, with ``variance`` (the variance of one time of
    each detector, ns²), B; dense, n_detectors² each.

    The matrix of :func:`operator_products`' example, whole: p pᵀ/4 with the
    saddle pattern p = (1, −1, −1, 1):

    >>> geometry = ArrayGeometry.square_grid(2, side=20.0)
    >>> hits = Hits.from_rows([0, 0, 0, 0], [0, 1, 2, 3], np.zeros(4), n_detectors=4)
    >>> normal = normal_matrix(hits, geometry, np.zeros(4), np.ones(4, bool), None, EventSelection())
    >>> p = np.array([1.0, -1.0, -1.0, 1.0])
    >>> np.allclose(normal.matrix, np.outer(p, p) / 4), normal.covariance, normal.n_ok
    (True, None, 1)
    """
    from eascal.kernels import solver as k

    nd = geometry.n_detectors
    n_mat = 1 if variance is None else 2
    nb = _blocks(hits.n_events, 8.0 * n_mat * nd * nd, DENSE_BYTES)
    mat = np.zeros((nb, nd, nd))
    cov = np.zeros((nb, nd, nd) if variance is not None else (1, 1, 1))
    response = np.zeros((nb, 2, nd))
    n_ok = np.zeros(nb, dtype=np.int64)
    var = np.empty(0) if variance is None else np.ascontiguousarray(variance, dtype=np.float64)
    rank = spatial_rank(geometry)
    k.accumulate_normal_matrix(*_kernel_inputs(hits, geometry, offsets, used, weights,
                                               selection), var, rank, mat, cov, response, n_ok)
    mat, cov = (_mirror(m[0] if nb == 1 else m.sum(axis=0))[np.ix_(rank, rank)]
                if m.shape[1] == nd else m for m in (mat, cov))
    return NormalMatrix(mat, None if variance is None else cov, response.sum(axis=0),
                        int(n_ok.sum()))


def spatial_rank(geometry: ArrayGeometry) -> np.ndarray:
    """Rank of each detector in a row-by-row order of the array (rows as
    tall as the median nearest-neighbour distance): near detectors get near
    ranks.

    >>> square = ArrayGeometry([0, 1, 2, 3], [10.0, 0.0, 10.0, 0.0], [0.0, 0.0, 10.0, 10.0])
    >>> spatial_rank(square).tolist()          # south row west to east, then the north row
    [1, 0, 3, 2]
    """
    from scipy.spatial import cKDTree

    pts = np.column_stack((geometry.x, geometry.y))
    if len(pts) < 2:
        return np.zeros(len(pts), dtype=np.int64)
    spacing = float(np.median(cKDTree(pts).query(pts, k=2)[0][:, 1])) or 1.0
    row = np.floor((geometry.y - geometry.y.min()) / spacing)
    order = np.lexsort((geometry.x, row))
    rank = np.empty(len(pts), dtype=np.int64)
    rank[order] = np.arange(len(pts))
    return rank


def _mirror(upper):
    """The symmetric matrix of an upper triangle (in place)."""
    diag = np.diag(upper).copy()
    upper += upper.T
    upper[np.diag_indices_from(upper)] = diag
    return upper


# ----------------------------------------------------------------- gauge
