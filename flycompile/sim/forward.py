"""The one forward-dynamics loop: per-frame excitations in, a batch of muscle-driven MuJoCo simulations, instability out.

Owns, for replay (:func:`flycompile.sim.replay.forward_replay`) and the fit's candidate
evaluation (:class:`flycompile.fit.problem.JointEvaluator`):

* **The excitation plan** (:class:`ExcitationPlan`).  Per-frame excitations (e.g. the static
  optimisation's activations) are linearly interpolated in time and held over
  ``excitation_updates_per_frame`` sub-intervals of each frame interval, at the value of each
  sub-interval's midpoint (which is the mean of the linear interpolation over the sub-interval).  A
  frame interval of ``n`` physics steps is cut at ``round(linspace(0, n, updates + 1))``; empty
  sub-intervals are skipped; an interval shorter than one timestep is an error.  Applied generalised
  forces (replay's reserve torques, the fit's inverse-dynamics torques of the joints that follow the
  reference) are interpolated the same way and written to ``qfrc_applied``.
* **Stepping** the batch: B MjData (one MjModel each, or one shared) in lockstep with ``core`` or
  ``native`` actuation (:mod:`flycompile.sim.actuation`; ``core`` uses the compiled loop of
  :mod:`flycompile.sim.steploop` where available, else numpy — the same equations).  Members that
  became unstable stop; the others go on.
* **Prescribed DoFs** (optional): DoFs that follow the reference — their (q, qd) are set to the
  reference at the start of every frame interval (the fit's joint isolation).
* **Instability checks** after every frame, on the simulated (checked) DoFs, in this order
  (:func:`check_state`): non-finite state or MuJoCo's bad-acceleration warning (after which MuJoCo
  silently resets the state); |qd| above ``max_speed_rad_s``; |q − q_ref| above ``max_deviation_rad``.
  A member stops at its first instability, reported with the frame, time, DoF and reason
  (:class:`Instability`); the frames before it are kept, the later ones are NaN.

Timing: ``mj_step1`` → force → ``mj_step2`` per physics step for ``core`` (see :mod:`flycompile.sim.actuation`).

Two implementations of the frame loop, the same operations in the same order: with ``core`` actuation where
the compiled loop is available (:func:`flycompile.sim.steploop.available`) the whole loop runs compiled
(:func:`flycompile.sim.steploop.run_frames`, one call per stretch of frames without a failure; the reasons
are named here by :func:`check_state` from the same state), otherwise the Python loop below.  They give the
same numbers to the bit as the Python loop stepping with the same compiled kernels (tests/sim/test_forward.py;
benchmarks/fit_equivalence.py on the fit's candidates); the numpy kernels (no numba, ``FLYCOMPILE_JIT=0``)
agree with those to round-off (tests/sim/test_steploop.py).  The compiled loop took the fit's CPU time per
evaluation to 0.63–0.65× (results/fit_speed/README.md).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.sim.settings import SimSettings

__all__ = ["NON_FINITE", "ExcitationPlan", "ForwardRun", "Instability", "check_state", "simulate"]

NON_FINITE = "non-finite state (NaN/Inf or MuJoCo bad-acceleration warning)"


# ----------------------------------------------------------------------------- the excitation plan


@dataclass(frozen=True)
class ExcitationPlan:
    """Physics steps per frame interval and, per interval, its sub-intervals ``(steps, weight of frame k+1)``."""

    n_frame: np.ndarray  # (T-1,) physics steps of each frame interval
    by_length: dict  # steps of an interval -> ((steps, w), ...) of its non-empty sub-intervals

    @classmethod
    def build(cls, t, timestep: float, updates_per_frame: int, *, what: str = "forward dynamics") -> ExcitationPlan:
        t = np.asarray(t)
        dt = float(timestep)
        n_frame = np.rint(np.diff(t) / dt).astype(int)
        if np.any(n_frame < 1):
            k = int(np.argmax(n_frame < 1))
            raise FlycompileError(f"{what}: frame interval {t[k + 1] - t[k]!r} s is shorter than the "
                                  f"timestep {dt!r} s")
        plans = {}
        for n_total in set(n_frame.tolist()):
            cuts = np.linspace(0, n_total, updates_per_frame + 1).round().astype(int)
            plans[n_total] = tuple((int(cuts[j + 1] - cuts[j]), 0.5 * (cuts[j] + cuts[j + 1]) / n_total)
                                   for j in range(updates_per_frame) if cuts[j + 1] > cuts[j])
        return cls(n_frame=n_frame, by_length=plans)

    def pieces(self, k: int) -> tuple:
        """The sub-intervals ``(steps, w)`` of frame interval k; hold ``(1 − w)·x[k] + w·x[k+1]`` over each."""
        return self.by_length[int(self.n_frame[k])]


def interpolate(x, k: int, w, axis_first: bool = True):
    """``(1 − w)·x[k] + w·x[k+1]`` (the value at a sub-interval's midpoint) along x's frame axis."""
    if axis_first:
        return (1.0 - w) * x[k] + w * x[k + 1]
    return (1.0 - w) * x[:, k] + w * x[:, k + 1]


def _held_dense(plan: ExcitationPlan, x, *, axis_first: bool) -> tuple[np.ndarray, np.ndarray]:
    """Every sub-interval's :func:`interpolate` value ``(1 − w)·x[k] + w·x[k+1]``, as one array.

    Returns ``(steps, values)``: ``steps`` (T-1, J) the physics steps of sub-interval j of frame interval k (0:
    none; J the most sub-intervals of an interval), ``values`` (T-1, J, ...) their values.  Computed for all
    intervals of one length at once (numpy's elementwise products and sums give the same numbers as
    :func:`interpolate` frame by frame): this takes the interpolation out of the per-frame loop, whose Python
    overhead was a third of a fit evaluation's time at the fit's chunk size (results/fit_speed/README.md).
    """
    xs = np.asarray(x, dtype=float)
    xs = xs if axis_first else np.moveaxis(xs, 1, 0)  # frames first
    n_int = len(plan.n_frame)
    J = max((len(p) for p in plan.by_length.values()), default=0)  # 0: one frame, no interval
    steps = np.zeros((n_int, J), dtype=np.int64)
    vals = np.zeros((n_int, J) + xs.shape[1:])
    for length, pieces in plan.by_length.items():
        ks = np.flatnonzero(plan.n_frame == length)
        for j, (ns, w) in enumerate(pieces):
            steps[ks, j] = ns
            vals[ks, j] = (1.0 - w) * xs[ks] + w * xs[ks + 1]
    return steps, vals


def _held_values(plan: ExcitationPlan, x, *, axis_first: bool) -> list:
    """Per frame interval k, the tuple of :func:`interpolate` values of its sub-intervals (:func:`_held_dense`)."""
    steps, vals = _held_dense(plan, x, axis_first=axis_first)
    return [tuple(vals[k, j] for j in range(len(plan.pieces(k)))) for k in range(len(plan.n_frame))]


# ----------------------------------------------------------------------------- instability


@dataclass(frozen=True)
class Instability:
    """Where and why a simulation became unstable: at frame ``frame`` (time ``time_s``), DoF ``dof``."""

    frame: int
    time_s: float
    last_good_time_s: float
    dof: int  # index into the checked DoFs
    reason: str  # e.g. "runaway speed |qd| = 2146 rad/s"
    limit: float | None = None  # the threshold exceeded (None: non-finite state)

    def describe(self) -> str:
        """The reason with its threshold, e.g. ``runaway speed |qd| = 2146 rad/s > 2000``."""
        return self.reason if self.limit is None else f"{self.reason} > {self.limit:g}"


def check_state(q, qd, q_ref, bad_acceleration: bool, settings: SimSettings):
    """The first instability of one state, as ``(reason, DoF index, limit)``, or None (order: module docstring)."""
    if bad_acceleration or not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
        bad = np.flatnonzero(~np.isfinite(q) | ~np.isfinite(qd))
        return NON_FINITE, int(bad[0]) if len(bad) else int(np.argmax(np.abs(qd))), None
    spd = np.abs(qd)
    dev = np.abs(q - q_ref)
    if spd.max() > settings.max_speed_rad_s:
        j = int(np.argmax(spd))
        return f"runaway speed |qd| = {float(spd[j]):.4g} rad/s", j, settings.max_speed_rad_s
    if dev.max() > settings.max_deviation_rad:
        j = int(np.argmax(dev))
        return f"runaway angle |q - q_ref| = {float(dev[j]):.4g} rad", j, settings.max_deviation_rad
    return None


# ----------------------------------------------------------------------------- the loop


@dataclass
class ForwardRun:
    """Trajectories of a batch of B simulations over T frames (NaN after a member's instability)."""

    q: np.ndarray  # (B, T, D) angles of the checked DoFs
    qd: np.ndarray  # (B, T, D)
    activation: np.ndarray  # (B, T, n) activation state at each frame
    instability: list  # (B,) Instability or None
    frames: np.ndarray  # (B,) frames simulated before any instability (including frame 0)
    steps: int  # physics steps of the batch (a step of several members counts once)
    seconds: float


def simulate(actuation, datas: Sequence, t, excitations, settings: SimSettings, *, qpos: Sequence[int],
             qvel: Sequence[int], q_ref, applied=None, applied_dofs: Sequence[int] | None = None,
             prescribed: tuple | None = None, progress: bool = False, what: str = "forward dynamics") -> ForwardRun:
    """Run the batch open loop from `datas`' current state (frame 0, set by the caller) over the frame times `t` (T,).

    ``actuation``: a :class:`~flycompile.sim.actuation.CoreActuation` or
    :class:`~flycompile.sim.actuation.NativeActuation` for the B MjData `datas`, its activation state set;
    ``excitations`` (B, T, n) per frame; ``qpos``/``qvel``: MjData indices of the checked DoFs and
    ``q_ref`` (T, D) their reference angles; ``applied`` (T, A): generalised forces on the MjData DoF
    indices ``applied_dofs``; ``prescribed``: ``(q (T, P), qd (T, P), qpos indices, qvel indices)`` of DoFs
    that follow the reference.  Only ``settings``' excitation plan and instability limits are used here
    (the timestep is the compiled model's); ``what`` names the caller in errors.
    """
    import mujoco

    t = np.asarray(t)
    T = len(t)
    B = len(datas)
    E = np.asarray(excitations, dtype=float)
    n = E.shape[-1]
    if E.shape != (B, T, n):
        raise FlycompileError(f"{what}: excitations have shape {E.shape}, expected {(B, T, n)}")
    plan = ExcitationPlan.build(t, actuation.mjmodel.opt.timestep, settings.excitation_updates_per_frame, what=what)
    qa, va = np.asarray(qpos, dtype=int), np.asarray(qvel, dtype=int)
    ref_q = np.asarray(q_ref)
    D = len(qa)
    q_out = np.full((B, T, D), np.nan)
    qd_out = np.full((B, T, D), np.nan)
    a_out = np.full((B, T, n), np.nan)
    for p, d in enumerate(datas):
        q_out[p, 0], qd_out[p, 0] = d.qpos[qa], d.qvel[va]
    a_out[:, 0] = actuation.activations(datas)
    if prescribed is not None:
        pq, pqd, p_q, p_v = prescribed
    bad_acc = int(mujoco.mjtWarning.mjWARN_BADQACC)
    instability: list = [None] * B
    frames = np.ones(B, dtype=int)
    alive = list(range(B))
    steps = 0
    it = range(T - 1)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="forward dynamics", unit="frame", leave=False)
    rows = actuation.compiled_rows(datas, alive) if hasattr(actuation, "compiled_rows") else None
    if rows is not None:  # the whole frame loop compiled (flycompile.sim.steploop.run_frames): the same numbers
        t0 = time.perf_counter()
        steps = _simulate_compiled(actuation, rows, datas, plan, E, settings, t, qa, va, ref_q, applied, applied_dofs,
                                   prescribed, it, q_out, qd_out, a_out, frames, instability)
        return ForwardRun(q=q_out, qd=qd_out, activation=a_out, instability=instability, frames=frames, steps=steps,
                          seconds=time.perf_counter() - t0)
    held_u = _held_values(plan, E, axis_first=False)  # per frame interval: (B, n) per sub-interval
    held_tq = None if applied is None else _held_values(plan, np.asarray(applied, dtype=float), axis_first=True)
    max_speed, max_dev = settings.max_speed_rad_s, settings.max_deviation_rad
    t0 = time.perf_counter()
    for k in it:
        if not alive:
            break
        if prescribed is not None:  # these DoFs follow the reference (the fit's joint isolation)
            for p in alive:
                datas[p].qpos[p_q] = pq[k]
                datas[p].qvel[p_v] = pqd[k]
        sel = None if len(alive) == B else alive
        for j, (ns, _) in enumerate(plan.pieces(k)):
            u = held_u[k][j]  # (B, n) at the sub-interval's midpoint
            if held_tq is not None:
                tq = held_tq[k][j]
                for p in alive:
                    datas[p].qfrc_applied[applied_dofs] = tq
            actuation.step(datas, u, ns, active=sel)
            steps += ns
        act_now = actuation.activations(datas)
        # the checks of check_state for all live members at once; check_state itself names the reason of
        # those that fail (the same conditions in the same order, so the same members stop)
        q = np.stack([datas[p].qpos[qa] for p in alive])
        qd = np.stack([datas[p].qvel[va] for p in alive])
        bad = np.array([datas[p].warning[bad_acc].number > 0 for p in alive])
        with np.errstate(invalid="ignore"):
            flag = bad | ~np.all(np.isfinite(q), axis=1) | ~np.all(np.isfinite(qd), axis=1)
            flag |= (np.max(np.abs(qd), axis=1) > max_speed) | (np.max(np.abs(q - ref_q[k + 1]), axis=1) > max_dev)
        if flag.any():
            for i in np.flatnonzero(flag):
                p = alive[i]
                reason, j, limit = check_state(q[i], qd[i], ref_q[k + 1], bool(bad[i]), settings)
                instability[p] = Instability(frame=int(k + 1), time_s=float(t[k + 1]), last_good_time_s=float(t[k]),
                                             dof=j, reason=reason, limit=limit)
            keep = ~flag
            alive = [p for p, ok in zip(alive, keep) if ok]
            q, qd = q[keep], qd[keep]
        if alive:
            q_out[alive, k + 1], qd_out[alive, k + 1] = q, qd
            a_out[alive, k + 1] = act_now[alive]
            frames[alive] = k + 2
    return ForwardRun(q=q_out, qd=qd_out, activation=a_out, instability=instability, frames=frames, steps=steps,
                      seconds=time.perf_counter() - t0)


_PROGRESS_FRAMES = 50  # frame intervals per compiled call when a progress bar is shown


def _simulate_compiled(actuation, rows, datas, plan, E, settings, t, qa, va, ref_q, applied, applied_dofs, prescribed,
                       it, q_out, qd_out, a_out, frames, instability) -> int:
    """:func:`simulate`'s frame loop as one compiled call per stretch of frames without a failure; returns the steps.

    The compiled loop (:func:`flycompile.sim.steploop.run_frames`) makes the Python loop's operations in its
    order; it returns at the first frame where a member fails, whose reason :func:`check_state` names here
    from the same state, and goes on with the others.  Why: the Python loop's overhead was 20–28 % of a fit
    evaluation (results/fit_speed/README.md).
    """
    import mujoco

    from flycompile.sim import steploop

    run = steploop.frame_runner()
    bad_acc = int(mujoco.mjtWarning.mjWARN_BADQACC)
    B = len(datas)
    m = actuation.mjmodel
    n_q, n_v = int(m.nq), int(m.nv)
    T = len(t)
    piece_steps, held_u = _held_dense(plan, E, axis_first=False)  # (T-1, J), (T-1, J, B, n)
    idx = np.zeros(0, dtype=np.intp)
    if applied is None:
        held_tq, a_dofs = np.zeros((len(plan.n_frame), piece_steps.shape[1], 0)), idx
    else:
        a_dofs = np.ascontiguousarray(np.atleast_1d(applied_dofs), dtype=np.intp)
        tq = np.asarray(applied, dtype=float)
        if tq.ndim == 1:  # one value per frame for one DoF, or broadcast as the Python loop's assignment would
            tq = tq[:, None]
        held_tq = _held_dense(plan, np.ascontiguousarray(np.broadcast_to(tq, (T, len(a_dofs)))), axis_first=True)[1]
    if prescribed is None:
        pq = pqd = np.zeros((T, 0))
        p_q = p_v = idx
    else:
        pq, pqd, p_q, p_v = prescribed
        p_q = np.ascontiguousarray(np.atleast_1d(p_q), dtype=np.intp)
        p_v = np.ascontiguousarray(np.atleast_1d(p_v), dtype=np.intp)
        pq = np.ascontiguousarray(np.broadcast_to(np.asarray(pq, dtype=float).reshape(T, -1), (T, len(p_q))))
        pqd = np.ascontiguousarray(np.broadcast_to(np.asarray(pqd, dtype=float).reshape(T, -1), (T, len(p_v))))
    qa, va = np.ascontiguousarray(qa, dtype=np.intp), np.ascontiguousarray(va, dtype=np.intp)
    ref = np.ascontiguousarray(ref_q, dtype=float)
    n = E.shape[-1]
    # run_frames reads and writes MjData through raw addresses with no bounds checks: every shape and index first
    for name, ix, size in (("qpos", qa, n_q), ("qvel", va, n_v), ("prescribed qpos", p_q, n_q),
                           ("prescribed qvel", p_v, n_v), ("applied", a_dofs, n_v)):
        if len(ix) and (ix.min() < 0 or ix.max() >= size):
            raise FlycompileError(f"forward dynamics: {name} indices {ix.tolist()} outside 0..{size - 1}")
    if ref.shape != (T, len(qa)) or len(qa) != len(va):
        raise FlycompileError(f"forward dynamics: q_ref has shape {ref.shape}, expected {(T, len(qa))}")
    if n != rows["act"].shape[1]:
        raise FlycompileError(f"forward dynamics: excitations for {n} muscles, the actuation has {rows['act'].shape[1]}")
    max_speed, max_dev = float(settings.max_speed_rad_s), float(settings.max_deviation_rad)
    bar = it if hasattr(it, "update") else None  # a tqdm bar over the frame intervals, or None
    alive = list(range(B))
    k, steps = 0, 0
    while alive and k < T - 1:
        members = np.asarray(alive, dtype=np.intp)
        st = steploop.state_addresses([datas[p] for p in alive], bad_acc)
        P = len(alive)
        u = np.empty((P, n))
        ends = np.empty((rows["kmax"], P, n))
        flag = np.zeros(P, dtype=np.bool_)
        while k < T - 1:
            k1 = T - 1 if bar is None else min(T - 1, k + _PROGRESS_FRAMES)
            k_next, ns = run(k, k1, members, rows["mp"], rows["dp"], rows["ten"], rows["vel"], rows["ctrl"], *st,
                             rows["ten_ids"], rows["act_ids"], rows["prm"], rows["act"], rows["tau_a"], rows["tau_d"],
                             rows["a_min"], rows["dt"], n_q, n_v, piece_steps, held_u, held_tq, a_dofs, pq, pqd, p_q,
                             p_v, qa, va, ref, max_speed, max_dev, u, ends, rows["force"], q_out, qd_out, a_out,
                             frames, flag, *rows["table"])
            steps += int(ns)
            if bar is not None:
                bar.update(int(k_next - k))
            k = int(k_next)
            if flag.any():
                break
        actuation.store_rows(members, rows)
        if not flag.any():
            break
        for i in np.flatnonzero(flag):  # name each failure from the same state (check_state's order)
            p = alive[i]
            d = datas[p]
            reason, j, limit = check_state(d.qpos[qa], d.qvel[va], ref[k], d.warning[bad_acc].number > 0, settings)
            instability[p] = Instability(frame=int(k), time_s=float(t[k]), last_good_time_s=float(t[k - 1]),
                                         dof=j, reason=reason, limit=limit)
        alive = [p for p, bad in zip(alive, flag) if not bad]
        if alive:
            rows = actuation.compiled_rows(datas, alive)
    if bar is not None and hasattr(bar, "close"):
        bar.close()
    return steps
