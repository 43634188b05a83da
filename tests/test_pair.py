"""Two-detector stations (eascal.calib.pair): the relative offset from ⟨Δt⟩."""

import numpy as np
import pytest

from eascal import ArrayGeometry, CalibrationConfig, SimulationConfig, calibrate, simulate
from eascal.arrays import hisparc_like
from eascal.errors import InputError


def _difference_error(result, sim):
    """Found minus true Δ_2 − Δ_1, ns."""
    return (result.offsets_ns[1] - result.offsets_ns[0]) - (
        sim.true_offsets_ns[1] - sim.true_offsets_ns[0])


def test_two_detector_station_recovers_the_true_difference_over_seeds():
    """A HiSPARC-like two-detector station (10 m), 5·10⁴ showers, P = 0.8,
    2.5 ns: over 20 seeds the errors divided by the reported σ have mean 0
    (to 4/√20 = 0.9) and an RMS of 1 (within [0.6, 1.5]: χ² of 20 dof at
    the 0.1 % and 99.9 % points, 0.54-1.49)."""
    g = hisparc_like(2)
    pulls = []
    for seed in range(1, 21):
        sim = simulate(g, SimulationConfig(n_events=50_000, hit_probability=0.8, jitter_ns=2.5,
                                           seed=seed))
        result = calibrate(sim.hits, g)
        assert result.status.tolist() == ["ok", "ok"] and result.converged
        assert np.nanmean(result.offsets_ns) == pytest.approx(0.0, abs=1e-12)   # mean gauge
        # The offsets are ∓ half of one difference: its σ is the sum of theirs.
        sigma = result.sigma_ns.sum()
        assert result.floor_ns == pytest.approx(sigma / 2.0)
        pulls.append(_difference_error(result, sim) / sigma)
    pulls = np.array(pulls)
    assert abs(pulls.mean()) < 4.0 / np.sqrt(pulls.size)
    assert 0.6 < np.sqrt(np.mean(pulls ** 2)) < 1.5


def test_height_difference_is_corrected_with_the_mean_cos_zenith():
    """Detector 2 one metre above detector 1: the front reaches it earlier
    by ⟨cosθ⟩ · 1 m/c = 7/8 · 3.34 ns (cos⁶θ); uncorrected that would be a
    2.9 ns error, here the error stays within 4 σ."""
    g = ArrayGeometry([1, 2], [-5.0, 5.0], [0.0, 0.0], [0.0, 1.0])
    sim = simulate(g, SimulationConfig(n_events=50_000, hit_probability=0.8, jitter_ns=2.5, seed=4))
    result = calibrate(sim.hits, g)
    assert abs(_difference_error(result, sim)) < 4.0 * result.sigma_ns.sum()


def test_only_two_usable_detectors_of_a_station_are_calibrated_as_a_pair():
    """A 4-detector station whose detectors 3 and 4 never fire: no plane
    fits, the two live ones are a pair; the reference gauge is honoured."""
    g = hisparc_like(4)
    prob = np.array([0.8, 0.8, 0.0, 0.0])
    sim = simulate(g, SimulationConfig(n_events=20_000, jitter_ns=2.5, seed=5), hit_probability=prob)
    result = calibrate(sim.hits, g, CalibrationConfig(reference_detector=2))
    assert result.status.tolist() == ["ok", "ok", "no_hits", "no_hits"]
    assert result.offsets_ns[1] == 0.0 and result.sigma_ns[1] == 0.0
    assert abs(_difference_error(result, sim)) < 4.0 * result.sigma_ns[0]
    assert [e["reason"] for e in result.health] == ["no_hits", "no_hits"]
    summary = result.summary()
    assert summary["event_counts"]["pair"] > 10_000
    assert summary["statistical_floor_ns"]["residual"] == 0.0


def test_two_detector_station_refuses_auto_premodulation():
    g = hisparc_like(2)
    sim = simulate(g, SimulationConfig(n_events=1_000, seed=1))
    with pytest.raises(InputError, match="two-detector"):
        calibrate(sim.hits, g, CalibrationConfig(premodulation="auto"))


def test_two_detector_station_through_the_command_line(tmp_path):
    """simulate → calibrate with summary, report and truth: exit 0, both
    detectors calibrated, the truth section within 4 σ of the difference."""
    import json

    from eascal.cli import main

    (tmp_path / "g.csv").write_text("detector_id,x,y,z\n1,-5,0,0\n2,5,0,0\n")
    sim_dir = tmp_path / "sim"
    assert main(["simulate", "--geometry", str(tmp_path / "g.csv"), "--events", "20000",
                 "--hit-probability", "0.8", "--jitter", "2.5", "--seed", "1",
                 "--output", str(sim_dir)]) in (0, None)
    out = [str(tmp_path / name) for name in ("off.csv", "s.json", "r.html")]
    assert main(["calibrate", str(sim_dir / "hits.parquet"), "--geometry",
                 str(sim_dir / "geometry.csv"), "--output", out[0], "--summary", out[1],
                 "--report", out[2], "--truth", str(sim_dir)]) in (0, None)
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["detector_counts"]["ok"] == 2
    sigma = summary["characteristic_plane"]["sigma_pair_difference_ns"]
    # The mean-gauge RMS of (true − found) over two detectors is half the difference's error.
    assert summary["truth"]["rms_true_minus_found_ns"] < 4.0 * sigma / 2.0
    assert (tmp_path / "r.html").stat().st_size > 0


def test_two_detector_station_streams_its_hits(tmp_path):
    """In memory, as a MemorySource and streamed in chunks of 1000 hits
    (ParquetSource, ``--out-of-core``): the same Δt samples, so the same
    offsets to the bit; a Dask source is one line of InputError."""
    from eascal.io import write_hits
    from eascal.sources import MemorySource, ParquetSource

    g = hisparc_like(2)
    sim = simulate(g, SimulationConfig(n_events=2_000, hit_probability=0.8, seed=2))
    direct = calibrate(sim.hits, g)
    assert np.array_equal(calibrate(MemorySource(sim.hits), g).offsets_ns, direct.offsets_ns)
    path = tmp_path / "hits.parquet"
    write_hits(sim.hits, g, path)
    source = ParquetSource(path, g, chunk_hits=1_000)
    assert sum(1 for _ in source.chunks()) > 2
    streamed = calibrate(source, g)
    assert np.array_equal(streamed.offsets_ns, direct.offsets_ns)
    assert np.array_equal(streamed.sigma_ns, direct.sigma_ns)
    # A file holds no event without hits: count against the file read whole.
    from eascal.io import read_hits
    assert streamed.event_counts == calibrate(read_hits(path, g), g).event_counts

    class Workers:            # what a DaskSource offers: passes, not chunks
        n_events = None
    with pytest.raises(InputError, match="in one process") as err:
        calibrate(Workers(), g)
    assert "\n" not in str(err.value)


def test_two_detector_station_out_of_core_on_the_command_line(tmp_path):
    """``--out-of-core --chunk-hits`` on a two-detector station: exit 0 and the
    offsets CSV of the run in memory."""
    from eascal.cli import main
    from eascal.io import write_geometry, write_hits

    g = hisparc_like(2)
    sim = simulate(g, SimulationConfig(n_events=3_000, hit_probability=0.8, seed=3))
    write_hits(sim.hits, g, tmp_path / "h.parquet")
    write_geometry(g, tmp_path / "g.csv")
    outputs = {}
    for name, extra in (("memory", []), ("stream", ["--out-of-core", "--chunk-hits", "500"])):
        assert main(["calibrate", str(tmp_path / "h.parquet"), "--geometry",
                     str(tmp_path / "g.csv"), "--output", str(tmp_path / f"{name}.csv"),
                     *extra]) == 0
        outputs[name] = (tmp_path / f"{name}.csv").read_text()
    assert outputs["memory"] == outputs["stream"]
