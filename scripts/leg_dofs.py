"""What the coxa-trochanter yaw and roll cost the middle and hind legs' kinematics (issue 18, item 2: the DoF decision).

    python scripts/leg_dofs.py [--ref 1eaa7af] [-o results/leg_dofs]

For each side of the DeepFly3D six-leg walking (``data/recordings``; a right leg's keypoints mirrored onto the left
spec, as ``scripts/make_sixleg_motion.py`` does), IK with the settings of the fitted motions (``IK_MOTION`` of
``scripts/make_motions.py``, the body yaw/roll estimated from left-right symmetry undone, as in
``walking_df3d_sixleg_symmetric.npz``) on the 7-DoF leg at git revision REF (the last one whose hind leg had the
3-DoF CTr), three ways:

* ``3-DoF CTr``: yaw, pitch and roll free (the least-acceleration path picks the null-space direction);
* ``CTr yaw held at 0`` (NeuroMechFly v2's 2-DoF CTr);
* ``CTr yaw and roll held at 0`` (a 1-DoF CTr hinge: what ``hindleg.yaml`` is now, ``make_legs.LOCKED``);

and, for a leg ``make_legs.LOCKED`` gives a 1-DoF CTr, the same IK on the working tree's spec itself (``spec as
generated``: no lock, the DoFs are absent).  Per side and way: the keypoint residuals (median / 95th percentile, um)
of CTr, FTi and TiTa and of the worst of the three per frame, and the share of the right leg's frames inside the left
leg's recorded range per DoF.  Writes ``leg_dofs.json`` and ``leg_dofs.md`` atomically; deterministic (seeded IK).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "scripts"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import flycompile  # noqa: E402
from flycompile.experiments.ik import solve_ik  # noqa: E402
from flycompile.ik.align import symmetry_rotation  # noqa: E402
from flycompile.io import atomic_write_text  # noqa: E402
from flycompile.motion.formats import read_table  # noqa: E402
from make_motions import IK_MOTION, WALK_KP  # noqa: E402
from make_sixleg_motion import mirrored_keypoints  # noqa: E402
from specs.drosophila.generators.make_legs import LOCKED  # noqa: E402

SPECS = ROOT / "specs" / "drosophila"
LEGS = {"LM": "midleg", "LH": "hindleg"}
FITTED = ("CTr", "FTi", "TiTa")
KEYS = ("Coxa_yaw", "Coxa_pitch", "Coxa_roll", "Trochanter_yaw", "Trochanter_pitch", "Trochanter_roll", "Tibia_pitch")


def ways(leg: str) -> dict:
    y, r = f"joint_{leg}Trochanter_yaw", f"joint_{leg}Trochanter_roll"
    return {"3-DoF CTr": {}, "CTr yaw held at 0": {y: 0.0}, "CTr yaw and roll held at 0": {y: 0.0, r: 0.0}}


def solve(model, leg: str, side: str, lock: dict, rotation: dict, tmp: Path) -> dict:
    kp = WALK_KP if side == leg else mirrored_keypoints(WALK_KP, side, tmp / f"{side}.csv")
    cfg = dict(IK_MOTION, keypoints=str(kp), leg=leg, plot=False, lock=lock,
               rotation_xyz_deg=list(rotation["rotation_xyz_deg_left" if side == leg
                                              else "rotation_xyz_deg_right_mirrored"]))
    res = solve_ik(model, cfg, rng=np.random.default_rng(0))
    good = res["selected"] & res["valid"]
    E = 1000.0 * res["errors_mm"][good]
    cols = [list(res["landmarks"]).index(n) for n in FITTED]
    stat = lambda x: [round(float(np.median(x)), 1), round(float(np.percentile(x, 95)), 1)]  # noqa: E731
    out = {n: stat(E[:, c]) for n, c in zip(FITTED, cols)}
    out["worst"] = stat(E[:, cols].max(axis=1))
    out["q_deg"] = dict(zip(res["dofs"], np.degrees(res["q"][good]).T))
    return out


def spec_at(ref: str, stem: str, tmp: Path) -> Path:
    text = subprocess.run(["git", "show", f"{ref}:specs/drosophila/{stem}.yaml"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout
    (tmp / "meshes").exists() or (tmp / "meshes").symlink_to(SPECS / "meshes")
    path = tmp / f"{stem}_{ref}.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", default="1eaa7af", help="the git revision of the 7-DoF legs (default: 1eaa7af)")
    ap.add_argument("-o", "--out", default=str(ROOT / "results" / "leg_dofs"))
    a = ap.parse_args(argv)
    rotation = symmetry_rotation(read_table(WALK_KP), [("LF", "RF"), ("LM", "RM"), ("LH", "RH")],
                                 ["ThC", "CTr", "FTi", "TiTa", "Claw"])
    result = {"ref": a.ref, "ik": {k: v for k, v in IK_MOTION.items() if k != "leg"},
              "symmetry_rotation_deg": {"yaw": rotation["yaw_deg"], "roll": rotation["roll_deg"]}, "legs": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for leg, stem in LEGS.items():
            models = {w: (flycompile.load_model(spec_at(a.ref, stem, tmp)), lock) for w, lock in ways(leg).items()}
            if leg in LOCKED:
                models["spec as generated"] = (flycompile.load_model(SPECS / f"{stem}.yaml"), {})
            right = "R" + leg[1]
            legres = {}
            for w, (model, lock) in models.items():
                print(f"{leg}: {w}", flush=True)
                sides = {s: solve(model, leg, s, lock, rotation, tmp) for s in (leg, right)}
                L, R = sides[leg].pop("q_deg"), sides[right].pop("q_deg")
                inside = {d.replace(f"joint_{leg}", ""): round(100.0 * float(np.mean((R[d] >= L[d].min()) &
                                                                                   (R[d] <= L[d].max()))), 1)
                          for d in L if np.ptp(L[d]) > 0}
                legres[w] = {"residual_um": sides, "right_inside_left_range_pct": inside}
            result["legs"][leg] = legres
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "leg_dofs.json", json.dumps(result, indent=1) + "\n")
    lines = ["Keypoint residuals of the walking IK, median / 95th percentile (um); 'worst' = the worst of CTr, FTi, "
             "TiTa on each frame.", "",
             "| leg | CTr | side | CTr | FTi | TiTa | worst |", "|---|---|---|---|---|---|---|"]
    for leg, legres in result["legs"].items():
        for w, r in legres.items():
            for side, s in r["residual_um"].items():
                lines.append(f"| {leg} | {w} | {side} | " + " | ".join(f"{s[k][0]:.0f} / {s[k][1]:.0f}"
                                                                     for k in (*FITTED, "worst")) + " |")
    lines += ["", "Share of the right leg's frames inside the left leg's recorded range (%):", "",
              "| leg | CTr | " + " | ".join(KEYS) + " |", "|---|---|" + "---|" * len(KEYS)]
    for leg, legres in result["legs"].items():
        for w, r in legres.items():
            p = r["right_inside_left_range_pct"]
            lines.append(f"| {leg} | {w} | " + " | ".join(f"{p[k]:.0f}" if k in p else "—" for k in KEYS) + " |")
    atomic_write_text(out / "leg_dofs.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out / 'leg_dofs.json'} and {out / 'leg_dofs.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
