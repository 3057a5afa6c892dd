"""The moment-arm sweep protocol of the paper's Fig. 3D (Özdil, Ning et al. 2025) and what it finds.

Owns the sweep poses (each DoF from its minimum to its maximum with the other DoFs at mid-range or at the
default pose), their evaluation by MuJoCo and OpenSim (:mod:`flycompile.sim.momentarm`), the per-sweep
statistics (range, sign, zero crossings refined by Brent's method, where the sign is opposite to the
declared one, the largest MuJoCo − OpenSim difference), the sign table of the declared actions against
the model and the literature roles (species data beside the spec, :mod:`flycompile.spec.literature`),
and the antagonist pairs.  The `momentarms` experiment (:mod:`flycompile.experiments.momentarms`) writes
what :func:`analyse` returns.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from flycompile.spec.literature import literature_roles_beside

# Directions of motion and their opposites (a DoF's negative direction is the opposite of its named positive one).
_OPPOSITE = MappingProxyType({
    "promotion": "remotion", "remotion": "promotion",
    "abduction": "adduction", "adduction": "abduction",
    "flexion": "extension", "extension": "flexion",
    "anterior rotation": "posterior rotation", "posterior rotation": "anterior rotation",
    "medial rotation": "lateral rotation", "lateral rotation": "medial rotation",
    "pronation": "supination", "supination": "pronation",
    "elevation": "depression", "depression": "elevation",
})
_ROLE_WORDS = ("promotion", "remotion", "abduction", "adduction", "rotation", "flexion", "extension",
               "pronation", "supination", "elevation", "depression")
_SEGMENTS = ("coxa", "trochanter", "femur", "tibia", "tarsus", "leg")

PROTOCOLS = ("mid", "default")
PROTOCOL_TEXT = MappingProxyType({
    "mid": "other DoFs at mid-range (Fig. 3D protocol)",
    "default": "other DoFs at the default pose",
})


# ----------------------------------------------------------------------------- signs and roles


def _sign_label(r: np.ndarray) -> str:
    if np.all(r > 0):
        return "+"
    if np.all(r < 0):
        return "-"
    return "mixed"


def _sign_changes(r: np.ndarray) -> int:
    s = np.sign(r)
    s = s[s != 0]
    return int(np.count_nonzero(s[1:] != s[:-1]))


def _norm_role(text: str) -> str:
    """'trochanter flexion' → 'flexion', 'femur adduction' → 'adduction' (the segment is implied by the DoF)."""
    t = text.strip().lower()
    for seg in _SEGMENTS:
        if t.startswith(seg + " "):
            t = t[len(seg) + 1:]
    return t


def _role_words(text: str) -> set[str]:
    return {w for w in _ROLE_WORDS if re.search(rf"\b{w}\b", text.lower())}


def literature_roles(model) -> dict[str, str]:
    """{muscle: literature role} from the species' data beside the Model's spec file ({} if there is none)."""
    roles, _ = literature_roles_beside(model.source)
    return {} if roles is None else roles.roles()


def literature_check(model, muscle: str, dof: str, direction: int, role: str, literature=None) -> dict:
    """How one declared action relates to the literature role and to the DoF's named positive direction.

    ``literature``: {muscle: literature role}; default: :func:`literature_roles` of the Model."""
    lit = (literature_roles(model) if literature is None else literature).get(muscle, "")
    words = _role_words(_norm_role(role))
    role_agrees = "n/a" if not lit else ("yes" if words and words <= _role_words(lit) else "no")
    pos = _norm_role(model.dof(dof).positive)
    named = pos if direction > 0 else _OPPOSITE.get(pos, "")
    if not pos or not role:
        naming = "n/a"
    else:
        naming = "yes" if named and _norm_role(role) == named else "no"
    return {"literature_role": lit, "role_agrees_literature": role_agrees, "dof_positive": model.dof(dof).positive,
            "direction_named": named, "direction_naming_agrees": naming}


# ----------------------------------------------------------------------------- sweeps


def sweep_poses(model, protocols, points: int):
    """Poses of every sweep: (q (n_pose, n_dof), [(protocol, dof index, slice of q)])."""
    rng_ = model.q_range()
    lo, hi = rng_[:, 0], rng_[:, 1]
    bases = {"mid": (lo + hi) / 2, "default": model.default_q()}
    blocks, meta = [], []
    k = 0
    for p in protocols:
        for j in range(len(model.dofs)):
            q = np.tile(bases[p], (points, 1))
            q[:, j] = np.linspace(lo[j], hi[j], points)
            blocks.append(q)
            meta.append((p, j, slice(k, k + points)))
            k += points
    return np.concatenate(blocks), meta


def _moment_arm_fn(mj, base_q, j: int, i: int):
    """r_i(q_j) with the other DoFs at base_q (MuJoCo)."""
    def f(v):
        q = base_q.copy()
        q[j] = v
        return float(mj.moment_arms(q[None])[0, i, j])
    return f


def _zero_crossings(f, x: np.ndarray, r: np.ndarray) -> list[float]:
    """Angles (rad) where r changes sign between samples, refined by Brent's method on f (a crossing pair
    between two samples is not seen: the sweep resolution bounds what is found)."""
    from scipy.optimize import brentq

    out = []
    for k in range(len(x)):
        if r[k] == 0.0:
            out.append(float(x[k]))
        elif k + 1 < len(x) and r[k] * r[k + 1] < 0:
            out.append(float(brentq(f, x[k], x[k + 1], xtol=1e-12, rtol=1e-12)))
    return out


def _opposite_intervals(f, lo: float, hi: float, crossings: list[float], s: int) -> list[tuple[float, float]]:
    """Sub-intervals of [lo, hi], bounded by the zero crossings, on which s·r ≤ 0."""
    edges = [lo] + [c for c in crossings if lo < c < hi] + [hi]
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        if not s * f(0.5 * (a + b)) > 0:
            if out and out[-1][1] == a:
                out[-1] = (out[-1][0], b)
            else:
                out.append((a, b))
    return out


@dataclass
class Sweeps:
    """The moment arms of every muscle about every DoF at every sweep pose (mm; OpenSim's r = −∂L/∂q).

    ``R_os`` is NaN where OpenSim was not run; ``timings``: seconds per engine."""

    Q: np.ndarray  # (n_pose, n_dof)
    meta: list  # [(protocol, dof index, slice of Q)]
    R_mj: np.ndarray  # (n_pose, n_muscle, n_dof)
    R_os: np.ndarray
    mujoco: object  # the MujocoMomentArms evaluator (zero crossings are refined on it)
    osim_path: Path | None
    use_opensim: bool
    timings: dict = field(default_factory=dict)


def evaluate_sweeps(model, mjmodel, osim_path, protocols, points: int, use_opensim: bool) -> Sweeps:
    """Sweep every DoF under each protocol; MuJoCo on ``mjmodel``, OpenSim on ``osim_path`` if ``use_opensim``."""
    from flycompile.sim.momentarm import MujocoMomentArms, OpenSimMomentArms

    timings = {}
    Q, meta = sweep_poses(model, protocols, points)
    dofs, muscles = model.dof_names, model.muscle_names

    t0 = time.perf_counter()
    mj = MujocoMomentArms(model, mjmodel=mjmodel)
    _, R_mj = mj.evaluate(Q)
    timings["mujoco_s"] = time.perf_counter() - t0

    R_os = np.full_like(R_mj, np.nan)
    if use_opensim:
        from tqdm import tqdm

        t0 = time.perf_counter()
        osm = OpenSimMomentArms(osim_path, dofs=dofs, muscles=muscles)
        about = [None] * len(Q)
        for _, j, sl in meta:
            for k in range(sl.start, sl.stop):
                about[k] = [dofs[j]]
        with tqdm(total=len(Q), desc="OpenSim moment arms", unit="pose", leave=False) as bar:
            _, R_os = osm.evaluate(Q, about=about, progress=bar.update)
        timings["opensim_s"] = time.perf_counter() - t0
    return Sweeps(Q, meta, R_mj, R_os, mj, osim_path, use_opensim, timings)


# ----------------------------------------------------------------------------- the analysis


@dataclass
class MomentArmAnalysis:
    """What :func:`analyse` finds; rows are dicts keyed by the column names the experiment writes."""

    sweeps: Sweeps
    span: np.ndarray  # (n_muscle, n_dof) bool: the muscle spans the DoF
    stats: list[dict]  # per protocol × DoF × spanning muscle
    max_diff: dict  # the largest |MuJoCo − OpenSim| and where
    table: list[dict]  # the sign table: one row per declared action (or per muscle with none)
    pairs: list[dict]  # antagonist pairs and the fraction of each sweep with opposite signs
    undeclared: dict  # {muscle: literature role words no declared action covers}
    literature: dict  # {muscle: literature role}
    literature_about: dict | None  # the literature file, its source and how many muscles it names


def _sweep_stats(model, sw: Sweeps, span, declared):
    dofs, muscles = model.dof_names, model.muscle_names
    use_os = sw.use_opensim
    stats = []
    max_diff = {"value_mm": 0.0 if use_os else None, "protocol": "", "dof": "", "muscle": "", "angle": None}
    for p, j, sl in sw.meta:
        x = sw.Q[sl, j]
        for i in range(len(muscles)):
            r, ro = sw.R_mj[sl, i, j], sw.R_os[sl, i, j]
            diff = float(np.max(np.abs(r - ro))) if use_os else float("nan")
            if use_os and diff > max_diff["value_mm"]:
                kk = int(np.argmax(np.abs(r - ro)))
                max_diff.update(value_mm=diff, protocol=p, dof=dofs[j], muscle=muscles[i], angle=float(x[kk]))
            if not span[i, j]:
                continue
            s = declared.get((muscles[i], dofs[j]), 0)
            f = _moment_arm_fn(sw.mujoco, sw.Q[sl.start].copy(), j, i)
            zc = _zero_crossings(f, x, r)
            opp = _opposite_intervals(f, float(x[0]), float(x[-1]), zc, s) if s else []
            stats.append({
                "protocol": p, "dof": dofs[j], "muscle": muscles[i], "group": model.muscle(muscles[i]).group,
                "min": float(r.min()), "max": float(r.max()), "mean": float(r.mean()),
                "sign": _sign_label(r), "sign_changes": _sign_changes(r),
                "zero_crossings": zc,
                "sign_opensim": _sign_label(ro) if use_os else "",
                "max_abs_diff_opensim": diff,
                "declared": {1: "positive", -1: "negative", 0: ""}[s],
                "matches_declared": "" if not s else ("no" if opp or not np.all(s * r > 0) else "yes"),
                "frac_declared": float(np.mean(s * r > 0)) if s else float("nan"),
                "opposite_on": opp,
            })
    return stats, max_diff


def _sign_table(model, sw: Sweeps, stats, protocols, literature):
    from flycompile.sim.momentarm import OpenSimMomentArms

    dofs, muscles = model.dof_names, model.muscle_names
    use_os = sw.use_opensim
    by_key = {(st["protocol"], st["dof"], st["muscle"]): st for st in stats}
    di = {n: j for j, n in enumerate(dofs)}
    mj_def = sw.mujoco.moment_arms(model.default_q()[None])[0]
    os_def = None
    if use_os:
        os_def = OpenSimMomentArms(sw.osim_path, dofs=dofs, muscles=muscles).moment_arms(model.default_q()[None])[0]
    table = []
    for mus in model.muscles:
        if not mus.actions:
            table.append({"muscle": mus.name, "group": mus.group, "literature_role": literature.get(mus.name, ""),
                          "dof": "", "declared_direction": "", "declared_role": "", "verdict": "no declared action"})
            continue
        for a in mus.actions:
            s = int(a.direction)
            i, j = muscles.index(mus.name), di[a.dof]
            row = {"muscle": mus.name, "group": mus.group, "dof": a.dof,
                   "declared_direction": "positive" if s > 0 else "negative", "declared_role": a.role}
            row.update(literature_check(model, mus.name, a.dof, s, a.role, literature))
            row["moment_arm_default_mujoco"] = float(mj_def[i, j])
            row["moment_arm_default_opensim"] = float(os_def[i, j]) if os_def is not None else float("nan")
            ok_all = s * mj_def[i, j] > 0
            flips = []
            for p in protocols:
                st = by_key[(p, a.dof, mus.name)]
                row[f"sign_{p}"] = st["sign"]
                row[f"frac_declared_{p}"] = st["frac_declared"]
                row[f"opposite_on_{p}"] = st["opposite_on"]
                row[f"zero_crossings_{p}"] = st["zero_crossings"]
                if use_os:
                    row[f"opensim_agrees_{p}"] = "yes" if st["sign_opensim"] == st["sign"] else "no"
                if st["matches_declared"] != "yes":
                    flips.append(p)
            lit_ok = (row["role_agrees_literature"] in ("yes", "n/a")
                      and row["direction_naming_agrees"] in ("yes", "n/a"))
            if not ok_all:
                verdict = "disagrees: opposite sign at the default pose"
            elif flips:
                verdict = "flips over the range (" + ", ".join(flips) + ")"
            else:
                verdict = "matches"
            if not lit_ok:
                verdict += "; declared action does not match the literature role"
            row["verdict"] = verdict
            table.append(row)
    return table


def _antagonists(model, sw: Sweeps):
    """Antagonist pairs (flexor/extensor etc.): the fraction of each sweep of their DoF with opposite signs."""
    from flycompile.sim.momentarm import antagonist_pairs

    muscles = model.muscle_names
    di = {n: j for j, n in enumerate(model.dof_names)}
    pairs = []
    for a_, b_, d in antagonist_pairs(model):
        ia, ib, j = muscles.index(a_), muscles.index(b_), di[d]
        row = {"positive": a_, "negative": b_, "dof": d}
        for p, jj, sl in sw.meta:
            if jj == j:
                ok = sw.R_mj[sl, ia, j] * sw.R_mj[sl, ib, j] < 0
                row[f"frac_opposite_{p}"] = float(np.mean(ok))
        pairs.append(row)
    return pairs


def _undeclared(model, literature) -> dict:
    """Literature role words no declared action covers (e.g. a 'remotion and abduction' muscle declaring one)."""
    undeclared = {}
    for mus in model.muscles:
        lit_words = _role_words(literature.get(mus.name, ""))
        have = set().union(*(_role_words(_norm_role(a.role)) for a in mus.actions)) if mus.actions else set()
        if lit_words - have:
            undeclared[mus.name] = sorted(lit_words - have)
    return undeclared


def analyse(model, sweeps: Sweeps, protocols) -> MomentArmAnalysis:
    """Statistics of every sweep, the sign table, antagonist pairs and uncovered literature roles."""
    from flycompile.sim.momentarm import declared_actions, span_matrix

    span = span_matrix(model)
    lit_table, lit_file = literature_roles_beside(model.source)
    literature = {} if lit_table is None else lit_table.roles()
    lit_about = ({"file": str(lit_file), "source": lit_table.source,
                  "muscles_named": sum(1 for mu in model.muscle_names if mu in literature)}
                 if lit_table is not None else None)
    declared = {(mu, d): s for mu, d, s in declared_actions(model)}
    stats, max_diff = _sweep_stats(model, sweeps, span, declared)
    table = _sign_table(model, sweeps, stats, protocols, literature)
    return MomentArmAnalysis(sweeps=sweeps, span=span, stats=stats, max_diff=max_diff, table=table,
                             pairs=_antagonists(model, sweeps), undeclared=_undeclared(model, literature),
                             literature=literature, literature_about=lit_about)
