"""One leg of a multi-leg Model: the sub-model an experiment built for one leg (e.g. `replay`) runs on.

Owns :func:`select_leg` (cut a Model such as ``specs/drosophila/fly.yaml``'s down to one leg) and
:func:`leg_roots` (the legs a Model has, for messages).  A leg is named by a body-name prefix
(``"LM"``: LMCoxa, LMFemur, ...): the selection keeps the bodies whose names start with it,
everything below them, and their ancestors (the thorax, welded to ground), with the joints
that place them, the muscles whose path points all lie on kept bodies and the landmarks on
kept bodies.  Nothing is renamed or moved, so the leg keeps its world pose, its DoF and
muscle names, and every number; the other legs are simply absent (not held, not simulated).
"""

from __future__ import annotations

from dataclasses import replace

from flycompile.errors import FlycompileError
from flycompile.model.ir import GROUND, Model


def leg_roots(model: Model) -> list[str]:
    """The first moving body of each branch: children of DoF joints reached from ground through welds only."""
    moving = {j.child: j for j in model.joints if j.dofs}
    roots = []
    for b in model.bodies:  # parents first
        if b.name not in moving:
            continue
        cur, welded = b.parent, True
        while cur != GROUND:
            if cur in moving:
                welded = False
                break
            cur = model.body(cur).parent
        if welded:
            roots.append(b.name)
    return roots


def select_leg(model: Model, leg: str) -> Model:
    """The sub-model of the leg whose body names start with `leg` (see the module docstring)."""
    names = [b.name for b in model.bodies]
    matched = {n for n in names if n.startswith(leg)} if leg else set()
    if not matched:
        roots = leg_roots(model)
        raise FlycompileError(
            f"model '{model.name}' has no body whose name starts with '{leg}'. Its legs start at: "
            f"{', '.join(roots) or '(no moving body)'}; give a prefix of one of them, e.g. "
            f"'{roots[0][:2] if roots else 'LF'}'")
    children: dict[str, list[str]] = {}
    for b in model.bodies:
        children.setdefault(b.parent, []).append(b.name)
    leg_bodies: set[str] = set()
    todo = sorted(matched)
    while todo:  # the matched bodies and everything below them
        n = todo.pop()
        if n not in leg_bodies:
            leg_bodies.add(n)
            todo.extend(children.get(n, []))
    keep = set(leg_bodies)
    for n in leg_bodies:  # and their ancestors
        cur = model.body(n).parent
        while cur != GROUND and cur not in keep:
            keep.add(cur)
            cur = model.body(cur).parent
    muscles = []
    for m in model.muscles:
        on = {p.body for p in m.path}
        if on <= keep:
            muscles.append(m)
        elif on & leg_bodies:
            out = sorted(on - keep)
            raise FlycompileError(f"muscle '{m.name}' spans leg '{leg}' and bodies outside it ({', '.join(out)}); "
                                  "a leg cannot be cut out of the model")
    bodies = tuple(b for b in model.bodies if b.name in keep)
    joints = tuple(j for j in model.joints if j.child in keep)
    if not any(j.dofs for j in joints):
        raise FlycompileError(f"leg '{leg}' of model '{model.name}' has no degree of freedom")
    landmarks = tuple(lm for lm in model.landmarks if lm.body in keep)
    return replace(model, name=f"{model.name}[{leg}]", bodies=bodies, joints=joints, muscles=tuple(muscles),
                   landmarks=landmarks)


__all__ = ["select_leg", "leg_roots"]
