"""The Model: the lowered, validated, unit-resolved intermediate representation every backend and experiment reads.

Frozen dataclasses in the internal unit system (mm, g, s, rad; forces uN,
torques uN*mm).  References are resolved and checked, bodies are ordered
parents-first, and every non-root body has exactly one Joint (a weld has no DoFs).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Optional

import numpy as np

from flycompile.model.kinematics import euler_xyz_matrix

GROUND = "ground"
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Provenance:
    kind: str
    source: str = ""


@dataclass(frozen=True)
class Pose:
    """A frame relative to a body: translation (mm), then body-fixed X-Y-Z rotation (rad), as OpenSim's offset frames."""

    translation: Vec3 = (0.0, 0.0, 0.0)
    rotation_xyz: Vec3 = (0.0, 0.0, 0.0)

    def matrix(self) -> np.ndarray:
        return euler_xyz_matrix(self.rotation_xyz)

    def is_identity(self) -> bool:
        return not any(self.translation) and not any(self.rotation_xyz)


@dataclass(frozen=True)
class MeshRef:
    file: str  # absolute path of the source mesh (found on lowering: flycompile.model.assets)
    scale: Vec3 = (1.0, 1.0, 1.0)

    def read(self, *, owner: str = "") -> bytes:
        """The mesh file's bytes (for a backend to copy); a FlycompileError naming `owner` and the file if unreadable."""
        from flycompile.model.assets import read_mesh

        return read_mesh(self.file, owner=owner)


@dataclass(frozen=True)
class Body:
    name: str
    parent: str
    mass: float  # g
    com: Vec3  # mm, body frame
    inertia: tuple[float, float, float, float, float, float]  # g*mm^2 about the COM: Ixx Iyy Izz Ixy Ixz Iyz
    meshes: tuple[MeshRef, ...] = ()
    provenance: Optional[Provenance] = None


@dataclass(frozen=True)
class Dof:
    name: str
    joint: str
    axis: Vec3  # unit vector in the joint frame
    range: tuple[float, float]  # rad
    default: float  # rad
    positive: str = ""
    stiffness: float = 0.0  # uN*mm/rad
    spring_ref: float = 0.0  # rad
    damping: float = 0.0  # uN*mm*s/rad
    armature: float = 0.0  # g*mm^2
    clamped: bool = True


@dataclass(frozen=True)
class Joint:
    """Child pose = parent · parent_frame · R(axis1,q1)·R(axis2,q2)·… · child_frame⁻¹ (OpenSim CustomJoint, rotations only)."""

    name: str
    parent: str
    child: str
    parent_frame: Pose
    child_frame: Pose
    dofs: tuple[Dof, ...] = ()

    @property
    def is_weld(self) -> bool:
        return not self.dofs


@dataclass(frozen=True)
class PathPoint:
    name: str
    body: str
    pos: Vec3  # mm


@dataclass(frozen=True)
class Action:
    dof: str
    direction: int  # +1 or -1: sign of the moment arm (OpenSim convention, -dL/dq)
    role: str = ""
    source: str = ""


@dataclass(frozen=True)
class Muscle:
    """A Millard2012 muscle-tendon unit; forces uN, lengths mm, times s."""

    name: str
    group: str
    path: tuple[PathPoint, ...]
    max_isometric_force: float
    optimal_fiber_length: float
    tendon_slack_length: float
    max_contraction_velocity: float  # optimal fibre lengths per second
    pennation_angle: float
    activation_time_constant: float
    deactivation_time_constant: float
    minimum_activation: float
    fiber_damping: float
    ignore_tendon_compliance: bool = True
    actions: tuple[Action, ...] = ()
    provenance: Optional[Provenance] = None


@dataclass(frozen=True)
class Landmark:
    name: str
    body: str
    pos: Vec3


@dataclass(frozen=True)
class Model:
    name: str
    gravity: Vec3  # mm/s^2 in ground
    bodies: tuple[Body, ...]  # parents first
    joints: tuple[Joint, ...]  # one per body, same order as bodies
    muscles: tuple[Muscle, ...] = ()
    landmarks: tuple[Landmark, ...] = ()
    description: str = ""
    credits: str = ""
    source: str = ""  # the spec file this model was lowered from
    units: dict = field(default_factory=lambda: {"length": "mm", "mass": "g", "time": "s", "angle": "rad", "force": "uN"})

    @cached_property
    def dofs(self) -> tuple[Dof, ...]:
        return tuple(d for j in self.joints for d in j.dofs)

    @property
    def dof_names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.dofs)

    @property
    def muscle_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.muscles)

    def body(self, name: str) -> Body:
        return self._bodies[name]

    def joint_of(self, body: str) -> Joint:
        return self._joint_of[body]

    def dof(self, name: str) -> Dof:
        return self._dofs[name]

    def muscle(self, name: str) -> Muscle:
        return self._muscles[name]

    @cached_property
    def _bodies(self):
        return {b.name: b for b in self.bodies}

    @cached_property
    def _joint_of(self):
        return {j.child: j for j in self.joints}

    @cached_property
    def _dofs(self):
        return {d.name: d for d in self.dofs}

    @cached_property
    def _muscles(self):
        return {m.name: m for m in self.muscles}

    def default_q(self) -> np.ndarray:
        return np.array([d.default for d in self.dofs])

    def q_range(self) -> np.ndarray:
        """(n_dof, 2) array of [min, max] in rad."""
        return np.array([d.range for d in self.dofs], dtype=float).reshape(-1, 2)
