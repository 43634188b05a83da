"""The law of the simulated arrival directions, as the simulation kernels take it.

:class:`eascal.sim.simulation.SimulationConfig` draws zeniths from
pdf ∝ cos^p θ sinθ on [0, θmax], pre-modulates the azimuth by the harmonics
of Eq. 8 (:func:`harmonic_density`, 2π times
:func:`eascal.physics.harmonics.harmonic_pdf`) and keeps a shower with its
detection efficiency ε(θ, φ) (:mod:`eascal.physics.efficiency`), tabulated on
a 1° grid. :func:`direction_law` packs the three into the kernels'
:class:`eascal.kernels.records.DirectionLaw`.
"""

from __future__ import annotations

import math

import numpy as np

from eascal.frame import TWO_PI
from eascal.kernels.records import DirectionLaw
from eascal.physics.harmonics import harmonic_pdf


#: Nodes of the efficiency table in θ (over [0, θmax]) and φ (over [0, 2π]).
_EFFICIENCY_GRID = (91, 361)


def _efficiency_table(config) -> tuple:
    """(table, Δθ, Δφ): ``config.efficiency`` tabulated for the kernels on the
    uniform grids of :func:`eascal.physics.efficiency.efficiency_grid` up to
    θmax; an empty table when there is no efficiency."""
    if config.efficiency is None:
        return np.zeros((0, 0)), 0.0, 0.0
    from eascal.physics.efficiency import efficiency_grid, efficiency_table

    theta_grid, phi_grid = efficiency_grid(*_EFFICIENCY_GRID,
                                           theta_max=math.radians(config.theta_max_deg))
    table = efficiency_table(config.efficiency, theta_grid, phi_grid)
    return table, float(theta_grid[1] - theta_grid[0]), float(phi_grid[1] - phi_grid[0])


def harmonic_density(phi, harmonics) -> np.ndarray:
    """1 + Σ g_n cos(nφ + φ_n): 2π times the azimuth pdf of Eq. 8,
    :func:`eascal.physics.harmonics.harmonic_pdf`, for the (n, g_n, φ_n) of
    ``SimulationConfig.harmonics`` (none: 1; repeated orders add up).

    Raises InputError where harmonic_pdf does: the density negative.

    >>> float(harmonic_density(np.pi, ((1, 0.5, 0.0), (2, 0.1, np.pi))))
    0.4
    """
    if not harmonics:
        return np.ones_like(np.asarray(phi, dtype=float))
    orders, amplitudes, phases = _eq8_terms(harmonics)
    return TWO_PI * np.asarray(harmonic_pdf(phi, amplitudes, phases, orders))


def _eq8_terms(harmonics):
    """(orders, amplitudes, phases) of harmonic_pdf, which takes each order
    once: the terms of a repeated order are summed as g e^{iφ}."""
    terms = {}
    for n, g, p in harmonics:
        terms.setdefault(int(n), []).append((float(g), float(p)))
    for n, parts in terms.items():
        c = sum(g * complex(math.cos(p), math.sin(p)) for g, p in parts)
        terms[n] = parts[0] if len(parts) == 1 else (abs(c), math.atan2(c.imag, c.real))
    return list(terms), [g for g, _ in terms.values()], [p for _, p in terms.values()]


def _azimuth_harmonics(harmonics) -> tuple:
    """(orders, amplitudes, phases, bound): the harmonics of SimulationConfig
    for the kernels, in their order; bound = 1 + Σ g, that of the rejection."""
    order = np.array([h[0] for h in harmonics], dtype=np.float64)
    amp = np.array([h[1] for h in harmonics], dtype=np.float64)
    phase = np.array([h[2] for h in harmonics], dtype=np.float64)
    return order, amp, phase, 1.0 + float(amp.sum())


def direction_law(config) -> DirectionLaw:
    """The law of the arrival directions and reference times of ``config``
    (a SimulationConfig) as the simulation kernels take it: the zenith law,
    the harmonics and the tabulated efficiency.

    >>> from eascal.sim.simulation import SimulationConfig
    >>> law = direction_law(SimulationConfig(theta_max_deg=60.0, harmonics=((1, 0.05, 0.3),)))
    >>> round(law.cos_theta_max, 12), law.harmonic_bound, law.efficiency_table.shape
    (0.5, 1.05, (0, 0))
    """
    return DirectionLaw(float(config.zenith_index),
                        float(np.cos(np.radians(config.theta_max_deg))),
                        float(config.t0_span_ns), *_azimuth_harmonics(config.harmonics),
                        *_efficiency_table(config))
