"""Experiment-level passive-property overrides (flycompile.model.passive) and their effect on inverse dynamics."""

import numpy as np
import pytest

from flycompile.errors import FlycompileError
from flycompile.model.passive import override_passive


def test_override_sets_every_dof_and_keeps_the_rest(foreleg_core):
    model, _ = foreleg_core
    assert any(d.armature > 0 for d in model.dofs)  # the bundled foreleg has the paper's MuJoCo armature
    m0 = override_passive(model, armature=0.0)
    assert all(d.armature == 0.0 for d in m0.dofs)
    assert [d.damping for d in m0.dofs] == [d.damping for d in model.dofs]
    assert [d.stiffness for d in m0.dofs] == [d.stiffness for d in model.dofs]
    assert m0.muscles == model.muscles and m0.bodies == model.bodies
    assert override_passive(model) is model


@pytest.mark.parametrize("bad", [-1.0, float("nan"), "x"])
def test_override_rejects_bad_values(foreleg_core, bad):
    with pytest.raises(FlycompileError, match="armature"):
        override_passive(foreleg_core[0], armature=bad)


def test_armature_dominates_inverse_dynamics(foreleg_core):
    """Removing the armature removes its M·qdd share: the ID torque changes by exactly armature·qdd."""
    from flycompile.motion.formats import load_motion
    from flycompile.sim.dynamics import inverse_dynamics
    from _data import ROOT

    model, _ = foreleg_core
    mo = load_motion(ROOT / "data" / "motions" / "walking.npz", model)
    with_arm = inverse_dynamics(model, mo, geometry=False)
    without = inverse_dynamics(override_passive(model, armature=0.0), mo, geometry=False)
    arm = np.array([d.armature for d in model.dofs])
    np.testing.assert_allclose(with_arm.tau_id - without.tau_id, mo.qdd * arm[None, :], rtol=1e-9, atol=1e-9)
    # and it is most of the torque (the finding behind the override)
    assert np.median(np.abs(mo.qdd * arm[None, :]) / np.maximum(np.abs(without.tau_id), 1e-12)) > 1.0
