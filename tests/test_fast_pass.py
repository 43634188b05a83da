"""The fast pass (eascal.kernels.fastpass) against the general kernel: the same
bits in every output, for every thread count, and the dispatch."""

import dataclasses

import numba
import numpy as np
import pytest

from eascal import Hits
from eascal.kernels import passes as general
from eascal.kernels.fastpass import calibration_pass_plain
from eascal.kernels.lanes import LANES
from eascal.kernels.status import COLLINEAR, CUT_HITS, CUT_ZENITH, OK, TOO_FEW_HITS
from eascal.reco.passes import calibration_pass, fast_pass_applies, n_blocks
from eascal.reco.reconstruction import kernel_arrays, max_hits_per_event
from eascal.reco.selection import EventSelection
from eascal.sim.simulation import SimulationConfig, simulate


def _general_pass(hits, geometry, offsets, used, selection):
    """Every output of the general kernel, as a dict of arrays."""
    x, y, z, off, use = kernel_arrays(geometry, offsets, used)
    ne, nd = hits.n_events, geometry.n_detectors
    nb = n_blocks(ne, nd)
    out = {"status": np.empty(ne, np.int8), "l": np.empty(ne), "m": np.empty(ne)}
    sums = [np.zeros((nb, nd)) for _ in range(4)]
    count, rejected, dropped = (np.zeros((nb, nd), np.int64) for _ in range(3))
    lever_w, lever_wh = np.zeros((nb, nd)), np.zeros((nb, nd))
    span = np.zeros(nb)
    none4, none3 = np.zeros((0, 0, 0, 0)), np.zeros((0, 0, 0))
    general.calibration_pass(hits.event_offsets, hits.detector_index, hits.time_ns,
                             np.empty(0), x, y, z, off, use, selection.kernel_array(),
                             max_hits_per_event(hits), out["status"], out["l"], out["m"], *sums,
                             count, rejected, np.empty(0), np.empty((0, 2)),
                             np.ascontiguousarray(hits.event_id, dtype=np.int64), lever_w,
                             lever_wh, dropped, span, none4, none3, none3, none4, none3)
    # sum_w, sum_w2 stay zero with unit weights (the caller fills them), as
    # do rejected, dropped and span without rejection or a window.
    assert not (sums[0].any() or sums[1].any() or rejected.any() or dropped.any() or span.any())
    out.update(sum_wr=sums[2], sum_wr2=sums[3], count=count, lever_w=lever_w, lever_wh=lever_wh)
    return out


def _fast_pass(hits, geometry, offsets, used, selection, sampling=True):
    x, y, z, off, use = kernel_arrays(geometry, offsets, used)
    ne, nd = hits.n_events, geometry.n_detectors
    nb = n_blocks(ne, nd)
    s = selection.kernel_array()
    out = {"status": np.empty(ne, np.int8), "l": np.empty(ne), "m": np.empty(ne),
           "sum_wr": np.zeros((nb, nd)), "sum_wr2": np.zeros((nb, nd)),
           "count": np.zeros((nb, nd), np.int64)}
    rows = nb if sampling else 0
    out.update(lever_w=np.zeros((rows, nd)), lever_wh=np.zeros((rows, nd)))
    calibration_pass_plain(hits.event_offsets, hits.detector_index, hits.time_ns, x, y, z, off,
                           use, s.min_hits, s.cos_min, s.cos_max, max_hits_per_event(hits),
                           out["status"], out["l"], out["m"], out["sum_wr"], out["sum_wr2"],
                           out["count"], np.ascontiguousarray(hits.event_id, dtype=np.int64),
                           out["lever_w"], out["lever_wh"])
    return out


def _assert_same_bits(got, want):
    for key, value in want.items():
        # Bits, not values: NaN patterns and signed zeros included.
        assert got[key].dtype == value.dtype, key
        assert np.array_equal(got[key].view(np.uint8), value.view(np.uint8)), key


def _edge_hits(n_detectors):
    """Hand-made events: single-hit, 2-hit, 3-hit, collinear, and a near-horizontal
    one (beyond a zenith cut), between ordinary ones."""
    rows = []   # (event, detector, time)
    rows += [(0, 0, 1.0)]                                        # 1 hit
    rows += [(1, 0, 0.0), (1, 1, 3.0)]                           # 2 hits
    rows += [(2, 0, 0.0), (2, 1, 10.0), (2, 10, 20.0)]           # 3 hits: exact plane
    rows += [(3, d, 0.5 * d) for d in range(10)]                 # collinear (one row)
    rows += [(4, d, -120.0 * (d % 10) / 3.0) for d in range(0, n_detectors, 3)]  # θ ≈ 90°
    rows += [(5, d, 0.1 * d) for d in range(0, n_detectors, 7)]
    event, detector, time = (np.array(c) for c in zip(*rows))
    return Hits.from_rows(event, detector, time.astype(float), n_detectors=n_detectors)


def _concat(a, b):
    """The events of ``a`` then those of ``b`` (ids of b shifted past a's)."""
    offsets = np.concatenate([a.event_offsets, a.event_offsets[-1] + b.event_offsets[1:]])
    return Hits(offsets, np.concatenate([a.detector_index, b.detector_index]),
                np.concatenate([a.time_ns, b.time_ns]),
                np.concatenate([a.event_id, b.event_id + a.event_id.max() + 1]))


@pytest.fixture(scope="module")
def cases(tilted_geometry):
    """(hits, geometry) with partial events (P = 0.05: many with 1-3 hits),
    full ones and the hand-made edge cases, on a non-flat array."""
    g = tilted_geometry
    sparse = simulate(g, SimulationConfig(n_events=3_000, hit_probability=0.05, seed=5)).hits
    full = simulate(g, SimulationConfig(n_events=4_000, seed=6)).hits
    return _concat(_concat(_edge_hits(g.n_detectors), sparse), full), g


@pytest.mark.parametrize("selection", [EventSelection(),
                                       EventSelection(min_event_hits=5, zenith_max_deg=40.0,
                                                      zenith_min_deg=5.0)],
                         ids=["default", "cuts"])
@pytest.mark.parametrize("unused", [False, True], ids=["all-used", "some-unused"])
def test_fast_pass_has_the_general_kernels_bits(cases, selection, unused):
    hits, g = cases
    offsets = np.random.default_rng(3).normal(0.0, 3.0, g.n_detectors)
    used = np.ones(g.n_detectors, bool)
    if unused:
        used[[0, 11, 57]] = False
    want = _general_pass(hits, g, offsets, used, selection)
    statuses = set(np.unique(want["status"]).tolist())
    assert {OK, TOO_FEW_HITS, COLLINEAR} <= statuses
    if selection.min_event_hits > 3:
        assert {CUT_HITS, CUT_ZENITH} <= statuses
    assert want["lever_w"].any()
    _assert_same_bits(_fast_pass(hits, g, offsets, used, selection), want)


def _unequal_group_hits(n_detectors):
    """Events of very different sizes side by side, so that the fast pass's
    groups of LANES events (eascal.kernels.lanes) mix long and short lanes,
    lanes with no used hit and a last group with fewer events than lanes:
    all detectors, only the unused ones (0 used hits), 3, 2, half, 1, all
    (in reverse order), 4 (one of them unused), all, 5, 97 hits."""
    rng = np.random.default_rng(11)
    unused = [0, 11, 57]
    rest = [d for d in range(n_detectors) if d not in unused]
    sizes = [list(range(n_detectors)), unused, rest[:3], rest[3:5],
             sorted(rng.choice(n_detectors, n_detectors // 2, replace=False).tolist()),
             rest[5:6], list(range(n_detectors))[::-1], [0] + rest[6:9],
             list(range(n_detectors)), rest[9:14], rest[:97]]
    event = np.concatenate([np.full(len(ds), e) for e, ds in enumerate(sizes)])
    detector = np.concatenate([np.array(ds) for ds in sizes])
    time = rng.normal(0.0, 5.0, detector.size)
    return Hits.from_rows(event, detector, time, n_detectors=n_detectors), unused


@pytest.mark.parametrize("selection", [EventSelection(), EventSelection(min_event_hits=5)],
                         ids=["default", "min-hits"])
def test_fast_pass_lanes_of_unequal_events(tilted_geometry, selection):
    g = tilted_geometry
    hits, unused = _unequal_group_hits(g.n_detectors)
    assert hits.n_events % LANES != 0
    offsets = np.random.default_rng(12).normal(0.0, 3.0, g.n_detectors)
    used = np.ones(g.n_detectors, bool)
    used[unused] = False
    want = _general_pass(hits, g, offsets, used, selection)
    assert want["status"][1] == TOO_FEW_HITS and (want["status"] == OK).sum() >= 5
    _assert_same_bits(_fast_pass(hits, g, offsets, used, selection), want)


def test_fast_pass_is_the_same_for_any_thread_count(cases, one_thread):
    hits, g = cases
    offsets = np.random.default_rng(4).normal(0.0, 3.0, g.n_detectors)
    used = np.ones(g.n_detectors, bool)
    assert n_blocks(hits.n_events, g.n_detectors) > 1
    with one_thread:
        assert numba.get_num_threads() == 1
        alone = _fast_pass(hits, g, offsets, used, EventSelection())
    _assert_same_bits(_fast_pass(hits, g, offsets, used, EventSelection()), alone)


def test_fast_pass_without_the_leverage_sample(cases):
    hits, g = cases
    offsets, used = np.zeros(g.n_detectors), np.ones(g.n_detectors, bool)
    with_sample = _fast_pass(hits, g, offsets, used, EventSelection())
    without = _fast_pass(hits, g, offsets, used, EventSelection(), sampling=False)
    for key in ("status", "l", "m", "sum_wr", "sum_wr2", "count"):
        assert np.array_equal(with_sample[key].view(np.uint8), without[key].view(np.uint8))


def test_default_pass_dispatches_to_the_fast_kernel(monkeypatch, paper_geometry):
    from eascal.kernels import fastpass

    calls = []
    real = fastpass.calibration_pass_plain

    def spy(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(fastpass, "calibration_pass_plain", spy)
    g = paper_geometry
    hits = simulate(g, SimulationConfig(n_events=200, seed=7)).hits
    offsets, used = np.zeros(g.n_detectors), np.ones(g.n_detectors, bool)
    stats = calibration_pass(hits, g, offsets, used)
    assert calls == [1]
    assert stats.sum_w.tolist() == stats.count.astype(float).tolist()
    for other in ({"weights": np.ones(hits.n_hits)},
                  {"selection": EventSelection(reject_sigma=3.0)},
                  {"selection": EventSelection(max_chi2_ndf=5.0)},
                  {"selection": EventSelection(noise_window_ns=200.0)}):
        calibration_pass(hits, g, offsets, used, **other)
    assert calls == [1]


def test_fast_pass_applies_only_to_plain_plane_fits():
    plain = EventSelection().kernel_array()
    assert fast_pass_applies(plain, None, None)
    assert not fast_pass_applies(plain, None, np.zeros((1, 4)))
    assert not fast_pass_applies(plain._replace(decision_offsets=np.zeros(4)), None, None)
    assert not fast_pass_applies(plain._replace(profile_nodes=np.array([0.0, 10.0])), None,
                                 None)
    # Options the fast kernel ignores because a plane front never reads them.
    assert fast_pass_applies(plain._replace(fit_slope=True, thickness_tau0=5.0), None, None)


def test_public_pass_statistics_are_the_same_with_either_kernel(cases):
    hits, g = cases
    offsets = np.random.default_rng(8).normal(0.0, 3.0, g.n_detectors)
    used = np.ones(g.n_detectors, bool)
    used[5] = False
    fast = calibration_pass(hits, g, offsets, used)
    slow = calibration_pass(hits, g, offsets, used, fast=False)
    for name in ("sum_w", "sum_w2", "sum_wr", "sum_wr2", "count", "rejected", "status", "l",
                 "m", "lever_w", "lever_wh", "dropped"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert np.array_equal(a.view(np.uint8), b.view(np.uint8)), name
    assert fast.readout_span_ns == slow.readout_span_ns == 0.0
    for field in dataclasses.fields(fast.moments):
        a, b = (np.atleast_1d(getattr(x.moments, field.name)) for x in (fast, slow))
        assert np.array_equal(a.view(np.uint8), b.view(np.uint8)), field.name
