"""A plain vectorised NumPy simulator of the paper's scenario, for comparison.

It draws the same physics as :func:`eascal.sim.simulation.simulate` for the case
the benchmark times (every detector hit, uniform azimuth), with NumPy's
default ``Generator`` instead of the counter-based streams of the kernels, so
its numbers are statistically, not bitwise, equal to the kernel's:

- zenith: pdf ∝ cos^p θ sinθ on [0, θmax] by the inverse cdf in cosθ,
  cosθ = (cos^q θmax + u (1 − cos^q θmax))^(1/q), q = p + 1;
- azimuth: uniform on [0, 2π);
- t0: uniform on [0, t0_span);
- times: t_j = t0 − (l x_j + m y_j + n z_j)/c + Δ_j + σ_t·N(0, 1).

The events are processed in chunks, so that the temporaries stay small (and
in cache) whatever the number of events; the hits are written into
caller-provided arrays laid out as the kernel lays them out (event by event,
detectors in index order).
"""

from __future__ import annotations

import numpy as np

from eascal.frame import C_M_PER_NS
from eascal.sim.simulation import draw_offsets

#: Events per chunk: 4096 × 100 detectors × 8 B = 3.3 MB per temporary.
CHUNK_EVENTS = 4096


def check_supported(config) -> None:
    """Raise ValueError for a configuration this baseline does not simulate.

    Parameters
    ----------
    config : eascal.sim.simulation.SimulationConfig
    """
    if config.harmonics:
        raise ValueError("the NumPy baseline draws a uniform azimuth only (no harmonics)")
    if config.hit_probability < 1.0:
        raise ValueError("the NumPy baseline hits every detector (hit_probability = 1)")


def fill_hits(config, geometry, offsets, detector_index, time_ns, l, m, n, t0, *,
              chunk_events: int = CHUNK_EVENTS) -> None:
    """Simulate ``config.n_events`` showers into preallocated arrays.

    Parameters
    ----------
    config : eascal.sim.simulation.SimulationConfig
        Uniform azimuth, every detector hit (see :func:`check_supported`).
    geometry : eascal.ArrayGeometry
    offsets : ndarray of float64, shape (n_detectors,)
        Detector offsets Δ_j, ns.
    detector_index : ndarray of int32, shape (n_events * n_detectors,)
    time_ns : ndarray of float64, shape (n_events * n_detectors,)
        Filled with the hits of event e at rows e·n_det … (e + 1)·n_det − 1.
    l, m, n, t0 : ndarray of float64, shape (n_events,)
        Filled with the true direction cosines and reference times.
    chunk_events : int, optional
        Events simulated per vectorised step.
    """
    check_supported(config)
    rng = np.random.default_rng(config.seed)
    n_det = geometry.n_detectors
    # Delay matrix: (l, m, n) @ delay gives −(l x_j + m y_j + n z_j)/c.
    delay = -np.vstack((geometry.x, geometry.y, geometry.z)) / C_M_PER_NS
    q = config.zenith_index + 1.0
    lo = np.cos(np.radians(config.theta_max_deg)) ** q
    detector_row = np.arange(n_det, dtype=np.int32)
    cosines = np.empty((chunk_events, 3))
    noise = np.empty((chunk_events, n_det))
    for start in range(0, config.n_events, chunk_events):
        stop = min(start + chunk_events, config.n_events)
        k = stop - start
        cos_t = (lo + rng.random(k) * (1.0 - lo)) ** (1.0 / q)
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
        phi = (2.0 * np.pi) * rng.random(k)
        dirs = cosines[:k]
        np.multiply(sin_t, np.cos(phi), out=dirs[:, 0])
        np.multiply(sin_t, np.sin(phi), out=dirs[:, 1])
        dirs[:, 2] = cos_t
        t0[start:stop] = config.t0_span_ns * rng.random(k)
        l[start:stop], m[start:stop], n[start:stop] = dirs.T

        times = time_ns[start * n_det:stop * n_det].reshape(k, n_det)
        np.matmul(dirs, delay, out=times)
        times += t0[start:stop, None]
        times += offsets
        if config.jitter_ns > 0.0:
            jitter = noise[:k]
            rng.standard_normal(out=jitter)
            jitter *= config.jitter_ns
            times += jitter
        detector_index[start * n_det:stop * n_det].reshape(k, n_det)[:] = detector_row


def simulate(geometry, config):
    """Allocate the hit arrays and fill them: the end-to-end NumPy simulator.

    Parameters
    ----------
    geometry : eascal.ArrayGeometry
    config : eascal.sim.simulation.SimulationConfig

    Returns
    -------
    detector_index : ndarray of int32
    time_ns : ndarray of float64
    """
    n_hits = config.n_events * geometry.n_detectors
    detector_index = np.empty(n_hits, dtype=np.int32)
    time_ns = np.empty(n_hits)
    l, m, n, t0 = (np.empty(config.n_events) for _ in range(4))
    offsets = draw_offsets(geometry.n_detectors, config.offset_spread_ns,
                           config.offset_distribution, config.seed)
    fill_hits(config, geometry, offsets, detector_index, time_ns, l, m, n, t0)
    return detector_index, time_ns
