"""Ground particles of CORSIKA showers, read from its particle files.

:func:`read_corsika` reads CORSIKA particle output (the ``DATnnnnnn`` files,
plain or thinned, with the ``corsikaio`` package: ``pip install
'eascal[corsika]'``) into a :class:`ShowerLibrary`: every ground particle of
every shower, as the simulator (:mod:`eascal.sim.corsika_showers`) samples them.

Per particle the library holds

- its position (u, v) in the **shower plane**, m, the core at the origin:
  the ground position (CORSIKA's x to the North and y to the West, turned
  into eascal's x = East, y = North) projected along the primary's axis u
  onto the plane through the core perpendicular to it. For a vertical
  primary (CORSIKA's THETAP = 0, as in the files sapphire ships) that is the
  ground position itself, up to a rotation about the axis;
- its **delay** behind the plane front, ns: its time minus the time at which
  a plane perpendicular to u through the shower's earliest ground particle
  crosses its ground position, t + (u·x)/c − min over the shower. The zero
  is a choice: the earliest ground particle of the shower has delay 0 (a
  shift common to a shower is the event's t0 and changes no calibration);
- its kind: a photon, or charged (e±, μ± and the hadrons, which a
  scintillator sees alike; neutral hadrons are counted with them); neutrinos
  and CORSIKA's bookkeeping entries (muon production and decay information,
  Cherenkov bunches) are dropped;
- its thinning weight w (1 in a file without thinning).

Only the lowest observation level is kept.

>>> ids = np.array([1, 2, 3, 5, 6, 13, 14, 66, 75, 5626])
>>> particle_kind(ids).tolist()          # 0 charged, 1 photon, -1 dropped
[1, 0, 0, 0, 0, 0, 0, -1, -1, 0]
"""

from __future__ import annotations

import gc
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eascal.errors import InputError
from eascal.frame import C_M_PER_NS

__all__ = ["ShowerLibrary", "read_corsika", "particle_kind", "shower_plane",
           "delay_profile", "CHARGED", "PHOTON", "PROFILE_EDGES_M", "INSTALL_HINT"]

#: Particle kinds of :func:`particle_kind`.
CHARGED, PHOTON, DROPPED = 0, 1, -1
#: How to get the optional reader.
INSTALL_HINT = "pip install 'eascal[corsika]'"
#: Axis-distance bins (m) of the delay profile the documentation quotes.
PROFILE_EDGES_M = (0.0, 5.0, 20.0, 50.0, 100.0, 200.0)

# CORSIKA particle codes (CORSIKA user's guide, Table 4): 1 γ; 66–69
# neutrinos; 75, 76 muon production information; 85, 86, 95, 96 decay
# information of muons; ≥ 9900 Cherenkov photons. Everything else reaching
# the ground is a charged lepton or a hadron (nuclei: A·100 + Z).
_PHOTON_ID = 1
_DROPPED_IDS = (66, 67, 68, 69, 75, 76, 85, 86, 95, 96)
_CHERENKOV_ID = 9900


def particle_kind(ids) -> np.ndarray:
    """CHARGED (0), PHOTON (1) or dropped (−1) for CORSIKA particle codes."""
    ids = np.asarray(ids, dtype=np.int64)
    kind = np.where(ids == _PHOTON_ID, PHOTON, CHARGED).astype(np.int8)
    kind[np.isin(ids, _DROPPED_IDS) | (ids >= _CHERENKOV_ID) | (ids <= 0)] = DROPPED
    return kind


def shower_plane(x, y, t, zenith, azimuth):
    """(u, v, delay): ground particles in the shower plane of a primary.

    Parameters
    ----------
    x, y : array_like
        Ground positions in eascal's frame (x = East, y = North), m, the core
        at the origin.
    t : array_like
        Arrival times, ns.
    zenith, azimuth : float
        The primary's arrival direction in eascal's frame (docs/conventions.md
        §1: u = (sinθ cosφ, sinθ sinφ, cosθ) points to the source), rad.

    Returns
    -------
    u, v : ndarray
        Coordinates on e1 = (−sinφ, cosφ, 0) and e2 = u × e1, m (the basis
        the sampling kernels use, eascal.kernels.corsika).
    delay : ndarray
        t + (u·x)/c, ns, before any zero is chosen.

    Examples
    --------
    A plane front from θ = 30°, φ = 0 (particles further East arrive later)
    has no delay; the East–West distances shrink by cosθ:

    >>> x = np.array([0.0, 10.0, 0.0]); y = np.array([0.0, 0.0, 10.0])
    >>> t = -np.sin(np.radians(30)) * x / C_M_PER_NS
    >>> u, v, d = shower_plane(x, y, t, np.radians(30), 0.0)
    >>> np.round(d, 9).tolist(), np.round(np.hypot(u, v), 3).tolist()
    ([0.0, 0.0, 0.0], [0.0, 8.66, 10.0])
    """
    x, y, t = (np.asarray(a, dtype=np.float64) for a in (x, y, t))
    st, ct = math.sin(zenith), math.cos(zenith)
    sp, cp = math.sin(azimuth), math.cos(azimuth)
    u = -sp * x + cp * y
    v = -ct * cp * x - ct * sp * y       # e2 = (−n cosφ, −n sinφ, sinθ), the ground at z = 0
    return u, v, t + (st * cp * x + st * sp * y) / C_M_PER_NS


@dataclass(frozen=True, eq=False)
class ShowerLibrary:
    """The ground particles of a set of showers (see the module).

    The particles of shower s are the rows ``start[s]:start[s + 1]``.

    Attributes
    ----------
    start : ndarray of int64
    u, v : ndarray
        Shower-plane position, m.
    delay_ns : ndarray
        Delay behind the plane front, ns (0 for the shower's earliest particle).
    kind : ndarray of int8
        CHARGED or PHOTON.
    weight : ndarray
        Thinning weight (1: none).
    energy_gev, primary, zenith_rad : ndarray
        Per shower: the primary's energy, CORSIKA code and zenith angle.
    source : tuple of str
        Per shower: ``file#event``.
    """

    start: np.ndarray
    u: np.ndarray
    v: np.ndarray
    delay_ns: np.ndarray
    kind: np.ndarray
    weight: np.ndarray
    energy_gev: np.ndarray
    primary: np.ndarray
    zenith_rad: np.ndarray
    source: tuple

    @property
    def n_showers(self) -> int:
        return self.start.size - 1

    @property
    def n_particles(self) -> int:
        return int(self.start[-1])

    @property
    def axis_distance_m(self) -> np.ndarray:
        return np.hypot(self.u, self.v)

    def shower_index(self) -> np.ndarray:
        """The shower of every particle."""
        return np.repeat(np.arange(self.n_showers), np.diff(self.start))

    def select(self, keep) -> "ShowerLibrary":
        """The library with the particles where ``keep`` (a boolean mask) holds."""
        keep = np.asarray(keep, dtype=bool)
        start = np.zeros_like(self.start)
        np.cumsum(np.bincount(self.shower_index(), weights=keep, minlength=self.n_showers)
                  .astype(np.int64), out=start[1:])
        return ShowerLibrary(start, self.u[keep], self.v[keep], self.delay_ns[keep],
                             self.kind[keep], self.weight[keep], self.energy_gev,
                             self.primary, self.zenith_rad, self.source)

    def of_kinds(self, particles: str) -> "ShowerLibrary":
        """The particles that make hits: ``'charged'`` or ``'all'`` (photons too)."""
        return self if particles == "all" else self.select(self.kind == CHARGED)

    def sizes(self) -> np.ndarray:
        """Σ w of each shower's particles."""
        return np.bincount(self.shower_index(), weights=self.weight, minlength=self.n_showers)


def _corsikaio():
    try:
        import corsikaio
    except ImportError:
        raise InputError("reading CORSIKA files needs the corsikaio package: "
                         + INSTALL_HINT) from None
    return corsikaio


def _events(corsikaio, path: Path, thinning: bool):
    """(run header, [(event header, particles)]) of one file read whole."""
    with warnings.catch_warnings():
        # A version outside corsikaio's known range only warns that unknown
        # header fields may be unfilled; the particle block is the same.
        warnings.simplefilter("ignore", UserWarning)
        with corsikaio.CorsikaParticleFile(str(path), thinning=thinning) as f:
            return f.run_header, [(ev.header, ev.particles) for ev in f]


def _read_file(path: Path):
    corsikaio = _corsikaio()
    if not path.is_file():
        raise InputError("no such file", file=path)
    with corsikaio.io.open_compressed(path) as f:
        head = f.read(8)
    # A file starts with the run header, after a Fortran record marker or not.
    if b"RUNH" not in (head[:4], head[4:8]):
        raise InputError("not a CORSIKA particle file (it does not start with a run header)",
                         file=path)
    problems = []
    with warnings.catch_warnings():
        # corsikaio 0.6 opens the file before its constructor checks it and
        # leaves it open when the check fails: closed here by the collector.
        warnings.simplefilter("ignore", ResourceWarning)
        for thinning in (False, True):  # a thinned file has longer blocks; try both
            try:
                _, events = _events(corsikaio, path, thinning)
                break
            except (OSError, ValueError, EOFError, IndexError, KeyError, TypeError) as err:
                problems.append(f"{type(err).__name__}: {err}")
        gc.collect()
    if len(problems) == 2:
        raise InputError(f"not a CORSIKA particle file that corsikaio can read "
                         f"({problems[-1]})", file=path)
    if not events:
        raise InputError("no shower in this CORSIKA file", file=path)
    return thinning, events


def _shower(header, particles, thinning: bool):
    """(u, v, delay, kind, weight) of one event, particles of the lowest level."""
    n_levels = max(int(header["n_observation_levels"]), 1)
    heights = np.asarray(header["observation_height"], dtype=float)[:n_levels]
    level = int(np.argmin(heights)) + 1
    code = np.asarray(particles["particle_description"], dtype=np.float64)
    ids = (code // 1000).astype(np.int64)
    kind = particle_kind(ids)
    keep = (kind != DROPPED) & ((np.rint(code).astype(np.int64) % 10 == level)
                                | (n_levels == 1))
    # CORSIKA: x to the (magnetic) North, y to the West, cm; eascal: x East, y North, m
    x_c = np.asarray(particles["x"], dtype=np.float64)[keep] / 100.0
    y_c = np.asarray(particles["y"], dtype=np.float64)[keep] / 100.0
    t = np.asarray(particles["t"], dtype=np.float64)[keep]
    # The primary's momentum, in CORSIKA's frame, is p(sinθ cosφ, sinθ sinφ, −cosθ):
    # it comes from (−sinθ cosφ, −sinθ sinφ) in (North, West), eascal azimuth
    # atan2(−North, West→East) = atan2(−cosφ, sinφ).
    zenith, azimuth_c = float(header["zenith"]), float(header["azimuth"])
    azimuth = math.atan2(-math.cos(azimuth_c), math.sin(azimuth_c))
    u, v, delay = shower_plane(-y_c, x_c, t, zenith, azimuth)
    if delay.size:
        delay -= delay.min()
    weight = (np.asarray(particles["thinning_weight"], dtype=np.float64)[keep] if thinning
              else np.ones(delay.size))
    return u, v, delay, kind[keep], weight, zenith


def read_corsika(paths) -> ShowerLibrary:
    """Read the ground particles of the showers of CORSIKA particle files.

    Parameters
    ----------
    paths : path or sequence of paths
        CORSIKA particle files (``DATnnnnnn``; gzip- or zstd-compressed
        ones too), without or with thinning (told apart by their block size).

    Returns
    -------
    ShowerLibrary

    Raises
    ------
    InputError
        When corsikaio is not installed, a file is missing, is not a particle
        file that corsikaio reads, or holds no shower or no ground particle.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     bad = Path(d) / "DAT000001"
    ...     _ = bad.write_bytes(b"not corsika")
    ...     read_corsika([bad])                          # doctest: +ELLIPSIS
    Traceback (most recent call last):
    eascal.errors.InputError: .../DAT000001: not a CORSIKA particle file (it does not start with a run header)
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    parts, info, sources = [], [], []
    for path in map(Path, paths):
        thinning, events = _read_file(path)
        n_before = len(parts)
        for header, particles in events:
            u, v, delay, kind, weight, zenith = _shower(header, particles, thinning)
            if delay.size == 0:
                continue
            parts.append((u, v, delay, kind, weight))
            info.append((float(header["total_energy"]), int(header["particle_id"]), zenith))
            sources.append(f"{path}#{int(header['event_number'])}")
        if len(parts) == n_before:
            raise InputError("no ground particle in this CORSIKA file", file=path)
    if not parts:
        raise InputError("no CORSIKA file given")
    start = np.zeros(len(parts) + 1, dtype=np.int64)
    np.cumsum([p[0].size for p in parts], out=start[1:])
    columns = [np.concatenate([p[i] for p in parts]) for i in range(5)]
    energy, primary, zenith = (np.array(c) for c in zip(*info))
    return ShowerLibrary(start, *columns[:3], columns[3].astype(np.int8), columns[4],
                         energy, primary.astype(np.int64), zenith, tuple(sources))


def delay_profile(library: ShowerLibrary, edges=PROFILE_EDGES_M, *, quantile: float = 0.5,
                  particles: str = "charged") -> np.ndarray:
    """The ``quantile`` (median by default) of the particles' delays in bins
    of the distance to the axis, weighted by the thinning weights, over all
    showers of ``library``; nan for an empty bin.

    >>> lib = ShowerLibrary(np.array([0, 4]), np.array([1.0, 2.0, 10.0, 11.0]), np.zeros(4),
    ...                     np.array([0.0, 1.0, 5.0, 7.0]), np.zeros(4, np.int8), np.ones(4),
    ...                     np.array([1e5]), np.array([14]), np.zeros(1), ("f#1",))
    >>> delay_profile(lib, (0.0, 5.0, 20.0, 50.0)).tolist()
    [0.5, 6.0, nan]
    """
    lib = library.of_kinds(particles)
    r = lib.axis_distance_m
    out = np.full(len(edges) - 1, np.nan)
    for b in range(out.size):
        inside = (r >= edges[b]) & (r < edges[b + 1])
        if inside.any():
            out[b] = _weighted_quantile(lib.delay_ns[inside], lib.weight[inside], quantile)
    return out


def _weighted_quantile(values, weights, q):
    """The q-quantile of weighted values (midpoints of the weights' steps,
    the plain median's convention for unit weights)."""
    order = np.argsort(values, kind="stable")
    values, weights = values[order], weights[order]
    cum = np.cumsum(weights) - 0.5 * weights
    return float(np.interp(q * weights.sum(), cum, values))
