"""The LDF core on real CORSIKA showers (sapphire's shower 1_2, issue 11's case).

The core enters the learned front profile's direction–core condition
(docs/method.md §10), where a core pulled towards the array's centre
biases the offsets' mode. Inside the array the LDF core is unbiased; the
pull comes from the showers that fall outside it (studies/ldf_core_bias.py).
The tolerance is 3.5 standard errors of the median.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("corsikaio")
_SPEC = importlib.util.find_spec("sapphire")
if _SPEC is None:
    pytest.skip("hisparc-sapphire (its CORSIKA test files) is not installed",
                allow_module_level=True)
SHOWER = Path(_SPEC.origin).parent / "tests" / "corsika" / "test_data" / "1_2" / "DAT000000"

from eascal.reco.reconstruction import reconstruct
from eascal.reco.selection import EventSelection
from eascal.sim.corsika import read_corsika
from eascal.sim.corsika_showers import simulate_corsika
from eascal.sim.scenarios import corsika_scenario

K_SIGMA = 3.5
SELECTION = EventSelection(front_slope_ns_per_m=0.05, core="ldf")


@pytest.fixture(scope="module")
def fitted():
    geometry, config, corsika = corsika_scenario([SHOWER], n_events=1500, seed=11)
    sim = simulate_corsika(geometry, config, corsika, library=read_corsika([SHOWER]))
    fits = reconstruct(sim.hits, geometry, np.asarray(sim.true_offsets_ns), selection=SELECTION)
    return geometry, sim, fits


def test_ldf_core_is_unbiased_for_cores_inside_the_array(fitted):
    geometry, sim, fits = fitted
    ok = np.asarray(fits.status) == 0
    cx, cy = np.asarray(sim.core_x), np.asarray(sim.core_y)
    x0, y0 = geometry.x.mean(), geometry.y.mean()
    half, spacing = 0.5 * np.ptp(geometry.x), 15.0
    inside = ok & (np.maximum(np.abs(cx - x0), np.abs(cy - y0)) <= half - spacing)
    r = np.hypot(cx - x0, cy - y0)[inside]
    radial = ((fits.core_x[inside] - cx[inside]) * (cx[inside] - x0)
              + (fits.core_y[inside] - cy[inside]) * (cy[inside] - y0)) / r
    # The median's standard error, from a robust width (the errors have long tails).
    mad = 1.4826 * np.median(np.abs(radial - np.median(radial)))
    se = 1.2533 * mad / np.sqrt(radial.size)
    assert inside.sum() > 300
    assert abs(np.median(radial)) < K_SIGMA * se, (np.median(radial), se)
    # ... while a pull of 10 % towards the centre, as the edge and outside
    # cores have, would be seen.
    assert 0.1 * np.median(r) > 2 * K_SIGMA * se, (np.median(r), se)

