"""Held-out validation in the fit (flycompile.fit.validation): the replays happen and their per-DoF figures reach
summary.json and the report; windows that overlap the fit's are refused (given) or left out (defaults); a missing
motion file is exit 1 naming it; the validation list may change on resume; the figures are the benchmark's."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("pymoo")
pytest.importorskip("mujoco")

from flycompile.cli import main  # noqa: E402
from flycompile.fit.settings import ValidationWindow, WindowConfig  # noqa: E402
from flycompile.fit.validation import heldout_figures, heldout_windows, overlaps  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"
WALK = ROOT / "data" / "motions" / "walking.npz"
GROOM = ROOT / "data" / "motions" / "grooming_bout1.npz"
GROOM2 = ROOT / "data" / "motions" / "grooming_bout2.npz"
HELD = [{"motion": str(GROOM), "start_s": 0.03, "duration_s": 0.03, "label": "bout1_late", "behaviour": "grooming"},
        {"motion": str(GROOM2), "duration_s": 0.03}]


def _sets(**kw):
    cfg = {"joints": ["FTi"], "population": {"FTi": 6}, "warmup_generations": 1, "finetune_generations": 1,
           "walking": [{"motion": str(WALK), "duration_s": 0.03}],
           "grooming": [{"motion": str(GROOM), "duration_s": 0.03}], "validation": HELD, "validate_front": True,
           "workers": 1, "progress": False, "plots": False, "replay_fitted": True}
    cfg.update(kw)
    out = []
    for k, v in cfg.items():
        out += ["--set", f"{k}={json.dumps(v)}"]
    return out


def _run(outdir, *sets):
    return main(["run", "fit", str(FORELEG), "-o", str(outdir), "--seed", "3", *sets])


@pytest.fixture(scope="module")
def fit(tmp_path_factory):
    d = tmp_path_factory.mktemp("heldout") / "out"
    assert _run(d, *_sets()) == 0
    return d


def _summary(d: Path) -> dict:
    return json.loads((d / "summary.json").read_text())


def test_held_out_windows_are_replayed_into_the_summary_and_the_report(fit):
    rec = _summary(fit)
    val = rec["results"]["validation"]
    assert list(val["windows"]) == ["bout1_late", "grooming_bout2_0-0.03s"]
    dofs = rec["results"]["fit"]["joints"]["FTi"]["dofs"]
    for name, w in val["windows"].items():
        assert (fit / "validation" / name / "angles.csv").is_file()  # the replay's own folder
        assert w["frames"] == 15 and w["simulated_frames"] == 15
        assert len(w["per_dof"]) == 7 and set(dofs) <= set(w["per_dof"])
        for v in w["per_dof"].values():
            assert np.isfinite(v["r2"]) and v["rmse_deg"] >= 0 and 0 <= v["unmet_share"] <= 1
            assert v["moving"] == (v["range_deg"] > 5.0)
        assert 0 <= w["so_infeasible_share"] <= 1 and 0 <= w["unmet_torque_share"] <= 1
        assert w["reserve_share"] is None  # no reserves
    assert val["windows"]["bout1_late"]["window"]["start_s"] == 0.03
    # the headline's table: the fit's windows (after) and the held-out ones, side by side
    table = next(t for t in rec["headline"]["tables"] if "held-out" in t["title"])
    names = [r[0] for r in table["rows"]]
    assert names == ["fit: walking", "fit: grooming", "held out: bout1_late", "held out: grooming_bout2_0-0.03s"]
    assert "held out: bout1_late" in (fit / "report.html").read_text()
    # a check per held-out window against the goal (R² >= 0.9 on the moving DoFs, SO feasible on >= 90 %)
    checks = {c["name"] for c in rec["checks"]}
    assert "held out bout1_late: SO feasible on >= 90 % of frames" in checks
    # every front member of the joint, on every held-out window
    rows = (fit / "validation_front.csv").read_text().splitlines()
    front = rec["results"]["validation"]["front"]["FTi"]
    assert len(rows) == 1 + front["members"] * 2 and front["compromise"] in {int(r.split(",")[1]) for r in rows[1:]}


def test_the_benchmark_gives_the_fits_held_out_figures(fit, tmp_path):
    """benchmarks/heldout_replay.py on the fitted spec reproduces the fit's held-out figures (same code path)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("heldout_replay", ROOT / "benchmarks" / "heldout_replay.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "figures.json"
    assert mod.main([str(fit / "foreleg_fitted.yaml"), "--motions", f"{GROOM}:0.03:0.03", "--json", str(out),
                     "--no-progress"]) == 0
    bench = next(iter(json.loads(out.read_text())["windows"].values()))
    ours = _summary(fit)["results"]["validation"]["windows"]["bout1_late"]
    for d, v in ours["per_dof"].items():
        assert bench["per_dof"][d]["r2"] == pytest.approx(v["r2"], rel=1e-6, abs=1e-9)
    assert bench["so_infeasible_frames"] == ours["so_infeasible_frames"]
    assert bench["unmet_torque_share"] == pytest.approx(ours["unmet_torque_share"], rel=1e-6)


def test_the_benchmark_can_take_some_dofs_off_the_muscles(fit, tmp_path, capsys):
    """--reserves-on gives only the named DoFs a reserve: they carry torque, no other DoF does, and no frame is left
    with more unmet torque than without them; a name no DoF has is exit 1 naming the DoFs."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("heldout_replay", ROOT / "benchmarks" / "heldout_replay.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    base, out = tmp_path / "base.json", tmp_path / "reserves.json"
    win = f"{GROOM}:0.03:0.03"
    assert mod.main([str(fit / "foreleg_fitted.yaml"), "--motions", win, "--json", str(base), "--no-progress"]) == 0
    assert mod.main([str(fit / "foreleg_fitted.yaml"), "--motions", win, "--json", str(out), "--no-progress",
                     "--reserves-on", "Trochanter_yaw", "Trochanter_roll", "--reserve-torque", "100"]) == 0
    rec = json.loads(out.read_text())
    assert sorted(rec["reserves"]) == ["joint_LFTrochanter_roll", "joint_LFTrochanter_yaw"]
    w, w0 = next(iter(rec["windows"].values())), next(iter(json.loads(base.read_text())["windows"].values()))
    assert w["reserve_share"] > 0 and w0["reserve_share"] is None
    for d, v in w["per_dof"].items():  # the reserves' torque is on the named DoFs only
        assert (v["reserve_share"] > 0) == (d in rec["reserves"]), d
    assert "reserve share" in capsys.readouterr().out
    assert w["so_infeasible_frames"] <= w0["so_infeasible_frames"]
    assert w["unmet_torque_share"] <= w0["unmet_torque_share"] + 1e-12
    assert mod.main([str(fit / "foreleg_fitted.yaml"), "--motions", win, "--reserves-on", "Wing_flap"]) == 1
    err = capsys.readouterr().err
    assert "--reserves-on Wing_flap" in err and "joint_LFTibia_pitch" in err and "Traceback" not in err
    assert mod.main([str(fit / "foreleg_fitted.yaml"), "--motions", win, "--reserves-on", "Tibia",
                     "--reserve-torque", "0"]) == 1
    assert "--reserve-torque" in capsys.readouterr().err


def test_a_changed_validation_list_is_allowed_on_resume(fit, tmp_path, capsys):
    d = tmp_path / "out"
    shutil.copytree(fit, d)
    before = (d / "pareto_FTi.csv").read_bytes()
    rc = _run(d, *_sets(resume=True, validate_front=False,
                        validation=[{"motion": str(GROOM2), "start_s": 0.1, "duration_s": 0.03, "label": "b2"}]))
    assert rc == 0, capsys.readouterr().err
    assert list(_summary(d)["results"]["validation"]["windows"]) == ["b2"]
    assert (d / "pareto_FTi.csv").read_bytes() == before  # the fit itself was not rerun


def test_a_window_the_fit_sees_is_refused(tmp_path, capsys):
    rc = _run(tmp_path / "out", *_sets(validation=[{"motion": str(GROOM), "start_s": 0.02, "duration_s": 0.03}]))
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err
    assert "validation" in err and "overlaps the training window" in err and str(GROOM) in err
    assert not (tmp_path / "out").exists()  # refused before any work


def test_a_missing_validation_motion_is_exit_1_naming_it(tmp_path, capsys):
    missing = tmp_path / "no_such_walking.npz"
    rc = _run(tmp_path / "out", *_sets(validation=[{"motion": str(missing)}]))
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err
    assert str(missing) in err and "validation" in err
    assert not (tmp_path / "out").exists()


def test_overlap_is_by_content_and_time(tmp_path):
    copy = tmp_path / "same.npz"
    shutil.copyfile(GROOM, copy)
    train = WindowConfig(motion=str(GROOM), duration_s=0.5)
    assert overlaps(ValidationWindow(motion=str(copy), start_s=0.4), train)  # the same bytes elsewhere
    assert not overlaps(ValidationWindow(motion=str(GROOM), start_s=0.5), train)  # starts where it ends
    assert not overlaps(ValidationWindow(motion=str(GROOM2)), train)
    assert overlaps(ValidationWindow(motion=str(GROOM)), WindowConfig(motion=str(GROOM), start_s=3.0))
    # a default that overlaps is left out with a note; a given one is refused
    kept, notes = heldout_windows([ValidationWindow(motion=str(GROOM)), ValidationWindow(motion=str(GROOM2))],
                                  [train], explicit=False)
    assert [w.motion for w in kept] == [str(GROOM2)] and len(notes) == 1 and "left out" in notes[0]
    from flycompile.errors import FlycompileError

    with pytest.raises(FlycompileError, match="must not share frames"):
        heldout_windows([ValidationWindow(motion=str(GROOM))], [train], explicit=True)


def test_the_unmet_torque_share_is_the_deficit_over_the_demand():
    T = 4
    mus = np.array([[1.0, 2.0]] * T)
    res = np.zeros((T, 2))
    res[1] = [3.0, 0.0]  # one infeasible frame, its deficit on the first DoF
    so = SimpleNamespace(dof_names=("a", "b"), muscle_torque=mus, residual_torque=res, reserve_torque=np.zeros((T, 2)),
                         infeasible=(1,))
    t = np.arange(T) * 0.01
    q = np.stack([np.radians(10.0) * np.sin(t * 50), np.radians(1.0) * t], axis=1)
    mo = SimpleNamespace(t=t, q=q, mask=np.ones(T, dtype=bool))
    metrics = {"a": {"range_deg": 9.0, "r2": 0.5, "rmse_deg": 1.0, "rmse_over_range": 0.1},
               "b": {"range_deg": 0.01, "r2": -3.0, "rmse_deg": 0.1, "rmse_over_range": 10.0}}
    fwd = SimpleNamespace(t=t, instability=None)
    f = heldout_figures(SimpleNamespace(motion=mo, so=so, forward=fwd, metrics=metrics))
    assert f["unmet_torque_share"] == pytest.approx(3.0 / (4 * 3.0 + 3.0))
    assert f["per_dof"]["a"]["unmet_share"] == pytest.approx(3.0 / 7.0) and f["per_dof"]["b"]["unmet_share"] == 0
    assert f["so_infeasible_share"] == 0.25
    assert f["moving_dofs"] == ["a"] and f["mean_r2_moving"] == 0.5 == f["min_r2_moving"]


def test_cv_folds_are_the_test_sets_asked_for():
    from pydantic import ValidationError

    from flycompile.fit.settings import CrossValidation

    bouts = [{"motion": str(GROOM), "behaviour": "grooming", "label": f"b{i}"} for i in range(3)]
    assert CrossValidation(bouts=bouts).test_sets() == [[0], [1], [2]]  # leave one bout out
    assert CrossValidation(bouts=bouts, folds=2).test_sets() == [[0, 2], [1]]
    assert CrossValidation(bouts=bouts, folds=[[2]]).test_sets() == [[2]]  # one train/test split
    for bad in ({"folds": 4}, {"folds": [[0, 1, 2]]}, {"folds": [[3]]}, {"folds": [[]]}):
        with pytest.raises(ValidationError):
            CrossValidation(bouts=bouts, **bad)
    with pytest.raises(ValidationError, match="behaviour"):
        CrossValidation(bouts=[{"motion": str(GROOM)}, {"motion": str(GROOM2), "behaviour": "grooming"}])


def test_a_train_test_split_by_bout_fits_on_one_and_validates_on_the_other(tmp_path, capsys):
    bouts = [{"motion": str(GROOM), "duration_s": 0.02, "behaviour": "grooming", "label": "b1"},
             {"motion": str(GROOM2), "duration_s": 0.02, "behaviour": "grooming", "label": "b2"}]
    d = tmp_path / "cv"
    rc = _run(d, *_sets(grooming=[], validation=[], validate_front=False, cv={"bouts": bouts, "folds": [[1]]},
                        walking=[{"motion": str(WALK), "duration_s": 0.02}]))
    assert rc == 0, capsys.readouterr().err
    rec = _summary(d)
    fold = rec["results"]["folds"][0]
    assert fold["test"] == ["b2"] and fold["train"] == ["b1"]
    assert [w["motion"] for w in fold["fit"]["grooming"]] == [str(GROOM)]  # the training bout joined grooming
    assert list(fold["validation"]["windows"]) == ["b2"]
    assert (d / "fold_1" / "validation" / "b2" / "angles.csv").is_file()
    assert (d / "checkpoints" / "fold_1" / "FTi.npz").is_file()  # a resume continues every fold
    per_bout = rec["results"]["cv"]["per_bout"]
    assert list(per_bout) == ["b2"] and per_bout["b2"]["fold"] == 1 and len(per_bout["b2"]["per_dof"]) == 7
    assert (d / "cv.csv").read_text().splitlines()[1].startswith('"b2",1,"grooming",10,')
    assert rec["headline"]["tables"][0]["rows"][0][0] == "b2 (fold 1)"


def test_the_default_validation_is_the_bundled_held_out_windows():
    from flycompile.experiments.fit import FitConfig
    from flycompile.fit.settings import HELDOUT_DEFAULTS

    wins, explicit = FitConfig().validation_windows()
    assert wins == list(HELDOUT_DEFAULTS) and not explicit
    assert [w.name() for w in wins] == ["grooming_bout1_after_0.5s", "grooming_bout2", "grooming_bout3",
                                        "walking_df3d_lf"]
    assert FitConfig(validation=[]).validation_windows() == ([], True)
    # none of them shares frames with the default fit windows (walking.npz, grooming bout 1's first 0.5 s)
    cfg = FitConfig()
    assert heldout_windows(wins, [*cfg.walking, *cfg.grooming], explicit=True) == (wins, [])
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="names must differ"):
        FitConfig(validation=[{"motion": str(GROOM2)}, {"motion": str(GROOM2)}])


def test_cv_bouts_that_share_frames_are_refused(tmp_path, capsys):
    bouts = [{"motion": str(GROOM), "duration_s": 0.1, "behaviour": "grooming", "label": "a"},
             {"motion": str(GROOM), "start_s": 0.05, "duration_s": 0.1, "behaviour": "grooming", "label": "b"}]
    rc = _run(tmp_path / "cv", *_sets(grooming=[], validation=[], cv={"bouts": bouts}))
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err
    assert "fold 1 of cv" in err and "a (" in err and "overlaps the training window" in err


SIXLEG = ROOT / "data" / "motions" / "walking_df3d_sixleg.npz"
MIDLEG = ROOT / "specs" / "drosophila" / "midleg.yaml"


def test_another_legs_columns_are_other_data():
    """The right middle leg of a recording is held out from a fit on its left middle leg (issue 18): same file,
    same times, other columns; the same leg's columns still overlap."""
    train = WindowConfig(motion=str(SIXLEG))
    assert not overlaps(ValidationWindow(motion=str(SIXLEG), motion_leg="RM"), train)
    assert overlaps(ValidationWindow(motion=str(SIXLEG), motion_leg="RM"), WindowConfig(motion=str(SIXLEG),
                                                                                         motion_leg="RM"))
    # the model's own leg named explicitly is the same data
    assert overlaps(ValidationWindow(motion=str(SIXLEG), motion_leg="LM", leg="LM"), train)
    assert ValidationWindow(motion=str(SIXLEG), motion_leg="RM").as_leg() == "LM"
    assert ValidationWindow(motion=str(SIXLEG), motion_leg="RM", leg="LH").as_leg() == "LH"
    assert ValidationWindow(motion=str(SIXLEG), motion_leg="RM").name() == "walking_df3d_sixleg_RM"


def test_a_window_reads_its_legs_columns_of_a_six_leg_motion():
    from flycompile import load_model
    from flycompile.fit.problem import Window, load_window
    from flycompile.motion.core import MotionError
    from flycompile.motion.formats import load_motion

    model = load_model(MIDLEG)
    raw = load_motion(SIXLEG, None)
    own = load_window(model, Window(str(SIXLEG), 0.1, 0.2))
    other = load_window(model, Window.of(ValidationWindow(motion=str(SIXLEG), start_s=0.1, duration_s=0.2,
                                                          motion_leg="RM")))
    assert own.dof_names == other.dof_names == tuple(model.dof_names)
    a = int(np.searchsorted(raw.t, 0.1 - 1e-9))
    for j, d in enumerate(model.dof_names):
        np.testing.assert_array_equal(own.q[:, j], raw.column(d)[a:a + own.n_frames])
        np.testing.assert_array_equal(other.q[:, j], raw.column(d.replace("LM", "RM"))[a:a + own.n_frames])
    assert not np.allclose(own.q, other.q)  # the two sides walk differently
    with pytest.raises(MotionError, match="has no leg 'XX'"):
        load_window(model, Window(str(SIXLEG), 0.0, None, "XX", "LM"))
    # a leg the motion lacks, with no `leg`: refused too, not read silently as the model's own columns
    with pytest.raises(MotionError, match="has no leg 'XX'"):
        load_window(model, Window.of(ValidationWindow(motion=str(SIXLEG), motion_leg="XX")))
    # a leg whose contralateral is not the model's: the error says how to name the leg it is read as
    with pytest.raises(MotionError, match="read as 'RF'.*the window's `leg`"):
        load_window(model, Window.of(ValidationWindow(motion=str(SIXLEG), motion_leg="LF")))
    lf = load_window(model, Window.of(ValidationWindow(motion=str(SIXLEG), motion_leg="LF", leg="LM")))
    np.testing.assert_array_equal(lf.q[:, 0], raw.column("joint_LFCoxa_yaw")[:lf.n_frames])


def test_a_fit_of_the_middle_leg_validates_on_the_right_middle_leg(tmp_path, capsys):
    d = tmp_path / "lm"
    rc = main(["run", "fit", str(MIDLEG), "-o", str(d), "--seed", "1",
               *_sets(walking=[{"motion": str(SIXLEG), "duration_s": 0.03}], grooming=[], validate_front=False,
                      validation=[{"motion": str(SIXLEG), "duration_s": 0.03, "motion_leg": "RM", "label": "RM",
                                   "behaviour": "walking"}], fitted_description="LM fitted on walking.")])
    assert rc in (0, 4), capsys.readouterr().err  # 4: a hard check failed (the unfitted scaffold may be infeasible)
    val = _summary(d)["results"]["validation"]
    assert list(val["windows"]) == ["RM"]
    assert set(val["windows"]["RM"]["per_dof"]) == set(load_model_dofs(MIDLEG))
    import yaml

    text = (d / "midleg_fitted.yaml").read_text()
    assert yaml.safe_load(text)["description"] == "LM fitted on walking."
    assert "reproduces walking." in text and "grooming" not in text.split("extends:")[0]  # what it was fitted on


def load_model_dofs(spec):
    from flycompile import load_model

    return load_model(spec).dof_names


def test_a_held_out_leg_the_motion_lacks_is_refused_before_the_fit(tmp_path, capsys):
    d = tmp_path / "bad"
    rc = main(["run", "fit", str(MIDLEG), "-o", str(d), "--seed", "1",
               *_sets(walking=[{"motion": str(SIXLEG), "duration_s": 0.03}], grooming=[], validate_front=False,
                      validation=[{"motion": str(SIXLEG), "motion_leg": "RX", "label": "RX"}])])
    err = capsys.readouterr().err
    assert rc == 1 and "setting 'validation': window RX" in err and "has no leg 'RX'" in err
    assert not (d / "checkpoints").exists()  # refused before any generation
