"""Tests of flycompile_mjcf.musclefit: MuJoCo's muscle curves in numpy, the fit of the native muscles to the
Millard core, and the `check-muscles` report with its documented error bounds (which a wrong parameter set
must exceed).

The foreleg tests use specs/drosophila/foreleg.yaml (skipped while it is absent; FLYCOMPILE_TEST_FORELEG may
point at another foreleg spec), compiled with the backend's default options.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import flycompile  # noqa: E402
from flycompile.muscle import tendon_force  # noqa: E402
from flycompile.sim.actuation import core_params  # noqa: E402
from flycompile.sim.mjmodel import compile_mjmodel  # noqa: E402
from flycompile_mjcf import length_ranges, native_muscle_params  # noqa: E402
from flycompile_mjcf.musclefit import (
    MAX_BOUND_PCT,
    MILLARD_LMAX,
    MILLARD_LMIN,
    RMS_BOUND_PCT,
    fit_native_muscle,
    format_report,
    fp_curve,
    muscle_fit_report,
    native_tension,
    velocity_shape,
)
from flycompile_mjcf.writer import tendon_damping  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "specs" / "tiny" / "two_link.yaml"
FORELEG = Path(os.environ.get("FLYCOMPILE_TEST_FORELEG", ROOT / "specs" / "drosophila" / "foreleg.yaml"))


@pytest.fixture(scope="module")
def foreleg():
    if not FORELEG.is_file():
        pytest.skip(f"foreleg spec not present yet ({FORELEG})")
    model = flycompile.load_model(FORELEG)
    return model, compile_mjmodel(model)


@pytest.fixture(scope="module")
def report(foreleg):
    model, mj = foreleg
    return muscle_fit_report(model, mj)


# ----------------------------------------------------------------------------- MuJoCo's curves in numpy


def test_numpy_muscle_matches_mujoco_functions():
    rng = np.random.default_rng(0)
    for _ in range(300):
        lr = np.sort(rng.uniform(0.1, 0.6, 2))
        r0 = rng.uniform(0.0, 1.0)
        prm = {"lengthrange": tuple(lr), "range": (r0, r0 + rng.uniform(0.2, 1.5)), "force": rng.uniform(1, 100),
               "lmin": rng.uniform(0.05, 0.95), "lmax": rng.uniform(1.05, 2.9), "vmax": rng.uniform(1, 50),
               "fpmax": rng.uniform(0.1, 3), "fvmax": rng.uniform(1.05, 2.0)}
        vec = np.array([*prm["range"], prm["force"], 200.0, prm["lmin"], prm["lmax"], prm["vmax"], prm["fpmax"],
                        prm["fvmax"]])
        L0 = (lr[1] - lr[0]) / (prm["range"][1] - prm["range"][0])
        L = rng.uniform(lr[0] - 0.5 * L0, lr[1] + 0.5 * L0)
        v = rng.uniform(-1.5, 1.5) * L0 * prm["vmax"]
        a = rng.uniform(0, 1)
        ref = -(mujoco.mju_muscleGain(L, v, lr, 1.0, vec) * a + mujoco.mju_muscleBias(L, lr, 1.0, vec)) + 0.3 * v
        assert native_tension(prm, L, v, a, damping=0.3) == pytest.approx(ref, rel=1e-12, abs=1e-12)


def test_compiled_native_muscles_are_what_the_fit_chose(foreleg):
    """Through mj_forward: actuator_force + tendon damping at random states equals the numpy model of the
    parameters native_muscle_params returns (so the report describes the compiled model)."""
    model, mj = foreleg
    d = mujoco.MjData(mj)
    rng = np.random.default_rng(1)
    r = model.q_range()
    for _ in range(30):
        d.qpos[:] = r[:, 0] + rng.random(len(model.dofs)) * (r[:, 1] - r[:, 0])
        d.qvel[:] = rng.uniform(-3, 3, mj.nv)
        d.act[:] = rng.uniform(0, 1, mj.na)
        mujoco.mj_forward(mj, d)
        for k, mu in enumerate(model.muscles):
            pr = native_muscle_params(mu, tuple(mj.actuator_lengthrange[k]))  # as written (>= l_ts)
            got = -d.actuator_force[k] + mj.tendon_damping[k] * d.ten_velocity[k]
            want = native_tension(pr, d.ten_length[k], d.ten_velocity[k], d.act[k], damping=tendon_damping(mu))
            assert got == pytest.approx(want, rel=1e-9, abs=1e-9 * mu.max_isometric_force), mu.name


# ----------------------------------------------------------------------------- the fit


def test_velocity_shape_is_deterministic_and_sensible():
    rho, fvmax = velocity_shape()
    assert (rho, fvmax) == velocity_shape.__wrapped__()
    assert 0.6 < rho < 0.8 and 1.3 < fvmax < 1.4  # MuJoCo's FV must be steeper to follow Millard's slope 5


def test_fit_is_deterministic_and_locally_optimal(foreleg):
    """(Its speed is part of the MJCF compile time that benchmarks/bench_compile.py measures, not asserted here.)"""
    model, _ = foreleg
    ranges = length_ranges(model, samples=256, starts=1)
    prm = [native_muscle_params(mu, (ranges[mu.name].min, ranges[mu.name].max)) for mu in model.muscles]
    mu = model.muscles[0]
    again = native_muscle_params(mu, (ranges[mu.name].min, ranges[mu.name].max))
    assert again == prm[0]
    # local optimality of the objective (mean over the grid of E_a[err^2]) under small perturbations
    p = core_params(model, [mu.name])
    pr = dict(prm[0])
    lo, hi = pr["lengthrange"]
    L = np.linspace(lo, hi, 41)[:, None, None]
    V = (np.linspace(-0.5, 0.5, 21) * mu.optimal_fiber_length * mu.max_contraction_velocity)[None, :, None]
    acts = np.linspace(0.0, 1.0, 41)[None, None, :]
    core = tendon_force(p, acts, L, V)

    def J(q):
        return float(np.mean((native_tension(q, L, V, acts, damping=tendon_damping(mu)) - core) ** 2))

    base = J(pr)
    for key in ("force", "fpmax", "lmin", "lmax"):
        for f in (0.97, 1.03):
            assert J({**pr, key: pr[key] * f}) > base * (1 - 1e-3), (key, f)


@pytest.fixture
def tiny():
    return flycompile.load_model(TINY)


def test_unconstrained_parameters_stay_at_millard_values(tiny):
    """A muscle that never reaches its descending limb or the passive range keeps Millard's lmax and passive
    curve (MuJoCo's passive force 1 at l~ = 1.7), through the fit's ridge."""
    mu = tiny.muscle("knee_flexor")
    lo = mu.tendon_slack_length + 0.8 * mu.optimal_fiber_length
    hi = mu.tendon_slack_length + 0.9 * mu.optimal_fiber_length
    fit = fit_native_muscle(mu, lengthrange=(lo, hi), range_=(0.8, 0.9), damping=tendon_damping(mu))
    assert fit["lmax"] == pytest.approx(MILLARD_LMAX, abs=0.01)
    passive_at_1_7 = fit["force"] * fit["fpmax"] * fp_curve(1.7, fit["lmax"]) / mu.max_isometric_force
    assert passive_at_1_7 == pytest.approx(1.0, rel=1e-9)
    assert 0.05 <= fit["lmin"] < 0.8 and 0.8 < fit["force"] / mu.max_isometric_force < 1.2


# ----------------------------------------------------------------------------- the report and its bounds


def test_report_lists_every_muscle_within_the_documented_bounds(foreleg, report):
    model, _ = foreleg
    assert [r["muscle"] for r in report] == list(model.muscle_names) and len(report) == 15
    for r in report:
        assert r["rms_pct"] <= RMS_BOUND_PCT and r["max_pct"] <= MAX_BOUND_PCT, r
        assert 0 < r["rms_uN"] <= r["max_uN"]
    text = format_report(report)
    assert all(n in text for n in model.muscle_names) and "EXCEEDS" not in text


def test_wrong_parameters_exceed_the_bounds(foreleg, report):
    """The bound check can fail: the unfitted mapping (Millard's support, fvmax 1.4, vmax = v_max, passive 1 at
    l~ 1.7) and a 30 % force error are both caught by the same report."""
    model, mj = foreleg
    bad = copy.deepcopy(mj)
    b = 0.5 * (1 + MILLARD_LMAX)
    fp = 1.0 / (0.5 + (1.7 - b) / (b - 1))
    for k, mu in enumerate(model.muscles):
        bad.actuator_gainprm[k, 2] = mu.max_isometric_force
        bad.actuator_gainprm[k, 4:9] = [MILLARD_LMIN, MILLARD_LMAX, mu.max_contraction_velocity, fp, 1.4]
        bad.actuator_biasprm[k, :9] = bad.actuator_gainprm[k, :9]
    rows = muscle_fit_report(model, bad)
    assert all(r["rms_pct"] > RMS_BOUND_PCT for r in rows), format_report(rows)
    assert "EXCEEDS BOUND" in format_report(rows)
    strong = copy.deepcopy(mj)
    strong.actuator_gainprm[:, 2] *= 1.3
    strong.actuator_biasprm[:, 2] *= 1.3
    rows = muscle_fit_report(model, strong)
    assert all(r["max_pct"] > MAX_BOUND_PCT for r in rows)
