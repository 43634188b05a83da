"""Detector positions of an array.

:class:`ArrayGeometry` holds the detector ids and their x, y, z (metres, local
frame of :mod:`eascal.frame`). Hits refer to detectors by *index* into it;
files refer to them by *id*. Read and write it with
:func:`eascal.io.read_geometry` and :func:`eascal.io.write_geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eascal.errors import InputError


@dataclass(frozen=True, eq=False)
class ArrayGeometry:
    """Detector ids and positions.

    Parameters
    ----------
    detector_id : array_like of int
        Unique detector ids.
    x, y : array_like of float
        East and North positions, metres.
    z : array_like of float, optional
        Height, metres (0 when omitted).

    Three detectors with ids 7, 8, 9:

    >>> geometry = ArrayGeometry([7, 8, 9], [0.0, 10.0, 20.0], [0.0, 0.0, 30.0])
    >>> geometry
    ArrayGeometry(3 detectors, x ∈ [0.0, 20.0] m, y ∈ [0.0, 30.0] m)
    >>> geometry.n_detectors, geometry.is_flat
    (3, True)
    """

    detector_id: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray

    def __init__(self, detector_id, x, y, z=None):
        ids = np.asarray(detector_id)
        if ids.ndim != 1 or ids.size == 0:
            raise InputError("a geometry needs at least one detector")
        if not np.issubdtype(ids.dtype, np.integer):
            raise InputError(f"detector ids must be integers, not {ids.dtype}")
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = np.zeros_like(x) if z is None else np.asarray(z, dtype=np.float64)
        if not (x.shape == y.shape == z.shape == ids.shape):
            raise InputError("detector_id, x, y and z must have the same length")
        for name, v in (("x", x), ("y", y), ("z", z)):
            bad = np.flatnonzero(~np.isfinite(v))
            if bad.size:
                raise InputError(
                    f"detector {ids[bad[0]]} has a non-finite position", column=name
                )
        uniq, counts = np.unique(ids, return_counts=True)
        if uniq.size != ids.size:
            raise InputError(f"detector id {uniq[counts > 1][0]} appears more than once")
        for name, v in (("detector_id", ids.astype(np.int64)), ("x", x), ("y", y), ("z", z)):
            v = np.ascontiguousarray(v)
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    # ------------------------------------------------------------------ build
    @classmethod
    def square_grid(cls, nx: int, ny: int | None = None, side: float = 40.0,
                    side_y: float | None = None, first_id: int = 0) -> "ArrayGeometry":
        """Detectors at the centres of an nx × ny grid of cells covering a
        side × side_y rectangle centred on the origin.

        ``ArrayGeometry.square_grid(10, side=40.0)`` is the array of the
        paper's Sec. 3.1: 10 × 10 units of 4 × 4 m² on 40 × 40 m².
        Ids run row by row from ``first_id``.

        >>> grid = ArrayGeometry.square_grid(2, side=20.0)     # 2 × 2 cells of 10 m
        >>> grid.x.tolist(), grid.y.tolist()
        ([-5.0, 5.0, -5.0, 5.0], [-5.0, -5.0, 5.0, 5.0])
        """
        ny = nx if ny is None else ny
        side_y = side if side_y is None else side_y
        if nx < 1 or ny < 1:
            raise InputError("a grid needs at least one detector per side")
        xs = (np.arange(nx) + 0.5) * (side / nx) - side / 2.0
        ys = (np.arange(ny) + 0.5) * (side_y / ny) - side_y / 2.0
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        ids = first_id + np.arange(nx * ny, dtype=np.int64)
        return cls(ids, gx.ravel(), gy.ravel())

    @classmethod
    def from_grid_spec(cls, spec: str) -> "ArrayGeometry":
        """Parse ``"NXxNY:SIDE"`` (e.g. ``"10x10:40"``) into a square grid.

        >>> ArrayGeometry.from_grid_spec("10x10:40")
        ArrayGeometry(100 detectors, x ∈ [-18.0, 18.0] m, y ∈ [-18.0, 18.0] m)
        """
        try:
            dims, side = spec.split(":")
            nx, ny = (int(v) for v in dims.lower().split("x"))
            return cls.square_grid(nx, ny, side=float(side))
        except (ValueError, TypeError):
            raise InputError(f"grid '{spec}' is not of the form NXxNY:SIDE, e.g. 10x10:40") from None

    # --------------------------------------------------------------- queries
    @property
    def n_detectors(self) -> int:
        return int(self.detector_id.size)

    def __len__(self) -> int:
        return self.n_detectors

    @property
    def is_flat(self) -> bool:
        """True when all detectors share one height."""
        return bool(np.all(self.z == self.z[0]))

    def index_of(self, detector_id, *, file=None, column="detector_id", row_offset=0):
        """Indices of detector ids in this geometry.

        Raises
        ------
        InputError
            Naming the first row whose id is not in the geometry.

        >>> geometry = ArrayGeometry([7, 8, 9], [0.0, 10.0, 20.0], [0.0, 0.0, 30.0])
        >>> geometry.index_of([9, 7]).tolist()
        [2, 0]
        >>> geometry.index_of([9, 5], file="hits.csv")
        Traceback (most recent call last):
            ...
        eascal.errors.InputError: hits.csv, column 'detector_id', row 1: detector_id 5 is not in the geometry
        """
        ids = np.asarray(detector_id)
        order = np.argsort(self.detector_id, kind="stable")
        sorted_ids = self.detector_id[order]
        pos = np.searchsorted(sorted_ids, ids)
        pos_clipped = np.minimum(pos, sorted_ids.size - 1)
        unknown = sorted_ids[pos_clipped] != ids
        if np.any(unknown):
            row = int(np.flatnonzero(unknown)[0])
            raise InputError(
                f"detector_id {ids[row]} is not in the geometry",
                file=file, column=column, row=row + row_offset,
            )
        return order[pos_clipped].astype(np.int32)

    def centroid(self, mask=None):
        """Mean (x, y, z) of the detectors selected by ``mask`` (all by default).

        >>> geometry = ArrayGeometry([7, 8, 9], [0.0, 10.0, 20.0], [0.0, 0.0, 30.0])
        >>> geometry.centroid(), geometry.centroid([True, True, False])
        ((10.0, 10.0, 0.0), (5.0, 0.0, 0.0))
        """
        sel = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        return float(self.x[sel].mean()), float(self.y[sel].mean()), float(self.z[sel].mean())

    def __repr__(self) -> str:
        return (f"ArrayGeometry({self.n_detectors} detectors, "
                f"x ∈ [{self.x.min():.1f}, {self.x.max():.1f}] m, "
                f"y ∈ [{self.y.min():.1f}, {self.y.max():.1f}] m"
                + ("" if self.is_flat else f", z ∈ [{self.z.min():.1f}, {self.z.max():.1f}] m") + ")")
