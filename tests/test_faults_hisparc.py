"""Bad HiSPARC input: one line, exit 2, nothing written (issue 13 item 4).

The files are HiSPARC ESD tables written with PyTables in sapphire's schema
(:func:`eascal.io.hisparc_esd.write_esd`), each broken in one way; the rows
join the fault matrix (tests/fault_matrix.py, docs/faults.md).
"""

from __future__ import annotations


import numpy as np
import pytest
import tables

from helpers import assert_refused

from eascal.cli.exit_codes import EXIT_BAD_INPUT
from eascal.io.hisparc_esd import write_esd

CAL = "calibrate {bad}/%s --geometry hisparc --output {out}/o.csv"

#: (command line, exit code, fragment of the one-line message)
CASES = [
    (CAL % "no_events.h5", EXIT_BAD_INPUT, "no 'events' table"),
    (CAL % "two.h5 --hisparc-station 999", EXIT_BAD_INPUT, "no station 999"),
    (CAL % "two.h5", EXIT_BAD_INPUT, "stations 501, 510: choose one with --hisparc-station"),
    (CAL % "no_t3.h5", EXIT_BAD_INPUT, "no column 't3'"),
    (CAL % "corrupt.h5", EXIT_BAD_INPUT, "not a readable HDF5 file"),
    (CAL % "unknown_station.h5", EXIT_BAD_INPUT, "no layout of station 9999"),
    (CAL % "no_group.h5", EXIT_BAD_INPUT, "no station_N group"),
    ("calibrate {bad}/one.h5 --geometry hisparc --output {out}/o.csv --hisparc-offsets-output "
     "{out}/o.txt", EXIT_BAD_INPUT, "must end in .tsv"),
    ("calibrate {bad}/one.csv --geometry {bad}/g.csv --output {out}/o.csv "
     "--hisparc-station 501", EXIT_BAD_INPUT, "--hisparc-station applies to a HiSPARC .h5"),
    ("calibrate {bad}/one.csv --geometry hisparc --output {out}/o.csv", EXIT_BAD_INPUT,
     "--geometry hisparc needs a HiSPARC .h5 input"),
    ("calibrate {bad}/one.csv --geometry {bad}/g.csv --output {out}/o.csv "
     "--hisparc-offsets-output {out}/o.tsv", EXIT_BAD_INPUT, "needs the events' times"),
    ("convert {bad}/one.h5 {out}/copy.h5 --geometry hisparc", EXIT_BAD_INPUT,
     "must end in .parquet, .csv or .root"),
]

T0 = 1_457_568_000 * 10**9  # 2016-03-10, a date with a layout of 501 and 510 in sapphire


def _events(n=50, seed=1):
    rng = np.random.default_rng(seed)
    t = rng.uniform(0.0, 30.0, (n, 4)).round() * 2.5
    return np.arange(n), T0 + np.arange(n) * 10**9, t, np.ones((n, 4))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    bad = tmp_path_factory.mktemp("faults_hisparc")
    write_esd(bad / "one.h5", 501, *_events())
    write_esd(bad / "two.h5", 501, *_events())
    write_esd(bad / "two.h5", 510, *_events(seed=2))
    write_esd(bad / "unknown_station.h5", 9999, *_events())
    with tables.open_file(str(bad / "no_events.h5"), "w") as h5:
        h5.create_group("/hisparc/cluster_amsterdam", "station_501", createparents=True)
    with tables.open_file(str(bad / "no_t3.h5"), "w") as h5:
        g = h5.create_group("/hisparc/cluster_amsterdam", "station_501", createparents=True)
        h5.create_table(g, "events", {"event_id": tables.UInt32Col(pos=0),
                                      "ext_timestamp": tables.UInt64Col(pos=1),
                                      "t1": tables.Float32Col(pos=2),
                                      "t2": tables.Float32Col(pos=3)})
    write_esd(bad / "no_group.h5", 501, *_events())
    with tables.open_file(str(bad / "no_group.h5"), "a") as h5:  # /events, as sapphire's tests
        h5.move_node("/hisparc/cluster_amsterdam/station_501/events", "/")
        h5.remove_node("/hisparc", recursive=True)
    data = (bad / "one.h5").read_bytes()
    (bad / "corrupt.h5").write_bytes(data[: len(data) // 3])
    (bad / "one.csv").write_text("event_id,detector_id,time_ns\n1,1,0.5\n1,2,1.5\n1,3,2.5\n")
    (bad / "g.csv").write_text("detector_id,x,y\n1,0,0\n2,10,0\n3,0,10\n")
    return {"bad": bad}


@pytest.mark.parametrize("command, code, fragment", CASES)
def test_bad_hisparc_input(files, tmp_path, capsys, command, code, fragment):
    assert_refused(capsys, command, code, fragment, tmp_path, files["bad"], **files)
