"""The whole model → spec data: bodies in tree order, joints, muscles, springs, landmarks, gravity and credits,
what cannot be imported warned; and the result checked against :class:`flycompile.spec.Spec`."""

from __future__ import annotations

from flycompile.importers.osim.bodies import body
from flycompile.importers.osim.defaults import SUPPORTED_MUSCLES
from flycompile.importers.osim.document import objects
from flycompile.importers.osim.errors import OsimImportError, tag
from flycompile.importers.osim.frames import Components
from flycompile.importers.osim.joints import coordinate_names, joint, locked_coordinates
from flycompile.importers.osim.muscles import curve_warnings, muscle
from flycompile.importers.osim.poses import frame_dict, point_in
from flycompile.importers.osim.reading import Reading
from flycompile.importers.osim.springs import spring
from flycompile.importers.osim.tree import joints_by_child, keep_bodies, tree_order
from flycompile.importers.osim.units import gravity_warning

#: the key order of a welded body (``frame`` after the inertia, before the meshes, for reading)
_WELDED_BODY_KEYS = ("name", "parent", "mass", "com", "inertia", "frame", "meshes", "provenance")


def spec_data(r: Reading) -> dict:
    """The spec data of the model being read (warnings go to ``r``)."""
    d = r.doc
    m = r.model
    comps = Components(d, m)
    notes: dict[str, list[str]] = {}
    joints = [joint(r, comps, j) for j in comps.joints]
    by_child = joints_by_child(d, joints, comps.bodies)
    all_coords = {c for j in comps.joints for c in coordinate_names(j)}
    order = keep_bodies(tree_order(d, m, comps.bodies, by_child), by_child, r.keep)
    kept = set(order)
    locked = [c for j in joints if j["child"] in kept for c in locked_coordinates(r, j)]

    bodies, spec_joints, dofs_by_name = [], [], {}
    for b in order:
        jd = by_child[b]
        bd = body(r, b, comps.bodies[b])
        bd["parent"] = jd["parent"]
        if jd["weld"]:
            bd["frame"] = frame_dict(jd["frame"])
            bd = {k: bd[k] for k in _WELDED_BODY_KEYS if k in bd}
        else:
            jo = {"name": jd["name"], "parent": jd["parent"], "child": b}
            if not jd["parent_frame"].identity:
                jo["parent_frame"] = frame_dict(jd["parent_frame"])
            if not jd["child_frame"].identity:
                jo["child_frame"] = frame_dict(jd["child_frame"])
            jo["dofs"] = jd["dofs"]
            for dof in jd["dofs"]:
                dofs_by_name[dof["name"]] = dof
            spec_joints.append(jo)
        bodies.append(bd)
    for c in locked:
        r.warn(f"coordinate '{c}' is locked: folded into a fixed rotation at its default value")

    muscles = []
    for f in objects(m.find("ForceSet")):
        t = tag(f)
        if t in SUPPORTED_MUSCLES:
            mu = muscle(r, comps, f, kept, notes)
            if mu is not None:
                muscles.append(mu)
        elif t == "SpringGeneralizedForce":
            spring(r, f, dofs_by_name, locked=locked, all_coords=all_coords)
        elif t.endswith("Muscle") or f.find("GeometryPath") is not None:
            raise d.err(f"unsupported muscle type <{t}> (supported: {', '.join(SUPPORTED_MUSCLES)})", f)
        else:
            r.warn(f"force <{t}> '{f.get('name')}' not imported (flycompile has no equivalent)")
    for w in curve_warnings(notes):
        r.warn(w)
    landmarks = _landmarks(r, comps, kept)
    _warn_not_imported(r)

    gravity = list(d.floats(m, "gravity", 3, (0.0, -9.80665, 0.0)))
    w = gravity_warning(gravity, r.units)
    if w:
        r.warn(w)
    credits = d.text(m, "credits")
    pubs = d.text(m, "publications")
    cred = "; ".join(x for x in (credits, "" if pubs in ("", "Unassigned") else pubs) if x)
    data = {
        "flycompile": 1,
        "name": m.get("name") or d.path.stem,
        "description": f"Imported from {r.src} (OpenSim {d.root.get('Version')}) by flycompile.importers.osim"
                       + (f", keeping bodies matching {r.keep!r} and their ancestors" if r.keep else ""),
        "units": r.units,
        "gravity": gravity,
        "provenance": {"kind": "literature", "source": r.src},
    }
    if cred:
        data["credits"] = f"{cred} (from {r.src})"
    data["bodies"] = bodies
    data["joints"] = spec_joints
    data["muscles"] = muscles
    if landmarks:
        data["landmarks"] = landmarks
    return data


def _landmarks(r: Reading, comps: Components, kept: set) -> list[dict]:
    """Markers on kept bodies → spec landmarks (markers on Ground are warned)."""
    d = r.doc
    landmarks = []
    for mk in objects(r.model.find("MarkerSet")):
        body_, F = comps.socket_frame(f"/markerset/{mk.get('name')}", d.text(mk, "socket_parent_frame"), mk)
        if body_ != "ground" and body_ not in kept:
            continue
        if body_ == "ground":
            r.warn(f"marker '{mk.get('name')}' on ground not imported")
            continue
        loc = point_in(F, d.floats(mk, "location", 3, (0.0, 0.0, 0.0)))
        landmarks.append({"name": mk.get("name"), "body": body_, "pos": list(loc),
                          "provenance": {"kind": "literature", "source": f"{r.src} (Marker)"}})
    return landmarks


def _warn_not_imported(r: Reading) -> None:
    """Constraints, contact geometry, controllers, probes and model components other than offset frames are warned."""
    m = r.model
    for setname in ("ConstraintSet", "ContactGeometrySet", "ControllerSet", "ProbeSet"):
        objs = objects(m.find(setname))
        if objs:
            r.warn(f"{setname}: {len(objs)} element(s) not imported "
                   f"({', '.join(o.get('name') or tag(o) for o in objs)})")
    comps = m.find("components")
    for c in (comps if comps is not None else []):
        if isinstance(c.tag, str) and tag(c) != "PhysicalOffsetFrame":
            r.warn(f"model component <{tag(c)}> '{c.get('name')}' not imported")


def validate(data: dict, file: str) -> None:
    """Raise :class:`OsimImportError` unless ``data`` is a valid spec (the language's and the semantic checks)."""
    import pydantic

    from flycompile.errors import format_path
    from flycompile.spec.language import Spec
    from flycompile.spec.validate import semantic_problems

    try:
        spec = Spec.model_validate(data)
    except pydantic.ValidationError as e:
        raise OsimImportError(file, "the imported model is not a valid spec:\n" + str(e)) from None
    problems = semantic_problems(spec)
    if problems:
        raise OsimImportError(file, "the imported model is not a valid spec:\n" +
                              "\n".join(f"  {format_path(p)}: {msg}" for p, msg in problems))
