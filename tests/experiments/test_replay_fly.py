"""The replay of every leg of the fly at once (flycompile.experiments.replay_fly): a table per leg, the missing-DoF
error, leg by leg = the whole fly at once (the legs are independent on the fixed thorax), and the coupling check."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

import flycompile  # noqa: E402
from flycompile.cli import main  # noqa: E402
from flycompile.experiments.replay import Replay, ReplayConfig, load_reference  # noqa: E402
from flycompile.experiments.replay_fly import leg_labels, leg_motion  # noqa: E402
from flycompile.motion.formats import save_motion  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FLY = ROOT / "specs" / "drosophila" / "fly.yaml"
SIXLEG = ROOT / "data" / "motions" / "walking_df3d_sixleg.npz"
LEGS = ["LF", "LM", "LH", "RF", "RM", "RH"]
FRAMES = [84, 99]  # 15 samples at 500 Hz, good on every leg: forward dynamics on a 28 ms window
SHORT = {"frames": FRAMES, "reserves": 1.0, "plots": False, "progress": False}


@pytest.fixture(scope="module")
def fly():
    return flycompile.load_model(FLY)


@pytest.fixture(scope="module")
def six(fly, tmp_path_factory):
    out = tmp_path_factory.mktemp("six") / "out"
    return Replay().run(fly, config=dict(SHORT, motion=str(SIXLEG)), outdir=out)


def test_leg_labels(fly):
    assert leg_labels(fly) == {leg: leg for leg in LEGS}


def test_six_leg_replay_writes_a_table_per_leg(fly, six):
    s = six.summary
    assert list(s["legs"]) == LEGS
    assert s["legwise"]["coupling"]["independent"] and s["legwise"]["coupling"]["muscles_per_leg"] == {
        leg: len([m for m in fly.muscle_names if m.startswith(leg)]) for leg in LEGS}
    for leg in LEGS:
        ls = s["legs"][leg]
        dofs = [d for d in fly.dof_names if d.startswith(f"joint_{leg}")]
        assert ls["leg"]["dofs"] == dofs and ls["motion"]["frames"] == FRAMES[1] - FRAMES[0]
        assert ls["forward_dynamics"]["simulated_frames"] == FRAMES[1] - FRAMES[0]
        header = (six.outdir / "legs" / leg / "activations.csv").read_text().splitlines()[0].split(",")
        assert header[1:] == ls["leg"]["muscles"] and all(m.startswith(leg) for m in header[1:])
    rec = json.loads((six.outdir / "summary.json").read_text())
    tables = rec["headline"]["tables"]
    assert [t["title"].split(":")[0] for t in tables] == LEGS
    for t, leg in zip(tables, LEGS):
        assert [r[0] for r in t["rows"]] == s["legs"][leg]["leg"]["dofs"]
        assert all(isinstance(r[3], float) for r in t["rows"]), (leg, t["rows"])  # R² computed per DoF
    assert [r[0] for r in rec["headline"]["rows"]] == LEGS
    html = (six.outdir / "report.html").read_text()
    for leg in LEGS:
        assert f"{leg}: tracking per DoF" in html
    names = {c["name"] for c in rec["checks"]}
    assert "legs dynamically independent (leg-by-leg replay = whole fly)" in names
    assert all(f"{leg}: forward dynamics stable" in names for leg in LEGS)


def test_leg_by_leg_is_the_whole_fly_at_once(fly, six):
    """The same pipeline on the whole fly's model (one MuJoCo model, one QP over the 60 MTUs per frame, one
    simulation) gives every leg's torques, activations and angles: the legs do not interact."""
    from flycompile.sim.replay import replay

    cfg = ReplayConfig(motion=str(SIXLEG), **SHORT)
    w = replay(fly, load_reference(fly, cfg), cfg)
    dofs, muscles = list(fly.dof_names), list(fly.muscle_names)
    for leg in LEGS:
        ls = six.summary["legs"][leg]
        cols = [dofs.index(d) for d in ls["leg"]["dofs"]]
        tq = _csv(six.outdir / "legs" / leg / "torques.csv")
        tau = np.stack([tq[f"id_{d}"] for d in ls["leg"]["dofs"]], 1)
        np.testing.assert_allclose(tau, w.inverse.tau_id[:, cols], rtol=0, atol=1e-9 * np.abs(tau).max())
        ac = _csv(six.outdir / "legs" / leg / "activations.csv")
        a = np.stack([ac[m] for m in ls["leg"]["muscles"]], 1)
        np.testing.assert_allclose(a, w.so.activations[:, [muscles.index(m) for m in ls["leg"]["muscles"]]],
                                   atol=1e-6)
        an = _csv(six.outdir / "legs" / leg / "angles.csv")
        q = np.stack([an[f"sim_{d}"] for d in ls["leg"]["dofs"]], 1)
        np.testing.assert_allclose(q, w.forward.q[:, cols], atol=1e-6)


def test_a_motion_missing_a_leg_is_an_exit_1_error_naming_its_dofs(fly, tmp_path, capsys):
    cfg = ReplayConfig(motion=str(SIXLEG), **SHORT)
    mo = load_reference(fly, cfg)
    keep = [d for d in fly.dof_names if not d.startswith("joint_RM")]
    path = save_motion(leg_motion(mo, keep), tmp_path / "no_rm.npz")
    rc = main(["run", "replay", str(FLY), "--set", f"motion={path}", "--set", "progress=false",
               "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 1
    assert "leg RM: " + ", ".join(d for d in fly.dof_names if d.startswith("joint_RM")) in err
    assert "leg LF" not in err and "Traceback" not in err
    assert not (tmp_path / "out" / "summary.json").exists()


def test_reserves_by_dof_name_reach_each_leg(fly, tmp_path, capsys):
    """--set reserves={DoF: torque} with the fly's DoF names: each leg gets its own (the CTr yaw and roll of every
    leg that has them here: the hind legs' CTr is a 1-DoF hinge), a leg with none in the mapping gets none, and a
    name no leg has is exit 1 naming it."""
    ctr = {f"joint_{leg}Trochanter_{d}": 1.0 for leg in ("LF", "LM", "RF") for d in ("yaw", "roll")}
    assert not any(f"joint_{leg}Trochanter_yaw" in fly.dof_names for leg in ("LH", "RH"))
    res = Replay().run(fly, config=dict(SHORT, motion=str(SIXLEG), reserves=ctr), outdir=tmp_path / "ctr")
    for leg in LEGS:
        used = {d for d, v in (res.summary["legs"][leg]["static_optimization"]["reserves"] or {}).items()
                if v["frames_used"] > 0}
        named = {d for d in ctr if d.startswith(f"joint_{leg}")}
        assert used <= named, leg  # no reserve on a DoF the mapping leaves out
        assert bool(used) == (leg in ("LF", "LM", "RF")), leg  # every named leg's CTr needs some here; RM has none
    rc = main(["run", "replay", str(FLY), "--set", f"motion={SIXLEG}", "--set", "progress=false", "--set",
               'reserves={"joint_LMTrochanter_yawn": 1.0}', "-o", str(tmp_path / "bad")])
    err = capsys.readouterr().err
    assert rc == 1 and "joint_LMTrochanter_yawn" in err and "joint_LMTrochanter_yaw" in err and "Traceback" not in err


def test_one_leg_replay_is_unchanged_by_leg_all(fly, tmp_path):
    """leg=RF still replays one leg into the folder itself (no legs/ subfolder, no per-leg section), and gives the
    RF leg's numbers of the six-leg replay."""
    cfg = ReplayConfig(motion=str(SIXLEG), **SHORT)
    mo = load_reference(fly, cfg)
    path = save_motion(leg_motion(mo, [d for d in fly.dof_names if d.startswith("joint_RF")]), tmp_path / "rf.npz")
    res = Replay().run(fly, config=dict(SHORT, frames=None, motion=str(path), leg="RF"), outdir=tmp_path / "one")
    assert "legs" not in res.summary and res.summary["leg"]["prefix"] == "RF"
    assert (res.outdir / "activations.csv").is_file() and not (res.outdir / "legs").exists()
    assert [r[0] for r in res.headline.rows] == [d for d in fly.dof_names if d.startswith("joint_RF")]


def test_leg_all_refuses_motion_leg(fly, tmp_path):
    with pytest.raises(flycompile.FlycompileError, match="motion_leg='LF'.*cannot be combined"):
        Replay().run(fly, config=dict(SHORT, motion=str(SIXLEG), leg="all", motion_leg="LF"), outdir=tmp_path)


def test_the_legs_are_independent_on_the_compiled_fly(fly):
    """The whole fly's mass matrix is block-diagonal over the legs (exactly) and a leg's bias forces do not depend
    on the other legs' states; DoFs of one chain put in two groups are coupled, and the check says so."""
    from flycompile.model.legs import select_leg
    from flycompile.sim.legcoupling import leg_coupling
    from flycompile.sim.mjmodel import mjmodel_for

    legs = {leg: list(select_leg(fly, leg).dof_names) for leg in LEGS}
    mj = mjmodel_for(fly, "kinematics")
    ok = leg_coupling(fly, mj, legs, poses=2)
    assert ok["independent"] and ok["mass_matrix_between_legs_relative"] == 0.0
    # the same DoFs grouped wrongly (two legs' DoFs swapped between groups): the "legs" now share bodies' chains
    mixed = dict(legs, LF=legs["LF"][:3] + legs["LM"][3:], LM=legs["LM"][:3] + legs["LF"][3:])
    bad = leg_coupling(fly, mj, mixed, poses=2)
    assert not bad["independent"] and bad["mass_matrix_between_legs_relative"] > 1e-6


def _csv(path: Path) -> dict:
    from flycompile.motion.formats import read_table

    t = read_table(path)
    return {c: np.asarray(t.col(c), dtype=float) for c in t.columns}


def test_each_leg_is_scored_on_its_own_good_samples(fly):
    """The six-leg motion flags each leg's bad samples (provenance bad_samples_by_leg); a leg's mask is its own,
    on the rows the replay's `frames` selected."""
    from flycompile.experiments.replay_fly import leg_mask

    cfg = ReplayConfig(motion=str(SIXLEG), **dict(SHORT, frames=[0, 40]))
    mo = load_reference(fly, cfg)
    bad = mo.provenance["bad_samples_by_leg"]
    for leg in LEGS:
        own = leg_mask(mo, leg)
        want = np.ones(40, dtype=bool)
        want[[k for k in bad[leg] if k < 40]] = False
        np.testing.assert_array_equal(own, want)
    assert not mo.mask.all() and leg_mask(mo, "LM").all()  # LM's samples are good where another leg's are not
    shifted = load_reference(fly, ReplayConfig(motion=str(SIXLEG), **dict(SHORT, frames=[10, 40, 2])))
    want = np.ones(15, dtype=bool)
    want[[(k - 10) // 2 for k in bad["RF"] if 10 <= k < 40 and k % 2 == 0]] = False
    np.testing.assert_array_equal(leg_mask(shifted, "RF"), want)


def test_a_dof_in_no_leg_is_refused(fly):
    """Leg by leg must cover every DoF and muscle once: a DoF outside every leg is an error, not left out."""
    from flycompile.experiments.replay_fly import structural_independence
    from flycompile.model.legs import select_leg

    legs = {leg: select_leg(fly, leg) for leg in LEGS}
    assert structural_independence(fly, legs)["independent"]
    with pytest.raises(flycompile.FlycompileError, match="joint_RHCoxa_yaw.* are in no leg or in several"):
        structural_independence(fly, {k: v for k, v in legs.items() if k != "RH"})


def test_leg_rf_reads_its_own_columns_of_a_six_leg_motion(fly, tmp_path, capsys):
    """leg=RF on the six-leg motion itself: RF's columns, the same answer as from a file of RF's columns alone; a
    motion without RF's DoFs is still refused naming the unknown DoF."""
    rf = [d for d in fly.dof_names if d.startswith("joint_RF")]
    mo = load_reference(fly, ReplayConfig(motion=str(SIXLEG), **SHORT))
    path = save_motion(leg_motion(mo, rf), tmp_path / "rf.npz")
    a = Replay().run(fly, config=dict(SHORT, frames=None, motion=str(path), leg="RF"), outdir=tmp_path / "a")
    b = Replay().run(fly, config=dict(SHORT, motion=str(SIXLEG), leg="RF"), outdir=tmp_path / "b")
    assert [r[0] for r in b.headline.rows] == rf
    for ra, rb in zip(a.headline.rows, b.headline.rows):  # the same numbers (to the last bits of the spline)
        assert [x for x in ra if isinstance(x, str)] == [x for x in rb if isinstance(x, str)]
        np.testing.assert_allclose([x for x in ra if not isinstance(x, str)],
                                   [x for x in rb if not isinstance(x, str)], rtol=1e-9, atol=1e-12)
    lf = save_motion(leg_motion(mo, [d for d in fly.dof_names if d.startswith("joint_LF")]), tmp_path / "lf.npz")
    code = main(["run", "replay", str(FLY), "-o", str(tmp_path / "c"), "--set", f"motion={lf}", "--set", "leg=RF",
                 "--set", "plots=false"])
    assert code == 1 and "unknown DoF 'joint_LFCoxa_yaw'" in capsys.readouterr().err


def test_legs_replayed_at_once_give_the_legs_replayed_one_after_another(fly, six, tmp_path):
    """workers=2 replays the legs in two worker processes; each leg's numbers and files are the serial run's."""
    par = Replay().run(fly, config=dict(SHORT, motion=str(SIXLEG), workers=2), outdir=tmp_path / "par")
    assert par.summary["legwise"]["workers"] == 2 and six.summary["legwise"]["workers"] == 1
    for leg, s in six.summary["legs"].items():
        p = par.summary["legs"][leg]
        assert p["static_optimization"]["infeasible_frames"] == s["static_optimization"]["infeasible_frames"]
        for dof, t in s["forward_dynamics"]["tracking"].items():
            assert np.isclose(p["forward_dynamics"]["tracking"][dof]["r2"], t["r2"], rtol=0, atol=1e-12), (leg, dof)
        a = np.loadtxt(six.outdir / "legs" / leg / "activations.csv", delimiter=",", skiprows=1)
        b = np.loadtxt(par.outdir / "legs" / leg / "activations.csv", delimiter=",", skiprows=1)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
