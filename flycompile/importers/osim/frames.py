"""The model's components by path (bodies, joints, offset frames) and frames resolved by OpenSim's socket-path rules.

A frame is reduced to (base body or 'ground', its pose in that body);
PhysicalOffsetFrames in joints, bodies or the model may chain.
"""

from __future__ import annotations

from flycompile.importers.osim.document import objects, resolve
from flycompile.importers.osim.errors import tag
from flycompile.importers.osim.poses import Pose, compose


class Components:
    """Every named component by absolute path, the Bodies by name and the Joints in JointSet order."""

    def __init__(self, doc, model):
        self.doc = doc
        d = doc
        m = model
        self.comps: dict[str, object] = {}
        ground = m.find("Ground")
        self.comps["/ground"] = ground if ground is not None else m
        self.bodies: dict[str, object] = {}
        for b in objects(m.find("BodySet")):
            if tag(b) != "Body":
                raise d.err(f"unsupported body type <{tag(b)}> (supported: Body)", b)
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
        for j in objects(m.find("JointSet")):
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

    def lookup(self, owner: str, ref: str, el) -> str:
        """The absolute path of the frame a socket of ``owner`` names."""
        if not ref:
            raise self.doc.err("empty frame reference (socket)", el)
        p = resolve(owner, ref)
        if p in self.comps:
            return p
        last = ref.strip().rstrip("/").split("/")[-1]
        # files converted from OpenSim 3 sometimes name a body or ground bare
        if last == "ground":
            return "/ground"
        if last in self.bodies:
            return f"/bodyset/{last}"
        raise self.doc.err(f"frame '{ref}' not found (resolved to '{p}')", el)

    def frame(self, path: str, _seen=()) -> tuple[str, Pose]:
        """(base body or 'ground', pose of the frame in that body) of a frame path."""
        if path == "/ground":
            return "ground", Pose()
        if path.startswith("/bodyset/") and path.count("/") == 2:
            return path.split("/")[-1], Pose()
        el = self.comps[path]
        t = tag(el)
        if t != "PhysicalOffsetFrame":
            raise self.doc.err(f"<{t}> used as a frame; only Ground, Body and PhysicalOffsetFrame are supported", el)
        if path in _seen:
            raise self.doc.err("PhysicalOffsetFrame cycle: " + " -> ".join(_seen + (path,)), el)
        d = self.doc
        parent_ref = d.text(el, "socket_parent")
        parent = self.lookup(path, parent_ref, el)
        body, base = self.frame(parent, _seen + (path,))
        own = Pose(d.floats(el, "translation", 3, (0.0, 0.0, 0.0)), d.floats(el, "orientation", 3, (0.0, 0.0, 0.0)))
        return body, compose(base, own)

    def socket_frame(self, owner: str, ref: str, el) -> tuple[str, Pose]:
        """:meth:`frame` of the frame a socket names."""
        return self.frame(self.lookup(owner, ref, el))
