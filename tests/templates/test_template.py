"""The insect-leg template (flycompile.templates.insect_leg) and the second species it generates, the stick insect
(Carausius morosus) front leg in specs/stick_insect/.

* the committed spec is exactly what the template makes of the committed parameters (no drift);
* every physiological number of the generated spec carries provenance (found by type, so a new plain number fails),
  and the formulas hold on the lowered Model (masses; fibre length 1 at mid-range, 1 ± excursion/2 at the ends);
* the spec compiles to MJCF and .osim, loads in MuJoCo and OpenSim 4.6, and every declared action has its sign over
  the whole DoF range in both engines, antagonists opposite (flycompile.momentarm);
* the DoF names match the geometry of the stick insect (protraction moves the claw forward, ...);
* random parameter sets (segments, fused joints, axes, ranges up to 170 deg, 0-3 muscles per direction) give
  valid specs whose declared signs hold (numpy moment arms, no engine);
* bad parameters are clear errors with file:line:column; the CLI ``flycompile template``.
"""

from __future__ import annotations

import math
import typing
from pathlib import Path

import numpy as np
import pytest
import yaml

import flycompile
from flycompile.cli import main
from flycompile.errors import FlycompileError, SpecError
from flycompile.model.kinematics import body_transforms, point_world
from flycompile.plugins import CompileOptions
from flycompile.sim.momentarm import (
    MujocoMomentArms,
    OpenSimMomentArms,
    antagonist_pairs,
    antagonist_violations,
    declared_actions,
    finite_difference_moment_arms,
    numpy_lengths,
    sign_violations,
)
from flycompile.spec.language import Quantity, StrictModel
from flycompile.spec.load import load_spec
from flycompile.templates import insect_leg as T

ROOT = Path(__file__).resolve().parents[2]
PARAMS = ROOT / "specs" / "stick_insect" / "params.yaml"
SPEC = ROOT / "specs" / "stick_insect" / "foreleg.yaml"
FAST = CompileOptions(extra={"lengthrange_samples": 256, "lengthrange_starts": 1})


@pytest.fixture(scope="module")
def model():
    return flycompile.load_model(SPEC)


@pytest.fixture(scope="module")
def compiled(model, tmp_path_factory):
    out = tmp_path_factory.mktemp("stick")
    return {t: flycompile.compile_model(model, t, FAST).write(out)[0] for t in ("mjcf", "osim")}


def sweep(model, j: int, n: int = 181, base=None) -> np.ndarray:
    lo, hi = model.q_range()[j]
    q = np.tile(model.default_q() if base is None else base, (n, 1))
    q[:, j] = np.linspace(lo, hi, n)
    return q


# ----------------------------------------------------------------------------- the committed files


def test_committed_spec_is_what_the_template_generates(tmp_path):
    out = tmp_path / SPEC.name
    T.generate_file(PARAMS, out)
    assert out.read_text() == SPEC.read_text(), (
        "specs/stick_insect/foreleg.yaml is stale: run `flycompile template insect-leg "
        "specs/stick_insect/params.yaml -o specs/stick_insect/foreleg.yaml`")


def _mentions_quantity(tp) -> bool:
    if tp is Quantity:
        return True
    return any(_mentions_quantity(a) for a in typing.get_args(tp))


def _numbers(node, path=()):
    """(path, value) of every field declared as a Number (float | Quantity) anywhere in a Spec."""
    if isinstance(node, (list, tuple)):
        for i, x in enumerate(node):
            yield from _numbers(x, path + (i,))
        return
    if not isinstance(node, StrictModel) or isinstance(node, Quantity):
        return
    for name, field in type(node).model_fields.items():
        value = getattr(node, name)
        if _mentions_quantity(field.annotation):
            yield path + (name,), value
        else:
            yield from _numbers(value, path + (name,))


def test_every_physiological_number_has_provenance_and_its_formula():
    spec = load_spec(SPEC).spec
    found = list(_numbers(spec))
    # 6 masses; 3 DoFs x (stiffness, damping, armature); 6 muscles x 9 physiological numbers (+ unset max force)
    given = [(p, v) for p, v in found if v is not None]
    assert len(given) == 6 + 3 * 3 + 6 * 9, [p for p, _ in given]
    for path, v in given:
        assert isinstance(v, Quantity), f"{path}: a plain number ({v}) has no provenance"
        # nothing in the stick insect parameters is measured, so nothing generated may claim more than an estimate
        assert v.provenance == "estimated", f"{path}: {v.provenance}"
        assert v.source.startswith("insect-leg template: ") and len(v.source) > 30, f"{path}: {v.source!r}"
    for what in (spec.bodies, spec.muscles):
        for x in what:
            assert x.provenance is not None and x.provenance.kind == "estimated" and x.provenance.source, x.name
    assert spec.provenance.kind == "estimated" and "not measurements" in spec.provenance.source


def test_plain_numbers_count_as_estimates_and_literature_inputs_give_derived_masses():
    params = T.load_params(PARAMS)
    data = params.model_dump()
    data["density"] = {"value": 1.0e-3, "provenance": "literature", "source": "test"}
    for s in data["segments"]:
        s["length"] = {"value": s["length"]["value"], "provenance": "measured", "source": "test"}
        s["radius"] = {"value": s["radius"]["value"], "provenance": "measured", "source": "test"}
    data["segments"][-1]["radius"] = 0.2  # a plain number: an estimate
    spec = T.generate(T.InsectLegParams.model_validate(data))
    kinds = {b["name"]: b["mass"]["provenance"] for b in spec["bodies"]}
    assert kinds["femur"] == "derived" and kinds["tarsus"] == "estimated"
    assert math.isclose(spec["bodies"][3]["mass"]["value"], 1.0e-3 * math.pi * 0.45 ** 2 * 15.0, rel_tol=1e-9)


def test_formulas_hold_on_the_lowered_model(model):
    params = T.load_params(PARAMS)
    rho = params.density.value
    for s in params.segments:
        b = model.body(s.name)
        m = rho * math.pi * s.radius.value ** 2 * s.length.value
        assert math.isclose(b.mass, m, rel_tol=1e-9), s.name
        assert math.isclose(b.inertia[2], m * s.radius.value ** 2 / 2, rel_tol=1e-9), s.name
    exc = params.muscles.fiber_excursion.value
    for j, dof in enumerate(model.dofs):
        q = sweep(model, j, 721)
        L = numpy_lengths(model, q)
        for i, mu in enumerate(model.muscles):
            if dof.name not in {a.dof for a in mu.actions}:
                continue
            lf = (L[:, i] - mu.tendon_slack_length) / mu.optimal_fiber_length  # rigid tendon, pennation 0
            assert math.isclose(lf.max() - lf.min(), exc, rel_tol=1e-6), mu.name
            assert math.isclose((lf.max() + lf.min()) / 2, 1.0, rel_tol=1e-6), mu.name


# ----------------------------------------------------------------------------- both engines


def test_compiles_and_loads_in_mujoco_and_opensim(compiled):
    mj = flycompile.plugins.backend("mjcf").check(compiled["mjcf"])
    assert "6 tendons, 6 muscles" in mj and "finite" in mj
    pytest.importorskip("opensim")
    osim = flycompile.plugins.backend("osim").check(compiled["osim"])
    assert "OpenSim 4.6" in osim and "3 coordinates, 6 muscles" in osim


def test_declared_signs_and_antagonists_hold_in_mujoco(model):
    mj = MujocoMomentArms(model, options=FAST)
    pairs = antagonist_pairs(model)
    assert len(pairs) == 3 and len(declared_actions(model)) == 6
    lo, hi = model.q_range().T
    for j in range(len(model.dofs)):
        for base in (model.default_q(), lo, hi):  # monoarticular: the other DoFs must not matter
            q = sweep(model, j, base=base)
            R = mj.moment_arms(q)
            v = sign_violations(model, R, q)
            assert not v, str(v[0])
            assert not antagonist_violations(model, R, q)
    q = np.random.default_rng(0).uniform(lo, hi, size=(40, len(lo)))
    R = mj.moment_arms(q)
    np.testing.assert_allclose(R, finite_difference_moment_arms(lambda x: numpy_lengths(model, x), q), atol=1e-8)
    assert not sign_violations(model, R, q)


def test_declared_signs_and_antagonists_hold_in_opensim(model, compiled):
    pytest.importorskip("opensim")
    osm = OpenSimMomentArms(compiled["osim"], dofs=model.dof_names, muscles=model.muscle_names)
    mj = MujocoMomentArms(model, options=FAST)
    for j in range(len(model.dofs)):
        q = sweep(model, j, 91)
        R = osm.moment_arms(q)
        v = sign_violations(model, R, q)
        assert not v, str(v[0])
        assert not antagonist_violations(model, R, q)
        np.testing.assert_allclose(R, mj.moment_arms(q), atol=1e-9)


def test_dof_names_match_the_stick_insect_geometry(model):
    """Ground/thorax frame: x anterior, z dorsal.  Positive ThC = protraction moves the claw forward; positive CTr =
    depression lowers the femur tip; positive FTi = flexion closes the femur-tibia angle."""
    q0 = model.default_q()
    names = list(model.dof_names)

    def at(q, lm):
        Ts = body_transforms(model, q)
        mark = next(x for x in model.landmarks if x.name == lm)
        return point_world(Ts, mark.body, mark.pos)

    def bump(name):
        q = q0.copy()
        q[names.index(name)] += np.radians(5)
        return q

    assert at(bump("ThC_protraction"), "claw")[0] > at(q0, "claw")[0] + 0.5
    assert at(bump("CTr_depression"), "FTi")[2] < at(q0, "FTi")[2] - 0.5

    def fti_angle(q):
        a, b, c = at(q, "CTr"), at(q, "FTi"), at(q, "TiTa")
        u, v = a - b, c - b
        return math.degrees(math.acos(u @ v / np.linalg.norm(u) / np.linalg.norm(v)))

    assert fti_angle(bump("FTi_flexion")) < fti_angle(q0) - 4
    assert math.isclose(fti_angle(q0), 180 - 90, abs_tol=1e-6)  # default flexion 90 deg: tibia perpendicular


# ----------------------------------------------------------------------------- generality


def random_params(rng) -> dict:
    n = int(rng.integers(2, 7))
    segs = []
    for i in range(n):
        seg = {"name": f"s{i}", "length": float(rng.uniform(0.5, 20)), "radius": float(rng.uniform(0.05, 0.2))}
        if i == 0 or rng.random() < 0.7:
            while True:
                axis = rng.normal(size=3)
                axis /= np.linalg.norm(axis)
                if abs(axis[2]) < math.cos(math.radians(35)):
                    break
            width = float(rng.uniform(20, 170))
            lo = float(rng.uniform(-90, 90 - width / 2))
            seg["joint"] = {"name": f"J{i}", "axis": axis.tolist(), "range": [lo, lo + width],
                            "default": lo + float(rng.uniform(0, width)), "positive": "flexion",
                            "negative": "extension", "muscles": [int(rng.integers(0, 4)), int(rng.integers(1, 4))]}
        segs.append(seg)
    return {"template": "insect-leg", "name": "random_leg", "thorax": {"length": 2.0, "radius": 1.0},
            "leg_base": {"translation": [0.1, 0.5, 0], "rotation_xyz": rng.uniform(-180, 180, 3).tolist()},
            "segments": segs}


def test_random_parameter_sets_give_valid_specs_with_the_declared_signs(tmp_path):
    rng = np.random.default_rng(8)
    checked = 0
    for k in range(12):
        data = T.generate(T.InsectLegParams.model_validate(random_params(rng)))
        path = tmp_path / f"leg{k}.yaml"
        path.write_text(T.to_yaml(data))
        model = flycompile.load_model(path)
        lo, hi = model.q_range().T
        q = np.vstack([rng.uniform(lo, hi, size=(30, len(lo)))] + [sweep(model, j, 41) for j in range(len(lo))])
        R = finite_difference_moment_arms(lambda x, m=model: numpy_lengths(m, x), q)
        v = sign_violations(model, R, q)
        assert not v, f"set {k}: {v[0]}"
        assert not antagonist_violations(model, R, q)
        checked += len(declared_actions(model))
    assert checked > 40


def test_a_random_leg_compiles_and_runs_in_mujoco(tmp_path):
    data = T.generate(T.InsectLegParams.model_validate(random_params(np.random.default_rng(3))))
    path = tmp_path / "leg.yaml"
    path.write_text(T.to_yaml(data))
    model = flycompile.load_model(path)
    xml = flycompile.compile_model(model, "mjcf", FAST).write(tmp_path / "out")[0]
    assert "finite" in flycompile.plugins.backend("mjcf").check(xml)


# ----------------------------------------------------------------------------- errors and the CLI


def write_params(tmp_path, edit) -> Path:
    data = yaml.safe_load(PARAMS.read_text())
    edit(data)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_unknown_key_names_file_line_and_the_valid_keys(tmp_path):
    path = write_params(tmp_path, lambda d: d["segments"][3]["joint"].update(musles=[1, 1]))
    with pytest.raises(SpecError) as e:
        T.load_params(path)
    msg = str(e.value)
    assert f"{path}:" in msg and "segments[3].joint.musles" in msg and "Did you mean 'muscles'?" in msg


def test_too_wide_a_range_is_refused_with_the_reason(tmp_path):
    path = write_params(tmp_path, lambda d: d["segments"][3]["joint"].update(range=[0, 175]))
    with pytest.raises(SpecError, match=r"segments\[3\]\.joint\.range: range is 175 deg wide.*less than 180 deg"):
        T.load_params(path)


def test_a_muscle_that_cannot_be_placed_is_named(tmp_path):
    path = write_params(tmp_path, lambda d: d.setdefault("muscles", {}).update(origin_fraction=0.05))
    with pytest.raises(FlycompileError, match=r"muscle 'ThC_protractor' cannot be placed.*origin_fraction"):
        T.generate_file(path, tmp_path / "out.yaml")
    assert not (tmp_path / "out.yaml").exists()


def test_cli_template_with_an_override(tmp_path, capsys):
    out = tmp_path / "long.yaml"
    assert main(["template", "insect-leg", str(PARAMS), "-o", str(out), "--set", "segments.femur.length=20"]) == 0
    assert "3 DoFs: ThC_protraction, CTr_depression, FTi_flexion; 6 muscles" in capsys.readouterr().out
    m = flycompile.load_model(out)
    assert m.joint_of("tibia").parent_frame.translation == (0.0, 0.0, -20.0)
    femur = load_spec(out).spec.bodies[3]
    assert femur.name == "femur" and femur.mass.provenance == "estimated"  # a plain override is an estimate


def test_cli_template_errors(tmp_path, capsys):
    assert main(["template", "insect-lg", str(PARAMS), "-o", str(tmp_path / "x.yaml")]) == 1
    assert "Did you mean 'insect-leg'?" in capsys.readouterr().err
    assert main(["template", "insect-leg", str(PARAMS), "-o", str(tmp_path / "x.yaml"),
                 "--set", "segments.femr.length=3"]) == 1
    assert "Did you mean 'femur'?" in capsys.readouterr().err
    assert not (tmp_path / "x.yaml").exists()
