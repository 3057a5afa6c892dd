"""The study's four passive conditions as Model transforms, with their values from the species data file.

A condition sets every listed DoF's armature, damping, stiffness and spring reference
(:func:`flycompile.model.passive.set_passive`, in memory).  The values are the species' (the paper's
MuJoCo variants for the Drosophila foreleg), read from ``data/study.yaml`` beside the spec or beside a spec
it extends (:mod:`flycompile.spec.sidecar`; ``specs/drosophila/data/study.yaml``), or from a path given.
:func:`condition_spec` keeps a condition as a spec file, written by :mod:`flycompile.model.derived`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from flycompile.errors import FlycompileError

#: name: (label, damping on, stiffness on); armature is on in every condition (the paper's design)
CONDITIONS = {
    "A": ("armature", False, False),
    "AD": ("armature + damping", True, False),
    "ADS": ("armature + damping + stiffness", True, True),
    "AS": ("armature + stiffness", False, True),
}
#: the species data file (in the ``data/`` folder beside the specs)
DATA_FILE = "study.yaml"


@dataclass(frozen=True)
class StudyData:
    """A species' study values (internal units): armature g mm^2, damping uN mm s/rad, stiffness uN mm/rad,
    spring references rad per DoF, the bodies the imitation task tracks, the source, the file."""

    armature: float
    damping: float
    stiffness: float
    spring_ref: dict
    tracked_bodies: tuple
    source: str
    path: Path


def _number(path, key, v, *, nonnegative=True) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (nonnegative and v < 0):
        raise FlycompileError(f"{path}: {key} must be a finite number{' >= 0' if nonnegative else ''}, got {v!r}")
    return float(v)


def read_study_data(path) -> StudyData:
    """Read and check a species study file (see ``specs/drosophila/data/study.yaml``)."""
    from flycompile.spec.sidecar import read_sidecar

    path = Path(path)
    d = read_sidecar(path)
    p = d.get("passive")
    if not isinstance(p, dict) or not isinstance(p.get("spring_ref"), dict):
        raise FlycompileError(f"{path}: needs 'passive:' with armature, damping, stiffness and "
                              "'spring_ref: {dof: rad}'")
    bodies = d.get("tracked_bodies") or ()
    if not isinstance(bodies, (list, tuple)) or not all(isinstance(b, str) for b in bodies):
        raise FlycompileError(f"{path}: tracked_bodies must be a list of body names")
    return StudyData(armature=_number(path, "passive.armature", p.get("armature")),
                     damping=_number(path, "passive.damping", p.get("damping")),
                     stiffness=_number(path, "passive.stiffness", p.get("stiffness")),
                     spring_ref={str(k): _number(path, f"passive.spring_ref.{k}", v, nonnegative=False)
                                 for k, v in p["spring_ref"].items()},
                     tracked_bodies=tuple(bodies), source=str(d.get("source", "")), path=path)


def study_data(spec=None, path=None) -> StudyData:
    """The study data of `spec` (a spec path or a Model with a ``source``), or of the file at `path`."""
    if path is None:
        from flycompile.spec.sidecar import find_sidecar

        src = getattr(spec, "source", spec)
        path = find_sidecar(src, DATA_FILE) if src else None
        if path is None:
            raise FlycompileError(f"no species study data (data/{DATA_FILE}) beside the spec {src or '(none)'} or the "
                                  "specs it extends; write one (see specs/drosophila/data/study.yaml) or pass its path")
    return read_study_data(path)


def check_condition(condition: str) -> str:
    if condition not in CONDITIONS:
        raise FlycompileError(f"unknown passive condition '{condition}'. Available: {', '.join(CONDITIONS)}")
    return condition


def condition_overrides(condition: str, data: StudyData) -> dict:
    """{dof name: {armature, damping, stiffness, spring_ref}} of a condition (internal units)."""
    _, damp, stiff = CONDITIONS[check_condition(condition)]
    return {d: {"armature": data.armature, "damping": data.damping if damp else 0.0,
                "stiffness": data.stiffness if stiff else 0.0, "spring_ref": ref} for d, ref in data.spring_ref.items()}


def condition_model(model, condition: Optional[str], data: StudyData | None = None):
    """`model` with the passive properties of `condition` (``None``: `model` itself); data from its spec's folder."""
    from flycompile.model.passive import set_passive

    if condition is None:
        return model
    check_condition(condition)
    data = data or study_data(model)
    over = condition_overrides(condition, data)
    missing = sorted(set(over) - set(model.dof_names))
    if missing:
        raise FlycompileError(f"{data.path}: the passive conditions are defined for DoFs model '{model.name}' "
                              f"lacks: {missing}")
    return set_passive(model, over)


def condition_spec(base_spec, condition: str, path, data: StudyData | None = None) -> Path:
    """Write the spec that ``extends`` `base_spec` with the passive properties of `condition`; returns its path."""
    from flycompile.model.derived import passive_spec_text, write_spec

    base_spec, path = Path(base_spec).resolve(), Path(path)
    data = data or study_data(base_spec)
    label = CONDITIONS[check_condition(condition)][0]
    head = (f"Passive condition {condition} ({label}) of the imitation study, written by flycompile.rl.study.\n"
            f"Values: {data.source} ({data.path.name}).")
    text = passive_spec_text(base_spec=base_spec, out_path=path, values=condition_overrides(condition, data),
                             source=f"passive condition {condition} of the imitation study: {data.source}", header=head)
    return write_spec(path, text)
