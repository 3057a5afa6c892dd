"""Benchmark of experiment actuation (flycompile.sim.actuation): `core` vs `native`, single and batched, plus the fit.

Measures on the bundled foreleg (specs/drosophila/foreleg.yaml, 7 DoFs, 15 muscles, dt 1e-4 s):

* the fit of the native muscle parameters (time for all muscles) and the ``check-muscles`` report
  (native MuJoCo muscle vs core tension error per muscle);
* the per-step core force evaluation (tabulated, :class:`flycompile.sim.actuation.CoreForce`) against the
  reference :func:`flycompile.muscle.tendon_force`, for 1 and 64 MjData;
* physics steps per second of `core` and `native` actuation, one MjData and batches of B MjData in
  lockstep, with the excitation held for 20 steps per call (500 Hz control) and for 1 step per call;
* native activation dynamics (MuJoCo's explicit Euler) against the exact solution the core uses.

Best of ``--repeats`` timings (the machine may be shared).  Run:
    python benchmarks/bench_actuation.py [--spec specs/drosophila/foreleg.yaml] [--steps 4000]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from _timing import best_of  # noqa: E402 (benchmarks/ is the script's folder)

import flycompile
from flycompile.muscle import activation_step, tendon_force
from flycompile.sim.actuation import CoreActuation, CoreForce, NativeActuation, compile_for, core_params

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    import mujoco

    from flycompile_mjcf import length_ranges, native_muscle_params
    from flycompile_mjcf.musclefit import format_report, muscle_fit_report

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "drosophila" / "foreleg.yaml"))
    ap.add_argument("--steps", type=int, default=4000, help="physics steps per timing")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    model = flycompile.load_model(args.spec)
    n = len(model.muscles)
    print(f"mujoco {mujoco.__version__}, numpy {np.__version__}; {model.name}: {len(model.dofs)} DoFs, {n} muscles")

    # -- the fit and its report
    ranges = length_ranges(model)
    t_fit = best_of(lambda: [native_muscle_params(m, (ranges[m.name].min, ranges[m.name].max))
                          for m in model.muscles], args.repeats)
    print(f"\nfit of the native muscle parameters: {1e3 * t_fit:.1f} ms for {n} muscles")
    t0 = time.perf_counter()
    mj_native = compile_for(model, "native")
    t_native = time.perf_counter() - t0
    t0 = time.perf_counter()
    mj_core = compile_for(model, "core")
    t_core = time.perf_counter() - t0
    print(f"compile + load in MuJoCo: native {t_native:.2f} s, core {t_core:.2f} s (length ranges dominate)")
    print("\n" + format_report(muscle_fit_report(model, mj_native)))

    # -- core force evaluation
    p = core_params(model)
    rng = np.random.default_rng(0)
    print("\ncore force evaluation per call (all muscles):")
    for B in (1, 64):
        shape = (B, n)
        L = p.tendon_slack_length + rng.uniform(0.5, 1.6, shape) * p.optimal_fiber_length
        V = rng.uniform(-0.5, 0.5, shape) * p.optimal_fiber_length * p.max_contraction_velocity
        a = rng.uniform(p.minimum_activation, 1.0, shape)
        k, out = CoreForce(p, shape), np.empty(shape)
        reps = 2000
        t_tab = best_of(lambda: [k(L, V, a, out) for _ in range(reps)], args.repeats) / reps
        t_ref = best_of(lambda: [tendon_force(p, a, L, V) for _ in range(200)], args.repeats) / 200
        err = np.max(np.abs(k(L, V, a, out) - tendon_force(p, a, L, V)) / p.max_isometric_force)
        print(f"  B={B:3d}: tabulated {1e6 * t_tab:7.1f} us, reference tendon_force {1e6 * t_ref:7.1f} us, "
              f"max |diff| {err:.1e} F_max")

    # -- step rates
    steps = args.steps
    print(f"\nphysics steps per second ({steps} steps per timing, best of {args.repeats}):")
    print(f"  {'mode':<7} {'B':>3} {'hold':>5} {'lockstep/s':>11} {'instance-steps/s':>17}")
    for B in (1, 16, 64):
        for hold in (20, 1):
            if hold == 1 and B > 1:
                continue
            for mode, mj, cls in (("core", mj_core, CoreActuation), ("native", mj_native, NativeActuation)):
                act = cls(model, mj, batch=B)
                datas = [mujoco.MjData(mj) for _ in range(B)]
                for d in datas:
                    mujoco.mj_resetDataKeyframe(mj, d, mj.key("default").id)
                u = rng.uniform(0.0, 1.0, (B, n))
                arg = datas if B > 1 else datas[0]

                def run():
                    for _ in range(steps // hold):
                        act.step(arg, u, hold)

                t = best_of(run, args.repeats)
                print(f"  {mode:<7} {B:3d} {hold:5d} {steps / t:11.0f} {B * steps / t:17.0f}")

    # -- activation dynamics: MuJoCo's explicit Euler vs the exact solution
    d = mujoco.MjData(mj_native)
    mujoco.mj_resetDataKeyframe(mj_native, d, mj_native.key("default").id)
    d.act[:] = 0.0
    d.ctrl[:] = 1.0
    a_mj = []
    for _ in range(10):
        mujoco.mj_step(mj_native, d)
        a_mj.append(d.act.copy())
    t_k = mj_native.opt.timestep * np.arange(1, 11)[:, None]
    a_ex = activation_step(p, p.minimum_activation, np.ones(n), t_k)
    print(f"\nactivation after a 0->1 excitation step (muscle 0, tau_act {p.activation_time_constant[0]:g} s, "
          f"dt {mj_native.opt.timestep:g} s):")
    print("  step:   " + " ".join(f"{k:6d}" for k in range(1, 11)))
    print("  native: " + " ".join(f"{x:6.3f}" for x in np.array(a_mj)[:, 0]))
    print("  exact:  " + " ".join(f"{x:6.3f}" for x in a_ex[:, 0]))


if __name__ == "__main__":
    main()
