"""A backend conformance suite: the backend contract of docs/plugins.md as checks any backend plugin can run.

Each ``check_*`` function takes the backend (an instance, as the registry makes it), a lowered ``Model`` and an
empty scratch folder, and raises ``AssertionError`` saying what the backend does wrong.  :data:`CHECKS` lists them;
:func:`run_conformance` runs them all and returns their names.  For pytest, subclass :class:`BackendConformance`
and name the registered backend::

    from backend_conformance import BackendConformance

    class TestMyBackend(BackendConformance):
        backend_name = "mybackend"          # its flycompile.backends entry-point name

The subclass may override the ``conformance_model`` fixture (default: ``specs/tiny/two_link.yaml`` when the
project's specs are at hand, else the bundled foreleg).  What is checked:

* the registry gives an instance whose ``name`` is the entry-point name and whose ``suffix`` starts with a dot;
* ``compile`` returns an ``Artifact`` of relative ``/``-separated names -> bytes whose ``main`` is one of the
  files and is named ``<model.name><suffix>``; after ``Artifact.write`` the main file exists;
* ``compile`` writes nothing (no file appears or changes in the working folder, the scratch folder, the spec's
  folder or a mesh's folder);
* two compiles, by two instances, give the same bytes; settings in ``CompileOptions.extra`` that the backend
  does not document (another backend's) change nothing;
* a mesh is copied as bytes under ``CompileOptions.mesh_dir``; a missing mesh file raises ``FlycompileError``
  (an input error, exit 1) naming the file;
* ``check(path)``, when the backend has its own, returns a one-line report on the written main file;
* documented options (``Backend.options``, if any) are ``flycompile.plugins.Option`` s with a help text and, with
  a fixed set of choices, a default among them.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path, PurePosixPath

import pytest

from flycompile import load_model, plugins
from flycompile.errors import FlycompileError
from flycompile.model import MeshRef
from flycompile.plugins import Artifact, Backend, CompileOptions, Option

# one triangle, a valid ASCII STL: engines that read the copied mesh accept it
TRIANGLE_STL = b"solid tri\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 0 1 0\n" \
               b"  endloop\n endfacet\nendsolid tri\n"


def default_model():
    """A small Model to check a backend with: the project's two-link leg if its specs are here, else the bundled foreleg."""
    from flycompile.paths import SPECS, default_spec

    tiny = SPECS / "tiny" / "two_link.yaml"
    return load_model(tiny if tiny.is_file() else default_spec())


def with_mesh(model, file: Path, body_index: int = 0):
    """`model` with a single mesh `file` on its `body_index`-th body (other bodies unchanged)."""
    bodies = list(model.bodies)
    bodies[body_index] = dataclasses.replace(bodies[body_index], meshes=(MeshRef(file=str(file)),))
    return dataclasses.replace(model, bodies=tuple(bodies))


def _snapshot(folders) -> dict:
    """{path: (size, mtime_ns)} of every file below `folders` (missing folders are empty)."""
    out = {}
    for folder in folders:
        folder = Path(folder)
        if not folder.is_dir():
            continue
        for root, _dirs, files in os.walk(folder):
            for f in files:
                p = Path(root) / f
                st = p.stat()
                out[p] = (st.st_size, st.st_mtime_ns)
    return out


def _compile(backend, model, options=None) -> Artifact:
    art = backend.compile(model, options if options is not None else CompileOptions())
    assert isinstance(art, Artifact), f"{backend.name}: compile returned {type(art).__name__}, not an Artifact"
    return art


# ----------------------------------------------------------------------------- the checks


def check_name_and_suffix(backend, model, tmp: Path) -> None:
    name, suffix = getattr(backend, "name", None), getattr(backend, "suffix", None)
    assert isinstance(name, str) and name and name == name.strip() and " " not in name, f"bad backend name {name!r}"
    assert isinstance(suffix, str) and suffix.startswith(".") and len(suffix) > 1, f"{name}: bad suffix {suffix!r}"
    if name in plugins.available("backend"):
        assert isinstance(backend, plugins.load("backend", name)), (
            f"{name}: the entry point of that name loads {plugins.load('backend', name)}, not {type(backend)}")
    art = _compile(backend, model)
    assert art.main == f"{model.name}{suffix}", f"{name}: main file {art.main!r}, expected '{model.name}{suffix}'"
    assert PurePosixPath(art.main).suffix == suffix


def check_artifact(backend, model, tmp: Path) -> None:
    art = _compile(backend, model)
    assert art.main in art.files, f"{backend.name}: main {art.main!r} is not among the files {sorted(art.files)}"
    for fname, data in art.files.items():
        assert isinstance(fname, str) and isinstance(data, bytes), f"{backend.name}: {fname!r} -> {type(data)}"
        p = PurePosixPath(fname)
        assert "\\" not in fname and not p.is_absolute() and ".." not in p.parts, (
            f"{backend.name}: file name {fname!r} is not relative and '/'-separated")
    written = art.write(tmp / "out")
    assert written[0] == tmp / "out" / art.main and written[0].is_file(), f"{backend.name}: main file not written"
    assert written[0].read_bytes() == art.files[art.main]


def check_writes_nothing(backend, model, tmp: Path) -> None:
    work = tmp / "cwd"
    work.mkdir()
    folders = [work, tmp]
    if model.source:
        folders.append(Path(model.source).parent)
    folders += sorted({str(Path(m.file).parent) for b in model.bodies for m in b.meshes})
    before = _snapshot(folders)
    old = os.getcwd()
    os.chdir(work)
    try:
        _compile(backend, model)
    finally:
        os.chdir(old)
    after = _snapshot(folders)
    changed = sorted(str(p) for p in set(before) | set(after) if before.get(p) != after.get(p))
    assert not changed, f"{backend.name}: compile wrote files itself (the caller writes the Artifact): {changed}"


def check_deterministic(backend, model, tmp: Path) -> None:
    a = _compile(backend, model)
    b = _compile(type(backend)(), model)
    assert list(a.files) == list(b.files), f"{backend.name}: file lists differ between two compiles"
    diff = [n for n in a.files if a.files[n] != b.files[n]]
    assert not diff, f"{backend.name}: two compiles of the same model gave different bytes in {diff}"
    assert a.main == b.main


def check_ignores_unknown_options(backend, model, tmp: Path) -> None:
    documented = set(getattr(backend, "options", {}) or {})
    key = "conformance_unknown_setting"
    assert key not in documented
    plain = _compile(backend, model)
    other = _compile(backend, model, CompileOptions(extra={key: [1, "x"]}))
    assert other.files == plain.files, f"{backend.name}: a setting it does not document changed its output"


def check_copies_meshes(backend, model, tmp: Path) -> None:
    mesh = tmp / "meshsrc" / "conformance_tri.stl"
    mesh.parent.mkdir()
    mesh.write_bytes(TRIANGLE_STL)
    art = _compile(backend, with_mesh(model, mesh), CompileOptions(mesh_dir="geometry"))
    copies = [n for n, data in art.files.items() if data == TRIANGLE_STL]
    assert copies, f"{backend.name}: the mesh's bytes are not in the Artifact (files: {sorted(art.files)})"
    assert all(n.startswith("geometry/") for n in copies), f"{backend.name}: mesh not under mesh_dir: {copies}"


def check_missing_mesh_is_an_input_error(backend, model, tmp: Path) -> None:
    missing = tmp / "no_such_mesh.stl"
    try:
        backend.compile(with_mesh(model, missing), CompileOptions())
    except FlycompileError as e:
        assert missing.name in str(e), f"{backend.name}: the error does not name the missing file: {e}"
    except Exception as e:  # noqa: BLE001 - the point: any other exception is reported to users as a bug
        raise AssertionError(f"{backend.name}: a missing mesh raised {type(e).__name__} ({e}), not FlycompileError "
                             "(the command line reports it as an internal error, exit 3)") from None
    else:
        raise AssertionError(f"{backend.name}: compiled a model whose mesh file does not exist")


def check_check(backend, model, tmp: Path) -> None:
    if type(backend).check is Backend.check or not callable(getattr(backend, "check", None)):
        return  # optional: nothing to check
    main = _compile(backend, model).write(tmp / "checked")[0]
    report = backend.check(main)
    assert isinstance(report, str) and report.strip() and "\n" not in report.strip(), (
        f"{backend.name}: check() should return a one-line report, got {report!r}")


def check_documented_options(backend, model, tmp: Path) -> None:
    for key, opt in (getattr(backend, "options", {}) or {}).items():
        assert isinstance(key, str) and isinstance(opt, Option), f"{backend.name}: option {key!r} is not an Option"
        assert opt.help.strip(), f"{backend.name}: option {key!r} has no help text"
        if opt.choices is not None:
            assert opt.default in opt.choices, f"{backend.name}: option {key!r}: default {opt.default!r} not a choice"


CHECKS = (check_name_and_suffix, check_artifact, check_writes_nothing, check_deterministic,
          check_ignores_unknown_options, check_copies_meshes, check_missing_mesh_is_an_input_error, check_check,
          check_documented_options)


def run_conformance(backend, model, tmp: Path) -> list[str]:
    """Run every check on `backend` (each in its own subfolder of `tmp`); the names of the checks run."""
    done = []
    for check in CHECKS:
        sub = Path(tmp) / check.__name__
        sub.mkdir(parents=True)
        check(backend, model, sub)
        done.append(check.__name__)
    return done


class BackendConformance:
    """pytest mixin: every check of this module on the backend registered as ``backend_name``."""

    backend_name: str = ""

    @pytest.fixture(scope="class")
    def conformance_model(self):
        return default_model()

    @pytest.fixture
    def backend(self):
        return plugins.backend(self.backend_name)

    @pytest.mark.parametrize("check", CHECKS, ids=[c.__name__.removeprefix("check_") for c in CHECKS])
    def test_conformance(self, check, backend, conformance_model, tmp_path):
        check(backend, conformance_model, tmp_path)
