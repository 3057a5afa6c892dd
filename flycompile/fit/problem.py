"""Batched evaluation of muscle-parameter candidates (SO → FD on walking and grooming) and the pymoo Problem.

One :class:`JointEvaluator` per joint (muscle ``group``: ThC, CTr, FTi) evaluates a whole population
(P candidates) as one batch:

1. **Geometry** (vectorised numpy, no MuJoCo call per candidate).  Moving a path point changes the
   muscle's lengths and moment arms.  The skeleton's pose along each reference motion does not depend
   on the candidate, so MuJoCo's kinematics is run once per reference frame (``mj_kinematics`` on the
   joint's compiled MJCF) and its body frames (``xpos``, ``xmat``) and hinge axes (``xaxis``,
   ``xanchor``) are kept.  A candidate's path point p (body frame) is then at ``x = xpos + xmat·p``;
   ``L = Σ|x_{k+1} − x_k|``; for a hinge j that moves the point's body, ``∂x/∂q_j = axis_j × (x −
   anchor_j)`` (MuJoCo's own ``mj_jac`` for hinges), ``∂L/∂q_j = Σ u_k·(∂x_{k+1} − ∂x_k)`` with the
   unit segment directions u_k, moment arm ``r = −∂L/∂q`` (OpenSim sign) and lengthening speed
   ``v = −r·qd``.  Exact (tests compare with MuJoCo's ``ten_length``/``ten_J`` on a model whose
   ``site_pos`` was moved, to 1e-12).
2. **Static optimisation**, exactly the problem of :func:`flycompile.sim.static_opt.static_optimization`
   (p = 2, passive muscle forces, the raised lower bounds, the exact L1 penalty ``W`` on torque deficits
   in units of each DoF's muscle capacity) restricted to the joint's muscles and DoFs — it separates
   exactly, since a joint's muscles have no moment arm about another joint's DoFs — for all P × T frames
   by the same solver (:mod:`flycompile.sim.frame_qp`: DAQP per frame, warm-started along each candidate's
   motion).  Tests check it against :func:`~flycompile.sim.static_opt.static_optimization`.
3. **Forward dynamics**, the loop of :func:`flycompile.sim.forward.simulate` that replay runs too (10 kHz,
   SO activations as excitations interpolated at sub-interval midpoints, the reference Hill core each
   physics step, ``mj_step1`` → core force → ``ctrl = −F`` → ``mj_step2``), all candidates in
   lockstep, each with its own ``MjModel`` copy (``site_pos`` of its moved points) and its own row of
   core parameters.  **Joint isolation**: the joint's own DoFs are free; the other DoFs follow the
   reference — their (q, qd) are reset to the reference at every frame and their inverse-dynamics torque
   (``tau_id − tau_passive``) is applied in between — so a joint's fit does not depend on how well the
   others are fitted (the paper optimised each joint independently with its own muscles).
4. **Objectives** per DoF of the joint (Özdil, Ning et al. 2025): MSE (rad²) and 1 − Pearson r between
   reference and simulated angles over the good reference samples, computed for walking and for
   grooming (the mean over the grooming windows) and summed, so 2 × n_DoF objectives.  One departure:
   a DoF that moves less than ``still_range_deg`` (5°) in a window contributes no 1 − r term from that
   window (:func:`window_objectives`), only its MSE.
5. **Failures** (non-finite state, MuJoCo's bad-acceleration warning, |qd| above ``max_speed_rad_s``,
   |q − q_ref| above ``max_deviation_rad``, non-finite SO) give every objective the value ``penalty``
   and a logged reason; they never stop a run.

Parallelism (:class:`FitProblem`): the population is split into contiguous chunks of about
:data:`CHUNK` candidates (:func:`population_chunks`: a function of the population size only), spread over
local processes (``concurrent.futures``, default all cores) or a Dask cluster (``scheduler`` address).
A candidate's objectives can differ in the last bit with the size of the batch it is vectorised in, so the
chunks never depend on the pool: a fit gives the same bits with any ``workers`` or ``scheduler``, and a
resume may change them (tests/experiments/test_fit.py).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from flycompile.errors import FlycompileError
from flycompile.fit.params import ParamSpace, Ranges
from flycompile.fit.settings import CoreSimSettings
from flycompile.parallel import Pool  # moved to flycompile.parallel; still importable from here

# ----------------------------------------------------------------------------- reference data


@dataclass(frozen=True)
class Window:
    """A reference motion (file) and the part of it used: [start_s, start_s + duration_s) (None: to the end)."""

    motion: str
    start_s: float = 0.0
    duration_s: Optional[float] = None
    motion_leg: Optional[str] = None  # the motion's leg prefix read as `leg` (WindowConfig.motion_leg)
    leg: Optional[str] = None

    @classmethod
    def of(cls, w) -> "Window":
        """The Window of a :class:`~flycompile.fit.settings.WindowConfig`."""
        return cls(w.motion, w.start_s, w.duration_s, w.motion_leg, w.as_leg())


def _window_motion(model, w: Window):
    """The window's motion file in `model`'s DoF order: `motion_leg`'s columns read as `leg`'s, or the model's own
    DoFs (of a one-leg file, or the model's leg's columns of a multi-leg file such as walking_df3d_sixleg.npz)."""
    from flycompile.motion.core import MotionError
    from flycompile.motion.formats import load_motion

    if w.motion_leg:
        return load_motion(w.motion, None).for_leg(model.dof_names, src=w.motion_leg, dst=w.leg, what=w.motion)
    try:
        return load_motion(w.motion, model)
    except MotionError as e:
        if "unknown DoF" not in str(e):
            raise
        try:  # a multi-leg motion: the model's own columns
            return load_motion(w.motion, None).for_leg(model.dof_names, what=w.motion)
        except MotionError:
            raise e from None


@contextlib.contextmanager
def quiet_mujoco_warnings():
    """Collect MuJoCo's warnings (e.g. "Nan, Inf or huge value in QACC") instead of printing them.

    Unstable candidates are expected in a fit and are already detected (non-finite state, MuJoCo's
    bad-acceleration warning counter) and logged with their reason in failures.csv; MuJoCo's default
    handler would also print every one to the console (hundreds of lines a minute).  The previous
    handler is restored on exit, so a user's own handler is left alone.
    """
    import mujoco

    caught: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(caught.append)
    try:
        yield caught
    finally:
        mujoco.set_mju_user_warning(previous)


def load_window(model, w: Window):
    from flycompile.motion.core import Motion

    mo = _window_motion(model, w)
    t = np.asarray(mo.t)
    a = int(np.searchsorted(t, t[0] + w.start_s - 1e-9))
    b = len(t) if w.duration_s is None else int(np.searchsorted(t, t[0] + w.start_s + w.duration_s - 1e-9))
    if b - a < 3:
        raise FlycompileError(f"fit: window {w} of {w.motion} has fewer than 3 frames")
    return Motion(t=t[a:b] - t[a], q=mo.q[a:b], qd=mo.qd[a:b], qdd=mo.qdd[a:b], mask=mo.mask[a:b],
                  dof_names=mo.dof_names, source=mo.source, provenance={**mo.provenance, "frames": [a, b]})


@dataclass
class _Ref:
    """One behaviour window prepared for one joint."""

    kind: str  # "walking" | "grooming"
    motion: object
    tau_net: np.ndarray  # (T, n_dof) all DoFs, uN*mm
    xpos: np.ndarray  # (T, nbody, 3)
    xmat: np.ndarray  # (T, nbody, 3, 3)
    axis: np.ndarray  # (T, Dj, 3)
    anchor: np.ndarray  # (T, Dj, 3)
    good: np.ndarray  # (T,) bool


# ----------------------------------------------------------------------------- batched static optimisation


def static_opt_batch(params, L, V, R, tau_net, *, weight: float = 1e4, solver: str = "daqp", strength: float = 1.0):
    """SO for P candidates × T frames of one joint (params fields (P, n); L, V (P, T, n); R (P, T, n, D); tau (T, D)).

    The formulation of :func:`flycompile.sim.static_opt.static_optimization` (module docstring there);
    returns activations (P, T, n), the number of infeasible frames (P,), of frames the active-set solver
    handed to the interior-point fallback (P,), and each candidate's mean deficit (P,): per frame the largest
    unmet torque on a DoF in units of that DoF's muscle capacity, averaged over the frames (the ``feasibility``
    objective).  Frames are warm-started within a candidate only, so a
    candidate's activations do not depend on the batch it is evaluated in.  ``strength`` < 1 scales every muscle's
    active force (the passive forces stay): the problem of muscles that strong (the fit's ``feasibility_margin``).
    """
    from flycompile.muscle import force_coefficients
    from flycompile.sim.frame_qp import FrameQP, solve_frames

    P, T, n = L.shape
    D = R.shape[-1]
    pe = params.expand_dims(-2)  # (P, 1, n)
    A, Pf = force_coefficients(pe, L, V)
    A = A * strength
    a_min = np.broadcast_to(pe.minimum_activation, (P, 1, n))
    dead = (Pf < 0) & (A + Pf <= 0)
    A = np.where(dead, 0.0, A)
    Pf = np.where(dead, 0.0, Pf)
    with np.errstate(divide="ignore", invalid="ignore"):
        a_zero = np.where((Pf < 0) & (A > 0), -Pf / A, -np.inf)
    lo = np.maximum(a_min, a_zero)
    raised = lo > a_min
    Pf = np.where(A > 0, Pf, np.maximum(Pf, 0.0))
    rhs = tau_net[None] - np.einsum("ptmd,ptm->ptd", R, Pf)
    G = np.transpose(R * A[..., None], (0, 1, 3, 2))  # (P, T, D, n)
    cap = np.max(np.sum(np.abs(G), axis=3), axis=1)  # (P, D) each candidate's own capacity, as static_opt
    scale = np.where(cap > 0, 1.0 / np.where(cap > 0, cap, 1.0), 1.0)
    Gs = G * scale[:, None, :, None]
    bs = rhs * scale[:, None, :]
    qp = FrameQP(Gs.reshape(P * T, D, n), bs.reshape(P * T, D), lo.reshape(P * T, n), float(weight))
    sol = solve_frames(qp, solver=solver, groups=np.repeat(np.arange(P), T))
    a = sol.a.reshape(P, T, n)
    unsolved = np.zeros(P * T, dtype=bool)
    unsolved[list(sol.fallback_frames)] = True
    a = np.clip(a, lo, 1.0)
    at_raised = raised & (a <= lo + 1e-9)
    a = np.where(at_raised, a_min, a)
    F = np.maximum(a * A + Pf, 0.0)
    resid = (tau_net[None] - np.einsum("ptmd,ptm->ptd", R, F)) * scale[:, None, :]
    worst = np.max(np.abs(resid), axis=2)  # (P, T) in units of each DoF's capacity
    infeasible = np.sum(worst > 1e-6, axis=1)
    return a, infeasible, np.sum(unsolved.reshape(P, T), axis=1), np.mean(worst, axis=1)


# ----------------------------------------------------------------------------- the evaluator


class EvalSettings(CoreSimSettings):
    """The simulation settings (:class:`~flycompile.sim.settings.SimSettings`) and the scoring of a candidate."""

    penalty: float = 1e3
    infeasibility_weight: float = 1e4
    still_range_deg: float = 5.0  # a DoF moving less in a window has no 1 − r term from it (window_objectives)
    objectives: str = "paper"  # or "paper+feasibility": one more objective, the mean SO deficit (FitSettings)
    feasibility_margin: float = 1.0  # the feasibility objective's deficit is that of muscles 1/margin as strong

    @property
    def n_objectives(self) -> int:
        """Objectives per DoF (MSE, 1 − r) are 2 × D; the feasibility objective adds one."""
        return 1 if self.objectives == "paper+feasibility" else 0

    @property
    def updates_per_frame(self) -> int:  # the name before SimSettings
        return self.excitation_updates_per_frame


@dataclass
class EvalResult:
    F: np.ndarray  # (P, 2*Dj)
    failed: np.ndarray  # (P,) bool
    reasons: list  # per candidate: None or str
    infeasible_frames: np.ndarray  # (P,) SO infeasible frames over all windows
    q_sim: dict = field(default_factory=dict)  # window index -> (P, T, Dj) (NaN after a failure)
    seconds: dict = field(default_factory=dict)


class JointEvaluator:
    """Evaluate candidates of one joint's muscles on the reference windows (see the module docstring)."""

    def __init__(self, model, group: str, *, walking: list, grooming: list, ranges: Ranges = Ranges(),
                 settings: EvalSettings = EvalSettings()):
        import mujoco

        from flycompile.plugins import CompileOptions
        from flycompile.sim.dynamics import inverse_dynamics
        from flycompile.sim.mjmodel import dof_indices, mjmodel_for, qpos_indices

        self.model, self.group, self.settings = model, group, settings
        names = [m.name for m in model.muscles if m.group == group]
        if not names:
            groups = sorted({m.group for m in model.muscles})
            raise FlycompileError(f"fit: no muscle of group '{group}'. Available groups: {', '.join(groups)}")
        self.muscle_names = tuple(names)
        self.space = ParamSpace.build(model, names, ranges)
        self.sub = dataclasses.replace(model, muscles=tuple(model.muscle(n) for n in names))
        self.mj = mjmodel_for(self.sub, "core", options=CompileOptions(timestep=settings.timestep))
        m = self.mj
        n = len(names)
        if m.ntendon != n or m.nu != n:
            raise FlycompileError("fit: the joint's compiled model must have one tendon and actuator per muscle")
        self.qa = np.array(qpos_indices(m, model.dof_names))
        self.va = np.array(dof_indices(m, model.dof_names))
        # path points: (muscle, point) -> site id, body id, local pos
        self.sites = {}
        for i, nm in enumerate(names):
            mu = model.muscle(nm)
            for k, p in enumerate(mu.path):
                sname = p.name if p.name.startswith(nm + "-") else f"{nm}-{p.name}"
                sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, sname)
                if sid < 0:
                    raise FlycompileError(f"fit: compiled MJCF has no site '{sname}'")
                self.sites[(i, k)] = (sid, int(m.site_bodyid[sid]), np.array(m.site_pos[sid]))
        self.n_points = [len(model.muscle(nm).path) for nm in names]
        # which DoFs move which body (hinge j moves its body and every descendant)
        jb = [int(m.jnt_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, d)]) for d in model.dof_names]

        def descends(b, a):
            while b > 0:
                if b == a:
                    return True
                b = int(m.body_parentid[b])
            return a == 0

        spanned = []
        for j, bj in enumerate(jb):
            for i in range(n):
                flags = {descends(self.sites[(i, k)][1], bj) for k in range(self.n_points[i])}
                if len(flags) > 1:
                    spanned.append(j)
                    break
        self.dofs = tuple(spanned)  # indices into model.dof_names
        self.dof_names = tuple(model.dof_names[j] for j in spanned)
        self.other = tuple(j for j in range(len(model.dof_names)) if j not in spanned)
        self.jnt_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, model.dof_names[j]) for j in spanned]
        # moves[(i, k)][jj]: does DoF jj (of the joint) move point k of muscle i
        self.moves = {key: np.array([descends(v[1], jb[j]) for j in spanned]) for key, v in self.sites.items()}
        # reference windows
        self.refs: list[_Ref] = []
        d = mujoco.MjData(m)
        for kind, wins in (("walking", walking), ("grooming", grooming)):
            for w in wins:
                mo = load_window(model, w)
                inv = inverse_dynamics(self.sub, mo, mjmodel=m, geometry=False)
                T = mo.n_frames
                xpos, xmat = np.empty((T, m.nbody, 3)), np.empty((T, m.nbody, 3, 3))
                axis, anchor = np.empty((T, len(spanned), 3)), np.empty((T, len(spanned), 3))
                d.qpos[:] = m.qpos0
                for t in range(T):
                    d.qpos[self.qa] = mo.q[t]
                    mujoco.mj_kinematics(m, d)
                    xpos[t], xmat[t] = d.xpos, d.xmat.reshape(-1, 3, 3)
                    axis[t], anchor[t] = d.xaxis[self.jnt_ids], d.xanchor[self.jnt_ids]
                self.refs.append(_Ref(kind=kind, motion=mo, tau_net=np.array(inv.tau_net), xpos=xpos, xmat=xmat,
                                      axis=axis, anchor=anchor, good=np.asarray(mo.mask, dtype=bool)))
        self._table = None
        self.mujoco_warnings = 0  # MuJoCo warnings collected during forward dynamics (unstable candidates)

    # ---------------------------------------------------------------- geometry

    def geometry(self, X, ref: _Ref):
        """Lengths (P, T, n) mm, lengthening speeds (P, T, n) mm/s, moment arms (P, T, n, Dj) mm of candidates X."""
        X = np.atleast_2d(X)
        P = len(X)
        off = self.space.offsets(X)
        T = ref.xpos.shape[0]
        n, Dj = len(self.muscle_names), len(self.dofs)
        L = np.zeros((P, T, n))
        dL = np.zeros((P, T, n, Dj))
        for i in range(n):
            pts = []
            for k in range(self.n_points[i]):
                _, b, pos = self.sites[(i, k)]
                local = np.broadcast_to(pos, (P, 3)) + off.get((i, k), 0.0)  # (P, 3)
                x = ref.xpos[None, :, b] + np.einsum("tab,pb->pta", ref.xmat[:, b], local)  # (P, T, 3)
                dx = np.cross(ref.axis[None], x[:, :, None, :] - ref.anchor[None])  # (P, T, Dj, 3)
                dx = dx * self.moves[(i, k)][None, None, :, None]
                pts.append((x, dx))
            for (x0, d0), (x1, d1) in zip(pts[:-1], pts[1:]):
                seg = x1 - x0
                ln = np.linalg.norm(seg, axis=-1)
                u = seg / ln[..., None]
                L[:, :, i] += ln
                dL[:, :, i, :] += np.einsum("pta,ptja->ptj", u, d1 - d0)
        R = -dL
        qd = ref.motion.qd[:, list(self.dofs)]
        V = np.einsum("ptmj,tj->ptm", dL, qd)
        return L, V, R

    # ---------------------------------------------------------------- forward dynamics

    def candidate_models(self, X) -> list:
        """One ``MjModel`` copy per candidate of X, with its moved path points (``site_pos``).

        The copies depend on the candidate only, so :meth:`evaluate` builds them once for all its windows (each
        window steps its own fresh ``MjData``).  Two stages of MuJoCo's step that cannot change anything here
        are switched off in the copies (the checked model ``self.mj`` is left as compiled): collision detection
        when no geom pair can collide (no explicit pairs, no flex, and no geom with a non-zero ``contype`` or
        none with a non-zero ``conaffinity``: MuJoCo's filter ``contype_i & conaffinity_j ||
        contype_j & conaffinity_i`` then rejects every pair, so ``ncon`` is 0 either way), and sensors (the fit
        reads no ``sensordata``, and sensors never feed back into the dynamics).  Same states to the bit
        (results/fit_speed/README.md); about 10 % of a physics step.
        """
        import mujoco

        X = np.atleast_2d(X)
        m0 = self.mj
        off = self.space.offsets(X)
        inert = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        if m0.npair == 0 and m0.nflex == 0 and (not np.any(m0.geom_contype) or not np.any(m0.geom_conaffinity)):
            inert |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        models = []
        for p in range(len(X)):
            mm = copy.copy(m0)
            for (i, k), o in off.items():
                sid, _, pos = self.sites[(i, k)]
                mm.site_pos[sid] = pos + o[p]
            mm.opt.disableflags |= inert
            models.append(mm)
        return models

    def forward(self, X, params, ref: _Ref, activations, models=None):
        """Lockstep FD of P candidates on one window (see :meth:`_forward`), MuJoCo's console warnings collected."""
        with quiet_mujoco_warnings() as caught:
            out = self._forward(X, params, ref, activations, models)
        self.mujoco_warnings += len(caught)
        return out

    def _forward(self, X, params, ref: _Ref, activations, models=None):
        """Lockstep FD of P candidates on one window; returns q (P, T, Dj) (NaN after failure), failure reasons.

        Each candidate steps its own ``MjModel`` copy (its moved path points) with its own row of core
        parameters; the joint's own DoFs are simulated and checked, the others follow the reference with
        their inverse-dynamics torque applied (the loop: :func:`flycompile.sim.forward.simulate`).  ``models``:
        :meth:`candidate_models` of X (built here if not given).
        """
        import mujoco

        from flycompile.muscle.tabulated import CurveTable
        from flycompile.sim.actuation import CoreActuation
        from flycompile.sim.forward import simulate

        X = np.atleast_2d(X)
        P = len(X)
        m0 = self.mj
        models = self.candidate_models(X) if models is None else list(models)
        if len(models) != P:
            raise FlycompileError(f"fit: {len(models)} candidate models for {P} candidates")
        datas = []
        mo = ref.motion
        qa, va = self.qa, self.va
        own, other = list(self.dofs), list(self.other)
        for mm in models:
            dd = mujoco.MjData(mm)
            dd.qpos[:] = mm.qpos0
            dd.qpos[qa] = mo.q[0]
            dd.qvel[va] = mo.qd[0]
            mujoco.mj_forward(mm, dd)
            datas.append(dd)
        if self._table is None:
            self._table = CurveTable()
        act = CoreActuation(self.sub, m0, batch=P, mjmodels=models, params=params, table=self._table)
        act.reset(activations[:, 0, :])
        run = simulate(act, datas, mo.t, activations, self.settings, qpos=qa[own], qvel=va[own], q_ref=mo.q[:, own],
                       applied=ref.tau_net[:, other], applied_dofs=va[other],
                       prescribed=(mo.q[:, other], mo.qd[:, other], qa[other], va[other]), what="fit")
        reasons = [None if ins is None else f"{ref.kind} t = {ins.time_s:.4f} s: {ins.reason}"
                   for ins in run.instability]
        return run.q, reasons

    # ---------------------------------------------------------------- the whole evaluation

    def evaluate(self, X) -> EvalResult:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        P = len(X)
        s = self.settings
        t0 = time.perf_counter()
        geo = [self.geometry(X, ref) for ref in self.refs]
        shortest = np.min(np.stack([g[0].min(axis=1) for g in geo]), axis=0)  # (P, n)
        params = self.space.muscle_params(self.model, self.space.values(X, shortest))
        t1 = time.perf_counter()
        Dj = len(self.dofs)
        reasons: list = [None] * P
        infeas = np.zeros(P, dtype=int)
        per = {"walking": [], "grooming": []}
        deficit = {"walking": [], "grooming": []}
        q_sim = {}
        t_so = t_fd = 0.0
        tm = time.perf_counter()
        models = self.candidate_models(X)  # shared by the windows (each steps fresh MjData)
        t_fd += time.perf_counter() - tm
        for w, (ref, (L, V, R)) in enumerate(zip(self.refs, geo)):
            ta = time.perf_counter()
            tau = ref.tau_net[:, list(self.dofs)]
            a, inf_frames, _, mean_deficit = static_opt_batch(params, L, V, R, tau, weight=s.infeasibility_weight)
            if s.n_objectives and s.feasibility_margin != 1.0:  # scored on weaker muscles; activations as they are
                mean_deficit = static_opt_batch(params, L, V, R, tau, weight=s.infeasibility_weight,
                                                strength=1.0 / s.feasibility_margin)[3]
            infeas += inf_frames
            deficit[ref.kind].append(mean_deficit)
            bad_so = ~np.all(np.isfinite(a), axis=(1, 2))
            a = np.where(np.isfinite(a), a, 0.0)
            tb = time.perf_counter()
            q, rs = self.forward(X, params, ref, a, models)
            t_so += tb - ta
            t_fd += time.perf_counter() - tb
            q_sim[w] = q
            for p in range(P):
                if bad_so[p] and reasons[p] is None:
                    reasons[p] = f"{ref.kind}: static optimisation gave non-finite activations"
                if rs[p] is not None and reasons[p] is None:
                    reasons[p] = rs[p]
            per[ref.kind].append(window_objectives(ref.motion.q[:, list(self.dofs)], q, ref.good,
                                                   still_range=math.radians(s.still_range_deg)))
        F = np.zeros((P, 2 * Dj + s.n_objectives))
        for kind in ("walking", "grooming"):
            if per[kind]:
                F[:, :2 * Dj] += np.mean(np.stack(per[kind]), axis=0)
                if s.n_objectives:  # the mean deficit per behaviour, summed as the tracking terms are
                    F[:, 2 * Dj] += np.mean(np.stack(deficit[kind]), axis=0)
        failed = np.array([r is not None for r in reasons]) | ~np.all(np.isfinite(F), axis=1)
        for p in np.flatnonzero(failed):
            if reasons[p] is None:
                reasons[p] = "non-finite objective"
        F[failed] = s.penalty
        return EvalResult(F=F, failed=failed, reasons=reasons, infeasible_frames=infeas, q_sim=q_sim,
                          seconds={"geometry": t1 - t0, "static_optimization": t_so, "forward_dynamics": t_fd,
                                   "total": time.perf_counter() - t0})


def window_objectives(q_ref, q_sim, good, *, still_range: float = 0.0) -> np.ndarray:
    """(P, 2 D): per DoF MSE (rad²) then per DoF 1 − Pearson r, over the good frames (NaN if the run failed).

    A DoF whose reference moves less than ``still_range`` (rad, peak to peak) in this window gets 0 for its
    1 − r term: the correlation with a nearly constant angle measures its noise, not the movement (the walking
    clip's CTr roll moves 1.8°, against 12–91° for the other DoFs), and it would pull the search and the
    compromise away from the DoFs that move.  Its MSE still counts, so it is still held near the reference.
    """
    r = q_ref[good]
    s = q_sim[:, good]
    mse = np.mean((s - r[None]) ** 2, axis=1)
    rc = r - r.mean(axis=0)
    sc = s - s.mean(axis=1, keepdims=True)
    num = np.sum(sc * rc[None], axis=1)
    den = np.sqrt(np.sum(sc ** 2, axis=1) * np.sum(rc ** 2, axis=0)[None])
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    corr = np.where(np.isfinite(mse), corr, np.nan)
    still = np.ptp(r, axis=0) < still_range if len(r) else np.zeros(r.shape[1], dtype=bool)
    corr = np.where(still[None, :] & np.isfinite(corr), 1.0, corr)
    return np.concatenate([mse, 1.0 - corr], axis=1)


# ----------------------------------------------------------------------------- workers


_CACHE: dict = {}  # (key, thread id) -> JointEvaluator: built once per worker process / thread
_CACHE_LOCK = threading.Lock()


def evaluate_chunk(key: str, setup: dict, X) -> EvalResult:
    """Worker entry point: evaluate X with the (cached) evaluator described by ``setup``; q_sim is dropped."""
    k = (key, threading.get_ident())
    with _CACHE_LOCK:
        ev = _CACHE.get(k)
    if ev is None:
        ev = JointEvaluator(setup["model"], setup["group"], walking=setup["walking"], grooming=setup["grooming"],
                            ranges=setup["ranges"], settings=setup["settings"])
        with _CACHE_LOCK:
            if len(_CACHE) > 8:
                _CACHE.clear()
            _CACHE[k] = ev
    out = ev.evaluate(X)
    out.q_sim = {}
    return out


#: candidates per chunk of a generation.  The chunks are a function of the population size alone, never of the
#: pool: a candidate's objectives can differ in the last bit with the size of the batch it is vectorised in
#: (measured: 3.6e-16 on an FTi MSE between a batch of 6 and of 1, from the muscle curves), so splitting by the
#: number of workers made a fit's answer depend on the machine's cores and a resume with other ``workers`` not
#: continue the same sequence.  4: measured +6 % serial time against one batch of 16 (1 per chunk: +58 %).
CHUNK = 4


def population_chunks(X) -> list:
    """The contiguous chunks a generation X is evaluated in: ceil(P / CHUNK) near-equal parts, whatever the pool."""
    X = np.atleast_2d(X)
    return [c for c in np.array_split(X, max(1, -(-len(X) // CHUNK))) if len(c)]


def evaluate_population(pool: Pool, key: str, setup: dict, X) -> EvalResult:
    """Evaluate X in its :func:`population_chunks` on `pool`'s workers, and join: the same chunks, so the same bits,
    in any pool (serial, processes, Dask)."""
    chunks = population_chunks(X)
    parts = pool.map(evaluate_chunk, chunks, key, setup)
    reasons = []
    for p in parts:
        reasons += list(p.reasons)
    secs = {k2: float(sum(p.seconds.get(k2, 0.0) for p in parts)) for k2 in parts[0].seconds}
    return EvalResult(F=np.concatenate([p.F for p in parts]), failed=np.concatenate([p.failed for p in parts]),
                      reasons=reasons, infeasible_frames=np.concatenate([p.infeasible_frames for p in parts]),
                      seconds=secs)


def make_problem(space: ParamSpace, n_obj: int, evaluate):
    """A pymoo Problem whose ``_evaluate`` calls ``evaluate(X) -> F`` on the whole population at once."""
    from pymoo.core.problem import Problem

    class FitProblem(Problem):
        def __init__(self):
            super().__init__(n_var=space.n_var, n_obj=n_obj, xl=space.xl, xu=space.xu)

        def _evaluate(self, X, out, *args, **kwargs):
            out["F"] = evaluate(X)

    return FitProblem()
