"""Alignment of a recording to the model: rotation into a body's axes (or a Kabsch fit), the origin keypoint onto
the model's, and a scale per leg or per segment (see :mod:`flycompile.experiments.ik` for the protocol)."""

from __future__ import annotations

import numpy as np

from flycompile.errors import FlycompileError, suggest
from flycompile.ik.keypoints import AXES
from flycompile.ik.settings import IKSettings
from flycompile.model.kinematics import euler_xyz_matrix


def kabsch(A, B) -> np.ndarray:
    """Rotation R minimising Σ|R a_i − b_i|² for centred point sets (Kabsch 1976; det(R) = +1)."""
    a = A - A.mean(0)
    b = B - B.mean(0)
    U, _, Vt = np.linalg.svd(b.T @ a)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    return U @ D @ Vt


def angle_deg(R) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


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


def make_alignment(cfg: IKSettings, model, kin, landmarks, P, valid, table) -> Alignment:
    """The Alignment for a recording P (T, L, 3) read from `table`, from the config (see the module docstring)."""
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
        R_extra = kabsch(A, B)
        resid = (A - A.mean(0)) @ R_extra.T - (B - B.mean(0))
        info["kabsch"] = {"points": sorted(cfg.kabsch_points), "rotation_deg": angle_deg(R_extra),
                          "rms_mm": float(np.sqrt(np.mean(np.sum(resid ** 2, axis=1)))),
                          "rms_mm_without_rotation": float(np.sqrt(np.mean(np.sum(
                              ((A - A.mean(0)) - (B - B.mean(0))) ** 2, axis=1))))}
    R = R_frame @ R_extra
    info["rotation_recording_to_world"] = R.tolist()
    info["rotation_recording_to_frame_deg"] = angle_deg(R_extra)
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


# ----------------------------------------------------------------------------- left–right symmetry of a recording


_MIRROR_Y = np.diag([1.0, -1.0, 1.0])  # the thorax's sagittal (xz) plane in NeuroMechFly-aligned axes


def symmetry_rotation(table, pairs, keypoints, origin: str = "ThC") -> dict:
    """The yaw and roll of the body in a recording's thorax axes that make its left legs, on average, the mirror
    images of their right partners.

    Why: pose estimates aligned to the NeuroMechFly template (DeepFly3D) put every leg's thorax–coxa point at a
    template constant, so the body's true orientation in those axes is not recorded; if the fly sits yawed in
    them, the left and right legs' angles differ by far more than a symmetric gait explains (the ThC angles
    absorb the rotation), and a model fitted on one side fails on the other.  Here the body rotation Q is the
    one for which Qᵀ v_L ≈ M Qᵀ v_R, with v the time-mean of each keypoint relative to its leg's `origin`
    keypoint and M the mirror y → −y, over every pair and keypoint (least squares, scipy).  Q = R_z(yaw) ·
    R_x(roll); a pitch (about y) commutes with M and leaves the asymmetry unchanged, so it cannot be
    estimated this way and is 0.  An **estimate** that assumes the fly's mean posture is symmetric: a fly that
    turns for the whole recording is asymmetric and would be rotated as if yawed.

    ``table``: a :class:`~flycompile.motion.formats.Table` with columns ``{leg}_{keypoint}_{x,y,z}``; ``pairs``:
    ``[(left, right), ...]`` leg prefixes, e.g. ``[("LF", "RF"), ("LM", "RM"), ("LH", "RH")]``.  Returns the
    angles (deg), the rotations to apply to a leg's keypoints about its origin (``rotation_xyz_deg`` of ``ik``:
    body-fixed XYZ; the left legs' and, for right legs mirrored onto the left spec, theirs), the residual RMS
    (mm) before and after, and the yaw each pair alone gives (a check that one rotation explains them all).
    """
    from scipy.optimize import least_squares

    def mean_rel(leg: str, kp: str) -> np.ndarray:
        try:
            P = np.stack([np.asarray(table.col(f"{leg}_{kp}_{a}"), dtype=float) for a in AXES], axis=1)
            O = np.stack([np.asarray(table.col(f"{leg}_{origin}_{a}"), dtype=float) for a in AXES], axis=1)
        except (KeyError, ValueError) as e:
            raise FlycompileError(f"symmetry rotation: the recording has no columns {leg}_{kp}_x/y/z or "
                                  f"{leg}_{origin}_x/y/z ({e})") from None
        rel = P - O
        ok = np.all(np.isfinite(rel), axis=1)
        if not ok.any():
            raise FlycompileError(f"symmetry rotation: {leg}_{kp} has no finite frame")
        return rel[ok].mean(axis=0)

    kps = [k for k in keypoints if k != origin]
    V = {(leg, kp): mean_rel(leg, kp) for pair in pairs for leg in pair for kp in kps}

    def residual(p, which=None):
        # Qᵀ = (R_z(yaw) R_x(roll))ᵀ = R_x(−roll) R_z(−yaw): body-fixed XYZ (−roll, 0, −yaw)
        Qt = euler_xyz_matrix((-(p[1] if len(p) > 1 else 0.0), 0.0, -p[0]))
        use = pairs if which is None else [which]
        return np.concatenate([Qt @ V[(left, kp)] - _MIRROR_Y @ (Qt @ V[(right, kp)])
                               for left, right in use for kp in kps])

    before = residual(np.zeros(2))
    sol = least_squares(residual, np.zeros(2))
    yaw, roll = (float(np.degrees(x)) for x in sol.x)
    per_pair = {}
    for pair in pairs:
        s1 = least_squares(lambda p: residual(p, pair), np.zeros(1))
        per_pair[f"{pair[0]}/{pair[1]}"] = {"yaw_deg": float(np.degrees(s1.x[0])),
                                           "rms_before_mm": float(np.sqrt(np.mean(residual(np.zeros(1), pair) ** 2))),
                                           "rms_after_mm": float(np.sqrt(np.mean(s1.fun ** 2)))}
    # Qᵀ = R_x(−roll) R_z(−yaw) is body-fixed XYZ (−roll, 0, −yaw); a right leg mirrored onto the left spec
    # sees M Qᵀ M = R_x(roll) R_z(yaw)
    return {"yaw_deg": yaw, "roll_deg": roll,
            "rotation_xyz_deg_left": (-roll, 0.0, -yaw), "rotation_xyz_deg_right_mirrored": (roll, 0.0, yaw),
            "rms_before_mm": float(np.sqrt(np.mean(before ** 2))), "rms_after_mm": float(np.sqrt(np.mean(sol.fun ** 2))),
            "pairs": per_pair, "keypoints": kps, "origin": origin,
            "method": "least squares of Qᵀ v_L − M Qᵀ v_R over the time-mean keypoints relative to the origin "
                      "keypoint, Q = R_z(yaw) R_x(roll) (flycompile.ik.align.symmetry_rotation): an estimate that "
                      "assumes a symmetric mean posture"}
