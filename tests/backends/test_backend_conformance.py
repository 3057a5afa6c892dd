"""The backend conformance suite (tests/backend_conformance.py) run on every backend we ship and on the example plugin.

``mjcf`` and ``osim`` are registered in this environment; ``jsondump`` (tests/plugin_pkg, an outside distribution)
is installed for real into a temporary folder, which is on ``sys.path`` only while its class runs, so the registry
finds it through its entry point exactly as it would after ``pip install``.  A backend that broke the contract
fails here: the last test feeds the suite deliberately broken backends.
"""

from __future__ import annotations

import sys

import pytest
from backend_conformance import (
    CHECKS,
    BackendConformance,
    check_missing_mesh_is_an_input_error,
    check_writes_nothing,
    default_model,
    run_conformance,
)

from flycompile.plugins import Artifact, Backend, CompileOptions


class TestMjcf(BackendConformance):
    backend_name = "mjcf"


class TestOsim(BackendConformance):
    backend_name = "osim"


class TestJsondump(BackendConformance):
    backend_name = "jsondump"

    @pytest.fixture(autouse=True, scope="class")
    def _installed(self, example_plugin_site):
        sys.path.insert(0, str(example_plugin_site))
        try:
            yield
        finally:
            sys.path.remove(str(example_plugin_site))
            for name in [m for m in sys.modules if m.startswith("flycompile_example_plugin")]:
                del sys.modules[name]


def test_run_conformance_runs_every_check(tmp_path):
    from flycompile_osim import OsimBackend

    assert run_conformance(OsimBackend(), default_model(), tmp_path) == [c.__name__ for c in CHECKS]


class _Leaky(Backend):
    """Writes its output itself and reads meshes with a bare OSError on failure: two contract violations."""

    name = "leaky"
    suffix = ".txt"

    def compile(self, model, options: CompileOptions | None = None) -> Artifact:
        from pathlib import Path

        data = b"".join(Path(m.file).read_bytes() for b in model.bodies for m in b.meshes)
        Path("leaky.txt").write_bytes(data)
        return Artifact(files={f"{model.name}.txt": data}, main=f"{model.name}.txt")


def test_the_suite_catches_a_backend_that_breaks_the_contract(tmp_path):
    model = default_model()
    (tmp_path / "a").mkdir()
    with pytest.raises(AssertionError, match="wrote files itself"):
        check_writes_nothing(_Leaky(), model, tmp_path / "a")
    (tmp_path / "b").mkdir()
    with pytest.raises(AssertionError, match="not FlycompileError"):
        check_missing_mesh_is_an_input_error(_Leaky(), model, tmp_path / "b")
