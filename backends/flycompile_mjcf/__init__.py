"""The MuJoCo MJCF backend: compiles a flycompile Model to ``<model>.xml`` plus its meshes, and checks it in MuJoCo.

Written as a third-party plugin would be: it uses only flycompile's public API (Model,
kinematics, errors, plugins) and registers through the ``flycompile.backends`` entry point
(``mjcf = flycompile_mjcf:MjcfBackend``).  The document itself is produced by
:mod:`flycompile_mjcf.writer`; muscle length ranges by :mod:`flycompile_mjcf.lengthrange`; the
native muscles' fit and its report by :mod:`flycompile_mjcf.musclefit`.

Options read (``CompileOptions``): ``timestep`` (s, default 1e-4), ``mesh_dir`` (folder of the
copied meshes, relative to the main file) and the ``extra`` settings of ``MjcfBackend.options``
(:data:`flycompile_mjcf.options.OPTIONS`: ``actuation``, ``native`` by default or ``core``;
``balanceinertia``; ``lengthrange_samples``, ``lengthrange_starts``, ``lengthrange_seed``).

Hooks besides ``compile``/``check``: ``load(artifact)`` (the compiled output as an in-memory
``mujoco.MjModel``) and ``report_muscles(model)`` (the ``flycompile check-muscles`` table).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from flycompile.errors import FlycompileError
from flycompile.plugins import Artifact, Backend, CompileOptions
from flycompile_mjcf.lengthrange import LengthRange, length_ranges, muscle_length_range
from flycompile_mjcf.options import OPTIONS
from flycompile_mjcf.writer import native_muscle_params

__all__ = ["MjcfBackend", "LengthRange", "length_ranges", "muscle_length_range", "native_muscle_params", "OPTIONS"]


class MjcfBackend(Backend):
    """Model → MJCF (MuJoCo), units mm, g, s."""

    name = "mjcf"
    suffix = ".xml"
    options = OPTIONS

    def compile(self, model, options: CompileOptions | None = None) -> Artifact:
        from flycompile_mjcf.writer import build

        options = options or CompileOptions()
        extra = options.extra or {}
        # length-range search settings: the search's own defaults unless overridden
        lr_kwargs = {k: int(extra[f"lengthrange_{k}"]) for k in ("samples", "starts", "seed") if f"lengthrange_{k}" in extra}
        actuation = self.option(options, "actuation")
        ranges = length_ranges(model, **lr_kwargs)
        note = ("lengthrange: computed by flycompile (corners, face centres and a Halton cover of the spanned "
                "joint ranges, then a shrinking-box search clipped to the ranges; widened by 1e-9 relative); "
                "range: normalised fibre lengths at its ends (rigid tendon), so MuJoCo's L0 = optimal "
                "fibre length")
        xml, meshes = build(model, timestep=float(options.timestep), mesh_dir=options.mesh_dir.strip("/"),
                            lengthranges=ranges, balanceinertia=bool(self.option(options, "balanceinertia")),
                            lengthrange_note=note, actuation=str(actuation))
        main = f"{model.name}{self.suffix}"
        return Artifact(files={main: xml, **meshes}, main=main)

    def load(self, artifact: Artifact):
        """The compiled output as a ``mujoco.MjModel`` (written to a temporary folder, meshes included, and loaded)."""
        import mujoco

        with tempfile.TemporaryDirectory(prefix="flycompile-mjcf-") as tmp:
            paths = artifact.write(Path(tmp))
            try:
                return mujoco.MjModel.from_xml_path(str(paths[0]))
            except ValueError as e:  # MuJoCo reports compile errors as ValueError
                raise FlycompileError(f"MuJoCo could not load the compiled model '{Path(artifact.main).stem}': {e}") \
                    from None

    def report_muscles(self, model) -> str:
        """Native MuJoCo muscle vs the reference Millard core: the tension error per muscle (``flycompile check-muscles``)."""
        from flycompile_mjcf.musclefit import format_report, muscle_fit_report

        return format_report(muscle_fit_report(model))

    def check(self, path) -> str:
        """Load the written MJCF in MuJoCo, run forward dynamics at the 'default' key; a one-line report."""
        import mujoco
        import numpy as np

        path = Path(path)
        m = mujoco.MjModel.from_xml_path(str(path))
        d = mujoco.MjData(m)
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "default")
        if key >= 0:
            mujoco.mj_resetDataKeyframe(m, d, key)
        mujoco.mj_forward(m, d)
        finite = all(np.all(np.isfinite(a)) for a in (d.qacc, d.ten_length, d.actuator_force))
        if not finite:
            raise RuntimeError(f"{path.name}: MuJoCo {mujoco.__version__} loads it, but forward dynamics "
                               "at the default pose is not finite")
        return (f"{path.name}: MuJoCo {mujoco.__version__} OK — {m.nbody - 1} bodies, {m.njnt} joints, "
                f"{m.ntendon} tendons, {m.nu} muscles, {m.nmesh} meshes; timestep {m.opt.timestep:g} s; "
                f"default-pose forward dynamics finite (max |qacc| {float(np.max(np.abs(d.qacc), initial=0)):.3g})")
