"""Which hits and events the fits keep, and how they fit the front.

:class:`EventSelection` holds the robust hit rejection, the event cuts
(hits, χ², zenith), the front model (plane, or a cone around a core that is
the charge-weighted centroid, given, or fitted with an NKG lateral
distribution) and the front-thickness correction of every fit, and packs them
for the kernels of :mod:`eascal.kernels.planefit`. The status names of the
events the fits skip are here too.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from eascal.errors import InputError
from eascal.kernels.status import STATUS_NAMES, STATUS_OK  # noqa: F401 (their home)
from eascal.options import option

#: Shower age s and Molière radius r_M (m) of the NKG lateral distribution:
#: the simulated showers' (:class:`eascal.sim.simulation.ShowerRealism`, which
#: says where they come from) and the LDF core fit's defaults.
NKG_AGE = 1.2
NKG_MOLIERE_RADIUS_M = 120.0
#: What sets the offsets' mode of a learned front profile (eascal.calib.profile).
PROFILE_MODES = ("residuals", "tilt")
#: The hit weights of a learned front profile's fits (eascal.calib.profile).
PROFILE_WEIGHTS = ("unit", "learned")
#: r_τ (m) and b of the front thickness τ(ρ) = τ0 (1 + ρ/r_τ)^b: the simulated
#: showers' and the thickness correction's defaults.
THICKNESS_RADIUS_M = 30.0
THICKNESS_INDEX = 1.0


def _finite(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and bool(np.isfinite(v))


def _finite_vector(v) -> bool:
    v = np.asarray(v)
    return v.ndim == 1 and v.dtype.kind in "iuf" and bool(np.all(np.isfinite(v)))


def nkg_normalisation(age: float) -> float:
    """C(s) = Γ(4.5 − s) / (2π Γ(s) Γ(4.5 − 2s)) of the NKG density.

    Examples
    --------
    At s = 1, Γ(3.5)/Γ(2.5) = 2.5, so C = 2.5/2π:

    >>> from math import pi
    >>> round(nkg_normalisation(1.0) * 2 * pi, 12)
    2.5
    """
    from math import gamma, pi

    return gamma(4.5 - age) / (2 * pi * gamma(age) * gamma(4.5 - 2 * age))


@dataclass(frozen=True)
class EventSelection:
    """Robust fitting and event cuts.

    The fields that ``eascal calibrate`` and ``eascal reconstruct`` set
    declare their flag and help (:func:`eascal.options.option`).

    Parameters
    ----------
    reject_sigma : float, optional
        Reject, iteratively, the hits whose deletion residual r/(1 − h) (h
        the hit's leverage in the event's fit) exceeds this many times the
        event's robust scale of them, and refit (None: keep all). The scale is 1.4826 × MAD of the hits still used, times
        √(n/(n − 3)) for the fitted parameters, and never below
        ``time_resolution_ns``: not their RMS, which the outliers inflate (a
        noise hit 1 µs off makes the RMS of a 100-hit event 100 ns); and
        r/(1 − h), not r, since a lone hit far from the others pulls the fit
        onto itself.
    reject_iterations : int
        Largest number of rejection rounds per event.
    min_event_hits : int
        Events with fewer hits left are cut.
    max_chi2_ndf : float, optional
        Cut events with χ²/ndf above this, χ² = Σ w r²/σ_t² with the weights
        normalised to a mean of 1 in the event, ndf = n − 3. The calibration
        applies it only once the offsets have converged without it: before,
        the unknown offsets, not the events, dominate every χ².
    time_resolution_ns : float
        σ_t of that χ².
    zenith_min_deg, zenith_max_deg : float
        Keep events whose fitted zenith is in this range.
    front_slope_ns_per_m : float, optional
        α of a conical front, ns/m: fit t_j = t0 − u·r_j/c + α ρ_j + Δ_j, ρ_j
        the distance of detector j from the shower axis through the core, in
        the shower plane (see :mod:`eascal.kernels.planefit`). None: the plane.
    fit_front_slope : bool
        Fit α per event as a 4th linear parameter, t_j = t0 − u·r_j/c + α ρ_j
        + Δ_j, ρ_j from the previous fit's direction and the core; the
        direction is still solved in closed form. Needs a
        ``front_slope_ns_per_m`` > 0, the starting value: the plane fit is
        followed by one refit with that fixed α, then ``front_iterations``
        fits of (t0, l, m, α). Events with fewer than 5 used hits (4
        parameters, ndf ≥ 1) get status ``too_few_hits``; events whose ρ
        is an affine function of the positions (no curvature to tell α
        from a tilt) ``collinear``. ndf = n − 4 in the hit rejection and
        the χ² cut. :attr:`EventFits.front_slope_ns_per_m`
        holds the fitted α.
    core : {'centroid', 'given', 'ldf'}
        Core of the conical front: the charge-weighted centroid of the event's
        fitted hits (unit weights for hits without charges), per-event
        cores given to :func:`reconstruct` (``cores=``; for tests with the
        true cores), or (``'ldf'``, needs charges) the maximum-likelihood
        core of an NKG lateral distribution: Poisson likelihood of the
        particle counts of every used detector (charge k_j of a hit, 0 for
        a detector not hit) with mean μ_j = N_e A C(s)/r_M² f(r_j) cosθ,
        f = x^(s−2) (1 + x)^(s−4.5), x = max(r_j, 0.1 m)/r_M and r_j the
        distance from the axis in the shower plane (the simulator's model,
        :class:`eascal.sim.simulation.ShowerRealism`), with the size N_e
        profiled out; started at the charge-weighted centroid of the hits,
        with the plane fit's direction, then Fisher-scoring steps (see
        :func:`eascal.kernels.planefit.ldf_core`). The LDF core uses every
        used hit (also those rejected for their times) and is kept through
        the hit rejection. All at the mean height of the fitted hits.
    front_iterations : int
        Refits of the conical front, each with the corrections α ρ_j(u) of
        the previous fit's direction u, starting from the plane fit.
    ldf_age, ldf_moliere_radius_m : float
        Shower age s (0 < s ≤ 2) and Molière radius r_M (m) of the LDF core
        fit, fixed for every event (defaults :data:`NKG_AGE` and
        :data:`NKG_MOLIERE_RADIUS_M`, those of ShowerRealism).
    ldf_detector_area_m2 : float
        A of the LDF; it scales only the size N_e reported in
        :attr:`EventFits.core_size`.
    ldf_iterations : int
        Largest number of Fisher-scoring steps of the LDF core.
    ldf_min_radius_m : float
        The LDF fit takes the NKG shape flat inside this axis distance
        (m, ≥ 0.1; default 5). The simulator's 0.1 m makes the likelihood
        spike at every hit detector, which traps the fit; 5 m smooths that
        at the cost of a slightly worse model within 5 m of the axis.
    front_thickness_ns : float, optional
        τ0 of the front thickness: correct each time by the mean delay of the
        first of its k particles (k = the hit's charge), τ(ρ)/max(k, 1) with
        τ(ρ) = τ0 (1 + ρ/r_τ)^b, as the simulator draws it (ShowerRealism).
        Needs a fixed-slope cone and charges. None: no correction.
    front_thickness_radius_m, front_thickness_index : float
        r_τ (m) and b of τ(ρ) (defaults :data:`THICKNESS_RADIUS_M` and
        :data:`THICKNESS_INDEX`, those of ShowerRealism).
    noise_window_ns : float, optional
        Before any fit, keep per event only the hits whose times, corrected
        by the current offsets, lie in the window of this width (ns) that
        holds the most hits (the earliest of equal ones), as KM2A and
        ARGO-YBJ filter the noise of their µs readout windows; the others
        are dropped and counted per detector (:attr:`PassStatistics.dropped`).
        It must hold every shower hit: the front's spread over the footprint,
        D sinθ/c for a footprint D wide, plus the offsets and the thickness
        (README, "Noisy arrays"). None: keep all hits.
    front_profile : None, 'learn', FrontProfile or path, optional
        A front profile P_b(ρ) (:mod:`eascal.reco.profile`): fit
        t_j = t0 − u·r_j/c + P_b(ρ_j) + Δ_j, ρ_j as for the cone, b the
        zenith band of the previous fit's direction, with the core of
        ``core`` and ``front_iterations`` refits. A path is read as a saved
        profile (a CSV of :func:`eascal.reco.profile.write_profile_csv`);
        'learn' has the calibration learn it with the offsets
        (:mod:`eascal.calib.profile`). Not combined with a cone
        (``front_slope_ns_per_m``, ``fit_front_slope``) or the thickness.
    front_profile_mode : {'residuals', 'tilt'}
        What sets the mode that a learned profile shares with the offsets
        (docs/method.md §10): the residuals (through inclined showers; no
        cost on plane fronts), or the condition that the fitted directions
        do not follow the cores.
    front_profile_weights : {'unit', 'learned'}
        The hit weights of the fits while a profile is learned: the hits'
        own, or those times 1/σ²_c(ρ), the variance of the delays learned
        with the profile per node and particle-count class
        (docs/method.md §10).
    decision_offsets_ns : ndarray, optional
        Set by a calibration whose offsets stalled, not an option: decide
        the window, the rejection and the cuts with the times corrected by
        these offsets (one per detector), then fit the kept hits with the
        current ones (eascal.calib.steps.freeze_decisions). None: decide
        at the current offsets.
    """

    reject_sigma: float | None = field(default=None, metadata=option(
        "--reject-sigma", "reject, iteratively, hits with |deletion residual| > K × the "
        "event's robust width (1.4826 MAD, at least --time-resolution), and refit", type=float, metavar="K", default_text="keep all hits"))
    reject_iterations: int = field(default=3, metadata=option(
        "--reject-iterations", "rejection rounds per event", type="positive_int", metavar="N"))
    min_event_hits: int = field(default=3, metadata=option(
        "--min-event-hits", "cut events with fewer hits left", type="positive_int",
        metavar="N"))
    max_chi2_ndf: float | None = field(default=None, metadata=option(
        "--max-chi2-ndf", "cut events with χ²/ndf above X, χ² in units of --time-resolution",
        type=float, metavar="X", default_text="no cut"))
    time_resolution_ns: float = field(default=1.0, metadata=option(
        "--time-resolution", "σ_t of the χ² cut, ns", type=float, metavar="NS"))
    zenith_min_deg: float = field(default=0.0, metadata=option(
        "--zenith-range", "keep events with a fitted zenith in this range, degrees",
        type="zenith_range", metavar="MIN:MAX", fills=("zenith_max_deg",)))
    zenith_max_deg: float = 90.0
    front_slope_ns_per_m: float | None = field(default=None, metadata=option(
        "--front-slope", "fit a conical front with this delay per metre from the shower axis; "
        "the core is set by --core", type="non_negative_float", metavar="NS/M",
        default_text="plane"))
    core: str = field(default="centroid", metadata=option(
        "--core", "core of the conical front: the charge-weighted centroid of the fitted hits "
        "(unit weights without a charge column), or ldf: the NKG lateral-distribution "
        "likelihood fit of the charges as particle counts, detectors not hit counting 0 "
        "(needs --front-slope and a charge column)", choices=("centroid", "ldf")))
    front_iterations: int = 3
    fit_front_slope: bool = field(default=False, metadata=option(
        "--fit-front-slope", "fit the cone's slope per event as a 4th parameter, "
        "--front-slope its starting value; events with fewer than 5 hits get the status "
        "too_few_hits"))
    ldf_age: float = field(default=NKG_AGE, metadata=option(
        "--ldf-age", "shower age of the --core ldf fit, 0 < S <= 2", type=float, metavar="S"))
    ldf_moliere_radius_m: float = field(default=NKG_MOLIERE_RADIUS_M, metadata=option(
        "--ldf-moliere-radius", "Molière radius of the --core ldf fit, m", type=float,
        metavar="M"))
    ldf_detector_area_m2: float = 1.0
    ldf_iterations: int = 5
    ldf_min_radius_m: float = 5.0
    front_thickness_ns: float | None = field(default=None, metadata=option(
        "--front-thickness", "correct each time by the mean delay of the first of its k "
        "particles (k = the charge), TAU0 (1 + rho/R)^B / k ns, rho the distance from the axis "
        "(R default {front_thickness_radius_m:g} m, B default {front_thickness_index:g}; needs "
        "--front-slope and a charge column)", type="front_thickness", metavar="TAU0[:R[:B]]",
        fills=("front_thickness_radius_m", "front_thickness_index"),
        default_text="no correction"))
    front_thickness_radius_m: float = THICKNESS_RADIUS_M
    front_thickness_index: float = THICKNESS_INDEX
    noise_window_ns: float | None = field(default=None, metadata=option(
        "--noise-window", "per event, before any fit, keep the hits in the NS-wide window of "
        "offset-corrected times that holds the most hits; drop and count the others",
        type="positive_float", metavar="NS", default_text="keep all hits"))
    front_profile: object = field(default=None, metadata=option(
        "--front-profile", "correct the times by a front profile, the mean delay behind the "
        "plane vs the distance rho from the axis per zenith band: 'learn' it from the data "
        "with the offsets, or apply one saved by --front-profile-output (a CSV); the core is "
        "set by --core", metavar="learn|P.csv", default_text="none"))
    front_profile_mode: str = field(default="residuals", metadata=option(
        "--front-profile-mode", "what sets the one mode a learned profile shares with the "
        "offsets (a front ∝ rho² is an offsets pattern ∝ |r − c|²): the residuals of inclined "
        "showers, or tilt: the fitted directions must not follow the cores",
        choices=PROFILE_MODES))
    front_profile_weights: str = field(default="unit", metadata=option(
        "--front-profile-weights", "hit weights of the fits while a profile is learned: unit, "
        "or learned: the inverse variance of the delays, learned with the profile per rho "
        "and particle count", choices=PROFILE_WEIGHTS))
    decision_offsets_ns: object = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        from eascal.reco.profile import FrontProfile, read_profile_csv

        profile = self.front_profile
        if profile is not None and not isinstance(profile, FrontProfile) and profile != "learn":
            if not isinstance(profile, (str, Path)):
                raise InputError("front_profile must be None, 'learn', a FrontProfile or a path")
            object.__setattr__(self, "front_profile", read_profile_csv(profile))

        checks = [
            (self.reject_sigma is None or self.reject_sigma > 0, "reject_sigma must be > 0"),
            (self.reject_iterations >= 1, "reject_iterations must be >= 1"),
            (self.min_event_hits >= 3, "min_event_hits must be >= 3 (a plane has 3 parameters)"),
            (self.max_chi2_ndf is None or self.max_chi2_ndf > 0, "max_chi2_ndf must be > 0"),
            (self.time_resolution_ns > 0, "time_resolution_ns must be > 0"),
            (0 <= self.zenith_min_deg < self.zenith_max_deg <= 90,
             "the zenith range must satisfy 0 <= min < max <= 90 degrees"),
            (self.front_slope_ns_per_m is None
             or (np.isfinite(self.front_slope_ns_per_m) and self.front_slope_ns_per_m >= 0),
             "front_slope_ns_per_m must be None or a finite number >= 0"),
            (self.core in ("centroid", "given", "ldf"),
             "core must be 'centroid', 'given' or 'ldf'"),
            (isinstance(self.front_iterations, (int, np.integer))
             and self.front_iterations >= 1, "front_iterations must be an integer >= 1"),
            (isinstance(self.fit_front_slope, (bool, np.bool_)), "fit_front_slope must be a bool"),
            (not self.fit_front_slope or bool(self.front_slope_ns_per_m),
             "fit_front_slope needs front_slope_ns_per_m > 0 (its starting value)"),
            (self.core != "ldf" or bool(self.front_slope_ns_per_m)
             or self.front_profile is not None,
             "core='ldf' needs a conical front (front_slope_ns_per_m > 0) or a front profile"),
            (_finite(self.ldf_age) and 0 < self.ldf_age <= 2, "ldf_age must be in (0, 2]"),
            (_finite(self.ldf_moliere_radius_m) and self.ldf_moliere_radius_m > 0,
             "ldf_moliere_radius_m must be > 0"),
            (_finite(self.ldf_detector_area_m2) and self.ldf_detector_area_m2 > 0,
             "ldf_detector_area_m2 must be > 0"),
            (_finite(self.ldf_min_radius_m) and self.ldf_min_radius_m >= 0.1,
             "ldf_min_radius_m must be >= 0.1"),
            (isinstance(self.ldf_iterations, (int, np.integer))
             and not isinstance(self.ldf_iterations, bool) and self.ldf_iterations >= 1,
             "ldf_iterations must be an integer >= 1"),
            (self.front_thickness_ns is None
             or (_finite(self.front_thickness_ns) and self.front_thickness_ns > 0),
             "front_thickness_ns must be None or > 0"),
            (_finite(self.front_thickness_radius_m) and self.front_thickness_radius_m > 0,
             "front_thickness_radius_m must be > 0"),
            (_finite(self.front_thickness_index) and self.front_thickness_index >= 0,
             "front_thickness_index must be >= 0"),
            (self.front_thickness_ns is None or bool(self.front_slope_ns_per_m),
             "front_thickness_ns needs a conical front (front_slope_ns_per_m > 0)"),
            (self.front_thickness_ns is None or not self.fit_front_slope,
             "front_thickness_ns is not combined with fit_front_slope"),
            (self.noise_window_ns is None
             or (_finite(self.noise_window_ns) and self.noise_window_ns > 0),
             "noise_window_ns must be None or a finite number > 0"),
            (self.front_profile_mode in PROFILE_MODES,
             f"front_profile_mode must be one of {', '.join(PROFILE_MODES)}"),
            (self.front_profile_weights in PROFILE_WEIGHTS,
             f"front_profile_weights must be one of {', '.join(PROFILE_WEIGHTS)}"),
            (self.front_profile_weights == "unit" or self.front_profile == "learn"
             or getattr(self.front_profile, "learning", False),
             "front_profile_weights='learned' needs front_profile='learn'"),
            (self.front_profile is None or not (self.front_slope_ns_per_m or self.fit_front_slope
                                                or self.front_thickness_ns),
             "front_profile is not combined with a cone (front_slope_ns_per_m, "
             "fit_front_slope) or front_thickness_ns"),
            (self.decision_offsets_ns is None or _finite_vector(self.decision_offsets_ns),
             "decision_offsets_ns must be None or a vector of finite numbers"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)

    def kernel_array(self):
        """The selection as the kernels take it: an
        :class:`eascal.kernels.records.Selection` (options in the kernels'
        units, the NKG shape of the LDF core tabulated).

        >>> sel = EventSelection(reject_sigma=3.0, zenith_max_deg=60.0).kernel_array()
        >>> sel.reject_k, round(sel.cos_min, 12), sel.front_slope, sel.ldf_table.size
        (3.0, 0.5, -1.0, 1793)
        """
        from eascal.kernels.ldf import LDF_TABLE_SIZE, ldf_table
        from eascal.kernels.records import Selection
        from eascal.reco.profile import FrontProfile, no_profile_fields

        if self.front_profile == "learn":
            raise InputError("front_profile='learn' is learned by a calibration "
                             "(eascal.calib.profile); fits need a FrontProfile")
        profile = (self.front_profile.kernel_fields()
                   if isinstance(self.front_profile, FrontProfile) else no_profile_fields())

        inv_rm = 1.0 / self.ldf_moliere_radius_m
        table = np.empty(LDF_TABLE_SIZE)
        ldf_table(float(self.ldf_age), inv_rm, float(self.ldf_min_radius_m), table)
        return Selection(
            reject_k=-1.0 if self.reject_sigma is None else float(self.reject_sigma),
            reject_iterations=int(self.reject_iterations),
            min_hits=int(self.min_event_hits),
            max_chi2_ndf=np.inf if self.max_chi2_ndf is None else float(self.max_chi2_ndf),
            sigma_t=float(self.time_resolution_ns),
            # Zenith range as a range of n = cosθ, with a margin beyond [0, 1]
            # so that the default [0°, 90°] cuts nothing.
            cos_min=-1.0 if self.zenith_max_deg >= 90 else float(np.cos(np.radians(
                self.zenith_max_deg))),
            cos_max=2.0 if self.zenith_min_deg <= 0 else float(np.cos(np.radians(
                self.zenith_min_deg))),
            # α = 0 is the plane: the kernels then skip the corrections entirely.
            front_slope=-1.0 if not self.front_slope_ns_per_m else float(
                self.front_slope_ns_per_m),
            front_iterations=int(self.front_iterations),
            fit_slope=bool(self.fit_front_slope),
            core_ldf=self.core == "ldf",
            ldf_inv_moliere_radius=inv_rm,
            ldf_density=float(self.ldf_detector_area_m2 * nkg_normalisation(self.ldf_age)
                              / self.ldf_moliere_radius_m ** 2),
            ldf_iterations=int(self.ldf_iterations),
            ldf_r_min=float(self.ldf_min_radius_m),
            ldf_table=table,
            thickness_tau0=-1.0 if not self.front_thickness_ns else float(self.front_thickness_ns),
            thickness_radius=float(self.front_thickness_radius_m),
            thickness_index=float(self.front_thickness_index),
            noise_window=-1.0 if self.noise_window_ns is None else float(self.noise_window_ns),
            **profile,
            decision_offsets=(np.empty(0) if self.decision_offsets_ns is None else
                              np.ascontiguousarray(self.decision_offsets_ns, dtype=float)))

    def to_dict(self) -> dict:
        """The fields as plain values (a profile as 'learn', 'applied' or None).

        >>> EventSelection(front_profile="learn").to_dict()["front_profile"]
        'learn'
        """
        from dataclasses import asdict

        profile = self.front_profile
        # The decision offsets are the calibration's state, not a setting.
        plain = asdict(replace(self, front_profile=None, decision_offsets_ns=None))
        del plain["decision_offsets_ns"]
        plain["front_profile"] = profile if profile is None or isinstance(profile, str) \
            else "applied"
        return plain
