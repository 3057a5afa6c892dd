"""OpenSim 4.6's property values where an element is absent (opensim 4.6, ``<Class>().dump()``), and what is supported."""

from __future__ import annotations

import math

COORD_DEFAULTS = {"default_value": 0.0, "range": (-10.0, 10.0), "clamped": False, "locked": False, "prescribed": False}
MUSCLE_DEFAULTS = {
    "Millard2012EquilibriumMuscle": {
        "max_isometric_force": 1000.0, "optimal_fiber_length": 0.1, "tendon_slack_length": 0.2,
        "pennation_angle_at_optimal": 0.0, "max_contraction_velocity": 10.0, "ignore_tendon_compliance": False,
        "fiber_damping": 0.1, "activation_time_constant": 0.01, "deactivation_time_constant": 0.04,
        "minimum_activation": 0.01,
    },
    "Thelen2003Muscle": {
        "max_isometric_force": 1000.0, "optimal_fiber_length": 0.1, "tendon_slack_length": 0.2,
        "pennation_angle_at_optimal": 0.0, "max_contraction_velocity": 10.0, "ignore_tendon_compliance": False,
        "fiber_damping": 0.0,  # Thelen 2003 has no fibre damping
        "activation_time_constant": 0.015, "deactivation_time_constant": 0.05, "minimum_activation": 0.01,
    },
    "DeGrooteFregly2016Muscle": {
        "max_isometric_force": 1000.0, "optimal_fiber_length": 0.1, "tendon_slack_length": 0.2,
        "pennation_angle_at_optimal": 0.0, "max_contraction_velocity": 10.0, "ignore_tendon_compliance": False,
        "fiber_damping": 0.0, "activation_time_constant": 0.015, "deactivation_time_constant": 0.06,
        # DeGroote-Fregly has no minimum_activation: its activation is bounded by the control range
        "min_control": 0.0,
    },
}
#: Millard2012 curve parameters that are OpenSim's defaults; other values are reported (the spec has no curve fields)
MILLARD_CURVE_DEFAULTS = {
    "ActiveForceLengthCurve": {"min_norm_active_fiber_length": 0.4441, "transition_norm_fiber_length": 0.73,
                               "max_norm_active_fiber_length": 1.8123, "shallow_ascending_slope": 0.8616,
                               "minimum_value": 0.1},
    "ForceVelocityCurve": {"concentric_slope_at_vmax": 0.0, "concentric_slope_near_vmax": 0.25, "isometric_slope": 5.0,
                           "eccentric_slope_at_vmax": 0.0, "eccentric_slope_near_vmax": 0.15,
                           "max_eccentric_velocity_force_multiplier": 1.4, "concentric_curviness": 0.6,
                           "eccentric_curviness": 0.9},
    "FiberForceLengthCurve": {"strain_at_zero_force": 0.0, "strain_at_one_norm_force": 0.7},
    "TendonForceLengthCurve": {"strain_at_one_norm_force": 0.049},
}
MILLARD_MAX_PENNATION_DEFAULT = math.acos(0.1)  # 1.4706289056333368 rad

SUPPORTED_JOINTS = ("WeldJoint", "PinJoint", "CustomJoint")
SUPPORTED_MUSCLES = tuple(MUSCLE_DEFAULTS)
