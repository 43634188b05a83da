"""The result of a calibration: offsets, their errors, and what was measured on the way.

:func:`calibration_result` turns the final :class:`~eascal.calib.state.CalibrationState`
into a :class:`CalibrationResult`: every offset with its statistical error
(docs/conventions.md §4: the CP term, with the pre-modulation step's fixed
point when it ran, and the residual term), the CP of the uncalibrated data,
the harmonics before and after, the detector health and the event counts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from eascal.calib.config import CalibrationConfig
from eascal.calib.cp import characteristic_plane, plane_angles, plane_variance_ns2
from eascal.calib.health import DETECTOR_STATUSES, FALSE_EXCLUSION_RATE, residual_rms
from eascal.calib.premodulation import cp_covariance
from eascal.calib.verdict import pooled_time_rms
from eascal.frame import wrap_phase
from eascal.geometry import ArrayGeometry
from eascal.physics.floor import calibrated_residual_variance
from eascal.reco.moments import DirectionMoments
from eascal.reco.selection import STATUS_NAMES, STATUS_OK


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Offsets, their errors and everything measured on the way.

    Attributes
    ----------
    geometry : ArrayGeometry
    offsets_ns : ndarray
        Δ̂ per detector, NaN when ``status`` is not 'ok'. Subtract from the
        measured times to calibrate them.
    sigma_ns, sigma_cp_ns, sigma_residual_ns : ndarray
        Total statistical error and its CP (with pre-modulation) and residual
        terms (docs/conventions.md §4).
    n_hits : ndarray
        Hits of each detector in the fitted events of the last pass.
    residual_rms_ns : ndarray
        RMS of each detector's time residuals in the last pass.
    rejected_hits : ndarray
        Hits of each detector rejected by the robust fit in the last pass.
    health : list of dict
        Each excluded detector with its reason ('no_hits', 'too_few_hits',
        'high_rate', 'wide_residuals') and the values that decided it.
    dropped_hits : ndarray or None
        With a noise window: hits of each detector it dropped in the last pass.
    flagged : list of dict
        Calibrated detectors with a health flag ('noisy': its rate of dropped
        hits and the array's median, Hz; :func:`eascal.calib.health.noisy_detectors`).
    status : ndarray of str
        'ok' or the reason the detector has no offset (see ``health``).
    characteristic_plane : dict
        a, b (with errors), θ0, φ0 of the uncalibrated data (Eq. 4).
    premodulation : dict
        Mode, (L, M) used, their errors, and with 'auto' the g1, φ1 and k.
    harmonics_before, harmonics_after : list of HarmonicEstimate
        Azimuthal harmonics 1-3 of the first and the last pass.
    harmonics_after_cp_step : list of HarmonicEstimate or None
        With 'auto': after the first CP step that assumed L = M = 0 (Eq. 10).
    passes : int
    converged : bool
    max_change_ns : list of float
        Largest offset change of each pass that updated the offsets.
    event_counts : dict
    config : CalibrationConfig
    moments_before, moments_after : DirectionMoments
        Sufficient statistics of the directions of the first and the last pass.
    l_before, m_before, ok_before, l_after, m_after, ok_after : ndarray or None
        Direction cosines of the first and the last pass, for plots (None
        when the passes streamed the data).
    front_profile : FrontProfile or None
        The front profile learned with the offsets (``front_profile='learn'``,
        with errors) or applied; None without one.
    decisions_frozen_at : int or None
        The pass after which the offsets had stalled far below their errors
        and the hit selection and cuts were decided at the offsets of then
        (:func:`eascal.calib.steps.freeze_decisions`); None if they were not.
    time_rms_ns, time_rms_dof : float or None
        Time RMS of the last pass's hits, pooled over the calibrated
        detectors and unfolded for the fits' leverage, and its degrees of
        freedom (:func:`eascal.calib.verdict.pooled_time_rms`).
    last_step_ns : ndarray or None
        |change| of each offset in the last update.

    Examples
    --------
    With 1 ns of jitter both terms of the floor show; the residual one is
    1 ns · √(1 − 3/9) / √3000 = 0.015 ns (the plane fit takes 3 of the 9
    degrees of freedom of each shower):

    >>> from eascal import SimulationConfig, calibrate, simulate
    >>> geometry = ArrayGeometry.square_grid(3, side=30.0)
    >>> sim = simulate(geometry, SimulationConfig(n_events=3_000, jitter_ns=1.0, seed=2))
    >>> result = calibrate(sim.hits, geometry, CalibrationConfig(min_hits=10))
    >>> {term: round(v, 3) for term, v in result.floor_terms_ns().items()}
    {'total': 0.235, 'cp': 0.234, 'residual': 0.015}
    >>> result.summary()["detector_counts"]["ok"], result.event_counts["fitted"]
    (9, 3000)
    """

    geometry: ArrayGeometry
    offsets_ns: np.ndarray
    sigma_ns: np.ndarray
    sigma_cp_ns: np.ndarray
    sigma_residual_ns: np.ndarray
    n_hits: np.ndarray
    residual_rms_ns: np.ndarray
    rejected_hits: np.ndarray
    health: list
    status: np.ndarray
    characteristic_plane: dict
    premodulation: dict
    harmonics_before: list
    harmonics_after: list
    harmonics_after_cp_step: list | None
    passes: int
    converged: bool
    max_change_ns: list
    event_counts: dict
    config: CalibrationConfig
    moments_before: DirectionMoments = field(repr=False)
    moments_after: DirectionMoments = field(repr=False)
    l_before: np.ndarray | None = field(default=None, repr=False)
    m_before: np.ndarray | None = field(default=None, repr=False)
    ok_before: np.ndarray | None = field(default=None, repr=False)
    l_after: np.ndarray | None = field(default=None, repr=False)
    m_after: np.ndarray | None = field(default=None, repr=False)
    ok_after: np.ndarray | None = field(default=None, repr=False)
    dropped_hits: np.ndarray | None = None
    flagged: list = field(default_factory=list)
    front_profile: object = None
    decisions_frozen_at: int | None = None
    time_rms_ns: float | None = None
    time_rms_dof: float = 0.0
    last_step_ns: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> np.ndarray:
        return self.status == "ok"

    @property
    def floor_ns(self) -> float:
        """Statistical floor: RMS over calibrated detectors of σ (docs/conventions.md §4)."""
        return float(np.sqrt(np.mean(self.sigma_ns[self.ok] ** 2)))

    def floor_terms_ns(self) -> dict:
        ok = self.ok
        return {"total": self.floor_ns,
                "cp": float(np.sqrt(np.mean(self.sigma_cp_ns[ok] ** 2))),
                "residual": float(np.sqrt(np.mean(self.sigma_residual_ns[ok] ** 2)))}

    def summary(self) -> dict:
        """Machine-readable summary (the summary JSON of docs/conventions.md §5)."""
        return {
            "characteristic_plane": self.characteristic_plane,
            "premodulation": self.premodulation,
            "passes": self.passes,
            "converged": self.converged,
            "max_change_ns": list(self.max_change_ns),
            "harmonics_before": [h.to_dict() for h in self.harmonics_before],
            "harmonics_after": [h.to_dict() for h in self.harmonics_after],
            "harmonics_after_cp_step": (None if self.harmonics_after_cp_step is None else
                                        [h.to_dict() for h in self.harmonics_after_cp_step]),
            "statistical_floor_ns": self.floor_terms_ns(),
            "event_counts": self.event_counts,
            "detector_counts": {s: int(np.sum(self.status == s)) for s in DETECTOR_STATUSES},
            "health": {"excluded": self.health, "flagged": self.flagged,
                       "criteria": {"min_hits": self.config.min_hits,
                                    "health_sigma": self.config.health_sigma,
                                    "rate_factor": self.config.rate_factor,
                                    "width_factor": self.config.width_factor,
                                    "false_exclusion_rate": FALSE_EXCLUSION_RATE}},
            "selection": {**self.config.selection.to_dict(),
                          "rejected_hits": int(self.rejected_hits.sum()),
                          **({} if self.dropped_hits is None else
                             {"dropped_hits": int(self.dropped_hits.sum())}),
                          "decisions_frozen_at_pass": self.decisions_frozen_at},
            "config": self.config.to_dict(),
            "detectors": self.detector_table(),
            "azimuth_histograms": self.azimuth_histograms(),
            "front_profile": (None if self.front_profile is None
                              else self.front_profile.to_dict()),
            "verdict": self.verdict(),
        }

    def verdict(self) -> dict:
        """Whether the result is to be trusted: ``ok``, ``warning`` or
        ``failed`` with the reasons (:func:`eascal.calib.verdict.verdict`)."""
        from eascal.calib.verdict import verdict

        return verdict(self)

    def detector_table(self) -> dict:
        """Per-detector columns: id, position, offset, σ and its terms, hits,
        residual RMS, rejected (and, with a noise window, dropped) hits, status
        (NaN where not calibrated)."""
        g = self.geometry
        dropped = {} if self.dropped_hits is None else {"dropped_hits": self.dropped_hits}
        return {"detector_id": g.detector_id, "x": g.x, "y": g.y, "z": g.z,
                "offset_ns": self.offsets_ns, "sigma_ns": self.sigma_ns,
                "sigma_cp_ns": self.sigma_cp_ns, "sigma_residual_ns": self.sigma_residual_ns,
                "n_hits": self.n_hits, "residual_rms_ns": self.residual_rms_ns,
                "rejected_hits": self.rejected_hits, **dropped, "status": self.status}

    def azimuth_histograms(self) -> dict:
        """Reconstructed azimuths of the first and the last pass in 72 bins."""
        return {"edges_rad": np.linspace(0.0, 2.0 * np.pi, self.moments_before.histogram.size + 1),
                "before": self.moments_before.histogram, "after": self.moments_after.histogram}


def calibration_result(state) -> CalibrationResult:
    """The :class:`CalibrationResult` of a calibration's final state.

    What :func:`eascal.calib.calibrate` returns, from the state it converged:

    >>> from eascal import SimulationConfig, simulate
    >>> from eascal.calib.driver import CalibrationState, calibrate, converge
    >>> from eascal.progress import progress_bar
    >>> from eascal.sources import as_source
    >>> geometry, config = ArrayGeometry.square_grid(4, side=30.0), CalibrationConfig(min_hits=10)
    >>> sim = simulate(geometry, SimulationConfig(n_events=2_000, jitter_ns=0.5, seed=6))
    >>> state = CalibrationState.start(as_source(sim.hits), geometry, config)
    >>> state.bar = progress_bar("calibrating", enabled=False)
    >>> converge(state); result = calibration_result(state)
    >>> result.converged, np.array_equal(result.offsets_ns, calibrate(sim.hits, geometry, config).offsets_ns)
    (True, True)
    """
    config, geometry, last, first = state.config, state.geometry, state.last, state.first
    used, updates = state.used, state.updates
    auto = config.premodulation == "auto" and bool(updates)
    response = (updates[-1].k_l, updates[-1].k_m) if auto else None
    cov = cp_covariance(last.moments, response)
    sigma_cp, sigma_res = detector_errors(state, cov)
    sigma = np.sqrt(sigma_cp ** 2 + sigma_res ** 2)
    time_rms, time_dof = pooled_time_rms(last, used)

    a, b = characteristic_plane(*first.moments.mean_lm, state.assumed_l, state.assumed_m)
    # Error of a = ⟨l'⟩ − L against the true CP ⟨l' − l⟩: that of ⟨l⟩ − L, the
    # sample mean of l alone (L given) or the pre-modulation fixed point.
    cov1 = cov if auto else first.moments.lm_covariance()
    theta0, phi0 = plane_angles(a, b)
    cp = {"a": a, "b": b, "sigma_a": float(np.sqrt(cov1[0, 0])),
          "sigma_b": float(np.sqrt(cov1[1, 1])), "theta0_rad": theta0, "phi0_rad": phi0}

    return CalibrationResult(
        geometry=geometry, offsets_ns=np.where(used, state.offsets, np.nan), sigma_ns=sigma,
        sigma_cp_ns=sigma_cp, sigma_residual_ns=sigma_res, n_hits=last.count.copy(),
        residual_rms_ns=np.where(used, residual_rms(last.sum_wr2, last.sum_w), np.nan),
        rejected_hits=last.rejected.copy(), health=state.health,
        status=state.status.astype(str), characteristic_plane=cp,
        premodulation=_premodulation_section(state, cov),
        harmonics_before=first.moments.harmonics(),
        harmonics_after=last.moments.harmonics(),
        harmonics_after_cp_step=state.after_cp_step, passes=state.passes,
        converged=state.converged and state.premodulation_settled,
        max_change_ns=state.changes, event_counts=_event_counts(last.moments), config=config,
        moments_before=first.moments, moments_after=last.moments,
        **_event_arrays(first, last),
        dropped_hits=(None if state.selection.noise_window_ns is None or last.dropped is None
                      else last.dropped.copy()), flagged=state.flagged,
        front_profile=_front_profile(state), decisions_frozen_at=state.frozen_at,
        time_rms_ns=time_rms, time_rms_dof=time_dof,
        last_step_ns=np.where(used, state.recent_steps[-1], np.nan) if state.recent_steps else None)


def _front_profile(state):
    """The learned profile (with errors), the applied one, or None."""
    if state.profile is not None:
        return state.profile.result()
    return state.config.selection.front_profile


def detector_errors(state, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The CP and residual terms of each detector's error, ns (docs/conventions.md §4).

    ``cov`` is the covariance of the CP (a, b). Positions are relative to the
    gauge's origin: the centroid of the calibrated detectors, or the reference
    detector.

    The residual term is the solver's covariance ('direct'), the first-order
    model of the pass's leverages ('iterate',
    :func:`~eascal.physics.floor.calibrated_residual_variance`), or the
    per-detector std(r)/√n ('cg'). Four detectors 10 m apart, σ(a) = σ(b) =
    0.1 mrad, a 'cg' residual term of 0.1 ns: against a reference detector
    its term adds in quadrature to every other's, and the CP term grows with
    the distance from it.

    >>> from types import SimpleNamespace
    >>> from eascal.frame import C_M_PER_NS
    >>> last = SimpleNamespace(residual_term_variance=lambda: np.full(4, 0.01))
    >>> state = SimpleNamespace(geometry=ArrayGeometry.square_grid(2, side=20.0), used=np.ones(4, bool),
    ...                         reference=0, last=last, solver_covariance=lambda: None,
    ...                         config=SimpleNamespace(solver="cg"))
    >>> sigma_cp, sigma_res = detector_errors(state, np.diag([1e-8, 1e-8]))
    >>> (sigma_cp * C_M_PER_NS * 1e4).round(6).tolist(), sigma_res.round(6).tolist()
    ([0.0, 10.0, 10.0, 14.142136], [0.0, 0.141421, 0.141421, 0.141421])
    """
    geometry, used, ref, last = state.geometry, state.used, state.reference, state.last
    if ref is None:
        xc, yc, _ = geometry.centroid(used)
    else:
        xc, yc = geometry.x[ref], geometry.y[ref]
    var_cp = plane_variance_ns2(cov, geometry.x - xc, geometry.y - yc)
    covariance = state.solver_covariance()
    if covariance is not None:
        # The solver's covariance of the non-plane part (mean gauge), in the
        # gauge in use: Δ_j − Δ_ref has variance C_jj − 2 C_jr + C_rr.
        idx = np.flatnonzero(used)
        r = None if ref is None else int(np.searchsorted(idx, ref))
        var_res = np.full(geometry.n_detectors, np.nan)
        var_res[idx] = np.maximum(covariance.variances(r), 0.0)
    elif state.config.solver == "iterate":
        # The non-planar part of the global least squares from the pass's
        # leverages, not std(r)/√n: docs/method.md §6.
        var_res = calibrated_residual_variance(last, geometry, used, ref)
    else:
        var_res = np.where(used, last.residual_term_variance(), np.nan)
        if ref is not None:
            var_res = var_res + var_res[ref]
            var_res[ref] = 0.0
    return np.where(used, np.sqrt(var_cp), np.nan), np.sqrt(var_res)


def _premodulation_section(state, cov) -> dict:
    """Mode, (L, M) used and, after 'auto' updates, their errors, g1, φ1 and k."""
    config, updates = state.config, state.updates
    big_l, big_m = state.assumed_l, state.assumed_m
    pm = {"mode": config.premodulation if isinstance(config.premodulation, str) else "given",
          "shape": config.premodulation_shape, "L": float(big_l), "M": float(big_m)}
    if config.premodulation == "auto" and updates:
        mean_sin = updates[-1].mean_sin_theta
        pm.update({
            "sigma_L": float(np.sqrt(cov[0, 0])), "sigma_M": float(np.sqrt(cov[1, 1])),
            "g1": float(2.0 * np.hypot(big_l, big_m) / mean_sin),
            "phi1_rad": float(wrap_phase(np.arctan2(-big_m, big_l))),
            "k": updates[-1].k, "k_response": [updates[-1].k_l, updates[-1].k_m],
            "mean_sin_theta": mean_sin,
            "mean_inv_sin_theta": updates[-1].mean_inv_sin_theta, "steps": len(updates),
            "settled": state.premodulation_settled})
    return pm


def _event_counts(moments: DirectionMoments) -> dict:
    counts = moments.status_counts
    event_counts = {"total": int(counts.sum()), "fitted": int(counts[STATUS_OK])}
    event_counts.update({f"skipped_{name}": int(c) for name, c in zip(STATUS_NAMES, counts)
                         if name != "ok"})
    return event_counts


def _event_arrays(first, last) -> dict:
    """Per-event directions of the first and the last pass, when in memory."""
    if first.l is None or last.l is None:
        return {}
    return {"l_before": first.l, "m_before": first.m, "ok_before": first.ok,
            "l_after": last.l.copy(), "m_after": last.m.copy(), "ok_after": last.ok}


def time_span_ns(timestamp_ns) -> list[int] | None:
    """The first and last event timestamp (int64 ns) of a run, for the
    summary's ``inputs.time_span_ns``; None without timestamps.

    >>> time_span_ns(np.array([30, 10, 20], dtype=np.int64)), time_span_ns(None)
    ([10, 30], None)
    """
    if timestamp_ns is None or len(timestamp_ns) == 0:
        return None
    return [int(np.min(timestamp_ns)), int(np.max(timestamp_ns))]
