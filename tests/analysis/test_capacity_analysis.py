"""The muscle-capacity analysis (flycompile.analysis.capacity): the demand split, the capacity band against static
optimisation, the joint-feasibility LPs and the attribution rules, each rule on a frame built to trigger it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from flycompile.analysis.capacity import (
    CAUSES,
    DemandSplit,
    Feasibility,
    Rules,
    analyse,
    attribute,
    demand_split,
    force_bounds,
    torque_bands,
)
from flycompile.motion.core import Motion
from flycompile.motion.formats import load_motion

ROOT = Path(__file__).resolve().parents[2]
WALKING = ROOT / "data" / "motions" / "walking.npz"
FITTED = ROOT / "specs" / "drosophila" / "foreleg_fitted.yaml"


@pytest.fixture(scope="module")
def leg():
    """The fitted foreleg (feasible on about half the walking frames; the bundled one on almost none) and walking."""
    from flycompile import load_model
    from flycompile.sim.actuation import compile_for

    if not WALKING.is_file():
        pytest.skip(f"no reference motion {WALKING}")
    model = load_model(FITTED)
    mo = load_motion(WALKING, model)
    return model, compile_for(model, "core"), _window(mo, 0, 60)


def _window(mo, a, b, *, qdd=None, source="walking window (test)"):
    return Motion(t=mo.t[a:b], q=mo.q[a:b], qd=mo.qd[a:b], qdd=mo.qdd[a:b] if qdd is None else qdd, mask=mo.mask[a:b],
                  dof_names=mo.dof_names, source=source)


def test_demand_parts_sum_to_the_inverse_dynamics(leg):
    from flycompile.sim.dynamics import inverse_dynamics

    model, mj, mo = leg
    split, inv = demand_split(model, mo, mj)
    total = split.inertia + split.coriolis + split.armature + split.gravity - split.passive
    scale = np.abs(inv.tau_net).max()
    assert scale > 0
    assert np.abs(total - inv.tau_net).max() <= 1e-12 * scale
    assert np.abs(split.demand - inv.tau_net).max() <= 1e-12 * scale
    # every part is there (the bundled foreleg has armature, springs, dampers and gravity)
    for p in (split.inertia, split.coriolis, split.armature, split.gravity, split.passive):
        assert np.abs(p).max() > 1e-6 * scale
    # armature part is I_a q̈ exactly
    arm = np.array([d.armature for d in model.dofs])
    assert np.allclose(split.armature, arm[None, :] * mo.qdd, rtol=1e-12, atol=0)
    # inverse_dynamics(split_gravity=True) gives the same gravity (its velocity stage recomputed at q̇ = 0)
    inv_g = inverse_dynamics(model, mo, mjmodel=mj, split_gravity=True, geometry=False)
    assert np.abs(inv_g.tau_gravity - split.gravity).max() <= 1e-12 * scale


def test_gravity_does_not_depend_on_the_speed(leg):
    """The gravity part at a pose is the same whatever q̇ (the Coriolis part takes all the speed's effect)."""
    model, mj, mo = leg
    still = Motion(t=mo.t, q=mo.q, qd=np.zeros_like(mo.qd), qdd=mo.qdd, mask=mo.mask, dof_names=mo.dof_names)
    a, _ = demand_split(model, mo, mj)
    b, _ = demand_split(model, still, mj)
    scale = np.abs(a.gravity).max()
    assert np.abs(a.gravity - b.gravity).max() <= 1e-12 * scale
    assert np.abs(b.coriolis).max() <= 1e-12 * scale and np.abs(a.coriolis).max() > 1e-6 * scale


def test_the_band_contains_the_so_torques_and_the_lp_agrees_with_so(leg):
    from flycompile.sim.static_opt import muscle_params, static_optimization

    model, mj, mo = leg
    res = analyse(model, mo, mj)
    split, inv = demand_split(model, mo, mj)
    so = static_optimization(model, mo, inv)
    ok = np.ones(len(mo.t), dtype=bool)
    ok[list(so.infeasible)] = False
    assert ok.any(), "the test needs a feasible frame"
    # the same problem: the same infeasible frames
    assert np.array_equal(ok, res.feasibility.feasible)
    tol = 1e-9 * res.scale[None, :]
    assert np.all(so.muscle_torque[ok] >= res.tau_min[ok] - tol)
    assert np.all(so.muscle_torque[ok] <= res.tau_max[ok] + tol)
    # and each SO force lies in the core's bounds
    geo = inv.geometry
    lo, hi, _ = force_bounds(muscle_params(model), geo.lengths, geo.velocities)
    assert np.all(so.forces >= lo - 1e-9 * hi.max()) and np.all(so.forces <= hi + 1e-9 * hi.max())
    # feasible frames need no reserve and reach at least the demand itself along its direction
    assert np.all(np.abs(res.feasibility.reserve[ok]) <= 1e-6 * res.scale[None, :])
    assert np.all(res.feasibility.scale_max[ok] >= 1 - 1e-6) and np.all(res.feasibility.scale_min[ok] <= 1 + 1e-6)
    # an infeasible frame's reserve closes it: demand − reserve is within the per-DoF band
    bad = ~ok
    if bad.any():
        rest = split.demand[bad] - res.feasibility.reserve[bad]
        assert np.all(rest >= res.tau_min[bad] - tol) and np.all(rest <= res.tau_max[bad] + tol)


def test_torque_band_is_the_sum_of_each_muscles_extremes():
    r = np.array([[[1.0, -2.0], [-0.5, 0.0]]])  # (T=1, M=2, D=2)
    lo, hi = np.array([[1.0, 0.0]]), np.array([[3.0, 4.0]])
    tmin, tmax = torque_bands(r, lo, hi)
    assert np.allclose(tmin, [[1.0 - 2.0, -6.0]]) and np.allclose(tmax, [[3.0, -2.0]])


def test_weak_muscles_make_frames_infeasible_for_strength(leg):
    """Every muscle at 1 % of its force, joint springs and dampers off: frames fail and the cause is the muscles."""
    from flycompile.model.passive import override_passive
    from flycompile.sim.actuation import compile_for

    model, _, mo = leg
    weak = override_passive(model, damping=0.0, stiffness=0.0)
    weak = dataclasses.replace(weak, muscles=tuple(
        dataclasses.replace(m, max_isometric_force=0.01 * m.max_isometric_force) for m in weak.muscles))
    res = analyse(weak, mo, compile_for(weak, "core"))
    assert (~res.feasibility.feasible).sum() >= 30
    on = res.feasibility.deficit
    causes = res.cause[on]
    assert not any(c.startswith("passive") for c in causes)  # there is no passive joint torque
    # (walking's CTr roll has a few real q̈ spikes, so not every deficit is the muscles')
    weight = np.abs(res.feasibility.reserve[on])
    assert weight[np.array([c.startswith("muscles") for c in causes])].sum() > 0.9 * weight.sum()
    assert "muscles: strength" in set(causes)
    # there is no joint passive torque to remove: that counterfactual changes nothing
    cf = res.counterfactual["without joint passive torque"]
    assert np.array_equal(cf.all(axis=1), res.feasibility.feasible)  # (which DoF carries it can be non-unique)
    worst = max(res.verdicts.values(), key=lambda v: v["frames_with_deficit"])
    assert worst["main_cause"] == "muscles: strength" and worst["frames_outside_own_band"] > 0


def test_the_passive_counterfactuals_remove_the_springs_and_the_dampers_apart(leg):
    """The passive part splits into its spring and damper halves; with no damping, removing the stiffness alone is
    removing the whole passive torque and removing the damping changes nothing (and the other way round)."""
    from flycompile.model.passive import override_passive
    from flycompile.sim.actuation import compile_for

    model, mj, mo = leg
    split, _ = demand_split(model, mo, mj)
    scale = np.abs(split.passive).max()
    assert np.abs(split.spring).max() > 1e-3 * scale and np.abs(split.damper).max() > 1e-3 * scale
    assert np.abs(split.spring + split.damper - split.passive).max() <= 1e-12 * scale
    for kept, gone, settings in (("stiffness", "damping", {"damping": 0.0, "stiffness": 4.0}),
                                 ("damping", "stiffness", {"damping": 0.2, "stiffness": 0.0})):
        m = override_passive(model, **settings)
        res = analyse(m, mo, compile_for(m, "core"))
        assert (~res.feasibility.feasible).sum() >= 5, kept  # ten times the bundled value breaks some frames
        cf = res.counterfactual
        assert np.array_equal(cf[f"without joint {kept}"], cf["without joint passive torque"]), kept
        assert np.array_equal(cf[f"without joint {gone}"].all(axis=1), res.feasibility.feasible), kept
        assert not np.array_equal(cf[f"without joint {kept}"].all(axis=1), res.feasibility.feasible), kept


def test_an_acceleration_spike_is_blamed_on_the_reference(leg):
    model, mj, mo = leg
    res0 = analyse(model, mo, mj)
    j = model.dof_names.index([d for d in model.dof_names if "Tibia" in d][0])
    # a feasible frame with no q̈ spike on any DoF nearby (walking's CTr roll rings in places)
    med = np.median(np.abs(mo.qdd), axis=0)
    calm = ~np.convolve((np.abs(mo.qdd) > 10 * med).any(axis=1), np.ones(5), mode="same").astype(bool)
    ok = np.flatnonzero(res0.feasibility.feasible & calm)
    assert len(ok), "the test needs a calm feasible frame"
    k = int(ok[len(ok) // 2])
    qdd = np.array(mo.qdd)
    qdd[k, j] = 1e4 * np.max(np.abs(mo.qdd[:, j]))  # one frame's acceleration 10⁴ times the clip's largest
    spiked = _window(mo, 0, len(mo.t), qdd=qdd)
    res = analyse(model, spiked, mj)
    assert not res.feasibility.feasible[k] and res.feasibility.deficit[k, j]
    assert res.cause[k, j] == "reference: acceleration spike"
    # replacing the spike by its neighbours' median (its inertia and armature torque removed) makes it feasible again
    assert res.counterfactual["with q̈ spikes replaced"][k].all()
    assert all(v[res.feasibility.feasible].all() for v in res.counterfactual.values())
    assert res.verdicts[model.dof_names[j]]["deficit_share_by_group"]["reference"] > 0.5


# ----------------------------------------------------------------------------- the rules, one frame each


def _one(demand_parts, tmin, tmax, reserve, *, q=0.0, qdd=1.0, qdd_others=1.0, rng=(-1.0, 1.0), scale=10.0,
         rules=Rules(), active=None):
    """attribute() on one DoF over 3 frames: frame 0 is the one tested, frames 1-2 set the median |q̈|."""
    inertia, coriolis, armature, gravity, passive = demand_parts
    def col(v, rest=0.0):
        return np.array([[v], [rest], [rest]], dtype=float)
    demand = inertia + coriolis + armature + gravity - passive
    split = DemandSplit(inertia=col(inertia), coriolis=col(coriolis), armature=col(armature), gravity=col(gravity),
                        passive=col(passive), demand=col(demand), sum_error=0.0)
    res = col(reserve)
    feas = Feasibility(reserve=res, scale_max=np.ones(3), scale_min=np.ones(3), feasible=np.array([reserve == 0, 1, 1],
                       dtype=bool), deficit=np.abs(res) / scale > rules.feasibility_tol, seconds=0.0)
    band = None if active is None else (col(active[0], -1.0), col(active[1], 1.0))
    cause = attribute(split, col(tmin, -1.0), col(tmax, 1.0), feas, col(q), col(qdd, qdd_others),
                      np.array([rng]), np.array([True]), np.array([scale]), rules, band)
    return cause[0, 0]


def test_rule_joint_limit():
    # at the upper limit, the muscles miss a negative torque: a limit force would supply it
    assert _one((0, 0, 0, -5.0, 0), -1.0, 1.0, -4.0, q=1.0) == "reference: joint limit"
    # at the upper limit but missing a positive torque: not the limit
    assert _one((0, 0, 0, 5.0, 0), -1.0, 1.0, 4.0, q=1.0) != "reference: joint limit"


def test_rule_acceleration_spike():
    # dynamic part 5 (q̈ 100× the median), gravity 0.5 within the band
    assert _one((5.0, 0, 0, 0.5, 0), -1.0, 1.0, 4.5, qdd=100.0) == "reference: acceleration spike"
    # the same torque without a spike is a matter of strength
    assert _one((5.0, 0, 0, 0.5, 0), -1.0, 1.0, 4.5, qdd=1.0) == "muscles: strength"


def test_rules_passive():
    # the springs pull with −3 (the muscles must supply +3), beyond the band's +1
    assert _one((0, 0, 0, 0, -3.0), -1.0, 1.0, 2.0) == "passive: beyond capacity"
    # passive torque 0.8 of the demand's parts, not alone beyond the band
    assert _one((0.1, 0, 0, 0.1, -0.8), -0.5, 0.9, 0.1) == "passive: dominates"
    # the springs alone (+3) beyond the band, but gravity (−2.5) brings the demand (0.5) back inside: not "beyond"
    assert _one((0, 0, 0, -2.5, -3.0), -1.0, 1.0, 0.3) == "passive: dominates"


def test_rule_muscle_fibres():
    # the band is all negative (passive fibre forces at a_min pull one way) and the muscles miss a positive torque
    # (the active forces alone could make +1: it is the passive forces that close the positive side)
    assert _one((0, 0, 0, 0.5, 0), -1.0, -0.2, 0.7, active=(-1.0, 1.0)) == "passive: muscle fibres"
    # the same band when not even the active forces reach the positive side: a path problem, not the fibres
    assert _one((0, 0, 0, 0.5, 0), -1.0, -0.2, 0.7, active=(-1.0, 0.0)) == "muscles: no muscle acts"
    assert _one((0, 0, 0, -1.5, 0), -1.0, -0.2, -0.5) != "passive: muscle fibres"  # the miss is on the band's side


def test_rule_no_muscle_acts():
    assert _one((0, 0, 0, 0.5, 0), -1.0, 0.1, 0.4) == "muscles: no muscle acts"  # τ_max 0.1 ≤ 0.02 × 10


def test_rule_coupling():
    # the demand is inside this DoF's band, yet the frame has a deficit here: only jointly infeasible
    assert _one((0, 0, 0, 0.5, 0), -1.0, 1.0, 0.3) == "muscles: coupling"


def test_no_deficit_no_cause():
    assert _one((0, 0, 0, 0.5, 0), -1.0, 1.0, 0.0) == ""
    assert set(CAUSES) >= {"muscles: strength", "passive: dominates", "reference: joint limit"}
