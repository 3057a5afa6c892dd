"""The study's four passive conditions as Model transforms, with their values from the species data file.

A condition sets every listed DoF's armature, damping, stiffness and spring reference
(:func:`flycompile.model.passive.set_passive`, in memory).  The values are the species' (the paper's
MuJoCo variants for the Drosophila foreleg), read from ``data/study.yaml`` beside the spec or beside a spec
it extends (:mod:`flycompile.rl.species`; ``specs/drosophila/data/study.yaml``), or from a path given.
:func:`condition_spec` keeps a condition as a spec file, written by :mod:`flycompile.model.derived`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from flycompile.errors import FlycompileError
from flycompile.rl.species import DATA_FILE, StudyData, study_data  # noqa: F401 - public here too

#: name: (label, damping on, stiffness on); armature is on in every condition (the paper's design)
CONDITIONS = {
    "A": ("armature", False, False),
    "AD": ("armature + damping", True, False),
    "ADS": ("armature + damping + stiffness", True, True),
    "AS": ("armature + stiffness", False, True),
}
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
