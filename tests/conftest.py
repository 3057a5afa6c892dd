"""Fixtures shared by several test modules (each compiled once per worker)."""

from __future__ import annotations

import pytest
from _data import ROOT

FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"


@pytest.fixture(scope="session")
def foreleg_core():
    """The bundled foreleg and its MJCF compiled for `core` actuation: (Model, MjModel)."""
    from flycompile import load_model
    from flycompile.sim.actuation import compile_for

    model = load_model(FORELEG)
    return model, compile_for(model, "core")


@pytest.fixture(scope="session")
def example_plugin_site(tmp_path_factory):
    """tests/plugin_pkg installed for real into a fresh folder (``pip install --no-index --no-deps
    --no-build-isolation --target``, from a copy so the source tree stays clean); the folder, for PYTHONPATH or
    sys.path."""
    import shutil
    import subprocess
    import sys

    if shutil.which("pip") is None and subprocess.run([sys.executable, "-m", "pip", "--version"],
                                                      capture_output=True, check=False).returncode != 0:
        pytest.skip("pip is not available")
    tmp = tmp_path_factory.mktemp("plugin")
    src = tmp / "src"
    shutil.copytree(ROOT / "tests" / "plugin_pkg", src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    target = tmp / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-index", "--no-deps",
                        "--no-build-isolation", "--target", str(target), str(src)],
                       capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, f"pip could not install tests/plugin_pkg:\n{r.stdout}\n{r.stderr}"
    assert list(target.glob("flycompile_example_plugin-*.dist-info/entry_points.txt"))
    return target
