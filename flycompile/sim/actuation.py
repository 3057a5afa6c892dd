"""Muscle actuation of the compiled MJCF model for experiments: ``core`` (the reference Hill core) and ``native``.

This module owns how muscle excitations become forces in a MuJoCo simulation of a flycompile Model:

* ``core`` (the default for experiments, :class:`CoreActuation`): at every physics step the reference
  rigid-tendon Millard core (:mod:`flycompile.muscle`, OpenSim 4.6's ``Millard2012EquilibriumMuscle``)
  computes each muscle's tendon force from the current tendon length and lengthening speed (MuJoCo's
  ``ten_length``/``ten_velocity``) and the muscle's activation; MuJoCo applies it along the spatial
  tendon.  Needs the MJCF compiled with ``CompileOptions(extra={"actuation": "core"})``
  (:func:`compile_for`): one ``<general>`` actuator per muscle, named as the muscle, on its tendon, with
  fixed gain 1, no bias, no activation dynamics, unlimited ctrl, so that ``actuator_force = ctrl``; the
  tendons have no damping there (the core contains Millard's fibre damping).
* ``native`` (:class:`NativeActuation`): MuJoCo's own ``<muscle>`` (piecewise-quadratic FLV curves whose
  parameters the MJCF backend fits to the core, ``flycompile_mjcf.musclefit``; ``flycompile
  check-muscles`` reports the force error) with ``ctrl = excitation`` and MuJoCo's activation dynamics.
  Faster, approximate.

Both classes drive one ``MjData`` or ``B`` of them in lockstep (one shared ``MjModel``, or one copy each,
``mjmodels``) with the same call, ``step(data, excitation, nstep, active=None)``; the excitation is held
constant over the ``nstep`` physics steps (zero-order hold, e.g. 20 steps of 1e-4 s for 500 Hz control);
``active`` steps only some members.  The frame loop around these calls (excitation plan, instability
checks) is :mod:`flycompile.sim.forward`.

Conventions and why:

* Sign: MuJoCo applies an actuator force ``f`` on a tendon as the generalised force ``ten_J^T f`` with
  ``ten_J = dL/dq`` (``qfrc_actuator = moment^T actuator_force``), so a positive ``f`` lengthens the
  tendon; MuJoCo's own muscles therefore produce negative forces.  A Millard tension ``F >= 0`` is
  applied as ``ctrl = -F``.
* Timing: each physics step is ``mj_step1`` (positions and velocities, hence ``ten_length`` and
  ``ten_velocity`` of the *current* state), then ``ctrl = -F(a_k, L, v)``, then ``mj_step2``
  (actuation, acceleration, integration): MuJoCo's two-part stepping for feedback inside a step
  (MuJoCo programming guide, "Simulation"; ``mj_step2`` integrates with Euler or implicit, RK4 "defaults
  to Euler"), so RK4 is rejected.  After ``mj_step`` alone ``ten_length`` would belong to the previous
  state.
* Activation: ``a_k`` is the activation at the start of step k.  With the excitation constant over the
  call, the activation at every step end is the core's exact closed-form solution
  (:func:`flycompile.muscle.activation_step` with ``dt = j·timestep``, j = 1..nstep, evaluated in
  chunks), identical to stepping :func:`~flycompile.muscle.activation_step` one ``timestep`` at a time
  (the exact flow is a semigroup) up to round-off, and :func:`~flycompile.muscle.integrate_activation`
  of the held excitation.  So activation costs one vectorised solve per call (per 256 steps), nothing
  per physics step.
* Force evaluation per step must be cheap (the core's Bézier inversion costs ~0.25 ms per call, 30×
  a MuJoCo step of the foreleg).  :class:`~flycompile.muscle.tabulated.CoreForce` evaluates the *same* rigid-tendon equations as
  :func:`flycompile.muscle.force_coefficients`/:func:`~flycompile.muscle.tendon_force`, with the three
  shared normalised curves (f_L, f_PE, f_V) pre-tabulated by :class:`~flycompile.muscle.tabulated.CurveTable` (degree-5
  piecewise polynomials on Chebyshev nodes, pieces bisected from the Bézier segment joins until they
  match the core's curve to 1e-14, plus the curves' exact linear extensions): measured max deviation
  from :func:`~flycompile.muscle.tendon_force` 3e-14 F_max (tests/sim/test_actuation.py checks < 1e-12).
  Work arrays are preallocated; only small index temporaries are allocated per step, because numpy's
  fancy indexing is ~10× faster than ``np.take(..., out=)`` at these sizes (measured).  One known
  difference: at a fibre length exactly at the minimum with v <= 0 the core clamps (force 0); here the
  force is computed at that length, which is 0 as well unless a pennation bound is the active minimum
  (a measure-zero set).

Two implementations of the same step: where numba is available (a dependency; ``FLYCOMPILE_JIT=0``
turns it off) :meth:`CoreActuation.step` runs the compiled loop of :mod:`flycompile.sim.steploop` — MuJoCo's
C ``mj_step1``/``mj_step2`` and a scalar transcription of :class:`CoreForce` and of the activation
solve, with no Python inside a block of steps; otherwise the numpy loop below.  They agree to
round-off (tests/sim/test_steploop.py).  Numpy path, measured (benchmarks/bench_actuation.py, foreleg, dt
1e-4 s, excitation held 20 steps): one MjData ~23k steps/s core vs ~118k native; 64 MjData in
lockstep ~86k instance-steps/s core vs ~106k native; a call with ``nstep=1`` costs an extra ~0.1 ms
(the activation solve), so hold excitations over steps.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.muscle import DEFAULT_CURVES, MillardCurves, MuscleParams, activation_step
from flycompile.muscle.tabulated import CoreForce, CurveTable  # public here too (re-export; they live in muscle/)

__all__ = ["ACTUATION_MODES", "CoreActuation", "CoreForce", "CurveTable", "NativeActuation", "compile_for",  # noqa: F822
           "core_params", "make_actuation"]


def __getattr__(name: str):
    # ACTUATION_MODES (public, kept): the modes are the mjcf backend's documented `actuation` values, read
    # through the plugin registry when asked for (flycompile.sim.mjmodel.actuation_modes), not restated here
    if name == "ACTUATION_MODES":
        from flycompile.sim.mjmodel import actuation_modes

        return actuation_modes()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


_CHUNK_STEPS = 256  # physics steps of activation precomputed per activation_step call


# ----------------------------------------------------------------------------- parameters


def core_params(model, names: Sequence[str] | None = None) -> MuscleParams:
    """:class:`~flycompile.muscle.MuscleParams` (arrays in muscle order) of the Model's (rigid-tendon) muscles."""
    from flycompile.muscle.from_model import params_from_model

    return params_from_model(model, names, purpose="core actuation")


# ----------------------------------------------------------------------------- compiled model glue


def compile_for(model, actuation: str = "core", *, options=None):
    """Compile `model` to an ``MjModel`` for the given actuation mode (a thin wrapper of :func:`flycompile.sim.mjmodel.mjmodel_for`)."""
    from flycompile.sim.mjmodel import mjmodel_for

    _check_mode(actuation)
    return mjmodel_for(model, actuation, options=options)


def make_actuation(model, mjmodel, mode: str = "core", *, batch: int = 1):
    """:class:`CoreActuation` or :class:`NativeActuation` for `mjmodel` (compiled for that mode)."""
    _check_mode(mode)
    return (CoreActuation if mode == "core" else NativeActuation)(model, mjmodel, batch=batch)


def _check_mode(mode: str) -> None:
    from flycompile.sim.mjmodel import actuation_modes

    modes = actuation_modes()
    if mode not in modes:
        raise FlycompileError(f"unknown actuation '{mode}'. Available: {', '.join(modes)}")


def _name_ids(mjmodel, obj, names, what: str) -> np.ndarray:
    import mujoco

    ids = []
    for n in names:
        i = mujoco.mj_name2id(mjmodel, obj, n)
        if i < 0:
            raise FlycompileError(f"compiled MJCF has no {what} named '{n}' (muscle actuators and tendons are "
                                  "named as the muscles)")
        ids.append(i)
    return np.array(ids, dtype=np.intp)


def _as_datas(data, batch: int) -> list:
    datas = [data] if not isinstance(data, (list, tuple)) else list(data)
    if len(datas) != batch:
        raise FlycompileError(f"this actuation was built for a batch of {batch} MjData, got {len(datas)}")
    return datas


class _Actuation:
    """Shared bookkeeping: muscle -> tendon / actuator ids, batch of MjData.

    ``mjmodels`` (optional, one per batch member): copies of `mjmodel` that differ only in numbers (e.g. a
    fit candidate's moved path points, ``site_pos``), each stepping its own MjData; `mjmodel` is the one
    checked and named.  Without it every MjData steps with `mjmodel`.
    """

    mode = ""

    def __init__(self, model, mjmodel, *, batch: int = 1, mjmodels=None):
        import mujoco

        if batch < 1:
            raise FlycompileError(f"batch must be >= 1, got {batch}")
        self.model, self.mjmodel, self.batch = model, mjmodel, int(batch)
        self.mjmodels = (mjmodel,) * self.batch if mjmodels is None else tuple(mjmodels)
        if len(self.mjmodels) != self.batch:
            raise FlycompileError(f"{len(self.mjmodels)} MjModel for a batch of {self.batch}")
        for mm in self.mjmodels:
            if (mm.nq, mm.nv, mm.nu, mm.ntendon) != (mjmodel.nq, mjmodel.nv, mjmodel.nu, mjmodel.ntendon):
                raise FlycompileError("every MjModel of a batch must be a copy of the checked one (same sizes)")
        self.names = tuple(model.muscle_names)
        self.n = len(self.names)
        self.tendon_ids = _name_ids(mjmodel, mujoco.mjtObj.mjOBJ_TENDON, self.names, "tendon")
        self.actuator_ids = _name_ids(mjmodel, mujoco.mjtObj.mjOBJ_ACTUATOR, self.names, "actuator")
        for k, (name, a) in enumerate(zip(self.names, self.actuator_ids)):
            if mjmodel.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_TENDON or \
                    mjmodel.actuator_trnid[a, 0] != self.tendon_ids[k]:
                raise FlycompileError(f"actuator '{name}' does not act on the tendon '{name}'")
        ident = np.arange(self.n)
        self._ten_identity = np.array_equal(self.tendon_ids, ident)
        self._act_identity = np.array_equal(self.actuator_ids, ident)

    def _active(self, active) -> list:
        """Indices of the batch members to step (default: all)."""
        return list(range(self.batch)) if active is None else [int(i) for i in active]

    def _excitation(self, excitation) -> np.ndarray:
        u = np.asarray(excitation, dtype=float)
        if u.shape == (self.batch, self.n):  # already one row per member (the frame loop's case): no broadcast
            return u
        try:
            return np.broadcast_to(u, (self.batch, self.n))
        except ValueError:
            raise FlycompileError(f"excitation of shape {u.shape} does not fit {self.batch} x {self.n} muscles "
                                  f"({', '.join(self.names)})") from None


class NativeActuation(_Actuation):
    """MuJoCo's own muscles: ``ctrl = excitation``, MuJoCo's FLV curves and activation dynamics (``d.act``)."""

    mode = "native"

    def __init__(self, model, mjmodel, *, batch: int = 1, mjmodels=None):
        import mujoco

        super().__init__(model, mjmodel, batch=batch, mjmodels=mjmodels)
        self.act_adr = np.asarray(mjmodel.actuator_actadr[self.actuator_ids], dtype=int)  # activation state in d.act
        bad = [n for n, a in zip(self.names, self.actuator_ids)
               if mjmodel.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_MUSCLE]
        if bad:
            raise FlycompileError(f"native actuation needs MuJoCo <muscle> actuators; '{bad[0]}' is not one "
                                  "(compile with CompileOptions(extra={'actuation': 'native'}), the default)")

    def step(self, data, excitation, nstep: int = 1, *, active=None) -> None:
        """Hold ``excitation`` (n,) or (B, n) as ctrl for ``nstep`` physics steps of every MjData (or of ``active``)."""
        import mujoco

        u = self._excitation(excitation)
        datas = _as_datas(data, self.batch)
        for i in self._active(active):
            d = datas[i]
            d.ctrl[self.actuator_ids] = u[i]
            mujoco.mj_step(self.mjmodels[i], d, nstep=int(nstep))

    def reset(self, activation, data) -> None:
        """Set MuJoCo's activation state ``d.act`` of every MjData to ``activation`` (n,) or (B, n) (not clamped)."""
        a = np.broadcast_to(np.asarray(activation, dtype=float), (self.batch, self.n))
        for i, d in enumerate(_as_datas(data, self.batch)):
            d.act[self.act_adr] = a[i]

    def activations(self, data) -> np.ndarray:
        """The activation state (B, n) of every MjData."""
        return np.stack([d.act[self.act_adr] for d in _as_datas(data, self.batch)])


class CoreActuation(_Actuation):
    """The reference Millard core drives MuJoCo: forces from the core every physics step, applied on the tendons.

    ``batch`` MjData instances of one MjModel step in lockstep; the force evaluation is vectorised
    over the batch.  State kept here (not in MjData): :attr:`activation` (B, n); :attr:`force` (B, n)
    holds the tendon tensions (uN) applied during the last physics step.  ``params`` (optional): the
    muscles' :class:`~flycompile.muscle.MuscleParams` with fields broadcastable to (B, n), e.g. one row per
    fit candidate (default: the Model's, :func:`core_params`); ``table``: a prebuilt
    :class:`~flycompile.muscle.tabulated.CurveTable` of `curves` to share.
    """

    mode = "core"

    def __init__(self, model, mjmodel, *, batch: int = 1, curves: MillardCurves = DEFAULT_CURVES, mjmodels=None,
                 params: MuscleParams | None = None, table: CurveTable | None = None):
        import mujoco

        super().__init__(model, mjmodel, batch=batch, mjmodels=mjmodels)
        m = mjmodel
        for name, a in zip(self.names, self.actuator_ids):
            ok = (m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED and m.actuator_gainprm[a, 0] == 1.0
                  and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE
                  and m.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE)
            if not ok:
                raise FlycompileError(
                    f"core actuation needs a unit-gain <general> actuator per muscle; '{name}' is not one "
                    "(compile with CompileOptions(extra={'actuation': 'core'}), e.g. flycompile.sim.actuation.compile_for)")
            if m.actuator_ctrllimited[a] and m.actuator_ctrlrange[a, 0] > -10.0 * self.model.muscle(name).max_isometric_force:
                raise FlycompileError(f"actuator '{name}': ctrlrange {m.actuator_ctrlrange[a].tolist()} clips the "
                                      "core's tension; leave ctrl unlimited")
            if m.actuator_forcelimited[a]:
                raise FlycompileError(f"actuator '{name}': forcerange would clip the core's tension")
        if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
            raise FlycompileError("core actuation closes the loop between mj_step1 and mj_step2, which is exact "
                                  "for the Euler and implicit integrators only, not RK4")
        self.params = core_params(model, self.names) if params is None else params
        self.dt = float(m.opt.timestep)
        shape = (self.batch, self.n)
        self.kernel = CoreForce(self.params, shape, curves=curves, table=table)
        self.activation = np.empty(shape)
        self.force = np.zeros(shape)
        self._neg = np.empty(shape)
        self._L, self._V = np.empty(shape), np.empty(shape)
        self._rows = [(self._L[i], self._V[i], self._neg[i]) for i in range(self.batch)]
        self._views: dict[int, tuple] = {}
        self._jit = None  # (run_block, packed params, table) when the compiled loop is available (steploop)
        self._jit_adr: tuple = ((), None)  # (the MjData the addresses belong to, their addresses)
        self._act_prm = None  # activation constants broadcast to (B, n) for the compiled activation solve
        self._sel_rows = None  # (addresses, rows, their indices, addresses and constants) of the last selection
        self._ends_buf = np.empty((_CHUNK_STEPS, self.batch, self.n))
        self.reset()

    def reset(self, activation=None, data=None) -> None:
        """Set the activation state (default: each muscle's minimum activation), clamped to [a_min, 1].

        (``data`` is accepted for the same call as :meth:`NativeActuation.reset`; the core keeps its state here.)
        """
        a = self.params.minimum_activation if activation is None else np.asarray(activation, dtype=float)
        self.activation[:] = np.clip(np.broadcast_to(a, self.activation.shape), self.params.minimum_activation, 1.0)

    def tendon_force(self, length, velocity, activation) -> np.ndarray:
        """Core tendon tensions (B, n) uN at the given lengths (mm), lengthening speeds (mm/s), activations."""
        a = np.clip(np.broadcast_to(activation, self.activation.shape), self.params.minimum_activation, 1.0)
        L = np.broadcast_to(length, self.activation.shape)
        V = np.broadcast_to(velocity, self.activation.shape)
        return self.kernel(L, V, a, np.empty(self.activation.shape)).copy()

    def activations(self, data=None) -> np.ndarray:
        """The activation state (B, n) (a copy)."""
        return self.activation.copy()

    def _data_views(self, d):
        """Cached numpy views of one MjData's tendon lengths/velocities and ctrl (valid for the MjData's life)."""
        v = self._views.get(id(d))
        if v is None or v[0] is not d:
            v = (d, d.ten_length, d.ten_velocity, d.ctrl)
            self._views[id(d)] = v
        return v

    def step(self, data, excitation, nstep: int = 1, *, active=None) -> None:
        """Advance every MjData by ``nstep`` physics steps with ``excitation`` (n,) or (B, n) held constant.

        Per physics step and MjData: ``mj_step1`` -> core force from ``ten_length``, ``ten_velocity`` and the
        activation at the start of the step -> ``ctrl = -force`` -> ``mj_step2``.  ``active`` (indices into
        the batch): step only those MjData (e.g. the candidates of a fit that have not failed); the others
        keep their state.  The numpy path evaluates the activation and the force for the whole batch and
        uses the active rows (so a member's numbers do not depend on which others are active); the compiled
        path computes the active rows only (per element: the same numbers).
        """
        import mujoco

        nstep = int(nstep)
        if nstep < 0:
            raise FlycompileError(f"nstep must be >= 0, got {nstep}")
        datas = _as_datas(data, self.batch)
        u = self._excitation(excitation)
        sel = None if active is None else self._active(active)
        if sel is not None and len(sel) == self.batch and sel == list(range(self.batch)):
            sel = None
        run = self._compiled_loop()
        if run is not None:  # before the numpy path's views, which the compiled loop does not use
            self._step_compiled(run, datas, u, nstep, sel)
            return
        views = [self._data_views(d) for d in datas]
        if len(self._views) > 4 * self.batch:  # forget MjData that were replaced
            keep = {id(d) for d in datas}
            self._views = {k: v for k, v in self._views.items() if k in keep}
        kernel, F, neg, n = self.kernel, self.force, self._neg, self.n
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        direct = self.batch == 1 and sel is None and self._ten_identity and self._act_identity
        if direct:  # the kernel reads MjData's arrays and writes its ctrl in place: no copies
            _, lv, vv, cv = views[0]
            d0, L, V, C = datas[0], lv[:n].reshape(1, n), vv[:n].reshape(1, n), cv[:n].reshape(1, n)
            m = self.mjmodels[0]
        else:
            L, V = self._L, self._V
            idx = range(self.batch) if sel is None else sel
            # (model, MjData views, work rows) of the members that step
            live = [(self.mjmodels[i], views[i], self._rows[i]) for i in idx]
        done = 0
        while done < nstep:
            k_chunk = min(_CHUNK_STEPS, nstep - done)
            # activation at the end of steps 1..k_chunk (exact for the held excitation; see the module docstring)
            t = self.dt * np.arange(1, k_chunk + 1, dtype=float)[:, None, None]
            ends = activation_step(self.params, self.activation[None], u[None], t)
            a = self.activation
            if direct:
                for k in range(k_chunk):
                    step1(m, d0)
                    kernel(L, V, a, F)
                    np.negative(F, out=C)  # MuJoCo: a negative actuator force on a tendon shortens it
                    step2(m, d0)
                    a = ends[k]
            else:
                for k in range(k_chunk):
                    for mi, (d, lv, vv, _), (Lr, Vr, _) in live:
                        step1(mi, d)
                        if self._ten_identity:
                            np.copyto(Lr, lv[:n])
                            np.copyto(Vr, vv[:n])
                        else:
                            Lr[:] = lv[self.tendon_ids]
                            Vr[:] = vv[self.tendon_ids]
                    kernel(L, V, a, F)
                    np.negative(F, out=neg)  # MuJoCo: a negative actuator force on a tendon shortens it
                    for mi, (d, _, _, cv), (_, _, nr) in live:
                        if self._act_identity:
                            np.copyto(cv[:n], nr)
                        else:
                            cv[self.actuator_ids] = nr
                        step2(mi, d)
                    a = ends[k]
            self.activation[:] = a
            done += k_chunk

    # -- the compiled loop (flycompile.sim.steploop): same equations, no Python inside a block of steps

    def _compiled_loop(self):
        if self._jit is not None:  # decided once per actuation (FLYCOMPILE_JIT is read when it is first stepped)
            return self._jit
        from flycompile.sim import steploop

        if not steploop.available():
            return None
        if self._jit is None:
            packed = steploop.CoreKernelParams(self.kernel)
            self._jit = (steploop.block_runner(), packed.prm, packed.table)
        return self._jit

    def _jit_setup(self, datas):
        """Activation constants broadcast to (B, n) and the addresses of `datas` (cached while they are the same)."""
        pr = self.params
        if self._act_prm is None:
            shp = self.activation.shape
            self._act_prm = tuple(np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), shp)) for x in
                                  (pr.activation_time_constant, pr.deactivation_time_constant, pr.minimum_activation))
        held = self._jit_adr[0]
        # MjData keep their buffers for life: cache their addresses per batch, holding the MjData themselves
        # (not their ids, which Python may reuse for a new object once an old one is freed)
        if len(held) != len(datas) or any(a is not b for a, b in zip(held, datas)):
            from flycompile.sim.steploop import addresses

            self._jit_adr = (tuple(datas), addresses(datas, self.mjmodels))
        return self._act_prm, self._jit_adr[1]

    def compiled_rows(self, data, members):
        """The rows `members` of the batch packed for the compiled frame loop (:func:`flycompile.sim.steploop.run_frames`),
        or None where the compiled loop is not available (then step with :meth:`step`).

        A dict: ``mp, dp, ten, vel, ctrl`` (addresses), ``prm`` (packed constants), ``tau_a, tau_d, a_min``,
        ``act`` (a copy of their activation), ``force`` (a work array), ``ten_ids, act_ids, dt, table``.  Write
        the state back with :meth:`store_rows`.
        """
        run = self._compiled_loop()
        if run is None:
            return None
        _, prm, table = run
        datas = _as_datas(data, self.batch)
        (tau_a, tau_d, a_min), (mp, dp, ten, vel, ctrl) = self._jit_setup(datas)
        al = np.asarray(members, dtype=np.intp)
        rows = {k: np.ascontiguousarray(x[al]) for k, x in (("mp", mp), ("dp", dp), ("ten", ten), ("vel", vel),
                                                             ("ctrl", ctrl), ("prm", prm), ("tau_a", tau_a),
                                                             ("tau_d", tau_d), ("a_min", a_min),
                                                             ("act", self.activation))}
        rows.update(force=np.zeros((len(al), self.n)), ten_ids=self.tendon_ids, act_ids=self.actuator_ids,
                    dt=self.dt, table=table, kmax=_CHUNK_STEPS)
        return rows

    def store_rows(self, members, rows) -> None:
        """Write the activation and last tensions of :meth:`compiled_rows`' members back into this actuation's state."""
        al = np.asarray(members, dtype=np.intp)
        self.activation[al] = rows["act"]
        self.force[al] = rows["force"]

    def _step_compiled(self, run, datas, u, nstep: int, sel=None) -> None:
        (fn, act_ends), prm, table = run
        (tau_a, tau_d, a_min), (mp, dp, ten, vel, ctrl) = self._jit_setup(datas)
        uc = np.ascontiguousarray(u, dtype=float)
        if sel is None:
            act, force, shape = self.activation, self.force, self.activation.shape
        else:  # the active rows only: the loop is per element, so their numbers are those of the whole batch
            rows = tuple(sel)
            cached = self._sel_rows
            if cached is None or cached[0] is not self._jit_adr or cached[1] != rows:  # kept while the selection lasts
                al = np.asarray(sel, dtype=np.intp)
                cached = self._sel_rows = (self._jit_adr, rows, al,
                                           tuple(x[al] for x in (mp, dp, ten, vel, ctrl, prm, tau_a, tau_d, a_min)))
            _, _, al, (mp, dp, ten, vel, ctrl, prm, tau_a, tau_d, a_min) = cached
            uc = uc[al]
            act = np.ascontiguousarray(self.activation[al])
            force, shape = np.empty_like(act), act.shape
        done = 0
        while done < nstep:
            k_chunk = min(_CHUNK_STEPS, nstep - done)
            ends = self._ends_buf if self._ends_buf.shape == (k_chunk,) + shape else np.empty((k_chunk,) + shape)
            act_ends(act, uc, tau_a, tau_d, a_min, self.dt, ends)
            fn(mp, dp, ten, vel, ctrl, self.tendon_ids, self.actuator_ids, prm, act, ends, force, *table)
            act[:] = ends[-1]
            done += k_chunk
        if sel is not None:
            self.activation[al] = act
            self.force[al] = force
