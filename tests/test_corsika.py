"""Hits from the ground particles of CORSIKA showers (eascal.sim.corsika,
eascal.sim.corsika_showers, eascal.kernels.corsika, ``simulate --corsika``).

The showers are the CORSIKA particle files that hisparc-sapphire ships for its
own tests, read from the installed package: 1_2, a vertical 100 TeV proton,
38,710 ground particles without thinning; 3_4, the same with thinning.
"""

import importlib.util
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from eascal.cli import main
from eascal.errors import InputError
from eascal.frame import C_M_PER_NS
from eascal.geometry import ArrayGeometry
from eascal.sim.corsika import CHARGED, PHOTON, delay_profile, read_corsika
from eascal.sim.corsika_showers import CorsikaShowers, simulate_corsika
from eascal.sim.simulation import SimulationConfig

pytest.importorskip("corsikaio")
_SAPPHIRE = importlib.util.find_spec("sapphire")
if _SAPPHIRE is None:
    pytest.skip("hisparc-sapphire (its CORSIKA test files) is not installed",
                allow_module_level=True)
DATA = Path(_SAPPHIRE.origin).parent / "tests" / "corsika" / "test_data"
PLAIN, THINNED = DATA / "1_2" / "DAT000000", DATA / "3_4" / "DAT000000"
#: 10 × 10 detectors 15 m apart, the issue's array.
GEOMETRY = ArrayGeometry.square_grid(10, side=150.0)


@pytest.fixture(scope="module")
def plain():
    return read_corsika(PLAIN)


@pytest.fixture(scope="module")
def thinned():
    return read_corsika(THINNED)


def _raw_particles(path, thinning):
    import corsikaio

    with corsikaio.CorsikaParticleFile(str(path), thinning=thinning) as f:
        return [ev.particles for ev in f]


def _plane_delays(sim):
    """(δ, ρ, k, event) per hit: Simulation.front_delays, the particles and
    each hit's event."""
    delay, rho = sim.front_delays()
    e = np.repeat(np.arange(sim.hits.n_events), np.diff(sim.hits.event_offsets))
    return delay, rho, sim.hit_particles, e


# --- the reader --------------------------------------------------------------------------

def test_reader_keeps_every_ground_particle_of_the_plain_file(plain):
    raw = _raw_particles(PLAIN, False)[0]
    assert (plain.n_showers, plain.n_particles) == (1, 38_710) == (1, len(raw))
    ids = (raw["particle_description"] // 1000).astype(int)
    assert np.count_nonzero(plain.kind == PHOTON) == np.count_nonzero(ids == 1) == 31_675
    assert np.count_nonzero(plain.kind == CHARGED) == 7_035
    assert np.all(plain.weight == 1.0)
    # vertical primary: the shower plane is the ground, radii are kept (cm → m)
    r_file = np.sort(np.hypot(raw["x"], raw["y"]).astype(float) / 100.0)
    assert np.allclose(np.sort(plain.axis_distance_m), r_file, atol=1e-6)
    # delays: the arrival times less the earliest one
    assert plain.delay_ns.min() == 0.0
    assert np.allclose(np.sort(plain.delay_ns), np.sort(raw["t"] - raw["t"].min()), atol=1e-6)
    assert plain.energy_gev.tolist() == [1e5] and plain.primary.tolist() == [14]


def test_reader_keeps_the_thinning_weights(thinned):
    raw = _raw_particles(THINNED, True)[0]
    assert thinned.n_particles == len(raw) == 2_176
    assert np.array_equal(np.sort(thinned.weight), np.sort(raw["thinning_weight"].astype(float)))
    assert thinned.weight.min() == 1.0 and thinned.weight.max() > 2000
    assert thinned.sizes()[0] == pytest.approx(111_021.47, abs=0.01)


def test_reader_concatenates_files(plain, thinned):
    both = read_corsika([PLAIN, THINNED])
    assert both.n_showers == 2 and both.start.tolist() == [0, 38_710, 38_710 + 2_176]
    assert both.source[0].endswith("1_2/DAT000000#1")


def test_delay_profile_of_the_plain_file(plain):
    """The median particle behind the earliest one in the bins of the issue:
    ~0.1, 0.8, 3, 10, 29 ns (photons included)."""
    median = delay_profile(plain, particles="all")
    assert np.allclose(median, [0.06, 0.77, 3.11, 10.39, 28.99], atol=0.01)
    charged = delay_profile(plain)
    assert np.all(np.diff(charged) > 0)


def _empty_corsika_file(path):
    """A run header and a run end, no event: one record of 21 sub-blocks."""
    raw = PLAIN.read_bytes()
    sub = 273 * 4
    start = raw.find(b"RUNE")
    body = raw[4:4 + sub] + raw[start:start + sub] + bytes(sub * 19)
    path.write_bytes(struct.pack("i", len(body)) + body + struct.pack("i", len(body)))


def test_reader_bad_files_are_one_line(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_corsika(tmp_path / "DAT000009")
    truncated = tmp_path / "DAT000001"
    truncated.write_bytes(PLAIN.read_bytes()[:50_000])
    with pytest.raises(InputError, match="not a CORSIKA particle file") as err:
        read_corsika(truncated)
    assert str(truncated) in str(err.value) and "\n" not in str(err.value)
    empty = tmp_path / "DAT000002"
    _empty_corsika_file(empty)
    with pytest.raises(InputError, match="no shower in this CORSIKA file"):
        read_corsika(empty)


def test_reader_without_corsikaio_says_how_to_install(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "corsikaio", None)
    with pytest.raises(InputError, match=r"pip install 'eascal\[corsika\]'"):
        read_corsika(PLAIN)
    out = tmp_path / "run"
    assert main(["simulate", "--output", str(out), "--corsika", str(PLAIN)]) == 2
    one_line_error(capsys, "pip install 'eascal[corsika]'")
    assert not out.exists()


# --- the sampling -------------------------------------------------------------------------

def _setup(sim, corsika, n_showers):
    """(shower, cos α, sin α) of every event, replayed from the kernels'
    streams: with trigger_hits = 0 event e is attempt e."""
    from eascal.kernels import corsika as kern
    from eascal.sim.directions import direction_law

    g, mgn = sim.geometry, corsika.core_margin_m
    sampling = kern.CorsikaSampling(g.x.min() - mgn, g.x.max() + mgn, g.y.min() - mgn,
                                    g.y.max() + mgn, float(g.centroid()[2]), 0.0)
    law = direction_law(sim.config)
    out = [kern.attempt_setup(sim.config.seed, e, law, sampling, n_showers)
           for e in range(sim.hits.n_events)]
    return [(int(o[6]), o[7], o[8]) for o in out]


@pytest.mark.parametrize("theta_max", [1e-6, 60.0])
def test_hits_are_the_earliest_particle_in_each_footprint(plain, theta_max):
    """Zero offsets, no jitter: each hit time is its plane-front time plus the
    delay of the earliest charged particle in its footprint (a disc of area
    A cosθ in the shower plane), its charge their number; a detector without
    particle is not hit. Checked by a brute-force search over all particles."""
    corsika = CorsikaShowers(detector_area_m2=4.0, trigger_hits=0, core_margin_m=20.0)
    config = SimulationConfig(n_events=40, offset_spread_ns=0.0, jitter_ns=0.0, seed=5,
                              theta_max_deg=theta_max)
    sim = simulate_corsika(GEOMETRY, config, corsika, library=plain)
    lib = plain.of_kinds("charged")
    setups = _setup(sim, corsika, lib.n_showers)
    g = GEOMETRY
    n_compared = 0
    for e, (shower, ca, sa) in enumerate(setups):
        l, m, n = sim.l[e], sim.m[e], sim.n[e]
        st = np.sqrt(1 - n * n)
        cp, sp = (l / st, m / st) if st > 0 else (1.0, 0.0)
        d = np.stack([g.x - sim.core_x[e], g.y - sim.core_y[e], g.z - g.centroid()[2]])
        a1 = -sp * d[0] + cp * d[1]
        a2 = -n * cp * d[0] - n * sp * d[1] + st * d[2]
        su, sv = ca * a1 + sa * a2, -sa * a1 + ca * a2
        dist2 = (su[:, None] - lib.u[None]) ** 2 + (sv[:, None] - lib.v[None]) ** 2
        inside = dist2 < 4.0 * n / np.pi
        k = inside.sum(axis=1)
        first = np.where(inside, lib.delay_ns[None], np.inf).min(axis=1)
        plane = sim.t0_ns[e] - (l * g.x + m * g.y + n * g.z) / C_M_PER_NS
        lo, hi = sim.hits.event_offsets[e], sim.hits.event_offsets[e + 1]
        hit = sim.hits.detector_index[lo:hi]
        assert hit.tolist() == np.flatnonzero(k > 0).tolist()
        assert np.allclose(sim.hits.time_ns[lo:hi], plane[hit] + first[hit], atol=1e-9)
        assert sim.hits.charge[lo:hi].tolist() == k[hit].tolist()
        n_compared += hit.size
    assert n_compared > 200


def test_rotations_and_tilts_keep_the_delay_statistics(plain):
    """Over many events on a cos⁶θ sky, the mean earliest-particle delay of
    the hits at axis distance ρ is the one a brute-force search over the
    file's particles gives at random points of the same ring (footprints of
    the events' cosθ), within 4 combined standard errors."""
    corsika = CorsikaShowers(trigger_hits=1)
    sim = simulate_corsika(GEOMETRY, SimulationConfig(n_events=4_000, offset_spread_ns=0.0,
                                                      seed=8), corsika, library=plain)
    delay, rho, _, _ = _plane_delays(sim)
    lib = plain.of_kinds("charged")
    rng = np.random.default_rng(3)
    for lo, hi in [(3.0, 10.0), (10.0, 20.0), (20.0, 40.0)]:
        sel = (rho >= lo) & (rho < hi)
        assert sel.sum() > 300
        got = delay[sel]
        # random points uniform in the ring, footprints of area A cosθ
        n_points = 30_000
        r = np.sqrt(rng.uniform(lo * lo, hi * hi, n_points))
        phi = rng.uniform(0, 2 * np.pi, n_points)
        cos_t = sim.n[rng.integers(0, sim.hits.n_events, n_points)]
        pu, pv = r * np.cos(phi), r * np.sin(phi)
        near = np.flatnonzero(np.abs(lib.axis_distance_m - 0.5 * (lo + hi)) < 0.5 * (hi - lo) + 1)
        du = pu[:, None] - lib.u[near][None]
        dv = pv[:, None] - lib.v[near][None]
        inside = du * du + dv * dv < (cos_t / np.pi)[:, None]
        hit = inside.any(axis=1)
        want = np.where(inside, lib.delay_ns[near][None], np.inf).min(axis=1)[hit]
        error = np.hypot(got.std() / np.sqrt(got.size), want.std() / np.sqrt(want.size))
        assert abs(got.mean() - want.mean()) < 4 * error, (lo, hi, got.mean(), want.mean())


def test_seeded_and_independent_of_the_thread_count(plain):
    import numba

    config = SimulationConfig(n_events=1_000, jitter_ns=1.0, seed=11)
    runs = []
    before = numba.get_num_threads()
    try:
        for threads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(threads)
            runs.append(simulate_corsika(GEOMETRY, config, CorsikaShowers(), library=plain))
    finally:
        numba.set_num_threads(before)
    a, b = runs
    for name in ("event_offsets", "detector_index", "time_ns", "charge"):
        assert np.array_equal(getattr(a.hits, name), getattr(b.hits, name))
    assert np.array_equal(a.core_x, b.core_x) and a.n_attempts == b.n_attempts
    other = simulate_corsika(GEOMETRY, SimulationConfig(n_events=1_000, jitter_ns=1.0, seed=12),
                             CorsikaShowers(), library=plain)
    assert not np.array_equal(other.core_x, a.core_x)


# --- every option acts ----------------------------------------------------------------------

def _run(plain, n_events=2_000, seed=21, **options):
    config = SimulationConfig(n_events=n_events, offset_spread_ns=0.0, seed=seed)
    return simulate_corsika(GEOMETRY, config, CorsikaShowers(**options), library=plain)


def test_larger_detectors_see_more_particles(plain):
    # every attempt kept: the same showers and cores (the streams do not
    # depend on the area), 4× the footprint
    small, large = _run(plain, trigger_hits=0), _run(plain, detector_area_m2=4.0, trigger_hits=0)
    assert large.hits.n_hits / large.hits.n_events > 2 * small.hits.n_hits / small.hits.n_events
    assert large.hit_particles.mean() > small.hit_particles.mean()


def test_all_particles_add_the_photons(plain):
    charged, everything = _run(plain, trigger_hits=0), _run(plain, particles="all", trigger_hits=0)
    assert everything.hits.n_hits > 2 * charged.hits.n_hits
    assert everything.size[0] == 38_710 and charged.size[0] == 7_035


def test_core_margin_bounds_the_cores(plain):
    wide, narrow = _run(plain), _run(plain, core_margin_m=10.0)
    assert np.abs(narrow.core_x).max() <= 67.5 + 10.0 < np.abs(wide.core_x).max()
    assert narrow.trigger_efficiency > wide.trigger_efficiency


def test_trigger_hits_sets_the_fewest_hits(plain):
    sim = _run(plain, trigger_hits=12)
    assert np.diff(sim.hits.event_offsets).min() >= 12
    assert sim.trigger_efficiency < _run(plain).trigger_efficiency


def test_plane_front_control_keeps_the_hits_and_drops_the_delays(plain):
    real, plane = _run(plain), _run(plain, plane_front=True)
    assert np.array_equal(real.hits.detector_index, plane.hits.detector_index)
    assert np.array_equal(real.hits.charge, plane.hits.charge)
    delay_real, *_ = _plane_delays(real)
    delay_plane, *_ = _plane_delays(plane)
    assert np.allclose(delay_plane, 0.0, atol=1e-9) and np.median(delay_real) > 1.0


def test_efficiency_and_jitter_act(plain):
    full, half = _run(plain), simulate_corsika(
        GEOMETRY, SimulationConfig(n_events=2_000, offset_spread_ns=0.0, seed=21),
        CorsikaShowers(trigger_hits=0), hit_probability=np.full(100, 0.5), library=plain)
    jittered = simulate_corsika(
        GEOMETRY, SimulationConfig(n_events=2_000, offset_spread_ns=0.0, seed=21, jitter_ns=1.0),
        CorsikaShowers(plane_front=True), library=plain)
    assert half.hits.n_hits < 0.6 * _run(plain, trigger_hits=0).hits.n_hits
    delay, *_ = _plane_delays(jittered)
    assert delay.std() == pytest.approx(1.0, abs=0.05)
    assert full.hits.n_hits > 0


def test_readout_window_noise_on_real_fronts(plain):
    """2 kHz per detector over 10 µs (p = 1 − e^(−0.02) a detector and
    event): the shower hits are those of the noiseless run (the noise has
    streams of its own), the noise pulses per event are Binomial(100, p)
    (their count over 2,000 events within 5 σ), the noise-only hits lie
    in the window about the trigger (the 3rd earliest shower hit), and the
    trigger counts shower hits only."""
    clean = _run(plain, trigger_hits=3)
    noisy = _run(plain, trigger_hits=3, noise_rate_hz=2_000.0, noise_window_ns=10_000.0)
    assert np.array_equal(clean.l, noisy.l) and np.array_equal(clean.core_x, noisy.core_x)
    shower = noisy.hit_particles > 0
    # Shower hits whose time a noise pulse did not replace are the noiseless hits.
    kept = shower & ~noisy.hit_is_noise
    key = lambda sim, mask: set(zip(np.repeat(np.arange(sim.hits.n_events),
                                              np.diff(sim.hits.event_offsets))[mask],
                                    sim.hits.detector_index[mask], sim.hits.time_ns[mask]))
    clean_hits = key(clean, np.ones(clean.hits.n_hits, bool))
    assert key(noisy, kept) <= clean_hits
    assert int(shower.sum()) == clean.hits.n_hits
    p = -np.expm1(-2_000.0 * 1e-9 * 10_000.0)
    expected, sd = 2_000 * 100 * p, np.sqrt(2_000 * 100 * p * (1 - p))
    pulses = int(noisy.hit_is_noise.sum())       # one first pulse per noisy detector
    only = ~shower
    # A noise pulse later than the shower hit it competes with is not seen:
    # the noise-only hits plus the replaced ones are a lower bound.
    assert pulses <= expected + 5 * sd and only.sum() > 0.5 * expected
    event = np.repeat(np.arange(noisy.hits.n_events), np.diff(noisy.hits.event_offsets))
    trigger = np.array([np.sort(noisy.hits.time_ns[(event == e) & shower])[2]
                        for e in range(noisy.hits.n_events)])
    late = noisy.hits.time_ns[only] - trigger[event[only]]
    assert np.all(np.abs(late) <= 5_000.0)
    assert np.bincount(event[shower], minlength=noisy.hits.n_events).min() >= 3


def test_the_noise_window_calibrates_noisy_real_fronts(plain):
    """The plane-front control with 2 kHz over 10 µs (≈ 2 noise hits an
    event of ≈ 8 shower hits): without a noise window the offsets are tens
    of ns off (42 ns at this seed); with ``noise_window_ns`` = 300 and the
    robust rejection they are back within 3 floors of the truth (1.5 at
    this seed; the noise-free plane control sits at about 1 floor,
    docs/realism.md, and an RMS over 100 offsets scatters by about
    1/√200 = 7 % about its expectation: 3 floors is a failure, not chance)."""
    import warnings
    from eascal import CalibrationConfig, calibrate
    from eascal.reco.selection import EventSelection

    config = SimulationConfig(n_events=8_000, offset_spread_ns=3.0, jitter_ns=1.0, seed=4)
    sim = simulate_corsika(GEOMETRY, config, CorsikaShowers(
        plane_front=True, noise_rate_hz=2_000.0, noise_window_ns=10_000.0), library=plain)
    truth = sim.true_offsets_ns - sim.true_offsets_ns.mean()

    def error(selection):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = calibrate(sim.hits, GEOMETRY, CalibrationConfig(selection=selection))
        err = result.offsets_ns[result.ok] - truth[result.ok]
        return float(np.sqrt(np.mean((err - err.mean()) ** 2))), result.floor_ns

    raw, _ = error(EventSelection())
    windowed, floor = error(EventSelection(noise_window_ns=300.0, reject_sigma=4.0))
    assert raw > 10.0 and windowed < 3.0 * floor


def test_the_simulation_refuses_bad_settings(plain):
    with pytest.raises(InputError, match="detector_area_m2 must be > 0"):
        CorsikaShowers(detector_area_m2=0.0)
    with pytest.raises(InputError, match="noise_rate_hz must be >= 0"):
        CorsikaShowers(noise_rate_hz=-1.0)
    with pytest.raises(InputError, match="noise_window_ns must be > 0"):
        CorsikaShowers(noise_window_ns=0.0)
    with pytest.raises(InputError, match="exceeds the 100 detectors"):
        _run(plain, trigger_hits=101)
    with pytest.raises(InputError, match="offsets must be 100 finite numbers"):
        simulate_corsika(GEOMETRY, SimulationConfig(n_events=10), CorsikaShowers(),
                         offsets_ns=np.zeros(3), library=plain)


# --- the command line ---------------------------------------------------------------------

def one_line_error(capsys, text):
    err = capsys.readouterr().err
    assert text in err and err.count("\n") == 1, err


@pytest.mark.parametrize("make, text", [
    (lambda p: None, "no such file"),
    (lambda p: p.write_bytes(PLAIN.read_bytes()[:30_000]), "not a CORSIKA particle file"),
    (_empty_corsika_file, "no shower in this CORSIKA file"),
])
def test_cli_bad_corsika_file_is_one_line_and_exit_2(tmp_path, capsys, make, text):
    bad = tmp_path / "DAT000003"
    make(bad)
    out = tmp_path / "run"
    assert main(["simulate", "--output", str(out), "--corsika", str(PLAIN), str(bad),
                 "--events", "100"]) == 2
    one_line_error(capsys, text)
    assert not out.exists()


def test_cli_refuses_mixed_options(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--output", str(out), "--detector-area", "2"]) == 2
    one_line_error(capsys, "the CORSIKA options need --corsika")
    assert main(["simulate", "--output", str(out), "--corsika", str(PLAIN), "--realistic"]) == 2
    one_line_error(capsys, "exclude each other")
    assert not out.exists()


def test_cli_simulate_corsika_with_noise(tmp_path):
    """``--noise-rate`` and ``--readout-window`` act with ``--corsika``: more
    hits than the same showers without noise."""
    from eascal import io
    n_hits = []
    for name, extra in (("clean", []), ("noisy", ["--noise-rate", "20000",
                                                  "--readout-window", "10000"])):
        out = tmp_path / name
        assert main(["simulate", "--output", str(out), "--corsika", str(PLAIN),
                     "--events", "300", "--seed", "3", *extra]) == 0
        geometry = io.read_geometry(out / "geometry.csv")
        n_hits.append(io.read_hits(out / "hits.parquet", geometry).n_hits)
    # 20 kHz × 10 µs: p = 0.18 a detector, about 18 noise hits an event.
    assert n_hits[1] > n_hits[0] + 300 * 10


def test_cli_simulate_corsika_then_calibrate(tmp_path, capsys):
    import json

    run = tmp_path / "run"
    assert main(["simulate", "--output", str(run), "--corsika", str(PLAIN), str(THINNED),
                 "--events", "3000", "--grid", "10x10:150", "--seed", "4"]) == 0
    summary = tmp_path / "s.json"
    assert main(["calibrate", str(run / "hits.parquet"), "--geometry", str(run / "geometry.csv"),
                 "--output", str(tmp_path / "o.csv"), "--summary", str(summary), "--truth",
                 str(run), "--min-hits", "10", "--front-slope", "0.05", "--fit-front-slope",
                 "--max-passes", "20"]) == 0, capsys.readouterr().err
    s = json.loads(summary.read_text())
    # better than no calibration: the true offsets have an RMS of 3 ns (±0.2 ns
    # for 100 detectors); at 3,000 showers the floor is ~1.5 ns
    assert s["truth"]["rms_true_minus_found_ns"] < 2.5
