"""The spec fuzzer, CI-sized: a spec `validate` accepts compiles to both targets and simulates in MuJoCo.

Hypothesis draws mutations of the bundled specs (tests/_fuzz_specs.py: deleted keys, changed types,
NaN/±inf/negative/huge/subnormal numbers, renamed bodies, duplicates, broken YAML, byte flips, truncation,
other encodings, binary junk, aliases).  For each: validate; if accepted, compile both targets in memory and
load the MJCF in MuJoCo (mj_forward and 200 steps from the default pose, finite).  No case may give an
internal error (anything but a FlycompileError), an accepted spec that fails to compile, one MuJoCo refuses
or one with a non-finite state.  Derandomized (the same cases every run) and sized to ~30 s of one core (200 cases),
leaning on the small specs; benchmarks/fuzz_specs.py is the long run (>= 2,000 cases, also OpenSim).
"""

from __future__ import annotations

import _fuzz_specs as F
from hypothesis import HealthCheck, given, settings

#: the CI run's specs: the small ones mostly (a foreleg compile takes ~0.7 s), one extends chain with mirror:
CI_BASES = {"specs/tiny/two_link.yaml": 8, "specs/stick_insect/foreleg.yaml": 3, "specs/drosophila/foreleg.yaml": 1,
            "specs/drosophila/foreleg_fitted_right.yaml": 1}
CI_CASES = 200


@settings(max_examples=CI_CASES, deadline=None, database=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
@given(F.cases(CI_BASES))
def test_an_accepted_spec_compiles_and_simulates(tmp_path_factory, case):
    name, desc, raw = case
    folder = tmp_path_factory.mktemp("fuzz", numbered=True)
    outcome, detail = F.run_case(raw, folder=folder, osim=False)
    assert outcome in ("clean error", "valid"), f"{outcome}: {name}: {desc}\n{detail}"
    # a clean error names where: every SpecError of a mutated spec has a file:line
    assert not detail, f"{name}: {desc}: {detail}"


def test_the_fuzzer_can_tell_a_bad_case(tmp_path):
    """The runner is not blind: a spec the validator would accept but MuJoCo cannot simulate is classified as bad."""
    import dataclasses

    from flycompile import compile_model, load_model

    assert F.run_case(b"\x00\x01", folder=tmp_path)[0] == "clean error"
    _data, text = F.base("specs/tiny/two_link.yaml")
    assert F.run_case(text.encode(), folder=tmp_path)[0] == "valid"
    # a Model with a 1e300 spring stretched at the default pose, built behind the validator's back: non-finite
    (tmp_path / "ok.yaml").write_text(text)
    model = load_model(tmp_path / "ok.yaml")
    bad = dataclasses.replace(model, joints=tuple(
        dataclasses.replace(j, dofs=tuple(dataclasses.replace(d, stiffness=1e300, armature=0.0) for d in j.dofs),
                            ) for j in model.joints))
    bad = dataclasses.replace(bad, joints=tuple(
        dataclasses.replace(j, dofs=tuple(dataclasses.replace(d, spring_ref=d.spring_ref + 1.0) for d in j.dofs))
        for j in bad.joints))
    outcome, _ = F._mujoco_check(compile_model(bad, "mjcf"))
    assert outcome == "non-finite"


def _mutated(tmp_path, edit):
    data, _ = F.base("specs/tiny/two_link.yaml")
    edit(data)
    return F.run_case(F.dump(data).encode(), folder=tmp_path)


def test_cases_the_long_run_found(tmp_path):
    """Regressions from benchmarks/fuzz_specs.py: each was accepted and then refused by MuJoCo or not finite."""
    # a path point near the knee axis: the native fit gave fpmax 0, which MuJoCo refuses
    assert _mutated(tmp_path, lambda d: d["muscles"][2]["path"][0]["pos"].__setitem__(0, -0.003)) == ("valid", "")
    # a principal moment of 1e-15 g*mm^2: MuJoCo's "inertia must have positive eigenvalues"
    assert _mutated(tmp_path, lambda d: d["bodies"][3]["inertia"].__setitem__(2, 1e-15))[0] == "clean error"
    # a path point 1000x too far: a fibre of 1000 optimal lengths, MuJoCo's step diverged
    assert _mutated(tmp_path, lambda d: d["muscles"][0]["path"][1]["pos"].__setitem__(2, -150.0))[0] == "clean error"
    # '---' in a text: the .osim comment writer left a '--'
    assert _mutated(tmp_path, lambda d: d.update(description="a --- b -"))[0] == "valid"
    # `bodies: 7`, a mapping as a muscle name in a spec that extends another: internal errors while composing
    assert _mutated(tmp_path, lambda d: d.update(bodies=7))[0] == "clean error"
    # a 100 g segment on a 1 mg leg (mass ratio 1e9): MuJoCo's step diverged
    assert _mutated(tmp_path, lambda d: d["bodies"][3].update(mass=100.0))[0] == "clean error"
