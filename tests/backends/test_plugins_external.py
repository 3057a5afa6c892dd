"""Outside plugins: tests/plugin_pkg is a separate distribution that adds a third backend (``jsondump``) and a third
experiment (``legstats``) through entry points, using only flycompile's public API (docs/plugins.md).

It is installed for real (``pip install --no-index --no-deps --no-build-isolation --target DIR``, a wheel built by
setuptools from its own pyproject.toml; no network), into a temporary folder that only the ``flycompile``
subprocesses of this module see (PYTHONPATH), so the test environment itself is not changed.  Then the command line
must list the plugins, compile the tiny spec with the third backend (also as part of ``--target all``), check the
output, and run the third experiment; a name clash between two installed plugins is a clean error.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flycompile
from flycompile.model.kinematics import body_transforms, path_length, point_world

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "tests" / "plugin_pkg"
TINY = ROOT / "specs" / "tiny" / "two_link.yaml"
DOCS = ROOT / "docs" / "plugins.md"


@pytest.fixture(scope="module")
def site(example_plugin_site) -> Path:
    """The plugin distribution installed into a fresh folder (conftest.py: built from a copy, the source tree stays clean)."""
    return example_plugin_site


def run(paths, *args, cwd):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(p) for p in paths] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env.pop("FLYCOMPILE_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "flycompile.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=300, check=False)


def test_list_shows_the_outside_backend_and_experiment(site, tmp_path):
    r = run([site], "list", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = [ln.split() for ln in r.stdout.splitlines()]
    assert ["jsondump", "flycompile_example_plugin.backend:JsonBackend"] in lines
    assert ["legstats", "flycompile_example_plugin.experiment:LegStats"] in lines
    assert ["mjcf", "flycompile_mjcf:MjcfBackend"] in lines and ["momentarms", "flycompile.experiments.momentarms:MomentArms"] in lines


def test_compile_and_check_with_the_third_backend(site, tmp_path):
    r = run([site], TINY, "--target", "jsondump", "-o", tmp_path / "out", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    path = tmp_path / "out" / "two_link.json"
    doc = json.loads(path.read_text())
    model = flycompile.load_model(TINY)  # in this process, without the plugin
    assert doc["dof_names"] == list(model.dof_names) and doc["muscle_names"] == list(model.muscle_names)
    m = doc["model"]
    assert [b["mass"] for b in m["bodies"]] == [b.mass for b in model.bodies]
    assert [mu["max_isometric_force"] for mu in m["muscles"]] == [mu.max_isometric_force for mu in model.muscles]
    assert m["gravity"] == list(model.gravity)
    r = run([site], "check", path, cwd=tmp_path)
    assert r.returncode == 0 and "4 bodies, 3 DoFs, 3 muscles" in r.stdout, r.stderr
    doc["model"]["muscles"][0]["path"][0]["body"] = "nowhere"
    path.write_text(json.dumps(doc))
    r = run([site], "check", path, cwd=tmp_path)
    assert r.returncode == 1 and "unknown bodies in hip_flexor" in r.stderr and "Traceback" not in r.stderr


def test_target_all_includes_the_third_backend(site, tmp_path):
    r = run([site], TINY, "--target", "all", "-o", tmp_path, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert {p.name for p in tmp_path.iterdir() if p.is_file()} >= {"two_link.json", "two_link.xml", "two_link.osim"}


def test_run_the_third_experiment(site, tmp_path):
    out = tmp_path / "res"
    r = run([site], "run", "legstats", TINY, "-o", out, "--seed", 3, "--set", "pose=mid", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rec = json.loads((out / "summary.json").read_text())
    assert rec["experiment"] == "legstats" and rec["seed"] == 3 and rec["config"] == {"pose": "mid", "digits": 6}
    res = rec["results"]
    model = flycompile.load_model(TINY)
    q = model.q_range().mean(axis=1)
    Ts = body_transforms(model, q)
    assert res["total_mass_g"] == pytest.approx(sum(b.mass for b in model.bodies), rel=1e-12)
    tip = point_world(Ts, "tip", (0, 0, 0))
    np.testing.assert_allclose(res["landmarks_mm"]["tip"], tip, atol=1e-6)
    for mu in model.muscles:
        assert res["muscle_lengths_mm"][mu.name] == pytest.approx(path_length(Ts, mu.path), abs=1e-6)
    assert (out / "landmarks.csv").read_text().splitlines()[1].startswith("tip,")


def test_an_unknown_setting_of_the_outside_experiment_is_a_clean_error(site, tmp_path):
    r = run([site], "run", "legstats", TINY, "-o", tmp_path / "r", "--set", "pos=mid", cwd=tmp_path)
    assert r.returncode == 1
    assert "unknown setting 'pos'. Valid settings: pose, digits" in r.stderr and "Traceback" not in r.stderr


def test_two_plugins_with_the_same_name_are_a_clean_error(site, tmp_path):
    """A bare dist-info folder is all importlib.metadata needs to see an entry point."""
    clash = tmp_path / "clash"
    info = clash / "clashing_plugin-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: clashing-plugin\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[flycompile.backends]\nmjcf = clashing_plugin:Other\n")
    for args in (["list"], [TINY, "--target", "mjcf", "-o", tmp_path / "o"]):
        r = run([site, clash], *args, cwd=tmp_path)
        assert r.returncode == 1, (args, r.stdout)
        assert "two backends named 'mjcf'" in r.stderr and "Traceback" not in r.stderr, r.stderr


def _flycompile_imports(tree) -> list[tuple[str, str]]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "flycompile":
            out += [(node.module, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            out += [(a.name, "") for a in node.names if a.name.split(".")[0] == "flycompile"]
    return out


def test_the_plugin_uses_only_documented_public_api():
    docs = DOCS.read_text()
    files = sorted((PKG / "flycompile_example_plugin").glob("*.py"))
    assert len(files) == 3
    seen = set()
    for f in files:
        tree = ast.parse(f.read_text(), filename=str(f))
        for module, name in _flycompile_imports(tree):
            seen.add(module)
            assert not any(p.startswith("_") for p in module.split(".")), f"{f.name}: private module {module}"
            assert not name.startswith("_") or name == "__version__", f"{f.name}: private name {module}.{name}"
            assert f"`{module}`" in docs, f"{f.name} imports {module}, which docs/plugins.md does not list as public"
        for node in ast.walk(tree):  # no reaching into private attributes of flycompile objects
            if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
                assert isinstance(node.value, ast.Name) and node.value.id == "self", f"{f.name}: uses .{node.attr}"
    assert {"flycompile.plugins", "flycompile.experiments.base"} <= seen
