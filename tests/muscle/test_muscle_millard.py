"""Oracle and property tests for flycompile.muscle.millard.

Oracle: OpenSim 4.6 Millard2012EquilibriumMuscle objects with
ignore_tendon_compliance=True, each pulling a body on a slider joint (MTU
length = slider coordinate, lengthening speed = its speed), queried through
the muscle's own getters at random activation / length / velocity states, and
its activation dynamics (getActivationDerivative and forward integration).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from _data import PAPER_OSIM
from hypothesis import given, settings
from hypothesis import strategies as st

from flycompile.muscle import (
    ActiveForceLengthCurve,
    MillardCurves,
    MuscleParams,
    activation_derivative,
    activation_step,
    force_coefficients,
    integrate_activation,
    minimum_fiber_length,
    muscle_state,
    tendon_force,
)

REAL_MODEL = PAPER_OSIM
RTOL = 1e-6

# Muscle 0 of the real model (units mm, s, uN).
FLY = dict(max_isometric_force=9.3186710000294823, optimal_fiber_length=0.16525853534999999,
           tendon_slack_length=0.0086978176499999948, max_contraction_velocity=42.088141227468149,
           activation_time_constant=1e-4, deactivation_time_constant=4e-4, minimum_activation=1e-4)

# Our MillardState field -> OpenSim Muscle getter.
GETTERS = {
    "fiber_length": "getFiberLength",
    "normalized_fiber_length": "getNormalizedFiberLength",
    "fiber_velocity": "getFiberVelocity",
    "normalized_fiber_velocity": "getNormalizedFiberVelocity",
    "pennation_angle": "getPennationAngle",
    "tendon_length": "getTendonLength",
    "active_force_length_multiplier": "getActiveForceLengthMultiplier",
    "force_velocity_multiplier": "getForceVelocityMultiplier",
    "passive_force_multiplier": "getPassiveForceMultiplier",
    "active_fiber_force": "getActiveFiberForce",
    "passive_fiber_elastic_force": "getPassiveFiberElasticForce",
    "passive_fiber_damping_force": "getPassiveFiberDampingForce",
    "passive_fiber_force": "getPassiveFiberForce",
    "fiber_force": "getFiberForce",
    "tendon_force": "getTendonForce",
    "activation": "getActivation",
}


@pytest.fixture(scope="module")
def osim():
    return pytest.importorskip("opensim")


class SliderRig:
    """n rigid-tendon Millard muscles, each pulling its own slider body."""

    def __init__(self, osim, p: MuscleParams):
        self.osim = osim
        p = p.broadcast()
        if p.shape == ():
            p = p.expand_dims(0)
        self.n = p.shape[-1]
        model = osim.Model()
        model.setGravity(osim.Vec3(0))
        for i in range(self.n):
            body = osim.Body(f"b{i}", 1.0, osim.Vec3(0), osim.Inertia(1))
            model.addBody(body)
            model.addJoint(osim.SliderJoint(f"j{i}", model.getGround(), osim.Vec3(0), osim.Vec3(0),
                                            body, osim.Vec3(0), osim.Vec3(0)))
            m = osim.Millard2012EquilibriumMuscle(f"m{i}", float(p.max_isometric_force[i]),
                                                   float(p.optimal_fiber_length[i]),
                                                   float(p.tendon_slack_length[i]),
                                                   float(p.pennation_angle_at_optimal[i]))
            m.set_max_contraction_velocity(float(p.max_contraction_velocity[i]))
            m.set_fiber_damping(float(p.fiber_damping[i]))
            m.set_activation_time_constant(float(p.activation_time_constant[i]))
            m.set_deactivation_time_constant(float(p.deactivation_time_constant[i]))
            m.set_minimum_activation(float(p.minimum_activation[i]))
            m.set_maximum_pennation_angle(float(p.maximum_pennation_angle[i]))
            m.set_ignore_tendon_compliance(True)
            m.set_ignore_activation_dynamics(False)
            m.addNewPathPoint("p0", model.getGround(), osim.Vec3(0))
            m.addNewPathPoint("p1", body, osim.Vec3(0))
            model.addForce(m)
        self.model = model
        self.state = model.initSystem()
        self.muscles = [osim.Millard2012EquilibriumMuscle.safeDownCast(model.getForceSet().get(f"m{i}"))
                        for i in range(self.n)]
        self.coords = [model.getCoordinateSet().get(i) for i in range(self.n)]

    def query(self, activation, length, speed, fields=tuple(GETTERS), excitation=None):
        """OpenSim values, arrays shaped (n_samples, n_muscles) per field."""
        s, out = self.state, {k: np.empty(np.shape(length)) for k in fields}
        if excitation is not None:
            out["activation_derivative"] = np.empty(np.shape(length))
        for k in range(len(length)):
            for i, (c, m) in enumerate(zip(self.coords, self.muscles)):
                c.setValue(s, float(length[k, i]), False)
                c.setSpeedValue(s, float(speed[k, i]))
                m.setStateVariableValue(s, "activation", float(activation[k, i]))
            self.model.realizeVelocity(s)
            if excitation is not None:
                self.model.setControls(s, self.osim.Vector([float(u) for u in excitation[k]]))
            self.model.realizeDynamics(s)
            for i, m in enumerate(self.muscles):
                for f in fields:
                    out[f][k, i] = getattr(m, GETTERS[f])(s)
                if excitation is not None:
                    out["activation_derivative"][k, i] = m.getActivationDerivative(s)
            for i, m in enumerate(self.muscles):
                assert abs(m.getLength(s) - length[k, i]) < 1e-12
                assert abs(m.getLengtheningSpeed(s) - speed[k, i]) < 1e-12
        return out


def random_states(p: MuscleParams, n: int, seed: int):
    """Activation (incl. out of range), MTU length over lM/lopt in [0.3, 2.2]
    (includes the clamped region) and lengthening speed over |v~| <= 1.3."""
    rng = np.random.default_rng(seed)
    shape = (n,) + p.shape
    a = rng.uniform(-0.1, 1.1, shape)
    l_norm = rng.uniform(0.3, 2.2, shape)
    length = p.tendon_slack_length + l_norm * p.optimal_fiber_length
    speed = rng.uniform(-1.3, 1.3, shape) * p.optimal_fiber_length * p.max_contraction_velocity
    return a, length, speed


def assert_rel(mine, ref, scale, rtol=RTOL, what=""):
    err = np.abs(mine - ref) / np.maximum(np.abs(ref), 1e-9 * scale)
    assert np.max(err) <= rtol, f"{what}: max relative error {np.max(err):.3e}"
    return float(np.max(err))


@pytest.mark.parametrize("damping", [0.001, 0.1])
@pytest.mark.parametrize("pennation", [0.0, 0.3])
def test_rigid_tendon_muscle_matches_opensim(osim, damping, pennation):
    p = MuscleParams(**{**FLY, "max_isometric_force": FLY["max_isometric_force"] * np.array([1.0, 3.0]),
                        "optimal_fiber_length": FLY["optimal_fiber_length"] * np.array([1.0, 0.5])},
                     fiber_damping=damping, pennation_angle_at_optimal=pennation)
    rig = SliderRig(osim, p)
    a, length, speed = random_states(p, 150, seed=int(1000 * damping + 10 * pennation))
    ref = rig.query(a, length, speed)
    mine = muscle_state(p, a, length, speed)
    f_iso = p.max_isometric_force
    assert_rel(mine.tendon_force, ref["tendon_force"], f_iso, what="tendon force")
    assert_rel(tendon_force(p, a, length, speed), ref["tendon_force"], f_iso, what="tendon_force()")
    for name in GETTERS:
        scale = f_iso if "force" in name and "multiplier" not in name else 1.0
        np.testing.assert_allclose(getattr(mine, name), ref[name], rtol=RTOL, atol=1e-9 * np.max(scale),
                                   err_msg=name)
    # The sample must exercise clamping, the zero-force floor and both signs of velocity.
    assert mine.clamped.any() and (~mine.clamped).any()
    assert (mine.fiber_force == 0).any() and (mine.fiber_force > 0).any()


def test_minimum_fiber_length_matches_opensim(osim):
    pen = np.array([0.0, 0.3, 1.2, 1.2])
    max_pen = np.array([0.0, math.acos(0.1), math.acos(0.1), 1.3])
    p = MuscleParams(**FLY, fiber_damping=0.001, pennation_angle_at_optimal=pen, maximum_pennation_angle=max_pen)
    rig = SliderRig(osim, p)
    want = [m.getMinimumFiberLength() for m in rig.muscles]
    np.testing.assert_allclose(minimum_fiber_length(p), want, rtol=1e-12)
    a, length, speed = random_states(p, 60, seed=7)
    ref = rig.query(a, length, speed, fields=("tendon_force", "fiber_length", "pennation_angle"))
    mine = muscle_state(p, a, length, speed)
    assert_rel(mine.tendon_force, ref["tendon_force"], p.max_isometric_force, what="tendon force")
    np.testing.assert_allclose(mine.fiber_length, ref["fiber_length"], rtol=1e-12)
    np.testing.assert_allclose(mine.pennation_angle, ref["pennation_angle"], rtol=1e-12, atol=1e-12)


def _real_model_params() -> MuscleParams:
    if not REAL_MODEL.exists():
        pytest.skip(f"{REAL_MODEL} not available")
    root = ET.parse(REAL_MODEL).getroot()
    muscles = list(root.iter("Millard2012EquilibriumMuscle"))
    names = ["max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "max_contraction_velocity",
             "pennation_angle_at_optimal", "fiber_damping", "activation_time_constant",
             "deactivation_time_constant", "minimum_activation"]
    values = {k: np.array([float(m.findtext(k)) for m in muscles]) for k in names}
    assert all(m.findtext("ignore_tendon_compliance") == "true" for m in muscles)
    return MuscleParams(**values)


def test_real_fly_muscles_match_opensim(osim):
    p = _real_model_params()
    assert p.shape == (15,)
    rig = SliderRig(osim, p)
    a, length, speed = random_states(p, 40, seed=3)
    u = np.random.default_rng(4).uniform(-0.1, 1.2, a.shape)
    ref = rig.query(a, length, speed, fields=("tendon_force",), excitation=u)
    assert_rel(tendon_force(p, a, length, speed), ref["tendon_force"], p.max_isometric_force, what="15 fly muscles")
    np.testing.assert_allclose(activation_derivative(p, a, u), ref["activation_derivative"], rtol=1e-12)


def test_activation_derivative_matches_opensim(osim):
    p = MuscleParams(**{**FLY, "activation_time_constant": 0.01, "deactivation_time_constant": 0.04,
                        "minimum_activation": 0.01})
    rig = SliderRig(osim, p)
    rng = np.random.default_rng(5)
    a = rng.uniform(-0.2, 1.2, (80, 1))
    u = rng.uniform(-0.2, 1.5, (80, 1))
    length = np.full_like(a, FLY["tendon_slack_length"] + FLY["optimal_fiber_length"])
    ref = rig.query(a, length, np.zeros_like(a), fields=("activation",), excitation=u)
    np.testing.assert_allclose(activation_derivative(p, a, u), ref["activation_derivative"], rtol=1e-12)
    np.testing.assert_allclose(np.clip(a, 0.01, 1.0), ref["activation"], rtol=1e-15)


@pytest.mark.parametrize("a0,u", [(0.05, 0.7), (0.9, 0.02)])
def test_activation_integration_matches_opensim_forward_simulation(osim, a0, u):
    p = MuscleParams(**FLY, fiber_damping=0.001)
    model = osim.Model()
    body = osim.Body("b", 1.0, osim.Vec3(0), osim.Inertia(1))
    model.addBody(body)
    joint = osim.SliderJoint("j", model.getGround(), osim.Vec3(0), osim.Vec3(0), body, osim.Vec3(0), osim.Vec3(0))
    model.addJoint(joint)
    m = osim.Millard2012EquilibriumMuscle("m", FLY["max_isometric_force"], FLY["optimal_fiber_length"],
                                          FLY["tendon_slack_length"], 0.0)
    m.set_ignore_tendon_compliance(True)
    m.set_activation_time_constant(FLY["activation_time_constant"])
    m.set_deactivation_time_constant(FLY["deactivation_time_constant"])
    m.set_minimum_activation(FLY["minimum_activation"])
    m.addNewPathPoint("p0", model.getGround(), osim.Vec3(0))
    m.addNewPathPoint("p1", body, osim.Vec3(0))
    model.addForce(m)
    ctrl = osim.PrescribedController()
    ctrl.addActuator(m)
    ctrl.prescribeControlForActuator("m", osim.Constant(u))
    model.addController(ctrl)
    joint.upd_coordinates(0).setDefaultValue(0.17)
    joint.upd_coordinates(0).setDefaultLocked(True)
    state = model.initSystem()
    m.setActivation(state, a0)
    manager = osim.Manager(model)
    manager.setIntegratorAccuracy(1e-10)
    manager.initialize(state)
    manager.integrate(0.002)
    table = manager.getStatesTable()
    t = np.array(table.getIndependentColumn())
    ref = table.getDependentColumn("/forceset/m/activation").to_numpy()
    np.testing.assert_allclose(activation_step(p, a0, u, t), ref, rtol=1e-7, atol=1e-9)


def test_activation_step_is_exact_and_stable():
    from scipy.integrate import solve_ivp

    p = MuscleParams(**{**FLY, "activation_time_constant": 0.01, "deactivation_time_constant": 0.04,
                        "minimum_activation": 0.01})
    rng = np.random.default_rng(11)
    for _ in range(30):
        a0, u, dt = rng.uniform(0.01, 1.0), rng.uniform(0.01, 1.0), 10 ** rng.uniform(-4, -0.5)
        sol = solve_ivp(lambda _t, y: activation_derivative(p, y, u), (0, dt), [a0], method="LSODA",
                        rtol=1e-12, atol=1e-14)
        assert activation_step(p, a0, u, dt) == pytest.approx(sol.y[0, -1], abs=1e-10)
    # Huge steps land on the target without overshoot; bounds are respected.
    np.testing.assert_allclose(activation_step(p, [0.3, 0.3, 0.5, 0.5], [0.9, 0.02, 1.7, -1.0], 1e3),
                               [0.9, 0.02, 1.0, 0.01], atol=1e-12)


def test_integrate_activation_batches():
    rng = np.random.default_rng(2)
    batch = MuscleParams(**{**FLY, "activation_time_constant": rng.uniform(5e-5, 2e-4, (4, 3))})
    u = rng.uniform(0, 1, (4, 50, 3))
    out = integrate_activation(batch, u, dt=1 / 225)
    assert out.shape == u.shape
    assert np.all(out[:, 0] == FLY["minimum_activation"])
    for b in range(4):
        for i in range(3):
            pi = MuscleParams(**{**FLY, "activation_time_constant": batch.activation_time_constant[b, i]})
            a = FLY["minimum_activation"]
            for k in range(50):
                assert out[b, k, i] == pytest.approx(a, rel=1e-13)
                a = activation_step(pi, a, u[b, k, i], 1 / 225)


def test_parameter_batches_broadcast():
    """300-style batch: params (P, 1, n) against a trajectory (T, n)."""
    fp = _real_model_params() if REAL_MODEL.exists() else MuscleParams(**FLY)
    rng = np.random.default_rng(8)
    n_sets = 6
    scale = rng.uniform(0.8, 1.2, (n_sets,) + fp.shape)
    batch = MuscleParams(**{**{k: getattr(fp, k) for k in ("tendon_slack_length", "max_contraction_velocity",
                                                            "fiber_damping", "minimum_activation")},
                            "max_isometric_force": fp.max_isometric_force * scale,
                            "optimal_fiber_length": fp.optimal_fiber_length * scale})
    a, length, speed = random_states(fp, 25, seed=9)
    out = tendon_force(batch.expand_dims(), a, length, speed)
    assert out.shape == (n_sets, 25) + fp.shape
    for j in range(n_sets):
        np.testing.assert_allclose(out[j], tendon_force(batch[j], a, length, speed), rtol=1e-15)
    state = muscle_state(batch.expand_dims(), a, length, speed)
    assert state.fiber_length.shape == out.shape
    np.testing.assert_allclose(state.tendon_force, out, rtol=1e-14)


def test_force_is_affine_in_activation():
    p = MuscleParams(**FLY, fiber_damping=0.1, pennation_angle_at_optimal=0.3)
    a, length, speed = random_states(p, 500, seed=12)
    active, passive = force_coefficients(p, length, speed)
    a_c = np.clip(a, p.minimum_activation, 1.0)
    np.testing.assert_allclose(np.maximum(a_c * active + passive, 0.0), tendon_force(p, a, length, speed),
                               rtol=1e-13, atol=1e-14)
    assert np.all(active >= -1e-12)


def test_rigid_model_forces_zero_active_force_length_minimum():
    curves = MillardCurves(active_force_length=ActiveForceLengthCurve(minimum_value=0.1))
    assert curves.active_force_length.minimum_value == 0.0
    assert float(curves.active_force_length(0.2)) == 0.0


@settings(max_examples=50, deadline=None, database=None)
@given(st.floats(0.3, 2.2), st.floats(-1.5, 1.5), st.floats(0.0, 1.0), st.floats(0.0, 1.0),
       st.sampled_from([0.0, 0.001, 0.1]), st.sampled_from([0.0, 0.3]))
def test_force_nonnegative_and_monotone_in_activation(l_norm, v_norm, a1, a2, damping, pennation):
    p = MuscleParams(**FLY, fiber_damping=damping, pennation_angle_at_optimal=pennation)
    length = p.tendon_slack_length + l_norm * p.optimal_fiber_length
    speed = v_norm * p.optimal_fiber_length * p.max_contraction_velocity
    lo, hi = sorted((a1, a2))
    f_lo, f_hi = tendon_force(p, lo, length, speed), tendon_force(p, hi, length, speed)
    assert f_lo >= 0.0
    assert f_hi >= f_lo - 1e-12 * float(p.max_isometric_force)
