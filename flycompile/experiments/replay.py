"""The `replay` experiment: a reference motion → inverse dynamics → static optimisation → muscle-driven forward dynamics.

Owns the configuration, the run and the results folder of the paper's muscle-actuated behavioural replay
(Özdil, Ning et al. 2025, Fig. 3C and 4); the pipeline is :func:`flycompile.sim.replay.replay`
(its names, and the OpenSim peer of :mod:`flycompile.model.peer`, stay importable from here):

1. **Inverse dynamics** in MuJoCo on the compiled MJCF, gravity on, passive joint forces split out
   (:mod:`flycompile.sim.dynamics`, which documents exactly what enters).
2. **Static optimisation** for all frames at once (:mod:`flycompile.sim.static_opt`): min Σ aᵖ subject to
   Σ r·F(a, l, v) + τ_passive = τ_ID, 0 ≤ a_min ≤ a ≤ 1, F from the reference Hill core; optional
   reserve actuators (reported); infeasible frames reported with their torque deficit.
3. **Forward dynamics** from the reference initial state (q, qd of frame 0; activations of frame 0),
   at the compiled timestep (default 1e-4 s = 10 kHz) with ``core`` actuation
   (:class:`flycompile.sim.actuation.CoreActuation`: the Hill core computes every muscle's force each
   physics step) or ``native``.  The SO activations are the excitations, linearly interpolated in time
   and held over ``excitation_updates_per_frame`` sub-intervals of each frame (the value at each
   sub-interval's midpoint), and pass through the muscles' activation dynamics.  Reserve torques, if SO
   used any, are applied the same way (``qfrc_applied``) unless ``reserves_in_forward`` is false.
   Open loop: no feedback corrects drift.  The loop (plan, stepping, checks) is the one the fit runs too,
   :func:`flycompile.sim.forward.simulate`.
4. **Comparison** per DoF over the simulated frames whose reference sample is good (``Motion.mask``):
   RMSE normalised by the reference's range (max − min) and R² = 1 − SS_res/SS_tot (the metrics of
   the paper's Fig. 3C).
5. **Instability**: each frame is checked for non-finite state, MuJoCo's bad-acceleration warning
   (MuJoCo would silently reset the state), |qd| above ``max_speed_rad_s`` and |q − q_ref| above
   ``max_deviation_rad``.  The run stops there; the time, DoF and reason are reported and only the
   frames before it are written (no garbage).

Files (``outdir``): ``activations.csv``/``.sto`` (SO), ``forces.csv``/``.sto`` (SO muscle forces, µN),
``torques.csv`` (τ_ID, τ_passive, muscle, reserve and residual torque per DoF, µN·mm, and ``so_infeasible``:
1 on the frames SO could not meet),
``angles.csv`` (reference and simulated q, rad), ``angles_reference.sto``, ``angles_simulated.sto``
(OpenSim motion files, radians), ``forward_activations.csv`` (activation state during FD),
``summary.json`` (Experiment base: SO status, infeasible frames as a count and ``[first, last]`` frame
ranges (:func:`flycompile.results.ranges.frame_ranges`: at most 100 ranges, ``truncated`` counts the rest;
every frame is in ``torques.csv``), reserve use, per-DoF RMSE/range and R², instability, timings), plots ``angles.png`` (per-DoF reference vs simulated), ``activation_heatmap.png``
and ``muscle_traces.png``.  Tables and plots are written by the results layer (:mod:`flycompile.results.tables`:
shortest round-trip floats; :mod:`flycompile.results.figures`: no time stamp); the file names an analysis reads
back (``activations.csv``, and ``summary.json``'s ``static_optimization.infeasible_frame_ranges``) are
defined, and read, by :mod:`flycompile.results.replay_files`.  With the
``video`` setting, ``replay.mp4``: the simulated leg, muscles coloured by their FD activation, with the
reference as a ghost (:mod:`flycompile.viz.video`; without forward dynamics, the reference with the SO
activations).

**Legs.** On a multi-leg model (``specs/drosophila/fly.yaml``) ``leg=<prefix>`` replays one leg
(:func:`flycompile.model.legs.select_leg`; the files above, in the folder itself), and ``leg=all`` (the default
there) every leg from a motion with every leg's DoFs (a motion missing some is an error naming them per leg):
leg by leg, which with the thorax fixed is the whole fly exactly (the legs are dynamically independent: checked on
the compiled whole fly each run), each leg's files under ``legs/<leg>/``, ``summary.json`` with a section per leg,
the report with a table per leg and ``replay.mp4`` of the whole fly (:mod:`flycompile.experiments.replay_fly`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal, Optional, Union

import numpy as np
from pydantic import Field, field_validator

from flycompile.errors import FlycompileError
from flycompile.experiments.base import Check, Experiment, ExperimentConfig, Headline
from flycompile.results import replay_files
from flycompile.results.figures import pyplot, save_png
from flycompile.results.ranges import frame_ranges
from flycompile.results.tables import write_columns
from flycompile.sim.replay import ReplayOutput, ReplaySettings, replay
from flycompile.viz.video import VIDEO_DESCRIPTION, VideoSetting

# The pipeline (flycompile.sim.replay) and the OpenSim peer (flycompile.model.peer) moved down a layer; this module
# stays their public path for the code and plugins that import them from here.
from flycompile.model.peer import PEER_SOURCE, osim_peer, osim_peer_spec_text  # noqa: E402, F401, I001
from flycompile.sim.replay import ForwardResult, forward_replay, tracking_metrics  # noqa: E402, F401, I001

# A DoF "moves" when its reference spans more than this: R² = 1 − SS_res/SS_tot of a nearly still angle divides by
# a tiny SS_tot and says nothing about tracking (walking's CTr roll moves 1.8°: R² −23 with the others 0.94–1.00 made
# the mean R² −3.47).  The same 5° the fit uses (still_range_deg) to leave such a DoF out of its correlation term.
MOVING_RANGE_DEG = 5.0

# ----------------------------------------------------------------------------- configuration


class ReplayConfig(ReplaySettings, ExperimentConfig):
    """The replay's own settings: the motion, the leg, the output (the pipeline's and the simulation's above)."""

    motion: str = Field(description="reference motion file (.npz written by flycompile, or .csv/.npz with a "
                                    ".motion.yaml sidecar or columns named like the DoFs)")
    leg: Optional[str] = Field(default=None, description="replay one leg of a multi-leg model (e.g. fly.yaml): a "
                               "body-name prefix such as 'LM'; the model is cut to that leg on the thorax "
                               "(flycompile.model.legs.select_leg), the other legs are left out; from a motion of several "
                               "legs (walking_df3d_sixleg.npz) it takes that leg's columns. 'all' (the default "
                               "on a multi-leg model): every leg, leg by leg on the fixed thorax (the legs are "
                               "dynamically independent; checked), from a motion with every leg's DoFs, into one "
                               "results folder (per leg under legs/<leg>/; flycompile.experiments.replay_fly)")
    workers: int = Field(default=1, ge=1, description="leg=all on a multi-leg model: replay this many legs at once, in "
                         "local worker processes (1: one after another). The legs are independent, so their results "
                         "are the same either way; only the wall time changes")
    motion_leg: Optional[str] = Field(default=None, description="leg prefix in the motion's DoF names when it was "
                                      "recorded for another leg: e.g. 'LF' to replay walking.npz on leg RF (DoF "
                                      "names LF -> RF; a mirrored leg takes the same angles)")
    columns: Optional[dict[str, str]] = Field(default=None, description="{file column: DoF} if the file needs a "
                                              "mapping; columns left out are matched to the DoFs by name")
    motion_options: dict[str, Any] = Field(
        default_factory=dict, description="options of the motion file's loader, as in its .motion.yaml sidecar "
        "(options left out: the sidecar's, else the loader's defaults): "
        "angle_unit ('rad'|'deg'), time_column, rate_hz, mask_column, nan ('error'|'mask'), missing, check_units "
        "(e.g. --set 'motion_options={\"angle_unit\": \"deg\"}')")

    @field_validator("motion_options")
    @classmethod
    def _known_motion_options(cls, v):
        allowed = ("angle_unit", "time_column", "rate_hz", "mask_column", "nan", "missing", "check_units")
        for k in v:
            if k not in allowed:
                raise ValueError(f"unknown motion option '{k}'. Valid options: {', '.join(allowed)}")
        return v
    frames: Optional[Union[tuple[int, int], tuple[int, int, int]]] = Field(
        default=None, description="[start, stop) or [start, stop, step] frames of the motion to replay; only those "
                                  "rows of the file are read")
    derivatives: Literal["motion", "opensim"] = Field(
        default="motion", description="qd, qdd as the motion file has them ('motion') or recomputed as OpenSim's "
                                      "AnalyzeTool does (natural quintic splines, 'opensim')")
    plots: bool = Field(default=True, description="write PNG plots")
    progress: bool = Field(default=True, description="progress bars on stderr, with the time left, for each stage "
                                                      "(inverse dynamics, static optimisation, forward dynamics)")
    video: VideoSetting = Field(default=False, description=VIDEO_DESCRIPTION)


# ----------------------------------------------------------------------------- files


def write_outputs(outdir: Path, model, out: ReplayOutput, *, plots: bool = True) -> dict:
    """Write the results folder (see the module docstring); returns the summary numbers."""
    from flycompile.motion.sto import write_sto

    mo, inv, so, fwd = out.motion, out.inverse, out.so, out.forward
    t = np.asarray(mo.t)
    muscles, dofs = list(so.muscle_names), list(so.dof_names)
    write_columns(outdir / replay_files.ACTIVATIONS, [replay_files.TIME_COLUMN] + muscles, [t] + list(so.activations.T))
    write_columns(outdir / replay_files.FORCES, [replay_files.TIME_COLUMN] + muscles, [t] + list(so.forces.T))
    write_sto(outdir / "activations.sto", t, labels=muscles, data=so.activations, name="flycompile_SO_activation")
    write_sto(outdir / "forces.sto", t, labels=muscles, data=so.forces, name="flycompile_SO_force",
              header={"units": "uN"})
    tq_h, tq_c = ["time_s"], [t]
    for tag, arr in (("id", inv.tau_id), ("passive", inv.tau_passive), ("muscle", so.muscle_torque),
                     ("reserve", so.reserve_torque), ("residual", so.residual_torque)):
        tq_h += [f"{tag}_{d}" for d in dofs]
        tq_c += list(arr.T)
    # the per-frame verdict of SO (1 = infeasible) is a column here; summary.json holds its count and ranges
    infeasible = np.zeros(len(t), dtype=bool)
    infeasible[list(so.infeasible)] = True
    tq_h.append(replay_files.SO_INFEASIBLE_COLUMN)
    tq_c.append(infeasible.astype(float))
    write_columns(outdir / replay_files.TORQUES, tq_h, tq_c)
    out_of_range = np.zeros(len(t), dtype=bool)
    out_of_range[[int(k) for k, _, _ in inv.out_of_range]] = True
    write_sto(outdir / "angles_reference.sto", t, labels=dofs, data=mo.q, name="flycompile_reference")
    summary: dict = {
        "motion": {"source": str(mo.source), "frames": int(len(t)), "duration_s": float(t[-1] - t[0]),
                   "rate_hz": mo.rate_hz},
        "inverse_dynamics": {
            "max_abs_tau_id_uNmm": {d: float(np.max(np.abs(inv.tau_id[:, j]))) for j, d in enumerate(dofs)},
            "max_abs_tau_passive_uNmm": {d: float(np.max(np.abs(inv.tau_passive[:, j]))) for j, d in enumerate(dofs)},
            "frames_out_of_joint_range": int(out_of_range.sum()),
            "out_of_joint_range_frame_ranges": frame_ranges(out_of_range)},
        "static_optimization": {
            "solver": so.solver, "status": so.status, "exponent": so.exponent,
            "infeasible_frames": len(so.infeasible),
            replay_files.SO_INFEASIBLE_RANGES: frame_ranges(infeasible),
            "infeasible_detail": so.infeasible_report(),
            "reserves": so.reserve_report() if np.any(so.reserve_torque) else None,
            "reserve_share": _reserve_share(so, dofs),
            "mean_activation": {n: float(so.activations[:, i].mean()) for i, n in enumerate(muscles)},
            "max_normalised_residual_on_feasible_frames": so.info.get("max_normalised_residual_feasible"),
            "qp_iterations": so.info.get("qp_iterations")},
        "timings_s": {k: float(v) for k, v in out.timings.items()},
    }
    if fwd is not None:
        K = len(fwd.t)
        sim = np.full_like(mo.q, np.nan)
        sim[:K] = fwd.q
        h = ["time_s"] + [f"ref_{d}" for d in dofs] + [f"sim_{d}" for d in dofs]
        # only frames that were simulated before any instability are written
        write_columns(outdir / replay_files.ANGLES, h, [t[:K]] + list(mo.q[:K].T) + list(fwd.q.T))
        write_sto(outdir / "angles_simulated.sto", fwd.t, labels=dofs, data=fwd.q, name="flycompile_forward")
        write_columns(outdir / replay_files.FORWARD_ACTIVATIONS, [replay_files.TIME_COLUMN] + muscles,
                      [fwd.t] + list(fwd.activation.T))
        summary["forward_dynamics"] = {
            "timestep_s": None, "physics_steps": fwd.steps, "seconds": fwd.seconds,
            "steps_per_second": fwd.steps_per_second, "simulated_frames": K,
            "instability": fwd.instability, "tracking": out.metrics,
            "scored_frames": int(np.sum(np.asarray(mo.mask[:K], dtype=bool))),
            "mean_rmse_over_range": float(np.mean([v["rmse_over_range"] for v in out.metrics.values()
                                                    if v["rmse_over_range"] is not None])) if out.metrics else None,
            "mean_r2": float(np.mean([v["r2"] for v in out.metrics.values() if v["r2"] is not None]))
            if out.metrics else None}
        # the means a reader should quote: over the DoFs whose reference moves (MOVING_RANGE_DEG)
        moving = [d for d, v in (out.metrics or {}).items() if v["range_deg"] > MOVING_RANGE_DEG]
        summary["forward_dynamics"].update(_moving_means(out.metrics or {}, moving))
    if plots:
        _plots(outdir, model, out)
    return summary


def _reserve_share(so, dofs) -> Optional[dict]:
    """The share of the active torque the reserves supply, Σ|τ_reserve| / (Σ|τ_muscle| + Σ|τ_reserve|) over the
    frames, overall and per DoF (None without reserves): 0 = the muscles do all the work, 1 = the reserves do."""
    if not np.any(so.reserve_torque):
        return None
    r, m = np.abs(so.reserve_torque), np.abs(so.muscle_torque)

    def share(a, b):
        den = float(a.sum() + b.sum())
        return float(a.sum()) / den if den > 0 else None

    return {"overall": share(r, m), "per_dof": {d: share(r[:, j], m[:, j]) for j, d in enumerate(dofs)}}


def _moving_means(metrics: dict, moving: list) -> dict:
    r2 = [metrics[d]["r2"] for d in moving if metrics[d]["r2"] is not None]
    rr = [metrics[d]["rmse_over_range"] for d in moving if metrics[d]["rmse_over_range"] is not None]
    return {"moving_range_deg": MOVING_RANGE_DEG, "moving_dofs": moving,
            "mean_r2_moving": float(np.mean(r2)) if r2 else None,
            "mean_rmse_over_range_moving": float(np.mean(rr)) if rr else None}


def _plots(outdir: Path, model, out: ReplayOutput) -> None:
    plt = pyplot()

    mo, so, fwd = out.motion, out.so, out.forward
    t = np.asarray(mo.t)
    dofs, muscles = so.dof_names, so.muscle_names
    bad = np.zeros(len(t), dtype=bool)
    bad[list(so.infeasible)] = True
    # one grey span per run of infeasible frames, not per frame (a long replay has 10⁶ of them)
    half = 0.5 * (t[1] - t[0])
    spans = frame_ranges(bad, cap=len(t))["ranges"]
    # per-DoF reference vs simulated
    fig, axes = plt.subplots(len(dofs), 1, figsize=(8, 1.4 * len(dofs) + 1), sharex=True, squeeze=False)
    for j, d in enumerate(dofs):
        ax = axes[j, 0]
        ax.plot(t, np.degrees(mo.q[:, j]), color="k", lw=1.2, label="reference")
        if fwd is not None:
            ax.plot(fwd.t, np.degrees(fwd.q[:, j]), color="tab:red", lw=1.0, label="simulated")
            m = (out.metrics or {}).get(d)
            if m and m["r2"] is not None:
                ax.text(0.995, 0.95, f"RMSE/range {m['rmse_over_range']:.3f}  R² {m['r2']:.3f}", ha="right", va="top",
                        transform=ax.transAxes, fontsize=7)
        for a, b in spans:
            ax.axvspan(t[a] - half, t[b] + half, color="0.85", lw=0)
        ax.set_ylabel(d.replace("joint_", "") + " (°)", fontsize=7)
        ax.tick_params(labelsize=7)
    if fwd is not None and fwd.instability:
        for j in range(len(dofs)):
            axes[j, 0].axvline(fwd.instability["time_s"], color="tab:orange", ls="--", lw=1)
    axes[0, 0].legend(fontsize=7, loc="upper left")
    axes[-1, 0].set_xlabel("time (s)   [grey: infeasible SO frames]")
    fig.tight_layout()
    save_png(fig, outdir / "angles.png")
    # activation heatmap (muscles x time)
    fig, ax = plt.subplots(figsize=(9, 0.28 * len(muscles) + 1.5))
    im = ax.imshow(so.activations.T, aspect="auto", origin="upper", cmap="viridis", vmin=0, vmax=1,
                   extent=(t[0], t[-1], len(muscles) - 0.5, -0.5), interpolation="nearest")
    ax.set_yticks(range(len(muscles)))
    ax.set_yticklabels(muscles, fontsize=6)
    ax.set_xlabel("time (s)")
    fig.colorbar(im, ax=ax, label="activation (SO)")
    fig.tight_layout()
    save_png(fig, outdir / "activation_heatmap.png")
    # per-muscle traces: SO activation (excitation), FD activation state, SO force
    n = len(muscles)
    ncol = 3
    nrow = int(math.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(11, 1.6 * nrow + 0.8), sharex=True, squeeze=False)
    for i, name in enumerate(muscles):
        ax = axes[i // ncol, i % ncol]
        ax.plot(t, so.activations[:, i], color="tab:blue", lw=1, label="SO activation")
        if fwd is not None:
            ax.plot(fwd.t, fwd.activation[:, i], color="tab:red", lw=0.8, ls="--", label="FD activation")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(name, fontsize=7)
        ax.tick_params(labelsize=6)
        ax2 = ax.twinx()
        ax2.plot(t, so.forces[:, i], color="0.5", lw=0.6)
        ax2.tick_params(labelsize=6, colors="0.4")
    for i in range(n, nrow * ncol):
        axes[i // ncol, i % ncol].axis("off")
    axes[0, 0].legend(fontsize=6, loc="upper right")
    fig.suptitle("activation (left axis) and SO force in µN (grey, right axis)", fontsize=8)
    fig.tight_layout()
    save_png(fig, outdir / "muscle_traces.png")


# ----------------------------------------------------------------------------- the experiment


def load_reference(model, cfg: ReplayConfig):
    from flycompile.motion.core import ExtraDofs, Motion, MotionError
    from flycompile.motion.formats import load_motion
    from flycompile.sim.static_opt import opensim_derivatives

    if cfg.frames is not None:
        a, b = cfg.frames[:2]
        step = cfg.frames[2] if len(cfg.frames) == 3 else 1
        if not (0 <= a < b) or step < 1:
            raise FlycompileError(f"replay: frames {list(cfg.frames)} is not a range of frames: give [start, stop) "
                                  "or [start, stop, step] with 0 <= start < stop, step >= 1")
        if len(range(a, b, step)) < 2:
            raise FlycompileError(f"replay: frames {list(cfg.frames)} hold {len(range(a, b, step))} frame; a replay "
                                  "needs at least 2 (velocities and accelerations come from neighbouring frames)")
    # only the selected rows are read (flycompile.motion.formats.Rows): the first 1,000 frames of a 10⁶-row file
    # cost 1,000 rows
    if cfg.motion_leg and cfg.leg and cfg.motion_leg != cfg.leg:
        mo = _motion_for_leg(cfg, model)
    else:
        try:
            mo = load_motion(cfg.motion, model, columns=cfg.columns, frames=cfg.frames, **cfg.motion_options)
        except MotionError as e:
            # one leg of a multi-leg motion (e.g. leg=RF of walking_df3d_sixleg.npz): its own DoFs, the rest left out
            if not (cfg.leg and cfg.leg != "all" and "unknown DoF" in str(e)):
                raise
            try:
                mo = _motion_for_leg(cfg, model)
            except ExtraDofs:  # the leg is there, with DoFs the model lacks: that, not the other legs' columns
                raise
            except MotionError:
                raise e from None
    if cfg.frames is not None:
        want = len(range(a, b, step))
        if mo.n_frames < want:
            have = (mo.provenance.get("frames") or {}).get("file_rows")
            raise FlycompileError(f"replay: frames {list(cfg.frames)} are outside the motion's 0.."
                                  f"{have if have is not None else a + (mo.n_frames - 1) * step + 1} "
                                  f"({cfg.motion})")
        mo = Motion(t=mo.t, q=mo.q, qd=mo.qd, qdd=mo.qdd, mask=mo.mask, dof_names=mo.dof_names, source=mo.source,
                    provenance={**mo.provenance, "frames": list(cfg.frames)})
    if cfg.derivatives == "opensim":
        mo = opensim_derivatives(mo)
    return mo


def _motion_for_leg(cfg: ReplayConfig, model):
    """The motion's columns of the (one-leg) model's DoFs, in its DoF order: with `motion_leg`, that prefix replaced by
    `leg` in the motion's DoF names; without, the leg's own columns of a motion that has other legs' too
    (:meth:`flycompile.motion.core.Motion.for_leg`)."""
    from flycompile.motion.formats import load_motion

    raw = load_motion(cfg.motion, None, columns=cfg.columns, frames=cfg.frames, **cfg.motion_options)
    return raw.for_leg(model.dof_names, src=cfg.motion_leg or cfg.leg, dst=cfg.leg, what=str(cfg.motion))


class Replay(Experiment):
    """Muscle-actuated replay of a reference motion (ID → SO → FD → comparison)."""

    name = "replay"
    Config = ReplayConfig
    needs = ("mjcf",)

    def _run(self, model, config: ReplayConfig, rng, outdir: Path) -> dict:
        from flycompile.experiments import replay_fly
        from flycompile.model.legs import leg_roots, select_leg

        every_leg = config.leg == replay_fly.ALL_LEGS or (not config.leg and len(leg_roots(model)) > 1)
        if config.leg and not every_leg:  # one leg of a multi-leg model (flycompile.model.legs)
            model = select_leg(model, config.leg)
        if config.video:
            from flycompile.viz.video import require_video_support

            require_video_support()  # before the work, not after it
        from flycompile.model.passive import override_passive

        model = override_passive(model, armature=config.armature)
        if every_leg:  # every leg of a multi-leg model, leg by leg (flycompile.experiments.replay_fly)
            summary, (mo, legs, outs) = replay_fly.run_fly(model, config, outdir, load_reference=load_reference,
                                                           write_outputs=write_outputs)
            if config.video:
                summary["video"] = replay_fly.fly_video(model, mo, legs, outs, outdir / "replay.mp4", config.video,
                                                         progress=config.progress)
            return summary
        mo = load_reference(model, config)
        if not mo.mask.all():
            n_bad = int((~mo.mask).sum())
        else:
            n_bad = 0
        out = replay(model, mo, config, progress=config.progress)
        summary = write_outputs(outdir, model, out, plots=config.plots)
        summary["motion"]["bad_samples_in_motion"] = n_bad
        if config.leg:
            summary["leg"] = {"prefix": config.leg, "model": model.name, "dofs": list(model.dof_names),
                              "muscles": list(model.muscle_names)}
        if "forward_dynamics" in summary:
            summary["forward_dynamics"]["timestep_s"] = config.timestep
        if config.video:
            summary["video"] = replay_video(model, out, outdir / "replay.mp4", config.video, progress=config.progress)
        return summary

    def _checks(self, summary: dict, config: ReplayConfig) -> list[Check]:
        """Verdicts on the replay: hard (the answer is not usable) when forward dynamics went unstable, when static
        optimisation was infeasible on every frame, or when no tracking metric could be computed; warnings for
        infeasible frames, frames outside the joint ranges and DoFs that move > 5° but track with R² < 0.9.  Every
        leg's (named by the leg) after the legs' coupling check when every leg was replayed."""
        if "legs" in summary and "legwise" in summary:
            from flycompile.experiments.replay_fly import fly_checks

            return fly_checks(summary, lambda s: self._checks(s, config))
        so, n = summary["static_optimization"], summary["motion"]["frames"]
        out = summary["inverse_dynamics"]["frames_out_of_joint_range"]
        checks = [
            Check("static optimisation feasible on some frame", so["infeasible_frames"] < n,
                  so["infeasible_frames"], f"< {n}", f"infeasible on {so['infeasible_frames']} of {n} frames: the "
                  "muscles cannot produce the inverse-dynamics torques (wrong units, wrong leg, or too weak muscles; "
                  "--set reserves=1.0 shows what is missing)", hard=True),
            Check("static optimisation feasible on most frames", so["infeasible_frames"] <= n // 2,
                  so["infeasible_frames"], f"<= {n // 2}", f"infeasible on {so['infeasible_frames']} of {n} frames"),
            Check("reference within the joint ranges", out == 0, out, 0,
                  f"{out} of {n} frames have a DoF outside its joint range"),
        ]
        fd = summary.get("forward_dynamics")
        if fd is not None:
            inst = fd["instability"]
            checks.append(Check("forward dynamics stable", inst is None, None if inst is None else inst.get("time_s"),
                                None, "unstable" if inst is None else
                                f"unstable at t = {inst.get('time_s')} s, {inst.get('dof')}: {inst.get('reason')}",
                                hard=True))
            tracking = fd["tracking"] or {}  # None when fewer than 2 simulated frames were good
            r2 = {d: v["r2"] for d, v in tracking.items() if v.get("r2") is not None and math.isfinite(v["r2"])}
            checks.append(Check("tracking metric computable", bool(r2) and fd["scored_frames"] > 0, len(r2), "> 0",
                                f"no DoF has a computable R² ({fd['scored_frames']} scored frames)", hard=True))
            moving = {d: r2[d] for d, v in tracking.items()
                      if d in r2 and (v.get("range_deg") or 0.0) > MOVING_RANGE_DEG}
            weak = {d: round(x, 3) for d, x in moving.items() if x < 0.9}
            checks.append(Check("moving DoFs tracked (R² >= 0.9)", not weak, weak or None, 0.9,
                                "R² below 0.9 on " + ", ".join(f"{d} ({x})" for d, x in weak.items())))
        share = (so.get("reserve_share") or {}).get("overall")
        if share is not None:  # reserves that carry the motion hide muscles too weak for it
            checks.append(Check("muscles supply most of the torque (reserves <= 50 %)", share <= 0.5, round(share, 4),
                                0.5, f"the reserve actuators supply {100 * share:.0f} % of the active torque: the "
                                "muscles cannot produce this motion alone"))
        return checks

    def _headline(self, summary: dict, config: ReplayConfig) -> Headline:
        """Per DoF: the reference's range, RMSE/range and R² of forward dynamics, frames outside the joint range, the
        reserves' share; the means over the DoFs that move (range > MOVING_RANGE_DEG, a still DoF is shown, marked,
        and left out); SO-infeasible share, frames out of range, instability.  When every leg was replayed: a row
        per leg, then each leg's table (flycompile.experiments.replay_fly.fly_headline)."""
        if "legs" in summary and "legwise" in summary:
            from flycompile.experiments.replay_fly import fly_headline

            return fly_headline(summary, lambda s: self._headline(s, config))
        n = summary["motion"]["frames"]
        so, inv = summary["static_optimization"], summary["inverse_dynamics"]
        fd = summary.get("forward_dynamics")
        tracking = (fd or {}).get("tracking") or {}
        share = (so.get("reserve_share") or {}).get("per_dof") or {}
        dofs = list(tracking) or list(inv.get("max_abs_tau_id_uNmm") or {})
        columns = ["DoF", "range (°)", "RMSE/range", "R²"] + (["reserve share"] if share else []) + ["note"]
        rows, still = [], []
        for d in dofs:
            m = tracking.get(d, {})
            moves = m.get("range_deg") is not None and m["range_deg"] > MOVING_RANGE_DEG
            if m and not moves:
                still.append(d)
            rows.append([d, m.get("range_deg"), m.get("rmse_over_range"), m.get("r2")]
                        + ([share.get(d)] if share else []) + ["" if moves or not m else
                                                               f"still (< {MOVING_RANGE_DEG:g}°): not in the mean"])
        lines = []
        if fd is not None:
            lines += [(f"mean R² over the {len(fd.get('moving_dofs', []))} DoFs that move", fd.get("mean_r2_moving")),
                      ("mean RMSE/range over the DoFs that move", fd.get("mean_rmse_over_range_moving"))]
        inf = so["infeasible_frames"]
        lines.append(("static optimisation infeasible", f"{inf} of {n} frames ({100 * inf / max(n, 1):.0f} %)"))
        if so.get("reserve_share"):
            lines.append(("reserves' share of the active torque", so["reserve_share"]["overall"]))
        out = inv["frames_out_of_joint_range"]
        lines.append(("frames with a DoF outside its joint range", f"{out} of {n}"))
        if fd is not None:
            inst = fd.get("instability")
            lines.append(("forward dynamics", "stable" if inst is None else
                          f"unstable at t = {inst.get('time_s')} s ({inst.get('dof')}: {inst.get('reason')}); "
                          f"{fd.get('simulated_frames')} of {n} frames simulated"))
        else:
            lines.append(("forward dynamics", "not run"))
        notes = [f"A DoF moves when its reference spans more than {MOVING_RANGE_DEG:g}°; the R² of a still DoF divides "
                 "by its tiny variance and says nothing about tracking."] if still else []
        return Headline("replay: tracking per DoF (forward dynamics vs reference)", columns, rows, lines, notes)


def replay_video(model, out: ReplayOutput, path: Path, setting, *, progress: bool = True) -> dict:
    """MP4 of the forward simulation (FD activations) with the reference as a ghost; or of the reference with the
    SO activations when there was no forward dynamics."""
    from flycompile.viz.video import video_settings, write_video

    s = video_settings(setting, reference="ghost", progress=progress)
    mo, fwd = out.motion, out.forward
    if fwd is not None:
        K = len(fwd.t)
        return write_video(path, model, fwd.t, fwd.q, activation=fwd.activation, reference_q=np.asarray(mo.q[:K]),
                           settings=s, title=f"{model.name}: replay (forward dynamics)")
    return write_video(path, model, mo.t, mo.q, activation=out.so.activations, settings=s,
                       title=f"{model.name}: reference, SO activations")
