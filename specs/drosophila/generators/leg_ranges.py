"""Joint angles of the middle and hind legs in the project's recordings, and the ranges estimated from them.

Used by ``make_legs.py`` (the ranges written into midleg.yaml / hindleg.yaml), by
``scripts/leg_ranges.py`` (the share of recorded frames inside the ranges, before and after) and by
the tests (the claims the specs make are recomputed).

Recordings: the only one in the project with the middle and hind legs is the DeepFly3D six-leg
tethered walking (``data/recordings/walking_df3d_210902_PR_fly1_pose3d.csv``, 100 frames); the
grooming keypoints and the FlyMimic clip have the front legs only (data/recordings/README.md).  Both
sides are used: a left leg's keypoints as they are, a right leg's mirrored onto the left leg's model.

Why mirroring the keypoints is the right leg's IK: the recording is in the thorax's axes (x anterior,
y left, z dorsal; the ``ik`` alignment, ``frame: auto``), and fly.yaml makes RM/RH by reflecting
LM/LH through the thorax's xz plane (``include: {mirror: xz}``, flycompile.spec.mirror), which gives
the mirror-image pose at the *same* joint angles (x' = M x with M = diag(1, -1, 1)).  So the right
leg's angles on fly.yaml's RM DoFs are the left model's angles for the keypoints with y negated.
``tests/model/test_leg_ranges.py`` checks this against IK on the include-mirrored leg itself.

Range rule (``estimate_range``): over all frames used (both sides pooled), [min, max] of the solved
angle widened by ``margin_deg`` each side: max(MARGIN_MIN_DEG, MARGIN_FRAC x the pooled span).  The
full min..max, not a percentile: with 100 frames a side, the 0.5/99.5 percentiles are the extreme
frames themselves, and every frame's fit is good (residuals in the spec's comments).
"""

from __future__ import annotations

import csv
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from specs.drosophila.generators.common import RECORDINGS, SEED, require

WALKING = RECORDINGS / "walking_df3d_210902_PR_fly1_pose3d.csv"
#: the recordings with middle and hind leg keypoints, and the sides each one has
RECORDINGS_USED = {WALKING.name: ("L", "R")}

# IK of the keypoints (settings as for the foreleg's motions: scripts/make_motions.py), with bounds that only select
# NeuroMechFly's branch of the solution (the same leg pose is also reached with the CTr pitch beyond -180 deg and the
# CTr roll near 180 deg: excluded), and the CTr yaw held at 0 (NeuroMechFly's 2-DoF CTr: the pose is then unique).
# null_space "none": with the CTr yaw held the pose is unique (no free direction for the least-acceleration path to
# choose), and that path's acceleration term would only smooth the observed directions (LM's median worst residual
# 16.5 -> 20.5 um): a range wants each frame's best fit.  (It is also how the committed specs were made.)
IK = {"landmarks": ["ThC", "CTr", "FTi", "TiTa"], "frame": "auto", "scale": "segment", "smoothness": 0.05,
      "prior": 0.001, "restarts": 8, "null_space": "none"}
BRANCH_DEG = {"Coxa_yaw": (-90, 90), "Coxa_pitch": (-90, 90), "Coxa_roll": (-30, 180),
              "Trochanter_pitch": (-200, 0), "Trochanter_roll": (-90, 90), "Tibia_pitch": (0, 180)}
MARGIN_MIN_DEG = 10.0  # each side of the recorded range: max(10 deg, 25 % of the recorded span)
MARGIN_FRAC = 0.25


def margin_deg(span: float) -> float:
    return max(MARGIN_MIN_DEG, MARGIN_FRAC * span)


@dataclass(frozen=True)
class Angles:
    """One leg side of one recording solved on a left leg's model: angles in degrees, per frame and DoF."""

    recording: str
    leg: str  # the model's leg (LM, LH)
    side: str  # "L": the leg's own keypoints; "R": the right leg's, mirrored
    dofs: list  # the model's DoF names
    q_deg: np.ndarray  # (N, D) the frames solved with every keypoint present
    worst_um: np.ndarray  # (N,) worst fitted keypoint residual (ThC excluded: it is placed exactly)
    frames: np.ndarray  # (N,) row numbers of the frames in the recording

    @property
    def name(self) -> str:
        return f"{self.side}{self.leg[1]}"  # LM, RM, LH, RH


def mirrored_keypoints(src: Path, right: str, left: str, out: Path) -> Path:
    """A copy of the keypoint table where the columns of `left` hold the `right` leg's keypoints reflected through
    the thorax's sagittal (xz) plane: y negated, x and z as they are; other columns dropped except the time."""
    with open(src, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    head, body = rows[0], rows[1:]
    keep = [i for i, h in enumerate(head) if h == "time_s" or h.startswith(f"{right}_")]
    new_head = [head[i] if head[i] == "time_s" else left + head[i][len(right):] for i in keep]

    def cell(i, v):
        if head[i].endswith("_y") and head[i] != "time_s" and v.strip() not in ("", "nan", "NaN"):
            return repr(-float(v))
        return v

    with open(out, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(new_head)
        for r in body:
            w.writerow([cell(i, r[i]) for i in keep])
    return out


def ik_config(leg: str, keypoints: Path, dofs) -> dict:
    """The IK settings for `leg` of a model with DoFs `dofs` (a leg without a CTr yaw or roll, make_legs.LOCKED,
    has no bound or lock on them)."""
    has = lambda k: f"joint_{leg}{k}" in dofs  # noqa: E731
    return dict(IK, keypoints=str(keypoints), leg=leg, bounds="model",
                bounds_deg={f"joint_{leg}{k}": v for k, v in BRANCH_DEG.items() if has(k)},
                lock={f"joint_{leg}Trochanter_yaw": 0.0} if has("Trochanter_yaw") else {}, plot=False, progress=False)


def solve(model, leg: str, side: str, recording: Path = WALKING) -> Angles:
    """IK of one side of a recording on the left leg's `model` (its ranges do not bound the solve: the branch
    bounds above replace them on every solved DoF, and the CTr yaw is held at 0)."""
    from flycompile.experiments.ik import solve_ik

    require(recording, "the walking recording")
    with tempfile.TemporaryDirectory() as tmp:
        src = recording if side == "L" else mirrored_keypoints(recording, "R" + leg[1], leg, Path(tmp) / "mirrored.csv")
        res = solve_ik(model, ik_config(leg, src, model.dof_names), rng=np.random.default_rng(SEED))
    good = res["selected"] & res["valid"]
    E = res["errors_mm"][good]
    fitted = [k for k, n in enumerate(res["landmarks"]) if n in res["fitted"] and n != "ThC"]
    return Angles(recording.name, leg, side, list(res["dofs"]), np.degrees(res["q"][good]),
                  1000.0 * np.max(E[:, fitted], axis=1), np.flatnonzero(good))


def solve_all(model, leg: str) -> list[Angles]:
    """Every recording side the project has for this leg (RECORDINGS_USED)."""
    return [solve(model, leg, side, RECORDINGS / rec) for rec, sides in RECORDINGS_USED.items() for side in sides]


def estimate_range(qs: np.ndarray) -> tuple[float, float, float, float, float]:
    """(lo, hi, recorded min, recorded max, margin), degrees, from the pooled angles of one DoF."""
    qmin, qmax = float(np.min(qs)), float(np.max(qs))
    m = margin_deg(qmax - qmin)
    return qmin - m, qmax + m, qmin, qmax, m


def inside(q_deg: np.ndarray, lo_deg: float, hi_deg: float, tol_deg: float = 1e-6) -> np.ndarray:
    """Whether each angle lies within [lo, hi] (a tolerance for the 1e-6 rad rounding of the written ranges)."""
    return (q_deg >= lo_deg - tol_deg) & (q_deg <= hi_deg + tol_deg)


def spec_ranges_deg(model) -> dict:
    """DoF name -> (lo, hi) in degrees, of a lowered model."""
    return {d.name: (math.degrees(d.range[0]), math.degrees(d.range[1])) for d in model.dofs}


def mirrored_leg_model(spec_path: Path, leg: str):
    """The right-hand partner of a left leg spec, made as fly.yaml makes it (``include: {mirror: xz}`` through the
    Thorax's sagittal plane, renamed L -> R): for checking that the mirrored keypoints give its angles."""
    import json

    import flycompile

    spec_path = Path(spec_path).resolve()
    right = "R" + leg[1]
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / f"{right}.yaml"
        p.write_text(json.dumps({
            "flycompile": 1, "name": f"mirrored_{right}", "units": {"length": "mm", "mass": "g", "time": "s",
                                                                     "angle": "rad", "force": "uN"},
            "gravity": [0.0, -9806.65, 0.0],
            "include": [{"spec": str(spec_path), "attach": "Thorax", "mirror": "xz", "rename": [[leg, right]]}]}))
        return flycompile.load_model(p)


def solve_right_on_mirrored(model_right, leg: str, recording: Path = WALKING, frames=None) -> np.ndarray:
    """IK of the right leg's own keypoints (not mirrored) on the mirrored leg's model: (N, D) degrees."""
    from flycompile.experiments.ik import solve_ik

    right = "R" + leg[1]
    cfg = ik_config(right, recording, model_right.dof_names)
    if frames is not None:
        cfg["frames"] = [list(frames)]
    res = solve_ik(model_right, cfg, rng=np.random.default_rng(SEED))
    good = res["selected"] & res["valid"]
    return np.degrees(res["q"][good])
