"""Tests of the array presets (eascal.arrays).

Public numbers are quoted with their source; see docs/arrays.md for the table
and for which of them could be checked. Areas are convex-hull areas of the
detector centres unless said otherwise.
"""

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull, cKDTree

from eascal import ArrayGeometry, InputError
from eascal import arrays

SQRT3_2 = math.sqrt(3.0) / 2.0


def nearest_neighbour_distances(g):
    d, _ = cKDTree(np.c_[g.x, g.y]).query(np.c_[g.x, g.y], k=2)
    return d[:, 1]


def hull(g):
    """(area, perimeter) of the convex hull of the detector centres."""
    h = ConvexHull(np.c_[g.x, g.y])
    return h.volume, h.area  # in 2-D scipy's volume is the area, area the perimeter


ALL = {
    "paper": arrays.paper_grid,
    "argo pads": lambda: arrays.argo_ybj_like("pad"),
    "argo pads + ring": lambda: arrays.argo_ybj_like("pad", guard_ring=True),
    "argo rpcs": lambda: arrays.argo_ybj_like("rpc"),
    "argo rpcs + ring": lambda: arrays.argo_ybj_like("rpc", guard_ring=True),
    "argo clusters": lambda: arrays.argo_ybj_like("cluster"),
    "argo clusters + ring": lambda: arrays.argo_ybj_like("cluster", guard_ring=True),
    "km2a": arrays.km2a_like,
    "km2a muons": arrays.km2a_muon_like,
    "hawc": arrays.hawc_like,
    "grapes3": arrays.grapes3_like,
}


# ------------------------------------------------------------------- common
@pytest.mark.parametrize("name", list(ALL))
def test_ids_unique_deterministic_and_array_flat_and_centred(name):
    g1, g2 = ALL[name](), ALL[name]()
    assert isinstance(g1, ArrayGeometry)
    assert np.unique(g1.detector_id).size == g1.n_detectors
    np.testing.assert_array_equal(g1.detector_id, g2.detector_id)
    np.testing.assert_array_equal(g1.x, g2.x)
    np.testing.assert_array_equal(g1.y, g2.y)
    assert g1.is_flat and g1.z[0] == 0.0
    # "centroid within a few m of 0": the builders fill outer shells in
    # symmetric groups, so 1 m is already generous (largest: 0.46 m).
    cx, cy, _ = g1.centroid()
    assert math.hypot(cx, cy) < 1.0


@pytest.mark.parametrize("builder", [arrays.km2a_like, arrays.km2a_muon_like,
                                     arrays.hawc_like, arrays.grapes3_like])
def test_lattice_ids_run_row_by_row_from_first_id(builder):
    g = builder(first_id=10_000)
    np.testing.assert_array_equal(g.detector_id, 10_000 + np.arange(g.n_detectors))
    # row by row: y never decreases, and x increases within a row
    y = np.round(g.y, 6)
    assert np.all(np.diff(y) >= 0)
    same_row = np.diff(y) == 0
    assert np.all(np.diff(g.x)[same_row] > 0)


# -------------------------------------------------------------------- paper
def test_paper_preset_is_the_grid_of_sec_3_1():
    g, ref = arrays.preset("paper"), ArrayGeometry.square_grid(10, side=40.0)
    np.testing.assert_array_equal(g.detector_id, ref.detector_id)
    np.testing.assert_array_equal(g.x, ref.x)
    np.testing.assert_array_equal(g.y, ref.y)
    assert nearest_neighbour_distances(g).min() == pytest.approx(4.0)  # 40 m / 10


# ----------------------------------------------------------------- ARGO-YBJ
# Public numbers: 130 clusters of 12 RPCs in the carpet, 24 in the guard ring
# (Aielli et al. NIM A 588 (2008) 7; argo.na.infn.it: 1,560 + 288 = 1,848
# RPCs, 10 pads each, 18,480 pads in all); cluster 764 × 572 cm².
@pytest.mark.parametrize("granularity, ring, count", [
    ("cluster", False, 130), ("cluster", True, 130 + 24),
    ("rpc", False, 1560), ("rpc", True, 1848),
    ("pad", False, 15_600), ("pad", True, 18_480),
])
def test_argo_counts_are_the_public_ones(granularity, ring, count):
    assert arrays.argo_ybj_like(granularity, guard_ring=ring).n_detectors == count


@pytest.mark.parametrize("granularity, pitch", [
    ("cluster", 5.72),        # cluster 7.64 m × 5.72 m: nearest along y
    ("rpc", 7.64 / 6),        # 6 RPCs across 7.64 m
    ("pad", 5.72 / 2 / 5),    # 2 RPCs × 5 pads along 5.72 m
])
def test_argo_nearest_neighbour_is_the_cell_pitch(granularity, pitch):
    d = nearest_neighbour_distances(arrays.argo_ybj_like(granularity))
    np.testing.assert_allclose(d, pitch, rtol=1e-9)


def test_argo_carpet_area():
    g = arrays.argo_ybj_like("pad")
    # Footprint = box of pad centres plus one pad pitch: 10 × 7.64 m by 13 × 5.72 m.
    w = np.ptp(g.x) + 7.64 / 12
    h = np.ptp(g.y) + 5.72 / 10
    assert w * h == pytest.approx(76.4 * 74.36)
    # vs "about 5,800 m²" (Aielli 2008) and "74 × 78 m²": clusters abut here,
    # the real carpet has small gaps, so 2-3 % less; tolerance 3 %.
    assert w * h == pytest.approx(5800.0, rel=0.03)
    assert w * h == pytest.approx(74.0 * 78.0, rel=0.03)
    # the hull of the pad centres is half a pitch inside that footprint
    assert hull(g)[0] == pytest.approx((w - 7.64 / 12) * (h - 5.72 / 10))


def test_argo_guard_ring_outline_and_no_overlaps():
    g = arrays.argo_ybj_like("pad", guard_ring=True)
    # "about 110 × 100 m²" (Di Sciascio 2017); hull of pad centres is a
    # half pad pitch inside the outline: within 2 %.
    assert hull(g)[0] == pytest.approx(110.0 * 100.0, rel=0.02)
    c = arrays.argo_ybj_like("cluster", guard_ring=True)
    dx = np.abs(c.x[:, None] - c.x[None, :])
    dy = np.abs(c.y[:, None] - c.y[None, :])
    apart = (dx >= 7.64 - 1e-9) | (dy >= 5.72 - 1e-9)
    np.fill_diagonal(apart, True)
    assert apart.all()  # no two 7.64 × 5.72 m² clusters overlap


def test_argo_ids_nest_pads_in_rpcs_in_clusters():
    pads = arrays.argo_ybj_like("pad", guard_ring=True)
    rpcs = arrays.argo_ybj_like("rpc", guard_ring=True)
    clusters = arrays.argo_ybj_like("cluster", guard_ring=True)
    # pad id = 10 × RPC id + pad, RPC id = 12 × cluster id + RPC
    np.testing.assert_array_equal(np.unique(pads.detector_id // 10), rpcs.detector_id)
    np.testing.assert_array_equal(np.unique(rpcs.detector_id // 12), clusters.detector_id)
    # each RPC sits at the mean of its 10 pads, each cluster at that of its 12 RPCs
    for fine, coarse, k in ((pads, rpcs, 10), (rpcs, clusters, 12)):
        order = np.argsort(fine.detector_id)
        mx = fine.x[order].reshape(-1, k).mean(axis=1)
        my = fine.y[order].reshape(-1, k).mean(axis=1)
        co = np.argsort(coarse.detector_id)
        np.testing.assert_allclose(mx, coarse.x[co], atol=1e-9)
        np.testing.assert_allclose(my, coarse.y[co], atol=1e-9)


def test_argo_unknown_granularity_is_an_input_error():
    with pytest.raises(InputError, match="pad, rpc, cluster"):
        arrays.argo_ybj_like("strip")


# --------------------------------------------------------------------- KM2A
def test_km2a_count_spacing_and_area():
    g = arrays.km2a_like()
    # 5,216 EDs (Ma et al. 2022): exact, hence within the 1 % asked for.
    assert g.n_detectors == 5216
    np.testing.assert_allclose(nearest_neighbour_distances(g), 15.0, rtol=1e-9)
    area, _ = hull(g)
    # Independent estimate: n cells of a triangular grid tile n (√3/2) s²
    # = 1.016 km²; the hull of the centres misses about half a cell along
    # the rim (perimeter 3.6 km × 6.5 m ≈ 0.02 km²): within 3 %.
    assert area == pytest.approx(5216 * SQRT3_2 * 15.0**2, rel=0.03)
    # vs the "1 km²" array of the design (He 2018): within 5 %. The 1.3 km²
    # of the performance papers cannot be covered by 5,216 detectors on a
    # 15 m grid (that needs ~6,700): the real outskirts are sparser.
    assert area == pytest.approx(1.0e6, rel=0.05)
    assert 5216 * SQRT3_2 * 15.0**2 < 0.8 * 1.3e6


def test_km2a_disc_is_complete():
    # Every lattice point closer than the outermost detector is a detector:
    # a brute-force triangular lattice, independent of the builder's patch.
    g = arrays.km2a_like()
    r = np.hypot(g.x, g.y)
    k = np.arange(-60, 61)
    i, j = (a.ravel() for a in np.meshgrid(k, k))
    lx, ly = (i + 0.5 * j) * 15.0, j * SQRT3_2 * 15.0
    inside = np.hypot(lx, ly) < r.max() - 1e-6
    assert np.count_nonzero(r < r.max() - 1e-6) == np.count_nonzero(inside)


@pytest.mark.parametrize("n", [1, 7, 100, 5216, 5300])
def test_km2a_takes_exactly_n_target(n):
    assert arrays.km2a_like(n_target=n).n_detectors == n


def test_km2a_muon_detectors():
    mu = arrays.km2a_muon_like()
    assert mu.n_detectors == 1188  # 1,188 MDs (Ma et al. 2022)
    np.testing.assert_allclose(nearest_neighbour_distances(mu), 30.0, rtol=1e-9)
    # the 30 m grid is a sub-grid of the 15 m one, inside its disc
    ed = arrays.km2a_like()
    d, _ = cKDTree(np.c_[ed.x, ed.y]).query(np.c_[mu.x, mu.y])
    assert d.max() < 1e-6


# --------------------------------------------------------------------- HAWC
def test_hawc_count_spacing_and_footprint():
    g = arrays.hawc_like()
    assert g.n_detectors == 300  # 300 WCDs
    d = nearest_neighbour_distances(g)
    np.testing.assert_allclose(d, 9.1, rtol=1e-9)
    assert d.min() >= 7.3  # tanks of 7.3 m diameter do not overlap
    area, perimeter = hull(g)
    r = 7.3 / 2
    footprint = area + perimeter * r + math.pi * r**2  # hull of the tank discs
    # vs "about 22,000 m²": the 9.1 m spacing was chosen for it; one 0.1 m step
    # of spacing moves the area by ~2 %, so within 3 %.
    assert footprint == pytest.approx(22_000.0, rel=0.03)
    # a rough square of ~150 m a side, tanks included
    assert np.ptp(g.x) + 7.3 == pytest.approx(150.0, rel=0.05)
    assert np.ptp(g.y) + 7.3 == pytest.approx(150.0, rel=0.05)


def test_hawc_overlapping_tanks_are_an_input_error():
    with pytest.raises(InputError, match="overlap"):
        arrays.hawc_like(spacing=7.0)
    assert arrays.hawc_like(spacing=7.3).n_detectors == 300  # touching is fine


# ----------------------------------------------------------------- GRAPES-3
def test_grapes3_full_hexagon():
    g = arrays.grapes3_like(n=397)  # 3k(k+1)+1 with k = 11 rings
    np.testing.assert_allclose(nearest_neighbour_distances(g), 8.0, rtol=1e-9)
    # a regular hexagon with corners 11 × 8 m = 88 m from the centre
    assert np.hypot(g.x, g.y).max() == pytest.approx(88.0)
    assert hull(g)[0] == pytest.approx(1.5 * math.sqrt(3.0) * 88.0**2)


def test_grapes3_count_and_area():
    g = arrays.grapes3_like()
    assert g.n_detectors == 400  # "400 plastic scintillators" (Jhansi et al. 2020)
    np.testing.assert_allclose(nearest_neighbour_distances(g), 8.0, rtol=1e-9)
    # vs "25,000 m²": 400 cells of an 8 m grid tile only 22,170 m², so the
    # hull (21,900 m²) is 12 % low; tolerance 15 %, stated in docs/arrays.md.
    assert hull(g)[0] == pytest.approx(25_000.0, rel=0.15)
    assert hull(g)[0] < 400 * SQRT3_2 * 8.0**2


# ------------------------------------------------------------------ presets
def test_presets_and_sites_cover_the_same_names():
    assert set(arrays.PRESETS) == {"paper", "argo-ybj", "km2a", "hawc", "grapes3", "hisparc"}
    assert set(arrays.PRESET_SITES) == set(arrays.PRESETS)


@pytest.mark.parametrize("name", ["paper", "argo-ybj", "km2a", "hawc", "grapes3", "hisparc"])
def test_preset_builds_what_its_function_builds(name):
    g, ref = arrays.preset(name), arrays.PRESETS[name]()
    np.testing.assert_array_equal(g.detector_id, ref.detector_id)
    np.testing.assert_array_equal(g.x, ref.x)


def test_preset_passes_options():
    assert arrays.preset("argo-ybj", granularity="rpc").n_detectors == 1560
    assert arrays.preset("km2a", n_target=1000).n_detectors == 1000


@pytest.mark.parametrize("bad", ["argo", "KM2A-muon", "", None])
def test_unknown_preset_is_an_input_error_naming_the_valid_ones(bad):
    with pytest.raises(InputError) as err:
        arrays.preset(bad)
    msg = str(err.value)
    assert "unknown array preset" in msg
    for name in ("paper", "argo-ybj", "km2a", "hawc", "grapes3"):
        assert name in msg
    assert "\n" not in msg


@pytest.mark.parametrize("call", [
    lambda: arrays.km2a_like(n_target=0),
    lambda: arrays.km2a_like(n_target=2.5),
    lambda: arrays.hawc_like(n=True),
    lambda: arrays.grapes3_like(spacing=0.0),
    lambda: arrays.km2a_like(spacing=float("nan")),
    lambda: arrays.grapes3_like(spacing="eight"),
    lambda: arrays.hisparc_like(n=1),
    lambda: arrays.hisparc_like(n=11),
    lambda: arrays.hisparc_like(side=-1.0),
])
def test_bad_counts_and_spacings_are_input_errors(call):
    with pytest.raises(InputError):
        call()


# -------------------------------------------------------------------- sites
def test_sites():
    assert arrays.PRESET_SITES["paper"] is None and arrays.PRESET_SITES["hisparc"] is None
    for name, (lat, lon, alt) in {
        "argo-ybj": (30.11, 90.53, 4300.0),   # 30°06′38″ N, 90°31′50″ E
        "km2a": (29.36, 100.14, 4410.0),
        "hawc": (18.99, -97.31, 4100.0),      # 18°59′41″ N, 97°18′31″ W
        "grapes3": (11.4, 76.7, 2200.0),
    }.items():
        site = arrays.PRESET_SITES[name]
        assert (site.latitude_deg, site.longitude_deg, site.altitude_m) == (lat, lon, alt)
    with pytest.raises(dataclasses.FrozenInstanceError):
        arrays.YANGBAJING.altitude_m = 0.0


def test_hisparc_station_is_a_10_m_triangle_with_its_centre():
    """sapphire.clusters.Station's standard layout: sides of 10 m, the centre
    detector (id 2) equidistant, 10/√3 m, from the three corners."""
    g = arrays.hisparc_like()
    corners = [0, 2, 3]
    d = np.hypot(g.x[corners, None] - g.x[corners], g.y[corners, None] - g.y[corners])
    np.testing.assert_allclose(d[np.triu_indices(3, 1)], 10.0)
    np.testing.assert_allclose(np.hypot(g.x[corners] - g.x[1], g.y[corners] - g.y[1]),
                               10.0 / np.sqrt(3.0))
    assert arrays.hisparc_like(10).n_detectors == 10
