"""Showers from CORSIKA ground particles on an array: real fronts.

:func:`simulate_corsika` is :func:`eascal.sim.simulation.simulate` with the
hits built from the ground particles of CORSIKA showers
(:func:`eascal.sim.corsika.read_corsika`) instead of a model front. Per
simulated event (:class:`CorsikaShowers` holds the options):

1. a shower drawn uniformly from the library, turned about its axis by an
   angle uniform in [0, 2π);
2. its axis tilted to a direction drawn from the configuration's law (zenith
   pdf ∝ cos^p θ sinθ on [0, θmax], azimuth uniform or pre-modulated by the
   harmonics, the efficiency, exactly as :func:`simulate`); the particles'
   positions and delays in the shower plane are kept (the tilt does not
   redo the shower's development through more air);
3. the core uniform over the detectors' bounding box grown by
   ``core_margin_m``, at the mean detector height;
4. detector j, at (s_u, s_v) in the shower plane, sees the particles in its
   footprint: the disc of area A cosθ (its area A seen along the axis)
   around it. With k ≥ 1 particles it is hit (times its efficiency,
   ``hit_probability``) at

       t_j = t0 − (l x_j + m y_j + n z_j)/c + δ_min + Δ_j + σ_t·N(0, 1),

   δ_min the delay of its earliest particle (eascal.sim.corsika: delays
   behind the plane front, 0 at the shower's earliest ground particle), its
   charge k. A detector without particles is not hit;
5. the trigger: a shower with fewer than ``trigger_hits`` hits is dropped and
   another drawn, so ``n_events`` counts triggered showers.

**Thinning.** A particle of weight w stands for w particles spread around it.
It is spread over the disc of area w·A cosθ around it and gives exactly one
particle to every detector whose centre lies in that disc (for w = 1 the
footprint itself). Averaged over the detector's position it gives as many
particles as its w copies would (the disc is w footprints large): the mean
charge is unbiased, but the w copies share one time and the hit probability
is not that of w independent particles. Unthinned files need no such choice.

:func:`draw_corsika_showers` draws the same showers and fills their hits on
demand, a chunk of events at a time (``eascal simulate --corsika``).

Everything is seeded as :func:`simulate`: a result depends on the seed alone,
not on the number of threads (every attempt draws from its own streams;
eascal.kernels.corsika lists them).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from eascal import textformat
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.kernels.records import ShowerTruth, SimulatedDetectors
from eascal.options import option
from eascal.sim.corsika import ShowerLibrary, read_corsika
from eascal.sim.directions import direction_law
from eascal.sim.draws import ShowerDraws, event_offsets_of
from eascal.sim.simulation import (
    ShowerRealism,
    Simulation,
    SimulationConfig,
    draw_offsets,
    event_timestamps,
    simulation_of,
)
from eascal.sim.trigger import triggered_attempts

__all__ = ["PARTICLE_CHOICES", "CorsikaShowers", "draw_corsika_showers", "particle_grid",
           "simulate_corsika"]

#: Which ground particles make hits.
PARTICLE_CHOICES = ("charged", "all")
#: Showers drawn without a single trigger after which :func:`simulate_corsika` gives up.
MAX_ATTEMPTS_WITHOUT_TRIGGER = 1_000_000


@dataclass(frozen=True)
class CorsikaShowers:
    """How CORSIKA showers are put on the array (see the module).

    Parameters
    ----------
    files : tuple of str
        CORSIKA particle files (``eascal simulate --corsika FILE …``).
    detector_area_m2 : float
        A, m². Default 1.
    particles : {'charged', 'all'}
        The particles that make a hit and count in its charge: e±, μ± and
        hadrons, or photons too.
    core_margin_m : float
        Margin (m) around the detectors' bounding box of the core rectangle
        (the command line's ``--core-margin``, default that of ShowerRealism).
    trigger_hits : int
        The least number of hits of a kept event (``--trigger-hits``).
    plane_front : bool
        A control: the same hits and charges with every delay δ_min set to 0
        (a plane front). Default False.
    noise_rate_hz, noise_window_ns : float
        Noise pulses per second per detector over a readout window (ns)
        centred on the trigger, as for the model showers (``--noise-rate``,
        ``--readout-window``; defaults those of ShowerRealism: no noise).

    Examples
    --------
    >>> CorsikaShowers(("DAT000000",)).core_margin_m
    100.0
    >>> CorsikaShowers(("DAT000000",), particles="muons")
    Traceback (most recent call last):
    eascal.errors.InputError: CORSIKA showers: particles must be 'charged' or 'all'
    """

    files: tuple = ()
    detector_area_m2: float = field(default=1.0, metadata=option(
        "--detector-area", "area of each detector, m² (its footprint in the shower plane: a "
        "disc of area A cosθ; with --realistic, the A of the NKG particle count)", type="positive_float", metavar="M2"))
    particles: str = field(default="charged", metadata=option(
        "--corsika-particles", "the ground particles that make hits and charges: charged "
        "(e±, μ±, hadrons) or all (photons too)", choices=PARTICLE_CHOICES))
    core_margin_m: float = ShowerRealism.core_margin_m
    trigger_hits: int = ShowerRealism.trigger_hits
    plane_front: bool = False
    noise_rate_hz: float = ShowerRealism.noise_rate_hz
    noise_window_ns: float = ShowerRealism.noise_window_ns

    def __post_init__(self):
        object.__setattr__(self, "files", tuple(str(f) for f in (
            [self.files] if isinstance(self.files, (str, Path)) else self.files)))

        def finite(v):
            return isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v)

        checks = [
            (finite(self.detector_area_m2) and self.detector_area_m2 > 0,
             "detector_area_m2 must be > 0"),
            (self.particles in PARTICLE_CHOICES, "particles must be 'charged' or 'all'"),
            (finite(self.core_margin_m) and self.core_margin_m >= 0,
             "core_margin_m must be >= 0"),
            (isinstance(self.trigger_hits, (int, np.integer))
             and not isinstance(self.trigger_hits, bool) and self.trigger_hits >= 0,
             "trigger_hits must be an integer >= 0"),
            (finite(self.noise_rate_hz) and self.noise_rate_hz >= 0,
             "noise_rate_hz must be >= 0"),
            (finite(self.noise_window_ns) and self.noise_window_ns > 0,
             "noise_window_ns must be > 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(f"CORSIKA showers: {message}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["files"] = list(self.files)
        return d


def particle_grid(library: ShowerLibrary, detector_area_m2: float, *, plane_front=False):
    """The kernels' ParticleGrid of ``library`` (eascal.kernels.corsika): cells
    of side 2 √(A/π), the diameter of a vertical detector's footprint.

    >>> lib = ShowerLibrary(np.array([0, 2]), np.array([0.0, 3.0]), np.zeros(2), np.zeros(2),
    ...                     np.zeros(2, np.int8), np.array([1.0, 4.0]), np.array([1e5]),
    ...                     np.array([14]), np.zeros(1), ("f#1",))
    >>> grid = particle_grid(lib, np.pi)       # footprint radius 1 m, cells of 2 m
    >>> grid.side, grid.keys.size              # w = 1: 2 × 2 cells; w = 4 (radius 2 m): 3 × 3
    (2.0, 13)
    """
    from eascal.kernels import corsika as kern

    radius0 = math.sqrt(detector_area_m2 / math.pi)
    side = 2.0 * radius0
    u = np.ascontiguousarray(library.u, dtype=np.float64)
    v = np.ascontiguousarray(library.v, dtype=np.float64)
    weight = np.ascontiguousarray(library.weight, dtype=np.float64)
    shower = library.shower_index().astype(np.int64)
    n = int(kern.count_grid_entries(u, v, weight, side, radius0))
    keys = np.empty(n, dtype=np.int64)
    entry = np.empty(n, dtype=np.int64)
    kern.fill_grid(u, v, weight, shower, side, radius0, keys, entry)
    order = np.argsort(keys, kind="stable")
    delay = (np.zeros(u.size) if plane_front
             else np.ascontiguousarray(library.delay_ns, dtype=np.float64))
    return kern.ParticleGrid(u, v, delay, weight, keys[order], entry[order], float(side),
                             float(detector_area_m2), int(library.n_showers))


def _checked(values, n_det: int, name: str, what: str, ok) -> np.ndarray:
    """``values`` as float64, or the InputError of :func:`simulate` for them."""
    arr = np.ascontiguousarray(values, dtype=np.float64)
    if arr.shape != (n_det,) or not ok(arr):
        raise InputError(f"{name} must be {textformat.count(n_det)} {what}, one per detector")
    return arr


def simulate_corsika(geometry: ArrayGeometry, config: SimulationConfig, corsika: CorsikaShowers,
                     *, offsets_ns=None, hit_probability=None,
                     library: ShowerLibrary | None = None) -> Simulation:
    """Simulate showers on an array from CORSIKA ground particles.

    Parameters
    ----------
    geometry : ArrayGeometry
    config : SimulationConfig
        The events, direction law, offsets, jitter, timestamps and seed (its
        ``realism`` must be None; ``hit_probability`` is each detector's
        efficiency).
    corsika : CorsikaShowers
    offsets_ns, hit_probability : array_like, optional
        As in :func:`eascal.sim.simulation.simulate`.
    library : ShowerLibrary, optional
        The showers already read (:func:`eascal.sim.corsika.read_corsika`);
        read from ``corsika.files`` when omitted.

    Returns
    -------
    Simulation
        Hits with charges (the particle counts), the true offsets, the truth
        of every event with its core (at the mean detector height) and, as
        its ``size``, Σ w of its shower's particles of the kept kinds;
        ``hit_particles`` the counts, ``n_attempts`` the showers drawn.

    Examples
    --------
    A toy library, one shower of 400 particles on a 20 m × 20 m square, 1 ns
    behind the front per 10 m from the axis:

    >>> g = np.linspace(-10.0, 10.0, 20)
    >>> u, v = (a.ravel() for a in np.meshgrid(g, g))
    >>> lib = ShowerLibrary(np.array([0, 400]), u, v, np.hypot(u, v) / 10, np.zeros(400, np.int8),
    ...                     np.ones(400), np.array([1e5]), np.array([14]), np.zeros(1), ("toy#1",))
    >>> sim = simulate_corsika(ArrayGeometry.square_grid(3, side=10.0),
    ...                        SimulationConfig(n_events=50, seed=2),
    ...                        CorsikaShowers(detector_area_m2=4.0, core_margin_m=0.0,
    ...                                       trigger_hits=3), library=lib)
    >>> sim.hits.n_events, bool(sim.hits.n_hits >= 150), sim.core_x.shape
    (50, True, (50,))
    """
    return simulation_of(draw_corsika_showers(geometry, config, corsika, offsets_ns=offsets_ns,
                                              hit_probability=hit_probability, library=library),
                         config)


def draw_corsika_showers(geometry: ArrayGeometry, config: SimulationConfig,
                         corsika: CorsikaShowers, *, offsets_ns=None, hit_probability=None,
                         library: ShowerLibrary | None = None) -> ShowerDraws:
    """The showers of :func:`simulate_corsika` (same arguments) with their hit
    counts, the hits filled on demand (:class:`~eascal.sim.draws.ShowerDraws`:
    a chunk of events at a time has the bits of :func:`simulate_corsika`).

    >>> g = np.linspace(-10.0, 10.0, 20)
    >>> u, v = (a.ravel() for a in np.meshgrid(g, g))
    >>> lib = ShowerLibrary(np.array([0, 400]), u, v, np.hypot(u, v) / 10, np.zeros(400, np.int8),
    ...                     np.ones(400), np.array([1e5]), np.array([14]), np.zeros(1), ("toy#1",))
    >>> args = (ArrayGeometry.square_grid(3, side=10.0), SimulationConfig(n_events=50, seed=2),
    ...         CorsikaShowers(detector_area_m2=4.0, core_margin_m=0.0, trigger_hits=3))
    >>> whole = simulate_corsika(*args, library=lib)
    >>> chunks = [h.charge.copy() for h in draw_corsika_showers(*args, library=lib).chunks(60)]
    >>> len(chunks) > 1, bool(np.array_equal(np.concatenate(chunks), whole.hits.charge))
    (True, True)
    """
    from eascal.kernels import corsika as kern

    if config.realism is not None:
        raise InputError("CORSIKA showers replace the model showers: give no realism")
    n_det = geometry.n_detectors
    if corsika.trigger_hits > n_det:
        raise InputError(f"CORSIKA showers: trigger_hits = {corsika.trigger_hits} exceeds the "
                         f"{textformat.count(n_det)} detectors: no shower can trigger")
    offsets = (draw_offsets(n_det, config.offset_spread_ns, config.offset_distribution,
                            config.seed) if offsets_ns is None
               else _checked(offsets_ns, n_det, "offsets", "finite numbers",
                             lambda a: np.all(np.isfinite(a))))
    efficiency = (np.full(n_det, float(config.hit_probability)) if hit_probability is None
                  else _checked(hit_probability, n_det, "hit_probability",
                                "numbers in [0, 1]", lambda a: np.all((a >= 0) & (a <= 1))))
    if library is None:
        library = read_corsika(corsika.files)
    lib = library.of_kinds(corsika.particles)
    if lib.n_particles == 0:
        raise InputError(f"the CORSIKA showers have no {corsika.particles} ground particle")
    grid = particle_grid(lib, corsika.detector_area_m2, plane_front=corsika.plane_front)
    cz = float(geometry.centroid()[2])
    margin = float(corsika.core_margin_m)
    sampling = kern.CorsikaSampling(
        float(geometry.x.min() - margin), float(geometry.x.max() + margin),
        float(geometry.y.min() - margin), float(geometry.y.max() + margin), cz,
        float(config.jitter_ns), float(corsika.noise_rate_hz) * 1e-9,
        float(corsika.noise_window_ns), max(int(corsika.trigger_hits), 1))
    detectors = SimulatedDetectors(geometry.x, geometry.y, geometry.z, offsets, efficiency)
    law = direction_law(config)
    attempts, counts, n_attempts = _triggered_attempts(kern, config, corsika, law, sampling, grid,
                                                       detectors)

    ne = int(config.n_events)
    event_offsets = event_offsets_of(counts)
    sizes = lib.sizes()
    shower = np.empty(ne, dtype=np.int64)

    def fill_events(e0, e1, columns, truth):
        kern.fill_corsika_hits(config.seed, attempts[e0:e1],
                               event_offsets[e0:e1 + 1] - event_offsets[e0], law, sampling, grid,
                               detectors, columns, truth, shower[e0:e1])
        truth.size[:] = sizes[shower[e0:e1]]  # Σ w of the event's shower

    return ShowerDraws(geometry, offsets, event_offsets, np.arange(ne, dtype=np.int64),
                       event_timestamps(config, ne), ShowerTruth(*(np.empty(ne) for _ in range(7))),
                       True, fill_events, n_attempts)


def _triggered_attempts(kern, config, corsika, law, sampling, grid, detectors):
    """(attempts, hit counts, attempts drawn): the first ``n_events`` attempts
    with at least ``trigger_hits`` hits (:func:`eascal.sim.trigger.triggered_attempts`)."""
    def count(attempt0, batch):
        shower_counts = np.empty(batch, dtype=np.int64)
        total_counts = np.empty(batch, dtype=np.int64)
        kern.count_corsika_hits(config.seed, attempt0, law, sampling, grid, detectors,
                                corsika.trigger_hits, shower_counts, total_counts)
        return shower_counts, total_counts

    return triggered_attempts(
        count, config.n_events, corsika.trigger_hits, MAX_ATTEMPTS_WITHOUT_TRIGGER,
        "CORSIKA showers: no shower triggered in {tries} tries (trigger_hits = "
        f"{corsika.trigger_hits}): lower trigger_hits, shrink the core margin or enlarge the "
        "detectors")
