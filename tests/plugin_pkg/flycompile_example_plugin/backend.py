"""The ``jsondump`` backend: writes the lowered Model as ``<model>.json`` (plus its meshes), and checks such a file.

A third backend for flycompile written outside the project: it subclasses ``flycompile.plugins.Backend``, returns
an ``Artifact`` (file name -> bytes, main file first) and never writes files itself (``Artifact.write`` does,
atomically).  The JSON holds every dataclass of the Model (``flycompile.model``) in the internal units (mm, g, s,
rad; forces uN), so other tools can read a compiled leg without flycompile.

Options read: ``CompileOptions.mesh_dir`` (folder of the copied meshes) and ``extra["indent"]`` (default 2).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from flycompile import __version__ as flycompile_version
from flycompile.errors import FlycompileError
from flycompile.plugins import Artifact, Backend, CompileOptions

FORMAT = "flycompile-model-json"


class JsonBackend(Backend):
    """Model -> ``<model.name>.json``."""

    name = "jsondump"
    suffix = ".json"

    def compile(self, model, options: CompileOptions | None = None) -> Artifact:
        options = options or CompileOptions()
        mesh_dir = options.mesh_dir.strip("/")
        files: dict[str, bytes] = {}
        renamed: dict[str, str] = {}
        for body in model.bodies:
            for mesh in body.meshes:
                if mesh.file not in renamed:
                    renamed[mesh.file] = f"{mesh_dir}/{Path(mesh.file).name}"
                    # MeshRef.read: the bytes, or a FlycompileError naming the body and the file
                    files[renamed[mesh.file]] = mesh.read(owner=f"body '{body.name}'")
        data = dataclasses.asdict(model)
        for body in data["bodies"]:  # meshes: relative to the main file, as the other backends write them
            for mesh in body["meshes"]:
                mesh["file"] = renamed[mesh["file"]]
        doc = {"format": FORMAT, "version": 1, "generator": f"flycompile {flycompile_version}",
               "dof_names": list(model.dof_names), "muscle_names": list(model.muscle_names), "model": data}
        indent = int((options.extra or {}).get("indent", 2))
        main = f"{model.name}{self.suffix}"
        return Artifact(files={main: (json.dumps(doc, indent=indent) + "\n").encode(), **files}, main=main)

    def check(self, path) -> str:
        """Read the file back and check its references (every joint and path-point body exists)."""
        path = Path(path)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as e:
            raise FlycompileError(f"{path}: not a readable JSON file: {e}") from None
        if doc.get("format") != FORMAT:
            raise FlycompileError(f"{path}: not a {FORMAT} file (format {doc.get('format')!r})")
        m = doc["model"]
        bodies = {b["name"] for b in m["bodies"]} | {"ground"}
        bad = [j["name"] for j in m["joints"] if j["parent"] not in bodies or j["child"] not in bodies]
        bad += [mu["name"] for mu in m["muscles"] for p in mu["path"] if p["body"] not in bodies]
        if bad:
            raise FlycompileError(f"{path}: references to unknown bodies in {', '.join(sorted(set(bad)))}")
        return (f"{path.name}: {FORMAT} v{doc['version']} OK — {len(m['bodies'])} bodies, "
                f"{len(doc['dof_names'])} DoFs, {len(doc['muscle_names'])} muscles")
