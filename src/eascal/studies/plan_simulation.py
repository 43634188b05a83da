"""The planner's quick simulation: the terms of the statistical floor
measured on a few 10⁴ simulated showers, where no closed form applies.

The closed form of :mod:`eascal.physics.floor` holds for plane fronts with
hit probabilities that do not depend on the shower. Realistic showers (an
NKG lateral density, so a hit probability that depends on the distance to
the core; a trigger; curved and thick fronts), noise pulses and a
geomagnetic pre-modulation break it. :func:`measure_floor_terms` then
simulates ``n_showers`` showers of the planned kind with zero offsets and
runs one pass of the calibration's own fit over them at those (true)
offsets (:func:`eascal.reco.passes.calibration_pass`, the calibration's
event selection). From that pass it takes what the floor's formulas need,
per detector the hits in fitted events, their time variance (jitter, front
thickness and curvature, noise together), the mean leverage and the hit
fraction, and the covariance of the CP (of the pre-modulation fixed point
with ``premodulation='auto'``) over the sample: the same estimators
``calibrate`` applies to its data (:func:`eascal.calib.premodulation.cp_covariance`,
:func:`eascal.physics.residual_term.measured_residual_inputs`). Every term
is the variance of a mean, so it scales as 1/N to the planned number of
showers (docs/conventions.md §4, docs/method.md §6).

What it does not predict: the bias a front model leaves (a plane fit of
curved or thick fronts, docs/realism.md), which no floor contains; and the
detectors that ``min_hits`` drops at the planned N (listed by the plan).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.physics.floor import MeasuredTerms, measured_residual_inputs
from eascal.reco.selection import EventSelection

__all__ = ["DEFAULT_QUICK_EVENTS", "measure_floor_terms"]

#: Showers of the quick simulation by default: the sample error of the
#: measured floor is then ~1/√(2·N_fit) of the CP term (a variance estimated
#: from 2·10⁴ events: 0.5 %), and a KM2A-size array takes tens of seconds.
DEFAULT_QUICK_EVENTS = 20_000


def measure_floor_terms(geometry: ArrayGeometry, config, *, n_showers: int = DEFAULT_QUICK_EVENTS,
                        selection: EventSelection = EventSelection(),
                        premodulation: str = "none",
                        premodulation_shape: str = "flat") -> tuple[MeasuredTerms, float]:
    """Simulate ``n_showers`` showers of ``config`` on ``geometry`` and
    measure the terms of the floor; (the terms, the seconds it took).

    Parameters
    ----------
    geometry : ArrayGeometry
    config : eascal.sim.simulation.SimulationConfig
        The showers (its ``n_events`` is replaced by ``n_showers``; its seed
        seeds the sample).
    n_showers : int
    selection : EventSelection
        The event selection of the calibration planned.
    premodulation : {'none', 'auto'}
    premodulation_shape : {'flat', 'sincos'}
        The zenith shape the pre-modulation step assumes (calibrate's
        ``--premodulation-shape``): its fixed point's covariance is the CP term.

    Returns
    -------
    (MeasuredTerms, float)

    Raises
    ------
    InputError
        When fewer than 3 detectors are hit in fitted events.

    Examples
    --------
    Plane fronts, every unit hit: the measured floor is the closed form's
    within its sample error (a few % at 2,000 showers):

    >>> from eascal.physics.floor import expected_floor
    >>> from eascal.sim.simulation import SimulationConfig
    >>> g = ArrayGeometry.square_grid(3, side=20.0)
    >>> terms, _ = measure_floor_terms(g, SimulationConfig(jitter_ns=1.0, seed=2), n_showers=2000)
    >>> quick = expected_floor(g, 10_000, measured=terms).total_ns
    >>> closed = expected_floor(g, 10_000).total_ns
    >>> terms.n_fitted, bool(abs(quick / closed - 1) < 0.1)
    (2000, True)
    """
    from eascal.calib.premodulation import cp_covariance
    from eascal.reco.passes import calibration_pass
    from eascal.sim.simulation import simulate

    if not (isinstance(n_showers, (int, np.integer)) and n_showers >= 1):
        raise InputError(f"the quick simulation needs a whole number >= 1 of showers, "
                         f"not {n_showers!r}")
    if premodulation not in ("none", "auto"):
        raise InputError(f"premodulation must be 'none' or 'auto', not {premodulation!r}")
    started = time.perf_counter()
    nd = geometry.n_detectors
    zero = np.zeros(nd)
    sim = simulate(geometry, dataclasses.replace(config, n_events=int(n_showers)),
                   offsets_ns=zero)
    used = sim.hits.detector_hit_counts(nd) > 0
    stats = calibration_pass(sim.hits, geometry, zero, used, selection=selection,
                             shape=premodulation_shape)
    # Detectors whose hits all fell in events the fit refused measure nothing.
    used &= stats.count > 0
    n_fitted = int(stats.moments.n_ok)
    if used.sum() < 3 or n_fitted < 2:
        raise InputError(f"the quick simulation of {n_showers:,} showers fitted {n_fitted} "
                         f"events on {int(used.sum())} detectors: too few to measure the floor "
                         "(more --quick-events?)")
    k = None
    response = None
    if premodulation == "auto":
        response = stats.moments.response()
        k = float(np.mean(response))
    cov = cp_covariance(stats.moments, response)
    idx = np.flatnonzero(used)
    s2, n, n2, lam, p = measured_residual_inputs(stats, idx)
    kind = "realistic showers" if config.realism is not None else "plane fronts"
    seconds = time.perf_counter() - started
    terms = MeasuredTerms(n_showers=int(n_showers), n_fitted=n_fitted, used=used,
                          time_variance=s2, hits=n, hits2=n2, leverage=lam, hit_fraction=p,
                          cp_covariance=cov, k=k,
                          source=f"a quick simulation of {int(n_showers):,} {kind}, "
                          f"seed {config.seed}")
    return terms, seconds
