"""The fitted spec: a YAML that ``extends`` the original with the fitted muscle values, and its mirror.

``fitted_spec_text`` writes only what the fit changed, per muscle: max isometric force, max contraction
velocity, optimal fibre length, tendon slack length as ``{value, provenance: fitted, source}`` and, when
a path point moved, the whole ``path`` (``extends`` replaces nested lists, so every point is restated;
moved points carry their fitted position).  Floats are ``repr``-exact; the order is the Model's.
``mirror_spec_text`` writes the contralateral leg: a spec that extends the fitted one with ``mirror:``
(the paper mirrored its fitted left foreleg to the right).
"""

from __future__ import annotations

import os
from pathlib import Path

import yaml

FIELDS = ("max_isometric_force", "max_contraction_velocity", "optimal_fiber_length", "tendon_slack_length")


class _Dumper(yaml.SafeDumper):
    pass


def _float(dumper, x):
    return dumper.represent_scalar("tag:yaml.org,2002:float", repr(float(x)))


_Dumper.add_representer(float, _float)


def _rel(target: Path, out: Path) -> str:
    return os.path.relpath(Path(target).resolve(), Path(out).resolve().parent).replace(os.sep, "/")


def fitted_spec_text(*, base_spec, out_path, name: str, description: str, muscles: dict, source: str,
                     value_source: str | None = None, header: str = "", joints: list | None = None) -> str:
    """``muscles``: {name: {"values": (F_max, v_max, l_opt, l_ts), "path": [(name, body, pos), ...] or None}}.

    ``joints``: restated joints (:func:`flycompile.model.passive.restated_joints`) when the fit ran with a passive
    override: the fitted muscles belong to that mechanics, so the fitted spec carries it.
    """
    items = []
    for mname, fit in muscles.items():
        d = {"name": mname}
        for key, v in zip(FIELDS, fit["values"]):
            d[key] = {"value": float(v), "provenance": "fitted", "source": value_source or source}
        if fit.get("path") is not None:
            d["path"] = [{"name": pn, "body": b, "pos": [float(c) for c in pos]} for pn, b, pos in fit["path"]]
        d["provenance"] = {"kind": "fitted", "source": value_source or source}
        items.append(d)
    doc = {"extends": _rel(base_spec, out_path), "name": name, "description": description,
           "provenance": {"kind": "fitted", "source": source}, "muscles": items}
    if joints:
        doc["joints"] = joints
    text = yaml.dump(doc, Dumper=_Dumper, sort_keys=False, width=120, allow_unicode=True, default_flow_style=None)
    return "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + text


def mirror_spec_text(*, fitted_spec, out_path, name: str, plane: str = "xy", rename=(("LF", "RF"),),
                     header: str = "") -> str:
    doc = {"extends": _rel(fitted_spec, out_path), "name": name,
           "description": "The fitted left foreleg mirrored to the right (reflection through the ground "
                          f"{plane} plane, the thorax's sagittal plane).",
           "mirror": {"plane": plane, "rename": [list(r) for r in rename]}}
    text = yaml.dump(doc, Dumper=_Dumper, sort_keys=False, width=120, allow_unicode=True, default_flow_style=None)
    return "".join(f"# {line}\n" for line in header.splitlines()) + text
