"""The local frame of the array and the one place for each angle convention.

x = East, y = North, z = Up (metres); times in nanoseconds. The arrival
direction is the unit vector (l, m, n) = (sinθ cosφ, sinθ sinφ, cosθ)
pointing to where the shower comes from; the azimuth φ runs counter-clockwise
from East towards North. A plane front reaches detector j at

    t_j = t0 − (l x_j + m y_j + n z_j) / c + Δ_j

(docs/conventions.md §1; the paper's Eq. 1 with the sign of l, m turned so that they
describe the arrival, not the propagation, direction).
"""

from __future__ import annotations

import math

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

    >>> wrap_azimuth(-np.pi / 2) == 3 * np.pi / 2
    True
    >>> wrap_azimuth(np.array([-1e-20, 7.0])).tolist()      # −1e-20 mod 2π rounds to 2π
    [0.0, 0.7168146928204138]
    """
    wrapped = np.mod(phi, TWO_PI)
    # np.mod returns exactly 2π for tiny negative inputs; fold it back to 0.
    wrapped = np.where(wrapped >= TWO_PI, wrapped - TWO_PI, wrapped)
    return wrapped if wrapped.ndim else float(wrapped)


def wrap_phase(phase):
    """Wrap phases (rad) to (−π, π], the range used for harmonic phases.

    >>> wrap_phase([-np.pi, 3 * np.pi / 2]).tolist()        # −π is π; 3π/2 is −π/2
    [3.141592653589793, -1.5707963267948966]
    """
    return np.pi - np.mod(np.pi - np.asarray(phase, dtype=float), TWO_PI)


def astronomical_azimuth(phi):
    """Turn the frame's azimuth (from East, counter-clockwise) into the
    astronomical one (from North through East), in [0, 2π).

    East, North and West of the frame (φ = 0, π/2, π):

    >>> np.degrees(astronomical_azimuth([0.0, np.pi / 2, np.pi])).tolist()
    [90.0, 0.0, 270.0]
    """
    return wrap_azimuth(np.pi / 2.0 - np.asarray(phi, dtype=float))


def direction_cosines(theta, phi):
    """(l, m, n) of the arrival direction for zenith θ and azimuth φ (rad).

    A shower from 30° off the zenith, from the North:

    >>> [round(float(v), 6) for v in direction_cosines(np.pi / 6, np.pi / 2)]
    [0.0, 0.5, 0.866025]
    """
    theta = np.asarray(theta, dtype=float)
    phi = np.asarray(phi, dtype=float)
    s = np.sin(theta)
    return s * np.cos(phi), s * np.sin(phi), np.cos(theta)


def angles_from_cosines(l, m):
    """Zenith and azimuth (rad) from the direction cosines l, m (l² + m² ≤ 1).

    The inverse of :func:`direction_cosines`:

    >>> theta, phi = angles_from_cosines(0.0, 0.5)
    >>> round(float(np.degrees(theta)), 9), round(float(np.degrees(phi)), 9)
    (30.0, 90.0)
    """
    l = np.asarray(l, dtype=float)
    m = np.asarray(m, dtype=float)
    s = np.sqrt(l * l + m * m)
    theta = np.arcsin(np.minimum(s, 1.0))
    return theta, wrap_azimuth(np.arctan2(m, l))


def cp_angle_errors(a, b, sigma_a, sigma_b) -> tuple[float, float]:
    """σ(θ0) and σ(φ0) (rad) of the Characteristic Plane from σ(a), σ(b).

    The CP angles are those of :func:`angles_from_cosines` for the CP's
    direction cosines, θ0 = arcsin √(a² + b²) and φ0 = atan2(b, a) (Eq. 4); their
    errors are propagated linearly, neglecting the a–b covariance (small for a
    near-uniform azimuth: the covariance of the mean cosines is
    ∝ ⟨sin²θ sinφ cosφ⟩).

    Parameters
    ----------
    a, b : float
        The CP's direction cosines.
    sigma_a, sigma_b : float
        Their standard errors.

    Returns
    -------
    sigma_theta0, sigma_phi0 : float
        NaN where the propagation is undefined: an input that is not finite,
        a = b = 0 (no azimuth) or a² + b² ≥ 1 (dθ0/d√(a² + b²) infinite).

    References
    ----------
    He et al., Astropart. Phys. 27 (2007) 528, Eq. 4.

    Examples
    --------
    >>> cp_angle_errors(3e-3, 4e-3, 1e-4, 1e-4)  # σ(φ0) = σ/√(a² + b²)
    (0.0001000012..., 0.02)
    """
    if not all(math.isfinite(v) for v in (a, b, sigma_a, sigma_b)):
        return math.nan, math.nan
    s = math.hypot(a, b)
    if s == 0 or s >= 1:
        return math.nan, math.nan
    sigma_s = math.sqrt((a * sigma_a) ** 2 + (b * sigma_b) ** 2) / s
    return (sigma_s / math.sqrt(1 - s * s),
            math.sqrt((b * sigma_a) ** 2 + (a * sigma_b) ** 2) / (s * s))


def space_angle(l1, m1, n1, l2, m2, n2):
    """Angle (rad) between two unit vectors, accurate for small angles.

    1 nrad from the zenith, where the arccos of the dot product gives 0:

    >>> float(space_angle(0.0, 0.0, 1.0, np.sin(1e-9), 0.0, np.cos(1e-9)))
    1e-09
    >>> float(np.arccos(np.cos(1e-9)))
    0.0
    """
    cx = m1 * n2 - n1 * m2
    cy = n1 * l2 - l1 * n2
    cz = l1 * m2 - m1 * l2
    cross = np.sqrt(cx * cx + cy * cy + cz * cz)
    dot = l1 * l2 + m1 * m2 + n1 * n2
    return np.arctan2(cross, dot)
