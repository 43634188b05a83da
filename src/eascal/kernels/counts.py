"""Hits per detector, counted in parallel without a copy of the index.

``np.bincount`` of an int32 detector index first converts it to intp: for
the paper's 10⁸ hits an 800 MB temporary whose first touch costs ~0.5 s on
this VM, more than the count itself. :func:`detector_hit_counts` counts in
place, one row of partial counts per block of hits (integers: the same
result for any number of threads).
"""

import numpy as np
from numba import njit, prange

#: Hits per block of the partial counts.
_BLOCK_HITS = 1 << 20


@njit(parallel=True, cache=True)
def detector_hit_counts(detector_index, n_detectors):
    """(counts, n_outside): the hits of each detector 0 … ``n_detectors`` − 1,
    and how many indices lie outside that range (not counted).

    >>> counts, outside = detector_hit_counts(np.array([0, 2, 2, 5, -1], np.int32), 3)
    >>> counts.tolist(), outside
    ([1, 0, 2], 2)
    """
    n = detector_index.size
    n_blocks = max(1, (n + _BLOCK_HITS - 1) // _BLOCK_HITS)
    partial = np.zeros((n_blocks, n_detectors + 1), dtype=np.int64)
    for b in prange(n_blocks):
        row = partial[b]
        for h in range(b * _BLOCK_HITS, min(n, (b + 1) * _BLOCK_HITS)):
            d = detector_index[h]
            if d < 0 or d >= n_detectors:
                row[n_detectors] += 1
            else:
                row[d] += 1
    totals = partial.sum(axis=0)
    return totals[:n_detectors].copy(), totals[n_detectors]
