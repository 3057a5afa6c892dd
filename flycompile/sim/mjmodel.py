"""MuJoCo helpers shared by experiments: compile a Model to an ``mujoco.MjModel`` and map DoF/landmark names to indices.

Owns only the glue between a flycompile Model and the compiled MJCF (the document itself is the
``mjcf`` backend's business).  ``mujoco`` is imported inside the functions (habit 4 of
ARCHITECTURE.md), so importing this module costs nothing.

Conventions relied on (documented by the MJCF backend, ``flycompile_mjcf.writer``): joint names
are the Model's DoF names, one hinge per DoF, ``qpos`` equals the Model coordinate (qpos0 = 0),
body frames equal the Model's body frames, and every landmark is a site of the same name.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

from flycompile.errors import FlycompileError, suggest


def compile_mjmodel(model, *, options=None, kinematics_only: bool = False):
    """Compile `model` with the registered ``mjcf`` backend and load it in MuJoCo.

    The Artifact is written to a temporary folder (meshes included) and loaded with
    ``MjModel.from_xml_path``.  ``kinematics_only=True`` drops the muscles first: kinematic
    experiments (e.g. inverse kinematics) then skip the backend's muscle length-range search,
    which dominates compile time, and the bodies, joints and landmark sites are unchanged.
    """
    import mujoco

    from flycompile import compile_model

    if kinematics_only and model.muscles:
        model = dataclasses.replace(model, muscles=())
    art = compile_model(model, "mjcf", options)
    with tempfile.TemporaryDirectory(prefix="flycompile-mjcf-") as tmp:
        paths = art.write(Path(tmp))
        try:
            return mujoco.MjModel.from_xml_path(str(paths[0]))
        except ValueError as e:  # MuJoCo reports compile errors as ValueError
            raise FlycompileError(f"MuJoCo could not load the compiled model '{model.name}': {e}") from None


def _ids(m, obj, names, what: str) -> list[int]:
    import mujoco

    out = []
    for n in names:
        i = mujoco.mj_name2id(m, obj, n)
        if i < 0:
            valid = [mujoco.mj_id2name(m, obj, k) for k in range(_count(m, obj))]
            raise FlycompileError(f"compiled MJCF: {suggest(n, [v for v in valid if v], what)}")
        out.append(i)
    return out


def _count(m, obj) -> int:
    import mujoco

    return {mujoco.mjtObj.mjOBJ_JOINT: m.njnt, mujoco.mjtObj.mjOBJ_SITE: m.nsite,
            mujoco.mjtObj.mjOBJ_BODY: m.nbody}[obj]


def joint_ids(m, dof_names) -> list[int]:
    """MuJoCo joint ids of the named DoFs (errors list the joints the MJCF has)."""
    import mujoco

    return _ids(m, mujoco.mjtObj.mjOBJ_JOINT, dof_names, "joint")


def qpos_indices(m, dof_names) -> list[int]:
    """Indices into ``qpos`` of the named (hinge) DoFs."""
    return [int(m.jnt_qposadr[j]) for j in joint_ids(m, dof_names)]


def dof_indices(m, dof_names) -> list[int]:
    """Indices into ``qvel`` (columns of ``mj_jac``) of the named (hinge) DoFs."""
    return [int(m.jnt_dofadr[j]) for j in joint_ids(m, dof_names)]


def site_ids(m, names) -> list[int]:
    """MuJoCo site ids of the named sites (landmarks are sites of the same name)."""
    import mujoco

    return _ids(m, mujoco.mjtObj.mjOBJ_SITE, names, "site")


def body_ids(m, names) -> list[int]:
    import mujoco

    return _ids(m, mujoco.mjtObj.mjOBJ_BODY, names, "body")
