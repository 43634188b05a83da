"""The simulation's modules: each under the house limit of 800 lines, the
public names where they were (issue 14 leftover: sim/simulation.py had 840
lines; the realistic showers' kernel inputs moved to sim/shower_model.py)."""

from pathlib import Path

import eascal.sim

HOUSE_LIMIT_LINES = 800


def test_every_sim_module_within_800_lines_regression_simulation_840_lines():
    folder = Path(eascal.sim.__file__).parent
    sizes = {p.name: len(p.read_text(encoding="utf-8").splitlines())
             for p in folder.glob("*.py")}
    assert {name: n for name, n in sizes.items() if n > HOUSE_LIMIT_LINES} == {}


def test_public_names_still_importable_from_sim_simulation():
    from eascal.sim import simulation

    for name in ("ShowerRealism", "SimulationConfig", "Simulation", "simulate", "draw_offsets",
                 "event_timestamps", "simulate_directions", "toy_characteristic_plane",
                 "ToyCharacteristicPlane", "DEFAULT_START_NS"):
        assert hasattr(simulation, name), name


def test_quadtree_holds_every_detector_once():
    import numpy as np

    from eascal import ArrayGeometry
    from eascal.sim.shower_model import detector_quadtree

    geometry = ArrayGeometry.square_grid(7, side=60.0)
    tree = detector_quadtree(geometry, np.linspace(0.5, 1.0, 49), 0.0)
    assert sorted(tree.tree_det.tolist()) == list(range(49))
    # Each leaf's detectors lie in its cell: the Morton order groups them.
    assert tree.leaf_start[-1] == 49 and np.all(np.diff(tree.leaf_start) >= 0)
    assert np.array_equal(tree.peff, np.linspace(0.5, 1.0, 49)[tree.tree_det])
