"""The `ik` experiment: 3D keypoints of a leg → joint angles of the compiled model, by bounded least squares.

The plugin owns the configuration, the run and its files; the work is the :mod:`flycompile.ik` package
(``engines``: landmark kinematics; ``keypoints``; ``align``: the alignment below; ``solver``: the per-frame
least squares; ``solve``: a whole recording and its summary; ``plots``).

Keypoints ↔ model: the spec's ``landmarks`` say which body point each keypoint is (the
bundled foreleg: ThC, CTr, FTi, TiTa, Claw).  A keypoint named N of leg L is read from the
columns ``L_N_x, L_N_y, L_N_z`` (mm; ``keypoint_columns`` overrides the stem per landmark).

Alignment (recording frame → model world), in this order, per frame:

1. *Rotation.*  The recording is expressed in the axes of a model body (``frame``;
   ``"auto"`` = the parent body of the first moving joint, i.e. the thorax of a leg).  Pose
   estimates aligned to the NeuroMechFly template (Anipose/SeqIKPy, DeepFly3D) use the
   template's thorax axes (x anterior, y left, z dorsal), and FlyMimic's .osim thorax
   (welded to ground at rotation (−1.57, 0, 0), translation (0, 4, 0)) uses the same axes:
   the six coxa positions of NeuroMechFly v2 and of the .osim thorax agree to 0.8° (Kabsch).
   So world = R_world←frame · R_extra · p, where R_world←frame is the frame body's world
   rotation in the compiled model and R_extra is identity, a given ``rotation_xyz_deg``
   (body-fixed XYZ), or ``rotation="kabsch"``: the rotation that best maps the recording's
   points named in ``kabsch_points`` (e.g. the six thorax–coxa points, per-frame medians,
   centred) onto the given model-frame coordinates (Kabsch 1976; no scale; for the DeepFly3D
   walking recording it gives 16°, yet the plain thorax axes reproduce the FlyMimic clip's
   angle ranges better: data/motions/README.md).  A leg's own
   keypoints cannot determine this rotation: the thorax–coxa joint is a 3-DoF ball at the
   origin keypoint, so any rotation about it is absorbed by the ThC angles.
2. *Translation.*  The origin keypoint (``origin``, default: the first landmark) is moved
   onto the model's origin landmark, frame by frame.
3. *Scale* (``scale``): ``"none"``; ``"leg"``: one factor, model leg length / median
   recorded leg length (sum of landmark-to-landmark distances along the landmark order);
   ``"segment"``: each segment vector (landmark k → k+1) is scaled by model length /
   median recorded length of that segment and the chain rebuilt from the origin, so
   directions are kept and each segment has the model's length on average.  Segment
   lengths must be pose-independent in the model (landmarks at joint centres); otherwise
   ``"segment"`` is refused.

Solver: each frame minimises Σ_k w_k |x_k(q) − p_k|² + s² |q − q_prev|² + p² |q − q_default|²
over the free DoFs (``lock`` holds others at a value), within the joint ranges
(``bounds="model"``), ranges widened by ``relax_deg`` (``"relaxed"``), none, or per-DoF
``bounds_deg``.  The Jacobian is analytic: MuJoCo's ``mj_jacSite`` on the compiled MJCF's
landmark sites (``engine="numpy"``: revolute columns a × (x − anchor) from flycompile.kinematics).
The default ``solver="lm"`` is a projected Levenberg–Marquardt with an active set (same
optimum as scipy's trust-region reflective ``least_squares``, ``solver="trf"``, at ~2–3× the
speed).  Each bout's first frame is also started from ``restarts`` random poses in the bounds
and the best kept; later frames are warm-started from the previous one and restarted only
when the worst fitted residual exceeds ``restart_above_mm`` and either jumped by as much or
stayed that poor for ``restart_every`` frames.  ``smoothness`` s (mm/rad) weighs the
frame-to-frame change (0.01 mm/rad: a 0.1 rad change costs as much as a 1 µm residual);
``prior`` p (mm/rad, default 0) pulls towards the default pose.  Both only decide directions
the landmarks leave (nearly) undetermined, such as the bundled foreleg's: with a 3-DoF
coxa–trochanter the five keypoints leave exactly one direction free (a twist of the coxa
about the ThC–CTr line, undone by the CTr ball joint: the Jacobian has one zero singular
value at every pose).

Null space and acceleration (``null_space``, default ``"least_acceleration"``): the frame-by-frame
solution decides that free direction only by the small smoothness and prior terms, so it drifts
and jitters and inverse dynamics turns that into torque no keypoint asked for.  Each bout is
therefore solved once more as one path, from the frame-by-frame angles: the same objective summed
over the frames plus λ²|d²q/dt²|² (``acceleration_weight`` λ, mm·s²/rad; second differences), so
within the null space the path of least acceleration is chosen, and in the observed directions
the residuals stay within ~0.2 µm (median) of the frame-by-frame ones
(:mod:`flycompile.ik.nullspace` gives the reasoning and the numbers; ``summary.json``'s
``null_space`` the residual change of each bout).  ``"none"``: the frame-by-frame solution only.

Landmarks fitted (``landmarks``, default all, in chain order = body depth) and landmarks only
reported (the model's others that the recording has) are distinguished: e.g. the foreleg's
tarsus is one rigid chain, so a bending tarsus's claw keypoint is reported, not fitted.

A DoF is *at a limit* in a frame if it is within ``limit_tol_deg`` of a bound.  Bad frames in
the output (``mask``): missing keypoints; a DoF at a limit (``mask_at_limit``) when the worst
fitted residual also exceeds ``limit_mask_above_mm`` (default 0: any contact — the data
README's "a few frames sit exactly on IK bounds: mask them"); optionally any worst residual
above ``mask_above_mm``.  Frames at a limit are kept in the motion (they are the best pose
within the model's ranges) and counted per DoF and bound in ``summary.json`` (``limit_hits``),
in the headline and in each motion's provenance (``frames_at_limit``).

The motion of each bout is written with :mod:`flycompile.motion` (``interpolant``, default
quintic: the spline replay and every other motion loader use, so ``ik`` → ``replay`` gives the
accelerations replay's own spline would; pchip's qdd jumps at every 100 Hz sample, 1.5–2× the
quintic's RMS, and forward dynamics of a pchip motion diverged on the foreleg).  Between frames at
a bound the quintic can overshoot it; resampled samples beyond a bound (by more than
``limit_tol_deg``) are kept but flagged bad in the mask (not clipped: a clipped q would no longer
match the spline's qd and qdd), and counted per DoF with the largest excursion in the motion's
provenance (``beyond_bounds``) and in ``summary.json`` (``motions``).

Files: ``angles.csv`` (row, time, bout, q per DoF in rad, error per landmark in mm, at_limit,
valid), ``motion_bout<k>.npz``, ``angles.png`` (angles over time, limit contacts in red) and
the experiment's ``summary.json`` (residual median/p95/max per keypoint, limit hits per DoF,
ranges, alignment, frames per second); with the ``video`` setting ``ik.mp4``: the solved leg with the
aligned keypoints as spheres (:mod:`flycompile.viz.video`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import Field

from flycompile.errors import FlycompileError
from flycompile.experiments.base import Check, Experiment, ExperimentConfig, Headline
from flycompile.ik import solve as _solve
from flycompile.ik.align import Alignment, make_alignment, segment_lengths_model  # noqa: F401  (public names)
from flycompile.ik.engines import MujocoLandmarks, NumpyLandmarks, landmark_engine  # noqa: F401
from flycompile.ik.keypoints import AXES, default_landmark_order, read_keypoints  # noqa: F401
from flycompile.ik.plots import plot_angles
from flycompile.ik.result import IKResult
from flycompile.ik.settings import Bout, IKSettings  # noqa: F401
from flycompile.ik.solve import bout_motion, summarize
from flycompile.ik.solver import IKSolver  # noqa: F401
from flycompile.results.tables import write_csv
from flycompile.viz.video import VIDEO_DESCRIPTION, VideoSetting


class IKConfig(IKSettings, ExperimentConfig):
    """The solve's settings (:class:`flycompile.ik.settings.IKSettings`) and what the experiment writes."""

    plot: bool = Field(default=True, description="write angles.png (angles over time, limit contacts in red)")
    progress: bool = Field(default=True, description="a progress bar on stderr over the frames solved, with the "
                                                     "time left")
    video: VideoSetting = Field(default=False, description=VIDEO_DESCRIPTION)


class InverseKinematics(Experiment):
    """3D keypoints → joint angles (bounded least squares on the model's landmarks, MuJoCo Jacobians)."""

    name = "ik"
    Config = IKConfig
    needs = ("mjcf",)

    def _run(self, model, config: IKConfig, rng, outdir: Path) -> dict:
        if config.video:
            from flycompile.viz.video import require_video_support

            require_video_support()  # before the work, not after it
        res = solve_ik(model, config, rng=rng)
        summary = write_results(model, config, res, outdir)
        if config.video:
            summary["video"] = ik_video(model, res, outdir / "ik.mp4", config.video, progress=config.progress)
        return summary

    def _checks(self, summary: dict, config) -> list[Check]:
        """Verdicts on the solve: hard when no frame was solved or no residual is finite, or when nearly every
        frame sits at a joint limit (the wrong leg's keypoints, or a recording in the wrong frame); warnings when
        many frames hit a limit or a landmark's 95th-percentile residual exceeds 0.05 mm."""
        n = summary["frames_solved"]
        hits = summary["frames_with_a_limit_hit"]
        finite = {k: v["p95"] for k, v in summary["residual_mm"].items() if v["p95"] is not None}
        share = hits / n if n else 1.0
        poor = {k: round(v, 4) for k, v in finite.items() if k in summary["landmarks_fitted"] and v > 0.05}
        return [
            Check("frames solved with finite residuals", n > 0 and bool(finite), n, "> 0",
                  f"{n} frames solved, {len(finite)} landmarks with a finite residual", hard=True),
            Check("frames off the joint limits", share <= 0.9, round(share, 4), "<= 0.9",
                  f"{hits} of {n} solved frames have a DoF at a joint limit: the keypoints may be another leg's "
                  "(--set leg=...), or in another frame (--set frame=..., rotation=...)", hard=True),
            Check("few frames at a joint limit", share <= 0.1, round(share, 4), "<= 0.1",
                  f"{hits} of {n} solved frames have a DoF at a joint limit"),
            Check("landmark residuals (p95) <= 0.05 mm", not poor, poor or None, 0.05,
                  "95th-percentile residual above 0.05 mm on " + ", ".join(f"{k} ({v} mm)" for k, v in poor.items())),
        ]

    def _headline(self, summary: dict, config) -> Headline:
        """Residual per landmark (median, p95, max, mm); frames solved, masked (missing keypoints), at a joint limit."""
        fitted = set(summary["landmarks_fitted"])
        rows = [[k, "fitted" if k in fitted else "reported only", v["median"], v["p95"], v["max"]]
                for k, v in summary["residual_mm"].items()]
        n, hits = summary["frames_solved"], summary["frames_with_a_limit_hit"]
        limits = summary.get("limit_hits") or {}
        worst = max(limits.items(), key=lambda kv: kv[1]["lower_frames"] + kv[1]["upper_frames"], default=None)
        lines = [("frames solved", n),
                 ("frames masked (keypoints missing)", summary.get("frames_missing_keypoints")),
                 ("frames with a DoF at a joint limit", f"{hits} of {n} ({100 * hits / max(n, 1):.0f} %)")]
        if worst and worst[1]["lower_frames"] + worst[1]["upper_frames"]:
            lines.append(("DoF most often at a limit", f"{worst[0]}: {worst[1]['lower_frames']} frames at the lower, "
                          f"{worst[1]['upper_frames']} at the upper"))
            lines.append(("frames at the lower/upper bound per DoF", ", ".join(
                f"{d} {v['lower_frames']}/{v['upper_frames']}" for d, v in limits.items()
                if v["lower_frames"] + v["upper_frames"])))
        flagged = sum(v.get("beyond_bounds_flagged", 0) for v in (summary.get("motions") or {}).values())
        if flagged:
            lines.append(("motion samples beyond a bound (interpolant overshoot; flagged bad)", flagged))
        bad = summary.get("bad_frames") or {}
        if bad:
            lines.append(("frames flagged bad in the motion's mask", f"{bad.get('total')} (missing keypoints "
                          f"{bad.get('missing_keypoints')}, at a limit {bad.get('at_limit')}, residual "
                          f"{bad.get('residual')})"))
        return Headline("ik: residual per landmark (mm)", ["landmark", "use", "median", "p95", "max"], rows, lines)


def solve_ik(model, config: IKConfig | dict, *, rng=None, kin=None) -> IKResult:
    """Solve a recording (:func:`flycompile.ik.solve.solve_ik`) with the experiment's settings; returns an
    :class:`~flycompile.ik.result.IKResult` (no files).  Usable without the experiment bookkeeping."""
    cfg = config if isinstance(config, IKConfig) else IKConfig.model_validate(config)
    return _solve.solve_ik(model, cfg, rng=rng, kin=kin, progress=cfg.progress)


def ik_video(model, res: IKResult, path: Path, setting, *, progress: bool = True) -> dict:
    """MP4 of the solved frames with the aligned keypoints (the IK targets) as reference spheres."""
    from flycompile.viz.video import video_settings, write_video

    keep = res.selected & np.all(np.isfinite(res.q), axis=1)
    if not keep.any():
        raise FlycompileError("ik: video: no frame was solved")
    return write_video(path, model, res.t[keep], res.q[keep], reference_points=res.targets[keep],
                       point_labels=res.landmarks, settings=video_settings(setting, reference="keypoints", progress=progress),
                       title=f"{model.name}: IK of {Path(res.config.keypoints).name}")



def write_results(model, cfg: IKConfig, res: IKResult, outdir: Path) -> dict:
    """angles.csv, motion_bout<k>.npz, angles.png; returns the summary numbers."""
    from flycompile.motion.formats import save_motion

    outdir = Path(outdir)
    dofs, lms = res.dofs, res.landmarks
    bout_of = np.zeros(len(res.t), dtype=int)
    for k, (a, b) in enumerate(res.bouts):
        bout_of[a:b] = k + 1
    header = ["row", "time_s", "bout"] + [f"q_{d}" for d in dofs] + [f"err_{n}_mm" for n in lms] + ["at_limit", "valid"]
    hits = np.any(res.at_lower | res.at_upper, axis=1)
    write_csv(outdir / "angles.csv", header,
              ([int(i), float(res.t[i]), int(bout_of[i]), *res.q[i].tolist(), *res.errors_mm[i].tolist(),
                1 if hits[i] else 0, 1 if res.valid[i] else 0] for i in np.flatnonzero(res.selected)))
    motions, beyond = [], {}
    for k in range(len(res.bouts)):
        m = bout_motion(res, k, model, cfg.resample_hz)
        p = save_motion(m, outdir / f"motion_bout{k + 1}.npz")
        motions.append(p.name)
        beyond[p.name] = {"samples": m.n_frames, "bad_samples": int((~m.mask).sum()),
                          "beyond_bounds_flagged": m.provenance.get("beyond_bounds_samples_flagged", 0),
                          "beyond_bounds": m.provenance.get("beyond_bounds", {})}
    summary = summarize(res)
    summary["motions"] = beyond
    summary["files"] = ["angles.csv"] + motions
    if cfg.plot:
        plot_angles(res, outdir / "angles.png", title=f"{model.name}: IK of {Path(cfg.keypoints).name}")
        summary["files"].append("angles.png")
    return summary
