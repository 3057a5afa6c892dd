"""The `capacity` experiment: what the muscles can produce against what a reference motion demands, per frame and DoF.

Owns the experiment's settings, its run and its files; the numbers are :mod:`flycompile.analysis.capacity`, which
states the equations (the demand split by MuJoCo's recursive Newton–Euler, the Hill core's force bounds, the
per-DoF band, the joint-feasibility LPs and the attribution rules).  In short, for every frame of the motion:

* the **demand** on the muscles, τ_net = inertia (M_body q̈) + Coriolis/centrifugal + armature (I_a q̈) + gravity
  − passive joint torque (springs and dampers), the same inverse dynamics replay's static optimisation solves
  against (same motion inputs, the same ``armature`` override, the same compiled model);
* the **per-DoF capacity band** [τ_min, τ_max]: Σ_m r_m F_m with every muscle's force anywhere in
  [F(a_min), F(1)] of the rigid-tendon Millard core (Millard et al. 2013) at the motion's length and speed.
  Each DoF's band is reached *on its own*; the bands are not jointly achievable;
* **joint feasibility**: the smallest reserve torque that makes the frame achievable with every activation in
  its bounds (an LP; infeasible exactly where replay's SO is), the scale margin s_max (the largest s for which
  s·τ_net is achievable), and each DoF's reserve when it is the only one given one;
* the **cause** of each deficit (reference: joint limit, acceleration spike; muscles: no muscle acts; passive:
  muscle fibres, beyond capacity, dominates; muscles: strength, coupling), and per DoF the verdict over the motion;
* **counterfactuals**: whether each infeasible frame becomes feasible without the joint passive torque (and
  without its stiffness half or its damping half alone), without the muscles' passive forces, with its q̈ spikes
  replaced by their neighbours, or with muscles twice as strong (a check of the attribution, not a proposed
  change).

Reference: Özdil, Ning et al. 2025 (the leg model, its static optimisation and Fig. 3–4).

Files (``outdir``): ``capacity.csv`` (one row per frame and DoF: q, q̈, the demand's parts, the demand, the band,
the band margin min(τ_max − τ, τ − τ_min) (negative outside the band), the reserve, the reserve of this DoF
alone, the frame's scale margins, jointly feasible, no deficit on the DoF under each counterfactual, at a joint
limit, the cause), ``capacity.png`` (per DoF:
the demand against its band over time, infeasible frames shaded, frames where this DoF carries a deficit
marked), ``demand_split.png`` (per DoF: the RMS of each part of the demand), ``margin.png`` (the scale margin
s_max per frame), ``summary.json`` (per-DoF verdicts, the SO cross-check, timings) and ``report.html``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal, Optional, Union

import numpy as np
from pydantic import Field, field_validator

from flycompile.analysis.capacity import CAUSES, GROUPS, PARTS, Rules, analyse
from flycompile.errors import FlycompileError
from flycompile.experiments.base import Check, Experiment, ExperimentConfig, Headline
from flycompile.results.figures import pyplot, save_png
from flycompile.results.ranges import frame_ranges
from flycompile.results.tables import write_csv
from flycompile.sim.settings import SimSettings

_MOTION_OPTIONS = ("angle_unit", "time_column", "rate_hz", "mask_column", "nan", "missing", "check_units")


class CapacityConfig(ExperimentConfig):
    """The capacity analysis' settings: the motion (read as replay reads it), the mechanics, the attribution rules."""

    motion: str = Field(description="reference motion file (.npz written by flycompile, or .csv/.npz with a "
                                    ".motion.yaml sidecar or columns named like the DoFs), as replay's `motion`")
    leg: Optional[str] = Field(default=None, description="analyse one leg of a multi-leg model: a body-name prefix "
                               "such as 'LM' (flycompile.model.legs.select_leg), as replay's `leg`")
    motion_leg: Optional[str] = Field(default=None, description="leg prefix in the motion's DoF names when it was "
                                      "recorded for another leg (as replay's `motion_leg`)")
    columns: Optional[dict[str, str]] = Field(default=None, description="{file column: DoF} if the file needs a "
                                              "mapping; columns left out are matched to the DoFs by name")
    motion_options: dict[str, Any] = Field(
        default_factory=dict, description="options of the motion file's loader, as in its .motion.yaml sidecar: "
        "angle_unit ('rad'|'deg'), time_column, rate_hz, mask_column, nan ('error'|'mask'), missing, check_units")
    frames: Optional[Union[tuple[int, int], tuple[int, int, int]]] = Field(
        default=None, description="[start, stop) or [start, stop, step] frames of the motion to analyse (a window, "
        "or a frame stride for a long motion: [0, 9996, 2] analyses every second frame of a 20 s bout at 500 Hz); "
        "only those rows are read, with the file's own q̇, q̈ (each frame is analysed on its own, so a stride "
        "changes nothing at the frames kept)")
    derivatives: Literal["motion", "opensim"] = Field(
        default="motion", description="q̇, q̈ as the motion file has them ('motion') or recomputed as OpenSim's "
                                      "AnalyzeTool does ('opensim'), as replay's `derivatives`")
    armature: Optional[float] = Field(
        default=None, ge=0, description="override every DoF's armature, g·mm² (None: the spec's), as replay's "
        "`armature`: use the value the replay or fit ran with so the demand is the same")
    timestep: float = Field(default=1e-4, gt=0, description="timestep of the compiled MJCF, s (as replay's; inverse "
                            "dynamics is continuous-time, so it does not change the demand)")
    passive_muscle_forces: bool = Field(default=True, description="include the Hill core's passive fibre force in "
                                        "the muscles' force bounds (as replay's SO setting)")
    feasibility_tol: float = Field(default=1e-6, gt=0, description="a DoF carries a deficit on a frame when its "
                                   "reserve exceeds this fraction of the DoF's capacity scale S_j (SO's tolerance)")
    limit_margin_deg: float = Field(default=0.5, ge=0, description="rule 1: a DoF within this of a limit of its "
                                    "range (deg) is at the limit")
    spike_factor: float = Field(default=10.0, gt=1, description="rule 2: |q̈| above this multiple of the DoF's "
                                "median |q̈| over the motion is an acceleration spike")
    dominance: float = Field(default=0.5, gt=0, le=1, description="rules 2 and 6: the dynamic part (rule 2) or the "
                             "passive joint torque (rule 6) dominates when it is at least this share of |dynamic| + "
                             "|gravity| + |passive|")
    null_fraction: float = Field(default=0.02, ge=0, lt=1, description="rule 3: no muscle acts in a direction when "
                                 "the band's bound there is within this fraction of S_j of zero")
    compare_so: bool = Field(default=True, description="also run replay's static optimisation and compare its "
                             "infeasible frames with the LP's (they are the same problem)")
    lp_chunk: int = Field(default=250, ge=1, description="frames per batched LP (HiGHS)")
    plots: bool = Field(default=True, description="write PNG plots")
    progress: bool = Field(default=True, description="progress bars on stderr")

    @field_validator("motion_options")
    @classmethod
    def _known_motion_options(cls, v):
        for k in v:
            if k not in _MOTION_OPTIONS:
                raise ValueError(f"unknown motion option '{k}'. Valid options: {', '.join(_MOTION_OPTIONS)}")
        return v

    def rules(self) -> Rules:
        return Rules(feasibility_tol=self.feasibility_tol, limit_margin_deg=self.limit_margin_deg,
                     spike_factor=self.spike_factor, dominance=self.dominance, null_fraction=self.null_fraction)


class Capacity(Experiment):
    """Muscle capacity against the inverse-dynamics demand of a motion: per DoF, which frames are infeasible, by how
    much and why (muscles, passive joint properties or the reference motion)."""

    name = "capacity"
    Config = CapacityConfig
    needs = ("mjcf",)

    def _run(self, model, config: CapacityConfig, rng, outdir: Path) -> dict:
        from flycompile.experiments.replay import load_reference
        from flycompile.model.legs import select_leg
        from flycompile.model.passive import override_passive
        from flycompile.plugins import CompileOptions
        from flycompile.sim.mjmodel import mjmodel_for

        if config.leg:
            model = select_leg(model, config.leg)
        if not model.muscles:
            raise FlycompileError(f"capacity: model '{model.name}' has no muscles")
        model = override_passive(model, armature=config.armature)
        mo = load_reference(model, config)
        mj = mjmodel_for(model, SimSettings().actuation, options=CompileOptions(timestep=config.timestep))
        bars = []

        def progress(stage, total):
            if not config.progress:
                return None
            from tqdm import tqdm

            bars.append(tqdm(total=total, desc=f"capacity: {stage}", unit="frame", leave=False, mininterval=0.5))
            return bars[-1].update

        try:
            res = analyse(model, mo, mj, passive_muscle_forces=config.passive_muscle_forces, rules=config.rules(),
                          chunk=config.lp_chunk, progress=progress)
        finally:
            for b in bars:
                b.close()
        summary = _summary(res, mo)
        if config.compare_so:
            summary["static_optimization"] = _compare_so(model, mo, mj, res, config)
        _write_csv(outdir / "capacity.csv", res)
        if config.plots:
            _plots(outdir, res)
        return summary

    def _checks(self, summary: dict, config: CapacityConfig) -> list[Check]:
        """Hard: the demand's parts sum to the inverse dynamics; the LP's infeasible frames are SO's (when compared).
        Warnings: infeasible frames, DoFs whose deficit is mostly the reference motion's."""
        n = summary["motion"]["frames"]
        err, scale = summary["demand"]["sum_error_uNmm"], summary["demand"]["max_abs_demand_uNmm"]
        checks = [Check("demand parts sum to the inverse dynamics", err <= 1e-9 * max(scale, 1.0), err,
                        f"<= 1e-9 × {scale:.3g}", f"the parts miss the inverse dynamics by {err:.3g} µN·mm", hard=True)]
        so = summary.get("static_optimization")
        if so is not None:
            checks.append(Check("LP feasibility agrees with static optimisation", so["frames_disagreeing"] == 0,
                                so["frames_disagreeing"], 0, f"{so['frames_disagreeing']} frames are infeasible in "
                                "one and feasible in the other", hard=True))
        inf = summary["feasibility"]["infeasible_frames"]
        checks.append(Check("jointly feasible on every frame", inf == 0, inf, 0,
                            f"{inf} of {n} frames are infeasible with every activation in its bounds"))
        ref = [d for d, v in summary["dofs"].items() if v["main_cause"] and v["main_cause"].startswith("reference")]
        checks.append(Check("no DoF fails mainly because of the reference motion", not ref, ref or None, None,
                            "the deficit of " + ", ".join(ref) + " is mostly at joint limits or acceleration spikes "
                            "of the reference motion"))
        return checks

    def _headline(self, summary: dict, config: CapacityConfig) -> Headline:
        """Per DoF: frames with a deficit, worst deficit, share of the demand unmet, the main cause and the
        deficit's share by group; the feasible share and the scale margin."""
        n = summary["motion"]["frames"]
        cols = ["DoF", "frames with deficit", "worst deficit (µN·mm)", "demand unmet", "verdict", "muscles",
                "passive", "reference", "cause confirmed", "outside own band"]
        rows = []
        for d, v in summary["dofs"].items():
            g = v["deficit_share_by_group"]
            has = v["frames_with_deficit"] > 0
            rows.append([d, v["frames_with_deficit"], v["worst_deficit_uNmm"], v["share_of_demand_unmet"],
                         v["verdict"]] + [g[k] if has else None for k in GROUPS]
                        + [v["cause_confirmed_share"], v["frames_outside_own_band"]])
        f = summary["feasibility"]
        share = f"{100 * f['infeasible_share']:.0f} %"
        lines = [("jointly infeasible", f"{f['infeasible_frames']} of {n} frames ({share})"),
                 ("scale margin s_max (median, 10th percentile)", f"{f['scale_max_median']:.3g}, "
                                                                  f"{f['scale_max_p10']:.3g}"),
                 ("frames with a DoF at a joint limit", summary["motion"]["frames_at_joint_limit"])]
        for k, v in f["fixed_by_counterfactual"].items():
            lines.append((f"infeasible frames made feasible {k}", f"{v} of {f['infeasible_frames']}"))
        lines.append(("F_max factor an infeasible frame needs (median of 1/s_max)", f["strength_factor_needed_median"]))
        so = summary.get("static_optimization")
        if so is not None:
            lines.append(("static optimisation infeasible (replay's SO)", f"{so['infeasible_frames']} of {n}"))
        notes = ["Per-DoF deficits are the minimal reserve torques (weighted L1) that make each frame feasible; "
                 "'demand unmet' = Σ|reserve| / Σ|demand| per DoF (above 1 when the muscles' passive forces push "
                 "against a small demand). The columns muscles/passive/reference split each DoF's deficit by cause "
                 "(flycompile.analysis.capacity states the rules). 'outside own band': frames whose demand is "
                 "beyond the DoF's own capacity range (the per-DoF band, not jointly achievable). 'cause confirmed': "
                 "of the DoF's deficit frames whose cause has a counterfactual, the share on which the DoF's deficit "
                 "vanishes when that cause is removed (joint passive torque removed, muscle passive forces removed, q̈ "
                 "spikes replaced, or muscles twice as strong); a low share means the rule points at the largest part "
                 "of the demand, but removing it alone does not remove the deficit. 'Without joint stiffness' and "
                 "'without joint damping' remove one half of the joint passive torque each (they need not add up to "
                 "the whole's count) and confirm no cause of their own. In capacity.csv the feasible_* columns are "
                 "per DoF (1: that DoF has no deficit under the counterfactual); a frame counts as made feasible when "
                 "every DoF's row of it is 1. 'worst deficit' is signed: the direction of the missing torque."]
        return Headline("capacity: muscle capacity against the inverse-dynamics demand, per DoF", cols, rows, lines,
                        notes)


# ----------------------------------------------------------------------------- summary and files


def _summary(res, mo) -> dict:
    f = res.feasibility
    T = len(res.t)
    bad = ~f.feasible
    smax = f.scale_max[np.isfinite(f.scale_max)]
    return {
        "motion": {"source": str(mo.source), "frames": int(T), "duration_s": float(res.t[-1] - res.t[0]),
                   "rate_hz": mo.rate_hz, "frames_at_joint_limit": int(res.at_limit.any(axis=1).sum())},
        "demand": {"sum_error_uNmm": res.split.sum_error,
                   "max_abs_demand_uNmm": float(np.max(np.abs(res.split.demand), initial=0.0)),
                   "parts": list(PARTS),
                   "rms_by_part_uNmm": {p: {d: float(np.sqrt(np.mean(res.split.part(p)[:, j] ** 2)))
                                            for j, d in enumerate(res.dof_names)} for p in PARTS}},
        "feasibility": {"infeasible_frames": int(bad.sum()), "infeasible_share": float(bad.mean()) if T else 0.0,
                        "infeasible_frame_ranges": frame_ranges(bad),
                        "scale_max_median": float(np.median(smax)) if len(smax) else math.nan,
                        "scale_max_p10": float(np.percentile(smax, 10)) if len(smax) else math.nan,
                        "frames_without_scale": int(np.sum(~np.isfinite(f.scale_max))),
                        "frames_fixed_by_one_dof": int(np.isfinite(f.reserve_alone).any(axis=1).sum()),
                        "fixed_by_counterfactual": {k: int(np.sum(v.all(axis=1) & bad))
                                                    for k, v in res.counterfactual.items()},
                        # the F_max factor an infeasible frame would need along its demand's direction: 1 / s_max
                        "strength_factor_needed_median": _needed(f.scale_max[bad]),
                        "causes": list(CAUSES)},
        "dofs": res.verdicts,
        "timings_s": {k: float(v) for k, v in res.timings.items()},
    }


def _needed(smax) -> float | None:
    s = smax[np.isfinite(smax) & (smax > 0)]
    return float(np.median(1.0 / s)) if len(s) else None


def _compare_so(model, mo, mj, res, config) -> dict:
    from flycompile.sim.dynamics import inverse_dynamics
    from flycompile.sim.static_opt import static_optimization

    inv = inverse_dynamics(model, mo, mjmodel=mj)
    so = static_optimization(model, mo, inv, passive_muscle_forces=config.passive_muscle_forces)
    so_bad = np.zeros(len(mo.t), dtype=bool)
    so_bad[list(so.infeasible)] = True
    differ = so_bad != ~res.feasibility.feasible
    return {"infeasible_frames": int(so_bad.sum()), "frames_disagreeing": int(differ.sum()),
            "disagreeing_frame_ranges": frame_ranges(differ), "solver": so.solver}


def _write_csv(path: Path, res) -> None:
    f, s = res.feasibility, res.split
    T, D = s.demand.shape
    header = ["frame", "time_s", "dof", "q_rad", "qdd_rad_s2", *[f"{p}_uNmm" for p in PARTS], "demand_uNmm",
              "tau_min_uNmm", "tau_max_uNmm", "band_margin_uNmm", "reserve_uNmm", "reserve_alone_uNmm",
              "scale_max", "scale_min", "jointly_feasible", *[_cf_column(k) for k in res.counterfactual],
              "at_joint_limit", "cause"]
    cf = list(res.counterfactual.values())
    margin = np.minimum(res.tau_max - s.demand, s.demand - res.tau_min)
    rows = []
    for k in range(T):
        for j, d in enumerate(res.dof_names):
            rows.append([k, float(res.t[k]), d, float(res.q[k, j]), float(res.qdd[k, j]),
                         *[float(getattr(s, p)[k, j]) for p in PARTS], float(s.demand[k, j]), float(res.tau_min[k, j]),
                         float(res.tau_max[k, j]), float(margin[k, j]), float(f.reserve[k, j]),
                         float(f.reserve_alone[k, j]), float(f.scale_max[k]), float(f.scale_min[k]),
                         int(f.feasible[k]), *[int(c[k, j]) for c in cf], int(res.at_limit[k, j]), res.cause[k, j]])
    write_csv(path, header, rows)


_CF_COLUMNS = {"without joint passive torque": "feasible_without_joint_passive",
               "without muscle passive forces": "feasible_without_muscle_passive",
               "with q̈ spikes replaced": "feasible_with_qdd_despiked",
               "with muscles twice as strong": "feasible_with_strength_x2",
               "without joint stiffness": "feasible_without_joint_stiffness",
               "without joint damping": "feasible_without_joint_damping"}


def _cf_column(name: str) -> str:
    """A counterfactual's CSV column (ASCII)."""
    return _CF_COLUMNS[name]


def _plots(outdir: Path, res) -> None:
    plt = pyplot()
    t = res.t
    s, f = res.split, res.feasibility
    D = len(res.dof_names)
    half = 0.5 * (t[1] - t[0]) if len(t) > 1 else 0.0
    spans = frame_ranges(~f.feasible, cap=len(t))["ranges"]
    fig, axes = plt.subplots(D, 1, figsize=(9, 1.5 * D + 1), sharex=True, squeeze=False)
    for j, d in enumerate(res.dof_names):
        ax = axes[j, 0]
        for a, b in spans:
            ax.axvspan(t[a] - half, t[b] + half, color="0.88", lw=0)
        ax.fill_between(t, res.tau_min[:, j], res.tau_max[:, j], color="tab:blue", alpha=0.25, lw=0,
                        label="muscle capacity (per DoF)")
        ax.plot(t, s.demand[:, j], color="k", lw=1.0, label="demand")
        on = f.deficit[:, j]
        ax.plot(t[on], s.demand[on, j], "o", ms=2.5, color="tab:red", label="deficit on this DoF")
        v = res.verdicts[d]
        ax.text(0.995, 0.95, f"{v['frames_with_deficit']} frames, unmet {100 * v['share_of_demand_unmet']:.1f} %: "
                f"{v['verdict']}", ha="right", va="top", transform=ax.transAxes, fontsize=7)
        # the band can be 10-100x the demand: clip it to 3x the largest |demand|, never hiding the demand itself
        lim = max(float(np.max(np.abs(s.demand[:, j]), initial=0.0)), 1e-12) * 3.0
        lo = min(float(np.min(s.demand[:, j])), max(float(np.min(res.tau_min[:, j])), -lim))
        hi = max(float(np.max(s.demand[:, j])), min(float(np.max(res.tau_max[:, j])), lim))
        pad = 0.05 * (hi - lo) if hi > lo else 1e-12
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(d.replace("joint_", "") + "\n(µN·mm)", fontsize=7)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=6, loc="upper left", ncol=3)
    axes[-1, 0].set_xlabel("time (s)   [grey: jointly infeasible frames; y clipped to 3× the largest |demand|]")
    fig.tight_layout()
    save_png(fig, outdir / "capacity.png")
    # the demand split, RMS per part and DoF
    fig, ax = plt.subplots(figsize=(9, 3.5))
    w = 0.8 / len(PARTS)
    x = np.arange(D)
    for i, p in enumerate(PARTS):
        ax.bar(x + (i - (len(PARTS) - 1) / 2) * w, np.sqrt(np.mean(s.part(p) ** 2, axis=0)), w,
               label=("−passive (joint springs, dampers)" if p == "passive" else p))
    ax.bar(x, np.sqrt(np.mean(s.demand ** 2, axis=0)), 0.85, fill=False, edgecolor="k", lw=0.8, label="total demand")
    ax.set_xticks(x)
    ax.set_xticklabels([d.replace("joint_", "") for d in res.dof_names], fontsize=7, rotation=20)
    ax.set_ylabel("RMS over the motion (µN·mm)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_png(fig, outdir / "demand_split.png")
    fig, ax = plt.subplots(figsize=(9, 2.5))
    ax.semilogy(t, np.clip(f.scale_max, 1e-4, None), color="k", lw=0.8)
    ax.axhline(1.0, color="tab:red", lw=0.8, ls="--")
    ax.set_ylabel("scale margin s_max")
    ax.set_xlabel("time (s)   [s_max < 1: only that fraction of the demand is achievable along its direction]")
    fig.tight_layout()
    save_png(fig, outdir / "margin.png")
