"""Importing an OpenSim 4.x ``.osim`` model into a flycompile spec (plain data), with lxml only.

This module owns the translation OpenSim XML → spec dict (the dict validates
against :class:`flycompile.spec.Spec`).  It never imports ``opensim``: the
numbers are read from the XML text (``float()`` parses exactly as OpenSim's
reader does, round to nearest), and where an element is absent the OpenSim 4.6
default is used (the ``_DEFAULTS`` tables, read from ``Component.dump()`` of
opensim 4.6).

Supported (everything else is rejected with an :class:`OsimImportError` naming
the file, line and element, or reported as a warning when it cannot change the
kinematics or the muscles):

- Ground; Bodies (mass, mass_center, inertia [Ixx Iyy Izz Ixy Ixz Iyz], attached
  ``Mesh`` geometry); PhysicalOffsetFrames (in joints, bodies or the model,
  chained), resolved by OpenSim's socket-path rules;
- WeldJoint, PinJoint, CustomJoint whose rotations are ``LinearFunction``
  ``[1 0]`` of one coordinate each (or ``Constant``) and whose translations are
  constants.  CustomJoint: X_FM = T(p) · R(a1,q1) · R(a2,q2) · R(a3,q3), successive
  (body-fixed) rotations about the TransformAxis axes, translation along axes
  of the parent (F) frame (Sherman et al. 2011, Simbody MobilizedBody::FunctionBased;
  checked against opensim 4.6 in tests/importers/test_import_osim.py);
- Coordinates (range, default_value, clamped, locked).  A locked coordinate is
  a fixed rotation at its default value; it is folded away exactly: a constant
  rotation K followed by a free rotation about axis a equals a rotation about
  K·a followed by K (K·R(a,q) = R(Ka,q)·K), so every constant rotation moves to
  the end of the joint and into the child frame (child_frame' = C·K⁻¹); a joint
  with no free coordinate left becomes a weld whose body ``frame`` is P·T(p)·K·C⁻¹;
- Millard2012EquilibriumMuscle, Thelen2003Muscle, DeGrooteFregly2016Muscle (by
  their common parameters) with a GeometryPath of plain PathPoints;
- SpringGeneralizedForce on a coordinate → that DoF's stiffness, spring_ref, damping;
- Markers → landmarks; gravity; credits.

A joint's DoFs come in the order of its rotation axes (rotation1..3, the
kinematic order), which may differ from the order of its <coordinates> list;
DoFs keep the coordinate names, so recordings map by name.

Where a pose is copied without composition (identity offsets, the usual case)
the file's own numbers are kept bit for bit; compositions go through rotation
matrices and :func:`flycompile.kinematics.matrix_to_euler_xyz`.
"""

from __future__ import annotations

import logging
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Optional, Sequence

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.model.kinematics import axis_angle_matrix, euler_xyz_matrix, matrix_to_euler_xyz
from flycompile.units import FORCE_SI, LENGTH_SI, MASS_SI, TIME_TO_S

log = logging.getLogger(__name__)


class OsimImportError(FlycompileError):
    """An .osim file cannot be imported: names the file, the line and the element."""

    def __init__(self, file: str, message: str, element=None):
        self.file = str(file)
        self.element = element
        where = self.file
        if element is not None:
            line = getattr(element, "sourceline", None)
            if line:
                where += f":{line}"
            name = element.get("name")
            what = f"{_tag(element)} '{name}'" if name else _tag(element)
            message = f"{what}: {message}"
        super().__init__(f"{where}: {message}")


def _tag(el) -> str:
    t = el.tag
    return t.split("}", 1)[-1] if isinstance(t, str) else str(t)


# ----------------------------------------------------------------------------- OpenSim 4.6 defaults
# (property values when the element is absent: opensim 4.6, `<Class>().dump()`)
_COORD_DEFAULTS = {"default_value": 0.0, "range": (-10.0, 10.0), "clamped": False, "locked": False, "prescribed": False}
_MUSCLE_DEFAULTS = {
    "Millard2012EquilibriumMuscle": {
        "max_isometric_force": 1000.0, "optimal_fiber_length": 0.1, "tendon_slack_length": 0.2,
        "pennation_angle_at_optimal": 0.0, "max_contraction_velocity": 10.0, "ignore_tendon_compliance": False,
        "fiber_damping": 0.1, "activation_time_constant": 0.01, "deactivation_time_constant": 0.04,
        "minimum_activation": 0.01,
    },
    "Thelen2003Muscle": {
        "max_isometric_force": 1000.0, "optimal_fiber_length": 0.1, "tendon_slack_length": 0.2,
        "pennation_angle_at_optimal": 0.0, "max_contraction_velocity": 10.0, "ignore_tendon_compliance": False,
        "fiber_damping": 0.0,  # Thelen 2003 has no fibre damping
        "activation_time_constant": 0.015, "deactivation_time_constant": 0.05, "minimum_activation": 0.01,
    },
    "DeGrooteFregly2016Muscle": {
        "max_isometric_force": 1000.0, "optimal_fiber_length": 0.1, "tendon_slack_length": 0.2,
        "pennation_angle_at_optimal": 0.0, "max_contraction_velocity": 10.0, "ignore_tendon_compliance": False,
        "fiber_damping": 0.0, "activation_time_constant": 0.015, "deactivation_time_constant": 0.06,
        # DeGroote-Fregly has no minimum_activation: its activation is bounded by the control range
        "min_control": 0.0,
    },
}
#: Millard2012 curve parameters that are OpenSim's defaults; other values are reported (the spec has no curve fields)
_MILLARD_CURVE_DEFAULTS = {
    "ActiveForceLengthCurve": {"min_norm_active_fiber_length": 0.4441, "transition_norm_fiber_length": 0.73,
                               "max_norm_active_fiber_length": 1.8123, "shallow_ascending_slope": 0.8616,
                               "minimum_value": 0.1},
    "ForceVelocityCurve": {"concentric_slope_at_vmax": 0.0, "concentric_slope_near_vmax": 0.25, "isometric_slope": 5.0,
                           "eccentric_slope_at_vmax": 0.0, "eccentric_slope_near_vmax": 0.15,
                           "max_eccentric_velocity_force_multiplier": 1.4, "concentric_curviness": 0.6,
                           "eccentric_curviness": 0.9},
    "FiberForceLengthCurve": {"strain_at_zero_force": 0.0, "strain_at_one_norm_force": 0.7},
    "TendonForceLengthCurve": {"strain_at_one_norm_force": 0.049},
}
_MILLARD_MAX_PENNATION_DEFAULT = math.acos(0.1)  # 1.4706289056333368 rad

SUPPORTED_JOINTS = ("WeldJoint", "PinJoint", "CustomJoint")
SUPPORTED_MUSCLES = tuple(_MUSCLE_DEFAULTS)

_LENGTH_NAMES = {"m": "m", "meter": "m", "meters": "m", "metre": "m", "metres": "m",
                 "cm": "cm", "centimeter": "cm", "centimeters": "cm",
                 "mm": "mm", "millimeter": "mm", "millimeters": "mm", "millimetre": "mm", "millimetres": "mm",
                 "um": "um", "micrometer": "um", "micrometers": "um"}
_FORCE_NAMES = {"n": "N", "newton": "N", "newtons": "N", "mn": "mN", "un": "uN", "nn": "nN"}


# ----------------------------------------------------------------------------- poses (exact where possible)
@dataclass(frozen=True)
class _Pose:
    """translation, then body-fixed XYZ rotation (OpenSim PhysicalOffsetFrame)."""

    t: tuple = (0.0, 0.0, 0.0)
    e: tuple = (0.0, 0.0, 0.0)

    @property
    def rot_identity(self) -> bool:
        return not any(self.e)

    @property
    def identity(self) -> bool:
        return self.rot_identity and not any(self.t)

    def R(self) -> np.ndarray:
        return euler_xyz_matrix(self.e)


def _f3(v) -> tuple:
    return tuple(float(x) for x in v)


def _from_R(R: np.ndarray, t) -> _Pose:
    return _Pose(_f3(t), tuple(float(x) + 0.0 for x in matrix_to_euler_xyz(R)))  # + 0.0: no '-0.0' in the output


def _compose(a: _Pose, b: _Pose) -> _Pose:
    """a · b, keeping the file's numbers whenever one side contributes no rotation."""
    if b.identity:
        return a
    if a.identity:
        return b
    t = tuple(float(x) for x in np.asarray(a.t) + (a.R() @ np.asarray(b.t) if not a.rot_identity else np.asarray(b.t)))
    if b.rot_identity:
        return _Pose(t, a.e)
    if a.rot_identity:
        return _Pose(t, b.e)
    return _from_R(a.R() @ b.R(), t)


def _single_axis(e) -> Optional[int]:
    nz = [i for i, x in enumerate(e) if x]
    return nz[0] if len(nz) == 1 else None


def _inverse(a: _Pose) -> _Pose:
    if a.identity:
        return a
    if a.rot_identity:
        return _Pose(tuple(-x for x in a.t), a.e)
    Rt = a.R().T
    t = _f3(-Rt @ np.asarray(a.t))
    k = _single_axis(a.e)
    if k is not None:  # a rotation about one axis: its inverse is the negated angle, exactly
        e = [0.0, 0.0, 0.0]
        e[k] = -a.e[k]
        return _Pose(t, tuple(e))
    return _from_R(Rt, t)


def _rot_pose(R: np.ndarray) -> _Pose:
    return _Pose((0.0, 0.0, 0.0), _f3(matrix_to_euler_xyz(R))) if not np.array_equal(R, np.eye(3)) else _Pose()


def _frame_dict(p: _Pose) -> dict:
    out = {"translation": list(p.t)}
    if not p.rot_identity:
        out["rotation_xyz"] = list(p.e)
    return out


# ----------------------------------------------------------------------------- XML helpers
class _Doc:
    def __init__(self, path: Path, root):
        self.path = path
        self.name = path.name
        self.root = root

    def err(self, message: str, el=None) -> OsimImportError:
        return OsimImportError(str(self.path), message, el)

    def floats(self, el, tag: str, n: Optional[int], default=None) -> Optional[tuple]:
        sub = el.find(tag)
        if sub is None or sub.text is None or not sub.text.strip():
            if default is None:
                raise self.err(f"missing <{tag}>", el)
            return tuple(default) if isinstance(default, (tuple, list)) else default
        text = sub.text.replace("(", " ").replace(")", " ").replace(",", " ")
        try:
            vals = tuple(float(x) for x in text.split())
        except ValueError:
            raise self.err(f"<{tag}> is not a list of numbers: {sub.text.strip()!r}", sub) from None
        if n is not None and len(vals) != n:
            raise self.err(f"<{tag}> needs {n} numbers, got {len(vals)}: {sub.text.strip()!r}", sub)
        for v in vals:
            if not math.isfinite(v):
                raise self.err(f"<{tag}> holds a non-finite number: {sub.text.strip()!r}", sub)
        return vals

    def num(self, el, tag: str, default: Optional[float] = None) -> float:
        v = self.floats(el, tag, 1, None if default is None else (default,))
        return v[0]

    def boolean(self, el, tag: str, default: bool) -> bool:
        sub = el.find(tag)
        if sub is None or sub.text is None or not sub.text.strip():
            return default
        t = sub.text.strip().lower()
        if t in ("true", "1"):
            return True
        if t in ("false", "0"):
            return False
        raise self.err(f"<{tag}> must be true or false, got {sub.text.strip()!r}", sub)

    def text(self, el, tag: str, default: str = "") -> str:
        sub = el.find(tag)
        return default if sub is None or sub.text is None else sub.text.strip()


def _objects(el) -> list:
    """The components listed in a Set's <objects> (comments skipped)."""
    if el is None:
        return []
    objs = el.find("objects")
    return [c for c in (objs if objs is not None else []) if isinstance(c.tag, str)]


def _resolve(owner: str, ref: str) -> str:
    """OpenSim 4 socket path → absolute component path ('/bodyset/X'); relative paths start at the owner."""
    ref = ref.strip()
    parts = [] if ref.startswith("/") else [p for p in owner.split("/") if p]
    for seg in ref.split("/"):
        if seg in ("", "."):
            continue
        if seg == "..":
            if parts:
                parts.pop()
        else:
            parts.append(seg)
    return "/" + "/".join(parts)


# ----------------------------------------------------------------------------- units
def parse_units(units) -> dict:
    """'mm,g,s' (any order; also a mapping) → spec units {length, mass, time, angle: rad, force}."""
    if isinstance(units, Mapping):
        out = {k: units[k] for k in ("length", "mass", "time") if k in units}
    else:
        out = {}
        for tok in re.split(r"[,\s]+", str(units).strip()):
            if not tok:
                continue
            if tok in LENGTH_SI and "length" not in out:
                out["length"] = tok
            elif tok in MASS_SI and "mass" not in out:
                out["mass"] = tok
            elif tok in TIME_TO_S and "time" not in out:
                out["time"] = tok
            elif tok == "rad":
                continue
            else:
                raise FlycompileError(
                    f"units {units!r}: cannot place {tok!r}; give a length ({', '.join(LENGTH_SI)}), "
                    f"a mass ({', '.join(MASS_SI)}) and optionally a time ({', '.join(TIME_TO_S)}), e.g. 'mm,g,s'")
    for k in ("length", "mass"):
        if k not in out:
            raise FlycompileError(f"units {units!r}: no {k} unit given (e.g. 'mm,g,s')")
    out.setdefault("time", "s")
    out["angle"] = "rad"  # OpenSim coordinates and frame orientations are always radians
    force = _force_of(out)
    if force:
        out["force"] = force
    return {k: out[k] for k in ("length", "mass", "time", "angle", "force") if k in out}


def _force_of(u: dict) -> Optional[str]:
    si = MASS_SI[u["mass"]] * LENGTH_SI[u["length"]] / TIME_TO_S[u["time"]] ** 2
    for k, v in FORCE_SI.items():
        if abs(v / si - 1) < 1e-9:
            return k
    return None


def _file_units(doc: _Doc, model) -> dict:
    """Units from <length_units>/<force_units> (mass follows, as OpenSim assumes force = mass·length/s²)."""
    lu_raw = doc.text(model, "length_units", "meters")
    fu_raw = doc.text(model, "force_units", "N")
    lu = _LENGTH_NAMES.get(lu_raw.lower())
    fu = _FORCE_NAMES.get(fu_raw.lower())
    if lu is None:
        raise doc.err(f"unknown <length_units> {lu_raw!r}; pass units= (e.g. 'mm,g,s')", model.find("length_units"))
    if fu is None:
        raise doc.err(f"unknown <force_units> {fu_raw!r}; pass units= (e.g. 'mm,g,s')", model.find("force_units"))
    mass_si = FORCE_SI[fu] / LENGTH_SI[lu]
    mass = next((k for k, v in MASS_SI.items() if abs(v / mass_si - 1) < 1e-9), None)
    if mass is None:
        raise doc.err(f"<length_units> {lu_raw} with <force_units> {fu_raw} implies a mass unit of {mass_si:g} kg, "
                      "which flycompile does not know; pass units= (e.g. 'mm,g,s')", model)
    return parse_units({"length": lu, "mass": mass, "time": "s"})


# ----------------------------------------------------------------------------- the importer
class _Importer:
    def __init__(self, path: Path, *, keep: Optional[str], units, mesh_search: Sequence[Path]):
        from lxml import etree

        self.warnings: list[str] = []
        if not path.is_file():
            raise OsimImportError(str(path), "file not found" if not path.exists() else "not a file")
        try:
            tree = etree.parse(str(path), etree.XMLParser(remove_comments=True, remove_blank_text=True))
        except etree.XMLSyntaxError as e:
            line = e.lineno if getattr(e, "lineno", None) else "?"
            raise OsimImportError(f"{path}:{line}", f"not valid XML: {e.msg}") from None
        root = tree.getroot()
        self.doc = _Doc(path, root)
        if _tag(root) != "OpenSimDocument":
            raise self.doc.err(f"the root element is <{_tag(root)}>, not <OpenSimDocument>: not an .osim file", root)
        version = root.get("Version", "")
        if not version.isdigit() or int(version) < 40000:
            raise self.doc.err(f"OpenSimDocument Version {version or '(none)'} is older than OpenSim 4.0; "
                               "open and save the model in OpenSim 4 first", root)
        self.model = root.find("Model")
        if self.model is None:
            raise self.doc.err("no <Model> element", root)
        self.keep = keep
        self.units = parse_units(units) if units is not None else _file_units(self.doc, self.model)
        self.mesh_search = [Path(p) for p in mesh_search]
        self.src = self.doc.name

    def warn(self, msg: str) -> None:
        self.warnings.append(msg)

    # ---------------------------------------------------------------- components and frames
    def _index(self) -> None:
        d = self.doc
        m = self.model
        self.comps: dict[str, object] = {}
        ground = m.find("Ground")
        self.comps["/ground"] = ground if ground is not None else m
        self.bodies: dict[str, object] = {}
        for b in _objects(m.find("BodySet")):
            if _tag(b) != "Body":
                raise d.err(f"unsupported body type <{_tag(b)}> (supported: Body)", b)
            name = b.get("name")
            if not name:
                raise d.err("a Body without a name", b)
            if name == "ground":
                raise d.err("a Body named 'ground' clashes with the Ground frame", b)
            if name in self.bodies:
                raise d.err(f"duplicate Body name '{name}'", b)
            self.bodies[name] = b
            self.comps[f"/bodyset/{name}"] = b
            self._index_children(b, f"/bodyset/{name}")
        self.joints = []
        for j in _objects(m.find("JointSet")):
            name = j.get("name")
            self.joints.append(j)
            self.comps[f"/jointset/{name}"] = j
            self._index_children(j, f"/jointset/{name}")
        comps = m.find("components")
        for c in (comps if comps is not None else []):
            if isinstance(c.tag, str) and c.get("name"):
                self.comps[f"/{c.get('name')}"] = c
                self._index_children(c, f"/{c.get('name')}")

    def _index_children(self, el, path: str) -> None:
        for holder in ("frames", "components"):
            h = el.find(holder)
            for c in (h if h is not None else []):
                if isinstance(c.tag, str) and c.get("name"):
                    p = f"{path}/{c.get('name')}"
                    self.comps[p] = c
                    self._index_children(c, p)

    def _lookup(self, owner: str, ref: str, el) -> str:
        if not ref:
            raise self.doc.err("empty frame reference (socket)", el)
        p = _resolve(owner, ref)
        if p in self.comps:
            return p
        last = ref.strip().rstrip("/").split("/")[-1]
        # files converted from OpenSim 3 sometimes name a body or ground bare
        if last == "ground":
            return "/ground"
        if last in self.bodies:
            return f"/bodyset/{last}"
        raise self.doc.err(f"frame '{ref}' not found (resolved to '{p}')", el)

    def frame(self, path: str, _seen=()) -> tuple[str, _Pose]:
        """(base body or 'ground', pose of the frame in that body) of a frame path."""
        if path == "/ground":
            return "ground", _Pose()
        if path.startswith("/bodyset/") and path.count("/") == 2:
            return path.split("/")[-1], _Pose()
        el = self.comps[path]
        tag = _tag(el)
        if tag != "PhysicalOffsetFrame":
            raise self.doc.err(f"<{tag}> used as a frame; only Ground, Body and PhysicalOffsetFrame are supported", el)
        if path in _seen:
            raise self.doc.err("PhysicalOffsetFrame cycle: " + " -> ".join(_seen + (path,)), el)
        d = self.doc
        parent_ref = d.text(el, "socket_parent")
        parent = self._lookup(path, parent_ref, el)
        body, base = self.frame(parent, _seen + (path,))
        own = _Pose(d.floats(el, "translation", 3, (0.0, 0.0, 0.0)), d.floats(el, "orientation", 3, (0.0, 0.0, 0.0)))
        return body, _compose(base, own)

    # ---------------------------------------------------------------- coordinates
    def coordinate(self, c) -> dict:
        d = self.doc
        rng = d.floats(c, "range", 2, _COORD_DEFAULTS["range"])
        out = {
            "name": c.get("name"),
            "range": (float(rng[0]), float(rng[1])),
            "default": d.num(c, "default_value", _COORD_DEFAULTS["default_value"]),
            "clamped": d.boolean(c, "clamped", _COORD_DEFAULTS["clamped"]),
            "locked": d.boolean(c, "locked", _COORD_DEFAULTS["locked"]),
            "el": c,
        }
        if d.boolean(c, "prescribed", False):
            raise d.err("prescribed coordinates are not supported (flycompile has no prescribed motion)", c)
        mt = d.text(c, "motion_type", "")
        if mt and mt.lower() not in ("rotational",):
            raise d.err(f"motion_type {mt!r}: only rotational coordinates are supported", c)
        return out

    # ---------------------------------------------------------------- joints
    def joint(self, j) -> dict:
        """One joint → {'name', 'parent', 'child', 'weld': bool, then 'frame' (weld) or 'parent_frame', 'child_frame', 'dofs'}."""
        d = self.doc
        tag = _tag(j)
        name = j.get("name")
        if tag not in SUPPORTED_JOINTS:
            raise d.err(f"unsupported joint type <{tag}> (supported: {', '.join(SUPPORTED_JOINTS)})", j)
        jpath = f"/jointset/{name}"
        pref = d.text(j, "socket_parent_frame")
        cref = d.text(j, "socket_child_frame")
        parent, P = self.frame(self._lookup(jpath, pref, j))
        child, C = self.frame(self._lookup(jpath, cref, j))
        if child == "ground":
            raise d.err("the child frame of a joint cannot be on Ground", j)
        if child == parent:
            raise d.err(f"parent and child frames are both on body '{child}'", j)
        coords = [self.coordinate(c) for c in (j.find("coordinates") if j.find("coordinates") is not None else [])
                  if isinstance(c.tag, str)]
        by_name = {c["name"]: c for c in coords}
        # the joint's rotation sequence, in kinematic order: (axis, coordinate dict | constant angle)
        seq: list[tuple] = []
        p = np.zeros(3)
        if tag == "WeldJoint":
            if coords:
                raise d.err("a WeldJoint with coordinates", j)
        elif tag == "PinJoint":
            if len(coords) != 1:
                raise d.err(f"a PinJoint needs exactly one coordinate, got {len(coords)}", j)
            seq.append(((0.0, 0.0, 1.0), coords[0]))  # PinJoint: rotation about the joint frames' common Z axis
        else:
            seq, p = self._spatial_transform(j, by_name)
        used = {c["name"] for _, c in seq if isinstance(c, dict)}
        for c in coords:
            if c["name"] not in used:
                self.warn(f"joint '{name}': coordinate '{c['name']}' drives no transform axis; not imported")
        # fold locked/constant rotations to the end (see module docstring)
        K = np.eye(3)
        dofs = []
        for axis, c in seq:
            if isinstance(c, dict) and not c["locked"]:
                a = np.asarray(axis, dtype=float)
                new_axis = tuple(axis) if np.array_equal(K, np.eye(3)) else _f3(K @ a)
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
        Ptp = _compose(P, _Pose(_f3(p), (0.0, 0.0, 0.0))) if p.any() else P
        Kp = _rot_pose(K)
        if not dofs:
            frame = _compose(_compose(Ptp, Kp), _inverse(C))
            return {"name": name, "parent": parent, "child": child, "weld": True, "frame": frame, "el": j}
        child_frame = _compose(C, _inverse(Kp)) if not Kp.identity else C
        return {"name": name, "parent": parent, "child": child, "weld": False, "parent_frame": Ptp,
                "child_frame": child_frame, "dofs": dofs, "el": j}

    def _spatial_transform(self, j, coords: dict) -> tuple[list, np.ndarray]:
        d = self.doc
        st = j.find("SpatialTransform")
        if st is None:
            raise d.err("a CustomJoint without a <SpatialTransform>", j)
        axes = {ta.get("name"): ta for ta in st if isinstance(ta.tag, str) and _tag(ta) == "TransformAxis"}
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
                fn = [c for c in ta if isinstance(c.tag, str) and _tag(c) not in ("coordinates", "axis")]
                if len(fn) > 1:
                    raise d.err("more than one function", ta)
                fn = fn[0] if fn else None
                ftag = _tag(fn) if fn is not None else None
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

    # ---------------------------------------------------------------- bodies
    def body(self, name: str) -> dict:
        d = self.doc
        b = self.bodies[name]
        mass = d.num(b, "mass")
        out = {"name": name, "parent": None,
               "mass": mass,
               "com": list(d.floats(b, "mass_center", 3, (0.0, 0.0, 0.0))),
               "inertia": list(d.floats(b, "inertia", 6, (0.0,) * 6))}
        meshes = []
        geoms = b.find("attached_geometry")
        for g in (geoms if geoms is not None else []):
            if not isinstance(g.tag, str):
                continue
            if _tag(g) != "Mesh":
                self.warn(f"body '{name}': <{_tag(g)}> geometry '{g.get('name')}' not imported (only Mesh)")
                continue
            sock = d.text(g, "socket_frame", "..")
            if _resolve(f"/bodyset/{name}/{g.get('name')}", sock) != f"/bodyset/{name}":
                self.warn(f"body '{name}': mesh '{g.get('name')}' is attached to frame '{sock}', not the body; not imported")
                continue
            f = self._mesh_file(d.text(g, "mesh_file"), name)
            if f is None:
                continue
            meshes.append({"file": f, "scale": list(d.floats(g, "scale_factors", 3, (1.0, 1.0, 1.0)))})
        if meshes:
            out["meshes"] = meshes
        out["provenance"] = {"kind": "literature", "source": self.src}
        return out

    def _mesh_file(self, mesh: str, body: str) -> Optional[str]:
        if not mesh:
            return None
        p = Path(mesh)
        cand = [p] if p.is_absolute() else [self.doc.path.parent / p]
        cand += [Path(s) / p.name for s in self.mesh_search]
        for c in cand:
            if c.is_file():
                return str(Path(os.path.abspath(c)))
        self.warn(f"body '{body}': mesh file '{mesh}' not found (looked in: {', '.join(str(c.parent) for c in cand)}); not imported")
        return None

    # ---------------------------------------------------------------- muscles
    def muscle(self, m, kept_bodies: set) -> Optional[dict]:
        d = self.doc
        tag = _tag(m)
        name = m.get("name")
        defaults = _MUSCLE_DEFAULTS[tag]
        if not d.boolean(m, "appliesForce", True):
            self.warn(f"muscle '{name}' has appliesForce false (disabled); not imported")
            return None
        gp = m.find("GeometryPath")
        if gp is None:
            other = [c for c in m if isinstance(c.tag, str) and _tag(c).endswith("Path")]
            raise d.err(f"no <GeometryPath> (found {', '.join('<' + _tag(c) + '>' for c in other) or 'none'}); "
                        "only GeometryPath with PathPoints is supported", m)
        if _objects(gp.find("PathWrapSet")):
            raise d.err("path wrapping (PathWrapSet) is not supported", gp)
        path = []
        owner = f"/forceset/{name}/{gp.get('name') or 'path'}"
        dropped = []
        for pp in _objects(gp.find("PathPointSet")):
            if _tag(pp) != "PathPoint":
                raise d.err(f"<{_tag(pp)}> is not supported (only plain PathPoint)", pp)
            ref = d.text(pp, "socket_parent_frame")
            body, F = self.frame(self._lookup(f"{owner}/{pp.get('name')}", ref, pp))
            if body == "ground":
                raise d.err("a path point on Ground is not supported", pp)
            loc = d.floats(pp, "location", 3)
            if not F.identity:
                loc = _f3(np.asarray(F.t) + F.R() @ np.asarray(loc))
            if body not in kept_bodies:
                dropped.append(body)
            path.append({"name": pp.get("name") or "", "body": body, "pos": list(loc)})
        if dropped:
            self.warn(f"muscle '{name}' dropped: path points on bodies not kept ({', '.join(sorted(set(dropped)))})")
            return None
        if len(path) < 2:
            raise d.err(f"a muscle path needs at least 2 PathPoints, got {len(path)}", gp)

        def val(tag_, key=None):
            return d.num(m, tag_, defaults[key or tag_])

        out = {"name": name, "path": path,
               "max_isometric_force": val("max_isometric_force"),
               "optimal_fiber_length": val("optimal_fiber_length"),
               "tendon_slack_length": val("tendon_slack_length"),
               "max_contraction_velocity": val("max_contraction_velocity"),
               "pennation_angle": val("pennation_angle_at_optimal"),
               "activation_time_constant": val("activation_time_constant"),
               "deactivation_time_constant": val("deactivation_time_constant")}
        if tag == "DeGrooteFregly2016Muscle":
            out["minimum_activation"] = d.num(m, "min_control", defaults["min_control"])
        else:
            out["minimum_activation"] = val("minimum_activation")
        out["fiber_damping"] = d.num(m, "fiber_damping", defaults["fiber_damping"]) if tag != "Thelen2003Muscle" else 0.0
        out["ignore_tendon_compliance"] = d.boolean(m, "ignore_tendon_compliance", defaults["ignore_tendon_compliance"])
        out["provenance"] = {"kind": "literature", "source": self.src}
        if tag != "Millard2012EquilibriumMuscle":
            self.warn(f"muscle '{name}': {tag} imported by its common parameters only; flycompile models it as a "
                      "Millard2012EquilibriumMuscle with default curves")
        else:
            self._curve_notes(m, name)
        return out

    def _curve_notes(self, m, name: str) -> None:
        """The spec has no curve parameters: report every non-default one, so the difference is known."""
        d = self.doc
        notes = []
        damped = d.num(m, "fiber_damping", _MUSCLE_DEFAULTS["Millard2012EquilibriumMuscle"]["fiber_damping"]) > 0
        pennated = d.num(m, "pennation_angle_at_optimal", 0.0) != 0
        mp = d.num(m, "maximum_pennation_angle", _MILLARD_MAX_PENNATION_DEFAULT)
        if mp != _MILLARD_MAX_PENNATION_DEFAULT and pennated:  # without pennation the bound has no effect
            notes.append(f"maximum_pennation_angle={mp!r}")
        for curve, params in _MILLARD_CURVE_DEFAULTS.items():
            el = m.find(curve)
            if el is None:
                continue
            for k, dflt in params.items():
                v = d.num(el, k, dflt) if el.find(k) is not None and (el.findtext(k) or "").strip() else dflt
                if curve == "ActiveForceLengthCurve" and k == "minimum_value" and damped:
                    # OpenSim's damped Millard model sets this minimum to 0 itself (Millard et al. 2013, sec. 2.4;
                    # opensim logs "Parameter update for the damped-model"), so 0 is what OpenSim uses
                    dflt = 0.0
                if v != dflt:
                    notes.append(f"{curve}.{k}={v!r} (OpenSim default {dflt!r})")
        if notes:
            self.notes.setdefault("; ".join(notes), []).append(name)

    # ---------------------------------------------------------------- springs
    def spring(self, f, dofs_by_name: dict) -> None:
        d = self.doc
        cname = d.text(f, "coordinate")
        if cname not in dofs_by_name:
            why = "is locked" if cname in self.locked else ("belongs to a body not kept" if cname in self.all_coords else "does not exist")
            if cname not in self.all_coords:
                raise d.err(f"coordinate '{cname}' not found", f)
            self.warn(f"SpringGeneralizedForce '{f.get('name')}' on '{cname}' not imported: the coordinate {why}")
            return
        if not d.boolean(f, "appliesForce", True):
            self.warn(f"SpringGeneralizedForce '{f.get('name')}' has appliesForce false; not imported")
            return
        k = d.num(f, "stiffness", 0.0)
        r = d.num(f, "rest_length", 0.0)
        c = d.num(f, "viscosity", 0.0)
        dof = dofs_by_name[cname]
        prov = {"provenance": "literature", "source": f"{self.src} (SpringGeneralizedForce {f.get('name')})"}
        if "stiffness" in dof or "damping" in dof:
            # two springs on one coordinate: k1(q-r1) + k2(q-r2) = (k1+k2)(q - (k1 r1 + k2 r2)/(k1+k2))
            k0 = dof.get("stiffness", {"value": 0.0})["value"]
            r0 = dof.get("spring_ref", dof["default"])
            c0 = dof.get("damping", {"value": 0.0})["value"]
            ksum = k0 + k
            r = (k0 * r0 + k * r) / ksum if ksum else r
            k, c = ksum, c0 + c
            prov["source"] = f"{self.src} (sum of SpringGeneralizedForces on {cname})"
        if k < 0 or c < 0:
            raise d.err("negative stiffness or viscosity is not supported", f)
        dof["stiffness"] = {"value": k, **prov}
        dof["spring_ref"] = r
        dof["damping"] = {"value": c, **prov}

    # ---------------------------------------------------------------- the whole model
    def run(self) -> dict:
        d = self.doc
        m = self.model
        self._index()
        self.locked: list[str] = []
        self.notes: dict[str, list[str]] = {}
        joints = [self.joint(j) for j in self.joints]
        by_child: dict[str, dict] = {}
        for jd in joints:
            if jd["child"] in by_child:
                other = by_child[jd["child"]]
                raise d.err(f"body '{jd['child']}' is the child of two joints ('{other['name']}' and '{jd['name']}'); "
                            "kinematic loops are not supported", jd["el"])
            by_child[jd["child"]] = jd
        for b in self.bodies:
            if b not in by_child:
                raise d.err(f"body '{b}' has no joint (OpenSim would give it a free joint, which flycompile does not support)",
                            self.bodies[b])
        self.all_coords = {c.get("name") for j in self.joints for c in (j.find("coordinates") if j.find("coordinates") is not None else []) if isinstance(c.tag, str)}

        # tree order: depth first from ground, children in BodySet order
        children: dict[str, list[str]] = {}
        for b in self.bodies:
            children.setdefault(by_child[b]["parent"], []).append(b)
        order: list[str] = []

        def visit(n, stack=()):
            for c in children.get(n, []):
                if c in stack:
                    raise d.err("cycle in the joint tree: " + " -> ".join(stack + (c,)), by_child[c]["el"])
                order.append(c)
                visit(c, stack + (c,))

        visit("ground")
        if len(order) != len(self.bodies):
            missing = [b for b in self.bodies if b not in order]
            raise d.err(f"bodies not connected to ground: {', '.join(missing)}", m)

        # keep: matching bodies and their ancestors
        if self.keep is not None:
            try:
                rx = re.compile(self.keep)
            except re.error as e:
                raise FlycompileError(f"keep: invalid regular expression {self.keep!r}: {e}") from None
            hits = [b for b in order if rx.search(b)]
            if not hits:
                raise FlycompileError(f"keep {self.keep!r} matches no body. Bodies: {', '.join(order)}")
            kept = set()
            for b in hits:
                cur = b
                while cur != "ground" and cur not in kept:
                    kept.add(cur)
                    cur = by_child[cur]["parent"]
            order = [b for b in order if b in kept]
        kept = set(order)
        self.locked = [c for j in joints if j["child"] in kept for c in self._locked_of(j)]

        bodies, spec_joints, dofs_by_name = [], [], {}
        for b in order:
            jd = by_child[b]
            bd = self.body(b)
            bd["parent"] = jd["parent"]
            if jd["weld"]:
                bd["frame"] = _frame_dict(jd["frame"])
                # put `frame` after inertia for reading (before meshes)
                bd = {k: bd[k] for k in ("name", "parent", "mass", "com", "inertia", "frame", "meshes", "provenance") if k in bd}
            else:
                jo = {"name": jd["name"], "parent": jd["parent"], "child": b}
                if not jd["parent_frame"].identity:
                    jo["parent_frame"] = _frame_dict(jd["parent_frame"])
                if not jd["child_frame"].identity:
                    jo["child_frame"] = _frame_dict(jd["child_frame"])
                jo["dofs"] = jd["dofs"]
                for dof in jd["dofs"]:
                    dofs_by_name[dof["name"]] = dof
                spec_joints.append(jo)
            bodies.append(bd)
        for c in self.locked:
            self.warn(f"coordinate '{c}' is locked: folded into a fixed rotation at its default value")

        muscles, landmarks = [], []
        for f in _objects(m.find("ForceSet")):
            tag = _tag(f)
            if tag in SUPPORTED_MUSCLES:
                mu = self.muscle(f, kept)
                if mu is not None:
                    muscles.append(mu)
            elif tag == "SpringGeneralizedForce":
                self.spring(f, dofs_by_name)
            elif tag.endswith("Muscle") or f.find("GeometryPath") is not None:
                raise d.err(f"unsupported muscle type <{tag}> (supported: {', '.join(SUPPORTED_MUSCLES)})", f)
            else:
                self.warn(f"force <{tag}> '{f.get('name')}' not imported (flycompile has no equivalent)")
        for note, names in self.notes.items():
            self.warn(f"Millard curve parameters not representable in the spec, for {len(names)} muscle(s) "
                      f"({', '.join(names)}): {note}")
        for mk in _objects(m.find("MarkerSet")):
            body, F = self.frame(self._lookup(f"/markerset/{mk.get('name')}", d.text(mk, "socket_parent_frame"), mk))
            if body != "ground" and body not in kept:
                continue
            if body == "ground":
                self.warn(f"marker '{mk.get('name')}' on ground not imported")
                continue
            loc = d.floats(mk, "location", 3, (0.0, 0.0, 0.0))
            if not F.identity:
                loc = _f3(np.asarray(F.t) + F.R() @ np.asarray(loc))
            landmarks.append({"name": mk.get("name"), "body": body, "pos": list(loc),
                              "provenance": {"kind": "literature", "source": f"{self.src} (Marker)"}})
        for setname in ("ConstraintSet", "ContactGeometrySet", "ControllerSet", "ProbeSet"):
            objs = _objects(m.find(setname))
            if objs:
                self.warn(f"{setname}: {len(objs)} element(s) not imported "
                          f"({', '.join(o.get('name') or _tag(o) for o in objs)})")
        comps = m.find("components")
        for c in (comps if comps is not None else []):
            if isinstance(c.tag, str) and _tag(c) != "PhysicalOffsetFrame":
                self.warn(f"model component <{_tag(c)}> '{c.get('name')}' not imported")

        gravity = list(d.floats(m, "gravity", 3, (0.0, -9.80665, 0.0)))
        self._check_gravity(gravity)
        credits = d.text(m, "credits")
        pubs = d.text(m, "publications")
        cred = "; ".join(x for x in (credits, "" if pubs in ("", "Unassigned") else pubs) if x)
        data = {
            "flycompile": 1,
            "name": m.get("name") or self.doc.path.stem,
            "description": f"Imported from {self.src} (OpenSim {self.doc.root.get('Version')}) by flycompile.importers.osim"
                           + (f", keeping bodies matching {self.keep!r} and their ancestors" if self.keep else ""),
            "units": self.units,
            "gravity": gravity,
            "provenance": {"kind": "literature", "source": self.src},
        }
        if cred:
            data["credits"] = f"{cred} (from {self.src})"
        data["bodies"] = bodies
        data["joints"] = spec_joints
        data["muscles"] = muscles
        if landmarks:
            data["landmarks"] = landmarks
        return data

    def _locked_of(self, jd) -> list[str]:
        c = jd["el"].find("coordinates")
        return [x.get("name") for x in (c if c is not None else []) if isinstance(x.tag, str)
                and self.doc.boolean(x, "locked", False)]

    def _check_gravity(self, g) -> None:
        """A cheap units sanity check: Earth's gravity in the declared units should read 9.80665 m/s²."""
        mag = float(np.linalg.norm(g))
        if not mag:
            return
        si = mag * LENGTH_SI[self.units["length"]] / TIME_TO_S[self.units["time"]] ** 2
        if abs(si / 9.80665 - 1) > 0.05:
            guess = next((u for u, f in LENGTH_SI.items() if abs(mag * f / TIME_TO_S[self.units["time"]] ** 2 / 9.80665 - 1) < 0.05), None)
            self.warn(f"gravity {mag:g} {self.units['length']}/{self.units['time']}^2 is {si:g} m/s^2, not Earth's 9.80665"
                      + (f": are the lengths really in {guess}? (pass units=, e.g. '{guess},g,s')" if guess else ""))


def _validate(data: dict, file: str) -> None:
    import pydantic

    from flycompile.spec.language import Spec
    from flycompile.spec.validate import semantic_problems

    try:
        spec = Spec.model_validate(data)
    except pydantic.ValidationError as e:
        raise OsimImportError(file, "the imported model is not a valid spec:\n" + str(e)) from None
    problems = semantic_problems(spec)
    if problems:
        from flycompile.errors import format_path

        raise OsimImportError(file, "the imported model is not a valid spec:\n" +
                              "\n".join(f"  {format_path(p)}: {msg}" for p, msg in problems))


def import_osim(path: str | Path, *, keep: Optional[str] = None, units=None,
                mesh_search: Iterable[str | Path] = (), warnings: Optional[list] = None) -> dict:
    """Parse an OpenSim 4.x .osim file into spec data (a dict that validates against flycompile.spec.Spec).

    keep: a regular expression (``re.search``); only bodies matching it and their
    ancestors are kept; muscles with a path point elsewhere are dropped (warned).
    units: e.g. ``'mm,g,s'`` (or a mapping); default: the file's <length_units>/<force_units>.
    mesh_search: folders to look for a mesh (by file name) that is not found
    relative to the .osim file.  Mesh paths in the result are absolute.
    warnings: a list that receives every warning (without it, they are logged).
    """
    imp = _Importer(Path(path), keep=keep, units=units, mesh_search=list(mesh_search))
    data = imp.run()
    _validate(data, str(path))
    if warnings is not None:
        warnings.extend(imp.warnings)
    else:
        for w in imp.warnings:
            log.warning("%s: %s", imp.src, w)
    return data


def relative_meshes(data: dict, base_dir: str | Path) -> dict:
    """Rewrite every mesh path relative to base_dir (where the spec file will live), with '/' separators."""
    base = os.path.abspath(base_dir)
    for b in data.get("bodies", []):
        for mesh in b.get("meshes", []):
            mesh["file"] = Path(os.path.relpath(os.path.abspath(mesh["file"]), base)).as_posix()
    return data


def import_osim_to_file(osim_path: str | Path, out_path: str | Path, *, keep: Optional[str] = None, units=None,
                        mesh_search: Iterable[str | Path] = ()) -> list[str]:
    """Import an .osim file and write the spec YAML (mesh paths relative to the output); returns the warnings."""
    from flycompile.importers.specyaml import write_spec_yaml

    warnings: list[str] = []
    data = import_osim(osim_path, keep=keep, units=units, mesh_search=mesh_search, warnings=warnings)
    out_path = Path(out_path)
    relative_meshes(data, out_path.parent)
    header = (f"Imported from {Path(osim_path).name} by flycompile.importers.osim"
              + (f" (keep {keep!r})" if keep else "") + ".\nValues are the source file's, unchanged.")
    if warnings:
        header += "\nImport warnings:\n" + "\n".join(f"  - {w}" for w in warnings)
    write_spec_yaml(data, out_path, header=header)
    return warnings


__all__ = ["import_osim", "import_osim_to_file", "relative_meshes", "parse_units", "OsimImportError",
           "SUPPORTED_JOINTS", "SUPPORTED_MUSCLES"]
