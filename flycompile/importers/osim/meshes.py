"""A body's attached Mesh geometry: mesh files found (beside the .osim, then in the mesh folders) and paths made relative."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

from flycompile.importers.osim.document import resolve
from flycompile.importers.osim.errors import tag
from flycompile.importers.osim.reading import Reading


def body_meshes(r: Reading, name: str, b) -> list[dict]:
    """The spec ``meshes`` of Body ``b`` (absolute paths); other geometry, or meshes on other frames, are warned."""
    d = r.doc
    meshes = []
    geoms = b.find("attached_geometry")
    for g in (geoms if geoms is not None else []):
        if not isinstance(g.tag, str):
            continue
        if tag(g) != "Mesh":
            r.warn(f"body '{name}': <{tag(g)}> geometry '{g.get('name')}' not imported (only Mesh)")
            continue
        sock = d.text(g, "socket_frame", "..")
        if resolve(f"/bodyset/{name}/{g.get('name')}", sock) != f"/bodyset/{name}":
            r.warn(f"body '{name}': mesh '{g.get('name')}' is attached to frame '{sock}', not the body; not imported")
            continue
        f = mesh_file(r, d.text(g, "mesh_file"), name)
        if f is None:
            continue
        meshes.append({"file": f, "scale": list(d.floats(g, "scale_factors", 3, (1.0, 1.0, 1.0)))})
    return meshes


def mesh_file(r: Reading, mesh: str, body: str) -> Optional[str]:
    """The absolute path of a <mesh_file>, or None (warned) when it is in none of the places looked in."""
    if not mesh:
        return None
    p = Path(mesh)
    cand = [p] if p.is_absolute() else [r.doc.path.parent / p]
    cand += [Path(s) / p.name for s in r.mesh_search]
    for c in cand:
        if c.is_file():
            return str(Path(os.path.abspath(c)))
    r.warn(f"body '{body}': mesh file '{mesh}' not found (looked in: {', '.join(str(c.parent) for c in cand)}); not imported")
    return None


def relative_meshes(data: dict, base_dir: str | Path) -> dict:
    """Rewrite every mesh path relative to base_dir (where the spec file will live), with '/' separators."""
    base = os.path.abspath(base_dir)
    for b in data.get("bodies", []):
        for mesh in b.get("meshes", []):
            mesh["file"] = Path(os.path.relpath(os.path.abspath(mesh["file"]), base)).as_posix()
    return data
