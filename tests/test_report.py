"""The HTML calibration report: content, escaping, bad summaries, atomic
writing, and the page as headless Chromium shows it.

The report is built from a real calibration of a seeded simulation of the
paper's array (Sec. 3.2 with its first harmonic only, 20 000 showers), passed
through the summary JSON exactly as ``eascal calibrate --summary`` writes it.
The optional sections (truth, windows, health, selection) that later steps of
the pipeline add are built here from the same simulation.

The Chromium tests need the Debian package ``chromium``. When it is missing
and the tests run as root, the fixture installs it with apt-get; when that
fails the tests fail (they never skip silently in CI); as another user they
are skipped. Chromium only ever opens file:// pages written into tmp_path.
"""

import base64
import copy
import fcntl
import html
import json
import math
import os
import select
import shutil
import subprocess
import time
from datetime import datetime, timezone
from html.parser import HTMLParser

import numpy as np
import pytest

from eascal import InputError, __version__, io
from eascal.calib import calibrate, CalibrationConfig
from eascal.frame import cp_angle_errors, space_angle
from eascal.physics.harmonics import harmonic_pdf
from eascal.report import formatting, load_summary, render_report, write_report
from eascal.report import html as report_html
from eascal.sim.simulation import SimulationConfig, simulate, simulate_directions

EVIL = "<script>alert(\"x\")</script> & 'quoted' </td></table>"
GENERATED = datetime(2024, 5, 1, 12, 0, 0, tzinfo=timezone.utc)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


# ================================================================ fixtures
@pytest.fixture(scope="module")
def calibrated(paper_geometry):
    """Sec. 3.2 with g1 = 0.05 only; 20 000 showers, a few seconds."""
    sim = simulate(paper_geometry, SimulationConfig(n_events=20_000, jitter_ns=1.0,
                                                    harmonics=((1, 0.05, 0.3),), seed=71))
    result = calibrate(sim.hits, paper_geometry, CalibrationConfig(premodulation="auto"))
    return sim, result


@pytest.fixture(scope="module")
def summary_path(calibrated, tmp_path_factory):
    """The summary JSON as the command line writes it (cli.calibrate)."""
    sim, result = calibrated
    summary = result.summary()
    summary["inputs"] = {"hits": "run1/hits.parquet", "geometry": "run1/geometry.csv",
                         "n_events": sim.hits.n_events, "n_hits": sim.hits.n_hits,
                         "n_detectors": sim.geometry.n_detectors}
    summary["eascal_version"] = __version__
    summary["wall_time_s"] = 0.5
    path = tmp_path_factory.mktemp("summary") / "summary.json"
    io.write_json(path, summary)
    return path


@pytest.fixture
def summary(summary_path):
    """A fresh copy, free to modify."""
    return json.loads(summary_path.read_text())


def truth_section(sim, result):
    """Space angles between the true and the reconstructed directions of the
    first (uncalibrated) and the last pass, and the RMS of true − found
    offsets with the unobservable common shift removed."""
    hist = {}
    edges = np.linspace(0.0, 3.0, 61)
    for key, l, m, ok in (("before", result.l_before, result.m_before, result.ok_before),
                          ("after", result.l_after, result.m_after, result.ok_after)):
        n = np.sqrt(1.0 - l[ok] ** 2 - m[ok] ** 2)
        angle = np.degrees(space_angle(sim.l[ok], sim.m[ok], sim.n[ok], l[ok], m[ok], n))
        hist[key] = np.histogram(angle, bins=edges)[0]
    d = result.offsets_ns - sim.true_offsets_ns
    d -= np.nanmean(d)
    # The truth in the found gauge, and the true CP: the mean tilt of the
    # first pass's directions from the true ones (Eq. 4).
    ok = result.ok_before
    plane = {"a": float(np.mean(result.l_before[ok] - sim.l[ok])),
             "b": float(np.mean(result.m_before[ok] - sim.m[ok]))}
    plane.update(theta0_rad=math.asin(math.hypot(plane["a"], plane["b"])),
                 phi0_rad=math.atan2(plane["b"], plane["a"]) % (2 * math.pi))
    return {"space_angle_deg": {"edges": edges, **hist},
            "rms_true_minus_found_ns": float(np.sqrt(np.nanmean(d ** 2))),
            "true_offsets_ns": result.offsets_ns - d, "characteristic_plane": plane}


def windows_section(result, n_windows=8, jumps=((17, 5, 2.0), (42, 3, -1.5), (5, 6, 0.8))):
    """Offsets in ``n_windows`` one-hour windows: the offsets found plus noise
    of their σ, with steps ``(detector_id, window, delta_ns)`` put in."""
    rng = np.random.default_rng(5)
    nd = result.offsets_ns.size
    sigma = np.tile(result.sigma_ns * math.sqrt(n_windows), (n_windows, 1))
    offsets = result.offsets_ns + rng.normal(0.0, sigma)
    listed = []
    for det, k, delta in jumps:
        offsets[k:, det] += delta
        listed.append({"detector_id": det, "window": k, "delta_ns": delta,
                       "significance": abs(delta) / (math.sqrt(2) * sigma[k, det])})
    start = 1_700_000_000_000_000_000 + np.arange(n_windows, dtype=np.int64) * 3_600_000_000_000
    assert offsets.shape == (n_windows, nd)
    return {"start_ns": start, "stop_ns": start + 3_600_000_000_000,
            "n_events": np.full(n_windows, 2500), "offsets_ns": offsets, "sigma_ns": sigma,
            "jumps": listed}


@pytest.fixture
def full_summary(summary, calibrated):
    """With every optional section, and the summary's own numbers."""
    sim, result = calibrated
    summary["truth"] = truth_section(sim, result)
    summary["windows"] = windows_section(result)
    # Health and selection: the calibration's own, with one more excluded
    # detector and more cuts.
    health = dict(summary.get("health") or {})
    health["excluded"] = list(health.get("excluded") or []) + [{"detector_id": 99, "reason": "dead PMT"}]
    summary["health"] = health
    summary["selection"] = {**(summary.get("selection") or {}), "max_zenith_deg": 60.0,
                            "cuts": {"chi2": 10.0}}
    return json.loads(json.dumps(io.json_ready(summary)))


def sections(page):
    return {s.split('"')[1] for s in page.split('<section id=')[1:]}


class Structure(HTMLParser):
    """Tags, attributes and nesting of a page, for self-containment checks."""

    VOID = {"meta", "img", "br", "hr", "link", "input", "source", "wbr"}  # no end tag

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags, self.ids, self.stack, self.errors, self.text = [], set(), [], [], []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append((tag, attrs))
        if "id" in attrs:
            self.ids.add(attrs["id"])
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes <{self.stack[-1] if self.stack else None}>")
        else:
            self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def parse(page) -> Structure:
    parser = Structure()
    parser.feed(page)
    parser.close()
    return parser


# ================================================================ loading
def test_load_summary_reads_what_the_cli_writes(summary_path):
    loaded = load_summary(summary_path)
    assert loaded == json.loads(summary_path.read_text())
    assert loaded["detectors"]["offset_ns"][0] is not None


@pytest.mark.parametrize("content, fragment", [
    (None, "no such file"),
    ("{\"characteristic_plane\": {", "is not valid JSON"),
    ("[1, 2, 3]", "not an eascal summary: the top level is not an object"),
    ("{\"a\": 1}", "missing key 'characteristic_plane'"),
    (b"\xff\xfe\x00garbage", "not UTF-8"),
])
def test_bad_summary_file_is_an_input_error_naming_the_file(tmp_path, content, fragment):
    path = tmp_path / "s.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(InputError) as err:
        load_summary(path)
    message = str(err.value)
    assert "\n" not in message
    assert str(path) in message and fragment in message


def test_a_directory_is_not_a_summary(tmp_path):
    with pytest.raises(InputError, match="is a directory"):
        load_summary(tmp_path)


@pytest.mark.parametrize("damage, fragment", [
    (lambda s: s.pop("detectors"), "missing key 'detectors'"),
    (lambda s: s["characteristic_plane"].pop("theta0_rad"), "characteristic_plane.theta0_rad"),
    (lambda s: s["detectors"]["sigma_ns"].pop(), "'detectors.sigma_ns' must be a list of 100"),
    (lambda s: s["detectors"]["offset_ns"].__setitem__(3, "fast"), "'detectors.offset_ns' must be a list of numbers"),
    (lambda s: s["azimuth_histograms"]["after"].pop(), "azimuth_histograms.after"),
    (lambda s: s["harmonics_after"][0].pop("phase"), "harmonics_after.phase"),
])
def test_damaged_summary_is_an_input_error_naming_the_key(summary, tmp_path, damage, fragment):
    damage(summary)
    path = tmp_path / "s.json"
    path.write_text(json.dumps(summary))
    with pytest.raises(InputError, match="not an eascal summary") as err:
        load_summary(path)
    assert fragment in str(err.value) and str(path) in str(err.value)
    with pytest.raises(InputError, match="not an eascal summary"):
        render_report(summary)


def test_malformed_windows_section_is_an_input_error(full_summary):
    full_summary["windows"]["offsets_ns"][2] = full_summary["windows"]["offsets_ns"][2][:-1]
    with pytest.raises(InputError, match=r"'windows.offsets_ns' must be 8 lists .* of 100 values"):
        render_report(full_summary)


# ================================================================ content
def test_headline_and_title(summary):
    page = render_report(summary, generated_at=GENERATED)
    cp = summary["characteristic_plane"]
    assert "<title>eascal calibration report — hits.parquet</title>" in page
    assert f"eascal {__version__} · generated 2024-05-01 12:00:00 UTC" in page
    # θ0 in mrad with its error, the floor and the counts, as the summary gives them.
    assert f"θ<sub>0</sub> = {cp['theta0_rad'] * 1e3:.1f} ± " in page
    assert f"{summary['statistical_floor_ns']['total']:.4g} ns" in page
    assert f"{summary['detector_counts']['ok']} / 100" in page
    assert "20,000" in page
    assert '<span class="ok">yes</span>' in page  # converged
    assert ">auto<" in page  # pre-modulation used


def test_api_summary_with_numpy_arrays_renders_like_the_json(calibrated, summary):
    """calibrate(...).summary() holds numpy arrays and NaN; the JSON lists and null."""
    _, result = calibrated
    from_api = render_report(result.summary(), generated_at=GENERATED)
    assert "eascal version not recorded" in from_api
    summary.pop("inputs"), summary.pop("eascal_version"), summary.pop("wall_time_s")
    assert from_api == render_report(summary, generated_at=GENERATED)


def test_optional_sections_absent(summary):
    for key in ("inputs", "azimuth_histograms", "health", "selection", "truth", "windows",
                "verdict"):
        summary.pop(key, None)
    page = render_report(summary)
    assert sections(page) == {"headline", "offsets", "harmonics", "detectors", "configuration"}
    assert page.count("<img ") == 2  # offset and residual maps, offsets with errors
    assert 'href="#truth"' not in page and 'id="inputs"' not in page


def test_optional_sections_present(full_summary):
    page = render_report(full_summary)
    assert sections(page) == {"verdict", "headline", "offsets", "azimuth", "truth", "windows",
                              "harmonics", "detectors", "configuration", "health", "selection"}
    # maps, offsets with errors, azimuth; found vs true, found − true and pulls,
    # the CP, space angles; the windows' heat map and lines
    assert page.count("<img ") == 9
    for anchor in sections(page):
        assert f'href="#{anchor}"' in page
    assert 'id="inputs"' in page
    assert "dead PMT" in page and "largest zenith angle θ (°)" in page and "chi2" in page
    assert "RMS(true − found)" in page
    assert "2023-11-14 22:13:20 UTC" in page  # start_ns[0] = 1.7e18 ns


def test_verdict_is_the_first_section_with_its_reasons_in_plain_words(summary):
    summary["verdict"] = {"status": "warning", "reasons": [
        {"check": "radial_pattern", "level": "warning", "value": 0.4, "threshold": 0.25,
         "message": "the offsets follow the distance to the array's centre"}]}
    page = render_report(summary)
    assert page.split("<main>")[1].lstrip().startswith('<section id="verdict"')
    banner = page.split('<section id="verdict"')[1].split("</section>")[0]
    assert "<strong>The offsets follow the distance to the array's centre</strong>" in banner
    assert "measured 0.4 against the threshold 0.25" in banner
    summary["verdict"] = {"status": "ok", "reasons": []}
    assert "Checked: Convergence of the offsets" in render_report(summary)


def test_truth_section_shows_found_against_true_and_both_planes(full_summary):
    page = render_report(full_summary)
    truth = page.split('<section id="truth"')[1].split("</section>")[0]
    for name in ("offsets_found_vs_true", "offsets_found_minus_true_histogram",
                 "characteristic_plane_true_vs_found", "truth_space_angle"):
        assert f'id="figure-{name}"' in truth
    # The CP table: the pull of a is (a_found − a_true)/σ_a, computed here from
    # the summary's numbers.
    found, true = full_summary["characteristic_plane"], full_summary["truth"]["characteristic_plane"]
    row = truth.split("<h3>The Characteristic Plane, found and true</h3>")[1].split("<tr>")[2]
    pull = (found["a"] - true["a"]) / found["sigma_a"]
    assert formatting.number(pull, 3) in row
    # Found − true of the offsets panel: its RMS is the summary's (the same gauge).
    assert 'id="figure-offsets_with_errors"' in page
    found_minus_true = (np.array(full_summary["detectors"]["offset_ns"])
                        - np.array(full_summary["truth"]["true_offsets_ns"]))
    assert math.isclose(float(np.sqrt(np.mean(found_minus_true ** 2))),
                        full_summary["truth"]["rms_true_minus_found_ns"], rel_tol=1e-9)


def test_tables_have_labels_and_units_and_show_unknown_keys_raw(summary):
    summary["config"]["an_option_of_a_newer_eascal"] = 12345
    page = render_report(summary)
    settings = page.split('<section id="configuration"')[1].split("</section>")[0]
    assert "convergence tolerance (ns)" in settings and "tolerance_ns" not in settings
    assert "an_option_of_a_newer_eascal" in settings and "12,345" in settings
    assert "time resolution σ<sub>t</sub> (ns)" in settings
    # φ1 of the pre-modulation in degrees, with its radians
    phi1 = summary["premodulation"]["phi1_rad"]
    assert f"{math.degrees(phi1):.2f}°".replace("-", formatting.MINUS) in settings


def test_window_deviations_are_offsets_minus_all_data_regauged(full_summary):
    from eascal.report.schema import Detectors
    from eascal.report.window_figures import window_deviations

    det = Detectors(full_summary)
    windows = full_summary["windows"]
    dev = window_deviations(windows, det)
    # Detector 99, excluded by health, has no all-data offset to compare with.
    all_data = np.where(det.excluded, np.nan, full_summary["detectors"]["offset_ns"])
    assert det.excluded.sum() == 1
    expected = np.array(windows["offsets_ns"]) - all_data
    expected -= np.nanmean(expected, axis=1, keepdims=True)
    assert np.allclose(dev, expected, atol=1e-12, equal_nan=True)
    # The step of 2 ns put into detector 17 at window 5 (windows_section): the
    # mean deviation after minus before is 2 ns within the windows' noise, whose
    # σ per window is √8 σ_all ≈ 0.3–0.6 ns here; 4 and 4 windows: 5 σ.
    j = full_summary["detectors"]["detector_id"].index(17)
    sigma = np.array(windows["sigma_ns"])[:, j]
    step = dev[5:, j].mean() - dev[:5, j].mean()
    assert abs(step - 2.0) < 5 * math.sqrt(np.mean(sigma[5:] ** 2) / 3 + np.mean(sigma[:5] ** 2) / 5)


def test_figures_folder_gets_a_png_and_a_pdf_of_every_figure(full_summary, tmp_path):
    folder = tmp_path / "figures"
    folder.mkdir()
    write_report(full_summary, tmp_path / "r.html", figures=folder)
    page = (tmp_path / "r.html").read_text()
    names = [chunk.split('"')[0] for chunk in page.split('<figure id="figure-')[1:]]
    assert len(names) == page.count("<img ") == 9 and len(set(names)) == 9
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        f"{n}.{ext}" for n in names for ext in ("png", "pdf"))   # no temporary file left
    for name in names:
        assert (folder / f"{name}.png").read_bytes().startswith(PNG_SIGNATURE)
        assert (folder / f"{name}.pdf").read_bytes().startswith(b"%PDF")


def test_report_without_output_is_refused_like_every_command(summary_path, tmp_path, capsys,
                                                              monkeypatch):
    """Regression: 'eascal report S.json' wrote ./report.html; every other
    command names its outputs, so report now needs --output too."""
    from eascal.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["report", str(summary_path)]) == 2
    assert "--output" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def km2a_summary(summary, n_windows=6, jumps=((100, 2, 1.5), (2600, 4, -2.0), (5000, 5, 1.0))):
    """The fixture's summary put on 5,216 detectors of arrays.km2a_like, with
    windows of offsets σ = 0.2 ns of noise and steps (detector, window, ns)."""
    from eascal.arrays import km2a_like

    geometry = km2a_like()
    n = geometry.n_detectors
    rng = np.random.default_rng(8)
    offsets = rng.normal(0.0, 3.0, n)
    summary["detectors"] = {"detector_id": geometry.detector_id.tolist(), "x": geometry.x.tolist(),
                            "y": geometry.y.tolist(), "offset_ns": offsets.tolist(),
                            "sigma_ns": [0.06] * n, "status": ["ok"] * n}
    per_window = offsets + rng.normal(0.0, 0.2, (n_windows, n))
    listed = []
    for det, k, delta in jumps:
        per_window[k:, det] += delta
        listed.append({"detector_id": det, "window": k, "delta_ns": delta,
                       "significance": abs(delta) / (0.2 * math.sqrt(2))})
    start = 1_700_000_000_000_000_000 + np.arange(n_windows, dtype=np.int64) * 3_600_000_000_000
    summary["windows"] = {"start_ns": start.tolist(), "stop_ns": (start + 3_600_000_000_000).tolist(),
                          "n_events": [10_000] * n_windows, "offsets_ns": per_window.tolist(),
                          "sigma_ns": np.full((n_windows, n), 0.2).tolist(), "jumps": listed}
    summary.pop("health", None)
    true = offsets - rng.normal(0.0, 0.06, n)
    summary["truth"] = {"rms_true_minus_found_ns": float(np.std(true - offsets)),
                        "true_offsets_ns": (true - np.mean(true - offsets)).tolist(),
                        "characteristic_plane": dict(summary["characteristic_plane"]),
                        "space_angle_deg": {"edges": [0.0, 0.5, 1.0], "before": [10, 90],
                                            "after": [95, 5]}}
    return summary


@pytest.mark.slow
def test_windows_heat_map_at_5216_detectors_fits_the_page(summary, tmp_path):
    """KM2A's 5,216 detectors: the heat map is no wider than the page's other
    full-width figures (11.2 in at 110 dpi; the style sheet scales them to the
    page) and no taller than a screen, and the page keeps a size that mails
    (< 8 MB); the render time is printed, not asserted."""
    summary = km2a_summary(summary)
    started = time.perf_counter()
    write_report(summary, tmp_path / "r.html")
    elapsed = time.perf_counter() - started
    page = (tmp_path / "r.html").read_text()
    size = len(page.encode())
    print(f"5,216 detectors: page {size / 1e6:.2f} MB in {elapsed:.1f} s")
    assert size < 8e6
    figures = {chunk.split('"')[0]: chunk for chunk in page.split('<figure id="figure-')[1:]}
    heat = figures["windows_deviation_heatmap"]
    width, height = (int(heat.split(f'{k}="')[1].split('"')[0]) for k in ("width", "height"))
    assert width <= 1232 and height <= 1000
    assert "▶ marks the 3 jump(s)" in heat
    lines = figures["windows_largest_jumps"]
    assert "the 3 detector(s) with the most significant jumps" in lines
    assert parse(page).errors == []


def test_jumps_are_listed_most_significant_first(full_summary):
    page = render_report(full_summary)
    table = page.split("<h3>Jumps</h3>")[1].split("</table>")[0]
    rows = [r.split("<td>")[1].split("</td>")[0] for r in table.split("<tr>")[2:]]
    expected = sorted(full_summary["windows"]["jumps"], key=lambda j: -j["significance"])
    assert rows == [str(j["detector_id"]) for j in expected]


def test_windows_section_of_eascal_windows_renders(calibrated, summary):
    """The section as :mod:`eascal.calib.windows` writes it (with its own extra keys),
    on the fixture's hits in 1 s windows (about 4000 showers each at the
    simulator's 4 kHz), with a 6 ns step put into detector 17 at the window
    edge nearest the median time. An offset of one window has σ ≈ 0.2 ns ·
    √5 ≈ 0.45 ns (the floor of the 20 000 showers scaled by √N), so the step
    is ≈ 6/(0.45 √2) ≈ 9σ (8σ seen), far above the 5σ that makes a jump."""
    from eascal.calib.windows import WindowConfig, calibrate_windows

    sim, _ = calibrated
    hits = copy.deepcopy(sim.hits)
    event = np.repeat(np.arange(hits.n_events), np.diff(hits.event_offsets))
    step_at = int(np.round(np.median(hits.timestamp_ns) / 1e9)) * 10 ** 9
    late = (hits.timestamp_ns[event] >= step_at) & (hits.detector_index == 17)
    hits.time_ns[late] += 6.0
    windowed = calibrate_windows(hits, sim.geometry, CalibrationConfig(premodulation="auto"),
                                 WindowConfig(length_ns=10 ** 9))
    summary["windows"] = json.loads(json.dumps(io.json_ready(windowed.summary())))
    assert any(j["detector_id"] == 17 for j in summary["windows"]["jumps"])
    page = render_report(summary)
    assert "windows" in sections(page)
    table = page.split("<h3>Jumps</h3>")[1].split("</table>")[0]
    assert "<td>17</td>" in table
    assert parse(page).errors == []
    assert not windowed.failures
    assert f"All {windowed.n_events.size} windows were calibrated." in page


def test_failed_windows_are_shown_with_their_time_and_reason(calibrated, summary):
    """Regression: the windows that eascal.calib.windows could not calibrate
    (its ``failures``) were never shown as such, only as a raw entry of the
    trailing key-value table. A split point 30 events before the end makes a
    second window of 30 events, below the 100 of min_events, so it fails."""
    from eascal.calib.windows import WindowConfig, calibrate_windows

    sim, _ = calibrated
    split = int(np.sort(sim.hits.timestamp_ns)[-30])
    windowed = calibrate_windows(sim.hits, sim.geometry, CalibrationConfig(premodulation="auto"),
                                 WindowConfig(split_at_ns=(split,)))
    assert list(windowed.failures) == [1] and "min_events" in windowed.failures[1]
    summary["windows"] = json.loads(json.dumps(io.json_ready(windowed.summary())))
    page = render_report(summary)
    assert parse(page).errors == []
    section = page.split('<section id="windows"')[1].split("</section>")[0]
    assert "1 of 2 windows could not be calibrated" in section
    table = section.split("<h3>Failed windows</h3>")[1].split("</table>")[0]
    rows = table.split("<tbody>")[1].split("</tr>")[:-1]
    start = datetime.fromtimestamp(split / 1e9, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    assert len(rows) == 1
    assert rows[0].startswith("<tr><td>1</td>") and f"<td>{start}</td>" in rows[0]
    assert html.escape(windowed.failures[1]) in rows[0]
    headline = page.split('<section id="headline"')[1].split("</section>")[0]
    assert '<dt>failed</dt><dd><span class="bad">1</span></dd>' in headline


def test_malformed_window_failures_are_an_input_error(full_summary):
    full_summary["windows"]["failures"] = {"8": "no events"}  # windows 0 … 7
    with pytest.raises(InputError, match=r"'windows.failures' must map window indices \(0 to 7\)"):
        render_report(full_summary)


def test_no_jumps_is_said(full_summary):
    full_summary["windows"]["jumps"] = []
    page = render_report(full_summary)
    assert "No jumps between windows." in page and "<h3>Jumps</h3>" not in page


def test_excluded_detectors_are_marked(full_summary):
    d = full_summary["detectors"]
    d["status"][7] = "too_few_hits"
    d["offset_ns"][7] = d["sigma_ns"][7] = d["residual_rms_ns"][7] = None
    counts = full_summary["detector_counts"]
    counts["ok"] -= 1
    counts["too_few_hits"] += 1
    page = render_report(full_summary)
    rows = page.split('id="detectors"')[1].split("<tbody>")[1].split("</tbody>")[0].split("<tr")[1:]
    excluded = [r.split("<td>")[1].split("</td>")[0] for r in rows if r.startswith(' class="excluded"')]
    # Not calibrated (status), or excluded in the health section (99 is added there).
    expected = {str(i) for i, s in zip(d["detector_id"], d["status"]) if s != "ok"}
    expected |= {str(e["detector_id"]) for e in full_summary["health"]["excluded"]}
    assert "7" in expected and "99" in expected
    assert sorted(excluded, key=int) == sorted(expected, key=int)
    assert f"{counts['ok']} / 100" in page
    assert f"Grey crosses: {len(expected)} detector(s)" in page


def test_everything_from_the_summary_is_escaped(full_summary):
    full_summary["inputs"]["hits"] = EVIL
    full_summary["config"]["weights"] = EVIL
    full_summary["health"]["excluded"][-1]["reason"] = EVIL
    full_summary["selection"][EVIL] = EVIL
    full_summary["eascal_version"] = EVIL
    full_summary["detectors"]["status"][3] = EVIL
    page = render_report(full_summary)
    assert "<script" not in page and "alert(\"x\")" not in page
    escaped = html.escape(EVIL, quote=True)
    assert page.count(escaped) >= 7  # header, config, health, selection ×2, version, status
    structure = parse(page)
    assert structure.errors == [] and structure.stack == []
    assert sum(EVIL in t for t in structure.text) >= 7  # and it reads back as the text


def test_page_is_self_contained_and_well_formed(full_summary):
    page = render_report(full_summary)
    structure = parse(page)
    assert structure.errors == [] and structure.stack == []
    tags = [t for t, _ in structure.tags]
    for banned in ("script", "link", "iframe", "object", "embed", "base", "svg", "video", "audio"):
        assert banned not in tags
    assert "url(" not in page and "@import" not in page  # nothing fetched from the style sheet
    csp = [a["content"] for t, a in structure.tags if t == "meta" and a.get("http-equiv")]
    assert csp == ["default-src 'none'; img-src data:; style-src 'unsafe-inline'"]
    for tag, attrs in structure.tags:
        if "href" in attrs:
            assert attrs["href"].startswith("#") and attrs["href"][1:] in structure.ids
        if tag == "img":
            prefix = "data:image/png;base64,"
            assert attrs["src"].startswith(prefix)
            png = base64.b64decode(attrs["src"][len(prefix):], validate=True)
            assert png.startswith(PNG_SIGNATURE)
            assert (int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")) == (
                int(attrs["width"]), int(attrs["height"]))
            assert attrs["alt"]


# ================================================================ physics
def test_harmonic_pdf_of_summary_dicts_is_eq8():
    """The report draws Eq. 8 with harmonic_pdf from the summary's dicts:
    against Eq. 8 written out here."""
    harmonics = ((1, 0.05, 0.3), (2, 0.02, 1.2), (3, 0.01, -2.0))
    phi = np.linspace(0.0, 2 * np.pi, 1001)
    as_dicts = [{"order": n, "amplitude": g, "phase": p} for n, g, p in harmonics]
    eq8 = 1 + 0.05 * np.cos(phi + 0.3) + 0.02 * np.cos(2 * phi + 1.2) + 0.01 * np.cos(3 * phi - 2.0)
    np.testing.assert_allclose(harmonic_pdf(phi, harmonics=as_dicts) * 2 * np.pi, eq8, rtol=1e-14)
    assert np.array_equal(harmonic_pdf(phi, harmonics=as_dicts), harmonic_pdf(phi, harmonics=harmonics))
    # A density: on a uniform grid over one period the rectangle rule is exact
    # for cosines of order below the number of points, so the integral is 1.
    step = phi[1] - phi[0]
    assert harmonic_pdf(phi[:-1], harmonics=as_dicts).sum() * step == pytest.approx(1.0, abs=1e-12)
    # No harmonic at all is the uniform density (the report's empty stage).
    assert harmonic_pdf(0.3, harmonics=[]) == 1 / (2 * np.pi)


def test_harmonic_pdf_draws_estimates_whose_series_dips_below_zero():
    """Truncated estimates of a peaked azimuth law can dip below 0: the
    report draws them (check=False); the default still refuses them."""
    peaked = [(1, 1.6, 0.0), (2, 0.9, 0.0)]
    assert 2 * np.pi * harmonic_pdf(np.pi, harmonics=peaked, check=False) == pytest.approx(1 - 1.6 + 0.9)
    with pytest.raises(InputError, match="negative"):
        harmonic_pdf(np.pi, harmonics=peaked)
    with pytest.raises(InputError, match="not both"):
        harmonic_pdf(np.pi, [0.1], [0.0], harmonics=peaked)


def binned_chi2(counts, edges, harmonics):
    """χ² of histogram counts against N ∫ f dφ over each bin, f = Eq. 8 as the
    report draws it (the integral by the midpoint rule on 32 sub-bins)."""
    fine = np.linspace(edges[:-1], edges[1:], 33)
    mid, width = 0.5 * (fine[1:] + fine[:-1]), np.diff(fine, axis=0)
    expected = counts.sum() * np.sum(harmonic_pdf(mid, harmonics=harmonics, check=False) * width,
                                     axis=0)
    return float(np.sum((counts - expected) ** 2 / expected))


def test_drawn_model_has_the_phase_convention_of_the_data():
    """Azimuths drawn by the simulator with g1 = 0.05, φ1 = 0.3 and g2 = 0.02,
    φ2 = 1.2 (Sec. 3.2), 10⁶ of them, histogrammed like the summary (72 bins):
    the model from their unbinned harmonics gives χ² ≈ 72 − 4 (5σ: +58); the
    same with φ_n → −φ_n, the sign error this guards against, adds
    ≈ N/2 · Σ_n (2 g_n sin φ_n)² ≈ 1.1e3."""
    from eascal.physics.harmonics import azimuthal_harmonics

    l, m, _ = simulate_directions(1_000_000, harmonics=((1, 0.05, 0.3), (2, 0.02, 1.2)), seed=9)
    phi = np.mod(np.arctan2(m, l), 2 * np.pi)
    harmonics = [h.to_dict() for h in azimuthal_harmonics(phi, orders=(1, 2))]
    edges = np.linspace(0.0, 2 * np.pi, 73)
    counts = np.histogram(phi, bins=edges)[0].astype(float)
    ndof = counts.size - 2 * len(harmonics)
    assert binned_chi2(counts, edges, harmonics) < ndof + 5 * math.sqrt(2 * ndof)
    flipped = [dict(h, phase=-h["phase"]) for h in harmonics]
    assert binned_chi2(counts, edges, flipped) > ndof + 600


@pytest.mark.parametrize("stage", ["before", "after"])
def test_drawn_model_describes_the_summary_histograms(summary, stage):
    """The curves drawn on the summary's histograms fit them: χ²(72 − 6) within 5σ."""
    edges = np.asarray(summary["azimuth_histograms"]["edges_rad"])
    counts = np.asarray(summary["azimuth_histograms"][stage], dtype=float)
    harmonics = summary[f"harmonics_{stage}"]
    ndof = counts.size - 2 * len(harmonics)
    assert binned_chi2(counts, edges, harmonics) < ndof + 5 * math.sqrt(2 * ndof)


def test_cp_angle_errors_agree_with_monte_carlo():
    """Linear propagation against the spread of θ0, φ0 over 400 000 draws of
    (a, b) (relative precision 1/√(2·4e5) ≈ 0.1 %); σ/s = 0.025 keeps the
    non-linear terms below ~0.1 %."""
    a0, b0, sigma_a, sigma_b = 3.97e-3, 7.34e-3, 2e-4, 1.5e-4
    s_theta, s_phi = cp_angle_errors(a0, b0, sigma_a, sigma_b)
    rng = np.random.default_rng(1)
    a = rng.normal(a0, sigma_a, 400_000)
    b = rng.normal(b0, sigma_b, 400_000)
    assert np.std(np.arcsin(np.hypot(a, b))) == pytest.approx(s_theta, rel=0.01)
    assert np.std(np.arctan2(b, a)) == pytest.approx(s_phi, rel=0.01)
    # Undefined without an azimuth (a = b = 0) or without an error.
    assert all(math.isnan(v) for v in cp_angle_errors(0.0, 0.0, 1e-4, 1e-4))
    assert all(math.isnan(v) for v in cp_angle_errors(a0, b0, math.nan, sigma_b))


def test_headline_shows_the_summarys_own_cp_errors_when_it_has_them(summary):
    """σ(θ0) = 1 mrad, σ(φ0) = 0.2 rad in the summary win over the propagation."""
    cp = summary["characteristic_plane"]
    cp["sigma_theta0_rad"], cp["sigma_phi0_rad"] = 1e-3, 0.2
    page = render_report(summary, generated_at=GENERATED)
    assert f"θ<sub>0</sub> = {cp['theta0_rad'] * 1e3:.1f} ± 1.0\u2009mrad" in page
    assert f"{cp['phi0_rad']:.2f} ± 0.20\u2009rad" in page


@pytest.mark.parametrize("value, sigma, unit, text", [
    (-7.630e-3, 1.669e-3, "", "(−7.6 ± 1.7)\u2009×\u200910<sup>−3</sup>"),
    (1.9644, 0.0844, "rad", "1.964 ± 0.084\u2009rad"),
    (19.895, 1.66, "mrad", "19.9 ± 1.7\u2009mrad"),
    (0.0124, None, "", "0.0124"),
    (None, 0.1, "", '<span class="na">—</span>'),
])
def test_value_with_error_keeps_two_digits_of_the_error(value, sigma, unit, text):
    assert formatting.with_error(value, sigma, unit) == text


# ================================================================ writing
def test_write_report(full_summary, tmp_path):
    path = tmp_path / "report.html"
    write_report(full_summary, path, generated_at=GENERATED)
    assert path.read_text(encoding="utf-8") == render_report(full_summary, generated_at=GENERATED)
    assert os.listdir(tmp_path) == ["report.html"]


def test_write_report_leaves_no_partial_file_when_rendering_raises(full_summary, tmp_path,
                                                                   monkeypatch):
    path = tmp_path / "report.html"
    path.write_text("the previous report")

    def broken(*args):
        raise RuntimeError("a figure failed")

    monkeypatch.setattr(report_html, "windows_figure", broken)
    with pytest.raises(RuntimeError, match="a figure failed"):
        write_report(full_summary, path)
    assert path.read_text() == "the previous report"
    assert os.listdir(tmp_path) == ["report.html"]  # no temporary file left


def test_write_report_to_a_missing_directory_fails_before_rendering(full_summary, tmp_path,
                                                                    monkeypatch):
    monkeypatch.setattr(report_html, "render_report", lambda *a, **k: pytest.fail("rendered"))
    with pytest.raises(InputError, match="does not exist"):
        write_report(full_summary, tmp_path / "no" / "report.html")


# ================================================================ Chromium
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-dev-shm-usage", "--disable-extensions", "--no-default-browser-check",
                  "--mute-audio", "--hide-scrollbars"]
WINDOW = (1400, 4000)


@pytest.fixture(scope="session")
def chromium():
    """Path of the Debian ``chromium``; installed with apt-get when missing (as root)."""
    found = shutil.which("chromium") or ("/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None)
    if found:
        return found
    if os.geteuid() != 0:
        pytest.skip("chromium is not installed and the tests do not run as root to install it "
                    "(apt-get install chromium)")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    for command in (["apt-get", "update"], ["apt-get", "install", "-y", "chromium"]):
        try:
            run = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1800)
        except (OSError, subprocess.TimeoutExpired) as err:
            pytest.fail(f"cannot install chromium for the report tests: {' '.join(command)}: {err}")
        if run.returncode != 0:
            tail = (run.stdout + run.stderr).strip().splitlines()[-5:]
            pytest.fail(f"cannot install chromium for the report tests: '{' '.join(command)}' "
                        f"exited with {run.returncode}: " + " | ".join(tail))
    found = shutil.which("chromium")
    if not found:
        pytest.fail("apt-get installed chromium, but no 'chromium' is on PATH")
    return found


def chromium_env(tmp_path):
    """A private HOME, so that Chromium writes nothing outside tmp_path."""
    home = tmp_path / "home"
    home.mkdir(exist_ok=True)
    return dict(os.environ, HOME=str(home))


class DevTools:
    """Minimal Chrome DevTools Protocol client over ``--remote-debugging-pipe``
    (stdlib only): Chromium reads NUL-terminated JSON commands on fd 3 and
    writes replies and events on fd 4."""

    def __init__(self, chromium, tmp_path, timeout=30.0):
        self.deadline = time.monotonic() + timeout
        profile = tmp_path / "profile-cdp"
        profile.mkdir()
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()
        # Move Chromium's ends above 9 so that dup2 onto 3 and 4 cannot clobber them.
        ends = [fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10) for fd in (to_chrome_r, from_chrome_w)]
        os.close(to_chrome_r)
        os.close(from_chrome_w)

        def on_fds_3_and_4():
            os.dup2(ends[0], 3)
            os.dup2(ends[1], 4)

        try:
            self.process = subprocess.Popen(
                [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--remote-debugging-pipe",
                 "about:blank"],
                preexec_fn=on_fds_3_and_4, close_fds=False, env=chromium_env(tmp_path),
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        finally:
            for fd in ends:
                os.close(fd)
        self._buffer = b""
        self._next_id = 0
        self.events = []

    def _receive(self):
        while b"\0" not in self._buffer:
            left = self.deadline - time.monotonic()
            ready, _, _ = select.select([self._from_chrome], [], [], max(left, 0.0))
            if not ready:
                raise TimeoutError("Chromium did not answer in time")
            chunk = os.read(self._from_chrome, 1 << 20)
            if not chunk:
                raise EOFError("Chromium closed the DevTools pipe")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def call(self, method, params=None, session=None):
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session is not None:
            message["sessionId"] = session
        os.write(self._to_chrome, json.dumps(message).encode() + b"\0")
        while True:
            reply = self._receive()
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]
            self.events.append(reply)

    def wait_for(self, event, session):
        while True:
            for i, message in enumerate(self.events):
                if message.get("method") == event and message.get("sessionId") == session:
                    return self.events.pop(i)
            self.events.append(self._receive())

    def drain(self, seconds):
        """Collect the events of the next ``seconds`` (late console messages)."""
        deadline, self.deadline = self.deadline, time.monotonic() + seconds
        try:
            while True:
                self.events.append(self._receive())
        except TimeoutError:
            pass
        finally:
            self.deadline = deadline

    def open_page(self):
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable", session=session)
        return session

    def close(self):
        try:
            self.call("Browser.close")
            self.process.wait(timeout=10)
        except (OSError, EOFError, TimeoutError, RuntimeError, subprocess.TimeoutExpired):
            pass
        finally:
            if self.process.poll() is None:
                os.killpg(self.process.pid, 9)  # the session this test started, by its id
                self.process.wait(timeout=10)
            os.close(self._to_chrome)
            os.close(self._from_chrome)


# Decodes every image (a broken one rejects) and reports its natural size.
IMAGES_JS = ("Promise.all(Array.from(document.images, i => i.decode().then("
             "() => ({w: i.naturalWidth, h: i.naturalHeight, ok: true}),"
             "e => ({w: i.naturalWidth, h: i.naturalHeight, ok: false, error: String(e)}))))")


def inspect_in_chromium(chromium, tmp_path, page_path):
    """Load ``page_path`` and return (images, console errors, requested URLs, section count)."""
    tools = DevTools(chromium, tmp_path)
    try:
        session = tools.open_page()
        tools.call("Page.navigate", {"url": page_path.as_uri()}, session=session)
        tools.wait_for("Page.loadEventFired", session)
        images = tools.call("Runtime.evaluate", {"expression": IMAGES_JS, "awaitPromise": True,
                                                 "returnByValue": True}, session=session)
        count = tools.call("Runtime.evaluate", {"expression": "document.querySelectorAll('section').length",
                                                "returnByValue": True}, session=session)
        tools.drain(0.5)
    finally:
        tools.close()
    errors, urls = [], []
    for event in tools.events:
        method, params = event.get("method"), event.get("params", {})
        if method == "Log.entryAdded" and params["entry"]["level"] == "error":
            errors.append(params["entry"]["text"])
        elif method == "Runtime.exceptionThrown":
            errors.append(params["exceptionDetails"].get("text", "exception"))
        elif method == "Runtime.consoleAPICalled" and params["type"] in ("error", "assert"):
            errors.append(str(params.get("args")))
        elif method == "Network.loadingFailed":
            errors.append(f"loading failed: {params.get('errorText')} {params.get('blockedReason')}")
        elif method == "Network.requestWillBeSent":
            urls.append(params["request"]["url"])
    return images["result"]["value"], errors, urls, count["result"]["value"]


@pytest.fixture
def report_file(full_summary, tmp_path):
    path = tmp_path / "report.html"
    write_report(full_summary, path)
    return path


@pytest.mark.slow
def test_chromium_screenshot_is_not_blank(chromium, report_file, tmp_path):
    import matplotlib.image

    shot = tmp_path / "report.png"
    profile = tmp_path / "profile-shot"
    run = subprocess.run([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                          f"--screenshot={shot}", f"--window-size={WINDOW[0]},{WINDOW[1]}",
                          report_file.as_uri()],
                         env=chromium_env(tmp_path), capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr[-2000:]
    assert shot.read_bytes().startswith(PNG_SIGNATURE)
    pixels = matplotlib.image.imread(shot)[..., :3]
    assert pixels.shape[:2] == (WINDOW[1], WINDOW[0])
    # Not blank: far from one colour. The page background alone is one colour;
    # the header, cards, figures and tables cover well over 10 % of it.
    rgb = np.round(pixels * 255).astype(np.uint32)
    colours = (rgb[..., 0] << 16 | rgb[..., 1] << 8 | rgb[..., 2]).ravel()
    values, counts = np.unique(colours, return_counts=True)
    assert counts.max() / counts.sum() < 0.9
    assert len(values) > 1000  # anti-aliased text and the colour maps of the figures
    assert pixels[:60].mean() < 0.3  # the dark title bar is drawn at the top


@pytest.mark.slow
def test_chromium_decodes_every_image_without_console_errors(chromium, report_file, tmp_path):
    images, errors, urls, n_sections = inspect_in_chromium(chromium, tmp_path, report_file)
    widths = [int(a["width"]) for t, a in parse(report_file.read_text()).tags if t == "img"]
    assert len(images) == len(widths) == 9
    assert all(i["ok"] for i in images), images
    assert [i["w"] for i in images] == widths and all(i["h"] > 0 for i in images)
    assert errors == []
    assert urls[0] == report_file.as_uri()
    assert all(u.startswith("data:image/png;base64,") for u in urls[1:])  # nothing else fetched
    assert n_sections == 11  # the verdict banner, the ten sections of the summary


@pytest.mark.slow
def test_chromium_check_sees_broken_and_external_images(chromium, report_file, tmp_path):
    """The check above can fail: a copy of the report (never the product)
    with one undecodable image and one image file beside it."""
    (tmp_path / "beside.png").write_bytes(base64.b64decode(
        report_file.read_text().split('src="data:image/png;base64,')[1].split('"')[0]))
    broken = tmp_path / "broken.html"
    broken.write_text(report_file.read_text().replace(
        "</main>", '<img src="data:image/png;base64,AAAA" alt="x"><img src="beside.png" alt="y"></main>'))
    images, errors, urls, _ = inspect_in_chromium(chromium, tmp_path, broken)
    assert [i["ok"] for i in images] == [True] * 9 + [False, False]
    assert [i["w"] for i in images[9:]] == [0, 0]
    assert any("Content Security Policy" in e and "beside.png" in e for e in errors), errors
