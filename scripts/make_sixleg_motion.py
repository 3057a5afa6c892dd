"""Write data/motions/walking_df3d_sixleg.npz: the DeepFly3D walking recording's six legs through IK, one motion.

    python scripts/make_sixleg_motion.py [--out data/motions] [--report data/motions/walking_df3d_sixleg.json]
    python scripts/make_sixleg_motion.py --symmetry     # walking_df3d_sixleg_symmetric.npz (+ .json), see below

Each leg is solved by the `ik` experiment with exactly the conventions of the foreleg's held-out walking motion
(``walking_df3d_lf.npz``; ``IK_MOTION`` of scripts/make_motions.py: landmarks ThC, CTr, FTi, TiTa, thorax axes,
segment scaling, the model's ranges as bounds, the null-space path of least acceleration, quintic resampling to
500 Hz), on the leg's own spec: foreleg.yaml for LF, midleg.yaml for LM, hindleg.yaml for LH.

The right legs: fly.yaml builds them by mirroring the left specs through the thorax's sagittal (xz) plane
(y -> -y), so a right leg at the angles q is the mirror image of its left leg at the same q.  The right legs'
keypoints are therefore mirrored (y -> -y, in the recording's NeuroMechFly-aligned thorax axes: the LF and RF
ThC points are at y = +0.27 and -0.27 mm) and solved on the left spec; the angles are written under the right
leg's DoF names (joint_LM... -> joint_RM...).  This is the same solve as IK on the right leg of fly.yaml.

All six legs share one time axis (the same recording rows, the same resampling); a sample is good (``mask``) only
where it is good on every leg; each leg's own bad samples are in the motion's provenance (``bad_samples_by_leg``,
which the six-leg replay scores each leg by) and counted in the report.  The report (JSON) gives, per leg, the
keypoint residuals, the frames at a joint limit per DoF and the bad samples: a leg whose IK fails (large
residuals, many limit hits; e.g. a leg whose recorded range exceeds the spec's) is reported there, not hidden.
Deterministic: the IK is seeded (seed 0) and its restarts are seeded from it; the files carry no time stamp.

``--symmetry``: the same, with the body's yaw and roll in the recording's thorax axes estimated from the left–right
symmetry of the legs (:func:`flycompile.ik.align.symmetry_rotation`: the rotation for which the left legs' mean
keypoints are the mirror images of the right legs') and undone in every leg's alignment (``rotation_xyz_deg``
of ``ik``, mirrored for the right legs), into ``walking_df3d_sixleg_symmetric.npz``.  Why: DeepFly3D's aligner
puts every thorax–coxa point at a template constant, so a fly that sits yawed in the rig is not rotated back,
and its left and right legs then walk at angles a symmetric gait does not explain (data/motions/README.md).
An estimate: it assumes the fly's mean posture over the trial is symmetric.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from flycompile import load_model  # noqa: E402
from flycompile.experiments.ik import InverseKinematics  # noqa: E402
from flycompile.io import atomic_write_text  # noqa: E402
from flycompile.motion.core import Motion  # noqa: E402
from flycompile.motion.formats import load_motion, read_table, save_motion  # noqa: E402
from make_motions import IK_MOTION, WALK_KP, r6, residual_table  # noqa: E402  (the foreleg's conventions)

SPECS = Path("specs") / "drosophila"
LEGS = ("LF", "LM", "LH", "RF", "RM", "RH")  # fly.yaml's order
LEFT_SPEC = {"F": "foreleg.yaml", "M": "midleg.yaml", "H": "hindleg.yaml"}
OUT_NAME = "walking_df3d_sixleg.npz"
SYMMETRIC_NAME = "walking_df3d_sixleg_symmetric.npz"


def mirrored_keypoints(src: Path, leg: str, dst: Path) -> Path:
    """The right leg `leg`'s keypoint columns as the left leg's (R -> L, y -> -y), with the time column."""
    table = read_table(src)
    left = "L" + leg[1]
    names = [c for c in table.columns if c.startswith(leg + "_")]
    if not names:
        raise SystemExit(f"{src}: no columns {leg}_*")
    cols = {"time_s": table.col("time_s")}
    for c in names:
        x = np.asarray(table.col(c), dtype=float)
        cols[left + c[len(leg):]] = -x if c.endswith("_y") else x
    header = ",".join(cols)
    rows = np.stack(list(cols.values()), axis=1)
    text = header + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n"
    atomic_write_text(dst, text)
    return dst


def solve_leg(leg: str, tmp: Path, rotation: dict | None = None) -> tuple[Motion, dict]:
    """IK of one leg on its left spec; the motion under fly.yaml's DoF names of `leg`, and the IK summary.

    ``rotation``: :func:`flycompile.ik.align.symmetry_rotation`'s result, whose body rotation is undone."""
    left = "L" + leg[1]
    spec = ROOT / SPECS / LEFT_SPEC[leg[1]]
    model = load_model(spec)
    kp = WALK_KP if leg == left else mirrored_keypoints(WALK_KP, leg, tmp / f"{leg}_mirrored_pose3d.csv")
    cfg = dict(IK_MOTION, keypoints=str(kp), leg=left, plot=False)
    if rotation is not None:
        cfg["rotation_xyz_deg"] = list(rotation["rotation_xyz_deg_left" if leg == left
                                                else "rotation_xyz_deg_right_mirrored"])
    res = InverseKinematics().run(model, config=cfg, seed=0, outdir=tmp / leg)
    m = load_motion(tmp / leg / "motion_bout1.npz", model)
    names = tuple(d.replace(left, leg, 1) if leg != left else d for d in m.dof_names)
    s = res.summary
    lo, hi = model.q_range().T
    def named(d: dict) -> dict:  # the left spec's DoF names -> this leg's (fly.yaml's)
        return {k.replace(left, leg, 1): v for k, v in d.items()}

    report = {"spec": spec.name, "mirrored": leg != left, "residual": residual_table(s),
              "limit_hits": named(s["limit_hits"]), "bad_frames_100hz": s["bad_frames"],
              "range_deg": named(s["range_deg"]),
              "samples_500hz": m.n_frames, "bad_samples_500hz": int((~m.mask).sum()),
              "max_outside_range_deg": float(np.degrees(max(0.0, float(np.max(lo - m.q)), float(np.max(m.q - hi)))))}
    return Motion(t=m.t, q=m.q, qd=m.qd, qdd=m.qdd, mask=m.mask, dof_names=names, source=m.source,
                  provenance=m.provenance), report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "data" / "motions"))
    ap.add_argument("--report", default=None, help="report JSON (default: <out>/<motion name>.json)")
    ap.add_argument("--symmetry", action="store_true",
                    help="undo the body yaw/roll estimated from the legs' left-right symmetry (see the docstring)")
    a = ap.parse_args(argv)
    out = Path(a.out).resolve()
    out_name = SYMMETRIC_NAME if a.symmetry else OUT_NAME
    report_path = Path(a.report).resolve() if a.report else out / (Path(out_name).stem + ".json")
    os.chdir(ROOT)  # relative recording paths, so the files name no absolute path
    out.mkdir(parents=True, exist_ok=True)
    motions, report = {}, {"keypoints": WALK_KP.name, "ik": {k: v for k, v in IK_MOTION.items() if k != "leg"},
                           "legs": {}}
    rotation = None
    if a.symmetry:
        from flycompile.ik.align import symmetry_rotation

        rotation = symmetry_rotation(read_table(WALK_KP), [("LF", "RF"), ("LM", "RM"), ("LH", "RH")],
                                     ["ThC", "CTr", "FTi", "TiTa", "Claw"])
        report["symmetry_rotation"] = rotation
        print(f"symmetry: body yaw {rotation['yaw_deg']:.2f} deg, roll {rotation['roll_deg']:.2f} deg; left-right "
              f"asymmetry of the mean keypoints {1000 * rotation['rms_before_mm']:.0f} -> "
              f"{1000 * rotation['rms_after_mm']:.0f} um rms", flush=True)
    with tempfile.TemporaryDirectory(prefix="flycompile-sixleg-") as tmp:
        for leg in LEGS:
            print(f"ik: {leg}", flush=True)
            motions[leg], report["legs"][leg] = solve_leg(leg, Path(tmp), rotation)
    t = motions[LEGS[0]].t
    for leg, m in motions.items():
        if m.t.shape != t.shape or not np.array_equal(m.t, t):
            raise SystemExit(f"{leg}: the IK motion's time axis differs from {LEGS[0]}'s")
    fly = load_model(ROOT / SPECS / "fly.yaml")
    names = [d for leg in LEGS for d in motions[leg].dof_names]
    if sorted(names) != sorted(fly.dof_names):
        raise SystemExit(f"the legs' DoFs do not match fly.yaml's: {sorted(set(names) ^ set(fly.dof_names))}")
    cat = {k: np.concatenate([getattr(motions[leg], k) for leg in LEGS], axis=1) for k in ("q", "qd", "qdd")}
    order = [names.index(d) for d in fly.dof_names]
    mask = np.logical_and.reduce([motions[leg].mask for leg in LEGS])
    prov = {"procedure": "scripts/make_sixleg_motion.py: IK per leg (scripts/make_motions.py IK_MOTION), right legs "
                         "mirrored onto the left specs", "keypoints": WALK_KP.as_posix(),
            "bad_samples_per_leg": {leg: int((~motions[leg].mask).sum()) for leg in LEGS},
            # each leg's own bad samples (rows of this file): the six-leg replay scores a leg on its own good
            # samples (flycompile.experiments.replay_fly.leg_mask), not only where every leg is good
            "bad_samples_by_leg": {leg: np.flatnonzero(~motions[leg].mask).tolist() for leg in LEGS}}
    if rotation is not None:
        prov["symmetry_rotation"] = {k: rotation[k] for k in ("yaw_deg", "roll_deg", "rms_before_mm", "rms_after_mm",
                                                               "method")}
        prov["procedure"] += "; the body yaw/roll estimated from left-right symmetry undone in every leg's alignment"
    motion = Motion(t=t, q=cat["q"][:, order], qd=cat["qd"][:, order], qdd=cat["qdd"][:, order], mask=mask,
                    dof_names=tuple(fly.dof_names), source=f"IK of {WALK_KP.name}, six legs" + (", body yaw/roll by symmetry undone" if rotation else ""),
                    provenance=prov)
    save_motion(motion, out / out_name)
    report.update({"motion": out_name, "samples": int(len(t)), "bad_samples_all_legs": int((~mask).sum())})
    atomic_write_text(report_path, json.dumps(r6(report), indent=1) + "\n")
    for leg in LEGS:
        r = report["legs"][leg]
        res = ", ".join(f"{k} {v['median_um']:.0f}/{v['p95_um']:.0f}" for k, v in r["residual"].items())
        lim = {d: v["fraction"] for d, v in r["limit_hits"].items() if v.get("fraction")}
        print(f"{leg}: residual median/p95 µm {res}; bad samples {r['bad_samples_500hz']}; at a limit: "
              + (", ".join(f"{d} {100 * f:.0f} %" for d, f in lim.items()) or "none"))
    print(f"wrote {out / out_name} and {report_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
