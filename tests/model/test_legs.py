"""The middle and hind legs (specs/drosophila/midleg.yaml, hindleg.yaml, by make_legs.py) and the whole fly
(fly.yaml): both targets, MuJoCo/OpenSim agreement, moment-arm properties, labelled estimates, the mirror in the
fly, and replay on one leg (flycompile.model.legs, the replay experiment's `leg`)."""

from __future__ import annotations

import re

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import flycompile  # noqa: E402
from flycompile import FlycompileError, load_spec  # noqa: E402
from flycompile.model.kinematics import body_transforms, pose_matrix  # noqa: E402
from flycompile.model.legs import leg_roots, select_leg  # noqa: E402
from flycompile.plugins import CompileOptions  # noqa: E402
from flycompile.sim.momentarm import (
    MujocoMomentArms,
    OpenSimMomentArms,
    antagonist_pairs,
    antagonist_violations,
    declared_actions,
    finite_difference_moment_arms,
    numpy_lengths,
    sign_violations,
)
from flycompile.spec.language import Quantity  # noqa: E402
from _data import generator  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SPECS = ROOT / "specs" / "drosophila"
LEGS = {"LM": SPECS / "midleg.yaml", "LH": SPECS / "hindleg.yaml"}
FLY = SPECS / "fly.yaml"
WALKING = ROOT / "data" / "motions" / "walking.npz"
N_MTU = {"LM": 15, "LH": 15}  # the foreleg's 15, all transferred (make_legs.py HOMOLOGUES)
#: the foreleg's DoFs a leg does not have (make_legs.py LOCKED: the hind leg's CTr is a 1-DoF hinge)
NOT_DOFS = {"LM": (), "LH": ("Trochanter_yaw", "Trochanter_roll")}
FAST = CompileOptions(extra=dict(lengthrange_samples=64, lengthrange_starts=1))  # geometry is all we need here
TOL_LEN_REL = 1e-9  # measured ~4e-15 (MuJoCo vs OpenSim, 100 random poses)
TOL_ARM_MM = 1e-9  # measured ~2e-15 mm against moment arms of up to 0.11 mm


@pytest.fixture(scope="module")
def models():
    return {leg: flycompile.load_model(p) for leg, p in LEGS.items()}


@pytest.fixture(scope="module")
def fly():
    return flycompile.load_model(FLY)


@pytest.fixture(scope="module")
def mj(models):
    return {leg: MujocoMomentArms(m, options=FAST) for leg, m in models.items()}


@pytest.fixture(scope="module")
def osm(models, tmp_path_factory):
    pytest.importorskip("opensim")
    out = {}
    for leg, m in models.items():
        path = flycompile.compile_model(m, "osim").write(tmp_path_factory.mktemp(leg))[0]
        out[leg] = OpenSimMomentArms(path, dofs=m.dof_names, muscles=m.muscle_names)
    return out


def random_poses(model, n, seed=0):
    lo, hi = model.q_range().T
    return lo + (hi - lo) * np.random.default_rng(seed).random((n, len(lo)))


# ----------------------------------------------------------------------------- structure and labelled estimates


@pytest.mark.parametrize("leg", LEGS)
def test_leg_has_the_forelegs_dofs_and_its_homologue_muscles(models, leg):
    m, fore = models[leg], flycompile.load_model(SPECS / "foreleg.yaml")
    kept = [f for f in fore.dofs if not f.name.endswith(tuple(NOT_DOFS[leg]))]
    assert len(kept) == 7 - len(NOT_DOFS[leg])
    assert m.dof_names == tuple(f.name.replace("LF", leg) for f in kept)
    for d, f in zip(m.dofs, kept):
        assert d.axis == f.axis and d.range[0] < d.default < d.range[1]
    assert len(m.muscles) == N_MTU[leg]
    assert [lm.name for lm in m.landmarks] == ["ThC", "CTr", "FTi", "TiTa", "Claw"]
    # every muscle is the homologue of a foreleg muscle (same name with LF -> leg), in the same group
    for mu in m.muscles:
        h = fore.muscle(mu.name.replace(leg, "LF"))
        assert mu.group == h.group and mu.max_isometric_force == h.max_isometric_force
        assert [a.role for a in mu.actions] == [a.role for a in h.actions]
    # each main DoF has an antagonist pair
    paired = {dof for _, _, dof in antagonist_pairs(m)}
    assert {f"joint_{leg}Coxa_pitch", f"joint_{leg}Trochanter_pitch", f"joint_{leg}Tibia_pitch"} <= paired


@pytest.mark.parametrize("leg", LEGS)
def test_every_estimate_is_labelled(leg):
    spec = load_spec(LEGS[leg]).spec
    for mu in spec.muscles:
        assert mu.provenance.kind == "estimated" and "homology" in mu.provenance.source, mu.name
        for key in ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "max_contraction_velocity",
                    "activation_time_constant", "deactivation_time_constant", "fiber_damping"):
            v = getattr(mu, key)
            assert isinstance(v, Quantity) and v.provenance == "estimated" and v.source, (mu.name, key)
    for j in spec.joints:
        assert j.provenance is not None, j.name
        for d in j.dofs:
            assert d.provenance.kind == "estimated" and d.provenance.source, d.name
            for key in ("stiffness", "damping", "armature"):
                v = getattr(d, key)
                assert isinstance(v, Quantity) and v.provenance == "estimated", (d.name, key)
    text = LEGS[leg].read_text()
    assert "ESTIMATE" in text and "Which homologues" in text


# ----------------------------------------------------------------------------- both targets, and agreement


@pytest.mark.parametrize("path", [*LEGS.values(), FLY], ids=lambda p: p.stem)
def test_compiles_to_both_targets(path, tmp_path):
    m = flycompile.load_model(path)
    xml = flycompile.compile_model(m, "mjcf", FAST).write(tmp_path / "mjcf")[0]
    mm = mujoco.MjModel.from_xml_path(str(xml))
    assert mm.njnt == len(m.dofs) and mm.ntendon == len(m.muscles) and mm.nu == len(m.muscles)
    osim = flycompile.compile_model(m, "osim").write(tmp_path / "osim")[0]
    assert osim.is_file() and all((osim.parent / "meshes" / Path(b.meshes[0].file).name).is_file()
                                  for b in m.bodies if b.meshes)
    opensim = pytest.importorskip("opensim")
    om = opensim.Model(str(osim))
    om.initSystem()
    assert om.getCoordinateSet().getSize() == len(m.dofs) and om.getMuscles().getSize() == len(m.muscles)


@pytest.mark.parametrize("leg", LEGS)
def test_mujoco_and_opensim_agree(models, mj, osm, leg):
    m = models[leg]
    Q = random_poses(m, 30)
    L_mj, R_mj = mj[leg].evaluate(Q)
    L_os, R_os = osm[leg].evaluate(Q)
    assert np.max(np.abs(L_mj / L_os - 1)) < TOL_LEN_REL
    assert np.max(np.abs(R_mj - R_os)) < TOL_ARM_MM
    # and both are -dL/dq of the engine-free lengths
    np.testing.assert_allclose(L_mj, numpy_lengths(m, Q), rtol=1e-12)
    np.testing.assert_allclose(R_mj, finite_difference_moment_arms(lambda x: numpy_lengths(m, x), Q), atol=1e-8)


def test_fly_mujoco_and_opensim_agree(fly, tmp_path):
    pytest.importorskip("opensim")
    Q = random_poses(fly, 3)
    path = flycompile.compile_model(fly, "osim").write(tmp_path)[0]
    L_os, R_os = OpenSimMomentArms(path, dofs=fly.dof_names, muscles=fly.muscle_names).evaluate(Q)
    L_mj, R_mj = MujocoMomentArms(fly, options=FAST).evaluate(Q)
    assert np.max(np.abs(L_mj / L_os - 1)) < TOL_LEN_REL
    assert np.max(np.abs(R_mj - R_os)) < TOL_ARM_MM


# ----------------------------------------------------------------------------- moment-arm properties


def _engines(request, leg):
    out = [("mujoco", request.getfixturevalue("mj")[leg].moment_arms)]
    try:
        out.append(("opensim", request.getfixturevalue("osm")[leg].moment_arms))
    except pytest.skip.Exception:
        pass
    return out


@pytest.mark.parametrize("leg", LEGS)
def test_declared_actions_hold_at_the_default_pose(models, request, leg):
    m = models[leg]
    acts = declared_actions(m)
    assert len(acts) >= len(m.muscles)
    for engine, fn in _engines(request, leg):
        v = sign_violations(m, fn, m.default_q()[None])
        assert not v, f"{engine}: " + "; ".join(map(str, v))


@pytest.mark.parametrize("leg", LEGS)
def test_antagonists_are_opposite_at_the_default_pose(models, request, leg):
    m = models[leg]
    assert antagonist_pairs(m)
    for engine, fn in _engines(request, leg):
        v = antagonist_violations(m, fn, m.default_q()[None])
        assert not v, f"{engine}: {v}"


@pytest.mark.parametrize("leg", LEGS)
def test_the_specs_range_claims_are_true(models, mj, leg):
    """make_legs.py writes, per action, whether its sign holds over the DoF's range (others at the default pose) or
    FLIPS; MuJoCo (an engine the generator did not use) must agree with every claim, both ways."""
    m = models[leg]
    claims = {"holds": 0, "flips": 0}
    for mus, dof, s in declared_actions(m):
        j = m.dof_names.index(dof)
        q = np.tile(m.default_q(), (201, 1))
        q[:, j] = np.linspace(*m.dofs[j].range, 201)
        v = sign_violations(m, mj[leg].moment_arms, q, actions=[(mus, dof, s)])
        flips = f"the sign FLIPS over the {dof} range" in m.muscle(mus).provenance.source
        claims["flips" if flips else "holds"] += 1
        assert bool(v) == flips, f"{mus} about {dof}: spec says {'flips' if flips else 'holds'}, MuJoCo finds " \
                                 f"{len(v)} of 201 poses with the wrong sign"
    assert claims["holds"] > claims["flips"]


def test_a_misplaced_insertion_is_caught(models, mj, tmp_path):
    """The default-pose property must be able to fail: the LM tibia flexor's insertion rotated by pi about the FTi
    axis (spec `extends` midleg.yaml) turns it into an extensor."""
    m = models["LM"]
    name = "LMTibia_flex_93434"
    mu = m.muscle(name)
    joint = m.joint_of(mu.path[-1].body)
    CF = pose_matrix(joint.child_frame)
    c, u = CF[:3, 3], CF[:3, :3] @ np.asarray(joint.dofs[0].axis)
    d = np.asarray(mu.path[-1].pos) - c
    new = c + 2 * (d @ u) * u - d
    path = [{"name": p.name, "body": p.body, "pos": [float(x) for x in p.pos]} for p in mu.path]
    path[-1]["pos"] = [float(x) for x in new]
    spec = tmp_path / "mutant.yaml"
    spec.write_text(json.dumps({"extends": str(LEGS["LM"]), "name": "mutant", "muscles": [{"name": name, "path": path}]}))
    mutant = flycompile.load_model(spec)
    assert not sign_violations(m, mj["LM"].moment_arms, m.default_q()[None])
    v = sign_violations(mutant, MujocoMomentArms(mutant, options=FAST).moment_arms, mutant.default_q()[None])
    assert [x.muscle for x in v] == [name]


# ----------------------------------------------------------------------------- a muscle for every DoF (issue 18)


@pytest.mark.parametrize("leg", LEGS)
def test_every_dof_is_driven_both_ways_or_has_its_stated_reason(models, mj, leg):
    """On the recorded walking poses of the leg and its right partner, each DoF is driven both ways (an MTU with a
    moment arm above the threshold of each sign) on at least leg_coverage.COVERED_SHARE of the frames, or the spec
    says which share and why, in its description and in the DoF's comment.  Moment arms from MuJoCo: not the numpy
    lengths the generator used."""
    lc = generator("leg_coverage")
    m = models[leg]
    cov = lc.coverage(m, leg, arms=mj[leg].moment_arms)
    assert cov.sides == (leg, "R" + leg[1:]) and cov.n_frames > 100
    desc, text = load_spec(LEGS[leg]).spec.description, LEGS[leg].read_text()
    for d, share in zip(cov.dofs, cov.both):
        key = d.split("_", 1)[1][2:]
        said = f"{key} driven both ways on only {100 * share:.0f} % of the recorded frames"
        if share >= lc.COVERED_SHARE:
            assert f"{key} driven both ways on only" not in desc, d
        else:
            assert said in desc, (d, share)
            assert f"driven both ways on {100 * share:.0f} % of {cov.n_frames} recorded walking frames" in text, d
            assert "NOT DRIVEN BOTH WAYS everywhere" in text
    # the claims of the spec's description about every DoF's share (the numpy engine's) hold on MuJoCo's arms
    for d, share in zip(cov.dofs, cov.both):
        assert f"{d.split('_', 1)[1][2:]} {100 * share:.0f} %" in desc, d


def test_the_coverage_measure_can_fail(models):
    """Without its CTr muscles the middle leg's CTr DoFs are driven both ways on no frame."""
    lc = generator("leg_coverage")
    m = models["LM"]
    keep = [mu for mu in m.muscles if mu.group != "CTr"]
    part = replace(m, muscles=tuple(keep))
    cov = lc.coverage(part, "LM", every=25)
    both = dict(zip(cov.dofs, cov.both))
    assert both["joint_LMTrochanter_pitch"] == 0.0 and both["joint_LMTibia_pitch"] > 0.9
    assert not cov.covered("joint_LMTrochanter_pitch")


def test_leg_specs_are_what_make_legs_produces(tmp_path):
    """The committed midleg.yaml, hindleg.yaml and fly.yaml are the generator's output (deterministic)."""
    import shutil

    mod = generator("make_legs")
    shutil.copytree(SPECS / "meshes", tmp_path / "meshes")  # the foreleg's Thorax mesh, which the generator reads
    assert mod.main(["--outdir", str(tmp_path)]) == 0
    for name in ("midleg.yaml", "hindleg.yaml", "fly.yaml"):
        assert (tmp_path / name).read_text() == (SPECS / name).read_text(), \
            f"specs/drosophila/{name} is stale: rerun python -m specs.drosophila.generators.make_legs"


def test_the_lock_costs_the_specs_state_are_scripts_leg_dofs_measurement():
    """make_legs.LOCK_COST_UM (written into hindleg.yaml's description) is results/leg_dofs/leg_dofs.json rounded:
    the worst keypoint residual (median, p95 um) with the 3-DoF CTr and with the CTr yaw and roll held at 0."""
    mod = generator("make_legs")
    rec = json.loads((SPECS.parents[1] / "results" / "leg_dofs" / "leg_dofs.json").read_text())["legs"]
    for leg, sides in mod.LOCK_COST_UM.items():
        for side, (free, hinge) in sides.items():
            got = [tuple(round(x) for x in rec[leg][way]["residual_um"][side]["worst"])
                   for way in ("3-DoF CTr", "CTr yaw and roll held at 0")]
            assert got == [tuple(free), tuple(hinge)], (leg, side, got)
    assert set(mod.LOCKED) <= set(mod.LOCK_COST_UM)  # every lock has its measured cost


# ----------------------------------------------------------------------------- the fly


def test_fly_is_composed_not_copied_and_reproducible():
    text = FLY.read_text()
    assert "include:" in text and "bodies:" not in text and "muscles:" not in text
    from _data import generator

    mod = generator("make_legs")
    assert text == mod.fly_text(), "fly.yaml differs from make_legs.py's: rerun python -m specs.drosophila.generators.make_legs"
    fitted = SPECS / "fly_fitted.yaml"  # the fitted legs composed the same way
    assert fitted.read_text() == mod.fly_text(mod.FITTED)
    text = fitted.read_text()
    assert "include:" in text and "bodies:" not in text and all(f in text for f in mod.FITTED.values())


@pytest.mark.parametrize("name", ["fly.yaml", "fly_fitted.yaml"])
def test_the_fly_description_counts_its_own_dofs(name):
    """The DoF count in fly.yaml's and fly_fitted.yaml's descriptions is that of the composed model (a fitted leg's
    spec restates its joints, so it can have DoFs its generated spec no longer has)."""
    m = flycompile.load_model(SPECS / name)
    said = re.search(r"six legs on the thorax \((\d+) DoFs", m.description)
    assert said and int(said.group(1)) == len(m.dofs), (said and said.group(1), len(m.dofs))


def test_fly_has_six_legs(fly):
    assert leg_roots(fly) == [f"{s}{p}Coxa" for s in "LR" for p in "FMH"]
    assert len(fly.dofs) == 2 * (7 + 7 - len(NOT_DOFS["LM"]) + 7 - len(NOT_DOFS["LH"])) == 38 and len(fly.muscles) == 2 * (15 + N_MTU["LM"] + N_MTU["LH"])
    assert [b.name for b in fly.bodies].count("Thorax") == 1


@pytest.mark.parametrize("leg,spec", [("LF", SPECS / "foreleg.yaml"), *LEGS.items()])
def test_the_flys_left_legs_are_the_leg_specs(fly, leg, spec):
    part, alone = select_leg(fly, leg), flycompile.load_model(spec)
    assert part.bodies == alone.bodies and part.muscles == alone.muscles
    assert part.dofs == tuple(replace(d, joint=f"{leg}_{d.joint}") for d in alone.dofs)
    assert [(j.parent, j.child, j.parent_frame, j.child_frame) for j in part.joints] == \
        [(j.parent, j.child, j.parent_frame, j.child_frame) for j in alone.joints]
    assert [j.name for j in part.joints if j.dofs] == [f"{leg}_{j.name}" for j in alone.joints if j.dofs]
    assert [(lm.body, lm.pos) for lm in part.landmarks] == [(lm.body, lm.pos) for lm in alone.landmarks]
    assert [lm.name for lm in part.landmarks] == [f"{leg}_{lm.name}" for lm in alone.landmarks]


def test_right_legs_are_the_mirror_images_of_the_left(fly):
    """Same angles on the left and right legs: every right body frame is the left one reflected through the
    thorax's sagittal (xz) plane, and lengths and moment arms are equal (MuJoCo)."""
    rng = np.random.default_rng(3)
    lo, hi = fly.q_range().T
    left = [i for i, d in enumerate(fly.dof_names) if d.startswith("joint_L")]
    right = [fly.dof_names.index(fly.dof_names[i].replace("joint_L", "joint_R", 1)) for i in left]
    Q = np.empty((4, len(lo)))
    for k in range(len(Q)):
        a = lo[left] + (hi[left] - lo[left]) * rng.random(len(left))
        Q[k, left], Q[k, right] = a, a
    M = np.diag([1.0, -1.0, 1.0, 1.0])
    for q in Q:
        T = body_transforms(fly, q)
        th = T["Thorax"]
        reflect = th @ M @ np.linalg.inv(th)
        for b in fly.bodies:
            if b.name.startswith("L"):
                np.testing.assert_allclose(reflect @ T[b.name] @ M, T["R" + b.name[1:]], atol=1e-9)
    L, R = MujocoMomentArms(fly, options=FAST).evaluate(Q)
    lm = [i for i, n in enumerate(fly.muscle_names) if n.startswith("L")]
    rm = [fly.muscle_names.index("R" + fly.muscle_names[i][1:]) for i in lm]
    np.testing.assert_allclose(L[:, rm], L[:, lm], rtol=1e-12)
    np.testing.assert_allclose(R[:, rm][:, :, right], R[:, lm][:, :, left], atol=1e-12)
    assert np.abs(R[:, lm][:, :, left]).max() > 0.01  # non-trivial


# ----------------------------------------------------------------------------- replay on one leg


def test_select_leg_errors_name_the_legs(fly):
    with pytest.raises(FlycompileError, match="Its legs start at: LFCoxa, LMCoxa, LHCoxa, RFCoxa"):
        select_leg(fly, "LX")
    lm = select_leg(fly, "LM")
    assert [b.name for b in lm.bodies][0] == "Thorax" and lm.dof_names[0] == "joint_LMCoxa_yaw"
    assert len(lm.dofs) == 7 and len(lm.muscles) == N_MTU["LM"] and len(lm.landmarks) == 5


def test_replay_of_a_one_leg_motion_on_the_fly_says_to_choose_a_leg(fly, tmp_path):
    if not WALKING.is_file():
        pytest.skip(f"no reference motion {WALKING}")
    from flycompile.experiments.replay import Replay

    with pytest.raises(FlycompileError, match="has 6 legs .*set leg=<prefix>"):
        Replay().run(fly, config={"motion": str(WALKING), "plots": False, "progress": False}, outdir=tmp_path)


def test_replay_one_leg_of_the_fly(fly, tmp_path):
    from flycompile.experiments.replay import Replay
    from flycompile.motion.core import smooth_motion
    from flycompile.motion.formats import save_motion

    lm = select_leg(fly, "LM")
    t = np.arange(0, 0.05, 0.002)
    lo, hi = lm.q_range().T
    amp = 0.15 * (hi - lo) * np.array([0.5, 1, 0.3, 0, 1, 0.3, 1])
    q = lm.default_q() + amp * np.sin(2 * np.pi * 20 * t)[:, None]
    save_motion(smooth_motion(t, q, dof_names=lm.dof_names, source="test: sinusoids about the default pose"),
                tmp_path / "lm.npz")
    res = Replay().run(fly, config={"motion": str(tmp_path / "lm.npz"), "leg": "LM", "reserves": 1.0,
                                    "plots": False, "progress": False}, outdir=tmp_path / "out")
    s = res.summary
    assert s["leg"]["dofs"] == list(lm.dof_names) and s["leg"]["muscles"] == list(lm.muscle_names)
    fd = s["forward_dynamics"]
    assert fd["instability"] is None and fd["simulated_frames"] == len(t)
    header = (tmp_path / "out" / "activations.csv").read_text().splitlines()[0].split(",")
    assert header[1:] == list(lm.muscle_names)
    for d in ("joint_LMCoxa_pitch", "joint_LMTrochanter_pitch", "joint_LMTibia_pitch"):
        assert fd["tracking"][d]["r2"] > 0.9, (d, fd["tracking"][d])


def test_replay_on_a_mirrored_leg_equals_the_original(fly, tmp_path):
    """The left-foreleg walking clip on the fly's RF leg (motion_leg LF -> RF) gives the foreleg's own replay:
    the mirror keeps every length, moment arm and joint torque (gravity lies in the sagittal plane; the .osim's
    thorax rotation, -1.57 rad rather than -pi/2, tilts it by 0.8 mrad)."""
    if not WALKING.is_file():
        pytest.skip(f"no reference motion {WALKING}")
    from flycompile.experiments.replay import Replay

    cfg = {"motion": str(WALKING), "frames": [0, 30], "reserves": 1.0, "plots": False, "progress": False}
    Replay().run(fly, config=dict(cfg, leg="RF", motion_leg="LF"), outdir=tmp_path / "RF")
    Replay().run(flycompile.load_model(SPECS / "foreleg.yaml"), config=cfg, outdir=tmp_path / "LF")
    a, b = (np.loadtxt(tmp_path / x / "activations.csv", delimiter=",", skiprows=1) for x in ("RF", "LF"))
    assert a.shape == b.shape == (30, 16)
    assert np.abs(a - b).max() < 1e-3
    qa, qb = (np.loadtxt(tmp_path / x / "angles.csv", delimiter=",", skiprows=1) for x in ("RF", "LF"))
    assert np.abs(qa - qb).max() < 1e-4


# ----------------------------------------------------------------------------- the fitted legs (issue 18)
FITTED = {"LM": SPECS / "midleg_fitted.yaml", "LH": SPECS / "hindleg_fitted.yaml"}


@pytest.mark.parametrize("leg", ["LM", "LH"])
def test_a_fitted_leg_is_its_spec_with_fitted_muscles_inside_the_fits_ranges(models, leg):
    """The committed fitted specs are the fit's output on their spec: the same bodies, joint axes and muscle paths'
    bodies; every muscle's parameters inside the fit's ranges of the spec's (flycompile.fit.params.Ranges), labelled
    fitted; the description says what the fit does not cover (it names its held-out figures' README)."""
    from flycompile.fit.params import Ranges

    base, fit = models[leg], flycompile.load_model(FITTED[leg])
    assert fit.bodies == base.bodies and [m.name for m in fit.muscles] == [m.name for m in base.muscles]
    # the fit restates the armature it ran with under joints: the DoFs and their ranges must stay the spec's
    assert fit.dof_names == base.dof_names and [d.range for d in fit.dofs] == [d.range for d in base.dofs]
    r = Ranges()
    by_name = {m.name: m for m in base.muscles}
    for m in fit.muscles:
        b = by_name[m.name]
        for attr, (lo, hi) in (("max_isometric_force", r.force), ("optimal_fiber_length", r.fiber),
                               ("tendon_slack_length", r.slack), ("max_contraction_velocity", r.velocity)):
            ratio = getattr(m, attr) / getattr(b, attr)
            if attr in ("optimal_fiber_length", "tendon_slack_length"):
                lo = 0.0  # the two lengths are also capped at length_cap x the shortest MTU length (fit.params)
            assert lo - 1e-9 <= ratio <= hi + 1e-9, (m.name, attr, ratio)
        assert m.provenance is not None and m.provenance.kind == "fitted"
        assert [p.body for p in m.path] == [p.body for p in b.path]
    assert any(getattr(m, "max_isometric_force") != by_name[m.name].max_isometric_force for m in fit.muscles)
    text = FITTED[leg].read_text()
    assert "FITTED" in fit.description and "NOT YET GOOD FOR" in fit.description
    named = re.search(r"results/(fit_%s\w*)/README\.md" % FITTED[leg].stem.replace("_fitted", ""), fit.description)
    assert named and (SPECS.parents[1] / "results" / named.group(1) / "README.md").is_file()
    assert "extends: " + LEGS[leg].name in text
