"""The geomagnetic main field at an array, from the IGRF.

:func:`field_enu` gives (B_east, B_north, B_up) in nT at a latitude,
longitude, altitude and date, in the frame of docs/conventions.md §1, from the IGRF
of the optional ``ppigrf`` package (``pip install 'eascal[geomagnetic]'``;
imported on first use). :func:`inclination_deg`, :func:`declination_deg`,
:func:`total_intensity` and :func:`field_azimuth` are the usual elements of
a field vector. :data:`YANGBAJING` (ARGO-YBJ) and :data:`HAIZISHAN`
(LHAASO) are site presets (:class:`SiteLocation`). The efficiency models of
the field are in :mod:`eascal.physics.efficiency`.

References
----------
IGRF-14 (IAGA Working Group V-MOD): the coefficients ppigrf 2.x ships.
"""

from __future__ import annotations

import datetime as _dt
import functools
from dataclasses import dataclass

import numpy as np

from eascal import arrays
from eascal.errors import InputError
from eascal.frame import wrap_azimuth

#: Install command named by the error when the optional IGRF package is missing.
INSTALL_HINT = "pip install 'eascal[geomagnetic]'"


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

    >>> YANGBAJING.experiment, HAIZISHAN.altitude_m
    ('ARGO-YBJ', 4410.0)
    """

    name: str
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    experiment: str = ""

    @classmethod
    def of(cls, site, experiment: str = "") -> SiteLocation:
        """The location of a site of :mod:`eascal.arrays` (the one home of
        the coordinates), named for its ``experiment``.

        >>> SiteLocation.of(arrays.OOTY, "GRAPES-3").latitude_deg
        11.4
        """
        return cls(site.name, site.latitude_deg, site.longitude_deg, site.altitude_m, experiment)

    def field_enu(self, date):
        """IGRF (B_east, B_north, B_up) in nT at this site; see :func:`field_enu`.

        >>> round(inclination_deg(*YANGBAJING.field_enu("2026-01-01")), 1)
        47.8
        """
        return field_enu(self.latitude_deg, self.longitude_deg, self.altitude_m, date)


#: ARGO-YBJ at the Yangbajing Cosmic Ray Observatory, Tibet: the coordinates
#: of :data:`eascal.arrays.YANGBAJING` (30.11° N, 90.53° E, 4300 m).
YANGBAJING = SiteLocation.of(arrays.YANGBAJING, "ARGO-YBJ")
#: LHAASO on Haizi Mountain, Daocheng, Sichuan: :data:`eascal.arrays.HAIZISHAN`.
HAIZISHAN = SiteLocation.of(arrays.HAIZISHAN, "LHAASO")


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

    Examples
    --------
    >>> b = field_enu(30.10, 90.52, 4300.0, "2026-01-01")  # Yangbajing
    >>> round(total_intensity(*b)), round(inclination_deg(*b), 1), b[2] < 0
    (50662, 47.8, True)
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
    """F = |B| (same unit as the components).

    >>> total_intensity(3.0, 4.0, -12.0)
    13.0
    """
    out = np.sqrt(np.square(b_east) + np.square(b_north) + np.square(b_up))
    return out if np.ndim(out) else float(out)


def inclination_deg(b_east, b_north, b_up):
    """Inclination I (degrees): angle of B below the horizontal, positive down.

    I = atan2(−B_up, √(B_east² + B_north²)); +90° for a field straight down.

    >>> inclination_deg(0.0, 1.0, -1.0)  # as much down as North
    45.0
    """
    out = np.degrees(np.arctan2(-np.asarray(b_up, dtype=float), np.hypot(b_east, b_north)))
    return out if np.ndim(out) else float(out)


def declination_deg(b_east, b_north, b_up=None):
    """Declination D (degrees): direction of the horizontal field from
    geographic North, positive towards East, in (−180, 180].

    D = atan2(B_east, B_north). (ppigrf's own helper uses arcsin, which folds
    |D| > 90° back; this one does not.)

    >>> declination_deg(1.0, 1.0), declination_deg(-1.0, -1.0)
    (45.0, -135.0)
    """
    out = np.degrees(np.arctan2(np.asarray(b_east, dtype=float), np.asarray(b_north, dtype=float)))
    return out if np.ndim(out) else float(out)


def field_azimuth(b_east, b_north):
    """Azimuth φ_B (rad) of the horizontal field in the frame of docs/conventions.md §1
    (from East, counter-clockwise), in [0, 2π): φ_B = π/2 − D, the magnetic
    North. φ_B + π is the magnetic South.

    >>> field_azimuth(0.0, 1.0)  # a field pointing North: π/2 from East
    1.5707963267948966
    """
    return wrap_azimuth(np.arctan2(np.asarray(b_north, dtype=float), np.asarray(b_east, dtype=float)))
