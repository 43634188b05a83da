"""Where the learned front profile's error on CORSIKA fronts comes from (docs/method.md §10).

A diagnostic, not a calibration recipe: it calibrates issue 11's CORSIKA case
(``eascal.sim.scenarios.corsika_scenario``) with ``--front-profile learn`` and
splits RMS(true − found) into the offsets' mode that a front ∝ ρ² mimics (the
amplitude of the unit-RMS pattern |r − c|² less its plane; ``mode_amp``, in
floors and ns) and the rest (``resid``: mostly the CP plane, which the floor
counts). ``--core given`` swaps the true cores into the calibration's passes
(the passes take no cores from the API: ``eascal.reco.passes.front_arrays`` is
wrapped here, a device of this study only), which isolates the mode condition
from the core estimate; ``--all-events`` takes the direction–core sums of the
'tilt' condition over every event instead of the cores one spacing inside the
array. ``--tdump`` refits the events at the result and prints the tilt
condition's own statistical error: the spread of its sum, mostly that of the
true directions' chance correlation with the cores, turned into ns of mode.

Run (each ~10–30 s at 10⁵ showers with the true cores, a few minutes with LDF)::

    .venv/bin/python studies/profile_mode_diagnosis.py --events 100000 --seed 1 --core given --mode tilt
    .venv/bin/python studies/profile_mode_diagnosis.py --events 100000 --seed 1 --core given --all-events
    .venv/bin/python studies/profile_mode_diagnosis.py --events 20000 --seed 1 --core given --tdump
    .venv/bin/python studies/profile_mode_diagnosis.py --events 100000 --seed 1 --core given --all-events --core-noise 8
    .venv/bin/python studies/profile_mode_diagnosis.py --events 100000 --seed 1 --core given --all-events --core-pull 0.1
"""
import argparse, dataclasses, sys, time, warnings
from pathlib import Path
import numpy as np
sys.path.insert(0, str(Path(__file__).resolve().parent))
from corsika_fronts import sapphire_shower, config_of
from eascal.calib import calibrate
from eascal.calib.truth import offset_differences
from eascal.errors import ConvergenceWarning
from eascal.sim.corsika import read_corsika
from eascal.sim.corsika_showers import simulate_corsika
from eascal.sim.scenarios import corsika_scenario
import eascal.reco.passes as rp, eascal.reco.normal as rn, eascal.reco.reconstruction as rr
import eascal.calib.profile as cp


def main(argv=None) -> int:
    REG = {}
    _orig = rr.front_arrays
    def patched(hits, selection, cores=None):  # the true cores into the passes
        if selection.core == "given" and cores is None:
            cores = REG[id(hits.event_offsets)]
        return _orig(hits, selection, cores)
    rp.front_arrays = patched; rn.front_arrays = patched

    p = argparse.ArgumentParser()
    p.add_argument("--events", type=int, default=20000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--core", default="given")
    p.add_argument("--mode", default="tilt")
    p.add_argument("--skip", type=int, default=0)
    p.add_argument("--first", type=int, default=None)
    p.add_argument("--max-passes", type=int, default=50)
    p.add_argument("--plane", action="store_true")
    p.add_argument("--tdump", action="store_true")
    p.add_argument("--all-events", action="store_true", help="direction-core sums over every event, not the box")
    p.add_argument("--theta-max", type=float, default=None)
    p.add_argument("--weights", default="unit", choices=("unit", "learned"),
                   help="--front-profile-weights of the calibration")
    p.add_argument("--core-pull", type=float, default=0.0, metavar="F",
                   help="with --core given: pull the true cores towards the array's centre by "
                   "the fraction F (an LDF-like inward bias)")
    p.add_argument("--core-noise", type=float, default=0.0, metavar="M",
                   help="with --core given: add Gaussian errors of M m (each axis) to the true cores")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    files = [sapphire_shower()]
    geometry, config, corsika = corsika_scenario(files, n_events=a.events, seed=a.seed, plane_front=a.plane)
    if a.theta_max is not None:
        config = dataclasses.replace(config, theta_max_deg=a.theta_max)
    sim = simulate_corsika(geometry, config, corsika, library=read_corsika(files))
    hits = sim.hits
    cx, cy = np.asarray(sim.core_x), np.asarray(sim.core_y)
    keep = np.zeros(hits.n_events, bool); keep[a.skip:a.first] = True
    if not keep.all():
        hits = hits.select_events(keep); cx, cy = cx[keep], cy[keep]
    if a.core_pull:
        cx = geometry.x.mean() + (1.0 - a.core_pull) * (cx - geometry.x.mean())
        cy = geometry.y.mean() + (1.0 - a.core_pull) * (cy - geometry.y.mean())
    if a.core_noise:
        rng = np.random.default_rng(a.seed)
        cx = cx + rng.normal(0.0, a.core_noise, cx.size)
        cy = cy + rng.normal(0.0, a.core_noise, cy.size)
    REG[id(hits.event_offsets)] = (cx, cy)
    flags = ["--front-profile", "learn", "--front-profile-mode", a.mode,
             "--front-profile-weights", a.weights, "--max-passes", str(a.max_passes)]
    if a.core not in ("given",):
        flags += ["--core", a.core]
    cfg = config_of(flags)
    if a.core == "given":
        cfg = dataclasses.replace(cfg, selection=dataclasses.replace(cfg.selection, core="given"))
    TR = []
    def mode_amp(offsets, ok=None):
        dd = np.asarray(sim.true_offsets_ns) - offsets
        f = np.isfinite(dd) if ok is None else ok
        xx, yy = geometry.x[f], geometry.y[f]
        qq = (xx - geometry.x.mean())**2 + (yy - geometry.y.mean())**2
        DD = np.column_stack([np.ones(f.sum()), xx, yy])
        qq = qq - DD @ np.linalg.lstsq(DD, qq, rcond=None)[0]; qq /= np.sqrt(np.mean(qq**2))
        d0 = dd[f] - dd[f].mean()
        amp = float(qq @ d0) / float(qq @ qq)
        return amp, float(np.sqrt(np.mean((d0 - amp*qq)**2)))
    def on_update(passes, offsets):
        TR.append((passes,) + mode_amp(offsets))
    if a.all_events:
        _start = cp.ProfileLearning.start.__func__
        def start(cls, geometry, used=None):
            learning = _start(cls, geometry, used)
            q = learning.quad_mode
            learning.quad_mode = (*q[:3], -np.inf, np.inf, -np.inf, np.inf, *q[7:])
            return learning
        cp.ProfileLearning.start = classmethod(start)
    LAST = {}
    _upd = cp.ProfileLearning.update
    def upd(self, stats, *args, **kw):
        LAST["stats"] = stats
        return _upd(self, stats, *args, **kw)
    cp.ProfileLearning.update = upd
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        r = calibrate(hits, geometry, cfg, on_update=on_update)
    ok = np.asarray(r.ok)
    _, rms = offset_differences(sim.true_offsets_ns, r.offsets_ns, ok)
    fl = r.floor_ns
    amp, res = mode_amp(np.asarray(r.offsets_ns), ok)
    print("TRACE", " ".join(f"{p}:{x:+.3f}/{s:.3f}" for p, x, s in TR[::max(1, len(TR)//12)]))
    print(f"RESULT ev={hits.n_events} seed={a.seed} core={a.core} mode={a.mode} [{a.skip}:{a.first}] "
          f"all_events={a.all_events} weights={a.weights} core_noise={a.core_noise} core_pull={a.core_pull} "
          f"total={rms/fl:.2f} mode_amp={amp/fl:+.2f}fl ({amp:+.3f}ns) resid={res/fl:.2f} "
          f"floor={fl:.4f}ns conv={r.converged} passes={r.passes} excl={int((~ok).sum())} "
          f"t={time.perf_counter()-t0:.0f}s", flush=True)
    if r.front_profile is not None:
        fp = r.front_profile
        print("PROFILE nodes", fp.nodes_m.round(1).tolist())
        for b in range(fp.n_bands):
            print("  band", fp.cos_bounds()[b], fp.delay_ns[b].round(2).tolist())
    if a.tdump:
        from eascal.reco.reconstruction import reconstruct
        st = LAST["stats"]
        learning = cp.ProfileLearning.start(geometry, ok)
        pst = st.profile_stats; groups = cp.band_groups(pst[:, 0])
        T, tau = cp.direction_core_tilt(pst, [st.profile_tilt[x:y].sum(axis=0) for x, y in groups])
        bands = [(st.profile_gram[x:y].sum(axis=0), st.profile_rhs[x:y].sum(axis=0)) for x, y in groups]
        s0, g0, _ = cp.solve_bands(bands, (T, tau)); s1, g1, _ = cp.solve_bands(bands, (T + 1.0, tau))
        dgdT = g1 - g0
        qm = cp.offsets_mode(geometry, ok, learning)
        qrms = float(np.sqrt(np.mean(qm[ok] ** 2)))
        sel = dataclasses.replace(cfg.selection, front_profile=r.front_profile)
        offs = np.where(ok, np.nan_to_num(np.asarray(r.offsets_ns)), 0.0)
        f = reconstruct(hits, geometry, offs, used=ok, selection=sel, cores=(cx, cy))
        good = np.asarray(f.status) == 0
        qx, qy = learning.quad_mode[:2]; box = learning.quad_mode[3:]
        X, Y = cx - qx, cy - qy
        inside = good & (cx >= box[0]) & (cx <= box[1]) & (cy >= box[2]) & (cy <= box[3])
        l, m = np.asarray(f.l)[inside], np.asarray(f.m)[inside]
        Xi, Yi = X[inside], Y[inside]
        ce = (l - l.mean()) * (Xi - Xi.mean()) + (m - m.mean()) * (Yi - Yi.mean())
        Tr = ce.sum()
        sT = np.sqrt(np.sum((ce - ce.mean()) ** 2))
        srt = np.sort(ce ** 2)[::-1]
        print(f"TILT T_pass={T:+.4g} T_recon={Tr:+.4g} sigma_T={sT:.4g} dgamma/dT={dgdT:.4g} "
              f"q_rms={qrms:.4f} -> predicted mode sigma {abs(dgdT)*sT*qrms:.3f} ns; "
              f"inside {inside.sum()} of {good.sum()}; top 1% share of sum c^2 {srt[:len(srt)//100].sum()/srt.sum():.2f}, "
              f"top 10 {srt[:10].sum()/srt.sum():.2f}; kurtosis {np.mean((ce-ce.mean())**4)/np.var(ce)**2:.1f}")
        # the same with direction errors: true directions
        lt, mt = np.asarray(sim.l)[keep][inside], np.asarray(sim.m)[keep][inside]
        el, em = l - lt, m - mt
        print(f"DIRERR rms l err {np.std(el):.4f}, max |err| {np.max(np.hypot(el, em)):.3f}; "
              f"T from errors {np.sum((el-el.mean())*(Xi-Xi.mean())+(em-em.mean())*(Yi-Yi.mean())):+.4g}, "
              f"T from truth {np.sum((lt-lt.mean())*(Xi-Xi.mean())+(mt-mt.mean())*(Yi-Yi.mean())):+.4g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
