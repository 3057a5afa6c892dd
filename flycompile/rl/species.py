"""A species' imitation data, kept beside its specs: ``data/study.yaml`` (e.g. ``specs/drosophila/data/study.yaml``).

The passive values of the study's conditions (:mod:`flycompile.rl.study.conditions`) and the bodies the
imitation task tracks (:func:`flycompile.rl.env.tracked_bodies`), found beside the model's spec or a spec it
extends (:mod:`flycompile.spec.sidecar`), so another leg or species brings its own file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from flycompile.errors import FlycompileError

__all__ = ["DATA_FILE", "StudyData", "read_study_data", "study_data"]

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
