"""Tests of the `momentarms` experiment (flycompile/experiments/momentarms.py) and the engine-level
moment-arm functions (flycompile/momentarm.py): MuJoCo ten_J (sparse in mujoco 4, sign flipped) against
numpy finite differences, OpenSim on the compiled .osim and on the paper's own .osim, the spanned-DoF
topology, the experiment's files, determinism, configuration errors and the sign table on the foreleg.

The OpenSim parts are skipped when ``opensim`` is not installed; the foreleg parts while the bundled
spec is absent (FLYCOMPILE_TEST_FORELEG may point at another one).
"""

from __future__ import annotations

import csv
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

import flycompile  # noqa: E402
from flycompile.errors import FlycompileError  # noqa: E402
from flycompile.experiments.momentarms import MomentArms, literature_check, literature_roles  # noqa: E402
from flycompile.plugins import CompileOptions  # noqa: E402
from flycompile.sim.momentarm import (
    MujocoMomentArms,
    OpenSimMomentArms,
    antagonist_pairs,
    declared_actions,
    finite_difference_moment_arms,
    numpy_lengths,
    span_matrix,
    spanned_dofs,
)

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "specs" / "tiny" / "two_link.yaml"
FORELEG = Path(os.environ.get("FLYCOMPILE_TEST_FORELEG", ROOT / "specs" / "drosophila" / "foreleg.yaml"))
from _data import PAPER_OSIM  # noqa: E402

needs_foreleg = pytest.mark.skipif(not FORELEG.is_file(), reason=f"bundled foreleg spec not found ({FORELEG})")
FAST = CompileOptions(extra=dict(lengthrange_samples=64, lengthrange_starts=1))  # geometry is unaffected

CSV_COLUMNS = ["protocol", "dof", "angle", "muscle", "moment_arm_mujoco", "moment_arm_opensim"]


def has_opensim() -> bool:
    try:
        import opensim  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(scope="module")
def tiny():
    return flycompile.load_model(TINY)


@pytest.fixture(scope="module")
def foreleg():
    if not FORELEG.is_file():
        pytest.skip(f"bundled foreleg spec not found ({FORELEG})")
    return flycompile.load_model(FORELEG)


# ----------------------------------------------------------------------------- engine level


def test_spanned_dofs_follow_the_tree(tiny):
    assert spanned_dofs(tiny, "hip_flexor") == ("hip_pitch", "hip_roll")
    assert spanned_dofs(tiny, "hip_extensor") == ("hip_pitch", "hip_roll")  # the middle point is on the base
    assert spanned_dofs(tiny, "knee_flexor") == ("knee_pitch",)
    assert span_matrix(tiny).tolist() == [[True, True, False], [True, True, False], [False, False, True]]


def test_mujoco_moment_arms_are_minus_dL_dq(tiny):
    mj = MujocoMomentArms(tiny)
    rng = np.random.default_rng(3)
    lo, hi = tiny.q_range().T
    q = lo + (hi - lo) * rng.random((25, len(lo)))
    L, R = mj.evaluate(q)
    assert R.shape == (25, 3, 3)
    np.testing.assert_allclose(L, numpy_lengths(tiny, q), rtol=0, atol=1e-12)
    R_fd = finite_difference_moment_arms(lambda x: numpy_lengths(tiny, x), q)
    np.testing.assert_allclose(R, R_fd, rtol=0, atol=1e-8)
    # sign convention: each declared action's sign (the tiny spec states them "checked on the model (-dL/dq)")
    for mus, dof, sgn in declared_actions(tiny):
        r = R[:, tiny.muscle_names.index(mus), tiny.dof_names.index(dof)]
        assert np.all(sgn * r > 0), (mus, dof)
    assert np.all(np.abs(R[:, ~span_matrix(tiny)]) < 1e-15)


def test_mujoco_dense_and_sparse_ten_J_agree(tiny):
    mj = MujocoMomentArms(tiny)
    q = tiny.default_q()[None]
    R_sparse = mj.moment_arms(q)
    assert mj._sparse, "mujoco 4 stores ten_J sparse (ten_J_rownnz/rowadr/colind)"
    import mujoco

    mj._forward(q[0])
    dense = np.zeros((mj.m.ntendon, mj.m.nv))
    mujoco.mju_sparse2dense(dense, mj.d.ten_J, mj.m.ten_J_rownnz, mj.m.ten_J_rowadr, mj.m.ten_J_colind)
    # independent route: a tendon's dL/dq from mj_jac-free finite differences of ten_length
    R_fd = finite_difference_moment_arms(mj.lengths, q)
    np.testing.assert_allclose(R_sparse, R_fd, rtol=0, atol=1e-8)
    np.testing.assert_allclose(-dense, R_sparse[0], rtol=0, atol=0)


def test_unknown_names_are_reported(tiny):
    with pytest.raises(FlycompileError, match="muscle"):
        MujocoMomentArms(tiny, muscles=["hip_flexr"])
    with pytest.raises(FlycompileError, match=r"shape \(n_pose, 3\)"):
        MujocoMomentArms(tiny).evaluate(np.zeros((2, 4)))


def test_declared_actions_and_antagonists(tiny):
    acts = declared_actions(tiny)
    assert acts == [(m.name, a.dof, a.direction) for m in tiny.muscles for a in m.actions]
    assert {a[0] for a in acts} == {"hip_flexor", "hip_extensor", "knee_flexor"}
    (a, b, dof), = antagonist_pairs(tiny)  # hip flexor vs hip extensor
    assert dof == "hip_pitch" and {a, b} == {"hip_flexor", "hip_extensor"}
    assert dict((m, s) for m, d, s in acts if d == "hip_pitch")[a] == 1  # the positive one first


@pytest.mark.skipif(not has_opensim(), reason="opensim not installed")
def test_opensim_on_the_compiled_osim_matches_mujoco(tiny, tmp_path):
    path = flycompile.compile_model(tiny, "osim").write(tmp_path)[0]
    rng = np.random.default_rng(5)
    lo, hi = tiny.q_range().T
    q = lo + (hi - lo) * rng.random((10, len(lo)))
    L_os, R_os = OpenSimMomentArms(path, dofs=tiny.dof_names, muscles=tiny.muscle_names).evaluate(q)
    L_mj, R_mj = MujocoMomentArms(tiny).evaluate(q)
    np.testing.assert_allclose(L_os, L_mj, rtol=0, atol=1e-12)
    np.testing.assert_allclose(R_os, R_mj, rtol=0, atol=1e-10)
    # `about` computes only the named coordinates
    _, R1 = OpenSimMomentArms(path, dofs=tiny.dof_names, muscles=tiny.muscle_names).evaluate(
        q[:2], about=[["knee_pitch"], ["hip_roll"]])
    assert np.isnan(R1[0, :, :2]).all() and np.isfinite(R1[0, :, 2]).all()
    assert np.isfinite(R1[1, :, 1]).all() and np.isnan(R1[1, :, [0, 2]]).all()


@needs_foreleg
@pytest.mark.skipif(not (has_opensim() and PAPER_OSIM.is_file()), reason="opensim or the paper's .osim missing")
def test_foreleg_mujoco_matches_the_papers_own_osim(foreleg):
    """Whole chain (paper .osim → spec → Model → MJCF → MuJoCo) against OpenSim on the published file itself."""
    rng = np.random.default_rng(11)
    lo, hi = foreleg.q_range().T
    q = lo + (hi - lo) * rng.random((30, len(lo)))
    L_os, R_os = OpenSimMomentArms(PAPER_OSIM, dofs=foreleg.dof_names, muscles=foreleg.muscle_names).evaluate(q)
    L_mj, R_mj = MujocoMomentArms(foreleg, options=FAST).evaluate(q)
    np.testing.assert_allclose(L_mj, L_os, rtol=0, atol=1e-9)
    np.testing.assert_allclose(R_mj, R_os, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- config


def test_config_defaults_and_parsing():
    cfg = MomentArms().config(None)
    assert cfg.points == 41 and cfg.protocols == ("mid", "default") and cfg.include_opensim == "auto"
    cfg = MomentArms().config({"protocols": "default,mid,default", "include_opensim": "false", "points": 5})
    assert cfg.protocols == ("default", "mid") and cfg.include_opensim is False
    assert MomentArms().config({"include_opensim": True}).include_opensim is True


@pytest.mark.parametrize("values, message", [
    ({"protocol": ["mid"]}, "unknown setting 'protocol'. Valid settings: points, protocols"),
    ({"include_opensim": "maybe"}, "must be auto, true or false"),
    ({"points": 2}, "points"),
    ({"protocols": ["sideways"]}, "protocols"),
])
def test_config_errors_name_the_setting(values, message):
    with pytest.raises(FlycompileError, match=message):
        MomentArms().config(values)


def test_include_opensim_true_without_opensim_is_an_error(tiny, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "opensim", None)  # `import opensim` raises ImportError
    with pytest.raises(FlycompileError, match="include_opensim=true but opensim is not installed"):
        MomentArms().run(tiny, config={"include_opensim": True, "points": 3}, outdir=tmp_path)
    res = MomentArms().run(tiny, config={"points": 3, "plot": False}, outdir=tmp_path / "auto")
    assert res.summary["engines"]["opensim"] == "skipped: opensim is not installed"
    assert res.summary["max_abs_diff_mujoco_opensim_mm"] is None
    rows = list(csv.DictReader((tmp_path / "auto" / "moment_arms.csv").open()))
    assert rows and all(r["moment_arm_opensim"] == "" for r in rows)


# ----------------------------------------------------------------------------- the experiment


def _read_csv(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_experiment_files_and_numbers_tiny(tiny, tmp_path):
    cfg = {"points": 7, "include_opensim": "auto"}
    MomentArms().run(tiny, config=cfg, outdir=tmp_path / "a")
    out = tmp_path / "a"
    for name in ("moment_arms.csv", "summary.csv", "sign_table.csv", "summary.md", "summary.json",
                 "moment_arms_mid.png", "moment_arms_default.png", "model/two_link.xml", "model/two_link.osim"):
        assert (out / name).is_file(), name
    rows = _read_csv(out / "moment_arms.csv")
    assert list(rows[0]) == CSV_COLUMNS
    # every protocol x DoF x angle x muscle, in a stable order
    assert len(rows) == 2 * 3 * 7 * 3
    assert [r["protocol"] for r in rows[:1]] == ["mid"] and rows[-1]["protocol"] == "default"
    mid = [r for r in rows if r["protocol"] == "mid" and r["dof"] == "knee_pitch" and r["muscle"] == "knee_flexor"]
    assert [float(r["angle"]) for r in mid] == pytest.approx(np.linspace(0, np.radians(150), 7).tolist(), abs=1e-12)
    knee_sign = next(sg for m, d, sg in declared_actions(tiny) if m == "knee_flexor")
    assert all(knee_sign * float(r["moment_arm_mujoco"]) > 0 for r in mid)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["experiment"] == "momentarms" and summary["results"]["points_per_sweep"] == 7
    if has_opensim():
        diff = max(abs(float(r["moment_arm_mujoco"]) - float(r["moment_arm_opensim"])) for r in rows)
        assert diff < 1e-10
        assert summary["results"]["max_abs_diff_mujoco_opensim_mm"] == pytest.approx(diff, abs=1e-18)
    table = _read_csv(out / "sign_table.csv")
    assert [(t["muscle"], t["dof"], t["verdict"]) for t in table] == [
        ("hip_flexor", "hip_pitch", "matches"), ("hip_extensor", "hip_pitch", "matches"),
        ("knee_flexor", "knee_pitch", "matches")]
    stats = _read_csv(out / "summary.csv")
    assert {(s["dof"], s["muscle"]) for s in stats} == {
        ("hip_pitch", "hip_flexor"), ("hip_roll", "hip_flexor"), ("hip_pitch", "hip_extensor"),
        ("hip_roll", "hip_extensor"), ("knee_pitch", "knee_flexor")}
    md = (out / "summary.md").read_text()
    assert "## Sign table" in md and "## Antagonist pairs" in md
    (a, b, dof), = antagonist_pairs(tiny)
    assert f"| {a} | {b} | {dof} | 100 % | 100 % |" in md
    assert (out / "moment_arms_mid.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # determinism: the same Model gives byte-identical files
    MomentArms().run(tiny, config=cfg, outdir=tmp_path / "b")
    for name in ("moment_arms.csv", "summary.csv", "sign_table.csv", "summary.md", "moment_arms_mid.png",
                 "model/two_link.xml", "model/two_link.osim"):
        assert (out / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_literature_check_rules(foreleg):
    ok = literature_check(foreleg, "LFC_tergopleural_promotor_a", "joint_LFCoxa_pitch", -1, "promotion")
    assert ok["role_agrees_literature"] == "yes" and ok["direction_naming_agrees"] == "yes"
    assert ok["direction_named"] == "promotion"  # negative of 'remotion'
    wrong_dir = literature_check(foreleg, "LFC_tergopleural_promotor_a", "joint_LFCoxa_pitch", +1, "promotion")
    assert wrong_dir["direction_naming_agrees"] == "no"
    wrong_role = literature_check(foreleg, "LFTibia_flex_93434", "joint_LFTibia_pitch", +1, "tibia extension")
    assert wrong_role["role_agrees_literature"] == "no"
    unknown = literature_check(foreleg, "not_in_readme", "joint_LFTibia_pitch", +1, "flexion")
    assert unknown["role_agrees_literature"] == "n/a"


def test_literature_roles_are_species_data_beside_the_spec(tmp_path):
    """Any species: a data/literature_roles.yaml beside a spec gives its muscles literature roles (no names in code);
    a malformed one is an error naming the file."""
    import shutil

    spec = tmp_path / TINY.name
    shutil.copyfile(TINY, spec)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "literature_roles.yaml").write_text(
        "source: test\nmuscles:\n  knee_flexor: {number: 7, role: tibia flexion, declared: [flexion]}\n")
    model = flycompile.load_model(spec)
    assert literature_roles(model) == {"knee_flexor": "tibia flexion"}
    ok = literature_check(model, "knee_flexor", "knee_pitch", +1, "flexion")
    assert ok["literature_role"] == "tibia flexion" and ok["role_agrees_literature"] == "yes"
    assert literature_check(model, "knee_flexor", "knee_pitch", +1, "extension")["role_agrees_literature"] == "no"
    assert literature_check(model, "knee_flexor", "knee_pitch", +1, "flexion", {})["role_agrees_literature"] == "n/a"
    (tmp_path / "data" / "literature_roles.yaml").write_text("muscles:\n  knee_flexor: {rol: flexion}\n")
    with pytest.raises(FlycompileError, match="literature_roles.yaml"):
        literature_roles(model)


@needs_foreleg
def test_literature_table_names_the_foreleg_muscles(foreleg):
    """The species' data beside the foreleg (specs/drosophila/data/literature_roles.yaml) names exactly its muscles;
    a spec with no such file beside it has no literature roles."""
    assert set(literature_roles(foreleg)) == set(foreleg.muscle_names)
    assert literature_roles(flycompile.load_model(TINY)) == {}


@needs_foreleg
def test_foreleg_sign_table(foreleg, tmp_path):
    """The sign table on the bundled foreleg: every declared action agrees with the literature role and the
    DoF naming; the model's sign flips within the range exactly for the actions listed here."""
    res = MomentArms().run(foreleg, config={"points": 21, "plot": False}, outdir=tmp_path)
    table = _read_csv(tmp_path / "sign_table.csv")
    assert len(table) == len(declared_actions(foreleg))
    assert all(t["role_agrees_literature"] == "yes" and t["direction_naming_agrees"] == "yes" for t in table)
    verdicts = {(t["muscle"], t["dof"]): t["verdict"] for t in table}
    flips = {k: v for k, v in verdicts.items() if v != "matches"}
    assert flips == {
        # flips with the other DoFs at mid-range and at the default pose (also in the spec's provenance)
        ("LFC_tergopleural_promotor_a", "joint_LFCoxa_pitch"): "flips over the range (mid, default)",
        ("LFF_sterno-tergo-trochanter_extensor_a", "joint_LFTrochanter_pitch"): "flips over the range (mid, default)",
        ("LFTibia_extensor_93932", "joint_LFTibia_pitch"): "flips over the range (mid, default)",
        # flips only with the other DoFs at mid-range (the paper's Fig. 3D protocol), at the most flexed CTr pitch
        ("LFF_accesory_trochanter_flexor", "joint_LFTrochanter_pitch"): "flips over the range (mid)",
        ("LFF_trochanter_flexor_a", "joint_LFTrochanter_pitch"): "flips over the range (mid)",
    }
    if has_opensim():
        assert res.summary["max_abs_diff_mujoco_opensim_mm"] < 1e-12
        assert all(t["opensim_agrees_mid"] == "yes" and t["opensim_agrees_default"] == "yes" for t in table)
    # zero crossing of the tibia extensor (default protocol) is where the spec's provenance says ([0.48, 0.58] rad
    # at its sampling; the refined crossing lies just above)
    t = next(t for t in table if t["muscle"] == "LFTibia_extensor_93932")
    assert 0.58 <= float(t["zero_crossings_default"]) <= 0.65
