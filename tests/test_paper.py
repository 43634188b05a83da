"""`eascal paper` at reduced size: every figure written, every number of the
paper reproduced within the tolerance its statistics give at that size (each
check carries its tolerance, computed from the run's own standard errors, so
they scale as 1/√N by themselves; the RMS bound of Sec. 3.1 is scaled by
√(10⁶/N), see eascal.studies.paper)."""

import json

import pytest

from eascal.cli import main
from eascal.studies.paper import reproduce

N_EVENTS = 100_000
FIGURES = ("fig1_toy_cp", "fig2_offsets", "fig3_azimuth", "fig4_space_angle",
           "fig5_premodulation")


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    return out, reproduce(out, n_events=N_EVENTS, seed=1, log=lambda *a: None)


def test_every_figure_is_written(paper_run):
    out, _ = paper_run
    for stem in FIGURES:
        for ext, magic in (("png", b"\x89PNG"), ("pdf", b"%PDF")):
            path = out / f"{stem}.{ext}"
            assert path.stat().st_size > 10_000, path
            assert path.read_bytes()[:4] == magic


def test_numbers_files_agree_with_each_other(paper_run):
    out, numbers = paper_run
    assert json.loads((out / "numbers.json").read_text()) == numbers
    md = (out / "numbers.md").read_text()
    for check in numbers["checks"]:
        assert check["quantity"] in md


@pytest.mark.parametrize("quantity", [
    "mode of the zenith pdf", "⟨1/sinθ⟩ of cos⁶θ sinθ", "θ0 from a = 3.97e-3",
    "φ0 from a, b", "p1 = sinθ0⟨1/sinθ⟩ for the paper's CP",
    "⟨1/sinθ⟩ of the simulated showers", "CP a =", "CP b =", "RMS of offset − calibration",
    "Fig. 1, CP (0.02, 0.4): g1 vs Eq. 7", "Fig. 1, CP (0.2, 1.2): g2", "Fig. 1, CP (0.2, 1.2): g3",
    "Fig. 3: p1", "Fig. 3: p2", "Fig. 3: Rayleigh", "Fig. 4", "Fig. 5: g1'", "Fig. 5: g2",
    "Fig. 5: φ1", "Sec. 3.2: RMS",
])
def test_each_number_of_the_paper_is_reproduced(paper_run, quantity):
    _, numbers = paper_run
    matches = [c for c in numbers["checks"] if c["quantity"].startswith(quantity)]
    assert matches, quantity
    for c in matches:
        assert c["agree"], c


def test_exact_numbers_are_exact(paper_run):
    # These rows compare closed forms with the paper's printed digits: they do
    # not depend on N, so pin the values themselves.
    _, numbers = paper_run
    by_name = {c["quantity"]: c for c in numbers["checks"]}
    assert by_name["⟨1/sinθ⟩ of cos⁶θ sinθ"]["reproduced"] == pytest.approx(35 * 3.141592653589793 / 32)
    assert by_name["mode of the zenith pdf ∝ cos⁶θ sinθ (deg)"]["reproduced"] == pytest.approx(22.2077, abs=1e-4)


def test_cli_paper_refuses_a_file_as_output(tmp_path, capsys):
    target = tmp_path / "a_file"
    target.write_text("x")
    assert main(["paper", "--output", str(target), "--events", "1000"]) == 2
    assert "a_file" in capsys.readouterr().err
    assert target.read_text() == "x"
