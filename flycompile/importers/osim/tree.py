"""The joint tree: one parent joint per body (no loops, no free bodies), bodies in depth-first order from ground,
and the ``keep`` selection (matching bodies and their ancestors)."""

from __future__ import annotations

import re
from typing import Optional

from flycompile.errors import FlycompileError


def joints_by_child(doc, joints: list[dict], bodies: dict) -> dict[str, dict]:
    """Each body's joint (read by :func:`flycompile.importers.osim.joints.joint`); a body with none or two is an error."""
    by_child: dict[str, dict] = {}
    for jd in joints:
        if jd["child"] in by_child:
            other = by_child[jd["child"]]
            raise doc.err(f"body '{jd['child']}' is the child of two joints ('{other['name']}' and '{jd['name']}'); "
                          "kinematic loops are not supported", jd["el"])
        by_child[jd["child"]] = jd
    for b in bodies:
        if b not in by_child:
            raise doc.err(f"body '{b}' has no joint (OpenSim would give it a free joint, which flycompile does not support)",
                          bodies[b])
    return by_child


def tree_order(doc, model, bodies: dict, by_child: dict) -> list[str]:
    """The bodies depth first from ground, children in BodySet order; a cycle or a body off the tree is an error."""
    children: dict[str, list[str]] = {}
    for b in bodies:
        children.setdefault(by_child[b]["parent"], []).append(b)
    order: list[str] = []

    def visit(n, stack=()):
        for c in children.get(n, []):
            if c in stack:
                raise doc.err("cycle in the joint tree: " + " -> ".join(stack + (c,)), by_child[c]["el"])
            order.append(c)
            visit(c, stack + (c,))

    visit("ground")
    if len(order) != len(bodies):
        missing = [b for b in bodies if b not in order]
        raise doc.err(f"bodies not connected to ground: {', '.join(missing)}", model)
    return order


def keep_bodies(order: list[str], by_child: dict, keep: Optional[str]) -> list[str]:
    """The bodies of ``order`` that match the regular expression ``keep`` (re.search), and their ancestors."""
    if keep is None:
        return order
    try:
        rx = re.compile(keep)
    except re.error as e:
        raise FlycompileError(f"keep: invalid regular expression {keep!r}: {e}") from None
    hits = [b for b in order if rx.search(b)]
    if not hits:
        raise FlycompileError(f"keep {keep!r} matches no body. Bodies: {', '.join(order)}")
    kept = set()
    for b in hits:
        cur = b
        while cur != "ground" and cur not in kept:
            kept.add(cur)
            cur = by_child[cur]["parent"]
    return [b for b in order if b in kept]
