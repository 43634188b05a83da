import numpy as np

from eascal.studies.demo import run_demo
from eascal.sim.scenarios import PAPER_PREMODULATION, paper_config, paper_geometry


def test_scenarios_are_the_papers():
    g = paper_geometry()
    assert g.n_detectors == 100 and np.ptp(g.x) == 36.0  # 10 units of 4 m on 40 m
    cfg = paper_config(premodulated=True)
    assert cfg.n_events == 1_000_000 and cfg.zenith_index == 6.0
    assert cfg.harmonics == PAPER_PREMODULATION == ((1, 0.05, 0.3), (2, 0.02, 1.2))


def test_demo_rows_show_the_method_working_and_failing():
    lines = []
    rows = run_demo(n_events=100_000, seed=3, out=lines.append)
    (_, uniform, *_), (_, none, *_), (_, auto, *_) = rows
    # At the floor: RMS/floor ~ √(χ²₂/2), above 3.7 with probability 1e-6.
    assert uniform.rms_ns < 3.7 * uniform.floor_ns
    assert auto.rms_ns < 3.7 * auto.floor_ns
    # Without the pre-modulation step the Sec. 3.2 offsets are biased by the
    # 0.41 ns plane of Eq. 9 (see test_calibration), far above the floor.
    assert none.rms_ns > 5 * auto.floor_ns
    # The CP found is the true one within its error (θ0 ~ mrad; floor-level).
    assert abs(uniform.found_cp[0] - uniform.true_cp[0]) < 5 * 3.3e-4 * np.sqrt(10)
    assert any("RMS(true−found)" in line for line in lines)
