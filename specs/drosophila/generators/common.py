"""What the Drosophila spec generators share: the bundled inputs, the foreleg's DoF naming, moment-arm geometry, text helpers.

Inputs are the repository's own copies (``specs/drosophila/source/``, ``specs/drosophila/meshes/``,
``data/recordings/``, ``specs/drosophila/data/literature_roles.yaml``); a missing one stops the
generator with its path (:func:`require`), and a mesh the .osim names but the bundle lacks is an
error, not a spec without that mesh (:func:`import_source`).
"""

from __future__ import annotations

import struct
import textwrap
from pathlib import Path

import numpy as np

from flycompile.importers import import_osim
from flycompile.model.kinematics import body_transforms, path_length
from flycompile.spec.literature import LiteratureRoles, load_literature_roles

DROSO = Path(__file__).resolve().parent.parent  # specs/drosophila
ROOT = DROSO.parent.parent  # the repository
OSIM = DROSO / "source" / "flymimic_best_combined.osim"
NMF_JSON = DROSO / "source" / "nmf_legs_LF_LM_LH.json"
MESHES = DROSO / "meshes"
FORELEG = DROSO / "foreleg.yaml"
LITERATURE_ROLES = DROSO / "data" / "literature_roles.yaml"
RECORDINGS = ROOT / "data" / "recordings"
UNITS = "mm,g,s"

PAPER = "Özdil, Ning et al. 2025"
SRC = f"flymimic_best_combined.osim ({PAPER}, FlyMimic)"

# Passive properties of the paper's MuJoCo variants (data README): the same armature, damping and stiffness on every
# DoF.  Units: g*mm^2, uN*mm*s/rad, uN*mm/rad.
PASSIVE = {"stiffness": 0.4, "damping": 0.02, "armature": 5e-4}

# (positive name, negative name) of each foreleg DoF, keyed by the DoF name without its "joint_LF" prefix; each
# generator's direction tests verify them on its model and fail otherwise.
DIRECTIONS = {
    "Coxa_yaw": ("abduction", "adduction"),
    "Coxa_pitch": ("remotion", "promotion"),
    "Coxa_roll": ("posterior rotation", "anterior rotation"),
    "Trochanter_yaw": ("femur adduction", "femur abduction"),
    "Trochanter_pitch": ("extension", "flexion"),
    "Trochanter_roll": ("medial rotation", "lateral rotation"),
    "Tibia_pitch": ("flexion", "extension"),
}

# A declared literature role (literature_roles.yaml, `declared`) -> (DoF without the "joint_LF" prefix, direction name
# in DIRECTIONS)
ROLE_MOTION = {
    "promotion": ("Coxa_pitch", "promotion"),
    "remotion": ("Coxa_pitch", "remotion"),
    "abduction": ("Coxa_yaw", "abduction"),
    "adduction": ("Coxa_yaw", "adduction"),
    # "anterior/posterior rotator": read as the rotation of the coxa about its long axis that moves the
    # femur tip anteriorly / posteriorly (an interpretation: the sources name no sign convention)
    "anterior rotation": ("Coxa_roll", "anterior rotation"),
    "posterior rotation": ("Coxa_roll", "posterior rotation"),
    "trochanter flexion": ("Trochanter_pitch", "flexion"),
    "trochanter extension": ("Trochanter_pitch", "extension"),
    "tibia flexion": ("Tibia_pitch", "flexion"),
    "tibia extension": ("Tibia_pitch", "extension"),
}

N_RANDOM = 200
SEED = 0
H = 1e-6  # rad, central-difference step for moment arms


# ----------------------------------------------------------------------------- inputs
def require(path: Path, what: str) -> Path:
    """The path of a bundled input, or stop with where it should be."""
    if not path.is_file():
        raise SystemExit(f"{what} not found: {path} (it is bundled with the repository; restore it from git)")
    return path


def import_source(osim: Path, keep: str, warnings: list) -> dict:
    """:func:`flycompile.importers.import_osim` of the paper's model with the bundled meshes; a missing mesh is an error."""
    found: list[str] = []
    data = import_osim(require(osim, "the paper's .osim"), keep=keep, units=UNITS, mesh_search=[MESHES],
                       warnings=found)
    missing = [w for w in found if "mesh file" in w and "not found" in w]
    if missing:
        raise SystemExit("meshes missing from the bundle (" + str(MESHES) + "):\n  " + "\n  ".join(missing))
    warnings.extend(found)
    return data


def find_mesh(name: str) -> Path:
    return require(MESHES / name, f"mesh {name}")


def literature_roles() -> LiteratureRoles:
    """The foreleg muscles' literature roles (specs/drosophila/data/literature_roles.yaml)."""
    return load_literature_roles(require(LITERATURE_ROLES, "the literature roles"))


# ----------------------------------------------------------------------------- text and meshes
def stl_vertices(path: Path) -> np.ndarray:
    """Vertices of a binary or ASCII STL (n, 3)."""
    data = path.read_bytes()
    n = struct.unpack("<I", data[80:84])[0] if len(data) >= 84 else 0
    if len(data) == 84 + 50 * n:
        rec = np.frombuffer(data[84:], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
        return rec["v"].reshape(-1, 3).astype(float)
    pts = [line.split()[1:4] for line in data.decode("ascii", "replace").splitlines() if line.strip().startswith("vertex")]
    return np.array(pts, dtype=float)


def fmt(x: float, nd: int = 1) -> str:
    s = f"{x:+.{nd}f}"
    return "0" if float(s) == 0 else s


def wrap(text: str, width: int = 108) -> str:
    """Wrap each paragraph line of a comment (continuation lines indented by two)."""
    return "\n".join("\n".join(textwrap.wrap(line, width, subsequent_indent="  ", break_on_hyphens=False)) or ""
                     for line in text.splitlines())


def angle(a, b, c) -> float:
    """The angle a-b-c (rad)."""
    u, v = a - b, c - b
    return float(np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1)))


# ----------------------------------------------------------------------------- moment arms
class Geometry:
    """Moment arms and pose sampling on a lowered model; :meth:`points` (the direction-test points) is the leg's."""

    def __init__(self, model):
        self.m = model
        self.q0 = model.default_q()
        self.idx = {n: i for i, n in enumerate(model.dof_names)}
        rng = np.random.default_rng(SEED)
        lo, hi = model.q_range().T
        self.Q = lo + (hi - lo) * rng.random((N_RANDOM, len(lo)))
        self._arms: dict = {}

    def points(self, q) -> dict:
        """Named points of the leg in the Thorax frame at pose q."""
        raise NotImplementedError

    def cached_points(self, q) -> dict:
        """:meth:`points` of the last pose asked for again: each direction test reads several points of one pose."""
        key = q.tobytes()
        if getattr(self, "_last_points", (None,))[0] != key:
            self._last_points = (key, self.points(q))
        return self._last_points[1]

    def d(self, f, q, i):
        qp, qm = q.copy(), q.copy()
        qp[i] += H
        qm[i] -= H
        return (f(qp) - f(qm)) / (2 * H)

    def along_range(self, i, n=41, base=None):
        lo, hi = self.m.dofs[i].range
        for x in np.linspace(lo, hi, n):
            q = (self.q0 if base is None else base).copy()
            q[i] = x
            yield q

    def arms(self, i: int) -> dict:
        """Moment arms about DoF i of every muscle: {name: (at default, along the range with the others at default (41,),
        at random poses (N,), along the range with the others at mid-range (41,) -- the paper's Fig. 3D protocol)}."""
        if i not in self._arms:
            mid = self.m.q_range().mean(axis=1)
            poses = [self.q0] + list(self.along_range(i)) + list(self.Q) + list(self.along_range(i, base=mid))
            r = np.zeros((len(poses), len(self.m.muscles)))
            for k, q in enumerate(poses):
                qp, qm = q.copy(), q.copy()
                qp[i] += H
                qm[i] -= H
                Tp, Tm = body_transforms(self.m, qp), body_transforms(self.m, qm)
                for n, mu in enumerate(self.m.muscles):
                    r[k, n] = -(path_length(Tp, mu.path) - path_length(Tm, mu.path)) / (2 * H)
            nq = 42 + len(self.Q)
            self._arms[i] = {mu.name: (r[0, n], r[1:42, n], r[42:nq, n], r[nq:, n]) for n, mu in enumerate(self.m.muscles)}
        return self._arms[i]


def study_spring_ref() -> dict[str, float]:
    """Per-DoF spring reference angles (rad) of the paper's MuJoCo variants, from specs/drosophila/data/study.yaml."""
    from flycompile.spec.sidecar import read_sidecar

    return {str(k): float(v) for k, v in read_sidecar(require(DROSO / "data" / "study.yaml", "the study data"))
            ["passive"]["spring_ref"].items()}
