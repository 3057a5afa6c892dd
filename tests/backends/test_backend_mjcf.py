"""Tests of the MJCF backend (backends/flycompile_mjcf): loading, rest stability, length ranges, kinematic
agreement with numpy FK and with OpenSim (the issue's promise 2), determinism and the golden file.

Golden file: tests/golden/two_link.xml is the MJCF of specs/tiny/two_link.yaml.  After an intended change
of the output, regenerate it with

    FLYCOMPILE_REGEN_GOLDEN=1 python -m pytest tests/backends/test_backend_mjcf.py -k golden

and review the diff before committing.

The foreleg tests use specs/drosophila/foreleg.yaml (skipped with a reason while it is absent; the
environment variable FLYCOMPILE_TEST_FORELEG may point at another foreleg spec).  The OpenSim oracle
loads the paper's published model (its bundled copy specs/drosophila/source/flymimic_best_combined.osim, or
FLYCOMPILE_TEST_OSIM) directly with opensim, so it does not depend on the OpenSim backend.
"""

from __future__ import annotations

import dataclasses
import os
import struct
import time
from pathlib import Path

import numpy as np
import pytest
from _data import PAPER_OSIM

mujoco = pytest.importorskip("mujoco")

import flycompile  # noqa: E402
from flycompile.errors import FlycompileError  # noqa: E402
from flycompile.model.kinematics import body_transforms, path_length, point_world  # noqa: E402
from flycompile.plugins import CompileOptions  # noqa: E402
from flycompile_mjcf import MjcfBackend, length_ranges, native_muscle_params  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "specs" / "tiny" / "two_link.yaml"
FORELEG = Path(os.environ.get("FLYCOMPILE_TEST_FORELEG", ROOT / "specs" / "drosophila" / "foreleg.yaml"))
OSIM = Path(os.environ.get("FLYCOMPILE_TEST_OSIM", PAPER_OSIM))
GOLDEN = ROOT / "tests" / "golden" / "two_link.xml"

N_POSES = 100  # promise 2: at least 100 seeded random poses within the joint ranges


# ----------------------------------------------------------------------------- fixtures


def _compile(model, outdir: Path, **opts):
    art = MjcfBackend().compile(model, CompileOptions(**opts))
    paths = art.write(outdir)
    return art, paths[0]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    model = flycompile.load_model(TINY)
    art, path = _compile(model, tmp_path_factory.mktemp("tiny"))
    return model, art, path


@pytest.fixture(scope="module")
def foreleg(tmp_path_factory):
    if not FORELEG.is_file():
        pytest.skip(f"foreleg spec not present yet ({FORELEG}); it is produced from the published .osim")
    model = flycompile.load_model(FORELEG)
    art, path = _compile(model, tmp_path_factory.mktemp("foreleg"))
    return model, art, path


@pytest.fixture(params=["tiny", "foreleg"])
def compiled(request):
    return request.getfixturevalue(request.param)


def _mj(path):
    m = mujoco.MjModel.from_xml_path(str(path))
    return m, mujoco.MjData(m)


def _random_poses(model, n, seed):
    r = model.q_range()
    u = np.random.default_rng(seed).random((n, len(model.dofs)))
    return r[:, 0] + u * (r[:, 1] - r[:, 0])


def _ten_J(m, d):
    """Dense tendon Jacobian dL/dq (mujoco 4 stores it sparse: ten_J_rownnz/rowadr/colind)."""
    J = np.zeros((m.ntendon, m.nv))
    mujoco.mju_sparse2dense(J, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
    return J


# ----------------------------------------------------------------------------- loading


def test_registered_as_mjcf_backend():
    from flycompile.plugins import backend

    b = backend("mjcf")
    assert isinstance(b, MjcfBackend) and b.name == "mjcf" and b.suffix == ".xml"


def test_loads_in_mujoco_and_dm_control(compiled):
    model, art, path = compiled
    assert art.main == f"{model.name}.xml" and next(iter(art.files)) == art.main
    m, d = _mj(path)
    assert m.njnt == len(model.dofs) and m.nu == len(model.muscles) == m.ntendon
    assert [m.joint(i).name for i in range(m.njnt)] == list(model.dof_names)
    assert [m.actuator(i).name for i in range(m.nu)] == list(model.muscle_names)
    assert np.allclose(m.opt.gravity, model.gravity) and m.opt.timestep == 1e-4
    # explicit lengthranges were kept (MuJoCo's own computation is off)
    assert np.all(m.actuator_lengthrange[:, 1] > m.actuator_lengthrange[:, 0])
    t = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXT, "flycompile.units")
    units = bytes(m.text_data[m.text_adr[t]:m.text_adr[t] + m.text_size[t] - 1]).decode()
    assert units == "length=mm mass=g time=s angle=rad force=uN"
    assert "OK" in MjcfBackend().check(path)

    from dm_control import mjcf

    root = mjcf.from_path(str(path))
    physics = mjcf.Physics.from_mjcf_model(root)
    assert physics.model.nu == m.nu and physics.model.nmesh == m.nmesh


def test_meshes_copied_with_relative_paths(tmp_path):
    # a one-tetrahedron binary STL attached to the tiny leg's upper segment
    tri = [((0, 0, 0), (1, 0, 0), (0, 1, 0)), ((0, 0, 0), (0, 0, 1), (1, 0, 0)),
           ((0, 0, 0), (0, 1, 0), (0, 0, 1)), ((1, 0, 0), (0, 0, 1), (0, 1, 0))]
    stl = b"\0" * 80 + struct.pack("<I", len(tri)) + b"".join(
        struct.pack("<12fH", 0, 0, 0, *[c * 0.1 for v in t for c in v], 0) for t in tri)
    src = tmp_path / "src" / "upper.stl"
    src.parent.mkdir()
    src.write_bytes(stl)
    model = flycompile.load_model(TINY)
    from flycompile.model.ir import MeshRef

    bodies = tuple(dataclasses.replace(b, meshes=(MeshRef(file=str(src), scale=(1.0, 2.0, 1.0)),))
                   if b.name == "upper" else b for b in model.bodies)
    model = dataclasses.replace(model, bodies=bodies)
    art, path = _compile(model, tmp_path / "out", mesh_dir="assets/meshes")
    assert list(art.files) == ["two_link.xml", "assets/meshes/upper.stl"]
    assert (tmp_path / "out" / "assets" / "meshes" / "upper.stl").read_bytes() == stl
    text = art.files[art.main].decode()
    assert 'file="assets/meshes/upper.stl"' in text and str(tmp_path) not in text
    cwd = os.getcwd()
    try:  # loads from elsewhere: paths are relative to the main file
        os.chdir(tmp_path)
        m, _ = _mj(path)
    finally:
        os.chdir(cwd)
    g = m.geom("upper-mesh")
    assert m.nmesh == 1 and g.contype == 0 and g.conaffinity == 0 and g.group == 1
    assert m.body("upper").mass[0] == model.body("upper").mass  # massless visual geom


# ----------------------------------------------------------------------------- dynamics at rest


def test_rest_simulation_is_stable(compiled, record_property):
    model, _, path = compiled
    m, d = _mj(path)
    mujoco.mj_resetDataKeyframe(m, d, m.key("default").id)
    assert np.allclose(d.qpos, model.default_q())
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    n_chunks, chunk = 100, int(round(0.01 / m.opt.timestep))  # 1 s in 10 ms chunks
    t0 = time.perf_counter()
    worst_v, worst_out = 0.0, 0.0
    for _ in range(n_chunks):
        mujoco.mj_step(m, d, nstep=chunk)
        assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
        worst_v = max(worst_v, float(np.abs(d.qvel).max()))
        worst_out = max(worst_out, float(np.max(np.maximum(lo - d.qpos, d.qpos - hi))))
    rate = n_chunks * chunk / (time.perf_counter() - t0)
    record_property("steps_per_s", float(rate))
    print(f"\n{model.name}: {rate:.0f} steps/s at dt {m.opt.timestep:g} (mj_step nstep={chunk}); "
          f"max |qvel| {worst_v:.3g} rad/s, max limit excursion {worst_out:.2g} rad")
    assert worst_v < 100.0  # rad/s: no runaway (a falling fly leg moves at a few rad/s)
    assert worst_out <= 0.05


def test_joint_limits_hold_with_all_muscles_active(compiled):
    """solreflimit = 2×dt keeps clamped DoFs within a few hundredths of a rad even when every muscle pulls."""
    model, _, path = compiled
    m, d = _mj(path)
    limited = m.jnt_limited.astype(bool)
    assert list(limited) == [dof.clamped for dof in model.dofs]  # unclamped DoFs are written limited="false"
    if not limited.any():
        pytest.skip("no clamped DoF")
    mujoco.mj_resetDataKeyframe(m, d, m.key("default").id)
    d.ctrl[:] = 1.0
    lo, hi = m.jnt_range[limited, 0], m.jnt_range[limited, 1]
    worst = 0.0
    for _ in range(50):  # 0.5 s
        mujoco.mj_step(m, d, nstep=100)
        assert np.all(np.isfinite(d.qpos))
        q = d.qpos[limited]
        worst = max(worst, float(np.max(np.maximum(lo - q, q - hi))))
    assert np.all((d.act >= 0) & (d.act <= 1))
    assert worst <= 0.05


# ----------------------------------------------------------------------------- length ranges


def test_lengthranges_contain_sampled_lengths(compiled):
    model, _, path = compiled
    m, d = _mj(path)
    ranges = length_ranges(model)
    Q = _random_poses(model, 2000, seed=7)
    L = np.empty((len(Q), m.ntendon))
    for i, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_fwdPosition(m, d)
        L[i] = d.ten_length
    for k, mu in enumerate(model.muscles):
        r = ranges[mu.name]
        assert r.min <= L[:, k].min() and L[:, k].max() <= r.max, mu.name
        lr = m.actuator_lengthrange[k]
        assert lr[1] == r.max
        # the written range starts at the reachable minimum, or at the tendon slack length when a
        # corner of the joint box would need a non-positive rigid-tendon fibre length
        assert lr[0] == (r.min if r.min >= mu.tendon_slack_length else mu.tendon_slack_length), mu.name
        if mu.pennation_angle == 0.0:  # MuJoCo's L0 is the optimal fibre length, its l the Millard one
            rng = m.actuator_gainprm[k, :2]
            L0 = (lr[1] - lr[0]) / (rng[1] - rng[0])
            assert L0 == pytest.approx(mu.optimal_fiber_length, rel=1e-12)
            assert rng[0] == pytest.approx((lr[0] - mu.tendon_slack_length) / mu.optimal_fiber_length, abs=1e-12)


def test_native_muscle_params_map_millard_lengths():
    model = flycompile.load_model(TINY)
    mu = model.muscle("hip_flexor")
    p = native_muscle_params(mu, (0.1, 0.3))
    lopt, lts = mu.optimal_fiber_length, mu.tendon_slack_length
    assert p["range"] == pytest.approx(((0.1 - lts) / lopt, (0.3 - lts) / lopt), rel=1e-14)
    assert p["timeconst"] == (mu.activation_time_constant, mu.deactivation_time_constant)
    assert p["lmin"] < 1 < p["lmax"] and p["fpmax"] > 0 and p["fvmax"] > 1
    # the curves are fitted to the Millard core (flycompile_mjcf.musclefit, tested in tests/backends/test_musclefit.py):
    # the shared velocity shape scales vmax (L0 = l_opt without pennation), the force stays near F_max
    from flycompile_mjcf.musclefit import velocity_shape

    rho, fvmax = velocity_shape()
    assert p["vmax"] == pytest.approx(rho * mu.max_contraction_velocity, rel=1e-12) and p["fvmax"] == fvmax
    assert 0.8 < p["force"] / mu.max_isometric_force < 1.25 and "rms" in p["fit"]
    # reachable lengths below the slack length: the map is anchored at l_ts (fibre length 0)
    q = native_muscle_params(mu, (0.5 * lts, 0.3))
    assert q["lengthrange"] == (lts, 0.3) and q["range"][0] == 0.0
    with pytest.raises(FlycompileError, match="hip_flexor"):
        native_muscle_params(mu, (0.01, 0.9 * lts))


def test_muscle_spanning_no_dof_is_an_error(tmp_path):
    model = flycompile.load_model(TINY)
    mu = model.muscle("knee_flexor")
    bad = dataclasses.replace(mu, path=tuple(dataclasses.replace(p, body="upper") for p in mu.path))
    model = dataclasses.replace(model, muscles=(bad,))
    with pytest.raises(FlycompileError, match="knee_flexor.*spans no degree of freedom"):
        MjcfBackend().compile(model)


# ----------------------------------------------------------------------------- inertia


def test_inertia_triangle_violation_names_the_body(tmp_path):
    model = flycompile.load_model(TINY)
    bodies = tuple(dataclasses.replace(b, inertia=(1e-9, 1e-9, 3e-9, 0.0, 0.0, 0.0)) if b.name == "lower" else b
                   for b in model.bodies)
    model = dataclasses.replace(model, bodies=bodies)
    with pytest.raises(FlycompileError, match="body 'lower'.*triangle"):
        MjcfBackend().compile(model)
    art, path = _compile(model, tmp_path, extra={"balanceinertia": True})
    assert 'balanceinertia="true"' in art.files[art.main].decode()
    m, _ = _mj(path)
    assert np.allclose(m.body("lower").inertia, 5e-9 / 3)


def test_fullinertia_order_and_frame(tmp_path):
    """fullinertia is Ixx Iyy Izz Ixy Ixz Iyz about the COM in the body frame: MuJoCo's principal axes rebuild it."""
    I6 = (3e-9, 4e-9, 5e-9, 0.4e-9, -0.3e-9, 0.2e-9)
    model = flycompile.load_model(TINY)
    bodies = tuple(dataclasses.replace(b, inertia=I6) if b.name == "lower" else b for b in model.bodies)
    _, path = _compile(dataclasses.replace(model, bodies=bodies), tmp_path)
    m, _ = _mj(path)
    b = m.body("lower")
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, b.iquat)
    R = R.reshape(3, 3)
    Ixx, Iyy, Izz, Ixy, Ixz, Iyz = I6
    expected = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    assert np.allclose(R @ np.diag(b.inertia) @ R.T, expected, rtol=0, atol=1e-21)
    assert np.allclose(b.ipos, model.body("lower").com)


# ----------------------------------------------------------------------------- kinematics


def test_tiny_matches_numpy_kinematics(tiny):
    """Bodies, sites, tendon lengths and moment arms equal flycompile.kinematics (OpenSim's composition)."""
    model, _, path = tiny
    m, d = _mj(path)
    h = 1e-6
    e_pos = e_rot = e_len = e_ma = 0.0
    for q in _random_poses(model, N_POSES, seed=1):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        Ts = body_transforms(model, q)
        for b in model.bodies:
            e_pos = max(e_pos, np.abs(d.body(b.name).xpos - Ts[b.name][:3, 3]).max())
            e_rot = max(e_rot, np.abs(d.body(b.name).xmat.reshape(3, 3) - Ts[b.name][:3, :3]).max())
        for lm in model.landmarks:
            e_pos = max(e_pos, np.abs(d.site(lm.name).xpos - point_world(Ts, lm.body, lm.pos)).max())
        J = _ten_J(m, d)
        for k, mu in enumerate(model.muscles):
            L = path_length(Ts, mu.path)
            e_len = max(e_len, abs(d.ten_length[k] - L) / L)
            for j in range(len(q)):
                dq = np.zeros_like(q)
                dq[j] = h
                dLdq = (path_length(body_transforms(model, q + dq), mu.path)
                        - path_length(body_transforms(model, q - dq), mu.path)) / (2 * h)
                e_ma = max(e_ma, abs(J[k, j] - dLdq))
    print(f"\ntiny vs numpy FK: position {e_pos:.2g} mm, rotation {e_rot:.2g}, length {e_len:.2g} rel, "
          f"dL/dq {e_ma:.2g} mm (central differences)")
    assert e_pos < 1e-12 and e_rot < 1e-12 and e_len < 1e-12
    assert e_ma < 1e-8  # limited by the finite differences, not by the model


def test_foreleg_matches_opensim(foreleg, record_property):
    """Promise 2: MJCF and the published OpenSim model agree at >= 100 random poses within the joint ranges."""
    osim = pytest.importorskip("opensim")
    if not OSIM.is_file():
        pytest.skip(f"published OpenSim model not found at {OSIM}")
    model, _, path = foreleg
    m, d = _mj(path)
    osim.Logger.setLevelString("error")
    om = osim.Model(str(OSIM))
    state = om.initSystem()
    coords = [om.getCoordinateSet().get(n) for n in model.dof_names]
    muscles = [om.getMuscles().get(n) for n in model.muscle_names]
    bodies = [b.name for b in model.bodies]
    obodies = [om.getBodySet().get(n) for n in bodies]
    e_len = e_ma = e_pos = e_rot = 0.0
    for q in _random_poses(model, N_POSES, seed=2025):
        for c, v in zip(coords, q):
            c.setValue(state, float(v), False)
        om.realizePosition(state)
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        J = _ten_J(m, d)
        for k, mu in enumerate(muscles):
            L = mu.getLength(state)
            e_len = max(e_len, abs(d.ten_length[k] - L) / L)
            for j, c in enumerate(coords):
                # OpenSim's moment arm is -dL/dq; MuJoCo's ten_J is +dL/dq
                e_ma = max(e_ma, abs(mu.computeMomentArm(state, c) + J[k, j]))
        for name, ob in zip(bodies, obodies):
            e_pos = max(e_pos, np.abs(ob.getPositionInGround(state).to_numpy() - d.body(name).xpos).max())
            R = ob.getTransformInGround(state).R().asMat33()
            Ro = np.array([[R.get(i, j) for j in range(3)] for i in range(3)])
            e_rot = max(e_rot, np.abs(Ro - d.body(name).xmat.reshape(3, 3)).max())
    for key, val in (("max_rel_length_error", e_len), ("max_moment_arm_error_mm", e_ma),
                     ("max_body_position_error_mm", e_pos), ("max_body_rotation_error", e_rot)):
        record_property(key, float(val))
    print(f"\nforeleg vs OpenSim over {N_POSES} poses: tendon length {e_len:.2g} rel, moment arm {e_ma:.2g} mm, "
          f"body origin {e_pos:.2g} mm, body rotation {e_rot:.2g}")
    assert e_len < 1e-6
    assert e_ma < 1e-6
    assert e_pos < 1e-6
    assert e_rot < 1e-9


# ----------------------------------------------------------------------------- determinism


def test_same_spec_gives_identical_bytes(compiled):
    model, art, _ = compiled
    again = MjcfBackend().compile(flycompile.load_model(model.source))
    assert again.files == art.files


def test_golden_two_link(tiny):
    _, art, _ = tiny
    xml = art.files[art.main]
    if os.environ.get("FLYCOMPILE_REGEN_GOLDEN"):
        from flycompile.io import atomic_write_bytes

        atomic_write_bytes(GOLDEN, xml)
    assert GOLDEN.is_file(), f"missing {GOLDEN}; create it with FLYCOMPILE_REGEN_GOLDEN=1"
    assert xml == GOLDEN.read_bytes(), ("MJCF of two_link.yaml differs from tests/golden/two_link.xml; if the "
                                        "change is intended, regenerate with FLYCOMPILE_REGEN_GOLDEN=1 and review")
