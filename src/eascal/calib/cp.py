"""The Characteristic Plane: what the offsets do to every direction (Eq. 3-4).

Offsets Δ_j = −(a x_j + b y_j)/c + δ0 shift every reconstructed direction
cosine by the same (a, b); conversely the mean reconstructed cosines measure
the plane, a = ⟨l'⟩ − L, b = ⟨m'⟩ − M, with (L, M) the mean true cosines (zero
for a uniform true azimuth; docs/conventions.md §1, §3). This module is the one
home of those two equations: the CP step of a calibration, the shift of a
pre-modulation update and the CP term of the errors all use it.

References
----------
He et al., Astropart. Phys. 27 (2007) 528, Eq. 3 and 4.
"""

from __future__ import annotations

import numpy as np

from eascal.frame import C_M_PER_NS, wrap_azimuth


def characteristic_plane(mean_l: float, mean_m: float, assumed_l: float = 0.0,
                         assumed_m: float = 0.0) -> tuple[float, float]:
    """The CP (a, b) = (⟨l'⟩ − L, ⟨m'⟩ − M) of Eq. 4.

    Parameters
    ----------
    mean_l, mean_m : float
        Mean reconstructed direction cosines ⟨l'⟩, ⟨m'⟩.
    assumed_l, assumed_m : float
        Mean true cosines (L, M) assumed: 0 for a uniform true azimuth.

    >>> characteristic_plane(0.004, -0.001)
    (0.004, -0.001)
    >>> characteristic_plane(0.004, -0.001, 0.001, 0.0)
    (0.003, -0.001)
    """
    return mean_l - assumed_l, mean_m - assumed_m


def plane_ns(a, b, dx, dy):
    """The offset pattern (a x + b y)/c of a CP (a, b), ns (Eq. 3).

    ``dx``, ``dy`` are detector positions (m) relative to the gauge's origin.
    Offsets Δ_j = −plane_ns(a, b, x_j, y_j) tilt every direction by (a, b).

    >>> float(plane_ns(0.003, 0.0, 10.0, 5.0))  # 3 mrad over 10 m
    0.10006922855944561
    """
    return (a * dx + b * dy) / C_M_PER_NS


def remove_plane(offsets: np.ndarray, used: np.ndarray, a: float, b: float,
                 dx: np.ndarray, dy: np.ndarray) -> None:
    """The CP step: take the plane (a, b) out of ``offsets`` (in place, used detectors only).

    >>> off = np.array([1.0, 2.0, 3.0]); used = np.array([True, True, False])
    >>> remove_plane(off, used, 0.0, C_M_PER_NS, np.zeros(3), np.array([1.0, -1.0, 0.0]))
    >>> off
    array([0., 3., 3.])
    """
    offsets[used] -= plane_ns(a, b, dx[used], dy[used])


def plane_angles(a: float, b: float) -> tuple[float, float]:
    """(θ0, φ0) of the CP (a, b): θ0 = arcsin √(a² + b²), φ0 = atan2(b, a) (rad).

    >>> theta0, phi0 = plane_angles(0.0, 0.01)
    >>> round(theta0, 6), round(phi0, 6)
    (0.01, 1.570796)
    """
    return (float(np.arcsin(min(float(np.hypot(a, b)), 1.0))),
            float(wrap_azimuth(np.arctan2(b, a))))


def plane_variance_ns2(cov: np.ndarray, dx, dy):
    """Variance (ns²) of the plane (a x + b y)/c for a (a, b) of covariance ``cov``.

    The CP term of each detector's error (docs/conventions.md §4), positions
    relative to the gauge's origin.

    >>> cov = np.diag([1e-8, 4e-8])
    >>> round(float(plane_variance_ns2(cov, 10.0, 0.0)), 6)   # (1e-4 · 10 m / c)²
    1.1e-05
    """
    return (cov[0, 0] * dx * dx + 2 * cov[0, 1] * dx * dy + cov[1, 1] * dy * dy) / C_M_PER_NS ** 2
