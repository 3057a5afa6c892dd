"""Mirroring a Model through a plane of the ground frame (the paper mirrored its fitted left foreleg to the right).

Every frame is reflected by the same M = diag(±1): positions p' = M p,
rotations R' = M R M, inertia I' = M I M, and each joint axis a' = −M a so that
the same joint angle gives the mirror-image pose (M R(a, q) M = R(−M a, q) for
a reflection M).  Then world positions satisfy x' = M x for every point.  Ranges,
defaults and muscle physiology are unchanged; names are rewritten by `rename`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flycompile.model import ir as Mdl

_FLIP = {"yz": 0, "xz": 1, "xy": 2}


def _rename(name: str, rules) -> str:
    for a, b in rules:
        name = name.replace(a, b)
    return name


def mirror_model(model: Mdl.Model, *, plane: str, rename=()) -> Mdl.Model:
    k = _FLIP[plane]
    s = np.ones(3)
    s[k] = -1.0
    r = lambda n: _rename(n, rename)  # noqa: E731

    def vec(v):
        return tuple(float(x) for x in s * np.asarray(v, dtype=float))

    def rot(e):
        # M Rx(a) M = R(-M x, a): the angle about each axis flips unless that axis is the reflected one
        return tuple(float(a if i == k else -a) for i, a in enumerate(e))

    def pose(p):
        return Mdl.Pose(translation=vec(p.translation), rotation_xyz=rot(p.rotation_xyz))

    def inertia(I):
        xx, yy, zz, xy, xz, yz = I
        return (xx, yy, zz, xy * s[0] * s[1], xz * s[0] * s[2], yz * s[1] * s[2])

    def name_or_ground(n):
        return n if n == "ground" else r(n)

    bodies = tuple(replace(b, name=r(b.name), parent=name_or_ground(b.parent), com=vec(b.com), inertia=inertia(b.inertia),
                           meshes=tuple(replace(m, scale=tuple(float(x) for x in s * np.asarray(m.scale))) for m in b.meshes))
                   for b in model.bodies)
    joints = tuple(replace(j, name=r(j.name), parent=name_or_ground(j.parent), child=r(j.child),
                           parent_frame=pose(j.parent_frame), child_frame=pose(j.child_frame),
                           dofs=tuple(replace(d, name=r(d.name), joint=r(d.joint), axis=tuple(-x for x in vec(d.axis)))
                                      for d in j.dofs))
                   for j in model.joints)
    muscles = tuple(replace(m, name=r(m.name),
                            path=tuple(replace(p, name=r(p.name), body=r(p.body), pos=vec(p.pos)) for p in m.path),
                            actions=tuple(replace(a, dof=r(a.dof)) for a in m.actions))
                    for m in model.muscles)
    landmarks = tuple(replace(l, name=r(l.name), body=r(l.body), pos=vec(l.pos)) for l in model.landmarks)
    return replace(model, name=r(model.name), gravity=vec(model.gravity), bodies=bodies, joints=joints,
                   muscles=muscles, landmarks=landmarks)
