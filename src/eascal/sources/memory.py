"""Passes over hits held in memory: the pass source of ``calibrate(hits, ...)``."""

from __future__ import annotations

import numpy as np

from eascal.hits import Hits
from eascal.reco.reconstruction import hit_weights

__all__ = ["MemorySource"]


class MemorySource:
    """Passes over hits held in memory (a :class:`~eascal.sources.PassSource`).

    Keeps the per-event status and directions of the latest pass (in
    buffers reused from pass to pass), which the plots of a calibration
    use, and the per-hit weights of each mode, computed once.

    Parameters
    ----------
    hits : Hits

    Examples
    --------
    A vertical shower: every detector of a 3 × 3 grid hit at the same time.

    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.reco.selection import EventSelection
    >>> geometry = ArrayGeometry.square_grid(3, side=30.0)
    >>> hits = Hits(np.array([0, 9]), np.arange(9, dtype=np.int32), np.zeros(9), np.array([1]))
    >>> stats = MemorySource(hits).run_pass(geometry, np.zeros(9), np.ones(9, bool), None,
    ...                                     EventSelection(), "flat")
    >>> stats.count, stats.ok
    (array([1, 1, 1, 1, 1, 1, 1, 1, 1]), array([ True]))
    """

    def __init__(self, hits: Hits):
        self.hits = hits
        self._weights = {}
        ne = hits.n_events
        self._buffers = (np.empty(ne, dtype=np.int8), np.empty(ne), np.empty(ne))

    def weights(self, mode):
        """The per-hit weights of ``mode`` (None: unit weights), computed once."""
        if mode is None:
            return None
        if mode not in self._weights:
            self._weights[mode] = hit_weights(self.hits, mode)
        return self._weights[mode]

    def check(self, geometry, config) -> None:
        """Fail early on what every pass would fail on."""
        self.weights(config.weights)

    def run_pass(self, geometry, offsets, used, weights, selection, shape, vectors=None):
        from eascal.reco.passes import calibration_pass

        return calibration_pass(self.hits, geometry, offsets, used, self.weights(weights),
                                self._buffers, selection, shape, vectors)

    def apply_operator(self, geometry, offsets, used, weights, selection, vectors):
        from eascal.reco.normal import operator_products

        return operator_products(self.hits, geometry, offsets, used, self.weights(weights),
                                 selection, vectors)

    def normal_matrix(self, geometry, offsets, used, weights, selection, variance):
        from eascal.reco.normal import normal_matrix

        return normal_matrix(self.hits, geometry, offsets, used, self.weights(weights),
                             selection, variance)
