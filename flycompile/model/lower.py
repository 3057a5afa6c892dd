"""Lowering: a validated Spec → the Model (internal units, resolved references, bodies parents-first, welds explicit).

A top-level ``mirror:`` is applied to the Spec first (:func:`flycompile.spec.mirror.mirror_spec`, the one
reflection, shared with ``include: mirror``), and every mesh file is found here
(:mod:`flycompile.model.assets`; ``load_model`` asks for it), once, for every backend.
"""

from __future__ import annotations

import numpy as np

from flycompile.fixedorder import norm
from flycompile.model import ir as M
from flycompile.model.assets import check_meshes
from flycompile.spec.language import Frame, Spec, value_of
from flycompile.units import Converter


def _prov(p) -> M.Provenance | None:
    return None if p is None else M.Provenance(kind=p.kind, source=p.source)


def _pose(frame: Frame | None, cv: Converter) -> M.Pose:
    if frame is None:
        return M.Pose()
    return M.Pose(
        translation=tuple(float(cv.length(x)) for x in frame.translation),
        rotation_xyz=tuple(float(cv.angle(x)) for x in frame.rotation_xyz),
    )


def _vec(v, f) -> tuple:
    return tuple(float(f(x)) for x in v)


def _order_bodies(spec: Spec) -> list:
    """Parents before children, otherwise in the order written (stable, so output is deterministic)."""
    placed = {"ground"}
    todo = list(spec.bodies)
    out = []
    while todo:
        rest = []
        for b in todo:
            (out.append(b), placed.add(b.name)) if b.parent in placed else rest.append(b)
        if len(rest) == len(todo):  # unreachable after validation (cycles are rejected)
            raise AssertionError("body tree has a cycle")
        todo = rest
    return out


def lower(spec: Spec, *, source: str = "", find_meshes: bool = False, where=None) -> M.Model:
    """The Model of a validated `spec` (``mirror:`` applied).

    ``find_meshes``: check that every mesh file exists (:func:`flycompile.load_model` does, for every spec
    read from a file; a spec built in code, e.g. by a generator that writes its meshes afterwards, may
    leave it off; the backends' ``MeshRef.read`` still raises a FlycompileError for a missing file).
    ``where(path) -> Location | None`` (``LoadedSpec.where``) places a missing mesh at its file:line.
    """
    weld_child = M.Pose()
    if spec.mirror is not None:
        from flycompile.spec.mirror import mirror_spec, reflected_identity

        translation, rotation = reflected_identity(spec.mirror.plane)
        weld_child = M.Pose(translation=tuple(translation), rotation_xyz=tuple(rotation))
        spec = mirror_spec(spec)
    if find_meshes:
        check_meshes(spec, where=where)
    cv = Converter.of(spec.units)
    joints_by_child = {j.child: j for j in spec.joints}
    bodies, joints = [], []
    for b in _order_bodies(spec):
        bodies.append(M.Body(
            name=b.name,
            parent=b.parent,
            mass=float(cv.mass(value_of(b.mass))),
            com=_vec(b.com, cv.length),
            inertia=_vec(b.inertia, cv.inertia),
            meshes=tuple(M.MeshRef(file=m.file, scale=tuple(float(s) for s in m.scale)) for m in b.meshes),
            provenance=_prov(b.provenance),
        ))
        j = joints_by_child.get(b.name)
        if j is None:
            joints.append(M.Joint(name=f"{b.name}_weld", parent=b.parent, child=b.name,
                                  parent_frame=_pose(b.frame, cv), child_frame=weld_child))
            continue
        dofs = []
        for d in j.dofs:
            axis = np.asarray(d.axis, dtype=float)
            axis = axis / norm(axis)  # fixed-order sum: the same bits on every CPU
            dofs.append(M.Dof(
                name=d.name, joint=j.name, axis=tuple(float(x) for x in axis),
                range=(float(cv.angle(d.range[0])), float(cv.angle(d.range[1]))),
                default=float(cv.angle(d.default)), positive=d.positive,
                stiffness=float(cv.stiffness(value_of(d.stiffness))),
                spring_ref=float(cv.angle(d.default if d.spring_ref is None else d.spring_ref)),
                damping=float(cv.damping(value_of(d.damping))),
                armature=float(cv.inertia(value_of(d.armature))),
                clamped=d.clamped,
            ))
        joints.append(M.Joint(name=j.name, parent=j.parent, child=j.child,
                              parent_frame=_pose(j.parent_frame, cv), child_frame=_pose(j.child_frame, cv),
                              dofs=tuple(dofs)))
    muscles = []
    for m in spec.muscles:
        muscles.append(M.Muscle(
            name=m.name, group=m.group,
            path=tuple(M.PathPoint(name=p.name or f"{m.name}-P{i + 1}", body=p.body, pos=_vec(p.pos, cv.length))
                       for i, p in enumerate(m.path)),
            max_isometric_force=float(cv.force(m.max_isometric_force_value())),
            optimal_fiber_length=float(cv.length(value_of(m.optimal_fiber_length))),
            tendon_slack_length=float(cv.length(value_of(m.tendon_slack_length))),
            max_contraction_velocity=float(cv.rate(value_of(m.max_contraction_velocity))),
            pennation_angle=float(cv.angle(value_of(m.pennation_angle))),
            activation_time_constant=float(cv.time(value_of(m.activation_time_constant))),
            deactivation_time_constant=float(cv.time(value_of(m.deactivation_time_constant))),
            minimum_activation=float(m.minimum_activation),
            fiber_damping=float(value_of(m.fiber_damping)),
            ignore_tendon_compliance=m.ignore_tendon_compliance,
            actions=tuple(M.Action(dof=a.dof, direction=1 if a.direction == "positive" else -1, role=a.role, source=a.source)
                          for a in m.actions),
            provenance=_prov(m.provenance),
        ))
    landmarks = tuple(M.Landmark(name=l.name, body=l.body, pos=_vec(l.pos, cv.length)) for l in spec.landmarks)
    model = M.Model(
        name=spec.name, description=spec.description, credits=spec.credits, source=source,
        gravity=_vec(spec.gravity, cv.acceleration),
        bodies=tuple(bodies), joints=tuple(joints), muscles=tuple(muscles), landmarks=landmarks,
    )
    return model
