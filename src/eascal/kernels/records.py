"""Typed records of the kernels' arguments and results.

numba passes a namedtuple of arrays and scalars to a kernel as one value, a
struct of its fields: a kernel reads ``hits.time_ns`` or
``selection.reject_k`` as cheaply as a loose argument, without the offsets
and the hard-coded size of a packed float array. Each record is built in one
place:

- the fits: :class:`EventHits` and :class:`Detectors` by the pass kernels
  from the arrays their callers give (:mod:`eascal.kernels.passes`,
  :mod:`eascal.kernels.solver`), :class:`Selection` by
  ``EventSelection.kernel_array``; a fit returns an :class:`EventFit`; a
  calibration pass fills :class:`PassSums`, the solver's also
  :class:`OperatorSums`;
- the simulator (eascal.sim.simulation): :class:`DirectionLaw`,
  :class:`SimulatedDetectors`, and for the shower realism
  :class:`ShowerModel` and :class:`Quadtree`, filling :class:`ShowerHits`
  and :class:`ShowerTruth`.

The records are flat, scalars and arrays only: numba's parallel loops
cannot take a record nested in another one. No parallel loop (``prange``)
body writes to an array it reaches through a record: numba miscompiles such
writes (lost or misplaced; numba issues 5872, 7135 and 10338, open in
0.68.1), so a parallel kernel writes in its loop only to the arrays it was
given, or hands its records to a function that is not inlined, one per
block of events, which writes. Reading a record's arrays in the loop body
is safe (the same memory) but costs a reference count per read, so a cheap
loop takes the fields it needs once, before it starts. A field keeps its
type: a float field given a Python int would compile a second
specialisation of every kernel, so the builders convert. Units are those of
docs/conventions.md §1 (m, ns).

>>> Detectors._fields
('x', 'y', 'z', 'offsets', 'used')
"""

from typing import NamedTuple

import numpy as np


class EventHits(NamedTuple):
    """The hits of the events of a pass, as the fits read them.

    The hits of event e are the rows ``event_offsets[e]:event_offsets[e + 1]``
    (eascal.hits.Hits).
    """

    event_offsets: np.ndarray   # int64, n_events + 1
    detector_index: np.ndarray  # int32, per hit
    time_ns: np.ndarray         # float64, per hit
    weight: np.ndarray          # float64 per hit, or size 0: unit weights
    charge: np.ndarray          # float64 per hit (particle counts), or size 0: none
    cores: np.ndarray           # float64 (n_events, 2) given cores, or no rows: none


class Detectors(NamedTuple):
    """The detectors as the fits read them: positions (m), the offsets Δ̂
    (ns) subtracted from their times, and which of them the fits use."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    offsets: np.ndarray
    used: np.ndarray            # bool


class Selection(NamedTuple):
    """Hit rejection, event cuts and front model of every fit
    (eascal.reco.selection.EventSelection, whose ``kernel_array`` builds it):
    the NKG lateral distribution of the LDF core fit (eascal.kernels.ldf) and
    the front thickness, the mean first-particle delay τ(ρ)/k with
    τ(ρ) = τ0 (1 + ρ/r_τ)^b (eascal.kernels.front), included."""

    reject_k: float             # k of the k·σ hit rejection (≤ 0: no rejection)
    reject_iterations: int      # largest number of rejection rounds
    min_hits: int               # fewest hits left after rejection
    max_chi2_ndf: float         # largest χ²/ndf (inf: no cut)
    sigma_t: float              # time resolution (ns) that makes χ² dimensionless
    cos_min: float              # cos of the largest zenith
    cos_max: float              # cos of the smallest zenith
    front_slope: float          # α of the conical front, ns/m (≤ 0: plane front)
    front_iterations: int       # refits with the front corrections
    fit_slope: bool             # fit α per event (front_slope is its start)
    core_ldf: bool              # the core from the NKG likelihood of the charges
    ldf_inv_moliere_radius: float  # 1 / r_M, 1/m
    ldf_density: float          # A C(s) / r_M², 1/m² per particle of N_e (the size only)
    ldf_iterations: int         # largest number of Fisher-scoring steps
    ldf_r_min: float            # m: the shape is taken flat inside this axis distance
    ldf_table: np.ndarray       # the shape's nodes, ldf.LDF_TABLE_SIZE (ldf.ldf_table)
    thickness_tau0: float       # τ0, ns (≤ 0: no correction)
    thickness_radius: float     # r_τ, m
    thickness_index: float      # b
    noise_window: float         # ns: keep the hits of the densest window this wide (≤ 0: all)
    # The learned front profile (eascal.kernels.profile); no nodes: none.
    profile_nodes: np.ndarray   # ρ_k, m, ascending from 0 (K ≥ 2, or size 0)
    profile_sec: np.ndarray     # interior sec θ edges of the bands, ascending
    profile_values: np.ndarray  # P_b(ρ_k), ns, (bands, K)
    profile_quad: np.ndarray    # learning: c_x, c_y, 1/S² of q_j = |r_j − c|²/S², core box
    # Offsets Δ̂ at which the hits are selected and the cuts decided, the fit
    # then made at the current ones (eascal.kernels.eventfit.refit_decided);
    # size 0: at the current ones.
    decision_offsets: np.ndarray  # ns, one per detector, or size 0


class EventFit(NamedTuple):
    """The fit of one event (eascal.kernels.eventfit.fit_event_selected)."""

    status: int                 # eascal.kernels.status
    l: float
    m: float
    n: float
    t0: float                   # ns
    n_used: int                 # hits of the last fit
    chi2: float                 # Σ w r² (ns² for unit weights), NaN when not computed
    n_rejected: int
    rejecting: bool             # the ``rejected`` buffer is meaningful
    correcting: bool            # the ``corr`` buffer holds the front corrections
    alpha: float                # the cone slope used (fitted or fixed), NaN for a plane
    core_x: float               # the core of the last fit, NaN for a plane
    core_y: float
    size: float                 # N̂_e of the LDF core, NaN without it
    n_dropped: int              # hits outside the noise window (marked in ``rejected``)
    window_lo: float            # the noise window of t − Δ̂: [lo, lo + width], ns
    window_width: float         # ns (inf: no window)
    core_z: float               # height of the core, NaN for a plane


class PassSums(NamedTuple):
    """Per-detector sums of a calibration pass, one row per block of events
    (eascal.kernels.passes.sum_event)."""

    sum_w: np.ndarray           # float64 (blocks, detectors)
    sum_w2: np.ndarray
    sum_wr: np.ndarray
    sum_wr2: np.ndarray
    count: np.ndarray           # int64 (blocks, detectors)
    rejected: np.ndarray        # int64: hits rejected by the robust fit
    dropped: np.ndarray         # int64: hits outside the noise window
    span: np.ndarray            # float64 (blocks,): the largest time span of an event's hits, ns
    # The front profile's normal equations (eascal.kernels.profile), per band;
    # no rows: not learned.
    profile_gram: np.ndarray    # (blocks, bands, K, K)
    profile_rhs: np.ndarray     # (blocks, bands, K)
    profile_stats: np.ndarray   # (blocks, bands, profile.PROFILE_STATS)
    profile_tilt: np.ndarray    # (blocks, bands, K + 1, profile.PROFILE_TILT)
    profile_detector_tilt: np.ndarray  # (blocks, detectors, profile.PROFILE_TILT)


class OperatorSums(NamedTuple):
    """The products of the offsets' normal matrix A of a pass
    (eascal.kernels.solver.apply_operator), one row per block of events."""

    prod: np.ndarray            # (blocks, vectors, detectors): A v
    dirs: np.ndarray            # (blocks, vectors, 2): Σ_e (δl_e, δm_e)(v)
    diag: np.ndarray            # (blocks, detectors): diag A
    n_ok: np.ndarray            # int64 (blocks): events that entered A


#: Front shapes of :class:`ShowerModel`: t_j lags the plane by 0, α r or β r².
FRONT_PLANE, FRONT_CONE, FRONT_PARABOLA = 0, 1, 2


class DirectionLaw(NamedTuple):
    """What the arrival directions and reference times are drawn from: the
    zenith law, the Eq. 8 pre-modulation f(φ) ∝ 1 + Σ g_k cos(n_k φ + φ_k)
    (no harmonics: uniform) and the detection efficiency ε(θ, φ), tabulated
    on uniform grids from 0, both ends included (eascal.physics.efficiency)."""

    zenith_index: float         # p of the zenith pdf ∝ cos^p θ sinθ
    cos_theta_max: float
    t0_span: float              # t0 uniform in [0, t0_span), ns
    harmonic_order: np.ndarray  # float64 n_k
    harmonic_amplitude: np.ndarray  # float64 g_k
    harmonic_phase: np.ndarray  # float64 φ_k, rad
    harmonic_bound: float       # 1 + Σ g_k, the rejection bound
    efficiency_table: np.ndarray  # float64 (n_theta, n_phi); fewer than 2 × 2: no efficiency
    efficiency_dtheta: float    # rad
    efficiency_dphi: float      # rad


class SimulatedDetectors(NamedTuple):
    """The detectors as the simulator hits them."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    offsets: np.ndarray         # the true offsets Δ_j, ns
    hit_probability: np.ndarray  # per detector (with realism: its efficiency)


class ShowerModel(NamedTuple):
    """The showers of the realism (eascal.sim.simulation.ShowerRealism)."""

    core_x_lo: float            # core rectangle, m
    core_x_hi: float
    core_y_lo: float
    core_y_hi: float
    core_z: float               # height of the plane where the axis meets the ground, m
    size_min: float             # N_min
    size_index: float           # γ of dN/dN_e ∝ N_e^−γ
    size_tail: float            # (N_max/N_min)^(1−γ); 0 without an upper limit
    density: float              # A C(s) / r_M², 1/m² per particle of N_e (area included)
    age: float                  # s
    inv_moliere_radius: float   # 1 / r_M, 1/m
    front: int                  # FRONT_PLANE, FRONT_CONE or FRONT_PARABOLA
    front_coef: float           # α (ns/m) or β (ns/m²)
    tau0: float                 # ns
    inv_tau_radius: float       # 1 / r_τ, 1/m
    tau_index: float            # b of τ(r) = τ0 (1 + r/r_τ)^b
    noise_rate: float           # noise pulses per detector, 1/ns
    noise_window: float         # window width W, ns
    centre_x: float             # point whose plane-front time centres the noise window of
    centre_y: float             # an event without shower hits, m
    centre_z: float
    jitter: float               # σ_t, ns
    trigger_hits: float         # the trigger fires at the time of this shower hit (≥ 1)


class Quadtree(NamedTuple):
    """The detectors sorted by the Morton code of their leaf cell (layout:
    eascal.kernels.simulate, "quadtree")."""

    x: np.ndarray               # positions in tree order
    y: np.ndarray
    z: np.ndarray
    efficiency: np.ndarray      # hit_probability in tree order
    detector: np.ndarray        # int64: the detector at each tree position
    leaf_start: np.ndarray      # int64, 4^levels + 1
    x0: float                   # corner of the grid, m
    y0: float
    side: float                 # side h of a leaf, m
    zspan: float                # max |z_j − z_core|, m
    levels: int


class ShowerHits(NamedTuple):
    """The hit columns a realistic simulation fills, one row per hit."""

    detector_index: np.ndarray  # int32
    time_ns: np.ndarray
    charge: np.ndarray          # k, 1 for a noise-only hit
    particles: np.ndarray       # int64 k, 0 for a noise-only hit
    is_noise: np.ndarray        # bool: the time is a noise pulse's


class ShowerTruth(NamedTuple):
    """The true showers a realistic simulation fills, one row per event."""

    l: np.ndarray
    m: np.ndarray
    n: np.ndarray
    t0: np.ndarray
    core_x: np.ndarray
    core_y: np.ndarray
    size: np.ndarray

