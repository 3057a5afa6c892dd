"""Property-based tests (hypothesis) of the bundled foreleg's moment arms, in MuJoCo and OpenSim.

Properties (flycompile.momentarm; moment arm r = −∂L/∂q, OpenSim's convention):

1. *Declared actions.*  For every declared action (``Muscle.actions``: DoF + sign) the moment
   arm about that DoF has the declared sign over the DoF's **whole range**, with every other
   DoF within the **default pose ± 2 % of its range width** (``action_domain(around="default",
   fraction=DOMAIN_FRACTION)``).  Why that domain: it is what the model satisfies.  Measured
   (worst case over the box, L-BFGS-B from the 5 worst of 300 random poses, MuJoCo): at ±2 %
   the smallest margin of a non-flagged action is +0.64 µm (LFF_trochanter_extensor) and
   +0.80 µm (LFF_accesory_trochanter_flexor) about joint_LFTrochanter_pitch; at ±4 % the
   accessory flexor is down to +0.02 µm and at ±5 % it flips; at mid-range (the paper's
   Fig. 3D protocol) LFF_accesory_trochanter_flexor and LFF_trochanter_flexor_a flip at the
   most flexed end of the CTr pitch range (see the `momentarms` experiment's sign table).
2. *Antagonists.*  Declared actions about the same DoF with opposite signs (flexor/extensor,
   promotor/remotor, abductor/adductor, anterior/posterior rotator) have moment arms of
   opposite sign, on the same domain.
3. *Finite differences.*  r equals −∂L/∂q by central differences of MuJoCo's tendon length,
   of numpy ``flycompile.kinematics.path_length`` and of OpenSim's ``Muscle.getLength``,
   anywhere in the joint-range box.
4. *Mutation.*  A spec that ``extends`` the foreleg and reflects one insertion point through
   its joint axis (rotation by π about the axis) must be caught by the same check
   (``sign_violations``), found by the same hypothesis search.

Known sign flips (KNOWN_FLIPS): declared actions whose sign flips within the DoF's range even
with the other DoFs exactly at the default pose.  They are findings about the model (the
paper's .osim has no wrapping surfaces, so a path can cross its joint axis), stated in the
spec's provenance (make_foreleg.py writes "the sign FLIPS over ... range"); they are excluded
from property 1/2 by name, and a separate test checks that the flip is real in both engines,
confined to the interval given here, and written in the spec.

OpenSim parts are skipped when ``opensim`` is not installed.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
pytest.importorskip("mujoco")
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import flycompile  # noqa: E402
from flycompile.model.kinematics import pose_matrix  # noqa: E402
from flycompile.plugins import CompileOptions  # noqa: E402
from flycompile.sim.momentarm import (
    MujocoMomentArms,
    OpenSimMomentArms,
    action_domain,
    antagonist_pairs,
    antagonist_violations,
    declared_actions,
    finite_difference_moment_arms,
    numpy_lengths,
    sign_violations,
)

ROOT = Path(__file__).resolve().parents[2]
FORELEG = Path(os.environ.get("FLYCOMPILE_TEST_FORELEG", ROOT / "specs" / "drosophila" / "foreleg.yaml"))
if not FORELEG.is_file():
    pytest.skip(f"bundled foreleg spec not found ({FORELEG})", allow_module_level=True)

DOMAIN_FRACTION = 0.02  # other DoFs within default ± 2 % of their range width (see the module docstring)

# (muscle, dof) -> (interval of the DoF, rad, outside of which the declared sign holds with the other DoFs
# at the default pose; the reason).  Crossings measured with Brent's method on MuJoCo's moment arm:
# 0.18300 rad, -1.34189 rad, 0.61386 rad; the intervals below add a 0.02 rad margin.
KNOWN_FLIPS = {
    ("LFC_tergopleural_promotor_a", "joint_LFCoxa_pitch"): (
        (-0.5783, 0.203),
        "promotor moment arm turns remotor for ThC pitch below 0.183 rad (10.5 deg): the path crosses the pitch axis"),
    ("LFF_sterno-tergo-trochanter_extensor_a", "joint_LFTrochanter_pitch"): (
        (-1.3625, -1.2168),
        "extensor turns flexor in the most extended 7 deg of CTr pitch (above -1.3419 rad)"),
    ("LFTibia_extensor_93932", "joint_LFTibia_pitch"): (
        (0.4788, 0.6337),
        "tibia extensor turns flexor for FTi pitch below 0.614 rad (35.2 deg): no wrapping over the FTi joint"),
}

FD_STEP = 1e-6  # rad; central-difference error ~1e-10 mm here (see finite_difference_moment_arms)
FD_TOL = 1e-8  # mm, against moment arms of 1–100 µm

MODEL = flycompile.load_model(FORELEG)
ACTIONS = declared_actions(MODEL)
CHECKED = [a for a in ACTIONS if (a[0], a[1]) not in KNOWN_FLIPS]
FLIPPED_MUSCLES = {m for m, _ in KNOWN_FLIPS}
PAIRS = [p for p in antagonist_pairs(MODEL) if p[0] not in FLIPPED_MUSCLES and p[1] not in FLIPPED_MUSCLES]
N_DOF = len(MODEL.dofs)
LO, HI = MODEL.q_range().T

SETTINGS = dict(deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
# the mutation tests only need *a* counterexample: no shrinking
FIND = settings(max_examples=200, phases=[Phase.generate], **SETTINGS)
unit = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)
units = st.lists(unit, min_size=N_DOF, max_size=N_DOF).map(np.array)


def pose_in(model, dof: str, u) -> np.ndarray:
    """The pose at unit coordinates u in the checking domain of an action about `dof`."""
    lo, hi = action_domain(model, dof, around="default", fraction=DOMAIN_FRACTION)
    return lo + (hi - lo) * np.asarray(u)


def action_and_pose(model, actions):
    return st.tuples(st.sampled_from(actions), units).map(lambda t: (t[0], pose_in(model, t[0][1], t[1])))


def about(osm, dof: str):
    """OpenSim moment arms about one DoF only (the other columns NaN): the solver costs ~0.1 ms per pair."""
    return lambda q: osm.evaluate(q, about=[[dof]] * len(q))[1]


def check_declared(model, moment_arms, action, q):
    """The property: the declared sign of `action` holds at pose q (returns the violations)."""
    return sign_violations(model, moment_arms, q[None], actions=[action])


@pytest.fixture(scope="module")
def mj():
    # the length-range search only sets native muscle parameters, not the geometry: keep it short
    return MujocoMomentArms(MODEL, options=CompileOptions(extra=dict(lengthrange_samples=128, lengthrange_starts=1)))


@pytest.fixture(scope="module")
def osm(tmp_path_factory):
    pytest.importorskip("opensim")
    out = tmp_path_factory.mktemp("osim")
    path = flycompile.compile_model(MODEL, "osim").write(out)[0]
    return OpenSimMomentArms(path, dofs=MODEL.dof_names, muscles=MODEL.muscle_names)


def test_the_spec_declares_actions():
    assert len(ACTIONS) >= len(MODEL.muscles), "every foreleg muscle should declare at least one action"
    assert {m for m, *_ in ACTIONS} == set(MODEL.muscle_names)
    assert PAIRS, "the foreleg has antagonist pairs (e.g. tibia flexor/extensor)"


# ----------------------------------------------------------------------------- 1. declared signs


@settings(max_examples=500, **SETTINGS)
@given(ap=action_and_pose(MODEL, CHECKED))
def test_declared_sign_mujoco(mj, ap):
    action, q = ap
    assert not check_declared(MODEL, mj.moment_arms, action, q)


@settings(max_examples=150, **SETTINGS)
@given(ap=action_and_pose(MODEL, CHECKED))
def test_declared_sign_opensim(osm, ap):
    action, q = ap
    assert not check_declared(MODEL, about(osm, action[1]), action, q)


def test_declared_sign_dense_sweep_mujoco(mj):
    """Deterministic complement: 401 points over the DoF's range, the other DoFs at the default pose and at the
    low and the high corner of the ±2 % box."""
    for action in CHECKED:
        lo, hi = action_domain(MODEL, action[1], around="default", fraction=DOMAIN_FRACTION)
        j = MODEL.dof_names.index(action[1])
        for base in (MODEL.default_q(), lo, hi):
            q = np.tile(base, (401, 1))
            q[:, j] = np.linspace(LO[j], HI[j], 401)
            v = sign_violations(MODEL, mj.moment_arms, q, actions=[action])
            assert not v, str(v[0])


# ----------------------------------------------------------------------------- 2. antagonists


@settings(max_examples=300, **SETTINGS)
@given(pair=st.sampled_from(PAIRS), u=units)
def test_antagonists_opposite_mujoco(mj, pair, u):
    q = pose_in(MODEL, pair[2], u)
    assert not antagonist_violations(MODEL, mj.moment_arms, q[None], pairs=[pair])


@settings(max_examples=100, **SETTINGS)
@given(pair=st.sampled_from(PAIRS), u=units)
def test_antagonists_opposite_opensim(osm, pair, u):
    q = pose_in(MODEL, pair[2], u)
    assert not antagonist_violations(MODEL, about(osm, pair[2]), q[None], pairs=[pair])


# ----------------------------------------------------------------------------- known flips


@pytest.mark.parametrize("key", sorted(KNOWN_FLIPS), ids=lambda k: f"{k[0]}@{k[1]}")
def test_known_flips_are_real_confined_and_documented(mj, key, request):
    muscle, dof = key
    (a, b), reason = KNOWN_FLIPS[key]
    action = next(x for x in ACTIONS if x[:2] == key)
    prov = MODEL.muscle(muscle).provenance
    assert prov is not None and "flip" in prov.source.lower(), (
        f"{muscle}: the sign flips over the {dof} range ({reason}), but the spec's provenance does not say so")
    j = MODEL.dof_names.index(dof)
    q = np.tile(MODEL.default_q(), (801, 1))
    q[:, j] = np.linspace(LO[j], HI[j], 801)
    engines = [mj]
    try:
        engines.append(request.getfixturevalue("osm"))
    except pytest.skip.Exception:  # opensim not installed: MuJoCo only
        pass
    for eng in engines:
        fn = about(eng, dof) if eng.engine == "opensim" else eng.moment_arms
        v = sign_violations(MODEL, fn, q, actions=[action])
        assert v, f"{eng.engine}: {muscle} no longer flips about {dof}; remove it from KNOWN_FLIPS and the provenance"
        where = np.array([x.q[j] for x in v])
        assert where.min() >= a and where.max() <= b, (
            f"{eng.engine}: {muscle} has the wrong sign at {dof} in [{where.min():.4f}, {where.max():.4f}] rad, "
            f"outside the known interval [{a}, {b}]")


# ----------------------------------------------------------------------------- 3. finite differences


@settings(max_examples=60, **SETTINGS)
@given(u=units)
def test_moment_arm_is_minus_dL_dq_mujoco(mj, u):
    q = (LO + (HI - LO) * u)[None]
    L, R = mj.evaluate(q)
    np.testing.assert_allclose(L, numpy_lengths(MODEL, q), rtol=0, atol=1e-12)
    R_fd_mj = finite_difference_moment_arms(mj.lengths, q, step=FD_STEP)
    R_fd_np = finite_difference_moment_arms(lambda x: numpy_lengths(MODEL, x), q, step=FD_STEP)
    np.testing.assert_allclose(R, R_fd_mj, rtol=0, atol=FD_TOL)
    np.testing.assert_allclose(R, R_fd_np, rtol=0, atol=FD_TOL)


@settings(max_examples=15, **SETTINGS)
@given(u=units)
def test_moment_arm_is_minus_dL_dq_opensim(osm, u):
    q = (LO + (HI - LO) * u)[None]
    L, R = osm.evaluate(q)
    np.testing.assert_allclose(L, numpy_lengths(MODEL, q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(R, finite_difference_moment_arms(osm.lengths, q, step=FD_STEP), rtol=0, atol=FD_TOL)
    np.testing.assert_allclose(R, finite_difference_moment_arms(lambda x: numpy_lengths(MODEL, x), q, step=FD_STEP),
                               rtol=0, atol=FD_TOL)


# ----------------------------------------------------------------------------- 4. mutation


MUTATED = "LFTibia_flex_93434"  # a muscle whose declared action holds (tibia flexion, FTi pitch positive)


def reflect_through_joint_axis(model, muscle: str, point_index: int = -1):
    """The muscle's path with one point, on the child body of a single-DoF joint, rotated by π about the joint axis.

    In the child body frame the axis passes through the child-frame origin c = t_CF along
    u = R_CF · a (child = parent · PF · R(a, q) · CF⁻¹, flycompile.model.Joint).  Reflection of
    p through that line: p' = c + 2((p − c)·u)u − (p − c).  Returns (path as spec dicts, DoF name).
    """
    m = model.muscle(muscle)
    p = m.path[point_index]
    joint = model.joint_of(p.body)
    assert len(joint.dofs) == 1, "the mutation uses a single-DoF joint, whose axis is fixed in the child"
    CF = pose_matrix(joint.child_frame)
    c = CF[:3, 3]
    u = CF[:3, :3] @ np.asarray(joint.dofs[0].axis, float)
    u /= np.linalg.norm(u)
    d = np.asarray(p.pos, float) - c
    new = c + 2 * (d @ u) * u - d
    path = [{"name": x.name, "body": x.body, "pos": [float(v) for v in x.pos]} for x in m.path]
    path[point_index]["pos"] = [float(v) for v in new]
    return path, joint.dofs[0].name


def write_mutant(tmp_path: Path) -> Path:
    import json

    path, _ = reflect_through_joint_axis(MODEL, MUTATED)
    text = (f"# mutation test: {MUTATED}'s insertion reflected through the femur-tibia joint axis\n"
            f"extends: {json.dumps(str(FORELEG))}\n"
            "name: drosophila_foreleg_mutant\n"
            "muscles:\n"
            f"  - name: {MUTATED}\n"
            "    path:\n"
            + "".join(f"      - {{name: {json.dumps(x['name'])}, body: {x['body']}, pos: {json.dumps(x['pos'])}}}\n"
                      for x in path))
    out = tmp_path / "foreleg_mutant.yaml"
    out.write_text(text)
    return out


@pytest.fixture(scope="module")
def mutant(tmp_path_factory):
    return flycompile.load_model(write_mutant(tmp_path_factory.mktemp("mutant")))


def test_mutant_is_the_foreleg_with_one_point_moved(mutant):
    assert mutant.dof_names == MODEL.dof_names and mutant.muscle_names == MODEL.muscle_names
    changed = [(a.name, k) for a, b in zip(MODEL.muscles, mutant.muscles)
               for k, (pa, pb) in enumerate(zip(a.path, b.path)) if pa != pb]
    assert changed == [(MUTATED, len(MODEL.muscle(MUTATED).path) - 1)]
    assert mutant.muscle(MUTATED).actions == MODEL.muscle(MUTATED).actions


def _property_holds(model, moment_arms, action, q) -> bool:
    return not check_declared(model, moment_arms, action, q)


def test_mutation_is_caught(mutant):
    """The same check, driven by the same hypothesis search, finds a counterexample on the mutant (numpy and MuJoCo)."""
    action = next(a for a in declared_actions(mutant) if a[0] == MUTATED)
    assert action in CHECKED  # the original passes this very property (test_declared_sign_*)
    mj_mut = MujocoMomentArms(mutant, options=CompileOptions(extra=dict(lengthrange_samples=64, lengthrange_starts=1)))
    engines = {
        "numpy": lambda q: finite_difference_moment_arms(lambda x: numpy_lengths(mutant, x), q, step=FD_STEP),
        "mujoco": mj_mut.moment_arms,
    }
    for name, fn in engines.items():
        strategy = action_and_pose(mutant, [action])
        found = hypothesis.find(strategy, lambda ap: not _property_holds(mutant, fn, *ap), settings=FIND)
        v = check_declared(mutant, fn, *found)
        assert v and v[0].muscle == MUTATED, name


def test_mutation_is_caught_opensim(mutant, tmp_path):
    pytest.importorskip("opensim")
    action = next(a for a in declared_actions(mutant) if a[0] == MUTATED)
    path = flycompile.compile_model(mutant, "osim").write(tmp_path)[0]
    osm_mut = OpenSimMomentArms(path, dofs=mutant.dof_names, muscles=mutant.muscle_names)
    found = hypothesis.find(action_and_pose(mutant, [action]),
                            lambda ap: not _property_holds(mutant, about(osm_mut, action[1]), *ap), settings=FIND)
    assert check_declared(mutant, about(osm_mut, action[1]), *found)
