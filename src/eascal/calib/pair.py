"""Two-detector stations: the relative offset from the mean time difference.

No plane can be fitted to two hits, but the CP condition still holds on
the one baseline r_kj = r_k − r_j. An event that hits both detectors gives
Δt = t_k − t_j = (Δ_k − Δ_j) − u·r_kj/c (docs/conventions.md §1), so over
the events

    Δ_k − Δ_j = ⟨Δt⟩ + (L x_kj + M y_kj + ⟨n⟩ z_kj)/c,

with (L, M) = (0, 0) for a uniform true azimuth or the given
``premodulation``, and ⟨n⟩ = ⟨cosθ⟩ of the default zenith law
(:class:`eascal.physics.zenith.ZenithLaw`, cos⁶θ: 7/8) for the height
difference (sapphire's method takes n = 1). The error is std(Δt)/√N, the
whole error of the pair (its CP term; there are no fit residuals). Events
whose Δt lies further from the median than the light time of the baseline
plus :data:`PAIR_WINDOW_SIGMA` robust standard deviations (noise, a late
hit microseconds off) are left out: a symmetric cut, which keeps the mean
of a symmetric distribution.

:func:`pair_of` says when :func:`eascal.calib.calibrate` takes this route
(a 2-detector geometry, or only two detectors with ``min_hits`` hits);
:func:`pair_calibration` gives the usual :class:`CalibrationResult`.
"""

from __future__ import annotations

import numpy as np

from eascal.calib.config import CalibrationConfig
from eascal.calib.result import CalibrationResult
from eascal.errors import InputError
from eascal.frame import C_M_PER_NS
from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.reco.moments import DirectionMoments
from eascal.reco.selection import STATUS_NAMES

#: Half-width of the window of Δt about its median, beyond the baseline's
#: light time, in robust standard deviations (1.4826 × MAD).
PAIR_WINDOW_SIGMA = 10.0


def pair_of(hits, geometry: ArrayGeometry, config: CalibrationConfig):
    """The indices (j, k) of the two detectors to calibrate as a pair, or
    None for the plane-fit calibration: a 2-detector geometry, or hits in
    memory with exactly two detectors of ``min_hits`` hits or more.

    >>> from eascal.arrays import hisparc_like
    >>> hits = Hits.from_rows([0, 0, 1, 1], [0, 1, 0, 1], [0.0, 1.0, 0.0, 1.0], n_detectors=4)
    >>> pair_of(hits, hisparc_like(2), CalibrationConfig()), pair_of(hits, hisparc_like(4), CalibrationConfig(min_hits=2))
    ((0, 1), (0, 1))
    """
    if geometry.n_detectors == 2:
        return 0, 1
    if not isinstance(hits, Hits):
        return None
    from eascal.kernels.counts import detector_hit_counts

    counts, outside = detector_hit_counts(hits.detector_index, geometry.n_detectors)
    if outside:  # not for this geometry: as np.bincount has it (the source's check says why)
        counts = np.bincount(hits.detector_index, minlength=geometry.n_detectors)
    usable = np.flatnonzero(counts >= config.min_hits)
    return (int(usable[0]), int(usable[1])) if usable.size == 2 else None


def mean_cos_zenith(law=None) -> float:
    """⟨cosθ⟩ of a zenith law (default: :class:`~eascal.physics.zenith.ZenithLaw`()).

    >>> round(mean_cos_zenith(), 6)          # cos⁶θ on [0, π/2]: (p + 1)/(p + 2)
    0.875
    """
    from eascal.physics.zenith import ZenithLaw

    law = ZenithLaw() if law is None else law
    theta = np.linspace(0.0, law.theta_max, 20_001)
    pdf = law.pdf(theta)
    return float(np.trapezoid(pdf * np.cos(theta), theta) / np.trapezoid(pdf, theta))


def pair_samples(hits: Hits, j: int, k: int) -> np.ndarray:
    """Δt = t_k − t_j of the events of ``hits`` that hit both detectors (the
    first hit of each: a front's earliest particle), in event order.

    >>> hits = Hits.from_rows([0, 0, 1, 2, 2], [0, 1, 0, 1, 0], [0.0, -8.0, 0.0, 12.0, 5.0],
    ...                       n_detectors=2)
    >>> pair_samples(hits, 0, 1).tolist()
    [-8.0, 7.0]
    """
    event = np.repeat(np.arange(hits.n_events), np.diff(hits.event_offsets))
    t = np.full((2, hits.n_events), np.nan)
    for row, d in enumerate((j, k)):
        mine = hits.detector_index == d
        order = np.flatnonzero(mine)[::-1]
        t[row, event[order]] = hits.time_ns[order]
    return (t[1] - t[0])[np.isfinite(t[0]) & np.isfinite(t[1])]


def pair_difference(dt: np.ndarray, geometry: ArrayGeometry, j: int, k: int,
                    premodulation=(0.0, 0.0)) -> tuple[float, float, int]:
    """Δ_k − Δ_j, its error and the number of events used from the samples
    ``dt`` of :func:`pair_samples` (see the module docstring).

    Two detectors 10 m apart on x, detector k 2 ns late, showers with
    l = ±0.3 (⟨l⟩ = 0): Δt = 2 ∓ 10 ns.

    >>> from eascal.arrays import hisparc_like
    >>> hits = Hits.from_rows([0, 0, 1, 1], [0, 1, 0, 1], [0.0, -8.0, 0.0, 12.0], n_detectors=2)
    >>> dt = pair_samples(hits, 0, 1)
    >>> [round(v, 3) for v in pair_difference(dt, hisparc_like(2), 0, 1)]
    [2.0, 10.0, 2]
    """
    if dt.size < 2:
        raise InputError(f"detectors {int(geometry.detector_id[j])} and "
                         f"{int(geometry.detector_id[k])} share fewer than 2 events")
    dx, dy, dz = (geometry.x[k] - geometry.x[j], geometry.y[k] - geometry.y[j],
                  geometry.z[k] - geometry.z[j])
    median = float(np.median(dt))
    spread = 1.4826 * float(np.median(np.abs(dt - median)))
    light = np.sqrt(dx * dx + dy * dy + dz * dz) / C_M_PER_NS
    dt = dt[np.abs(dt - median) <= light + PAIR_WINDOW_SIGMA * spread]
    big_l, big_m = premodulation
    n_mean = mean_cos_zenith() if dz != 0.0 else 0.0
    delta = float(dt.mean() + (big_l * dx + big_m * dy + n_mean * dz) / C_M_PER_NS)
    return delta, float(dt.std(ddof=1) / np.sqrt(dt.size)), int(dt.size)


def pair_chunks(source):
    """The hits of a two-detector calibration as chunks of whole events: the
    Hits themselves (or a MemorySource's), or one read of a streamed
    source's dataset (:class:`eascal.sources.ParquetSource`): the pair keeps
    only Δt, 8 bytes an event, never the hits."""
    hits = getattr(source, "hits", source)            # a MemorySource holds its Hits
    if isinstance(hits, Hits):
        return iter((hits,))
    chunks = getattr(source, "chunks", None)
    if chunks is None:
        raise InputError("a two-detector calibration reads its hits in one process: leave out "
                         "--workers and --scheduler")
    return (chunk for _, chunk in chunks())


def pair_plane(geometry: ArrayGeometry, j: int, k: int, delta: float, error: float) -> dict:
    """The ``characteristic_plane`` of a pair: of the planes a x + b y that
    the offsets' difference implies on the baseline (Δ_k − Δ_j =
    −(a, b)·r_kj/c, the sign of Eq. 4's l' = l + a), the one along it, with
    the errors of its two components; and the difference itself.

    >>> from eascal.arrays import hisparc_like
    >>> cp = pair_plane(hisparc_like(2), 0, 1, 1.0, 0.1)      # 1 ns over 10 m along x
    >>> round(cp["a"], 5), cp["b"], round(cp["sigma_a"], 6)
    (-0.02998, 0.0, 0.002998)
    """
    from eascal.calib.cp import plane_angles

    dx, dy = geometry.x[k] - geometry.x[j], geometry.y[k] - geometry.y[j]
    scale = -C_M_PER_NS / (dx * dx + dy * dy)
    a, b = float(scale * delta * dx), float(scale * delta * dy)
    theta0, phi0 = plane_angles(a, b)
    return {"a": a, "b": b, "sigma_a": float(abs(scale * dx) * error),
            "sigma_b": float(abs(scale * dy) * error), "theta0_rad": theta0, "phi0_rad": phi0,
            "pair_difference_ns": delta, "sigma_pair_difference_ns": error}


def pair_calibration(hits: Hits, geometry: ArrayGeometry, config: CalibrationConfig,
                     pair: tuple[int, int]) -> CalibrationResult:
    """The calibration of a two-detector station (or of the only two usable
    detectors) as a :class:`CalibrationResult`: offsets in the gauge of
    ``config`` (mean 0, or the reference detector 0), their errors (all CP
    term), the floor; the other detectors 'no_hits' or 'too_few_hits'.

    >>> from eascal import SimulationConfig, simulate
    >>> from eascal.arrays import hisparc_like
    >>> g = hisparc_like(2)
    >>> sim = simulate(g, SimulationConfig(n_events=20_000, jitter_ns=1.0, hit_probability=0.8, seed=1))
    >>> r = pair_calibration(sim.hits, g, CalibrationConfig(), (0, 1))
    >>> true = sim.true_offsets_ns - sim.true_offsets_ns.mean()
    >>> bool(abs(r.offsets_ns[1] - true[1]) < 4 * r.sigma_ns[1]), round(r.floor_ns, 3)
    (True, 0.05)
    """
    if config.premodulation == "auto":
        raise InputError("premodulation 'auto' needs fitted directions: a two-detector "
                         "station takes 'none' or given L,M")
    j, k = pair
    nd = geometry.n_detectors
    samples, counts, n_total = [], np.zeros(nd, dtype=np.int64), 0
    for chunk in pair_chunks(hits):
        samples.append(pair_samples(chunk, j, k))
        counts += np.bincount(chunk.detector_index, minlength=nd)
        n_total += chunk.n_events
    premodulation = config.premodulation if isinstance(config.premodulation, tuple) else (0.0, 0.0)
    delta, error, n_events = pair_difference(np.concatenate(samples), geometry, j, k,
                                             premodulation)
    status = np.where(counts == 0, "no_hits", "too_few_hits").astype(object)
    status[[j, k]] = "ok"
    health = [{"detector_id": int(geometry.detector_id[d]), "reason": str(status[d]),
               "value": int(counts[d])} for d in range(nd) if d not in pair]
    offsets, sigma = np.full(nd, np.nan), np.full(nd, np.nan)
    ref = config.reference_detector
    if ref is None:
        offsets[[j, k]], sigma[[j, k]] = (-0.5 * delta, 0.5 * delta), 0.5 * error
    else:
        match = np.flatnonzero(geometry.detector_id == ref)
        if match.size == 0 or match[0] not in pair:
            raise InputError(f"reference detector {ref} is not one of the pair calibrated")
        other = k if match[0] == j else j
        offsets[[match[0], other]] = 0.0, (delta if other == k else -delta)
        sigma[[match[0], other]] = 0.0, error
    moments = DirectionMoments.of(np.full(n_total, STATUS_NAMES.index("too_few_hits"),
                                          dtype=np.int8),
                                  np.full(n_total, np.nan), np.full(n_total, np.nan),
                                  config.premodulation_shape)
    event_counts = {"total": n_total, "fitted": 0,
                    "skipped_too_few_hits": n_total, "pair": n_events}
    cp = pair_plane(geometry, j, k, delta, error)
    pm = {"mode": config.premodulation if isinstance(config.premodulation, str) else "given",
          "shape": config.premodulation_shape, "L": premodulation[0], "M": premodulation[1]}
    used = np.zeros(nd, dtype=bool)
    used[[j, k]] = True
    # Per-event directions as a calibration in memory has them: none fitted.
    no_direction, no_fit = np.full(n_total, np.nan), np.zeros(n_total, dtype=bool)
    return CalibrationResult(
        geometry=geometry, offsets_ns=offsets, sigma_ns=sigma, sigma_cp_ns=sigma.copy(),
        sigma_residual_ns=np.where(used, 0.0, np.nan), n_hits=np.where(used, n_events, 0),
        residual_rms_ns=np.full(nd, np.nan), rejected_hits=np.zeros(nd, dtype=np.int64),
        health=health, status=status.astype(str), characteristic_plane=cp, premodulation=pm,
        harmonics_before=[], harmonics_after=[], harmonics_after_cp_step=None, passes=1,
        converged=True, max_change_ns=[], event_counts=event_counts, config=config,
        moments_before=moments, moments_after=moments,
        **{f"{name}_{when}": values for when in ("before", "after")
           for name, values in (("l", no_direction), ("m", no_direction), ("ok", no_fit))})
