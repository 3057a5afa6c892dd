"""Benchmark of the imitation task and PPO training (flycompile.rl, flycompile.experiments.imitate) on this machine.

Measures, on the bundled foreleg and walking clip (10 kHz physics, 500 Hz control), with the paper's PPO
settings throughout (actor and critic MLPs [512, 512, 256] ReLU, minibatch 64, 2048 steps per update,
10 epochs; nothing here changes a hyperparameter, only threads, processes and implementations):

* environment throughput, control steps/s, one env, random excitations: ``native`` and ``core``
  actuation, and where a native step's time goes (MuJoCo's 20 physics steps, mj_forward, observation +
  reward);
* with the policy: the paper-size actor (SB3 ``predict``, batch 1) per control step;
* SB3 rollout collection of 2048 steps (policy + value forward, buffer) with DummyVecEnv x1, x2 and
  SubprocVecEnv x2;
* one PPO update (10 epochs over 2048 samples, minibatch 64 = 320 Adam steps of actor and critic) with
  1 and 2 torch threads, with torch's default (for-loop) Adam and the fused Adam (same update rule);
  and the split of one minibatch step (forward + backward, gradient clipping, optimiser step);
* PPO end to end (rollouts + updates, the `imitate` layout: DummyVecEnv x2, fused Adam) in one
  process with 1 and with 2 torch threads, and two single-thread processes side by side (aggregate
  steps/s: the study's layout), with the extrapolated wall time of the paper's 15 M steps;
* where the time of one 2048-step cycle goes in the chosen layout, including `imitate`'s evaluation at
  its default cadence for a 15 M budget.

Best of ``--repeats`` (the machine is shared with other work; the load average is printed).  Run:
    nice -n 10 python benchmarks/bench_imitate.py [--steps 2000] [--repeats 3] [--json results/imitate_study/bench.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def best(fn, repeats: int) -> tuple[float, float]:
    """(shortest wall-clock s, shortest CPU s of this process) over `repeats` calls of fn().

    On this shared machine the wall time measures the load as much as the code; the CPU time of a
    single-threaded process is what it needs on a core of its own (memory and cache contention from the
    neighbours still count), so both are reported.  Each call is a whole rollout or update: no warm-up.
    """
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)

ROOT = Path(__file__).resolve().parent.parent
ARCH = [512, 512, 256]
N_STEPS = 2048


def env_loop(env, n, policy=None, seed=0):
    rng = np.random.default_rng(seed)
    acts = rng.uniform(0, 1, (n, env.n_muscles))

    def run():
        obs, _ = env.reset(seed=seed)
        for k in range(n):
            a = acts[k] if policy is None else policy(obs)
            obs, _, term, _, _ = env.step(a)
            if term:
                obs, _ = env.reset()

    return run


def make_agent(venv, threads, fused=True):
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(threads)
    return PPO("MlpPolicy", venv, learning_rate=1e-5, n_steps=N_STEPS // venv.num_envs, batch_size=64, n_epochs=10,
               gamma=0.99, device="cpu", seed=0, verbose=0,
               policy_kwargs={"net_arch": {"pi": ARCH, "vf": ARCH}, "activation_fn": torch.nn.ReLU,
                              "optimizer_kwargs": {"fused": True} if fused else {}})


def make_venv(kind: str, k: int, mjmodel=None):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from flycompile.rl.gym import ImitateEnv

    fns = [lambda: Monitor(ImitateEnv(mjmodel=mjmodel))] * k
    return SubprocVecEnv(fns, start_method="fork") if kind == "subproc" else DummyVecEnv(fns)


def end_to_end(threads: int, rollouts: int, fused: bool = True) -> dict:
    """PPO.learn over `rollouts` x 2048 steps (after one warm-up cycle) in this process; steps/s."""
    venv = make_venv("dummy", 2)
    agent = make_agent(venv, threads, fused)
    agent.learn(N_STEPS)  # warm-up: first-touch allocations, lazy initialisation
    t0, c0 = time.perf_counter(), time.process_time()
    agent.learn(rollouts * N_STEPS, reset_num_timesteps=False)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    venv.close()
    k = rollouts * N_STEPS
    return {"threads": threads, "steps": k, "seconds": dt, "cpu_seconds": dc, "steps_per_s": k / dt,
            "steps_per_cpu_s": k / dc}


def side_by_side(n_proc: int, threads: int, rollouts: int) -> dict:
    """`n_proc` processes of end_to_end at once (as the study runs its seeds); per-process and aggregate steps/s."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(threads), str(rollouts)]
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT) for _ in range(n_proc)]
    outs = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    return {"processes": n_proc, "threads_each": threads, "per_process_steps_per_s": [o["steps_per_s"] for o in outs],
            "aggregate_steps_per_s": sum(o["steps_per_s"] for o in outs),
            "per_process_steps_per_cpu_s": [o["steps_per_cpu_s"] for o in outs],
            "aggregate_steps_per_s_on_free_cores": sum(o["steps_per_cpu_s"] for o in outs)}


def update_split(agent, repeats: int) -> dict:
    """ms per minibatch step of the SB3 policy: evaluate_actions + loss backward, grad clipping, optimiser step."""
    import torch

    p = agent.policy
    data = next(agent.rollout_buffer.get(64))
    params = list(p.parameters())

    def fb():
        p.optimizer.zero_grad()
        v, lp, ent = p.evaluate_actions(data.observations, data.actions)
        (v.sum() + lp.sum() + ent.sum()).backward()

    def timed(fn, n=60):
        fn()
        t = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            t.append((time.perf_counter() - t0) / n)
        return 1e3 * min(t)

    fb()
    return {"forward_backward_ms": timed(fb), "clip_grad_norm_ms": timed(lambda: torch.nn.utils.clip_grad_norm_(params, 0.5)),
            "optimizer_step_ms": timed(p.optimizer.step)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rollouts", type=int, default=4, help="2048-step cycles per end-to-end measurement")
    ap.add_argument("--json")
    ap.add_argument("--worker", nargs=2, type=int, metavar=("THREADS", "ROLLOUTS"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:  # a child of side_by_side
        print(json.dumps(end_to_end(args.worker[0], args.worker[1])))
        return 0
    import mujoco
    import torch
    from stable_baselines3.common.callbacks import CallbackList

    from flycompile.experiments.imitate import ImitateConfig, eval_interval, eval_start_frames
    from flycompile.rl.env import ImitationEnv, TaskOptions

    res = {"cpus": os.cpu_count(), "nice": os.nice(0), "load_avg_start": os.getloadavg(), "torch": torch.__version__,
           "mujoco": mujoco.__version__,
           "note": "*_per_s: wall clock at the load of the moment; *_per_cpu_s / *_cpu_s: CPU time of this "
                   "(single-threaded) process, i.e. the rate on a core of its own"}
    n, R = args.steps, args.repeats
    print(f"load average {os.getloadavg()}; {os.cpu_count()} CPUs; nice {os.nice(0)}")
    print("rates: wall clock / per CPU second (= on a free core)")

    def rate(key, label, count, wc):
        res[f"{key}_per_s"], res[f"{key}_per_cpu_s"] = count / wc[0], count / wc[1]
        print(f"{label}: {count / wc[0]:8.0f} / {count / wc[1]:8.0f} steps/s")

    # 1. environment alone, and the split of a step (CPU time)
    envs = {}
    for mode in ("native", "core"):
        e = ImitationEnv(options=TaskOptions(actuation=mode), seed=0)
        envs[mode] = e
        rate(f"env_{mode}_steps", f"env {mode:6s} (random excitations)", n, best(env_loop(e, n), R))
    e = envs["native"]
    e.reset(seed=0)
    u = np.full(e.n_muscles, 0.3)
    m, d = e.mjmodel, e.data
    t_phys = best(lambda: [e.actuation.step(d, u, 20) for _ in range(n)], R)[1] / n
    e.reset(seed=0)
    t_fwd = best(lambda: [mujoco.mj_forward(m, d) for _ in range(n)], R)[1] / n
    t_obs = best(lambda: [(e.observation(), e.reward()) for _ in range(n)], R)[1] / n
    res["split_cpu_us"] = {"physics_20_steps": 1e6 * t_phys, "mj_forward": 1e6 * t_fwd, "observation_reward": 1e6 * t_obs}
    print(f"  native step split (CPU): physics {1e6 * t_phys:.1f} us, mj_forward {1e6 * t_fwd:.1f} us, "
          f"observation+reward {1e6 * t_obs:.1f} us")

    # 2. with the paper-size policy (SB3 predict, batch 1)
    agent = make_agent(make_venv("dummy", 1, e.mjmodel), 1)
    pred = lambda o: agent.predict(o, deterministic=True)[0]
    rate("env_native_with_policy_steps", "env native + policy predict (1 thread)", n // 2, best(env_loop(e, n // 2, pred), R))

    # 3. SB3 rollout collection and 4. one PPO update
    def collect(agent):
        agent._setup_learn(N_STEPS, CallbackList([]), reset_num_timesteps=True)
        cb = CallbackList([])
        cb.init_callback(agent)
        return lambda: agent.collect_rollouts(agent.env, cb, agent.rollout_buffer, agent.n_steps)

    for kind, k in (("dummy", 1), ("dummy", 2), ("subproc", 2)):
        name = f"{kind}_x{k}"
        venv = make_venv(kind, k)
        agent = make_agent(venv, 1)
        wc = best(collect(agent), R)
        if kind == "subproc":  # the envs' CPU time is in the children: wall clock only
            res[f"rollout_{name}_steps_per_s"] = N_STEPS / wc[0]
            print(f"SB3 rollout 2048 steps, {name:10s}: {N_STEPS / wc[0]:8.0f} steps/s (wall)")
        else:
            rate(f"rollout_{name}_steps", f"SB3 rollout 2048 steps, {name:10s}", N_STEPS, wc)
        if name == "dummy_x2":
            for fused in (False, True):
                agent = make_agent(venv, 1, fused)
                collect(agent)()
                tag = "fused" if fused else "default"
                for threads in (1, 2):
                    torch.set_num_threads(threads)
                    tw, tc = best(agent.train, max(2, R - 1))
                    res[f"ppo_update_s_{tag}_adam_threads{threads}"] = tw
                    res[f"ppo_update_cpu_s_{tag}_adam_threads{threads}"] = tc
                    print(f"PPO update (320 minibatches of 64), {tag:7s} Adam, {threads} torch thread(s): "
                          f"{tw:6.2f} s wall, {tc:6.2f} s CPU")
                torch.set_num_threads(1)
                res[f"minibatch_split_ms_{tag}_adam"] = sp = update_split(agent, R)
                print(f"  one minibatch step, {tag} Adam (wall): " + ", ".join(f"{k2} {v:.2f}" for k2, v in sp.items()))
        venv.close()

    # 5. end to end in one process (1 vs 2 threads), 6. two single-thread processes side by side
    for threads in (1, 2):
        # 2 threads: fewer cycles (an update can take 10x longer when the other core is busy: OpenMP spin-waits)
        r = end_to_end(threads, args.rollouts if threads == 1 else max(1, args.rollouts // 2))
        res[f"ppo_end_to_end_threads{threads}"] = r
        print(f"PPO end to end, DummyVecEnv x2, fused Adam, {threads} thread(s): {r['steps_per_s']:.0f} steps/s wall"
              + (f", {r['steps_per_cpu_s']:.0f} per CPU s" if threads == 1 else f" (CPU {r['cpu_seconds']:.0f} s for "
                 f"{r['seconds']:.0f} s wall)"))
    torch.set_num_threads(1)
    sbs = side_by_side(2, 1, args.rollouts)
    res["ppo_two_processes_1_thread"] = sbs
    print(f"2 processes x 1 thread side by side: {sbs['per_process_steps_per_s'][0]:.0f} + "
          f"{sbs['per_process_steps_per_s'][1]:.0f} = {sbs['aggregate_steps_per_s']:.0f} steps/s wall; on free cores "
          f"{sbs['aggregate_steps_per_s_on_free_cores']:.0f} steps/s aggregate")
    one = res["ppo_end_to_end_threads1"]["steps_per_cpu_s"]
    res["ppo_15M_hours_one_run_free_core"] = 15e6 / one / 3600
    res["ppo_15M_hours_one_run_wall_now"] = 15e6 / res["ppo_end_to_end_threads1"]["steps_per_s"] / 3600
    res["ppo_15M_hours_per_run_two_side_by_side_free_cores"] = 15e6 / (sbs["aggregate_steps_per_s_on_free_cores"] / 2) / 3600
    res["study_20_runs_x_15M_days_two_side_by_side_free_cores"] = 20 * 15e6 / sbs["aggregate_steps_per_s_on_free_cores"] / 86400

    # 7. where one 2048-step cycle's CPU time goes (single thread, DummyVecEnv x2, fused Adam), with imitate's
    #    evaluation at its default cadence for 15 M steps (eval episodes: the clip from 4 start frames)
    cfg = ImitateConfig()
    frames = eval_start_frames(e.n_frames, cfg.eval_episodes)
    eval_steps = int(sum(e.n_frames - 1 - f for f in frames))
    t_roll = N_STEPS / res["rollout_dummy_x2_steps_per_cpu_s"]
    t_upd = res["ppo_update_cpu_s_fused_adam_threads1"]
    t_env = N_STEPS / res["env_native_steps_per_cpu_s"]
    t_eval = eval_steps / res["env_native_with_policy_steps_per_cpu_s"] * N_STEPS / eval_interval(cfg)
    t_eval_every_rollout = eval_steps / res["env_native_with_policy_steps_per_cpu_s"]
    total = t_roll + t_upd + t_eval
    res["cycle_split_cpu_s"] = {"env_physics_obs_reward": t_env, "policy_value_forward_and_sb3": t_roll - t_env,
                                "ppo_update": t_upd, "evaluation_amortised": t_eval, "total": total,
                                "eval_every_15M": eval_interval(cfg), "eval_control_steps": eval_steps,
                                "evaluation_if_every_rollout": t_eval_every_rollout}
    res["cycle_model_steps_per_cpu_s"] = N_STEPS / total
    print(f"one 2048-step cycle (CPU): env {t_env:.2f} s + policy/SB3 {t_roll - t_env:.2f} s + update {t_upd:.2f} s + "
          f"evaluation {t_eval:.2f} s = {total:.2f} s ({100 * t_upd / total:.0f} % update) -> "
          f"{N_STEPS / total:.0f} steps/s on a free core")
    print(f"15 M steps: one run {res['ppo_15M_hours_one_run_free_core']:.1f} h on a free core "
          f"({res['ppo_15M_hours_one_run_wall_now']:.1f} h at this load); two side by side "
          f"{res['ppo_15M_hours_per_run_two_side_by_side_free_cores']:.1f} h each on free cores")
    res["load_avg_end"] = os.getloadavg()
    if args.json:
        from flycompile.io import atomic_write_text

        atomic_write_text(args.json, json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
