"""Agreement figures of issue 2's promises, at seeded random poses within the joint ranges.

    python benchmarks/agreement.py [--poses 100] [--spec specs/drosophila/midleg.yaml]

1. OpenSim on our compiled .osim vs OpenSim on the paper's .osim: MTU lengths (relative) and moment arms (mm).
2. MuJoCo on our compiled MJCF vs OpenSim on our .osim: tendon lengths (relative), moment arms (mm, MuJoCo
   -dL/dq in OpenSim's sign) and world positions of every body origin (mm).
Part 1 needs the paper's muscles, so it runs for the bundled foreleg only; part 2 for any spec (``--spec``, e.g.
the middle and hind legs or the fly).  Needs opensim (`pip install opensim`).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

import flycompile
from flycompile.paths import ROOT, default_spec
from flycompile.sim.momentarm import MujocoMomentArms, OpenSimMomentArms

PAPER = ROOT / "specs" / "drosophila" / "source" / "flymimic_best_combined.osim"


def body_positions_opensim(osim: Path, names, dofs, Q) -> np.ndarray:
    import opensim

    m = opensim.Model(str(osim))
    s = m.initSystem()
    coords = [m.getCoordinateSet().get(d) for d in dofs]
    out = np.empty((len(Q), len(names), 3))
    for k, q in enumerate(Q):
        for c, v in zip(coords, q):
            c.setValue(s, float(v), False)
        m.realizePosition(s)
        for i, n in enumerate(names):
            p = m.getBodySet().get(n).getPositionInGround(s)
            out[k, i] = [p.get(0), p.get(1), p.get(2)]
    return out


def body_positions_mujoco(model, names, Q) -> np.ndarray:
    import mujoco

    from flycompile.sim.mjmodel import compile_mjmodel, qpos_indices

    m = compile_mjmodel(model, kinematics_only=True)
    d = mujoco.MjData(m)
    adr = qpos_indices(m, model.dof_names)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
    out = np.empty((len(Q), len(names), 3))
    for k, q in enumerate(Q):
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        out[k] = d.xpos[ids]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--poses", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--spec", type=Path, default=None, help="spec to check (default: the bundled foreleg)")
    a = ap.parse_args()
    spec = Path(a.spec) if a.spec else default_spec()
    paper = Path(spec).resolve() == Path(default_spec()).resolve()
    model = flycompile.load_model(spec)
    lo, hi = model.q_range().T
    Q = lo + (hi - lo) * np.random.default_rng(a.seed).random((a.poses, len(lo)))
    dofs, muscles = list(model.dof_names), list(model.muscle_names)
    with tempfile.TemporaryDirectory() as tmp:
        ours = flycompile.compile_model(model, "osim").write(Path(tmp))[0]
        L_ours, R_ours = OpenSimMomentArms(ours, dofs=dofs, muscles=muscles).evaluate(Q)
        if paper:
            L_paper, R_paper = OpenSimMomentArms(PAPER, dofs=dofs, muscles=muscles).evaluate(Q)
        L_mj, R_mj = MujocoMomentArms(model).evaluate(Q)
        bodies = [b.name for b in model.bodies]
        P_os = body_positions_opensim(ours, bodies, dofs, Q)
    P_mj = body_positions_mujoco(model, bodies, Q)
    print(f"{spec}: {a.poses} random poses, {len(muscles)} MTUs x {len(dofs)} DoFs, {len(bodies)} bodies")
    if paper:
        print("1. our .osim vs the paper's .osim (both in OpenSim 4.6)")
        print(f"   MTU length   max rel error {np.max(np.abs(L_ours / L_paper - 1)):.3g}   (promise 1e-6)")
        print(f"   moment arm   max abs error {np.max(np.abs(R_ours - R_paper)):.3g} mm (promise 1e-6 mm)")
    print("2. our MJCF (MuJoCo) vs our .osim (OpenSim)")
    print(f"   tendon length max rel error {np.max(np.abs(L_mj / L_ours - 1)):.3g}   (promise 1e-6)")
    print(f"   moment arm    max abs error {np.max(np.abs(R_mj - R_ours)):.3g} mm (promise 1e-6 mm)")
    print(f"   body origins  max abs error {np.max(np.linalg.norm(P_mj - P_os, axis=-1)):.3g} mm (promise 1e-6 mm)")


if __name__ == "__main__":
    main()
