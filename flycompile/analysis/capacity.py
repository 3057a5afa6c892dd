"""Muscle capacity against inverse-dynamics demand, per frame and DoF, and why a frame is infeasible.

Owns the numbers of the ``capacity`` experiment (:mod:`flycompile.experiments.capacity`, which writes them):
for every frame of a reference motion, what the muscles can produce at that pose and speed, what the motion
asks of them (split into its mechanical parts), whether the two meet, by how much they miss, and a rule-based
attribution of each miss to the muscles, the passive joint properties or the reference motion.

**Demand** (:func:`demand_split`).  The same inverse dynamics static optimisation solves against
(:mod:`flycompile.sim.dynamics`: MuJoCo, gravity on, constraints and tendon damping off), taken apart with
MuJoCo's recursive Newton–Euler ``mj_rne`` (MuJoCo documentation, "Inverse dynamics"; Featherstone 2008, ch. 5)::

    τ_net = M_body(q)·q̈ + c(q, q̇) + g(q) + I_a·q̈ − τ_passive(q, q̇)           (= MuJoCo's qfrc_inverse)

* ``inertia``  = ``mj_rne(flg_acc=1) − mj_rne(flg_acc=0)`` = M_body(q)·q̈, the segments' own inertia;
* ``coriolis`` = ``mj_rne(flg_acc=0)`` at the motion's q̇ minus the same at q̇ = 0: Coriolis and centrifugal;
* ``gravity``  = ``mj_rne(flg_acc=0)`` at q̇ = 0 (velocity stage recomputed, ``mj_comVel``);
* ``armature`` = I_a·q̈ (``dof_armature``: MuJoCo adds it to M's diagonal, ``mj_rne`` leaves it out);
* ``passive``  = ``qfrc_passive`` = −k(q − q_ref) − b·q̇, the joint springs and dampers the spec defines
  (joint-limit forces are constraints and are not part of inverse dynamics; frames at a limit are flagged);
  the muscles must supply −passive on top of the rest.

The parts are checked to sum to :func:`~flycompile.sim.dynamics.inverse_dynamics`' ``tau_net`` (to ~1e-12).

**Capacity** (:func:`force_bounds`, :func:`torque_bands`).  The reference Hill core (rigid-tendon Millard
2012, :func:`flycompile.muscle.force_coefficients`; Millard et al. 2013) at the motion's muscle-tendon length
l and lengthening speed v is affine in activation: F(a) = max(0, a·A(l, v) + P(l, v)), A = F_max f_L f_V cos α ≥ 0,
P = F_max (f_PE + β ṽ) cos α.  So with a_min ≤ a ≤ 1 each muscle's force is any value in
[F_lo, F_hi] = [F(a_min), F(1)], and the torque on DoF j is τ_j = Σ_m r_mj F_m (r = moment arm, OpenSim sign).
The **per-DoF band** [τ_min,j, τ_max,j] = [Σ_m min(r F_lo, r F_hi), Σ_m max(r F_lo, r F_hi)] is the range each
DoF reaches on its own; it is *not* jointly achievable (a muscle that spans several DoFs cannot sit at
one DoF's extreme and another's at once).  ``passive_muscle_forces=False`` drops P, as replay's setting does.

**Joint feasibility** (:func:`joint_feasibility`), linear programmes over the forces, HiGHS via
``scipy.optimize.linprog``, frames batched as one block-diagonal LP (no variable couples two frames):

* minimal reserve: min Σ_j (x⁺_j + x⁻_j) / S_j subject to Σ_m r_mj F_m + x⁺_j − x⁻_j = τ_net,j,
  F ∈ [F_lo, F_hi]; ``reserve`` = x⁺ − x⁻ (µN·mm, the torque the muscles miss: positive where the demand is
  above what they can give).  S_j is static optimisation's per-DoF capacity scale max_t Σ_m |r A| (its
  infeasible frames are those with |residual|/S_j > 1e-6, :mod:`flycompile.sim.static_opt`), so a frame is
  infeasible here exactly when it is in SO (checked in the experiment).  The split of an infeasible frame's
  deficit over the DoFs is the weighted-L1 minimum (it can be non-unique);
* scale margin: s_max (s_min) = the largest (smallest) s with Σ_m r_m F_m = s·τ_net for some F in the bounds,
  capped at ±:data:`SCALE_CAP`.  The frame is feasible iff s_min ≤ 1 ≤ s_max; s_max < 1 means the muscles
  reach only that fraction of the demand along its own direction (equivalently every F_max would have to be
  1/s_max times larger); s_min > 1 means even the smallest torque they can make in that direction is more than
  needed (passive fibre forces); NaN when no s works at all.

**Attribution** (:func:`attribute`), per infeasible frame k and DoF j with |reserve_kj| > tol·S_j, direction
σ = sign(reserve_kj); the first rule that holds gives the cause (:data:`CAUSES`; thresholds in
:class:`Rules`):

1. ``reference: joint limit`` — DoF j is within ``limit_margin_deg`` of (or beyond) a limit of its range and σ
   points back into the range: a joint-limit force, which inverse dynamics leaves out, would supply it.
2. ``reference: acceleration spike`` — |q̈_kj| > ``spike_factor`` × median_t |q̈_j|, the dynamic part (inertia,
   Coriolis, armature) is at least ``dominance`` × (|dynamic| + |gravity| + |passive|), and the demand without it
   lies within DoF j's band: the spike's inertia alone breaks it (a reference whose q̈ rings frame to frame).
3. ``muscles: no muscle acts`` — the active forces alone (F ∈ [a_min·A, A], no passive fibre force) reach no
   more than ``null_fraction`` × S_j in direction σ (σ > 0: Σ_m max(r a_min A, r A) ≤ ν S_j; σ < 0: the min ≥ −ν S_j):
   no muscle's path has a moment arm of that sign at that pose (moment arms ~0 or flipped).  Muscles whose moment
   arm on j changes sign over the motion are listed (:func:`moment_arm_flips`).
4. ``passive: muscle fibres`` — the band excludes zero on σ's side (σ > 0: τ_max < 0; σ < 0: τ_min > 0): with
   every muscle at a_min their own passive forces (f_PE, fibre damping) already push against σ, so the muscles
   cannot even be silent.
5. ``passive: beyond capacity`` — the demand lies beyond DoF j's band in direction σ, and so does −passive_kj alone
   (with the sign σ): the muscles cannot even cancel the joint springs and dampers.
6. ``passive: dominates`` — |passive_kj| ≥ ``dominance`` × (|dynamic| + |gravity| + |passive|) and −passive
   has the sign σ.
7. ``muscles: strength`` — the demand lies beyond the band in direction σ: the muscles, each at its
   extreme, are too weak.
8. ``muscles: coupling`` — otherwise: DoF j's demand is within its own band, but not together with the other
   DoFs' demands (multi-joint muscles).

**Counterfactuals** (:func:`counterfactuals`): the rules say where a deficit sits; removing a cause says whether
it explains the frame.  On every infeasible frame the minimal-reserve LP is solved again without the joint springs'
and dampers' torque, without the muscles' passive fibre forces, with every q̈ spike replaced by the running median
of its ±2 neighbours (the demand less qM·(q̈ − q̈_despiked), MuJoCo's mass matrix with the armature), and with every
force bound doubled; and without the springs' torque alone and the dampers' alone (which passive property a
"passive" verdict comes from);
a DoF's ``cause_confirmed_share`` is the share of its deficit frames on which its cause's counterfactual
(:data:`COUNTERFACTUALS`) leaves that DoF without a deficit (other DoFs may still have one), over the frames whose cause
has one (a joint limit and "no muscle acts" have none).  Doubling F_max is a test, not a bound: the factor a frame
would need is 1/s_max (see the scale margin).

Per motion and DoF (:func:`dof_verdicts`): the frames where DoF j carries a deficit, the worst deficit, the share of
the demand unmet Σ|reserve_j| / Σ|τ_net,j| (it can exceed 1: when the muscles' passive forces push against a small
demand, the reserve is larger than the demand), the deficit per cause, and the main cause (largest Σ|reserve|).

References: Özdil, Ning et al. 2025 (the Drosophila leg's musculoskeletal model, its static optimisation and
replay, Fig. 3–4); the Hill-type muscle (Zajac 1989) as OpenSim's rigid-tendon Millard2012EquilibriumMuscle (Millard
et al. 2013), its force–length–velocity state held at the reference motion's; static optimisation as OpenSim's
(Anderson & Pandy 2001).
May import: plumbing, spec, model, muscle, motion, sim, results.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from flycompile.errors import FlycompileError

__all__ = ["CAUSES", "COUNTERFACTUALS", "SCALE_CAP", "Rules", "DemandSplit", "CapacityResult", "demand_split",
           "force_bounds", "torque_bands", "joint_feasibility", "min_reserve", "counterfactuals", "moment_arm_flips",
           "attribute", "dof_verdicts", "analyse"]

#: the causes :func:`attribute` gives, in the order its rules are tried ("" = no deficit on that DoF)
CAUSES = ("reference: joint limit", "reference: acceleration spike", "muscles: no muscle acts",
          "passive: muscle fibres", "passive: beyond capacity", "passive: dominates", "muscles: strength",
          "muscles: coupling")
#: the three groups the issue asks for, by cause prefix
GROUPS = ("muscles", "passive", "reference")
#: |s| of the scale margin is capped here (a demand ~0 can be scaled by any s)
SCALE_CAP = 100.0
#: exact-penalty weight (scaled units) on the other DoFs' reserves when one DoF's reserve alone is sought, and on the
#: elastic torques of the scale-margin LP
ALONE_WEIGHT = 1e6
#: the parts of the demand, in the order of the CSV and the plots
PARTS = ("inertia", "coriolis", "armature", "gravity", "passive")


@dataclass(frozen=True)
class Rules:
    """The thresholds of the attribution rules (module docstring)."""

    feasibility_tol: float = 1e-6  # |reserve| / S_j above which a DoF carries a deficit (SO's feasibility_tol)
    limit_margin_deg: float = 0.5
    spike_factor: float = 10.0
    dominance: float = 0.5
    null_fraction: float = 0.02


@dataclass(frozen=True, eq=False)
class DemandSplit:
    """Inverse-dynamics demand on the muscles (T, D), µN·mm: ``demand = inertia + coriolis + armature + gravity −
    passive`` (passive = the joint springs' and dampers' own torque, which the muscles need not supply)."""

    inertia: np.ndarray
    coriolis: np.ndarray
    armature: np.ndarray
    gravity: np.ndarray
    passive: np.ndarray
    demand: np.ndarray
    sum_error: float  # max |Σ parts − inverse_dynamics().tau_net| (and |qM·q̈ − inertia − armature|)
    mass: np.ndarray = None  # (T, D, D) MuJoCo's qM (armature on the diagonal), for the q̈ counterfactual
    # the passive part's two halves (MuJoCo's qfrc_spring and qfrc_damper), for the counterfactuals that remove one
    spring: np.ndarray = None
    damper: np.ndarray = None

    @property
    def dynamic(self) -> np.ndarray:
        """The part the motion's speed and acceleration cause: inertia + Coriolis + armature."""
        return self.inertia + self.coriolis + self.armature

    def part(self, name: str) -> np.ndarray:
        """A part as it enters the demand (the passive part with its sign flipped: what the muscles supply)."""
        return -self.passive if name == "passive" else getattr(self, name)


def demand_split(model, motion, mjmodel, *, progress=None):
    """The demand of `motion` split as in the module docstring; returns (:class:`DemandSplit`,
    :class:`~flycompile.sim.dynamics.InverseDynamics` with the muscle geometry)."""
    import mujoco

    from flycompile.sim.dynamics import id_mjmodel, inverse_dynamics
    from flycompile.sim.mjmodel import dof_indices, qpos_indices

    inv = inverse_dynamics(model, motion, mjmodel=mjmodel, geometry=True, progress=progress)
    m = id_mjmodel(mjmodel)
    d = mujoco.MjData(m)
    qa = np.array(qpos_indices(m, model.dof_names))
    va = np.array(dof_indices(m, model.dof_names))
    T, D = motion.q.shape
    full, bias, grav = (np.empty((T, D)) for _ in range(3))
    mass = np.empty((T, D, D))
    mfull = np.zeros((m.nv, m.nv))
    tmp = np.zeros(m.nv)
    d.qpos[:] = m.qpos0
    for k in range(T):
        d.qpos[qa] = motion.q[k]
        d.qvel[:] = 0.0
        d.qvel[va] = motion.qd[k]
        d.qacc[:] = 0.0
        d.qacc[va] = motion.qdd[k]
        mujoco.mj_inverse(m, d)  # positions and velocities (xpos, cinert, cvel, cdof_dot) for mj_rne; qM
        _full_mass(m, d, mfull)
        mass[k] = mfull[np.ix_(va, va)]
        mujoco.mj_rne(m, d, 1, tmp)
        full[k] = tmp[va]
        mujoco.mj_rne(m, d, 0, tmp)
        bias[k] = tmp[va]
        # gravity alone: mj_rne reads cvel and cdof_dot, so the velocity stage is recomputed at q̇ = 0
        d.qvel[:] = 0.0
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, tmp)
        grav[k] = tmp[va]
    arm = np.asarray(m.dof_armature)[va][None, :] * motion.qdd
    passive = np.array(inv.tau_passive)
    split = dict(inertia=full - bias, coriolis=bias - grav, armature=arm, gravity=grav, passive=passive)
    demand = split["inertia"] + split["coriolis"] + split["armature"] + split["gravity"] - passive
    err = float(np.max(np.abs(demand - inv.tau_net), initial=0.0))
    scale = float(np.max(np.abs(inv.tau_net), initial=0.0))
    # MuJoCo's mass matrix qM holds the armature on its diagonal: qM·q̈ is the inertia and armature parts together
    err = max(err, float(np.max(np.abs(np.einsum("tij,tj->ti", mass, motion.qdd) - split["inertia"] - arm),
                                initial=0.0)))
    if not err <= 1e-9 * max(scale, 1.0):
        raise FlycompileError(f"capacity: the demand's parts do not sum to the inverse dynamics (error {err:.3g} "
                              f"µN·mm of {scale:.3g}); the compiled model has terms the split does not know")
    return DemandSplit(**split, demand=demand, sum_error=err, mass=mass, spring=np.array(inv.tau_spring),
                       damper=np.array(inv.tau_damper)), inv


def _full_mass(m, d, out) -> None:
    """MuJoCo's dense mass matrix into `out` (MuJoCo >= 4: mj_fullM(m, d, dst); before: mj_fullM(m, dst, d.qM))."""
    import mujoco

    try:
        mujoco.mj_fullM(m, d, out)
    except TypeError:
        mujoco.mj_fullM(m, out, d.qM)


def force_bounds(params, lengths, velocities, *, passive_muscle_forces: bool = True):
    """(F_lo, F_hi, A) (T, M), µN: each muscle's force at a = a_min and a = 1 by the Hill core, and its active
    coefficient A (the force is affine in a with slope A ≥ 0, so every force between the two is reachable)."""
    from flycompile.muscle import force_coefficients

    A, P = force_coefficients(params, lengths, velocities)
    if not passive_muscle_forces:
        P = np.zeros_like(P)
    a_min = np.broadcast_to(params.minimum_activation, A.shape[-1:])
    lo = np.maximum(a_min * A + P, 0.0)
    hi = np.maximum(A + P, 0.0)
    return lo, hi, A


def torque_bands(moment_arms, f_lo, f_hi):
    """Per-DoF independent torque range (T, D) each: Σ_m min(r F_lo, r F_hi) and Σ_m max(...) (module docstring)."""
    a = moment_arms * f_lo[:, :, None]
    b = moment_arms * f_hi[:, :, None]
    return np.minimum(a, b).sum(axis=1), np.maximum(a, b).sum(axis=1)


def dof_scale(moment_arms, active_coef) -> np.ndarray:
    """S_j = max_t Σ_m |r_tmj A_tm| (µN·mm), static optimisation's per-DoF capacity scale (1 where it is 0)."""
    s = np.max(np.sum(np.abs(moment_arms * active_coef[:, :, None]), axis=1), axis=0, initial=0.0)
    return np.where(s > 0, s, 1.0)


def _block_lp(c_blocks, A_blocks, b_blocks, lb, ub):
    """One LP of N independent blocks: min Σ c·z, A z = b, lb ≤ z ≤ ub (HiGHS); returns (status, z (N, n))."""
    import scipy.sparse as sp
    from scipy.optimize import linprog

    N, r, n = A_blocks.shape
    rows = np.arange(N)[:, None, None] * r + np.arange(r)[None, :, None] + np.zeros((1, 1, n), dtype=int)
    cols = np.arange(N)[:, None, None] * n + np.arange(n)[None, None, :] + np.zeros((1, r, 1), dtype=int)
    keep = A_blocks != 0.0
    Aeq = sp.csc_matrix((A_blocks[keep], (rows[keep], cols[keep])), shape=(N * r, N * n))
    res = linprog(c_blocks.ravel(), A_eq=Aeq, b_eq=b_blocks.ravel(), bounds=np.stack([lb.ravel(), ub.ravel()], 1),
                  method="highs")
    return res.status, (res.x.reshape(N, n) if res.x is not None else None)


def _solve_split(c, A, b, lb, ub, out, idx, *, progress=None):
    """Solve the frames `idx` as one LP; where HiGHS finds it infeasible, halve it (one infeasible frame makes the
    batch infeasible) until single frames, which get NaN."""
    status, z = _block_lp(c[idx], A[idx], b[idx], lb[idx], ub[idx])
    if status == 0:
        out[idx] = z
        if progress is not None:
            progress(len(idx))
        return
    if status not in (2,):  # 2: infeasible; anything else (iteration limit, numerical trouble) is ours
        if len(idx) == 1:
            raise FlycompileError(f"capacity: the LP of frame {int(idx[0])} failed (HiGHS status {status})")
    if len(idx) == 1:
        out[idx] = np.nan
        if progress is not None:
            progress(1)
        return
    h = len(idx) // 2
    _solve_split(c, A, b, lb, ub, out, idx[:h], progress=progress)
    _solve_split(c, A, b, lb, ub, out, idx[h:], progress=progress)


@dataclass(frozen=True, eq=False)
class Feasibility:
    """Joint feasibility per frame (module docstring): reserve (T, D) µN·mm, scale_max / scale_min (T,), feasible
    (T,) bool, deficit (T, D) bool (|reserve| / S_j > tol)."""

    reserve: np.ndarray
    scale_max: np.ndarray
    scale_min: np.ndarray
    feasible: np.ndarray
    deficit: np.ndarray
    seconds: float
    #: (T, D) µN·mm: on an infeasible frame, the reserve DoF j needs when it is the only DoF given one (the others'
    #: demands met exactly); NaN where that is not enough or the frame is feasible
    reserve_alone: np.ndarray = None


def _reserve_lp(moment_arms, f_lo, f_hi, demand, scale):
    """The minimal-reserve LP of every frame (module docstring), variables [u | x+ | x-]: the normalised forces
    u ∈ [0, 1] (F = F_lo + u·ΔF) and the reserve's two signs, each DoF's row scaled by its capacity S_j."""
    from types import SimpleNamespace

    T, M, D = moment_arms.shape
    G = np.transpose(moment_arms * (f_hi - f_lo)[:, :, None], (0, 2, 1)) / scale[None, :, None]  # (T, D, M)
    base = np.einsum("tmd,tm->td", moment_arms, f_lo) / scale[None, :]
    eye = np.broadcast_to(np.eye(D), (T, D, D))
    return SimpleNamespace(
        G=G, base=base, b=demand / scale[None, :] - base, eye=eye, A=np.concatenate([G, eye, -eye], axis=2),
        c=np.broadcast_to(np.r_[np.zeros(M), np.ones(2 * D)], (T, M + 2 * D)), lb=np.zeros((T, M + 2 * D)),
        ub=np.concatenate([np.ones((T, M)), np.full((T, 2 * D), np.inf)], axis=1), z=np.empty((T, M + 2 * D)))


def joint_feasibility(moment_arms, f_lo, f_hi, demand, scale, *, tol: float = 1e-6, chunk: int = 250,
                      progress=None) -> Feasibility:
    """The minimal-reserve and scale-margin LPs of every frame (module docstring); frames in batches of `chunk`."""
    t0 = time.perf_counter()
    T, M, D = moment_arms.shape
    lp = _reserve_lp(moment_arms, f_lo, f_hi, demand, scale)
    G, base, b, eye = lp.G, lp.base, lp.b, lp.eye
    A1, c1, lb1, ub1, z1 = lp.A, lp.c, lp.lb, lp.ub, lp.z
    # scale margin: [u | s | e+ | e-]: G u − s·τ/S + e+ − e- = −base, the elastic e at the exact-penalty weight
    # ALONE_WEIGHT so that every batch is feasible (a frame whose line s·τ misses the reachable set would make HiGHS
    # call the whole batch infeasible); where e stays above tol no s works: NaN
    tau = (demand / scale[None, :])[:, :, None]
    A2 = np.concatenate([G, -tau, eye, -eye], axis=2)
    n2 = M + 1 + 2 * D
    lb2 = np.concatenate([np.zeros((T, M)), np.full((T, 1), -SCALE_CAP), np.zeros((T, 2 * D))], axis=1)
    ub2 = np.concatenate([np.ones((T, M)), np.full((T, 1), SCALE_CAP), np.full((T, 2 * D), np.inf)], axis=1)
    c_max = np.broadcast_to(np.r_[np.zeros(M), -1.0, np.full(2 * D, ALONE_WEIGHT)], (T, n2))
    c_min = np.broadcast_to(np.r_[np.zeros(M), 1.0, np.full(2 * D, ALONE_WEIGHT)], (T, n2))
    zmax = np.empty((T, n2))
    zmin = np.empty((T, n2))
    for s in range(0, T, chunk):
        idx = np.arange(s, min(T, s + chunk))
        _solve_split(c1, A1, b, lb1, ub1, z1, idx, progress=None)
        _solve_split(c_max, A2, -base, lb2, ub2, zmax, idx)
        _solve_split(c_min, A2, -base, lb2, ub2, zmin, idx)
        if progress is not None:
            progress(len(idx))
    if np.any(~np.isfinite(z1)):
        raise FlycompileError("capacity: the minimal-reserve LP failed on some frame (it is always feasible)")
    reserve = (z1[:, M:M + D] - z1[:, M + D:]) * scale[None, :]
    deficit = np.abs(reserve) / scale[None, :] > tol
    feasible = ~deficit.any(axis=1)
    # one DoF's reserve alone: the same LP with every other DoF's reserve at the penalty ALONE_WEIGHT (always
    # feasible, no batch to split); where the others still need more than tol, DoF j alone is not enough -> NaN
    alone = np.full((T, D), np.nan)
    bad = np.flatnonzero(~feasible)
    if len(bad):
        Ab, bb, lbb, ubb = A1[bad], b[bad], lb1[bad], ub1[bad]
        for j in range(D):
            w = np.full(D, ALONE_WEIGHT)
            w[j] = 1.0
            cj = np.broadcast_to(np.r_[np.zeros(M), w, w], (len(bad), M + 2 * D))
            z = np.empty((len(bad), M + 2 * D))
            for s in range(0, len(bad), chunk):
                _solve_split(cj, Ab, bb, lbb, ubb, z, np.arange(s, min(len(bad), s + chunk)))
            x = z[:, M:M + D] - z[:, M + D:]
            rest = np.delete(np.abs(x), j, axis=1).max(axis=1, initial=0.0)
            alone[bad, j] = np.where(rest <= tol, x[:, j] * scale[j], np.nan)
    def scale_of(z):
        miss = np.abs(z[:, M + 1:]).max(axis=1, initial=0.0)
        return np.where(miss <= tol, z[:, M], np.nan)

    return Feasibility(reserve=reserve, scale_max=scale_of(zmax), scale_min=scale_of(zmin), feasible=feasible,
                       deficit=deficit, seconds=time.perf_counter() - t0, reserve_alone=alone)


def min_reserve(moment_arms, f_lo, f_hi, demand, scale, *, chunk: int = 250) -> np.ndarray:
    """The minimal-reserve LP alone (module docstring): reserve (T, D), µN·mm."""
    T, M, D = moment_arms.shape
    lp = _reserve_lp(moment_arms, f_lo, f_hi, demand, scale)
    for s in range(0, T, chunk):
        _solve_split(lp.c, lp.A, lp.b, lp.lb, lp.ub, lp.z, np.arange(s, min(T, s + chunk)))
    return (lp.z[:, M:M + D] - lp.z[:, M + D:]) * scale[None, :]


#: the counterfactuals of :func:`counterfactuals`: what is removed or changed, and the causes it tests
COUNTERFACTUALS = {"without joint passive torque": ("passive: beyond capacity", "passive: dominates"),
                   "without muscle passive forces": ("passive: muscle fibres",),
                   "with q̈ spikes replaced": ("reference: acceleration spike",),
                   "with muscles twice as strong": ("muscles: strength", "muscles: coupling"),
                   # the joint passive torque's two halves, each removed alone: which of the passive properties
                   # (stiffness or damping) a "passive" verdict comes from.  They confirm no cause of their own
                   # (the whole passive torque's counterfactual does).
                   "without joint stiffness": (),
                   "without joint damping": ()}


def despike(qdd, spike_factor: float, half_window: int = 2) -> np.ndarray:
    """q̈ (T, D) with every spike (|q̈| > spike_factor × the DoF's median |q̈|, rule 2) replaced by the median of
    the frames k − half_window .. k + half_window (a running median; the ends use what is there)."""
    qdd = np.asarray(qdd, dtype=float)
    T = len(qdd)
    med = np.median(np.abs(qdd), axis=0)
    spike = np.abs(qdd) > np.where(med > 0, spike_factor * med, np.inf)[None, :]
    out = qdd.copy()
    for k, j in zip(*np.nonzero(spike)):
        out[k, j] = np.median(qdd[max(0, k - half_window):min(T, k + half_window + 1), j])
    return out


def counterfactuals(moment_arms, f_lo, f_hi, split: DemandSplit, scale, infeasible, qdd, *, spike_factor: float,
                    active_coef=None, a_min=None, tol: float = 1e-6, chunk: int = 250) -> dict:
    """{counterfactual: (T, D) bool}, True where the DoF carries no deficit once the cause is removed (a frame is
    feasible when its row is all True).  The cases: the demand without the joint springs and dampers (demand +
    passive), and without its spring half or its damper half alone (demand + spring, demand + damper); without the
    muscles' passive fibre forces (F ∈ [a_min·A, A]; needs ``active_coef`` A and ``a_min``, else that case is left
    out); with every q̈ spike (rule 2) replaced by the median of the frame's ±2 neighbours
    (:func:`despike`; demand − qM·(q̈ − q̈_despiked), qM with the armature: the spikes' inertia and armature torque
    removed, the rest of the motion kept); or with every force bound doubled (F_max × 2: a test of strength, not a
    model of it).  Computed on the `infeasible` frames only (the others are True): a check of the rules' attribution
    by removing each cause."""
    idx = np.flatnonzero(infeasible)
    halves = split.spring is not None and split.damper is not None
    absent = ({"without muscle passive forces"} if active_coef is None else set()) | (
        set() if halves else {"without joint stiffness", "without joint damping"})
    names = [k for k in COUNTERFACTUALS if k not in absent]
    out = {k: np.ones((len(infeasible), moment_arms.shape[2]), dtype=bool) for k in names}
    if not len(idx):
        return out
    R, lo, hi, sc = moment_arms[idx], f_lo[idx], f_hi[idx], scale
    despiked = despike(qdd, spike_factor)
    cases = {"without joint passive torque": (lo, hi, split.demand[idx] + split.passive[idx]),
             "with q̈ spikes replaced": (lo, hi, split.demand[idx] - np.einsum(
                 "tij,tj->ti", split.mass[idx], (qdd - despiked)[idx])),
             "with muscles twice as strong": (2.0 * lo, 2.0 * hi, split.demand[idx])}
    if halves:
        cases["without joint stiffness"] = (lo, hi, split.demand[idx] + split.spring[idx])
        cases["without joint damping"] = (lo, hi, split.demand[idx] + split.damper[idx])
    if active_coef is not None:
        A = active_coef[idx]
        cases["without muscle passive forces"] = (np.broadcast_to(a_min, A.shape[-1:]) * A, A, split.demand[idx])
    for name, (a, b, dem) in cases.items():
        r = min_reserve(R, a, b, dem, sc, chunk=chunk)
        out[name][idx] = ~(np.abs(r) / sc[None, :] > tol)
    return out


def moment_arm_flips(moment_arms, f_hi, scale, *, fraction: float = 0.05) -> dict:
    """{DoF index: [muscle index, ...]}: muscles whose moment arm on the DoF takes both signs over the motion, each
    side reaching |r|·F_hi ≥ `fraction` × S_j (a flip that matters, not round-off around 0)."""
    out = {}
    T, M, D = moment_arms.shape
    lever = moment_arms * f_hi[:, :, None]
    for j in range(D):
        thr = fraction * scale[j]
        out[j] = [i for i in range(M) if lever[:, i, j].max() >= thr and lever[:, i, j].min() <= -thr]
    return out


def attribute(split: DemandSplit, tmin, tmax, feas: Feasibility, q, qdd, q_range, clamped, scale,
              rules: Rules = Rules(), active_band=None) -> np.ndarray:
    """(T, D) cause per frame and DoF ("" where the DoF has no deficit); the rules of the module docstring, in order.
    ``active_band``: (τ_min, τ_max) of the active forces alone, F ∈ [a_min·A, A] (default: the band itself)."""
    T, D = split.demand.shape
    cause = np.full((T, D), "", dtype=object)
    sigma = np.sign(feas.reserve)
    lo, hi = q_range[:, 0][None, :], q_range[:, 1][None, :]
    margin = math.radians(rules.limit_margin_deg)
    at_hi = np.asarray(clamped)[None, :] & (q >= hi - margin)
    at_lo = np.asarray(clamped)[None, :] & (q <= lo + margin)
    # at the upper limit a limit force is negative (into the range), at the lower positive
    r_limit = (at_hi & (sigma < 0)) | (at_lo & (sigma > 0))
    med = np.median(np.abs(qdd), axis=0)
    spike = np.abs(qdd) > rules.spike_factor * np.where(med > 0, med, np.inf)[None, :]
    quasi = split.demand - split.dynamic
    pas = split.part("passive")
    total = np.abs(split.dynamic) + np.abs(split.gravity) + np.abs(pas)
    r_spike = spike & (quasi >= tmin) & (quasi <= tmax) & (np.abs(split.dynamic) >= rules.dominance * total)
    r_strength = ((sigma > 0) & (split.demand > tmax)) | ((sigma < 0) & (split.demand < tmin))
    # the band excludes zero on σ's side: with every muscle at a_min their passive forces already push against σ
    r_fibres = ((sigma > 0) & (tmax < 0)) | ((sigma < 0) & (tmin > 0))
    r_pas_cap = r_strength & (np.sign(pas) == sigma) & (((sigma > 0) & (pas > tmax)) | ((sigma < 0) & (pas < tmin)))
    r_pas_dom = (np.abs(pas) >= rules.dominance * total) & (np.sign(pas) == sigma) & (total > 0)
    nu = rules.null_fraction * scale[None, :]
    amin_, amax_ = active_band if active_band is not None else (tmin, tmax)
    r_null = ((sigma > 0) & (amax_ <= nu)) | ((sigma < 0) & (amin_ >= -nu))
    rules_in_order = (r_limit, r_spike, r_null, r_fibres, r_pas_cap, r_pas_dom, r_strength, np.ones((T, D), dtype=bool))
    todo = feas.deficit.copy()
    for name, hit in zip(CAUSES, rules_in_order):
        sel = todo & hit
        cause[sel] = name
        todo &= ~sel
    return cause


def dof_verdicts(split: DemandSplit, feas: Feasibility, cause, tmin, tmax, flips: dict, dof_names, muscle_names,
                 scale, cf: dict | None = None) -> dict:
    """Per DoF: frames with a deficit, worst deficit, share unmet, deficit per cause and group, the main cause, the
    frames outside the per-DoF band, the muscles whose moment arm flips sign (module docstring)."""
    out = {}
    T = split.demand.shape[0]
    for j, d in enumerate(dof_names):
        r = np.abs(feas.reserve[:, j])
        on = feas.deficit[:, j]
        den = float(np.abs(split.demand[:, j]).sum())
        by_cause = {c: float(r[cause[:, j] == c].sum()) for c in CAUSES}
        frames_by_cause = {c: int(np.sum(cause[:, j] == c)) for c in CAUSES}
        by_group = {g: sum(v for c, v in by_cause.items() if c.startswith(g)) for g in GROUPS}
        total = float(r[on].sum())
        main = max(by_cause, key=lambda c: by_cause[c]) if on.any() else None
        k = int(np.argmax(np.where(on, r, -1.0))) if on.any() else None
        band = (split.demand[:, j] > tmax[:, j]) | (split.demand[:, j] < tmin[:, j])
        out[d] = {
            "frames_with_deficit": int(on.sum()),
            "share_of_frames": float(on.sum()) / T if T else 0.0,
            "worst_deficit_uNmm": float(feas.reserve[k, j]) if k is not None else 0.0,
            "worst_deficit_frame": k,
            "worst_deficit_over_scale": float(r[k] / scale[j]) if k is not None else 0.0,
            "share_of_demand_unmet": total / den if den > 0 else 0.0,
            "deficit_by_cause_uNmm": {c: v for c, v in by_cause.items() if v > 0},
            "frames_by_cause": {c: v for c, v in frames_by_cause.items() if v > 0},
            "deficit_share_by_group": {g: (v / total if total > 0 else 0.0) for g, v in by_group.items()},
            "main_cause": main,
            "verdict": "feasible" if main is None else main,
            "frames_outside_own_band": int(band.sum()),
            # of this DoF's deficit frames, the share each counterfactual makes feasible, and the share whose own
            # cause's counterfactual does (the rule's attribution confirmed by removing the cause)
            "fixed_by_counterfactual": {k: float(v[on, j].mean()) for k, v in cf.items()} if cf and on.any() else None,
            "cause_confirmed_share": _confirmed(cause[:, j], on, {k: v[:, j] for k, v in cf.items()})
            if cf and on.any() else None,
            "frames_fixed_by_this_dof_alone": int(np.isfinite(feas.reserve_alone[:, j]).sum())
            if feas.reserve_alone is not None else None,
            "moment_arm_sign_flips": [muscle_names[i] for i in flips.get(j, [])],
            "capacity_scale_uNmm": float(scale[j]),
            "max_abs_demand_uNmm": float(np.max(np.abs(split.demand[:, j]), initial=0.0)),
            "demand_rms_by_part_uNmm": {p: float(np.sqrt(np.mean(split.part(p)[:, j] ** 2))) for p in PARTS},
        }
    return out


def _confirmed(cause_j, on, cf) -> Optional[float]:
    """Share of DoF j's deficit frames whose cause's counterfactual (:data:`COUNTERFACTUALS`) removes the deficit on DoF
    j (`cf`: {name: (T,) bool for this DoF}), over the frames whose cause has one (a joint limit and "no muscle acts"
    have none); None when no frame has."""
    hit = np.zeros(len(cause_j), dtype=bool)
    testable = np.zeros(len(cause_j), dtype=bool)
    for name, causes in COUNTERFACTUALS.items():
        if name not in cf:
            continue
        mine = np.isin(cause_j, causes)
        testable |= mine
        hit |= mine & cf[name]
    sel = on & testable
    return float(hit[sel].mean()) if sel.any() else None


@dataclass(frozen=True, eq=False)
class CapacityResult:
    """Everything :func:`analyse` computes for one motion (arrays (T, D) unless said)."""

    t: np.ndarray
    dof_names: tuple[str, ...]
    muscle_names: tuple[str, ...]
    q: np.ndarray
    qdd: np.ndarray
    split: DemandSplit
    tau_min: np.ndarray
    tau_max: np.ndarray
    scale: np.ndarray  # (D,)
    feasibility: Feasibility
    cause: np.ndarray
    verdicts: dict
    at_limit: np.ndarray  # (T, D) bool
    counterfactual: dict = field(default_factory=dict)  # {name: (T,) bool feasible once that cause is removed}
    timings: dict = field(default_factory=dict)


def analyse(model, motion, mjmodel, *, passive_muscle_forces: bool = True, rules: Rules = Rules(),
            chunk: int = 250, progress=None) -> CapacityResult:
    """Demand, capacity, joint feasibility, causes and per-DoF verdicts of `motion` (module docstring).
    ``progress``: optional callable ``(stage, frames)`` → an update callable, or None."""
    from flycompile.sim.static_opt import muscle_params

    t0 = time.perf_counter()
    T = len(motion.t)
    upd = progress("demand", T) if progress else None
    split, inv = demand_split(model, motion, mjmodel, progress=(lambda: upd(1)) if upd else None)
    t1 = time.perf_counter()
    geo = inv.geometry
    if geo is None:
        raise FlycompileError(f"capacity: model '{model.name}' has no muscles")
    p = muscle_params(model)
    f_lo, f_hi, A = force_bounds(p, geo.lengths, geo.velocities, passive_muscle_forces=passive_muscle_forces)
    R = geo.moment_arms
    tmin, tmax = torque_bands(R, f_lo, f_hi)
    scale = dof_scale(R, A)
    bad = ~(np.all(np.isfinite(split.demand), axis=1) & np.all(np.isfinite(tmin), axis=1)
            & np.all(np.isfinite(tmax), axis=1))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise FlycompileError(f"capacity: non-finite torques at {int(bad.sum())} frame(s), first t = "
                              f"{float(motion.t[k]):.6g} s (frame {k}); check the motion's angles and derivatives")
    upd = progress("feasibility", T) if progress else None
    feas = joint_feasibility(R, f_lo, f_hi, split.demand, scale, tol=rules.feasibility_tol, chunk=chunk, progress=upd)
    q_range = model.q_range()
    clamped = np.array([d.clamped for d in model.dofs], dtype=bool)
    a_min = np.broadcast_to(p.minimum_activation, A.shape[-1:])
    active_band = torque_bands(R, a_min * A, A)
    cause = attribute(split, tmin, tmax, feas, motion.q, motion.qdd, q_range, clamped, scale, rules, active_band)
    flips = moment_arm_flips(R, f_hi, scale)
    cf = counterfactuals(R, f_lo, f_hi, split, scale, ~feas.feasible, np.asarray(motion.qdd),
                         spike_factor=rules.spike_factor, active_coef=A if passive_muscle_forces else None,
                         a_min=p.minimum_activation, tol=rules.feasibility_tol, chunk=chunk)
    verdicts = dof_verdicts(split, feas, cause, tmin, tmax, flips, model.dof_names, model.muscle_names, scale, cf)
    margin = math.radians(rules.limit_margin_deg)
    at_limit = clamped[None, :] & ((motion.q >= q_range[:, 1] - margin) | (motion.q <= q_range[:, 0] + margin))
    med = np.median(np.abs(motion.qdd), axis=0)
    for j, d in enumerate(model.dof_names):
        verdicts[d]["frames_at_joint_limit"] = int(at_limit[:, j].sum())
        thr = rules.spike_factor * med[j] if med[j] > 0 else np.inf  # as attribute(): a still DoF has no spike
        verdicts[d]["frames_with_qdd_spike"] = int(np.sum(np.abs(motion.qdd[:, j]) > thr))
        verdicts[d]["median_abs_qdd_rad_s2"] = float(med[j])
    return CapacityResult(t=np.asarray(motion.t), dof_names=tuple(model.dof_names),
                          muscle_names=tuple(model.muscle_names), q=np.asarray(motion.q), qdd=np.asarray(motion.qdd),
                          split=split, tau_min=tmin, tau_max=tmax, scale=scale, feasibility=feas, cause=cause,
                          verdicts=verdicts, at_limit=at_limit, counterfactual=cf,
                          timings={"demand_s": t1 - t0, "feasibility_s": feas.seconds,
                                   "total_s": time.perf_counter() - t0})
