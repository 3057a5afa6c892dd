"""The frame QP of static optimisation (flycompile.sim.frame_qp): DAQP per frame against PIQP on the batch, the
optimality conditions, warm starts that stay inside a sequence, reserves, and the fallback."""

from __future__ import annotations

import numpy as np
import pytest

from flycompile.errors import FlycompileError
from flycompile.sim.frame_qp import FrameQP, solve_frames


def _random_qp(n_frames=30, D=3, M=6, *, seed=0, scale_b=0.4, weight=1e4, reserves=False):
    """A smooth random 'motion' of frames: moment-arm-like G of both signs, targets that are sometimes out of reach."""
    rng = np.random.default_rng(seed)
    H = rng.normal(size=(D, M // 2))
    G0 = np.concatenate([H, -H * rng.uniform(0.5, 1.5, size=(1, M // 2))], axis=1)  # antagonist pairs
    t = np.linspace(0, 1, n_frames)[:, None, None]
    G = G0[None] * (1 + 0.3 * np.sin(2 * np.pi * t + rng.normal(size=(1, D, M))))
    # the demand grows along the motion: reachable early, out of reach late
    b = scale_b * (0.1 + 2 * t[:, :, 0]) * np.sum(np.abs(G), axis=2) * np.sin(2 * np.pi * (t[:, :, 0] + rng.random(D)))
    lo = np.full((n_frames, M), 0.01)
    lo[:, 0] = 0.2  # a raised lower bound
    C = None
    elastic = None
    if reserves:
        C = np.zeros((D, 1))
        C[0, 0] = 0.5  # one reserve on DoF 0; DoFs 1, 2 stay elastic
        elastic = np.array([False, True, True])
    return FrameQP(G, b, lo, weight, C, elastic)


def _cost(qp, sol):
    return np.sum(sol.a ** 2, axis=1) + np.sum(sol.x ** 2, axis=1) + qp.weight * np.sum(np.abs(sol.slack), axis=1)


def _residual(qp, sol):
    r = qp.b - np.einsum("ndm,nm->nd", qp.G, sol.a) - sol.slack
    if qp.C is not None:
        r -= sol.x @ qp.C.T
    return r


@pytest.mark.parametrize("reserves", [False, True])
def test_daqp_and_piqp_agree_and_satisfy_the_constraints(reserves):
    qp = _random_qp(reserves=reserves)
    d = solve_frames(qp, solver="daqp")
    p = solve_frames(qp, solver="piqp")
    assert d.solver.startswith("daqp") and p.solver.startswith("piqp") and d.fallback_frames == ()
    for s in (d, p):
        assert np.all(s.a >= qp.lo - 1e-12) and np.all(s.a <= 1 + 1e-12)
        assert np.abs(_residual(qp, s)).max() < 1e-7
    # some frames need slack (out of reach), some do not: both kinds are exercised
    used = np.abs(d.slack).max(axis=1) > 1e-8
    assert used.any() and (~used).any()
    if reserves:
        assert np.all(d.slack[:, 0] == 0) and np.abs(d.x).max() > 0
    np.testing.assert_allclose(d.a, p.a, atol=1e-5)
    assert np.all(_cost(qp, d) <= _cost(qp, p) + 1e-7 * (1 + _cost(qp, p)))


def test_daqp_solution_is_optimal_per_frame():
    """KKT of each frame, checked independently of either solver: stationarity with the multipliers of the equality
    rows recovered by least squares on the free activations."""
    qp = _random_qp(n_frames=12, seed=4, scale_b=0.2)
    s = solve_frames(qp)
    checked = 0
    for k in range(12):
        a, G = s.a[k], qp.G[k]
        free = (a > qp.lo[k] + 1e-9) & (a < 1 - 1e-9)
        if np.abs(s.slack[k]).max() > 1e-9 or free.sum() < G.shape[0]:
            continue
        lam = np.linalg.lstsq(G[:, free].T, 2 * a[free], rcond=None)[0]
        g = 2 * a - G.T @ lam  # gradient of the Lagrangian
        np.testing.assert_allclose(g[free], 0, atol=1e-8)
        assert np.all(g[a <= qp.lo[k] + 1e-9] >= -1e-8) and np.all(g[a >= 1 - 1e-9] <= 1e-8)
        assert np.all(np.abs(lam) <= qp.weight)
        checked += 1
    assert checked >= 4


def test_a_sequence_does_not_depend_on_its_neighbours_in_a_batch():
    A = _random_qp(seed=1)
    B = _random_qp(seed=2)
    both = FrameQP(np.concatenate([B.G, A.G]), np.concatenate([B.b, A.b]), np.concatenate([B.lo, A.lo]), A.weight)
    n = len(A.G)
    alone = solve_frames(A)
    together = solve_frames(both, groups=np.repeat([0, 1], n))
    np.testing.assert_array_equal(together.a[n:], alone.a)


def test_a_frame_daqp_does_not_finish_goes_to_piqp(monkeypatch):
    import daqp

    qp = _random_qp(n_frames=8, seed=3)
    ref = solve_frames(qp, solver="piqp")
    real = daqp.solve
    calls = {"n": 0}

    def flaky(*args, **kw):
        calls["n"] += 1
        x, f, flag, info = real(*args, **kw)
        return (x, f, -4, info) if calls["n"] in (3, 4) else (x, f, flag, info)  # frame 2: warm and cold both fail

    monkeypatch.setattr(daqp, "solve", flaky)
    s = solve_frames(qp)
    assert s.fallback_frames == (2,)
    np.testing.assert_allclose(s.a, ref.a, atol=1e-5)


def test_a_frame_with_non_finite_data_gives_nan_and_the_others_are_solved():
    qp = _random_qp(n_frames=6, seed=5)
    G = qp.G.copy()
    G[3, 0, 0] = np.nan
    s = solve_frames(FrameQP(G, qp.b, qp.lo, qp.weight))
    ref = solve_frames(qp)
    assert np.all(np.isnan(s.a[3])) and s.fallback_frames == ()
    keep = [0, 1, 2, 4, 5]
    np.testing.assert_allclose(s.a[keep], ref.a[keep], atol=1e-9)


def test_static_optimization_refuses_non_finite_torques_with_the_frame():
    import dataclasses
    from pathlib import Path

    from flycompile import load_model
    from flycompile.motion.formats import load_motion
    from flycompile.sim.dynamics import inverse_dynamics
    from flycompile.sim.static_opt import static_optimization

    root = Path(__file__).resolve().parents[2]
    model = load_model(root / "specs" / "drosophila" / "foreleg.yaml")
    mo = load_motion(root / "data" / "motions" / "walking.npz", model)
    inv = inverse_dynamics(model, mo)
    tau = inv.tau_id.copy()
    tau[7, 2] = np.nan
    with pytest.raises(FlycompileError, match="frame 7"):
        static_optimization(model, mo, dataclasses.replace(inv, tau_id=tau))


def test_an_unknown_solver_names_the_choices():
    with pytest.raises(FlycompileError, match="daqp"):
        solve_frames(_random_qp(n_frames=2), solver="osqp")
