"""The multiplicity trigger of the shower simulators: which attempts are events.

Both realistic simulators (eascal.sim.simulation, eascal.sim.corsika_showers)
draw showers as numbered attempts, each from its own random streams, and
keep the first ``n_events`` with at least ``trigger_hits`` hits. A count
pass over batches of attempts finds them; the batches are sized by the
trigger efficiency measured so far, so that the kept attempts, and hence
the events, do not depend on the batches.
"""

from __future__ import annotations

import numpy as np

from eascal.errors import InputError
from eascal import textformat

#: Largest batch of the count pass (its per-attempt arrays are 16 B a shower).
MAX_BATCH = 1 << 22


def triggered_attempts(count, n_events: int, trigger_hits: int, max_tries: int,
                       no_trigger: str):
    """(attempts, hit counts, attempts drawn): the first ``n_events`` attempts
    whose trigger count reaches ``trigger_hits``, in attempt order.

    ``count(attempt0, batch)`` returns, for the attempts attempt0 …
    attempt0 + batch − 1, the hits the trigger counts and the hits the event
    will have (int64 arrays; the same array when every hit counts). When no
    attempt has triggered after ``max_tries``, InputError with
    ``no_trigger`` (formatted with ``tries``).

    >>> def count(a0, batch):
    ...     hits = (np.arange(a0, a0 + batch) % 3).astype(np.int64)   # 0, 1, 2, 0, …
    ...     return hits, hits
    >>> attempts, counts, drawn = triggered_attempts(count, 4, 2, 10**6, "none in {tries}")
    >>> attempts.tolist(), counts.tolist(), drawn
    ([2, 5, 8, 11], [2, 2, 2, 2], 12)
    """
    ne = int(n_events)
    kept, kept_counts = [], []
    n_kept = attempt0 = n_attempts = 0
    batch = min(ne + 1024, 1 << 16)  # a pilot batch measures the efficiency
    while n_kept < ne:
        trigger_counts, hit_counts = count(attempt0, batch)
        triggered = np.flatnonzero(trigger_counts >= trigger_hits)[: ne - n_kept]
        kept.append(attempt0 + triggered)
        kept_counts.append(hit_counts[triggered])
        n_kept += triggered.size
        n_attempts = attempt0 + (int(triggered[-1]) + 1 if n_kept == ne else batch)
        attempt0 += batch
        if n_kept == 0 and attempt0 >= max_tries:
            raise InputError(no_trigger.format(tries=textformat.count(attempt0)))
        efficiency = max(n_kept, 1) / attempt0
        batch = int(min(max(1.1 * (ne - n_kept) / efficiency + 1024, 4096), MAX_BATCH))
    return np.concatenate(kept).astype(np.int64), np.concatenate(kept_counts), n_attempts
