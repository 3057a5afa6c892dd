"""Bad input: every kind of invalid spec gets file:line:column, the field path, what is wrong and the valid choices.

Each test mutates the tiny spec, writes it, and checks the message through the CLI
(exit code 1, no traceback) or through `load_spec`.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
import yaml

from flycompile import load_spec
from flycompile.cli import main
from flycompile.errors import SpecError

TINY = Path(__file__).resolve().parents[2] / "specs" / "tiny" / "two_link.yaml"
BASE = yaml.safe_load(TINY.read_text())


def write(tmp_path: Path, mutate=None, name="spec.yaml", data=None) -> tuple[Path, str]:
    d = copy.deepcopy(BASE if data is None else data)
    if mutate:
        mutate(d)
    text = yaml.safe_dump(d, sort_keys=False)
    p = tmp_path / name
    p.write_text(text)
    return p, text


def line_of(text: str, needle: str, nth: int = 0) -> int:
    hits = [i + 1 for i, line in enumerate(text.splitlines()) if needle in line]
    assert hits, f"{needle!r} not in the spec text"
    return hits[nth]


def problems(path: Path) -> list[str]:
    with pytest.raises(SpecError) as e:
        load_spec(path)
    return [str(p) for p in e.value.problems]


def one(path: Path) -> str:
    ps = problems(path)
    assert len(ps) == 1, ps
    return ps[0]


def loc(path: Path, line: int) -> str:
    return f"{path}:{line}:"


def test_cli_reports_invalid_spec_without_traceback(tmp_path, capsys):
    p, text = write(tmp_path, lambda d: d["muscles"][0]["path"][1].update(body="uper"))
    assert main(["validate", str(p)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert f"{p}:{line_of(text, 'body: uper')}:" in err
    assert "muscles[0].path[1].body: unknown body 'uper'. Did you mean 'upper'?" in err
    assert "Valid bodies: base, upper, lower, tip" in err


def test_usage_error_exits_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["validate", "a.yaml", "--bogus"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main([str(TINY), "--target", "mjcx"])
    assert e.value.code == 2
    assert "Available: mjcf, osim, all" in capsys.readouterr().err


def test_yaml_syntax_error(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("name: x\nunits: {length: mm\nbodies: []\n")
    msg = one(p)
    assert msg.startswith(f"{p}:3:") and "YAML syntax error" in msg


def test_unknown_key_suggests_close_match(tmp_path):
    p, text = write(tmp_path, lambda d: d["bodies"][1].update(masss=1.0))
    msg = one(p)
    assert msg.startswith(loc(p, line_of(text, "masss")))
    assert "bodies[1].masss: unknown key 'masss'. Did you mean 'mass'?" in msg
    assert "Valid keys: name, parent, mass, com, inertia" in msg


def test_missing_field(tmp_path):
    p, text = write(tmp_path, lambda d: d["bodies"][1].pop("mass"))
    msg = one(p)
    assert "bodies[1].mass: missing required field 'mass'" in msg
    assert msg.startswith(loc(p, line_of(text, "name: upper")))


def test_wrong_type(tmp_path):
    p, text = write(tmp_path, lambda d: d["bodies"][1].update(mass="heavy"))
    msg = one(p)
    assert msg.startswith(loc(p, line_of(text, "heavy")))
    assert "bodies[1].mass" in msg and "valid number" in msg and "'heavy'" in msg


def test_wrong_vector_length(tmp_path):
    p, _ = write(tmp_path, lambda d: d["bodies"][1].update(com=[0.0, 1.0]))
    assert "bodies[1].com[2]: expected more items" in one(p)
    p, _ = write(tmp_path, lambda d: d["bodies"][1].update(com=[0.0, 1.0, 2.0, 3.0]))
    msg = one(p)
    assert "bodies[1].com" in msg and "wrong length" in msg


def test_unknown_dof_reference(tmp_path):
    p, text = write(tmp_path, lambda d: d["muscles"][0]["actions"][0].update(dof="hip_pich"))
    msg = one(p)
    assert msg.startswith(loc(p, line_of(text, "hip_pich")))
    assert "unknown DoF 'hip_pich'. Did you mean 'hip_pitch'? Valid DoFs: hip_pitch, hip_roll, knee_pitch" in msg


def test_unknown_parent_body(tmp_path):
    p, _ = write(tmp_path, lambda d: d["bodies"][2].update(parent="uper"))
    msg = " ".join(problems(p))
    assert "bodies[2].parent: unknown body 'uper'. Did you mean 'upper'?" in msg and "ground" in msg


def test_duplicate_names(tmp_path):
    p, text = write(tmp_path, lambda d: d["muscles"][1].update(name="hip_flexor"))
    msg = one(p)
    assert msg.startswith(loc(p, line_of(text, "name: hip_flexor", nth=1)))
    assert "muscles[1].name: duplicate muscle name 'hip_flexor' (first defined at muscles[0])" in msg
    p, _ = write(tmp_path, lambda d: d["joints"][1]["dofs"][0].update(name="hip_pitch"))
    assert "joints[1].dofs[0].name: duplicate DoF name 'hip_pitch' (also in joint 'hip')" in problems(p)[0]


def test_body_with_two_parents(tmp_path):
    def two_joints(d):
        j = copy.deepcopy(d["joints"][1])
        j["name"] = "knee2"
        for k, dof in enumerate(j["dofs"]):
            dof["name"] = f"knee2_{k}"
        d["joints"].append(j)

    p, _ = write(tmp_path, two_joints)
    assert "body 'lower' has two parents: joint 'knee' (upper) and joint 'knee2' (upper)" in one(p)
    p, _ = write(tmp_path, lambda d: d["joints"][1].update(parent="base"))
    assert "body 'lower' has two parents: its 'parent' is 'upper' but joint 'knee' connects it to 'base'" in " ".join(problems(p))


def test_cycle_in_body_tree(tmp_path):
    p, _ = write(tmp_path, lambda d: d["bodies"][0].update(parent="tip"))
    assert "bodies[0].parent: cycle in the body tree: base -> tip -> lower -> upper -> base" in one(p)


def test_zero_axis(tmp_path):
    p, text = write(tmp_path, lambda d: d["joints"][0]["dofs"][0].update(axis=[0, 0, 0]))
    assert "joints[0].dofs[0].axis: axis must be non-zero" in one(p)


def test_range_min_not_below_max(tmp_path):
    p, _ = write(tmp_path, lambda d: d["joints"][0]["dofs"][0].update(range=[60, -60]))
    assert "joints[0].dofs[0].range: range min must be < max, got [60.0, -60.0]" in one(p)


def test_default_outside_range(tmp_path):
    p, _ = write(tmp_path, lambda d: d["joints"][0]["dofs"][0].update(default=99))
    assert "joints[0].dofs[0].default: default 99.0 is outside range [-60.0, 60.0]" in one(p)


@pytest.mark.parametrize("field,value,shown", [
    ("optimal_fiber_length", 0.0, "0.0"),
    ("tendon_slack_length", -0.1, "-0.1"),
    ("max_isometric_force", float("nan"), "nan"),
    ("max_contraction_velocity", float("inf"), "inf"),
])
def test_bad_physiological_values(tmp_path, field, value, shown):
    p, _ = write(tmp_path, lambda d: d["muscles"][0].update({field: value}))
    assert f"muscles[0].{field}: must be a finite number > 0, got {shown}" in one(p)


def test_negative_passive_property(tmp_path):
    p, _ = write(tmp_path, lambda d: d["joints"][0]["dofs"][0].update(damping=-1))
    assert "joints[0].dofs[0].damping: must be a finite number >= 0, got -1" in one(p)


def test_path_needs_two_points(tmp_path):
    p, _ = write(tmp_path, lambda d: d["muscles"][0].update(path=d["muscles"][0]["path"][:1]))
    assert "muscles[0].path: a muscle path needs at least 2 points, got 1" in one(p)


def test_path_all_on_one_body(tmp_path):
    p, _ = write(tmp_path, lambda d: d["muscles"][0]["path"][1].update(body="base"))
    assert "muscles[0].path: all path points are on body 'base': the muscle spans no joint" in one(p)


def test_path_bodies_not_a_chain(tmp_path):
    def branch(d):
        d["bodies"].append({"name": "side", "parent": "base", "mass": 1e-6, "inertia": [1e-9, 1e-9, 1e-9, 0, 0, 0]})
        d["muscles"][2]["path"][0]["body"] = "side"

    p, _ = write(tmp_path, branch)
    assert "muscles[2].path[1].body: path bodies are not a connected chain: 'side' and 'lower'" in one(p)


def test_unit_mismatch(tmp_path):
    p, text = write(tmp_path, lambda d: d["units"].update(force="N"))
    msg = one(p)
    assert msg.startswith(loc(p, line_of(text, "force: N")))
    assert "units.force: unit mismatch: g*mm/s^2 is uN, not N" in msg


def test_unknown_unit_lists_choices(tmp_path):
    p, _ = write(tmp_path, lambda d: d["units"].update(length="inch"))
    assert "units.length: Input should be 'm', 'cm', 'mm' or 'um' (got 'inch')" in one(p)


def test_extends_missing_file(tmp_path):
    p, text = write(tmp_path, lambda d: d.update(extends="nope.yaml"))
    msg = one(p)
    assert msg.startswith(loc(p, line_of(text, "extends: nope.yaml")))
    assert "extended spec not found: nope.yaml" in msg


def test_extends_cycle(tmp_path):
    (tmp_path / "a.yaml").write_text("extends: b.yaml\nname: a\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\nname: b\n")
    msg = one(tmp_path / "a.yaml")
    assert "extends cycle:" in msg and re.search(r"a\.yaml -> .*b\.yaml -> .*a\.yaml", msg)


def test_error_in_extended_file_points_at_that_file(tmp_path):
    base, text = write(tmp_path, lambda d: d["muscles"][0]["path"][1].update(body="uper"), name="base.yaml")
    child = tmp_path / "child.yaml"
    child.write_text("extends: base.yaml\nname: child\n")
    msg = one(child)
    assert msg.startswith(loc(base, line_of(text, "body: uper")))
