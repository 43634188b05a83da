"""What a calibration knows between its passes (:class:`CalibrationState`).

The driver (:func:`eascal.calib.calibrate`) and its steps
(:mod:`eascal.calib.steps`) read and update one state object: the current
offsets and which detectors they are for, the assumed mean true cosines
(L, M), the statistics of the first and the latest pass, and what was
decided on the way (exclusions, pre-modulation updates, convergence).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from eascal.calib.config import CalibrationConfig
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.reco.passes import PassStatistics
from eascal.reco.selection import EventSelection


@dataclass(eq=False)
class CalibrationState:
    """The state of a calibration between passes.

    Attributes
    ----------
    source : PassSource
        Where the passes read the hits (:mod:`eascal.sources`).
    geometry : ArrayGeometry
    config : CalibrationConfig
    reference : int or None
        Index of the reference detector (offset fixed to 0), None for the
        mean gauge.
    offsets : ndarray
        Current offsets Δ̂ (0 for detectors not used).
    used : ndarray of bool
        Detectors that are calibrated (not excluded).
    status : ndarray of object
        'ok' or why the detector is excluded (:mod:`eascal.calib.health`).
    assumed_l, assumed_m : float
        The mean true cosines (L, M) the CP step assumes.
    selection : EventSelection
        The hit rejection and cuts of the next pass: the configured ones, but
        without the χ² cut until the offsets have converged (uncalibrated
        offsets inflate every χ²).
    first, last : PassStatistics or None
        The first and the latest pass.
    passes : int
        Data passes so far.
    changes : list of float
        Largest offset change of each update.
    health : list of dict
        Each exclusion with its reason and the values that decided it.
    updates : list of PremodulationUpdate
        The pre-modulation updates so far.
    after_cp_step : list or None
        Harmonics after the first CP step that assumed L = M = 0 (Eq. 10).
    converged : bool
        The latest round of passes converged.
    premodulation_settled : bool
        The pre-modulation step settled (always True without 'auto').
    width_checked : bool
        The residual widths have been checked (once, at the first convergence).
    coarse : ndarray or None
        Deflation basis of the 'cg' solver for the used detectors.
    flagged : list of dict
        Calibrated detectors with a health flag (:data:`eascal.calib.health.DETECTOR_FLAGS`).
    profile : ProfileLearning or None
        The front profile being learned (``selection.front_profile='learn'``;
        :mod:`eascal.calib.profile`); ``selection`` then carries its current
        values.
    frozen_at : int or None
        The pass after which the hit selection and the cuts were frozen at
        the offsets of then (``selection.decision_offsets_ns``;
        :func:`eascal.calib.steps.freeze_decisions`), None while they are not.
    recent_steps : list of ndarray
        |change| of every detector's offset in each of the latest
        :data:`eascal.calib.steps.STALL_UPDATES` updates.
    """

    source: object
    geometry: ArrayGeometry
    config: CalibrationConfig
    reference: int | None
    offsets: np.ndarray
    used: np.ndarray
    status: np.ndarray
    assumed_l: float
    assumed_m: float
    selection: EventSelection
    on_update: object = None
    bar: object = None
    first: PassStatistics | None = None
    last: PassStatistics | None = None
    passes: int = 0
    changes: list = field(default_factory=list)
    health: list = field(default_factory=list)
    updates: list = field(default_factory=list)
    after_cp_step: list | None = None
    converged: bool = False
    premodulation_settled: bool = True
    width_checked: bool = False
    coarse: np.ndarray | None = None
    solver_memory: dict = field(default_factory=lambda: {"covariance": None, "diagonal": None,
                                                         "used": None})
    flagged: list = field(default_factory=list)
    profile: object = None
    frozen_at: int | None = None
    recent_steps: list = field(default_factory=list)

    @classmethod
    def start(cls, source, geometry: ArrayGeometry, config: CalibrationConfig,
              on_update=None) -> "CalibrationState":
        """The state before the first pass: all detectors used, offsets 0.

        >>> from eascal import ArrayGeometry, CalibrationConfig
        >>> state = CalibrationState.start(None, ArrayGeometry.square_grid(2, side=10.0),
        ...                                CalibrationConfig(premodulation=(0.01, 0.0)))
        >>> state.used.tolist(), state.offsets.tolist(), (state.assumed_l, state.assumed_m)
        ([True, True, True, True], [0.0, 0.0, 0.0, 0.0], (0.01, 0.0))
        """
        nd = geometry.n_detectors
        reference = None
        if config.reference_detector is not None:
            match = np.flatnonzero(geometry.detector_id == config.reference_detector)
            if match.size == 0:
                raise InputError(f"reference detector {config.reference_detector} "
                                 "is not in the geometry")
            reference = int(match[0])
        assumed = config.premodulation if isinstance(config.premodulation, tuple) else (0.0, 0.0)
        selection = (replace(config.selection, max_chi2_ndf=None)
                     if config.selection.max_chi2_ndf is not None else config.selection)
        profile = None
        if isinstance(selection.front_profile, str):  # 'learn'
            from eascal.calib.profile import ProfileLearning, learning_selection

            profile = ProfileLearning.start(geometry)
            selection = learning_selection(selection, profile)
        return cls(source=source, geometry=geometry, config=config, reference=reference,
                   offsets=np.zeros(nd), used=np.ones(nd, dtype=bool),
                   status=np.full(nd, "ok", dtype=object), assumed_l=assumed[0],
                   assumed_m=assumed[1], selection=selection, on_update=on_update,
                   width_checked=config.health_sigma is None, profile=profile)

    def centred_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """Detector positions relative to the centroid of the used detectors.

        >>> from eascal import ArrayGeometry, CalibrationConfig
        >>> state = CalibrationState.start(None, ArrayGeometry.square_grid(2, side=10.0),
        ...                                CalibrationConfig())
        >>> state.used[3] = False
        >>> [v.round(2).tolist() for v in state.centred_xy()]
        [[-1.67, 3.33, -1.67, 3.33], [-1.67, -1.67, 3.33, 3.33]]
        """
        xc, yc, _ = self.geometry.centroid(self.used)
        return self.geometry.x - xc, self.geometry.y - yc

    def gauge(self, values: np.ndarray) -> None:
        """Fix the unobservable common shift δ0 (in place): the reference
        detector's offset, or the mean over used detectors, becomes 0.

        >>> from eascal import ArrayGeometry, CalibrationConfig
        >>> state = CalibrationState.start(None, ArrayGeometry.square_grid(2, side=10.0),
        ...                                CalibrationConfig())
        >>> offsets = np.array([1.0, 2.0, 3.0, 6.0])
        >>> state.gauge(offsets); offsets.tolist()
        [-2.0, -1.0, 0.0, 3.0]
        """
        ref = self.reference
        values[self.used] -= values[ref] if ref is not None else values[self.used].mean()

    def solver_covariance(self):
        """The 'direct' solver's covariance, if it is for the detectors now used.

        >>> from eascal import ArrayGeometry, CalibrationConfig
        >>> CalibrationState.start(None, ArrayGeometry.square_grid(2, side=10.0),
        ...                        CalibrationConfig()).solver_covariance() is None
        True
        """
        memory = self.solver_memory
        if memory["covariance"] is not None and np.array_equal(memory["used"], self.used):
            return memory["covariance"]
        return None
