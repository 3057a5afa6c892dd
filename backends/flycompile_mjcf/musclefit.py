"""MuJoCo ``<muscle>`` parameters fitted to the reference Millard core, and the report of what the fit leaves.

Owns the choice of the MJCF backend's native muscle parameters (``lmin``, ``lmax``, ``vmax``,
``fpmax``, ``fvmax``, ``force``; ``range`` is the writer's length map) and the ``flycompile
check-muscles`` report (:func:`muscle_fit_report`, :func:`format_report`).  Like MyoConverter's
muscle-curve optimisation against OpenSim (Wang et al. 2022, "MyoSim", ICRA), but deterministic, fast
(~2 ms per muscle) and reported instead of hidden.

MuJoCo's muscle (``mju_muscleGain``/``mju_muscleBias``, engine_util_misc.c; re-implemented in numpy
here and checked against MuJoCo in tests/backends/test_musclefit.py) is a fixed family: with
``l = range[0] + (L - lengthrange[0])/L0`` and ``V = v/(L0 vmax)``, the tension is
``force·(act·FL(l; lmin, lmax)·FV(V; fvmax) + fpmax·FP(l; lmax))`` (piecewise quadratics), plus the
tendon damping ``d·v`` the writer adds for Millard's fibre damping.  The core's rigid-tendon Millard
tension is ``F_max cos(alpha) (a f_L(l~) f_V(v~) + f_PE(l~) + beta v~)`` (quintic Béziers).

The fit, per muscle, over its operating domain: MTU lengths L in the written ``lengthrange`` (41
points), lengthening speeds v with |v| <= ``VELOCITY_FRACTION``·l_opt·v_max (21 points; the walking
clip, data/motions/walking.npz, reaches 0.1–1.0 of that, most muscles < 0.5), activations a uniform in [0, 1]
(integrated exactly: the force is affine in a).  The least-squares objective is
``J = mean over (L, v) of E_a[(a·A + P)^2] = mean(A^2/3 + A·P + P^2)`` with A, P the active and
passive force errors in units of F_max.

* The length map is kept as the writer derives it (``l`` = Millard's normalised fibre length, so
  MuJoCo's optimal length L0 is the optimal fibre length): shifting it buys < 0.2 % RMS (measured).
* MuJoCo's force–velocity family cannot follow Millard's (isometric slope 2 against 5), and the
  Millard curves are the same for every muscle, so the velocity shape is fitted once, on the normalised
  curves: ``vmax = rho·v_max`` (in L0/s) and ``fvmax`` minimise mean_v (k·FV(v~/rho) - f_V(v~))^2 over
  the velocity grid (coarse-to-fine grid search; k is the optimal scale).
* Per muscle: ``lmin``, ``lmax`` by a coarse-to-fine grid search (19×20 then two 9×9 zooms); for
  every candidate the active and passive scales (``force = phi·F_max``, ``fpmax = psi/phi``) solve
  the 2×2 normal equations of J in closed form (J's dependence on the (L, v) grid factorises, so a
  candidate costs O(41)).  A 1e-6 ridge pulls parameters the domain does not constrain (a muscle that
  never reaches the descending limb or the passive range) to Millard's values (lmin 0.4441, lmax
  1.8123, FP = 1 at l~ = 1.7, phi = 1).
* Activation dynamics are not fitted: ``timeconst`` = Millard's (MuJoCo uses the same
  tau_a(0.5 + 1.5a), tau_d/(0.5 + 1.5a) form); MuJoCo integrates activation with explicit Euler and
  has no minimum activation.  At the fly's tau_act = 0.1 ms = dt that Euler step overshoots (held at 1
  by the actrange clamp): from rest a full excitation gives activation 1 after one step, the exact
  solution 0.62 (benchmarks/bench_actuation.py), one more reason ``core`` is the default.

Documented bounds (tests/backends/test_musclefit.py): every muscle of the bundled foreleg stays within
``RMS_BOUND_PCT`` (5 %) RMS and ``MAX_BOUND_PCT`` (20 %) max error, in % of F_max, over its operating
domain (measured: 2.3–3.7 % RMS, 8.4–18.4 % max; the largest errors are at slow lengthening, where
Millard's f_V rises with slope 5 and MuJoCo's with 2.8, and on the ascending limb).  Muscles that sweep
most of the force–length curve exceed them, and the report says so: the synthetic two_link hip muscles
(l~ 0.44–1.72 and, pennated, 0.75–2.49) reach 6–10 % RMS and 20–36 % max.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from flycompile.muscle import DEFAULT_CURVES, MuscleParams, force_coefficients, tendon_force

__all__ = ["VELOCITY_FRACTION", "RMS_BOUND_PCT", "MAX_BOUND_PCT", "MILLARD_LMIN", "MILLARD_LMAX",
           "fl_curve", "fv_curve", "fp_curve", "native_tension", "velocity_shape", "fit_native_muscle",
           "muscle_fit_report", "format_report"]

VELOCITY_FRACTION = 0.5  # fit/report domain |v| <= VELOCITY_FRACTION * l_opt * v_max
RMS_BOUND_PCT = 5.0  # documented bound: RMS native-vs-core tension error, % of F_max, every muscle
MAX_BOUND_PCT = 20.0  # documented bound: max error over the domain, % of F_max

MILLARD_LMIN = 0.4441  # support of Millard's default active force-length curve (OpenSim 4.6 defaults)
MILLARD_LMAX = 1.8123
_MILLARD_FP_ONE = 1.7  # Millard's passive curve reaches 1 at l~ = 1 + strain 0.7
_RIDGE = 1e-6
_N_LENGTH, _N_VELOCITY = 41, 21


# ----------------------------------------------------------------------------- MuJoCo's muscle curves (numpy)


def fl_curve(l, lmin, lmax):
    """mju_muscleGainLength: piecewise quadratic, 0 outside [lmin, lmax], peak 1 at l = 1."""
    l = np.asarray(l, dtype=float)
    lmin, lmax = np.asarray(lmin, dtype=float), np.asarray(lmax, dtype=float)
    a, b = 0.5 * (lmin + 1.0), 0.5 * (1.0 + lmax)
    with np.errstate(divide="ignore", invalid="ignore"):
        y = np.where(l <= a, 0.5 * ((l - lmin) / (a - lmin)) ** 2,
                     np.where(l <= 1.0, 1.0 - 0.5 * ((1.0 - l) / (1.0 - a)) ** 2,
                              np.where(l <= b, 1.0 - 0.5 * ((l - 1.0) / (b - 1.0)) ** 2,
                                       0.5 * ((lmax - l) / (lmax - b)) ** 2)))
    return np.where((l >= lmin) & (l <= lmax), y, 0.0)


def fv_curve(V, fvmax):
    """Force-velocity factor of mju_muscleGain (V in L0·vmax per second, positive lengthening)."""
    V = np.asarray(V, dtype=float)
    y = np.asarray(fvmax, dtype=float) - 1.0
    return np.where(V <= -1.0, 0.0, np.where(V <= 0.0, (V + 1.0) ** 2,
                                             np.where(V <= y, (y + 1.0) - (y - V) ** 2 / y, y + 1.0)))


def fp_curve(l, lmax):
    """Passive shape of mju_muscleBias (without force·fpmax): half-quadratic to b = (1 + lmax)/2, linear beyond."""
    l = np.asarray(l, dtype=float)
    b = 0.5 * (1.0 + np.asarray(lmax, dtype=float))
    return np.where(l <= 1.0, 0.0, np.where(l <= b, 0.5 * ((l - 1.0) / (b - 1.0)) ** 2, 0.5 + (l - b) / (b - 1.0)))


def native_tension(prm: dict, length, velocity, activation, *, damping: float = 0.0):
    """Tension (positive pulling) of a MuJoCo muscle with parameters ``prm`` (keys as native_muscle_params).

    ``-(gain·act + bias)`` of MuJoCo's muscle plus the tendon's damping force ``damping·v``.
    """
    lo, hi = prm["lengthrange"]
    r0, r1 = prm["range"]
    L0 = (hi - lo) / (r1 - r0)
    l = r0 + (np.asarray(length, dtype=float) - lo) / L0
    V = np.asarray(velocity, dtype=float) / (L0 * prm["vmax"])
    f = prm["force"]
    return (f * (np.asarray(activation, dtype=float) * fl_curve(l, prm["lmin"], prm["lmax"]) * fv_curve(V, prm["fvmax"])
                 + prm["fpmax"] * fp_curve(l, prm["lmax"])) + damping * np.asarray(velocity, dtype=float))


# ----------------------------------------------------------------------------- the fit


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` over the last axis by numpy's own (pairwise) summation, not BLAS.

    The BLAS kernel's summation order and FMA use depend on the CPU (OPENBLAS_CORETYPE), so
    with ``@`` the fitted parameters' last bits, and the compiled bytes, did too.
    """
    return np.sum(a * b, axis=-1)


def _velocity_grid(fraction: float) -> np.ndarray:
    return np.linspace(-fraction, fraction, _N_VELOCITY)


def _zoom(objective, lo, hi, counts, zooms, zoom_counts):
    """Deterministic coarse-to-fine grid search of a vectorised 2-D objective(x (K,), y (K,)) -> (K,)."""
    (x_lo, y_lo), (x_hi, y_hi) = lo, hi
    nx, ny = counts
    best = None
    for level in range(zooms + 1):
        xs, ys = np.linspace(x_lo, x_hi, nx), np.linspace(y_lo, y_hi, ny)
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        J = objective(X.ravel(), Y.ravel())
        k = int(np.argmin(J))
        best = (float(X.ravel()[k]), float(Y.ravel()[k]))
        dx, dy = (x_hi - x_lo) / (nx - 1), (y_hi - y_lo) / (ny - 1)
        x_lo, x_hi = max(lo[0], best[0] - dx), min(hi[0], best[0] + dx)
        y_lo, y_hi = max(lo[1], best[1] - dy), min(hi[1], best[1] + dy)
        nx, ny = zoom_counts
    return best


@functools.lru_cache(maxsize=8)
def velocity_shape(fraction: float = VELOCITY_FRACTION) -> tuple[float, float]:
    """(rho, fvmax): MuJoCo's FV(v~/rho; fvmax), scaled, closest to Millard's f_V for |v~| <= fraction.

    A pure function of the (fixed) default Millard curve; cached so a compile fits it once.
    """
    v = _velocity_grid(fraction)
    target = DEFAULT_CURVES.force_velocity(v)

    def objective(rho, fvmax):
        g = fv_curve(v[None, :] / rho[:, None], fvmax[:, None])
        k = _dot(g, target) / np.maximum(_dot(g, g), 1e-300)
        return np.mean((k[:, None] * g - target[None, :]) ** 2, axis=1)

    return _zoom(objective, (0.2, 1.01), (2.0, 2.5), (37, 30), 3, (9, 9))


_MIN_SCALE = 1e-9  # the force scale or fpmax written when the fit gives none (MuJoCo wants them positive)


def _default_fpmax(lmax):
    """fpmax that makes MuJoCo's passive force 1 at l~ = 1.7, as Millard's default curve."""
    return 1.0 / fp_curve(_MILLARD_FP_ONE, lmax)


def fit_native_muscle(muscle, *, lengthrange, range_, damping: float,
                      velocity_fraction: float = VELOCITY_FRACTION) -> dict:
    """Fitted ``lmin, lmax, vmax, fpmax, fvmax, force`` for one Millard muscle (see the module docstring).

    ``lengthrange`` = (lo, hi) mm and ``range_`` = (l(lo), l(hi)) are the writer's length map;
    ``damping`` is the tendon damping (uN·s/mm) the writer adds.  Also returns ``fit_rms_pct`` and
    ``fit_max_pct`` (% of F_max on the fit grid, numpy model of MuJoCo's curves).
    """
    lo, hi = float(lengthrange[0]), float(lengthrange[1])
    r0, r1 = float(range_[0]), float(range_[1])
    L0 = (hi - lo) / (r1 - r0)
    f_max, l_opt, v_max = muscle.max_isometric_force, muscle.optimal_fiber_length, muscle.max_contraction_velocity
    rho, fvmax = velocity_shape(float(velocity_fraction))
    p = MuscleParams(max_isometric_force=f_max, optimal_fiber_length=l_opt,
                     tendon_slack_length=muscle.tendon_slack_length, max_contraction_velocity=v_max,
                     pennation_angle_at_optimal=muscle.pennation_angle, fiber_damping=muscle.fiber_damping,
                     activation_time_constant=muscle.activation_time_constant,
                     deactivation_time_constant=muscle.deactivation_time_constant,
                     minimum_activation=muscle.minimum_activation)
    L = np.linspace(lo, hi, _N_LENGTH)
    vn = _velocity_grid(float(velocity_fraction))
    V = vn * l_opt * v_max
    active, passive = force_coefficients(p, L[:, None], V[None, :])
    tA = active / f_max  # (N_l, N_v): targets in units of F_max
    tP = (passive - damping * V[None, :]) / f_max  # the tendon damping is outside the <muscle>
    l = r0 + (L - lo) / L0  # MuJoCo's normalised length on the grid
    vmax_mj = rho * v_max * l_opt / L0  # V_mujoco = v / (L0 vmax) = v~/rho (no pennation)
    fvv = fv_curve(V / (L0 * vmax_mj), fvmax)  # (N_v,)
    cv2, cv1 = np.mean(fvv * fvv), np.mean(fvv)
    uA, uP = _dot(tA, fvv) / len(fvv), _dot(tP, fvv) / len(fvv)  # (N_l,)
    sA, sP = tA.mean(axis=1), tP.mean(axis=1)
    AA, AP, PP = np.mean(tA * tA), np.mean(tA * tP), np.mean(tP * tP)

    def solve(lmin, lmax):
        G = fl_curve(l[None, :], lmin[:, None], lmax[:, None])  # (K, N_l)
        Q = fp_curve(l[None, :], lmax[:, None])
        Sgg, SgA, SgP = np.mean(G * G, 1) * cv2, _dot(G, uA) / len(l), _dot(G, uP) / len(l)
        Sgp, Spp = np.mean(G * Q, 1) * cv1, np.mean(Q * Q, 1)
        SpA, SpP = _dot(Q, sA) / len(l), _dot(Q, sP) / len(l)
        psi0 = _default_fpmax(lmax)
        # J(phi, psi) = (phi^2 Sgg - 2 phi SgA + AA)/3 + (phi psi Sgp - phi SgP - psi SpA + AP)
        #               + (psi^2 Spp - 2 psi SpP + PP) + ridge ((phi - 1)^2 + (psi - psi0)^2)
        a11, a12, a22 = 2.0 * Sgg / 3.0 + 2 * _RIDGE, Sgp, 2.0 * Spp + 2 * _RIDGE
        b1, b2 = 2.0 * SgA / 3.0 + SgP + 2 * _RIDGE, SpA + 2.0 * SpP + 2 * _RIDGE * psi0
        det = a11 * a22 - a12 * a12
        phi = (a22 * b1 - a12 * b2) / det
        psi = np.maximum((a11 * b2 - a12 * b1) / det, 0.0)
        J = ((phi * phi * Sgg - 2 * phi * SgA + AA) / 3.0 + (phi * psi * Sgp - phi * SgP - psi * SpA + AP)
             + (psi * psi * Spp - 2 * psi * SpP + PP))
        return J, phi, psi

    def objective(lmin, lmax):
        J, phi, psi = solve(lmin, lmax)
        reg = (lmin - MILLARD_LMIN) ** 2 + (lmax - MILLARD_LMAX) ** 2 + (phi - 1.0) ** 2
        return J + _RIDGE * (reg + (psi - _default_fpmax(lmax)) ** 2)

    lmin, lmax = _zoom(objective, (0.05, 1.05), (0.95, 2.95), (19, 20), 2, (9, 9))
    J, phi, psi = (float(x[0]) for x in solve(np.array([lmin]), np.array([lmax])))
    # max over the grid: the error is affine in a, so its extremes are at a = 0 and a = 1
    G = fl_curve(l, lmin, lmax)[:, None] * fvv[None, :]
    Q = fp_curve(l, lmax)[:, None]
    err_p = psi * Q - tP
    err_1 = phi * G - tA + err_p
    # MuJoCo requires a positive force scale and fpmax: a muscle whose passive (or active) force is nil over its
    # whole length range (a path point near the joint axis; found by benchmarks/fuzz_specs.py) fits psi = 0
    # (phi <= 0): write the smallest positive scale instead, which changes no force that matters
    phi_w = phi if phi > 0 else _MIN_SCALE
    fpmax = psi / phi_w if psi > 0 else _MIN_SCALE
    return {
        "force": phi_w * f_max,
        "lmin": lmin,
        "lmax": lmax,
        "vmax": vmax_mj,
        "fpmax": fpmax,
        "fvmax": fvmax,
        "fit_rms_pct": 100.0 * math.sqrt(max(J, 0.0)),
        "fit_max_pct": 100.0 * float(max(np.max(np.abs(err_p)), np.max(np.abs(err_1)))),
    }


# ----------------------------------------------------------------------------- the report


def muscle_fit_report(model, mjmodel=None, *, velocity_fraction: float = VELOCITY_FRACTION,
                      n_length: int = 41, n_velocity: int = 21, n_activation: int = 11) -> list[dict]:
    """Native (MuJoCo) vs core tension error per muscle, evaluated by MuJoCo's own muscle functions.

    ``mjmodel``: the Model compiled with native actuation (compiled here when omitted).  For every
    muscle, on a grid of ``n_length`` MTU lengths over the actuator's ``lengthrange``, ``n_velocity``
    lengthening speeds within ±``velocity_fraction``·l_opt·v_max and ``n_activation`` activations in
    [0, 1], the MuJoCo tension ``-(mju_muscleGain·a + mju_muscleBias) + tendon_damping·v`` (from the
    compiled model's parameters) is compared with the core's :func:`flycompile.muscle.tendon_force`.
    Rows (muscle order): ``muscle``, ``max_isometric_force_uN``, ``length_range_mm``, ``velocity_limit_mm_s``,
    ``velocity_fraction``, ``rms_uN``, ``max_uN``, ``rms_pct``, ``max_pct`` (% of F_max), ``worst`` (l~, v~, a
    of the max error).  The bounds it is checked against: :data:`RMS_BOUND_PCT`, :data:`MAX_BOUND_PCT`.
    """
    import mujoco

    if mjmodel is None:  # compiled and loaded by this backend itself, as an outside plugin would
        from flycompile.plugins import CompileOptions
        from flycompile_mjcf import MjcfBackend

        be = MjcfBackend()
        mjmodel = be.load(be.compile(model, CompileOptions(extra={"actuation": "native"})))
    rows = []
    acts = np.linspace(0.0, 1.0, n_activation)
    for mu in model.muscles:
        a_id = mujoco.mj_name2id(mjmodel, mujoco.mjtObj.mjOBJ_ACTUATOR, mu.name)
        t_id = mujoco.mj_name2id(mjmodel, mujoco.mjtObj.mjOBJ_TENDON, mu.name)
        if a_id < 0 or t_id < 0 or mjmodel.actuator_gaintype[a_id] != mujoco.mjtGain.mjGAIN_MUSCLE:
            raise ValueError(f"muscle '{mu.name}': the MjModel has no native <muscle> actuator of that name "
                             "(compile with the default actuation 'native')")
        lr = np.array(mjmodel.actuator_lengthrange[a_id], dtype=float)
        gprm = np.array(mjmodel.actuator_gainprm[a_id, :9], dtype=float)
        bprm = np.array(mjmodel.actuator_biasprm[a_id, :9], dtype=float)
        acc0 = float(mjmodel.actuator_acc0[a_id])
        damping = float(mjmodel.tendon_damping[t_id])
        v_lim = velocity_fraction * mu.optimal_fiber_length * mu.max_contraction_velocity
        L = np.linspace(lr[0], lr[1], n_length)
        V = np.linspace(-v_lim, v_lim, n_velocity)
        gain = np.array([[mujoco.mju_muscleGain(x, v, lr, acc0, gprm) for v in V] for x in L])
        bias = np.array([mujoco.mju_muscleBias(x, lr, acc0, bprm) for x in L])
        native = (-(gain[:, :, None] * acts[None, None, :] + bias[:, None, None])
                  + damping * V[None, :, None])
        p = MuscleParams(max_isometric_force=mu.max_isometric_force, optimal_fiber_length=mu.optimal_fiber_length,
                         tendon_slack_length=mu.tendon_slack_length,
                         max_contraction_velocity=mu.max_contraction_velocity,
                         pennation_angle_at_optimal=mu.pennation_angle, fiber_damping=mu.fiber_damping,
                         activation_time_constant=mu.activation_time_constant,
                         deactivation_time_constant=mu.deactivation_time_constant,
                         minimum_activation=mu.minimum_activation)
        core = tendon_force(p, acts[None, None, :], L[:, None, None], V[None, :, None])
        err = native - core
        k = np.unravel_index(int(np.argmax(np.abs(err))), err.shape)
        f = mu.max_isometric_force
        rms, mx = float(np.sqrt(np.mean(err ** 2))), float(np.abs(err[k]))
        rows.append({
            "muscle": mu.name,
            "max_isometric_force_uN": f,
            "length_range_mm": (float(lr[0]), float(lr[1])),
            "velocity_limit_mm_s": v_lim,
            "velocity_fraction": velocity_fraction,
            "rms_uN": rms,
            "max_uN": mx,
            "rms_pct": 100.0 * rms / f,
            "max_pct": 100.0 * mx / f,
            "worst": {"l_norm": float((L[k[0]] - mu.tendon_slack_length) / mu.optimal_fiber_length),
                      "v_norm": float(V[k[1]] / (mu.optimal_fiber_length * mu.max_contraction_velocity)),
                      "activation": float(acts[k[2]])},
        })
    return rows


def format_report(rows) -> str:
    """A fixed-width text table of :func:`muscle_fit_report` rows, with the documented bounds."""
    name_w = max([len("muscle")] + [len(r["muscle"]) for r in rows])
    head = (f"{'muscle':<{name_w}}  {'F_max uN':>9}  {'L range mm':>15}  {'|v|<= mm/s':>10}  "
            f"{'rms uN':>8}  {'max uN':>8}  {'rms %':>6}  {'max %':>6}  worst (l~, v~, a)")
    lines = [head, "-" * len(head)]
    for r in rows:
        w = r["worst"]
        lo, hi = r["length_range_mm"]
        ok = r["rms_pct"] <= RMS_BOUND_PCT and r["max_pct"] <= MAX_BOUND_PCT
        lines.append(
            f"{r['muscle']:<{name_w}}  {r['max_isometric_force_uN']:9.3f}  {lo:7.4f}..{hi:<6.4f}  "
            f"{r['velocity_limit_mm_s']:10.3f}  {r['rms_uN']:8.3f}  {r['max_uN']:8.3f}  {r['rms_pct']:6.2f}  "
            f"{r['max_pct']:6.2f}  ({w['l_norm']:.3f}, {w['v_norm']:+.3f}, {w['activation']:.1f})"
            + ("" if ok else "  EXCEEDS BOUND"))
    if rows:
        frac = rows[0].get("velocity_fraction", VELOCITY_FRACTION)
        lines.append(f"native MuJoCo muscle vs reference Millard core (tension error over the lengthrange, "
                     f"|v| <= {frac:g} l_opt v_max, a in [0, 1]); documented bounds: "
                     f"rms <= {RMS_BOUND_PCT:g} %, max <= {MAX_BOUND_PCT:g} % of F_max")
    return "\n".join(lines)
