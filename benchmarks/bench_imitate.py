"""Benchmark of the imitation task and PPO training (flycompile.rl, flycompile.experiments.imitate) on this machine.

Measures, on the bundled foreleg and walking clip (10 kHz physics, 500 Hz control):

* environment throughput, control steps/s, one env, random excitations: ``native`` and ``core``
  actuation, and where a step's time goes (MuJoCo's 20 physics steps, mj_forward, observation + reward);
* with the policy: the paper-size actor ([512, 512, 256] ReLU, SB3 ``predict``, batch 1) per control step;
* SB3 rollout collection of 2048 steps (policy + value forward, buffer) with DummyVecEnv x1, x2 and
  SubprocVecEnv x2;
* one PPO update (10 epochs over 2048 samples, minibatch 64 = 320 Adam steps of actor and critic) with 1
  and 2 torch threads;
* PPO end to end (rollouts + updates) and the extrapolated wall time of the paper's 15 M steps.

Best of ``--repeats`` (the machine is shared with other work; the load average is printed).  Run:
    python benchmarks/bench_imitate.py [--steps 2000] [--repeats 3] [--json results/imitate_study/bench.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from functools import partial
from pathlib import Path

import numpy as np

from _timing import best_of  # noqa: E402 (benchmarks/ is the script's folder)

best = partial(best_of, warmup=False)  # each timed call is a whole rollout or update: no warm-up run

ROOT = Path(__file__).resolve().parent.parent
ARCH = [512, 512, 256]


def env_loop(env, n, policy=None, seed=0):
    rng = np.random.default_rng(seed)
    acts = rng.uniform(0, 1, (n, env.n_muscles))

    def run():
        obs, _ = env.reset(seed=seed)
        for k in range(n):
            a = acts[k] if policy is None else policy(obs)
            obs, r, term, _, _ = env.step(a)
            if term:
                obs, _ = env.reset()

    return run


def make_agent(venv, n_steps_per_env, threads):
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(threads)
    return PPO("MlpPolicy", venv, learning_rate=1e-5, n_steps=n_steps_per_env, batch_size=64, n_epochs=10, gamma=0.99,
               device="cpu", seed=0, verbose=0,
               policy_kwargs={"net_arch": {"pi": ARCH, "vf": ARCH}, "activation_fn": torch.nn.ReLU})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    import mujoco
    import torch
    from stable_baselines3.common.callbacks import BaseCallback  # noqa: F401
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from flycompile.rl.env import ImitationEnv, TaskOptions
    from flycompile.rl.gym import ImitateEnv

    res = {"cpus": os.cpu_count(), "load_avg_start": os.getloadavg(), "torch": torch.__version__,
           "mujoco": mujoco.__version__}
    n, R = args.steps, args.repeats
    print(f"load average {os.getloadavg()}; {os.cpu_count()} CPUs")

    # 1. environment alone, and the split of a step
    envs = {}
    for mode in ("native", "core"):
        e = ImitationEnv(options=TaskOptions(actuation=mode), seed=0)
        envs[mode] = e
        t = best(env_loop(e, n), R)
        res[f"env_{mode}_steps_per_s"] = n / t
        print(f"env {mode:6s}: {n / t:8.0f} control steps/s ({1e6 * t / n:6.1f} us/step)")
    e = envs["native"]
    e.reset(seed=0)
    u = np.full(e.n_muscles, 0.3)
    m, d = e.mjmodel, e.data
    t_phys = best(lambda: [e.actuation.step(d, u, 20) for _ in range(n)], R) / n
    e.reset(seed=0)
    t_fwd = best(lambda: [mujoco.mj_forward(m, d) for _ in range(n)], R) / n
    t_obs = best(lambda: [(e.observation(), e.reward()) for _ in range(n)], R) / n
    res["split_us"] = {"physics_20_steps": 1e6 * t_phys, "mj_forward": 1e6 * t_fwd, "observation_reward": 1e6 * t_obs}
    print(f"  native step split: physics {1e6 * t_phys:.1f} us, mj_forward {1e6 * t_fwd:.1f} us, "
          f"observation+reward {1e6 * t_obs:.1f} us")

    # 2. with the paper-size policy (SB3 predict, batch 1)
    venv1 = DummyVecEnv([lambda: ImitateEnv(mjmodel=e.mjmodel)])
    for threads in (1,):
        agent = make_agent(venv1, 2048, threads)
        pred = lambda o: agent.predict(o, deterministic=True)[0]  # noqa: E731
        t = best(env_loop(e, n // 2, pred), R)
        res["env_native_with_policy_steps_per_s"] = (n // 2) / t
        print(f"env native + policy predict (1 thread): {(n // 2) / t:8.0f} control steps/s")

    # 3. SB3 rollout collection and 4. one PPO update
    from stable_baselines3.common.callbacks import CallbackList

    def collect(agent):
        agent._setup_learn(agent.n_steps * agent.n_envs, CallbackList([]), reset_num_timesteps=True)
        cb = CallbackList([])
        cb.init_callback(agent)
        return lambda: agent.collect_rollouts(agent.env, cb, agent.rollout_buffer, agent.n_steps)

    for name, make, k in (("dummy_x1", lambda: DummyVecEnv([lambda: ImitateEnv()]), 1),
                          ("dummy_x2", lambda: DummyVecEnv([lambda: ImitateEnv(), lambda: ImitateEnv()]), 2),
                          ("subproc_x2", lambda: SubprocVecEnv([lambda: ImitateEnv(), lambda: ImitateEnv()], start_method="fork"), 2)):
        venv = make()
        agent = make_agent(venv, 2048 // k, 1)
        t = best(collect(agent), R)
        res[f"rollout_{name}_steps_per_s"] = 2048 / t
        print(f"SB3 rollout 2048 steps, {name:10s}: {2048 / t:8.0f} steps/s")
        if name == "dummy_x1":
            for threads in (1, 2):
                torch.set_num_threads(threads)
                tu = best(agent.train, max(1, R - 1))
                res[f"ppo_update_s_threads{threads}"] = tu
                print(f"PPO update (10 epochs x 32 minibatches of 64), {threads} torch thread(s): {tu:6.2f} s")
            torch.set_num_threads(1)
        venv.close()

    # 5. end to end
    venv = DummyVecEnv([lambda: ImitateEnv()])
    agent = make_agent(venv, 2048, 1)
    t0 = time.perf_counter()
    agent.learn(3 * 2048)
    tt = time.perf_counter() - t0
    res["ppo_end_to_end_steps_per_s"] = 3 * 2048 / tt
    res["ppo_15M_hours"] = 15e6 / (3 * 2048 / tt) / 3600
    print(f"PPO end to end (DummyVecEnv x1, 1 thread): {3 * 2048 / tt:.0f} steps/s -> 15 M steps in "
          f"{res['ppo_15M_hours']:.1f} h")
    res["load_avg_end"] = os.getloadavg()
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
