"""The local frame of the array and the one place for each angle convention.

x = East, y = North, z = Up (metres); times in nanoseconds. The arrival
direction is the unit vector (l, m, n) = (sinθ cosφ, sinθ sinφ, cosθ)
pointing to where the shower comes from; the azimuth φ runs counter-clockwise
from East towards North. A plane front reaches detector j at

    t_j = t0 − (l x_j + m y_j + n z_j) / c + Δ_j

(CONVENTIONS §1; the paper's Eq. 1 with the sign of l, m turned so that they
describe the arrival, not the propagation, direction).
"""

from __future__ import annotations

import numpy as np

#: Speed of light in vacuum, metres per nanosecond.
from eascal.kernels.constants import C_M_PER_NS  # noqa: F401 (its one home)

TWO_PI = 2.0 * np.pi


def wrap_azimuth(phi):
    """Wrap angles (rad) to [0, 2π).

    Parameters
    ----------
    phi : float or array_like
        Angles in radians.

    Returns
    -------
    float or ndarray
        The same angles in [0, 2π). A value that rounds to 2π maps to 0.
    """
    wrapped = np.mod(phi, TWO_PI)
    # np.mod returns exactly 2π for tiny negative inputs; fold it back to 0.
    wrapped = np.where(wrapped >= TWO_PI, wrapped - TWO_PI, wrapped)
    return wrapped if wrapped.ndim else float(wrapped)


def wrap_phase(phase):
    """Wrap phases (rad) to (−π, π], the range used for harmonic phases."""
    return np.pi - np.mod(np.pi - np.asarray(phase, dtype=float), TWO_PI)


def astronomical_azimuth(phi):
    """Turn the frame's azimuth (from East, counter-clockwise) into the
    astronomical one (from North through East), in [0, 2π)."""
    return wrap_azimuth(np.pi / 2.0 - np.asarray(phi, dtype=float))


def direction_cosines(theta, phi):
    """(l, m, n) of the arrival direction for zenith θ and azimuth φ (rad)."""
    theta = np.asarray(theta, dtype=float)
    phi = np.asarray(phi, dtype=float)
    s = np.sin(theta)
    return s * np.cos(phi), s * np.sin(phi), np.cos(theta)


def angles_from_cosines(l, m):
    """Zenith and azimuth (rad) from the direction cosines l, m (l² + m² ≤ 1)."""
    l = np.asarray(l, dtype=float)
    m = np.asarray(m, dtype=float)
    s = np.sqrt(l * l + m * m)
    theta = np.arcsin(np.minimum(s, 1.0))
    return theta, wrap_azimuth(np.arctan2(m, l))


def space_angle(l1, m1, n1, l2, m2, n2):
    """Angle (rad) between two unit vectors, accurate for small angles."""
    cx = m1 * n2 - n1 * m2
    cy = n1 * l2 - l1 * n2
    cz = l1 * m2 - m1 * l2
    cross = np.sqrt(cx * cx + cy * cy + cz * cz)
    dot = l1 * l2 + m1 * m2 + n1 * n2
    return np.arctan2(cross, dot)
