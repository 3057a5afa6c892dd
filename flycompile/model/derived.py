"""The one writer of derived spec files: a YAML that ``extends`` a spec with values of a transformed Model.

Experiments change a leg as a Model transform in internal units (mm, g, s, rad; :mod:`flycompile.model.passive`,
the fit's muscle values) and run it in memory.  When a changed leg must outlive the run (the fitted
spec and its mirror; a passive condition or the OpenSim peer kept as a file), this module writes it, and
it is the only code that writes a spec file from the program.  Every value goes back to the *base spec's
declared units* with :meth:`flycompile.units.Converter.back`, the inverse of lowering, so that loading
the derived spec gives back the transformed Model's numbers (tests/model/test_derived.py, with specs in µm and m).

* :func:`passive_joints`: ``joints:`` entries that restate every DoF of the base spec (``extends`` merges
  joints by name but replaces their ``dofs`` lists) with some passive properties set, each as
  ``{value, provenance: derived, source}`` (``spring_ref`` as a plain angle: the language has no
  provenance there).  DoFs are matched through the base spec's own ``mirror.rename`` (a mirrored spec's
  Model names its DoFs after the rename, its file before it).
* :func:`fitted_spec_text`: what the fit changed, per muscle: max isometric force (as the specific tension
  when the base states pcsa x specific tension), max contraction velocity, optimal fibre length, tendon
  slack length as ``{value, provenance: fitted, source}`` and, when a path point moved, the whole ``path``
  (every point restated; moved points carry their fitted position).
* :func:`mirror_spec_text`: the contralateral leg, a spec that extends another with ``mirror:`` (the
  paper mirrored its fitted left foreleg to the right); plane and rename are the caller's (species data).
* :func:`passive_spec_text`: a spec extending the base with passive properties set (a condition).

Floats are ``repr``-exact; the order is the Model's.  :func:`write_spec` writes atomically.
"""

from __future__ import annotations

import os
from pathlib import Path

import yaml

from flycompile.errors import FlycompileError

FIELDS = ("max_isometric_force", "max_contraction_velocity", "optimal_fiber_length", "tendon_slack_length")
#: how each written value converts (a :class:`flycompile.units.Converter` method), as lowering converts it
KIND = {"max_isometric_force": "force", "max_contraction_velocity": "rate", "optimal_fiber_length": "length",
        "tendon_slack_length": "length", "armature": "inertia", "damping": "damping", "stiffness": "stiffness",
        "spring_ref": "angle"}

__all__ = ["fitted_spec_text", "mirror_spec_text", "passive_joints", "passive_spec_text", "spec_converter",
           "write_spec"]


class _Dumper(yaml.SafeDumper):
    pass


def _float(dumper, x):
    return dumper.represent_scalar("tag:yaml.org,2002:float", repr(float(x)))


_Dumper.add_representer(float, _float)


def _rel(target: Path, out: Path) -> str:
    return os.path.relpath(Path(target).resolve(), Path(out).resolve().parent).replace(os.sep, "/")


def _dump(doc: dict) -> str:
    return yaml.dump(doc, Dumper=_Dumper, sort_keys=False, width=120, allow_unicode=True, default_flow_style=None)


def _comment(header: str) -> str:
    return "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())


def _raw(base_spec) -> dict:
    from flycompile.spec.load import load_raw

    data, _ = load_raw(Path(base_spec).resolve())
    return data


def spec_converter(base_spec):
    """The Converter of the base spec's declared units (after ``extends``; defaults filled as the language does)."""
    from flycompile.spec.language import Units
    from flycompile.units import Converter

    data = _raw(base_spec)
    try:
        units = Units.model_validate(data.get("units"))
    except Exception as e:  # noqa: BLE001 - pydantic's message names the field
        raise FlycompileError(f"{base_spec}: the units of the spec a derived spec extends are not valid: {e}") from None
    return Converter.of(units)


def _mirror_rename(data: dict):
    """The name rewrite lowering applies to the base spec's elements (its ``mirror.rename``), as a function."""
    rules = ((data.get("mirror") or {}).get("rename") or []) if isinstance(data.get("mirror"), dict) else []

    def rename(name: str) -> str:
        for a, b in rules:
            name = name.replace(a, b)
        return name

    return rename


def _quantity(value: float, provenance: str, source: str) -> dict:
    return {"value": value, "provenance": provenance, "source": source}


def passive_joints(base_spec, values: dict, *, source: str) -> list[dict]:
    """``joints:`` entries restating every DoF of `base_spec` with `values` set (internal units, converted back).

    ``values``: ``{dof name in the Model: {property: value}}`` (:func:`flycompile.model.passive.passive_values`);
    every joint with DoFs is restated (``extends`` replaces a joint's ``dofs`` list), DoFs not in ``values``
    unchanged.  A DoF named in ``values`` that the base spec lacks is an error.
    """
    data = _raw(base_spec)
    cv = spec_converter(base_spec)
    rename = _mirror_rename(data)
    joints, seen = [], set()
    for j in data.get("joints") or []:
        if not j.get("dofs"):
            continue
        dofs = []
        for d in j["dofs"]:
            d = dict(d)
            name = rename(d.get("name", ""))
            for key, v in (values.get(name) or {}).items():
                x = cv.back(KIND[key], v)
                d[key] = x if key == "spring_ref" else _quantity(x, "derived", source)
                seen.add(name)
            dofs.append(d)
        joints.append({"name": j["name"], "dofs": dofs})
    missing = [n for n, v in values.items() if v and n not in seen]
    if missing:
        raise FlycompileError(f"{base_spec}: no DoF {', '.join(map(repr, missing))} to restate in a derived spec")
    return joints


def fitted_spec_text(*, base_spec, out_path, name: str, description: str, muscles: dict, source: str,
                     value_source: str | None = None, header: str = "", joints: list | None = None) -> str:
    """``muscles``: {name: {"values": (F_max, v_max, l_opt, l_ts), "path": [(name, body, pos), ...] or None}}.

    Values in internal units (µN, optimal fibre lengths/s, mm), written in the base spec's units.
    ``joints``: :func:`passive_joints` when the fit ran with a passive override: the fitted muscles belong
    to that mechanics, so the fitted spec carries it.
    """
    cv = spec_converter(base_spec)
    by_pcsa = {m["name"]: m for m in _raw(base_spec).get("muscles") or []
               if isinstance(m, dict) and m.get("max_isometric_force") is None and m.get("pcsa") is not None}
    items = []
    for mname, fit in muscles.items():
        d = {"name": mname}
        for key, v in zip(FIELDS, fit["values"]):
            if key == "max_isometric_force" and mname in by_pcsa:  # the base gives pcsa x specific tension
                d["specific_tension"] = _quantity(_specific_tension(cv, by_pcsa[mname]["pcsa"], v), "fitted",
                                                  value_source or source)
                continue
            d[key] = _quantity(cv.back(KIND[key], v), "fitted", value_source or source)
        if fit.get("path") is not None:
            d["path"] = [{"name": pn, "body": b, "pos": [cv.back("length", c) for c in pos]}
                         for pn, b, pos in fit["path"]]
        d["provenance"] = {"kind": "fitted", "source": value_source or source}
        items.append(d)
    doc = {"extends": _rel(base_spec, out_path), "name": name, "description": description,
           "provenance": {"kind": "fitted", "source": source}, "muscles": items}
    if joints:
        doc["joints"] = joints
    return _comment(header) + _dump(doc)


def _specific_tension(cv, pcsa, force: float) -> float:
    """The specific tension that, times the base's `pcsa`, lowers to `force` (a muscle whose force the spec
    states as pcsa x specific tension keeps that form; its pcsa stays the spec's)."""
    from flycompile.units import preimage

    a = float(pcsa["value"] if isinstance(pcsa, dict) else pcsa)
    return preimage(lambda s: cv.force(a * s), float(force), cv.back("force", force) / a)


def mirror_spec_text(*, fitted_spec, out_path, name: str, plane: str, rename, header: str = "",
                     description: str | None = None) -> str:
    """A spec that extends `fitted_spec` with ``mirror: {plane, rename}`` (``rename``: [from, to] pairs)."""
    doc = {"extends": _rel(fitted_spec, out_path), "name": name,
           "description": description or f"The fitted leg mirrored (reflection through the ground {plane} plane).",
           "mirror": {"plane": plane, "rename": [list(r) for r in rename]}}
    return "".join(f"# {line}\n" for line in header.splitlines()) + _dump(doc)


def passive_spec_text(*, base_spec, out_path=None, values: dict, source: str, name: str | None = None,
                      description: str | None = None, header: str = "") -> str:
    """A spec that extends `base_spec` with passive DoF properties set (:func:`passive_joints`).

    ``out_path``: where the text will be written (``extends`` relative to it); ``None``: an absolute ``extends``.
    """
    base = Path(base_spec).resolve()
    doc = {"extends": _rel(base, out_path) if out_path is not None else str(base)}
    if name is not None:
        doc["name"] = name
    if description is not None:
        doc["description"] = description
    doc["joints"] = passive_joints(base, values, source=source)
    return _comment(header) + _dump(doc)


def write_spec(path, text: str) -> Path:
    """Write a derived spec atomically (temporary file, then rename); returns its path."""
    from flycompile.io import atomic_write_text

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)
    return path
