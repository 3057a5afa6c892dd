"""Build specs/drosophila/foreleg.yaml from the paper's OpenSim model: a reproducible, checked curation.

Run from the repository root:  python -m specs.drosophila.generators.make_foreleg [--out PATH] [--osim PATH]

What it does (every step is code, so the spec can be regenerated and diffed):

1. imports ``source/flymimic_best_combined.osim`` (Özdil, Ning et al. 2025, FlyMimic,
   Apache-2.0; byte-identical copy of the paper's ``best_combined.osim``) with
   :func:`flycompile.importers.import_osim`, units mm, g, s (the file says
   ``length_units m`` but its numbers are mm/g/s: gravity 9806.65), keeping the
   Thorax and the left foreleg (coxa, trochanter, femur, tibia, tarsus 1-5);
2. renames the three joints (thorax_coxa, coxa_trochanter, femur_tibia) and
   keeps the .osim DoF names, so the recordings map 1:1;
3. names the positive direction of every DoF from the model's geometry at
   the default pose and checks it over the DoF's range (``_positive_checks``);
4. adds the passive properties of the paper's MuJoCo variants (armature,
   damping, stiffness, per-DoF spring reference);
5. declares each muscle's literature role (``literature_roles.yaml``: Soler
   et al. 2004; Azevedo et al. 2024, via the data README) as actions, mapped to
   a DoF and sign by step 3, and checks each against the model's moment arm (−dL/dq, central differences
   of :func:`flycompile.kinematics.path_length`) at the default pose, over the
   DoF's range and at 200 random poses; disagreements and sign flips are
   written into the spec (provenance source and comments), never hidden;
6. adds IK landmarks (ThC, CTr, FTi, TiTa, Claw) and copies the meshes used.

Deterministic: same inputs → byte-identical YAML (fixed seed, fixed rounding in comments).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np

from flycompile.importers import write_spec_yaml
from flycompile.model.kinematics import body_transforms
from flycompile.model.lower import lower
from flycompile.spec.language import Spec
from specs.drosophila.generators import common
from specs.drosophila.generators.common import (
    DROSO,
    N_RANDOM,
    OSIM,
    PAPER,
    PASSIVE,
    SEED,
    SRC,
    Geometry,
    angle,
    fmt,
    import_source,
    stl_vertices,
    wrap,
)

OUT = DROSO / "foreleg.yaml"
KEEP = r"^(Thorax|LF(Coxa|Trochanter|Femur|Tibia|Tarsus[1-5]))$"

PASSIVE_SRC = f"{PAPER}, MuJoCo variants (FlyMimic)"

JOINT_NAMES = {"joint_LFCoxa": "thorax_coxa", "joint_LFTrochanter": "coxa_trochanter", "joint_LFTibia": "femur_tibia"}

# Per-DoF spring reference of the paper's MuJoCo variants, rad: the species data the imitation study reads too
# (specs/drosophila/data/study.yaml, stated once there); the other passive properties are the same on every DoF
# (common.PASSIVE).
SPRING_REF = common.study_spring_ref()

# (positive name, negative name) of each DoF (common.DIRECTIONS by the foreleg's DoF names); _positive_checks()
# verifies them on the model and fails otherwise.
DIRECTIONS = {f"joint_LF{k}": v for k, v in common.DIRECTIONS.items()}
# A declared literature role -> (DoF, anatomical direction name in DIRECTIONS)
ROLE_MOTION = {role: (f"joint_LF{k}", motion) for role, (k, motion) in common.ROLE_MOTION.items()}
GROUP_OF_JOINT = {"thorax_coxa": "ThC", "coxa_trochanter": "CTr", "femur_tibia": "FTi"}

# Segment lengths between the 3D keypoints of the two recordings described in the data README (median over
# frames, mm), measured once from their bundled copies in data/recordings/ (*_pose3d.csv); used only to choose the
# CTr landmark.
KEYPOINT_CTR_FTI = {"grooming (SeqIKPy, Anipose)": 0.7308, "walking (DeepFly3D)": 0.7312}
KEYPOINT_TITA_CLAW = {"grooming (SeqIKPy, Anipose)": 0.5991, "walking (DeepFly3D)": 0.7847}


# ----------------------------------------------------------------------------- helpers
def build_model(data: dict):
    return lower(Spec.model_validate(data))


class ForelegGeometry(Geometry):
    """The foreleg's points in the Thorax frame (joint centres by body), with the shared moment arms and poses."""

    def points(self, q) -> dict:
        Ts = body_transforms(self.m, q)
        Tt = np.linalg.inv(Ts["Thorax"])
        return {b: (Tt @ Ts[b][:, 3])[:3] for b in ("LFCoxa", "LFTrochanter", "LFTibia", "LFTarsus1")}


def _positive_checks(g: ForelegGeometry) -> dict[str, str]:
    """Check DIRECTIONS on the model; returns one comment per DoF.  Thorax frame: x anterior, y left, z dorsal."""
    P = g.cached_points

    tests = {
        # quantity whose sign names the positive direction, the sign expected, what it means
        "joint_LFCoxa_yaw": (lambda q: P(q)["LFTrochanter"][1], +1, "d(y of CTr)/dq > 0: the coxa tip moves laterally (+y, left)"),
        "joint_LFCoxa_pitch": (lambda q: P(q)["LFTrochanter"][0], -1, "d(x of CTr)/dq < 0: the coxa tip moves posteriorly"),
        "joint_LFCoxa_roll": (lambda q: P(q)["LFTibia"][0], -1,
                              "rotation about the coxa's long axis; d(x of FTi)/dq < 0: the femur tip moves posteriorly"),
        "joint_LFTrochanter_yaw": (lambda q: P(q)["LFTibia"][1], -1, "d(y of FTi)/dq < 0: the femur tip moves medially"),
        "joint_LFTrochanter_pitch": (lambda q: angle(P(q)["LFCoxa"], P(q)["LFTrochanter"], P(q)["LFTibia"]), +1,
                                     "the coxa-femur angle (ThC-CTr-FTi) opens"),
        "joint_LFTrochanter_roll": (lambda q: P(q)["LFTarsus1"][1], -1,
                                    "rotation about the femur's long axis; d(y of TiTa)/dq < 0: the tibia tip swings medially"),
        "joint_LFTibia_pitch": (lambda q: angle(P(q)["LFTrochanter"], P(q)["LFTibia"], P(q)["LFTarsus1"]), -1,
                                "the femur-tibia angle (CTr-FTi-TiTa) closes"),
    }
    out = {}
    for name, (f, sign, what) in tests.items():
        i = g.idx[name]
        d0 = g.d(f, g.q0, i)
        if np.sign(d0) != sign:
            raise SystemExit(f"{name}: positive direction '{DIRECTIONS[name][0]}' contradicts the model ({what}: got {d0:+.3g})")
        vals = np.array([g.d(f, q, i) for q in g.along_range(i)])
        agree = float(np.mean(np.sign(vals) == sign))
        rng = "the same sign over the whole range" if agree == 1.0 else \
            f"NOT over the whole range: the same sign at {100 * agree:.0f}% of 41 points of the range"
        unit = "rad/rad" if "angle" in what else "mm/rad"  # angle tests vs point-velocity tests
        out[name] = f"positive = {DIRECTIONS[name][0]}: {what} ({fmt(d0, 2)} {unit} at the default pose; {rng})"
    return out


def _action(g: ForelegGeometry, muscle, role: str, role_src: str) -> tuple[dict, str, str]:
    """The declared action, its model check as a comment line, and a short verdict for the provenance."""
    dof, motion = ROLE_MOTION[role]
    pos, neg = DIRECTIONS[dof]
    direction = "positive" if motion == pos else "negative"
    sign = 1 if direction == "positive" else -1
    i = g.idx[dof]
    r0, rr, rq, rmid = g.arms(i)[muscle.name]
    xs = np.linspace(*g.m.dofs[i].range, len(rr))
    frac = float(np.mean(np.sign(rq) == sign))
    wrong = np.sign(rr) != sign
    wrong_mid = np.sign(rmid) != sign
    um = 1000.0
    detail = (f"{role} = {dof} {direction}: moment arm {fmt(r0 * um)} um at the default pose, "
              f"{fmt(rr.min() * um)}..{fmt(rr.max() * um)} um over the {dof} range (others at default); "
              f"sign as declared in {100 * frac:.0f}% of {N_RANDOM} random poses (all DoFs varied)")
    if np.sign(r0) != sign:
        verdict = f"the MODEL DISAGREES with the literature role ({role}) at the default pose"
        check = "disagrees at the default pose"
    elif wrong.any():
        verdict = (f"the sign FLIPS over the {dof} range ({role}: opposite for q in "
                   f"[{xs[wrong].min():.2f}, {xs[wrong].max():.2f}] rad, others at default)")
        check = "agrees at the default pose, flips over the DoF's range"
    else:
        verdict = ""
        check = "agrees over the DoF's range"
    if wrong_mid.any():
        # the paper's Fig. 3D protocol (other DoFs at mid-range) can disagree where the default-pose sweep does not
        verdict += ("; " if verdict else "") + (
            f"with the other DoFs at mid-range the sign FLIPS for q in "
            f"[{xs[wrong_mid].min():.2f}, {xs[wrong_mid].max():.2f}] rad (41-point sweep)")
        check += "; flips over the range with the others at mid-range"
    act = {"dof": dof, "direction": direction, "role": role, "source": f"{role_src}; sign checked on the model: {check}"}
    return act, detail + (f" -> {verdict}" if verdict else f" -> agrees over the whole {dof} range"), verdict


def _group(model, muscle) -> str:
    """The joint a muscle spans (its first and last path bodies), by the renamed joint names."""
    first, last = muscle.path[0].body, muscle.path[-1].body
    chain = []
    cur = last
    while cur != first and cur != "ground":
        j = model.joint_of(cur)
        if j.dofs:
            chain.append(j.name)
        cur = j.parent
    if cur != first or len(chain) != 1:
        raise SystemExit(f"{muscle.name}: spans {chain or 'no'} DoF joints from {first} to {last}; expected exactly one")
    return GROUP_OF_JOINT[chain[0]]


# ----------------------------------------------------------------------------- the curation
def make(out: Path, osim: Path) -> list[str]:
    warnings: list[str] = []
    data = import_source(osim, KEEP, warnings)
    roles = common.literature_roles()
    role_src = f"{roles.source} (role)"
    comments: dict[tuple, str] = {}

    # joints: rename; DoF passive properties
    for j in data["joints"]:
        j["name"] = JOINT_NAMES[j["name"]]
    passive = lambda v: {"value": v, "provenance": "literature", "source": PASSIVE_SRC}  # noqa: E731
    for j in data["joints"]:
        for dof in j["dofs"]:
            n = dof["name"]
            new = {k: dof[k] for k in ("name", "axis", "range", "default")}
            new["positive"] = DIRECTIONS[n][0]
            # The .osim clamps only ThC roll and FTi pitch (OpenSim 4.6 defaults `clamped` to false), but
            # a muscle-driven simulation needs every anatomical range enforced: without limits the coxa
            # leaves its range under full activation. Our choice, not the paper's; the ranges are the paper's.
            new["clamped"] = True
            new["stiffness"] = passive(PASSIVE["stiffness"])
            new["spring_ref"] = SPRING_REF[n]
            new["damping"] = passive(PASSIVE["damping"])
            new["armature"] = passive(PASSIVE["armature"])
            dof.clear()
            dof.update(new)

    # meshes: copy the files used, reference them relative to the spec
    mesh_dir = out.parent / "meshes"
    mesh_dir.mkdir(parents=True, exist_ok=True)
    for b in data["bodies"]:
        for mesh in b.get("meshes", []):
            src = Path(mesh["file"])
            dst = mesh_dir / src.name
            if src.resolve() != dst.resolve():
                shutil.copyfile(src, dst)
            mesh["file"] = f"meshes/{src.name}"
        b["provenance"] = {"kind": "literature", "source": SRC}

    # landmarks are chosen below; the .osim's markers (m_coxa, ...) sit at the same body origins
    data.pop("landmarks", None)
    model = build_model(data)
    g = ForelegGeometry(model)

    # DoF directions, checked on the model
    checks = _positive_checks(g)
    for ji, j in enumerate(data["joints"]):
        for di, dof in enumerate(j["dofs"]):
            comments[("joints", ji, "dofs", di)] = checks[dof["name"]]

    # muscles: group, actions checked against the model, provenance
    muscles = []
    for mi, mu in enumerate(data["muscles"]):
        mm = model.muscle(mu["name"])
        entry = roles.muscles[mu["name"]]
        miller, lit, declared = entry.number, entry.role, entry.declared
        actions, lines, verdicts = [], [], []
        for role in declared:
            act, line, verdict = _action(g, mm, role, role_src)
            actions.append(act)
            lines.append(line)
            if verdict:
                verdicts.append(verdict)
        r0 = [g.arms(i)[mm.name][0] for i in range(len(model.dofs))]
        spanned = ", ".join(f"{n.replace('joint_LF', '')} {fmt(r * 1000)}" for n, r in zip(model.dof_names, r0) if abs(r) > 1e-9)
        head = f"{'Miller ' + miller + ', ' if miller else ''}{mu['name']}: literature role {lit} ({roles.source})"
        if any("rotation" in r for r in declared):
            head += (". The direction of rotation is read from the muscle's name (anterior/posterior rotator: the "
                     "rotation moving the femur tip anteriorly/posteriorly); the sources give no sign convention")
        comments[("muscles", mi)] = "\n".join([head, f"model moment arms (-dL/dq, um) at the default pose: {spanned}"] + lines)
        new = {"name": mu["name"], "group": _group(model, mm)}
        new.update({k: v for k, v in mu.items() if k not in ("name", "provenance")})
        new["actions"] = actions
        src = SRC + ("; model check: " + "; ".join(verdicts) if verdicts else "")
        new["provenance"] = {"kind": "literature", "source": src}
        muscles.append(new)
    data["muscles"] = muscles

    # landmarks for inverse kinematics
    Ts = body_transforms(model)
    org = {b: Ts[b][:3, 3] for b in ("LFCoxa", "LFTrochanter", "LFFemur", "LFTibia", "LFTarsus1", "LFTarsus5")}
    d_tro = float(np.linalg.norm(org["LFTibia"] - org["LFTrochanter"]))
    d_fem = float(np.linalg.norm(org["LFTibia"] - org["LFFemur"]))
    kp = ", ".join(f"{k} {v:.3f}" for k, v in KEYPOINT_CTR_FTI.items())
    t5 = model.body("LFTarsus5")
    verts = stl_vertices(out.parent / model.body("LFTarsus5").meshes[0].file) * np.asarray(t5.meshes[0].scale)
    # distal direction of tarsus 5: the direction from the Tarsus4 origin to the Tarsus5 origin (the chain's axis),
    # expressed in the Tarsus5 frame (welded, so a fixed rotation)
    T45 = np.linalg.inv(Ts["LFTarsus5"]) @ Ts["LFTarsus4"]
    axis = -T45[:3, 3] / np.linalg.norm(T45[:3, 3])
    tip = verts[int(np.argmax(verts @ axis))]
    claw = [float(x) for x in np.round(tip, 6)]
    tita_claw = float(np.linalg.norm(Ts["LFTarsus5"][:3, :3] @ tip + Ts["LFTarsus5"][:3, 3] - org["LFTarsus1"]))
    kp2 = ", ".join(f"{k} {v:.3f}" for k, v in KEYPOINT_TITA_CLAW.items())
    origin = lambda b: {"kind": "derived", "source": f"origin of {b} (joint centre) in {SRC}"}  # noqa: E731
    data["landmarks"] = [
        {"name": "ThC", "body": "LFCoxa", "pos": [0.0, 0.0, 0.0], "provenance": origin("LFCoxa")},
        {"name": "CTr", "body": "LFTrochanter", "pos": [0.0, 0.0, 0.0], "provenance": origin("LFTrochanter")},
        {"name": "FTi", "body": "LFTibia", "pos": [0.0, 0.0, 0.0], "provenance": origin("LFTibia")},
        {"name": "TiTa", "body": "LFTarsus1", "pos": [0.0, 0.0, 0.0], "provenance": origin("LFTarsus1")},
        {"name": "Claw", "body": "LFTarsus5", "pos": claw,
         "provenance": {"kind": "derived", "source": "distal tip of LFTarsus5.stl (FlyMimic mesh): the vertex farthest "
                        "along the Tarsus4->Tarsus5 direction, rounded to 1e-6 mm"}},
    ]
    comments[("landmarks",)] = (
        "Landmarks for inverse kinematics, named as the 3D keypoints of NeuroMechFly/DeepFly3D (LF_ThC, ..., LF_Claw).\n"
        f"CTr is the coxa-trochanter joint (LFTrochanter origin), not the trochanter-femur weld (LFFemur origin): the "
        f"keypoints' CTr-FTi distance ({kp} mm, median) is closer to LFTrochanter-LFTibia ({d_tro:.3f} mm) than to "
        f"LFFemur-LFTibia ({d_fem:.3f} mm), and NeuroMechFly's femur (which includes the trochanter) starts at that joint.\n"
        f"Claw: the mesh tip puts TiTa-Claw at {tita_claw:.3f} mm (keypoints: {kp2} mm, median); the Tarsus5 origin "
        f"alone would give {float(np.linalg.norm(org['LFTarsus5'] - org['LFTarsus1'])):.3f} mm.")

    # meshes: the STL vertices are metres (see the comment), the .osim's scale 1000 makes them mm
    cox = stl_vertices(out.parent / model.body("LFCoxa").meshes[0].file)
    cox_len = float(np.linalg.norm(org["LFTrochanter"] - org["LFCoxa"]))
    comments[("bodies",)] = (
        "Bodies, masses, centres of mass and inertias exactly as in the .osim (mm, g).\n"
        f"Mesh scale 1000: the STL vertices are in metres (LFCoxa.stl spans {np.ptp(cox[:, 2]):.3g} along z; the coxa is "
        f"{cox_len:.3f} mm from ThC to CTr), so the .osim's scale_factors 1000 give mm; the data README's 'meshes in mm' "
        "does not hold for the files.")
    comments[("joints",)] = (
        "Joints as in the .osim (CustomJoints, successive rotations), renamed; DoF names kept from the .osim. "
        "Thorax frame: x anterior, y left, z dorsal.\n"
        "Passive properties (armature+damping+stiffness, the paper's third passive condition): armature 5e-4 g*mm^2, "
        f"damping 0.02 uN*mm*s/rad, stiffness 0.4 uN*mm/rad, spring_ref per DoF ({PASSIVE_SRC}); set a value to 0 in a "
        "spec that `extends` this one for the other conditions.")
    comments[("muscles",)] = (
        "Muscle parameters and path points exactly as in the .osim (Millard2012EquilibriumMuscle, rigid tendon, "
        "default curves; OpenSim's damped Millard model uses an active force-length minimum of 0, as the file states).\n"
        "Actions: the literature role, mapped to a DoF and sign by the DoF directions above, then checked against the "
        f"model's moment arm (-dL/dq, central differences); the checks below were computed by make_foreleg.py (seed {SEED}).")

    spec = {
        "flycompile": 1,
        "name": "drosophila_foreleg",
        "description": ("Left foreleg of Drosophila melanogaster with 7 DoFs (thorax-coxa 3, coxa-trochanter 3, "
                        "femur-tibia 1) and 15 muscle-tendon units: the paper's OpenSim model (" + PAPER +
                        ", FlyMimic), Thorax and left foreleg only."),
        "units": data["units"],
        "gravity": data["gravity"],
        "provenance": {"kind": "literature", "source": SRC},
        "credits": ("Model, meshes and muscle parameters: FlyMimic, " + PAPER + " (Apache-2.0); model authors "
                    "Gizem Ozdil, Chuanfang Ning (.osim credits). Muscle roles: Soler et al. 2004; Azevedo et al. 2024. "
                    "Curated by specs/drosophila/make_foreleg.py; see NOTICE."),
        "bodies": data["bodies"],
        "joints": data["joints"],
        "muscles": data["muscles"],
        "landmarks": data["landmarks"],
    }
    # the curated spec must still be a valid spec
    build_model(spec)
    header = ("Drosophila left foreleg (7 DoFs, 15 MTUs), generated by make_foreleg.py from source/flymimic_best_combined.osim\n"
              f"({PAPER}, FlyMimic, Apache-2.0). Do not edit by hand: change make_foreleg.py and rerun it.\n"
              "Units: mm, g, s, rad; forces uN, torques uN*mm.")
    comments = {k: wrap(v) for k, v in comments.items()}
    write_spec_yaml(spec, out, header=header, comments=comments)
    return warnings


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT, help="output spec (meshes are copied next to it, in meshes/)")
    ap.add_argument("--osim", type=Path, default=OSIM, help="the paper's .osim")
    a = ap.parse_args(argv)
    for w in make(a.out, a.osim):
        print(f"warning: {w}", file=sys.stderr)
    print(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
