"""Showers drawn, their hits filled on demand: whole, or a chunk of events at a time.

Every simulator of eascal (:func:`eascal.sim.simulation.simulate`, its
realistic showers, :func:`eascal.sim.corsika_showers.simulate_corsika`) first
draws what is per event (the hit counts, so the rows of every event; with a
trigger, which attempts are kept) and then fills the hits. :class:`ShowerDraws`
holds the first part and a kernel call that does the second for any range of
events: every event draws from its own counter-based streams
(:mod:`eascal.kernels.rng`), so events e0 … e1 − 1 filled on their own have
the bits they have in a run filled whole.

- :meth:`ShowerDraws.fill`: events e0 … e1 − 1 into hit columns, as a
  :class:`~eascal.hits.Hits` of views of them;
- :meth:`ShowerDraws.chunks`: all events, a chunk of whole events at a time,
  into columns allocated once (``eascal simulate`` writes them as they come:
  memory bounded by the chunk);
- :meth:`ShowerDraws.truth_events`: the truth of every event, filled as the
  hits are (8 bytes per event and column: kept whole).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from eascal.frame import angles_from_cosines
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.kernels.records import ShowerHits, ShowerTruth

__all__ = ["ShowerDraws", "event_offsets_of", "hit_columns", "truth_event_columns"]


def event_offsets_of(counts: np.ndarray) -> np.ndarray:
    """The rows of events of ``counts`` hits: 0 and their running sum.

    >>> event_offsets_of(np.array([2, 0, 3])).tolist()
    [0, 2, 2, 5]
    """
    event_offsets = np.zeros(counts.size + 1, dtype=np.int64)
    np.cumsum(counts, out=event_offsets[1:])
    return event_offsets


def hit_columns(n_hits: int, shower_hits: bool) -> ShowerHits:
    """Empty hit columns of ``n_hits`` rows: detector index and time, and
    with ``shower_hits`` the charge, particles and noise flag of a
    realistic or CORSIKA shower (None otherwise).

    >>> c = hit_columns(3, False)
    >>> c.detector_index.dtype.name, c.time_ns.shape, c.charge
    ('int32', (3,), None)
    """
    index, time = np.empty(n_hits, dtype=np.int32), np.empty(n_hits)
    if not shower_hits:
        return ShowerHits(index, time, None, None, None)
    return ShowerHits(index, time, np.empty(n_hits), np.empty(n_hits, dtype=np.int64),
                      np.empty(n_hits, dtype=np.bool_))


def truth_event_columns(event_id, timestamp_ns, truth: ShowerTruth,
                        with_core: bool) -> dict[str, np.ndarray]:
    """Columns of ``truth_events.parquet`` (the cores and sizes ``with_core``).

    >>> t = ShowerTruth(*(np.zeros(1) for _ in range(7)))
    >>> list(truth_event_columns(np.arange(1), np.zeros(1, np.int64), t, False))
    ['event_id', 'timestamp_ns', 'theta', 'phi', 'l', 'm', 'n', 't0_ns']
    """
    theta, phi = angles_from_cosines(truth.l, truth.m)
    columns = {"event_id": event_id, "timestamp_ns": timestamp_ns, "theta": theta, "phi": phi,
               "l": truth.l, "m": truth.m, "n": truth.n, "t0_ns": truth.t0}
    if with_core:
        columns.update(core_x=truth.core_x, core_y=truth.core_y, size=truth.size)
    return columns


@dataclass(frozen=True, eq=False)
class ShowerDraws:
    """The showers of a simulation with their hit counts; the hits filled on demand.

    Made by :func:`eascal.sim.simulation.draw_showers` (and the CORSIKA
    simulator); :func:`eascal.sim.simulation.simulate` fills them whole.

    Attributes
    ----------
    geometry : ArrayGeometry
    true_offsets_ns : ndarray
    event_offsets : ndarray of int64
        Rows of every event in the run, n_events + 1 entries.
    event_id, timestamp_ns : ndarray of int64
        Per event.
    truth : ShowerTruth
        Per event, filled by :meth:`fill` for the events it fills (core_x,
        core_y and size None for plane-front showers).
    shower_hits : bool
        Whether the hits have a charge, particles and a noise flag.
    fill_events : callable
        ``fill_events(e0, e1, columns, truth)``: the kernel call that writes
        the hits of events e0 … e1 − 1 into the first rows of ``columns`` (a
        ShowerHits) and their truth into ``truth`` (a ShowerTruth of views of
        rows e0 … e1 − 1).
    n_attempts : int or None
        Showers drawn to get the triggered ones (None without a trigger).

    Examples
    --------
    >>> from eascal.sim.simulation import SimulationConfig, draw_showers
    >>> draws = draw_showers(ArrayGeometry.square_grid(3, side=10.0),
    ...                      SimulationConfig(n_events=5, seed=2))
    >>> [(int(h.event_id[0]), h.n_events, h.n_hits) for h in draws.chunks(20)]
    [(0, 2, 18), (2, 2, 18), (4, 1, 9)]
    """

    geometry: ArrayGeometry
    true_offsets_ns: np.ndarray
    event_offsets: np.ndarray
    event_id: np.ndarray
    timestamp_ns: np.ndarray
    truth: ShowerTruth
    shower_hits: bool
    fill_events: Callable
    n_attempts: int | None = None

    @property
    def n_events(self) -> int:
        return int(self.event_offsets.size - 1)

    @property
    def n_hits(self) -> int:
        return int(self.event_offsets[-1])

    def fill(self, e0: int, e1: int, columns: ShowerHits) -> Hits:
        """Fill the hits of events e0 … e1 − 1 into the first rows of
        ``columns`` (:func:`hit_columns`, at least as many rows as their
        hits) and their truth; the hits as views of ``columns``.

        >>> from eascal.sim.simulation import SimulationConfig, draw_showers
        >>> draws = draw_showers(ArrayGeometry.square_grid(2, side=10.0),
        ...                      SimulationConfig(n_events=3))
        >>> draws.fill(1, 3, hit_columns(8, False)).event_offsets.tolist()
        [0, 4, 8]
        """
        offsets = self.event_offsets[e0:e1 + 1] - self.event_offsets[e0]
        rows = int(offsets[-1])
        if rows > columns.time_ns.size:
            raise ValueError(f"events {e0}:{e1} have {rows} hits, more than the columns' "
                             f"{columns.time_ns.size} rows")
        self.fill_events(e0, e1, columns, ShowerTruth(*(None if a is None else a[e0:e1]
                                                        for a in self.truth)))
        return Hits(offsets, columns.detector_index[:rows], columns.time_ns[:rows],
                    self.event_id[e0:e1],
                    None if columns.charge is None else columns.charge[:rows],
                    self.timestamp_ns[e0:e1])

    def chunk_bounds(self, chunk_hits: int) -> np.ndarray:
        """First event of every chunk and n_events: chunks of whole events of at
        most ``chunk_hits`` hits each (one event alone when it has more).

        >>> from eascal.sim.simulation import SimulationConfig, draw_showers
        >>> draws = draw_showers(ArrayGeometry.square_grid(2, side=10.0),
        ...                      SimulationConfig(n_events=5))
        >>> draws.chunk_bounds(8).tolist(), draws.chunk_bounds(3).tolist()
        ([0, 2, 4, 5], [0, 1, 2, 3, 4, 5])
        """
        if chunk_hits < 1:
            raise ValueError("chunk_hits must be at least 1")
        bounds = [0]
        offsets, ne = self.event_offsets, self.n_events
        while bounds[-1] < ne:
            e0 = bounds[-1]
            # The last event that ends within chunk_hits rows of the chunk's start.
            e1 = int(np.searchsorted(offsets, offsets[e0] + chunk_hits, side="right")) - 1
            bounds.append(min(max(e1, e0 + 1), ne))
        return np.array(bounds, dtype=np.int64)

    def chunks(self, chunk_hits: int, *, buffers: int = 2) -> Iterator[Hits]:
        """The hits of all events, a chunk of whole events at a time
        (:meth:`chunk_bounds`), filled into ``buffers`` sets of columns
        allocated once and used in turn.

        A chunk is a view of those columns: it stays valid while the next
        ``buffers`` − 1 chunks are made (with 2, one chunk may be written
        while the next is filled), then its rows are reused.
        """
        bounds = self.chunk_bounds(chunk_hits)
        rows = int(np.max(self.event_offsets[bounds[1:]] - self.event_offsets[bounds[:-1]],
                          initial=0))
        pool = [hit_columns(rows, self.shower_hits) for _ in range(max(int(buffers), 1))]
        for k in range(bounds.size - 1):
            yield self.fill(int(bounds[k]), int(bounds[k + 1]), pool[k % len(pool)])

    def truth_events(self) -> dict[str, np.ndarray]:
        """Columns of ``truth_events.parquet`` (complete once every event was filled)."""
        return truth_event_columns(self.event_id, self.timestamp_ns, self.truth,
                                   self.truth.size is not None)
