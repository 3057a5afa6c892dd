"""`flycompile validate` is the whole check (issue 15): every case the fuzzer of the issue found, now exit 1 with
file:line:col, the field and a fix; the insect-scale unit check and its override; the summary of what a spec holds.

Each case mutates the tiny spec (or writes bytes), runs ``flycompile validate`` through ``main`` and checks the
exit status, the position and the words of the message.  tests/spec/test_fuzz_specs.py fuzzes the same claim.
"""

from __future__ import annotations

import copy
import math
import os
import re
from pathlib import Path

import pytest
import yaml
from _data import ROOT

from flycompile.cli import main

TINY = ROOT / "specs" / "tiny" / "two_link.yaml"
BASE = yaml.safe_load(TINY.read_text())
MESH = str(ROOT / "specs" / "drosophila" / "meshes" / "LFCoxa.stl")


def _write(tmp_path: Path, mutate=None, *, raw: bytes | None = None) -> Path:
    p = tmp_path / "spec.yaml"
    if raw is not None:
        p.write_bytes(raw)
        return p
    d = copy.deepcopy(BASE)
    if mutate:
        mutate(d)
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return p


def _validate(capsys, p: Path) -> tuple[int, str, str]:
    rc = main(["validate", str(p)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _rejected(capsys, p: Path, *words: str, field: str | None = None) -> str:
    rc, _, err = _validate(capsys, p)
    assert rc == 1, err
    assert "Traceback" not in err and "internal error" not in err
    assert re.search(re.escape(str(p)) + r":\d+:\d+: ", err), err  # file:line:col
    if field is not None:
        assert f": {field}: " in err, err
    for w in words:
        assert w in err, (w, err)
    return err


# ---------------------------------------------------------------- unreadable files: exit 1 with file and position

TEXT = TINY.read_text()
UNREADABLE = {
    "invalid UTF-8": (TEXT.replace("description:", "description: \udcff", 1).encode("utf-8", "surrogateescape"),
                      "not UTF-8"),
    "latin-1": (TEXT.replace("description:", "description: café", 1).encode("latin-1"), "not UTF-8"),
    "UTF-16": (TEXT.encode("utf-16"), "UTF-16"),
    "UTF-16 without BOM": (TEXT.encode("utf-16-le"), "UTF-16"),
    "control character": (TEXT.replace("description:", "description: a\x07b", 1).encode(), "control character"),
    "escaped control character": (TEXT.replace("name: two_link", 'name: "two\\x01link"', 1).encode(),
                                  "control character"),
    "recursive alias": ((TEXT + "credits: &c [*c]\n").encode(), "recursive YAML alias"),
    "alias bomb": (("a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
        for p, c in zip("abcdefgh", "bcdefghi")) + TEXT).encode(), "more than"),
    "binary junk": (os.urandom(5_000_000), ""),
    "bad date": (TEXT.replace("credits", "x: 2001-13-45\ncredits", 1).encode() if "credits" in TEXT
                 else (TEXT + "x: 2001-13-45\n").encode(), "cannot read the value"),
    "key that is a list": (("? [a, b]\n: 1\n" + TEXT).encode(), "a key must be a plain name"),
}


@pytest.mark.parametrize("case", list(UNREADABLE))
def test_unreadable_files_are_input_errors_with_a_position(tmp_path, capsys, case):
    raw, words = UNREADABLE[case]
    _rejected(capsys, _write(tmp_path, raw=raw), words)


# ---------------------------------------------------------------- what compile or an engine would reject

def _muscle(d, key, value, i=0):
    d["muscles"][i][key] = value


def _dof(d, key, value, j=0, k=0):
    d["joints"][j]["dofs"][k][key] = value


def _mesh(scale):
    def f(d):
        d["bodies"][1]["meshes"] = [{"file": MESH, "scale": scale}]
    return f


REJECTED = {
    # YAML booleans are not numbers
    "mass: yes": (lambda d: d["bodies"][1].update(mass=True), "bodies[1].mass", "YAML boolean"),
    # pennation (deg spec): OpenSim's maximum pennation angle
    "pennation 90 deg": (lambda d: _muscle(d, "pennation_angle", 90.0), "muscles[0].pennation_angle", "pennation"),
    "pennation 84.5 deg": (lambda d: _muscle(d, "pennation_angle", 84.5), "muscles[0].pennation_angle", "acos(0.1)"),
    "dependent DoF axes": (lambda d: _dof(d, "axis", [0, 2, 0], k=1), "joints[0].dofs", "linearly dependent"),
    "max_contraction_velocity 5e-324": (lambda d: _muscle(d, "max_contraction_velocity", 5e-324),
                                        "muscles[0].max_contraction_velocity", "out of range"),
    "activation time 1e-30": (lambda d: _muscle(d, "activation_time_constant", 1e-30),
                              "muscles[0].activation_time_constant", "out of range"),
    "deactivation time 1e-30": (lambda d: _muscle(d, "deactivation_time_constant", 1e-30),
                                "muscles[0].deactivation_time_constant", "out of range"),
    "fmax 5e-324": (lambda d: _muscle(d, "max_isometric_force", 5e-324), "muscles[0].max_isometric_force",
                    "out of range"),
    "fiber damping 1e30": (lambda d: _muscle(d, "fiber_damping", 1e30), "muscles[0].fiber_damping", "out of range"),
    "mesh scale 0": (_mesh([0.0, 1.0, 1.0]), "bodies[1].meshes[0].scale[0]", "out of range"),
    "mesh scale nan": (_mesh([math.nan, 1.0, 1.0]), "bodies[1].meshes[0].scale[0]", "finite"),
    "mass 1e308": (lambda d: d["bodies"][1].update(mass=1e308), "bodies[1].mass", "out of range"),
    "stiffness 1e308": (lambda d: _dof(d, "stiffness", 1e308), "joints[0].dofs[0].stiffness", "out of range"),
    "spring_ref 1e308": (lambda d: _dof(d, "spring_ref", 1e308), "joints[0].dofs[0].spring_ref", "out of range"),
    "spring_ref nan": (lambda d: _dof(d, "spring_ref", math.nan), "joints[0].dofs[0].spring_ref", "finite"),
    "spring_ref inf": (lambda d: _dof(d, "spring_ref", math.inf), "joints[0].dofs[0].spring_ref", "got inf"),
    "com 1e30": (lambda d: d["bodies"][1].update(com=[0, 0, 1e30]), "bodies[1].com[2]", "out of range"),
    "frame offset 1e30": (lambda d: d["joints"][0]["parent_frame"].update(translation=[1e30, 0, 0]),
                          "joints[0].parent_frame.translation[0]", "out of range"),
    "landmark pos nan": (lambda d: d["landmarks"][0].update(pos=[0, math.nan, 0]), "landmarks[0].pos[1]", "finite"),
    "inertia not positive": (lambda d: d["bodies"][1].update(inertia=[1e-7, 1e-7, -1e-8, 0, 0, 0]),
                             "bodies[1].inertia", "positive"),
    "inertia triangle": (lambda d: d["bodies"][1].update(inertia=[1e-7, 1e-7, 3e-7, 0, 0, 0]),
                         "bodies[1].inertia", "triangle"),
    "duplicate path point names": (lambda d: [p.update(name="P") for p in d["muscles"][1]["path"][:2]],
                                   "muscles[1].path[1].name", "duplicate path point name 'P'"),
    "tendon slack longer than the path": (lambda d: _muscle(d, "tendon_slack_length", 5.0),
                                          "muscles[0].tendon_slack_length", "longest path"),
    "path point 1000x too far": (lambda d: d["muscles"][0]["path"][1].update(pos=[0.05, 0.0, -150.0]),
                                 "muscles[0].path", "optimal fibre lengths"),
    "body name with a space": (lambda d: _rename_body(d, "up per"), "bodies[1].name", "not accepted"),
    "empty body name": (lambda d: _rename_body(d, ""), "bodies[1].name", "an empty name"),
    "muscle name with a slash": (lambda d: _muscle(d, "name", "hip/flexor"), "muscles[0].name", "not accepted"),
    "body named world": (lambda d: _rename_body(d, "world"), "bodies[1].name", "MuJoCo's root body"),
    "weld name taken": (lambda d: d["joints"][1].update(name="tip_weld"), "bodies[3].name", "tip_weld"),
    "passive spring name taken": (lambda d: _muscle(d, "name", "hip_pitch_passive"), "joints[0].dofs[0].name",
                                  "_passive"),
    # unit plausibility
    "mm numbers declared m": (lambda d: d["units"].update(length="m", force="N", mass="kg"), "gravity",
                              "times Earth's"),
    "a fly of a kilogram": (lambda d: [d["units"].update(mass="kg", force="mN")]
                            + [b.update(mass=1e4 * b["mass"]) for b in d["bodies"]], "units.mass", "weigh"),
    "degrees declared rad": (lambda d: d["units"].update(angle="rad"), None, "angle: deg"),
}


def _rename_body(d, new):
    old = d["bodies"][1]["name"]
    for b in d["bodies"]:
        if b["name"] == old:
            b["name"] = new
        if b["parent"] == old:
            b["parent"] = new
    for j in d["joints"]:
        for side in ("parent", "child"):
            if j[side] == old:
                j[side] = new
    for m in d["muscles"]:
        for p in m["path"]:
            if p["body"] == old:
                p["body"] = new


@pytest.mark.parametrize("case", list(REJECTED))
def test_what_an_engine_would_reject_is_found_by_validate(tmp_path, capsys, case):
    mutate, field, words = REJECTED[case]
    _rejected(capsys, _write(tmp_path, mutate), words, field=field)


def test_the_unit_check_names_the_likely_fix(tmp_path, capsys):
    err = _rejected(capsys, _write(tmp_path, lambda d: d["units"].update(length="m", force="mN")))
    assert "in length: mm, time: s it is 1 g" in err and "check_scale: false" in err


def test_the_unit_check_can_be_switched_off_by_who_means_it(tmp_path, capsys):
    p = _write(tmp_path, lambda d: d["units"].update(mass="kg", force="mN", check_scale=False))
    rc, _out, err = _validate(capsys, p)
    assert rc == 0, err


def test_a_leg_of_a_kilometre_is_a_unit_mistake(tmp_path, capsys):
    def far(d):
        d["units"].update(length="m", force="mN")
        d["gravity"] = [0, 0, -9.80665]
        d["bodies"][1]["com"] = [0, 0, -5.0]  # a 5 m segment
    err = _rejected(capsys, _write(tmp_path, far), "not an insect leg", "if the numbers are in mm, declare it")
    assert "gravity" not in err.split("invalid spec")[1].split("\n")[1]


def test_bundled_specs_are_valid(capsys):
    for spec in ["specs/tiny/two_link.yaml", "specs/stick_insect/foreleg.yaml", "specs/drosophila/foreleg.yaml",
                 "specs/drosophila/foreleg_fitted_right.yaml", "specs/drosophila/fly.yaml"]:
        rc, _out, err = _validate(capsys, ROOT / spec)
        assert rc == 0, err


def test_validate_prints_what_the_spec_holds(tmp_path, capsys):
    rc, out, _ = _validate(capsys, TINY)
    assert rc == 0
    assert "    4 bodies (2 welded): base, upper, lower, tip" in out
    assert "    3 muscles (7 path points): hip_flexor, hip_extensor, knee_flexor" in out
    # a truncated file that is still valid YAML shows what is left
    p = _write(tmp_path, lambda d: d.update(muscles=d["muscles"][:1]))
    rc, out, _ = _validate(capsys, p)
    assert rc == 0 and "    1 muscles (2 path points): hip_flexor" in out
