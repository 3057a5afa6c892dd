"""Static optimisation as OpenSim defines it, for all frames of a motion at once, with a real QP/NLP solver.

Owns the muscle-redundancy problem of the ``replay`` experiment.  For every frame t and DoF j
(OpenSim ``StaticOptimization``; Anderson & Pandy 2001; Crowninshield & Brand 1981)::

    minimise   Σ_t Σ_i a_ti^p  (+ Σ_t Σ_j |x_tj|^p for reserve actuators)
    subject to Σ_i r_tij · F_i(a_ti, l_ti, v_ti) + τ_passive,tj + R_j x_tj = τ_ID,tj
               a_min,i ≤ a_ti ≤ 1

* ``r`` are the moment arms (OpenSim sign, −∂L/∂q, from MuJoCo's ``ten_J``:
  :class:`flycompile.momentarm.MujocoMomentArms`), ``l``, ``v`` the muscle-tendon length and
  lengthening speed (``v = −r·qd``), ``τ_ID`` and ``τ_passive`` from :mod:`flycompile.sim.dynamics`.
* ``F`` is the reference Hill core (rigid-tendon Millard 2012, :func:`flycompile.muscle.force_coefficients`),
  affine in activation: ``F = a·A(l, v) + P(l, v)`` with ``A = F_max f_L f_V cos α`` and
  ``P = F_max (f_PE + β ṽ) cos α``.  ``passive_muscle_forces=False`` drops ``P``: that is
  OpenSim 4.6's own formulation (``StaticOptimizationTarget`` overrides each muscle's whole force
  by ``a · calcInextensibleTendonActiveFiberForce(s, 1)`` = ``a·A``), used for the peer check.
* The core clamps ``F = max(0, a·A + P)`` (fibres cannot push; ``P < 0`` only through fibre damping
  while shortening).  So that ``F`` stays affine the lower bound on ``a`` is raised to where
  ``a·A + P ≥ 0`` (``−P/A``); every activation in ``[a_min, −P/A]`` gives the same force 0, so a
  muscle that ends at that raised bound is reported at ``a_min`` (same forces, lower cost).  Where
  even ``a = 1`` gives ``A + P ≤ 0`` (fast shortening, f_V ≈ 0) the muscle makes no force at that
  frame whatever its activation: it is reported at ``a_min`` with force 0.
* Reserve actuators (optional, per DoF, optimal torque ``R_j`` in µN·mm, OpenSim's
  ``CoordinateActuator``): their controls ``x`` enter the cost like activations and are unbounded.
  Their torques are reported, never hidden.
* Infeasible frames (no activations in the bounds meet the torques): without reserves the
  equality is made elastic with an exact L1 penalty, ``+ W Σ (s⁺ + s⁻)`` on slack torques in
  units of each DoF's muscle capacity (W = ``infeasibility_weight``).  An exact penalty leaves
  every feasible frame's solution unchanged when W exceeds the constraint's multiplier, and
  minimises the torque deficit elsewhere; frames with slack above ``feasibility_tol`` are reported
  with their residual torque per DoF.
* Solvers (:mod:`flycompile.sim.frame_qp`): p = 2 is a convex QP, block diagonal over the frames (no
  variable couples two frames), so the batch's solution is exactly the frames' own solutions.
  ``solver="daqp"`` (default) solves each frame's dense QP by the dual active-set solver DAQP
  (Arnström et al. 2022), warm-started from the previous frame; ``solver="piqp"`` solves the whole
  batch as one sparse QP by the proximal interior-point solver PIQP (Schwan et al. 2023) to 1e-9.
  Measured on the walking clip of the bundled foreleg: DAQP 5–7 ms, exact to round-off on its
  active set; PIQP 30–60 iterations and 22–39 ms; OSQP's ADMM needed 5e4–2e5 iterations and 10–30 s
  with the elastic L1 terms; Clarabel ~0.1 s.  p ≠ 2: one sparse NLP over all frames by SciPy's
  ``trust-constr`` (exact gradient and diagonal Hessian), started from the p = 2 solution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Mapping, Optional, Union

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.sim.dynamics import MuscleGeometry
from flycompile.sim.frame_qp import FrameQP, solve_frames


def muscle_params(model, names=None):
    """:class:`flycompile.muscle.MuscleParams` of the Model's muscles (arrays in muscle order)."""
    from flycompile.muscle.from_model import params_from_model

    return params_from_model(model, names, purpose="static optimisation")


def muscle_geometry(model, motion, *, mjmodel=None) -> MuscleGeometry:
    """Lengths, speeds (v = dL/dt = −Σ_j r_j qd_j) and moment arms along `motion` by
    :class:`flycompile.momentarm.MujocoMomentArms` (the same numbers :func:`flycompile.sim.dynamics.inverse_dynamics`
    reads in its own pass; kept as an independent path for tests)."""
    from flycompile.sim.momentarm import MujocoMomentArms

    ma = MujocoMomentArms(model, mjmodel=mjmodel)
    L, R = ma.evaluate(motion.q)
    V = -np.einsum("tmd,td->tm", R, motion.qd)
    return MuscleGeometry(muscle_names=tuple(ma.muscles), lengths=L, velocities=V, moment_arms=R)


@dataclass(frozen=True, eq=False)
class StaticOptResult:
    """Static optimisation of T frames, M muscles, D DoFs (forces µN, torques µN·mm)."""

    t: np.ndarray
    muscle_names: tuple[str, ...]
    dof_names: tuple[str, ...]
    activations: np.ndarray  # (T, M)
    forces: np.ndarray  # (T, M) F = max(0, a A + P)
    active_coef: np.ndarray  # (T, M)
    passive_force: np.ndarray  # (T, M) (zeros when passive_muscle_forces is off)
    muscle_torque: np.ndarray  # (T, D) Σ r F
    reserve_torque: np.ndarray  # (T, D) zeros without reserves
    residual_torque: np.ndarray  # (T, D) τ_ID − τ_passive − muscles − reserves (≈ 0 on feasible frames)
    infeasible: tuple[int, ...]  # frame indices
    exponent: float
    solver: str
    status: str
    seconds: float
    info: dict = field(default_factory=dict)

    def infeasible_report(self, limit: int = 20) -> list[dict]:
        out = []
        for k in self.infeasible[:limit]:
            res = self.residual_torque[k]
            j = int(np.argmax(np.abs(res)))
            out.append({"frame": int(k), "time_s": float(self.t[k]), "worst_dof": self.dof_names[j],
                        "residual_torque_uNmm": {d: float(r) for d, r in zip(self.dof_names, res)}})
        return out

    def reserve_report(self) -> dict:
        r = self.reserve_torque
        return {d: {"max_abs_uNmm": float(np.max(np.abs(r[:, j]), initial=0.0)),
                    "rms_uNmm": float(np.sqrt(np.mean(r[:, j] ** 2))) if len(r) else 0.0,
                    "frames_used": int(np.sum(np.abs(r[:, j]) > 1e-9))}
                for j, d in enumerate(self.dof_names)}


def reserve_vector(reserves, dof_names) -> Optional[np.ndarray]:
    """Each DoF's reserve optimal torque (0: none) from replay's ``reserves`` setting (None, one torque for every DoF,
    or {DoF: torque}); None without reserves.  A name not in `dof_names` or a torque ≤ 0 is a FlycompileError."""
    if reserves is None or reserves is False:
        return None
    if isinstance(reserves, (int, float)):
        if not reserves > 0:
            raise FlycompileError(f"reserve optimal torque must be > 0 µN·mm, got {reserves!r}")
        return np.full(len(dof_names), float(reserves))
    out = np.zeros(len(dof_names))
    for k, v in dict(reserves).items():
        if k not in dof_names:
            from flycompile.errors import suggest

            raise FlycompileError("reserves: " + suggest(k, dof_names, "DoF"))
        if not float(v) > 0:
            raise FlycompileError(f"reserves: optimal torque of '{k}' must be > 0 µN·mm, got {v!r}")
        out[dof_names.index(k)] = float(v)
    return out


def static_optimization(model, motion, inv, geometry: Optional[MuscleGeometry] = None, *, exponent: float = 2.0,
                        passive_muscle_forces: bool = True,
                        reserves: Union[None, float, Mapping[str, float]] = None,
                        infeasibility_weight: float = 1e4, feasibility_tol: float = 1e-6,
                        eps: float = 1e-9, max_iter: int = 500, params=None, solver: str = "daqp",
                        progress=None) -> StaticOptResult:
    """Solve static optimisation for every frame of `motion` (see the module docstring).

    `inv` is the :class:`flycompile.sim.dynamics.InverseDynamics` of `motion`; `geometry` its
    :class:`MuscleGeometry` (default: ``inv.geometry``).  ``reserves``: None, one optimal torque (µN·mm) for every DoF, or
    {DoF: optimal torque} (only those DoFs get one).  ``solver``: ``"daqp"`` or ``"piqp"``
    (:data:`flycompile.sim.frame_qp.SOLVERS`); both solve the same problem.  ``progress``: an optional
    callable called with the number of frames solved since its last call (a tqdm bar's ``update``).
    """
    from flycompile.muscle import force_coefficients

    t0 = time.perf_counter()
    if not exponent >= 1.0:
        raise FlycompileError(f"activation exponent must be >= 1 (convex cost), got {exponent!r}")
    geometry = geometry if geometry is not None else inv.geometry
    if geometry is None:
        raise FlycompileError("static optimisation needs the muscle geometry (inverse_dynamics(..., geometry=True))")
    if tuple(geometry.muscle_names) != tuple(model.muscle_names):
        raise FlycompileError("static optimisation: the geometry's muscles are not the model's")
    p = params if params is not None else muscle_params(model)
    names = tuple(model.muscle_names)
    dofs = tuple(model.dof_names)
    R = geometry.moment_arms
    T, M, D = R.shape
    A, P = force_coefficients(p, geometry.lengths, geometry.velocities)
    if not passive_muscle_forces:
        P = np.zeros_like(P)
    a_min = np.broadcast_to(p.minimum_activation, (M,))
    # where even a = 1 gives a A + P <= 0 (fast shortening: f_V ~ 0 while the damping force is negative)
    # the force is 0 for every activation: such a muscle is out of the problem at that frame
    dead = (P < 0) & (A + P <= 0)
    A = np.where(dead, 0.0, A)
    P = np.where(dead, 0.0, P)
    # lower bound where a A + P >= 0 (see docstring); A == 0 (clamped fibre) leaves only a_min
    with np.errstate(divide="ignore", invalid="ignore"):
        a_zero = np.where((P < 0) & (A > 0), -P / A, -np.inf)
    lo = np.maximum(a_min[None, :], a_zero)
    raised = lo > a_min[None, :]
    # where A = 0 (no active force: f_L = 0 or clamped fibre) the force is max(0, P) whatever a is
    P = np.where(A > 0, P, np.maximum(P, 0.0))
    rhs = inv.tau_id - inv.tau_passive - np.einsum("tmd,tm->td", R, P)
    # constraint coefficients G[t, j, m] = r_tmj A_tm ; scale rows by each DoF's muscle capacity
    G = np.transpose(R * A[:, :, None], (0, 2, 1))  # (T, D, M)
    cap = np.max(np.sum(np.abs(G), axis=2), axis=0)  # (D,)
    scale = np.where(cap > 0, 1.0 / np.where(cap > 0, cap, 1.0), 1.0)
    Gs = G * scale[None, :, None]
    bs = rhs * scale[None, :]
    Rres = reserve_vector(reserves, dofs)
    res_dofs = np.flatnonzero(Rres > 0) if Rres is not None else np.array([], dtype=int)
    nres = len(res_dofs)
    C = None
    if nres:
        C = np.zeros((D, nres))
        C[res_dofs, np.arange(nres)] = Rres[res_dofs] * scale[res_dofs]
    elastic = np.ones(D, dtype=bool)
    elastic[res_dofs] = False  # DoFs with a reserve need no slack
    bad_in = np.flatnonzero(~(np.all(np.isfinite(Gs), axis=(1, 2)) & np.all(np.isfinite(bs), axis=1)))
    if len(bad_in):
        raise FlycompileError(f"static optimisation: non-finite torques or muscle geometry at {len(bad_in)} frame(s), "
                              f"first t = {float(np.asarray(motion.t)[bad_in[0]]):.6g} s (frame {int(bad_in[0])}); "
                              "check the motion's angles and derivatives there")
    qp = FrameQP(Gs, bs, lo, float(infeasibility_weight), C, elastic)

    info: dict = {"frames": T, "muscles": M, "dofs": D, "variables": T * (M + nres + 2 * int(elastic.sum())),
                  "constraints": T * D, "raised_lower_bounds": int(raised.sum()), "muscles_without_force": int(dead.sum())}
    sol = solve_frames(qp, solver=solver, eps=eps, max_iter=max_iter, progress=progress)
    info["qp_iterations"] = int(np.max(sol.iterations, initial=0))
    info["qp_iterations_total"] = int(np.sum(sol.iterations))
    if sol.fallback_frames:
        info["qp_fallback_frames"] = list(sol.fallback_frames)
    status, solver_name = "solved", sol.solver
    a, xc = sol.a, sol.x
    if exponent != 2.0:
        a, xc, status, solver_name = _solve_nlp(qp, exponent, sol, info=info)

    a = np.clip(a, lo, 1.0)
    # a muscle at its raised bound makes no force; report a_min (see docstring)
    at_raised = raised & (a <= lo + 1e-9)
    a[at_raised] = np.broadcast_to(a_min, a.shape)[at_raised]
    F = np.maximum(a * A + P, 0.0)
    x = np.zeros((T, D))
    if nres:
        x[:, res_dofs] = xc * Rres[res_dofs][None, :]
    mus_tau = np.einsum("tmd,tm->td", R, F)
    residual = inv.tau_id - inv.tau_passive - mus_tau - x
    bad = np.flatnonzero(np.max(np.abs(residual) * scale[None, :], axis=1) > feasibility_tol)
    info["max_normalised_residual_feasible"] = float(np.max(
        np.abs(np.delete(residual, bad, axis=0)) * scale[None, :], initial=0.0))
    info["dof_capacity_uNmm"] = {d: float(c) for d, c in zip(dofs, cap)}
    return StaticOptResult(t=np.array(motion.t), muscle_names=names, dof_names=dofs, activations=a, forces=F,
                           active_coef=A, passive_force=P, muscle_torque=mus_tau, reserve_torque=x,
                           residual_torque=residual, infeasible=tuple(int(k) for k in bad), exponent=float(exponent),
                           solver=solver_name, status=status, seconds=time.perf_counter() - t0, info=info)


def _solve_nlp(qp: FrameQP, p, sol, *, info):
    """min Σ|a|^p + Σ|x|^p + W Σ s subject to the constraints of `qp` (SciPy trust-constr), from the p = 2 solution."""
    import scipy
    import scipy.sparse as sp
    from scipy.optimize import Bounds, LinearConstraint, minimize

    from flycompile.sim.frame_qp import batch_problem

    N, D, M, K, E = qp.shape
    hess, lin, Aeq, beq, lb, ub = batch_problem(qp)
    n = len(lin)
    q = hess > 0
    # the p = 2 solution in the batch's variable order [a | s+ | s- | x] per frame
    sp_, sm = np.maximum(sol.slack, 0.0)[:, qp.elastic_dofs()], np.maximum(-sol.slack, 0.0)[:, qp.elastic_dofs()]
    z0 = np.concatenate([sol.a, sp_, sm, sol.x], axis=1).ravel()

    def f(z):
        zq = np.abs(z[q])
        return float(np.sum(zq ** p) + lin @ z)

    def g(z):
        out = lin.copy()
        out[q] += p * np.sign(z[q]) * np.abs(z[q]) ** (p - 1)
        return out

    def h(z):
        d = np.zeros(n)
        d[q] = p * (p - 1) * np.abs(z[q]) ** (p - 2)
        return sp.diags(d + 1e-12, format="csr")

    z0 = np.clip(z0, lb, ub)
    r = minimize(f, z0, jac=g, hess=h, method="trust-constr",
                 constraints=[LinearConstraint(Aeq, beq, beq)], bounds=Bounds(lb, ub, keep_feasible=False),
                 options={"gtol": 1e-12, "xtol": 1e-14, "barrier_tol": 1e-12, "initial_barrier_parameter": 1e-3,
                          "maxiter": 3000, "verbose": 0})
    info["nlp_iterations"] = int(r.nit)
    info["nlp_constraint_violation"] = float(r.constr_violation)
    z = np.array(r.x).reshape(N, -1)
    return z[:, :M], z[:, M + 2 * E:], str(r.message), f"scipy {scipy.__version__} trust-constr"


# ----------------------------------------------------------------------------- OpenSim, the peer


def opensim_static_optimization(osim_path, t, q, *, coordinates, outdir, exponent: float = 2.0,
                                use_muscle_physiology: bool = True, convergence: float = 1e-4,
                                max_iterations: int = 100, name: str = "flycompile") -> dict:
    """OpenSim's own StaticOptimization (an AnalyzeTool run) on a ``.osim`` file and a coordinate trajectory.

    The peer check of the ``replay`` experiment.  ``q`` (T, n) are the values (rad) of the named
    ``coordinates`` at times ``t``; they are written to ``<outdir>/<name>_coordinates.mot``
    (``inDegrees=no``), the AnalyzeTool setup to ``<outdir>/<name>_setup.xml``, and OpenSim writes
    ``<name>_StaticOptimization_activation.sto`` / ``_force.sto`` there.  OpenSim differentiates the
    coordinates itself (GCV quintic splines, no filter: ``lowpass_cutoff_frequency_for_coordinates``
    −1).  Frames where its optimiser (IPOPT) failed are read from OpenSim's log ("could not find a
    solution at time = ...").  Returns {"t", "muscles", "activations" (T, M), "forces" (T, M),
    "failed_frames", "seconds", "files"}.  Needs ``opensim``; it is imported here only.
    """
    import re
    import time as _time

    from flycompile.extras import import_opensim

    opensim = import_opensim("OpenSim's static optimisation")  # no opensim.log in the working directory
    from pathlib import Path

    from flycompile.motion.sto import read_sto, write_sto

    outdir = Path(outdir).resolve()
    outdir.mkdir(parents=True, exist_ok=True)
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float).reshape(len(t), len(coordinates))
    mot = write_sto(outdir / f"{name}_coordinates.mot", t, {c: q[:, j] for j, c in enumerate(coordinates)},
                    name=f"{name}_coordinates")
    sink = opensim.StringLogSink()
    opensim.Logger.addSink(sink)
    level = opensim.Logger.getLevelString()
    opensim.Logger.setLevelString("warn")
    try:
        tool = opensim.AnalyzeTool()
        tool.setName(name)
        tool.setModelFilename(str(Path(osim_path).resolve()))
        tool.setCoordinatesFileName(str(mot))
        tool.setLowpassCutoffFrequency(-1)
        tool.setInitialTime(float(t[0]))
        tool.setFinalTime(float(t[-1]))
        tool.setResultsDir(str(outdir))
        tool.setSolveForEquilibrium(False)
        so = opensim.StaticOptimization()
        so.setStartTime(float(t[0]))
        so.setEndTime(float(t[-1]))
        so.setUseModelForceSet(True)
        so.setActivationExponent(float(exponent))
        so.setUseMusclePhysiology(bool(use_muscle_physiology))
        so.setConvergenceCriterion(float(convergence))
        so.setMaxIterations(int(max_iterations))
        tool.getAnalysisSet().cloneAndAppend(so)
        setup = outdir / f"{name}_setup.xml"
        tool.printToXML(str(setup))
        # a tool built from its setup file loads the model and the coordinates itself
        t0 = _time.perf_counter()
        opensim.AnalyzeTool(str(setup)).run()
        seconds = _time.perf_counter() - t0
        log = sink.getString()
    finally:
        opensim.Logger.removeSink(sink)
        opensim.Logger.setLevelString(level)
    ta, labels, act, _ = read_sto(outdir / f"{name}_StaticOptimization_activation.sto")
    tf, flabels, frc, _ = read_sto(outdir / f"{name}_StaticOptimization_force.sto")
    failed_t = [float(x) for x in re.findall(r"could not find a solution at time = ([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)", log)]
    dt = np.min(np.diff(t)) if len(t) > 1 else 1.0
    failed = sorted({int(np.argmin(np.abs(t - x))) for x in failed_t if np.min(np.abs(t - x)) < 0.5 * dt})
    return {"t": ta, "muscles": labels, "activations": act, "force_labels": flabels, "forces": frc,
            "failed_frames": failed, "seconds": seconds, "files": [str(mot), str(setup)]}


def opensim_derivatives(motion):
    """`motion` with the speeds and accelerations OpenSim's AnalyzeTool/StaticOptimization use.

    OpenSim fits ``GCVSplineSet(5, ...)`` (Woltring 1986 GCVSPL, degree 5) with zero error
    variance, i.e. the *natural* interpolating quintic spline (3rd and 4th derivatives zero at both
    ends), to the coordinates for the speeds, and a second such spline to the sampled speeds for the
    target accelerations (``StaticOptimizationTarget``: derivative of the speed spline).  This
    reproduces both; measured on the walking clip: speeds equal OpenSim's ``Kinematics_u`` to
    round-off.  The default :mod:`flycompile.motion` spline (not-a-knot) agrees in the interior
    (2e-5 of the range) and differs near the ends.
    """
    from scipy.interpolate import make_interp_spline

    from flycompile.motion.core import Motion

    t = np.asarray(motion.t)
    n = motion.q.shape[1]
    z = np.zeros(n)
    natural = ([(3, z), (4, z)], [(3, z), (4, z)])
    qd = make_interp_spline(t, motion.q, k=5, bc_type=natural, axis=0)(t, 1)
    qdd = make_interp_spline(t, qd, k=5, bc_type=natural, axis=0)(t, 1)
    prov = dict(motion.provenance)
    prov["derivatives"] = "OpenSim AnalyzeTool style: natural quintic splines, speeds from q, accelerations from speeds"
    return Motion(t=t, q=motion.q, qd=qd, qdd=qdd, mask=motion.mask, dof_names=motion.dof_names,
                  source=motion.source, provenance=prov)
