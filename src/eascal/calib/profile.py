"""Learning the front profile P_b(ρ) with the offsets (``front_profile='learn'``).

Every pass of a learning calibration fits the events with the current
profile (:mod:`eascal.kernels.front`) and sums, besides the offsets'
residuals, the normal equations of a change δP of each fine zenith band's
profile (:func:`eascal.kernels.profile.add_profile_sums`): the Gram matrix
of the hat basis projected off each event's own plane fit, and Σ B r. After
the pass, :meth:`ProfileLearning.update` merges the fine bands into the
bands of the profile, solves each band's equations for δP (a Gauss-Newton
step at fixed offsets: the plane fits absorb no part of it) and adds it,
together with the offsets' update of the same pass (Jacobi); the
calibration has converged when neither moves by more than the tolerance, a
node whose step is below its own statistical error counting as still
(:func:`moving_change`).

Gauge: P_b(0) = 0 (node 0 is not solved for). The hat functions sum to 1,
so a constant in P is a shift of every event's t0, which the fits take; no
other change of P is one of the offsets, whose per-detector means the
residual step takes: the cores move from event to event, so ρ_j is not a
function of the detector (tests/test_front_profile.py checks both).

Bands: the fine bands of :data:`eascal.reco.profile.FINE_SEC_EDGES`, merged
from the vertical on until each band has :data:`MIN_BAND_EVENTS` events
(the rest joins the last band), decided once, from the first pass.

Errors: s² (Gᵀ)⁻¹ per band, s² = Σ w r² / (hits − 3 events) of the band.

Learned weights (``front_profile_weights='learned'``): each pass also sums
the delays' variance per node and particle-count class
(:func:`eascal.kernels.profile.add_variance_sums`); :func:`variance_table`
turns them into σ²_c(ρ_k), and the next pass's fits weight each hit by
1/σ²_c(ρ) (:func:`eascal.kernels.profile.learned_weights`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from eascal.kernels.constants import C_M_PER_NS
from eascal.kernels.profile import (PROFILE_EVENTS, PROFILE_HITS, PROFILE_L, PROFILE_LX,
                                    PROFILE_INSIDE, PROFILE_M, PROFILE_MY, PROFILE_R2A, PROFILE_SWR2,
                                    PROFILE_VAR_N, PROFILE_VAR_R2, PROFILE_X, PROFILE_XA,
                                    PROFILE_Y, PROFILE_YA, WEIGHT_CLASSES)
from eascal.reco.profile import FINE_SEC_EDGES, FrontProfile, profile_nodes

#: Events a zenith band of a learned profile needs: with ≳ 10 hits an event
#: and ~10 nodes, ≥ 2·10⁴ hits per node, node errors ≲ σ_t/100.
MIN_BAND_EVENTS = 20_000
#: RMS spread of the cores, in detector spacings, below which the profile is
#: not identifiable (not learned: it stays flat).
MIN_CORE_SPREAD = 1.0
#: A node whose step is below this fraction of its statistical error has
#: stopped moving (:func:`moving_change`): its steps are then its noise.
STILL_NODE_FRACTION = 1.0
#: Nodes whose projected Gram diagonal is below this fraction of the
#: largest in their band are not solved for (no data there): they follow
#: their neighbours (constant extrapolation).
EMPTY_NODE_RTOL = 1e-9
#: Hits (Σ B_k (1 − h)) of the pooled variance of a node that a class's own
#: estimate there is shrunk towards: a class with few hits at a node takes
#: the node's variance over all classes.
VARIANCE_PRIOR_HITS = 10.0


@dataclass(eq=False)
class ProfileLearning:
    """A profile being learned: nodes, fine-band values and, once the first
    pass is in, the bands (runs of fine bands); with the offsets' quadratic
    mode q_j = |r_j − c|²/S² (c the centroid of the detectors, S the last
    node) that its steps solve for too.

    >>> from eascal.geometry import ArrayGeometry
    >>> learning = ProfileLearning.start(ArrayGeometry.square_grid(3, side=30.0))
    >>> learning.nodes.tolist(), learning.values.shape, np.round(learning.quad_mode[:2], 9)
    ([0.0, 10.0, 15.0, 22.5, 33.75], (8, 5), array([0., 0.]))
    """

    nodes: np.ndarray
    values: np.ndarray                 # (fine bands, K)
    quad_mode: tuple                   # (c_x, c_y, 1/S²)
    groups: list | None = None         # fine-band index ranges (start, stop) of each band
    errors: np.ndarray | None = None   # (bands, K)
    changes: list = field(default_factory=list)
    offsets_step: np.ndarray | None = None   # the offsets' step of the latest pass
    identifiable: bool = True          # the cores move enough (cores_move)
    variance: np.ndarray | None = None  # σ²_c(ρ_k), (WEIGHT_CLASSES, K), ns² (variance_table)

    @classmethod
    def start(cls, geometry, used=None) -> "ProfileLearning":
        """A flat profile on :func:`eascal.reco.profile.profile_nodes` of the array."""
        nodes = profile_nodes(geometry, used)
        used = np.ones(geometry.n_detectors, bool) if used is None else used
        cx, cy, _ = geometry.centroid(used)
        # The cores of the direction–core condition: one detector spacing
        # inside the array's bounding box.
        x, y, inset = geometry.x[used], geometry.y[used], nodes[1]
        box = (x.min() + inset, x.max() - inset, y.min() + inset, y.max() - inset)
        return cls(nodes=nodes, values=np.zeros((len(FINE_SEC_EDGES) + 1, nodes.size)),
                   quad_mode=(float(cx), float(cy), float(1.0 / nodes[-1] ** 2),
                              *(float(v) for v in box)))

    def pass_profile(self, weights: str = "unit") -> FrontProfile:
        """The profile of the next pass, on the fine bands, its sums requested;
        with ``weights`` 'learned' also the variance sums and, once a pass
        has measured it, the variance table of the fits' weights."""
        quad = self.quad_mode
        if weights == "learned":
            table = (np.full((WEIGHT_CLASSES, self.nodes.size), np.nan)
                     if self.variance is None else self.variance)
            quad = (*quad, *(float(v) for v in table.ravel()))
        return FrontProfile(self.nodes, self.values, None, FINE_SEC_EDGES, learning=True,
                            quad_mode=quad)

    def quad_pattern(self, geometry) -> np.ndarray:
        """q_j of every detector."""
        cx, cy, inv_s2 = self.quad_mode[:3]
        return ((geometry.x - cx) ** 2 + (geometry.y - cy) ** 2) * inv_s2

    def update(self, stats, relaxation: float = 1.0, *, offsets_mode: bool = True,
               delta=None, condition: str = "residuals") -> tuple[float, float]:
        """Add the step δP of the pass ``stats`` (PassStatistics with profile
        sums) times ``relaxation``; returns the largest |δP| (ns) and the
        step γ of the offsets' mode (offsets += γ q; 0 with ``offsets_mode``
        False: offsets held fixed). ``delta``: the offsets' step of the same
        pass, whose effect on the directions the mode's step takes into
        account; ``condition`` what sets that mode
        (EventSelection.front_profile_mode)."""
        gram, rhs, pstats = stats.profile_gram, stats.profile_rhs, stats.profile_stats
        self.variance = variance_table(stats.profile_tilt)
        if self.groups is None:
            self.groups = band_groups(pstats[:, PROFILE_EVENTS])
            self.identifiable = cores_move(pstats, self.nodes)
        if not self.identifiable:
            # P(ρ_j) would be a function of the detector: the offsets' (flat P).
            self.errors = np.full((len(self.groups), self.nodes.size), np.nan)
            self.changes.append(0.0)
            return 0.0, 0.0
        k = self.nodes.size
        bands = [(gram[a:b].sum(axis=0), rhs[a:b].sum(axis=0)) for a, b in self.groups]
        tilt = None
        if offsets_mode and condition == "residuals":
            tilt = "residuals"
        elif offsets_mode:
            ptilt = stats.profile_tilt
            tilt = direction_core_tilt(pstats, [ptilt[a:b].sum(axis=0) for a, b in self.groups],
                                       stats.profile_detector_tilt, delta)
        steps, gamma, cov = solve_bands(bands, tilt)
        change = 0.0
        errors = np.full((len(self.groups), k), np.nan)
        for g, (a, b) in enumerate(self.groups):
            s = pstats[a:b].sum(axis=0)
            dof = s[PROFILE_HITS] - 3.0 * s[PROFILE_EVENTS]
            s2 = s[PROFILE_SWR2] / dof if dof > 0 else np.nan
            errors[g] = np.sqrt(s2 * cov[g])
            step = relaxation * steps[g]
            change = max(change, moving_change(step, errors[g]))
            self.values[a:b] = self.values[a] + step
        self.errors = errors
        self.changes.append(change)
        return change, relaxation * gamma

    def result(self) -> FrontProfile:
        """The learned profile on its bands, with errors."""
        groups = self.groups or [(0, self.values.shape[0])]
        errors = self.errors if self.errors is not None else np.full(
            (len(groups), self.nodes.size), np.nan)
        edges = [FINE_SEC_EDGES[b - 1] for _, b in groups[:-1]]
        return FrontProfile(self.nodes, self.values[[a for a, _ in groups]], errors, edges)


def moving_change(step, errors) -> float:
    """The largest |step| (ns) of the nodes that still move: a node whose
    step is below :data:`STILL_NODE_FRACTION` of its own statistical error
    is still: iterating on would only move it within its noise. On CORSIKA
    fronts the outermost node (few hits, delays of ~100 ns spread) jumps by
    up to its error from pass to pass for as long as one lets it, after the
    offsets have stopped (docs/method.md §10). Nodes without an error (NaN)
    count with their whole step.

    >>> moving_change(np.array([0.0, 0.05, 0.2]), np.array([0.0, 0.1, 0.1]))
    0.2
    >>> moving_change(np.array([0.0, 0.05, 0.09]), np.array([0.0, 0.1, np.nan]))
    0.09
    >>> moving_change(np.array([0.0, 0.05, 0.09]), np.array([0.0, 0.1, 0.1]))
    0.0
    """
    step = np.abs(np.asarray(step, dtype=np.float64))
    still = np.isfinite(errors) & (step < STILL_NODE_FRACTION * np.asarray(errors))
    return float(np.max(np.where(still, 0.0, step), initial=0.0))


def variance_table(ptilt):
    """σ²_c(ρ_k) (WEIGHT_CLASSES, K) from the variance sums of the bands'
    ``ptilt`` (PassSums.profile_tilt summed over its blocks, (bands, K + 1,
    PROFILE_TILT)), pooled over the bands: Σ B_k r² / Σ B_k (1 − h) of each
    class and node, shrunk towards the node's pooled value by
    :data:`VARIANCE_PRIOR_HITS`; a node without hits takes its nearest
    neighbour's (below first); never below the smallest pooled value, so
    that no hit weighs without bound. None without sums.

    >>> from eascal.kernels.profile import PROFILE_TILT
    >>> t = np.zeros((1, 4, PROFILE_TILT))
    >>> t[0, :3, PROFILE_VAR_R2] = [10.0, 40.0, 0.0]; t[0, :3, PROFILE_VAR_N] = [10, 10, 0]
    >>> t[0, :3, PROFILE_VAR_R2 + 1] = [2.0, 80.0, 0.0]; t[0, :3, PROFILE_VAR_N + 1] = [2, 990, 0]
    >>> variance_table(t)[:2].round(2).tolist()
    [[1.0, 2.06, 0.12], [1.0, 0.12, 0.12]]
    """
    ptilt = np.asarray(ptilt, dtype=np.float64)
    if ptilt.size == 0 or ptilt.shape[-1] <= PROFILE_VAR_N:
        return None
    sums = ptilt.sum(axis=0)[:-1]                      # (K, columns): the mode's row off
    r2 = sums[:, PROFILE_VAR_R2:PROFILE_VAR_R2 + WEIGHT_CLASSES].T
    n = sums[:, PROFILE_VAR_N:PROFILE_VAR_N + WEIGHT_CLASSES].T
    n_node = n.sum(axis=0)
    filled = np.flatnonzero(n_node > 0)
    if filled.size == 0:
        return None
    pooled = np.full(n_node.size, np.nan)
    pooled[filled] = r2.sum(axis=0)[filled] / n_node[filled]
    floor = float(np.min(pooled[filled]))
    # Nodes without hits: the nearest filled node's value (below first).
    nearest = filled[np.clip(np.searchsorted(filled, np.arange(n_node.size), side="right") - 1,
                             0, None)]
    pooled = pooled[nearest]
    table = (r2 + VARIANCE_PRIOR_HITS * pooled) / (n + VARIANCE_PRIOR_HITS)
    table[:, n_node == 0] = pooled[n_node == 0]
    return np.maximum(table, max(floor, 1e-300))


def direction_core_tilt(pstats, ptilt, detector_tilt=None, delta=None) -> tuple[float, list]:
    """T = Σ_e (l_e − l̄)(X_e − X̄) + (m_e − m̄)(Y_e − Ȳ) over every band's events
    (means over all of them) and, per band, its response to each column
    (a step δ of column k subtracted from the times moves T by τ_k δ); with
    ``detector_tilt`` and ``delta``, T after the offsets' step ``delta``.

    >>> stats = np.zeros((1, 11)); stats[0, :2] = 2; stats[0, 4:] = [1.0, 0, 0, 0, 0, 0, 2]
    >>> tilt = np.zeros((1, 3, 4)); tilt[0, 2] = [2.0, 0.0, 0.0, 0.0]
    >>> t, tau = direction_core_tilt(stats, tilt)
    >>> t, (tau[0] / C_M_PER_NS).tolist()
    (1.0, [0.0, 0.0, 2.0])
    """
    total = pstats.sum(axis=0)
    n = max(total[PROFILE_INSIDE], 1.0)
    xbar, ybar = total[PROFILE_X] / n, total[PROFILE_Y] / n
    t = (total[PROFILE_LX] - total[PROFILE_L] * xbar + total[PROFILE_MY]
         - total[PROFILE_M] * ybar)
    def response(tl):
        return C_M_PER_NS * (tl[..., 0] - xbar * tl[..., 1] + tl[..., 2] - ybar * tl[..., 3])

    if delta is not None:
        t += float(response(detector_tilt) @ delta)
    return float(t), [response(tl) for tl in ptilt]


def solve_bands(bands, tilt=None) -> tuple[list, float, list]:
    """The joint step of every band's profile and the offsets' mode γ shared
    by them: ``bands`` holds each band's (Gram, rhs) over K nodes + the mode
    (column K), ``tilt`` = (T, [τ per band]) of :func:`direction_core_tilt`,
    whose condition T + Σ τ·step = 0 (the directions do not follow the
    cores) takes the mode's row; None: the offsets are fixed (γ = 0).
    Node 0 is fixed (P(0) = 0); nodes without data (diagonal below
    :data:`EMPTY_NODE_RTOL` of the band's largest) take the step of their
    nearest solved neighbour below (constant extrapolation). Returns the
    steps (K per band), γ, and the variances of the unit-variance steps at
    fixed γ (K per band, NaN where not solved).

    >>> g = np.array([[1.0, 0.5, 0.0, 0.0], [0.5, 2.0, 0.5, 0.0], [0.0, 0.5, 1.0, 0.0],
    ...               [0.0, 0.0, 0.0, 0.0]])
    >>> steps, gamma, var = solve_bands([(g, np.array([0.0, 1.0, 0.5, 0.0]))])
    >>> steps[0].round(3).tolist(), gamma, var[0].round(3).tolist()
    ([0.0, 0.429, 0.286], 0.0, [0.0, 0.571, 1.143])
    """
    k = bands[0][1].size - 1
    index = []
    for gram, _ in bands:
        diag = np.diag(gram)[:k]
        active = np.zeros(k, bool)
        active[1:] = diag[1:] > EMPTY_NODE_RTOL * max(float(diag.max()), 1e-300)
        index.append(np.flatnonzero(active))
    n = sum(i.size for i in index)
    big = np.zeros((n + 1, n + 1))
    vec = np.zeros(n + 1)
    at = 0
    for b, ((gram, rhs), idx) in enumerate(zip(bands, index)):
        sl = slice(at, at + idx.size)
        big[sl, sl] = gram[np.ix_(idx, idx)]
        vec[sl] = rhs[idx]
        if tilt is not None:
            big[sl, n] = gram[idx, k]
        if tilt == "residuals":
            big[n, sl] = gram[k, idx]
            big[n, n] += gram[k, k]
            vec[n] += rhs[k]
        elif tilt is not None:
            big[n, sl] = tilt[1][b][idx]
            big[n, n] += tilt[1][b][k]
        at += idx.size
    if tilt is None or big[n, n] == 0.0:
        big[n, :] = big[:, n] = 0.0
        big[n, n] = 1.0
    elif tilt != "residuals":
        vec[n] = -tilt[0]
    try:
        solution = np.linalg.solve(big, vec)
    except np.linalg.LinAlgError:
        solution = np.linalg.lstsq(big, vec, rcond=None)[0]
    steps, variances = [], []
    at = 0
    for (gram, _), idx in zip(bands, index):
        step = np.zeros(k)
        var = np.full(k, np.nan)
        var[0] = 0.0
        if idx.size:
            step[idx] = solution[at:at + idx.size]
            sub = gram[np.ix_(idx, idx)]
            var[idx] = np.diag(np.linalg.pinv(sub))
        for i in range(1, k):
            if i not in idx:
                step[i] = step[i - 1]
        steps.append(step)
        variances.append(var)
        at += idx.size
    return steps, float(solution[n]) if tilt is not None else 0.0, variances


def cores_move(pstats, nodes) -> bool:
    """Whether the events' cores spread over at least :data:`MIN_CORE_SPREAD`
    of the first node (the detector spacing): with a core that does not move
    (every detector hit in every event: the centroid is the array's), ρ_j is
    a function of the detector and P(ρ_j) one of the offsets.

    >>> stats = np.zeros((1, 14)); stats[0, 0] = 10; stats[0, 13] = 10 * 4.0 ** 2
    >>> cores_move(stats, np.array([0.0, 10.0])), cores_move(stats, np.array([0.0, 3.0]))
    (False, True)
    """
    total = pstats.sum(axis=0)
    n = max(total[PROFILE_EVENTS], 1.0)
    spread2 = (total[PROFILE_R2A] / n - (total[PROFILE_XA] / n) ** 2
               - (total[PROFILE_YA] / n) ** 2)
    return bool(spread2 >= (MIN_CORE_SPREAD * nodes[1]) ** 2)


def band_groups(events) -> list[tuple[int, int]]:
    """Runs of fine bands with at least :data:`MIN_BAND_EVENTS` events each,
    from the vertical on; a short remainder joins the last run.

    >>> band_groups([30_000, 5_000, 20_000, 10_000, 15_000, 0, 0, 0])
    [(0, 1), (1, 3), (3, 8)]
    >>> band_groups([1_000] * 8)
    [(0, 8)]
    """
    groups, start, total = [], 0, 0.0
    for i, n in enumerate(events):
        total += n
        if total >= MIN_BAND_EVENTS:
            groups.append((start, i + 1))
            start, total = i + 1, 0.0
    if start < len(events):
        if groups and total < MIN_BAND_EVENTS:
            groups[-1] = (groups[-1][0], len(events))
        else:
            groups.append((start, len(events)))
    return groups


def offsets_mode(geometry, used, learning: ProfileLearning) -> np.ndarray:
    """q_j of the used detectors less its constant and plane parts (the
    gauge's and the CP step's), 0 elsewhere: the one mode of the offsets
    that the profile's step, not the residual step, moves.

    >>> from eascal.geometry import ArrayGeometry
    >>> g = ArrayGeometry.square_grid(3, side=30.0)
    >>> q = offsets_mode(g, np.ones(9, bool), ProfileLearning.start(g))
    >>> round(float(q.sum()), 12), q.round(3).tolist()[:3]
    (0.0, [0.059, -0.029, 0.059])
    """
    q = learning.quad_pattern(geometry)
    design = np.column_stack([np.ones(int(used.sum())), geometry.x[used], geometry.y[used]])
    coef, *_ = np.linalg.lstsq(design, q[used], rcond=None)
    out = np.zeros(geometry.n_detectors)
    out[used] = q[used] - design @ coef
    return out


def without_offsets_mode(delta, mode) -> np.ndarray:
    """``delta`` less its component along ``mode`` (:func:`offsets_mode`).

    >>> without_offsets_mode(np.array([1.0, 2.0]), np.array([1.0, -1.0])).tolist()
    [1.5, 1.5]
    """
    norm = float(mode @ mode)
    return delta if norm == 0.0 else delta - mode * (float(mode @ delta) / norm)


def learning_selection(selection, learning: ProfileLearning):
    """``selection`` with the profile of ``learning``'s next pass."""
    return replace(selection,
                   front_profile=learning.pass_profile(selection.front_profile_weights))


def learn_profile(source, geometry, offsets, used, weights, selection, *, tolerance_ns=0.01,
                  max_passes=30, shape="flat") -> tuple[FrontProfile, int, bool]:
    """Learn the profile at fixed offsets (``eascal reconstruct --front-profile
    learn``): passes until no node moves by more than ``tolerance_ns``.
    Returns (profile, passes, converged).

    >>> from eascal import ArrayGeometry, SimulationConfig, simulate
    >>> from eascal.reco.selection import EventSelection
    >>> from eascal.sources import as_source
    >>> geometry = ArrayGeometry.square_grid(4, side=30.0)
    >>> sim = simulate(geometry, SimulationConfig(n_events=2_000, jitter_ns=0.5, seed=3))
    >>> p, passes, ok = learn_profile(as_source(sim.hits), geometry, sim.true_offsets_ns,
    ...                               np.ones(16, bool), None, EventSelection())
    >>> solved = p.error_ns > 0                 # node 0 is the gauge, beyond the array no data
    >>> ok, p.n_bands, bool(np.all(np.abs(p.delay_ns[solved]) < 3 * p.error_ns[solved]))
    (True, 1, True)
    """
    learning = ProfileLearning.start(geometry, used)
    offsets = np.where(used, np.nan_to_num(offsets), 0.0)
    for passes in range(1, max_passes + 1):
        stats = source.run_pass(geometry, offsets, used, weights,
                                learning_selection(selection, learning), shape)
        change, _ = learning.update(stats, offsets_mode=False)
        if change < tolerance_ns:
            return learning.result(), passes, True
    return learning.result(), max_passes, False
