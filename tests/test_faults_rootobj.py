"""Fault matrix, ROOT object trees: the layouts of split event classes that
eascal cannot read (docs/conventions.md §5), on the command line.

Each row of CASES is a command line (``{root}``: tests/data/root, the trees
ROOT wrote by tests/data/root/make_fixtures.py: ``km2a_clones.root`` and
``km2a_vector.root`` with tree ``event``, ``km2a_bad.root`` with trees
``unsplit``, ``nested`` and ``float32``; ``{out}``: an empty output folder),
the exit code and a fragment of the one line on stderr. Every case also
checks that nothing is written, that the fixtures are untouched and that no
traceback reaches the user.
"""

from pathlib import Path

import pytest

from helpers import assert_refused

pytest.importorskip("uproot")
pytest.importorskip("awkward")

from eascal.cli.exit_codes import EXIT_BAD_INPUT  # noqa: E402

ROOT_DATA = Path(__file__).resolve().parent / "data" / "root"
GEO = " --geometry {root}/source/geometry.csv"
REC = "reconstruct {root}/%s --tree %s" + GEO + " --output {out}/e.parquet"
CAL = "calibrate {root}/%s --tree %s" + GEO + " --output {out}/o.csv"
#: The branches of the issue's command line.
KM2A = ("--branch event_id=Event/ev_n --branch detector_id=Event/HitsE/HitsE.id "
        "--branch time_ns=Event/HitsE/HitsE.time")
JAGGED = " --layout jagged "
EVENTS = REC % ("km2a_clones.root", "event")
VECTOR = CAL % ("km2a_vector.root", "event")

#: (command line, exit code, fragment of the one-line message)
CASES = [
    (EVENTS + " " + KM2A, EXIT_BAD_INPUT,
     ("column 'Event/HitsE/HitsE.id': is a variable-length array (int32_t[]), but a flat tree "
      "has one value per entry (is the tree jagged?)")),
    (EVENTS + JAGGED + KM2A.replace("Event/HitsE/HitsE.id", "Event/HitsE"), EXIT_BAD_INPUT,
     "column 'Event/HitsE': is a split TClonesArray* (members HitsE.fUniqueID"),
    (VECTOR + JAGGED + KM2A.replace("Event/ev_n", "Event"), EXIT_BAD_INPUT,
     "give the branch of one member, e.g. 'Event/ev_n'"),
    (EVENTS + JAGGED + KM2A.replace("HitsE/HitsE.time", "HitsM/HitsM.time"), EXIT_BAD_INPUT,
     "where 'Event/HitsM/HitsM.time' has 2: the arrays of one entry must have one value per hit"),
    (EVENTS + JAGGED + KM2A.replace("HitsE.time", "HitsE.tme"), EXIT_BAD_INPUT,
     "missing branch in tree 'event'"),
    (EVENTS + JAGGED + KM2A.replace("Event/ev_n", "@entry") + " --branch charge=@entry",
     EXIT_BAD_INPUT, "gives branch '@entry' to two fields"),
    (EVENTS + JAGGED + KM2A + " --branch charge=@entry", EXIT_BAD_INPUT,
     "'@entry' (the entry number) can be the event_id only"),
    (EVENTS + " " + KM2A.replace("Event/ev_n", "@entry"), EXIT_BAD_INPUT,
     "event_id '@entry' (the entry number) needs the jagged layout"),
    (EVENTS + JAGGED + KM2A.replace("Event/HitsE/HitsE.time", "HitsE.id"), EXIT_BAD_INPUT,
     "give each field a branch of its own name"),
    (REC % ("km2a_bad.root", "unsplit") + JAGGED + KM2A, EXIT_BAD_INPUT,
     "'Event' holds whole Event objects (stored unsplit)"),
    (REC % ("km2a_bad.root", "nested") + JAGGED
     + "--branch event_id=Event/ev_n --branch detector_id=Event/stations/stations.station "
     "--branch time_ns=Event/stations/stations.hits", EXIT_BAD_INPUT,
     "column 'Event/stations/stations.hits': is a collection inside a collection"),
    (REC % ("km2a_bad.root", "float32") + JAGGED + KM2A, EXIT_BAD_INPUT,
     "column 'Event/HitsE/HitsE.time': is float32"),
    (CAL % ("km2a_bad.root", "float32") + JAGGED + KM2A + " --out-of-core", EXIT_BAD_INPUT,
     "column 'Event/HitsE/HitsE.time': is float32"),
    (CAL % ("km2a_bad.root", "unsplit") + JAGGED + KM2A + " --workers 2", EXIT_BAD_INPUT,
     "(stored unsplit)"),
    ("convert {root}/km2a_bad.root {out}/h.parquet --tree nested" + GEO + JAGGED
     + "--branch event_id=Event/ev_n --branch detector_id=Event/stations/stations.hits.id "
     "--branch time_ns=Event/stations/stations.hits.time", EXIT_BAD_INPUT,
     "'Event/stations/stations.hits' is a collection inside a collection"),
    ("convert {root}/km2a_hits.parquet {out}/h.root" + GEO
     + " --out-layout jagged --out-branch event_id=@entry", EXIT_BAD_INPUT,
     "'@entry' (the entry number) names no branch to write"),
]


@pytest.mark.parametrize("command, code, fragment", CASES)
def test_bad_input(tmp_path, capsys, command, code, fragment):
    assert_refused(capsys, command, code, fragment, tmp_path, ROOT_DATA, root=ROOT_DATA)
