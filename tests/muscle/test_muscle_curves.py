"""Oracle and property tests for flycompile.muscle.curves / .bezier.

Oracle: OpenSim 4.6's own curve objects (ActiveForceLengthCurve,
ForceVelocityCurve, FiberForceLengthCurve, TendonForceLengthCurve), sampled
densely across and beyond their domains.  Properties (hypothesis): monotonic
force-velocity, passive and tendon curves; non-negative passive force; exact
inversion of x(u) in the Bézier evaluator.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flycompile.muscle import (
    ActiveForceLengthCurve,
    FiberForceLengthCurve,
    ForceVelocityCurve,
    SegmentedQuinticBezier,
    TendonForceLengthCurve,
)

TOL = 1e-6  # normalised force


@pytest.fixture(scope="module")
def osim():
    return pytest.importorskip("opensim")


def _sample(lo: float, hi: float, margin: float, n: int = 4001) -> np.ndarray:
    """Dense samples over [lo, hi] plus extrapolation margins either side."""
    width = hi - lo
    return np.concatenate(
        [np.linspace(lo - margin * width, hi + margin * width, n), np.linspace(lo, hi, n), [lo, hi]]
    )


def _compare(mine, theirs, x: np.ndarray) -> tuple[float, float]:
    ref = np.array([theirs.calcValue(float(v)) for v in x])
    dref = np.array([theirs.calcDerivative(float(v), 1) for v in x])
    y, dydx = mine.value_and_derivative(x)
    err = float(np.max(np.abs(y - ref)))
    derr = float(np.max(np.abs(dydx - dref)) / max(1.0, np.max(np.abs(dref))))
    return err, derr


def _domain(theirs) -> tuple[float, float]:
    # OpenSim prints the domain as "~[a,b]".
    lo, hi = str(theirs.getCurveDomain()).strip("~[]").split(",")
    return float(lo), float(hi)


def _afl_cases(osim):
    yield ActiveForceLengthCurve(), osim.ActiveForceLengthCurve()
    kw = dict(min_norm_active_fiber_length=0.5, transition_norm_fiber_length=0.8,
              max_norm_active_fiber_length=1.6, shallow_ascending_slope=0.6, minimum_value=0.0)
    yield ActiveForceLengthCurve(**kw), osim.ActiveForceLengthCurve(0.5, 0.8, 1.6, 0.6, 0.0)


def _fv_cases(osim):
    yield ForceVelocityCurve(), osim.ForceVelocityCurve()
    o = osim.ForceVelocityCurve()
    o.setCurveShape(0.05, 0.3, 4.0, 0.02, 0.2, 1.6)
    o.setConcentricCurviness(0.3)
    o.setEccentricCurviness(0.7)
    yield ForceVelocityCurve(concentric_slope_at_vmax=0.05, concentric_slope_near_vmax=0.3, isometric_slope=4.0,
                             eccentric_slope_at_vmax=0.02, eccentric_slope_near_vmax=0.2,
                             max_eccentric_velocity_force_multiplier=1.6, concentric_curviness=0.3,
                             eccentric_curviness=0.7), o


def _fpe_cases(osim):
    yield FiberForceLengthCurve(), osim.FiberForceLengthCurve()
    o = osim.FiberForceLengthCurve()
    o.setCurveStrains(0.1, 0.5)
    yield FiberForceLengthCurve(strain_at_zero_force=0.1, strain_at_one_norm_force=0.5), o
    o = osim.FiberForceLengthCurve()
    o.setCurveStrains(-0.1, 0.6)
    o.setOptionalProperties(0.5, 4.0, 0.3)
    yield FiberForceLengthCurve(strain_at_zero_force=-0.1, strain_at_one_norm_force=0.6,
                                stiffness_at_low_force=0.5, stiffness_at_one_norm_force=4.0, curviness=0.3), o


def _ft_cases(osim):
    yield TendonForceLengthCurve(), osim.TendonForceLengthCurve()
    o = osim.TendonForceLengthCurve()
    o.setStrainAtOneNormForce(0.033)
    yield TendonForceLengthCurve(strain_at_one_norm_force=0.033), o
    o = osim.TendonForceLengthCurve()
    o.setStrainAtOneNormForce(0.1)
    o.setOptionalProperties(20.0, 0.5, 0.8)
    yield TendonForceLengthCurve(strain_at_one_norm_force=0.1, stiffness_at_one_norm_force=20.0,
                                 norm_force_at_toe_end=0.5, curviness=0.8), o


@pytest.mark.parametrize("cases", [_afl_cases, _fv_cases, _fpe_cases, _ft_cases],
                         ids=["active_force_length", "force_velocity", "fiber_force_length", "tendon_force_length"])
def test_curve_matches_opensim(osim, cases):
    for mine, theirs in cases(osim):
        lo, hi = _domain(theirs)
        assert mine.domain == pytest.approx((lo, hi), abs=1e-5)
        err, derr = _compare(mine, theirs, _sample(lo, hi, margin=0.5))
        assert err <= TOL, f"{mine!r}: max |y - y_osim| = {err:.3e}"
        assert derr <= TOL, f"{mine!r}: max rel |dy/dx - osim| = {derr:.3e}"


def test_defaults_match_opensim(osim):
    fpe, ft = osim.FiberForceLengthCurve(), osim.TendonForceLengthCurve()
    mine_fpe, mine_ft = FiberForceLengthCurve(), TendonForceLengthCurve()
    assert mine_fpe.stiffness_at_low_force == pytest.approx(fpe.getStiffnessAtLowForceInUse())
    assert mine_fpe.stiffness_at_one_norm_force == pytest.approx(fpe.getStiffnessAtOneNormForceInUse())
    assert mine_fpe.curviness == pytest.approx(fpe.getCurvinessInUse())
    assert mine_ft.stiffness_at_one_norm_force == pytest.approx(ft.getStiffnessAtOneNormForceInUse())
    assert mine_ft.norm_force_at_toe_end == pytest.approx(ft.getNormForceAtToeEndInUse())
    assert mine_ft.curviness == pytest.approx(ft.getCurvinessInUse())
    afl, fv = osim.ActiveForceLengthCurve(), osim.ForceVelocityCurve()
    for name, value in ActiveForceLengthCurve().parameters().items():
        assert value == pytest.approx(float(afl.getPropertyByName(name).toString()))
    for name, value in ForceVelocityCurve().parameters().items():
        assert value == pytest.approx(float(fv.getPropertyByName(name).toString()))


def test_shapes_are_preserved():
    curve = ActiveForceLengthCurve()
    for shape in [(), (3,), (2, 3), (4, 1, 5)]:
        x = np.full(shape, 0.9)
        assert curve(x).shape == shape
        assert curve.derivative(x).shape == shape
    assert float(curve(1.0)) == pytest.approx(1.0, abs=1e-12)


def test_extrapolation_is_linear():
    fpe = FiberForceLengthCurve()
    lo, hi = fpe.domain
    k = fpe.stiffness_at_one_norm_force
    assert fpe(hi + 0.3) == pytest.approx(1.0 + 0.3 * k, rel=1e-12)
    assert fpe(lo - 0.3) == 0.0
    fv = ForceVelocityCurve()
    assert fv(np.array([-5.0, 5.0])) == pytest.approx([0.0, 1.4], abs=1e-12)


@settings(max_examples=60, deadline=None, database=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=2, max_size=50))
def test_force_velocity_monotonic(xs):
    x = np.sort(np.asarray(xs))
    y = ForceVelocityCurve()(x)
    assert np.all(np.diff(y) >= -1e-12)
    assert np.all(ForceVelocityCurve().derivative(x) >= -1e-12)


@settings(max_examples=60, deadline=None, database=None)
@given(st.lists(st.floats(0.0, 3.0), min_size=2, max_size=50),
       st.floats(0.0, 0.3), st.floats(0.4, 1.0))
def test_passive_curve_nonnegative_monotonic(xs, e0, e1):
    curve = FiberForceLengthCurve(strain_at_zero_force=e0, strain_at_one_norm_force=e1)
    x = np.sort(np.asarray(xs))
    y = curve(x)
    assert np.all(y >= -1e-12)
    assert np.all(np.diff(y) >= -1e-12)


@settings(max_examples=60, deadline=None, database=None)
@given(st.lists(st.floats(0.8, 1.3), min_size=2, max_size=50), st.floats(0.02, 0.15))
def test_tendon_curve_nonnegative_monotonic(xs, e_iso):
    curve = TendonForceLengthCurve(strain_at_one_norm_force=e_iso)
    x = np.sort(np.asarray(xs))
    y = curve(x)
    assert np.all(y >= -1e-12)
    assert np.all(np.diff(y) >= -1e-12)


@settings(max_examples=60, deadline=None, database=None)
@given(st.lists(st.floats(0.0, 2.5), min_size=1, max_size=50))
def test_active_force_length_bounded(xs):
    y = ActiveForceLengthCurve(minimum_value=0.0)(np.asarray(xs))
    assert np.all((y >= -1e-12) & (y <= 1.0 + 1e-12))


def _bernstein(points: np.ndarray, u: np.ndarray) -> np.ndarray:
    from math import comb

    return sum(comb(5, i) * (1 - u) ** (5 - i) * u**i * points[i] for i in range(6))


@settings(max_examples=40, deadline=None, database=None)
@given(st.sampled_from(["afl", "fv", "fpe", "ft"]), st.lists(st.floats(0.0, 1.0), min_size=1, max_size=40))
def test_bezier_inversion_exact(which, us):
    """y(x(u)) from the evaluator equals the Bézier y(u) for any segment and u."""
    curve = {"afl": ActiveForceLengthCurve(), "fv": ForceVelocityCurve(),
             "fpe": FiberForceLengthCurve(), "ft": TendonForceLengthCurve()}[which]
    bez: SegmentedQuinticBezier = curve._curve
    u = np.asarray(us)
    for pts in bez.control_points:
        x, y = _bernstein(pts[0], u), _bernstein(pts[1], u)
        assert np.max(np.abs(bez(x) - y)) <= 1e-10
