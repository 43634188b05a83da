"""What the kernels of the realistic showers take (:class:`eascal.sim.simulation.ShowerRealism`):
the detectors in a quadtree, so that a shower visits only the cells its
lateral density reaches (:func:`detector_quadtree`), and the showers'
parameters as one record (:func:`shower_model`). :func:`eascal.sim.simulate`
builds both before it draws realistic showers."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from eascal.geometry import ArrayGeometry
from eascal.kernels.records import (
    FRONT_CONE,
    FRONT_PARABOLA,
    FRONT_PLANE,
    Quadtree,
    ShowerModel,
)

if TYPE_CHECKING:  # the configuration imports this module
    from eascal.sim.simulation import SimulationConfig

__all__ = ["DetectorQuadtree", "detector_quadtree", "morton_code", "shower_model"]


@dataclass(frozen=True, eq=False)
class DetectorQuadtree:
    """Detectors sorted by the Morton code of their leaf cell, for the
    kernels of the realism (layout: kernels/simulate.py, "quadtree")."""

    px: np.ndarray
    py: np.ndarray
    pz: np.ndarray
    peff: np.ndarray
    tree_det: np.ndarray
    leaf_start: np.ndarray
    tree_f: np.ndarray
    levels: int

    def kernel_args(self) -> Quadtree:
        """The quadtree as the kernels take it."""
        x0, y0, side, zspan = (float(v) for v in self.tree_f)
        return Quadtree(self.px, self.py, self.pz, self.peff, self.tree_det, self.leaf_start,
                        x0, y0, side, zspan, self.levels)


def morton_code(cx: np.ndarray, cy: np.ndarray, levels: int) -> np.ndarray:
    """Interleaved bits of the cell indices (cx, cy), x in the even bits.

    >>> morton_code(np.array([0, 1, 0, 1]), np.array([0, 0, 1, 1]), 1).tolist()
    [0, 1, 2, 3]
    """
    code = np.zeros(cx.shape, dtype=np.int64)
    for bit in range(levels):
        code |= ((cx >> bit) & 1) << (2 * bit)
        code |= ((cy >> bit) & 1) << (2 * bit + 1)
    return code


def detector_quadtree(geometry: ArrayGeometry, efficiency: np.ndarray,
                      z_core: float) -> DetectorQuadtree:
    """The detectors of ``geometry`` (with their ``efficiency``) in the
    quadtree of the realism's kernels; ``z_core`` the height of the cores.

    >>> tree = detector_quadtree(ArrayGeometry.square_grid(4, side=30.0), np.ones(16), 0.0)
    >>> tree.levels, int(tree.leaf_start[-1]), sorted(tree.tree_det.tolist()) == list(range(16))
    (2, 16, True)
    """
    x, y, z = geometry.x, geometry.y, geometry.z
    n_det = x.size
    x0, y0 = float(x.min()), float(y.min())
    span_x, span_y = float(x.max()) - x0, float(y.max()) - y0
    span = max(span_x, span_y)
    # Leaves of ~4 detectors (side twice the mean spacing), but no more than
    # ~16 leaves per detector on the 2^L × 2^L grid (elongated arrays).
    spacing = (math.sqrt(span_x * span_y / n_det) if span_x * span_y > 0
               else span / n_det)
    h = 2.0 * spacing if spacing > 0 else 1.0
    max_levels = max(1, int(math.log(16 * n_det, 4)))
    h = max(h, span / (2 ** max_levels - 1))
    n_side = int(span // h) + 1
    levels = max(1, int(math.ceil(math.log2(n_side))))
    cx = np.minimum(((x - x0) / h).astype(np.int64), 2 ** levels - 1)
    cy = np.minimum(((y - y0) / h).astype(np.int64), 2 ** levels - 1)
    code = morton_code(cx, cy, levels)
    order = np.argsort(code, kind="stable")
    leaf_start = np.zeros(4 ** levels + 1, dtype=np.int64)
    np.cumsum(np.bincount(code, minlength=4 ** levels), out=leaf_start[1:])
    zspan = float(np.max(np.abs(z - z_core)))
    return DetectorQuadtree(np.ascontiguousarray(x[order]), np.ascontiguousarray(y[order]),
                     np.ascontiguousarray(z[order]), np.ascontiguousarray(efficiency[order]),
                     order.astype(np.int64), leaf_start, np.array([x0, y0, h, zspan]),
                     int(levels))


def shower_model(geometry: ArrayGeometry, config: SimulationConfig) -> ShowerModel:
    """The showers of ``config.realism`` on ``geometry`` as the kernels take them.

    >>> from eascal.sim.simulation import ShowerRealism, SimulationConfig
    >>> model = shower_model(ArrayGeometry.square_grid(2, side=10.0),
    ...                      SimulationConfig(realism=ShowerRealism(core_margin_m=50.0)))
    >>> model.front == FRONT_CONE, model.core_x_lo, model.core_x_hi  # units at x = ±2.5 m
    (True, -52.5, 52.5)
    """
    r = config.realism
    cx, cy, cz = geometry.centroid()
    front, coef = {"plane": (FRONT_PLANE, 0.0),
                   "cone": (FRONT_CONE, r.front_slope_ns_per_m),
                   "parabola": (FRONT_PARABOLA, r.front_curvature_ns_per_m2)}[r.front]
    tail = 0.0 if r.size_max is None else (r.size_max / r.size_min) ** (1.0 - r.size_index)
    values = {
        "core_x_lo": geometry.x.min() - r.core_margin_m,
        "core_x_hi": geometry.x.max() + r.core_margin_m,
        "core_y_lo": geometry.y.min() - r.core_margin_m,
        "core_y_hi": geometry.y.max() + r.core_margin_m,
        "core_z": cz, "size_min": r.size_min, "size_index": r.size_index, "size_tail": tail,
        "density": r.detector_area_m2 * r.nkg_normalisation / r.moliere_radius_m ** 2,
        "age": r.age, "inv_moliere_radius": 1.0 / r.moliere_radius_m, "front_coef": coef,
        "tau0": r.thickness_ns, "inv_tau_radius": 1.0 / r.thickness_radius_m,
        "tau_index": r.thickness_index, "noise_rate": r.noise_rate_hz * 1e-9,
        "noise_window": r.noise_window_ns, "centre_x": cx, "centre_y": cy, "centre_z": cz,
        "jitter": config.jitter_ns, "trigger_hits": r.trigger_hits}
    # Floats throughout (a field's type is part of the kernels' signature).
    return ShowerModel(front=front, **{k: float(v) for k, v in values.items()})
