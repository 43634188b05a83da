"""`eascal paper`: every figure written, every number of the paper reproduced
under the sampling distribution that its statistics give (eascal.studies.paper, the
"Verdicts" section of its docstring), and the false-alarm rate of those
verdicts over many seeds (the distributions themselves: test_verdicts.py)."""

import json

import numpy as np
import pytest
from scipy import stats

from eascal.cli import main
from eascal.studies.paper import paper_checks, reproduce
from eascal.studies.verdicts import FALSE_ALARM_RATE

N_EVENTS = 100_000
FIGURES = ("fig1_toy_cp", "fig2_offsets", "fig3_azimuth", "fig4_space_angle",
           "fig5_premodulation")
ARITHMETIC = ("mode of the zenith pdf", "⟨1/sinθ⟩ of cos⁶θ sinθ", "θ0 from a = 3.97e-3",
              "φ0 from a, b", "p1 = sinθ0⟨1/sinθ⟩ for the paper's CP")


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
    assert f"α = {FALSE_ALARM_RATE:g}" in md


def test_arithmetic_rows_are_labelled_and_listed_apart(paper_run):
    out, numbers = paper_run
    for c in numbers["checks"]:
        assert c["kind"] == ("arithmetic" if c["quantity"].startswith(ARITHMETIC) else "reproduced")
        assert (c["p_value"] is None) == (c["kind"] == "arithmetic")
    md = (out / "numbers.md").read_text()
    head, tail = md.split("## Arithmetic on the paper's own constants")
    for c in numbers["checks"]:
        assert c["quantity"] in (tail if c["kind"] == "arithmetic" else head)


@pytest.mark.parametrize("quantity", [
    "⟨1/sinθ⟩ of the simulated showers", "CP a =", "CP b =", "RMS of offset − calibration",
    "Fig. 1, CP (0.02, 0.4): g1 vs Eq. 7", "Fig. 1, CP (0.2, 1.2): g2", "Fig. 1, CP (0.2, 1.2): g3",
    "Fig. 3: p1", "Fig. 3: p2", "Fig. 3: g1 after", "Fig. 4", "Fig. 5: g1'", "Fig. 5: g2",
    "Fig. 5: φ1", "Sec. 3.2: RMS", *ARITHMETIC,
])
def test_each_number_of_the_paper_is_reproduced(paper_run, quantity):
    _, numbers = paper_run
    matches = [c for c in numbers["checks"] if c["quantity"].startswith(quantity)]
    assert matches, quantity
    for c in matches:
        assert c["agree"], c
        # The verdict is the acceptance region's, and the region is the p-value's.
        assert (c["low"] is None or c["low"] <= c["reproduced"]) and c["reproduced"] <= c["high"]
        if c["kind"] == "reproduced":
            assert c["p_value"] >= FALSE_ALARM_RATE


def test_exact_numbers_are_exact(paper_run):
    # These rows compare closed forms with the paper's printed digits: they do
    # not depend on N, so pin the values themselves (docs/method.md §3.4).
    _, numbers = paper_run
    by_name = {c["quantity"]: c for c in numbers["checks"]}
    assert by_name["⟨1/sinθ⟩ of cos⁶θ sinθ"]["reproduced"] == pytest.approx(35 * np.pi / 32)
    assert by_name["mode of the zenith pdf ∝ cos⁶θ sinθ (deg)"]["reproduced"] == pytest.approx(
        np.degrees(np.arctan(1 / np.sqrt(6))))


def test_cli_paper_refuses_a_file_as_output(tmp_path, capsys):
    target = tmp_path / "a_file"
    target.write_text("x")
    assert main(["paper", "--output", str(target), "--events", "1000"]) == 2
    assert "a_file" in capsys.readouterr().err
    assert target.read_text() == "x"


# The false-alarm rate itself.
SEEDS = range(1, 25)
SMALL_EVENTS = 10_000


def _binomial_bound(n: int, p: float, tail: float) -> int:
    """Smallest k with P(Binomial(n, p) > k) < tail."""
    return int(stats.binom.isf(tail, n, p))


@pytest.mark.slow
def test_false_alarm_rate_over_seeds():
    # Every reproduced row of 24 independent small runs (10⁴ showers; the
    # nulls hold at any N). If each row disagrees with probability α =
    # FALSE_ALARM_RATE, the count of disagreeing rows is Binomial(rows, α)
    # (rows of one seed that share showers, as g1 and "g1 vs Eq. 7" do, are
    # positively correlated: that keeps the mean and widens the spread
    # little at α this small). Bounds with tail probability < 1e-4:
    # - all 456 rows: ≤ 5 disagree (mean 0.46);
    # - any one row: ≤ 2 of its 24 seeds (Bonferroni over the 19 rows).
    # A verdict whose null does not hold at this N (e.g. a fixed "median
    # space angle after/before < ½", which fails at 10⁴ showers where the
    # CP error is as large as the jitter's) fails the per-row bound; a σ
    # twice too small (α ≈ 0.1) fails the total.
    verdicts = {}
    for seed in SEEDS:
        for c in paper_checks(SMALL_EVENTS, seed):
            if c.kind == "reproduced":
                verdicts.setdefault(c.quantity, []).append(c.agree)
    n_rows = sum(len(v) for v in verdicts.values())
    assert n_rows == 19 * len(SEEDS)
    disagree = {q: v.count(False) for q, v in verdicts.items()}
    assert sum(disagree.values()) <= _binomial_bound(n_rows, FALSE_ALARM_RATE, 1e-4), disagree
    per_row = _binomial_bound(len(SEEDS), FALSE_ALARM_RATE, 1e-4 / len(verdicts))
    assert max(disagree.values()) <= per_row, disagree
