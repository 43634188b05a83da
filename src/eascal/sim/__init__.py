"""Simulated shower data.

- :mod:`eascal.sim.simulation`: :func:`simulate`, the paper's fast
  geometrical simulation and its realistic variant.
- :mod:`eascal.sim.draws`: :class:`~eascal.sim.draws.ShowerDraws`, the
  showers of a simulation with their hit counts, the hits filled whole or a
  chunk of events at a time (``eascal simulate`` writes them as they come).
- :mod:`eascal.sim.directions`: the law of the simulated arrival directions
  (zenith law, Eq. 8 harmonics, efficiency) as the kernels take it.
- :mod:`eascal.sim.shower_model`: the detectors' quadtree and the shower
  parameters that the kernels of the realistic showers take.
- :mod:`eascal.sim.scenarios`: the paper's scenarios (Sec. 3.1, 3.2) and the
  real-front case of :func:`~eascal.sim.scenarios.corsika_scenario`.
- :mod:`eascal.sim.corsika`: the ground particles of CORSIKA showers, read
  from its particle files (``corsikaio``, optional).
- :mod:`eascal.sim.corsika_showers`: :func:`simulate_corsika`, hits from those
  particles (real fronts) on an array.
- :mod:`eascal.sim.trigger`: the multiplicity trigger both realistic
  simulators share (which attempts become events).
- :mod:`eascal.sim.offset_changes`: offsets that jump and drift in time,
  put into the hits at their events' timestamps.
- :mod:`eascal.sim.run_id`: the id of a simulation, stamped into its files.
"""

from eascal.sim.simulation import Simulation, SimulationConfig, simulate

__all__ = ["Simulation", "SimulationConfig", "simulate"]
