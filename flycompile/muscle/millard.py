"""Rigid-tendon Millard2012 equilibrium muscle: mechanics and activation dynamics.

This module owns the vectorised reference implementation of OpenSim 4.6's
``Millard2012EquilibriumMuscle`` with ``ignore_tendon_compliance = true``
(Millard, Uchida, Seth & Delp 2013, J Biomech Eng 135(2):021005, Sec. 2.4
"rigid-tendon musculotendon model"):

* :class:`MuscleParams` -- per-muscle parameter arrays (any consistent units).
* :class:`MillardCurves` -- the shared normalised curves.
* :func:`muscle_state` / :func:`tendon_force` -- fibre kinematics and forces
  from activation, musculotendon (MTU) length and lengthening velocity.
* :func:`force_coefficients` -- the tendon force as an affine function of
  activation, F_T = a * active + passive (static optimisation).
* :func:`activation_derivative`, :func:`activation_step`,
  :func:`integrate_activation` -- first-order activation dynamics (Thelen 2003
  form used by OpenSim's Millard muscle) and an exact, unconditionally stable
  zero-order-hold integrator.

Arrays broadcast numpy-style: parameters shaped (..., n_muscles), states
(..., n_muscles) or (..., T, n_muscles).  For a batch of parameter sets
(P, n) against a trajectory (T, n), use ``params.expand_dims()`` -> (P, 1, n).

Behaviour reproduced from OpenSim 4.6 (checked numerically against it):

* The rigid-tendon ("damped") model forces the active-force-length curve's
  ``minimum_value`` to 0 (:class:`MillardCurves` does the same).
* Fibre length is clamped from below at
  l_min = max(l_opt * l~_min_active, h / sin(alpha_max)); while clamped
  (rigid-tendon fibre length below l_min) all fibre forces are zero.
* The fibre force is clamped at zero: F_M = max(0, F_act + F_PE + F_D); the
  reported damping force absorbs the clamp.
* Activation is clamped to [a_min, 1] wherever it is used; excitation is not.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from flycompile.muscle.curves import (
    ActiveForceLengthCurve,
    FiberForceLengthCurve,
    ForceVelocityCurve,
    TendonForceLengthCurve,
)

__all__ = [
    "MuscleParams",
    "MillardCurves",
    "DEFAULT_CURVES",
    "MillardState",
    "minimum_fiber_length",
    "muscle_state",
    "tendon_force",
    "force_coefficients",
    "activation_derivative",
    "activation_step",
    "integrate_activation",
]

_DEFAULT_MAX_PENNATION = math.acos(0.1)


@dataclass(frozen=True, kw_only=True, eq=False)
class MuscleParams:
    """Per-muscle parameters as float arrays broadcastable to (..., n_muscles).

    Defaults are OpenSim 4.6's Millard2012EquilibriumMuscle defaults.
    ``max_contraction_velocity`` is in optimal fibre lengths per second.
    """

    max_isometric_force: np.ndarray
    optimal_fiber_length: np.ndarray
    tendon_slack_length: np.ndarray
    max_contraction_velocity: np.ndarray = 10.0
    pennation_angle_at_optimal: np.ndarray = 0.0
    fiber_damping: np.ndarray = 0.1
    activation_time_constant: np.ndarray = 0.01
    deactivation_time_constant: np.ndarray = 0.04
    minimum_activation: np.ndarray = 0.01
    maximum_pennation_angle: np.ndarray = _DEFAULT_MAX_PENNATION

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            arr = np.array(getattr(self, f.name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, f.name, arr)
        positive = ("max_isometric_force", "optimal_fiber_length", "max_contraction_velocity",
                    "activation_time_constant", "deactivation_time_constant")
        for name in positive:
            if np.any(getattr(self, name) <= 0):
                raise ValueError(f"{name} must be positive")
        if np.any(self.tendon_slack_length < 0) or np.any(self.fiber_damping < 0):
            raise ValueError("tendon_slack_length and fiber_damping must be non-negative")
        if np.any((self.pennation_angle_at_optimal < 0) | (self.pennation_angle_at_optimal >= np.pi / 2)):
            raise ValueError("pennation_angle_at_optimal must lie in [0, pi/2)")
        if np.any((self.minimum_activation < 0) | (self.minimum_activation >= 1)):
            raise ValueError("minimum_activation must lie in [0, 1)")
        _ = self.shape  # raises if the fields do not broadcast together

    @property
    def shape(self) -> tuple[int, ...]:
        """Common broadcast shape of all fields."""
        return np.broadcast_shapes(*(getattr(self, f.name).shape for f in dataclasses.fields(self)))

    def broadcast(self) -> "MuscleParams":
        """Copy with every field broadcast to :attr:`shape`."""
        shape = self.shape
        return dataclasses.replace(
            self, **{f.name: np.broadcast_to(getattr(self, f.name), shape) for f in dataclasses.fields(self)}
        )

    def expand_dims(self, axis: int = -2) -> "MuscleParams":
        """Insert a length-1 axis (default: a time axis before the muscle axis)."""
        b = self.broadcast()
        return dataclasses.replace(
            b, **{f.name: np.expand_dims(getattr(b, f.name), axis) for f in dataclasses.fields(b)}
        )

    def __getitem__(self, index) -> "MuscleParams":
        """Index every (broadcast) field, e.g. ``params[..., :3]``."""
        b = self.broadcast()
        return dataclasses.replace(b, **{f.name: getattr(b, f.name)[index] for f in dataclasses.fields(b)})


def _default_active_force_length() -> ActiveForceLengthCurve:
    return ActiveForceLengthCurve(minimum_value=0.0)


@dataclass(frozen=True)
class MillardCurves:
    """Normalised curves shared by all muscles of a computation.

    As in OpenSim's damped / rigid-tendon model, the active-force-length
    curve's ``minimum_value`` is replaced by 0 if it is not 0 already.
    """

    active_force_length: ActiveForceLengthCurve = field(default_factory=_default_active_force_length)
    force_velocity: ForceVelocityCurve = field(default_factory=ForceVelocityCurve)
    fiber_force_length: FiberForceLengthCurve = field(default_factory=FiberForceLengthCurve)
    tendon_force_length: TendonForceLengthCurve = field(default_factory=TendonForceLengthCurve)

    def __post_init__(self) -> None:
        afl = self.active_force_length
        if afl.minimum_value != 0.0:
            params = {**afl.parameters(), "minimum_value": 0.0}
            object.__setattr__(self, "active_force_length", ActiveForceLengthCurve(**params))


DEFAULT_CURVES = MillardCurves()


@dataclass(frozen=True, eq=False)
class MillardState:
    """Everything :func:`muscle_state` computes; arrays of the broadcast shape.

    Forces are in the units of ``max_isometric_force``; lengths/velocities in
    those of the lengths.  ``clamped`` marks fibres held at the minimum length.
    """

    activation: np.ndarray
    fiber_length: np.ndarray
    fiber_length_along_tendon: np.ndarray
    tendon_length: np.ndarray
    normalized_fiber_length: np.ndarray
    fiber_velocity: np.ndarray
    normalized_fiber_velocity: np.ndarray
    pennation_angle: np.ndarray
    cos_pennation: np.ndarray
    clamped: np.ndarray
    active_force_length_multiplier: np.ndarray
    force_velocity_multiplier: np.ndarray
    passive_force_multiplier: np.ndarray
    active_fiber_force: np.ndarray
    passive_fiber_elastic_force: np.ndarray
    passive_fiber_damping_force: np.ndarray
    fiber_force: np.ndarray
    tendon_force: np.ndarray

    @property
    def passive_fiber_force(self) -> np.ndarray:
        """Elastic plus damping fibre force (OpenSim's getPassiveFiberForce)."""
        return self.passive_fiber_elastic_force + self.passive_fiber_damping_force


def minimum_fiber_length(p: MuscleParams, curves: MillardCurves = DEFAULT_CURVES) -> np.ndarray:
    """Lower bound on fibre length: shortest active length or maximal pennation.

    Fixed-width pennation (Millard 2013, Sec. 2.3): l_M sin(alpha) = h with
    h = l_opt sin(alpha_opt), so alpha <= alpha_max needs l_M >= h/sin(alpha_max).
    """
    h = _height(p)
    with np.errstate(divide="ignore", invalid="ignore"):
        l_penn = np.where(h > 0, h / np.sin(p.maximum_pennation_angle), 0.0)
    l_active = p.optimal_fiber_length * curves.active_force_length.min_active_fiber_length
    return np.maximum(l_active, l_penn)


def _height(p: MuscleParams) -> np.ndarray:
    return p.optimal_fiber_length * np.sin(p.pennation_angle_at_optimal)


def _kinematics(p: MuscleParams, mtu_length, mtu_velocity, curves: MillardCurves):
    """Fibre length, pennation and velocity of the rigid-tendon model."""
    lmt = np.asarray(mtu_length, dtype=float)
    vmt = np.asarray(mtu_velocity, dtype=float)
    h = _height(p)
    l_min = minimum_fiber_length(p, curves)
    # Rigid tendon: fibre length along the tendon is l_MT - l_TS (Millard 2013,
    # Sec. 2.4); fixed-width pennation gives l_M = sqrt(h^2 + l_M,AT^2).
    l_raw = np.sqrt(h * h + (lmt - p.tendon_slack_length) ** 2)
    sin_a = h / np.maximum(l_raw, l_min)
    cos_a = np.sqrt(1.0 - sin_a * sin_a)
    # d/dt of l_M^2 = h^2 + l_AT^2: v_M = v_MT cos(alpha) (tendon velocity 0).
    v_raw = vmt * cos_a
    clamped = (l_raw < l_min) | ((l_raw == l_min) & (v_raw <= 0.0))
    l_m = np.where(clamped, l_min, l_raw)
    v_m = np.where(clamped, 0.0, v_raw)
    return l_m, v_m, sin_a, cos_a, clamped, lmt


def muscle_state(
    p: MuscleParams, activation, mtu_length, mtu_velocity, curves: MillardCurves = DEFAULT_CURVES
) -> MillardState:
    """Full rigid-tendon Millard muscle state (OpenSim getters' equivalents).

    ``activation`` is clamped to [minimum_activation, 1]; ``mtu_velocity`` is
    the MTU lengthening speed (positive when lengthening).
    """
    l_m, v_m, sin_a, cos_a, clamped, lmt = _kinematics(p, mtu_length, mtu_velocity, curves)
    a = np.clip(activation, p.minimum_activation, 1.0)
    l_n = l_m / p.optimal_fiber_length
    v_n = v_m / (p.optimal_fiber_length * p.max_contraction_velocity)
    fal = curves.active_force_length(l_n)
    fv = curves.force_velocity(v_n)
    fpe = curves.fiber_force_length(l_n)
    f_iso = p.max_isometric_force
    # Fibre force (Millard 2013, Eq. 8 with damping): f_iso (a f_L f_V + f_PE + beta v~).
    f_act = np.where(clamped, 0.0, f_iso * a * fal * fv)
    f_pe = np.where(clamped, 0.0, f_iso * fpe)
    f_d_raw = np.where(clamped, 0.0, f_iso * p.fiber_damping * v_n)
    f_m = np.maximum(f_act + f_pe + f_d_raw, 0.0)  # fibres cannot push
    l_at = l_m * cos_a
    shape = np.broadcast_shapes(np.shape(a), l_m.shape)
    bc = lambda x: np.broadcast_to(x, shape)  # noqa: E731
    return MillardState(
        activation=bc(a),
        fiber_length=bc(l_m),
        fiber_length_along_tendon=bc(l_at),
        tendon_length=bc(lmt - l_at),
        normalized_fiber_length=bc(l_n),
        fiber_velocity=bc(v_m),
        normalized_fiber_velocity=bc(v_n),
        pennation_angle=bc(np.arcsin(sin_a)),
        cos_pennation=bc(cos_a),
        clamped=bc(clamped),
        active_force_length_multiplier=bc(fal),
        force_velocity_multiplier=bc(fv),
        passive_force_multiplier=bc(fpe),
        active_fiber_force=bc(f_act),
        passive_fiber_elastic_force=bc(f_pe),
        passive_fiber_damping_force=bc(f_m - f_act - f_pe),
        fiber_force=bc(f_m),
        # Rigid tendon: tendon force = fibre force along the tendon.
        tendon_force=bc(f_m * cos_a),
    )


def force_coefficients(
    p: MuscleParams, mtu_length, mtu_velocity, curves: MillardCurves = DEFAULT_CURVES
) -> tuple[np.ndarray, np.ndarray]:
    """Tendon force as affine in activation: (active_coefficient, passive_force).

    F_T(a) = max(0, a * active_coefficient + passive_force) for activation a
    in [minimum_activation, 1]; the max only bites when damping makes
    ``passive_force`` negative.  active_coefficient = f_iso f_L f_V cos(alpha),
    passive_force = f_iso (f_PE + beta v~) cos(alpha); both 0 when clamped.
    """
    l_m, v_m, _, cos_a, clamped, _ = _kinematics(p, mtu_length, mtu_velocity, curves)
    l_n = l_m / p.optimal_fiber_length
    v_n = v_m / (p.optimal_fiber_length * p.max_contraction_velocity)
    scale = np.where(clamped, 0.0, p.max_isometric_force * cos_a)
    active = scale * curves.active_force_length(l_n) * curves.force_velocity(v_n)
    passive = scale * (curves.fiber_force_length(l_n) + p.fiber_damping * v_n)
    return active, passive


def tendon_force(
    p: MuscleParams, activation, mtu_length, mtu_velocity, curves: MillardCurves = DEFAULT_CURVES
) -> np.ndarray:
    """Tendon (= MTU) force of the rigid-tendon Millard muscle."""
    active, passive = force_coefficients(p, mtu_length, mtu_velocity, curves)
    a = np.clip(activation, p.minimum_activation, 1.0)
    return np.maximum(a * active + passive, 0.0)


def activation_derivative(p: MuscleParams, activation, excitation) -> np.ndarray:
    """da/dt of OpenSim's Millard2012 activation dynamics (Thelen 2003 form).

    With a clamped to [a_min, 1] and the excitation u used as is:
    da/dt = (u - a) / tau,  tau = tau_act (0.5 + 1.5 a)  if u > a,
                            tau = tau_deact / (0.5 + 1.5 a) otherwise.
    """
    a = np.clip(activation, p.minimum_activation, 1.0)
    u = np.asarray(excitation, dtype=float)
    s = 0.5 + 1.5 * a
    tau = np.where(u > a, p.activation_time_constant * s, p.deactivation_time_constant / s)
    return (u - a) / tau


def activation_step(p: MuscleParams, activation, excitation, dt) -> np.ndarray:
    """Exact activation after ``dt`` with excitation held constant.

    Solves :func:`activation_derivative` (b = 0.5, c = 1.5) in closed form for
    constant u, so it is exact and unconditionally stable for any dt (a never
    overshoots u).  Deactivation (u < a) has an explicit solution in
    w = a - u.  Activation (u > a), with w = u - a and k = b + c u:
    ln w - (c/k) w = ln w0 - (c/k) w0 - dt / (k tau_act), solved by Newton in
    ln w (a concave increasing function, so Newton converges monotonically).
    The result is clamped to [a_min, 1] like OpenSim's activation getter.
    """
    b, c = 0.5, 1.5
    a_min = p.minimum_activation
    a0 = np.clip(activation, a_min, 1.0)
    u = np.asarray(excitation, dtype=float)
    dt = np.asarray(dt, dtype=float)
    shape = np.broadcast_shapes(a0.shape, u.shape, dt.shape, p.shape)
    a0, u, dt, tau_a, tau_d = (
        np.broadcast_to(x, shape) for x in (a0, u, dt, p.activation_time_constant, p.deactivation_time_constant)
    )
    out = a0.copy()

    down = u < a0
    if np.any(down):
        ad, ud, td = a0[down], u[down], dt[down] / tau_d[down]
        # With w = a - u and k = b + c u the solution is
        # 1/w = exp(k T)/w0 + c T expm1(k T)/(k T),  T = t / tau_d,
        # which is stable for every k (k = 0 gives 1/w = 1/w0 + c T).
        k, w0 = b + c * ud, ad - ud
        kt = k * td
        with np.errstate(over="ignore", invalid="ignore"):
            small = np.abs(kt) < 1e-8
            phi = np.where(small, 1.0 + 0.5 * kt, np.expm1(kt) / np.where(small, 1.0, kt))
            inv_w = np.exp(kt) / w0 + c * td * phi
        out[down] = ud + 1.0 / inv_w

    up = u > a0
    if np.any(up):
        au, uu, tu = a0[up], u[up], dt[up] / tau_a[up]
        k = b + c * uu
        q = c / k  # q * w <= c u / (b + c u) < 1 keeps the root unique
        w0 = uu - au
        rhs = np.log(w0) - q * w0 - tu / k
        y = rhs + q * w0 * np.exp(-tu / k)  # close initial guess for ln w
        y = np.minimum(y, np.log(w0))
        for _ in range(30):
            ey = np.exp(y)
            g = y - q * ey - rhs
            y_new = y - g / (1.0 - q * ey)
            done = np.all(np.abs(y_new - y) <= 1e-15 * np.maximum(1.0, np.abs(y)))
            y = y_new
            if done:
                break
        out[up] = uu - np.exp(y)
    return np.clip(out, a_min, 1.0)


def integrate_activation(
    p: MuscleParams, excitation, dt: float, initial_activation=None, *, time_axis: int = -2
) -> np.ndarray:
    """Activation trajectory for a zero-order-hold excitation sequence.

    ``excitation`` has a time axis (default -2, i.e. (..., T, n_muscles));
    sample k of the result is the activation at the *start* of interval k
    (the first equals ``initial_activation``, default ``minimum_activation``),
    so the result has the same shape as ``excitation``.  Uses the exact
    :func:`activation_step`.  OpenSim lets the raw state drift past the bounds
    when u leaves [a_min, 1]; here the state is kept clamped (identical for
    excitations within [a_min, 1]).
    """
    u = np.moveaxis(np.asarray(excitation, dtype=float), time_axis, 0)
    a = p.minimum_activation if initial_activation is None else initial_activation
    # Parameters broadcast against one time sample of the excitation.
    shape = np.broadcast_shapes(np.shape(a), u.shape[1:], p.shape)
    a = np.clip(np.broadcast_to(a, shape), p.minimum_activation, 1.0)
    out = np.empty(u.shape[:1] + shape)
    for k in range(u.shape[0]):
        out[k] = a
        a = activation_step(p, a, u[k], dt)
    return np.moveaxis(out, 0, time_axis)
