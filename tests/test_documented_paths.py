"""Paths README.md documents, run through the command line (``eascal.cli.main``).

- ``calibrate --truth DIR --report R.html --workers 2`` ("the summary, the
  report and --truth work as usual"): the truth section and the report of
  the cluster's run are those of the in-memory run.
- A ROOT input (flat and jagged trees written by ``eascal.io.write_hits_root``)
  with ``--out-of-core`` and with ``--workers 2``: the offsets of the
  in-memory calibration to 1e-9 ns ("to rounding").
- ``--scheduler`` with nothing listening at the address: exit 2, one line,
  within seconds.

Why 1e-9 ns (tests/test_sources.py): the passes fit the same events with the
same offsets; only the order in which the per-detector sums are added
differs, ~1e-11 relative on sums of O(10⁵) terms. The LocalClusters are
those ``--workers 2`` starts itself: 2 processes of one thread each.
"""

import json
import re
import socket
import time

import numpy as np
import pytest

from eascal import io
from eascal.cli import main

#: Offsets of two calibrations of the same hits agree to this (module docstring).
TOL_NS = 1e-9
#: Hits per chunk of the streamed runs: the 280 000 hits in 14 chunks.
CHUNK = 20_000


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    """4000 plane-front showers on the paper's grid, 70 % of the detectors hit."""
    out = tmp_path_factory.mktemp("documented") / "sim"
    assert main(["simulate", "--output", str(out), "--events", "4000", "--jitter", "1",
                 "--hit-probability", "0.7", "--seed", "17"]) == 0
    return out


def _calibrate(hits, sim_dir, out, *extra):
    """``eascal calibrate`` of ``hits`` into the directory ``out``: its exit code."""
    out.mkdir(exist_ok=True)
    return main(["calibrate", str(hits), "--geometry", str(sim_dir / "geometry.csv"),
                 "--output", str(out / "o.csv"), "--min-hits", "50", *extra])


def _offsets(out):
    return np.genfromtxt(out / "o.csv", delimiter=",", names=True)["offset_ns"]


def _section(html: str, anchor: str) -> str:
    """The HTML of one report section, its embedded images left out."""
    match = re.search(f'<section id="{anchor}">.*?</section>', html, re.DOTALL)
    assert match, f"no section '{anchor}' in the report"
    return re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "IMAGE", match.group(0))


def test_truth_and_report_with_workers_agree_with_in_memory(sim_dir, tmp_path, capsys):
    pytest.importorskip("distributed")
    runs = {}
    for name, extra in (("memory", ()), ("workers", ("--workers", "2"))):
        out = tmp_path / name
        code = _calibrate(sim_dir / "hits.parquet", sim_dir, out, "--summary", str(out / "s.json"),
                          "--report", str(out / "r.html"), "--truth", str(sim_dir), *extra)
        assert code == 0, capsys.readouterr().err
        runs[name] = (_offsets(out), json.loads((out / "s.json").read_text()),
                      (out / "r.html").read_text())
    (a, sa, ha), (b, sb, hb) = runs["memory"], runs["workers"]
    np.testing.assert_allclose(b, a, rtol=0, atol=TOL_NS)
    assert sb["inputs"]["source"]["kind"] == "dask"
    assert sb["inputs"]["source"]["cluster"] == "LocalCluster of 2 workers"
    ta, tb = sa["truth"], sb["truth"]
    # |RMS(t − f) − RMS(t − f')| ≤ max |f − f'| ≤ TOL_NS (triangle inequality).
    assert abs(tb["rms_true_minus_found_ns"] - ta["rms_true_minus_found_ns"]) <= TOL_NS
    # And it is the truth's: the simulation's offsets against the found ones.
    geometry = io.read_geometry(sim_dir / "geometry.csv")
    truth = io.read_offsets(sim_dir / "truth_offsets.csv", geometry)
    d = (truth - truth.mean()) - (b - b.mean())
    assert tb["rms_true_minus_found_ns"] == pytest.approx(np.sqrt(np.mean(d ** 2)), abs=TOL_NS)
    # The first pass fits with zero offsets either way: the same angles, to
    # the bit. The last pass's offsets differ by ≤ 1e-9 ns, which turns a
    # direction by ≲ 1e-9 ns · c / 30 m ≈ 1e-11 rad: the same histogram.
    sa_deg, sb_deg = ta["space_angle_deg"], tb["space_angle_deg"]
    assert sb_deg["median_before"] == sa_deg["median_before"]
    assert sb_deg["median_after"] == pytest.approx(sa_deg["median_after"], abs=1e-8)
    for key in ("edges", "before", "after"):
        assert sb_deg[key] == sa_deg[key], key
    # The report: written whole, with the truth section, and that section
    # (its table; the figure is drawn from the equal histograms) as in memory.
    for html in (ha, hb):
        assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")
    assert _section(hb, "truth") == _section(ha, "truth")
    assert "RMS(true − found) (ns)" in _section(hb, "truth")  # labelled, with its unit


@pytest.mark.parametrize("kind", ["flat", "jagged"])
def test_root_input_out_of_core_and_with_workers_equals_in_memory(sim_dir, tmp_path, capsys,
                                                                  kind):
    pytest.importorskip("uproot")
    geometry = io.read_geometry(sim_dir / "geometry.csv")
    hits = io.read_hits(sim_dir / "hits.parquet", geometry)
    root = tmp_path / f"{kind}.root"
    io.write_hits_root(hits, geometry, root, io.RootLayout(kind=kind))
    layout = ["--layout", kind]
    runs = [("parquet", sim_dir / "hits.parquet", []), ("memory", root, layout),
            ("out_of_core", root, [*layout, "--out-of-core", "--chunk-hits", str(CHUNK)])]
    try:
        import distributed  # noqa: F401
        runs.append(("workers", root, [*layout, "--workers", "2", "--chunk-hits", str(CHUNK)]))
    except ImportError:
        pass
    found = {}
    for name, path, extra in runs:
        out = tmp_path / name
        code = _calibrate(path, sim_dir, out, "--summary", str(out / "s.json"), *extra)
        assert code == 0, capsys.readouterr().err
        found[name] = (_offsets(out), json.loads((out / "s.json").read_text()))
    # The ROOT file holds the Parquet file's hits bit for bit: the same offsets.
    assert found["memory"][0].tobytes() == found["parquet"][0].tobytes()
    reference, summary = found["memory"]
    for name, (offsets, s) in found.items():
        np.testing.assert_allclose(offsets, reference, rtol=0, atol=TOL_NS, err_msg=name)
        assert (s["inputs"]["n_events"], s["inputs"]["n_hits"]) == (hits.n_events, hits.n_hits)
        assert s["passes"] == summary["passes"] and s["event_counts"] == summary["event_counts"]
    from eascal.io.hits_cache import default_cache_dir

    # Out of core the columnar cache is on by default, in the default directory.
    assert found["out_of_core"][1]["inputs"]["source"] == {
        "kind": "out_of_core", "chunk_hits": CHUNK, "cache_dir": str(default_cache_dir())}
    if "workers" in found:
        assert found["workers"][1]["inputs"]["source"]["kind"] == "dask"


def _free_port() -> int:
    """A loopback port nobody listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_scheduler_with_nothing_listening_fails_fast_in_one_line(sim_dir, tmp_path, capsys):
    """Regression: the Client retried a refused connection until its 20 s
    timeout. A refused TCP connect now fails at once; 10 s (half that
    timeout) separates the two on a loaded machine."""
    pytest.importorskip("distributed")
    from eascal.sources.distributed import import_distributed

    import_distributed()  # the import of dask is not what is timed
    address = f"tcp://127.0.0.1:{_free_port()}"
    start = time.perf_counter()
    code = _calibrate(sim_dir / "hits.parquet", sim_dir, tmp_path / "out", "--scheduler", address)
    elapsed = time.perf_counter() - start
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert f"cannot connect to the Dask scheduler at {address}" in err, err
    assert elapsed < 10.0, elapsed
    assert not (tmp_path / "out" / "o.csv").exists()
