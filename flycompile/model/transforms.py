"""Model transforms of muscles: fitted values set on a Model in memory (``dataclasses.replace`` on the frozen IR).

The fit finds muscle parameters in internal units; :func:`set_muscle_values` makes the fitted leg from
them without writing and reloading a spec.  The derived spec the fit writes
(:func:`flycompile.model.derived.fitted_spec_text`) lowers to the same Model (tests/experiments/test_fit.py).
Passive DoF properties are :mod:`flycompile.model.passive`; leg selection :mod:`flycompile.model.legs`.
"""

from __future__ import annotations

import dataclasses

from flycompile.errors import FlycompileError
from flycompile.model import ir as M

__all__ = ["MUSCLE_VALUES", "set_muscle_values"]

#: the muscle parameters a fit sets (internal units: uN, optimal fibre lengths per s, mm, mm)
MUSCLE_VALUES = ("max_isometric_force", "max_contraction_velocity", "optimal_fiber_length", "tendon_slack_length")


def set_muscle_values(model: M.Model, muscles: dict, *, provenance: M.Provenance | None = None,
                      **model_fields) -> M.Model:
    """A copy of `model` with muscles' parameters (and paths) replaced.

    ``muscles``: ``{name: {"values": (F_max, v_max, l_opt, l_ts), "path": [(point, body, pos), ...] or None}}``
    (the fitted spec's input).  ``provenance``: set on every changed muscle.  ``model_fields``: other
    Model fields to set (``name``, ``description``, ``source``).
    """
    unknown = [n for n in muscles if n not in model.muscle_names]
    if unknown:
        raise FlycompileError(f"model '{model.name}' has no muscle {', '.join(map(repr, unknown))}. "
                              f"Available: {', '.join(model.muscle_names)}")
    out = []
    for m in model.muscles:
        fit = muscles.get(m.name)
        if fit is None:
            out.append(m)
            continue
        changes = {k: float(v) for k, v in zip(MUSCLE_VALUES, fit["values"])}
        if fit.get("path") is not None:
            changes["path"] = tuple(M.PathPoint(name=pn, body=b, pos=tuple(float(c) for c in pos))
                                    for pn, b, pos in fit["path"])
        if provenance is not None:
            changes["provenance"] = provenance
        out.append(dataclasses.replace(m, **changes))
    return dataclasses.replace(model, muscles=tuple(out), **model_fields)
