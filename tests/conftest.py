"""Shared fixtures: small seeded simulations of the paper's array."""

import numpy as np
import pytest

from eascal import ArrayGeometry


@pytest.fixture(scope="session")
def paper_geometry():
    """10 × 10 units on 40 × 40 m² (paper Sec. 3.1)."""
    return ArrayGeometry.square_grid(10, side=40.0)


@pytest.fixture(scope="session")
def tilted_geometry():
    """The paper's grid on a slope (10 % East, 5 % North) with 1 m bumps."""
    g = ArrayGeometry.square_grid(10, side=40.0)
    bumps = np.random.default_rng(20070101).normal(0.0, 1.0, g.n_detectors)
    return ArrayGeometry(g.detector_id, g.x, g.y, 0.10 * g.x + 0.05 * g.y + bumps)


@pytest.fixture
def one_thread():
    """Run a block with numba limited to one thread, then restore."""
    import numba

    before = numba.get_num_threads()

    class _Threads:
        def __enter__(self):
            numba.set_num_threads(1)

        def __exit__(self, *exc):
            numba.set_num_threads(before)

    return _Threads()


@pytest.fixture(autouse=True, scope="session")
def _cache_home(tmp_path_factory):
    """The columnar cache of ``calibrate --out-of-core`` (on by default, in
    $XDG_CACHE_HOME/eascal) goes to a directory of the test session, not the
    user's home; CLI subprocesses inherit it."""
    import os

    before = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("xdg-cache"))
    yield
    if before is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = before


@pytest.fixture(scope="module")
def client():
    """A LocalCluster of two process workers, as ``eascal calibrate
    --workers 2`` starts it, for one test module (skipped without the [dask]
    extra); a module with its own ``client`` fixture keeps it."""
    pytest.importorskip("distributed")
    from eascal.sources.distributed import local_client

    client = local_client(2)
    yield client
    client.close()
    client.cluster.close()
