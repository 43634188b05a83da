"""The scenarios of the paper, in one place for the demo, the tests and the
figures.

- Sec. 3.1: 10 × 10 units on 40 × 40 m², 10⁶ showers, zenith pdf
  ∝ cos⁶θ sinθ, uniform azimuth, random offsets.
- Sec. 3.2: the same with a pre-modulated azimuth, g1 = 0.05, φ1 = 0.3 rad,
  g2 = 0.02, φ2 = 1.2 rad.

The paper adds no timing jitter; the demo adds 1 ns (a typical resolution),
whose residual term, ~1 ns/√10⁶, is far below the CP term.

- Real fronts (issue 11, docs/realism.md "Real CORSIKA fronts"):
  :func:`corsika_scenario`, 10 × 10 detectors of 1 m² on a 15 m grid, cos⁶θ
  sky, cores over the array plus the default margin, 1 ns jitter, 3 ns
  offsets, 10⁵ showers sampled from CORSIKA files.
"""

from __future__ import annotations

from eascal.geometry import ArrayGeometry
from eascal.sim.simulation import SimulationConfig

PAPER_EVENTS = 1_000_000
PAPER_GRID = (10, 40.0)  # units per side, side in metres
PAPER_PREMODULATION = ((1, 0.05, 0.3), (2, 0.02, 1.2))
DEMO_JITTER_NS = 1.0
DEMO_SEED = 1


def paper_geometry() -> ArrayGeometry:
    """10 × 10 units on 40 × 40 m² (Sec. 3.1).

    >>> geometry = paper_geometry()
    >>> geometry.n_detectors, float(geometry.x.min()), float(geometry.x.max())   # 4 m apart
    (100, -18.0, 18.0)
    """
    n, side = PAPER_GRID
    return ArrayGeometry.square_grid(n, side=side)


def paper_config(*, premodulated: bool = False, n_events: int = PAPER_EVENTS,
                 seed: int = DEMO_SEED, jitter_ns: float = DEMO_JITTER_NS,
                 hit_probability: float = 1.0) -> SimulationConfig:
    """The simulation of Sec. 3.1, or of Sec. 3.2 with ``premodulated``.

    >>> paper_config().harmonics, paper_config(premodulated=True).harmonics   # (n, g_n, φ_n)
    ((), ((1, 0.05, 0.3), (2, 0.02, 1.2)))
    >>> config = paper_config(n_events=2_000)
    >>> config.n_events, config.zenith_index, config.offset_spread_ns, config.jitter_ns
    (2000, 6.0, 3.0, 1.0)
    """
    return SimulationConfig(n_events=n_events, zenith_index=6.0, theta_max_deg=90.0,
                            harmonics=PAPER_PREMODULATION if premodulated else (),
                            offset_spread_ns=3.0, offset_distribution="gaussian",
                            jitter_ns=jitter_ns, hit_probability=hit_probability, seed=seed)


#: 10 × 10 detectors on a 15 m grid (135 m × 135 m between the outer ones).
CORSIKA_GRID = (10, 150.0)
CORSIKA_EVENTS = 100_000


def corsika_scenario(files, *, n_events: int = CORSIKA_EVENTS, seed: int = DEMO_SEED,
                     plane_front: bool = False):
    """(geometry, SimulationConfig, CorsikaShowers) of the real-front case:
    :data:`CORSIKA_GRID`, 1 m² detectors, the charged particles, cos⁶θ sky,
    cores over the array plus the default margin, 1 ns jitter, Gaussian
    offsets of RMS 3 ns; ``plane_front``: the control with every delay 0.

    >>> geometry, config, corsika = corsika_scenario(["DAT000000"], n_events=10)
    >>> geometry.n_detectors, float(geometry.x[1] - geometry.x[0]), config.zenith_index
    (100, 15.0, 6.0)
    >>> corsika.detector_area_m2, corsika.core_margin_m, corsika.particles
    (1.0, 100.0, 'charged')
    """
    from eascal.sim.corsika_showers import CorsikaShowers

    n, side = CORSIKA_GRID
    config = paper_config(n_events=n_events, seed=seed)
    return (ArrayGeometry.square_grid(n, side=side), config,
            CorsikaShowers(tuple(str(f) for f in files), plane_front=plane_front))
