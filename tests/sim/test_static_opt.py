"""Inverse dynamics (flycompile.sim.dynamics), static optimisation (flycompile.sim.static_opt), the .sto writer, and the
OpenSim peer check of static optimisation on the bundled foreleg and the walking clip."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from _data import PAPER_OSIM

from flycompile import load_model
from flycompile.motion.core import Motion
from flycompile.motion.formats import load_motion
from flycompile.motion.sto import read_sto, sto_text, write_sto
from flycompile.sim.dynamics import id_mjmodel, inverse_dynamics
from flycompile.sim.static_opt import muscle_geometry, muscle_params, opensim_derivatives, static_optimization

ROOT = Path(__file__).resolve().parents[2]
FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"
WALKING = ROOT / "data" / "motions" / "walking.npz"
OSIM = PAPER_OSIM


def _slice(mo, a, b):
    return Motion(t=mo.t[a:b], q=mo.q[a:b], qd=mo.qd[a:b], qdd=mo.qdd[a:b], mask=mo.mask[a:b],
                  dof_names=mo.dof_names, source=mo.source)


@pytest.fixture(scope="module")
def foreleg(foreleg_core):
    return foreleg_core


@pytest.fixture(scope="module")
def peer_model(tmp_path_factory):
    """The bundled foreleg without passive joint properties or armature (as the paper's .osim)."""
    from flycompile.model.peer import osim_peer
    from flycompile.sim.actuation import compile_for

    model = osim_peer(load_model(FORELEG))  # in memory (tests/experiments/test_replay.py: the same Model as its spec file)
    return model, compile_for(model, "core")


@pytest.fixture(scope="module")
def walking(foreleg):
    if not WALKING.is_file():
        pytest.skip(f"no reference motion {WALKING}")
    return load_motion(WALKING, foreleg[0])


# ----------------------------------------------------------------------------- .sto


def test_sto_roundtrip_is_exact_and_deterministic(tmp_path):
    rng = np.random.default_rng(0)
    t = np.arange(5) / 500.0
    cols = {"a": rng.normal(size=5), "b/c": rng.normal(size=5) * 1e-17}
    p = write_sto(tmp_path / "x.sto", t, cols, name="test", header={"units": "uN"})
    t2, labels, data, header = read_sto(p)
    assert labels == ["a", "b/c"] and header["inDegrees"] == "no" and header["units"] == "uN"
    assert header["nRows"] == "5" and header["nColumns"] == "3"
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_array_equal(data, np.column_stack(list(cols.values())))
    assert p.read_text() == sto_text(t, cols, name="test", header={"units": "uN"})


# ----------------------------------------------------------------------------- inverse dynamics


def test_inverse_dynamics_reproduces_the_reference_accelerations(foreleg, walking):
    import mujoco

    model, m = foreleg
    mo = _slice(walking, 0, 40)
    before = (int(m.opt.disableflags), m.tendon_damping.copy(), m.tendon_stiffness.copy())
    inv = inverse_dynamics(model, mo, mjmodel=m, split_gravity=True)
    # the caller's MjModel is set up for ID during the call only (flycompile.sim.dynamics._id_settings)
    assert int(m.opt.disableflags) == before[0]
    np.testing.assert_array_equal(m.tendon_damping, before[1])
    np.testing.assert_array_equal(m.tendon_stiffness, before[2])
    # forward dynamics with the muscles' share applied as a generalised force gives back qdd
    mm = id_mjmodel(m)
    mm.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
    d = mujoco.MjData(mm)
    for k in range(len(mo.t)):
        d.qpos[:], d.qvel[:], d.qfrc_applied[:] = mo.q[k], mo.qd[k], inv.tau_net[k]
        mujoco.mj_forward(mm, d)
        np.testing.assert_allclose(d.qacc, mo.qdd[k], rtol=0, atol=1e-9 * np.abs(mo.qdd[k]).max())
    # the passive part is exactly the joint springs and dampers of the spec
    k_ = np.array([dof.stiffness for dof in model.dofs])
    q0 = np.array([dof.spring_ref for dof in model.dofs])
    b_ = np.array([dof.damping for dof in model.dofs])
    np.testing.assert_allclose(inv.tau_passive, -k_ * (mo.q - q0) - b_ * mo.qd, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(inv.tau_passive, inv.tau_spring + inv.tau_damper, rtol=1e-14, atol=1e-14)
    # gravity (mj_rne at rest) is part of tau_id and not zero
    assert np.all(np.isfinite(inv.tau_gravity)) and np.abs(inv.tau_gravity).max() > 0
    assert inv.out_of_range == ()
    # tendon damping of the compiled model (the native muscle's fibre damping) is not counted
    assert m.tendon_damping.sum() >= 0 and id_mjmodel(m).tendon_damping.sum() == 0


def test_geometry_of_the_id_pass_equals_the_momentarm_module(foreleg, walking):
    model, m = foreleg
    mo = _slice(walking, 0, 25)
    inv = inverse_dynamics(model, mo, mjmodel=m)
    g = muscle_geometry(model, mo, mjmodel=m)
    np.testing.assert_array_equal(inv.geometry.moment_arms, g.moment_arms)
    np.testing.assert_array_equal(inv.geometry.lengths, g.lengths)
    np.testing.assert_allclose(inv.geometry.velocities, g.velocities, rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- static optimisation


def _per_frame_slsqp(model, inv, k, *, p=2.0, reserve=None):
    """One frame with SciPy SLSQP from several starts: the independent reference solution.

    Variables: activations, then (with `reserve`, an optimal torque for every DoF) reserve controls.
    """
    from scipy.optimize import minimize

    from flycompile.muscle import force_coefficients

    g = inv.geometry
    prm = muscle_params(model)
    A, P = force_coefficients(prm, g.lengths[k], g.velocities[k])
    R = g.moment_arms[k]
    M, D = R.shape
    nr = D if reserve else 0
    rhs = inv.tau_id[k] - inv.tau_passive[k]
    amin = np.asarray(prm.minimum_activation)

    def torque(z):
        return R.T @ np.maximum(z[:M] * A + P, 0.0) + (reserve * z[M:] if nr else 0.0) - rhs

    cons = {"type": "eq", "fun": torque}
    bounds = list(zip(amin, np.ones(M))) + [(None, None)] * nr
    best = None
    for a0 in (0.2, 0.5, 0.05):
        z0 = np.concatenate([np.full(M, a0), np.zeros(nr)])
        r = minimize(lambda z: np.sum(np.abs(z) ** p), z0, jac=lambda z: p * np.sign(z) * np.abs(z) ** (p - 1),
                     method="SLSQP", bounds=bounds, constraints=[cons], options={"ftol": 1e-15, "maxiter": 2000})
        if r.success and np.abs(torque(r.x)).max() < 1e-8 and (best is None or r.fun < best.fun):
            best = r
    return best


def _kkt_violation(model, inv, so, k, reserve=None) -> float:
    """Largest violation of the KKT conditions of min Σ z² (z = activations, reserve controls) at frame k.

    For a convex QP the KKT conditions certify the global optimum independently of any solver:
    stationarity 2z + Cᵀλ = μ with μ ≥ 0 at lower bounds, μ ≤ 0 at upper bounds, μ = 0 elsewhere.
    """
    from flycompile.muscle import force_coefficients

    g = inv.geometry
    prm = muscle_params(model)
    A, P = force_coefficients(prm, g.lengths[k], g.velocities[k])
    R = g.moment_arms[k]
    M, D = R.shape
    a = so.activations[k]
    amin = np.asarray(prm.minimum_activation)
    off = so.forces[k] <= 0.0  # no force at this frame: the activation sits at its (possibly raised) lower bound
    C = R.T * A[None, :]
    C[:, off] = 0.0
    z = a.copy()
    if reserve:
        C = np.hstack([C, reserve * np.eye(D)])
        z = np.concatenate([a, so.reserve_torque[k] / reserve])
    lower = np.concatenate([(a <= amin + 1e-7) | off, np.zeros(D if reserve else 0, bool)])
    upper = np.concatenate([a >= 1 - 1e-7, np.zeros(D if reserve else 0, bool)])
    free = ~(lower | upper)
    lam = np.linalg.lstsq(C[:, free].T, -2 * z[free], rcond=None)[0]
    mu = 2 * z + C.T @ lam
    scale = max(1.0, np.abs(2 * z).max())
    strict_lower = lower & ~np.concatenate([off, np.zeros(len(z) - M, bool)])
    return float(max(np.abs(mu[free]).max(initial=0), (-mu[strict_lower]).max(initial=0), mu[upper].max(initial=0))
                 / scale)


@pytest.mark.parametrize("case", ["peer-p2", "peer-p3", "bundled-reserves-p2", "peer-p2-piqp", "bundled-reserves-p2-piqp"])
def test_batch_solution_is_the_per_frame_optimum(foreleg, peer_model, walking, case):
    exponent = 3.0 if "p3" in case else 2.0
    reserve = 1.0 if "reserves" in case else None
    solver = "piqp" if case.endswith("piqp") else "daqp"
    model, m = foreleg if case.startswith("bundled") else peer_model
    mo = _slice(walking, 100, 112)
    inv = inverse_dynamics(model, mo, mjmodel=m)
    so = static_optimization(model, mo, inv, exponent=exponent, reserves=reserve, solver=solver)
    assert so.solver.startswith(solver if exponent == 2.0 else "scipy")
    M = len(model.muscles)
    checked = 0
    for k in range(len(mo.t)):
        # with reserves SLSQP needs ~1 s a frame and often stops early: the KKT certificate decides there,
        # SLSQP is consulted on every third frame only
        ref = _per_frame_slsqp(model, inv, k, p=exponent, reserve=reserve) if not reserve or k % 3 == 0 else None
        if k in so.infeasible:
            assert ref is None, f"frame {k}: SLSQP found a feasible point where the batch reports infeasibility"
            continue
        if exponent == 2.0:
            assert _kkt_violation(model, inv, so, k, reserve) < 1e-6, f"frame {k}"
        if ref is None:
            assert reserve, f"frame {k}: SLSQP found no feasible point where the batch found one"
            checked += 1
            continue
        z = np.concatenate([so.activations[k], so.reserve_torque[k] / reserve if reserve else []])
        # never worse than SLSQP
        assert np.sum(np.abs(z) ** exponent) <= ref.fun * (1 + 1e-6) + 1e-10
        if reserve is None:
            # Σ a³ is very flat near a_min (gradient 3a² ~ 1e-6): small activations are only loosely determined
            np.testing.assert_allclose(so.activations[k], ref.x[:M], atol=2e-4 if exponent == 2.0 else 5e-3)
        checked += 1
    assert checked >= 8


def _effective_activation(model, so):
    """Activations with every muscle that makes no force at its raised lower bound put back at that bound
    (static_optimization reports those at a_min; the force is 0 either way)."""
    a_min = np.asarray(muscle_params(model).minimum_activation)
    A, P = so.active_coef, so.passive_force
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = np.maximum(a_min, np.where((P < 0) & (A > 0), -P / A, -np.inf))
    return np.maximum(so.activations, lo)


def _so_cost(model, so, reserves, weight=1e4):
    """The objective of the SO problem at a result: Σa² + Σx² + W·Σ|deficit| in capacity units."""
    cap = np.array([so.info["dof_capacity_uNmm"][d] for d in model.dof_names])
    if isinstance(reserves, dict):
        opt = np.array([reserves.get(dn, np.inf) for dn in model.dof_names])
    else:
        opt = np.full(len(model.dof_names), reserves if reserves else np.inf)
    x = so.reserve_torque / opt
    return np.sum(_effective_activation(model, so) ** 2, axis=1) + np.sum(np.asarray(x) ** 2, axis=-1) + weight * np.sum(
        np.abs(so.residual_torque) / cap, axis=1)


@pytest.mark.parametrize("reserves", [None, 1.0, {"joint_LFCoxa_yaw": 1.0, "joint_LFTibia_pitch": 0.5}])
def test_daqp_and_piqp_solve_the_same_problem(foreleg, walking, reserves):
    """The two solvers of flycompile.sim.frame_qp on the whole walking clip: the same activations and forces, and the
    active-set solution is never worse than the interior-point one (which stops at its tolerance)."""
    model, m = foreleg
    inv = inverse_dynamics(model, walking, mjmodel=m)
    d = static_optimization(model, walking, inv, reserves=reserves, solver="daqp")
    p = static_optimization(model, walking, inv, reserves=reserves, solver="piqp")
    assert d.solver.startswith("daqp") and p.solver.startswith("piqp")
    assert "qp_fallback_frames" not in d.info
    assert d.infeasible == p.infeasible
    ad, ap = _effective_activation(model, d), _effective_activation(model, p)
    np.testing.assert_allclose(ad, ap, atol=2e-3)
    assert np.median(np.abs(ad - ap)) < 1e-6
    np.testing.assert_allclose(d.forces, p.forces, atol=2e-3 * np.abs(p.forces).max())
    cd, cp = _so_cost(model, d, reserves), _so_cost(model, p, reserves)
    assert np.all(cd <= cp + 1e-7 * (1 + np.abs(cp)))


def test_an_unknown_solver_is_refused_with_the_choices(foreleg, walking):
    from flycompile.errors import FlycompileError

    model, m = foreleg
    mo = _slice(walking, 0, 5)
    inv = inverse_dynamics(model, mo, mjmodel=m)
    with pytest.raises(FlycompileError, match="daqp"):
        static_optimization(model, mo, inv, solver="dapq")


def test_reserves_make_every_frame_feasible_and_are_reported(foreleg, walking):
    model, m = foreleg
    mo = _slice(walking, 0, 60)
    inv = inverse_dynamics(model, mo, mjmodel=m)
    plain = static_optimization(model, mo, inv)
    # the bundled foreleg has the paper's MuJoCo armature (5e-4 g mm^2, ~500x the leg's own inertia):
    # its muscles cannot accelerate it as the walking clip does
    assert len(plain.infeasible) > 0
    rep = plain.infeasible_report()
    assert rep[0]["frame"] == plain.infeasible[0] and set(rep[0]["residual_torque_uNmm"]) == set(model.dof_names)
    res = static_optimization(model, mo, inv, reserves=1.0)
    assert res.infeasible == ()
    np.testing.assert_allclose(res.muscle_torque + res.reserve_torque, inv.tau_id - inv.tau_passive,
                               atol=1e-7 * np.abs(inv.tau_id).max())
    rr = res.reserve_report()
    assert set(rr) == set(model.dof_names) and max(v["max_abs_uNmm"] for v in rr.values()) > 0
    assert np.all(res.activations >= np.asarray(muscle_params(model).minimum_activation) - 1e-12)
    assert np.all(res.activations <= 1 + 1e-12)
    # reserves on some DoFs only: the others stay elastic
    part = static_optimization(model, mo, inv, reserves={"joint_LFCoxa_yaw": 1.0})
    assert np.all(part.reserve_torque[:, 1:] == 0)


def test_forces_are_the_hill_core_at_the_solution(foreleg, walking):
    from flycompile.muscle import tendon_force

    model, m = foreleg
    mo = _slice(walking, 30, 50)
    inv = inverse_dynamics(model, mo, mjmodel=m)
    so = static_optimization(model, mo, inv, reserves=1.0)
    F = tendon_force(muscle_params(model), so.activations, inv.geometry.lengths, inv.geometry.velocities)
    np.testing.assert_allclose(so.forces, F, rtol=1e-9, atol=1e-12)


def test_infeasible_targets_are_reported_not_hidden(foreleg, walking):
    model, m = foreleg
    mo = _slice(walking, 0, 10)
    inv = inverse_dynamics(model, mo, mjmodel=m)
    huge = dataclasses.replace(inv, tau_id=inv.tau_id * 1e3)
    so = static_optimization(model, mo, huge)
    assert so.infeasible == tuple(range(10))
    assert np.all(np.abs(so.residual_torque).max(axis=1) > 1.0)


# ----------------------------------------------------------------------------- OpenSim peer check


@pytest.fixture(scope="module")
def peer(tmp_path_factory, walking):
    pytest.importorskip("opensim")
    if not OSIM.is_file():
        pytest.skip(f"no {OSIM}")
    from flycompile.model.peer import osim_peer
    from flycompile.sim.actuation import compile_for
    from flycompile.sim.static_opt import opensim_static_optimization

    tmp = tmp_path_factory.mktemp("osim_peer")
    model = osim_peer(load_model(FORELEG))
    assert all(d.stiffness == d.damping == d.armature == 0.0 for d in model.dofs)
    mo = opensim_derivatives(load_motion(WALKING, model))
    inv = inverse_dynamics(model, mo, mjmodel=compile_for(model, "core"))
    # OpenSim's SO: rigid tendon, force = a * F_active(a = 1) (no passive fibre force): the same here
    ours = static_optimization(model, mo, inv, passive_muscle_forces=False)
    theirs = opensim_static_optimization(OSIM, mo.t, mo.q, coordinates=model.dof_names, outdir=tmp, name="walk")
    return model, mo, ours, theirs


def test_static_optimization_agrees_with_opensim(peer):
    model, mo, ours, theirs = peer
    np.testing.assert_allclose(theirs["t"], mo.t, atol=1e-12)
    idx = [theirs["muscles"].index(n) for n in model.muscle_names]
    a_os = theirs["activations"][:, idx]
    # both report the same infeasible frames (OpenSim: "optimizer could not find a solution")
    ours_bad, os_bad = set(ours.infeasible), set(theirs["failed_frames"])
    assert len(ours_bad ^ os_bad) <= 0.03 * len(mo.t), (sorted(ours_bad), sorted(os_bad))
    ok = np.array(sorted(set(range(len(mo.t))) - ours_bad - os_bad))
    assert len(ok) >= 0.7 * len(mo.t)
    lines, checked = [], 0
    for i, name in enumerate(model.muscle_names):
        x, y = ours.activations[ok, i], a_os[ok, i]
        r = float(np.corrcoef(x, y)[0, 1])
        rms = float(np.sqrt(np.mean((x - y) ** 2)))
        lines.append(f"{name}: mean ours {x.mean():.4f} OpenSim {y.mean():.4f} r {r:.5f} RMS {rms:.5f}")
        if y.mean() > 0.05 or x.mean() > 0.05:
            checked += 1
            assert r >= 0.95 and rms <= 0.05, "\n".join(lines)
    print("\n".join(lines))
    assert checked >= 5
