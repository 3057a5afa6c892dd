"""Experiment-level overrides of a Model's passive joint properties (armature, damping, stiffness).

Why: the bundled foreleg carries the passive joint properties of the paper's *MuJoCo* variants
(Özdil, Ning et al. 2025: armature 5e-4 g·mm², damping 0.02, stiffness 0.4 on every DoF; the
conditions of its imitation-learning study, Fig. 5), while its muscle-parameter fit and the replays of
Fig. 3–4 were done in OpenSim on the published ``.osim``, which has no armature (OpenSim coordinates
have none).  The armature is ~500× the leg segments' own rotational inertia about the joints, so it
dominates inverse dynamics: its share armature·q̈ exceeds the rest of the walking ID torque at the
median frame (tests/model/test_passive.py), and the coxa yaw and roll then cannot follow walking.

But MuJoCo needs *some* armature: the core's forces are explicit within a 1e-4 s step, and the bare
segments are so light that the muscles' stiffness and fibre damping make the step unstable.  Measured
with the fitted foreleg (``python scripts/armature_sweep.py``): armature 0 diverges in forward
dynamics within 0.18 s of walking and 0.29 s of grooming, and every candidate of a fit fails;
5e-5 and 5e-6 are stable and lift walking R² of coxa yaw from 0.31 to 0.99 and of coxa roll from 0.58
to 0.94 (same muscles).  ``--set armature=5e-5`` on ``replay`` and ``fit`` runs the leg that way without
editing the spec.  The override is recorded in the run's config; the fitted spec written by ``fit``
carries it (its muscles were fitted for that mechanics), written by :mod:`flycompile.model.derived`.

Every override here is a transform ``Model -> Model`` in internal units (``dataclasses.replace`` on the
frozen IR): replay, fit and imitate run the transformed Model in memory; only a derived spec file
(:mod:`flycompile.model.derived`) converts the values back to a spec's units.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Optional

from flycompile.errors import FlycompileError

__all__ = ["PASSIVE", "override_passive", "set_passive", "passive_values", "without_passive"]

#: the passive properties of a DoF an override may set, with their internal units
PASSIVE = {"armature": "g*mm^2", "damping": "uN*mm*s/rad", "stiffness": "uN*mm/rad", "spring_ref": "rad"}


def _check(key: str, v) -> float:
    if key not in PASSIVE:
        raise FlycompileError(f"unknown passive property '{key}'. Available: {', '.join(PASSIVE)}")
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or (key != "spring_ref" and v < 0):
        raise FlycompileError(f"{key} override must be a finite number{'' if key == 'spring_ref' else ' >= 0'}, "
                              f"got {v!r}")
    return float(v)


def set_passive(model, values: Mapping[str, Mapping[str, float]]):
    """A copy of `model` with the given DoFs' passive properties set: ``{dof name: {property: value}}``.

    Properties: :data:`PASSIVE` (internal units).  DoFs and properties not named keep the Model's values.
    """
    known = set(model.dof_names)
    unknown = [d for d in values if d not in known]
    if unknown:
        raise FlycompileError(f"passive override: model '{model.name}' has no DoF {', '.join(map(repr, unknown))}. "
                              f"Available: {', '.join(model.dof_names)}")
    checked = {d: {k: _check(k, v) for k, v in props.items()} for d, props in values.items()}
    if not any(checked.values()):
        return model
    joints = tuple(dataclasses.replace(j, dofs=tuple(dataclasses.replace(d, **checked[d.name]) if checked.get(d.name)
                                                     else d for d in j.dofs))
                   if any(checked.get(d.name) for d in j.dofs) else j
                   for j in model.joints)
    return dataclasses.replace(model, joints=joints)


def override_passive(model, *, armature: Optional[float] = None, damping: Optional[float] = None,
                     stiffness: Optional[float] = None):
    """A copy of `model` with every DoF's armature (g·mm²), damping (µN·mm·s/rad), stiffness (µN·mm/rad) set.

    ``None`` keeps the Model's own value; the spring reference positions are kept.
    """
    changes = {k: v for k, v in (("armature", armature), ("damping", damping), ("stiffness", stiffness))
               if v is not None}
    if not changes:
        return model
    return set_passive(model, {d: changes for d in model.dof_names})


def without_passive(model):
    """Every DoF's stiffness, damping and armature set to 0 (an OpenSim model's coordinates have none)."""
    return override_passive(model, armature=0.0, damping=0.0, stiffness=0.0)


def passive_values(model, props=tuple(PASSIVE)) -> dict[str, dict[str, float]]:
    """``{dof name: {property: value}}`` of `model` (internal units), for :func:`set_passive` or a derived spec."""
    return {d.name: {k: getattr(d, k) for k in props} for d in model.dofs}
