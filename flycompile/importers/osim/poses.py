"""Frame poses (translation, then body-fixed XYZ rotation, as OpenSim's PhysicalOffsetFrame), composed exactly where possible.

Where a pose is copied without composition (identity offsets, the usual case)
the file's own numbers are kept bit for bit; compositions go through rotation
matrices and :func:`flycompile.model.kinematics.matrix_to_euler_xyz`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from flycompile.model.kinematics import euler_xyz_matrix, matrix_to_euler_xyz


@dataclass(frozen=True)
class Pose:
    """translation, then body-fixed XYZ rotation (OpenSim PhysicalOffsetFrame)."""

    t: tuple = (0.0, 0.0, 0.0)
    e: tuple = (0.0, 0.0, 0.0)

    @property
    def rot_identity(self) -> bool:
        return not any(self.e)

    @property
    def identity(self) -> bool:
        return self.rot_identity and not any(self.t)

    def R(self) -> np.ndarray:
        return euler_xyz_matrix(self.e)


def f3(v) -> tuple:
    return tuple(float(x) for x in v)


def _from_R(R: np.ndarray, t) -> Pose:
    return Pose(f3(t), tuple(float(x) + 0.0 for x in matrix_to_euler_xyz(R)))  # + 0.0: no '-0.0' in the output


def compose(a: Pose, b: Pose) -> Pose:
    """a · b, keeping the file's numbers whenever one side contributes no rotation."""
    if b.identity:
        return a
    if a.identity:
        return b
    t = tuple(float(x) for x in np.asarray(a.t) + (a.R() @ np.asarray(b.t) if not a.rot_identity else np.asarray(b.t)))
    if b.rot_identity:
        return Pose(t, a.e)
    if a.rot_identity:
        return Pose(t, b.e)
    return _from_R(a.R() @ b.R(), t)


def _single_axis(e) -> Optional[int]:
    nz = [i for i, x in enumerate(e) if x]
    return nz[0] if len(nz) == 1 else None


def inverse(a: Pose) -> Pose:
    if a.identity:
        return a
    if a.rot_identity:
        return Pose(tuple(-x for x in a.t), a.e)
    Rt = a.R().T
    t = f3(-Rt @ np.asarray(a.t))
    k = _single_axis(a.e)
    if k is not None:  # a rotation about one axis: its inverse is the negated angle, exactly
        e = [0.0, 0.0, 0.0]
        e[k] = -a.e[k]
        return Pose(t, tuple(e))
    return _from_R(Rt, t)


def rot_pose(R: np.ndarray) -> Pose:
    return Pose((0.0, 0.0, 0.0), f3(matrix_to_euler_xyz(R))) if not np.array_equal(R, np.eye(3)) else Pose()


def point_in(F: Pose, loc) -> tuple:
    """A location given in frame F, expressed in F's base body (the file's numbers kept when F is the body)."""
    return loc if F.identity else f3(np.asarray(F.t) + F.R() @ np.asarray(loc))


def frame_dict(p: Pose) -> dict:
    """A pose as a spec ``frame`` / ``parent_frame`` / ``child_frame`` entry."""
    out = {"translation": list(p.t)}
    if not p.rot_identity:
        out["rotation_xyz"] = list(p.e)
    return out
