"""MuscleParams of a lowered Model's muscles: the one mapping from the IR's Muscle fields to the core's arrays."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.muscle.millard import MuscleParams


def params_from_model(model, names: Sequence[str] | None = None, *, purpose: str = "the reference core") -> MuscleParams:
    """Arrays in muscle order (or in the order of `names`); the core models a rigid tendon only."""
    ms = [model.muscle(n) for n in names] if names is not None else list(model.muscles)
    for m in ms:
        if not m.ignore_tendon_compliance:
            raise FlycompileError(f"muscle '{m.name}': {purpose} implements the rigid-tendon Millard model only "
                                  "(ignore_tendon_compliance: true)")

    def col(attr):
        return np.array([getattr(m, attr) for m in ms], dtype=float)

    return MuscleParams(max_isometric_force=col("max_isometric_force"),
                        optimal_fiber_length=col("optimal_fiber_length"),
                        tendon_slack_length=col("tendon_slack_length"),
                        max_contraction_velocity=col("max_contraction_velocity"),
                        pennation_angle_at_optimal=col("pennation_angle"),
                        fiber_damping=col("fiber_damping"),
                        activation_time_constant=col("activation_time_constant"),
                        deactivation_time_constant=col("deactivation_time_constant"),
                        minimum_activation=col("minimum_activation"))
