"""Semantic checks of a spec that need context: references, uniqueness, the body tree, muscle paths, units.

Returns ``(path, message)`` pairs; :func:`flycompile.spec.load.load_spec` attaches file positions.
"""

from __future__ import annotations

from collections import Counter

from flycompile.errors import suggest
from flycompile.spec.language import Spec
from flycompile.units import FORCE_SI, derived_force_si

GROUND = "ground"


def _duplicates(items, key: str, what: str):
    names = [getattr(x, "name") for x in items]
    counts = Counter(names)
    for i, n in enumerate(names):
        if counts[n] > 1 and names.index(n) != i:
            yield (key, i, "name"), f"duplicate {what} name '{n}' (first defined at {key}[{names.index(n)}])"


def semantic_problems(spec: Spec) -> list[tuple[tuple, str]]:
    out: list[tuple[tuple, str]] = []
    u = spec.units
    if u.force is not None:
        want = derived_force_si(length=u.length, mass=u.mass, time=u.time)
        if abs(FORCE_SI[u.force] / want - 1) > 1e-9:
            match = [k for k, v in FORCE_SI.items() if abs(v / want - 1) < 1e-9]
            out.append((("units", "force"), f"unit mismatch: {u.mass}*{u.length}/{u.time}^2 is "
                        f"{match[0] if match else f'{want:g} N'}, not {u.force}"))

    out += _duplicates(spec.bodies, "bodies", "body")
    out += _duplicates(spec.joints, "joints", "joint")
    out += _duplicates(spec.muscles, "muscles", "muscle")
    out += _duplicates(spec.landmarks, "landmarks", "landmark")
    seen_dof: dict[str, tuple] = {}
    for ji, j in enumerate(spec.joints):
        for di, d in enumerate(j.dofs):
            if d.name in seen_dof:
                out.append((("joints", ji, "dofs", di, "name"), f"duplicate DoF name '{d.name}' (also in joint '{spec.joints[seen_dof[d.name][0]].name}')"))
            else:
                seen_dof[d.name] = (ji, di)

    bodies = {b.name: b for b in spec.bodies}
    body_names = list(bodies)
    n_before_tree = len(out)
    for i, b in enumerate(spec.bodies):
        if b.name == GROUND:
            out.append((("bodies", i, "name"), "'ground' is reserved for the world frame"))
        if b.parent != GROUND and b.parent not in bodies:
            out.append((("bodies", i, "parent"), suggest(b.parent, [GROUND] + body_names, "body")))
        if b.parent == b.name:
            out.append((("bodies", i, "parent"), f"body '{b.name}' cannot be its own parent"))

    # cycles in the parent chain: report each cycle once, at its first body
    in_cycle: set[str] = set()
    for i, b in enumerate(spec.bodies):
        seen = [b.name]
        cur = b.parent
        while cur in bodies and cur != GROUND and cur not in in_cycle:
            if cur in seen:
                if cur == b.name:
                    in_cycle.update(seen)
                    out.append((("bodies", i, "parent"), "cycle in the body tree: " + " -> ".join(seen + [cur])))
                break
            seen.append(cur)
            cur = bodies[cur].parent
    tree_ok = len(out) == n_before_tree

    joint_of: dict[str, int] = {}
    for ji, j in enumerate(spec.joints):
        for side in ("parent", "child"):
            n = getattr(j, side)
            if n not in bodies and not (side == "parent" and n == GROUND):
                out.append((("joints", ji, side), suggest(n, ([GROUND] if side == "parent" else []) + body_names, "body")))
        if j.child in bodies:
            b = bodies[j.child]
            if j.child in joint_of:
                other = spec.joints[joint_of[j.child]]
                out.append((("joints", ji, "child"), f"body '{j.child}' has two parents: joint '{other.name}' ({other.parent}) and joint '{j.name}' ({j.parent})"))
            else:
                joint_of[j.child] = ji
            if j.parent != b.parent and (j.parent in bodies or j.parent == GROUND):
                out.append((("joints", ji, "parent"), f"body '{j.child}' has two parents: its 'parent' is '{b.parent}' but joint '{j.name}' connects it to '{j.parent}'"))
            if b.frame is not None:
                bi = body_names.index(j.child)
                out.append((("bodies", bi, "frame"), f"body '{j.child}' is placed by joint '{j.name}' (parent_frame/child_frame); remove its 'frame'"))
        if j.child == j.parent:
            out.append((("joints", ji, "child"), "a joint cannot connect a body to itself"))

    def ancestors(name: str) -> list[str]:
        chain, cur = [], name
        while cur in bodies and cur not in chain:
            chain.append(cur)
            cur = bodies[cur].parent
        return chain

    moving = {spec.joints[ji].child for ji in joint_of.values()}

    dof_names = list(seen_dof)
    for mi, m in enumerate(spec.muscles):
        ok = True
        for pi, p in enumerate(m.path):
            if p.body not in bodies:
                out.append((("muscles", mi, "path", pi, "body"), suggest(p.body, body_names, "body")))
                ok = False
        if len(m.path) < 2:
            out.append((("muscles", mi, "path"), f"a muscle path needs at least 2 points, got {len(m.path)}"))
            ok = False
        if ok and tree_ok:
            on = [p.body for p in m.path]
            if len(set(on)) == 1:
                out.append((("muscles", mi, "path"), f"all path points are on body '{on[0]}': the muscle spans no joint"))
            else:
                for pi in range(1, len(on)):
                    a, b = on[pi - 1], on[pi]
                    if a != b and a not in ancestors(b) and b not in ancestors(a):
                        out.append((("muscles", mi, "path", pi, "body"),
                                    f"path bodies are not a connected chain: '{a}' and '{b}' are on different branches of the body tree"))
                        break
                else:
                    # the bodies strictly between the path's extreme bodies must include a moving one
                    chains = [set(ancestors(x)) for x in on]
                    common = set.intersection(*chains)
                    spanned = set.union(*chains) - common
                    if not spanned & moving:
                        out.append((("muscles", mi, "path"), "the path spans no degree of freedom (only welded bodies in between)"))
        for ai, a in enumerate(m.actions):
            if a.dof not in seen_dof:
                out.append((("muscles", mi, "actions", ai, "dof"), suggest(a.dof, dof_names, "DoF")))
    for li, lm in enumerate(spec.landmarks):
        if lm.body not in bodies:
            out.append((("landmarks", li, "body"), suggest(lm.body, body_names, "body")))
    if spec.mirror is not None:
        for ri, (a, b) in enumerate(spec.mirror.rename):
            if not a:
                out.append((("mirror", "rename", ri), "the text to replace must not be empty"))
    return out
