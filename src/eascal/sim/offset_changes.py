"""Detector offsets that change in time: jumps and drifts of a simulated run.

Real offsets drift (temperature, ageing) and jump (a cable or a board
swapped); :class:`OffsetChanges` puts both into a simulation so that the
windows and the jump detection of ``eascal calibrate --window`` can be tried
on data whose truth is known. The offset of detector j at time t is

    Δ_j(t) = Δ_j(t_s) + s_j (t − t_s)/1 d + Σ_k a_k [t ≥ T_k, j ∈ D_k],

t_s the start of the run (``SimulationConfig.start_time_ns``), Δ_j(t_s) the
offsets the simulation draws (``truth_offsets.csv``), s_j the drift slopes and
(T_k, D_k, a_k) the jumps. The slopes are per detector: Gaussian with RMS
``drift_ns_per_day``, from a stream of their own (seed, 0xD21F7), since a slope
common to all detectors is invisible to a calibration that fixes only
differences of offsets. :func:`apply_offset_changes` adds Δ_j(t) − Δ_j(t_s) to
the time of every hit, t the timestamp of its event: the hits carry the offset
as it was when the shower came.

A calibration of the whole run measures, for each detector, the mean of its
offset over its hits, not the offset at the start: :func:`run_mean_changes`
is that mean of Δ_j(t) − Δ_j(t_s), written as ``run_mean`` rows of
``truth_offset_changes.csv`` and added to the start offsets by
:func:`read_run_mean_changes` where ``calibrate --truth`` compares.
:class:`RunOffsetChanges` does both a chunk of events at a time, with the same
bits (``eascal simulate`` writes the hits as they are made).
"""

from __future__ import annotations

import csv
import dataclasses
import re
from dataclasses import dataclass

import numpy as np

from eascal.errors import InputError

__all__ = ["NS_PER_DAY", "CHANGE_COLUMNS", "RUN_MEAN", "OffsetJump", "OffsetChanges",
           "parse_offset_jump", "offset_change_ns", "RunOffsetChanges", "apply_offset_changes",
           "run_mean_changes", "write_offset_changes", "read_run_mean_changes"]

#: Nanoseconds in a day: the unit of time of the drift slopes.
NS_PER_DAY = 86_400 * 10**9

#: Columns of ``truth_offset_changes.csv``, one row per jump and detector, one
#: per drifting detector and one run mean per detector (docs/conventions.md §5).
CHANGE_COLUMNS = ("kind", "detector_id", "time_ns", "delta_ns", "drift_ns_per_day")
#: ``kind`` of the rows whose ``delta_ns`` is the mean change over the
#: detector's hits of the run (:func:`run_mean_changes`).
RUN_MEAN = "run_mean"


@dataclass(frozen=True)
class OffsetJump:
    """The offsets of ``detectors`` (ids; None: all) change by ``delta_ns``
    at ``time_ns`` (int ns since the Unix epoch) and stay changed.

    >>> OffsetJump(10, (1, 2), 2.0).detectors
    (1, 2)
    """

    time_ns: int
    detectors: tuple | None
    delta_ns: float

    def __post_init__(self):
        if self.detectors is not None:
            object.__setattr__(self, "detectors", tuple(int(d) for d in self.detectors))
        if not np.isfinite(self.delta_ns):
            raise InputError(f"offset jump {self.delta_ns}: the size must be finite")


@dataclass(frozen=True)
class OffsetChanges:
    """Jumps and drifts of the offsets in time (see the module).

    Parameters
    ----------
    jumps : tuple of OffsetJump
    drift_ns_per_day : float
        RMS of the per-detector drift slopes, ns per day (0: no drift).

    >>> OffsetChanges().active, OffsetChanges(drift_ns_per_day=1.0).active
    (False, True)
    """

    jumps: tuple = ()
    drift_ns_per_day: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "jumps", tuple(self.jumps))
        if not (np.isfinite(self.drift_ns_per_day) and self.drift_ns_per_day >= 0):
            raise InputError("the offset drift must be a finite number >= 0 (ns per day)")

    @property
    def active(self) -> bool:
        """Whether the offsets change at all."""
        return bool(self.jumps) or self.drift_ns_per_day > 0

    def slopes(self, n_detectors: int, seed: int) -> np.ndarray:
        """The drift slope s_j of every detector, ns per day (seeded).

        >>> s = OffsetChanges(drift_ns_per_day=2.0).slopes(20_000, seed=1)
        >>> round(float(s.std()), 1), OffsetChanges().slopes(2, seed=1).tolist()
        (2.0, [0.0, 0.0])
        """
        if self.drift_ns_per_day == 0:
            return np.zeros(n_detectors)
        return np.random.default_rng([seed, 0xD21F7]).normal(0.0, self.drift_ns_per_day,
                                                             n_detectors)

    def jump_masks(self, detector_id) -> list[np.ndarray]:
        """Per jump, which detectors (by index) it moves.

        Raises
        ------
        InputError
            For a jump naming a detector the geometry lacks.

        >>> OffsetChanges((OffsetJump(0, (5,), 1.0),)).jump_masks(np.array([4, 5]))[0].tolist()
        [False, True]
        """
        ids = np.asarray(detector_id)
        masks = []
        for jump in self.jumps:
            if jump.detectors is None:
                masks.append(np.ones(ids.size, dtype=bool))
                continue
            unknown = sorted(set(jump.detectors) - set(ids.tolist()))
            if unknown:
                raise InputError(f"--offset-jump: detector {unknown[0]} is not in the geometry")
            masks.append(np.isin(ids, jump.detectors))
        return masks

    def to_dict(self) -> dict:
        """The changes as plain values, for the run id."""
        return {"jumps": [dataclasses.asdict(j) for j in self.jumps],
                "drift_ns_per_day": float(self.drift_ns_per_day)}


def parse_offset_jump(text: str, parse_time) -> OffsetJump:
    """``T:DETECTORS:NS`` of ``--offset-jump``: a time (``parse_time`` turns
    it into int ns), a comma list of detector ids and ranges ``3-7`` or
    ``all``, and the size in ns. The time may hold colons (ISO 8601): the
    last two fields are split off from the right.

    >>> from eascal.calib.windows import parse_time_ns
    >>> parse_offset_jump("2026-01-01T01:30:00Z:0,3-5:2.5", parse_time_ns)
    OffsetJump(time_ns=1767231000000000000, detectors=(0, 3, 4, 5), delta_ns=2.5)
    >>> parse_offset_jump("10:all:-1", parse_time_ns).detectors is None
    True
    >>> parse_offset_jump("10:4-2:1", parse_time_ns)
    Traceback (most recent call last):
    eascal.errors.InputError: --offset-jump '10:4-2:1': not T:DETECTORS:NS (DETECTORS ids, ranges like 3-7, or all)
    """
    bad = InputError(f"--offset-jump '{text}': not T:DETECTORS:NS (DETECTORS ids, ranges "
                     "like 3-7, or all)")
    parts = text.rsplit(":", 2)
    if len(parts) != 3:
        raise bad
    when, which, size = parts
    try:
        delta = float(size)
    except ValueError:
        raise bad from None
    if not np.isfinite(delta):
        raise bad
    if which.strip() == "all":
        detectors = None
    else:
        detectors = []
        for item in which.split(","):
            match = re.fullmatch(r"\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*)?", item)
            if match is None:
                raise bad
            lo = int(match.group(1))
            hi = lo if match.group(2) is None else int(match.group(2))
            if hi < lo:
                raise bad
            detectors.extend(range(lo, hi + 1))
    try:
        time_ns = parse_time(when)
    except InputError:
        raise bad from None
    return OffsetJump(time_ns, None if detectors is None else tuple(detectors), delta)


def offset_change_ns(changes: OffsetChanges, masks, slopes, start_ns: int, detector_index,
                     time_ns) -> np.ndarray:
    """Δ_j(t) − Δ_j(t_s) for detector indices j at times t (both per element),
    ``masks`` from :meth:`OffsetChanges.jump_masks`, ``slopes`` from
    :meth:`OffsetChanges.slopes`.

    >>> ch = OffsetChanges((OffsetJump(100, (1,), 2.0),))
    >>> masks = ch.jump_masks(np.array([0, 1]))
    >>> offset_change_ns(ch, masks, np.zeros(2), 0, np.array([0, 1, 1]),
    ...                  np.array([150, 50, 150])).tolist()
    [0.0, 0.0, 2.0]
    """
    j = np.asarray(detector_index)
    t = np.asarray(time_ns, dtype=np.int64)
    # The int64 difference first: a float64 of ns since the epoch loses ~100 ns.
    change = slopes[j] * ((t - np.int64(start_ns)).astype(np.float64) / NS_PER_DAY)
    for jump, mask in zip(changes.jumps, masks):
        change += np.where(mask[j] & (t >= jump.time_ns), jump.delta_ns, 0.0)
    return change


def _hit_changes(sim, changes: OffsetChanges) -> np.ndarray:
    """Δ_j(t) − Δ_j(t_s) of every hit of ``sim``, t its event's timestamp."""
    hits, g = sim.hits, sim.geometry
    masks = changes.jump_masks(g.detector_id)
    slopes = changes.slopes(g.n_detectors, sim.config.seed)
    t = np.repeat(hits.timestamp_ns, np.diff(hits.event_offsets))
    return offset_change_ns(changes, masks, slopes, sim.config.start_time_ns,
                            hits.detector_index, t)


class RunOffsetChanges:
    """The offset changes of a run put into its hits a chunk of events at a
    time (:func:`apply_offset_changes` for a whole simulation), and the
    run-mean change per detector summed over the chunks, in the order of
    :func:`run_mean_changes` (hit by hit): the same bits.

    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.sim.simulation import SimulationConfig, draw_showers, simulate
    >>> g, config = ArrayGeometry.square_grid(2, side=10.0), SimulationConfig(n_events=4)
    >>> sim = simulate(g, config)
    >>> changes = OffsetChanges((OffsetJump(int(sim.hits.timestamp_ns[1]), (3,), 4.0),))
    >>> run = RunOffsetChanges(changes, g, config.seed, config.start_time_ns)
    >>> times = [run.move(h).time_ns.copy() for h in draw_showers(g, config).chunks(5)]
    >>> bool(np.array_equal(np.concatenate(times),
    ...                     apply_offset_changes(sim, changes).hits.time_ns))
    True
    >>> run.run_means().tolist() == run_mean_changes(sim, changes).tolist()
    True
    """

    def __init__(self, changes: OffsetChanges, geometry, seed: int, start_ns: int):
        self.changes = changes
        self._masks = changes.jump_masks(geometry.detector_id)
        self._slopes = changes.slopes(geometry.n_detectors, seed)
        self._start_ns = start_ns
        self._total = np.zeros(geometry.n_detectors)
        self._hits = np.zeros(geometry.n_detectors, dtype=np.int64)

    def move(self, hits):
        """``hits`` (a :class:`~eascal.hits.Hits`) with their times moved in
        place by the changes at their events' timestamps, counted into the
        run means."""
        if not self.changes.active:
            return hits
        t = np.repeat(hits.timestamp_ns, np.diff(hits.event_offsets))
        j = hits.detector_index
        change = offset_change_ns(self.changes, self._masks, self._slopes, self._start_ns, j, t)
        hits.time_ns[:] += change
        # Hit by hit, as np.bincount sums the whole run's (its bits).
        np.add.at(self._total, j, change)
        self._hits += np.bincount(j, minlength=self._hits.size)
        return hits

    def run_means(self) -> np.ndarray:
        """:func:`run_mean_changes` of the hits moved so far."""
        return np.divide(self._total, self._hits, out=np.zeros(self._total.size),
                         where=self._hits > 0)


def apply_offset_changes(sim, changes: OffsetChanges):
    """``sim`` (a :class:`~eascal.sim.simulation.Simulation`) with the hit
    times moved by the offset changes at their events' timestamps; ``sim``
    itself when nothing changes. ``true_offsets_ns`` stays the offsets at
    the start.

    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.sim.simulation import SimulationConfig, simulate
    >>> sim = simulate(ArrayGeometry.square_grid(2, side=10.0), SimulationConfig(n_events=4))
    >>> t = int(sim.hits.timestamp_ns[2])
    >>> moved = apply_offset_changes(sim, OffsetChanges((OffsetJump(t, (3,), 5.0),)))
    >>> (moved.hits.time_ns - sim.hits.time_ns).reshape(4, 4)[:, 3].tolist()
    [0.0, 0.0, 5.0, 5.0]
    """
    if not changes.active:
        return sim
    moved = dataclasses.replace(sim.hits, time_ns=sim.hits.time_ns + _hit_changes(sim, changes))
    return dataclasses.replace(sim, hits=moved)


def run_mean_changes(sim, changes: OffsetChanges) -> np.ndarray:
    """Per detector of ``sim`` (before or after :func:`apply_offset_changes`:
    only its events' timestamps and detectors are used), the mean of
    Δ_j(t) − Δ_j(t_s) over the detector's hits: what a calibration of the
    whole run finds added to the offset at the start. 0 for a detector
    without hits.

    >>> from eascal.geometry import ArrayGeometry
    >>> from eascal.sim.simulation import SimulationConfig, simulate
    >>> sim = simulate(ArrayGeometry.square_grid(2, side=10.0), SimulationConfig(n_events=4))
    >>> t = int(sim.hits.timestamp_ns[1])      # the jump comes with the second of 4 events
    >>> run_mean_changes(sim, OffsetChanges((OffsetJump(t, (3,), 4.0),))).tolist()
    [0.0, 0.0, 0.0, 3.0]
    """
    n = sim.geometry.n_detectors
    if not changes.active:
        return np.zeros(n)
    j = sim.hits.detector_index
    hits = np.bincount(j, minlength=n)
    total = np.bincount(j, weights=_hit_changes(sim, changes), minlength=n)
    return np.divide(total, hits, out=np.zeros(n), where=hits > 0)


def write_offset_changes(path, changes: OffsetChanges, detector_id, seed: int,
                         run_mean_ns=None) -> None:
    """Write ``truth_offset_changes.csv``: a ``jump`` row per jump and
    detector it moves (time_ns, delta_ns), a ``drift`` row per detector
    (drift_ns_per_day from the start of the run) and, given ``run_mean_ns``
    (:func:`run_mean_changes`), a :data:`RUN_MEAN` row per detector (its
    delta_ns); :data:`CHANGE_COLUMNS`.

    >>> import tempfile, pathlib
    >>> ch = OffsetChanges((OffsetJump(7, (2,), 1.5),))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_offset_changes(pathlib.Path(d) / "c.csv", ch, np.array([1, 2]), seed=1,
    ...                          run_mean_ns=[0.0, 0.75])
    ...     print(*(pathlib.Path(d) / "c.csv").read_text().splitlines()[1:], sep="\\n")
    jump,2,7,1.5,
    run_mean,1,,0.0,
    run_mean,2,,0.75,
    """
    ids = np.asarray(detector_id)
    with open(path, "w", newline="") as f:
        out = csv.writer(f, lineterminator="\n")
        out.writerow(CHANGE_COLUMNS)
        for jump, mask in zip(changes.jumps, changes.jump_masks(ids)):
            for d in ids[mask]:
                out.writerow(["jump", int(d), int(jump.time_ns), repr(float(jump.delta_ns)), ""])
        if changes.drift_ns_per_day > 0:
            for d, s in zip(ids, changes.slopes(ids.size, seed)):
                out.writerow(["drift", int(d), "", "", repr(float(s))])
        if run_mean_ns is not None:
            for d, m in zip(ids, run_mean_ns):
                out.writerow([RUN_MEAN, int(d), "", repr(float(m)), ""])


def read_run_mean_changes(path, geometry) -> np.ndarray | None:
    """The :data:`RUN_MEAN` changes of ``truth_offset_changes.csv``, one per
    detector of ``geometry`` (0 for a detector without a row); None when the
    file has no such rows (written before they existed).

    Raises
    ------
    InputError
        For an unreadable file, a missing column, an unknown detector id or
        a delta that is not a finite number (file and row named).

    >>> import tempfile, pathlib
    >>> from eascal.geometry import ArrayGeometry
    >>> g = ArrayGeometry([1, 2], [0.0, 1.0], [0.0, 0.0])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = pathlib.Path(d) / "c.csv"
    ...     write_offset_changes(path, OffsetChanges((OffsetJump(7, (2,), 1.5),)),
    ...                          g.detector_id, 1, run_mean_ns=[0.0, 0.75])
    ...     read_run_mean_changes(path, g).tolist()
    [0.0, 0.75]
    """
    from eascal.io.csvfiles import CsvReader

    index = {int(d): k for k, d in enumerate(geometry.detector_id)}
    means, found = np.zeros(len(index)), False
    with CsvReader(path, ("kind", "detector_id", "delta_ns"), ",".join(CHANGE_COLUMNS)) as reader:
        c = reader.columns
        for row, cells in reader.rows():
            if cells[c["kind"]] != RUN_MEAN:
                continue
            try:
                k = index[int(cells[c["detector_id"]])]
                value = float(cells[c["delta_ns"]])
            except (KeyError, ValueError):
                raise InputError("a run_mean row needs a detector id of the geometry and a "
                                 "number delta_ns", file=path, row=row) from None
            if not np.isfinite(value):
                raise InputError("delta_ns is not a finite number", file=path, column="delta_ns",
                                 row=row)
            means[k], found = value, True
    return means if found else None
