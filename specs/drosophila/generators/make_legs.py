"""Build specs/drosophila/midleg.yaml, hindleg.yaml and fly.yaml: the middle and hind legs by homology, and the whole fly.

Run from the repository root:  python -m specs.drosophila.generators.make_legs [--outdir DIR]

No muscle data is published for the middle and hind legs of *Drosophila*: their geometry is
measured (NeuroMechFly v2 / FlyMimic), their joint ranges are estimated from recorded walking (both sides),
and their muscles are placed by homology with the paper's foreleg (``foreleg.yaml``).  Every
estimated number is written as an estimate (``provenance: estimated`` and a ``source`` saying
how), and the reasoning is in the comments of the written YAML.  What it does, per leg
(``LM``: middle, ``LH``: hind; 15 MTUs each, the foreleg's):

1. **Bodies** from ``source/flymimic_best_combined.osim`` (FlyMimic, where these legs are
   welded to the thorax): frames, masses, centres of mass, inertias and the FlyMimic meshes,
   in the foreleg's Thorax frame (x anterior, y left, z dorsal).  Their segment vectors are
   NeuroMechFly v2's (``source/nmf_legs_LF_LM_LH.json``, flygym 1.2.1): checked to agree
   within ``NMF_TOL_MM`` (``_check_nmf``), and NeuroMechFly's joint axes are checked to be the
   foreleg's.
2. **DoF structure** (the decision, see ``DOF_NOTE``): NeuroMechFly's legs have a 2-DoF
   coxa-trochanter (pitch, roll) on a femur that includes the trochanter, and no trochanter
   body; the foreleg has the paper's 3-DoF CTr (yaw, pitch, roll) and a trochanter body.
   These legs keep the foreleg's DoFs and names (ThC yaw/pitch/roll about x/y/z, CTr
   yaw/pitch/roll about x/y/z, FTi pitch about y), placed at NeuroMechFly's joint centres, except
   the DoFs ``LOCKED`` takes away: the hind leg's CTr is a 1-DoF hinge (pitch; 5 DoFs, the
   middle leg 7); the CTr joint moves the femur (trochanter included), as in NeuroMechFly; the
   CTr yaw is the one DoF NeuroMechFly does not have.
3. **Ranges and default pose** (estimated; ``leg_ranges.py``): inverse kinematics
   (``flycompile.experiments.ik``) of the keypoints of every recording the project has for the
   leg -- the DeepFly3D six-leg walking (``data/recordings``, NeuroMechFly-aligned), this leg and
   its right-hand partner mirrored onto it -- with the CTr yaw held at 0 where the leg has one
   (NeuroMechFly's 2-DoF CTr, so the pose is unique); range = the pooled recorded range widened by
   max(10 deg, 25 % of the span) each side (no literature ranges found); default = this leg's own
   recorded frame nearest its median pose; CTr yaw: the foreleg's range, default 0.
4. **Passive joint properties** copied from the foreleg (the paper's MuJoCo values, the same on
   every DoF), spring reference = the default pose: estimates.
5. **Muscles by homology** (``HOMOLOGUES``: all 15 of the foreleg's; each DoF's drive both ways on the recorded
   walking is measured by ``leg_coverage.py``, and a DoF short of it needs a stated reason, ``UNCOVERED_REASON``): each foreleg MTU's path points are moved
   segment by segment (``Transfer``): along the segment's proximal->distal axis scaled by the
   segment length ratio, across it by the ratio of segment widths measured on the meshes, in the
   segment's own frame -- except the coxal-rim insertions of the thorax-coxa muscles, which keep
   their place relative to the thorax at the default poses (see ``Transfer``); thoracic origins
   move with the thorax-coxa joint centre, scaled by the coxal width ratio.
   Physiology is the homologue's; the fibre and tendon slack lengths are scaled by the MTU
   length ratio at the default poses (so each muscle works at its homologue's normalised fibre
   length).  The homologue's literature roles become the declared actions, checked against
   this model's moment arms (default pose, over each DoF's range, random poses), and every
   disagreement is written into the spec.
6. **fly.yaml**: the six legs on the thorax, composed with ``include:`` (left legs as they are,
   right legs mirrored through the thorax's sagittal plane, renamed).

Deterministic: same inputs -> byte-identical YAML (fixed seeds, fixed rounding in comments).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np

from flycompile.importers import write_spec_yaml
from flycompile.model.kinematics import body_transforms, path_length
from flycompile.model.lower import lower
from flycompile.spec.language import Spec
from specs.drosophila.generators import common, leg_coverage, leg_ranges
from specs.drosophila.generators.common import (
    DROSO,
    FORELEG,
    N_RANDOM,
    NMF_JSON,
    OSIM,
    PAPER,
    PASSIVE,
    ROLE_MOTION,
    SEED,
    SRC,
    angle,
    find_mesh,
    fmt,
    import_source,
    require,
    stl_vertices,
    wrap,
)

WALKING = leg_ranges.WALKING

NMF = "NeuroMechFly v2"  # flygym 1.2.1
NMF_FULL = "NeuroMechFly v2 (flygym 1.2.1)"

LEGS = {
    "LM": {"file": "midleg.yaml", "name": "drosophila_midleg", "word": "middle"},
    "LH": {"file": "hindleg.yaml", "name": "drosophila_hindleg", "word": "hind"},
}
SEGMENTS = ("Coxa", "Femur", "Tibia", "Tarsus1", "Tarsus2", "Tarsus3", "Tarsus4", "Tarsus5")
NMF_TOL_MM = 0.005  # agreement required between the .osim's and NeuroMechFly's segment vectors (measured: 2.2 um)

# ----------------------------------------------------------------------------- the homology (the choice, and why)
# Which of the foreleg's 15 MTUs have a homologue on the middle and hind legs: all of them (issue 18, item 2: a muscle
# for every DoF).  The three thoracic legs of an insect are serial homologues, and this rule ASSUMES that their
# musculature repeats: no per-leg muscle data is published for the middle (T2) and hind (T3) legs of Drosophila.
# What the sources say (checked): Soler et al. 2004 (Development 131:6041) describe the muscles and tendons of the
# adult leg, revisiting Miller's (1950) description, whose numbering the foreleg's roles keep
# (data/literature_roles.yaml); Azevedo et al. 2024 (Nature, FANC connectome) map the target muscle of each left
# front-leg motor neuron; the MANC annotation (Marin et al. 2024, eLife) groups neurons across segments into serial
# sets, which it used to type the motor neurons.  So: the T1 muscles are known; that T2 and T3 have the same set
# is an assumption, written as such in every muscle's source.  The coverage measure (leg_coverage.py) is the check
# that decides whether the set is enough: every DoF driven both ways on the recorded walking poses of the leg and
# its right partner, or a stated reason (UNCOVERED_REASON).  The smaller scaffolds of the first version (7 and 8
# MTUs) left the CTr yaw and roll driven one way only on every frame.
HOMOLOGY_REASON = (
    "all 15 of the foreleg's MTUs, by serial homology of the three thoracic legs (ASSUMED: no muscle data is "
    "published for the Drosophila middle or hind leg; Soler et al. 2004 describe the adult leg's muscles and tendons "
    "after Miller 1950, Azevedo et al. 2024 map the T1 (front-leg) motor neurons to their target muscles, and the "
    "MANC connectome's annotation (Marin et al. 2024) groups motor neurons into sets serially repeated across the "
    "three leg neuromeres); the set is checked by the coverage on the recorded walking (below), not assumed to be "
    "enough")
FORELEG_MTUS = ["LFC_tergopleural_promotor_a", "LFC_tergopleural_promotor_b", "LFC_pleural_remotor_and_abductor",
                "LFC_pleural_promotor", "LFC_sternal_anterior_rotator", "LFC_sternal_posterior_rotator",
                "LFC_sternal_adductor", "LFF_trochanter_flexor_b", "LFF_sterno-tergo-trochanter_extensor_a",
                "LFF_sterno-tergo-trochanter_extensor_b", "LFF_accesory_trochanter_flexor", "LFF_trochanter_extensor",
                "LFF_trochanter_flexor_a", "LFTibia_flex_93434", "LFTibia_extensor_93932"]
HOMOLOGUES = {"LM": FORELEG_MTUS, "LH": FORELEG_MTUS}

# A DoF that the transferred MTUs do not drive both ways on at least leg_coverage.COVERED_SHARE of the recorded frames
# needs a reason here (make_legs.py stops otherwise), written into the spec's description and muscle comments.  The
# reasons are what the model shows (the muscles' own checks below them in the YAML), not anatomy.
UNCOVERED_REASON = {
    ("LH", "Tibia_pitch"): (
        "the foreleg has only two FTi MTUs (one flexor, one extensor), one per direction, so where the transferred one "
        "fails nothing else pulls the {missing} way (see the tibia muscles' own checks)"),
}

# ----------------------------------------------------------------------------- DoFs a leg does not have
# The hind leg's coxa-trochanter is a 1-DoF hinge (pitch): its CTr yaw and roll are not DoFs (held at 0, the
# identity, so nothing is folded into the frames).  A modelling decision (issue 18, item 2: "lock it ... as a
# documented choice"), made on two measurements (scripts/leg_dofs.py, results/leg_dofs/README.md):
# - the keypoints do not need them: IK of both hind legs of the DeepFly3D walking with CTr yaw and roll held at 0
#   fits the CTr, FTi and TiTa keypoints within a few um of the 3-DoF CTr's residuals (LOCK_COST_UM);
# - no muscle is for them: the foreleg's 15 MTUs declare no action on CTr yaw or roll (no literature role), and
#   on the 7-DoF hind leg their side-effect drive could not carry those DoFs' torque on held-out walking (results/
#   fit_hindleg_both/README.md: 63-68 % of the frames infeasible without reserves, 11-13 % with reserves on those
#   two DoFs alone).
# NeuroMechFly v2's legs have no CTr yaw either.  The middle leg keeps both: its keypoints need the CTr roll
# (LOCK_COST_UM) and its fitted muscles drive it on the held-out right middle leg (results/fit_midleg_sym/).
LOCKED = {"LH": ("Trochanter_yaw", "Trochanter_roll")}
# the notes written into the specs (dof_note, lock_note, description) describe this one structure, the 1-DoF CTr
if any(set(v) != {"Trochanter_yaw", "Trochanter_roll"} for v in LOCKED.values()):
    raise SystemExit("make_legs.LOCKED: the spec notes describe only a 1-DoF CTr (no CTr yaw and roll); extend them")
#: scripts/leg_dofs.py's measurement (results/leg_dofs/leg_dofs.json): median / 95th-percentile keypoint residual
#: (um, worst of CTr, FTi, TiTa per frame) of the walking IK, 3-DoF CTr -> CTr yaw and roll held at 0, per side
LOCK_COST_UM = {"LH": {"LH": ((21, 49), (28, 49)), "RH": ((23, 51), (33, 58))},
                "LM": {"LM": ((20, 42), (44, 86)), "RM": ((15, 47), (40, 85))}}


def locked(leg: str) -> tuple[str, ...]:
    """The DoF keys (Coxa_yaw, ...) of the foreleg's 7 that `leg` does not have (LOCKED)."""
    return LOCKED.get(leg, ())


# ----------------------------------------------------------------------------- ranges and the default pose
# The IK settings, the branch bounds and the margin are leg_ranges.py's (shared with scripts/leg_ranges.py and the
# tests, which recompute the shares of recorded frames the specs claim).
IK, BRANCH_DEG = leg_ranges.IK, leg_ranges.BRANCH_DEG
MARGIN_MIN_DEG, MARGIN_FRAC, margin_deg = leg_ranges.MARGIN_MIN_DEG, leg_ranges.MARGIN_FRAC, leg_ranges.margin_deg

# Passive joint properties: the foreleg's (common.PASSIVE: the paper's MuJoCo variants, the same on every DoF), copied.

# (positive, negative) as the foreleg's (common.DIRECTIONS, keyed without the LF prefix);
# _positive_checks() verifies each on this leg's model
DIRECTIONS = common.DIRECTIONS
# The foreleg's names of the CTr yaw and roll describe their effect at the foreleg's pose (femur tip medial, tibia tip
# medial).  At the middle and hind legs' default poses (femur pointing laterally / posterolaterally) the same axes
# move the femur tip and the tibia tip mainly anteriorly, so those two DoFs are named, and checked, by that effect.
MID_HIND_DIRECTIONS = {
    "Trochanter_yaw": ("femur anterior swing", "femur posterior swing"),
    "Trochanter_roll": ("anterior rotation", "posterior rotation"),
}

def directions(key: str) -> tuple[str, str]:
    return MID_HIND_DIRECTIONS.get(key, DIRECTIONS[key])


UM = 1000.0

DOF_NOTE = (
    "DoF structure (a decision, not a measurement): {NMF}'s legs have a 2-DoF coxa-trochanter (pitch, roll) moving "
    "a femur that includes the trochanter, and no trochanter body; the paper's foreleg has a 3-DoF CTr (yaw, pitch, "
    "roll) and a trochanter body. This leg keeps {kept}, their order, axes and names (so one rename "
    "LF->{leg} maps every DoF) at {NMF}'s joint centres; its CTr joint moves the femur (trochanter included, as in "
    "{NMF} and the FlyMimic meshes: there is no {leg} trochanter mesh).{yaw}")
DOF_NOTE_YAW = (" The CTr yaw is the one DoF {NMF} does not have: range copied from the foreleg's, default 0 ({NMF}'s "
                "2-DoF CTr).")


def dof_note(leg: str) -> str:
    kept = "the foreleg's DoFs but the CTr yaw and roll" if locked(leg) else "the foreleg's 7 DoFs"
    yaw = "" if locked(leg) else DOF_NOTE_YAW.format(NMF=NMF)
    return DOF_NOTE.format(NMF=NMF, leg=leg, kept=kept, yaw=yaw)


# ----------------------------------------------------------------------------- small helpers
def q(value, source: str, kind: str = "estimated") -> dict:
    return {"value": float(value), "provenance": kind, "source": source}


def dof_key(name: str) -> str:
    """joint_LMCoxa_yaw -> Coxa_yaw."""
    return name.split("_", 1)[1][2:]


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def rotation_between(a, b) -> np.ndarray:
    """The smallest rotation taking unit vector a onto unit vector b (Rodrigues)."""
    a, b = unit(a), unit(b)
    v, c = np.cross(a, b), float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def triangles(path: Path, scale, shift=(0.0, 0.0, 0.0)) -> np.ndarray:
    return (stl_vertices(path) * np.asarray(scale, float) + np.asarray(shift, float)).reshape(-1, 3, 3)


def mesh_width(tris: np.ndarray, distal) -> float:
    """Mean distance of the mesh surface from the segment axis (origin -> distal), area-weighted, over the middle
    60 % of the segment's length (the joint ends excluded); independent of the mesh's tessellation."""
    L = float(np.linalg.norm(distal))
    u = np.asarray(distal, float) / L
    c = tris.mean(axis=1)
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    a = c @ u
    r = np.linalg.norm(c - a[:, None] * u, axis=1)
    sel = (a > 0.2 * L) & (a < 0.8 * L)
    return float(np.sum(area[sel] * r[sel]) / np.sum(area[sel]))


_HULLS: dict = {}


def inside_hull(points, tris) -> np.ndarray:
    """Whether each point lies inside the convex hull of a mesh (triangulated once per mesh)."""
    from scipy.spatial import ConvexHull, Delaunay

    key = id(tris)
    if key not in _HULLS:
        v = tris.reshape(-1, 3)
        _HULLS[key] = (tris, Delaunay(v[ConvexHull(v).vertices]))  # keep tris alive: id() stays unique
    return _HULLS[key][1].find_simplex(np.asarray(points, float)) >= 0


# ----------------------------------------------------------------------------- the foreleg (the homologues)
class Foreleg:
    """The bundled foreleg: its spec data as written (relative mesh paths) and the lowered model."""

    def __init__(self):
        import yaml

        import flycompile

        self.raw = yaml.safe_load(require(FORELEG, "the bundled foreleg spec").read_text(encoding="utf-8"))
        self.model = flycompile.load_model(FORELEG)
        self.muscles = {m["name"]: m for m in self.raw["muscles"]}
        self.thorax = next(b for b in self.raw["bodies"] if b["name"] == "Thorax")


# ----------------------------------------------------------------------------- segment frames and the transfer
class Segments:
    """Per leg: origin (proximal joint centre), distal joint centre and frame of each segment, and the widths."""

    def __init__(self, model, leg: str, mesh_file):
        self.leg = leg
        m = model
        T = lambda b: np.asarray(m.joint_of(b).parent_frame.translation, float)  # noqa: E731
        for b in (f"{leg}Coxa", f"{leg}Tibia"):
            assert m.joint_of(b).child_frame.is_identity(), b
        self.thc = T(f"{leg}Coxa")  # in the Thorax frame
        if leg == "LF":
            # the foreleg's femur segment is trochanter + femur, in the trochanter frame (origin = CTr)
            weld = m.joint_of("LFFemur").parent_frame
            assert not any(weld.rotation_xyz), "the trochanter-femur weld is a translation"
            self.femur_shift = {"LFTrochanter": np.zeros(3), "LFFemur": np.asarray(weld.translation, float)}
            femur_distal = self.femur_shift["LFFemur"] + T("LFTibia")
            coxa_distal = T("LFTrochanter")
            femur_meshes = [("LFTrochanter", np.zeros(3)), ("LFFemur", self.femur_shift["LFFemur"])]
        else:
            self.femur_shift = {f"{leg}Femur": np.zeros(3)}
            femur_distal = T(f"{leg}Tibia")
            coxa_distal = T(f"{leg}Femur")
            femur_meshes = [(f"{leg}Femur", np.zeros(3))]
        self.distal = {"coxa": coxa_distal, "femur": femur_distal, "tibia": T(f"{leg}Tarsus1")}
        self.length = {k: float(np.linalg.norm(v)) for k, v in self.distal.items()}
        self.axis = {k: unit(v) for k, v in self.distal.items()}

        def tri(body, shift=np.zeros(3)):
            mesh = m.body(body).meshes[0]
            return triangles(Path(mesh_file(mesh.file)), mesh.scale, shift)

        self.tris = {"thorax": tri("Thorax"), "coxa": tri(f"{leg}Coxa"),
                     "femur": np.concatenate([tri(b, s) for b, s in femur_meshes]), "tibia": tri(f"{leg}Tibia")}
        self.width = {k: mesh_width(self.tris[k], self.distal[k]) for k in self.distal}

    def segment_of(self, body: str) -> tuple[str, np.ndarray]:
        """(segment, offset of the body frame in the segment frame) of a path-point body."""
        if body == "Thorax":
            return "thorax", np.zeros(3)
        if body == f"{self.leg}Coxa":
            return "coxa", np.zeros(3)
        if body in self.femur_shift:
            return "femur", self.femur_shift[body]
        if body == f"{self.leg}Tibia":
            return "tibia", np.zeros(3)
        raise KeyError(body)


class Transfer:
    """Foreleg point -> the same anatomical point on another leg (see the module docstring, step 5).

    A point is split into its component along the segment's axis (proximal joint -> distal joint), scaled by the
    length ratio, and its component across the axis, scaled by the width ratio and turned by the smallest rotation
    between the two axes.  In which frame: the segment's own frame (its joint axes are body-fixed, so a muscle keeps
    its place relative to the hinge it works), except the coxal-rim insertions of the thorax-coxa muscles, which
    keep their place relative to the thorax at the default poses: those muscles are named and act by where they
    sit on the body (promotor anterior, remotor posterior, abductor lateral, adductor medial), and the coxa frames of
    the middle and hind legs are turned by their large ThC roll (~110 and ~145 deg at rest, against ~15 deg for
    the foreleg), so the coxa frame would carry an insertion to another side of the body.
    """

    def __init__(self, src: Segments, dst: Segments, src_model, dst_model):
        self.src, self.dst = src, dst
        self.axial = {k: dst.length[k] / src.length[k] for k in dst.length}
        self.transverse = {k: dst.width[k] / src.width[k] for k in dst.width}
        self.rot = {k: rotation_between(src.axis[k], dst.axis[k]) for k in dst.axis}
        self.thorax_scale = self.transverse["coxa"]
        self.body = {"thorax": "Thorax", "coxa": f"{dst.leg}Coxa", "femur": f"{dst.leg}Femur", "tibia": f"{dst.leg}Tibia"}

        def coxa_at_rest(model, leg):  # rotation of the coxa frame in the thorax frame, at the default pose
            Ts = body_transforms(model)
            return (np.linalg.inv(Ts["Thorax"]) @ Ts[f"{leg}Coxa"])[:3, :3]

        self.R_src, self.R_dst = coxa_at_rest(src_model, src.leg), coxa_at_rest(dst_model, dst.leg)
        self.rest_axis = (self.R_src @ src.axis["coxa"], self.R_dst @ dst.axis["coxa"])
        self.rest_rot = rotation_between(*self.rest_axis)

    def _map(self, seg, p, u, u2, rot):
        a = float(p @ u)
        t = p - a * u
        return self.axial[seg] * a * u2 + self.transverse[seg] * (rot @ t)

    def point(self, body: str, pos, *, rest: bool = False) -> tuple[str, np.ndarray, str]:
        """(body, position, segment) on this leg; rest=True: a coxal-rim insertion of a thorax-coxa muscle."""
        seg, shift = self.src.segment_of(body)
        p = np.asarray(pos, float) + shift
        if seg == "thorax":
            return self.body[seg], self.dst.thc + self.thorax_scale * (p - self.src.thc), seg
        if rest and seg == "coxa":
            v = self._map(seg, self.R_src @ p, *self.rest_axis, self.rest_rot)  # in the thorax frame, at rest
            return self.body[seg], self.R_dst.T @ v, seg
        return self.body[seg], self._map(seg, p, self.src.axis[seg], self.dst.axis[seg], self.rot[seg]), seg

    def describe(self) -> str:
        f = lambda d: ", ".join(f"{k} x{d[k]:.3f}" for k in ("coxa", "femur", "tibia"))  # noqa: E731
        return (f"along each segment (length ratio, {self.dst.leg}/LF): {f(self.axial)}; across it (width ratio, mean "
                f"distance of the mesh surface from the segment axis over its middle 60 %): {f(self.transverse)}; "
                f"thoracic origins relative to the ThC joint centre x{self.thorax_scale:.3f} (the coxal width ratio: "
                "the origins surround the coxal rim). Frame: the segment's own (joint axes are body-fixed), except "
                "the coxal-rim insertions of the thorax-coxa muscles, kept in place relative to the thorax at the "
                "default poses (they act by where they sit on the body; the middle and hind coxa frames are turned by "
                f"their ThC roll: the coxa axes at rest differ by {math.degrees(math.acos(np.clip(self.rest_axis[0] @ self.rest_axis[1], -1, 1))):.1f} deg)")


# ----------------------------------------------------------------------------- moment arms and checks
class Geometry(common.Geometry):
    """The generators' moment arms and pose sampling (common.Geometry) on this leg's model, with the
    direction-test points named by joint (ThC, CTr, FTi, TiTa) for any leg."""

    def __init__(self, model, leg: str):
        super().__init__(model)
        self.leg = leg

    def points(self, q) -> dict:
        Ts = body_transforms(self.m, q)
        Tt = np.linalg.inv(Ts["Thorax"])
        L = self.leg
        return {k: (Tt @ Ts[b][:, 3])[:3] for k, b in (("ThC", f"{L}Coxa"), ("CTr", f"{L}Femur" if L != "LF" else "LFTrochanter"),
                                                      ("FTi", f"{L}Tibia"), ("TiTa", f"{L}Tarsus1"))}

    def arms_default(self) -> np.ndarray:
        """(n_dof, n_muscle) moment arms at the default pose."""
        return np.array([[v[0] for v in self.arms(i).values()] for i in range(len(self.m.dofs))])


def _positive_checks(g: Geometry) -> dict[str, str]:
    """The foreleg's direction tests (make_foreleg.py) on this leg's model at its default pose (thorax frame), with
    the CTr yaw and roll tested by their effect here (MID_HIND_DIRECTIONS)."""
    P = g.cached_points

    tests = {
        "Coxa_yaw": (lambda x: P(x)["CTr"][1], +1, "d(y of CTr)/dq > 0: the coxa tip moves laterally (+y, left)"),
        "Coxa_pitch": (lambda x: P(x)["CTr"][0], -1, "d(x of CTr)/dq < 0: the coxa tip moves posteriorly"),
        "Coxa_roll": (lambda x: P(x)["FTi"][0], -1,
                      "rotation about the coxa's long axis; d(x of FTi)/dq < 0: the femur tip moves posteriorly"),
        "Trochanter_yaw": (lambda x: P(x)["FTi"][0], +1, "d(x of FTi)/dq > 0: the femur tip moves anteriorly"),
        "Trochanter_pitch": (lambda x: angle(P(x)["ThC"], P(x)["CTr"], P(x)["FTi"]), +1,
                             "the coxa-femur angle (ThC-CTr-FTi) opens"),
        "Trochanter_roll": (lambda x: P(x)["TiTa"][0], +1,
                            "rotation about the femur's long axis; d(x of TiTa)/dq > 0: the tibia tip swings anteriorly"),
        "Tibia_pitch": (lambda x: angle(P(x)["CTr"], P(x)["FTi"], P(x)["TiTa"]), -1,
                        "the femur-tibia angle (CTr-FTi-TiTa) closes"),
    }
    out = {}
    for name in g.m.dof_names:
        key = dof_key(name)
        f, sign, what = tests[key]
        i = g.idx[name]
        d0 = g.d(f, g.q0, i)
        if np.sign(d0) != sign:
            raise SystemExit(f"{name}: positive direction '{directions(key)[0]}' contradicts the model ({what}: got {d0:+.3g})")
        vals = np.array([g.d(f, x, i) for x in g.along_range(i)])
        agree = float(np.mean(np.sign(vals) == sign))
        rng = "the same sign over the whole range" if agree == 1.0 else \
            f"NOT over the whole range: the same sign at {100 * agree:.0f}% of 41 points of the range"
        u = "rad/rad" if "angle" in what else "mm/rad"
        out[name] = f"positive = {directions(key)[0]}: {what} ({fmt(d0, 2)} {u} at the default pose; {rng})"
    return out


def _action(g: Geometry, muscle: str, role: str, leg: str, role_src: str) -> tuple[dict, str, str]:
    """The declared action (the homologue's role), its check on this model, and a verdict for the provenance."""
    key, motion = ROLE_MOTION[role]
    dof = f"joint_{leg}{key}"
    pos, _ = directions(key)
    direction = "positive" if motion == pos else "negative"
    sign = 1 if direction == "positive" else -1
    i = g.idx[dof]
    r0, rr, rq, rmid = g.arms(i)[muscle]
    xs = np.linspace(*g.m.dofs[i].range, len(rr))
    frac = float(np.mean(np.sign(rq) == sign))
    wrong, wrong_mid = np.sign(rr) != sign, np.sign(rmid) != sign
    detail = (f"{role} = {dof} {direction}: moment arm {fmt(r0 * UM)} um at the default pose, "
              f"{fmt(rr.min() * UM)}..{fmt(rr.max() * UM)} um over the {dof} range (others at default); "
              f"sign as declared in {100 * frac:.0f}% of {N_RANDOM} random poses (all DoFs varied)")
    if np.sign(r0) != sign:
        verdict, check = f"the MODEL DISAGREES with the homologue's role ({role}) at the default pose", \
            "disagrees at the default pose"
    elif wrong.any():
        verdict = (f"the sign FLIPS over the {dof} range ({role}: opposite for q in "
                   f"[{xs[wrong].min():.2f}, {xs[wrong].max():.2f}] rad, others at default)")
        check = "agrees at the default pose, flips over the DoF's range"
    else:
        verdict, check = "", "agrees over the DoF's range"
    if wrong_mid.any():
        verdict += ("; " if verdict else "") + (f"with the other DoFs at mid-range the sign FLIPS for q in "
                                                f"[{xs[wrong_mid].min():.2f}, {xs[wrong_mid].max():.2f}] rad (41-point sweep)")
        check += "; flips over the range with the others at mid-range"
    act = {"dof": dof, "direction": direction, "role": role,
           "source": f"the foreleg homologue's role ({role_src}), assumed for this leg; sign checked on this model: {check}"}
    return act, detail + (f" -> {verdict}" if verdict else f" -> agrees over the whole {dof} range"), verdict


# ----------------------------------------------------------------------------- geometry of one leg
def _check_nmf(leg: str, bodies: dict, nmf: dict, other_thc: dict) -> str:
    """The .osim's leg (welded there) against NeuroMechFly v2's table: segment vectors and joint axes."""
    by = {b["body"]: b for b in nmf[leg]}
    worst = 0.0
    for seg in SEGMENTS[1:]:
        a = np.asarray(bodies[f"{leg}{seg}"]["frame"]["translation"], float)
        b = np.asarray(by[f"{leg}{seg}"]["pos"], float)
        worst = max(worst, float(np.linalg.norm(a - b)))
        if any(bodies[f"{leg}{seg}"]["frame"].get("rotation_xyz", [0, 0, 0])) or by[f"{leg}{seg}"]["quat"] != [1.0, 0.0, 0.0, 0.0]:
            raise SystemExit(f"{leg}{seg}: a rotated segment frame; the transfer assumes aligned frames")
    if worst > NMF_TOL_MM:
        raise SystemExit(f"{leg}: the .osim's segment vectors differ from {NMF}'s by {worst:.4g} mm > {NMF_TOL_MM}")
    axes = {j["name"]: j["axis"] for b in nmf[leg] for j in b["joints"]}
    want = {f"joint_{leg}Coxa_yaw": [1.0, 0.0, 0.0], f"joint_{leg}Coxa": [0.0, 1.0, 0.0], f"joint_{leg}Coxa_roll": [0.0, 0.0, 1.0],
            f"joint_{leg}Femur": [0.0, 1.0, 0.0], f"joint_{leg}Femur_roll": [0.0, 0.0, 1.0], f"joint_{leg}Tibia": [0.0, 1.0, 0.0]}
    for k, v in want.items():
        if axes.get(k) != v:
            raise SystemExit(f"{NMF}: {k} has axis {axes.get(k)}, expected {v} (the foreleg's)")
    # the ThC positions: the .osim's Thorax origin is not NeuroMechFly's, so compare the offset from the other leg
    a = np.asarray(bodies[f"{leg}Coxa"]["frame"]["translation"], float) - other_thc["osim"]
    b = np.asarray(by[f"{leg}Coxa"]["pos"], float) - other_thc["nmf"]
    d = float(np.linalg.norm(a - b))
    return (f"Segment vectors (joint centre to joint centre) agree with {NMF_FULL} (source/nmf_legs_LF_LM_LH.json) within "
            f"{worst * UM:.2f} um; the ThC offset from the {other_thc['leg']} ThC within {d * UM:.1f} um (the .osim's "
            f"Thorax origin is not {NMF}'s). Joint axes as {NMF}'s (ThC x, y, z; CTr y, z; FTi y), which are the "
            "foreleg's.")


def _bodies(leg: str, fore: Foreleg, out_dir: Path, warnings: list) -> tuple[list, dict]:
    data = import_source(OSIM, rf"^(Thorax|{leg}({'|'.join(SEGMENTS)}))$", warnings)
    bodies = {b["name"]: b for b in data["bodies"]}
    # the Thorax exactly as the foreleg writes it (the fly composes the legs on one shared Thorax)
    th = bodies["Thorax"]
    for k in ("mass", "com", "inertia", "frame"):
        if th[k] != fore.thorax[k]:
            raise SystemExit(f"Thorax {k} differs from foreleg.yaml's")
    mesh_dir = out_dir / "meshes"
    mesh_dir.mkdir(parents=True, exist_ok=True)
    out = []
    for b in data["bodies"]:
        if b["name"] == "Thorax":
            out.append(copy.deepcopy(fore.thorax))
            continue
        for mesh in b.get("meshes", []):
            src = Path(mesh["file"])
            dst = mesh_dir / src.name
            if src.resolve() != dst.resolve():
                shutil.copyfile(src, dst)
            mesh["file"] = f"meshes/{src.name}"
        b["provenance"] = {"kind": "literature", "source": f"{SRC}, where this leg is welded to the thorax; segment "
                           f"vectors as {NMF}'s"}
        out.append(b)
    return out, data


def _dofs(leg: str, fore: Foreleg, ranges: dict, default: dict, prov: dict) -> list:
    out = []
    for d in fore.model.dofs:
        key = dof_key(d.name)
        if key in locked(leg):
            continue
        name = f"joint_{leg}{key}"
        lo, hi = ranges[key]
        out.append({"name": name, "axis": list(d.axis), "range": [lo, hi], "default": default[key],
                    "positive": directions(key)[0], "clamped": True,
                    "stiffness": q(PASSIVE["stiffness"], "copied from the foreleg (the paper's MuJoCo variants, the "
                                   "same on every DoF)"),
                    "spring_ref": default[key],
                    "damping": q(PASSIVE["damping"], "copied from the foreleg (the paper's MuJoCo variants)"),
                    "armature": q(PASSIVE["armature"], "copied from the foreleg (the paper's MuJoCo variants)"),
                    "provenance": prov[key]})
    return out


def _joints(leg: str, bodies: list, dofs: list) -> list:
    """The three joints, placed where the .osim welds the bodies (`bodies` still carry their weld frames)."""
    by = {b["name"]: b for b in bodies}
    of = lambda seg: [d for d in dofs if dof_key(d["name"]).startswith(seg + "_")]  # noqa: E731
    spec = [("thorax_coxa", "Thorax", f"{leg}Coxa", of("Coxa")), ("coxa_trochanter", f"{leg}Coxa", f"{leg}Femur",
            of("Trochanter")), ("femur_tibia", f"{leg}Femur", f"{leg}Tibia", of("Tibia"))]
    joints = []
    for name, parent, child, ds in spec:
        frame = copy.deepcopy(by[child]["frame"])
        joints.append({"name": name, "parent": parent, "child": child, "parent_frame": frame, "dofs": ds,
                       "provenance": {"kind": "literature", "source": f"joint centre: the origin of {child} in {SRC} "
                                      f"(= {NMF}'s); axes {NMF}'s"}})
    return joints


def _unweld(bodies: list, joints: list) -> list:
    """The bodies with the weld frames of the joints' children removed (a joint places them now)."""
    children = {j["child"] for j in joints}
    out = copy.deepcopy(bodies)
    for b in out:
        if b["name"] in children:
            b.pop("frame", None)
    return out


def _landmarks(leg: str, model) -> list:
    t5 = model.body(f"{leg}Tarsus5")
    verts = stl_vertices(find_mesh(Path(t5.meshes[0].file).name)) * np.asarray(t5.meshes[0].scale)
    Ts = body_transforms(model)
    T45 = np.linalg.inv(Ts[f"{leg}Tarsus5"]) @ Ts[f"{leg}Tarsus4"]
    axis = -T45[:3, 3] / np.linalg.norm(T45[:3, 3])
    tip = [float(x) for x in np.round(verts[int(np.argmax(verts @ axis))], 6)]
    origin = lambda b: {"kind": "derived", "source": f"origin of {b} (joint centre) in {SRC}"}  # noqa: E731
    return [
        {"name": "ThC", "body": f"{leg}Coxa", "pos": [0.0, 0.0, 0.0], "provenance": origin(f"{leg}Coxa")},
        {"name": "CTr", "body": f"{leg}Femur", "pos": [0.0, 0.0, 0.0], "provenance": origin(f"{leg}Femur")},
        {"name": "FTi", "body": f"{leg}Tibia", "pos": [0.0, 0.0, 0.0], "provenance": origin(f"{leg}Tibia")},
        {"name": "TiTa", "body": f"{leg}Tarsus1", "pos": [0.0, 0.0, 0.0], "provenance": origin(f"{leg}Tarsus1")},
        {"name": "Claw", "body": f"{leg}Tarsus5", "pos": tip,
         "provenance": {"kind": "derived", "source": f"distal tip of {leg}Tarsus5.stl (FlyMimic mesh): the vertex "
                        "farthest along the Tarsus4->Tarsus5 direction, rounded to 1e-6 mm"}},
    ]


def _spec(leg, data, bodies, joints, landmarks, muscles=()) -> dict:
    return {"flycompile": 1, "name": LEGS[leg]["name"], "units": data["units"], "gravity": data["gravity"],
            "bodies": bodies, "joints": joints, "muscles": list(muscles), "landmarks": landmarks}


def _build(spec: dict, base: Path):
    """Validate and lower spec data, with its mesh paths (relative to `base`, the spec's folder) made absolute."""
    spec = copy.deepcopy(spec)
    for b in spec["bodies"]:
        for m in b.get("meshes") or []:
            m["file"] = str((base / m["file"]).resolve())
    return lower(Spec.model_validate(spec))


# ----------------------------------------------------------------------------- ranges from walking
def _estimate_pose(leg: str, spec: dict, fore: Foreleg, base: Path) -> tuple[dict, dict, dict, str, str]:
    """Ranges from IK of every recording side the project has for this leg (leg_ranges.RECORDINGS_USED: the
    DeepFly3D walking, this leg and its right-hand partner mirrored), and the default pose from this leg's own
    frames (step 3 of the module docstring)."""
    model = _build(spec, base)
    sides = leg_ranges.solve_all(model, leg)
    own = next(a for a in sides if a.side == "L")
    dofs = own.dofs
    for a in sides:  # a branch bound reached would cut a recorded pose off: the bounds only select the branch
        for i, name in enumerate(dofs):
            key = dof_key(name)
            if key in BRANCH_DEG:
                lo_b, hi_b = BRANCH_DEG[key]
                if np.any(a.q_deg[:, i] <= lo_b + 0.01) or np.any(a.q_deg[:, i] >= hi_b - 0.01):
                    raise SystemExit(f"{a.name} ({a.recording}): {name} reaches the IK's branch bound "
                                     f"{lo_b}..{hi_b} deg; widen BRANCH_DEG in leg_ranges.py")
    Qall = np.concatenate([a.q_deg for a in sides])
    # the default pose: this leg's own recorded frame nearest its median pose (unchanged from the single-side
    # estimate, so the muscles' placement, which is made at the default pose, does not move with the ranges)
    Q = own.q_deg
    span_own = np.maximum(Q.max(axis=0) - Q.min(axis=0), 1e-9)
    med = np.median(Q, axis=0)
    k0 = int(np.argmin(np.sum(((Q - med) / span_own) ** 2, axis=1)))
    fd = {dof_key(d.name): d for d in fore.model.dofs}
    names = " and ".join(f"{a.name}{' (mirrored)' if a.side == 'R' else ''}" for a in sides)
    recs = sorted({a.recording for a in sides})
    held = ("no CTr yaw or roll (the 1-DoF CTr of the joints' note)" if locked(leg) else
            "CTr yaw held at 0")
    src_rec = (f"IK of {', '.join(recs)} (DeepFly3D tethered walking, {NMF}-aligned): {names}, {len(Qall)} frames "
               f"({', '.join(f'{a.name} {len(a.frames)}' for a in sides)}), {held}")
    ranges, default, prov = {}, {}, {}
    lines = []
    every = np.ones(len(Qall), bool)
    for i, name in enumerate(dofs):
        key = dof_key(name)
        if key == "Trochanter_yaw":
            lo, hi = fd[key].range
            ranges[key], default[key] = [float(lo), float(hi)], 0.0
            prov[key] = {"kind": "estimated", "source": f"range copied from the foreleg's (paper) CTr yaw; default 0: "
                         f"{NMF}'s 2-DoF CTr has no yaw, and the recordings cannot determine it (held at 0 in the IK); "
                         "no literature range found"}
            lines.append(f"{name}: the foreleg's range {math.degrees(lo):.1f}..{math.degrees(hi):.1f} deg, default 0")
            continue
        lo, hi, qmin, qmax, m = leg_ranges.estimate_range(Qall[:, i])
        ranges[key] = [round(math.radians(lo), 6), round(math.radians(hi), 6)]
        default[key] = round(math.radians(float(Q[k0, i])), 6)
        lo_w, hi_w = (math.degrees(x) for x in ranges[key])
        shares = [(a.name, int(leg_ranges.inside(a.q_deg[:, i], lo_w, hi_w).sum()), len(a.frames)) for a in sides]
        every &= leg_ranges.inside(Qall[:, i], lo_w, hi_w)
        per = ", ".join(f"{n} {k}/{t}" for n, k, t in shares)
        prov[key] = {"kind": "estimated", "source": (
            f"range = recorded range {qmin:.1f}..{qmax:.1f} deg widened by {m:.1f} deg each side "
            f"(max({MARGIN_MIN_DEG:g} deg, {100 * MARGIN_FRAC:g} % of the span)) from {src_rec}; frames inside: {per}; "
            f"no literature range found for this DoF ({NMF}'s leg joints are unlimited: "
            f"source/nmf_legs_LF_LM_LH.json); "
            f"default = the {leg} frame nearest its median pose")}
        own_i = f"{leg} {Q[:, i].min():.1f}..{Q[:, i].max():.1f}"
        other = ", ".join(f"{a.name} {a.q_deg[:, i].min():.1f}..{a.q_deg[:, i].max():.1f}"
                          for a in sides if a is not own)
        lines.append(f"{name}: recorded {own_i}, {other} deg -> range {lo:.1f}..{hi:.1f}, default {Q[k0, i]:.1f} "
                     f"(inside: {per})")
    fits = "; ".join(f"{a.name} median {np.median(a.worst_um):.1f} um, 95th percentile "
                     f"{np.percentile(a.worst_um, 95):.1f} um" for a in sides)
    note = (f"Ranges (estimates): {src_rec}. A right leg's keypoints are reflected through the thorax's sagittal "
            f"plane (y -> -y) and solved on this left leg's model: fly.yaml's right legs are these legs mirrored "
            f"through that plane, which gives the mirror-image pose at the same joint angles (flycompile.spec.mirror), "
            f"so the angles are those of the right leg's DoFs. Alignment as for the foreleg's motions (thorax axes, "
            f"ThC onto ThC, segments scaled to this model), "
            + ("the pose unique with the 1-DoF CTr" if locked(leg) else
               f"CTr yaw held at 0 ({NMF}'s 2-DoF CTr: the pose is then unique)")
            + f", bounds only selecting {NMF}'s branch (CTr pitch within -200..0 deg"
            + ("" if locked(leg) else ", CTr roll within -90..90 deg")
            + f"; no frame reaches them), frame by frame (null space 'none'). Fit, worst keypoint residual: {fits}. "
            f"Range = the pooled recorded range widened by max({MARGIN_MIN_DEG:g} deg, {100 * MARGIN_FRAC:g} % of the "
            f"span) each side; {int(every.sum())} of {len(Qall)} frames have every DoF inside. No literature ranges "
            f"were found for these DoFs ({NMF}'s MJCF leaves its leg joints unlimited: every joint of "
            f"source/nmf_legs_LF_LM_LH.json has limited: false). Default pose (estimate) = frame "
            f"{int(own.frames[k0])} of the recording, the {leg} frame nearest its per-DoF median (normalised by its "
            f"spans).\n" + "\n".join(lines))
    short = (f"{len(Qall)} recorded frames of one recording ({', '.join(recs)}: {names}), widened by "
             f"max({MARGIN_MIN_DEG:g} deg, {100 * MARGIN_FRAC:g} % of the span); {int(every.sum())} of {len(Qall)} "
             f"frames have every DoF inside")
    return ranges, default, prov, note, short


# ----------------------------------------------------------------------------- muscles by homology
def _muscles(leg: str, fore: Foreleg, model0, transfer: Transfer) -> tuple[list, str]:
    """The homologues' MTUs on this leg (positions, physiology, roles), before checking; and a note on where the
    transferred points lie (inside the convex hull of their segment's mesh, against the foreleg's own points)."""
    fm = fore.model
    Tf, Tl = body_transforms(fm), body_transforms(model0)
    muscles = []
    hulls_ok, hulls_n, fore_ok = 0, 0, 0
    for hn in HOMOLOGUES[leg]:
        h = fore.muscles[hn]
        hm = fm.muscle(hn)
        name = hn.replace("LF", leg)
        path, segs = [], []
        for p in h["path"]:
            body, pos, seg = transfer.point(p["body"], p["pos"], rest=h["group"] == "ThC")
            path.append({"name": p.get("name", "").replace("LF", leg).replace("lf", leg.lower()), "body": body,
                         "pos": [round(float(x), 9) for x in pos]})
            segs.append(seg)
            hulls_n += 1
            hulls_ok += bool(inside_hull([pos], transfer.dst.tris[seg])[0])
            s_seg, shift = transfer.src.segment_of(p["body"])
            fore_ok += bool(inside_hull([np.asarray(p["pos"], float) + shift], transfer.src.tris[s_seg])[0])
        lengths = [path_length(Tl, tuple(_pp(pp) for pp in path)), path_length(Tf, hm.path)]
        ratio = lengths[0] / lengths[1]
        hsrc = f"{hn} (foreleg homologue, {SRC})"
        copied = lambda key: q(h[key], f"copied from {hsrc}")  # noqa: E731
        scaled = lambda key: q(round(h[key] * ratio, 12), f"{hsrc} x{ratio:.4f}: the MTU length ratio at the default "  # noqa: E731
                               "poses (this leg / foreleg), so the fibre works at the homologue's normalised length")
        mu = {"name": name, "group": h["group"], "path": path,
              "max_isometric_force": q(h["max_isometric_force"], f"copied from {hsrc}, unscaled: no muscle data for "
                                       f"the {LEGS[leg]['word']} leg"),
              "optimal_fiber_length": scaled("optimal_fiber_length"),
              "tendon_slack_length": scaled("tendon_slack_length"),
              "max_contraction_velocity": copied("max_contraction_velocity"),
              "pennation_angle": copied("pennation_angle"),
              "activation_time_constant": copied("activation_time_constant"),
              "deactivation_time_constant": copied("deactivation_time_constant"),
              "minimum_activation": h["minimum_activation"],
              "fiber_damping": copied("fiber_damping"),
              "ignore_tendon_compliance": h["ignore_tendon_compliance"],
              "_roles": [a["role"] for a in h["actions"]], "_homologue": hn, "_ratio": ratio, "_segs": segs}
        muscles.append(mu)
    return muscles, (f"{hulls_ok} of {hulls_n} transferred path points lie inside the convex hull of their segment's "
                     f"mesh (the foreleg homologues' own points: {fore_ok} of {hulls_n})")


def _pp(p: dict):
    from flycompile.model.ir import PathPoint

    return PathPoint(name=p["name"], body=p["body"], pos=tuple(p["pos"]))


# ----------------------------------------------------------------------------- which DoFs the muscles drive both ways
def _coverage(model, leg: str):
    """leg_coverage.coverage on this leg's model, one comment line per DoF, and the stated reason of each DoF driven
    both ways on fewer than leg_coverage.COVERED_SHARE of the frames (UNCOVERED_REASON; none stated: stop)."""
    cov = leg_coverage.coverage(model, leg)
    notes, uncovered = {}, {}
    short = lambda names: ", ".join(n[len(leg):] for n in names) or "none"  # noqa: E731
    for i, d in enumerate(cov.dofs):
        key = dof_key(d)
        pos, neg = directions(key)
        line = (f"driven both ways on {100 * cov.both[i]:.0f} % of {cov.n_frames} recorded walking frames "
                f"({' and '.join(cov.sides)}, leg_coverage.py); median largest moment arm +{cov.max_pos_um[i]:.1f} um "
                f"({pos}) / {cov.max_neg_um[i]:.1f} um ({neg}); {pos} by {short(cov.pos_muscles[i])}; {neg} by "
                f"{short(cov.neg_muscles[i])}")
        if key == "Trochanter_yaw":
            line += (f". No action is declared on it (the foreleg declares none: no literature role; {NMF}'s legs "
                     "lack this DoF); its drive is a side effect of the CTr muscles' paths")
        if not cov.covered(d):
            if (leg, key) not in UNCOVERED_REASON:
                raise SystemExit(f"{d}: driven both ways on only {100 * cov.both[i]:.0f} % of the recorded frames "
                                 f"(< {100 * leg_coverage.COVERED_SHARE:.0f} %): give it a reason in UNCOVERED_REASON "
                                 "or a muscle")
            missing = neg if cov.pos_only[i] >= cov.neg_only[i] else pos
            reason = (f"driven both ways on only {100 * cov.both[i]:.0f} % of the recorded frames (no MTU pulls it the "
                      f"{missing} way on {100 * max(cov.pos_only[i], cov.neg_only[i]):.0f} %): "
                      + UNCOVERED_REASON[(leg, key)].format(missing=missing))
            uncovered[d] = reason
            line += ". NOT DRIVEN BOTH WAYS everywhere: " + reason
        notes[d] = line
    stale = [k for (lg, k) in UNCOVERED_REASON if lg == leg and f"joint_{leg}{k}" not in uncovered]
    if stale:
        raise SystemExit(f"{leg}: UNCOVERED_REASON gives a reason for {', '.join(stale)}, now driven both ways: remove it")
    return cov, notes, uncovered


# ----------------------------------------------------------------------------- what the legs are good for
# Measured in the project's issue 18 (landmark positions of the compiled models at NeuroMechFly's own joint angles,
# 2,000 frames) and, for the muscles, by the replays of results/leg_muscles/README.md (walking_df3d_sixleg.npz, this
# leg's columns, 496 frames at 500 Hz; the commands are there): cited in the descriptions, not recomputed here.
LANDMARK_UM = {"LM": 0.84, "LH": 0.63}
# replay of this spec before any fit (scripts/leg_muscles.py's table in results/leg_muscles/README.md): SO-infeasible
# frames without reserves, and the reserves' share (%) of the torque with 1 uN*mm reserves
REPLAY = {"LM": {"infeasible": 427, "frames": 496, "reserve_share": 53, "source": "results/leg_muscles/README.md"},
          # the 1-DoF-CTr hind leg, the same replay (results/leg_dofs/README.md; the 7-DoF one: 430 and 50 %)
          "LH": {"infeasible": 173, "frames": 496, "reserve_share": 48, "source": "results/leg_dofs/README.md"}}


def n_dofs(leg: str) -> int:
    return 7 - len(locked(leg))


def lock_note(leg: str) -> str:
    """Why `leg` has no CTr yaw and roll (LOCKED), with the measured kinematic cost; '' for a 7-DoF leg."""
    if not locked(leg):
        return ""
    cost = "; ".join(f"{side} {a[0]}/{a[1]} -> {b[0]}/{b[1]} um" for side, (a, b) in LOCK_COST_UM[leg].items())
    return (f"Its coxa-trochanter is a 1-DoF hinge (CTr pitch): the foreleg's CTr yaw and roll are not DoFs of this "
            f"leg, held at 0 (a modelling decision, not a measurement; {NMF}'s legs have no CTr yaw either). Why: the "
            f"recorded keypoints do not need them (IK of the walking, median/95th-percentile worst keypoint residual, "
            f"3-DoF CTr -> 1-DoF CTr: {cost}; scripts/leg_dofs.py), and no muscle is for them (the foreleg declares "
            f"no action on CTr yaw or roll; on the 7-DoF hind leg the CTr muscles' side-effect drive left 63-68 % of "
            f"the held-out walking frames infeasible without reserves, results/fit_hindleg_both/README.md).")


def description(leg: str, n: int, ranges_note: str, undeclared: list, cov, uncovered: dict) -> str:
    """The spec's description: what the leg is and, honestly, what it is good for today and what not yet."""
    word = LEGS[leg]["word"]
    shares = ", ".join(f"{dof_key(d)} {100 * b:.0f} %" for d, b in zip(cov.dofs, cov.both))
    gaps = ("every DoF is driven both ways on at least "
            f"{100 * leg_coverage.COVERED_SHARE:.0f} % of them" if not uncovered else
            "; ".join(f"{dof_key(d)} {r}" for d, r in uncovered.items()))
    r = REPLAY.get(leg)
    replay = (f"Replayed on the walking before any fit ({r['source'] if r else ''}): static optimisation without "
              f"reserves infeasible on {r['infeasible']} of {r['frames']} frames; with 1 uN*mm reserves the reserves "
              f"carry {r['reserve_share']:.0f} % of the torque: the transferred muscles are too weak for this walking, or "
              f"wrongly placed, until they are fitted. " if r else "")
    if locked(leg):
        dofs = (f"{n_dofs(leg)} DoFs (thorax-coxa 3, coxa-trochanter 1, femur-tibia 1: the foreleg's 7 without the "
                f"CTr yaw and roll)")
        kin = (f"landmark positions of the 7-DoF version at {NMF}'s own joint angles agreed within {LANDMARK_UM[leg]} "
               f"um over 2,000 frames, issue 18's measurement; this leg has no CTr roll, which {NMF} has")
    else:
        dofs = "the foreleg's 7 DoFs (thorax-coxa 3, coxa-trochanter 3, femur-tibia 1)"
        kin = (f"landmark positions at {NMF}'s own joint angles agree within {LANDMARK_UM[leg]} um over 2,000 frames, "
               "issue 18's measurement")
    undecl = (f" No action is declared on {', '.join(undeclared)} (the foreleg declares none there: no literature "
              f"role; the CTr yaw is a DoF {NMF} does not have); their drive is a side effect of the CTr muscles' "
              "paths." if undeclared else "")
    return (f"Left {word} leg of Drosophila melanogaster with {dofs} and {n} muscle-tendon units, the foreleg's 15 "
            f"placed by homology. Geometry: {NMF} / FlyMimic. " + (lock_note(leg) + " " if locked(leg) else "") +
            f"GOOD FOR kinematics: bodies, joint centres and axes are {NMF}'s (segment vectors checked by "
            f"make_legs.py; {kin}); joint ranges ESTIMATED from {ranges_note} (no literature ranges "
            f"found: {NMF} leaves these joints unlimited). Muscles: the share of the recorded walking frames "
            f"({cov.n_frames} frames of {' and '.join(cov.sides)}) on which the MTUs' moment arms drive each DoF both "
            f"ways is {shares} (leg_coverage.py): {gaps}.{undecl} NOT YET GOOD FOR muscle-driven replay: the {n} MTUs are UNFITTED "
            f"ESTIMATES (serial homology with the foreleg is assumed: no muscle data is published for this leg; path "
            f"points transferred, physiology copied, lengths scaled), so muscle forces and activations from this spec "
            f"are not data. {replay}Fitting them on walking is the next step (issue 18, item 3).")


# ----------------------------------------------------------------------------- one leg
def make_leg(leg: str, out_dir: Path, fore: Foreleg, nmf: dict) -> tuple[dict, list[str]]:
    warnings: list[str] = []
    bodies, data = _bodies(leg, fore, out_dir, warnings)
    other = "LH" if leg == "LM" else "LM"
    other_bodies = {b["name"]: b for b in import_source(OSIM, rf"^(Thorax|{other}Coxa)$", [])["bodies"]}
    nmf_note = _check_nmf(leg, {b["name"]: b for b in bodies}, nmf, {
        "leg": other, "osim": np.asarray(other_bodies[f"{other}Coxa"]["frame"]["translation"], float),
        "nmf": np.asarray(next(b for b in nmf[other] if b["body"] == f"{other}Coxa")["pos"], float)})

    # provisional DoFs (foreleg ranges and default, CTr yaw 0) for the IK that estimates the real ones
    fd = {dof_key(d.name): d for d in fore.model.dofs}
    prov_r = {k: [float(d.range[0]), float(d.range[1])] for k, d in fd.items()}
    prov_d = {k: (0.0 if k == "Trochanter_yaw" else float(d.default)) for k, d in fd.items()}
    joints = _joints(leg, bodies, _dofs(leg, fore, prov_r, prov_d, {k: None for k in fd}))
    bodies_w, bodies = bodies, _unweld(bodies, joints)
    landmarks = _landmarks(leg, _build(_spec(leg, data, bodies, joints, []), out_dir))
    ranges, default, dprov, pose_note, pose_note_short = _estimate_pose(
        leg, _spec(leg, data, bodies, joints, landmarks), fore, out_dir)
    joints = _joints(leg, bodies_w, _dofs(leg, fore, ranges, default, dprov))
    model0 = _build(_spec(leg, data, bodies, joints, landmarks), out_dir)

    comments: dict[tuple, str] = {}
    roles = common.literature_roles()
    g0 = Geometry(model0, leg)
    checks = _positive_checks(g0)
    for ji, j in enumerate(joints):
        for di, d in enumerate(j["dofs"]):
            comments[("joints", ji, "dofs", di)] = checks[d["name"]]

    resolve = lambda f: f if Path(f).is_absolute() else str(out_dir / f)  # noqa: E731
    src_seg = Segments(fore.model, "LF", resolve)
    dst_seg = Segments(model0, leg, resolve)
    transfer = Transfer(src_seg, dst_seg, fore.model, model0)
    raw_muscles, inside = _muscles(leg, fore, model0, transfer)
    # first pass without actions: the model whose moment arms decide the checks
    plain = [{k: v for k, v in m.items() if not k.startswith("_")} for m in raw_muscles]
    model = _build(_spec(leg, data, bodies, joints, landmarks, plain), out_dir)
    g = Geometry(model, leg)
    R0 = g.arms_default()
    cov, cov_notes, uncovered = _coverage(model, leg)
    for ji, j in enumerate(joints):
        for di, d in enumerate(j["dofs"]):
            comments[("joints", ji, "dofs", di)] += "\n" + cov_notes[d["name"]]
    muscles = []
    for mi, m in enumerate(raw_muscles):
        acts, lines, verdicts = [], [], []
        for role in m["_roles"]:
            act, line, verdict = _action(g, m["name"], role, leg, roles.source)
            acts.append(act)
            lines.append(line)
            if verdict:
                verdicts.append(verdict)
        r0 = R0[:, mi]
        spanned = ", ".join(f"{dof_key(n)} {fmt(r * UM)}" for n, r in zip(model.dof_names, r0) if abs(r) > 1e-9)
        h = m["_homologue"]
        miller = roles.muscles[h].number
        head = (f"homologue of {h} ({'Miller ' + miller + '; ' if miller else ''}foreleg role: "
                f"{', '.join(m['_roles'])}); path points "
                f"transferred from the homologue's ({' -> '.join(m['_segs'])}); fibre and tendon slack lengths x"
                f"{m['_ratio']:.4f} (MTU length ratio at the default poses); force, velocity, time constants and "
                "damping copied. ESTIMATE: no muscle data for this leg")
        comments[("muscles", mi)] = "\n".join([head, f"model moment arms (-dL/dq, um) at the default pose: {spanned}"] + lines)
        new = {k: v for k, v in m.items() if not k.startswith("_")}
        new["actions"] = acts
        src = (f"estimated by homology with {h} (foreleg, {SRC}): path points transferred segment by segment "
               f"(make_legs.py, Transfer), physiology copied, lengths scaled x{m['_ratio']:.4f}")
        if verdicts:
            src += "; model check: " + "; ".join(verdicts)
        new["provenance"] = {"kind": "estimated", "source": src}
        muscles.append(new)

    word = LEGS[leg]["word"]
    n = len(muscles)
    spec = {
        "flycompile": 1,
        "name": LEGS[leg]["name"],
        "description": description(leg, n, pose_note_short, [
            dof_key(d["name"]) for j in joints for d in j["dofs"]
            if not any(a["dof"] == d["name"] for mu in muscles for a in mu["actions"])], cov, uncovered),
        "units": data["units"],
        "gravity": data["gravity"],
        "provenance": {"kind": "estimated", "source": f"make_legs.py: bodies and joint centres from {SRC} ({NMF} "
                       "geometry); ranges from IK of both sides of the DeepFly3D walking (estimates); muscles by "
                       "homology with foreleg.yaml (estimates, unfitted)"},
        "credits": (f"Bodies and meshes: FlyMimic, {PAPER} (Apache-2.0); leg geometry and joint axes: {NMF_FULL} "
                    f"(Apache-2.0); walking keypoints: DeepFly3D (Apache-2.0); muscles: estimated by homology with the "
                    f"foreleg of {PAPER}; roles: {roles.source}. Generated by specs/drosophila/make_legs.py; see NOTICE."),
        "bodies": bodies,
        "joints": joints,
        "muscles": muscles,
        "landmarks": landmarks,
    }
    _build(spec, out_dir)  # still a valid spec
    comments[("bodies",)] = (
        f"Bodies, masses, centres of mass, inertias and meshes exactly as in the .osim, where this leg is welded to "
        f"the thorax (mm, g; mesh scale 1000: the STL vertices are metres, as for the foreleg). The Thorax is "
        f"foreleg.yaml's, unchanged (fly.yaml composes the legs on it). {nmf_note}")
    comments[("joints",)] = (dof_note(leg) + (" " + lock_note(leg) if locked(leg) else "")
                             + "\n" + pose_note + "\n" +
                             "Passive properties copied from the foreleg (armature 5e-4 g*mm^2, damping 0.02 "
                             "uN*mm*s/rad, stiffness 0.4 uN*mm/rad; spring_ref = the default pose): estimates.")
    comments[("muscles",)] = (
        f"{n} MTUs by homology with the foreleg's 15 (ESTIMATES). Which homologues: {HOMOLOGY_REASON}.\n"
        f"Coverage on the recorded walking (leg_coverage.py: {cov.n_frames} frames of {' and '.join(cov.sides)}, every "
        f"{leg_coverage.EVERY}th frame of {leg_coverage.SIXLEG.relative_to(common.ROOT).as_posix()}; a DoF is driven "
        f"both ways on a frame when some MTU's moment arm exceeds {leg_coverage.THRESHOLD_MM * UM:g} um and another's "
        f"is below -{leg_coverage.THRESHOLD_MM * UM:g} um): "
        + ", ".join(f"{dof_key(d)} {100 * b:.0f} %" for d, b in zip(cov.dofs, cov.both)) + "."
        + "".join(f" {dof_key(d)}: {r}." for d, r in uncovered.items()) + "\n"
        f"Transfer of the path points, segment by segment: {transfer.describe()}. {inside}.\n"
        "Actions: the homologue's literature role, checked against this model's moment arm (-dL/dq, central "
        f"differences); the checks below were computed by make_legs.py (seed {SEED}).")
    comments[("landmarks",)] = ("Landmarks for inverse kinematics, named as the foreleg's and as the 3D keypoints "
                                f"({leg}_ThC, ..., {leg}_Claw); CTr is the {leg}Femur origin (the CTr joint centre).")
    header = (f"Drosophila left {word} leg ({n_dofs(leg)} DoFs, {n} MTUs), generated by make_legs.py: geometry from "
              f"source/flymimic_best_combined.osim and {NMF};\n"
              "ranges from IK of both sides of the DeepFly3D walking (estimates); muscles placed by homology with "
              "foreleg.yaml\n(ESTIMATES, unfitted: not yet fit for muscle-driven studies; see the description).\n"
              "Do not edit by hand: change make_legs.py and rerun it. Units: mm, g, s, rad; forces uN, torques uN*mm.")
    comments = {k: wrap(v) for k, v in comments.items()}
    write_spec_yaml(spec, out_dir / LEGS[leg]["file"], header=header, comments=comments)
    return spec, warnings


# ----------------------------------------------------------------------------- the fly
RIGHT = "^(thorax_coxa|coxa_trochanter|femur_tibia|ThC|CTr|FTi|TiTa|Claw)$"


#: the fitted legs composed by fly_fitted.yaml: the foreleg refit (issue 17) and the walking fits of the middle and
#: hind legs (issue 18), each a `flycompile run fit` output (results/fit_foreleg_refit, fit_midleg_sym,
#: fit_hindleg_hinge_both)
FITTED = {"F": "foreleg_refit.yaml", "M": "midleg_fitted.yaml", "H": "hindleg_fitted.yaml"}


def fly_text(files=None) -> str:
    """fly.yaml (`files` None: the specs as generated) or fly_fitted.yaml (`files` = FITTED: the fitted legs): six
    legs on the thorax, composed with `include:` (not copied)."""
    fitted = files is not None
    files = files or {"F": "foreleg.yaml", "M": "midleg.yaml", "H": "hindleg.yaml"}
    legs = [(side + k, files[k], side == "R") for side in "LR" for k in "FMH"]
    if fitted:
        about = [
            "# The fitted fly: fly.yaml with every leg's fitted muscles. The foreleg is the refit of the paper's",
            f"# foreleg ({files['F']}: walking and grooming, results/fit_foreleg_refit/); the middle and hind legs",
            "# are their homology estimates fitted on the DeepFly3D walking: the middle leg on the left leg, the right",
            "# one held out; the hind leg on the first half second of both hind legs, the rest held out",
            f"# ({files['M']}, {files['H']}: results/fit_midleg_sym/, results/fit_hindleg_hinge_both/, whose READMEs",
            "# give the held-out figures and the capacity analysis). The fitted parameters are estimates, as their",
            "# specs say.",
        ]
        name, what = "drosophila_fly_fitted", (
            "the refit foreleg and the middle and hind legs' homology estimates fitted on walking (their specs and "
            "results/fit_*/README.md say how well they hold on the held-out right legs)")
        credits = f"Composed from {', '.join(files.values())} (see their credits and NOTICE)."
    else:
        about = [
            "# The foreleg is the paper's model; the middle and hind legs are estimates (see midleg.yaml, hindleg.yaml):",
            "# their kinematics are NeuroMechFly's, their ranges are estimated from both sides of the DeepFly3D walking,",
            "# and their muscles are the foreleg's transferred by homology, unfitted (their descriptions say what that means).",
        ]
        name, what = "drosophila_fly", (
            "the paper's foreleg and the middle and hind legs by homology (estimates: their kinematics are "
            "NeuroMechFly's, their muscles the foreleg's 15 transferred, unfitted, not yet fit for muscle-driven "
            "studies; fly_fitted.yaml has the fitted legs)")
        credits = "Composed from foreleg.yaml, midleg.yaml and hindleg.yaml (see their credits and NOTICE)."
    if fitted:  # the fitted specs are the fits' outputs, whose joints may be another revision's: count them
        import flycompile

        n_fly = 2 * sum(len(flycompile.load_model(DROSO / files[k]).dofs) for k in "FMH")
    else:
        n_fly = 2 * sum(n_dofs(x) for x in ("LF", "LM", "LH"))
    lines = [
        "# The whole fly: the six legs on the shared Thorax, composed with `include:` (nothing copied).",
        "# Generated by make_legs.py; do not edit by hand. Left legs as specified; right legs mirrored through the",
        "# thorax's sagittal plane (its xz plane: y -> -y) and renamed L -> R, as the paper mirrored its left foreleg.",
        "# Each leg's joint and landmark names (thorax_coxa, ..., ThC, ...) get the leg's prefix, so every name is",
        "# unique; the Thorax is shared (attach: Thorax): brought identically by every leg spec, taken once.",
        *about,
        "flycompile: 1",
        f"name: {name}",
        f"description: \"Drosophila melanogaster, six legs on the thorax ({n_fly} DoFs, 15 + {len(HOMOLOGUES['LM'])} + "
        f"{len(HOMOLOGUES['LH'])} MTUs per side): {what}, right legs mirrored.\"",
        "units: {length: mm, mass: g, time: s, angle: rad, force: uN}",
        "gravity: [0.0, -9806.65, 0.0]",
        f"credits: \"{credits}\"",
        "include:",
    ]
    for leg, spec, right in legs:
        src = leg.replace("R", "L") if right else leg
        rules = ([f"[{src}, {leg}]"] if right else []) + [f"['{RIGHT}', '{leg}_\\1']"]
        mirror = ", mirror: xz" if right else ""
        lines.append(f"  - {{spec: {spec}, attach: Thorax{mirror},")
        lines.append(f"     rename: [{', '.join(rules)}]}}")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--outdir", type=Path, default=DROSO, help="where to write the specs (meshes go to outdir/meshes)")
    a = ap.parse_args(argv)
    fore = Foreleg()
    if FORELEG_MTUS != list(fore.muscles):
        raise SystemExit(f"FORELEG_MTUS is not foreleg.yaml's muscle list ({', '.join(fore.muscles)}): update it")
    nmf = json.loads(require(NMF_JSON, "NeuroMechFly's leg table").read_text())
    for leg in LEGS:
        _, warnings = make_leg(leg, a.outdir, fore, nmf)
        for w in warnings:  # the foreleg's muscles are not on these bodies: their being dropped is expected
            if "dropped: path points on bodies not kept (LF" not in w:
                print(f"warning: {w}", file=sys.stderr)
        print(a.outdir / LEGS[leg]["file"])
    from flycompile.io import atomic_write_text

    atomic_write_text(a.outdir / "fly.yaml", fly_text())
    print(a.outdir / "fly.yaml")
    if all((DROSO / f).is_file() for f in FITTED.values()):  # the fits' outputs (not made here)
        atomic_write_text(a.outdir / "fly_fitted.yaml", fly_text(FITTED))
        print(a.outdir / "fly_fitted.yaml")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
