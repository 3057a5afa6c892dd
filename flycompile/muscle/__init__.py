"""Reference Hill-type muscle core (numpy only).

This package owns the OpenSim 4.6 ``Millard2012EquilibriumMuscle`` reproduction
in rigid-tendon mode (Millard et al. 2013, J Biomech Eng 135(2):021005):
quintic Bézier curve machinery (:mod:`.bezier`), the four normalised muscle
curves (:mod:`.curves`), the muscle mechanics plus activation dynamics
(:mod:`.millard`), and the curves as a fast table with the array tendon force that
simulation steps with (:mod:`.tabulated`, shared by the numpy actuation and the compiled
step loop in :mod:`flycompile.sim`).  May import: numpy, plumbing, spec, model.

May import: plumbing only (numpy).
"""

from flycompile.muscle.bezier import SegmentedQuinticBezier, corner_control_points, scale_curviness
from flycompile.muscle.curves import (
    ActiveForceLengthCurve,
    FiberForceLengthCurve,
    ForceVelocityCurve,
    TendonForceLengthCurve,
)
from flycompile.muscle.millard import (
    DEFAULT_CURVES,
    MillardCurves,
    MillardState,
    MuscleParams,
    activation_derivative,
    activation_step,
    force_coefficients,
    integrate_activation,
    minimum_fiber_length,
    muscle_state,
    tendon_force,
)

__all__ = [
    "SegmentedQuinticBezier",
    "corner_control_points",
    "scale_curviness",
    "ActiveForceLengthCurve",
    "FiberForceLengthCurve",
    "ForceVelocityCurve",
    "TendonForceLengthCurve",
    "DEFAULT_CURVES",
    "MillardCurves",
    "MillardState",
    "MuscleParams",
    "activation_derivative",
    "activation_step",
    "force_coefficients",
    "integrate_activation",
    "minimum_fiber_length",
    "muscle_state",
    "tendon_force",
]
