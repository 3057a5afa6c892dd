"""Mesh files: found once, when a spec is lowered, and read by the backends through ``MeshRef.read``.

A spec names its meshes relative to the file that wrote them (``flycompile.spec.load`` makes those paths
absolute while composing files).  Lowering calls :func:`check_meshes`, so a missing or
unreadable file is an input error there, naming the spec element (body and mesh number) and the file,
the same for ``flycompile validate`` and every ``--target``.  Backends then copy the bytes with
:meth:`flycompile.model.MeshRef.read`, which raises a :class:`~flycompile.errors.FlycompileError` (not a
bare ``OSError``) if a file has gone since, or if a Model was built by hand with a wrong path.
"""

from __future__ import annotations

from pathlib import Path

from flycompile.errors import FlycompileError, Problem, SpecError

__all__ = ["mesh_problem", "check_meshes", "read_mesh"]


def mesh_problem(file: str) -> str | None:
    """Why the mesh `file` (an absolute path) cannot be used, or None if it is a readable file."""
    p = Path(file)
    if not p.is_absolute():  # spec paths are made absolute on loading; a hand-built Model may not be
        return f"mesh file is not an absolute path: {file}"
    if p.is_dir():
        return f"mesh file is a folder: {file}"
    if not p.is_file():
        return f"mesh file not found: {file}"
    return None


def check_meshes(spec, *, where=None) -> None:
    """Find every mesh of the (validated, composed) `spec`; a SpecError lists each missing one with its element and position.

    ``where(path) -> Location | None`` gives a spec path's file:line (``LoadedSpec.where``), when known.
    """
    problems = []
    for i, body in enumerate(spec.bodies):
        for k, mesh in enumerate(body.meshes):
            reason = mesh_problem(mesh.file)
            if reason is not None:
                path = ("bodies", i, "meshes", k, "file")
                problems.append(Problem(path, f"body '{body.name}', mesh {k + 1}: {reason}",
                                        where(path) if where is not None else None))
    if problems:
        raise SpecError(problems)


def read_mesh(file: str, *, owner: str = "") -> bytes:
    """The bytes of the mesh `file`; a FlycompileError naming `owner` (e.g. "body 'Femur'") and the file if unreadable."""
    try:
        return Path(file).read_bytes()
    except OSError as e:
        where = f"{owner}: " if owner else ""
        raise FlycompileError(f"{where}mesh file cannot be read ({e.strerror or type(e).__name__}): {file}") from None
