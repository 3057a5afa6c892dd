"""Rigid-body kinematics in numpy: rotations, quaternions and forward kinematics of a Model.

Independent of both engines, so that MJCF and .osim output can each be checked
against the same reference.  Rotations are body-fixed X-Y-Z sequences as in
OpenSim's PhysicalOffsetFrame orientation and CustomJoint SpatialTransform.

Products and norms go through :mod:`flycompile.fixedorder` (``mul``, ``apply``, ``dot``,
``norm``, re-exported here), so compiled files are byte-identical on every CPU.
"""

from __future__ import annotations

import numpy as np

from flycompile.fixedorder import apply, dot, mul, norm  # noqa: F401  (public here too)


def axis_angle_matrix(axis, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix about a unit axis."""
    a = np.asarray(axis, dtype=float)
    a = a / norm(a)
    x, y, z = a
    c, s = np.cos(angle), np.sin(angle)
    C = 1 - c
    return np.array([
        [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
        [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
        [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
    ])


def euler_xyz_matrix(angles) -> np.ndarray:
    """R = Rx(a) · Ry(b) · Rz(c): body-fixed X-Y-Z (OpenSim's orientation convention)."""
    a, b, c = angles
    return mul(mul(axis_angle_matrix((1, 0, 0), a), axis_angle_matrix((0, 1, 0), b)), axis_angle_matrix((0, 0, 1), c))


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= norm(q)
    return q if q[0] >= 0 else -q


def matrix_to_euler_xyz(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_xyz_matrix` (b in [-pi/2, pi/2])."""
    b = np.arcsin(np.clip(R[0, 2], -1.0, 1.0))
    a = np.arctan2(-R[1, 2], R[2, 2])
    c = np.arctan2(-R[0, 1], R[0, 0])
    return np.array([a, b, c])


def transform(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def inv_transform(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    return transform(R.T, -apply(R.T, t))


def pose_matrix(pose) -> np.ndarray:
    """4x4 homogeneous transform of a model.Pose."""
    return transform(pose.matrix(), pose.translation)


def joint_transform(joint, q) -> np.ndarray:
    """Parent-body → child-body transform of a Joint at coordinates q (one per DoF)."""
    X = np.eye(3)
    for d, qi in zip(joint.dofs, q):
        X = mul(X, axis_angle_matrix(d.axis, qi))
    return mul(mul(pose_matrix(joint.parent_frame), transform(X, (0, 0, 0))), inv_transform(pose_matrix(joint.child_frame)))


def body_transforms(model, q=None) -> dict[str, np.ndarray]:
    """World (ground) transform of every body at coordinates q (model DoF order; default pose if None)."""
    q = model.default_q() if q is None else np.asarray(q, dtype=float)
    out: dict[str, np.ndarray] = {"ground": np.eye(4)}
    k = 0
    for j in model.joints:
        n = len(j.dofs)
        out[j.child] = mul(out[j.parent], joint_transform(j, q[k:k + n]))
        k += n
    return out


def point_world(Ts: dict, body: str, pos) -> np.ndarray:
    T = Ts[body]
    return apply(T[:3, :3], pos) + T[:3, 3]


def path_length(Ts: dict, path) -> float:
    """Length of a muscle path of fixed points (no wrapping): the sum of straight segments."""
    pts = np.array([point_world(Ts, p.body, p.pos) for p in path])
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
