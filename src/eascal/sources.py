"""Where the passes of a calibration read their hits.

:func:`eascal.calibration.calibrate` sees the data only through passes: fit
every event with the current offsets and return a
:class:`~eascal.calibration.PassStatistics` — per-detector residual sums and
the sufficient statistics of the directions, which add over disjoint sets of
events. A *pass source* runs them:

- :class:`MemorySource`: hits in memory (a :class:`~eascal.hits.Hits`; what
  ``calibrate(hits, ...)`` uses). Keeps the per-event directions for plots.
- :class:`ParquetSource`: a Parquet dataset read again on every pass, in
  chunks of whole events, memory bounded by the chunk size (out-of-core).
- :class:`eascal.distributed.DaskSource`: the partitions of a dataset on a
  ``dask.distributed`` cluster, reduced on the client.

All give the same offsets to rounding (tests/test_sources.py).
"""

from __future__ import annotations

import numpy as np

from .hits import Hits
from .reconstruction import hit_weights


def as_source(data):
    """A pass source for ``data``: itself if it is one, a MemorySource for Hits."""
    if isinstance(data, Hits):
        return MemorySource(data)
    if hasattr(data, "run_pass"):
        return data
    raise TypeError(f"cannot calibrate {type(data).__name__}: need Hits or a pass source")


class MemorySource:
    """Passes over hits held in memory."""

    def __init__(self, hits: Hits):
        self.hits = hits
        self._weights = {}
        ne = hits.n_events
        self._buffers = (np.empty(ne, dtype=np.int8), np.empty(ne), np.empty(ne))

    def weights(self, mode):
        if mode is None:
            return None
        if mode not in self._weights:
            self._weights[mode] = hit_weights(self.hits, mode)
        return self._weights[mode]

    def check(self, geometry, config) -> None:
        """Fail early on what every pass would fail on."""
        self.weights(config.weights)

    def run_pass(self, geometry, offsets, used, weights, selection, shape):
        from .calibration import calibration_pass

        return calibration_pass(self.hits, geometry, offsets, used, self.weights(weights),
                                self._buffers, selection, shape)
