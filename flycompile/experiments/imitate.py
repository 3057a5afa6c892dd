"""The `imitate` experiment: muscle-driven imitation of a reference motion with PPO (Özdil, Ning et al. 2025, Fig. 5).

Owns the experiment's settings (the task, PPO's hyper-parameters, the machinery), the Model of the run
(the passive ``condition`` applied) and the evaluation roll-out of a saved policy (``--set
evaluate=CHECKPOINT``: trajectories, activations, plots, and with ``video`` ``rollout.mp4``).  Training
(stable-baselines3 PPO on vectorised :class:`flycompile.rl.gym.ImitateEnv`, its periodic evaluation,
checkpoints and resume) is :mod:`flycompile.rl.training`; the task is :mod:`flycompile.rl.env`; the
passive-property study over many runs is :mod:`flycompile.rl.study`.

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
remaining budget is ``total_steps - num_timesteps``; eval rows past the checkpoint are dropped) and is
exact: a checkpoint holds, in one atomically written zip, the policy and Adam's state, SB3's counters and
last observations, every random generator (torch, numpy, python, each env's and its spaces') and each
training env's state (MuJoCo's integration state, the episode's frames, the Monitor's counters), so a
resumed run ends with the same weights and eval.csv (but ``wall_s``) as one never interrupted, with
``vec_env`` dummy or subproc, wherever the checkpoint fell (:mod:`flycompile.rl.checkpoint`).  A resume is
refused, naming each setting and both values, when a setting that could change the result differs from
the checkpointed run's, or the Model (with its ``condition``) or the motion has other content, or the
seed differs; it may change ``total_steps`` (a larger budget extends the run), ``eval_every`` and
``eval_episodes`` (evaluation has its own env and generator and cannot change the policy; the eval.csv
rows after the resume then differ from an uninterrupted run's), ``checkpoint_every``,
``keep_checkpoints``, ``progress``, ``tensorboard``, ``report``
(:data:`flycompile.rl.runsettings.MAY_CHANGE`).  An empty, truncated or damaged checkpoint, a zip that is
not a PPO save, or one without flycompile's settings is exit 1 naming the file.
The run writes into a staging folder beside ``outdir`` swapped in when it has finished
(:mod:`flycompile.results.folder`): a killed run's checkpoints are there, and the resume continues there;
a resume of a finished run (a larger ``total_steps``) starts from hard links to its ``resume_files``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal, Optional

import numpy as np
from pydantic import Field

from flycompile.experiments.base import Check, Experiment, ExperimentConfig, Headline
from flycompile.rl.files import read_csv, write_csv  # noqa: F401 - moved below the study; public here too
from flycompile.rl.rollout import plot_rollout, rollout_policy, task_kwargs, write_rollout  # noqa: F401 - idem
from flycompile.rl.study.conditions import condition_model
from flycompile.rl.training import (  # noqa: F401 - the training machinery's names, public here too
    EVAL_COLUMNS,
    eval_interval,
    eval_start_frames,
    evaluate_policy,
    make_vec_env,
    train,
)
from flycompile.viz.video import VIDEO_DESCRIPTION, VideoSetting


class ImitateConfig(ExperimentConfig):
    """The task, PPO's hyper-parameters (the paper's defaults) and the training machinery."""

    # task
    motion: Optional[str] = Field(default=None, description="reference motion file (default: data/motions/walking.npz)")
    actuation: Literal["native", "core"] = Field(
        default="native", description="muscle actuation: 'native' = MuJoCo's muscles fitted to the Millard core (~6x "
        "faster); 'core' = the reference Millard core at every physics step (flycompile.sim.actuation)")
    condition: Optional[str] = Field(default=None, description="passive condition (flycompile.rl.study.CONDITIONS) "
                                     "applied as a Model transform; None = the spec as given")
    noise_variance: float = Field(default=0.02, ge=0, description="variance (rad²) of the Gaussian noise added to "
                                  "the reference joint angles at an episode's start (the paper's 0.02)")
    early_termination: Optional[float] = Field(default=None, description="end an episode when a step's reward is "
                                               "below this (None = off)")
    # PPO (the paper's defaults)
    total_steps: int = Field(default=15_000_000, ge=1, description="training budget in control steps (500 Hz, one "
                             "frame each) over all environments; the paper's 15 M take about 7-11 h on one core "
                             "(the run prints its estimate before it starts)")
    learning_rate: float = Field(default=1e-5, gt=0, description="Adam learning rate of actor and critic")
    batch_size: int = Field(default=64, ge=1, description="PPO minibatch size, samples")
    n_steps: int = Field(default=2048, description="rollout length per update, summed over the n_envs")
    n_epochs: int = Field(default=10, ge=1, description="passes over each rollout per PPO update")
    gamma: float = Field(default=0.99, gt=0, le=1, description="discount factor per control step")
    gae_lambda: float = Field(default=0.95, ge=0, le=1, description="GAE lambda (bias-variance trade-off of the "
                              "advantage estimate)")
    clip_range: float = Field(default=0.2, gt=0, description="PPO clipping of the probability ratio")
    net_arch: tuple[int, ...] = Field(default=(512, 512, 256), description="hidden layer widths of the actor and of "
                                      "the (separate) critic MLPs, ReLU")
    # machinery
    n_envs: int = Field(default=2, ge=1, description="environments collecting each rollout (n_steps must be a "
                        "multiple of it)")
    vec_env: Literal["dummy", "subproc"] = Field(
        default="dummy", description="'dummy': the environments step in this process; 'subproc': one process each "
        "(stable-baselines3 DummyVecEnv / SubprocVecEnv)")
    # 1 thread: with 2 threads on this shared 2-core machine one PPO update took 47 s instead of 4.7 s at
    # load ~6 (OpenMP threads spin while the other core is busy) and was no faster (3.7 s vs 3.6 s) with the
    # machine nearly idle; the minibatch matrices (64 x 512) are too small to split (benchmarks/bench_imitate.py)
    torch_threads: int = Field(default=1, ge=0, description="torch.set_num_threads (0 = torch's default)")
    # fused Adam: the same update rule in one kernel per step instead of a loop over the 17 parameter
    # tensors; the optimiser step 3.45 -> 0.98 ms, a 320-minibatch update 3.14 -> 2.40 CPU s (bench_imitate.py)
    fused_adam: bool = Field(default=True, description="torch.optim.Adam(fused=True): same algorithm, faster on CPU")
    eval_every: int = Field(default=0, ge=0, description="steps between evaluations (rounded up to rollouts); "
                            "0 = auto: total_steps / 300, at least one rollout")
    eval_episodes: int = Field(default=4, ge=1, description="deterministic episodes per evaluation, starting at fixed "
                               "frames spread over the first half of the clip")
    checkpoint_every: int = Field(default=100_000, ge=1, description="steps between checkpoints "
                                  "(checkpoints/ppo_<steps>.zip and latest.zip)")
    keep_checkpoints: Optional[int] = Field(default=None, ge=0, description="keep only the newest N "
                                            "checkpoints/ppo_<steps>.zip (None = all); latest.zip is always written")
    progress: bool = Field(default=True, description="show a progress bar over the training steps (stderr)")
    tensorboard: bool = Field(default=True, description="write TensorBoard logs to tb/")
    resume: bool = Field(default=False, description="continue from checkpoints/latest.zip in the output folder "
                         "(the remaining budget is total_steps minus the checkpoint's steps)")
    evaluate: Optional[str] = Field(default=None, description="roll out this checkpoint instead of training")
    rollout_noise: bool = Field(default=False, description="evaluate: perturb the start pose as in training")
    video: VideoSetting = Field(default=False, description="evaluate: " + VIDEO_DESCRIPTION)


#: PPO training throughput in `imitate`'s default layout (DummyVecEnv x 2, 1 torch thread, fused Adam, native
#: actuation, evaluation at the default cadence), control steps per CPU second of one core: the cycle model of
#: ``benchmarks/bench_imitate.py`` (one 2048-step cycle: env physics 0.44 s + policy/SB3 0.74 s + PPO update 2.40 s +
#: evaluation 0.02 s = 3.6 CPU s), measured on the project's 2-core machine (results/imitate_study/bench.json:
#: cycle_model_steps_per_cpu_s 569, end to end 584 steps per CPU s); at that machine's load of ~6 the same run
#: managed 381 steps/s of wall time.  'core' actuation changes it by < 3 % (the env is 12 % of a cycle).
TRAIN_STEPS_PER_S = 570.0


# ----------------------------------------------------------------------------- the Model


def resolve_model(model, cfg: ImitateConfig, outdir: Path | None = None):
    """The Model of the run: the given one, or with the passive properties of ``cfg.condition`` set (in memory;
    the values from the species data beside the model's spec, :mod:`flycompile.rl.study.conditions`)."""
    return condition_model(model, cfg.condition)


# ----------------------------------------------------------------------------- the experiment


class Imitate(Experiment):
    """Train (or, with ``evaluate``, roll out) a PPO policy that imitates the reference motion with the muscles."""

    name = "imitate"
    Config = ImitateConfig
    # what `resume: true` continues from; tb/ too, so the TensorBoard curves of the first part stay (SB3 adds
    # a new event file on resume, it does not append to the old ones)
    resume_files = ("checkpoints", "eval.csv", "tb")
    extras = ("torch", "stable_baselines3", "gymnasium")

    def expected_seconds(self, config: ImitateConfig):
        """(seconds, how estimated) of a training run, from the measured :data:`TRAIN_STEPS_PER_S`; None to
        evaluate a checkpoint (a single roll-out: seconds)."""
        if config.evaluate is not None:
            return None
        upto = "up to " if config.resume else ""  # a resumed run trains only what its checkpoint has left
        how = (f"{upto}{config.total_steps:,} steps (total_steps) at ~{TRAIN_STEPS_PER_S:.0f} steps/s, the rate "
               "measured on one free core by benchmarks/bench_imitate.py; a loaded machine is slower. "
               "--set total_steps=N for a shorter run")
        return config.total_steps / TRAIN_STEPS_PER_S, how

    def _run(self, model, config: ImitateConfig, rng, outdir: Path) -> dict:
        import torch  # the 'imitate' extra: Experiment.check_needs has found it (and the others of `extras`)

        from flycompile.extras import MissingExtraError, missing, missing_message

        if config.tensorboard and config.evaluate is None and missing(["tensorboard"]):  # else an assert deep in SB3
            raise MissingExtraError(missing_message("tensorboard", "imitate with tensorboard=true")
                                    + "; or --set tensorboard=false")
        if config.torch_threads:
            torch.set_num_threads(config.torch_threads)
        model = resolve_model(model, config, outdir)
        if config.evaluate is not None:
            return rollout(model, config, outdir, Path(config.evaluate))
        return self._train(model, config, rng, outdir)

    def _train(self, model, cfg: ImitateConfig, rng, outdir: Path) -> dict:
        return train(model, cfg, int(rng.integers(2**31 - 1)), outdir)

    def _checks(self, summary: dict, config: ImitateConfig) -> list[Check]:
        """Training.  Hard: a policy with a non-finite weight (it acts NaN; nothing after is meaningful); a final
        evaluation reward that is missing or not finite (the simulation blew up); every final evaluation episode ended
        early (``early_termination``: the policy fails at once).  Warnings: any evaluation with a non-finite reward;
        the final evaluation reward not above the first (no learning; a short run may legitimately not improve yet);
        more than half of the final evaluation episodes ended early.  Roll-out (``evaluate``): hard on a non-finite
        trajectory or mean reward, a warning when the episode ended before the clip did."""
        if config.evaluate is not None:
            r, clip = summary["mean_reward"], summary.get("clip_steps")
            checks = [Check("roll-out finite", bool(summary.get("trajectory_finite", True)) and _finite(r), r,
                            "finite", "the roll-out's state or reward is not finite: the simulation blew up",
                            hard=True)]
            if clip is not None:
                checks.append(Check("roll-out reached the clip's end", summary["steps"] >= clip, summary["steps"],
                                    f">= {clip}", f"the episode ended after {summary['steps']} of {clip} steps "
                                    "(early_termination)"))
            return checks
        final, first = summary.get("final_eval_reward"), (summary.get("first_eval") or {}).get("reward")
        n_ep, early = summary.get("final_eval_episodes"), summary.get("final_eval_ended_early")
        checks = [
            Check("policy finite", bool(summary.get("policy_finite", True)), summary.get("policy_finite"), True,
                  "the policy has a non-finite weight (lower learning_rate; check the reward)", hard=True),
            Check("final evaluation reward finite", _finite(final), final, "finite",
                  f"the final evaluation reward is {final}: the simulation or the policy went non-finite", hard=True),
            Check("every evaluation reward finite", not summary.get("eval_rewards_nonfinite"),
                  summary.get("eval_rewards_nonfinite"), 0,
                  f"{summary.get('eval_rewards_nonfinite')} evaluations had a non-finite reward (eval.csv)"),
            Check("evaluation reward improved", _finite(final) and _finite(first) and final > first,
                  final, f"> {first}", f"the final evaluation reward {_num(final)} is not above the first "
                  f"{_num(first)}: the policy has not learned (more total_steps, or another learning_rate)"),
        ]
        if n_ep:
            checks += [
                Check("evaluation episodes not all ended early", early < n_ep, early, f"< {n_ep}",
                      f"all {n_ep} final evaluation episodes ended early (reward below early_termination="
                      f"{config.early_termination})", hard=True),
                Check("most evaluation episodes reach the clip's end", early <= n_ep / 2, early, f"<= {n_ep / 2:g}",
                      f"{early} of {n_ep} final evaluation episodes ended early"),
            ]
        return checks

    def _headline(self, summary: dict, config: ImitateConfig) -> Headline:
        """Training: the evaluation reward (mean per step, 0..1) at the first, best and final evaluation.
        Roll-out: the mean reward and the RMSE per DoF."""
        if config.evaluate is not None:
            return Headline(f"imitate: roll-out of {Path(summary['checkpoint']).name}", ["DoF", "RMSE (°)"],
                            [[d, v] for d, v in summary["rmse_deg"].items()],
                            [("mean reward per step", summary["mean_reward"]),
                             ("steps", f"{summary['steps']} of {summary.get('clip_steps')}")])
        rows = [[label, e["step"], e["reward"]] for label, e in (("first", summary.get("first_eval")),
                                                                 ("best", summary.get("best_eval")),
                                                                 ("final", summary.get("final_eval"))) if e]
        lines = [("steps", summary["steps"]), ("evaluations", summary["evaluations"])]
        if summary.get("final_eval_episodes"):
            lines.append(("final evaluation episodes ended early",
                          f"{summary['final_eval_ended_early']} of {summary['final_eval_episodes']}"))
        return Headline("imitate: evaluation reward (mean per step, 0..1)", ["evaluation", "step", "reward"], rows,
                        lines)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _num(x) -> str:
    return f"{x:.4g}" if _finite(x) else str(x)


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
                            reference_q=tr["q_ref"],
                            settings=video_settings(cfg.video, reference="ghost", progress=cfg.progress),
                            title=f"{model.name}: policy {Path(checkpoint).name}")
        files.append(outdir / "rollout.mp4")
    r = tr["reward"][1:]
    dq = np.abs(tr["q"] - tr["q_ref"])[1:]
    return {"checkpoint": str(checkpoint), "steps": int(len(r)), "clip_steps": int(tr["clip_steps"]) if "clip_steps" in tr else None,
            "trajectory_finite": bool(np.all(np.isfinite(tr["q"])) and np.all(np.isfinite(tr["activation"]))),
            "mean_reward": float(np.mean(r)),
            "rmse_deg": {d: float(np.degrees(np.sqrt(np.mean(dq[:, j] ** 2)))) for j, d in enumerate(tr["dof_names"])},
            "mean_activation": {m: float(np.mean(tr["activation"][1:, i])) for i, m in enumerate(tr["muscle_names"])},
            "files": [p.name for p in files], **({"video": video} if video else {})}
