"""HiSPARC ESD files (issue 13 item 4): the real events sapphire ships in its
test data, station layouts from sapphire, and simulated stations in the same
schema whose offsets the calibration must find."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import tables

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # sapphire warns at import (astropy missing)
    import sapphire

from eascal import ArrayGeometry, SimulationConfig, io, simulate
from eascal.arrays import hisparc_like
from eascal.cli import main
from eascal.errors import InputError
from eascal.io.hisparc import (HISPARC_INSTALL, HisparcInput, data_timestamp, import_tables,
                               station_geometry)
from eascal.io.hisparc_esd import esd_from_hits, write_esd

#: The ESD test data of sapphire (read where it is installed, never copied).
SAPPHIRE_TESTS = Path(sapphire.__file__).parent / "tests"
#: (file, station, the group of its events table): every ESD events table there.
REAL = [
    ("test_data/esd_coincidence_data.h5", 501, "/hisparc/cluster_amsterdam/station_501/events"),
    ("test_data/esd_coincidence_data.h5", 510, "/hisparc/cluster_amsterdam/station_510/events"),
    ("analysis/test_data/esd_coincidences.h5", 501, "/station_501/events"),
    ("analysis/test_data/esd_coincidences.h5", 502, "/station_502/events"),
]
FOUR = ArrayGeometry([1, 2, 3, 4], [0.0, 5.0, 0.0, 5.0], [0.0, 0.0, 5.0, 5.0])


def _expected_hits(path, node):
    """The hits of a table computed here from its columns: every t_i >= 0."""
    with tables.open_file(str(path)) as h5:
        table = h5.get_node(node)
        t = np.column_stack([table.col(f"t{i}") for i in range(1, 5)]).astype(np.float64)
        n = np.column_stack([table.col(f"n{i}") for i in range(1, 5)]).astype(np.float64)
        ids = table.col("event_id").astype(np.int64)
    events, detectors, times, charges = [], [], [], []
    for k in range(t.shape[0]):
        for i in range(4):
            if t[k, i] >= 0:
                events.append(ids[k]); detectors.append(i + 1)
                times.append(t[k, i]); charges.append(n[k, i])
    return np.array(events), np.array(detectors), np.array(times), np.array(charges)


@pytest.mark.parametrize("name, station, node", REAL)
def test_real_hisparc_events_are_the_non_negative_times(name, station, node):
    path = SAPPHIRE_TESTS / name
    hits = io.read_hits(path, FOUR, layout=HisparcInput(station))
    events, detectors, times, charges = _expected_hits(path, node)
    counts = np.diff(hits.event_offsets)
    assert hits.n_hits == times.size > 0
    np.testing.assert_array_equal(np.repeat(hits.event_id, counts), events)
    np.testing.assert_array_equal(FOUR.detector_id[hits.detector_index], detectors)
    np.testing.assert_array_equal(hits.time_ns, times)
    np.testing.assert_array_equal(hits.charge, charges)


def test_station_layout_is_sapphires_cluster_layout():
    """510 has four detectors in sapphire's current data too, so its
    HiSPARCStations object gives the same layout, relative to the GPS."""
    import warnings

    from sapphire.clusters import HiSPARCStations

    path = SAPPHIRE_TESTS / "test_data/esd_coincidence_data.h5"
    station, when = data_timestamp(path, HisparcInput(510))
    ours = station_geometry(station, when)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cluster = HiSPARCStations([510], force_stale=True)
    cluster.set_timestamp(when)
    site = cluster.get_station(510)
    gps = np.array(site.get_coordinates()[:3])
    theirs = np.array([d.get_coordinates() for d in site.detectors]) - gps
    np.testing.assert_allclose(np.column_stack([ours.x, ours.y, ours.z]), theirs, atol=1e-9)
    assert ours.detector_id.tolist() == [1, 2, 3, 4]


def test_convert_real_file_with_sapphire_layout_writes_it(tmp_path, capsys):
    src = SAPPHIRE_TESTS / "test_data/esd_coincidence_data.h5"
    assert main(["convert", str(src), str(tmp_path / "h.parquet"), "--geometry", "hisparc",
                 "--hisparc-station", "510", "--geometry-output", str(tmp_path / "g.csv")]) == 0
    written = io.read_geometry(tmp_path / "g.csv")
    expected = station_geometry(*data_timestamp(src, HisparcInput(510)))
    np.testing.assert_array_equal(written.x, expected.x)
    hits = io.read_hits(tmp_path / "h.parquet", written)
    assert hits.n_hits == _expected_hits(src, REAL[1][2])[2].size


T0 = 1_457_568_000 * 10**9  # 2016-03-10 00:00 UTC


@pytest.fixture(scope="module")
def station(tmp_path_factory):
    """A simulated four-detector station, two days of 10^4 showers each,
    written as HiSPARC ESD (times after the first hit, float32 as HiSPARC
    stores them), with its known offsets."""
    d = tmp_path_factory.mktemp("hisparc_sim")
    geometry = hisparc_like(4)
    sim = simulate(geometry, SimulationConfig(n_events=20_000, seed=11, hit_probability=0.8,
                                              jitter_ns=2.5))
    t, n = esd_from_hits(sim.hits, geometry)
    ext = T0 + np.linspace(0, 2 * 86400 * 10**9 - 1, sim.hits.n_events).astype(np.int64)
    write_esd(d / "s501.h5", 501, sim.hits.event_id, ext, t, n)
    io.write_geometry(geometry, d / "g.csv")
    return d, geometry, sim.true_offsets_ns


def _relative(found, geometry):
    return found - found[list(geometry.detector_id).index(2)]


def test_simulated_station_offsets_found_and_written_as_sapphires_table(station, tmp_path):
    d, geometry, true = station
    table = tmp_path / "o.tsv"
    assert main(["calibrate", str(d / "s501.h5"), "--geometry", str(d / "g.csv"), "--output",
                 str(tmp_path / "o.csv"), "--hisparc-offsets-output", str(table), "-q"]) == 0
    off = np.genfromtxt(tmp_path / "o.csv", delimiter=",", names=True, dtype=None)
    # sapphire's own reader of the table (api.Station._get_tsv): comments skipped.
    rows = np.atleast_1d(np.genfromtxt(table, delimiter="\t", dtype=None,
                                       names=("timestamp", "offset1", "offset2", "offset3",
                                              "offset4")))
    assert rows.size == 1 and rows["timestamp"][0] == T0 // 10**9
    found = np.array([rows[f"offset{i}"][0] for i in (1, 2, 3, 4)])
    assert found[1] == 0.0
    np.testing.assert_allclose(found, _relative(off["offset_ns"], geometry), atol=5e-4)
    # Each relative offset within 4 (σ_i + σ_2): the bound on the error of a
    # difference whatever the correlation of the two estimates.
    sigma = off["sigma_ns"]
    bound = 4 * (sigma + sigma[1])
    assert np.all(np.abs(found - _relative(true, geometry)) <= bound), (found, true, bound)
    assert np.all(sigma < 0.5)
    # HiSPARC's own daily method on the same file (sapphire.analysis.calibration:
    # a Gaussian fit to the t_j - t_2 histogram) agrees within 4 of the two
    # errors combined (its fit's error; ours of a difference, as above).
    from sapphire.analysis.calibration import determine_detector_timing_offset

    with tables.open_file(str(d / "s501.h5")) as h5:
        events = h5.root.hisparc.cluster_amsterdam.station_501.events
        t = np.array([events.col(f"t{i}") for i in (1, 2, 3, 4)], dtype=np.float64)
    for j in (0, 2, 3):
        both = (t[j] >= 0) & (t[1] >= 0)
        theirs, their_sigma = determine_detector_timing_offset((t[j] - t[1])[both], 0.0)
        assert abs(theirs - found[j]) <= 4 * np.hypot(their_sigma, sigma[j] + sigma[1])


def test_simulated_station_out_of_core_is_the_in_memory_calibration(station, tmp_path):
    """The streamed passes read the .h5 file chunk by chunk; the offsets are
    those in memory to rounding (1e-9 ns, tests/test_documented_paths.py)."""
    d = station[0]
    for name, extra in (("mem", []), ("ooc", ["--out-of-core", "--chunk-hits", "20000"])):
        assert main(["calibrate", str(d / "s501.h5"), "--geometry", str(d / "g.csv"),
                     "--output", str(tmp_path / f"{name}.csv"), "-q", *extra]) == 0
    mem, ooc = (np.genfromtxt(tmp_path / f"{n}.csv", delimiter=",", names=True, dtype=None)
                for n in ("mem", "ooc"))
    np.testing.assert_allclose(ooc["offset_ns"], mem["offset_ns"], rtol=0, atol=1e-9)


def test_simulated_station_day_by_day_from_ext_timestamp(station, tmp_path):
    d, geometry, true = station
    table = tmp_path / "o.tsv"
    assert main(["calibrate", str(d / "s501.h5"), "--geometry", str(d / "g.csv"), "--output",
                 str(tmp_path / "o.csv"), "--window", "1d", "--windows-output",
                 str(tmp_path / "w.csv"), "--hisparc-offsets-output", str(table), "-q"]) == 0
    rows = np.genfromtxt(table, delimiter="\t")
    assert rows[:, 0].tolist() == [T0 // 10**9, T0 // 10**9 + 86400]
    sigma = np.genfromtxt(tmp_path / "o.csv", delimiter=",", names=True, dtype=None)["sigma_ns"]
    # Half the events a window: σ grows by √2.
    bound = 4 * np.sqrt(2) * (sigma + sigma[1])
    for row in rows[:, 1:]:
        assert np.all(np.abs(row - _relative(true, geometry)) <= bound), (row, true)


def test_reconstruct_real_station_with_its_layout(tmp_path):
    src = SAPPHIRE_TESTS / "analysis/test_data/esd_coincidences.h5"
    assert main(["reconstruct", str(src), "--hisparc-station", "502", "--geometry", "hisparc",
                 "--output", str(tmp_path / "e.parquet"), "--geometry-output",
                 str(tmp_path / "g.csv"), "-q"]) == 0
    events = io.read_events(tmp_path / "e.parquet")
    # Every event with a hit gets a row (an event without one is no event).
    np.testing.assert_array_equal(events["event_id"],
                                  np.unique(_expected_hits(src, REAL[3][2])[0]))
    assert io.read_geometry(tmp_path / "g.csv").n_detectors == 4


@pytest.mark.parametrize("module", ["tables", "sapphire"])
def test_without_the_extra_one_line_names_it(monkeypatch, module):
    from eascal.io.hisparc import import_sapphire

    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(InputError, match=r"pip install 'eascal\[hisparc\]'"):
        import_tables() if module == "tables" else import_sapphire()
    assert HISPARC_INSTALL == "pip install 'eascal[hisparc]'"
