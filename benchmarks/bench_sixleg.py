"""Benchmark: the whole fly's replay (six legs, specs/drosophila/fly.yaml) against one leg's, on the same motion.

On the six-leg walking motion (data/motions/walking_df3d_sixleg.npz: the DeepFly3D recording through IK,
scripts/make_sixleg_motion.py; 496 samples at 500 Hz), with the same settings for both:

* **one leg**: ``flycompile run replay fly.yaml --set leg=RF`` (the foreleg: 15 MTUs, the most of any leg) on
  the motion's RF columns (written to a temporary one-leg motion file);
* **six legs**: ``flycompile run replay fly.yaml`` (every leg, leg by leg: flycompile.experiments.replay_fly);

both through the experiment (compile, inverse dynamics, static optimisation, forward dynamics at 10 kHz, the
results files; ``--plots`` adds the PNGs, ``--video`` the MP4), wall clock, best of ``--repeats``.  The goal of
issue 18: six legs ≤ 6× one leg.

It also checks that leg by leg is the whole fly: the same pipeline (flycompile.sim.replay.replay) on the whole
fly's model at once (one MuJoCo model of 38 DoFs, one QP per frame over the 90 MTUs, one forward simulation),
timed too, and the largest differences between its inverse-dynamics torques, SO activations and simulated angles
and the legs' (``--no-whole`` skips it).

Reserves (``--reserves``, default 1 µN·mm on every DoF): the middle and hind legs' muscles are a scaffold (issue
18), so without reserves static optimisation is infeasible on every frame of those legs and their replay means
nothing; the reserves' share is printed per leg.

Run:  nice -n 10 python benchmarks/bench_sixleg.py [--frames 0 496] [--repeats 1] [--plots] [--video]
          [--reserves 1.0] [--workers 1] [--out results.json]

``--workers N`` replays the six legs N at a time (the replay's ``workers`` setting; one leg is one leg either way).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
FLY = ROOT / "specs" / "drosophila" / "fly.yaml"
MOTION = ROOT / "data" / "motions" / "walking_df3d_sixleg.npz"
ONE = "RF"


def timed_run(model, config, outdir, repeats):
    from flycompile.experiments.replay import Replay

    best, res = None, None
    for k in range(repeats):
        t0 = time.perf_counter()
        res = Replay().run(model, config=config, outdir=outdir / f"run{k}")
        dt = time.perf_counter() - t0
        best = dt if best is None else min(best, dt)
    return best, res


def whole_fly(model, mo, settings):
    """The pipeline on the whole fly at once (not leg by leg): its time and output."""
    from flycompile.model.passive import override_passive
    from flycompile.sim.replay import replay

    m = override_passive(model, armature=settings.armature)
    t0 = time.perf_counter()
    out = replay(m, mo, settings)
    return time.perf_counter() - t0, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, nargs=2, default=None, help="[start, stop) frames (default: all)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--reserves", type=float, default=1.0, help="reserve optimal torque, µN·mm (0: none)")
    ap.add_argument("--plots", action="store_true")
    ap.add_argument("--video", action="store_true")
    ap.add_argument("--no-whole", action="store_true", help="skip the whole-fly-at-once comparison")
    ap.add_argument("--workers", type=int, default=1,
                    help="the six-leg run's `workers`: legs replayed at once in this many processes (default 1)")
    ap.add_argument("--out", default=None, help="write the numbers as JSON here")
    a = ap.parse_args(argv)

    from flycompile import load_model
    from flycompile.experiments.replay import ReplayConfig, load_reference
    from flycompile.experiments.replay_fly import leg_labels, leg_motion
    from flycompile.motion.formats import save_motion

    fly = load_model(FLY)
    base = {"reserves": a.reserves or None, "plots": a.plots, "progress": False, "video": a.video}
    if a.frames:
        base["frames"] = list(a.frames)
    out: dict = {"motion": MOTION.name, "settings": base, "repeats": a.repeats, "workers": a.workers}
    with tempfile.TemporaryDirectory(prefix="bench-sixleg-") as tmp:
        tmp = Path(tmp)
        cfg_all = ReplayConfig(motion=str(MOTION), **base)
        mo = load_reference(fly, cfg_all)
        one_leg_file = save_motion(leg_motion(mo, [d for d in fly.dof_names if d.startswith(f"joint_{ONE}")]),
                                   tmp / f"{ONE}.npz")
        cfg_one = dict(base, motion=str(one_leg_file), leg=ONE)
        cfg_one.pop("frames", None)  # the one-leg file holds only the selected frames already
        # warm-up (imports, caches, the first compile), so neither timed run pays for them
        timed_run(fly, dict(cfg_one, frames=[84, 90], plots=False, video=False), tmp / "warmup", 1)
        t_one, r_one = timed_run(fly, cfg_one, tmp / "one", a.repeats)
        print(f"one leg ({ONE}): {t_one:.2f} s", flush=True)
        t_all, r_all = timed_run(fly, dict(base, motion=str(MOTION), workers=a.workers), tmp / "all", a.repeats)
        print(f"six legs ({a.workers} worker{'s' if a.workers > 1 else ''}): {t_all:.2f} s  "
              f"({t_all / t_one:.2f}x one leg)", flush=True)
        s = r_all.summary
        out["one_leg"] = {"leg": ONE, "seconds": t_one, "stages_s": r_one.summary["timings_s"]}
        out["six_legs"] = {"seconds": t_all, "ratio_to_one_leg": t_all / t_one, "timings_s": s["timings_s"],
                           "legs": {lab: {"stages_s": ls["timings_s"],
                                          "so_infeasible_frames": ls["static_optimization"]["infeasible_frames"],
                                          "reserve_share": (ls["static_optimization"]["reserve_share"] or {}).get(
                                              "overall"),
                                          "mean_r2_moving": (ls.get("forward_dynamics") or {}).get("mean_r2_moving"),
                                          "instability": (ls.get("forward_dynamics") or {}).get("instability")}
                                    for lab, ls in s["legs"].items()}}
        # the numbers behind the leg-by-leg replay: the whole fly's mass matrix and bias forces across legs
        from flycompile.model.legs import select_leg
        from flycompile.sim.legcoupling import leg_coupling
        from flycompile.sim.mjmodel import mjmodel_for

        legs = {lab: list(select_leg(fly, sel).dof_names) for lab, sel in leg_labels(fly).items()}
        c = leg_coupling(fly, mjmodel_for(fly, "kinematics"), legs)
        print(f"coupling: mass matrix between legs {c['mass_matrix_between_legs_relative']:.3g} of its largest entry, "
              f"bias forces changed by the other legs {c['bias_force_change_relative']:.3g} (relative); independent: "
              f"{c['independent']}", flush=True)
        out["coupling_on_the_compiled_fly"] = c
        if not a.no_whole:
            t_whole, w = whole_fly(fly, mo, ReplayConfig(motion=str(MOTION), **base))
            names = list(fly.dof_names)
            muscles = list(fly.muscle_names)
            d_tau = d_act = d_q = 0.0
            for lab in leg_labels(fly):
                legdir = r_all.outdir / "legs" / lab
                leg_dofs = s["legs"][lab]["leg"]["dofs"]
                leg_mus = s["legs"][lab]["leg"]["muscles"]
                cols = [names.index(d) for d in leg_dofs]
                tq = _read_csv(legdir / "torques.csv")
                d_tau = max(d_tau, float(np.abs(np.stack([tq[f"id_{d}"] for d in leg_dofs], 1)
                                                - w.inverse.tau_id[:, cols]).max()))
                ac = _read_csv(legdir / "activations.csv")
                d_act = max(d_act, float(np.abs(np.stack([ac[m] for m in leg_mus], 1)
                                                - w.so.activations[:, [muscles.index(m) for m in leg_mus]]).max()))
                if w.forward is not None:
                    an = _read_csv(legdir / "angles.csv")
                    sim = np.stack([an[f"sim_{d}"] for d in leg_dofs], 1)
                    K = min(len(sim), len(w.forward.q))
                    d_q = max(d_q, float(np.abs(sim[:K] - w.forward.q[:K][:, cols]).max()))
            print(f"whole fly at once (pipeline only): {t_whole:.2f} s; leg by leg vs at once: max |Δτ_ID| "
                  f"{d_tau:.3g} µN·mm, max |Δa| {d_act:.3g}, max |Δq| {np.degrees(d_q):.3g}°", flush=True)
            out["whole_fly_at_once"] = {"pipeline_seconds": t_whole, "timings_s": w.timings,
                                        "max_abs_diff_tau_id_uNmm": d_tau, "max_abs_diff_activation": d_act,
                                        "max_abs_diff_q_deg": float(np.degrees(d_q)),
                                        "max_abs_tau_id_uNmm": float(np.abs(w.inverse.tau_id).max())}
    for lab, v in out["six_legs"]["legs"].items():
        print(f"  {lab}: {v['stages_s'].get('leg_total_s', 0):.2f} s; SO infeasible {v['so_infeasible_frames']}; "
              f"reserves' share {v['reserve_share']}; mean R² (moving) {v['mean_r2_moving']}")
    if a.out:
        Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    return 0


def _read_csv(path: Path) -> dict:
    from flycompile.motion.formats import read_table

    t = read_table(path)
    return {c: np.asarray(t.col(c), dtype=float) for c in t.columns}


if __name__ == "__main__":
    raise SystemExit(main())
