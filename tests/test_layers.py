"""The layer contracts of pyproject.toml ([tool.importlinter]) hold: layers import only downward, backends use
only the public API, flycompile imports no backend, and no package has an import cycle.

Run by hand with ``lint-imports`` from the repository root; it reads every import, including those inside
functions, so a lazy import cannot quietly add a cycle.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from _data import ROOT


def _lint(root: Path) -> subprocess.CompletedProcess:
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    return subprocess.run([exe, "--no-cache"], cwd=root, capture_output=True, text=True, timeout=300,
                          env={"PYTHONPATH": f"{root}{__import__('os').pathsep}{root / 'backends'}",
                               "PATH": __import__("os").environ.get("PATH", "")})


def test_the_layer_contracts_hold():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-2000:]
    assert "0 broken" in r.stdout


def test_an_upward_import_breaks_the_contract(tmp_path):
    """The check can fail: a copy of the package where the model layer imports the sim layer is refused."""
    for part in ("flycompile", "backends"):
        shutil.copytree(ROOT / part, tmp_path / part, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    ir = tmp_path / "flycompile" / "model" / "ir.py"
    ir.write_text(ir.read_text() + "\n\ndef _upward():\n    import flycompile.sim.dynamics  # noqa: F401\n")
    r = _lint(tmp_path)
    assert r.returncode != 0
    assert "flycompile.model is not allowed to import flycompile.sim" in r.stdout.replace("\n", " ")

