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
calibration has converged when neither moves by more than the tolerance.

Gauge: P_b(0) = 0 (node 0 is not solved for). The hat functions sum to 1,
so a constant in P is a shift of every event's t0, which the fits take; no
other change of P is one of the offsets, whose per-detector means the
residual step takes: the cores move from event to event, so ρ_j is not a
function of the detector (tests/test_front_profile.py checks both).

Bands: the fine bands of :data:`eascal.reco.profile.FINE_SEC_EDGES`, merged
from the vertical on until each band has :data:`MIN_BAND_EVENTS` events
(the rest joins the last band), decided once, from the first pass.

Errors: s² (Gᵀ)⁻¹ per band, s² = Σ w r² / (hits − 3 events) of the band.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from eascal.kernels.profile import PROFILE_EVENTS, PROFILE_HITS, PROFILE_SWR2
from eascal.reco.profile import FINE_SEC_EDGES, FrontProfile, profile_nodes

#: Events a zenith band of a learned profile needs: with ≳ 10 hits an event
#: and ~10 nodes, ≥ 2·10⁴ hits per node, node errors ≲ σ_t/100.
MIN_BAND_EVENTS = 20_000
#: Nodes whose projected Gram diagonal is below this fraction of the
#: largest in their band are not solved for (no data there): they follow
#: their neighbours (constant extrapolation).
EMPTY_NODE_RTOL = 1e-9


@dataclass(eq=False)
class ProfileLearning:
    """A profile being learned: nodes, fine-band values and, once the first
    pass is in, the bands (runs of fine bands).

    >>> from eascal.geometry import ArrayGeometry
    >>> learning = ProfileLearning.start(ArrayGeometry.square_grid(3, side=20.0))
    >>> learning.nodes.tolist(), learning.values.shape
    ([0.0, 10.0, 15.0, 22.5, 33.75], (8, 5))
    """

    nodes: np.ndarray
    values: np.ndarray                 # (fine bands, K)
    groups: list | None = None         # fine-band index ranges (start, stop) of each band
    errors: np.ndarray | None = None   # (bands, K)
    changes: list = field(default_factory=list)

    @classmethod
    def start(cls, geometry, used=None) -> "ProfileLearning":
        """A flat profile on :func:`eascal.reco.profile.profile_nodes` of the array."""
        nodes = profile_nodes(geometry, used)
        return cls(nodes=nodes, values=np.zeros((len(FINE_SEC_EDGES) + 1, nodes.size)))

    def pass_profile(self) -> FrontProfile:
        """The profile of the next pass, on the fine bands, its sums requested."""
        return FrontProfile(self.nodes, self.values, None, FINE_SEC_EDGES, learning=True)

    def update(self, stats, relaxation: float = 1.0) -> float:
        """Add the step δP of the pass ``stats`` (PassStatistics with profile
        sums) times ``relaxation``; returns the largest |change| (ns)."""
        gram, rhs, pstats = stats.profile_gram, stats.profile_rhs, stats.profile_stats
        if self.groups is None:
            self.groups = band_groups(pstats[:, PROFILE_EVENTS])
        k = self.nodes.size
        change = 0.0
        errors = np.full((len(self.groups), k), np.nan)
        for g, (a, b) in enumerate(self.groups):
            step, cov = solve_band(gram[a:b].sum(axis=0), rhs[a:b].sum(axis=0))
            s = pstats[a:b].sum(axis=0)
            dof = s[PROFILE_HITS] - 3.0 * s[PROFILE_EVENTS]
            s2 = s[PROFILE_SWR2] / dof if dof > 0 else np.nan
            errors[g] = np.sqrt(s2 * np.diag(cov))
            new = self.values[a] + relaxation * step
            change = max(change, float(np.max(np.abs(new - self.values[a]))))
            self.values[a:b] = new
        self.errors = errors
        self.changes.append(change)
        return change

    def result(self) -> FrontProfile:
        """The learned profile on its bands, with errors."""
        groups = self.groups or [(0, self.values.shape[0])]
        errors = self.errors if self.errors is not None else np.full(
            (len(groups), self.nodes.size), np.nan)
        edges = [FINE_SEC_EDGES[b - 1] for _, b in groups[:-1]]
        return FrontProfile(self.nodes, self.values[[a for a, _ in groups]], errors, edges)


def band_groups(events) -> list[tuple[int, int]]:
    """Runs of fine bands with at least :data:`MIN_BAND_EVENTS` events each,
    from the vertical on; a short remainder joins the last run.

    >>> band_groups([30_000, 5_000, 20_000, 10_000, 5_000, 0, 0, 0])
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


def solve_band(gram, rhs) -> tuple[np.ndarray, np.ndarray]:
    """δP of one band from its normal equations, P(0) fixed: (step, G⁻¹),
    both over all K nodes, 0 at node 0 and NaN in G⁻¹ for the nodes without
    data, whose step is their nearest solved neighbour's below (constant
    extrapolation beyond the data).

    >>> g = np.array([[1.0, 0.5, 0.0], [0.5, 2.0, 0.5], [0.0, 0.5, 1.0]])
    >>> step, cov = solve_band(g, np.array([0.0, 1.0, 0.5]))
    >>> step.round(3).tolist(), np.isnan(cov[0, 0])
    ([0.0, 0.4, 0.3], True)
    """
    k = rhs.size
    diag = np.diag(gram)
    active = np.zeros(k, bool)
    active[1:] = diag[1:] > EMPTY_NODE_RTOL * max(float(diag.max()), 1e-300)
    step = np.zeros(k)
    cov = np.full((k, k), np.nan)
    idx = np.flatnonzero(active)
    if idx.size:
        sub = gram[np.ix_(idx, idx)]
        try:
            inv = np.linalg.inv(sub)
        except np.linalg.LinAlgError:
            inv = np.linalg.pinv(sub)
        step[idx] = inv @ rhs[idx]
        cov[np.ix_(idx, idx)] = inv
    for i in range(1, k):
        if not active[i]:
            step[i] = step[i - 1]
    return step, cov


def learning_selection(selection, learning: ProfileLearning):
    """``selection`` with the profile of ``learning``'s next pass."""
    return replace(selection, front_profile=learning.pass_profile())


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
    >>> p, passes, ok = learn_profile(as_source(sim.hits), geometry, np.zeros(16),
    ...                               np.ones(16, bool), None, EventSelection())
    >>> ok, p.n_bands, bool(np.all(np.abs(p.delay_ns) < 5 * np.nan_to_num(p.error_ns) + 1e-12))
    (True, 1, True)
    """
    learning = ProfileLearning.start(geometry, used)
    offsets = np.where(used, np.nan_to_num(offsets), 0.0)
    for passes in range(1, max_passes + 1):
        stats = source.run_pass(geometry, offsets, used, weights,
                                learning_selection(selection, learning), shape)
        if learning.update(stats) < tolerance_ns:
            return learning.result(), passes, True
    return learning.result(), max_passes, False
