"""The compiled core-actuation loop (flycompile.sim.steploop) against the numpy reference path it replaces."""

import numpy as np
import pytest

from flycompile.sim import steploop
from flycompile.sim.actuation import make_actuation

pytestmark = pytest.mark.skipif(not steploop.available(), reason="numba or libmujoco not available")


def _rollout(model, mj, monkeypatch, flag, batch, excitations):
    import mujoco

    monkeypatch.setenv("FLYCOMPILE_JIT", flag)
    act = make_actuation(model, mj, "core", batch=batch)
    datas = [mujoco.MjData(mj) for _ in range(batch)]
    for d in datas:
        mujoco.mj_forward(mj, d)
    traj, forces, acts = [], [], []
    for u in excitations:
        act.step(datas if batch > 1 else datas[0], u, 20)
        traj.append(np.array([d.qpos.copy() for d in datas]))
        forces.append(act.force.copy())
        acts.append(act.activation.copy())
    return np.array(traj), np.array(forces), np.array(acts)


@pytest.mark.parametrize("batch", [1, 3])
def test_compiled_loop_matches_numpy_path(foreleg_core, monkeypatch, batch):
    model, mj = foreleg_core
    rng = np.random.default_rng(1)
    n = len(model.muscle_names)
    # excitations that rise and fall (both branches of the activation solve), per instance
    U = rng.uniform(0.0, 1.0, (30, batch, n)) ** 2
    q1, f1, a1 = _rollout(model, mj, monkeypatch, "1", batch, U)
    q0, f0, a0 = _rollout(model, mj, monkeypatch, "0", batch, U)
    assert np.all(np.isfinite(q1))
    assert np.max(np.abs(f0)) > 1.0  # the muscles did pull
    assert np.max(np.abs(q1[-1] - q1[0])) > 1e-3  # and the leg moved
    np.testing.assert_allclose(a1, a0, rtol=0, atol=1e-13)
    np.testing.assert_allclose(f1, f0, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(q1, q0, rtol=0, atol=1e-10)


def test_disabled_by_environment(monkeypatch):
    monkeypatch.setenv("FLYCOMPILE_JIT", "0")
    assert not steploop.available()
    assert steploop.block_runner() is None


def test_kernel_params_layout(foreleg_core):
    """The packed constants are the numpy kernel's, column by column (a silent reorder would corrupt forces)."""
    model, mj = foreleg_core
    act = make_actuation(model, mj, "core", batch=2)
    k = act.kernel
    prm = steploop.CoreKernelParams(k).prm
    assert prm.shape == (2, len(model.muscle_names), 8)
    for j, col in enumerate([k.f_iso, k.l_ts, k.inv_lopt, k.inv_vel, k.beta, k.l_min, k.h2, k.h]):
        np.testing.assert_array_equal(prm[..., j], col)
