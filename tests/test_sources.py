"""Out-of-core passes (eascal.sources.ParquetSource) against the in-memory ones.

The same events fitted with the same offsets give per-event results that are
bit for bit the same; only the order in which the per-detector and moment
sums are added differs (chunk by chunk, then merged). Those sums are of
O(10⁵) terms of O(1) ns, so their rounding is ~1e-16 × 10⁵ ≈ 1e-11 relative:
1e-9 ns on offsets of a few ns is a generous bound for it, far below any
physical difference (the statistical floor here is ~0.1 ns).
"""

from dataclasses import replace

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from eascal import io
from eascal.calib import calibrate, CalibrationConfig
from eascal.errors import InputError
from eascal.geometry import ArrayGeometry
from eascal.reco.reconstruction import EventSelection
from eascal.sim.simulation import SimulationConfig, simulate
from eascal.sources import MemorySource, ParquetSource, as_source

from helpers import assert_input_error

#: Offsets agree to the rounding of sums taken in another order (module docstring).
TOL_NS = 1e-9
#: Chunks small enough that every dataset is read in many of them.
CHUNK = 20_000


def _with_charge(hits, seed):
    rng = np.random.default_rng(seed)
    return replace(hits, charge=rng.uniform(0.5, 5.0, hits.n_hits))


@pytest.fixture(scope="module")
def geometry():
    return ArrayGeometry.square_grid(6, side=30.0)


@pytest.fixture(scope="module")
def datasets(geometry, tmp_path_factory):
    """name → (path, in-memory Hits): small seeded simulations, partial hits."""
    root = tmp_path_factory.mktemp("sources")
    out = {}

    def add(name, hits, files=1):
        if files == 1:
            path = root / f"{name}.parquet"
            io.write_hits(hits, geometry, path, row_group_size=5_000)
        else:
            # Split at event boundaries into `files` files of a directory.
            path = root / name
            path.mkdir()
            cuts = np.linspace(0, hits.n_events, files + 1).astype(int)
            for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
                lo, hi = hits.event_offsets[a], hits.event_offsets[b]
                part = replace(hits, event_offsets=hits.event_offsets[a:b + 1] - lo,
                               detector_index=hits.detector_index[lo:hi],
                               time_ns=hits.time_ns[lo:hi], event_id=hits.event_id[a:b],
                               charge=None if hits.charge is None else hits.charge[lo:hi],
                               timestamp_ns=None)
                io.write_hits(part, geometry, path / f"part-{k:02d}.parquet")
        out[name] = (path, io.read_hits(path, geometry))

    base = SimulationConfig(n_events=3_000, jitter_ns=1.0, hit_probability=0.6, seed=11)
    add("partial", simulate(geometry, base).hits)
    add("charge", _with_charge(simulate(geometry, replace(base, seed=12)).hits, 5))
    add("premodulated", simulate(geometry, replace(
        base, seed=13, n_events=5_000, harmonics=((1, 0.1, 0.3),))).hits)
    # A noisy detector (wide residuals) and one that is rarely hit.
    prob = np.full(geometry.n_detectors, 0.6)
    prob[3] = 0.01
    sim = simulate(geometry, replace(base, seed=14), hit_probability=prob)
    hits = sim.hits
    noisy = hits.detector_index == 7
    time_ns = hits.time_ns.copy()
    time_ns[noisy] += np.random.default_rng(3).normal(0.0, 8.0, int(noisy.sum()))
    add("unhealthy", replace(hits, time_ns=time_ns))
    add("directory", simulate(geometry, replace(base, seed=15)).hits, files=3)
    return out


def assert_close(x, y, where=""):
    """Equal, floats to 1e-9 relative (the rounding of sums in another order,
    amplified by at most 1/(2δ) = 500 in the finite-difference response k)."""
    if isinstance(x, dict):
        assert x.keys() == y.keys(), where
        for key in x:
            assert_close(x[key], y[key], f"{where}.{key}")
    elif isinstance(x, (list, tuple)):
        assert len(x) == len(y), where
        for i, (u, v) in enumerate(zip(x, y)):
            assert_close(u, v, f"{where}[{i}]")
    elif isinstance(x, float):
        assert y == pytest.approx(x, rel=1e-9, abs=1e-15), where
    else:
        assert x == y, where


def assert_same_result(a, b):
    """Two calibrations of the same data: equal to the rounding of the sums."""
    assert a.passes == b.passes
    assert a.converged == b.converged
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.n_hits, b.n_hits)
    np.testing.assert_array_equal(a.rejected_hits, b.rejected_hits)
    np.testing.assert_allclose(a.offsets_ns, b.offsets_ns, rtol=0, atol=TOL_NS, equal_nan=True)
    np.testing.assert_allclose(a.sigma_ns, b.sigma_ns, rtol=1e-9, equal_nan=True)
    assert a.event_counts == b.event_counts
    assert_close(a.health, b.health, "health")
    assert_close(a.characteristic_plane, b.characteristic_plane, "cp")
    assert_close(a.premodulation, b.premodulation, "premodulation")
    assert_close([h.to_dict() for h in a.harmonics_after],
                 [h.to_dict() for h in b.harmonics_after], "harmonics")
    np.testing.assert_array_equal(a.moments_after.histogram, b.moments_after.histogram)


CASES = {
    "partial hits": ("partial", {}),
    "weights charge": ("charge", {"weights": "charge"}),
    "premodulation auto": ("premodulated", {"premodulation": "auto"}),
    "rejection and chi2 cut": ("partial", {"selection": EventSelection(
        reject_sigma=2.5, max_chi2_ndf=3.0, time_resolution_ns=1.0)}),
    "health exclusions": ("unhealthy", {}),
    "reference detector": ("partial", {"reference_detector": 8}),
    "directory of files": ("directory", {"premodulation": "auto"}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_out_of_core_equals_in_memory(datasets, geometry, case):
    name, options = CASES[case]
    path, hits = datasets[name]
    config = CalibrationConfig(min_hits=50, **options)
    source = ParquetSource(path, geometry, chunk_hits=CHUNK)
    streamed = calibrate(source, geometry, config)
    in_memory = calibrate(hits, geometry, config)
    assert_same_result(in_memory, streamed)
    assert streamed.l_before is None and in_memory.l_before is not None
    assert (source.n_events, source.n_hits) == (hits.n_events, hits.n_hits)


def test_the_unhealthy_case_excludes_detectors(datasets, geometry):
    """The health case does exercise the exclusions it is meant to."""
    _, hits = datasets["unhealthy"]
    result = calibrate(hits, geometry, CalibrationConfig(min_hits=50))
    assert result.status[3] == "too_few_hits"
    assert result.status[7] == "wide_residuals"


def test_prefetch_and_chunk_size_do_not_change_the_result(datasets, geometry):
    path, hits = datasets["partial"]
    config = CalibrationConfig(min_hits=50)
    reference = calibrate(hits, geometry, config)
    for chunk, prefetch in ((2_000, 0), (CHUNK, 2), (10**9, 1)):
        result = calibrate(ParquetSource(path, geometry, chunk_hits=chunk, prefetch=prefetch),
                           geometry, config)
        assert_same_result(reference, result)


def test_csv_input_streams_too(datasets, geometry, tmp_path):
    _, hits = datasets["partial"]
    path = tmp_path / "h.csv"
    io.write_hits_csv(hits, geometry, path)
    config = CalibrationConfig(min_hits=50)
    assert_same_result(calibrate(hits, geometry, config),
                       calibrate(ParquetSource(path, geometry, chunk_hits=CHUNK), geometry,
                                 config))


def test_directions_repeat_the_first_and_last_pass(datasets, geometry):
    path, hits = datasets["partial"]
    config = CalibrationConfig(min_hits=50)
    source = ParquetSource(path, geometry, chunk_hits=CHUNK)
    streamed = calibrate(source, geometry, config)
    in_memory = calibrate(hits, geometry, config)
    ids, before, after = [], [], []
    for event_id, fits in source.directions((source.first_pass, source.last_pass)):
        ids.append(event_id)
        before.append(fits[0])
        after.append(fits[1])
    np.testing.assert_array_equal(np.concatenate(ids), hits.event_id)
    # Before: the same events fitted with offsets 0, the same bits. After:
    # with the offsets of the last pass, equal to TOL_NS (so l, m to
    # ~TOL_NS·c/30 m ≈ 1e-11).
    for fits, l, m, ok, tol in (
            (before, in_memory.l_before, in_memory.m_before, in_memory.ok_before, 0.0),
            (after, in_memory.l_after, in_memory.m_after, in_memory.ok_after, 1e-11)):
        status = np.concatenate([f[0] for f in fits])
        np.testing.assert_array_equal(status == 0, ok)
        np.testing.assert_allclose(np.concatenate([f[1] for f in fits])[ok], l[ok], rtol=0,
                                   atol=tol)
        np.testing.assert_allclose(np.concatenate([f[2] for f in fits])[ok], m[ok], rtol=0,
                                   atol=tol)
    assert streamed.passes == in_memory.passes


# ================================================================ errors
def _count_passes(monkeypatch):
    import eascal.reco.passes

    calls = []
    real = eascal.reco.passes.calibration_pass
    monkeypatch.setattr(eascal.reco.passes, "calibration_pass",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    return calls


def test_check_fails_from_the_schema_alone(datasets, geometry, monkeypatch):
    """weights='charge' without a charge column: no row is read."""
    path, _ = datasets["partial"]
    calls = _count_passes(monkeypatch)
    source = ParquetSource(path, geometry, chunk_hits=CHUNK)
    monkeypatch.setattr(source, "chunks", lambda: pytest.fail("check() read the data"))
    with pytest.raises(InputError) as info:
        calibrate(source, geometry, CalibrationConfig(weights="charge"))
    assert_input_error(info, path, text="'charge' column")
    assert calls == []


def test_use_charge_false_leaves_nothing_to_weight_with(datasets, geometry):
    path, _ = datasets["charge"]
    source = ParquetSource(path, geometry, use_charge=False)
    with pytest.raises(InputError) as info:
        source.check(geometry, CalibrationConfig(weights="charge"))
    assert_input_error(info, path, text="use_charge=False")


def test_another_geometry_is_refused(datasets):
    path, _ = datasets["partial"]
    g = ArrayGeometry.square_grid(6, side=30.0)
    source = ParquetSource(path, g)
    other = ArrayGeometry(g.detector_id + 1000, g.x, g.y, g.z)
    with pytest.raises(ValueError, match="another geometry"):
        source.check(other, CalibrationConfig())


def test_bad_schema_fails_at_construction(geometry, tmp_path):
    path = tmp_path / "bad.parquet"
    pq.write_table(pa.table({"event_id": [1], "detector_id": [0]}), path)
    with pytest.raises(InputError) as info:
        ParquetSource(path, geometry)
    assert_input_error(info, path, column="time_ns", text="missing column")


@pytest.mark.parametrize("prefetch", [0, 1])
def test_bad_row_mid_pass_names_the_file_and_row(datasets, geometry, tmp_path, prefetch):
    """A non-finite time in the second file of a directory, far into the
    dataset: the io message of read_hits, file and row within that file."""
    src, hits = datasets["directory"]
    path = tmp_path / "dir"
    path.mkdir()
    files = sorted(src.iterdir())
    for f in files:
        (path / f.name).write_bytes(f.read_bytes())
    table = pq.read_table(files[1])
    time_ns = table.column("time_ns").to_numpy().copy()
    time_ns[1234] = np.inf
    bad = path / files[1].name
    pq.write_table(table.set_column(2, "time_ns", pa.array(time_ns)), bad)
    with pytest.raises(InputError) as expected:
        io.read_hits(path, geometry)
    source = ParquetSource(path, geometry, chunk_hits=CHUNK, prefetch=prefetch)
    with pytest.raises(InputError) as info:
        calibrate(source, geometry, CalibrationConfig(min_hits=50))
    assert_input_error(info, bad, column="time_ns", row=1234)
    assert str(info.value) == str(expected.value)


def test_charge_that_cannot_weight_names_the_file_and_row(datasets, geometry, tmp_path):
    _, hits = datasets["charge"]
    charge = hits.charge.copy()
    charge[45_432] = 0.0
    path = tmp_path / "h.parquet"
    io.write_hits(replace(hits, charge=charge), geometry, path)
    source = ParquetSource(path, geometry, chunk_hits=CHUNK)
    with pytest.raises(InputError) as info:
        calibrate(source, geometry, CalibrationConfig(weights="charge", min_hits=50))
    assert_input_error(info, path, column="charge", row=45_432, text="cannot weight a fit")


def test_memory_source_is_unchanged(datasets, geometry):
    _, hits = datasets["partial"]
    assert isinstance(as_source(hits), MemorySource)
    source = ParquetSource(datasets["partial"][0], geometry)
    assert as_source(source) is source
    with pytest.raises(TypeError):
        as_source([1, 2, 3])


# =================================================================== CLI
@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    from eascal.cli import main

    out = tmp_path_factory.mktemp("cli") / "sim"
    assert main(["simulate", "--output", str(out), "--events", "4000", "--jitter", "1",
                 "--hit-probability", "0.7", "--seed", "4"]) == 0
    return out


def _calibrate_cli(sim_dir, out, *extra):
    from eascal.cli import main

    return main(["calibrate", str(sim_dir / "hits.parquet"), "--geometry",
                 str(sim_dir / "geometry.csv"), "--output", str(out / "o.csv"),
                 "--min-hits", "50", *extra])


def _one_line(capsys, *needles):
    err = capsys.readouterr().err.strip()
    assert "\n" not in err, err
    for needle in needles:
        assert needle in err, err
    return err


def test_cli_out_of_core_equals_in_memory(sim_dir, tmp_path, capsys):
    """Offsets, summary (truth section included) and report of --chunk-hits
    are those of the in-memory calibration."""
    import json

    results = {}
    for name, extra in (("memory", ()), ("streamed", ("--chunk-hits", "20000"))):
        out = tmp_path / name
        out.mkdir()
        assert _calibrate_cli(sim_dir, out, "--summary", str(out / "s.json"), "--report",
                              str(out / "r.html"), "--truth", str(sim_dir), *extra) == 0
        assert (out / "r.html").stat().st_size > 0
        offsets = np.genfromtxt(out / "o.csv", delimiter=",", names=True)
        results[name] = offsets, json.loads((out / "s.json").read_text())
    (a, sa), (b, sb) = results["memory"], results["streamed"]
    np.testing.assert_allclose(a["offset_ns"], b["offset_ns"], rtol=0, atol=TOL_NS)
    from eascal.io.hits_cache import default_cache_dir

    assert sb["inputs"]["source"] == {"kind": "out_of_core", "chunk_hits": 20000,
                                      "cache_dir": str(default_cache_dir())}
    assert (sa["inputs"]["n_events"], sa["inputs"]["n_hits"]) == \
        (sb["inputs"]["n_events"], sb["inputs"]["n_hits"])
    ta, tb = sa["truth"], sb["truth"]
    assert tb["rms_true_minus_found_ns"] == pytest.approx(ta["rms_true_minus_found_ns"],
                                                          rel=1e-9)
    # The first pass is fitted with offsets 0 either way: the same angles to
    # the bit; the last with offsets equal to TOL_NS: the same histogram, the
    # same median to ~1e-9 relative.
    a_angles, b_angles = ta["space_angle_deg"], tb["space_angle_deg"]
    assert b_angles["median_before"] == a_angles["median_before"]
    assert b_angles["median_after"] == pytest.approx(a_angles["median_after"], rel=1e-9)
    for key in ("edges", "before", "after"):
        assert b_angles[key] == a_angles[key], key


def test_cli_out_of_core_flag_uses_the_default_chunk(sim_dir, tmp_path, capsys):
    import json

    from eascal.sources import DEFAULT_CHUNK_HITS

    assert _calibrate_cli(sim_dir, tmp_path, "--out-of-core", "--summary",
                          str(tmp_path / "s.json")) == 0
    source = json.loads((tmp_path / "s.json").read_text())["inputs"]["source"]
    from eascal.io.hits_cache import default_cache_dir

    # The columnar cache is on by default, in $XDG_CACHE_HOME/eascal (the
    # session's own directory here: tests/conftest.py).
    assert source == {"kind": "out_of_core", "chunk_hits": DEFAULT_CHUNK_HITS,
                      "cache_dir": str(default_cache_dir())}


@pytest.mark.parametrize("extra, needles", [
    (("--out-of-core", "--window", "1h", "--events", "E.parquet", "--summary", "s.json"),
     ("--window and --events need the hits in memory",)),
    (("--chunk-hits", "1000", "--events", "E.parquet"), ("need the hits in memory",)),
    (("--chunk-hits", "0"), ("--chunk-hits",)),
    (("--chunk-hits", "1000", "--partition-hits", "10"), ("need --workers or --scheduler",)),
    (("--workers", "1", "--scheduler", "tcp://127.0.0.1:1"), ("not allowed with",)),
    (("--chunk-hits", "1000", "--weights", "charge"),
     ("hits.parquet", "--weights charge needs a 'charge' column")),
])
def test_cli_usage_errors_of_the_sources(sim_dir, tmp_path, capsys, extra, needles):
    extra = [str(tmp_path / e) if e.endswith((".parquet", ".json")) else e for e in extra]
    assert _calibrate_cli(sim_dir, tmp_path, *extra) == 2
    _one_line(capsys, *needles)
    assert not (tmp_path / "o.csv").exists()


def test_cli_bad_row_mid_pass_is_exit_2_without_output(sim_dir, tmp_path, capsys):
    from eascal.cli import main

    table = pq.read_table(sim_dir / "hits.parquet")
    detector_id = table.column("detector_id").to_numpy().copy()
    detector_id[150_000] = 999
    bad = tmp_path / "bad.parquet"
    pq.write_table(table.set_column(1, "detector_id", pa.array(detector_id)), bad)
    code = main(["calibrate", str(bad), "--geometry", str(sim_dir / "geometry.csv"), "--output",
                 str(tmp_path / "o.csv"), "--summary", str(tmp_path / "s.json"),
                 "--chunk-hits", "20000"])
    assert code == 2
    _one_line(capsys, str(bad), "column 'detector_id'", "row 150000", "not in the geometry")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.parquet"]


# ================================================================ solver
def test_solver_products_merge_over_chunks(datasets, geometry):
    """apply_operator and normal_matrix of the chunks, merged, are those of
    the whole data (sums in another order: 1e-9 relative)."""
    path, hits = datasets["charge"]
    memory = MemorySource(hits)
    streamed = ParquetSource(path, geometry, chunk_hits=CHUNK)
    rng = np.random.default_rng(8)
    offsets = rng.normal(0.0, 1.0, geometry.n_detectors)
    used = np.ones(geometry.n_detectors, dtype=bool)
    used[5] = False
    vectors = rng.normal(size=(3, geometry.n_detectors))
    variance = rng.uniform(0.5, 2.0, geometry.n_detectors)
    selection = EventSelection()
    for method, extra in (("apply_operator", vectors), ("normal_matrix", variance)):
        a = getattr(memory, method)(geometry, offsets, used, "charge", selection, extra)
        b = getattr(streamed, method)(geometry, offsets, used, "charge", selection, extra)
        for name, value in vars(a).items():
            scale = np.max(np.abs(value)) if np.size(value) else 1.0
            np.testing.assert_allclose(vars(b)[name], value, rtol=0, atol=1e-9 * scale,
                                       err_msg=f"{method}.{name}")


@pytest.mark.parametrize("solver", ["direct", "cg"])
def test_out_of_core_solvers_equal_in_memory(datasets, geometry, solver):
    path, hits = datasets["partial"]
    config = CalibrationConfig(min_hits=50, solver=solver)
    a = calibrate(hits, geometry, config)
    b = calibrate(ParquetSource(path, geometry, chunk_hits=CHUNK), geometry, config)
    np.testing.assert_allclose(b.offsets_ns, a.offsets_ns, rtol=0, atol=TOL_NS, equal_nan=True)
    np.testing.assert_allclose(b.sigma_ns, a.sigma_ns, rtol=1e-9, equal_nan=True)
    # The same data reads: with cg, both compute the deflation's products in
    # the pass that measures the residual sums.
    assert b.passes == a.passes
    if solver == "direct":
        assert_same_result(a, b)
