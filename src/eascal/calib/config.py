"""The settings of a calibration (:class:`CalibrationConfig`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from eascal.calib.health import FALSE_EXCLUSION_RATE
from eascal.calib.solver import SOLVERS
from eascal.errors import InputError
from eascal.options import option
from eascal.reco.moments import SHAPES
from eascal.reco.selection import EventSelection


#: Weights of the plane fits besides unit weights (None).
WEIGHTS = ("charge",)


@dataclass(frozen=True)
class CalibrationConfig:
    """Settings of :func:`calibrate`.

    The fields that ``eascal calibrate`` sets declare their flag and help
    (:func:`eascal.options.option`); their defaults are the command's.

    Parameters
    ----------
    premodulation : 'none', 'auto' or (L, M)
        Mean true direction cosines assumed by the CP step: zero, inferred
        from the first harmonic (Sec. 3.2), or given.
    premodulation_shape : 'flat' or 'sincos'
        Zenith dependence h(θ) of the true first harmonic assumed by 'auto':
        flat, as the paper (Sec. 3.2), or ∝ sinθ cosθ, as the geomagnetic
        effect (docs/geomagnetic.md); see :mod:`eascal.reco.moments`.
    tolerance_ns : float
        Stop when no offset changes by more than this in a pass.
    max_passes : int
        Upper limit on the passes over the data.
    min_hits : int
        Detectors with fewer hits (in fitted events) get no offset.
    min_events : int
        Fewer events passing the fit and the cuts is an error: the CP and
        its floor rest on the mean over events.
    reference_detector : int, optional
        Id of the detector whose offset is fixed to 0; by default the mean
        offset of the calibrated detectors is 0.
    max_premodulation_steps : int
        Upper limit on the pre-modulation updates with ``'auto'``.
    weights : None or 'charge'
        Weights of the plane fits.
    selection : EventSelection
        Hit rejection and event cuts of every pass.
    health_sigma : float, optional
        Detector health (:mod:`eascal.calib.health`): exclude a detector only
        on evidence of at least this many standard deviations, and never
        below the Bonferroni threshold of a FALSE_EXCLUSION_RATE (1e-3) chance
        of excluding any healthy detector: a hit count above the other
        detectors' median (counting error and their spread), or, once the
        offsets have converged, a residual variance above what the
        detector's own geometry predicts, σ²(1 − λ_j) (λ_j its mean leverage
        in the fits, σ² pooled over the others). None: no health checks.
    rate_factor : float
        A high hit count must also be this many times the others' median.
    width_factor : float
        A detector with wide residuals must also have an own time RMS
        (unfolded from its leverage in the fits) this many times the other
        detectors' σ.
    solver : 'iterate', 'cg' or 'direct'
        The offset update of a pass: the paper's residual step (the mean
        residual of each detector), or a Gauss-Newton step that solves the
        normal equations of all events at once, by conjugate gradients
        (matrix-free, one data pass per iteration) or densely by Cholesky
        (one pass; a few thousand detectors at most). See :mod:`eascal.calib.solver`.
        'direct' also gives the covariance of the offsets from the same system.

    Examples
    --------
    Given (L, M) become a tuple of floats (a list in the dictionary):

    >>> CalibrationConfig(premodulation=[0, 0.01]).premodulation
    (0.0, 0.01)
    >>> CalibrationConfig(premodulation=(0, 0.01)).to_dict()["premodulation"]
    [0.0, 0.01]
    >>> CalibrationConfig(premodulation=(0.8, 0.8))
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: premodulation (0.8, 0.8): L, M must be two finite numbers with L² + M² < 1
    """

    premodulation: str | tuple = field(default="none", metadata=option(
        "--premodulation", "mean true direction cosines: zero (none), inferred from the first "
        "harmonic (auto, Sec. 3.2) or given", type="premodulation", metavar="none|auto|L,M"))
    premodulation_shape: str = field(default="flat", metadata=option(
        "--premodulation-shape", "zenith dependence of the true first harmonic that "
        "--premodulation auto assumes: flat (the paper's Sec. 3.2) or sinθ cosθ (geomagnetic; "
        "docs/geomagnetic.md)", choices=SHAPES))
    tolerance_ns: float = field(default=1e-3, metadata=option(
        "--tolerance", "stop when no offset changes by more than this, ns",
        type="positive_float", metavar="NS"))
    max_passes: int = field(default=50, metadata=option(
        "--max-passes", "upper limit on the passes over the data", type="positive_int",
        metavar="N"))
    min_hits: int = field(default=100, metadata=option(
        "--min-hits", "detectors with fewer hits get no offset", type="positive_int",
        metavar="N"))
    min_events: int = field(default=100, metadata=option(
        "--min-events", "fail (exit 2) when fewer events pass the fit and the cuts",
        type="positive_int", metavar="N"))
    reference_detector: int | None = field(default=None, metadata=option(
        "--reference-detector", "fix this detector's offset to 0", type=int, metavar="ID",
        default_text="mean offset 0"))
    max_premodulation_steps: int = field(default=10, metadata=option(
        "--max-premodulation-steps", "upper limit on the updates of --premodulation auto",
        type="positive_int", metavar="N"))
    weights: str | None = field(default=None, metadata=option(
        "--weights", "weight each hit of the fits by its charge", choices=WEIGHTS,
        default_text="unit weights"))
    selection: EventSelection = EventSelection()
    health_sigma: float | None = field(default=5.0, metadata=option(
        "--health-sigma", "exclude a detector only on evidence of at least S σ (and never "
        f"beyond a {FALSE_EXCLUSION_RATE:g} chance of excluding a healthy one): a hit count "
        "above the other detectors' median, or a residual variance above what its geometry "
        "predicts, σ²(1 − leverage); 'off' keeps all", type="health_sigma", metavar="S|off"))
    rate_factor: float = field(default=3.0, metadata=option(
        "--rate-factor", "a high hit count must also be this many times the other detectors' "
        "median", type="at_least_one", metavar="F"))
    width_factor: float = field(default=1.5, metadata=option(
        "--width-factor", "a detector with wide residuals must also time this many times "
        "worse than the others (its own time RMS, unfolded from its leverage in the fits)",
        type="at_least_one", metavar="F"))
    solver: str = field(default="iterate", metadata=option(
        "--solver", "offset update of a pass: the paper's residual step (iterate), or the "
        "global least-squares solution by conjugate gradients (cg: one data pass per "
        "iteration) or dense Cholesky (direct: a few thousand detectors; also gives the "
        "offsets' covariance)", choices=SOLVERS))

    def __post_init__(self):
        pm = self.premodulation
        if isinstance(pm, str):
            if pm not in ("none", "auto"):
                raise InputError(f"premodulation '{pm}' is not 'none', 'auto' or L,M")
        else:
            try:
                lm = tuple(float(v) for v in pm)
            except (TypeError, ValueError):
                raise InputError(f"premodulation {pm!r} is not 'none', 'auto' or L,M") from None
            if len(lm) != 2 or not all(np.isfinite(lm)) or lm[0] ** 2 + lm[1] ** 2 >= 1:
                raise InputError(f"premodulation {pm!r}: L, M must be two finite numbers with L² + M² < 1")
            object.__setattr__(self, "premodulation", lm)
        checks = [
            (self.tolerance_ns > 0, "tolerance_ns must be > 0"),
            (self.max_passes >= 1, "max_passes must be >= 1"),
            (self.min_hits >= 1, "min_hits must be >= 1"),
            (self.min_events >= 2, "min_events must be >= 2"),
            (self.max_premodulation_steps >= 1, "max_premodulation_steps must be >= 1"),
            (self.weights in (None, *WEIGHTS), "weights must be None or 'charge'"),
            (self.health_sigma is None or self.health_sigma > 0, "health_sigma must be > 0"),
            (self.rate_factor >= 1 and self.width_factor >= 1,
             "rate_factor and width_factor must be >= 1"),
            (isinstance(self.selection, EventSelection), "selection must be an EventSelection"),
            (self.solver in SOLVERS, f"solver must be one of {', '.join(SOLVERS)}"),
            (self.premodulation_shape in SHAPES,
             f"premodulation_shape must be one of {', '.join(SHAPES)}"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)

    def to_dict(self) -> dict:
        d = asdict(self)
        if isinstance(self.premodulation, tuple):
            d["premodulation"] = list(self.premodulation)
        d["selection"] = self.selection.to_dict()  # a profile as 'learn' or 'applied'
        return d
