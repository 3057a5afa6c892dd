"""Tests of flycompile.sim.actuation: the tabulated core force, `core` actuation in MuJoCo (single and batched), `native`.

The foreleg tests use specs/drosophila/foreleg.yaml (skipped while it is absent; FLYCOMPILE_TEST_FORELEG may
point at another foreleg spec); the tiny spec covers a pennated muscle.  Compiles use a small length-range
search (the ranges do not matter for core actuation).
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import flycompile  # noqa: E402
from flycompile.errors import FlycompileError  # noqa: E402
from flycompile.muscle import DEFAULT_CURVES, integrate_activation, tendon_force  # noqa: E402
from flycompile.plugins import CompileOptions  # noqa: E402
from flycompile.sim.actuation import (
    CoreActuation,
    CoreForce,
    CurveTable,
    NativeActuation,
    compile_for,
    core_params,
    make_actuation,
)

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "specs" / "tiny" / "two_link.yaml"
FORELEG = Path(os.environ.get("FLYCOMPILE_TEST_FORELEG", ROOT / "specs" / "drosophila" / "foreleg.yaml"))
FAST = CompileOptions(extra={"lengthrange_samples": 128, "lengthrange_starts": 1})


@pytest.fixture(scope="module")
def foreleg():
    if not FORELEG.is_file():
        pytest.skip(f"foreleg spec not present yet ({FORELEG})")
    return flycompile.load_model(FORELEG)


@pytest.fixture(scope="module")
def tiny():
    return flycompile.load_model(TINY)


@pytest.fixture(scope="module")
def foreleg_core(foreleg):
    return compile_for(foreleg, "core", options=FAST)


@pytest.fixture(scope="module")
def foreleg_native(foreleg):
    return compile_for(foreleg, "native", options=FAST)


def _random_state(model, mj, d, rng, *, speed=3.0):
    r = model.q_range()
    d.qpos[:] = r[:, 0] + rng.random(len(model.dofs)) * (r[:, 1] - r[:, 0])
    d.qvel[:] = rng.uniform(-speed, speed, mj.nv)


def _ten_J(m, d):
    J = np.zeros((m.ntendon, m.nv))
    mujoco.mju_sparse2dense(J, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
    return J


# ----------------------------------------------------------------------------- the tabulated core


def test_curve_table_matches_the_core_curves():
    tab = CurveTable()
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(0.0, 3.0, 20000), np.linspace(0.0, 3.0, 20001)])
    v = np.concatenate([rng.uniform(-1.6, 1.6, 20000), np.linspace(-1.6, 1.6, 20001)])
    for name, arg in (("active_force_length", x), ("fiber_force_length", x), ("force_velocity", v)):
        ref = getattr(DEFAULT_CURVES, name)(arg)
        assert np.max(np.abs(tab.evaluate(arg, name) - ref)) < 1e-12 * max(1.0, np.max(np.abs(ref))), name


@pytest.mark.parametrize("spec", ["tiny", "foreleg"])
def test_core_force_matches_tendon_force(spec, request):
    """Random states, including clamped (too short) fibres, lengths beyond the curves and |v| > v_max."""
    model = request.getfixturevalue(spec)
    p = core_params(model)
    rng = np.random.default_rng(1)
    shape = (4000, len(model.muscles))
    L = p.tendon_slack_length + rng.uniform(-0.6, 2.6, shape) * p.optimal_fiber_length
    V = rng.uniform(-1.5, 1.5, shape) * p.optimal_fiber_length * p.max_contraction_velocity
    a = rng.uniform(p.minimum_activation, 1.0, shape)
    a[:100] = p.minimum_activation
    a[100:200] = 1.0
    F = CoreForce(p, shape)(L, V, a, np.empty(shape))
    ref = tendon_force(p, a, L, V)
    assert np.max(np.abs(F - ref) / p.max_isometric_force) < 1e-12
    assert np.any(ref == 0) and np.any(ref > p.max_isometric_force)  # clamped and eccentric states covered
    if spec == "tiny":
        assert CoreForce(p, shape).pennated  # hip_extensor: 5 degrees


# ----------------------------------------------------------------------------- core actuation in MuJoCo


def test_core_model_has_unit_gain_tendon_actuators(foreleg, foreleg_core):
    m = foreleg_core
    assert m.nu == len(foreleg.muscles) and m.na == 0
    assert [m.actuator(i).name for i in range(m.nu)] == list(foreleg.muscle_names)
    assert np.all(m.actuator_gaintype == mujoco.mjtGain.mjGAIN_FIXED) and np.all(m.actuator_gainprm[:, 0] == 1)
    assert np.all(m.actuator_biastype == mujoco.mjtBias.mjBIAS_NONE)
    assert np.all(m.actuator_dyntype == mujoco.mjtDyn.mjDYN_NONE) and not np.any(m.actuator_ctrllimited)
    assert np.all(m.actuator_trntype == mujoco.mjtTrn.mjTRN_TENDON) and np.all(m.tendon_damping == 0)
    t = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXT, "flycompile.sim.actuation")
    assert bytes(m.text_data[m.text_adr[t]:m.text_adr[t] + m.text_size[t] - 1]).decode() == "core"


def test_core_applies_exactly_the_core_force(foreleg, foreleg_core):
    m = foreleg_core
    act = CoreActuation(foreleg, m)
    p = act.params
    rng = np.random.default_rng(2)
    d = mujoco.MjData(m)
    for trial in range(20):
        _random_state(foreleg, m, d, rng)
        a0 = rng.uniform(0.0, 1.0, len(foreleg.muscles))
        act.reset(a0)
        ref_d = copy.copy(d)  # independent evaluation at the pre-step state
        mujoco.mj_forward(m, ref_d)
        F_ref = tendon_force(p, act.activation[0], ref_d.ten_length, ref_d.ten_velocity)
        act.step(d, rng.uniform(0, 1, len(foreleg.muscles)), 1)
        F = act.force[0]
        assert np.max(np.abs(F - F_ref)) <= 1e-12 * np.max(p.max_isometric_force)
        # MuJoCo applied it along the tendons: actuator_force = -F, qfrc_actuator = ten_J^T (-F)
        assert np.array_equal(d.actuator_force, -F)
        q_ref = _ten_J(m, ref_d).T @ (-F_ref)
        assert np.max(np.abs(d.qfrc_actuator - q_ref)) <= 1e-9 * max(1e-300, np.max(np.abs(q_ref)))
        assert np.any(F > 0)


def test_core_pulls_the_tendon_shorter(foreleg, foreleg_core):
    """Sign convention: a fully excited muscle, alone and without gravity, shortens its tendon."""
    m = copy.deepcopy(foreleg_core)
    m.opt.gravity[:] = 0.0
    act = CoreActuation(foreleg, m)
    k = list(foreleg.muscle_names).index("LFTibia_flex_93434")
    u = np.zeros(len(foreleg.muscles))
    u[k] = 1.0
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("default").id)
    mujoco.mj_forward(m, d)
    L0 = d.ten_length.copy()
    act.step(d, u, 200)  # 20 ms
    mujoco.mj_forward(m, d)
    assert d.ten_length[k] < L0[k] - 1e-4
    assert np.all(np.isfinite(d.qpos))


def test_activation_in_the_loop_matches_integrate_activation(foreleg, foreleg_core):
    m = foreleg_core
    act = CoreActuation(foreleg, m)
    p, n, nstep = act.params, len(foreleg.muscles), 20
    rng = np.random.default_rng(3)
    U = rng.uniform(-0.1, 1.1, (12, n))  # 12 control intervals, also outside [a_min, 1]
    U[3] = 0.0
    U[4] = 1.0
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("default").id)
    got = []
    for k, u in enumerate(U):
        if k == len(U) - 1:  # last interval: check the activation used in its last physics step too
            act.step(d, u, nstep - 1)
            a_last = act.activation[0].copy()
            ref_d = copy.copy(d)
            mujoco.mj_forward(m, ref_d)
            act.step(d, u, 1)
            assert np.max(np.abs(act.force[0] - tendon_force(p, a_last, ref_d.ten_length, ref_d.ten_velocity))) \
                <= 1e-12 * np.max(p.max_isometric_force)
        else:
            act.step(d, u, nstep)
        got.append(act.activation[0].copy())
    u_steps = np.repeat(U, nstep, axis=0)  # the excitation of every physics step
    ref = integrate_activation(p, np.vstack([u_steps, u_steps[-1:]]), m.opt.timestep)
    ref_end = ref[nstep::nstep]  # activation at the end of each interval
    assert np.max(np.abs(np.array(got) - ref_end)) < 1e-12
    # and a long hold crosses the precomputation chunks without drift
    act.reset()
    act.step(d, U[1], 600)
    ref = integrate_activation(p, np.repeat(U[1:2], 601, axis=0), m.opt.timestep)
    assert np.max(np.abs(act.activation[0] - ref[-1])) < 1e-12


def test_batched_lockstep_equals_single_runs(foreleg, foreleg_core):
    m = foreleg_core
    B, n = 3, len(foreleg.muscles)
    rng = np.random.default_rng(4)
    starts = []
    for _ in range(B):
        d = mujoco.MjData(m)
        _random_state(foreleg, m, d, rng, speed=0.5)
        starts.append(d)
    U = rng.uniform(0, 1, (B, n))
    batch = [copy.copy(d) for d in starts]
    ab = CoreActuation(foreleg, m, batch=B)
    ab.step(batch, U, 50)
    for i in range(B):
        d = copy.copy(starts[i])
        a1 = CoreActuation(foreleg, m)
        a1.step(d, U[i], 50)
        assert np.array_equal(d.qpos, batch[i].qpos) and np.array_equal(d.qvel, batch[i].qvel)
        assert np.array_equal(a1.activation[0], ab.activation[i]) and np.array_equal(a1.force[0], ab.force[i])
    with pytest.raises(FlycompileError, match="batch of 3"):
        ab.step(batch[:2], U, 1)


def test_core_runs_the_tiny_pennated_model(tiny):
    m = compile_for(tiny, "core", options=FAST)
    act = make_actuation(tiny, m, "core")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("default").id)
    act.step(d, [1.0, 0.5, 0.2], 500)
    assert np.all(np.isfinite(d.qpos)) and np.all(act.force >= 0) and np.any(act.force > 0)
    mujoco.mj_forward(m, d)
    p = act.params
    want = tendon_force(p, act.activation[0], d.ten_length, d.ten_velocity)
    assert np.allclose(act.tendon_force(d.ten_length, d.ten_velocity, act.activation), want, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- native actuation


def test_native_runs(foreleg, foreleg_native):
    m = foreleg_native
    act = make_actuation(foreleg, m, "native", batch=2)
    assert isinstance(act, NativeActuation)
    ds = [mujoco.MjData(m) for _ in range(2)]
    for d in ds:
        mujoco.mj_resetDataKeyframe(m, d, m.key("default").id)
    u = np.full((2, len(foreleg.muscles)), 0.6)
    u[1] = 0.1
    act.step(ds, u, 200)
    for d, uk in zip(ds, u):
        assert np.all(np.isfinite(d.qpos)) and np.allclose(d.ctrl, uk)
        assert np.all(d.act > 0) and np.all(d.actuator_force <= 0)  # MuJoCo muscles pull: negative force
    assert np.all(ds[0].act > ds[1].act)


def test_mode_mismatch_and_unknown_mode_are_errors(foreleg, foreleg_core, foreleg_native):
    with pytest.raises(FlycompileError, match="actuation': 'core'"):
        CoreActuation(foreleg, foreleg_native)
    with pytest.raises(FlycompileError, match="actuation': 'native'"):
        NativeActuation(foreleg, foreleg_core)
    with pytest.raises(FlycompileError, match="Available: core, native"):
        make_actuation(foreleg, foreleg_core, "hill")
    with pytest.raises(FlycompileError, match="Available: native, core"):
        flycompile.compile_model(foreleg, "mjcf", CompileOptions(extra={"actuation": "hill"}))
    rk4 = copy.deepcopy(foreleg_core)
    rk4.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    with pytest.raises(FlycompileError, match="RK4"):
        CoreActuation(foreleg, rk4)
