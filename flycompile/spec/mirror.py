"""Reflecting and renaming a spec's elements: the one mirroring, for ``include: {mirror, rename}`` and a top-level ``mirror:``.

Every frame is reflected by the same M = diag(±1) (the reflected plane's normal coordinate negated):
positions p' = M p, rotations R' = M R M (each body-fixed X-Y-Z angle flips sign unless it is about
the reflected axis, since M Rx(a) M = R(-M x, a)), inertia I' = M I M and each joint axis a' = -M a,
so that the same joint angle gives the mirror-image pose (M R(a, q) M = R(-M a, q)); world positions
then satisfy x' = M x.  Ranges, defaults and muscle physiology are unchanged.

It works on spec data (the YAML's mappings, in the spec's own units) because ``include:`` must mirror
before the including file's lists are merged by name, keeping every element's file:line; a top-level
``mirror:`` (:func:`mirror_spec`, applied by :func:`flycompile.model.lower.lower`) is the special case
"every body, in the ground frame", plus gravity and the spec's name.  Reflection is a change of sign,
exact in floating point and commuting with unit conversion, so mirroring before or after lowering
gives the same numbers.
"""

from __future__ import annotations

from typing import Callable

__all__ = ["PLANE_AXIS", "reflect", "reflected_identity", "rename_elements", "substring_renamer", "mirror_spec"]

PLANE_AXIS = {"yz": 0, "xz": 1, "xy": 2}  # the coordinate a reflection through the plane negates


def _reflectors(plane: str):
    """(vec, rot): a position reflected (M p) and a body-fixed X-Y-Z rotation reflected (M R M) through `plane`."""
    k = PLANE_AXIS[plane]
    s = [1.0, 1.0, 1.0]
    s[k] = -1.0

    def vec(v):
        return [float(s[c] * v[c]) for c in range(3)]

    def rot(e):
        return [float(e[c]) if c == k else float(-e[c]) for c in range(3)]

    return vec, rot


def reflected_identity(plane: str) -> tuple[list, list]:
    """(translation, rotation_xyz) of the identity frame reflected through `plane`: zeros, some of them -0.0.

    Lowering gives a mirrored spec's welds this child frame (a weld's child frame is not written in a
    spec), so every frame of a mirrored Model is a reflected one, down to the sign of its zeros, as
    when the Model itself was reflected (the .osim writes -0.0 as it is).
    """
    vec, rot = _reflectors(plane)
    return vec([0.0, 0.0, 0.0]), rot([0.0, 0.0, 0.0])


def reflect(data: dict, *, plane: str, own_bodies: set, attach: str | None = None,
            outside: Callable[[str], None] | None = None) -> None:
    """Reflect, in place, the elements of spec data on `own_bodies` through `plane` of the frame of `attach` (ground if None).

    With `attach`, everything reflected must be expressed in the attach body's frame or below it;
    ``outside(what)`` is called (and should raise) for an element that is not.
    """
    vec, rot = _reflectors(plane)
    s = vec([1.0, 1.0, 1.0])

    def pose(f):
        f = dict(f)
        if "translation" in f:
            f["translation"] = vec(f["translation"])
        if "rotation_xyz" in f:
            f["rotation_xyz"] = rot(f["rotation_xyz"])
        return f

    def check_on(body, what):
        if attach is not None and body != attach and body not in own_bodies and outside is not None:
            outside(f"{what} '{body}'")

    for b in data.get("bodies") or []:
        if b["name"] not in own_bodies:
            continue
        check_on(b["parent"], f"body '{b['name']}' hangs from")
        if "com" in b:
            b["com"] = vec(b["com"])
        if "inertia" in b:
            xx, yy, zz, xy, xz, yz = b["inertia"]
            b["inertia"] = [xx, yy, zz, xy * s[0] * s[1], xz * s[0] * s[2], yz * s[1] * s[2]]
        if b.get("frame") is not None:
            b["frame"] = pose(b["frame"])
        for m in b.get("meshes") or []:
            m["scale"] = vec(m.get("scale", [1.0, 1.0, 1.0]))
    for j in data.get("joints") or []:
        if j["child"] not in own_bodies:
            continue
        for key in ("parent_frame", "child_frame"):
            if key in j:
                j[key] = pose(j[key])
        for d in j["dofs"]:
            d["axis"] = [-x for x in vec(d["axis"])]
    for m in data.get("muscles") or []:
        for p in m["path"]:
            check_on(p["body"], f"a path point of muscle '{m['name']}' is on")
            p["pos"] = vec(p["pos"])
    for lm in data.get("landmarks") or []:
        check_on(lm["body"], f"landmark '{lm['name']}' is on")
        lm["pos"] = vec(lm.get("pos", [0.0, 0.0, 0.0]))


def rename_elements(data: dict, own_bodies: set, shared: set, rn: Callable[[str], str]) -> None:
    """Rename, in place, the elements on `own_bodies` and their references by ``rn``; `shared` bodies keep their names."""
    ref = lambda n: n if (n in shared or n == "ground") else rn(n)  # noqa: E731
    shared_dofs = {d["name"] for j in data.get("joints") or [] if j["child"] not in own_bodies for d in j["dofs"]}
    for b in data.get("bodies") or []:
        if b["name"] in own_bodies:
            b["name"], b["parent"] = rn(b["name"]), ref(b["parent"])
    for j in data.get("joints") or []:
        if j["child"] in own_bodies:
            j["name"], j["parent"], j["child"] = rn(j["name"]), ref(j["parent"]), ref(j["child"])
            for d in j["dofs"]:
                d["name"] = rn(d["name"])
    for m in data.get("muscles") or []:
        m["name"] = rn(m["name"])
        for p in m["path"]:
            if "name" in p:
                p["name"] = rn(p["name"])
            p["body"] = ref(p["body"])
        for a in m.get("actions") or []:
            if a["dof"] not in shared_dofs:
                a["dof"] = rn(a["dof"])
    for lm in data.get("landmarks") or []:
        lm["name"], lm["body"] = rn(lm["name"]), ref(lm["body"])


def substring_renamer(rules) -> Callable[[str], str]:
    """``mirror.rename``: each [from, to] replaces every occurrence of the substring, rules in order."""
    rules = [(a, b) for a, b in rules]

    def rn(name):
        if not isinstance(name, str):
            return name
        for a, b in rules:
            name = name.replace(a, b)
        return name

    return rn


def mirror_spec(spec):
    """The Spec with its top-level ``mirror:`` applied (every body reflected in the ground frame, names renamed) and removed."""
    from flycompile.errors import Problem, SpecError
    from flycompile.spec.language import Spec
    from flycompile.spec.validate import semantic_problems

    if spec.mirror is None:
        return spec
    data = spec.model_dump(mode="python")
    mirror = data.pop("mirror")
    bodies = {b["name"] for b in data["bodies"]}
    jointed = {j["child"] for j in data["joints"]}
    for b in data["bodies"]:
        if b["name"] not in jointed and b.get("frame") is None:  # a weld at the identity: reflected too
            b["frame"] = {"translation": [0.0, 0.0, 0.0], "rotation_xyz": [0.0, 0.0, 0.0]}
    reflect(data, plane=mirror["plane"], own_bodies=bodies)
    k = PLANE_AXIS[mirror["plane"]]
    data["gravity"] = [float(-g) if c == k else float(g) for c, g in enumerate(data["gravity"])]
    rn = substring_renamer(mirror["rename"])
    rename_elements(data, bodies, set(), rn)
    data["name"] = rn(data["name"])
    out = Spec.model_validate(data)
    # the renamed names must still be unique and resolve (e.g. a rule LF -> RF when RF_* exists already)
    problems = semantic_problems(out)
    if problems:
        raise SpecError([Problem(path, f"after mirror: {msg}") for path, msg in problems])
    return out
