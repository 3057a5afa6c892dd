"""Experiment-level overrides of a Model's passive joint properties (armature, damping, stiffness).

Why: the bundled foreleg carries the passive joint properties of the paper's *MuJoCo* variants
(Özdil, Ning et al. 2025: armature 5e-4 g·mm², damping 0.02, stiffness 0.4 on every DoF; the
conditions of its imitation-learning study, Fig. 5), while its muscle-parameter fit and the replays of
Fig. 3–4 were done in OpenSim on the published ``.osim``, which has no armature (OpenSim coordinates
have none).  The armature is ~500× the leg segments' own rotational inertia about the joints, so it
dominates inverse dynamics: its share armature·q̈ exceeds the rest of the walking ID torque at the
median frame (tests/test_passive.py), and the coxa yaw and roll then cannot follow walking.

But MuJoCo needs *some* armature: the core's forces are explicit within a 1e-4 s step, and the bare
segments are so light that the muscles' stiffness and fibre damping make the step unstable.  Measured
with the fitted foreleg (``python scripts/armature_sweep.py``): armature 0 diverges in forward
dynamics within 0.18 s of walking and 0.29 s of grooming, and every candidate of a fit fails;
5e-5 and 5e-6 are stable and lift walking R² of coxa yaw from 0.31 to 0.99 and of coxa roll from 0.58
to 0.94 (same muscles).  ``--set armature=5e-5`` on ``replay`` and ``fit`` runs the leg that way without
editing the spec.  The override is recorded in the run's config; a fitted spec written by ``fit``
does not inherit it (it changes only muscle parameters).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

from flycompile.errors import FlycompileError

__all__ = ["override_passive", "restated_joints"]


def override_passive(model, *, armature: Optional[float] = None, damping: Optional[float] = None,
                     stiffness: Optional[float] = None):
    """A copy of `model` with every DoF's armature (g·mm²), damping (µN·mm·s/rad), stiffness (µN·mm/rad) set.

    ``None`` keeps the Model's own value; the spring reference positions are kept.
    """
    changes = {k: v for k, v in (("armature", armature), ("damping", damping), ("stiffness", stiffness))
               if v is not None}
    if not changes:
        return model
    for k, v in changes.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise FlycompileError(f"{k} override must be a finite number >= 0, got {v!r}")
    joints = tuple(dataclasses.replace(j, dofs=tuple(dataclasses.replace(d, **{k: float(v) for k, v in changes.items()})
                                                     for d in j.dofs))
                   for j in model.joints)
    return dataclasses.replace(model, joints=joints)


def restated_joints(base_spec, values: dict, *, source: str) -> list[dict]:
    """``joints:`` entries for a spec that ``extends`` `base_spec` with some DoF properties changed.

    ``values``: {property: value} (e.g. ``{"armature": 5e-5}``).  ``extends`` merges joints by name but
    replaces their ``dofs`` lists, so every DoF is restated from the base spec's own (merged) data with only
    those properties changed, each as a Quantity with provenance ``derived`` and `source`.
    """
    from flycompile.spec.load import load_raw

    data, _ = load_raw(base_spec)
    joints = []
    for j in data.get("joints") or []:
        if not j.get("dofs"):
            continue
        dofs = []
        for d in j["dofs"]:
            d = dict(d)
            for key, v in values.items():
                d[key] = {"value": float(v), "provenance": "derived", "source": source}
            dofs.append(d)
        joints.append({"name": j["name"], "dofs": dofs})
    return joints
