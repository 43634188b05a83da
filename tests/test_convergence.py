"""Convergence under hit rejection: decisions frozen at stalled offsets
(eascal.calib.steps.freeze_decisions, eascal.kernels.eventfit.refit_decided).

Hard cuts (the noise window, the robust rejection, the χ² cut) make a pass a
discontinuous function of the offsets: near the fixed point hits at a cut's
edge flip from pass to pass and the offsets wander far below their errors
but above the tolerance. Each number compared with says where it comes
from: a direct computation in the test, or the statistics of the offsets.
"""

import warnings

import numpy as np
import pytest

from eascal import ArrayGeometry, CalibrationConfig, calibrate
from eascal.calib import steps
from eascal.calib.truth import offset_differences
from eascal.errors import ConvergenceWarning
from eascal.hits import Hits
from eascal.reco.reconstruction import reconstruct
from eascal.reco.selection import EventSelection
from eascal.sim.simulation import ShowerRealism, SimulationConfig, simulate

#: The noisy runs of studies/noise_window_seeds.py: 10 × 10 detectors 15 m
#: apart, 1 ns jitter, 10 µs readout, a 300 ns noise window, 4σ rejection.
GRID = (10, 135.0)
SELECTION = EventSelection(noise_window_ns=300.0, reject_sigma=4.0)


@pytest.fixture(scope="module")
def grid():
    return ArrayGeometry.square_grid(GRID[0], side=GRID[1])


def noisy_run(geometry, rate_hz, n_events, seed):
    realism = ShowerRealism(front="plane", noise_rate_hz=rate_hz, noise_window_ns=10_000.0)
    return simulate(geometry, SimulationConfig(n_events=n_events, jitter_ns=1.0, seed=seed,
                                               realism=realism))


# ---------------------------------------------------------------- the kernel
def test_decision_offsets_equal_to_the_offsets_change_nothing(grid):
    sim = noisy_run(grid, 1e4, 2000, seed=21)
    offsets = sim.true_offsets_ns
    selection = EventSelection(noise_window_ns=300.0, reject_sigma=3.0, max_chi2_ndf=5.0)
    plain = reconstruct(sim.hits, grid, offsets, selection=selection, residuals=True)
    frozen = reconstruct(sim.hits, grid, offsets, residuals=True, selection=EventSelection(
        **{**selection.to_dict(), "decision_offsets_ns": offsets}))
    for name in ("status", "l", "m", "t0_ns", "chi2", "n_hits", "n_rejected", "residuals_ns"):
        np.testing.assert_array_equal(getattr(plain, name), getattr(frozen, name), err_msg=name)


def test_hits_are_chosen_at_the_decision_offsets_and_fitted_at_the_current_ones(grid):
    # Decisions at the true offsets, the fit 0.5 ns (RMS) away from them: the
    # same hits and statuses as deciding and fitting at the true offsets,
    # and the directions of a plain fit of just those hits at the others.
    sim = noisy_run(grid, 1e4, 2000, seed=22)
    decide = sim.true_offsets_ns
    current = decide + np.random.default_rng(1).normal(0.0, 0.5, grid.n_detectors)
    selection = EventSelection(noise_window_ns=300.0, reject_sigma=3.0, max_chi2_ndf=5.0)
    at_decision = reconstruct(sim.hits, grid, decide, selection=selection, residuals=True)
    frozen = reconstruct(sim.hits, grid, current, residuals=True, selection=EventSelection(
        **{**selection.to_dict(), "decision_offsets_ns": decide}))
    np.testing.assert_array_equal(frozen.status, at_decision.status)
    np.testing.assert_array_equal(np.isnan(frozen.residuals_ns), np.isnan(at_decision.residuals_ns))
    np.testing.assert_array_equal(frozen.n_rejected, at_decision.n_rejected)
    ok = frozen.ok
    h = sim.hits
    events = np.repeat(np.arange(h.n_events), np.diff(h.event_offsets))
    kept = np.isfinite(frozen.residuals_ns) & ok[events]
    only = Hits.from_rows(h.event_id[events[kept]], h.detector_index[kept], h.time_ns[kept],
                          n_detectors=grid.n_detectors)
    plain = reconstruct(only, grid, current)
    assert plain.l.size == ok.sum()
    np.testing.assert_allclose(plain.l, frozen.l[ok], rtol=0, atol=1e-12)
    np.testing.assert_allclose(plain.m, frozen.m[ok], rtol=0, atol=1e-12)
    assert not np.allclose(frozen.l[ok], at_decision.l[ok], rtol=0, atol=1e-6)


def test_decision_offsets_must_be_finite():
    from eascal.errors import InputError

    with pytest.raises(InputError, match="decision_offsets_ns"):
        EventSelection(decision_offsets_ns=np.array([0.0, np.nan]))
    assert "decision_offsets_ns" not in EventSelection(decision_offsets_ns=[0.0]).to_dict()


# ---------------------------------------------------------------- the calibration
def _calibrate(sim, geometry, **config):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        result = calibrate(sim.hits, geometry, CalibrationConfig(selection=SELECTION, **config))
    return result, [w for w in caught if issubclass(w.category, ConvergenceWarning)]


@pytest.mark.parametrize("seed, mechanism", [(3, "wandering"), (6, "2-cycle")])
def test_rejection_flip_flop_converges(grid, seed, mechanism, monkeypatch):
    # Regression (issue 11: "30-50 % of runs never converge"): 1 kHz of noise,
    # 3·10⁴ showers. Seed 3: ~20 of 4·10⁴ rejected hits at the cut's edge
    # flip every pass and the largest change wanders at 2-6·10⁻³ ns; seed 6:
    # one noise hit 144 ns off in an 8-hit event sits at the edge of the cut
    # its own pull sets and flips every pass, a 2-cycle of its detector at
    # 0.025 ns (0.35 σ_res). Both stopped after 50 passes, unconverged.
    sim = noisy_run(grid, 1e3, 30_000, seed=seed)
    result, warned = _calibrate(sim, grid)
    assert result.converged and not warned and result.passes < 30
    frozen_at = result.decisions_frozen_at
    assert frozen_at is not None and frozen_at < result.passes
    assert result.summary()["selection"]["decisions_frozen_at_pass"] == frozen_at
    # Never frozen, the offsets still wander at the end: the frozen ones are
    # one point of that wandering, within its amplitude (the freeze's
    # bound, FREEZE_FRACTION of the residual term of the floor, twice: the
    # wandering run's own last step and the frozen run's) of where it ends.
    monkeypatch.setattr(steps, "FREEZE_FRACTION", 0.0)
    wandering, warned = _calibrate(sim, grid, max_passes=frozen_at + 10)
    assert not wandering.converged and warned and wandering.decisions_frozen_at is None
    ok = result.ok & wandering.ok
    residual_floor = np.sqrt(np.mean(result.sigma_residual_ns[ok] ** 2))
    apart = result.offsets_ns[ok] - wandering.offsets_ns[ok]
    assert np.sqrt(np.mean((apart - apart.mean()) ** 2)) < 2 * 0.1 * residual_floor
    # And no worse than the floor allows: one run's RMS/floor scatters as
    # √(χ²_k/k) with ~2 effective terms (the CP plane dominates the floor):
    # P(> 2.5) = exp(−6.25) = 0.2 %.
    _, rms = offset_differences(sim.true_offsets_ns, result.offsets_ns, result.ok)
    assert rms / result.floor_ns < 2.5


def test_clean_runs_that_converge_are_not_frozen(paper_geometry):
    # The change falls every pass to the tolerance: no stall, no freeze, the
    # same result as before the freeze existed (bit for bit: the kernels'
    # path without decision offsets is the old one).
    sim = simulate(paper_geometry, SimulationConfig(n_events=5000, jitter_ns=1.0, seed=9))
    result = calibrate(sim.hits, paper_geometry, CalibrationConfig(
        selection=EventSelection(reject_sigma=4.0, max_chi2_ndf=3.0)))
    assert result.converged and result.decisions_frozen_at is None


def test_a_stall_above_the_statistical_floor_still_warns(grid):
    # 500 showers: a detector has ~75 hits and σ_res ~0.5 ns; a flipping hit
    # or event moves the offsets by a fair part of that, and the hard cut
    # then defines them no better than the floor's own scale. Such a stall
    # is real non-convergence at the statistical level: no freeze, and a
    # ConvergenceWarning. (Seed 4 today: a 2-cycle of 0.2 ns on many
    # detectors, RMS 0.22 σ_res.) Each run converges, or warns unfrozen
    # with its last steps' RMS at least FREEZE_FRACTION of σ_res (or one
    # detector's beyond its own error).
    stalled = 0
    for seed in range(1, 6):
        sim = noisy_run(grid, 1e3, 500, seed=seed)
        offsets = []
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            result = calibrate(sim.hits, grid, CalibrationConfig(selection=SELECTION, min_hits=20),
                               on_update=lambda passes, o, kept=offsets: kept.append(o))
        warned = any(issubclass(w.category, ConvergenceWarning) for w in caught)
        assert warned != result.converged, seed
        if result.converged:
            continue
        stalled += 1
        assert result.decisions_frozen_at is None, seed
        ok = result.ok
        moved = np.max([np.abs(b - a)[ok] for a, b in zip(offsets[-4:], offsets[-3:])], axis=0)
        sigma = result.sigma_residual_ns[ok]
        floor = np.sqrt(np.mean(sigma ** 2))
        assert (np.sqrt(np.mean(moved ** 2)) >= steps.FREEZE_FRACTION * floor
                or np.any(moved >= sigma)), seed
    assert stalled >= 1


def test_frozen_decisions_stream_as_in_memory(tmp_path, grid):
    # The decision offsets travel in the selection, so every source applies
    # them: a Parquet stream in chunks gives the sums of the memory pass.
    from eascal import io
    from eascal.sources import ParquetSource, as_source

    sim = noisy_run(grid, 1e4, 3000, seed=23)
    io.write_hits(sim.hits, grid, tmp_path / "h.parquet")
    decide = sim.true_offsets_ns
    current = decide + np.random.default_rng(2).normal(0.0, 0.5, grid.n_detectors)
    selection = EventSelection(**{**SELECTION.to_dict(), "decision_offsets_ns": decide})
    used = np.ones(grid.n_detectors, bool)
    passes = [source.run_pass(grid, current, used, None, selection, "flat") for source in
              (as_source(sim.hits), ParquetSource(tmp_path / "h.parquet", grid, chunk_hits=5000))]
    np.testing.assert_array_equal(passes[0].count, passes[1].count)
    np.testing.assert_array_equal(passes[0].rejected, passes[1].rejected)
    np.testing.assert_allclose(passes[0].sum_wr, passes[1].sum_wr, rtol=0, atol=1e-9)
