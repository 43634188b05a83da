"""Array presets: detector layouts *like* those of real EAS arrays.

Use these to try the calibration on an array of realistic size, granularity
and shape without the collaboration's survey files. Every layout here is an
**approximation built from a few public numbers** (detector counts,
spacings, dimensions, areas) quoted in the papers cited in each docstring;
none of them is a surveyed position list, the orientation with respect to
North is arbitrary, and every array is flat (z = 0). For a real analysis read
the experiment's own geometry with :func:`eascal.io.read_geometry`.

When to use what:

- ``"paper"`` / :func:`paper_grid`: the 10 × 10 units on 40 × 40 m² of
  He et al. (2007), Sec. 3.1; the array the paper's numbers refer to.
- ``"argo-ybj"`` / :func:`argo_ybj_like`: a full-coverage carpet of RPCs,
  read at pad, RPC or cluster granularity (15,600 pads in the central carpet).
- ``"km2a"`` / :func:`km2a_like`: a sparse km²-scale array, 5,216 detectors
  on a 15 m triangular grid; :func:`km2a_muon_like` for its muon detectors.
- ``"hawc"`` / :func:`hawc_like`: 300 densely packed large water tanks.
- ``"grapes3"`` / :func:`grapes3_like`: ~400 scintillators on an 8 m
  hexagonal grid.
- ``"hisparc"`` / :func:`hisparc_like`: a station of 2 or 4 scintillators
  (three on a 10 m triangle and one at its centre), the smallest arrays that
  calibrate.

:data:`PRESETS` maps each name to its builder and :func:`preset` builds one
by name; :data:`PRESET_SITES` gives the :class:`Site` of each.

Ids are unique, deterministic integers. The lattice presets number the
detectors row by row (south to north, west to east within a row) from
``first_id``, as :meth:`ArrayGeometry.square_grid` does; the ARGO-YBJ-like
carpet numbers them by cluster, RPC and pad (see :func:`argo_ybj_like`). The
origin is at (or within a few metres of) the centroid of every preset.
docs/arrays.md tabulates counts, spacings and areas against the public
numbers, and says which of those numbers could be checked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eascal.errors import InputError
from eascal.geometry import ArrayGeometry


# ---------------------------------------------------------------------- sites
@dataclass(frozen=True)
class Site:
    """Where an array is: geodetic latitude and longitude and altitude.

    Parameters
    ----------
    name : str
        Name of the site.
    latitude_deg : float
        Latitude, degrees North (negative South).
    longitude_deg : float
        Longitude, degrees East (negative West).
    altitude_m : float
        Altitude above sea level, metres.

    >>> PRESET_SITES["argo-ybj"]
    Site(name='Yangbajing', latitude_deg=30.11, longitude_deg=90.53, altitude_m=4300.0)
    """

    name: str
    latitude_deg: float
    longitude_deg: float
    altitude_m: float


#: ARGO-YBJ, Yangbajing Cosmic Ray Laboratory, Tibet: 30°06′38″ N,
#: 90°31′50″ E (rounded to 0.01°), 4300 m a.s.l. (ARGO-YBJ collaboration).
YANGBAJING = Site("Yangbajing", 30.11, 90.53, 4300.0)

#: LHAASO, Mt. Haizi, Daocheng, Sichuan, 4410 m a.s.l. (IHEP/CAS); the
#: latitude and longitude, 29.36° N, 100.14° E, are not checked against a
#: primary source (see docs/arrays.md).
HAIZISHAN = Site("Haizishan", 29.36, 100.14, 4410.0)

#: HAWC, Sierra Negra, Puebla, 18°59′41″ N, 97°18′31″ W, 4100 m a.s.l.
SIERRA_NEGRA = Site("Sierra Negra", 18.99, -97.31, 4100.0)

#: GRAPES-3, Ooty, Tamil Nadu, 11.4° N, 76.7° E, 2200 m a.s.l.
#: (Jhansi et al., JCAP 07 (2020) 024).
OOTY = Site("Ooty", 11.4, 76.7, 2200.0)


# ------------------------------------------------------------------ lattices
_SQRT3_2 = math.sqrt(3.0) / 2.0


def _check_count(n, what="n"):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"{what} must be a positive integer, not {n!r}")
    return int(n)


def _check_spacing(spacing, minimum=0.0, what="spacing"):
    try:
        s = float(spacing)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number of metres, not {spacing!r}") from None
    if not math.isfinite(s) or s <= minimum:
        raise InputError(f"{what} must be a finite number of metres above {minimum:g}, not {spacing!r}")
    return s


def _lattice(n_rings):
    """Integer coordinates (i, j) of a triangular lattice, |i|, |j| ≤ n_rings.

    The point (i, j) sits at (i + j/2, j·√3/2) lattice spacings: basis vectors
    at 0° and 60°, every point has six neighbours at one spacing.
    """
    k = np.arange(-n_rings, n_rings + 1, dtype=np.int64)
    i, j = np.meshgrid(k, k, indexing="ij")
    return i.ravel(), j.ravel()


def _orbit_key(i, j, order):
    """An exact integer label shared by the points of one orbit under the
    rotation by 360°/order about the origin (order 2 or 3; both rotations map
    the lattice onto itself).

    Taking whole orbits keeps the centroid of a selection at the origin.
    """
    if order == 2:
        images = [(i, j), (-i, -j)]
    else:  # 120°: (i, j) → (−i−j, i) → (j, −i−j)
        images = [(i, j), (-i - j, i), (j, -i - j)]
    # lexicographically smallest image, packed into one int64
    packed = np.stack([a * 1_000_003 + b for a, b in images])
    return packed.min(axis=0)


def _select(n, norm, i, j, order, boundary_norm):
    """Indices of the n lattice points of smallest ``norm``, whole orbits first.

    Ties in ``norm`` (one shell) are broken by orbit, so an incomplete outer
    shell is filled one symmetric orbit at a time.
    """
    if n > norm.size:
        raise InputError(f"{n} detectors do not fit in the lattice")
    key = _orbit_key(i, j, order)
    idx = np.lexsort((j, i, key, norm))[:n]
    # Every point with a smaller norm than the last taken must be in the
    # lattice patch, or the selection would be lopsided.
    assert norm[idx].max() < boundary_norm, "lattice patch too small"
    return idx


def _row_major(x, y):
    """Order points row by row: south to north, then west to east."""
    return np.lexsort((np.round(x, 6), np.round(y, 6)))


def _lattice_geometry(x, y, first_id):
    order = _row_major(x, y)
    ids = int(first_id) + np.arange(x.size, dtype=np.int64)
    return ArrayGeometry(ids, x[order], y[order])


def _triangular_disc(n, spacing, first_id):
    """The n points of a triangular lattice nearest its origin point."""
    rings = math.isqrt(n) + 3
    i, j = _lattice(rings)
    norm = i * i + i * j + j * j  # squared distance / spacing², exact
    edge = (np.abs(i) == rings) | (np.abs(j) == rings)
    idx = _select(n, norm, i, j, 3, norm[edge].min())
    x = (i[idx] + 0.5 * j[idx]) * spacing
    y = j[idx] * _SQRT3_2 * spacing
    return _lattice_geometry(x, y, first_id)


# --------------------------------------------------------------------- paper
def paper_grid() -> ArrayGeometry:
    """The array of He et al. (2007), Sec. 3.1: 10 × 10 units of 4 × 4 m² on
    40 × 40 m², ids 0–99 row by row.

    Site: none (the paper's array is abstract).

    >>> grid = paper_grid()
    >>> grid.n_detectors, grid.x[:3].tolist(), grid.centroid()     # 4 m apart, centred
    (100, [-18.0, -14.0, -10.0], (0.0, 0.0, 0.0))

    References
    ----------
    H.H. He, P. Bernardini, A.K. Calabrese Melcarne, S.Z. Chen,
    Astropart. Phys. 27 (2007) 528, arXiv:physics/0701291.
    """
    return ArrayGeometry.square_grid(10, side=40.0)


# ------------------------------------------------------------------ ARGO-YBJ
#: Cluster outline, metres: 6 RPCs side by side along x, 2 along y
#: ("764 × 572 cm²", argo.na.infn.it; "5.7 × 7.6 m²" in the papers).
ARGO_CLUSTER_SIZE_M = (7.64, 5.72)
#: RPCs per cluster along x and y (the 6 × 2 arrangement; RPC 126 × 285 cm²).
ARGO_RPCS_PER_CLUSTER = (6, 2)
#: Pads per RPC along x and y: 10 pads of 62 × 56 cm² (the 62 cm side
#: across the 126 cm width of the chamber, the 56 cm side along its length).
ARGO_PADS_PER_RPC = (2, 5)
#: Clusters of the central carpet along x and y: 10 × 13 = 130.
ARGO_CARPET_CLUSTERS = (10, 13)
#: Guard-ring clusters (288 RPCs).
ARGO_GUARD_CLUSTERS = 24
#: Outer extent of carpet plus guard ring, metres ("about 110 × 100 m²").
ARGO_TOTAL_EXTENT_M = (110.0, 100.0)

_ARGO_GRANULARITIES = ("pad", "rpc", "cluster")


def _argo_cluster_centres(guard_ring):
    cx, cy = ARGO_CLUSTER_SIZE_M
    nx, ny = ARGO_CARPET_CLUSTERS
    xs = (np.arange(nx) - (nx - 1) / 2.0) * cx
    ys = (np.arange(ny) - (ny - 1) / 2.0) * cy
    gx, gy = np.meshgrid(xs, ys, indexing="xy")  # row by row, south to north
    x, y = [gx.ravel()], [gy.ravel()]
    if guard_ring:
        # Schematic ring: 7 clusters along the south and north edges, 5 along
        # the west and east edges between them, evenly spread, their outer
        # edges on the 110 × 100 m² outline. Only the count (24) and the
        # outline are public numbers; the real positions differ.
        hx = ARGO_TOTAL_EXTENT_M[0] / 2.0 - cx / 2.0
        hy = ARGO_TOTAL_EXTENT_M[1] / 2.0 - cy / 2.0
        row = np.linspace(-hx, hx, 7)
        col = np.linspace(-hy, hy, 7)[1:-1]
        ring_x = np.concatenate([row, np.full(5, -hx), np.full(5, hx), row])
        ring_y = np.concatenate([np.full(7, -hy), col, col, np.full(7, hy)])
        assert ring_x.size == ARGO_GUARD_CLUSTERS
        order = _row_major(ring_x, ring_y)
        x.append(ring_x[order])
        y.append(ring_y[order])
    return np.concatenate(x), np.concatenate(y)


def _cell_offsets(size_x, size_y, nx, ny):
    """Centres of an nx × ny subdivision of a size_x × size_y rectangle
    centred on the origin, row by row."""
    xs = (np.arange(nx) + 0.5) * (size_x / nx) - size_x / 2.0
    ys = (np.arange(ny) + 0.5) * (size_y / ny) - size_y / 2.0
    gx, gy = np.meshgrid(xs, ys, indexing="xy")
    return gx.ravel(), gy.ravel()


def argo_ybj_like(granularity: str = "pad", guard_ring: bool = False) -> ArrayGeometry:
    """A carpet of RPCs like ARGO-YBJ's, read at pad, RPC or cluster level.

    The central carpet is 10 × 13 clusters, each of 12 RPCs in a 6 × 2
    arrangement (7.64 m along x, 5.72 m along y), each RPC read by 10 pads
    (2 along x, 5 along y). Clusters and chambers abut, so the carpet is
    76.4 m × 74.4 m (5,681 m²) and its pads form a regular 120 × 130 grid of
    0.637 m × 0.572 m pitch. The real carpet has small dead gaps between
    chambers and clusters (hence its quoted ~74 × 78 m² and 93 % active area);
    they are left out. The guard ring is schematic: 24 clusters of the same
    kind spread evenly along a 110 m × 100 m outline.

    Site: :data:`YANGBAJING` (4300 m).

    Parameters
    ----------
    granularity : {"pad", "rpc", "cluster"}
        Detectors at pad centres (15,600 in the carpet, 18,480 with the
        guard ring), at RPC centres (1,560; 1,848) or at cluster centres
        (130; 154).
    guard_ring : bool
        Add the 24 guard-ring clusters.

    Returns
    -------
    ArrayGeometry
        Clusters are numbered c = 0–129 in the carpet (row by row, south to
        north) and 130–153 in the ring. Ids are ``c`` for clusters,
        ``12 c + r`` for RPCs and ``120 c + 10 r + p`` for pads, with r the
        RPC within its cluster (0–11, row by row) and p the pad within its
        RPC (0–9, row by row). These are not the experiment's channel numbers.

    >>> [argo_ybj_like(g).n_detectors for g in ("pad", "rpc", "cluster")]
    [15600, 1560, 130]
    >>> argo_ybj_like("cluster", guard_ring=True).n_detectors
    154
    >>> pads = argo_ybj_like()
    >>> [round(float(np.diff(np.unique(v))[0]), 4) for v in (pads.x, pads.y)]   # pitch, m
    [0.6367, 0.572]

    References
    ----------
    G. Aielli et al. (ARGO-YBJ), NIM A 562 (2006) 92: layout and RPCs;
    130 clusters of 12 RPCs, 10 pads of 56 × 62 cm² per RPC.
    G. Aielli et al. (ARGO-YBJ), "The ARGO-YBJ experiment in Tibet",
    NIM A (2008) 7–13, doi:10.1016/j.nima.2008.01.019: central carpet of
    130 clusters, ~5,800 m², 93 % active, guard ring of 24 clusters.
    B. Bartoli et al. (ARGO-YBJ), arXiv:1504.01510: ~6,700 m² of RPCs in
    all, ~5,800 m² central carpet. ARGO-YBJ pages (argo.na.infn.it): cluster
    764 × 572 cm², RPC 126 × 285 cm², 1,560 + 288 = 1,848 RPCs, 18,480 pads.
    ARGO-YBJ proceedings: total area ~110 × 100 m², cluster 5.7 × 7.6 m²,
    pads 55.6 × 61.8 cm².
    """
    if granularity not in _ARGO_GRANULARITIES:
        raise InputError(f"granularity '{granularity}' is not one of "
                         + ", ".join(_ARGO_GRANULARITIES))
    cx, cy = _argo_cluster_centres(bool(guard_ring))
    clusters = np.arange(cx.size, dtype=np.int64)
    if granularity == "cluster":
        return ArrayGeometry(clusters, cx, cy)

    sx, sy = ARGO_CLUSTER_SIZE_M
    rx, ry = ARGO_RPCS_PER_CLUSTER
    rpc_dx, rpc_dy = _cell_offsets(sx, sy, rx, ry)
    n_rpc = rx * ry
    x = (cx[:, None] + rpc_dx[None, :]).ravel()
    y = (cy[:, None] + rpc_dy[None, :]).ravel()
    rpc_ids = (clusters[:, None] * n_rpc + np.arange(n_rpc)[None, :]).ravel()
    if granularity == "rpc":
        return ArrayGeometry(rpc_ids, x, y)

    px, py = ARGO_PADS_PER_RPC
    pad_dx, pad_dy = _cell_offsets(sx / rx, sy / ry, px, py)
    n_pad = px * py
    x = (x[:, None] + pad_dx[None, :]).ravel()
    y = (y[:, None] + pad_dy[None, :]).ravel()
    pad_ids = (rpc_ids[:, None] * n_pad + np.arange(n_pad)[None, :]).ravel()
    return ArrayGeometry(pad_ids, x, y)


# --------------------------------------------------------------- LHAASO-KM2A
def km2a_like(n_target: int = 5216, spacing: float = 15.0, *,
              first_id: int = 0) -> ArrayGeometry:
    """Electromagnetic detectors like LHAASO-KM2A's: a triangular grid
    clipped to a disc.

    The ``n_target`` points of a triangular grid of ``spacing`` nearest its
    central point, so the count is exactly ``n_target``; an incomplete outer
    shell is filled in 3-fold symmetric groups, which keeps the centroid
    within a fraction of a metre of the origin. With the defaults the disc has
    a radius of 570 m and a convex hull of 1.00 km².

    The real array is nearly circular but not a disc: its south-west part has
    another layout and its outskirts are sparser (the quoted 1.3 km² cannot be
    covered by 5,216 detectors 15 m apart, which tile only 1.02 km²). Neither
    is modelled here.

    Site: :data:`HAIZISHAN` (4410 m).

    Parameters
    ----------
    n_target : int
        Number of detectors (5,216 EDs in the full array).
    spacing : float
        Distance between neighbouring detectors, metres.
    first_id : int
        Id of the first detector; ids run row by row.

    Seven detectors are a centre and its six neighbours:

    >>> seven = km2a_like(7)
    >>> sorted(np.hypot(seven.x, seven.y).round(6).tolist())
    [0.0, 15.0, 15.0, 15.0, 15.0, 15.0, 15.0]
    >>> full = km2a_like()
    >>> full.n_detectors, round(float(np.hypot(full.x, full.y).max()))      # radius, m
    (5216, 570)

    References
    ----------
    X.-H. Ma et al. (LHAASO), "Chapter 1 LHAASO Instruments and Detector
    technology", Chin. Phys. C 46 (2022) 030001, doi:10.1088/1674-1137/ac3fa6:
    5,216 EDs of 1 m² on a 15 m triangular grid and 1,188 MDs on a 30 m
    grid, 1.3 km², 4410 m.
    F. Aharonian et al. (LHAASO), "Observation of the Crab Nebula with
    LHAASO-KM2A − a performance study", Chin. Phys. C (2021),
    doi:10.1088/1674-1137/abd01b, arXiv:2010.06205.
    H.H. He, "Design of the LHAASO detectors", Radiat. Detect. Technol.
    Methods (2018), doi:10.1007/s41605-018-0037-3: the design, 5,195 EDs and
    1,171 MDs over ~1 km².
    """
    n = _check_count(n_target, "n_target")
    s = _check_spacing(spacing)
    return _triangular_disc(n, s, first_id)


def km2a_muon_like(n_target: int = 1188, spacing: float = 30.0, *,
                   first_id: int = 0) -> ArrayGeometry:
    """Muon detectors like LHAASO-KM2A's: :func:`km2a_like` with 1,188
    detectors 30 m apart (a disc of 542 m radius, convex hull 0.89 km²).

    The 30 m grid is a sub-grid of the 15 m one, so every muon detector sits
    on an electromagnetic-detector position of :func:`km2a_like`; the real
    MDs (36 m² water Cherenkov tanks under soil) are placed beside EDs, not
    on them. Give a distinct ``first_id`` to combine both in one geometry.

    Site: :data:`HAIZISHAN` (4410 m).

    >>> muons = km2a_muon_like()
    >>> muons.n_detectors, round(float(np.hypot(muons.x, muons.y).max()))   # radius, m
    (1188, 542)

    References
    ----------
    As :func:`km2a_like`: 1,188 MDs on a 30 m grid (Ma et al. 2022).
    """
    n = _check_count(n_target, "n_target")
    s = _check_spacing(spacing)
    return _triangular_disc(n, s, first_id)


# ---------------------------------------------------------------------- HAWC
#: Diameter of a HAWC water Cherenkov tank, metres (7.3 m × 4.5 m tall).
HAWC_TANK_DIAMETER_M = 7.3
#: Public footprint of the 300-tank main array, m².
HAWC_FOOTPRINT_M2 = 22_000.0


def hawc_like(n: int = 300, spacing: float = 9.1, *, first_id: int = 0) -> ArrayGeometry:
    """Water Cherenkov tanks like HAWC's main array, packed in a square patch.

    The ``n`` points of a triangular (close-packed) grid of ``spacing``
    nearest the centre in the max(|x|, |y|) sense: a rough square, 153 m ×
    149 m with the tanks' own extent for the defaults. The default spacing,
    9.1 m centre to centre (1.8 m between tank walls), is not a published
    number: it is derived so that the footprint (convex hull of the tank
    discs) of 300 tanks of 7.3 m diameter is ~22,000 m² (22,200 m²; 57 % of
    it is water). The real array is an irregular close packing around the
    counting house, with a gap for access roads; that is not modelled.

    Site: :data:`SIERRA_NEGRA` (4100 m).

    Parameters
    ----------
    n : int
        Number of tanks (300 in the main array; the 345 small outrigger
        tanks are not included).
    spacing : float
        Centre-to-centre distance of neighbouring tanks, metres; at least the
        tank diameter, 7.3 m.
    first_id : int
        Id of the first tank; ids run row by row.

    >>> tanks = hawc_like()          # extent with the tanks' own 7.3 m: 153 m × 149 m
    >>> tanks.n_detectors, round(float(np.ptp(tanks.x)), 1), round(float(np.ptp(tanks.y)), 1)
    (300, 145.6, 141.9)
    >>> hawc_like(spacing=7.0)
    Traceback (most recent call last):
        ...
    eascal.errors.InputError: tanks of 7.3 m diameter would overlap at a spacing of 7 m

    References
    ----------
    A.U. Abeysekara et al. (HAWC), NIM A 1052 (2023) 168253: the main
    array, 300 WCDs of 7.3 m diameter over 22,000 m² at 4100 m.
    HAWC collaboration public pages (hawc-observatory.org; WIPAC): 300 tanks,
    7.3 m × 4.5 m, ~22,000 m².
    """
    n = _check_count(n)
    s = _check_spacing(spacing)
    if s < HAWC_TANK_DIAMETER_M:
        raise InputError(f"tanks of {HAWC_TANK_DIAMETER_M} m diameter would overlap "
                         f"at a spacing of {s:g} m")
    rings = math.isqrt(n) + 3
    i, j = _lattice(rings)
    # max(|x|, |y|) in spacings; exact ties only between equal |2i+j| or |j|
    norm = np.maximum(np.abs(2 * i + j) / 2.0, np.abs(j) * _SQRT3_2)
    edge = (np.abs(i) == rings) | (np.abs(j) == rings)
    idx = _select(n, norm, i, j, 2, norm[edge].min())
    x = (i[idx] + 0.5 * j[idx]) * s
    y = j[idx] * _SQRT3_2 * s
    return _lattice_geometry(x, y, first_id)


# ------------------------------------------------------------------ GRAPES-3
def grapes3_like(n: int = 400, spacing: float = 8.0, *, first_id: int = 0) -> ArrayGeometry:
    """Scintillators like GRAPES-3's: a hexagonal grid clipped to a hexagon.

    The ``n`` points of a triangular grid of ``spacing`` nearest the centre in
    hexagonal (ring) distance. A full hexagon of k rings holds 3k(k+1)+1
    detectors: 397 for k = 11 (corners 88 m from the centre); the default 400
    adds one 3-fold symmetric group of the 12th ring, so the centroid stays at
    the origin. Its convex hull is 21,900 m² (20,100 m² for the 397 of the
    full hexagon) and the 400 grid cells tile 22,200 m², below the quoted
    25,000 m²: a regular 8 m grid of 400 detectors
    cannot cover 25,000 m² (that would need 8.5 m), so the real layout is
    less regular or the public area is rounded; it is not reproduced.

    Site: :data:`OOTY` (2200 m).

    Parameters
    ----------
    n : int
        Number of detectors ("~400").
    spacing : float
        Distance between neighbouring detectors, metres.
    first_id : int
        Id of the first detector; ids run row by row.

    Two full rings, 3·2·3 + 1 = 19 detectors, have their corners 2 × 8 m out:

    >>> hexagon = grapes3_like(19)
    >>> round(float(np.hypot(hexagon.x, hexagon.y).max()), 9)
    16.0
    >>> default = grapes3_like()
    >>> default.n_detectors, round(float(np.hypot(*default.centroid()[:2])), 9)
    (400, 0.0)

    References
    ----------
    S.K. Gupta et al. (GRAPES-3), NIM A 540 (2005) 311: ~400 plastic
    scintillators of 1 m² on an 8 m hexagonal grid.
    V.B. Jhansi et al. (GRAPES-3), JCAP 07 (2020) 024 (arXiv:1911.04715):
    400 scintillators over 25,000 m², Ooty, 11.4° N, 76.7° E, 2200 m.
    """
    n = _check_count(n)
    s = _check_spacing(spacing)
    rings = math.isqrt(n) + 3
    i, j = _lattice(rings)
    norm = np.maximum(np.maximum(np.abs(i), np.abs(j)), np.abs(i + j))  # ring number
    edge = (np.abs(i) == rings) | (np.abs(j) == rings)
    idx = _select(n, norm, i, j, 3, norm[edge].min())
    x = (i[idx] + 0.5 * j[idx]) * s
    y = j[idx] * _SQRT3_2 * s
    return _lattice_geometry(x, y, first_id)


def hisparc_like(n: int = 4, side: float = 10.0, *, first_id: int = 1) -> ArrayGeometry:
    """A station like HiSPARC's: scintillators a few metres apart.

    ``n`` = 4: three detectors on the corners of an equilateral triangle of
    side ``side`` and one at its centre, in HiSPARC's order (1 at the apex,
    2 at the centre, 3 and 4 at the base); ``n`` = 2: two detectors ``side``
    apart on the x axis (a two-detector station). Other ``n`` up to 10, not
    HiSPARC layouts, extend the shape to test small arrays: n − 1 detectors
    evenly on the triangle's circumcircle (radius side/√3) and one at the
    centre (n = 3: the triangle alone). The origin is the centre.

    References
    ----------
    sapphire (HiSPARC's analysis package) 3.1, ``sapphire.clusters.Station``:
    the standard station's detectors at (0, a√3), (0, a√3/3), (−a, 0),
    (a, 0) with a = 5 m, and ``BaseCluster._add_station``'s two-detector
    example at (±5, 0).

    >>> g = hisparc_like()
    >>> g.n_detectors, np.round(np.hypot(g.x, g.y), 3).tolist()
    (4, [5.774, 0.0, 5.774, 5.774])
    >>> hisparc_like(2).x.tolist()
    [-5.0, 5.0]
    """
    n = _check_count(n)
    s = _check_spacing(side, what="side")
    if not 2 <= n <= 10:
        raise InputError(f"hisparc_like: n = {n}; a station has 2 to 10 detectors")
    radius = s / math.sqrt(3.0)
    if n == 2:
        x, y = np.array([-0.5 * s, 0.5 * s]), np.zeros(2)
    elif n == 4:
        x = np.array([0.0, 0.0, -0.5 * s, 0.5 * s])
        y = np.array([radius, 0.0, -0.5 * radius, -0.5 * radius])
    else:
        ring = n if n == 3 else n - 1
        angle = np.pi / 2 + 2 * np.pi * np.arange(ring) / ring
        x, y = radius * np.cos(angle), radius * np.sin(angle)
        if n > 3:
            x, y = np.append(x, 0.0), np.append(y, 0.0)
    return ArrayGeometry(np.arange(first_id, first_id + n), x, y)


# ------------------------------------------------------------------- presets
#: Builders of the presets by name; each returns an :class:`ArrayGeometry`.
PRESETS = {
    "paper": paper_grid,
    "argo-ybj": argo_ybj_like,
    "km2a": km2a_like,
    "hawc": hawc_like,
    "grapes3": grapes3_like,
    "hisparc": hisparc_like,
}

#: Site of each preset (None for the paper's abstract array and for HiSPARC,
#: whose stations are spread over many sites).
PRESET_SITES = {
    "paper": None,
    "argo-ybj": YANGBAJING,
    "km2a": HAIZISHAN,
    "hawc": SIERRA_NEGRA,
    "grapes3": OOTY,
    "hisparc": None,
}


def preset(name: str, **options) -> ArrayGeometry:
    """Build the preset array ``name`` (a key of :data:`PRESETS`).

    Parameters
    ----------
    name : str
        "paper", "argo-ybj", "km2a", "hawc", "grapes3" or "hisparc".
    **options
        Passed to the builder, e.g. ``preset("argo-ybj", granularity="rpc")``.

    Raises
    ------
    InputError
        For an unknown name, listing the valid ones.

    >>> preset("argo-ybj", granularity="cluster").n_detectors
    130
    >>> preset("lhaaso")
    Traceback (most recent call last):
        ...
    eascal.errors.InputError: unknown array preset 'lhaaso'; valid presets: paper, argo-ybj, km2a, hawc, grapes3, hisparc
    """
    try:
        builder = PRESETS[name]
    except (KeyError, TypeError):
        raise InputError(f"unknown array preset {name!r}; valid presets: "
                         + ", ".join(PRESETS)) from None
    return builder(**options)
