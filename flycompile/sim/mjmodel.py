"""The MuJoCo model of a flycompile Model for a purpose (one function), and DoF/landmark names to MuJoCo indices.

:func:`mjmodel_for` is the one place a Model becomes an ``mujoco.MjModel``, for one of three purposes:
``"kinematics"`` (bodies, joints, landmark sites; the muscles are dropped, so the backend's length-range
search and muscle fit, which dominate compile time, are skipped), ``"core"`` (unit-gain tendon actuators
for :class:`flycompile.sim.actuation.CoreActuation`) or ``"native"`` (MuJoCo's own fitted ``<muscle>``).
The document itself is the ``mjcf`` backend's business: it is found through the plugin registry, and
its ``actuation`` setting (values and default) is read from the backend's documented options, not
restated here.  ``mujoco`` is imported inside the functions (habit 4 of ARCHITECTURE.md), so importing
this module costs nothing.

Conventions relied on (documented by the MJCF backend, ``flycompile_mjcf.writer``): joint names
are the Model's DoF names, one hinge per DoF, ``qpos`` equals the Model coordinate (qpos0 = 0),
body frames equal the Model's body frames, and every landmark is a site of the same name.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

from flycompile.errors import FlycompileError, suggest

KINEMATICS = "kinematics"
BACKEND = "mjcf"  # the registered backend that writes MuJoCo's format


def actuation_option():
    """The ``actuation`` setting of the registered ``mjcf`` backend (a ``flycompile.plugins.Option``: default, choices)."""
    from flycompile.plugins import backend

    return backend(BACKEND).options["actuation"]


def actuation_modes() -> tuple[str, ...]:
    """The actuation modes the ``mjcf`` backend can write (``CompileOptions.extra['actuation']``), sorted by name."""
    return tuple(sorted(actuation_option().choices))


def purposes() -> tuple[str, ...]:
    """What :func:`mjmodel_for` compiles for: ``"kinematics"`` and every actuation mode of the backend."""
    return (KINEMATICS, *actuation_modes())


def mjmodel_for(model, purpose: str, *, options=None, outdir=None, edit=None):
    """The ``mujoco.MjModel`` of `model` compiled by the registered ``mjcf`` backend for `purpose`.

    ``purpose``: ``"kinematics"`` (the muscles dropped first; ``options`` passed as given), or an
    actuation mode (``"core"``, ``"native"``: written into ``options.extra['actuation']``).
    ``options``: the ``CompileOptions`` (timestep, ...).  The artifact is written, meshes included,
    to ``outdir`` when given (the files are kept, e.g. as a run's ``model/`` folder), else to a
    temporary folder, and loaded from there.  ``edit(spec)``, if given, changes the ``mujoco.MjSpec``
    of the written file before it is compiled (e.g. cameras and textures for rendering).
    """
    import mujoco

    from flycompile.plugins import CompileOptions, backend

    if purpose == KINEMATICS:
        if model.muscles:
            model = dataclasses.replace(model, muscles=())
    elif purpose in actuation_modes():
        options = options or CompileOptions()
        options = dataclasses.replace(options, extra={**(options.extra or {}), "actuation": purpose})
    else:
        raise FlycompileError(f"unknown MuJoCo model purpose '{purpose}'. Available: {', '.join(purposes())}")
    art = backend(BACKEND).compile(model, options or CompileOptions())

    def load(folder: Path):
        paths = art.write(folder)
        try:
            if edit is None:
                return mujoco.MjModel.from_xml_path(str(paths[0]))
            spec = mujoco.MjSpec.from_file(str(paths[0]))
            edit(spec)
            return spec.compile()
        except ValueError as e:  # MuJoCo reports compile errors as ValueError
            raise FlycompileError(f"MuJoCo could not load the compiled model '{model.name}': {e}") from None

    if outdir is not None:
        return load(Path(outdir))
    with tempfile.TemporaryDirectory(prefix="flycompile-mjcf-") as tmp:
        return load(Path(tmp))


def compile_mjmodel(model, *, options=None, kinematics_only: bool = False):
    """Compile `model` with the registered ``mjcf`` backend and load it in MuJoCo (a thin wrapper of :func:`mjmodel_for`).

    The purpose is ``"kinematics"`` with ``kinematics_only=True``, else the actuation that
    ``options.extra`` names (the backend's default, ``native``, when it names none).
    """
    if kinematics_only:
        return mjmodel_for(model, KINEMATICS, options=options)
    extra = (options.extra if options is not None else None) or {}
    return mjmodel_for(model, extra.get("actuation", actuation_option().default), options=options)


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
