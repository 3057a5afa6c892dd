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

Both classes drive one ``MjData`` or ``B`` of them in lockstep (one shared ``MjModel``) with the same
call, ``step(data, excitation, nstep)``; the excitation is held constant over the ``nstep`` physics
steps (zero-order hold, e.g. 20 steps of 1e-4 s for 500 Hz control).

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
  a MuJoCo step of the foreleg).  :class:`CoreForce` evaluates the *same* rigid-tendon equations as
  :func:`flycompile.muscle.force_coefficients`/:func:`~flycompile.muscle.tendon_force`, with the three
  shared normalised curves (f_L, f_PE, f_V) pre-tabulated by :class:`CurveTable` (degree-5
  piecewise polynomials on Chebyshev nodes, pieces bisected from the Bézier segment joins until they
  match the core's curve to 1e-14, plus the curves' exact linear extensions): measured max deviation
  from :func:`~flycompile.muscle.tendon_force` 3e-14 F_max (tests/test_actuation.py checks < 1e-12).
  Work arrays are preallocated; only small index temporaries are allocated per step, because numpy's
  fancy indexing is ~10× faster than ``np.take(..., out=)`` at these sizes (measured).  One known
  difference: at a fibre length exactly at the minimum with v <= 0 the core clamps (force 0); here the
  force is computed at that length, which is 0 as well unless a pennation bound is the active minimum
  (a measure-zero set).

Two implementations of the same step: where numba is available (a dependency; ``FLYCOMPILE_JIT=0``
turns it off) :meth:`CoreActuation.step` runs the compiled loop of :mod:`flycompile.sim.steploop` — MuJoCo's
C ``mj_step1``/``mj_step2`` and a scalar transcription of :class:`CoreForce` and of the activation
solve, with no Python inside a block of steps; otherwise the numpy loop below.  They agree to
round-off (tests/test_steploop.py).  Numpy path, measured (benchmarks/bench_actuation.py, foreleg, dt
1e-4 s, excitation held 20 steps): one MjData ~23k steps/s core vs ~118k native; 64 MjData in
lockstep ~86k instance-steps/s core vs ~106k native; a call with ``nstep=1`` costs an extra ~0.1 ms
(the activation solve), so hold excitations over steps.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.muscle import DEFAULT_CURVES, MillardCurves, MuscleParams, activation_step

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


# ----------------------------------------------------------------------------- tabulated curves


# Where each curve's argument is looked up on the one number line z of the table (see CurveTable):
_FPE_SHIFT = -2.2  # f_PE(l~) at z = -l~ - 2.2: zero for z in (-3.2, -2.2], its linear extension below -3.9
_FV_SHIFT = -1.1  # f_V(v~) at z = clip(v~, -1, 1) - 1.1 in [-2.1, -0.1] (f_V is constant outside [-1, 1])
_GAP = -0.05  # start of f_L's zero piece below its domain (f_L at z = l~ >= 0)


class CurveTable:
    """The core's three normalised curves f_L, f_PE, f_V as one piecewise-polynomial table, built once.

    The three arguments are mapped to disjoint parts of one number line z (``_FPE_SHIFT``,
    ``_FV_SHIFT``; f_L at z = l~ >= 0), so a stacked (3, ...) argument is evaluated with one
    ``searchsorted``, one gather and one Horner pass on contiguous arrays.  Pieces: every Bézier
    segment join is a breakpoint (a curve is analytic inside a segment); pieces are bisected until the
    degree-``degree`` interpolant on Chebyshev nodes deviates from the core's own curve by at most
    ``tol`` at 2·(degree+1) test points per piece; beyond a curve's domain the pieces are its exact
    linear extensions (Millard et al. 2013, Sec. 2.2).  Each polynomial is written in t = z - start.
    """

    def __init__(self, curves: MillardCurves = DEFAULT_CURVES, *, degree: int = 5, tol: float = 1e-14,
                 min_width: float = 1e-6):
        afl, fpe, fv = curves.active_force_length, curves.fiber_force_length, curves.force_velocity
        ext = np.array([-1e3, 1e3])
        if (fv.domain != (-1.0, 1.0) or np.any(fv.derivative(ext) != 0) or np.any(afl.derivative(ext) != 0)
                or fpe.derivative(ext)[0] != 0 or afl.domain[0] <= 0 or fpe.domain[0] <= 0):
            raise ValueError("CurveTable expects f_V on [-1, 1] and f_L constant outside their domains, "
                             "f_PE constant below its domain, both length domains above 0")
        self.degree = d = degree
        d1 = d + 1
        nodes = 0.5 * (1.0 - np.cos(np.pi * (np.arange(d1) + 0.5) / d1))  # Chebyshev nodes on [0, 1]
        vander = nodes[:, None] ** np.arange(d1)[None, :]
        test = (np.arange(2 * d1) + 0.5) / (2 * d1)

        def fit(g, a, b):
            """Coefficients (d1, pieces) in t of the interpolants of g on [a, b], and their max errors."""
            h = b - a
            c = np.linalg.solve(vander, g(a[None, :] + nodes[:, None] * h[None, :]))
            c *= h[None, :] ** -np.arange(d1)[:, None]
            tt = test[:, None] * h[None, :]
            approx = np.zeros_like(tt)
            for k in range(d, -1, -1):
                approx = approx * tt + c[k][None, :]
            return c, np.max(np.abs(approx - g(a[None, :] + tt)), axis=0)

        def refine(g, joins):
            a, b = np.array(joins[:-1]), np.array(joins[1:])
            out_a, out_c = [], []
            while len(a):
                c, err = fit(g, a, b)
                good = (err <= tol) | (b - a <= min_width)
                out_a.append(a[good])
                out_c.append(c[:, good])
                m = 0.5 * (a[~good] + b[~good])
                a, b = np.concatenate([a[~good], m]), np.concatenate([m, b[~good]])
            a, c = np.concatenate(out_a), np.concatenate(out_c, axis=1)
            order = np.argsort(a, kind="stable")
            return a[order], c[:, order]

        def poly(*c):
            return np.array(list(c) + [0.0] * (d1 - len(c)))[:, None]

        def joins(curve, sign, shift):
            cp = curve.control_points
            xs = [float(x) for x in cp[:, 0, 0]] + [float(cp[-1, 0, -1])]
            return sorted(sign * x + shift for x in xs)

        pieces = []  # (lower end z, origin of t, coefficients (d1, k)), in increasing z

        def block(a, c, origin=None):
            pieces.append((np.atleast_1d(a), np.atleast_1d(a) if origin is None else np.atleast_1d(origin), c))

        # f_PE(l~) at z = -l~ + _FPE_SHIFT: linear extension for l~ > its domain (z below), pieces, 0 below its domain
        zp = joins(fpe, -1.0, _FPE_SHIFT)
        y_hi, k_hi = fpe.value_and_derivative(np.array(fpe.domain[1]))
        block(-np.inf, poly(float(y_hi), -float(k_hi)), origin=zp[0])
        block(*refine(lambda z: fpe(_FPE_SHIFT - z), zp))
        block(zp[-1], poly(0.0))
        # f_V(v~) at z = clip(v~) + _FV_SHIFT; f_V(1) from the upper end up to the gap
        zv = joins(fv, 1.0, _FV_SHIFT)
        block(*refine(lambda z: fv(z - _FV_SHIFT), zv))
        block(zv[-1], poly(float(fv(np.array(1.0)))))
        # f_L(l~) at z = l~ >= 0: 0 below its domain, pieces, its constant extension above
        block(_GAP, poly(float(afl(np.array(afl.domain[0])))))
        block(*refine(afl, joins(afl, 1.0, 0.0)))
        block(afl.domain[1], poly(float(afl(np.array(afl.domain[1])))))
        lower = np.concatenate([p[0] for p in pieces])
        if np.any(np.diff(lower) <= 0):
            raise AssertionError("CurveTable pieces out of order")
        self._start = np.concatenate([p[1] for p in pieces])
        self._coef = np.ascontiguousarray(np.concatenate([p[2] for p in pieces], axis=1))  # (d1, pieces)
        self.n_pieces = len(lower)
        # O(1) piece lookup: uniform buckets narrower than the narrowest piece, so a bucket holds at most
        # one break; piece = first[bucket] + (z >= split[bucket]).  (np.searchsorted costs ~35 ns per
        # element here, the buckets ~10.)  Buckets beyond both ends clip to the extension pieces.
        breaks = lower[1:]
        w = 0.99 * float(np.min(np.diff(breaks)))
        z0 = float(breaks[0]) - w
        n_b = int(math.ceil((float(breaks[-1]) - z0) / w)) + 1
        b_lo = z0 + w * np.arange(n_b)
        self._first = np.searchsorted(breaks, b_lo, side="right").astype(np.intp)
        nxt = np.minimum(self._first, len(breaks) - 1)
        inside = (breaks[nxt] > b_lo) & (breaks[nxt] < b_lo + w)
        self._split = np.where(inside, breaks[nxt], np.inf)
        self._inv_w, self._off, self._top = 1.0 / w, -z0 / w, float(n_b - 1)
        self.n_buckets = n_b

    def buffers(self, shape) -> dict:
        """Work arrays and same-shape constants for a stacked argument of ``shape`` (3, ...)."""
        shape = tuple(shape)
        C = np.empty((self.degree + 1,) + shape)
        full = lambda v: np.full(shape, v)  # noqa: E731 (same-shape operands are the fastest numpy case)
        return {"t": np.empty(shape), "f": np.empty(shape), "ge": np.empty(shape, dtype=bool), "C": C,
                "rows": [C[k] for k in range(self.degree + 1)], "inv_w": full(self._inv_w),
                "off": full(self._off), "top": full(self._top), "zero": full(0.0)}

    def __call__(self, Z, Y, buf) -> np.ndarray:
        """Y = the curves at the table coordinates Z (any shape; usually (3, ...) = f_L, f_PE, f_V rows).

        Small temporaries (bucket and piece indices, 1-D gathers) are allocated: numpy's fancy
        indexing is ~10x faster than ``np.take(..., out=)`` on arrays this small (measured).
        """
        t, f, ge, rows = buf["t"], buf["f"], buf["ge"], buf["rows"]
        np.multiply(Z, buf["inv_w"], out=f)
        np.add(f, buf["off"], out=f)
        np.minimum(f, buf["top"], out=f)
        np.maximum(f, buf["zero"], out=f)
        b = f.astype(np.intp)  # truncation = floor for f >= 0
        np.greater_equal(Z, self._split[b], out=ge)
        idx = self._first[b]
        idx += ge  # second piece of a bucket that holds a break
        np.subtract(Z, self._start[idx], out=t)
        np.take(self._coef, idx, axis=1, out=buf["C"], mode="clip")
        np.multiply(rows[-1], t, out=Y)
        for c in rows[-2:0:-1]:
            np.add(Y, c, out=Y)
            np.multiply(Y, t, out=Y)
        np.add(Y, rows[0], out=Y)
        return Y

    def evaluate(self, x, which: str) -> np.ndarray:
        """One curve ('active_force_length', 'fiber_force_length' or 'force_velocity') at x (tests, plots)."""
        x = np.asarray(x, dtype=float)
        z = {"active_force_length": lambda: np.maximum(x, 0.0),  # both are 0 below l~ = 0.44
             "fiber_force_length": lambda: _FPE_SHIFT - np.maximum(x, 0.0),
             "force_velocity": lambda: np.clip(x, -1.0, 1.0) + _FV_SHIFT}[which]()
        return self(z, np.empty_like(z), self.buffers(z.shape))


class CoreForce:
    """Rigid-tendon Millard tendon force for arrays of shape ``shape`` (..., n_muscles), into preallocated buffers.

    Evaluates the equations of :func:`flycompile.muscle.tendon_force` (Millard et al. 2013, Sec. 2.4;
    the curves through :class:`CurveTable`):
    ``F = max(0, F_iso cos(alpha) (a f_L(l~) f_V(v~) + f_PE(l~) + beta v~))``, 0 while the fibre is
    held at its minimum length, with l~ = sqrt((L - l_ts)^2 + h^2)/l_opt, v~ = v cos(alpha)/(l_opt v_max).
    """

    def __init__(self, params: MuscleParams, shape, *, curves: MillardCurves = DEFAULT_CURVES,
                 table: CurveTable | None = None):
        from flycompile.muscle import minimum_fiber_length

        self.shape = tuple(shape)
        p = params.broadcast()
        if p.shape[-1:] != self.shape[-1:]:
            raise ValueError(f"parameters for {p.shape[-1:]} muscles, arrays of shape {self.shape}")
        bc = lambda v: np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), self.shape))  # noqa: E731
        self.f_iso, self.l_ts = bc(p.max_isometric_force), bc(p.tendon_slack_length)
        self.inv_lopt = bc(1.0 / p.optimal_fiber_length)
        self.inv_vel = bc(1.0 / (p.optimal_fiber_length * p.max_contraction_velocity))
        self.beta = bc(p.fiber_damping)
        self.l_min = bc(minimum_fiber_length(p, curves))
        h = p.optimal_fiber_length * np.sin(p.pennation_angle_at_optimal)
        self.h2, self.h = bc(h * h), bc(h)
        self.pennated = bool(np.any(h > 0))
        self.table = table if table is not None else CurveTable(curves)
        e = lambda: np.empty(self.shape)  # noqa: E731
        self._Z, self._Y = np.empty((3,) + self.shape), np.empty((3,) + self.shape)
        self._buf = self.table.buffers(self._Z.shape)
        self._lm, self._vn, self._cos, self._tmp = e(), e(), e(), e()
        self._ok = np.empty(self.shape, dtype=bool)
        full = lambda v: np.full(self.shape, v)  # noqa: E731
        self._c = {"fpe": full(_FPE_SHIFT), "fv": full(_FV_SHIFT), "one": full(1.0), "mone": full(-1.0),
                   "zero": full(0.0)}

    def __call__(self, length, velocity, activation, out) -> np.ndarray:
        """Tendon tension (units of max_isometric_force, uN) into ``out``; ``activation`` already in [a_min, 1]."""
        lm, vn, tmp, Z, Y = self._lm, self._vn, self._tmp, self._Z, self._Y
        np.subtract(length, self.l_ts, out=tmp)  # fibre length along the tendon (rigid tendon)
        if self.pennated:
            np.multiply(tmp, tmp, out=lm)
            np.add(lm, self.h2, out=lm)
            np.sqrt(lm, out=lm)  # fixed-width pennation: l_M = sqrt(h^2 + l_AT^2)
            np.maximum(lm, self.l_min, out=tmp)
            np.divide(self.h, tmp, out=tmp)  # sin(alpha) at the (clamped) fibre length
            np.multiply(tmp, tmp, out=tmp)
            np.subtract(1.0, tmp, out=tmp)
            np.sqrt(tmp, out=self._cos)
            np.multiply(velocity, self._cos, out=vn)  # v_M = v_MT cos(alpha)
            np.multiply(vn, self.inv_vel, out=vn)
        else:
            np.abs(tmp, out=lm)  # sqrt((L - l_ts)^2), as the core computes it for h = 0
            np.multiply(velocity, self.inv_vel, out=vn)
        np.greater_equal(lm, self.l_min, out=self._ok)  # not held at the minimum fibre length
        np.multiply(lm, self.inv_lopt, out=Z[0])  # f_L at l~
        c = self._c
        np.subtract(c["fpe"], Z[0], out=Z[1])  # f_PE at -l~ + shift
        np.minimum(vn, c["one"], out=Z[2])
        np.maximum(Z[2], c["mone"], out=Z[2])
        np.add(Z[2], c["fv"], out=Z[2])  # f_V at clip(v~) + shift
        self.table(Z, Y, self._buf)
        np.multiply(Y[0], Y[2], out=out)
        np.multiply(out, activation, out=out)
        np.multiply(vn, self.beta, out=tmp)
        np.add(tmp, Y[1], out=tmp)
        np.add(out, tmp, out=out)
        np.multiply(out, self.f_iso, out=out)
        if self.pennated:
            np.multiply(out, self._cos, out=out)  # tendon force = fibre force along the tendon
        np.multiply(out, self._ok, out=out)
        np.maximum(out, c["zero"], out=out)  # fibres cannot push
        return out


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
    """Shared bookkeeping: muscle -> tendon / actuator ids, batch of MjData."""

    mode = ""

    def __init__(self, model, mjmodel, *, batch: int = 1):
        import mujoco

        if batch < 1:
            raise FlycompileError(f"batch must be >= 1, got {batch}")
        self.model, self.mjmodel, self.batch = model, mjmodel, int(batch)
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

    def _excitation(self, excitation) -> np.ndarray:
        u = np.asarray(excitation, dtype=float)
        try:
            return np.broadcast_to(u, (self.batch, self.n))
        except ValueError:
            raise FlycompileError(f"excitation of shape {u.shape} does not fit {self.batch} x {self.n} muscles "
                                  f"({', '.join(self.names)})") from None


class NativeActuation(_Actuation):
    """MuJoCo's own muscles: ``ctrl = excitation``, MuJoCo's FLV curves and activation dynamics (``d.act``)."""

    mode = "native"

    def __init__(self, model, mjmodel, *, batch: int = 1):
        import mujoco

        super().__init__(model, mjmodel, batch=batch)
        bad = [n for n, a in zip(self.names, self.actuator_ids)
               if mjmodel.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_MUSCLE]
        if bad:
            raise FlycompileError(f"native actuation needs MuJoCo <muscle> actuators; '{bad[0]}' is not one "
                                  "(compile with CompileOptions(extra={'actuation': 'native'}), the default)")

    def step(self, data, excitation, nstep: int = 1) -> None:
        """Hold ``excitation`` (n,) or (B, n) as ctrl for ``nstep`` physics steps of every MjData."""
        import mujoco

        u = self._excitation(excitation)
        m = self.mjmodel
        for i, d in enumerate(_as_datas(data, self.batch)):
            d.ctrl[self.actuator_ids] = u[i]
            mujoco.mj_step(m, d, nstep=int(nstep))


class CoreActuation(_Actuation):
    """The reference Millard core drives MuJoCo: forces from the core every physics step, applied on the tendons.

    ``batch`` MjData instances of one MjModel step in lockstep; the force evaluation is vectorised
    over the batch.  State kept here (not in MjData): :attr:`activation` (B, n); :attr:`force` (B, n)
    holds the tendon tensions (uN) applied during the last physics step.
    """

    mode = "core"

    def __init__(self, model, mjmodel, *, batch: int = 1, curves: MillardCurves = DEFAULT_CURVES):
        import mujoco

        super().__init__(model, mjmodel, batch=batch)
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
        self.params = core_params(model, self.names)
        self.dt = float(m.opt.timestep)
        shape = (self.batch, self.n)
        self.kernel = CoreForce(self.params, shape, curves=curves)
        self.activation = np.empty(shape)
        self.force = np.zeros(shape)
        self._neg = np.empty(shape)
        self._L, self._V = np.empty(shape), np.empty(shape)
        self._rows = [(self._L[i], self._V[i], self._neg[i]) for i in range(self.batch)]
        self._views: dict[int, tuple] = {}
        self._jit = None  # (run_block, packed params, table) when the compiled loop is available (steploop)
        self._jit_adr: tuple = ((), None)  # (the MjData the addresses belong to, their addresses)
        self._act_prm = None  # activation constants broadcast to (B, n) for the compiled activation solve
        self._ends_buf = np.empty((_CHUNK_STEPS, self.batch, self.n))
        self.reset()

    def reset(self, activation=None) -> None:
        """Set the activation state (default: each muscle's minimum activation), clamped to [a_min, 1]."""
        a = self.params.minimum_activation if activation is None else np.asarray(activation, dtype=float)
        self.activation[:] = np.clip(np.broadcast_to(a, self.activation.shape), self.params.minimum_activation, 1.0)

    def tendon_force(self, length, velocity, activation) -> np.ndarray:
        """Core tendon tensions (B, n) uN at the given lengths (mm), lengthening speeds (mm/s), activations."""
        a = np.clip(np.broadcast_to(activation, self.activation.shape), self.params.minimum_activation, 1.0)
        L = np.broadcast_to(length, self.activation.shape)
        V = np.broadcast_to(velocity, self.activation.shape)
        return self.kernel(L, V, a, np.empty(self.activation.shape)).copy()

    def _data_views(self, d):
        """Cached numpy views of one MjData's tendon lengths/velocities and ctrl (valid for the MjData's life)."""
        v = self._views.get(id(d))
        if v is None or v[0] is not d:
            v = (d, d.ten_length, d.ten_velocity, d.ctrl)
            self._views[id(d)] = v
        return v

    def step(self, data, excitation, nstep: int = 1) -> None:
        """Advance every MjData by ``nstep`` physics steps with ``excitation`` (n,) or (B, n) held constant.

        Per physics step and MjData: ``mj_step1`` -> core force from ``ten_length``, ``ten_velocity`` and the
        activation at the start of the step -> ``ctrl = -force`` -> ``mj_step2``.
        """
        import mujoco

        nstep = int(nstep)
        if nstep < 0:
            raise FlycompileError(f"nstep must be >= 0, got {nstep}")
        datas = _as_datas(data, self.batch)
        u = self._excitation(excitation)
        views = [self._data_views(d) for d in datas]
        if len(self._views) > 4 * self.batch:  # forget MjData that were replaced
            keep = {id(d) for d in datas}
            self._views = {k: v for k, v in self._views.items() if k in keep}
        m, kernel, F, neg, n = self.mjmodel, self.kernel, self.force, self._neg, self.n
        run = self._compiled_loop()
        if run is not None:
            self._step_compiled(run, datas, u, nstep)
            return
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        direct = self.batch == 1 and self._ten_identity and self._act_identity
        if direct:  # the kernel reads MjData's arrays and writes its ctrl in place: no copies
            _, lv, vv, cv = views[0]
            d0, L, V, C = datas[0], lv[:n].reshape(1, n), vv[:n].reshape(1, n), cv[:n].reshape(1, n)
        else:
            L, V, rows = self._L, self._V, self._rows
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
                    for (d, lv, vv, _), (Lr, Vr, _) in zip(views, rows):
                        step1(m, d)
                        if self._ten_identity:
                            np.copyto(Lr, lv[:n])
                            np.copyto(Vr, vv[:n])
                        else:
                            Lr[:] = lv[self.tendon_ids]
                            Vr[:] = vv[self.tendon_ids]
                    kernel(L, V, a, F)
                    np.negative(F, out=neg)  # MuJoCo: a negative actuator force on a tendon shortens it
                    for (d, _, _, cv), (_, _, nr) in zip(views, rows):
                        if self._act_identity:
                            np.copyto(cv[:n], nr)
                        else:
                            cv[self.actuator_ids] = nr
                        step2(m, d)
                    a = ends[k]
            self.activation[:] = a
            done += k_chunk

    # -- the compiled loop (flycompile.sim.steploop): same equations, no Python inside a block of steps

    def _compiled_loop(self):
        from flycompile.sim import steploop

        if not steploop.available():
            return None
        if self._jit is None:
            packed = steploop.CoreKernelParams(self.kernel)
            self._jit = (steploop.block_runner(), packed.prm, packed.table)
        return self._jit

    def _step_compiled(self, run, datas, u, nstep: int) -> None:
        from flycompile.sim.steploop import addresses

        (fn, act_ends), prm, table = run
        pr = self.params
        if self._act_prm is None:
            shp = self.activation.shape
            self._act_prm = tuple(np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), shp)) for x in
                                  (pr.activation_time_constant, pr.deactivation_time_constant, pr.minimum_activation))
        tau_a, tau_d, a_min = self._act_prm
        uc = np.ascontiguousarray(u, dtype=float)
        held = self._jit_adr[0]
        # MjData keep their buffers for life: cache their addresses per batch, holding the MjData themselves
        # (not their ids, which Python may reuse for a new object once an old one is freed)
        if len(held) != len(datas) or any(a is not b for a, b in zip(held, datas)):
            self._jit_adr = (tuple(datas), addresses(datas, [self.mjmodel] * len(datas)))
        mp, dp, ten, vel, ctrl = self._jit_adr[1]
        done = 0
        while done < nstep:
            k_chunk = min(_CHUNK_STEPS, nstep - done)
            ends = self._ends_buf if self._ends_buf.shape[0] == k_chunk else np.empty((k_chunk,) + self.activation.shape)
            act_ends(self.activation, uc, tau_a, tau_d, a_min, self.dt, ends)
            fn(mp, dp, ten, vel, ctrl, self.tendon_ids, self.actuator_ids, prm, self.activation, ends, self.force, *table)
            self.activation[:] = ends[-1]
            done += k_chunk
