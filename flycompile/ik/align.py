"""Alignment of a recording to the model: rotation into a body's axes (or a Kabsch fit), the origin keypoint onto
the model's, and a scale per leg or per segment (see :mod:`flycompile.experiments.ik` for the protocol)."""

from __future__ import annotations

import numpy as np

from flycompile.errors import FlycompileError, suggest
from flycompile.ik.keypoints import AXES
from flycompile.ik.settings import IKSettings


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
