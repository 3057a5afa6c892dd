"""The one forward-dynamics loop (flycompile.sim.forward): replay and the fit run it identically; plan, instabilities."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from flycompile import load_model  # noqa: E402
from flycompile.errors import FlycompileError  # noqa: E402
from flycompile.experiments.replay import ReplayConfig  # noqa: E402
from flycompile.sim.replay import ReplaySettings, forward_replay  # noqa: E402
from flycompile.motion.core import Motion  # noqa: E402
from flycompile.plugins import CompileOptions  # noqa: E402
from flycompile.sim.actuation import compile_for, core_params  # noqa: E402
from flycompile.sim.forward import NON_FINITE, ExcitationPlan, Instability, check_state  # noqa: E402
from flycompile.sim.settings import SimSettings, updated  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TWO_LINK = ROOT / "specs" / "tiny" / "two_link.yaml"


@pytest.fixture(scope="module")
def one_group():
    """The two-link leg with all three muscles in one group, so that group spans every DoF (nothing prescribed)."""
    m = load_model(TWO_LINK)
    return dataclasses.replace(m, muscles=tuple(dataclasses.replace(mu, group="all") for mu in m.muscles))


def _motion(model, T=60, rate=500.0):
    t = np.arange(T) / rate
    mid = np.array([0.5 * (d.range[0] + d.range[1]) for d in model.dofs])
    amp = np.array([0.2 * (d.range[1] - d.range[0]) for d in model.dofs])
    w = 2 * math.pi * 4.0
    q = mid + amp * np.sin(w * t)[:, None]
    qd = amp * w * np.cos(w * t)[:, None]
    qdd = -amp * w * w * np.sin(w * t)[:, None]
    return Motion(t=t, q=q, qd=qd, qdd=qdd, mask=np.ones(T, dtype=bool), dof_names=tuple(model.dof_names))


def _excitations(model, T, seed=0):
    return np.random.default_rng(seed).uniform(0.01, 0.4, size=(T, len(model.muscles)))


def _fit_forward(model, mo, A, settings):
    """The fit's evaluation of the spec's own candidate (identity: no moved point) on `mo` with excitations A."""
    pytest.importorskip("pymoo")
    from flycompile.fit.problem import EvalSettings, JointEvaluator, _Ref

    ev = JointEvaluator(model, "all", walking=[], grooming=[], settings=EvalSettings(**dict(settings)))
    assert ev.other == () and len(ev.dofs) == len(model.dof_names)
    ref = _Ref(kind="walking", motion=mo, tau_net=np.zeros_like(mo.q), xpos=None, xmat=None, axis=None,
               anchor=None, good=np.ones(mo.n_frames, dtype=bool))
    X = ev.space.identity()[None]
    return ev.forward(X, core_params(model), ref, A[None])


@pytest.mark.parametrize("jit", ["1", "0"])
@pytest.mark.parametrize("limits", [{}, {"max_deviation_rad": 0.05}, {"max_speed_rad_s": 3.0}])
def test_replay_and_fit_give_identical_trajectories(one_group, monkeypatch, jit, limits):
    """The same candidate, excitations and limits: the replay's and the fit's forward dynamics agree to the bit."""
    monkeypatch.setenv("FLYCOMPILE_JIT", jit)
    model = one_group
    mo = _motion(model)
    A = _excitations(model, mo.n_frames)
    s = SimSettings(**limits)
    mj = compile_for(model, "core", options=CompileOptions(timestep=s.timestep))
    r = forward_replay(model, mj, mo, A, settings=s)
    q_fit, reasons = _fit_forward(model, mo, A, s)
    K = len(r.t)
    assert np.array_equal(q_fit[0, :K], r.q)  # bit for bit
    assert np.all(np.isnan(q_fit[0, K:]))
    if limits:
        assert r.instability is not None and K < mo.n_frames
        # the fit logs the same reason, without the threshold
        assert reasons[0] == f"walking t = {r.instability['time_s']:.4f} s: " + r.instability["reason"].rsplit(" > ", 1)[0]
    else:
        assert r.instability is None and reasons[0] is None and K == mo.n_frames


@pytest.mark.parametrize("jit", ["1", "0"])
def test_a_member_does_not_depend_on_the_batch(one_group, monkeypatch, jit):
    """Candidates in lockstep, some failing early: each trajectory is the one it has alone."""
    pytest.importorskip("pymoo")
    from flycompile.fit.problem import EvalSettings, JointEvaluator, _Ref

    monkeypatch.setenv("FLYCOMPILE_JIT", jit)
    model = one_group
    mo = _motion(model, T=40)
    ev = JointEvaluator(model, "all", walking=[], grooming=[], settings=EvalSettings(max_deviation_rad=0.08))
    ref = _Ref(kind="walking", motion=mo, tau_net=np.zeros_like(mo.q), xpos=None, xmat=None, axis=None,
               anchor=None, good=np.ones(mo.n_frames, dtype=bool))
    rng = np.random.default_rng(3)
    P = 4
    X = ev.space.xl + (ev.space.xu - ev.space.xl) * rng.random((P, ev.space.n_var))
    params = ev.space.muscle_params(model, ev.space.values(X, np.full((P, len(model.muscles)), 10.0)))
    A = np.stack([_excitations(model, mo.n_frames, seed=s) for s in range(P)])
    A[1] = 1.0  # fully on: leaves the reference early
    q_all, reasons = ev.forward(X, params, ref, A)
    assert reasons[1] is not None and "runaway angle" in reasons[1]
    for p in range(P):
        sub = dataclasses.replace(params, **{f.name: np.asarray(getattr(params, f.name))[p:p + 1]
                                             for f in dataclasses.fields(params)
                                             if np.ndim(getattr(params, f.name)) == 2})
        q1, r1 = ev.forward(X[p:p + 1], sub, ref, A[p:p + 1])
        assert np.array_equal(q1[0], q_all[p], equal_nan=True), p
        assert r1[0] == reasons[p]


@pytest.mark.parametrize("limits", [{}, {"max_deviation_rad": 0.08}])
def test_the_compiled_frame_loop_is_the_python_frame_loop(monkeypatch, limits):
    """The whole frame loop compiled (steploop.run_frames) gives the Python loop's numbers to the bit: the fit's
    joint isolation (prescribed DoFs, applied torques), a batch whose members fail at different frames, and their
    reasons; and replay's reserves with a progress bar."""
    pytest.importorskip("pymoo")
    from flycompile.fit.problem import EvalSettings, JointEvaluator, _Ref
    from flycompile.sim import steploop
    from flycompile.sim.actuation import CoreActuation

    if not steploop.available():
        pytest.skip("the compiled loop is not available here")
    model = load_model(ROOT / "specs" / "drosophila" / "foreleg.yaml")
    mo = _motion(model, T=30)
    ev = JointEvaluator(model, "CTr", walking=[], grooming=[], settings=EvalSettings(**limits))
    assert ev.other  # the other joints' DoFs are prescribed and get applied torques
    rng = np.random.default_rng(5)
    ref = _Ref(kind="walking", motion=mo, tau_net=rng.normal(0.0, 0.3, mo.q.shape), xpos=None, xmat=None,
               axis=None, anchor=None, good=np.ones(mo.n_frames, dtype=bool))
    P = 4
    X = ev.space.xl + (ev.space.xu - ev.space.xl) * rng.random((P, ev.space.n_var))
    n = len(ev.space.muscles)
    params = ev.space.muscle_params(model, ev.space.values(X, np.full((P, n), 10.0)))
    A = rng.uniform(0.01, 0.5, size=(P, mo.n_frames, n))
    A[1] = 1.0  # fully on
    A[2, 12:] = 1.0
    runs = {}
    for mode in ("compiled", "python"):
        if mode == "python":
            monkeypatch.setattr(CoreActuation, "compiled_rows", lambda self, data, members: None)
        runs[mode] = ev.forward(X, params, ref, A)
    (q_c, r_c), (q_p, r_p) = runs["compiled"], runs["python"]
    assert np.array_equal(q_c, q_p, equal_nan=True)
    assert list(r_c) == list(r_p)
    if limits:
        assert sum(r is not None for r in r_c) >= 2 and len(set(r_c)) >= 3  # members fail at different frames
    monkeypatch.undo()
    # replay: reserves as applied torques on every DoF, the compiled loop in stretches for the progress bar
    s = SimSettings(**limits)
    mj = compile_for(model, "core", options=CompileOptions(timestep=s.timestep))
    Ar = rng.uniform(0.01, 0.5, size=(mo.n_frames, len(model.muscles)))
    tau = rng.normal(0.0, 0.2, mo.q.shape)
    out = {}
    for mode in ("compiled", "python"):
        if mode == "python":
            monkeypatch.setattr(CoreActuation, "compiled_rows", lambda self, data, members: None)
        out[mode] = forward_replay(model, mj, mo, Ar, settings=s, reserve_torque=tau, progress=True)
    assert np.array_equal(out["compiled"].q, out["python"].q, equal_nan=True)
    assert out["compiled"].instability == out["python"].instability


def _simulate_both(monkeypatch, model, mo, E, settings, *, B=3, prescribe=(), applied=None, q_ref=None,
                   progress=False):
    """simulate() on the foreleg, compiled frame loop and Python frame loop: (ForwardRun, activation, force) each."""
    from flycompile.sim.actuation import CoreActuation
    from flycompile.sim.forward import simulate
    from flycompile.sim.mjmodel import dof_indices, qpos_indices

    mj = compile_for(model, "core", options=CompileOptions(timestep=settings.timestep))
    names = list(model.dof_names)
    free = [d for d in names if d not in prescribe]
    qa_all, va_all = np.array(qpos_indices(mj, names)), np.array(dof_indices(mj, names))
    own = [names.index(d) for d in free]
    pre = [names.index(d) for d in prescribe]
    out = {}
    for mode in ("compiled", "python"):
        with monkeypatch.context() as mp:
            if mode == "python":
                mp.setattr(CoreActuation, "compiled_rows", lambda self, data, members: None)
            act = CoreActuation(model, mj, batch=B)
            datas = [mujoco.MjData(mj) for _ in range(B)]
            for d in datas:
                d.qpos[qa_all] = mo.q[0]
                d.qvel[va_all] = mo.qd[0]
                mujoco.mj_forward(mj, d)
            act.reset(E[:, 0])
            prescribed = None if not pre else (mo.q[:, pre], mo.qd[:, pre], qa_all[pre], va_all[pre])
            run = simulate(act, datas, mo.t, E, settings, qpos=qa_all[own], qvel=va_all[own],
                           q_ref=mo.q[:, own] if q_ref is None else q_ref, applied=applied,
                           applied_dofs=None if applied is None else va_all[pre if pre else own],
                           prescribed=prescribed, progress=progress)
            out[mode] = (run, act.activation.copy(), act.force.copy())
    return out["compiled"], out["python"]


def _same_run(a, b):
    (ra, act_a, f_a), (rb, act_b, f_b) = a, b
    for name in ("q", "qd", "activation", "frames"):
        assert np.array_equal(getattr(ra, name), getattr(rb, name), equal_nan=True), name
    assert ra.steps == rb.steps and ra.instability == rb.instability
    assert np.array_equal(act_a, act_b) and np.array_equal(f_a, f_b)


@pytest.mark.parametrize("case", ["prescribed+applied", "long frames", "progress stretches", "nan reserve",
                                  "nan reference", "one frame"])
def test_compiled_and_python_frame_loops_agree_on_every_output(monkeypatch, case):
    """Every output of simulate (q, qd, activation, frames, steps, instabilities, the actuation's state after):
    the compiled frame loop against the Python loop with the same kernels, edge cases included."""
    from flycompile.sim import steploop

    if not steploop.available():
        pytest.skip("the compiled loop is not available here")
    model = load_model(ROOT / "specs" / "drosophila" / "foreleg.yaml")
    rng = np.random.default_rng(11)
    T, rate, B = {"long frames": (6, 10.0, 2), "progress stretches": (130, 500.0, 2), "one frame": (1, 500.0, 2)}.get(
        case, (40, 500.0, 3))
    mo = _motion(model, T=T, rate=rate)
    E = rng.uniform(0.01, 0.5, size=(B, T, len(model.muscles)))
    E[1, T // 2:] = 1.0  # one member leaves the reference part-way
    s = SimSettings(max_deviation_rad=0.3)
    kw = {}
    if case == "prescribed+applied":
        kw = dict(prescribe=list(model.dof_names)[:3], applied=rng.normal(0, 0.3, (T, 3)))
    elif case == "nan reserve":
        tau = rng.normal(0, 0.2, (T, len(model.dof_names)))
        tau[3:, 2] = np.nan  # non-finite state from frame 3 on
        kw = dict(applied=tau)
    elif case == "nan reference":
        ref = mo.q.copy()
        ref[25:, 4] = np.nan  # numpy's row max is NaN there: no deviation failure, in both loops
        kw = dict(q_ref=ref)
    elif case == "progress stretches":
        kw = dict(progress=True)
    a, b = _simulate_both(monkeypatch, model, mo, E, s, B=B, **kw)
    _same_run(a, b)
    run = a[0]
    if case == "long frames":  # 1000 steps per frame: activation solved in blocks of at most 256 steps
        assert run.steps >= 1000
    if case == "nan reserve":
        assert any(i is not None and i.reason == NON_FINITE for i in run.instability)
    if case in ("prescribed+applied", "progress stretches"):  # members stop at different frames: the batch shrinks
        assert any(i is not None for i in run.instability) and len(set(run.frames.tolist())) >= 2
    if case == "one frame":
        assert run.steps == 0 and np.all(run.frames == 1)


def test_each_instability_reason_is_reported(one_group):
    model = one_group
    mo = _motion(model, T=40)
    A = _excitations(model, mo.n_frames)
    mj = compile_for(model, "core", options=CompileOptions(timestep=1e-4))
    r = forward_replay(model, mj, mo, A, max_speed_rad_s=1.0)
    assert r.instability["reason"].startswith("runaway speed |qd| = ") and r.instability["reason"].endswith(" > 1")
    r = forward_replay(model, mj, mo, A, max_deviation_rad=0.02)
    assert r.instability["reason"].startswith("runaway angle |q - q_ref| = ") and r.instability["reason"].endswith(" > 0.02")
    tau = np.zeros_like(mo.q)
    tau[7:, 1] = np.nan
    r = forward_replay(model, mj, mo, A, reserve_torque=tau)
    assert r.instability["reason"] == NON_FINITE and r.instability["frame"] <= 8
    assert r.instability["dof"] in model.dof_names and np.all(np.isfinite(r.q))
    for ins in (r.instability,):
        assert math.isclose(ins["time_s"], mo.t[ins["frame"]]) and math.isclose(ins["last_good_time_s"], mo.t[ins["frame"] - 1])


def test_check_state_order_and_dof():
    s = SimSettings(max_speed_rad_s=10.0, max_deviation_rad=0.5)
    q, qd, ref = np.zeros(3), np.zeros(3), np.zeros(3)
    assert check_state(q, qd, ref, False, s) is None
    assert check_state(q, qd, ref, True, s) == (NON_FINITE, 0, None)  # MuJoCo's warning alone counts
    bad = q.copy()
    bad[2] = np.nan
    assert check_state(bad, qd + 100.0, ref, False, s)[:2] == (NON_FINITE, 2)  # non-finite comes first
    fast = np.array([0.0, -20.0, 11.0])
    assert check_state(q + 1.0, fast, ref, False, s) == ("runaway speed |qd| = 20 rad/s", 1, 10.0)  # before the angle
    far = np.array([0.1, -0.7, 0.6])
    assert check_state(far, qd, ref, False, s) == ("runaway angle |q - q_ref| = 0.7 rad", 1, 0.5)
    ins = Instability(frame=3, time_s=0.006, last_good_time_s=0.004, dof=1, reason="runaway angle |q - q_ref| = 0.7 rad",
                      limit=0.5)
    assert ins.describe() == "runaway angle |q - q_ref| = 0.7 rad > 0.5"


def test_excitation_plan():
    t = np.array([0.0, 0.002, 0.004, 0.0065])
    plan = ExcitationPlan.build(t, 1e-4, 3)
    assert plan.n_frame.tolist() == [20, 20, 25]
    for k, n in enumerate(plan.n_frame):
        pieces = plan.pieces(k)
        assert sum(ns for ns, _ in pieces) == n
        ends = np.cumsum([0] + [ns for ns, _ in pieces])
        assert [w for _, w in pieces] == pytest.approx((0.5 * (ends[:-1] + ends[1:]) / n).tolist())  # midpoints
    assert [ns for ns, _ in ExcitationPlan.build([0.0, 0.0002], 1e-4, 4).pieces(0)] == [1, 1]  # empty ones skipped
    with pytest.raises(FlycompileError, match="shorter than the timestep"):
        ExcitationPlan.build([0.0, 0.00004], 1e-4, 2)


def test_settings_are_stated_once():
    """Replay's and the fit's configs take the simulation settings as the same top-level keys, from SimSettings."""
    pytest.importorskip("pymoo")
    from flycompile.experiments.fit import FitConfig
    from flycompile.fit.problem import EvalSettings

    keys = set(SimSettings.model_fields)
    assert keys == {"timestep", "actuation", "armature", "excitation_updates_per_frame", "max_speed_rad_s",
                    "max_deviation_rad"}
    for cls in (ReplayConfig, FitConfig, EvalSettings, ReplaySettings):
        assert issubclass(cls, SimSettings) and keys <= set(cls.model_fields)
        for k in keys:
            assert repr(cls.model_fields[k]) == repr(SimSettings.model_fields[k]), (cls, k)
    c = ReplayConfig(motion="m.npz", timestep=2e-4, armature=5e-5, excitation_updates_per_frame=3)
    assert c.sim == SimSettings(timestep=2e-4, armature=5e-5, excitation_updates_per_frame=3)
    f = FitConfig(timestep=2e-4, max_speed_rad_s=100.0)
    assert f.sim == SimSettings(timestep=2e-4, max_speed_rad_s=100.0)
    with pytest.raises(Exception, match="actuation must be 'core'"):
        FitConfig(actuation="native")
    assert updated(c, {"timestep": 1e-4}).timestep == 1e-4 and c.timestep == 2e-4
    with pytest.raises(TypeError, match="unknown setting"):
        updated(SimSettings(), {"time_step": 1e-4})
    with pytest.raises(TypeError, match="unknown setting"):
        forward_replay(None, None, None, None, updates=2)


def test_steploop_does_not_import_the_actuation():
    """The compiled loop and the numpy actuation share muscle/tabulated.py; neither imports the other's module."""
    import subprocess
    import sys

    code = ("import sys, flycompile.sim.steploop, flycompile.muscle.tabulated; "
            "assert 'flycompile.sim.actuation' not in sys.modules, 'steploop imported actuation'")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
