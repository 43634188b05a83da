"""Detection efficiency models ε(θ, φ) of the arrival direction, and their tables.

An efficiency model is anything with ``efficiency(theta, phi)`` in [0, 1]; a
sequence of models multiplies their efficiencies (:func:`model_efficiency`).

- :class:`GeomagneticEfficiency`: ε(θ, φ) = 1 − η (B⊥/B)^p, the field
  separating the charged secondaries (Sec. 3.3). Its docstring derives the
  harmonics it makes, their phases and their zenith dependence.
- :class:`EastWestModulation`: the field bending the primaries, a pure
  second harmonic 1 + g cos(2φ + φ_EW); :func:`east_west_harmonics` gives it
  in the ``harmonics`` format of :class:`eascal.sim.simulation.SimulationConfig`.

For a simulator, :func:`efficiency_grid` and :func:`efficiency_table`
tabulate ε on a (θ, φ) grid for a bilinear lookup in a kernel;
:func:`interpolate_efficiency` is the plain-NumPy reference of that lookup.
What a model does to the detected sky is in :mod:`eascal.physics.premodulation`.

References
----------
A.A. Ivanov et al., JETP Lett. 69 (1999) 288 (the paper's Ivanov99: the
azimuthal modulation of the Yakutsk EAS rate by the geomagnetic field).
P. Bernardini et al. (ARGO-YBJ), Proc. 32nd ICRC (2011), arXiv:1110.0670:
g1 ∝ sin2θ and g2 ∝ sin²θ measured at Yangbajing, as derived here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from eascal.errors import InputError
from eascal.frame import TWO_PI, wrap_azimuth, wrap_phase
from eascal.physics.magnetic_field import field_azimuth, field_enu, inclination_deg

#: Default strength η of the geomagnetic efficiency loss. With p = 2 at
#: Yangbajing (inclination 47.8°) and the paper's cos⁶θ law it gives an
#: integrated first harmonic g1 = 0.030, the "few percent" of Sec. 3.3
#: (the paper's own pre-modulation test uses g1 = 0.05).
DEFAULT_ETA = 0.08


def _check_angles(theta, phi):
    theta = np.asarray(theta, dtype=float)
    phi = np.asarray(phi, dtype=float)
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(phi))):
        raise InputError("efficiency: zenith and azimuth angles must be finite")
    return theta, phi


@dataclass(frozen=True)
class GeomagneticEfficiency:
    r"""Detection efficiency lowered by the field transverse to the shower axis.

    ε(θ, φ) = 1 − η (B⊥/B)^p,   B⊥ = |B × û|,

    with û = (sinθ cosφ, sinθ sinφ, cosθ) the arrival direction
    (docs/conventions.md §1). B⊥/B = sinχ, χ the angle between the axis and the field
    (the same for û and −û). The charged secondaries are separated in the
    field, the lateral distribution gets wider and flatter and the trigger
    efficiency falls with B⊥ (Sec. 3.3; Ivanov et al. 1999); η is the loss for
    a shower perpendicular to the field, p how it grows with B⊥. Only the
    direction of B matters.

    Parameters
    ----------
    b_east, b_north, b_up : float
        The field (any unit; nT from
        :func:`~eascal.physics.magnetic_field.field_enu`), not all zero.
    eta : float, optional
        η in [0, 1) (default :data:`DEFAULT_ETA` = 0.08: g1 = 0.030 at
        Yangbajing for cos⁶θ, the "few percent" of the paper).
    power : float, optional
        p > 0 (default 2).

    Notes
    -----
    **Harmonics for p = 2.** Write B̂ = (cos I cos φ_B, cos I sin φ_B, −sin I),
    with I the inclination (positive down) and φ_B = π/2 − D the frame azimuth
    of the horizontal field (magnetic North), and ψ = φ − φ_B. Then

        û·B̂ = cos I sinθ cosψ − sin I cosθ,

        (û·B̂)² = sin²I cos²θ + ½ cos²I sin²θ
                 − ½ sin2I sin2θ cosψ          (vertical × horizontal field)
                 + ½ cos²I sin²θ cos2ψ,        (horizontal field squared)

    and (B⊥/B)² = 1 − (û·B̂)², so

        ε = ε̄(θ) − ½ η sin2I sin2θ cos(φ − φ_B) + ½ η cos²I sin²θ cos(2φ − 2φ_B),
        ε̄(θ) = 1 − η + η (sin²I cos²θ + ½ cos²I sin²θ).

    The first harmonic is the cross term of the vertical (sin I) and the
    horizontal (cos I) field components, ∝ sinθ cosθ; the second comes from
    the horizontal component alone, ∝ sin²θ. Nothing beyond the second.
    At fixed θ, in the form of Eq. 8,

        g1(θ) = ½ η |sin2I| sin2θ / ε̄(θ),   g2(θ) = ½ η cos²I sin²θ / ε̄(θ).

    **Phases.** For I > 0 (northern hemisphere, field pointing down) the first
    harmonic peaks at ψ = π, φ = φ_B + π: more showers arrive from the
    *magnetic South*. They travel north and down, closest to along the field
    lines (exactly along them at θ = 90° − I), so B⊥ and the loss are
    smallest. In Eq. 8 notation φ1 = −(φ_B + π) (φ1 = π − φ_B wrapped;
    ≈ +π/2 where D ≈ 0, so ⟨m⟩ < 0 by Eq. 9: the mean direction leans South).
    For I < 0 it peaks at the magnetic North, φ1 = −φ_B. The second harmonic
    peaks along the horizontal field (magnetic North and South), with its
    minima at magnetic East and West where an inclined shower is transverse
    to it: φ2 = −2φ_B. For p ≠ 2 every order appears; the model is symmetric
    about the magnetic meridian (ψ → −ψ), so every phase is −nφ_B or
    −nφ_B + π, and the amplitudes come from
    :func:`~eascal.physics.premodulation.predicted_harmonics`.

    **Zenith dependence.** g1(θ) ∝ sinθ cosθ/ε̄(θ) vanishes at the zenith and
    peaks near 45°: it is not independent of θ, as Eq. 8 and the paper's
    Sec. 3.2 assume ("very slight variations with the zenith angle",
    Sec. 3.3). For the cos⁶θ law (⟨sinθ cosθ⟩ = 16/45) the ratio
    g1(θ)/g1 is 0.48 at θ = 10°, 0.98 at the mode 22.2°, 1.42 at 45° (to
    O(η)), and its RMS over the detected showers is 35 % of its mean. The
    pre-modulation step then misses part of (L, M): with
    k = 1 − ½⟨sinθ⟩⟨1/sinθ⟩ it ends at
    (L, M)_true + (⟨sinθ⟩⟨cosφ⟩ − ⟨l⟩, ⟨sinθ⟩⟨sinφ⟩ − ⟨m⟩)/k, i.e. a relative
    error ⟨sinθ⟩⟨g1⟩/(⟨g1 sinθ⟩ k) − 1/k = (0.873 − 1)/0.262 = −0.49 for this
    law (η → 0; −0.494 at the default η): it recovers only half of the true
    (L, M). See
    :func:`~eascal.physics.premodulation.predicted_premodulation_bias` and docs/geomagnetic.md.
    """

    b_east: float
    b_north: float
    b_up: float
    eta: float = DEFAULT_ETA
    power: float = 2.0

    def __post_init__(self):
        b = tuple(float(v) for v in (self.b_east, self.b_north, self.b_up))
        if not all(math.isfinite(v) for v in b) or math.hypot(*b) == 0.0:
            raise InputError("geomagnetic efficiency: the field must be finite and not zero")
        eta, power = float(self.eta), float(self.power)
        if not (math.isfinite(eta) and 0.0 <= eta < 1.0):
            raise InputError(f"geomagnetic efficiency: eta must be in [0, 1), not {self.eta}")
        if not (math.isfinite(power) and power > 0.0):
            raise InputError(f"geomagnetic efficiency: power must be > 0, not {self.power}")
        for name, value in zip(("b_east", "b_north", "b_up", "eta", "power"), (*b, eta, power)):
            object.__setattr__(self, name, value)

    # ------------------------------------------------------------ builders
    @classmethod
    def from_igrf(cls, latitude_deg, longitude_deg, altitude_m, date, *,
                  eta: float = DEFAULT_ETA, power: float = 2.0) -> "GeomagneticEfficiency":
        """The model with the IGRF field at a place and date
        (:func:`~eascal.physics.magnetic_field.field_enu`).

        >>> GeomagneticEfficiency.from_igrf(30.10, 90.52, 4300.0, "2026-01-01").b_up < 0
        True
        """
        b = field_enu(float(latitude_deg), float(longitude_deg), float(altitude_m), date)
        return cls(*b, eta=eta, power=power)

    @classmethod
    def at_site(cls, site, date, *, eta: float = DEFAULT_ETA,
                power: float = 2.0) -> "GeomagneticEfficiency":
        """The model at ``site``: anything with ``latitude_deg``,
        ``longitude_deg`` and ``altitude_m`` (e.g.
        :data:`~eascal.physics.magnetic_field.YANGBAJING`).

        >>> from eascal.physics.magnetic_field import YANGBAJING
        >>> model = GeomagneticEfficiency.at_site(YANGBAJING, "2026-01-01")
        >>> round(math.degrees(model.inclination), 1)
        47.8
        """
        return cls.from_igrf(site.latitude_deg, site.longitude_deg, site.altitude_m, date,
                             eta=eta, power=power)

    # ---------------------------------------------------------- properties
    @property
    def unit_field(self) -> np.ndarray:
        """B̂ = B/|B| in the frame (East, North, Up)."""
        b = np.array([self.b_east, self.b_north, self.b_up])
        return b / np.linalg.norm(b)

    @property
    def inclination(self) -> float:
        """I (rad), positive when the field points down."""
        return math.radians(inclination_deg(self.b_east, self.b_north, self.b_up))

    @property
    def azimuth(self) -> float:
        """φ_B (rad): frame azimuth of the horizontal field, the magnetic North."""
        return float(field_azimuth(self.b_east, self.b_north))

    def to_dict(self) -> dict:
        """Parameters as plain floats, for the provenance of a summary."""
        out = {"model": "geomagnetic_efficiency"}
        out.update({k: float(v) for k, v in asdict(self).items()})
        return out

    # ---------------------------------------------------------- the model
    def transverse_fraction(self, theta, phi):
        """B⊥/B = |B̂ × û| = sinχ for arrival directions (θ, φ) in rad.

        >>> GeomagneticEfficiency(0.0, 1.0, -1.0).transverse_fraction(0.0, 0.0)  # vertical, I = 45°
        0.7071067811865476
        """
        theta, phi = _check_angles(theta, phi)
        bx, by, bz = self.unit_field
        s = np.sin(theta)
        dot = s * (bx * np.cos(phi) + by * np.sin(phi)) + bz * np.cos(theta)
        # 1 − dot² loses nothing that matters here: ε needs sinχ to ~1e-8.
        out = np.sqrt(np.clip(1.0 - dot * dot, 0.0, 1.0))
        return out if out.ndim else float(out)

    def efficiency(self, theta, phi):
        """ε(θ, φ) = 1 − η (B⊥/B)^p, in [1 − η, 1].

        Parameters
        ----------
        theta, phi : float or array_like
            Arrival zenith and azimuth (rad, docs/conventions.md §1); broadcast.

        Returns
        -------
        float or ndarray

        Examples
        --------
        >>> GeomagneticEfficiency(0.0, 1.0, -1.0, eta=0.08).efficiency(0.0, 0.0)  # 1 − 0.08 sin²45°
        0.96
        """
        out = 1.0 - self.eta * np.asarray(self.transverse_fraction(theta, phi)) ** self.power
        return out if out.ndim else float(out)

    def harmonics_at_zenith(self, theta):
        """Closed-form Eq. 8 harmonics of ε at fixed zenith θ (p = 2 only).

        Returns
        -------
        dict
            ``g1``, ``phi1``, ``g2``, ``phi2`` (phases in (−π, π]) and
            ``mean_efficiency`` ε̄(θ); arrays if θ is one. See the class notes.

        Raises
        ------
        eascal.InputError
            If the power is not 2 (use
            :func:`~eascal.physics.premodulation.predicted_harmonics_by_zenith`).

        Examples
        --------
        >>> h = GeomagneticEfficiency(0.0, 1.0, -1.0).harmonics_at_zenith(math.pi / 4)
        >>> round(h["g1"], 4), round(h["phi1"], 4)  # peak at the magnetic South, φ = −π/2
        (0.0421, 1.5708)
        """
        if self.power != 2.0:
            raise InputError("closed-form harmonics exist for power = 2 only")
        theta = np.asarray(theta, dtype=float)
        inc, phi_b, eta = self.inclination, self.azimuth, self.eta
        s2, c2 = np.sin(theta) ** 2, np.cos(theta) ** 2
        mean = 1.0 - eta + eta * (math.sin(inc) ** 2 * c2 + 0.5 * math.cos(inc) ** 2 * s2)
        first = 0.5 * eta * math.sin(2.0 * inc) * np.sin(2.0 * theta) / mean
        # Coefficient of cos(φ − φ_B) is −first: a positive `first` peaks at φ_B + π.
        g1 = np.abs(first)
        phi1 = np.where(first >= 0.0, -(phi_b + math.pi), -phi_b)
        g2 = 0.5 * eta * math.cos(inc) ** 2 * s2 / mean
        out = {"g1": g1, "phi1": wrap_phase(phi1), "g2": g2,
               "phi2": wrap_phase(np.full_like(g2, -2.0 * phi_b)), "mean_efficiency": mean}
        if theta.ndim == 0:
            return {k: float(v) for k, v in out.items()}
        return out


@dataclass(frozen=True)
class EastWestModulation:
    """The East–West effect on the primaries as the paper describes it (Sec. 3.3):
    a modulation of period π, relative efficiency

        ε(φ) = [1 + g_EW cos(2φ + φ_EW)] / (1 + g_EW),

    independent of θ. A pure second harmonic moves neither ⟨cosφ⟩ nor
    ⟨sinφ⟩, so ⟨l⟩ = ⟨m⟩ = 0 exactly (Eq. 9 with g1 = 0) and the CP method
    is untouched.

    Parameters
    ----------
    amplitude : float, optional
        g_EW in [0, 1) (default 0.01).
    phase : float, optional
        φ_EW (rad) in the form of Eq. 8 (default 0: maxima at East and West,
        i.e. perpendicular to a horizontal field that points North).

    Notes
    -----
    The classical East–West asymmetry of low-rigidity primaries (the
    geomagnetic cutoff, larger from the East for positive charges) is a
    first harmonic; at EAS energies (rigidities far above the ~14 GV vertical
    cutoff of Tibet) it is negligible. This class models only what the paper
    calls the East–West effect, for checks that a period-π modulation leaves
    the calibration alone.
    """

    amplitude: float = 0.01
    phase: float = 0.0

    def __post_init__(self):
        g, ph = float(self.amplitude), float(self.phase)
        if not (math.isfinite(g) and 0.0 <= g < 1.0):
            raise InputError(f"East-West modulation: amplitude must be in [0, 1), not {self.amplitude}")
        if not math.isfinite(ph):
            raise InputError("East-West modulation: phase must be finite")
        object.__setattr__(self, "amplitude", g)
        object.__setattr__(self, "phase", ph)

    @property
    def harmonics(self) -> tuple:
        """((2, g_EW, φ_EW),): the ``harmonics`` of SimulationConfig."""
        return east_west_harmonics(self.amplitude, self.phase)

    def to_dict(self) -> dict:
        return {"model": "east_west", "amplitude": self.amplitude, "phase": self.phase}

    def efficiency(self, theta, phi):
        """ε(φ) = [1 + g cos(2φ + φ_EW)]/(1 + g), broadcast with θ (unused).

        >>> EastWestModulation(0.02).efficiency(0.3, 0.0)  # East: a maximum
        1.0
        """
        theta, phi = _check_angles(theta, phi)
        out = (1.0 + self.amplitude * np.cos(2.0 * phi + self.phase)) / (1.0 + self.amplitude)
        out = np.broadcast_to(out, np.broadcast_shapes(theta.shape, phi.shape)).copy()
        return out if out.ndim else float(out)


def east_west_harmonics(amplitude: float = 0.01, phase: float = 0.0) -> tuple:
    """The East–West modulation as Eq. 8 harmonics, ((2, g_EW, φ_EW),).

    The format of ``SimulationConfig(harmonics=...)`` and of ``--harmonic
    2:g:phi``: the simulator's own rejection then draws primaries with
    f(φ) = 1/2π [1 + g_EW cos(2φ + φ_EW)].

    >>> east_west_harmonics(0.02, 0.5)
    ((2, 0.02, 0.5),)
    """
    model = EastWestModulation(amplitude, phase)  # validates
    return ((2, model.amplitude, model.phase),)


def model_efficiency(model, theta, phi):
    """ε of a model, or the product over a sequence of models.

    >>> models = (EastWestModulation(0.02), GeomagneticEfficiency(0.0, 1.0, -1.0))
    >>> float(model_efficiency(models, 0.0, 0.0))
    0.96
    """
    if isinstance(model, (list, tuple)):
        if not model:
            raise InputError("an empty sequence of efficiency models")
        out = np.ones(np.broadcast_shapes(np.shape(theta), np.shape(phi)))
        for m in model:
            out = out * np.asarray(m.efficiency(theta, phi))
        return out
    if not hasattr(model, "efficiency"):
        raise InputError(f"{model!r} is not an efficiency model (no efficiency(theta, phi))")
    return np.asarray(model.efficiency(theta, phi), dtype=float)


def efficiency_grid(n_theta: int = 91, n_phi: int = 361, theta_max: float = math.pi / 2.0):
    """Uniform grids for :func:`efficiency_table`, both ends included.

    θ_i = i Δθ, Δθ = θmax/(n_theta − 1); φ_j = j Δφ, Δφ = 2π/(n_phi − 1), so
    the last column (φ = 2π) repeats the first and a lookup never wraps.
    The defaults are 1° steps; bilinear interpolation on them is good to
    ~1e-5 in ε for η = 0.08 (tested).

    Returns
    -------
    (theta_grid, phi_grid) : tuple of ndarray

    Examples
    --------
    >>> [grid.size for grid in efficiency_grid()]
    [91, 361]
    """
    if int(n_theta) != n_theta or int(n_phi) != n_phi or n_theta < 2 or n_phi < 3:
        raise InputError("efficiency grid: n_theta >= 2 and n_phi >= 3 are needed")
    if not (math.isfinite(theta_max) and 0.0 < theta_max <= math.pi / 2.0 + 1e-15):
        raise InputError("efficiency grid: theta_max must be in (0, pi/2]")
    theta = np.linspace(0.0, min(float(theta_max), math.pi / 2.0), int(n_theta))
    phi = np.linspace(0.0, TWO_PI, int(n_phi))
    return theta, phi


def _check_grid(name, grid, lo, hi):
    grid = np.ascontiguousarray(grid, dtype=np.float64)
    if grid.ndim != 1 or grid.size < 2 or not np.all(np.isfinite(grid)):
        raise InputError(f"efficiency table: {name} grid must be 1-D with at least 2 finite values")
    if np.any(np.diff(grid) <= 0.0):
        raise InputError(f"efficiency table: {name} grid must be strictly increasing")
    if grid[0] < lo - 1e-12 or grid[-1] > hi + 1e-12:
        raise InputError(f"efficiency table: {name} grid must lie in [{lo:g}, {hi:g}] rad")
    return grid


def efficiency_table(model, theta_grid, phi_grid) -> np.ndarray:
    """ε tabulated on a (θ, φ) grid, for a simulator that samples by rejection.

    Layout: ``table[i, j] = ε(theta_grid[i], phi_grid[j])``, float64, shape
    (len(theta_grid), len(phi_grid)), C-contiguous (θ is the slow index,
    φ the fast one). Values are in [0, 1], so the table itself is the
    acceptance probability (bound 1). A φ node at 2π is evaluated at 0, so
    with :func:`efficiency_grid` the last column equals the first exactly.

    A kernel on the uniform grids of :func:`efficiency_grid`, for θ in
    [0, θmax] and φ in [0, 2π), looks up bilinearly::

        x = θ / Δθ;  i = min(int(x), nθ − 2);  t = x − i
        y = φ / Δφ;  j = min(int(y), nφ − 2);  s = y − j
        ε = (1−t)(1−s) T[i, j] + t(1−s) T[i+1, j] + (1−t)s T[i, j+1] + t s T[i+1, j+1]

    and, to draw a detected shower, draws (θ, φ) from the incident laws,
    then u ~ U(0, 1), and starts again with *both* θ and φ when u ≥ ε: ε
    depends on θ, so redrawing φ alone would keep the incident zenith law
    instead of the detected one (what
    :func:`~eascal.physics.premodulation.predicted_harmonics` and
    :func:`~eascal.physics.premodulation.sample_detected_directions` assume).
    :func:`interpolate_efficiency` is the NumPy reference of that lookup.

    Parameters
    ----------
    model : efficiency model or sequence of them (product)
    theta_grid : array_like
        Strictly increasing zeniths in [0, π/2] (rad).
    phi_grid : array_like
        Strictly increasing azimuths in [0, 2π] (rad).

    Returns
    -------
    ndarray of shape (n_theta, n_phi)

    Examples
    --------
    >>> theta, phi = efficiency_grid(3, 5)
    >>> efficiency_table(EastWestModulation(0.02), theta, phi)[0, :3]  # φ = 0, π/2, π
    array([1.        , 0.96078431, 1.        ])
    """
    theta = _check_grid("theta", theta_grid, 0.0, math.pi / 2.0)
    phi = _check_grid("phi", phi_grid, 0.0, TWO_PI)
    table = model_efficiency(model, theta[:, None], wrap_azimuth(phi)[None, :])
    table = np.ascontiguousarray(np.broadcast_to(table, (theta.size, phi.size)), dtype=np.float64)
    if np.any(table < 0.0) or np.any(table > 1.0 + 1e-12):
        raise InputError("efficiency table: the model gave values outside [0, 1]")
    return table


def interpolate_efficiency(table, theta_grid, phi_grid, theta, phi):
    """Bilinear lookup in an :func:`efficiency_table` (NumPy reference for a kernel).

    Parameters
    ----------
    table : ndarray (n_theta, n_phi)
    theta_grid, phi_grid : array_like
        The grids the table was made on (any strictly increasing ones).
    theta, phi : array_like
        Points (rad); θ is clipped to the grid, φ is wrapped to [0, 2π) and
        then clipped.

    Returns
    -------
    ndarray

    Examples
    --------
    >>> theta, phi = efficiency_grid(3, 5)
    >>> table = efficiency_table(EastWestModulation(0.02), theta, phi)
    >>> float(interpolate_efficiency(table, theta, phi, 0.2, math.pi / 4))  # half-way in φ
    0.9803921568627451
    """
    tg = _check_grid("theta", theta_grid, 0.0, math.pi / 2.0)
    pg = _check_grid("phi", phi_grid, 0.0, TWO_PI)
    table = np.asarray(table, dtype=float)
    if table.shape != (tg.size, pg.size):
        raise InputError(f"efficiency table: shape {table.shape} does not match the grids "
                         f"({tg.size}, {pg.size})")
    th = np.clip(np.asarray(theta, dtype=float), tg[0], tg[-1])
    ph = np.clip(wrap_azimuth(np.asarray(phi, dtype=float)), pg[0], pg[-1])
    i = np.clip(np.searchsorted(tg, th, side="right") - 1, 0, tg.size - 2)
    j = np.clip(np.searchsorted(pg, ph, side="right") - 1, 0, pg.size - 2)
    t = (th - tg[i]) / (tg[i + 1] - tg[i])
    s = (ph - pg[j]) / (pg[j + 1] - pg[j])
    return ((1 - t) * (1 - s) * table[i, j] + t * (1 - s) * table[i + 1, j]
            + (1 - t) * s * table[i, j + 1] + t * s * table[i + 1, j + 1])
