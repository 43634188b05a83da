"""The steps of a calibration, each one function over a :class:`CalibrationState`.

The driver (:func:`eascal.calib.calibrate`) strings them together
in the order of docs/conventions.md §3:

- :func:`run_pass`: fit every event with the current offsets (one data pass).
- :func:`first_pass_health`, :func:`drop_starved`, :func:`drop_wide`: detector
  health (:mod:`eascal.calib.health`); each exclusion goes through :func:`drop`.
- :func:`check_events`: enough events passed the fits and the cuts.
- :func:`residual_step`: the change of the offsets from the residuals, by the
  paper's mean residual per detector or a global solver (:mod:`eascal.calib.solver`).
- :func:`update_offsets`: residual step, CP step (Eq. 3-4, :mod:`eascal.calib.cp`)
  and gauge; returns the largest change.
- :func:`update_profile`: with ``front_profile='learn'``, the profile's step
  from the same pass (:mod:`eascal.calib.profile`); returns its largest change.
- :func:`release_chi2_cut`: the χ² cut, once the offsets have converged, or
  (:func:`offsets_stalled`) have stopped converging without it.
- :func:`record_step`, :func:`freeze_decisions`: once the offsets have
  stalled far below their statistical errors, decide the hit selection and
  the cuts at fixed offsets, so that the passes converge
  (:func:`thaw_decisions` undoes it).
- :func:`flag_noisy`: the ``noisy`` flag of the last pass's dropped hits.
- :func:`premodulation_update_step`: (L, M) from the first harmonic (Sec. 3.2).

A new step is one function here and one line in the driver.

Examples
--------
The driver's loop by hand, on 2,000 showers over 3 × 3 detectors with full
hits (where the residual step is exact after the first CP step):

>>> from eascal import ArrayGeometry, CalibrationConfig, SimulationConfig, simulate
>>> from eascal.progress import progress_bar
>>> from eascal.sources import as_source
>>> geometry = ArrayGeometry.square_grid(3, side=20.0)
>>> sim = simulate(geometry, SimulationConfig(n_events=2_000, seed=1))
>>> state = CalibrationState.start(as_source(sim.hits), geometry, CalibrationConfig(min_hits=10))
>>> state.bar = progress_bar("calibrating", enabled=False)
>>> run_pass(state); state.passes
1
>>> first_pass_health(state), drop_starved(state)      # nothing to exclude
(False, False)
>>> check_events(state)
>>> round(update_offsets(state), 2)                    # the first change, ns
5.32
>>> run_pass(state); round(update_offsets(state), 3)
0.034
>>> run_pass(state); update_offsets(state) < state.config.tolerance_ns
True
>>> release_chi2_cut(state), drop_wide(state)          # no χ² cut, no wide detector
(False, False)
>>> offsets_error = state.offsets - sim.true_offsets_ns
>>> round(float(np.std(offsets_error)), 2)             # against the truth, ns
0.1
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from eascal.calib.cp import characteristic_plane, plane_ns, remove_plane
from eascal.calib.health import high_rate, noisy_detectors, residual_rms, wide_residuals
from eascal.calib.premodulation import premodulation_step
from eascal.calib.state import CalibrationState
from eascal.errors import ConvergenceWarning, IllConditionedWarning, InputError
from eascal.reco.selection import STATUS_NAMES
from eascal.textformat import count

#: |k| below which the pre-modulation step warns: it amplifies the noise by 1/|k|.
ILL_CONDITIONED_K = 0.1

#: Updates over which the largest offset change must decrease, or the
#: offsets count as stalled (:func:`offsets_stalled`).
STALL_UPDATES = 3

#: A stall whose offset changes (each detector's largest over the last
#: :data:`STALL_UPDATES` updates) have an RMS below this fraction of the
#: residual term of the floor (RMS of :func:`residual_errors_ns`), none above its
#: own error, lets :func:`freeze_decisions` fix the hit selection: a hard
#: cut then defines the offsets no better than that, and where in that
#: range they stop adds at most 0.1² = 1 % to the floor's variance.
FREEZE_FRACTION = 0.1


def run_pass(state: CalibrationState) -> None:
    """One data pass with the current offsets; with the 'cg' solver, the
    products of its deflation basis in the same sweep."""
    config, geometry, used = state.config, state.geometry, state.used
    coarse = None
    if config.solver == "cg":
        from eascal.calib.solver import coarse_basis, gauge_basis

        coarse = coarse_basis(geometry, used, gauge_basis(geometry, used))
    state.coarse = coarse
    vectors = None
    if coarse is not None and coarse.shape[1] > 0:
        vectors = np.zeros((coarse.shape[1], geometry.n_detectors))
        vectors[:, used] = coarse.T
    state.last = state.source.run_pass(geometry, state.offsets, used, config.weights,
                                       state.selection, config.premodulation_shape,
                                       vectors=vectors)
    state.passes += 1
    state.bar.update(1)
    if state.first is None:
        state.first = state.last.detached()


def drop(state: CalibrationState, mask: np.ndarray, reason: str, values: np.ndarray,
         why: str, *, median: float | None = None, spread: float | None = None,
         details: dict | None = None) -> None:
    """Exclude the detectors of ``mask`` for ``reason``: their status, a health
    entry each with the ``values`` that decided it (and, per detector, the
    entries of ``details``: name → array), no offset.

    A detector already marked (e.g. 'no_hits') keeps its status. The reference
    detector cannot be excluded: that is an InputError saying ``why``.
    """
    state.status[mask & (state.status == "ok")] = reason
    for j in np.flatnonzero(mask):
        entry = {"detector_id": int(state.geometry.detector_id[j]),
                 "reason": str(state.status[j]), "value": values[j].item()}
        if median is not None:
            entry.update(median=median, robust_sigma=spread)
        for name, array in (details or {}).items():
            entry[name] = array[j].item()
        state.health.append(entry)
    state.used &= ~mask
    state.offsets[~state.used] = 0.0
    # The fits change: decide afresh.
    thaw_decisions(state)
    ref = state.reference
    if ref is not None and not state.used[ref]:
        raise InputError(f"reference detector {state.config.reference_detector} {why}")


def first_pass_health(state: CalibrationState) -> bool:
    """After the first pass: mark detectors without hits and exclude those with
    a high hit rate. True when detectors were excluded (fit again)."""
    if state.passes != 1:
        return False
    last = state.last
    state.status[last.count == 0] = "no_hits"
    if state.config.health_sigma is None or (last.count > 0).sum() < 3:
        return False
    noisy, median, scale = high_rate(last.count, state.config)
    if not noisy.any():
        return False
    drop(state, noisy, "high_rate", last.count, "has a high hit rate",
         details={"median": median, "sigma": scale})
    return True


def check_events(state: CalibrationState) -> None:
    """Enough events passed the fits and the cuts, or an InputError saying why."""
    moments, config = state.last.moments, state.config
    n_ok = moments.n_ok
    if n_ok == 0:
        counts = moments.status_counts
        why = ", ".join(f"{count(c)} {n}" for n, c in zip(STATUS_NAMES, counts) if c)
        raise InputError(f"no event passed the fit and the cuts ({why})")
    if n_ok < config.min_events:
        raise InputError(f"only {count(n_ok)} events pass the fit and the cuts; at least "
                         f"{count(config.min_events)} are needed (min_events)")


def drop_starved(state: CalibrationState) -> bool:
    """Exclude used detectors with fewer than ``min_hits`` hits: their unknown
    offsets would bias every event they are in. True when any was (fit again
    before updating anything)."""
    min_hits = state.config.min_hits
    starved = state.used & (state.last.count < min_hits)
    if not starved.any():
        return False
    drop(state, starved, "too_few_hits", state.last.count, f"has fewer than {count(min_hits)} hits")
    if not state.used.any():
        raise InputError(f"no detector has {count(min_hits)} hits or more")
    return True


def residual_step(state: CalibrationState) -> tuple[np.ndarray, float, float]:
    """The change of the offsets from the residuals of the latest pass, and the
    change (δa, δb) of the fitted directions' means it causes.

    'iterate' is the paper's step, the mean residual of each detector (the
    directions move only with the next pass); 'cg' and 'direct' solve the
    normal equations of all events (:mod:`eascal.calib.solver`), which costs
    passes of their own.
    """
    config, last = state.config, state.last
    if config.solver == "iterate":
        return np.where(state.used, last.mean_residual(), 0.0), 0.0, 0.0
    from eascal.calib.solver import cg_step, direct_step

    budget = max(config.max_passes - state.passes, 1)
    if config.solver == "cg":
        step = cg_step(state.source, state.geometry, state.offsets, state.used, config.weights,
                       state.selection, last.sum_wr, last.sum_w, config.tolerance_ns, budget,
                       _follow_iterations(state), coarse=state.coarse,
                       coarse_products=last.products)
    else:
        step = direct_step(state.source, state.geometry, state.offsets, state.used,
                           config.weights, state.selection, last.sum_wr, _time_variance(state))
        state.solver_memory.update(covariance=step.covariance, diagonal=step.diagonal,
                                   used=state.used.copy())
    state.passes += step.passes
    state.bar.update(step.passes)
    return step.delta, step.mean_dl, step.mean_dm


def _time_variance(state: CalibrationState):
    """Variance of one time of each detector for the 'direct' solver's B:
    E[Σ w r²] = s² diag(A) (the leverage of the fits removed). Before A is
    known, None: the first step only solves."""
    diagonal = state.solver_memory["diagonal"]
    if diagonal is None:
        return None
    with np.errstate(invalid="ignore", divide="ignore"):
        variance = state.last.sum_wr2 / diagonal
    return np.where(state.used & np.isfinite(variance), variance, 0.0)


def _follow_iterations(state: CalibrationState):
    """``on_update`` for the offsets of each CG iteration (None without on_update)."""
    if state.on_update is None:
        return None
    offsets, used, passes = state.offsets, state.used, state.passes
    a, b = characteristic_plane(*state.last.moments.mean_lm, state.assumed_l, state.assumed_m)

    def report(step):
        xc, yc = state.centred_xy()
        new = offsets + step.delta
        remove_plane(new, used, a + step.mean_dl, b + step.mean_dm, xc, yc)
        state.gauge(new)
        state.on_update(passes + step.passes, np.where(used, new, np.nan))

    return report


def update_offsets(state: CalibrationState) -> float:
    """Residual step, CP step and gauge: the new offsets (docs/conventions.md §3).

    The CP step removes the plane (a, b) = (⟨l'⟩ − L, ⟨m'⟩ − M) measured by the
    latest pass, moved by what the residual step itself does to the
    directions. Returns the largest change of a used detector's offset.
    """
    used = state.used
    a, b = characteristic_plane(*state.last.moments.mean_lm, state.assumed_l, state.assumed_m)
    xc, yc = state.centred_xy()
    delta, da, db = residual_step(state)
    if state.profile is not None and state.profile.identifiable:
        # That mode is the profile step's (eascal.calib.profile).
        from eascal.calib.profile import offsets_mode, without_offsets_mode

        delta = without_offsets_mode(delta, offsets_mode(state.geometry, used, state.profile))
        state.profile.offsets_step = np.where(used, delta, 0.0)
    new = state.offsets + delta
    remove_plane(new, used, a + da, b + db, xc, yc)
    state.gauge(new)
    step = new[used] - state.offsets[used]
    change = float(np.max(np.abs(step)))
    state.offsets = new
    state.changes.append(change)
    if state.on_update is not None:
        state.on_update(state.passes, np.where(used, new, np.nan))
    state.bar.set_postfix({"largest change": f"{change:.2g} ns",
                           "RMS change": f"{float(np.sqrt(np.mean(step ** 2))):.2g} ns"})
    return change


def update_profile(state: CalibrationState) -> float:
    """With a front profile being learned, its step from the latest pass
    (the same pass as the offsets' update), and the selection of the next
    pass with it; returns the largest change of a node (ns; 0 without)."""
    if state.profile is None:
        return 0.0
    from eascal.calib.profile import learning_selection, offsets_mode

    change, gamma = state.profile.update(state.last, delta=state.profile.offsets_step,
                                         condition=state.selection.front_profile_mode)
    state.selection = learning_selection(state.selection, state.profile)
    # The offsets' mode that a front ∝ ρ² mimics: solved with the profile.
    shift = gamma * offsets_mode(state.geometry, state.used, state.profile)
    state.offsets = state.offsets + shift
    state.gauge(state.offsets)
    return max(change, float(np.max(np.abs(shift[state.used]))))


def release_chi2_cut(state: CalibrationState) -> bool:
    """Once the offsets are right, the χ² cut measures the events, not the
    offsets: apply it. True when it was not applied yet (pass again).

    The driver also releases it when the offsets have stalled
    (:func:`offsets_stalled`): with noise they may never reach the
    tolerance without the cut, and a cut held until they do would then
    never act."""
    wanted = state.config.selection.max_chi2_ndf
    if state.selection.max_chi2_ndf == wanted:
        return False
    state.selection = replace(state.selection, max_chi2_ndf=wanted)
    return True


def offsets_stalled(state: CalibrationState) -> bool:
    """The largest offset change of the last :data:`STALL_UPDATES` updates
    is no smaller than the smallest before them: the offsets have stopped
    converging (on clean data the change falls every pass until the
    tolerance).

    >>> from types import SimpleNamespace
    >>> offsets_stalled(SimpleNamespace(changes=[5.0, 0.5, 0.05, 0.005]))
    False
    >>> offsets_stalled(SimpleNamespace(changes=[5.0, 0.5, 0.2, 0.3, 0.25, 0.21]))
    True
    """
    changes, n = state.changes, STALL_UPDATES
    return len(changes) > n and min(changes[-n:]) >= min(changes[:-n])


def residual_errors_ns(state: CalibrationState) -> np.ndarray:
    """σ_res,j of the calibrated detectors after the latest pass, the
    residual term of their errors (:func:`eascal.calib.result.detector_errors`;
    the per-detector std(r)/√n_eff where that has none), ns. The CP term is
    left out: it is one plane, which a few flipping hits do not move."""
    from eascal.calib.result import detector_errors

    _, sigma_res = detector_errors(state, np.zeros((2, 2)))
    sigma_res = sigma_res[state.used]
    if not np.all(np.isfinite(sigma_res)):
        sigma_res = np.sqrt(state.last.residual_term_variance()[state.used])
    return sigma_res


def record_step(state: CalibrationState, before: np.ndarray) -> None:
    """Keep |change| of every offset since ``before`` (the offsets before the
    latest update) among the last :data:`STALL_UPDATES` (``state.recent_steps``)."""
    state.recent_steps = (state.recent_steps + [np.abs(state.offsets - before)])[-STALL_UPDATES:]


def freeze_decisions(state: CalibrationState) -> bool:
    """Decide the hit selection (noise window, rejection) and the cuts of
    every later pass at the current offsets, and fit the kept hits at the
    offsets of each pass (``EventSelection.decision_offsets_ns``,
    :func:`eascal.kernels.eventfit.refit_decided`), when the offsets of the
    last :data:`STALL_UPDATES` updates moved by an RMS below
    :data:`FREEZE_FRACTION` of the residual floor (RMS of
    :func:`residual_errors_ns`) and none by its own error. True when it
    froze them.

    A hard cut makes a pass a discontinuous function of the offsets: near
    the fixed point hits at the cut's edge flip from pass to pass, each
    moving its detector by its deviation over the detector's hits: ~20 of
    4·10⁴ rejected hits wander at random (~5·10⁻³ ns), or one noise hit
    ~150 ns off, at the edge of a cut that its own pull on the fit set,
    makes a 2-cycle of its detector (~0.03 ns): both far below the floor,
    but above the tolerance, forever. With the decisions fixed a pass is a
    smooth (for a plane front linear) function of the offsets and the
    passes converge as on clean data; a stall far above the floor is left
    alone and still ends unconverged, with a warning.

    Four detectors with σ_res = 0.1 ns (the 'cg' solver's term), stalled
    at changes of ~5·10⁻³ ns:

    >>> from types import SimpleNamespace
    >>> from eascal import ArrayGeometry
    >>> from eascal.reco.selection import EventSelection
    >>> last = SimpleNamespace(residual_term_variance=lambda: np.full(4, 0.1 ** 2))
    >>> state = SimpleNamespace(
    ...     selection=EventSelection(reject_sigma=4.0), passes=9, frozen_at=None,
    ...     recent_steps=[np.full(4, 0.005)] * 3, used=np.ones(4, bool),
    ...     offsets=np.array([0.5, -0.5, 0.0, 0.0]), last=last, reference=None,
    ...     geometry=ArrayGeometry.square_grid(2, side=10.0), config=SimpleNamespace(solver="cg"),
    ...     solver_covariance=lambda: None)
    >>> residual_errors_ns(state).tolist()
    [0.1, 0.1, 0.1, 0.1]
    >>> freeze_decisions(state), state.frozen_at, state.selection.decision_offsets_ns.tolist()
    (True, 9, [0.5, -0.5, 0.0, 0.0])
    >>> thaw_decisions(state); state.selection.decision_offsets_ns, state.frozen_at
    (None, None)

    A stall at an RMS of 0.02 ns (0.2 σ_res), or one detector moving by
    more than its error, is not frozen:

    >>> state.recent_steps[-1] = np.full(4, 0.02)
    >>> freeze_decisions(state), state.selection.decision_offsets_ns
    (False, None)
    >>> state.recent_steps[-1] = np.array([0.15, 0.0, 0.0, 0.0])   # 1.5 σ_res
    >>> freeze_decisions(state)
    False
    """
    steps = state.recent_steps
    if state.selection.decision_offsets_ns is not None or len(steps) < STALL_UPDATES:
        return False
    moved = np.max(steps, axis=0)[state.used]
    sigma = residual_errors_ns(state)
    floor = float(np.sqrt(np.mean(sigma ** 2)))
    if np.sqrt(np.mean(moved ** 2)) >= FREEZE_FRACTION * floor or np.any(moved >= sigma):
        return False
    state.selection = replace(state.selection, decision_offsets_ns=state.offsets.copy())
    state.frozen_at = state.passes
    return True


def thaw_decisions(state: CalibrationState) -> None:
    """Decide at the offsets of each pass again (after an exclusion or a
    pre-modulation step, which move the fits by more than a stall)."""
    if state.selection.decision_offsets_ns is not None:
        state.selection = replace(state.selection, decision_offsets_ns=None)
    state.frozen_at = None


def flag_noisy(state: CalibrationState) -> bool:
    """Flag (not exclude) the calibrated detectors whose hits the noise
    window dropped far more often than the array's (``noisy``,
    :func:`eascal.calib.health.noisy_detectors`): an entry each in
    ``state.flagged`` with its rate and the array's, Hz. True when any was."""
    last, window = state.last, state.selection.noise_window_ns
    if window is None or last is None or last.dropped is None:
        return False
    n_events = int(last.moments.status_counts.sum())
    found = noisy_detectors(last.dropped, n_events, last.readout_span_ns, window,
                            state.used, state.config)
    if found is None or not found[0].any():
        return False
    mask, rate, median = found
    state.flagged = [{"detector_id": int(state.geometry.detector_id[j]), "flag": "noisy",
                      "rate_hz": float(rate[j]), "dropped_hits": int(last.dropped[j]),
                      "array_median_rate_hz": median} for j in np.flatnonzero(mask)]
    return True


def drop_wide(state: CalibrationState) -> bool:
    """Once the offsets are right, residuals wider than the detector's
    geometry predicts are its own (noise, bad timing): exclude it (checked
    once). True when any was excluded (pass again)."""
    if state.width_checked:
        return False
    state.width_checked = True
    stats = state.last
    if stats.lever_w is None and state.used.sum() >= 4:
        # The 'cg' solver's passes are fused with its operator products and
        # sample no leverages, which the check needs: one plain pass.
        config = state.config
        stats = state.source.run_pass(state.geometry, state.offsets, state.used, config.weights,
                                      state.selection, config.premodulation_shape)
        state.passes += 1
        state.bar.update(1)
    wide = wide_residuals(stats, state.used, state.config)
    if wide is None or not wide[0].any():
        return False
    flagged, details = wide
    rms = residual_rms(stats.sum_wr2, stats.sum_w)
    drop(state, flagged, "wide_residuals", rms, "has wide residuals", details=details)
    return True


def premodulation_update_step(state: CalibrationState) -> bool:
    """Infer the change of (L, M) from the converged pass (Sec. 3.2) and move
    the offsets by the plane it implies. True when another round of passes is
    needed; False when the step settled (its shift is below the tolerance) or
    the updates ran out (then ``premodulation_settled`` says whether the next
    update would still have moved the offsets).
    """
    config, used = state.config, state.used
    update = premodulation_step(state.last.moments)
    xc, yc = state.centred_xy()
    shift = np.where(used, plane_ns(update.delta_l, update.delta_m, xc, yc), 0.0)
    settled = bool(np.max(np.abs(shift[used])) < config.tolerance_ns)
    if len(state.updates) >= config.max_premodulation_steps:
        state.premodulation_settled = settled
        if not settled:
            warnings.warn(f"the pre-modulation step did not settle in "
                          f"{config.max_premodulation_steps} updates", ConvergenceWarning,
                          stacklevel=3)
        return False
    if not state.updates:
        state.after_cp_step = state.last.moments.harmonics()
    state.updates.append(update)
    if abs(update.k) < ILL_CONDITIONED_K:
        warnings.warn(f"pre-modulation step ill-conditioned: k = 1 − ½⟨sinθ⟩⟨1/sinθ⟩ "
                      f"= {update.k:.3f}, noise amplified by 1/|k| = {1 / abs(update.k):.0f}",
                      IllConditionedWarning, stacklevel=3)
    state.assumed_l += update.delta_l
    state.assumed_m += update.delta_m
    thaw_decisions(state)
    # The CP step with the new (L, M) moves Δ̂ by this plane: apply it now,
    # so that the next pass starts converged.
    state.offsets = state.offsets + shift
    state.gauge(state.offsets)
    state.premodulation_settled = settled
    return not settled


def warn_unconverged(state: CalibrationState) -> None:
    """A ConvergenceWarning when the last round of passes ran out."""
    if state.converged:
        return
    config = state.config
    last_change = state.changes[-1] if state.changes else float("nan")
    warnings.warn(f"no convergence in {config.max_passes} passes: the largest offset change "
                  f"of the last pass was {last_change:.3g} ns "
                  f"(tolerance {config.tolerance_ns:g} ns)", ConvergenceWarning, stacklevel=3)
