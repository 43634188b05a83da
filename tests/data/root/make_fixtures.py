"""Write the KM2A-style ROOT object trees of tests/data/root/ with ROOT itself.

Run with a Python that has the official ROOT wheel (``pip install root``, in a
venv of its own: ROOT is never a dependency of eascal, whose tests read these
files with uproot)::

    python3 -m venv /tmp/rootvenv && /tmp/rootvenv/bin/pip install root numpy pyarrow
    /tmp/rootvenv/bin/python tests/data/root/make_fixtures.py tests/data/root/source

``source`` is a small ``eascal simulate`` run (geometry.csv, hits.parquet;
committed beside this script, made by
``eascal simulate --output source --grid 4x4:40 --events 300
--hit-probability 0.8 --seed 13``). The script adds a charge ``pe`` and a
status word to every hit (numpy, seeded) and writes, next to this script:

- ``km2a_clones.root``: tree ``event``, one branch ``Event`` of a class
  ``Event`` (scalars ``ev_n``, ``NhitE``, ``NhitM``; ``TClonesArray* HitsE``
  and ``HitsM`` of a class ``Hit`` with ``id``, ``time`` (double), ``pe``,
  ``status``), split as ROOT splits by default (99): branches
  ``Event/HitsE/HitsE.id``, ``Event/HitsE/HitsE.time``, …
- ``km2a_vector.root``: the same events, the hits in ``std::vector<Hit>``.
- ``km2a_hits.parquet``: the hits of ``HitsE`` (``ev_n`` = 100000 + the
  simulation's event id, ``id``, ``time``,
  ``pe`` as event_id, detector_id, time_ns, charge), what eascal must read
  from the two ROOT files.
- ``km2a_bad.root``: layouts eascal cannot read, one tree each: ``unsplit``
  (the ``Event`` branch at split level 0), ``nested`` (hits in a vector of
  stations, a collection inside a collection), ``float32`` (the hit time a
  ``Float_t``).

The muon hits ``HitsM`` are a second collection, of other lengths: reading
``HitsE.id`` with ``HitsM.time`` is the fault of mismatched lengths.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import ROOT

HERE = Path(__file__).resolve().parent
#: ``ev_n`` of the simulation's event 0: ids other than the entry numbers, so
#: that ``event_id=@entry`` and ``event_id=Event/ev_n`` read different ids.
EV_N_BASE = 100_000

#: The classes, as a KM2A-style framework declares them (TObject-derived,
#: ClassDef'd, so that a TClonesArray can hold them).
CLASSES = r"""
#include "TObject.h"
#include "TClonesArray.h"
#include <vector>

class Hit : public TObject {
public:
    Int_t id = 0;
    Double_t time = 0;
    Double_t pe = 0;
    Int_t status = 0;
    ClassDef(Hit, 1)
};

class Event : public TObject {
public:
    Int_t ev_n = 0;
    Int_t NhitE = 0;
    Int_t NhitM = 0;
    TClonesArray *HitsE = nullptr;
    TClonesArray *HitsM = nullptr;
    Event() : HitsE(new TClonesArray("Hit")), HitsM(new TClonesArray("Hit")) {}
    ~Event() override { delete HitsE; delete HitsM; }
    void Clear(Option_t * = "") override { HitsE->Clear(); HitsM->Clear(); NhitE = NhitM = 0; }
    void AddE(Int_t id, Double_t t, Double_t pe, Int_t st) { add(HitsE, NhitE, id, t, pe, st); }
    void AddM(Int_t id, Double_t t, Double_t pe, Int_t st) { add(HitsM, NhitM, id, t, pe, st); }
private:
    static void add(TClonesArray *a, Int_t &n, Int_t id, Double_t t, Double_t pe, Int_t st) {
        Hit *h = new ((*a)[n++]) Hit();
        h->id = id; h->time = t; h->pe = pe; h->status = st;
    }
    ClassDefOverride(Event, 1)
};

class VEvent {
public:
    Int_t ev_n = 0;
    Int_t NhitE = 0;
    std::vector<Hit> HitsE;
    std::vector<Hit> HitsM;
    virtual ~VEvent() {}
    ClassDef(VEvent, 1)
};

class Station {
public:
    Int_t station = 0;
    std::vector<Hit> hits;
    virtual ~Station() {}
    ClassDef(Station, 1)
};

class NEvent {
public:
    Int_t ev_n = 0;
    std::vector<Station> stations;
    virtual ~NEvent() {}
    ClassDef(NEvent, 1)
};

class FHit : public TObject {
public:
    Int_t id = 0;
    Float_t time = 0;
    ClassDef(FHit, 1)
};

class FEvent : public TObject {
public:
    Int_t ev_n = 0;
    TClonesArray *HitsE = nullptr;
    FEvent() : HitsE(new TClonesArray("FHit")) {}
    ~FEvent() override { delete HitsE; }
    ClassDefOverride(FEvent, 1)
};
"""


def load_classes(work: Path) -> None:
    """Compile the classes with their dictionaries (ACLiC), as a framework's
    library would have them."""
    header = work / "km2a_event.h"
    header.write_text(CLASSES)
    ROOT.gROOT.ProcessLine(f".L {header}+")
    if not all(hasattr(ROOT, name) for name in ("Hit", "Event", "VEvent", "NEvent", "FEvent")):
        raise SystemExit("ACLiC could not compile the classes (ROOT needs a C++ compiler)")


def simulate_extras(hits, seed=13):
    """The charge and status of every hit, and the muon hits of each event."""
    rng = np.random.default_rng(seed)
    n = hits.num_rows
    pe = np.round(rng.lognormal(1.0, 1.0, n), 3)
    pe[rng.random(n) < 0.03] = 0.0  # zero-charge hits, as readouts record
    status = rng.integers(0, 6, n).astype(np.int32)
    return pe, status, rng


def write_trees(events) -> None:
    """The three ROOT files, of the events: (ev_n, hits of HitsE, hits of HitsM)."""

    clones = ROOT.TFile(str(HERE / "km2a_clones.root"), "RECREATE")
    tree = ROOT.TTree("event", "KM2A-style events (TClonesArray of Hit)")
    ev = ROOT.Event()
    tree.Branch("Event", ev)  # split level 99, as ROOT splits by default
    for ev_n, e_hits, m_hits in events:
        ev.Clear()
        ev.ev_n = ev_n
        for h in e_hits:
            ev.AddE(*h)
        for h in m_hits:
            ev.AddM(*h)
        tree.Fill()
    clones.Write()
    clones.Close()

    vector = ROOT.TFile(str(HERE / "km2a_vector.root"), "RECREATE")
    tree = ROOT.TTree("event", "KM2A-style events (std::vector<Hit>)")
    vev = ROOT.VEvent()
    tree.Branch("Event", vev)
    for ev_n, e_hits, m_hits in events:
        vev.ev_n = ev_n
        vev.NhitE = len(e_hits)
        vev.HitsE.clear()
        vev.HitsM.clear()
        for target, rows in ((vev.HitsE, e_hits), (vev.HitsM, m_hits)):
            for i, t, pe, st in rows:
                h = ROOT.Hit()
                h.id, h.time, h.pe, h.status = i, t, pe, st
                target.push_back(h)
        tree.Fill()
    vector.Write()
    vector.Close()

    bad = ROOT.TFile(str(HERE / "km2a_bad.root"), "RECREATE")
    few = events[:20]
    unsplit = ROOT.TTree("unsplit", "the Event object stored whole (split level 0)")
    ev = ROOT.Event()
    unsplit.Branch("Event", ev, 32000, 0)
    for ev_n, e_hits, _ in few:
        ev.Clear()
        ev.ev_n = ev_n
        for h in e_hits:
            ev.AddE(*h)
        unsplit.Fill()
    nested = ROOT.TTree("nested", "hits in a vector of stations in the event")
    nev = ROOT.NEvent()
    nested.Branch("Event", nev)
    for ev_n, e_hits, _ in few:
        nev.ev_n = ev_n
        nev.stations.clear()
        for half in (e_hits[: len(e_hits) // 2], e_hits[len(e_hits) // 2:]):
            s = ROOT.Station()
            s.station = len(nev.stations)
            for i, t, pe, st in half:
                h = ROOT.Hit()
                h.id, h.time, h.pe, h.status = i, t, pe, st
                s.hits.push_back(h)
            nev.stations.push_back(s)
        nested.Fill()
    single = ROOT.TTree("float32", "the hit time a Float_t")
    fev = ROOT.FEvent()
    single.Branch("Event", fev)
    for ev_n, e_hits, _ in few:
        fev.HitsE.Clear()
        fev.ev_n = ev_n
        for k, (i, t, _pe, _st) in enumerate(e_hits):
            h = fev.HitsE.ConstructedAt(k)
            h.id, h.time = i, t
        single.Fill()
    bad.Write()
    bad.Close()



def main(source: Path) -> None:
    hits = pq.read_table(source / "hits.parquet")
    pe, status, rng = simulate_extras(hits)
    event_id = hits["event_id"].to_numpy()
    ids = hits["detector_id"].to_numpy()
    time = hits["time_ns"].to_numpy()
    starts = np.flatnonzero(np.r_[True, event_id[1:] != event_id[:-1]])
    stops = np.r_[starts[1:], event_id.size]
    events = []
    for a, b in zip(starts, stops):
        e_hits = [(int(ids[k]), float(time[k]), float(pe[k]), int(status[k])) for k in range(a, b)]
        n_mu = int(rng.integers(0, 4))  # muon hits: another collection, other lengths
        m_hits = [(int(1000 + rng.integers(0, 16)), float(rng.normal(0, 50)),
                   float(rng.exponential(5.0)), 1) for _ in range(n_mu)]
        events.append((EV_N_BASE + int(event_id[a]), e_hits, m_hits))
    work = Path(ROOT.gSystem.TempDirectory()) / "eascal_km2a"
    work.mkdir(exist_ok=True)
    load_classes(work)
    write_trees(events)
    pq.write_table(pa.table({"event_id": EV_N_BASE + event_id.astype(np.int64),
                             "detector_id": ids.astype(np.int32),
                             "time_ns": time.astype(np.float64),
                             "charge": pe}), HERE / "km2a_hits.parquet")
    for name in ("km2a_clones.root", "km2a_vector.root", "km2a_bad.root", "km2a_hits.parquet"):
        print(f"{name}: {(HERE / name).stat().st_size} bytes")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE / "source")
