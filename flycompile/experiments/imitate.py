"""The `imitate` experiment: muscle-driven imitation of a reference motion with PPO (Özdil, Ning et al. 2025, Fig. 5).

Owns training (stable-baselines3 PPO on vectorised :class:`flycompile.rl.gym.ImitateEnv`), its periodic
evaluation, checkpoints and resume, and the evaluation roll-out of a saved policy
(``--set evaluate=CHECKPOINT``: trajectories, activations, plots, and with ``video`` ``rollout.mp4``).
The task is :mod:`flycompile.rl.env`; the passive-property study over many runs is :mod:`flycompile.rl.study`.

Defaults are the paper's: separate actor and critic MLPs [512, 512, 256] with ReLU, Adam, learning rate
1e-5, minibatch 64, a rollout of 2048 steps per update, 10 epochs, gamma 0.99 (GAE lambda 0.95, clip 0.2:
SB3's defaults; Adam in torch's fused implementation, the same update rule).  ``n_steps`` is the rollout
length *in total*: with ``n_envs`` environments each collects
``n_steps / n_envs`` steps, so the update schedule does not depend on how many cores collect.

Outputs (``outdir``): ``eval.csv`` (step, mean per-step reward of deterministic evaluation episodes, the
three distances, mean per-step reward of the training episodes finished since the last evaluation),
``checkpoints/ppo_<steps>.zip`` (and ``latest.zip``), ``tb/`` (TensorBoard), ``summary.json``.  Evaluation
episodes start at ``eval_episodes`` fixed frames spread over the first half of the clip with the task's
start noise drawn from a fixed seed, so successive evaluations differ only through the policy.

Checkpoints are written atomically (a run killed while saving keeps the previous ``latest.zip``);
``keep_checkpoints: N`` keeps only the newest N numbered ones.  Evaluations run every ``eval_every``
steps (default: 1/300 of the budget, at least every rollout).

``resume: true`` continues from ``checkpoints/latest.zip`` (``num_timesteps`` from the checkpoint; the
remaining budget is ``total_steps - num_timesteps``; eval rows past the checkpoint are dropped).
"""

from __future__ import annotations

import io
import math
import os
import time
from pathlib import Path
from typing import Literal, Optional

import numpy as np
from pydantic import Field

from flycompile.errors import FlycompileError
from flycompile.experiments.base import Experiment, ExperimentConfig
from flycompile.rl.files import read_csv, write_csv  # noqa: F401 - moved below the study; public here too
from flycompile.rl.rollout import plot_rollout, rollout_policy, task_kwargs, write_rollout  # noqa: F401 - idem
from flycompile.rl.study.conditions import condition_model
from flycompile.viz.video import VIDEO_DESCRIPTION, VideoSetting

EVAL_COLUMNS = ("step", "eval_reward", "eval_d_xpos", "eval_d_qpos", "eval_d_qvel", "train_reward", "train_episodes",
                "wall_s")


class ImitateConfig(ExperimentConfig):
    # task
    motion: Optional[str] = Field(default=None, description="reference motion file (default: data/motions/walking.npz)")
    actuation: Literal["native", "core"] = "native"
    condition: Optional[str] = Field(default=None, description="passive condition (flycompile.rl.study.CONDITIONS) "
                                     "applied as a Model transform; None = the spec as given")
    noise_variance: float = 0.02
    early_termination: Optional[float] = Field(default=None, description="end an episode when a step's reward is "
                                               "below this (None = off)")
    # PPO (the paper's defaults)
    total_steps: int = Field(default=15_000_000, ge=1)
    learning_rate: float = 1e-5
    batch_size: int = 64
    n_steps: int = Field(default=2048, description="rollout length per update, summed over the n_envs")
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    net_arch: tuple[int, ...] = (512, 512, 256)
    # machinery
    n_envs: int = Field(default=2, ge=1)
    vec_env: Literal["dummy", "subproc"] = "dummy"
    # 1 thread: with 2 threads on this shared 2-core machine one PPO update took 47 s instead of 4.7 s at
    # load ~6 (OpenMP threads spin while the other core is busy) and was no faster (3.7 s vs 3.6 s) with the
    # machine nearly idle; the minibatch matrices (64 x 512) are too small to split (benchmarks/bench_imitate.py)
    torch_threads: int = Field(default=1, ge=0, description="torch.set_num_threads (0 = torch's default)")
    # fused Adam: the same update rule in one kernel per step instead of a loop over the 17 parameter
    # tensors; the optimiser step 3.45 -> 0.98 ms, a 320-minibatch update 3.14 -> 2.40 CPU s (bench_imitate.py)
    fused_adam: bool = Field(default=True, description="torch.optim.Adam(fused=True): same algorithm, faster on CPU")
    eval_every: int = Field(default=0, ge=0, description="steps between evaluations (rounded up to rollouts); "
                            "0 = auto: total_steps / 300, at least one rollout")
    eval_episodes: int = Field(default=4, ge=1)
    checkpoint_every: int = Field(default=100_000, ge=1)
    keep_checkpoints: Optional[int] = Field(default=None, ge=0, description="keep only the newest N "
                                            "checkpoints/ppo_<steps>.zip (None = all); latest.zip is always written")
    progress: bool = True
    tensorboard: bool = True
    resume: bool = False
    evaluate: Optional[str] = Field(default=None, description="roll out this checkpoint instead of training")
    rollout_noise: bool = Field(default=False, description="evaluate: perturb the start pose as in training")
    video: VideoSetting = Field(default=False, description="evaluate: " + VIDEO_DESCRIPTION)


# ----------------------------------------------------------------------------- helpers


def _make_env_fn(model, motion, kwargs: dict, seed: int, monitor: bool, mjmodel=None):
    def make():
        from flycompile.rl.gym import ImitateEnv

        env = ImitateEnv(model, motion, mjmodel=mjmodel, **kwargs)
        if monitor:
            from stable_baselines3.common.monitor import Monitor

            env = Monitor(env)
        env.reset(seed=seed)
        return env

    return make


def make_vec_env(model, motion, kwargs: dict, *, n_envs: int, vec_env: str, seed: int, mjmodel=None):
    """n_envs monitored ImitateEnv in a DummyVecEnv (one process) or SubprocVecEnv (one process each).

    ``mjmodel``: a compiled model the in-process envs share (read-only in simulation; each env has its own
    MjData), saving a compile (~0.4 s) per env; subprocess envs compile their own.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if vec_env == "subproc" and n_envs > 1:
        fns = [_make_env_fn(model, motion, kwargs, seed + i, True) for i in range(n_envs)]
        return SubprocVecEnv(fns, start_method="fork" if os.name == "posix" else "spawn")
    return DummyVecEnv([_make_env_fn(model, motion, kwargs, seed + i, True, mjmodel) for i in range(n_envs)])


def resolve_model(model, cfg: ImitateConfig, outdir: Path | None = None):
    """The Model of the run: the given one, or with the passive properties of ``cfg.condition`` set (in memory;
    the values from the species data beside the model's spec, :mod:`flycompile.rl.study.conditions`)."""
    return condition_model(model, cfg.condition)


def evaluate_policy(policy_predict, env, start_frames, seed: int, noise: bool = True) -> dict:
    """Deterministic episodes from the given start frames; mean per-step reward and distances over all steps."""
    rs, dx, dq, dv = [], [], [], []
    for i, k in enumerate(start_frames):
        env.rng = np.random.default_rng([seed, i])
        obs, _ = env.reset(start_frame=int(k), noise=noise)
        done = False
        while not done:
            a = policy_predict(obs)
            obs, r, done, _, info = env.step(a)
            rs.append(r)
            dx.append(info["d_xpos"]), dq.append(info["d_qpos"]), dv.append(info["d_qvel"])
    return {"eval_reward": float(np.mean(rs)), "eval_d_xpos": float(np.mean(dx)), "eval_d_qpos": float(np.mean(dq)),
            "eval_d_qvel": float(np.mean(dv))}


def eval_interval(cfg: ImitateConfig) -> int:
    """Steps between evaluations: ``eval_every``, or (0 = auto) total_steps / 300 rounded up to whole rollouts.

    Auto keeps ~10 evaluations in each of the study's windows (1/30 of the budget wide) while an
    evaluation (4 episodes, ~670 control steps) costs < 1 % of a 15 M run instead of ~12 % every rollout.
    """
    if cfg.eval_every:
        return int(cfg.eval_every)
    return int(max(1, math.ceil(cfg.total_steps / 300 / cfg.n_steps)) * cfg.n_steps)


def eval_start_frames(n_frames: int, n: int) -> np.ndarray:
    return np.unique(np.linspace(0, max((n_frames - 2) // 2, 0), n).round().astype(int))


# ----------------------------------------------------------------------------- callbacks


def _callback(cfg: ImitateConfig, outdir: Path, eval_env, eval_seed: int, rows: list, t_start: float, budget: int):
    from stable_baselines3.common.callbacks import BaseCallback

    frames = eval_start_frames(eval_env.n_frames, cfg.eval_episodes)
    ckdir = outdir / "checkpoints"
    every = eval_interval(cfg)

    class Cb(BaseCallback):
        def _on_training_start(self):
            self._last_eval = rows[-1][0] if rows else -math.inf
            self._last_ck = self.model.num_timesteps
            self._ep_r, self._ep_n = [], 0
            self._t = t_start  # wall_s column: cumulative over resumes
            self.bar = None
            if cfg.progress:
                from tqdm import tqdm

                self.bar = tqdm(total=budget, initial=self.model.num_timesteps, unit="step", desc="imitate", dynamic_ncols=True,
                                mininterval=2.0)
            if not rows:
                self._evaluate()

        def _on_step(self):
            for info in self.locals.get("infos", []):
                ep = info.get("episode")
                if ep:
                    self._ep_r.append(ep["r"] / max(ep["l"], 1))
            if self.bar is not None:
                self.bar.update(self.training_env.num_envs)
            return True

        def _on_rollout_end(self):
            # the policy changes only at updates, so evaluate/checkpoint on rollout boundaries
            pass

        def _on_rollout_start(self):
            n = self.model.num_timesteps
            if n - self._last_eval >= every:
                self._evaluate()
            if n - self._last_ck >= cfg.checkpoint_every:
                self.save()

        def _evaluate(self):
            n = self.model.num_timesteps
            pred = lambda o: self.model.predict(o, deterministic=True)[0]  # noqa: E731
            res = evaluate_policy(pred, eval_env, frames, eval_seed)
            tr = float(np.mean(self._ep_r)) if self._ep_r else float("nan")
            wall0 = rows[-1][-1] if rows else 0.0
            rows.append((n, res["eval_reward"], res["eval_d_xpos"], res["eval_d_qpos"], res["eval_d_qvel"], tr,
                         len(self._ep_r), round(wall0 + time.perf_counter() - self._t, 3)))
            self._t = time.perf_counter()
            self._ep_r = []
            self._last_eval = n
            self.logger.record("eval/reward_per_step", res["eval_reward"])
            self.logger.record("eval/d_xpos_mm", res["eval_d_xpos"])
            write_csv(outdir / "eval.csv", EVAL_COLUMNS, rows)
            if self.bar is not None:
                self.bar.set_postfix(eval=f"{res['eval_reward']:.3f}")

        def save(self):
            # serialise once, write atomically: a run killed mid-save keeps its previous latest.zip
            from flycompile.io import atomic_write_bytes

            buf = io.BytesIO()
            self.model.save(buf)
            data = buf.getvalue()
            if cfg.keep_checkpoints != 0:
                atomic_write_bytes(ckdir / f"ppo_{self.model.num_timesteps:09d}.zip", data)
            atomic_write_bytes(ckdir / "latest.zip", data)
            if cfg.keep_checkpoints is not None:
                numbered = sorted(ckdir.glob("ppo_*.zip"))  # zero-padded step counts: sorted = chronological
                for old in numbered[:max(0, len(numbered) - cfg.keep_checkpoints)]:
                    old.unlink()
            self._last_ck = self.model.num_timesteps

        def _on_training_end(self):
            if not rows or rows[-1][0] != self.model.num_timesteps:
                self._evaluate()
            self.save()
            if self.bar is not None:
                self.bar.close()

    return Cb()


# ----------------------------------------------------------------------------- the experiment


class Imitate(Experiment):
    """Train (or, with ``evaluate``, roll out) a PPO policy that imitates the reference motion with the muscles."""

    name = "imitate"
    Config = ImitateConfig

    def _run(self, model, config: ImitateConfig, rng, outdir: Path) -> dict:
        try:
            import stable_baselines3  # noqa: F401
            import torch
        except ImportError as e:  # pragma: no cover
            raise FlycompileError(f"imitate needs the 'imitate' extra (torch, stable-baselines3, gymnasium): {e}") from None
        if config.torch_threads:
            torch.set_num_threads(config.torch_threads)
        model = resolve_model(model, config, outdir)
        if config.evaluate is not None:
            return rollout(model, config, outdir, Path(config.evaluate))
        return self._train(model, config, rng, outdir)

    def _train(self, model, cfg: ImitateConfig, rng, outdir: Path) -> dict:
        import torch
        from stable_baselines3 import PPO

        from flycompile.rl.env import ImitationEnv, TaskOptions

        seed = int(rng.integers(2**31 - 1))
        kwargs = task_kwargs(cfg)
        per_env = max(1, cfg.n_steps // cfg.n_envs)
        if per_env * cfg.n_envs != cfg.n_steps:
            raise FlycompileError(f"n_steps {cfg.n_steps} is not a multiple of n_envs {cfg.n_envs}")
        if cfg.n_steps % cfg.batch_size:
            raise FlycompileError(f"n_steps {cfg.n_steps} is not a multiple of batch_size {cfg.batch_size}")
        motion = cfg.motion
        eval_env = ImitationEnv(model, motion, TaskOptions(**kwargs))
        venv = make_vec_env(model, motion, kwargs, n_envs=cfg.n_envs, vec_env=cfg.vec_env, seed=seed,
                            mjmodel=eval_env.mjmodel)
        ck = outdir / "checkpoints" / "latest.zip"
        rows: list = []
        tb = str(outdir / "tb") if cfg.tensorboard else None
        try:
            if cfg.resume and ck.is_file():
                agent = PPO.load(ck, env=venv, device="cpu", tensorboard_log=tb)
                done = int(agent.num_timesteps)
                if (outdir / "eval.csv").is_file():
                    rows = [tuple(int(r[c]) if c in ("step", "train_episodes") else r[c] for c in EVAL_COLUMNS)
                            for r in read_csv(outdir / "eval.csv") if r["step"] <= done]
                resumed_from = done
            else:
                if cfg.resume:
                    raise FlycompileError(f"resume: no checkpoint at {ck}")
                arch = list(cfg.net_arch)
                agent = PPO("MlpPolicy", venv, learning_rate=cfg.learning_rate, n_steps=per_env,
                            batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma,
                            gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, seed=seed, device="cpu",
                            tensorboard_log=tb, verbose=0,
                            policy_kwargs={"net_arch": {"pi": arch, "vf": arch}, "activation_fn": torch.nn.ReLU,
                                           "optimizer_kwargs": {"fused": True} if cfg.fused_adam else {}})
                done = 0
                resumed_from = None
            remaining = cfg.total_steps - done
            t0 = time.perf_counter()
            if remaining > 0:
                cb = _callback(cfg, outdir, eval_env, seed + 7919, rows, t0, cfg.total_steps)
                agent.learn(remaining, callback=cb, reset_num_timesteps=resumed_from is None,
                            tb_log_name="ppo", progress_bar=False)
            wall = time.perf_counter() - t0
        finally:
            venv.close()
        steps = int(agent.num_timesteps) - done
        final = rows[-1] if rows else None
        return {"steps": int(agent.num_timesteps), "resumed_from": resumed_from, "seed_sb3": seed,
                "wall_s": round(wall, 3), "steps_per_s": round(steps / wall, 2) if wall > 0 else None,
                "final_eval_reward": final[1] if final else None, "evaluations": len(rows),
                "checkpoint": str(outdir / "checkpoints" / "latest.zip"), "actuation": cfg.actuation,
                "condition": cfg.condition, "n_envs": cfg.n_envs, "vec_env": cfg.vec_env}


# ----------------------------------------------------------------------------- evaluation roll-out


def rollout(model, cfg: ImitateConfig, outdir: Path, checkpoint: Path) -> dict:
    if cfg.video:
        from flycompile.viz.video import require_video_support

        require_video_support()  # before the roll-out, not after it
    tr = rollout_policy(model, cfg, checkpoint)
    files = write_rollout(tr, outdir)
    video = None
    if cfg.video:  # the policy's leg, muscles by activation, the reference motion as a ghost
        from flycompile.viz.video import video_settings, write_video

        video = write_video(outdir / "rollout.mp4", model, tr["t"], tr["q"], activation=tr["activation"],
                            reference_q=tr["q_ref"], settings=video_settings(cfg.video, reference="ghost"),
                            title=f"{model.name}: policy {Path(checkpoint).name}")
        files.append(outdir / "rollout.mp4")
    r = tr["reward"][1:]
    dq = np.abs(tr["q"] - tr["q_ref"])[1:]
    return {"checkpoint": str(checkpoint), "steps": int(len(r)), "mean_reward": float(np.mean(r)),
            "rmse_deg": {d: float(np.degrees(np.sqrt(np.mean(dq[:, j] ** 2)))) for j, d in enumerate(tr["dof_names"])},
            "mean_activation": {m: float(np.mean(tr["activation"][1:, i])) for i, m in enumerate(tr["muscle_names"])},
            "files": [p.name for p in files], **({"video": video} if video else {})}
