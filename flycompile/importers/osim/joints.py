"""Joints and their coordinates → spec joints with DoFs, or welds; locked and constant rotations folded away exactly.

WeldJoint, PinJoint, CustomJoint whose rotations are ``LinearFunction``
``[1 0]`` of one coordinate each (or ``Constant``) and whose translations are
constants.  CustomJoint: X_FM = T(p) · R(a1,q1) · R(a2,q2) · R(a3,q3), successive
(body-fixed) rotations about the TransformAxis axes, translation along axes
of the parent (F) frame (Sherman et al. 2011, Simbody MobilizedBody::FunctionBased;
checked against opensim 4.6 in tests/importers/test_import_osim.py).

A locked coordinate is a fixed rotation at its default value; it is folded
away exactly: a constant rotation K followed by a free rotation about axis a
equals a rotation about K·a followed by K (K·R(a,q) = R(Ka,q)·K), so every
constant rotation moves to the end of the joint and into the child frame
(child_frame' = C·K⁻¹); a joint with no free coordinate left becomes a weld
whose body ``frame`` is P·T(p)·K·C⁻¹.

A joint's DoFs come in the order of its rotation axes (rotation1..3, the
kinematic order), which may differ from the order of its <coordinates> list;
DoFs keep the coordinate names, so recordings map by name.
"""

from __future__ import annotations

import numpy as np

from flycompile.importers.osim.defaults import COORD_DEFAULTS, SUPPORTED_JOINTS
from flycompile.importers.osim.document import children
from flycompile.importers.osim.errors import tag
from flycompile.importers.osim.frames import Components
from flycompile.importers.osim.poses import Pose, compose, f3, inverse, rot_pose
from flycompile.importers.osim.reading import Reading
from flycompile.model.kinematics import axis_angle_matrix


def coordinate(r: Reading, c) -> dict:
    """A <Coordinate> → {'name', 'range', 'default', 'clamped', 'locked', 'el'} (OpenSim's defaults where absent)."""
    d = r.doc
    rng = d.floats(c, "range", 2, COORD_DEFAULTS["range"])
    out = {
        "name": c.get("name"),
        "range": (float(rng[0]), float(rng[1])),
        "default": d.num(c, "default_value", COORD_DEFAULTS["default_value"]),
        "clamped": d.boolean(c, "clamped", COORD_DEFAULTS["clamped"]),
        "locked": d.boolean(c, "locked", COORD_DEFAULTS["locked"]),
        "el": c,
    }
    if d.boolean(c, "prescribed", False):
        raise d.err("prescribed coordinates are not supported (flycompile has no prescribed motion)", c)
    mt = d.text(c, "motion_type", "")
    if mt and mt.lower() not in ("rotational",):
        raise d.err(f"motion_type {mt!r}: only rotational coordinates are supported", c)
    return out


def coordinate_names(j) -> list[str]:
    """The names in a joint's <coordinates> list."""
    return [c.get("name") for c in children(j, "coordinates")]


def locked_coordinates(r: Reading, jd: dict) -> list[str]:
    """The locked coordinates of a joint read by :func:`joint`."""
    return [x.get("name") for x in children(jd["el"], "coordinates") if r.doc.boolean(x, "locked", False)]


def joint(r: Reading, comps: Components, j) -> dict:
    """One joint → {'name', 'parent', 'child', 'weld': bool, then 'frame' (weld) or 'parent_frame', 'child_frame', 'dofs'}."""
    d = r.doc
    t = tag(j)
    name = j.get("name")
    if t not in SUPPORTED_JOINTS:
        raise d.err(f"unsupported joint type <{t}> (supported: {', '.join(SUPPORTED_JOINTS)})", j)
    jpath = f"/jointset/{name}"
    parent, P = comps.socket_frame(jpath, d.text(j, "socket_parent_frame"), j)
    child, C = comps.socket_frame(jpath, d.text(j, "socket_child_frame"), j)
    if child == "ground":
        raise d.err("the child frame of a joint cannot be on Ground", j)
    if child == parent:
        raise d.err(f"parent and child frames are both on body '{child}'", j)
    coords = [coordinate(r, c) for c in children(j, "coordinates")]
    by_name = {c["name"]: c for c in coords}
    # the joint's rotation sequence, in kinematic order: (axis, coordinate dict | constant angle)
    seq: list[tuple] = []
    p = np.zeros(3)
    if t == "WeldJoint":
        if coords:
            raise d.err("a WeldJoint with coordinates", j)
    elif t == "PinJoint":
        if len(coords) != 1:
            raise d.err(f"a PinJoint needs exactly one coordinate, got {len(coords)}", j)
        seq.append(((0.0, 0.0, 1.0), coords[0]))  # PinJoint: rotation about the joint frames' common Z axis
    else:
        seq, p = _spatial_transform(r, j, by_name)
    used = {c["name"] for _, c in seq if isinstance(c, dict)}
    for c in coords:
        if c["name"] not in used:
            r.warn(f"joint '{name}': coordinate '{c['name']}' drives no transform axis; not imported")
    # fold locked/constant rotations to the end (see the module docstring)
    K = np.eye(3)
    dofs = []
    for axis, c in seq:
        if isinstance(c, dict) and not c["locked"]:
            a = np.asarray(axis, dtype=float)
            new_axis = tuple(axis) if np.array_equal(K, np.eye(3)) else f3(K @ a)
            lo, hi = c["range"]
            if not lo < hi:
                raise d.err(f"range [{lo}, {hi}] is empty", c["el"])
            if not lo <= c["default"] <= hi:
                raise d.err(f"default_value {c['default']} is outside its range [{lo}, {hi}]", c["el"])
            dofs.append({"name": c["name"], "axis": [float(x) for x in new_axis], "range": [lo, hi],
                         "default": c["default"], "clamped": c["clamped"]})
        else:
            angle = c["default"] if isinstance(c, dict) else float(c)
            if angle:
                K = K @ axis_angle_matrix(axis, angle)
    Ptp = compose(P, Pose(f3(p), (0.0, 0.0, 0.0))) if p.any() else P
    Kp = rot_pose(K)
    if not dofs:
        frame = compose(compose(Ptp, Kp), inverse(C))
        return {"name": name, "parent": parent, "child": child, "weld": True, "frame": frame, "el": j}
    child_frame = compose(C, inverse(Kp)) if not Kp.identity else C
    return {"name": name, "parent": parent, "child": child, "weld": False, "parent_frame": Ptp,
            "child_frame": child_frame, "dofs": dofs, "el": j}


def _spatial_transform(r: Reading, j, coords: dict) -> tuple[list, np.ndarray]:
    """A CustomJoint's TransformAxes → (rotation sequence [(axis, coordinate | constant)], constant translation p)."""
    d = r.doc
    st = j.find("SpatialTransform")
    if st is None:
        raise d.err("a CustomJoint without a <SpatialTransform>", j)
    axes = {ta.get("name"): ta for ta in st if isinstance(ta.tag, str) and tag(ta) == "TransformAxis"}
    seq: list[tuple] = []
    p = np.zeros(3)
    seen: dict[str, str] = {}
    for kind in ("rotation", "translation"):
        for i in (1, 2, 3):
            ta = axes.get(f"{kind}{i}")
            if ta is None:
                continue
            names = d.text(ta, "coordinates").split()
            axis = d.floats(ta, "axis", 3, (0.0, 0.0, 0.0))
            fn = [c for c in ta if isinstance(c.tag, str) and tag(c) not in ("coordinates", "axis")]
            if len(fn) > 1:
                raise d.err("more than one function", ta)
            fn = fn[0] if fn else None
            ftag = tag(fn) if fn is not None else None
            if len(names) > 1:
                raise d.err(f"{len(names)} coordinates drive one axis ({' '.join(names)}); one at most is supported", ta)
            if names:
                cname = names[0]
                if cname not in coords:
                    raise d.err(f"coordinate '{cname}' is not one of the joint's coordinates "
                                f"({', '.join(coords) or 'none'})", ta)
                if kind == "translation":
                    raise d.err(f"coordinate-driven translation ('{cname}') is not supported "
                                "(flycompile joints are rotational)", ta)
                if cname in seen:
                    raise d.err(f"coordinate '{cname}' drives both {seen[cname]} and {kind}{i}", ta)
                seen[cname] = f"{kind}{i}"
                if ftag != "LinearFunction":
                    raise d.err(f"function <{ftag or 'none'}> of coordinate '{cname}' is not supported: "
                                "only the identity LinearFunction (coefficients 1 0) is", fn if fn is not None else ta)
                coef = d.floats(fn, "coefficients", 2, (1.0, 0.0))
                if coef != (1.0, 0.0):
                    raise d.err(f"LinearFunction coefficients {coef[0]:g} {coef[1]:g} of coordinate '{cname}' "
                                "are not the identity (1 0); not supported", fn)
                if not any(axis):
                    raise d.err("zero axis", ta)
                seq.append((axis, coords[cname]))
                continue
            # no coordinate: a constant
            if fn is None:
                continue
            if ftag != "Constant":
                raise d.err(f"function <{ftag}> without a coordinate is not supported (only Constant)", fn)
            value = d.num(fn, "value", 0.0)
            if not value:
                continue
            if not any(axis):
                raise d.err("zero axis with a non-zero constant", ta)
            if kind == "rotation":
                seq.append((axis, value))
            else:
                a = np.asarray(axis, dtype=float)
                p = p + value * a / np.linalg.norm(a)
    return seq, p
