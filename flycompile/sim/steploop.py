"""The compiled physics-step loop of ``core`` actuation: MuJoCo's ``mj_step1``/``mj_step2`` and the Hill core in one JIT loop.

Why this module exists: with ``core`` actuation every physics step is ``mj_step1`` → core tendon force
from ``ten_length``/``ten_velocity`` → ``ctrl = −F`` → ``mj_step2`` (:mod:`flycompile.sim.actuation`).  The
foreleg's MuJoCo step costs ~6 µs, but driving it from Python costs ~25 µs more per step (two binding
calls and ~30 numpy calls on 15-element arrays, each ~0.5–1 µs of interpreter overhead).  At 10 kHz
that overhead, not the physics, set the speed of forward replay, the fit and the RL environment.

What it does: a numba ``@njit`` loop calls MuJoCo's C functions ``mj_step1``/``mj_step2`` directly
(ctypes handles to the ``libmujoco`` that ships inside the ``mujoco`` wheel, on the raw ``mjModel*`` /
``mjData*`` addresses the bindings expose as ``_address``) and evaluates the core's tendon force per
muscle in scalar code in between, reading and writing MjData's own arrays through their addresses.
No Python runs inside a block of steps; measured on the foreleg: ~6.5 µs per physics step, within
~0.3 µs of bare ``mj_step`` (``python benchmarks/bench_actuation.py``).

The force is the same rigid-tendon Millard equation as :class:`flycompile.muscle.tabulated.CoreForce`
(Millard et al. 2013, Sec. 2.4; OpenSim 4.6 ``Millard2012EquilibriumMuscle`` with a rigid tendon),
with the same tabulated curves (:class:`flycompile.muscle.tabulated.CurveTable`, read through its public
``lookup``: bucket lookup, Horner) in the same operation order, so it agrees with the numpy kernel to
round-off (tests/sim/test_steploop.py).  It imports only :mod:`flycompile.muscle.tabulated`, never the
actuation that calls it.

Falls back cleanly: :func:`available` is False when numba is missing, the ``libmujoco`` shared library
cannot be found, or ``FLYCOMPILE_JIT=0`` is set (then the numpy path in :mod:`flycompile.sim.actuation` runs;
it is also the reference the tests compare against).  A MuJoCo *error* (``mju_error``, not a warning)
inside the compiled loop cannot be turned into a Python exception there; MuJoCo raises those only for
programming errors (e.g. a corrupt model), not for unstable simulations, which show up as warnings and
non-finite states that the callers check after each block (:func:`run_block`) or that :func:`run_frames`
checks after each frame.

:func:`run_frames` is the whole frame loop of :func:`flycompile.sim.forward.simulate` compiled (prescribed DoFs,
applied torques, the activation solve and the blocks of steps, the instability checks): it works on raw
addresses with no bounds checks, so its caller checks every shape and index first.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os

import numpy as np

__all__ = ["CoreKernelParams", "addresses", "available", "block_runner", "frame_runner", "state_addresses"]

from flycompile.muscle.tabulated import FPE_SHIFT as _FPE_SHIFT  # module globals: numba freezes them as constants
from flycompile.muscle.tabulated import FV_SHIFT as _FV_SHIFT


def _env_disabled() -> bool:
    return os.environ.get("FLYCOMPILE_JIT", "1").strip().lower() in ("0", "false", "no", "off")


@functools.lru_cache(maxsize=1)
def _mujoco_lib():
    """ctypes handle of the libmujoco the Python bindings themselves load (the wheel's own copy), or None."""
    try:
        import mujoco
    except ImportError:
        return None
    here = os.path.dirname(mujoco.__file__)
    cands = sorted(glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib"))
                   + glob.glob(os.path.join(here, "mujoco.dll")))
    for path in cands:
        try:
            lib = ctypes.CDLL(path)
            for fn in (lib.mj_step1, lib.mj_step2):
                fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
                fn.restype = None
            return lib
        except OSError:
            continue
    return None


try:  # the kernels; module-level and free of embedded addresses so numba can cache them on disk (cache=True)
    import numba
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic
except ImportError:  # numba missing: available() is False and flycompile.sim.actuation runs its numpy loop
    numba = None

if numba is not None:

    def _pointer_cast(elem):
        """An intrinsic: an integer address (of an array inside MjData) as an ``elem*`` (numba.carray needs one)."""

        @intrinsic
        def cast(typingctx, addr):
            sig = types.CPointer(elem)(types.intp)

            def codegen(context, builder, signature, args):
                return builder.inttoptr(args[0], context.get_value_type(types.CPointer(elem)))

            return sig, codegen

        return cast

    _as_ptr = _pointer_cast(types.float64)  # qpos, qvel, ten_length, ctrl, ... (float64)
    _as_i32ptr = _pointer_cast(types.int32)  # a warning counter (mjWarningStat.number, int)

    @intrinsic
    def _call(typingctx, fn, m, d):
        """Call the C function at address fn as ``void fn(const mjModel*, mjData*)`` (mj_step1 / mj_step2).

        The addresses are arguments, not constants baked into the machine code, so the compiled loop
        is valid in every process and numba's on-disk cache can be used (no ~2 s compile per run).
        """
        sig = types.void(types.intp, types.intp, types.intp)

        def codegen(context, builder, signature, args):
            vp = ir.IntType(8).as_pointer()
            fnty = ir.FunctionType(ir.VoidType(), [vp, vp])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp)])
            return context.get_dummy_value()

        return sig, codegen

    @numba.njit(cache=True, inline="always")
    def curve(z, first, split, start, coef, inv_w, off, top):
        # CurveTable.__call__ for one argument: bucket → piece → Horner in t = z − start
        f = z * inv_w
        f = f + off
        f = min(f, top)
        f = max(f, 0.0)
        b = int(f)
        i = first[b]
        if z >= split[b]:
            i += 1
        t = z - start[i]
        deg = coef.shape[0] - 1
        y = coef[deg, i] * t
        for k in range(deg - 1, 0, -1):
            y = y + coef[k, i]
            y = y * t
        return y + coef[0, i]

    @numba.njit(cache=True, nogil=True)
    def activation_ends(a0, u, tau_a, tau_d, a_min, dt, ends):
        """ends[j] = activation after (j+1)·dt from a0 with u held: flycompile.muscle.activation_step, scalar.

        The same closed forms (Thelen 2003 form of OpenSim's Millard2012 activation, b = 0.5, c = 1.5):
        deactivation explicit, activation by Newton in ln w.  All arrays (P, n); ends (K, P, n).
        """
        b, c = 0.5, 1.5
        K = ends.shape[0]
        P, n = a0.shape
        for p in range(P):
            for i in range(n):
                lo = a_min[p, i]
                a = min(max(a0[p, i], lo), 1.0)
                uu = u[p, i]
                for j in range(K):
                    T = (j + 1) * dt
                    if uu < a:
                        td = T / tau_d[p, i]
                        k = b + c * uu
                        w0 = a - uu
                        kt = k * td
                        phi = 1.0 + 0.5 * kt if abs(kt) < 1e-8 else np.expm1(kt) / kt
                        r = uu + 1.0 / (np.exp(kt) / w0 + c * td * phi)
                    elif uu > a:
                        tu = T / tau_a[p, i]
                        k = b + c * uu
                        q = c / k
                        w0 = uu - a
                        rhs = np.log(w0) - q * w0 - tu / k
                        y = min(rhs + q * w0 * np.exp(-tu / k), np.log(w0))
                        for _ in range(30):
                            ey = np.exp(y)
                            y_new = y - (y - q * ey - rhs) / (1.0 - q * ey)
                            conv = abs(y_new - y) <= 1e-15 * max(1.0, abs(y))
                            y = y_new
                            if conv:
                                break
                        r = uu - np.exp(y)
                    else:
                        r = a
                    ends[j, p, i] = min(max(r, lo), 1.0)

    # The GIL stays held: MuJoCo may call a Python warning handler (mujoco.set_mju_user_warning) from inside
    # mj_step1/mj_step2, and the fit installs one (flycompile.fit.problem.quiet_mujoco_warnings).
    @numba.njit(cache=True)
    def run_block(step1, step2, mptr, dptr, ten_adr, vel_adr, ctrl_adr, ten_ids, act_ids, prm, a0, ends, F,
                  first, split, start, coef, inv_w, off, top):
        """Step every instance p (MjModel mptr[p], MjData dptr[p]) K = len(ends) times in lockstep.

        prm (P, n, 8): f_iso, l_ts, 1/l_opt, 1/(l_opt v_max), beta, l_min, h^2, h.  a0 (P, n): activation
        during step 1; ends (K, P, n): activation at the end of steps 1..K (the activation during step
        k+1).  F (P, n) receives the tensions of the last step.
        """
        P, n = F.shape
        K = ends.shape[0]
        n_ten = ten_ids.max() + 1
        n_act = act_ids.max() + 1
        for k in range(K):
            for p in range(P):
                _call(step1, mptr[p], dptr[p])
            for p in range(P):
                L = numba.carray(_as_ptr(ten_adr[p]), (n_ten,))
                V = numba.carray(_as_ptr(vel_adr[p]), (n_ten,))
                C = numba.carray(_as_ptr(ctrl_adr[p]), (n_act,))
                for i in range(n):
                    a = a0[p, i] if k == 0 else ends[k - 1, p, i]
                    f_iso, l_ts, inv_lopt, inv_vel = prm[p, i, 0], prm[p, i, 1], prm[p, i, 2], prm[p, i, 3]
                    beta, l_min, h2, h = prm[p, i, 4], prm[p, i, 5], prm[p, i, 6], prm[p, i, 7]
                    tmp = L[ten_ids[i]] - l_ts  # fibre length along the tendon (rigid tendon)
                    if h > 0.0:
                        lm = np.sqrt(tmp * tmp + h2)  # fixed-width pennation
                        s = h / max(lm, l_min)
                        cos = np.sqrt(1.0 - s * s)
                        vn = (V[ten_ids[i]] * cos) * inv_vel
                    else:
                        lm = abs(tmp)
                        cos = 1.0
                        vn = V[ten_ids[i]] * inv_vel
                    z0 = lm * inv_lopt
                    fl = curve(z0, first, split, start, coef, inv_w, off, top)
                    fpe = curve(_FPE_SHIFT - z0, first, split, start, coef, inv_w, off, top)
                    fv = curve(max(min(vn, 1.0), -1.0) + _FV_SHIFT, first, split, start, coef, inv_w, off, top)
                    out = fl * fv
                    out = out * a
                    out = out + (vn * beta + fpe)
                    out = out * f_iso
                    if h > 0.0:
                        out = out * cos
                    if not lm >= l_min:
                        out = 0.0
                    out = max(out, 0.0)  # fibres cannot push
                    F[p, i] = out
                    C[act_ids[i]] = -out  # MuJoCo: a negative actuator force on a tendon shortens it
            for p in range(P):
                _call(step2, mptr[p], dptr[p])

    # the kernels run_frames calls, under names of their own: numba resolves them when run_frames compiles, and a
    # profiler that wraps the public names in Python (benchmarks/profile_fit.py) must not reach inside it
    _block_kernel = run_block
    _activation_kernel = activation_ends

    @numba.njit(cache=True)
    def run_frames(step1, step2, k0, k1, members, mptr, dptr, ten_adr, vel_adr, ctrl_adr, qpos_adr, qvel_adr,
                   qfrc_adr, warn_adr, ten_ids, act_ids, prm, act, tau_a, tau_d, a_min, dt, n_q, n_v,
                   piece_steps, held_u, held_tq, applied_dofs, pq, pqd, p_q, p_v, qa, va, ref_q, max_speed,
                   max_dev, u, ends, F, q_out, qd_out, a_out, frames, flag, first, split, start, coef, inv_w, off,
                   top):
        """Frame intervals k0..k1-1 of :func:`flycompile.sim.forward.simulate` for the live members, compiled.

        The same operations in the same order as the Python frame loop there (so the same numbers to the bit):
        per frame interval k, the prescribed DoFs' (q, qd) are set (``p_q`` empty: none); per sub-interval j
        with ``piece_steps[k, j]`` > 0 steps, the applied torques ``held_tq[k, j]`` are written to
        ``qfrc_applied[applied_dofs]`` (``applied_dofs`` empty: none) and the members step with the held
        excitation ``held_u[k, j, members[p]]`` in blocks of at most ``ends.shape[0]`` physics steps
        (:func:`activation_ends` then :func:`run_block`, as ``CoreActuation`` steps); after the frame, each
        member's checked state is tested in :func:`flycompile.sim.forward.check_state`'s conditions (MuJoCo's
        bad-acceleration counter, non-finite q/qd, |qd| > max_speed, |q − q_ref| > max_dev).  Members that pass
        get their q, qd, activation written at frame k+1 of the (B, T, ·) outputs and ``frames`` = k+2.  Returns
        ``(next frame interval, physics steps)``: k1, or k+1 after the first frame where some member failed
        (``flag[p]`` True; the caller names the reason and goes on with the others).
        """
        P, n = act.shape
        D = qa.shape[0]
        kmax = ends.shape[0]
        steps = 0
        for k in range(k0, k1):
            if p_q.shape[0] > 0:  # these DoFs follow the reference (the fit's joint isolation)
                for p in range(P):
                    Q = numba.carray(_as_ptr(qpos_adr[p]), (n_q,))
                    Vq = numba.carray(_as_ptr(qvel_adr[p]), (n_v,))
                    for j in range(p_q.shape[0]):
                        Q[p_q[j]] = pq[k, j]
                    for j in range(p_v.shape[0]):
                        Vq[p_v[j]] = pqd[k, j]
            for jp in range(piece_steps.shape[1]):
                ns = piece_steps[k, jp]
                if ns <= 0:
                    continue
                if applied_dofs.shape[0] > 0:
                    for p in range(P):
                        A = numba.carray(_as_ptr(qfrc_adr[p]), (n_v,))
                        for j in range(applied_dofs.shape[0]):
                            A[applied_dofs[j]] = held_tq[k, jp, j]
                for p in range(P):
                    for i in range(n):
                        u[p, i] = held_u[k, jp, members[p], i]
                done = 0
                while done < ns:
                    kc = min(kmax, ns - done)
                    e = ends[:kc]
                    _activation_kernel(act, u, tau_a, tau_d, a_min, dt, e)
                    _block_kernel(step1, step2, mptr, dptr, ten_adr, vel_adr, ctrl_adr, ten_ids, act_ids, prm, act, e,
                                  F, first, split, start, coef, inv_w, off, top)
                    for p in range(P):
                        for i in range(n):
                            act[p, i] = e[kc - 1, p, i]
                    done += kc
                steps += ns
            anyflag = False
            for p in range(P):
                Q = numba.carray(_as_ptr(qpos_adr[p]), (n_q,))
                Vq = numba.carray(_as_ptr(qvel_adr[p]), (n_v,))
                W = numba.carray(_as_i32ptr(warn_adr[p]), (1,))
                bad = W[0] > 0
                spd = False
                dev = False
                dev_nan = False
                for j in range(D):
                    x = Q[qa[j]]
                    v = Vq[va[j]]
                    if not (np.isfinite(x) and np.isfinite(v)):
                        bad = True
                    if abs(v) > max_speed:
                        spd = True
                    e = abs(x - ref_q[k + 1, j])
                    if e > max_dev:
                        dev = True
                    elif not e == e:  # NaN (a NaN in the reference): numpy's max over the row is NaN, not > max_dev
                        dev_nan = True
                flag[p] = bad or spd or (dev and not dev_nan)
                anyflag = anyflag or flag[p]
            for p in range(P):
                if flag[p]:
                    continue
                b = members[p]
                Q = numba.carray(_as_ptr(qpos_adr[p]), (n_q,))
                Vq = numba.carray(_as_ptr(qvel_adr[p]), (n_v,))
                for j in range(D):
                    q_out[b, k + 1, j] = Q[qa[j]]
                    qd_out[b, k + 1, j] = Vq[va[j]]
                for i in range(n):
                    a_out[b, k + 1, i] = act[p, i]
                frames[b] = k + 2
            if anyflag:
                return k + 1, steps
        return k1, steps


@functools.lru_cache(maxsize=1)
def _compiled():
    """(run_block, activation_ends, run_frames) bound to this process's mj_step1/mj_step2, or None if unavailable."""
    lib = _mujoco_lib()
    if lib is None or numba is None:
        return None
    s1 = ctypes.cast(lib.mj_step1, ctypes.c_void_p).value
    s2 = ctypes.cast(lib.mj_step2, ctypes.c_void_p).value

    def run(*args):
        return run_block(s1, s2, *args)

    def frames(*args):
        return run_frames(s1, s2, *args)

    return run, activation_ends, frames


def available() -> bool:
    """True if the compiled loop can run here (numba importable, libmujoco found, not disabled by FLYCOMPILE_JIT=0)."""
    return not _env_disabled() and _compiled() is not None


class CoreKernelParams:
    """The per-muscle constants of a :class:`flycompile.muscle.tabulated.CoreForce` packed for the compiled loop.

    ``prm`` (P, n, 8) (:meth:`~flycompile.muscle.tabulated.CoreForce.packed`); ``table`` the arguments
    ``first, split, start, coef, inv_w, off, top`` of :func:`run_block` (:attr:`CurveTable.lookup`).
    """

    def __init__(self, kernel):
        self.prm = kernel.packed()
        self.table = tuple(kernel.table.lookup)


def block_runner():
    """The compiled ``(run_block, activation_ends)`` functions (see :func:`_compiled`), or None if not :func:`available`."""
    return _compiled()[:2] if available() else None


def frame_runner():
    """The compiled :func:`run_frames` bound to this process's mj_step1/mj_step2, or None if not :func:`available`."""
    return _compiled()[2] if available() else None


def addresses(datas, models) -> tuple[np.ndarray, ...]:
    """Raw addresses (intp arrays) of each MjModel/MjData and of its ten_length, ten_velocity and ctrl arrays."""
    mp = np.array([m._address for m in models], dtype=np.intp)
    dp = np.array([d._address for d in datas], dtype=np.intp)
    ten = np.array([d.ten_length.ctypes.data for d in datas], dtype=np.intp)
    vel = np.array([d.ten_velocity.ctypes.data for d in datas], dtype=np.intp)
    ctrl = np.array([d.ctrl.ctypes.data for d in datas], dtype=np.intp)
    return mp, dp, ten, vel, ctrl


def state_addresses(datas, bad_warning: int) -> tuple[np.ndarray, ...]:
    """Raw addresses of each MjData's qpos, qvel, qfrc_applied and of the counter of MuJoCo warning `bad_warning`
    (``warning[bad_warning].number``, an int32), for :func:`run_frames`."""
    qp = np.array([d.qpos.ctypes.data for d in datas], dtype=np.intp)
    qv = np.array([d.qvel.ctypes.data for d in datas], dtype=np.intp)
    qf = np.array([d.qfrc_applied.ctypes.data for d in datas], dtype=np.intp)
    num = [d.warning.number for d in datas]  # views into MjData: stride = sizeof(mjWarningStat)
    wa = np.array([w.ctypes.data + bad_warning * w.strides[0] for w in num], dtype=np.intp)
    return qp, qv, qf, wa
