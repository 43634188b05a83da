"""Comparison of a calibration with a known truth (simulations).

- :func:`offset_differences`: true − found offsets, both with zero mean over
  the calibrated detectors (the gauge is unobservable), and their RMS.
- :func:`truth_section`: the ``truth`` section of the summary JSON: that RMS,
  the true offsets in the gauge of the found ones, the true CP (Eq. 4) and the
  space angles between the true and the reconstructed directions of the first
  and the last pass; :func:`truth_section_of_chunks` the same for a
  calibration whose passes streamed the data (:mod:`eascal.sources`).
- :func:`check_truth_run`: that a truth directory of ``eascal simulate``
  belongs to the hits it is compared with (the same run id), before any work.
"""

from __future__ import annotations

import numpy as np

from eascal.calib.cp import plane_angles
from eascal.errors import InputError
from eascal.frame import space_angle
from eascal.runfolder import TRUTH_EVENTS_FILE, TRUTH_OFFSETS_FILE


def check_truth_run(hits_path, truth_dir) -> str | None:
    """Check that the truth in ``truth_dir`` is that of the simulation of the
    hits at ``hits_path``; the shared run id (None when neither has one).

    Only the footers of the Parquet files and the truth offsets CSV are
    read. Hits and truth written before run ids existed (neither has one)
    pass, since nothing tells them apart; so do missing files, which their
    readers report.

    Raises
    ------
    InputError
        For two different run ids (both are named); for hits without a run id
        (a ROOT or CSV file, or Parquet written by another tool) with a truth
        that has one, or the reverse: ``eascal simulate`` stamps every file of
        a run, so the two cannot be of one run, or it cannot be told; for
        truth files that disagree with each other.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from eascal import io, ArrayGeometry
    >>> from eascal.io.run_id import run_id_metadata
    >>> g = ArrayGeometry([1], [0.0], [0.0])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     io.write_events(Path(d) / "h.parquet", {"event_id": [1]},
    ...                     metadata=run_id_metadata("aaaa"))
    ...     io.write_events(Path(d) / TRUTH_EVENTS_FILE, {"event_id": [1]},
    ...                     metadata=run_id_metadata("bbbb"))
    ...     check_truth_run(Path(d) / "h.parquet", Path(d))
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: ...: the truth is of another simulation: run id bbbb, the hits' is aaaa
    """
    from pathlib import Path

    from eascal.io.run_id import csv_run_id, hits_run_id, parquet_run_id

    truth_dir = Path(truth_dir)
    events_file, offsets_file = truth_dir / TRUTH_EVENTS_FILE, truth_dir / TRUTH_OFFSETS_FILE
    if not Path(hits_path).exists() or not (events_file.is_file() or offsets_file.is_file()):
        return None  # the readers name the missing file
    truth = parquet_run_id(events_file) if events_file.is_file() else None
    if offsets_file.is_file():
        offsets_run = csv_run_id(offsets_file)
        if truth is not None and offsets_run != truth:
            raise InputError(f"run id {offsets_run or 'none'} where {events_file.name} has "
                             f"{truth}: the truth files are of different simulations",
                             file=offsets_file)
        truth = offsets_run if truth is None else truth
    hits = hits_run_id(hits_path)
    if hits == truth:
        return hits
    if hits is None:
        raise InputError(f"the hits carry no run id but the truth is of run {truth}: which "
                         "simulation they are cannot be told (ROOT and CSV files keep no run "
                         "id: give the hits.parquet of eascal simulate, or a Parquet conversion "
                         "of it)",
                         file=hits_path)
    if truth is None:
        raise InputError(f"the truth carries no run id but the hits are of run {hits}: "
                         "eascal simulate stamps both, so they are of different simulations",
                         file=truth_dir)
    raise InputError(f"the truth is of another simulation: run id {truth}, the hits' is {hits}",
                     file=truth_dir)


def offset_differences(true_offsets_ns, found_offsets_ns, ok):
    """(true − found over the detectors in ``ok``, both gauged to zero mean;
    its RMS).

    A common shift is no error (the gauge):

    >>> diff, rms = offset_differences([1.0, 2.0, 3.0], [0.0, 1.0, 2.5], [True, True, True])
    >>> diff.round(3).tolist(), round(rms, 3)
    ([0.167, 0.167, -0.333], 0.236)
    """
    ok = np.asarray(ok, dtype=bool)
    diff = np.asarray(true_offsets_ns)[ok] - np.asarray(found_offsets_ns)[ok]
    diff = diff - diff.mean()
    return diff, float(np.sqrt(np.mean(diff ** 2)))


def gauged_truth(true_offsets_ns, found_offsets_ns, ok) -> np.ndarray:
    """The true offsets shifted by the common constant that makes true − found
    zero-mean over the detectors in ``ok``: the truth in the gauge of the
    offsets found, so that found − true is the error of each detector.

    >>> gauged_truth([1.0, 2.0, 3.0], [0.0, 1.0, 2.5], [True, True, True]).round(3).tolist()
    [0.167, 1.167, 2.167]
    """
    ok = np.asarray(ok, dtype=bool)
    true = np.asarray(true_offsets_ns, dtype=float)
    return true - np.mean(true[ok] - np.asarray(found_offsets_ns, dtype=float)[ok])


class _PlaneSums:
    """Sums of l' − l and m' − m over the first pass's fitted events: the
    true CP, a = ⟨l' − l⟩, b = ⟨m' − m⟩ (Eq. 4), kept as sums so that chunks add."""

    def __init__(self):
        self.n, self.sums = 0, np.zeros(4)

    def add(self, dl, dm) -> None:
        self.n += dl.size
        self.sums += (dl.sum(), dm.sum(), (dl * dl).sum(), (dm * dm).sum())

    def plane(self) -> dict:
        if self.n == 0:
            nan = float("nan")
            return {"a": nan, "b": nan, "sigma_a": nan, "sigma_b": nan, "theta0_rad": nan,
                    "phi0_rad": nan, "n_events": 0}
        a, b = self.sums[:2] / self.n
        # σ of the mean from the spread of l' − l over the events (jitter and
        # hit patterns); 0 when every event has the same shift.
        var = np.maximum(self.sums[2:] / self.n - np.array([a, b]) ** 2, 0.0) / self.n
        theta0, phi0 = plane_angles(float(a), float(b))
        return {"a": float(a), "b": float(b), "sigma_a": float(np.sqrt(var[0])),
                "sigma_b": float(np.sqrt(var[1])), "theta0_rad": theta0, "phi0_rad": phi0,
                "n_events": int(self.n)}


def _unit_n(l, m):
    return np.sqrt(np.maximum(1.0 - l * l - m * m, 0.0))


class _TrueDirections:
    """True directions looked up by event id."""

    def __init__(self, true_event_id, true_l, true_m, true_n, file):
        true_event_id = np.asarray(true_event_id, dtype=np.int64)
        self.order = np.argsort(true_event_id, kind="stable")
        self.ids = true_event_id[self.order]
        self.lmn = [np.asarray(v, dtype=float) for v in (true_l, true_m, true_n)]
        self.file = file

    def index(self, event_id) -> np.ndarray:
        pos = np.minimum(np.searchsorted(self.ids, event_id), self.ids.size - 1)
        if np.any(self.ids[pos] != event_id):
            first = int(np.asarray(event_id)[np.flatnonzero(self.ids[pos] != event_id)[0]])
            raise InputError(f"event_id {first} has no true direction", file=self.file,
                             column="event_id")
        return self.order[pos]

    def shifts(self, idx, l, m, ok) -> tuple[np.ndarray, np.ndarray]:
        """l' − l and m' − m of the events ``ok`` (the tilt the offsets give them)."""
        return l[ok] - self.lmn[0][idx[ok]], m[ok] - self.lmn[1][idx[ok]]

    def angles(self, idx, l, m, ok) -> np.ndarray:
        """Space angles (deg) of the events ``ok`` to their true directions."""
        tl, tm, tn = (v[idx[ok]] for v in self.lmn)
        l, m = l[ok], m[ok]
        return np.degrees(space_angle(l, m, _unit_n(l, m), tl, tm, tn))


def _section(result, true_offsets_ns, angles: dict, plane: _PlaneSums, bins: int) -> dict:
    every = np.concatenate(list(angles.values()))
    # No fitted event (a two-detector station): empty histograms, NaN medians.
    top = float(np.quantile(every, 0.995)) if every.size else 1.0
    edges = np.linspace(0.0, top, bins + 1)

    def median(values):
        return float(np.median(values)) if values.size else float("nan")

    _, rms = offset_differences(true_offsets_ns, result.offsets_ns, result.ok)
    return {"rms_true_minus_found_ns": rms,
            "true_offsets_ns": gauged_truth(true_offsets_ns, result.offsets_ns, result.ok),
            "characteristic_plane": plane.plane(),
            "space_angle_deg": {"edges": edges,
                                "before": np.histogram(angles["before"], edges)[0],
                                "after": np.histogram(angles["after"], edges)[0],
                                "median_before": median(angles["before"]),
                                "median_after": median(angles["after"])}}


def truth_section(result, event_id, true_offsets_ns, true_event_id, true_l, true_m,
                  true_n, *, bins: int = 100, file=None) -> dict:
    """The ``truth`` section of a summary: RMS(true − found), the true
    offsets in the gauge of the found ones (:func:`gauged_truth`), the true CP
    ⟨l' − l⟩, ⟨m' − m⟩ of the first pass (Eq. 4) and the space angles (deg)
    before and after calibration, histogrammed.

    ``event_id`` are the ids of the calibrated events in their order; the true
    directions are looked up by ``true_event_id``. The result must hold the
    per-event directions (a calibration in memory); for streamed passes see
    :func:`truth_section_of_chunks`.

    >>> from eascal import ArrayGeometry, SimulationConfig, calibrate, simulate
    >>> geometry = ArrayGeometry.square_grid(3, side=20.0)
    >>> sim = simulate(geometry, SimulationConfig(n_events=2_000, jitter_ns=1.0, seed=4))
    >>> truth = (sim.true_offsets_ns, sim.hits.event_id, sim.l, sim.m, sim.n)
    >>> section = truth_section(calibrate(sim.hits, geometry), sim.hits.event_id, *truth)
    >>> angles = section["space_angle_deg"]          # the CP's tilt gone, the jitter's left
    >>> round(angles["median_before"], 2), round(angles["median_after"], 2)
    (2.13, 1.49)
    >>> round(section["rms_true_minus_found_ns"], 3)
    0.232
    >>> cp = section["characteristic_plane"]        # the found CP estimates it within σ_a
    >>> r = calibrate(sim.hits, geometry)
    >>> abs(r.characteristic_plane["a"] - cp["a"]) < 4 * r.characteristic_plane["sigma_a"]
    True
    """
    if result.l_before is None:
        raise ValueError("the result has no per-event directions (streamed passes): "
                         "use truth_section_of_chunks")
    truth = _TrueDirections(true_event_id, true_l, true_m, true_n, file)
    idx = truth.index(event_id)
    angles = {"before": truth.angles(idx, result.l_before, result.m_before, result.ok_before),
              "after": truth.angles(idx, result.l_after, result.m_after, result.ok_after)}
    plane = _PlaneSums()
    plane.add(*truth.shifts(idx, result.l_before, result.m_before, result.ok_before))
    return _section(result, true_offsets_ns, angles, plane, bins)


def truth_section_of_chunks(result, chunks, true_offsets_ns, true_event_id, true_l, true_m,
                            true_n, *, bins: int = 100, file=None) -> dict:
    """:func:`truth_section` of a calibration whose passes streamed the data.

    ``chunks`` yields ``(event_id, [(status, l, m) before, (status, l, m)
    after])`` per chunk of events, in order: what
    ``source.directions((source.first_pass, source.last_pass))`` of an
    :mod:`eascal.sources` source yields (one more read of the data). Only the
    space angles are kept (8 bytes per event and pass), and the section is
    the same as in memory.

    The directions of a calibration in memory, fed in two chunks:

    >>> from eascal import ArrayGeometry, SimulationConfig, calibrate, simulate
    >>> geometry = ArrayGeometry.square_grid(3, side=20.0)
    >>> sim = simulate(geometry, SimulationConfig(n_events=2_000, jitter_ns=1.0, seed=5))
    >>> r = calibrate(sim.hits, geometry)
    >>> truth = (sim.true_offsets_ns, sim.hits.event_id, sim.l, sim.m, sim.n)
    >>> fits = [(np.where(ok, 0, 1), l, m) for ok, l, m in ((r.ok_before, r.l_before, r.m_before),
    ...                                                     (r.ok_after, r.l_after, r.m_after))]
    >>> chunks = [(sim.hits.event_id[s], [tuple(v[s] for v in fit) for fit in fits])
    ...           for s in (slice(0, 700), slice(700, None))]
    >>> streamed = truth_section_of_chunks(r, chunks, *truth)["space_angle_deg"]
    >>> in_memory = truth_section(r, sim.hits.event_id, *truth)["space_angle_deg"]
    >>> all(np.array_equal(streamed[k], in_memory[k]) for k in in_memory)
    True
    >>> sums = [truth_section_of_chunks(r, chunks, *truth), truth_section(r, sim.hits.event_id, *truth)]
    >>> np.allclose(*[[s["characteristic_plane"][k] for k in ("a", "b")] for s in sums], rtol=1e-12)
    True
    """
    from eascal.reco.reconstruction import STATUS_OK

    truth = _TrueDirections(true_event_id, true_l, true_m, true_n, file)
    parts = {"before": [], "after": []}
    plane = _PlaneSums()
    for event_id, fits in chunks:
        idx = truth.index(event_id)
        for name, (status, l, m) in zip(("before", "after"), fits):
            parts[name].append(truth.angles(idx, l, m, status == STATUS_OK))
        status, l, m = fits[0]
        plane.add(*truth.shifts(idx, l, m, status == STATUS_OK))
    angles = {name: np.concatenate(p) if p else np.zeros(0) for name, p in parts.items()}
    return _section(result, true_offsets_ns, angles, plane, bins)
