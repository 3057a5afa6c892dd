"""Benchmark of the replay pipeline against OpenSim 4.6, side by side in one process.

On the bundled foreleg and the 225-frame walking clip (data/motions/walking.npz, 500 Hz, 0.448 s):

* our static optimisation: MuJoCo inverse dynamics + muscle geometry (one pass) + the batched QP
  (flycompile.sim.static_opt), timed without the MJCF compile — on the bundled spec and on the OpenSim
  peer variant (no passive joint properties or armature, as the paper's .osim);
* OpenSim's StaticOptimization (AnalyzeTool) on specs/drosophila/source/flymimic_best_combined.osim (the paper's .osim)
  with the same coordinates;
* our forward dynamics: 10 kHz, core actuation (Hill core every physics step), the SO activations as
  excitations (flycompile.sim.replay.forward_replay);
* OpenSim forward dynamics of the same model driven by its SO activations as excitations
  (PrescribedController, Manager with OpenSim's default integrator); with ``--osim-fd-horizon`` below the
  clip length it runs that long and the time is extrapolated linearly to 0.448 s (said in the output);
* the raw MuJoCo step rate of the compiled model (mj_step with nstep, no muscle force computation):
  the physical limit for forward dynamics.

Run:  python benchmarks/bench_replay.py [--osim-fd-horizon 0.448] [--repeats 5]   (default: the whole clip, ~25 s of OpenSim FD;
      a short horizon extrapolates and underestimates: 0.02 s gave 4.6 s against 22 s measured)
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"
WALKING = ROOT / "data" / "motions" / "walking.npz"
OSIM = ROOT / "specs" / "drosophila" / "source" / "flymimic_best_combined.osim"  # the repository's copy


def best_of(fn, repeats):
    fn()  # warm-up (imports, caches)
    ts = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), float(np.median(ts)), out


def ours_so(model, mj, motion, **kw):
    from flycompile.sim.dynamics import inverse_dynamics
    from flycompile.sim.static_opt import static_optimization

    inv = inverse_dynamics(model, motion, mjmodel=mj)
    return static_optimization(model, motion, inv, **kw)


def opensim_fd(osim_path, t, q, qd, activations, muscles, coordinates, horizon):
    """OpenSim forward dynamics from the first frame with the activations as excitations; (seconds, horizon)."""
    import opensim

    opensim.Logger.setLevelString("error")
    m = opensim.Model(str(osim_path))
    ctrl = opensim.PrescribedController()
    ctrl.setName("so_excitations")
    ms = m.getMuscles()
    for i, name in enumerate(muscles):
        f = opensim.PiecewiseLinearFunction()
        for k in range(len(t)):
            f.addPoint(float(t[k]), float(activations[k, i]))
        ctrl.addActuator(ms.get(name))
        ctrl.prescribeControlForActuator(name, f)
    m.addController(ctrl)
    s = m.initSystem()
    cs = m.getCoordinateSet()
    for j, c in enumerate(coordinates):
        cs.get(c).setValue(s, float(q[0, j]), False)
        cs.get(c).setSpeedValue(s, float(qd[0, j]))
    for i, name in enumerate(muscles):
        ms.get(name).setActivation(s, float(activations[0, i]))
    m.realizeVelocity(s)
    s.setTime(float(t[0]))
    mgr = opensim.Manager(m)
    mgr.initialize(s)
    t0 = time.perf_counter()
    mgr.integrate(float(t[0] + horizon))
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--osim-fd-horizon", type=float, default=0.448,
                    help="simulated seconds of OpenSim forward dynamics (extrapolated to the clip if shorter; default: the whole clip)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-opensim", action="store_true")
    ap.add_argument("--json", type=Path, help="also write the numbers to this file")
    args = ap.parse_args(argv)

    import mujoco

    from flycompile import load_model
    from flycompile.model.peer import osim_peer
    from flycompile.motion.formats import load_motion
    from flycompile.sim.actuation import compile_for
    from flycompile.sim.replay import forward_replay
    from flycompile.sim.static_opt import opensim_derivatives

    out: dict = {"clip": str(WALKING)}
    base = load_model(FORELEG)
    peer = osim_peer(base)
    t0 = time.perf_counter()
    mj_base = compile_for(base, "core")
    out["compile_core_s"] = time.perf_counter() - t0
    mj_peer = compile_for(peer, "core")
    mo = load_motion(WALKING, base)
    T = mo.n_frames
    duration = float(mo.t[-1] - mo.t[0])
    out["frames"], out["duration_s"] = T, duration

    # --- our SO
    for tag, model, mj, motion, kw in (
            ("bundled", base, mj_base, mo, {}),
            ("bundled_reserves", base, mj_base, mo, {"reserves": 1.0}),
            ("peer_opensim_formulation", peer, mj_peer, opensim_derivatives(load_motion(WALKING, peer)),
             {"passive_muscle_forces": False})):
        best, med, so = best_of(lambda: ours_so(model, mj, motion, **kw), args.repeats)
        out[f"ours_so_{tag}_s"] = {"best": best, "median": med, "infeasible_frames": len(so.infeasible),
                                   "qp_iterations": so.info["qp_iterations"]}
        if tag == "bundled":
            so_bundled = so
        if tag == "peer_opensim_formulation":
            so_peer, mo_peer = so, motion
        print(f"our SO ({tag}): best {best * 1e3:.1f} ms, median {med * 1e3:.1f} ms "
              f"({len(so.infeasible)} infeasible frames, {so.info['qp_iterations']} QP iterations)")

    # --- our FD (10 kHz, core actuation)
    dt = float(mj_base.opt.timestep)
    for tag, model, mj, motion, so in (("bundled", base, mj_base, mo, so_bundled), ("peer", peer, mj_peer, mo_peer, so_peer)):
        best, med, fr = best_of(lambda: forward_replay(model, mj, motion, so.activations), max(1, args.repeats // 2))
        out[f"ours_fd_{tag}_s"] = {"best": best, "median": med, "steps": fr.steps, "steps_per_s": fr.steps / best,
                                   "instability": fr.instability}
        print(f"our FD ({tag}, {fr.steps} steps at {1 / dt:.0f} Hz, core actuation): best {best * 1e3:.1f} ms "
              f"({fr.steps / best:.0f} steps/s){'; instability ' + str(fr.instability) if fr.instability else ''}")

    # --- raw MuJoCo step rate (no muscle computation), the physical limit
    d = mujoco.MjData(mj_base)
    n = 20000
    best, _, _ = best_of(lambda: mujoco.mj_step(mj_base, d, nstep=n), 3)
    out["mujoco_raw_steps_per_s"] = n / best
    print(f"raw MuJoCo step rate of the compiled foreleg: {n / best:.0f} steps/s "
          f"(the clip's {int(round(duration / dt))} steps: {duration / dt / (n / best) * 1e3:.1f} ms)")

    # --- OpenSim
    if not args.no_opensim:
        try:
            import opensim  # noqa: F401
        except ImportError:
            print("opensim not installed: OpenSim timings skipped")
            args.no_opensim = True
    if not args.no_opensim and not OSIM.is_file():
        raise SystemExit(f"the paper's .osim is missing: {OSIM} (bundled with the repository; restore it from git, "
                         "or pass --no-opensim)")
    if not args.no_opensim:
        from flycompile.sim.static_opt import opensim_static_optimization

        with tempfile.TemporaryDirectory() as tmp:
            o = opensim_static_optimization(OSIM, mo.t, mo.q, coordinates=base.dof_names, outdir=tmp, name="walk")
        out["opensim_so_s"] = o["seconds"]
        out["opensim_so_failed_frames"] = len(o["failed_frames"])
        print(f"OpenSim 4.6 SO (AnalyzeTool): {o['seconds']:.2f} s ({len(o['failed_frames'])} failed frames)")
        idx = [o["muscles"].index(nm) for nm in base.muscle_names]
        horizon = min(args.osim_fd_horizon, duration)
        secs = opensim_fd(OSIM, mo.t, mo.q, mo.qd, o["activations"][:, idx], base.muscle_names, base.dof_names, horizon)
        fd_full = secs * duration / horizon
        out["opensim_fd"] = {"horizon_s": horizon, "seconds": secs, "extrapolated_to_clip_s": fd_full,
                             "extrapolated": horizon < duration}
        print(f"OpenSim 4.6 FD: {secs:.2f} s for {horizon:g} s simulated"
              + (f" -> extrapolated {fd_full:.1f} s for the clip's {duration:g} s" if horizon < duration else ""))
        so_ours = out["ours_so_bundled_s"]["best"]
        fd_ours = out["ours_fd_bundled_s"]["best"]
        out["ratio_so"] = o["seconds"] / so_ours
        out["ratio_fd"] = fd_full / fd_ours
        print(f"ratios: SO {out['ratio_so']:.0f}x (goal >= 250x), FD {out['ratio_fd']:.0f}x (goal >= 250x)")
    print(f"goals: our SO <= 0.05 s: {out['ours_so_bundled_s']['best']:.4f} s; our FD <= 0.2 s: "
          f"{out['ours_fd_bundled_s']['best']:.4f} s")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2, default=str) + "\n")
    return out


if __name__ == "__main__":
    main()
