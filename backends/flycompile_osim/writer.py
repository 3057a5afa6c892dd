"""The OpenSim 4.x `.osim` writer: one lowered Model → one OpenSimDocument (lxml) plus the meshes it references.

Owns the mapping Model → OpenSim XML; never imports opensim (the `check` in
``__init__`` and the tests do).  Layout follows the files OpenSim 4.6 itself
prints (e.g. the paper's ``flymimic_best_combined.osim``, Özdil, Ning et al. 2025):

- Ground, gravity, credits, publications, length/force units;
- BodySet: mass, mass_center, inertia [Ixx Iyy Izz Ixy Ixz Iyz] about the COM,
  attached Mesh geometry (copied under ``CompileOptions.mesh_dir``, referenced
  relative to the .osim, which is how OpenSim resolves ``mesh_file``);
- JointSet: a WeldJoint for every weld, a CustomJoint for every jointed body.
  Both own two PhysicalOffsetFrames (``<parent>_offset``, ``<child>_offset``) so
  that child = parent · parent_frame · R(a1,q1)·R(a2,q2)·R(a3,q3) · child_frame⁻¹
  (flycompile.model.Joint; OpenSim's SpatialTransform applies rotation1..3 as
  successive body-fixed rotations);
- ForceSet: one Millard2012EquilibriumMuscle per muscle (Millard et al. 2013,
  J Biomech Eng 135:021005), then one SpringGeneralizedForce per DoF with
  stiffness or damping;
- MarkerSet: the Model's landmarks.

Units.  The numbers are written in the Model's internal system unchanged
(mm, g, s, rad; force µN = g·mm/s², torque µN·mm), the system OpenSim is stable in
at insect scale (as the paper's file).  OpenSim's ``length_units``/``force_units``
are labels only (the engine scales nothing by them; the paper's file says m/N
while its numbers are mm/g/s).  OpenSim's Units parser knows "mm" (Millimeters),
so the length label is written truthfully; it knows no sub-newton force unit, so
"uN" is written, which OpenSim parses as "unknown" and loads without a warning
(verified with opensim 4.6).  The full unit system is also stated in an XML
comment and in ``<publications>`` (readable through the API: ``get_publications``).

Determinism: floats are written with ``repr`` (shortest string that round-trips
exactly), elements in Model order, no timestamps or absolute paths; the same
Model gives byte-identical output.
"""

from __future__ import annotations

import math
from pathlib import Path, PurePosixPath

import numpy as np
from lxml import etree

from flycompile.fixedorder import dot, norm

GROUND = "ground"
DOCUMENT_VERSION = "40600"  # OpenSim 4.6 (the version the paper's file was printed by)

# OpenSim's Units (Units.cpp) recognises mm but no force unit below N; see the module docstring.
LENGTH_UNITS_LABEL = "mm"
FORCE_UNITS_LABEL = "uN"
UNITS_STATEMENT = ("Units (flycompile): length mm, mass g, time s, angle rad, "
                   "force uN (= g*mm/s^2), torque uN*mm, stiffness uN*mm/rad, damping uN*mm*s/rad, "
                   "inertia g*mm^2, gravity mm/s^2.")


# ---------------------------------------------------------------- formatting

def fmt(x) -> str:
    """A float as the shortest decimal string that reads back to the same double (repr)."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"non-finite number {x!r} cannot be written to .osim")
    return repr(x)


def vec(xs) -> str:
    return " ".join(fmt(x) for x in xs)


def flag(b: bool) -> str:
    return "true" if b else "false"


def _comment(text: str) -> etree._Comment:
    # XML forbids "--" inside a comment and a trailing "-"
    text = " ".join(str(text).split())
    while "--" in text:  # one pass leaves "- --" of "---"
        text = text.replace("--", "- -")
    return etree.Comment(f" {text} ")


def _sub(parent, tag: str, text: str | None = None, **attrib) -> etree._Element:
    el = etree.SubElement(parent, tag, **attrib)
    if text is not None:
        el.text = text
    return el


def _frame_path(body: str) -> str:
    """Absolute component path of a body (or ground) in an OpenSim 4 model."""
    return "/ground" if body == GROUND else f"/bodyset/{body}"


# ---------------------------------------------------------------- joint axes

def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / norm(v)


def rotation_axes(joint) -> list[tuple[float, float, float]]:
    """The three rotation axes of a CustomJoint: the DoF axes in order, then complementary ones.

    OpenSim requires the three rotation axes of a SpatialTransform to be linearly
    independent (even the unused ones carry a Constant 0 function), so unused
    axes are chosen orthogonal to the DoF axes: for a coordinate axis e_i the
    next two in cyclic order (y → z, x, as the paper's tibia joint), otherwise
    Gram-Schmidt of the coordinate axes least aligned with the DoF axes.
    """
    axes = [tuple(float(c) for c in d.axis) for d in joint.dofs]
    if len(axes) > 3:
        raise ValueError(f"joint '{joint.name}' has {len(axes)} DoFs; an OpenSim CustomJoint takes at most 3 rotations")
    A = np.array(axes, dtype=float).reshape(-1, 3)
    if len(axes) and np.linalg.matrix_rank(A, tol=1e-9) < len(axes):
        raise ValueError(f"joint '{joint.name}': DoF axes {axes} are linearly dependent; "
                         "OpenSim needs independent rotation axes")
    eye = np.eye(3)
    if len(axes) == 1:
        a = A[0]
        for i in range(3):
            if np.array_equal(np.abs(a), eye[i]):
                return axes + [tuple(float(c) for c in eye[(i + 1) % 3]), tuple(float(c) for c in eye[(i + 2) % 3])]
    if len(axes) == 2:
        third = _unit(np.cross(A[0], A[1]))
        if third[np.flatnonzero(np.abs(third) > 1e-12)[0]] < 0:  # sign is immaterial (Constant 0); prefer +
            third = -third
        return axes + [tuple(float(c) + 0.0 for c in third)]
    basis = [_unit(a) for a in A]
    out = list(axes)
    # candidates: coordinate axes, least aligned with the DoF axes first (stable order on ties)
    order = sorted(range(3), key=lambda i: (float(sum(abs(b[i]) for b in basis)), i))
    for i in order:
        if len(out) == 3:
            break
        v = eye[i].copy()
        for b in basis:
            v -= dot(v, b) * b
        if norm(v) > 1e-6:
            v = _unit(v)
            basis.append(v)
            out.append(tuple(float(c) for c in v))
    return out


# ---------------------------------------------------------------- meshes

class _MeshPlan:
    """Source mesh file → file name under mesh_dir; one copy per source, names unique and deterministic."""

    def __init__(self, mesh_dir: str):
        self.dir = PurePosixPath(mesh_dir) if mesh_dir not in ("", ".") else PurePosixPath()
        self.by_source: dict[str, str] = {}
        self.files: dict[str, bytes] = {}

    def add(self, ref, body: str) -> str:
        """The artifact name of mesh `ref` (a MeshRef) of `body`; its bytes are read once per source file."""
        source = ref.file
        key = str(Path(source).resolve())
        if key in self.by_source:
            return self.by_source[key]
        p = Path(source)
        data = ref.read(owner=f"body '{body}'")  # a FlycompileError naming the body and file if it has gone
        name = str(self.dir / p.name)
        k = 2
        while name in self.files and self.files[name] != data:  # same base name, different mesh
            name = str(self.dir / f"{p.stem}_{k}{p.suffix}")
            k += 1
        self.files[name] = data
        self.by_source[key] = name
        return name


# ---------------------------------------------------------------- elements

def _offset_frame(frames, name: str, body: str, pose) -> None:
    f = _sub(frames, "PhysicalOffsetFrame", name=name)
    _sub(f, "socket_parent", _frame_path(body))
    _sub(f, "translation", vec(pose.translation))
    _sub(f, "orientation", vec(pose.rotation_xyz))  # body-fixed X-Y-Z, as Pose.rotation_xyz


def _body(objects, body, meshes: _MeshPlan) -> None:
    b = _sub(objects, "Body", name=body.name)
    if body.provenance is not None:
        b.append(_comment(f"provenance: {body.provenance.kind} {body.provenance.source}"))
    if body.meshes:
        geom = _sub(b, "attached_geometry")
        for i, m in enumerate(body.meshes):
            name = f"{body.name}_geom" if i == 0 else f"{body.name}_geom_{i + 1}"
            g = _sub(geom, "Mesh", name=name)
            _sub(g, "socket_frame", "..")
            _sub(g, "scale_factors", vec(m.scale))
            _sub(g, "mesh_file", meshes.add(m, body.name))
    _sub(b, "mass", fmt(body.mass))
    _sub(b, "mass_center", vec(body.com))
    _sub(b, "inertia", vec(body.inertia))


def _coordinate(coords, dof) -> None:
    c = _sub(coords, "Coordinate", name=dof.name)
    if dof.positive:
        c.append(_comment(f"positive direction: {dof.positive}"))
    if dof.armature:
        # OpenSim has no rotor inertia on a Coordinate; kept for the record (the MJCF backend applies it)
        c.append(_comment(f"armature {fmt(dof.armature)} g*mm^2: no OpenSim equivalent, not applied here"))
    _sub(c, "default_value", fmt(dof.default))
    _sub(c, "default_speed_value", "0")
    _sub(c, "range", vec(dof.range))
    _sub(c, "clamped", flag(dof.clamped))
    _sub(c, "locked", "false")


def _transform_axis(st, name: str, axis, coordinate: str | None) -> None:
    ta = _sub(st, "TransformAxis", name=name)
    _sub(ta, "coordinates", coordinate or "")
    _sub(ta, "axis", vec(axis))
    if coordinate:
        fn = _sub(ta, "LinearFunction", name="function")
        _sub(fn, "coefficients", "1 0")  # q ↦ 1·q + 0
    else:
        fn = _sub(ta, "Constant", name="function")
        _sub(fn, "value", "0")


def _joint(objects, joint) -> None:
    parent_frame, child_frame = f"{joint.parent}_offset", f"{joint.child}_offset"
    j = _sub(objects, "WeldJoint" if joint.is_weld else "CustomJoint", name=joint.name)
    _sub(j, "socket_parent_frame", parent_frame)
    _sub(j, "socket_child_frame", child_frame)
    if not joint.is_weld:
        coords = _sub(j, "coordinates")
        for d in joint.dofs:
            _coordinate(coords, d)
    frames = _sub(j, "frames")
    _offset_frame(frames, parent_frame, joint.parent, joint.parent_frame)
    _offset_frame(frames, child_frame, joint.child, joint.child_frame)
    if joint.is_weld:
        return
    st = _sub(j, "SpatialTransform")
    axes = rotation_axes(joint)
    for k in range(3):
        _transform_axis(st, f"rotation{k + 1}", axes[k], joint.dofs[k].name if k < len(joint.dofs) else None)
    for k in range(3):
        _transform_axis(st, f"translation{k + 1}", tuple(float(c) for c in np.eye(3)[k]), None)


def _muscle(objects, m) -> None:
    e = _sub(objects, "Millard2012EquilibriumMuscle", name=m.name)
    if m.provenance is not None:
        e.append(_comment(f"provenance: {m.provenance.kind} {m.provenance.source}"))
    for a in m.actions:
        e.append(_comment(f"action: {'+' if a.direction > 0 else '-'}{a.dof} {a.role} ({a.source})"))
    _sub(e, "appliesForce", "true")
    # controls below minimum_activation are meaningless for Millard's activation dynamics (the paper's file does the same)
    _sub(e, "min_control", fmt(m.minimum_activation))
    _sub(e, "max_control", "1")
    path = _sub(e, "GeometryPath", name="path")
    pps = _sub(path, "PathPointSet")
    pobj = _sub(pps, "objects")
    for p in m.path:
        pp = _sub(pobj, "PathPoint", name=p.name)
        _sub(pp, "socket_parent_frame", _frame_path(p.body))
        _sub(pp, "location", vec(p.pos))
    _sub(pps, "groups")
    pws = _sub(path, "PathWrapSet")
    _sub(pws, "objects")
    _sub(pws, "groups")
    _sub(e, "optimal_force", "1")
    _sub(e, "max_isometric_force", fmt(m.max_isometric_force))
    _sub(e, "optimal_fiber_length", fmt(m.optimal_fiber_length))
    _sub(e, "tendon_slack_length", fmt(m.tendon_slack_length))
    _sub(e, "pennation_angle_at_optimal", fmt(m.pennation_angle))
    _sub(e, "max_contraction_velocity", fmt(m.max_contraction_velocity))
    _sub(e, "ignore_tendon_compliance", flag(m.ignore_tendon_compliance))
    _sub(e, "ignore_activation_dynamics", "false")
    _sub(e, "fiber_damping", fmt(m.fiber_damping))
    _sub(e, "default_activation", fmt(m.minimum_activation))
    _sub(e, "default_fiber_length", fmt(m.optimal_fiber_length))
    _sub(e, "activation_time_constant", fmt(m.activation_time_constant))
    _sub(e, "deactivation_time_constant", fmt(m.deactivation_time_constant))
    _sub(e, "minimum_activation", fmt(m.minimum_activation))
    # Default curves (Millard et al. 2013).  With fibre damping OpenSim itself sets the active
    # force-length minimum to 0 (Millard2012EquilibriumMuscle, "damped model"); writing it
    # spares the info message and says so in the file, as the paper's file does.
    afl = _sub(e, "ActiveForceLengthCurve", name=f"{m.name}_ActiveForceLengthCurve")
    if m.fiber_damping > 0:
        _sub(afl, "minimum_value", "0")
    _sub(e, "ForceVelocityCurve", name=f"{m.name}_ForceVelocityCurve")
    _sub(e, "FiberForceLengthCurve", name=f"{m.name}_FiberForceLengthCurve")
    _sub(e, "TendonForceLengthCurve", name=f"{m.name}_TendonForceLengthCurve")


def _spring(objects, dof) -> None:
    """Passive joint properties: tau = -stiffness·(q - rest_length) - viscosity·qdot (OpenSim SpringGeneralizedForce)."""
    s = _sub(objects, "SpringGeneralizedForce", name=f"{dof.name}_passive")
    _sub(s, "appliesForce", "true")
    _sub(s, "coordinate", dof.name)
    _sub(s, "stiffness", fmt(dof.stiffness))
    _sub(s, "rest_length", fmt(dof.spring_ref))
    _sub(s, "viscosity", fmt(dof.damping))


def _set(parent, tag: str, name: str) -> tuple[etree._Element, etree._Element]:
    s = _sub(parent, tag, name=name)
    return s, _sub(s, "objects")


def build(model, *, mesh_dir: str = "meshes", generator: str = "flycompile") -> tuple[bytes, dict[str, bytes]]:
    """The .osim document of `model` as bytes, and the mesh files it references (relative name -> bytes)."""
    meshes = _MeshPlan(mesh_dir)
    doc = etree.Element("OpenSimDocument", Version=DOCUMENT_VERSION)
    src = Path(model.source).name if model.source else "(no spec file)"
    doc.append(_comment(f"Generated by {generator} (OpenSim backend) from spec {src}. "
                        "Do not edit: edit the spec and recompile."))
    doc.append(_comment(UNITS_STATEMENT + " The numbers are in these units as written; OpenSim's length_units/"
                        "force_units are labels only (OpenSim knows no force unit below N, so 'uN' reads as "
                        "'unknown'). Joint armature, which OpenSim lacks, is recorded as comments on the Coordinates."))
    mdl = _sub(doc, "Model", name=model.name)
    if model.description:
        mdl.append(_comment(model.description))
    ground = _sub(mdl, "Ground", name=GROUND)
    wos = _sub(ground, "WrapObjectSet", name="wrapobjectset")
    _sub(wos, "objects")
    _sub(wos, "groups")
    _sub(mdl, "gravity", vec(model.gravity))
    _sub(mdl, "credits", model.credits or "Unassigned")
    _sub(mdl, "publications", UNITS_STATEMENT)
    _sub(mdl, "length_units", LENGTH_UNITS_LABEL)
    _sub(mdl, "force_units", FORCE_UNITS_LABEL)

    bodyset, objs = _set(mdl, "BodySet", "bodyset")
    for b in model.bodies:
        _body(objs, b, meshes)
    _sub(bodyset, "groups")

    jointset, objs = _set(mdl, "JointSet", "jointset")
    for j in model.joints:
        _joint(objs, j)
    _sub(jointset, "groups")

    forceset, objs = _set(mdl, "ForceSet", "forceset")
    for m in model.muscles:
        _muscle(objs, m)
    taken = set(model.muscle_names)
    for d in model.dofs:
        if d.stiffness or d.damping:
            if f"{d.name}_passive" in taken:  # names are unique within an OpenSim Set
                raise ValueError(f"DoF '{d.name}': its passive force would be named '{d.name}_passive', "
                                 "which is already a muscle's name; rename one of them")
            _spring(objs, d)
    groups = _sub(forceset, "groups")
    by_group: dict[str, list[str]] = {}
    for m in model.muscles:  # first-appearance order: deterministic
        if m.group:
            by_group.setdefault(m.group, []).append(m.name)
    for g, members in by_group.items():
        og = _sub(groups, "ObjectGroup", name=g)
        _sub(og, "members", " ".join(members))

    markerset, objs = _set(mdl, "MarkerSet", "markerset")
    for lm in model.landmarks:
        mk = _sub(objs, "Marker", name=lm.name)
        _sub(mk, "socket_parent_frame", _frame_path(lm.body))
        _sub(mk, "location", vec(lm.pos))
        _sub(mk, "fixed", "true")
    _sub(markerset, "groups")

    etree.indent(doc, space="\t")
    xml = etree.tostring(doc, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    return xml, meshes.files
