"""A Body → spec body: mass, mass_center, inertia [Ixx Iyy Izz Ixy Ixz Iyz] (the file's numbers) and its meshes."""

from __future__ import annotations

from flycompile.importers.osim.meshes import body_meshes
from flycompile.importers.osim.reading import Reading


def body(r: Reading, name: str, b) -> dict:
    """The spec body of Body ``b`` (``parent`` left None: the joint tree sets it)."""
    d = r.doc
    mass = d.num(b, "mass")
    out = {"name": name, "parent": None,
           "mass": mass,
           "com": list(d.floats(b, "mass_center", 3, (0.0, 0.0, 0.0))),
           "inertia": list(d.floats(b, "inertia", 6, (0.0,) * 6))}
    meshes = body_meshes(r, name, b)
    if meshes:
        out["meshes"] = meshes
    out["provenance"] = {"kind": "literature", "source": r.src}
    return out
