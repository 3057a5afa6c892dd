"""The `ik` experiment: 3D keypoints of a leg → joint angles of the compiled model, by bounded least squares.

Owns keypoint reading, the alignment of a recording to the model, the per-frame solver and
the report (residuals per keypoint, joint-limit hits, a plot of the angles over time).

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

Landmarks fitted (``landmarks``, default all, in chain order = body depth) and landmarks only
reported (the model's others that the recording has) are distinguished: e.g. the foreleg's
tarsus is one rigid chain, so a bending tarsus's claw keypoint is reported, not fitted.

A DoF is *at a limit* in a frame if it is within ``limit_tol_deg`` of a bound.  Bad frames in
the output (``mask``): missing keypoints; a DoF at a limit (``mask_at_limit``) when the worst
fitted residual also exceeds ``limit_mask_above_mm`` (default 0: any contact — the data
README's "a few frames sit exactly on IK bounds: mask them"); optionally any worst residual
above ``mask_above_mm``.  The motion of each bout is written with :mod:`flycompile.motion`
(``interpolant``, default pchip: resampled angles stay within the bounds).

Files: ``angles.csv`` (row, time, bout, q per DoF in rad, error per landmark in mm, at_limit,
valid), ``motion_bout<k>.npz``, ``angles.png`` (angles over time, limit contacts in red) and
the experiment's ``summary.json`` (residual median/p95/max per keypoint, limit hits per DoF,
ranges, alignment, frames per second); with the ``video`` setting ``ik.mp4``: the solved leg with the
aligned keypoints as spheres (:mod:`flycompile.viz.video`).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Literal, Optional, Union

import numpy as np
from pydantic import Field

from flycompile.errors import FlycompileError, suggest
from flycompile.experiments.base import Experiment, ExperimentConfig
from flycompile.io import atomic_write_text
from flycompile.viz.video import VIDEO_DESCRIPTION, VideoSetting

AXES = ("x", "y", "z")


# ----------------------------------------------------------------------------- kinematics engines


class MujocoLandmarks:
    """Landmark positions and Jacobians of the compiled MJCF (one MjData, not thread-safe)."""

    engine = "mujoco"

    def __init__(self, model, landmarks, mjmodel=None):
        import mujoco

        from flycompile.sim.mjmodel import dof_indices, mjmodel_for, qpos_indices, site_ids

        self.model = model
        self.landmarks = tuple(landmarks)
        self.m = mjmodel_for(model, "kinematics") if mjmodel is None else mjmodel
        self.d = mujoco.MjData(self.m)
        self.qadr = np.array(qpos_indices(self.m, model.dof_names))
        self.vadr = np.array(dof_indices(self.m, model.dof_names))
        self.sites = site_ids(self.m, self.landmarks)
        self._jac = np.zeros((3, self.m.nv))
        self._mj = mujoco

    def positions(self, q) -> np.ndarray:
        """(L, 3) world positions (mm) at full coordinates q (model DoF order)."""
        self.d.qpos[self.qadr] = q
        self._mj.mj_kinematics(self.m, self.d)
        return self.d.site_xpos[self.sites].copy()

    def positions_jacobian(self, q):
        """(L, 3) positions and (3L, n_dof) Jacobian d x / d q (model DoF order)."""
        mj = self._mj
        self.d.qpos[self.qadr] = q
        mj.mj_kinematics(self.m, self.d)
        mj.mj_comPos(self.m, self.d)  # mj_jac reads cdof and subtree_com
        L = len(self.sites)
        J = np.empty((3 * L, len(self.qadr)))
        for k, s in enumerate(self.sites):
            mj.mj_jacSite(self.m, self.d, self._jac, None, s)
            J[3 * k:3 * k + 3] = self._jac[:, self.vadr]
        return self.d.site_xpos[self.sites].copy(), J

    def body_rotation(self, body: str, q) -> np.ndarray:
        from flycompile.sim.mjmodel import body_ids

        self.positions(q)
        return self.d.xmat[body_ids(self.m, [body])[0]].reshape(3, 3).copy()


class NumpyLandmarks:
    """The same from flycompile.kinematics (numpy FK; revolute Jacobian columns a × (x − anchor))."""

    engine = "numpy"

    def __init__(self, model, landmarks):
        from flycompile.model import kinematics as K

        self.model = model
        self.K = K
        by_name = {lm.name: lm for lm in model.landmarks}
        self.landmarks = tuple(landmarks)
        self.lms = [by_name[n] for n in self.landmarks]
        # ancestors of each body (to know which DoFs move a landmark)
        self.ancestors: dict[str, set] = {}
        for b in model.bodies:  # parents first
            self.ancestors[b.name] = {b.name} | self.ancestors.get(b.parent, set())

    def positions(self, q) -> np.ndarray:
        Ts = self.K.body_transforms(self.model, q)
        return np.array([self.K.point_world(Ts, lm.body, lm.pos) for lm in self.lms])

    def positions_jacobian(self, q):
        K = self.K
        q = np.asarray(q, dtype=float)
        Ts = {"ground": np.eye(4)}
        axes = []  # (world axis, anchor, child body) per DoF
        k = 0
        for j in self.model.joints:
            T = Ts[j.parent] @ K.pose_matrix(j.parent_frame)
            for d in j.dofs:
                axes.append((T[:3, :3] @ np.asarray(d.axis), T[:3, 3].copy(), j.child))
                T = T @ K.transform(K.axis_angle_matrix(d.axis, q[k]), (0, 0, 0))
                k += 1
            Ts[j.child] = T @ K.inv_transform(K.pose_matrix(j.child_frame))
        X = np.array([K.point_world(Ts, lm.body, lm.pos) for lm in self.lms])
        J = np.zeros((3 * len(self.lms), len(axes)))
        for i, lm in enumerate(self.lms):
            anc = self.ancestors[lm.body]
            for c, (a, o, child) in enumerate(axes):
                if child in anc:
                    J[3 * i:3 * i + 3, c] = np.cross(a, X[i] - o)
        return X, J

    def body_rotation(self, body: str, q) -> np.ndarray:
        return self.K.body_transforms(self.model, q)[body][:3, :3].copy()


def landmark_engine(model, landmarks, engine: str = "mujoco"):
    if engine == "mujoco":
        return MujocoLandmarks(model, landmarks)
    if engine == "numpy":
        return NumpyLandmarks(model, landmarks)
    raise FlycompileError(f"unknown IK engine '{engine}'. Valid engines: mujoco, numpy")


# ----------------------------------------------------------------------------- keypoints


def read_keypoints(path, landmarks, *, leg: str = "", keypoint_columns: Optional[dict] = None,
                   time_column: Optional[str] = "time_s", rate_hz: Optional[float] = None):
    """(t (T,) s, P (T, L, 3) mm, valid (T,) bool) from a keypoint CSV/NPZ; NaN keypoints make a frame invalid."""
    from flycompile.motion.core import MotionError, Table, _check_time, read_table

    table = path if isinstance(path, Table) else read_table(path)
    path = table.path
    keypoint_columns = keypoint_columns or {}
    P = np.empty((len(table.data), len(landmarks), 3))
    for i, n in enumerate(landmarks):
        stem = keypoint_columns.get(n, f"{leg}_{n}" if leg else n)
        for a, ax in enumerate(AXES):
            what = f"keypoint '{n}' (landmark of the model" + ("" if leg else "; set leg, e.g. 'LF', if the "
                                                                  "columns carry a leg prefix") + ")"
            P[:, i, a] = table.require(f"{stem}_{ax}", what)
    if rate_hz is not None:
        if not rate_hz > 0:
            raise MotionError(f"{path}: rate_hz must be > 0, got {rate_hz!r}")
        t = np.arange(len(table.data)) / float(rate_hz)
    else:
        t = table.require(time_column, "the time column").copy()
        _check_time(table, t, time_column)
    valid = np.all(np.isfinite(P), axis=(1, 2))
    return t, P, valid


def _kabsch(A, B) -> np.ndarray:
    """Rotation R minimising Σ|R a_i − b_i|² for centred point sets (Kabsch 1976; det(R) = +1)."""
    a = A - A.mean(0)
    b = B - B.mean(0)
    U, _, Vt = np.linalg.svd(b.T @ a)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    return U @ D @ Vt


def _angle_deg(R) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


# ----------------------------------------------------------------------------- configuration


Bout = tuple[int, int]


class IKConfig(ExperimentConfig):
    keypoints: str = Field(description="keypoint file (CSV or NPZ): columns <leg>_<landmark>_{x,y,z} in mm")
    leg: str = Field(default="", description="column prefix of the leg, e.g. 'LF' (columns LF_ThC_x, ...)")
    landmarks: Optional[list[str]] = Field(default=None, description="landmarks to fit, in chain order "
                                           "(default: all of the model's, in spec order)")
    keypoint_columns: dict[str, str] = Field(default_factory=dict, description="landmark -> column stem override")
    time_column: Optional[str] = Field(default="time_s", description="time column (s); ignored if rate_hz is set")
    rate_hz: Optional[float] = Field(default=None, gt=0, description="recording rate (Hz) if there is no time column")
    frames: Optional[list[Bout]] = Field(default=None, description="bouts as [start, stop) row ranges (default: all rows)")
    frame: str = Field(default="auto", description="model body whose axes the recording uses ('auto': the parent "
                       "of the first moving joint; 'ground': the world)")
    rotation: Literal["frame", "kabsch"] = Field(default="frame", description="'frame': the body axes (times "
                                                  "rotation_xyz_deg); 'kabsch': fit from kabsch_points")
    rotation_xyz_deg: tuple[float, float, float] = Field(default=(0.0, 0.0, 0.0),
                                                        description="extra recording->frame rotation (body-fixed XYZ, deg)")
    kabsch_points: dict[str, tuple[float, float, float]] = Field(
        default_factory=dict, description="column stem -> the point in the frame body (mm), for rotation='kabsch'")
    origin: Optional[str] = Field(default=None, description="landmark put onto its model position (default: the first)")
    scale: Literal["none", "leg", "segment"] = Field(default="segment", description="scaling of the recording")
    bounds: Literal["model", "relaxed", "none"] = Field(default="model", description="joint bounds of the solve")
    relax_deg: float = Field(default=90.0, ge=0, description="widening of each range for bounds='relaxed' (deg)")
    bounds_deg: dict[str, tuple[float, float]] = Field(default_factory=dict,
                                                       description="per-DoF [min, max] (deg) overriding `bounds`")
    lock: dict[str, Union[float, Literal["default"]]] = Field(default_factory=dict,
                                                              description="DoFs held fixed: value in rad or 'default'")
    weights: dict[str, float] = Field(default_factory=dict, description="landmark -> weight (default 1)")
    smoothness: float = Field(default=0.01, ge=0, description="weight of the frame-to-frame change (mm/rad)")
    prior: float = Field(default=0.0, ge=0, description="weight of the deviation from the default pose (mm/rad)")
    restarts: int = Field(default=8, ge=0, description="random starts for the first frame of each bout")
    restart_above_mm: float = Field(default=0.05, gt=0, description="also restart a frame whose worst fitted "
                                    "residual exceeds this (mm) and grew by as much, or stayed so restart_every frames")
    restart_every: int = Field(default=10, ge=1, description="frames between restarts while the fit stays poor")
    max_nfev: int = Field(default=100, ge=1)
    tol: float = Field(default=1e-10, gt=0, description="convergence tolerance: relative step and cost decrease")
    limit_tol_deg: float = Field(default=0.01, ge=0, description="a DoF within this of a bound is at its limit (deg)")
    mask_at_limit: bool = Field(default=True, description="flag frames with a DoF at a limit as bad")
    limit_mask_above_mm: float = Field(default=0.0, ge=0, description="... only if the frame's worst fitted "
                                       "residual also exceeds this (mm; 0: any limit contact)")
    mask_above_mm: Optional[float] = Field(default=None, gt=0, description="flag frames whose worst fitted "
                                           "residual exceeds this (mm) as bad")
    engine: Literal["mujoco", "numpy"] = "mujoco"
    solver: Literal["lm", "trf"] = Field(default="lm", description="'lm': projected Levenberg-Marquardt (fast); "
                                         "'trf': scipy.optimize.least_squares trust-region reflective")
    resample_hz: Optional[float] = Field(default=None, gt=0, description="write each bout's motion at this rate "
                                         "(default: the recording's)")
    interpolant: Literal["quintic", "cubic", "pchip"] = Field(
        default="pchip", description="interpolant of the output motion (flycompile.motion.smooth_motion); pchip "
        "keeps resampled angles within the bounds")
    plot: bool = True
    video: VideoSetting = Field(default=False, description=VIDEO_DESCRIPTION)


# ----------------------------------------------------------------------------- alignment


class Alignment:
    """Recording → model world: targets = origin_model + S(R · (p − p_origin))."""

    def __init__(self, rotation, origin_index, origin_model, scale_mode, scales, info):
        self.rotation = np.asarray(rotation, dtype=float)
        self.origin_index = origin_index
        self.origin_model = np.asarray(origin_model, dtype=float)
        self.scale_mode = scale_mode
        self.scales = np.asarray(scales, dtype=float)
        self.info = info

    def apply(self, P) -> np.ndarray:
        P = np.asarray(P, dtype=float)
        rel = P - P[:, self.origin_index:self.origin_index + 1]
        rel = rel @ self.rotation.T
        if self.scale_mode == "leg":
            rel = rel * self.scales[0]
        elif self.scale_mode == "segment":
            o = self.origin_index
            seg = np.diff(rel, axis=1) * self.scales[None, :, None]
            # rebuild the chain outwards from the origin keypoint
            out = np.zeros_like(rel)
            for k in range(o + 1, rel.shape[1]):
                out[:, k] = out[:, k - 1] + seg[:, k - 1]
            for k in range(o - 1, -1, -1):
                out[:, k] = out[:, k + 1] - seg[:, k]
            rel = out
        return rel + self.origin_model


def segment_lengths_model(kin, model, n_check: int = 4, rng=None) -> tuple[np.ndarray, float]:
    """Model distances between consecutive landmarks at the default pose, and by how much (mm) they change
    over `n_check` random poses in the ranges (0 for landmarks at joint centres)."""
    q0 = model.default_q()
    X0 = kin.positions(q0)
    L0 = np.linalg.norm(np.diff(X0, axis=0), axis=1)
    rng = np.random.default_rng(0) if rng is None else rng
    lo, hi = model.q_range().T if len(q0) else (np.zeros(0), np.zeros(0))
    worst = 0.0
    for _ in range(n_check):
        X = kin.positions(rng.uniform(lo, hi))
        worst = max(worst, float(np.max(np.abs(np.linalg.norm(np.diff(X, axis=0), axis=1) - L0), initial=0.0)))
    return L0, worst


def make_alignment(cfg: IKConfig, model, kin, landmarks, P, valid, table) -> Alignment:
    """The Alignment for a recording P (T, L, 3) read from `table`, from the config (see the module docstring)."""
    from flycompile.model.kinematics import euler_xyz_matrix

    q0 = model.default_q()
    X0 = kin.positions(q0)
    origin = cfg.origin or landmarks[0]
    if origin not in landmarks:
        raise FlycompileError(f"ik: origin {suggest(origin, landmarks, 'landmark')}")
    o = landmarks.index(origin)
    lo, hi = model.q_range().T
    moved = np.abs(kin.positions(np.random.default_rng(2).uniform(lo, hi))[o] - X0[o]).max()
    if moved > 1e-9:
        raise FlycompileError(f"ik: the origin landmark '{origin}' moves with the joint angles (by {moved:.3g} mm); "
                              "choose one on a body fixed to ground or at the centre of the first joint")
    # frame body
    frame = cfg.frame
    if frame == "auto":
        moving = [j for j in model.joints if j.dofs]
        frame = moving[0].parent if moving else "ground"
    if frame in ("ground", "world"):
        R_frame = np.eye(3)
    else:
        if frame not in {b.name for b in model.bodies}:
            raise FlycompileError(f"ik: frame {suggest(frame, [b.name for b in model.bodies], 'body')}")
        R_frame = kin.body_rotation(frame, q0)
        rng = np.random.default_rng(1)
        R_other = kin.body_rotation(frame, rng.uniform(lo, hi))
        if np.max(np.abs(R_other - R_frame)) > 1e-9:
            raise FlycompileError(f"ik: frame body '{frame}' moves with the joint angles; choose a body fixed to ground")
    info = {"frame": frame, "origin": origin}
    R_extra = euler_xyz_matrix(np.radians(cfg.rotation_xyz_deg))
    if cfg.rotation == "kabsch":
        if len(cfg.kabsch_points) < 3:
            raise FlycompileError("ik: rotation='kabsch' needs at least 3 kabsch_points (column stem -> [x, y, z] "
                                  f"in the '{frame}' body, mm)")
        A, B = [], []
        for stem, pt in sorted(cfg.kabsch_points.items()):
            cols = [table.require(f"{stem}_{ax}", "kabsch_points") for ax in AXES]
            A.append(np.nanmedian(np.stack(cols, axis=1), axis=0))
            B.append(pt)
        A, B = np.array(A), np.array(B, dtype=float)
        R_extra = _kabsch(A, B)
        resid = (A - A.mean(0)) @ R_extra.T - (B - B.mean(0))
        info["kabsch"] = {"points": sorted(cfg.kabsch_points), "rotation_deg": _angle_deg(R_extra),
                          "rms_mm": float(np.sqrt(np.mean(np.sum(resid ** 2, axis=1)))),
                          "rms_mm_without_rotation": float(np.sqrt(np.mean(np.sum(
                              ((A - A.mean(0)) - (B - B.mean(0))) ** 2, axis=1))))}
    R = R_frame @ R_extra
    info["rotation_recording_to_world"] = R.tolist()
    info["rotation_recording_to_frame_deg"] = _angle_deg(R_extra)
    # scale
    rel = (P[valid] - P[valid][:, o:o + 1])
    rec_len = np.median(np.linalg.norm(np.diff(rel, axis=1), axis=2), axis=0) if len(rel) else np.ones(len(landmarks) - 1)
    L_model, var = segment_lengths_model(kin, model)
    info["segment_lengths_model_mm"] = dict(zip([f"{a}-{b}" for a, b in zip(landmarks, landmarks[1:])], L_model.tolist()))
    info["segment_lengths_recording_mm"] = dict(zip(info["segment_lengths_model_mm"], rec_len.tolist()))
    if cfg.scale == "none":
        scales = np.ones(1)
    elif cfg.scale == "leg":
        scales = np.array([L_model.sum() / rec_len.sum()])
    else:
        if var > 1e-6:
            raise FlycompileError(f"ik: scale='segment' needs pose-independent distances between consecutive landmarks "
                                  f"(landmarks at joint centres); in '{model.name}' they change by up to {var:.3g} mm. "
                                  "Use scale='leg' or 'none'")
        scales = L_model / rec_len
    info["scale"] = cfg.scale
    info["scales"] = scales.tolist()
    return Alignment(R, o, X0[o], cfg.scale, scales, info)


# ----------------------------------------------------------------------------- the solver


class IKSolver:
    """Bounded least squares on landmark positions, one frame at a time, warm-started, with a smoothness term."""

    def __init__(self, kin, model, *, free, q_fixed, lo, hi, weights, smoothness: float, rng, prior: float = 0.0,
                 restarts: int = 8, restart_above_mm: float = 0.05, max_nfev: int = 100, tol: float = 1e-12,
                 method: str = "lm", restart_every: int = 10):
        self.kin, self.model = kin, model
        self.free = np.asarray(free, dtype=int)
        self.q_fixed = np.asarray(q_fixed, dtype=float)
        self.lo, self.hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self.w = np.sqrt(np.repeat(np.asarray(weights, dtype=float), 3))
        self.fitted = np.asarray(weights, dtype=float) > 0
        self.s = float(smoothness)
        self.p = float(prior)
        self.x_default = np.asarray(model.default_q(), dtype=float)[self.free]
        self.rng = rng
        self.restarts, self.restart_above = int(restarts), float(restart_above_mm)
        self.restart_every = max(int(restart_every), 1)
        self.max_nfev, self.tol = int(max_nfev), float(tol)
        if method not in ("lm", "trf"):
            raise FlycompileError(f"ik: unknown solver '{method}'. Valid solvers: lm, trf")
        self.method = method
        self.nfev = 0
        self.n_restarted = 0

    def full(self, x) -> np.ndarray:
        q = self.q_fixed.copy()
        q[self.free] = x
        return q

    def _problem(self, target, x_prev):
        flat = np.asarray(target, dtype=float).ravel()
        cache = {}

        def eval_(x):
            key = x.tobytes()
            if key not in cache:
                cache.clear()
                X, J = self.kin.positions_jacobian(self.full(x))
                cache[key] = (X, J[:, self.free])
            return cache[key]

        def fun(x):
            X, _ = eval_(x)
            r = self.w * (X.ravel() - flat)
            if x_prev is not None and self.s > 0:
                r = np.concatenate([r, self.s * (x - x_prev)])
            if self.p > 0:
                r = np.concatenate([r, self.p * (x - self.x_default)])
            return r

        def jac(x):
            _, J = eval_(x)
            J = self.w[:, None] * J
            if x_prev is not None and self.s > 0:
                J = np.vstack([J, self.s * np.eye(len(x))])
            if self.p > 0:
                J = np.vstack([J, self.p * np.eye(len(x))])
            return J

        return fun, jac

    def _clip(self, x):
        # least_squares needs a strictly feasible start for 'trf'; stay a hair inside finite bounds
        span = np.where(np.isfinite(self.hi - self.lo), self.hi - self.lo, 1.0)
        eps = 1e-10 * span
        return np.clip(x, self.lo + eps, self.hi - eps)

    def solve_frame(self, target, x0, x_prev=None):
        """(x, cost) for one frame; cost = ½ Σ residual² as scipy's."""
        fun, jac = self._problem(target, x_prev)
        if self.method == "lm":
            return self._lm_box(fun, jac, x0)
        from scipy.optimize import least_squares

        r = least_squares(fun, self._clip(x0), jac=jac, bounds=(self.lo, self.hi), method="trf",
                          ftol=self.tol, xtol=self.tol, gtol=self.tol, max_nfev=self.max_nfev, x_scale=1.0)
        self.nfev += r.nfev
        return r.x, float(r.cost)

    def _lm_box(self, fun, jac, x0):
        """Projected Levenberg–Marquardt with an active set (Marquardt 1963 scaling; Kanzow et al. 2004).

        Each iteration solves (JᵀJ + μ·diag(JᵀJ) + μ·1e-12) δ = −Jᵀr over the DoFs not held at a
        bound by the gradient, projects x + δ onto the box, and accepts the step if the cost falls
        (then μ /= 3) or rejects it (μ *= 4).  Stops when the step or the relative cost decrease is
        below `tol`, or after `max_nfev` evaluations.  Same optimum as scipy's 'trf' at a fraction
        of its per-call overhead (benchmarks/bench_ik.py).
        """
        lo, hi, tol = self.lo, self.hi, self.tol
        x = np.clip(np.asarray(x0, dtype=float), lo, hi)
        r = fun(x)
        J = jac(x)
        cost = 0.5 * float(r @ r)
        nfev, mu = 1, 1e-3
        while nfev < self.max_nfev:
            g = J.T @ r
            held = ((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0))
            f = ~held
            if not f.any():
                break
            H = J[:, f].T @ J[:, f]
            dH = np.diag(H).copy()
            improved = False
            while nfev < self.max_nfev:
                A = H + np.diag(mu * dH + mu * 1e-12 + 1e-300)
                try:
                    step = np.linalg.solve(A, -g[f])
                except np.linalg.LinAlgError:
                    mu *= 4.0
                    continue
                xn = x.copy()
                xn[f] += step
                xn = np.clip(xn, lo, hi)
                rn = fun(xn)
                nfev += 1
                cn = 0.5 * float(rn @ rn)
                if cn <= cost:
                    dx = float(np.max(np.abs(xn - x)))
                    dc = cost - cn
                    x, r, cost = xn, rn, cn
                    J = jac(x)
                    mu = max(mu / 3.0, 1e-12)
                    improved = True
                    if dx <= tol * (1.0 + float(np.max(np.abs(x)))) or dc <= tol * cost:
                        self.nfev += nfev
                        return x, cost
                    break
                mu *= 4.0
                if mu > 1e12:
                    break
            if not improved:
                break
        self.nfev += nfev
        return x, cost

    def landmark_errors(self, x, target) -> np.ndarray:
        return np.linalg.norm(self.kin.positions(self.full(x)) - target, axis=1)

    def solve_bout(self, targets, valid, x_start):
        """q (T, n_dof) and per-landmark errors (T, L) in mm; invalid frames are NaN."""
        T, L = targets.shape[:2]
        Q = np.full((T, len(self.q_fixed)), np.nan)
        E = np.full((T, L), np.nan)
        x_prev = None
        prev_err, since = 0.0, 0
        for i in range(T):
            if not valid[i]:
                continue
            starts = [x_start if x_prev is None else x_prev]
            x, cost = self.solve_frame(targets[i], starts[0], x_prev)
            err = self.landmark_errors(x, targets[i])
            fit_err = err[self.fitted].max() if self.fitted.any() else 0.0
            since += 1
            # restart from random poses: at the start of a bout, and when the fit is poor and either got worse
            # by more than the threshold (a lost branch) or has stayed poor for `restart_every` frames (a
            # branch that was never right); frames held poor by the joint bounds then cost few restarts
            high = fit_err > self.restart_above
            if x_prev is None or (high and (fit_err > prev_err + self.restart_above or since >= self.restart_every)):
                since = 0
                if x_prev is not None:
                    self.n_restarted += 1
                lo = np.where(np.isfinite(self.lo), self.lo, -math.pi)
                hi = np.where(np.isfinite(self.hi), self.hi, math.pi)
                for _ in range(self.restarts):
                    x1, c1 = self.solve_frame(targets[i], self.rng.uniform(lo, hi), x_prev)
                    if c1 < cost - 1e-15:
                        x, cost = x1, c1
                err = self.landmark_errors(x, targets[i])
            Q[i] = self.full(x)
            E[i] = err
            x_prev = x
            prev_err = err[self.fitted].max() if self.fitted.any() else 0.0
        return Q, E


# ----------------------------------------------------------------------------- the experiment


def _stats(v) -> dict:
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    if not len(v):
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(np.max(v))}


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
            summary["video"] = ik_video(model, res, outdir / "ik.mp4", config.video)
        return summary


def ik_video(model, res: dict, path: Path, setting) -> dict:
    """MP4 of the solved frames with the aligned keypoints (the IK targets) as reference spheres."""
    from flycompile.viz.video import video_settings, write_video

    keep = res["selected"] & np.all(np.isfinite(res["q"]), axis=1)
    if not keep.any():
        raise FlycompileError("ik: video: no frame was solved")
    return write_video(path, model, res["t"][keep], res["q"][keep], reference_points=res["targets"][keep],
                       point_labels=res["landmarks"], settings=video_settings(setting, reference="keypoints"),
                       title=f"{model.name}: IK of {Path(res['config'].keypoints).name}")


def default_landmark_order(model) -> list[str]:
    """The model's landmarks in chain order: by depth of their body in the tree, then spec order."""
    depth = {"ground": 0}
    for b in model.bodies:  # parents first
        depth[b.name] = depth[b.parent] + 1
    idx = {lm.name: i for i, lm in enumerate(model.landmarks)}
    return sorted(idx, key=lambda n: (depth[next(lm.body for lm in model.landmarks if lm.name == n)], idx[n]))


def solve_ik(model, config: IKConfig | dict, *, rng=None, kin=None) -> dict:
    """Solve a recording; returns arrays and numbers (no files).  Usable without the experiment bookkeeping."""
    cfg = config if isinstance(config, IKConfig) else IKConfig.model_validate(config)
    rng = np.random.default_rng(0) if rng is None else rng
    all_lm = [lm.name for lm in model.landmarks]
    if not all_lm:
        raise FlycompileError(f"ik: model '{model.name}' has no landmarks; add a `landmarks` section to its spec")
    fitted = list(cfg.landmarks) if cfg.landmarks else default_landmark_order(model)
    for n in fitted:
        if n not in all_lm:
            raise FlycompileError(f"ik: {suggest(n, all_lm, 'landmark')}")
    if len(fitted) < 2:
        raise FlycompileError("ik: need at least two landmarks (an origin and one more)")
    # landmarks reported but not fitted: the model's others that the recording has (chain order kept)
    from flycompile.motion.core import read_table

    table = read_table(cfg.keypoints)
    have = set(table.columns)
    landmarks = [n for n in default_landmark_order(model)
                 if n in fitted or f"{cfg.keypoint_columns.get(n, f'{cfg.leg}_{n}' if cfg.leg else n)}_x" in have]
    landmarks += [n for n in fitted if n not in landmarks]
    dofs = list(model.dof_names)
    for d in cfg.lock:
        if d not in dofs:
            raise FlycompileError(f"ik: lock: {suggest(d, dofs, 'DoF')}")
    for n in cfg.weights:
        if n not in landmarks:
            raise FlycompileError(f"ik: weights: {suggest(n, landmarks, 'landmark')}")
    kin = kin or landmark_engine(model, landmarks, cfg.engine)
    t, P, valid = read_keypoints(table, landmarks, leg=cfg.leg, keypoint_columns=cfg.keypoint_columns,
                                 time_column=cfg.time_column, rate_hz=cfg.rate_hz)
    T = len(t)
    bouts = [tuple(b) for b in cfg.frames] if cfg.frames else [(0, T)]
    for b in bouts:
        if not (0 <= b[0] < b[1] <= T):
            raise FlycompileError(f"ik: frames: bout {list(b)} is not a [start, stop) range within the "
                                  f"{T} rows of {cfg.keypoints}")
    sel = np.zeros(T, dtype=bool)
    for a, b in bouts:
        sel[a:b] = True
    align = make_alignment(cfg, model, kin, landmarks, P[sel], valid[sel], table)
    targets = align.apply(P)

    qr = model.q_range()
    if cfg.bounds == "model":
        lo, hi = qr[:, 0].copy(), qr[:, 1].copy()
    elif cfg.bounds == "relaxed":
        r = math.radians(cfg.relax_deg)
        lo, hi = qr[:, 0] - r, qr[:, 1] + r
    else:
        lo, hi = np.full(len(dofs), -np.inf), np.full(len(dofs), np.inf)
    for d, (a, b) in cfg.bounds_deg.items():
        if d not in dofs:
            raise FlycompileError(f"ik: bounds_deg: {suggest(d, dofs, 'DoF')}")
        if not a < b:
            raise FlycompileError(f"ik: bounds_deg: '{d}': min must be < max, got [{a}, {b}]")
        lo[dofs.index(d)], hi[dofs.index(d)] = math.radians(a), math.radians(b)
    q_fixed = model.default_q()
    locked = {}
    for d, v in cfg.lock.items():
        locked[d] = model.dof(d).default if v == "default" else float(v)
        q_fixed[dofs.index(d)] = locked[d]
    free = [i for i, d in enumerate(dofs) if d not in locked]
    if not free:
        raise FlycompileError("ik: every DoF is locked; nothing to solve")
    weights = [cfg.weights.get(n, 1.0) if n in fitted else 0.0 for n in landmarks]
    solver = IKSolver(kin, model, free=free, q_fixed=q_fixed, lo=lo[free], hi=hi[free], weights=weights,
                      smoothness=cfg.smoothness, prior=cfg.prior, rng=rng, restarts=cfg.restarts,
                      restart_above_mm=cfg.restart_above_mm, max_nfev=cfg.max_nfev, tol=cfg.tol,
                      method=cfg.solver, restart_every=cfg.restart_every)
    Q = np.full((T, len(dofs)), np.nan)
    E = np.full((T, len(landmarks)), np.nan)
    t0 = time.perf_counter()
    for a, b in bouts:
        x0 = np.clip(model.default_q()[free], lo[free], hi[free])
        Qb, Eb = solver.solve_bout(targets[a:b], valid[a:b], x0)
        Q[a:b], E[a:b] = Qb, Eb
    seconds = time.perf_counter() - t0
    n_solved = int((sel & valid).sum())
    tol = math.radians(cfg.limit_tol_deg)
    at_lo = (Q - lo[None, :] <= tol) & sel[:, None]
    at_hi = (hi[None, :] - Q <= tol) & sel[:, None]
    for i in [dofs.index(d) for d in locked]:
        at_lo[:, i] = at_hi[:, i] = False
    fit_idx = [k for k, n in enumerate(landmarks) if n in fitted]
    worst = np.max(np.where(np.isfinite(E[:, fit_idx]), E[:, fit_idx], 0.0), axis=1)
    at_limit = np.any(at_lo | at_hi, axis=1)
    bad_limit = at_limit & (worst > cfg.limit_mask_above_mm) if cfg.mask_at_limit else np.zeros(T, dtype=bool)
    bad_resid = worst > cfg.mask_above_mm if cfg.mask_above_mm is not None else np.zeros(T, dtype=bool)
    bad = (~valid | bad_limit | bad_resid) & sel
    return {"config": cfg, "t": t, "keypoints": P, "targets": targets, "valid": valid, "selected": sel,
            "bouts": bouts, "landmarks": landmarks, "fitted": [n for n in landmarks if n in fitted], "dofs": dofs, "q": Q, "errors_mm": E, "lo": lo, "hi": hi,
            "locked": locked, "at_lower": at_lo, "at_upper": at_hi, "alignment": align.info,
            "bad": bad, "bad_counts": {"missing_keypoints": int((~valid & sel).sum()),
                                       "at_limit": int((bad_limit & valid & sel).sum()),
                                       "residual": int((bad_resid & valid & sel).sum()),
                                       "total": int(bad.sum())},
            "seconds": seconds, "frames_solved": n_solved, "fps": n_solved / seconds if seconds > 0 else None,
            "nfev": solver.nfev, "restarted_frames": solver.n_restarted, "engine": kin.engine}


def bout_motion(res: dict, k: int, model, resample_hz: Optional[float]):
    """The Motion of bout k (bad: missing keypoints or a DoF at a limit), optionally resampled."""
    from flycompile.motion.core import smooth_motion

    a, b = res["bouts"][k]
    good = ~res["bad"][a:b]
    cfg = res["config"]
    prov = {"procedure": "flycompile ik", "model": model.name, "keypoints": str(cfg.keypoints), "leg": cfg.leg,
            "rows": [a, b], "ik_config": cfg.model_dump(mode="json", exclude={"video"}),
            "landmarks_fitted": res["fitted"], "bounds": cfg.bounds, "lock": res["locked"], "scale": cfg.scale,
            "mask": {"at_limit": cfg.mask_at_limit, "limit_mask_above_mm": cfg.limit_mask_above_mm,
                     "mask_above_mm": cfg.mask_above_mm}, "bad_frames": int((~good).sum())}
    # the spline goes through every solved frame (each is a pose within the bounds); bad ones stay flagged.
    # Frames without keypoints (NaN) are bridged.
    return smooth_motion(res["t"][a:b], res["q"][a:b], dof_names=res["dofs"], mask=good, resample_hz=resample_hz,
                         fit_bad=True, interpolant=cfg.interpolant, source=f"ik of {cfg.keypoints} rows {a}-{b}",
                         provenance=prov)


def summarize(res: dict) -> dict:
    sel = res["selected"] & res["valid"]
    E = res["errors_mm"]
    Q = res["q"]
    limit = {}
    for i, d in enumerate(res["dofs"]):
        if d in res["locked"]:
            continue
        lo_n, hi_n = int(res["at_lower"][:, i].sum()), int(res["at_upper"][:, i].sum())
        limit[d] = {"lower_frames": lo_n, "upper_frames": hi_n,
                    "fraction": (lo_n + hi_n) / max(int(sel.sum()), 1)}
    any_hit = np.any(res["at_lower"] | res["at_upper"], axis=1) & sel
    ranges = {d: [float(np.degrees(np.nanmin(Q[sel, i]))), float(np.degrees(np.nanmax(Q[sel, i])))]
              for i, d in enumerate(res["dofs"])} if sel.any() else {}
    return {
        "engine": res["engine"],
        "frames_solved": res["frames_solved"],
        "frames_missing_keypoints": int((res["selected"] & ~res["valid"]).sum()),
        "bouts": [list(b) for b in res["bouts"]],
        "seconds": res["seconds"],
        "frames_per_second": res["fps"],
        "function_evaluations": res["nfev"],
        "restarted_frames": res["restarted_frames"],
        "landmarks_fitted": res["fitted"],
        "landmarks_reported_only": [n for n in res["landmarks"] if n not in res["fitted"]],
        "residual_mm": {n: _stats(E[sel, k]) for k, n in enumerate(res["landmarks"])},
        "limit_hits": limit,
        "frames_with_a_limit_hit": int(any_hit.sum()),
        "bad_frames": res["bad_counts"],
        "range_deg": ranges,
        "range_deg_p1_p99": ({d: [float(np.degrees(np.nanpercentile(Q[sel, i], 1))),
                                  float(np.degrees(np.nanpercentile(Q[sel, i], 99)))]
                              for i, d in enumerate(res["dofs"])} if sel.any() else {}),
        "bounds_deg": {d: [float(np.degrees(res["lo"][i])), float(np.degrees(res["hi"][i]))]
                       for i, d in enumerate(res["dofs"])},
        "locked_rad": res["locked"],
        "alignment": res["alignment"],
    }


def _fmt(x) -> str:
    return repr(float(x)) if np.isfinite(x) else "nan"


def write_results(model, cfg: IKConfig, res: dict, outdir: Path) -> dict:
    """angles.csv, motion_bout<k>.npz, angles.png; returns the summary numbers."""
    from flycompile.motion.core import save_motion

    outdir = Path(outdir)
    dofs, lms = res["dofs"], res["landmarks"]
    bout_of = np.zeros(len(res["t"]), dtype=int)
    for k, (a, b) in enumerate(res["bouts"]):
        bout_of[a:b] = k + 1
    header = ["row", "time_s", "bout"] + [f"q_{d}" for d in dofs] + [f"err_{n}_mm" for n in lms] + ["at_limit", "valid"]
    lines = [",".join(header)]
    hits = np.any(res["at_lower"] | res["at_upper"], axis=1)
    for i in np.flatnonzero(res["selected"]):
        lines.append(",".join([str(i), _fmt(res["t"][i]), str(bout_of[i])] + [_fmt(x) for x in res["q"][i]]
                              + [_fmt(x) for x in res["errors_mm"][i]]
                              + ["1" if hits[i] else "0", "1" if res["valid"][i] else "0"]))
    atomic_write_text(outdir / "angles.csv", "\n".join(lines) + "\n")
    motions = []
    for k in range(len(res["bouts"])):
        m = bout_motion(res, k, model, cfg.resample_hz)
        p = save_motion(m, outdir / f"motion_bout{k + 1}.npz")
        motions.append(p.name)
    summary = summarize(res)
    summary["files"] = ["angles.csv"] + motions
    if cfg.plot:
        plot_angles(res, outdir / "angles.png", title=f"{model.name}: IK of {Path(cfg.keypoints).name}")
        summary["files"].append("angles.png")
    return summary


def plot_angles(res: dict, path: Path, title: str = "") -> Path:
    """Angles (deg) over time, one panel per DoF, bounds dashed, limit hits marked; PNG, written atomically."""
    import io as _io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flycompile.io import atomic_write_bytes

    dofs = res["dofs"]
    n = len(dofs)
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.5 + 1.3 * n), sharex=True, squeeze=False)
    t = res["t"]
    for i, d in enumerate(dofs):
        ax = axes[i, 0]
        for a, b in res["bouts"]:
            ax.plot(t[a:b], np.degrees(res["q"][a:b, i]), lw=0.8, color="C0")
            hit = (res["at_lower"][a:b, i] | res["at_upper"][a:b, i])
            if hit.any():
                ax.plot(t[a:b][hit], np.degrees(res["q"][a:b, i][hit]), ".", ms=2, color="C3")
        for bound in (res["lo"][i], res["hi"][i]):
            if np.isfinite(bound):
                ax.axhline(np.degrees(bound), ls="--", lw=0.6, color="0.5")
        ax.set_ylabel(f"{d}\n(deg)" + (" locked" if d in res["locked"] else ""), fontsize=7)
        ax.tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("time (s)")
    if title:
        axes[0, 0].set_title(title + " (red: at a joint limit; dashed: bounds)", fontsize=8)
    fig.tight_layout()
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
