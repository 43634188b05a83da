"""One pass: fit every event with the current offsets and sum what calibrates them.

:func:`calibration_pass` fits all events of a set of hits with times t − Δ̂
and returns a :class:`PassStatistics`: per-detector residual sums, the
sufficient statistics of the fitted directions (:mod:`eascal.reco.moments`)
and, optionally, the products of the offsets' normal matrix with given
vectors (:mod:`eascal.reco.normal`), all computed in one sweep. The
statistics of disjoint sets of events add (:meth:`PassStatistics.merge`):
that is what lets a pass run over chunks, files or cluster workers
(:mod:`eascal.sources`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from eascal.geometry import ArrayGeometry
from eascal.hits import Hits
from eascal.reco.moments import DirectionMoments
from eascal.reco.normal import OperatorProducts
from eascal.reco.reconstruction import front_arrays, kernel_arrays, max_hits_per_event
from eascal.reco.selection import STATUS_OK, EventSelection


@dataclass(frozen=True, eq=False)
class PassStatistics:
    """What one pass over the data measures: per-detector residual sums, the
    sufficient statistics of the fitted directions, and (in memory only) the
    per-event status and direction cosines.

    A vertical shower on the corners of a 10 m square, the last detector
    1 ns late; the plane fit leaves its saddle part, ±¼ ns:

    >>> geometry = ArrayGeometry.square_grid(2, side=20.0)
    >>> hits = Hits.from_rows([0, 0, 0, 0], [0, 1, 2, 3], [0.0, 0.0, 0.0, 1.0], n_detectors=4)
    >>> stats = calibration_pass(hits, geometry, np.zeros(4), np.ones(4, bool))
    >>> stats.mean_residual().round(6).tolist(), stats.ok.tolist()
    ([0.25, -0.25, -0.25, 0.25], [True])
    >>> both = stats.merge(stats)                    # two such sets of events
    >>> both.count.tolist(), both.moments.n_ok, both.status is None
    ([2, 2, 2, 2], 2, True)

    The last detector's time a noise pulse 5 µs late, dropped by a 100 ns
    noise window:

    >>> noisy = Hits.from_rows([0] * 4, [0, 1, 2, 3], [0.0, 0.0, 0.0, 5000.0], n_detectors=4)
    >>> window = EventSelection(noise_window_ns=100.0)
    >>> stats = calibration_pass(noisy, geometry, np.zeros(4), np.ones(4, bool), selection=window)
    >>> stats.dropped.tolist(), stats.readout_span_ns, stats.merge(stats).dropped.tolist()
    ([0, 0, 0, 1], 5000.0, [0, 0, 0, 2])
    """

    sum_w: np.ndarray       # per detector
    sum_w2: np.ndarray
    sum_wr: np.ndarray
    sum_wr2: np.ndarray
    count: np.ndarray
    rejected: np.ndarray    # hits rejected by the robust fit, per detector
    moments: DirectionMoments
    status: np.ndarray | None = None   # per event
    l: np.ndarray | None = None
    m: np.ndarray | None = None
    products: object | None = None     # solver.OperatorProducts of the pass's vectors
    # Per detector, over the hits of the leverage sample (eascal.kernels.passes):
    # Σ w and Σ w h, h the hit's leverage in its event's fit (eascal.physics.floor).
    lever_w: np.ndarray | None = None
    lever_wh: np.ndarray | None = None
    # Per detector: hits dropped by the noise window (EventSelection.noise_window_ns),
    # and the largest time span of an event with dropped hits (ns; 0 without): the
    # readout window the data show, the exposure of the dropped-hit rates.
    dropped: np.ndarray | None = None
    readout_span_ns: float = 0.0
    # With a profile being learned (eascal.calib.profile), per fine zenith band:
    # the normal equations of its change, (events, hits, Σw, Σwr², direction-core
    # sums) and the columns' tilts (eascal.kernels.profile).
    profile_gram: np.ndarray | None = None
    profile_rhs: np.ndarray | None = None
    profile_stats: np.ndarray | None = None
    profile_tilt: np.ndarray | None = None
    profile_detector_tilt: np.ndarray | None = None

    @property
    def ok(self) -> np.ndarray:
        return self.status == STATUS_OK

    def detached(self) -> "PassStatistics":
        """A copy whose per-event arrays are not the buffers the next pass reuses."""
        if self.status is None:
            return self
        return replace(self, status=self.status.copy(), l=self.l.copy(), m=self.m.copy())

    def merge(self, other: "PassStatistics") -> "PassStatistics":
        """The statistics of both sets of events (per-event arrays dropped)."""
        products = None
        if self.products is not None and other.products is not None:
            products = self.products.merge(other.products)
        lever = {}
        if self.lever_w is not None and other.lever_w is not None:
            lever = {"lever_w": self.lever_w + other.lever_w,
                     "lever_wh": self.lever_wh + other.lever_wh}
        if self.dropped is not None and other.dropped is not None:
            lever.update(dropped=self.dropped + other.dropped,
                         readout_span_ns=max(self.readout_span_ns, other.readout_span_ns))
        if self.profile_gram is not None and other.profile_gram is not None:
            lever.update(profile_gram=self.profile_gram + other.profile_gram,
                         profile_rhs=self.profile_rhs + other.profile_rhs,
                         profile_stats=self.profile_stats + other.profile_stats,
                         profile_tilt=self.profile_tilt + other.profile_tilt,
                         profile_detector_tilt=self.profile_detector_tilt
                         + other.profile_detector_tilt)
        return PassStatistics(self.sum_w + other.sum_w, self.sum_w2 + other.sum_w2,
                              self.sum_wr + other.sum_wr, self.sum_wr2 + other.sum_wr2,
                              self.count + other.count, self.rejected + other.rejected,
                              self.moments.merge(other.moments), products=products, **lever)

    def mean_residual(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.sum_wr / self.sum_w

    def residual_term_variance(self) -> np.ndarray:
        """σ²_res,j = var(r_j)/n_eff,j (docs/conventions.md §4), n_eff = (Σw)²/Σw²: the
        residual term of solver 'cg'. It misses the coupling of the detectors
        through the event fits with partial hits, which the default solver's
        term (:func:`eascal.physics.floor.calibrated_residual_variance`) includes."""
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self.sum_wr / self.sum_w
            var = np.maximum(self.sum_wr2 / self.sum_w - mean * mean, 0.0)
            return var * self.sum_w2 / (self.sum_w * self.sum_w)


def n_blocks(n_events: int, n_detectors: int) -> int:
    """Blocks of events with per-detector partial sums: fixed by the data size
    alone (never by the thread count) so that results are reproducible to
    the bit; ~1000 events each, at most ~32 MB of partial sums (a third more
    with the two of the leverage sample).

    >>> n_blocks(500, 100), n_blocks(100_000, 100), n_blocks(10**8, 10**5)
    (1, 97, 16)
    """
    cap = max(16, int(32e6 // (40 * n_detectors)))
    return int(max(1, min(n_events // 1024, cap)))


def fast_pass_applies(kernel_selection, weights, vectors) -> bool:
    """Whether a pass can use the fast kernel (eascal.kernels.fastpass, the
    same bits as the general one): unit weights, no products, and a
    selection (its :meth:`EventSelection.kernel_array`) of plain plane fits:
    no hit rejection, noise window, front corrections (cone or profile),
    decision offsets or χ² cut. The one place that decides it.

    >>> fast_pass_applies(EventSelection().kernel_array(), None, None)
    True
    >>> [fast_pass_applies(EventSelection(**option).kernel_array(), None, None)
    ...  for option in ({"reject_sigma": 3.0}, {"max_chi2_ndf": 5.0},
    ...                 {"noise_window_ns": 100.0}, {"front_slope_ns_per_m": 0.05})]
    [False, False, False, False]
    >>> fast_pass_applies(EventSelection().kernel_array(), np.ones(4), None)
    False
    """
    s = kernel_selection
    # No profile nodes: no profile applied, none being learned either.
    return (weights is None and vectors is None and not s.reject_k > 0.0
            and not s.noise_window > 0.0 and not s.front_slope > 0.0
            and s.profile_nodes.size == 0 and s.decision_offsets.size == 0
            and not s.max_chi2_ndf < np.inf)


def calibration_pass(hits: Hits, geometry: ArrayGeometry, offsets, used, weights=None,
                     out=None, selection: EventSelection = EventSelection(),
                     shape: str = "flat", vectors=None, fast: bool = True) -> PassStatistics:
    """Fit all events with times t − Δ̂ and sum the residuals per detector.

    ``weights`` are per-hit weights (None: unit weights); ``out`` may hold
    (status, l, m) arrays to reuse between passes; ``shape`` is the zenith
    shape of the pre-modulation sums (:mod:`eascal.reco.moments`). With
    ``vectors`` (k × n_detectors), the same sweep also applies the normal
    matrix of the offsets to them (``products``; :mod:`eascal.calib.solver`).
    Where :func:`fast_pass_applies`, the fast kernel runs (the same bits);
    ``fast=False`` runs the general one regardless, to compare them.

    The last detector of the square 1 ns late: with that offset the residuals vanish.

    >>> geometry = ArrayGeometry.square_grid(2, side=20.0)
    >>> hits = Hits.from_rows([0, 0, 0, 0], [0, 1, 2, 3], [0.0, 0.0, 0.0, 1.0], n_detectors=4)
    >>> [calibration_pass(hits, geometry, offsets, np.ones(4, bool)).sum_wr.round(6).tolist()
    ...  for offsets in (np.zeros(4), np.array([0.0, 0.0, 0.0, 1.0]))]
    [[0.25, -0.25, -0.25, 0.25], [0.0, 0.0, 0.0, 0.0]]
    """
    from eascal.kernels import passes as kernels

    x, y, z, off, use = kernel_arrays(geometry, offsets, used)
    w = np.empty(0) if weights is None else weights
    ne, nd = hits.n_events, geometry.n_detectors
    if out is None:
        out = (np.empty(ne, dtype=np.int8), np.empty(ne), np.empty(ne))
    status, l, m = out
    nb = n_blocks(ne, nd)
    sums = [np.zeros((nb, nd)) for _ in range(4)]
    count = np.zeros((nb, nd), dtype=np.int64)
    rejected = np.zeros((nb, nd), dtype=np.int64)
    dropped = np.zeros((nb, nd), dtype=np.int64)
    span = np.zeros(nb)
    charge, cores = front_arrays(hits, selection)  # core 'given' has no cores here: an error
    kernel_selection = selection.kernel_array()
    max_hits = max_hits_per_event(hits)
    args = (hits.event_offsets, hits.detector_index, hits.time_ns, w, x, y, z, off, use,
            kernel_selection, max_hits, status, l, m)
    profile = _profile_arrays(selection, kernel_selection, nb, nd)
    products = None
    lever = {}
    if vectors is None:
        # The leverage sample, for the residual term of σ (eascal.physics.floor).
        lever_w, lever_wh = np.zeros((nb, nd)), np.zeros((nb, nd))
        event_id = np.ascontiguousarray(hits.event_id, dtype=np.int64)
        if fast and fast_pass_applies(kernel_selection, weights, vectors):
            from eascal.kernels.fastpass import calibration_pass_plain

            calibration_pass_plain(hits.event_offsets, hits.detector_index, hits.time_ns, x, y,
                                   z, off, use, kernel_selection.min_hits,
                                   kernel_selection.cos_min, kernel_selection.cos_max,
                                   max_hits, status, l, m, sums[2], sums[3], count, event_id,
                                   lever_w, lever_wh)
        else:
            kernels.calibration_pass(*args, *sums, count, rejected, charge, cores, event_id,
                                     lever_w, lever_wh, dropped, span, *profile)
        lever = {"lever_w": lever_w.sum(axis=0), "lever_wh": lever_wh.sum(axis=0)}
    else:
        products, prod_arrays = _product_arrays(vectors, nb, nd)
        sums = [s[:prod_arrays[0].shape[0]] for s in sums]
        count, rejected = count[:len(sums[0])], rejected[:len(sums[0])]
        dropped, span = dropped[:len(sums[0])], span[:len(sums[0])]
        profile = tuple(p[:len(sums[0])] for p in profile)
        from eascal.kernels import solver as ks

        ks.calibration_pass_products(*args, *sums, count, rejected, charge, cores,
                                     np.ascontiguousarray(vectors, dtype=np.float64),
                                     *prod_arrays, dropped, span, *profile)
        products = products(*prod_arrays)
    if profile[0].shape[0] > 0:
        lever.update(zip(("profile_gram", "profile_rhs", "profile_stats", "profile_tilt",
                          "profile_detector_tilt"),
                         (p.sum(axis=0) for p in profile)))
    # Ordered reduction over the blocks: the same bits for any thread count.
    sum_w, sum_w2, sum_wr, sum_wr2 = (s.sum(axis=0) for s in sums)
    count = count.sum(axis=0)
    if weights is None:
        sum_w = sum_w2 = count.astype(np.float64)
    return PassStatistics(sum_w, sum_w2, sum_wr, sum_wr2, count, rejected.sum(axis=0),
                          DirectionMoments.of(status, l, m, shape), status, l, m, products,
                          **lever, dropped=dropped.sum(axis=0), readout_span_ns=float(span.max()))


def _profile_arrays(selection, kernel_selection, nb, nd):
    """The partial sums of the profile's normal equations (rows: blocks;
    none unless ``selection`` carries a profile being learned)."""
    from eascal.kernels.profile import PROFILE_STATS, PROFILE_TILT
    from eascal.reco.profile import FrontProfile

    profile = selection.front_profile
    if not (isinstance(profile, FrontProfile) and profile.learning):
        return (np.zeros((0, 0, 0, 0)), np.zeros((0, 0, 0)), np.zeros((0, 0, 0)),
                np.zeros((0, 0, 0, 0)), np.zeros((0, 0, 0)))
    nbands, k = kernel_selection.profile_values.shape
    k += 1  # the offsets' quadratic mode (eascal.kernels.profile)
    return (np.zeros((nb, nbands, k, k)), np.zeros((nb, nbands, k)),
            np.zeros((nb, nbands, PROFILE_STATS)), np.zeros((nb, nbands, k, PROFILE_TILT)),
            np.zeros((nb, nd, PROFILE_TILT)))


def _product_arrays(vectors, nb, nd):
    """Partial-sum arrays of the products of a fused pass, at most ``nb``
    blocks and ~256 MB, and the function that reduces them."""
    nv = vectors.shape[0]
    nb = int(max(1, min(nb, (256e6 // (8.0 * nd * (nv + 1))))))
    arrays = (np.zeros((nb, nv, nd)), np.zeros((nb, nv, 2)), np.zeros((nb, nd)),
              np.zeros(nb, dtype=np.int64))

    def reduce(prod, dirs, diag, n_ok):
        return OperatorProducts(prod.sum(axis=0), dirs.sum(axis=0), diag.sum(axis=0),
                                int(n_ok.sum()))

    return reduce, arrays
