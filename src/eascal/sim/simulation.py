"""The paper's fast geometrical simulation.

- :func:`simulate`: showers on an array (Sec. 3.1 and 3.2): zenith pdf
  ∝ cos^p θ sinθ on [0, θmax], azimuth uniform or pre-modulated by harmonics
  (Eq. 8), a plane front, per-detector offsets, Gaussian jitter and a hit
  probability per detector. Returns the hits and the truth.
- :func:`toy_characteristic_plane`: the Sec. 2.1 toy, no array: true
  directions whose cosines are shifted by a given CP.
- :func:`simulate_directions`: just the arrival directions.
- :func:`draw_showers`: the showers of :func:`simulate` with their hit
  counts, the hits filled on demand, whole or a chunk of events at a time
  (:mod:`eascal.sim.draws`: ``eascal simulate`` writes them as they come).

With ``SimulationConfig(realism=ShowerRealism(...))`` :func:`simulate` draws
showers closer to real ones instead (:class:`ShowerRealism`): a core spread
over a rectangle larger than the array, a shower size from a power law, hits
from the NKG lateral density, a conical or parabolic front of a thickness
that grows with the distance to the axis, noise hits, and a trigger: to see
how the calibration fares on showers that break the paper's assumptions
(the kernels' inputs of these showers: :mod:`eascal.sim.shower_model`).

With ``SimulationConfig(efficiency=model)`` (anything with
``efficiency(theta, phi)`` in [0, 1], e.g. a
:class:`eascal.physics.geomagnetic.GeomagneticEfficiency`, an
:class:`eascal.physics.geomagnetic.EastWestModulation`, or a tuple of them, whose
efficiencies multiply) only detected showers are kept: the model is tabulated
on a 1° (θ, φ) grid up to θmax (:func:`eascal.physics.geomagnetic.efficiency_table`)
and a drawn direction is accepted with the bilinearly interpolated ε(θ, φ),
else θ and φ are both drawn again. The harmonics, if any, multiply it.

Everything is seeded; results depend on the seed alone, not on the number of
threads (every event draws from its own counter-based streams).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from eascal import textformat
from eascal.errors import InputError
from eascal.frame import C_M_PER_NS, angles_from_cosines
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.kernels.records import ShowerTruth, SimulatedDetectors
from eascal.options import option
from eascal.reco.selection import (
    NKG_AGE,
    NKG_MOLIERE_RADIUS_M,
    THICKNESS_INDEX,
    THICKNESS_RADIUS_M,
)
from eascal.sim.directions import direction_law, harmonic_density
from eascal.sim.draws import (
    ShowerDraws,
    event_offsets_of,
    hit_columns,
    truth_event_columns,
)
from eascal.sim.shower_model import detector_quadtree, shower_model
from eascal.sim.trigger import triggered_attempts

#: 2026-01-01T00:00:00Z in ns since the Unix epoch: start of simulated runs.
DEFAULT_START_NS = 1_767_225_600_000_000_000


@dataclass(frozen=True)
class ShowerRealism:
    """Showers closer to real ones than the paper's plane front (all optional:
    ``SimulationConfig.realism = None`` keeps the plane front).

    Per shower: a direction as without realism; a core (x_c, y_c) uniform over
    the array's bounding box grown by ``core_margin_m`` on every side, at the
    mean detector height; a size N_e from dN/dN_e ∝ N_e^−γ on [N_min, N_max].
    Detector j, at distance r_j from the shower axis *in the shower plane*
    (r_j² = |d_j|² − (u·d_j)², d_j from the core to the detector), is crossed
    by k ~ Poisson(μ_j) particles, μ_j = ρ(r_j) A cosθ (the particles through
    its horizontal area A), with the NKG density (Kamata & Nishimura 1958;
    Greisen 1960)

        ρ(r) = N_e C(s)/r_M² (r/r_M)^(s−2) (1 + r/r_M)^(s−4.5),
        C(s) = Γ(4.5 − s) / (2π Γ(s) Γ(4.5 − 2s)),

    normalised so that ∫ρ 2πr dr = N_e. It is hit when k ≥ 1, probability
    1 − exp(−μ_j) (times its ``hit_probability``, read as a detector
    efficiency); its k is the zero-truncated Poisson count and its charge.
    The time of a shower hit is (docs/conventions.md §1 plus the front)

        t_j = t0 − (u·r_j)/c + D(r_j) + δ_j + Δ_j + σ_t·N(0, 1),

    D(r) = 0 (``'plane'``), α r (``'cone'``) or β r² (``'parabola'``), and δ_j
    the delay of the *first* of the k particles when each particle's delay
    behind the front is exponential with mean τ(r) = τ0 (1 + r/r_τ)^b: the
    minimum of k such delays is exponential with mean τ(r)/k, drawn as such.
    Noise: each detector has noise pulses at ``noise_rate_hz`` (Poisson) in
    a readout window of ``noise_window_ns`` centred on the trigger time, that
    of the ``trigger_hits``-th earliest shower hit (≥ 1st; as measured), when
    the multiplicity trigger fires (no shower hit: the plane front at the
    centroid); a detector keeps its first pulse, or its shower time if that
    is earlier (a single-hit TDC: the hits contract forbids two hits of a
    detector in an event). Trigger: a shower with fewer than ``trigger_hits``
    shower hits (noise not counted) is dropped and another drawn.

    Parameters
    ----------
    core_margin_m : float
        Margin (m) around the detectors' bounding box of the core rectangle.
    moliere_radius_m : float
        r_M. Default 120 m: r_M = E_s X_0 / E_c ≈ 9.6 g cm⁻² over the air
        density (Greisen's 79 m at sea level, 1.225e-3 g cm⁻³), with the US
        Standard Atmosphere 1976 density at 4300 m a.s.l. (the altitude of
        ARGO-YBJ, Tibet ASγ and LHAASO, ≈ 600 g cm⁻²), 0.794e-3 g cm⁻³:
        79 m × 1.225/0.794 = 122 m.
    age : float
        Shower age s, 0 < s ≤ 2 (ρ then falls with r everywhere). Default 1.2.
    size_min, size_max : float
        N_min and N_max of the size spectrum; ``size_max=None``: no upper
        limit. Default N_min = 1e4: with A = 1 m² a vertical shower of that
        size gives μ ≈ 0.8 at 20 m and 0.05 at 100 m from its axis, so it
        fires a good part of a 40 m array and lights ~100 m around its core.
    size_index : float
        γ > 1 of dN/dN_e ∝ N_e^−γ. Default 2.5, the differential size
        spectrum below the knee (Kulikov & Khristiansen, JETP 35 (1958) 635:
        ≈ 2.5 steepening to ≈ 3 above it); equivalently γ = 1 + (γ_E − 1)/α
        for an energy spectrum E^−2.7 and N_e ∝ E^α with α ≈ 1.1 … 1.2.
    detector_area_m2 : float
        A, m². Default 1.
    front : {'cone', 'parabola', 'plane'}
    front_slope_ns_per_m : float
        α of the cone, ns/m. Default 0.05 (measured fronts: 0.03 … 0.12 ns/m).
    front_curvature_ns_per_m2 : float
        β of the parabola, ns/m². Default 5e-4 (a choice: the parabola then
        lags by 5 ns at 100 m, as the default cone).
    thickness_ns : float
        τ0, ns (0: an infinitely thin front). Default 1 ns (a choice).
    thickness_radius_m, thickness_index : float
        r_τ (m, default 30) and b ≥ 0 (default 1). τ(r) = τ0 (1 + r/r_τ)^b has the form of Linsley's
        thickness (J. Phys. G 12 (1986) 51: σ0 = 1.6 ns, r_t = 30 m,
        b ≈ 1.5 … 1.65); the defaults are a choice, not a fit.
    noise_rate_hz : float
        Noise pulses per second per detector. Default 0 (no noise).
    noise_window_ns : float
        Width of the readout window, ns. Default 1000.
    trigger_hits : int
        Trigger: the least number of shower hits of a kept event. Default 5
        (a plane fit has 3 parameters: 2 degrees of freedom left). 0 keeps
        every shower, even those that hit nothing.

    References
    ----------
    K. Kamata, J. Nishimura, Prog. Theor. Phys. Suppl. 6 (1958) 93;
    K. Greisen, Ann. Rev. Nucl. Sci. 10 (1960) 63 (NKG density, Molière
    radius). J. Linsley, J. Phys. G 12 (1986) 51 (front thickness against r).

    Examples
    --------
    C(1) = Γ(3.5)/(2π Γ(2.5)) = 2.5/2π; the cone lags 5 ns at 100 m; τ(r_τ) = 2τ0:

    >>> r = ShowerRealism(age=1.0)
    >>> round(r.nkg_normalisation * 2 * np.pi, 12), [float(r.front_delay_ns(100.0)),
    ...                                              float(r.mean_particle_delay_ns(30.0))]
    (2.5, [5.0, 2.0])
    """

    core_margin_m: float = field(default=100.0, metadata=option(
        "--core-margin", "cores uniform over the array's bounding box grown by this, m",
        type="non_negative_float", metavar="M"))
    moliere_radius_m: float = field(default=NKG_MOLIERE_RADIUS_M, metadata=option(
        "--moliere-radius", "Molière radius of the NKG lateral density, m",
        type="positive_float", metavar="M"))
    age: float = field(default=NKG_AGE, metadata=option(
        "--age", "shower age s of the NKG lateral density", type="positive_float", metavar="S"))
    size_min: float = field(default=1e4, metadata=option(
        "--size-min", "smallest shower size of the N_e^-{size_index:g} spectrum", type=float,
        metavar="NE"))
    size_max: float | None = field(default=None, metadata=option(
        "--size-max", "largest shower size", type="positive_float", metavar="NE",
        default_text="no upper limit"))
    size_index: float = field(default=2.5, metadata=option(
        "--size-index", "index γ > 1 of the size spectrum dN/dN_e ∝ N_e^-γ", type=float,
        metavar="GAMMA"))
    detector_area_m2: float = 1.0
    front: str = field(default="cone", metadata=option(
        "--front", "front shape", choices=("plane", "cone", "parabola")))
    front_slope_ns_per_m: float = field(default=0.05, metadata=option(
        "--front-slope", "delay of the cone per metre from the axis, ns/m",
        type="non_negative_float", metavar="NS/M"))
    front_curvature_ns_per_m2: float = field(default=5e-4, metadata=option(
        "--front-curvature", "delay of the parabola per m² from the axis, ns/m²",
        type="non_negative_float", metavar="NS/M2"))
    thickness_ns: float = field(default=1.0, metadata=option(
        "--front-thickness", "front thickness TAU0 (1 + rho/R)^B ns at the distance rho from "
        "the axis (R default {thickness_radius_m:g} m, B default {thickness_index:g}); the "
        "first of k particles lags by it over k on average", type="front_thickness",
        metavar="TAU0[:R[:B]]", fills=("thickness_radius_m", "thickness_index")))
    thickness_radius_m: float = THICKNESS_RADIUS_M
    thickness_index: float = THICKNESS_INDEX
    noise_rate_hz: float = field(default=0.0, metadata=option(
        "--noise-rate", "random noise hits per detector and second", type="non_negative_float",
        metavar="HZ"))
    noise_window_ns: float = field(default=1000.0, metadata=option(
        "--readout-window", "noise over a window this wide centred on the trigger, ns",
        type="positive_float", metavar="NS"))
    trigger_hits: int = field(default=5, metadata=option(
        "--trigger-hits", "keep showers with at least N shower hits", type=int, metavar="N"))

    def __post_init__(self):
        def finite(v):
            return isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v)

        checks = [
            (finite(self.core_margin_m) and self.core_margin_m >= 0,
             "core_margin_m must be >= 0"),
            (finite(self.moliere_radius_m) and self.moliere_radius_m > 0,
             "moliere_radius_m must be > 0"),
            (finite(self.age) and 0 < self.age <= 2, "age must be in (0, 2]"),
            (finite(self.size_min) and self.size_min > 0, "size_min must be > 0"),
            (self.size_max is None or (finite(self.size_max) and self.size_max > self.size_min),
             "size_max must be None or > size_min"),
            (finite(self.size_index) and self.size_index > 1, "size_index must be > 1"),
            (finite(self.detector_area_m2) and self.detector_area_m2 > 0,
             "detector_area_m2 must be > 0"),
            (self.front in ("plane", "cone", "parabola"),
             "front must be 'plane', 'cone' or 'parabola'"),
            (finite(self.front_slope_ns_per_m) and self.front_slope_ns_per_m >= 0,
             "front_slope_ns_per_m must be >= 0"),
            (finite(self.front_curvature_ns_per_m2) and self.front_curvature_ns_per_m2 >= 0,
             "front_curvature_ns_per_m2 must be >= 0"),
            (finite(self.thickness_ns) and self.thickness_ns >= 0, "thickness_ns must be >= 0"),
            (finite(self.thickness_radius_m) and self.thickness_radius_m > 0,
             "thickness_radius_m must be > 0"),
            (finite(self.thickness_index) and self.thickness_index >= 0,
             "thickness_index must be >= 0"),
            (finite(self.noise_rate_hz) and self.noise_rate_hz >= 0, "noise_rate_hz must be >= 0"),
            (finite(self.noise_window_ns) and self.noise_window_ns > 0,
             "noise_window_ns must be > 0"),
            (isinstance(self.trigger_hits, (int, np.integer))
             and not isinstance(self.trigger_hits, bool) and self.trigger_hits >= 0,
             "trigger_hits must be an integer >= 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(f"shower realism: {message}")

    @property
    def nkg_normalisation(self) -> float:
        """C(s) = Γ(4.5 − s) / (2π Γ(s) Γ(4.5 − 2s))."""
        from scipy import special  # here: ~0.2 s of start-up that plane showers never need
        s = self.age
        return float(special.gamma(4.5 - s)
                     / (2 * np.pi * special.gamma(s) * special.gamma(4.5 - 2 * s)))

    def lateral_density(self, r, size) -> np.ndarray:
        """NKG particle density ρ(r) (1/m²) at axis distance r (m) of a
        shower of size N_e. (The simulation evaluates it at max(r, 0.1 m),
        where it is finite.)"""
        x = np.asarray(r, dtype=float) / self.moliere_radius_m
        return (np.asarray(size, dtype=float) * self.nkg_normalisation
                / self.moliere_radius_m ** 2 * x ** (self.age - 2) * (1 + x) ** (self.age - 4.5))

    def front_delay_ns(self, r) -> np.ndarray:
        """D(r): lag of the front behind the plane at axis distance r, ns."""
        r = np.asarray(r, dtype=float)
        if self.front == "cone":
            return self.front_slope_ns_per_m * r
        if self.front == "parabola":
            return self.front_curvature_ns_per_m2 * r ** 2
        return np.zeros_like(r)

    def mean_particle_delay_ns(self, r) -> np.ndarray:
        """τ(r) = τ0 (1 + r/r_τ)^b: mean delay of one particle behind the front."""
        r = np.asarray(r, dtype=float)
        return self.thickness_ns * (1 + r / self.thickness_radius_m) ** self.thickness_index

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class SimulationConfig:
    """What to simulate.

    Parameters
    ----------
    n_events : int
        Number of showers.
    zenith_index : float
        p of the zenith pdf ∝ cos^p θ sinθ (paper: 6).
    theta_max_deg : float
        Largest zenith angle, degrees.
    harmonics : tuple of (order, amplitude, phase_rad)
        Pre-modulation of the true azimuth, f(φ) = 1/2π[1 + Σ g_n cos(nφ + φ_n)]
        (Eq. 8). Empty: uniform.
    offset_spread_ns : float
        RMS of the drawn detector offsets (when none are given).
    offset_distribution : {'gaussian', 'uniform'}
    jitter_ns : float
        Gaussian time resolution σ_t of each hit.
    hit_probability : float
        Probability that a detector is hit in an event (1: all, as in the paper).
    event_rate_hz : float
        Mean rate of the Poisson process that gives the event timestamps.
    start_time_ns : int
        Timestamp (ns since the Unix epoch) where the run starts.
    t0_span_ns : float
        Reference times t0 are uniform in [0, t0_span_ns).
    seed : int
        (With ``realism``, ``event_rate_hz`` is the rate of triggered events.)
    realism : ShowerRealism or None
        None (default): the paper's plane front hitting each detector with
        ``hit_probability``. A :class:`ShowerRealism`: cores, sizes, NKG hits,
        curved thick front, noise and trigger; ``hit_probability`` is then a
        detector efficiency and ``n_events`` counts triggered showers.
    efficiency : efficiency model, tuple of them, or None
        Detection efficiency ε(θ, φ) of the arrival direction: anything with
        ``efficiency(theta, phi)`` in [0, 1] (:mod:`eascal.physics.geomagnetic`), or a
        tuple of such models (their product). Directions are drawn from
        p(θ) f(φ) ε(θ, φ): the incident laws above, then accepted with
        probability ε (bilinear lookup in a table on 91 × 361 nodes, 1°
        steps for θmax = 90°), both θ and φ drawn again otherwise. None
        (default): every shower is detected. ``n_events`` counts detected
        showers (and, with ``realism``, triggered ones; ``n_attempts`` counts
        only showers that passed the efficiency).

    Examples
    --------
    >>> SimulationConfig(n_events=10, harmonics=[(1, 0.05, 0)]).harmonics
    ((1, 0.05, 0.0),)
    >>> SimulationConfig(harmonics=[(1, 1.5, 0.0)])
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: the harmonics give a negative azimuth density somewhere
    """

    n_events: int = field(default=1_000_000, metadata=option(
        "--events", "number of showers", type="positive_int", metavar="N"))
    zenith_index: float = field(default=6.0, metadata=option(
        "--zenith-index", "zenith pdf ∝ cos^P θ sinθ", type=float, metavar="P"))
    theta_max_deg: float = field(default=90.0, metadata=option(
        "--theta-max", "largest zenith angle, degrees", type=float, metavar="DEG"))
    harmonics: tuple = field(default=(), metadata=option(
        "--harmonic", "pre-modulate the true azimuth by g cos(nφ + phi) (Eq. 8); repeatable",
        type="harmonic", metavar="n:g:phi", repeat=True, default_text="uniform azimuth"))
    offset_spread_ns: float = field(default=3.0, metadata=option(
        "--offset-spread", "RMS of the drawn detector offsets, ns", type="non_negative_float",
        metavar="NS"))
    offset_distribution: str = field(default="gaussian", metadata=option(
        "--offset-distribution", "distribution of the drawn detector offsets",
        choices=("gaussian", "uniform")))
    jitter_ns: float = field(default=0.0, metadata=option(
        "--jitter", "Gaussian time resolution per hit, ns", type="non_negative_float",
        metavar="NS"))
    hit_probability: float = field(default=1.0, metadata=option(
        "--hit-probability", "probability that a detector is hit in an event", type=float,
        metavar="P"))
    event_rate_hz: float = field(default=4000.0, metadata=option(
        "--rate", "mean event rate of the Poisson timestamps, Hz", type="positive_float",
        metavar="HZ"))
    start_time_ns: int = field(default=DEFAULT_START_NS, metadata=option(
        "--start", "start of the run: ns since the Unix epoch or ISO 8601 (UTC unless it "
        "says otherwise)", type="time_ns", metavar="T"))
    t0_span_ns: float = 100.0
    seed: int = field(default=1, metadata=option(
        "--seed", "seed of the random streams: the result depends on it alone", type=int))
    realism: ShowerRealism | None = None
    efficiency: object | None = None

    def __post_init__(self):
        object.__setattr__(self, "harmonics",
                           tuple((int(n), float(g), float(p)) for n, g, p in self.harmonics))
        if isinstance(self.efficiency, list):
            object.__setattr__(self, "efficiency", tuple(self.efficiency))
        models = (self.efficiency if isinstance(self.efficiency, tuple)
                  else () if self.efficiency is None else (self.efficiency,))
        if (isinstance(self.efficiency, tuple) and not models) or not all(
                callable(getattr(model, "efficiency", None)) for model in models):
            raise InputError("efficiency must be None, a model with efficiency(theta, phi) "
                             "or a non-empty tuple of them")
        checks = [
            (self.n_events >= 1, "n_events must be at least 1"),
            (self.zenith_index > -1, "zenith_index must be > -1"),
            (0 < self.theta_max_deg <= 90, "theta_max_deg must be in (0, 90]"),
            (self.offset_spread_ns >= 0, "offset_spread_ns must be >= 0"),
            (self.offset_distribution in ("gaussian", "uniform"),
             "offset_distribution must be 'gaussian' or 'uniform'"),
            (self.jitter_ns >= 0, "jitter_ns must be >= 0"),
            (0 < self.hit_probability <= 1, "hit_probability must be in (0, 1]"),
            (self.event_rate_hz > 0, "event_rate_hz must be > 0"),
            (self.t0_span_ns >= 0, "t0_span_ns must be >= 0"),
            (0 <= self.seed < 2**63, "seed must be in [0, 2**63)"),
            (self.realism is None or isinstance(self.realism, ShowerRealism),
             "realism must be None or a ShowerRealism"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)
        for n, g, p in self.harmonics:
            if n < 1 or g < 0:
                raise InputError(f"harmonic {n}:{g}: the order must be >= 1 and the amplitude >= 0")
            if not (math.isfinite(g) and math.isfinite(p)):
                raise InputError(f"harmonic {n}:{g}:{p}: the amplitude and the phase must be "
                                 "finite")
        grid = np.linspace(0.0, 2 * np.pi, 4096, endpoint=False)
        # harmonic_pdf raises on a negative density on its own grid; these
        # 4096 points catch dips between its nodes.
        try:
            negative = bool(self.harmonics) and harmonic_density(grid, self.harmonics).min() < 0
        except InputError:
            negative = True
        if negative:
            raise InputError("the harmonics give a negative azimuth density somewhere")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["harmonics"] = [list(h) for h in self.harmonics]
        if self.realism is None:
            del d["realism"]  # the dictionary of a plane-front run stays as it was
        if self.efficiency is None:
            del d["efficiency"]  # likewise without an efficiency
        elif isinstance(self.efficiency, tuple):
            d["efficiency"] = [_describe_model(m) for m in self.efficiency]
        else:
            d["efficiency"] = _describe_model(self.efficiency)
        return d


def _describe_model(model):
    """A JSON-able description of an efficiency model: its ``to_dict()`` if it
    has one (the models of eascal.physics.geomagnetic do), else its repr."""
    to_dict = getattr(model, "to_dict", None)
    if callable(to_dict):
        return to_dict()
    return repr(model)


@dataclass(frozen=True, eq=False)
class Simulation:
    """Simulated hits and their truth.

    Attributes
    ----------
    hits : Hits
    geometry : ArrayGeometry
    true_offsets_ns : ndarray
        Offsets Δ_j put into the times.
    l, m, n : ndarray
        True arrival direction of each event.
    t0_ns : ndarray
        True reference time of each event.
    config : SimulationConfig
    core_x, core_y : ndarray or None
        True core of each event, m (with realism; None otherwise). The core
        lies at the mean detector height.
    size : ndarray or None
        True shower size N_e of each event (with realism).
    hit_particles : ndarray of int64 or None
        Shower particles k through the detector of each hit (with realism);
        0 for a hit made by noise alone.
    hit_is_noise : ndarray of bool or None
        True where the hit's time is that of a noise pulse (with realism).
    n_attempts : int or None
        Showers drawn to get the ``n_events`` triggered ones (with realism).

    Examples
    --------
    >>> from eascal.geometry import ArrayGeometry
    >>> sim = simulate(ArrayGeometry.square_grid(3, side=20.0), SimulationConfig(n_events=2000))
    >>> sim.true_offsets_ns.shape, sim.trigger_efficiency, len(sim.truth_events()["l"])
    ((9,), None, 2000)
    """

    hits: Hits
    geometry: ArrayGeometry
    true_offsets_ns: np.ndarray
    l: np.ndarray
    m: np.ndarray
    n: np.ndarray
    t0_ns: np.ndarray
    config: SimulationConfig = field(default_factory=SimulationConfig)
    core_x: np.ndarray | None = None
    core_y: np.ndarray | None = None
    size: np.ndarray | None = None
    hit_particles: np.ndarray | None = None
    hit_is_noise: np.ndarray | None = None
    n_attempts: int | None = None

    @property
    def trigger_efficiency(self) -> float | None:
        """Triggered over drawn showers (with realism; None otherwise). Its
        binomial error is √(ε(1 − ε)/n_attempts)."""
        if self.n_attempts is None:
            return None
        return self.hits.n_events / self.n_attempts

    @property
    def theta(self):
        return angles_from_cosines(self.l, self.m)[0]

    @property
    def phi(self):
        return angles_from_cosines(self.l, self.m)[1]

    def front_delays(self) -> tuple[np.ndarray, np.ndarray]:
        """(δ, ρ) of every hit from the truth: its time less the true plane
        front t0 − u·r_j/c and its detector's true offset (ns: the front's
        delay plus the jitter), and the distance of its detector from the true
        axis through the true core (m; the core at the detectors' mean
        height, as both shower simulators put it). Needs the cores of a
        realistic or CORSIKA simulation.

        >>> real = ShowerRealism(front="cone", thickness_ns=0.0)
        >>> sim = simulate(ArrayGeometry.square_grid(4, side=45.0),
        ...                SimulationConfig(n_events=200, seed=1, realism=real))
        >>> delay, rho = sim.front_delays()
        >>> bool(np.allclose(delay, real.front_slope_ns_per_m * rho))   # the cone, no jitter
        True
        """
        if self.core_x is None:
            raise InputError("front delays need the true cores (a realistic or CORSIKA "
                             "simulation)")
        h, g = self.hits, self.geometry
        e = np.repeat(np.arange(h.n_events), np.diff(h.event_offsets))
        j = h.detector_index
        l, m, n = self.l[e], self.m[e], self.n[e]
        plane = self.t0_ns[e] - (l * g.x[j] + m * g.y[j] + n * g.z[j]) / C_M_PER_NS
        dx, dy, dz = g.x[j] - self.core_x[e], g.y[j] - self.core_y[e], g.z[j] - g.centroid()[2]
        along = l * dx + m * dy + n * dz
        rho = np.sqrt(np.maximum(dx * dx + dy * dy + dz * dz - along ** 2, 0.0))
        return h.time_ns - plane - self.true_offsets_ns[j], rho

    def truth_events(self) -> dict[str, np.ndarray]:
        """Columns of ``truth_events.parquet``."""
        truth = ShowerTruth(self.l, self.m, self.n, self.t0_ns, self.core_x, self.core_y,
                            self.size)
        return truth_event_columns(self.hits.event_id, self.hits.timestamp_ns, truth,
                                   self.size is not None)


def draw_offsets(n_detectors: int, spread_ns: float, distribution: str, seed: int) -> np.ndarray:
    """Detector offsets with RMS ``spread_ns``, Gaussian or uniform, seeded.

    Examples
    --------
    >>> o = draw_offsets(100_000, 3.0, "uniform", seed=1)     # on [−√3 s, √3 s]
    >>> round(float(o.std()), 2), bool(np.abs(o).max() <= 3.0 * np.sqrt(3.0))
    (3.0, True)
    """
    rng = np.random.default_rng([seed, 0x0FF5E7])
    if distribution == "gaussian":
        return rng.normal(0.0, spread_ns, n_detectors)
    half = spread_ns * np.sqrt(3.0)  # uniform on [−h, h] has RMS h/√3
    return rng.uniform(-half, half, n_detectors)


def simulate(geometry: ArrayGeometry, config: SimulationConfig = SimulationConfig(), *,
             offsets_ns=None, hit_probability=None) -> Simulation:
    """Simulate showers on an array with a plane front.

    Parameters
    ----------
    geometry : ArrayGeometry
    config : SimulationConfig
    offsets_ns : array_like, optional
        Offsets per detector; drawn from the config when omitted.
    hit_probability : array_like, optional
        Hit probability per detector; ``config.hit_probability`` for all when
        omitted. With ``config.realism``: the efficiency of each detector,
        which multiplies its probability of being crossed by a particle.

    Returns
    -------
    Simulation
        The hits of all events in memory (:func:`draw_showers` and
        :meth:`~eascal.sim.draws.ShowerDraws.chunks` make the same hits a
        chunk of events at a time).

    References
    ----------
    He et al. 2007, Sec. 3.1 (plane front, every unit hit) and Sec. 3.2
    (pre-modulated azimuth). For the realism see :class:`ShowerRealism`.

    Examples
    --------
    >>> sim = simulate(ArrayGeometry.square_grid(3, side=10.0), SimulationConfig(n_events=5))
    >>> sim.hits.n_events, sim.hits.n_hits  # every detector hit (hit_probability 1)
    (5, 45)
    """
    draws = draw_showers(geometry, config, offsets_ns=offsets_ns,
                         hit_probability=hit_probability)
    return simulation_of(draws, config)


def simulation_of(draws: ShowerDraws, config: SimulationConfig) -> Simulation:
    """The :class:`Simulation` of ``draws`` (made with ``config``): every hit in memory.

    >>> g = ArrayGeometry.square_grid(2, side=10.0)
    >>> simulation_of(draw_showers(g, SimulationConfig(n_events=3)), SimulationConfig()).hits
    Hits(3 events, 12 hits)
    """
    columns = hit_columns(draws.n_hits, draws.shower_hits)
    hits = draws.fill(0, draws.n_events, columns)
    t = draws.truth
    return Simulation(hits, draws.geometry, draws.true_offsets_ns, t.l, t.m, t.n, t.t0, config,
                      core_x=t.core_x, core_y=t.core_y, size=t.size,
                      hit_particles=columns.particles, hit_is_noise=columns.is_noise,
                      n_attempts=draws.n_attempts)


def draw_showers(geometry: ArrayGeometry, config: SimulationConfig = SimulationConfig(), *,
                 offsets_ns=None, hit_probability=None) -> ShowerDraws:
    """The showers of :func:`simulate` (same arguments) with their hit counts,
    their hits not yet filled: :meth:`~eascal.sim.draws.ShowerDraws.chunks`
    fills them a chunk of events at a time, with the bits of :func:`simulate`.

    >>> g = ArrayGeometry.square_grid(3, side=10.0)
    >>> config = SimulationConfig(n_events=50, hit_probability=0.5, jitter_ns=1.0, seed=4)
    >>> whole = simulate(g, config).hits
    >>> chunks = list(h.time_ns.copy() for h in draw_showers(g, config).chunks(40))
    >>> len(chunks) > 1, bool(np.array_equal(np.concatenate(chunks), whole.time_ns))
    (True, True)
    """
    from eascal.kernels import simulate as kern

    n_det = geometry.n_detectors
    if offsets_ns is None:
        offsets = draw_offsets(n_det, config.offset_spread_ns, config.offset_distribution,
                               config.seed)
    else:
        offsets = np.ascontiguousarray(offsets_ns, dtype=np.float64)
        if offsets.shape != (n_det,) or not np.all(np.isfinite(offsets)):
            raise InputError(f"offsets must be {textformat.count(n_det)} finite numbers, one per "
                             "detector")
    if hit_probability is None:
        prob = np.full(n_det, config.hit_probability)
    else:
        prob = np.ascontiguousarray(hit_probability, dtype=np.float64)
        if prob.shape != (n_det,) or not np.all((prob >= 0) & (prob <= 1)):
            raise InputError(f"hit_probability must be {textformat.count(n_det)} numbers in "
                             "[0, 1]")
    if config.realism is not None:
        return _draw_realistic(geometry, config, offsets, prob)
    all_hit = bool(np.all(prob >= 1.0))

    ne = int(config.n_events)
    counts = np.empty(ne, dtype=np.int64)
    if all_hit:
        counts[:] = n_det
    else:
        kern.count_hits(config.seed, ne, prob, counts)
    event_offsets = event_offsets_of(counts)
    detectors = SimulatedDetectors(geometry.x, geometry.y, geometry.z, offsets, prob)
    law, jitter = direction_law(config), float(config.jitter_ns)

    def fill_events(e0, e1, columns, truth):
        kern.fill_hits(config.seed, e0, event_offsets[e0:e1 + 1] - event_offsets[e0], law,
                       detectors, all_hit, jitter, columns.detector_index, columns.time_ns,
                       truth.l, truth.m, truth.n, truth.t0)

    truth = ShowerTruth(*(np.empty(ne) for _ in range(4)), None, None, None)
    return ShowerDraws(geometry, offsets, event_offsets, np.arange(ne, dtype=np.int64),
                       event_timestamps(config, ne), truth, False, fill_events)


def event_timestamps(config: SimulationConfig, ne: int) -> np.ndarray:
    """The int64 timestamps (ns) of ``ne`` events: exponential gaps at
    ``config.event_rate_hz`` from ``config.start_time_ns``, rounded to the ns,
    from a stream of their own (seed, 0x7135) so that they do not depend on
    the showers.

    >>> t = event_timestamps(SimulationConfig(n_events=3, event_rate_hz=1e3, seed=1), 3)
    >>> t.dtype.name, bool(np.all(np.diff(t) > 0)), bool(t[0] > SimulationConfig().start_time_ns)
    ('int64', True, True)
    """
    rng = np.random.default_rng([config.seed, 0x7135])
    gaps = rng.exponential(1e9 / config.event_rate_hz, ne)
    return config.start_time_ns + np.cumsum(np.round(gaps).astype(np.int64))


#: Showers drawn without a single trigger after which :func:`simulate` gives up.
_MAX_ATTEMPTS_WITHOUT_TRIGGER = 10_000_000


def _draw_realistic(geometry: ArrayGeometry, config: SimulationConfig,
                    offsets: np.ndarray, efficiency: np.ndarray) -> ShowerDraws:
    """:func:`draw_showers` with ``config.realism`` (see :class:`ShowerRealism`).

    Two passes make the arrays exact-size: the count pass (here) draws the
    showers in batches until ``n_events`` have triggered (the kept showers
    are the first ``n_events`` triggered attempts in attempt order, whatever
    the batches), the fill pass (the draws' ``fill_events``) replays the kept
    ones and writes their hits.
    """
    from eascal.kernels import simulate as kern

    realism = config.realism
    n_det = geometry.n_detectors
    if realism.trigger_hits > n_det:
        raise InputError(f"shower realism: trigger_hits = {realism.trigger_hits} exceeds the "
                         f"{textformat.count(n_det)} detectors: no shower can trigger")
    shower = shower_model(geometry, config)
    efficiency = np.ascontiguousarray(efficiency, dtype=np.float64)
    tree = detector_quadtree(geometry, efficiency, shower.core_z).kernel_args()
    law = direction_law(config)

    ne = int(config.n_events)

    def count(attempt0, batch):
        shower_counts = np.empty(batch, dtype=np.int64)
        total_counts = np.empty(batch, dtype=np.int64)
        kern.count_realistic_hits(config.seed, attempt0, law, shower, tree,
                                  int(realism.trigger_hits), shower_counts, total_counts)
        return shower_counts, total_counts

    attempts, counts, n_attempts = triggered_attempts(
        count, ne, realism.trigger_hits, _MAX_ATTEMPTS_WITHOUT_TRIGGER,
        "shower realism: no shower triggered in {tries} tries (trigger_hits = "
        f"{realism.trigger_hits}): raise size_min, lower trigger_hits or shrink core_margin_m")
    event_offsets = event_offsets_of(counts)
    detectors = SimulatedDetectors(geometry.x, geometry.y, geometry.z, offsets, efficiency)

    def fill_events(e0, e1, columns, truth):
        kern.fill_realistic_hits(config.seed, attempts[e0:e1],
                                 event_offsets[e0:e1 + 1] - event_offsets[e0], law, shower,
                                 tree, detectors, columns, truth)

    return ShowerDraws(geometry, offsets, event_offsets, np.arange(ne, dtype=np.int64),
                       event_timestamps(config, ne), ShowerTruth(*(np.empty(ne) for _ in range(7))),
                       True, fill_events, n_attempts)


def simulate_directions(n_events: int, *, zenith_index: float = 6.0,
                        theta_max_deg: float = 90.0, harmonics=(), seed: int = 1,
                        efficiency=None):
    """Arrival directions (l, m, n) drawn as in :func:`simulate` (with
    ``efficiency``: those of detected showers, see ``SimulationConfig``).

    >>> l, m, n = simulate_directions(1000, seed=3)
    >>> bool(np.allclose(l * l + m * m + n * n, 1.0)), bool(n.min() >= 0.0)
    (True, True)
    """
    from eascal.kernels import simulate as kern

    config = SimulationConfig(n_events=n_events, zenith_index=zenith_index,
                              theta_max_deg=theta_max_deg, harmonics=harmonics, seed=seed,
                              efficiency=efficiency)
    l, m, n, t0 = (np.empty(n_events) for _ in range(4))
    kern.sample_directions(seed, n_events, direction_law(config), l, m, n, t0)
    return l, m, n


@dataclass(frozen=True, eq=False)
class ToyCharacteristicPlane:
    """The Sec. 2.1 toy: true and CP-shifted directions.

    Examples
    --------
    >>> toy = toy_characteristic_plane(3, 0.1, 0.0, zenith_index=1e6)   # vertical: φ → φ0
    >>> np.round(np.cos(toy.phi_reconstructed), 2).tolist()
    [1.0, 1.0, 1.0]
    """

    theta0: float
    phi0: float
    theta: np.ndarray
    phi_true: np.ndarray
    l_reconstructed: np.ndarray
    m_reconstructed: np.ndarray

    @property
    def phi_reconstructed(self) -> np.ndarray:
        return angles_from_cosines(self.l_reconstructed, self.m_reconstructed)[1]


def toy_characteristic_plane(n_events: int, theta0: float, phi0: float, *,
                             zenith_index: float = 6.0, theta_max_deg: float = 90.0,
                             harmonics=(), seed: int = 1) -> ToyCharacteristicPlane:
    """Directions reconstructed with respect to a CP (θ0, φ0), without an array.

    The direction cosines are shifted by the CP, l' = l + sinθ0 cosφ0 and
    m' = m + sinθ0 sinφ0 (Eq. 4 in the frame of docs/conventions.md §1, where the
    paper, whose l, m give the propagation direction, subtracts).

    References
    ----------
    He et al. 2007, Sec. 2.1 and Fig. 1.

    Examples
    --------
    >>> toy, (l, m, _) = toy_characteristic_plane(1000, 0.2, np.pi / 2), simulate_directions(1000)
    >>> bool(np.allclose(toy.m_reconstructed - m, np.sin(0.2)))      # m' = m + sinθ0 sinφ0
    True
    """
    l, m, _ = simulate_directions(n_events, zenith_index=zenith_index,
                                  theta_max_deg=theta_max_deg, harmonics=harmonics, seed=seed)
    theta, phi = angles_from_cosines(l, m)
    s0 = np.sin(theta0)
    return ToyCharacteristicPlane(float(theta0), float(phi0), theta, phi,
                                  l + s0 * np.cos(phi0), m + s0 * np.sin(phi0))
