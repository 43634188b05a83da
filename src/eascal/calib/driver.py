"""Off-line calibration of the detector time offsets (docs/conventions.md §3, §4).

:func:`calibrate` runs the procedure of He et al. (2007) as named steps
(:mod:`eascal.calib.steps`) over one :class:`~eascal.calib.state.CalibrationState`:

1. *Residual step*: fit every event with the current offsets Δ̂ and add to
   Δ̂_j the mean residual ρ_j of detector j. Alone it converges only up to a
   plane a x + b y + δ0 (Eq. 3).
2. *CP step*: that plane is the Characteristic Plane, measured by the mean
   reconstructed direction cosines, a = ⟨l'⟩ − L, b = ⟨m'⟩ − M (Eq. 4), with
   L = M = 0 for a uniform true azimuth; Δ̂_j −= (a x_j + b y_j)/c.
3. *Gauge*: the common shift δ0 is unobservable; fix the mean of Δ̂ (or one
   reference detector) to 0.
4. Repeat (one pass = one read of all hits) until the largest change of Δ̂
   is below the tolerance; detectors with too few hits, a high hit rate or
   (once converged) wide residuals are excluded on the way; the χ² cut
   applies once the offsets have converged or stalled without it; once they
   have stalled far below their statistical errors (hits at a cut's edge
   flipping from pass to pass), the hit selection and the cuts are decided
   at fixed offsets from then on (``steps.freeze_decisions``).
   With ``front_profile='learn'`` the front profile takes its step from the
   same pass, and the largest change is over the offsets and the profile's
   nodes (:mod:`eascal.calib.profile`).
5. *Two detectors* (a 2-detector geometry, or only two with ``min_hits``
   hits): no plane fits; their relative offset is the mean time difference,
   the CP condition on one baseline (:mod:`eascal.calib.pair`).
6. *Pre-modulation step* (Sec. 3.2, ``premodulation='auto'``): when the true
   azimuth has a first harmonic, ⟨l⟩, ⟨m⟩ ≠ 0 (Eq. 9). A CP step that assumed
   them zero leaves g1' = k g1 with k = 1 − ½⟨sinθ⟩⟨1/sinθ⟩ (Eq. 10-11); we
   infer (L, M) from it and repeat (:mod:`eascal.calib.premodulation`).

The result carries every offset with its statistical error and the
statistical floor, the RMS of those errors, that no unbiased method beats
(:mod:`eascal.calib.result`).
"""

from __future__ import annotations

from eascal import interrupts
from eascal.calib import steps
from eascal.calib.config import CalibrationConfig
from eascal.calib.result import CalibrationResult, calibration_result
from eascal.calib.state import CalibrationState
from eascal.geometry import ArrayGeometry


def calibrate(hits, geometry: ArrayGeometry,
              config: CalibrationConfig = CalibrationConfig(), *,
              progress: bool | None = False, on_update=None) -> CalibrationResult:
    """Find the time offsets of all detectors from shower data.

    Parameters
    ----------
    hits : Hits or PassSource
        Measured times (no correction applied): in memory, or a source of
        passes over data elsewhere (:mod:`eascal.sources`: a Parquet
        dataset read in chunks, a Dask cluster).
    geometry : ArrayGeometry
    config : CalibrationConfig
    progress : bool, None or "auto"
        Show the progress of the passes (:func:`eascal.progress.progress_bar`):
        False none, True a bar, None a bar only on a terminal, ``"auto"`` a
        bar on a terminal and one line per pass elsewhere.
    on_update : callable, optional
        Called as ``on_update(passes, offsets)`` after every update of the
        offsets, with the data passes so far and a copy of the offsets (NaN
        where not calibrated), e.g. to follow the convergence.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    InputError
        When no event can be fitted, or the reference detector is unknown or
        not calibrated.

    References
    ----------
    He et al., Astropart. Phys. 27 (2007) 528, Sec. 3 (Eq. 3, 4, 9-11).

    Examples
    --------
    >>> from eascal import ArrayGeometry, simulate, SimulationConfig
    >>> geometry = ArrayGeometry.square_grid(4, side=30.0)
    >>> sim = simulate(geometry, SimulationConfig(n_events=20_000, seed=1))
    >>> result = calibrate(sim.hits, geometry)
    >>> result.converged, result.passes, round(result.floor_ns, 3)
    (True, 3, 0.093)
    """
    from eascal.calib.pair import pair_calibration, pair_of
    from eascal.progress import progress_bar
    from eascal.sources import as_source

    pair = pair_of(hits, geometry, config)
    if pair is not None:
        # No plane through two hits: the CP condition on the one baseline.
        return pair_calibration(hits, geometry, config, pair)
    state = CalibrationState.start(as_source(hits), geometry, config, on_update)
    state.source.check(geometry, config)
    state.bar = progress_bar("calibrating", total=config.max_passes, unit="pass",
                             enabled=progress)
    try:
        while True:
            converge(state)
            if config.premodulation != "auto" or not state.converged:
                break
            if not steps.premodulation_update_step(state):
                break
    finally:
        state.bar.close()
    steps.flag_noisy(state)
    steps.warn_unconverged(state)
    return calibration_result(state)


def converge(state: CalibrationState) -> None:
    """Passes until no offset changes by more than the tolerance, or the
    passes run out (``state.converged`` says which).

    On this jitter-free sample the first update is already exact (the second
    moves no offset by more than 1e-13 ns); with one pass allowed the state
    is left unconverged:

    >>> from eascal import SimulationConfig, simulate
    >>> from eascal.progress import progress_bar
    >>> from eascal.sources import as_source
    >>> sim = simulate(ArrayGeometry.square_grid(3, side=30.0), SimulationConfig(n_events=3_000, seed=2))
    >>> for passes in (10, 1):
    ...     config = CalibrationConfig(max_passes=passes, min_hits=10)
    ...     state = CalibrationState.start(as_source(sim.hits), sim.geometry, config)
    ...     state.bar = progress_bar("calibrating", enabled=False)
    ...     converge(state)
    ...     print(state.converged, state.passes, [round(c, 2) for c in state.changes])
    True 2 [5.45, 0.0]
    False 1 [5.45]
    """
    state.converged = False
    while state.passes < state.config.max_passes:
        # A signal whose exception a library swallowed ends the run here, not
        # after the last pass (eascal.interrupts; a no-op outside the command).
        interrupts.check()
        steps.run_pass(state)
        if steps.first_pass_health(state):
            continue
        steps.check_events(state)
        if steps.drop_starved(state):
            continue
        before = state.offsets.copy()
        change = max(steps.update_offsets(state), steps.update_profile(state))
        steps.record_step(state, before)
        if change < state.config.tolerance_ns:
            if steps.release_chi2_cut(state) or steps.drop_wide(state):
                continue
            state.converged = True
            return
        # A cut that waits for converged offsets must not be what keeps them
        # from converging; nor must the hits at a cut's edge that flip from
        # pass to pass (steps.freeze_decisions).
        if steps.offsets_stalled(state) and not steps.release_chi2_cut(state):
            steps.freeze_decisions(state)
