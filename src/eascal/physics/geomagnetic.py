"""The geomagnetic pre-modulation of the azimuth distribution (Sec. 3.3).

The paper (Sec. 3.3) names two geomagnetic effects. The field bends the charged
*primaries* (the East–West effect, which it describes with a period of π and
which therefore leaves the mean direction cosines alone), and it separates the
charged *secondaries*, so that the lateral distribution gets wider and flatter
and the detection efficiency falls with the field component transverse to the
shower axis. The second one is "typically the most significant pre-modulation",
of "few percent". This module gives the field (IGRF), a model of each effect,
and what they do to the azimuths and the mean direction cosines that the
Characteristic Plane method rests on.

Which function to use
---------------------
The field, from the IGRF (the optional ``ppigrf`` package,
``pip install 'eascal[geomagnetic]'``):

- :func:`field_enu`: (B_east, B_north, B_up) in nT at a latitude, longitude,
  altitude and date, in the frame of docs/conventions.md §1.
- :func:`inclination_deg`, :func:`declination_deg`, :func:`total_intensity`,
  :func:`field_azimuth`: the usual elements of a field vector.
- :data:`YANGBAJING` (ARGO-YBJ), :data:`HAIZISHAN` (LHAASO): site presets.

Efficiency models (anything with ``efficiency(theta, phi)`` in [0, 1]):

- :class:`GeomagneticEfficiency`: ε(θ, φ) = 1 − η (B⊥/B)^p, the secondaries.
  Its docstring derives the harmonics it makes, their phases and their zenith
  dependence.
- :class:`EastWestModulation`: the primaries, a pure second harmonic
  1 + g cos(2φ + φ_EW); :func:`east_west_harmonics` gives it in the
  ``harmonics`` format of :class:`eascal.sim.simulation.SimulationConfig`.

A sequence of models multiplies their efficiencies.

Predictions for the showers a model lets through (numerical quadrature over
the zenith law of the incident showers, no sampling):

- :func:`predicted_harmonics`: g_n, φ_n of Eq. 8 for all zeniths;
- :func:`predicted_harmonics_by_zenith`: the same per zenith bin (the
  zenith-resolved check: Eq. 8 assumes one g_1 for all θ, this model does not);
- :func:`predicted_mean_cosines`: ⟨l⟩, ⟨m⟩ (Eq. 9 needs no θ-independence here);
- :func:`predicted_premodulation_bias`: where the paper's pre-modulation step
  (Sec. 3.2, Eq. 9–11; ``calibrate(premodulation='auto')``) ends up when the
  first harmonic depends on θ, and its bias on (L, M).

For a simulator: :func:`efficiency_grid` and :func:`efficiency_table` tabulate
ε on a (θ, φ) grid for a bilinear lookup in a kernel;
:func:`interpolate_efficiency` is the plain-NumPy reference of that lookup;
:func:`sample_detected_directions` draws detected directions by accept–reject
in plain NumPy (tests, documentation).

References
----------
H.H. He, P. Bernardini, A.K. Calabrese Melcarne, S.Z. Chen, Astropart. Phys. 27
(2007) 528, arXiv:physics/0701291, Sec. 3.2 and 3.3.
A.A. Ivanov et al., JETP Lett. 69 (1999) 288 (the paper's Ivanov99: the
azimuthal modulation of the Yakutsk EAS rate by the geomagnetic field).
P. Bernardini et al. (ARGO-YBJ), Proc. 32nd ICRC (2011), arXiv:1110.0670:
g1 ∝ sin2θ and g2 ∝ sin²θ measured at Yangbajing, as derived here.
IGRF-14 (IAGA Working Group V-MOD): the coefficients ppigrf 2.x ships.
"""

from __future__ import annotations

import datetime as _dt
import functools
import math
from dataclasses import asdict, dataclass

import numpy as np

from eascal.errors import InputError
from eascal.frame import TWO_PI, wrap_azimuth, wrap_phase
from eascal.physics.harmonics import _check_orders

__all__ = [
    "SiteLocation",
    "YANGBAJING",
    "HAIZISHAN",
    "DEFAULT_ETA",
    "field_enu",
    "inclination_deg",
    "declination_deg",
    "total_intensity",
    "field_azimuth",
    "GeomagneticEfficiency",
    "EastWestModulation",
    "east_west_harmonics",
    "efficiency_grid",
    "efficiency_table",
    "interpolate_efficiency",
    "PredictedHarmonics",
    "predicted_harmonics",
    "predicted_harmonics_by_zenith",
    "predicted_mean_cosines",
    "PremodulationBias",
    "predicted_premodulation_bias",
    "SampledDirections",
    "sample_detected_directions",
]

#: Install command named by the error when the optional IGRF package is missing.
INSTALL_HINT = "pip install 'eascal[geomagnetic]'"

#: Default strength η of the geomagnetic efficiency loss. With p = 2 at
#: Yangbajing (inclination 47.8°) and the paper's cos⁶θ law it gives an
#: integrated first harmonic g1 = 0.030, the "few percent" of Sec. 3.3
#: (the paper's own pre-modulation test uses g1 = 0.05).
DEFAULT_ETA = 0.08

#: Points of the trapezoid rule over φ in the predictions. The rule is exact for
#: the harmonics of p = 2 and spectrally accurate for any smooth ε.
_N_PHI_QUADRATURE = 512


# --------------------------------------------------------------------- sites
@dataclass(frozen=True)
class SiteLocation:
    """Where an array is: geodetic latitude and longitude, altitude.

    Anything with the attributes ``latitude_deg``, ``longitude_deg`` and
    ``altitude_m`` can stand for a site here (e.g. an array description
    elsewhere in eascal); this class is only the presets' container.

    Parameters
    ----------
    name : str
    latitude_deg : float
        Geodetic latitude, degrees North.
    longitude_deg : float
        Longitude, degrees East.
    altitude_m : float
        Altitude, metres (taken as height above the WGS84 ellipsoid; see
        :func:`field_enu` on why the geoid undulation does not matter).
    experiment : str, optional
    """

    name: str
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    experiment: str = ""

    def field_enu(self, date):
        """IGRF (B_east, B_north, B_up) in nT at this site; see :func:`field_enu`."""
        return field_enu(self.latitude_deg, self.longitude_deg, self.altitude_m, date)


#: ARGO-YBJ at the Yangbajing Cosmic Ray Observatory, Tibet.
YANGBAJING = SiteLocation("Yangbajing", 30.10, 90.52, 4300.0, "ARGO-YBJ")
#: LHAASO on Haizi Mountain, Daocheng, Sichuan.
HAIZISHAN = SiteLocation("Haizishan", 29.36, 100.14, 4410.0, "LHAASO")


# --------------------------------------------------------------------- field
def _import_ppigrf():
    try:
        import ppigrf
    except ImportError:
        raise InputError(
            f"the IGRF field needs the optional package ppigrf: {INSTALL_HINT}"
        ) from None
    return ppigrf


#: Range of IGRF-14, the coefficients ppigrf 2.x ships; used if the file
#: cannot be read for its own range.
_IGRF14_RANGE = (_dt.datetime(1900, 1, 1), _dt.datetime(2030, 1, 1))


@functools.lru_cache(maxsize=1)
def _igrf_date_range():
    """First and last epoch of ppigrf's coefficient file (naive datetimes).

    ppigrf exports only ``igrf``, ``igrf_gc`` and the inclination helper; the
    reader of its coefficient file lives in the submodule ``ppigrf.ppigrf``.
    """
    _import_ppigrf()
    try:
        import importlib

        g, _ = importlib.import_module("ppigrf.ppigrf").read_shc()
        return g.index[0].to_pydatetime(), g.index[-1].to_pydatetime()
    except (ImportError, AttributeError, OSError, IndexError):
        return _IGRF14_RANGE


def _as_datetime(date) -> _dt.datetime:
    """A naive UTC datetime from a date, datetime, ISO 8601 string or datetime64."""
    if isinstance(date, str):
        try:
            date = _dt.datetime.fromisoformat(date)
        except ValueError:
            raise InputError(f"date {date!r} is not an ISO 8601 date") from None
    elif isinstance(date, np.datetime64):
        if np.isnat(date):
            raise InputError("date is NaT")
        date = date.astype("datetime64[us]").item()
    if isinstance(date, _dt.datetime):
        if date.tzinfo is not None:
            date = date.astimezone(_dt.timezone.utc).replace(tzinfo=None)
        return date
    if isinstance(date, _dt.date):
        return _dt.datetime(date.year, date.month, date.day)
    raise InputError(f"date {date!r} is not a date, datetime, ISO string or datetime64")


def field_enu(latitude_deg, longitude_deg, altitude_m, date):
    """Geomagnetic main field from the IGRF, in the array's frame.

    Parameters
    ----------
    latitude_deg : float or array_like
        Geodetic (WGS84) latitude, degrees North, in [−90, 90].
    longitude_deg : float or array_like
        Longitude, degrees East.
    altitude_m : float or array_like
        Height above the WGS84 ellipsoid, metres. An altitude above sea level
        differs from it by the geoid undulation (tens of metres on the Tibetan
        plateau); the field changes by about 3F/R_E ≈ 0.024 nT per metre, so
        that difference is ~1 nT, far below the IGRF's own error (~100 nT, the
        crustal field it leaves out).
    date : datetime.date, datetime.datetime, str (ISO 8601) or numpy.datetime64
        When. A timezone-aware datetime is converted to UTC. Must be inside
        the coefficient file (IGRF-14: 1900-01-01 to 2030-01-01; after 2025
        the secular-variation prediction).

    Returns
    -------
    (B_east, B_north, B_up) : tuple of float or ndarray
        nT, along x = East, y = North, z = Up of docs/conventions.md §1: the local
        tangent plane of the ellipsoid (geodetic vertical). The inputs
        broadcast; scalars give floats. In the northern hemisphere the field
        points down, B_up < 0 (inclination > 0).

    Raises
    ------
    eascal.InputError
        ppigrf is not installed (the message names
        ``pip install 'eascal[geomagnetic]'``), a coordinate is not finite or
        out of range, or the date is outside the model.

    Notes
    -----
    ppigrf's geodetic call is ``ppigrf.igrf(lon, lat, h, date)``: longitude
    *first*, geodetic latitude, height above the ellipsoid in *km*; it returns
    (Be, Bn, Bu) in nT relative to the ellipsoid, each of shape (n_dates, ...).
    Its geocentric call ``igrf_gc(r, colatitude, lon, date)`` returns
    (Br, Bθ, Bφ) with Bθ pointing *South*; it is not used here. Outside the
    coefficient file ppigrf only prints a warning, hence the range check here.
    """
    ppigrf = _import_ppigrf()
    lat, lon, alt = np.broadcast_arrays(
        np.asarray(latitude_deg, dtype=float),
        np.asarray(longitude_deg, dtype=float),
        np.asarray(altitude_m, dtype=float),
    )
    if not (np.all(np.isfinite(lat)) and np.all(np.isfinite(lon)) and np.all(np.isfinite(alt))):
        raise InputError("field_enu: latitude, longitude and altitude must be finite")
    if np.any(np.abs(lat) > 90.0):
        raise InputError("field_enu: latitude must be in [-90, 90] degrees")
    # IGRF is a model of the internal field: below the crust or beyond a few
    # Earth radii it means nothing.
    if np.any(alt < -1.0e4) or np.any(alt > 1.0e7):
        raise InputError("field_enu: altitude must be in [-10 km, 10000 km]")
    when = _as_datetime(date)
    first, last = _igrf_date_range()
    if not first <= when <= last:
        raise InputError(
            f"field_enu: date {when.isoformat()} is outside the IGRF coefficients "
            f"({first.date()} to {last.date()})"
        )
    b_east, b_north, b_up = ppigrf.igrf(lon, lat, alt / 1000.0, when)
    out = tuple(np.asarray(b, dtype=float)[0].reshape(lat.shape) for b in (b_east, b_north, b_up))
    if lat.ndim == 0:
        return tuple(float(b) for b in out)
    return out


def total_intensity(b_east, b_north, b_up):
    """F = |B| (same unit as the components)."""
    out = np.sqrt(np.square(b_east) + np.square(b_north) + np.square(b_up))
    return out if np.ndim(out) else float(out)


def inclination_deg(b_east, b_north, b_up):
    """Inclination I (degrees): angle of B below the horizontal, positive down.

    I = atan2(−B_up, √(B_east² + B_north²)); +90° for a field straight down.
    """
    out = np.degrees(np.arctan2(-np.asarray(b_up, dtype=float), np.hypot(b_east, b_north)))
    return out if np.ndim(out) else float(out)


def declination_deg(b_east, b_north, b_up=None):
    """Declination D (degrees): direction of the horizontal field from
    geographic North, positive towards East, in (−180, 180].

    D = atan2(B_east, B_north). (ppigrf's own helper uses arcsin, which folds
    |D| > 90° back; this one does not.)
    """
    out = np.degrees(np.arctan2(np.asarray(b_east, dtype=float), np.asarray(b_north, dtype=float)))
    return out if np.ndim(out) else float(out)


def field_azimuth(b_east, b_north):
    """Azimuth φ_B (rad) of the horizontal field in the frame of docs/conventions.md §1
    (from East, counter-clockwise), in [0, 2π): φ_B = π/2 − D, the magnetic
    North. φ_B + π is the magnetic South."""
    return wrap_azimuth(np.arctan2(np.asarray(b_north, dtype=float), np.asarray(b_east, dtype=float)))


# -------------------------------------------------------------------- models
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
        The field (any unit; nT from :func:`field_enu`), not all zero.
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
    −nφ_B + π, and the amplitudes come from :func:`predicted_harmonics`.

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
    :func:`predicted_premodulation_bias` and docs/geomagnetic.md.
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
        """The model with the IGRF field at a place and date (:func:`field_enu`)."""
        b = field_enu(float(latitude_deg), float(longitude_deg), float(altitude_m), date)
        return cls(*b, eta=eta, power=power)

    @classmethod
    def at_site(cls, site, date, *, eta: float = DEFAULT_ETA,
                power: float = 2.0) -> "GeomagneticEfficiency":
        """The model at ``site``: anything with ``latitude_deg``,
        ``longitude_deg`` and ``altitude_m`` (e.g. :data:`YANGBAJING`)."""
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
        """B⊥/B = |B̂ × û| = sinχ for arrival directions (θ, φ) in rad."""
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
            If the power is not 2 (use :func:`predicted_harmonics_by_zenith`).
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
        """ε(φ) = [1 + g cos(2φ + φ_EW)]/(1 + g), broadcast with θ (unused)."""
        theta, phi = _check_angles(theta, phi)
        out = (1.0 + self.amplitude * np.cos(2.0 * phi + self.phase)) / (1.0 + self.amplitude)
        out = np.broadcast_to(out, np.broadcast_shapes(theta.shape, phi.shape)).copy()
        return out if out.ndim else float(out)


def east_west_harmonics(amplitude: float = 0.01, phase: float = 0.0) -> tuple:
    """The East–West modulation as Eq. 8 harmonics, ((2, g_EW, φ_EW),).

    The format of ``SimulationConfig(harmonics=...)`` and of ``--harmonic
    2:g:phi``: the simulator's own rejection then draws primaries with
    f(φ) = 1/2π [1 + g_EW cos(2φ + φ_EW)].
    """
    model = EastWestModulation(amplitude, phase)  # validates
    return ((2, model.amplitude, model.phase),)


def _efficiency(model, theta, phi):
    """ε of a model, or the product over a sequence of models."""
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


# -------------------------------------------------------------------- tables
def efficiency_grid(n_theta: int = 91, n_phi: int = 361, theta_max: float = math.pi / 2.0):
    """Uniform grids for :func:`efficiency_table`, both ends included.

    θ_i = i Δθ, Δθ = θmax/(n_theta − 1); φ_j = j Δφ, Δφ = 2π/(n_phi − 1), so
    the last column (φ = 2π) repeats the first and a lookup never wraps.
    The defaults are 1° steps; bilinear interpolation on them is good to
    ~1e-5 in ε for η = 0.08 (tested).

    Returns
    -------
    (theta_grid, phi_grid) : tuple of ndarray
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
    instead of the detected one (what :func:`predicted_harmonics` and
    :func:`sample_detected_directions` assume). :func:`interpolate_efficiency`
    is the NumPy reference of that lookup.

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
    """
    theta = _check_grid("theta", theta_grid, 0.0, math.pi / 2.0)
    phi = _check_grid("phi", phi_grid, 0.0, TWO_PI)
    table = _efficiency(model, theta[:, None], wrap_azimuth(phi)[None, :])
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


# --------------------------------------------------------------- predictions
def _zenith_range(zenith_law, theta_range):
    theta_max = float(zenith_law.theta_max)
    if theta_range is None:
        return 0.0, theta_max
    lo, hi = (float(v) for v in theta_range)
    if not (0.0 <= lo < hi) or not (math.isfinite(lo) and math.isfinite(hi)):
        raise InputError(f"zenith range {theta_range!r}: need 0 <= low < high (rad)")
    return lo, min(hi, theta_max)


def _moments(model, zenith_law, orders, lo, hi):
    """Integrals over θ in [lo, hi] of p(θ) times φ-averages of ε·(…).

    Returns a dict of ∫p ε̄, ∫p ⟨ε cos nφ⟩, ∫p ⟨ε sin nφ⟩ (per order),
    ∫p sinθ⟨ε cosφ⟩, ∫p sinθ⟨ε sinφ⟩, ∫p sinθ ε̄, ∫p ε̄/sinθ, where ⟨·⟩ is
    the mean over φ (trapezoid rule on a periodic grid) and p the pdf of the
    incident zenith law.
    """
    from scipy.integrate import quad_vec

    phi = np.arange(_N_PHI_QUADRATURE) * (TWO_PI / _N_PHI_QUADRATURE)
    n_max = max(max(orders), 1)
    k = np.arange(1, n_max + 1)[:, None]
    cos_n, sin_n = np.cos(k * phi), np.sin(k * phi)

    def integrand(theta):
        eps = np.broadcast_to(np.asarray(_efficiency(model, theta, phi), dtype=float), phi.shape)
        mean = eps.mean()
        c = (cos_n * eps).mean(axis=1)
        s = (sin_n * eps).mean(axis=1)
        # Gauss-Kronrod nodes are interior, so sinθ > 0; pdf ∝ sinθ near the
        # zenith keeps pdf/sinθ finite.
        st = max(math.sin(theta), 1e-300)
        w = float(zenith_law.pdf(theta))
        return w * np.concatenate(([mean], c, s, [st * c[0], st * s[0], st * mean, mean / st]))

    # quad_vec's error norm is the max over the vector: absolute 1e-13 on
    # quantities of order 1e-2 … 1 is ample.
    value, _ = quad_vec(integrand, lo, hi, epsabs=1e-13, epsrel=1e-11, limit=500)
    out = {"norm": value[0], "cos": value[1:1 + n_max], "sin": value[1 + n_max:1 + 2 * n_max]}
    out["l"], out["m"], out["sin_theta"], out["inv_sin_theta"] = value[1 + 2 * n_max:]
    return out


@dataclass(frozen=True)
class PredictedHarmonics:
    """Eq. 8 harmonics of the detected azimuths predicted by a model.

    Attributes
    ----------
    orders : tuple of int
    amplitudes, phases : tuple of float
        g_n ≥ 0 and φ_n in (−π, π] (docs/conventions.md §2).
    A, B : tuple of float
        Expectations of the unbinned estimators A_n = 2⟨cos nφ⟩ and
        B_n = 2⟨sin nφ⟩ (:func:`eascal.physics.harmonics.azimuthal_harmonics`).
    theta_range : (float, float)
        The zenith range (rad) of the showers it describes.
    detected_fraction : float
        Fraction of all incident showers that are in the range and detected,
        ∫ p(θ) ε̄(θ) dθ over the range.
    """

    orders: tuple
    amplitudes: tuple
    phases: tuple
    A: tuple
    B: tuple
    theta_range: tuple
    detected_fraction: float

    def as_harmonics(self) -> tuple:
        """((n, g_n, φ_n), …): the ``harmonics`` format of SimulationConfig."""
        return tuple(zip(self.orders, self.amplitudes, self.phases))

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


def _harmonics_from(mom, orders, lo, hi) -> PredictedHarmonics:
    norm = mom["norm"]
    a = tuple(float(2.0 * mom["cos"][n - 1] / norm) for n in orders)
    b = tuple(float(2.0 * mom["sin"][n - 1] / norm) for n in orders)
    g = tuple(math.hypot(x, y) for x, y in zip(a, b))
    ph = tuple(float(wrap_phase(math.atan2(-y, x))) for x, y in zip(a, b))
    return PredictedHarmonics(tuple(orders), g, ph, a, b, (lo, hi), float(norm))


def predicted_harmonics(model, zenith_law, orders=(1, 2, 3), *,
                        theta_range=None) -> PredictedHarmonics:
    """Eq. 8 harmonics of the azimuths of detected showers, by quadrature.

    Incident showers follow ``zenith_law`` in θ and are uniform in φ; each is
    detected with probability ε(θ, φ). The detected azimuth density is
    f(φ) ∝ ∫ p(θ) ε(θ, φ) dθ, and

        A_n = 2 ∫∫ p ε cos nφ / ∫∫ p ε,   B_n = 2 ∫∫ p ε sin nφ / ∫∫ p ε,
        g_n = √(A_n² + B_n²),   φ_n = atan2(−B_n, A_n)   (docs/conventions.md §2).

    φ by the trapezoid rule on 512 points (exact for the p = 2 model), θ by
    adaptive Gauss–Kronrod (scipy ``quad_vec``).

    Parameters
    ----------
    model : efficiency model or sequence of them (product)
    zenith_law : eascal.physics.zenith.ZenithLaw
        Law of the *incident* zenith (anything with ``pdf`` and ``theta_max``).
    orders : sequence of int, optional
    theta_range : (float, float), optional
        Only showers with θ in this range (rad); default all.

    Returns
    -------
    PredictedHarmonics
    """
    orders = _check_orders(orders)
    lo, hi = _zenith_range(zenith_law, theta_range)
    return _harmonics_from(_moments(model, zenith_law, orders, lo, hi), orders, lo, hi)


def predicted_harmonics_by_zenith(model, zenith_law, theta_edges, orders=(1, 2)) -> list:
    """:func:`predicted_harmonics` in each zenith bin [edges[i], edges[i+1]).

    The zenith-resolved check of Sec. 3.2's assumption: for θ-independent
    pre-modulation every bin has the same g_n, φ_n. For
    :class:`GeomagneticEfficiency` g1 grows ∝ sinθ cosθ.

    Parameters
    ----------
    model : efficiency model or sequence of them
    zenith_law : eascal.physics.zenith.ZenithLaw
    theta_edges : array_like
        Strictly increasing bin edges (rad), within [0, θmax].
    orders : sequence of int, optional

    Returns
    -------
    list of PredictedHarmonics
        One per bin; ``detected_fraction`` is the bin's share of all incident
        showers, so fractions over bins add up to the total acceptance.
    """
    edges = np.asarray(theta_edges, dtype=float)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0.0) or edges[0] < 0.0:
        raise InputError("zenith bins: the edges must be >= 0 and strictly increasing")
    if edges[-1] > float(zenith_law.theta_max) + 1e-12:
        raise InputError("zenith bins: the last edge is beyond the zenith law's theta_max")
    return [predicted_harmonics(model, zenith_law, orders, theta_range=(lo, hi))
            for lo, hi in zip(edges[:-1], edges[1:])]


def predicted_mean_cosines(model, zenith_law, *, theta_range=None):
    """⟨l⟩, ⟨m⟩ of the detected showers, by quadrature.

    ⟨l⟩ = ∫∫ p ε sinθ cosφ / ∫∫ p ε and likewise ⟨m⟩ with sinφ. This is the
    exact mean, with no assumption on how the modulation depends on θ; Eq. 9
    (⟨l⟩ = ½ g1 cosφ1 ⟨sinθ⟩) equals it only when it does not.

    Returns
    -------
    (mean_l, mean_m) : tuple of float
    """
    lo, hi = _zenith_range(zenith_law, theta_range)
    mom = _moments(model, zenith_law, (1,), lo, hi)
    return float(mom["l"] / mom["norm"]), float(mom["m"] / mom["norm"])


@dataclass(frozen=True)
class PremodulationBias:
    """What the Sec. 3.2 pre-modulation step makes of a model's sky.

    All means are over the *detected* showers.

    Attributes
    ----------
    mean_l, mean_m : float
        True ⟨l⟩, ⟨m⟩: the (L, M) a perfect calibration would use.
    eq9_l, eq9_m : float
        Eq. 9 with the true integrated first harmonic, ⟨sinθ⟩⟨cosφ⟩ and
        ⟨sinθ⟩⟨sinφ⟩ (= ½ g1 cosφ1 ⟨sinθ⟩, −½ g1 sinφ1 ⟨sinθ⟩).
    mean_sin, mean_inv_sin : float
        ⟨sinθ⟩, ⟨1/sinθ⟩.
    k : float
        1 − ½⟨sinθ⟩⟨1/sinθ⟩ (Eq. 11).
    estimated_l, estimated_m : float
        The (L, M) the step ends at, to first order:
        ⟨l⟩ + (⟨sinθ⟩⟨cosφ⟩ − ⟨l⟩)/k, likewise for m. The paper's one step
        (g1 = g1'/k, then Eq. 9) and eascal's iterated one
        (:func:`eascal.calib.premodulation.premodulation_update`, fixed point
        ⟨sinθ⟩⟨cosφ⟩ = ⟨l⟩ on the reconstructed directions) give the same.
    bias_l, bias_m : float
        estimated − true: the CP (a, b) the calibration is left with, in
        direction cosine; offsets get a plane −(bias_l x + bias_m y)/c.
    """

    mean_l: float
    mean_m: float
    eq9_l: float
    eq9_m: float
    mean_sin: float
    mean_inv_sin: float
    k: float
    estimated_l: float
    estimated_m: float
    bias_l: float
    bias_m: float

    def to_dict(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}


def predicted_premodulation_bias(model, zenith_law) -> PremodulationBias:
    """Bias of the pre-modulation step (Sec. 3.2) when g1 depends on θ.

    The step assumes the true azimuth is independent of θ, so that
    ⟨l⟩ = ⟨sinθ⟩⟨cosφ⟩ (Eq. 9). It finds the (L, M) for which the
    reconstructed directions satisfy that. A residual CP s of the directions
    changes the mismatch D = ⟨sinθ⟩⟨cosφ⟩ − ⟨l⟩ by −k s to first order (Eq. 7,
    10, 11), so it ends at s = D_true/k: L = ⟨l⟩ + D_true/k. With a first
    harmonic g1(θ) of constant phase φ1,
    D_true = ½ cosφ1 (⟨sinθ⟩⟨g1⟩ − ⟨g1 sinθ⟩) = −½ cosφ1 cov(g1, sinθ):
    zero when g1 does not depend on θ, and ≠ 0 for the geomagnetic model.

    Parameters
    ----------
    model : efficiency model or sequence of them
    zenith_law : eascal.physics.zenith.ZenithLaw
        Law of the incident zenith.

    Returns
    -------
    PremodulationBias
    """
    lo, hi = _zenith_range(zenith_law, None)
    mom = _moments(model, zenith_law, (1,), lo, hi)
    norm = mom["norm"]
    mean_l, mean_m = mom["l"] / norm, mom["m"] / norm
    mean_cos, mean_sin_phi = mom["cos"][0] / norm, mom["sin"][0] / norm
    mean_sin, mean_inv = mom["sin_theta"] / norm, mom["inv_sin_theta"] / norm
    k = 1.0 - 0.5 * mean_sin * mean_inv
    eq9_l, eq9_m = mean_sin * mean_cos, mean_sin * mean_sin_phi
    est_l = mean_l + (eq9_l - mean_l) / k
    est_m = mean_m + (eq9_m - mean_m) / k
    return PremodulationBias(*(float(v) for v in (
        mean_l, mean_m, eq9_l, eq9_m, mean_sin, mean_inv, k, est_l, est_m,
        est_l - mean_l, est_m - mean_m)))


# ------------------------------------------------------------------ sampling
@dataclass(frozen=True, eq=False)
class SampledDirections:
    """Arrival directions of detected showers (rad, docs/conventions.md §1)."""

    theta: np.ndarray
    phi: np.ndarray
    #: Incident showers drawn to get these (acceptance = len / n_drawn).
    n_drawn: int

    @property
    def l(self) -> np.ndarray:
        return np.sin(self.theta) * np.cos(self.phi)

    @property
    def m(self) -> np.ndarray:
        return np.sin(self.theta) * np.sin(self.phi)

    @property
    def n(self) -> np.ndarray:
        return np.cos(self.theta)


def sample_detected_directions(n, model, zenith_law, rng) -> SampledDirections:
    """Draw n detected showers by accept–reject, in plain NumPy.

    Each incident shower has θ from ``zenith_law`` and φ uniform, and is kept
    with probability ε(θ, φ) (≤ 1 for every model here, so the bound is 1).
    A rejected shower is replaced by a new (θ, φ) pair, so the detected
    zenith law is p(θ) ε̄(θ), as :func:`predicted_harmonics` assumes.

    Parameters
    ----------
    n : int
        Number of detected showers.
    model : efficiency model or sequence of them
    zenith_law : eascal.physics.zenith.ZenithLaw
    rng : numpy.random.Generator or int
        Generator or seed.

    Returns
    -------
    SampledDirections
    """
    if int(n) != n or n < 0:
        raise InputError(f"cannot draw {n} directions")
    n = int(n)
    rng = np.random.default_rng(rng)
    thetas, phis, have, drawn = [], [], 0, 0
    while have < n:
        # Every model here accepts ≳ 90 %; a batch is capped to bound memory.
        acceptance = max(have / drawn, 1e-3) if have else 0.9
        batch = min(max(1024, int(1.05 * (n - have) / acceptance)), 1 << 22)
        theta = zenith_law.sample(batch, rng)
        phi = TWO_PI * rng.random(batch)
        keep = np.flatnonzero(rng.random(batch) < _efficiency(model, theta, phi))
        if have + keep.size >= n:
            keep = keep[:n - have]
            drawn += int(keep[-1]) + 1 if keep.size else batch  # up to the n-th detected one
        else:
            drawn += batch
        thetas.append(theta[keep])
        phis.append(phi[keep])
        have += keep.size
    theta = np.concatenate(thetas) if thetas else np.empty(0)
    phi = np.concatenate(phis) if phis else np.empty(0)
    return SampledDirections(theta, phi, int(drawn))
