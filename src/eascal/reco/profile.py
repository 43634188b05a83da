"""The front profile: the mean delay of the shower front behind the plane vs the distance to the axis.

Model (docs/method.md, "Front profile"): t_j = t0 − u·r_j/c + P_b(ρ_j) + Δ_j,
ρ_j the distance of detector j from the shower axis in the shower plane,
P_b piecewise linear on fixed nodes ρ_0 = 0 < ρ_1 < … < ρ_{K−1} and constant
beyond the last, one profile per band b of zenith (sec θ). Its gauge is
P_b(0) = 0: a constant delay of every detector is t0's, so the profile is the
delay behind the front's arrival on the axis.

:class:`FrontProfile` holds a profile (given, read from a CSV, or learned by
:mod:`eascal.calib.profile`); :func:`write_profile_csv` and
:func:`read_profile_csv` save and load it. :func:`profile_nodes` places the
nodes of a learned profile from the array, :data:`FINE_SEC_EDGES` are the
zenith bands whose sums the learning merges.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eascal.errors import InputError

#: The CSV columns of a saved profile, one row per band and node.
PROFILE_COLUMNS = ("band", "cos_lo", "cos_hi", "size_lo", "size_hi", "rho_m", "delay_ns",
                   "error_ns")
#: Interior sec θ edges of the fine zenith bands whose normal equations a
#: learning pass sums; the bands of a learned profile are runs of them.
FINE_SEC_EDGES = (1.04, 1.08, 1.14, 1.22, 1.33, 1.5, 1.8)
#: Ratio of successive nodes of a learned profile (log-spaced from the
#: detector spacing to the array's size).
NODE_RATIO = 1.5


@dataclass(frozen=True, eq=False)
class FrontProfile:
    """A front profile P_b(ρ) on nodes, per zenith band.

    Parameters
    ----------
    nodes_m : array_like
        ρ_k, m: K ≥ 2 ascending nodes, the first 0.
    delay_ns : array_like
        P_b(ρ_k), ns, shape (bands, K); P_b(0) = 0 (the gauge).
    error_ns : array_like, optional
        Statistical errors of ``delay_ns`` (NaN: unknown); default NaN.
    sec_edges : array_like
        The interior band edges in sec θ, ascending (bands − 1 of them).
    learning : bool
        A calibration pass with it also sums the normal equations of its
        change (:mod:`eascal.calib.profile`).
    quad_mode : tuple
        With ``learning``: (c_x, c_y, 1/S²) of the offsets' mode
        q_j = |r_j − c|²/S² that those equations also carry, the box of the
        direction–core sums' cores and, with learned hit weights, the
        variance table of the weights (``Selection.profile_quad``:
        eascal.kernels.profile.PROFILE_QUAD_SIZE).

    Examples
    --------
    >>> p = FrontProfile([0.0, 10.0, 40.0], [[0.0, 1.0, 4.0]])
    >>> p.n_bands, float(p.delay_at(25.0, 1.0)), float(p.delay_at(100.0, 1.0))
    (1, 2.5, 4.0)
    >>> p.cos_bounds()
    [(0.0, 1.0)]
    """

    nodes_m: np.ndarray
    delay_ns: np.ndarray
    error_ns: np.ndarray | None = None
    sec_edges: np.ndarray = ()
    learning: bool = False
    quad_mode: tuple = ()

    def __post_init__(self):
        nodes = np.asarray(self.nodes_m, dtype=np.float64).ravel()
        delay = np.atleast_2d(np.asarray(self.delay_ns, dtype=np.float64))
        edges = np.asarray(self.sec_edges, dtype=np.float64).ravel()
        error = (np.full(delay.shape, np.nan) if self.error_ns is None
                 else np.atleast_2d(np.asarray(self.error_ns, dtype=np.float64)))
        checks = [
            (nodes.size >= 2 and nodes[0] == 0.0 and bool(np.all(np.diff(nodes) > 0))
             and bool(np.all(np.isfinite(nodes))),
             "the profile's nodes must start at 0 and increase (at least 2)"),
            (delay.ndim == 2 and delay.shape[1] == nodes.size and bool(np.all(np.isfinite(delay))),
             "the profile's delays must be finite, one row of len(nodes) per band"),
            (error.shape == delay.shape, "the profile's errors must have the delays' shape"),
            (edges.size == delay.shape[0] - 1 and bool(np.all(edges > 1.0))
             and bool(np.all(np.diff(edges) > 0)),
             "the band edges must be bands − 1 ascending values of sec θ > 1"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)
        for name, value in (("nodes_m", nodes), ("delay_ns", delay), ("error_ns", error),
                            ("sec_edges", edges)):
            object.__setattr__(self, name, value)

    @property
    def n_bands(self) -> int:
        return int(self.delay_ns.shape[0])

    def cos_bounds(self) -> list[tuple[float, float]]:
        """(cos_lo, cos_hi) of each band, the most vertical first."""
        cos = np.concatenate([[1.0], 1.0 / self.sec_edges, [0.0]])
        return [(float(cos[b + 1]), float(cos[b])) for b in range(self.n_bands)]

    def delay_at(self, rho_m, cos_theta) -> np.ndarray:
        """P_b(ρ) at distances ``rho_m`` in the band of ``cos_theta``
        (constant beyond the last node)."""
        band = int(np.searchsorted(self.sec_edges, 1.0 / cos_theta, side="right"))
        return np.interp(rho_m, self.nodes_m, self.delay_ns[band])

    def kernel_fields(self) -> dict:
        """The fields of :class:`eascal.kernels.records.Selection` it sets."""
        return {"profile_nodes": np.ascontiguousarray(self.nodes_m),
                "profile_sec": np.ascontiguousarray(self.sec_edges),
                "profile_values": np.ascontiguousarray(self.delay_ns),
                "profile_quad": np.array(self.quad_mode if self.learning else (),
                                         dtype=np.float64)}

    def to_dict(self) -> dict:
        """The profile as the summary JSON holds it (NaN errors as None).

        >>> FrontProfile([0.0, 10.0], [[0.0, 1.0]], [[0.0, 0.1]]).to_dict()["bands"][0]["delay_ns"]
        [0.0, 1.0]
        """
        def clean(values):
            return [None if not np.isfinite(v) else float(v) for v in values]

        return {"gauge": "P(0) = 0", "nodes_m": clean(self.nodes_m),
                "bands": [{"cos_lo": lo, "cos_hi": hi, "delay_ns": clean(self.delay_ns[b]),
                           "error_ns": clean(self.error_ns[b])}
                          for b, (lo, hi) in enumerate(self.cos_bounds())]}


def no_profile_fields() -> dict:
    """The Selection fields of no profile (a plane or a cone).

    >>> [v.shape for v in no_profile_fields().values()]
    [(0,), (0,), (0, 0), (0,)]
    """
    return {"profile_nodes": np.empty(0), "profile_sec": np.empty(0),
            "profile_values": np.empty((0, 0)), "profile_quad": np.empty(0)}


def profile_nodes(geometry, used=None) -> np.ndarray:
    """Nodes of a learned profile: 0, then log-spaced by :data:`NODE_RATIO`
    from the median nearest-neighbour distance of the (used) detectors to
    the first node at or beyond the array's diagonal.

    >>> from eascal.geometry import ArrayGeometry
    >>> profile_nodes(ArrayGeometry.square_grid(10, side=150.0)).round(1).tolist()  # 15 m apart
    [0.0, 15.0, 22.5, 33.8, 50.6, 75.9, 113.9, 170.9, 256.3]
    """
    used = np.ones(geometry.n_detectors, bool) if used is None else np.asarray(used, bool)
    xy = np.column_stack([geometry.x[used], geometry.y[used]])
    if len(xy) < 2:
        raise InputError("a front profile needs at least 2 detectors")
    try:
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(xy).query(xy, k=2)
        nearest = dist[:, 1]
    except ImportError:  # pragma: no cover - scipy comes with the dependencies
        d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        np.fill_diagonal(d, np.inf)
        nearest = d.min(axis=1)
    spacing = float(np.median(nearest))
    size = float(np.hypot(np.ptp(xy[:, 0]), np.ptp(xy[:, 1])))
    n = max(1, int(np.ceil(np.log(max(size, spacing) / spacing) / np.log(NODE_RATIO) - 1e-9)) + 1)
    return np.concatenate([[0.0], spacing * NODE_RATIO ** np.arange(n)])


def profile_csv_text(profile: FrontProfile) -> str:
    """The CSV text of ``profile``: :data:`PROFILE_COLUMNS`, one row per band
    and node (no shower-size bands: size_lo = 0, size_hi = inf).

    >>> profile_csv_text(FrontProfile([0.0, 10.0], [[0.0, 1.5]])).splitlines()[0]
    'band,cos_lo,cos_hi,size_lo,size_hi,rho_m,delay_ns,error_ns'
    """
    lines = [",".join(PROFILE_COLUMNS)]
    for b, (lo, hi) in enumerate(profile.cos_bounds()):
        for rho, delay, error in zip(profile.nodes_m, profile.delay_ns[b], profile.error_ns[b]):
            lines.append(f"{b},{lo:.17g},{hi:.17g},0,inf,{rho:.17g},{delay:.17g},{error:.17g}")
    return "\n".join(lines) + "\n"


def write_profile_csv(profile: FrontProfile, path) -> None:
    """Save ``profile`` as the CSV of :func:`profile_csv_text`, atomically.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = Path(d) / "p.csv"
    ...     write_profile_csv(FrontProfile([0.0, 10.0], [[0.0, 1.5]], [[0.0, 0.1]]), p)
    ...     print(p.read_text().splitlines()[2])
    ...     read_profile_csv(p).delay_ns.tolist()
    0,0,1,0,inf,10,1.5,0.1
    [[0.0, 1.5]]
    """
    from eascal.io.atomic import atomic_output

    with atomic_output(path) as temp:
        Path(temp).write_text(profile_csv_text(profile))


def read_profile_csv(path) -> FrontProfile:
    """The profile saved by :func:`write_profile_csv`; any defect is one
    InputError naming the file (and the column and row).

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = Path(d) / "p.csv"
    ...     _ = p.write_text("band,rho_m\\n0,0\\n")
    ...     read_profile_csv(p)
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: ...p.csv, column 'cos_lo': missing column (header is 'band,rho_m', expected 'band,cos_lo,cos_hi,size_lo,size_hi,rho_m,delay_ns,error_ns')
    """
    from eascal.io.csvfiles import CsvReader, parse_int

    path = Path(path)
    expected = ",".join(PROFILE_COLUMNS)
    bands: dict[int, list] = {}
    with CsvReader(path, PROFILE_COLUMNS, expected) as reader:
        col = reader.columns
        for row, cells in reader.rows():
            band = parse_int(cells[col["band"]], file=path, column="band", row=row)
            values = {}
            for name in PROFILE_COLUMNS[1:]:
                text = cells[col[name]]
                try:
                    values[name] = float(text)
                except ValueError:
                    raise InputError(f"'{text}' is not a number", file=path, column=name,
                                     row=row) from None
            for name in ("cos_lo", "cos_hi", "rho_m", "delay_ns"):
                if not np.isfinite(values[name]):
                    raise InputError(f"'{cells[col[name]]}' is not a finite number", file=path,
                                     column=name, row=row)
            if values["size_lo"] != 0 or values["size_hi"] != np.inf:
                raise InputError("shower-size bands are not supported (size_lo must be 0 and "
                                 "size_hi inf)", file=path, column="size_lo", row=row)
            bands.setdefault(band, []).append((row, values))
    if not bands:
        raise InputError("no data rows after the header", file=path)
    if sorted(bands) != list(range(len(bands))):
        raise InputError(f"the bands must be numbered 0 … {len(bands) - 1}", file=path,
                         column="band")
    nodes = np.array([v["rho_m"] for _, v in bands[0]])
    delay, error, cos = [], [], []
    for b in range(len(bands)):
        rows = bands[b]
        rho = np.array([v["rho_m"] for _, v in rows])
        if rho.shape != nodes.shape or not np.array_equal(rho, nodes):
            raise InputError(f"band {b} has other nodes (rho_m) than band 0", file=path,
                             column="rho_m", row=rows[0][0])
        lo = {v["cos_lo"] for _, v in rows}
        hi = {v["cos_hi"] for _, v in rows}
        if len(lo) != 1 or len(hi) != 1:
            raise InputError(f"band {b} has more than one cos_lo or cos_hi", file=path,
                             column="cos_lo", row=rows[0][0])
        cos.append((lo.pop(), hi.pop()))
        delay.append([v["delay_ns"] for _, v in rows])
        error.append([v["error_ns"] for _, v in rows])
    chained = all(abs(cos[b][0] - cos[b + 1][1]) < 1e-12 for b in range(len(cos) - 1))
    if abs(cos[0][1] - 1.0) > 1e-12 or abs(cos[-1][0]) > 1e-12 or not chained:
        raise InputError("the bands must tile cos θ from 1 (band 0) down to 0 without gaps",
                         file=path, column="cos_lo")
    try:
        return FrontProfile(nodes, delay, error, [1.0 / c[0] for c in cos[:-1]])
    except InputError as err:
        raise InputError(err.reason, file=path) from None
