"""Verdicts and headlines of synergy, imitate and momentarms (issue 15 item 3), and the headline every run prints
(issue 16 item 4): each check fails on a constructed bad summary and passes on a good one."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from flycompile.experiments.base import Headline
from flycompile.experiments.imitate import Imitate, ImitateConfig
from flycompile.experiments.momentarms import MAX_ENGINE_DIFF_MM, MomentArms, MomentArmsConfig
from flycompile.experiments.synergy import Synergy, SynergyConfig, nmf
from flycompile.results.headline import cell, headline_text

# ----------------------------------------------------------------------------- synergy


def _syn_analysis(**kw):
    a = {"frames": 400, "vaf": {"1": 0.7, "2": 0.85, "3": 0.93, "4": 0.97}, "k_needed": 3, "muscles": 15,
         "muscles_active": 15, "sum_of_squares": 12.5, "meets_paper_three_over_90": True,
         "meets_paper_first_over_80": False, "nmf_converged": {"1": True, "2": True, "3": True, "4": True}}
    a.update(kw)
    return a


def _syn(**kw):
    checks = Synergy()._checks({"analyses": {"walk": _syn_analysis(**kw)}},
                               SynergyConfig(inputs={"walk": "x"}, k_max=4))
    return {c.name.removeprefix("walk: "): (c.passed, c.hard) for c in checks}


def test_synergy_checks_pass_on_a_good_factorisation():
    v = _syn()
    assert v and all(p for p, _ in v.values()), v


@pytest.mark.parametrize("kw, name, hard", [
    ({"sum_of_squares": 0.0}, "activations not all zero", True),  # VAF 1 by definition
    ({"frames": 1}, "activations not all zero", True),
    ({"vaf": {"1": float("nan"), "2": 0.9}}, "VAF is a number in [0, 1] for every k", True),
    ({"vaf": {"1": 0.7, "2": 1.3}}, "VAF is a number in [0, 1] for every k", True),
    ({"frames": 10}, "more frames than muscles", False),
    ({"k_needed": None}, "a k <= k_max reaches VAF 0.9", False),
    ({"muscles_active": 3}, "more active muscles than synergies", False),
    ({"vaf": {"1": 0.7, "2": 0.85, "3": 0.80, "4": 0.97}}, "VAF grows with k", False),
    ({"nmf_converged": {"1": False, "2": True}}, "NMF converged for every k", False),
])
def test_synergy_checks_fail_on_a_bad_factorisation(kw, name, hard):
    assert _syn(**kw)[name] == (False, hard)


def test_nmf_reports_whether_it_converged():
    rng = np.random.default_rng(0)
    X = rng.random((6, 3)) @ rng.random((3, 200))
    short, full = {}, {}
    nmf(X, 3, seed=0, restarts=0, max_iter=10, tol=1e-12, info=short)
    nmf(X, 3, seed=0, restarts=0, max_iter=5000, tol=1e-3, info=full)
    assert short == {"n_iter": 10, "converged": False}
    assert full["converged"] and full["n_iter"] < 5000


def test_synergy_headline_has_the_vaf_per_k():
    h = Synergy()._headline({"analyses": {"walk": _syn_analysis()}}, SynergyConfig(inputs={"walk": "x"}))
    assert h.columns[:3] == ["analysis", "frames", "k needed"] and h.columns[3:] == ["k=1", "k=2", "k=3", "k=4"]
    assert h.rows[0][:3] == ["walk", 400, 3] and h.rows[0][5] == pytest.approx(93.0)


# ----------------------------------------------------------------------------- imitate


def _train(**kw):
    s = {"steps": 1000, "evaluations": 3, "final_eval_reward": 0.4, "first_eval": {"step": 0, "reward": 0.2},
         "best_eval": {"step": 1000, "reward": 0.4}, "final_eval": {"step": 1000, "reward": 0.4, "d_xpos_mm": 0.1},
         "eval_rewards_nonfinite": 0, "final_eval_episodes": 4, "final_eval_ended_early": 0, "policy_finite": True}
    s.update(kw)
    return s


def _imi(summary, **cfg):
    return {c.name: (c.passed, c.hard) for c in Imitate()._checks(summary, ImitateConfig(**cfg))}


def test_imitate_checks_pass_on_a_policy_that_learned():
    v = _imi(_train())
    assert v and all(p for p, _ in v.values()), v


@pytest.mark.parametrize("kw, name, hard", [
    ({"policy_finite": False}, "policy finite", True),
    ({"final_eval_reward": float("nan")}, "final evaluation reward finite", True),
    ({"final_eval_reward": None}, "final evaluation reward finite", True),
    ({"eval_rewards_nonfinite": 1}, "every evaluation reward finite", False),
    ({"final_eval_reward": 0.2}, "evaluation reward improved", False),
    ({"final_eval_ended_early": 4}, "evaluation episodes not all ended early", True),
    ({"final_eval_ended_early": 3}, "most evaluation episodes reach the clip's end", False),
])
def test_imitate_checks_fail_on_a_bad_run(kw, name, hard):
    assert _imi(_train(**kw), early_termination=0.1)[name] == (False, hard)


def test_imitate_rollout_checks():
    good = {"checkpoint": "c/latest.zip", "steps": 224, "clip_steps": 224, "trajectory_finite": True,
            "mean_reward": 0.5, "rmse_deg": {"a": 3.0}}
    assert all(p for p, _ in _imi(good, evaluate="c/latest.zip").values())
    blown = {**good, "trajectory_finite": False}
    assert _imi(blown, evaluate="c")["roll-out finite"] == (False, True)
    assert _imi({**good, "mean_reward": float("nan")}, evaluate="c")["roll-out finite"] == (False, True)
    assert _imi({**good, "steps": 30}, evaluate="c")["roll-out reached the clip's end"] == (False, False)
    h = Imitate()._headline(good, ImitateConfig(evaluate="c"))
    assert h.rows == [["a", 3.0]]


def test_imitate_headline_is_the_reward():
    h = Imitate()._headline(_train(), ImitateConfig())
    assert [r[0] for r in h.rows] == ["first", "best", "final"] and h.rows[2][2] == 0.4
    assert "reward" in headline_text(h) and "0.400" in headline_text(h)


# ----------------------------------------------------------------------------- momentarms


def _ma(**kw):
    s = {"nonfinite_moment_arms": 0, "max_abs_diff_mujoco_opensim_mm": 6e-16, "max_abs_moment_arm_mm": 0.115,
         "max_abs_diff_at": {"muscle": "m", "dof": "d", "protocol": "mid"}, "declared_actions": 3,
         "declared_actions_matching": 2, "declared_actions_not_matching": {"m@d": "flips over the range (mid)"},
         "engines": {"mujoco": "MuJoCo", "opensim": "OpenSim"}, "protocols": {"mid": "..."}, "points_per_sweep": 9}
    s.update(kw)
    return {c.name: (c.passed, c.hard) for c in MomentArms()._checks(s, MomentArmsConfig())}


def test_momentarms_checks():
    assert all(p for p, _ in _ma().values()), _ma()  # a flip over the range is documented, not a failure
    assert _ma(nonfinite_moment_arms=2)["moment arms finite"] == (False, True)
    agree = f"MuJoCo and OpenSim agree (<= {MAX_ENGINE_DIFF_MM:g} mm)"
    assert _ma(max_abs_diff_mujoco_opensim_mm=0.02)[agree] == (False, False)
    assert _ma(max_abs_diff_mujoco_opensim_mm=float("nan"))[agree] == (False, False)
    assert agree not in _ma(max_abs_diff_mujoco_opensim_mm=None)  # OpenSim not run: nothing to compare
    bad = _ma(declared_actions_not_matching={"m@d": "disagrees: opposite sign at the default pose"})
    assert bad["declared actions have the model's sign"] == (False, False)


# ----------------------------------------------------------------------------- the headline itself


def test_headline_round_trips_through_json_and_formats_cells():
    import json

    h = Headline("t", ["name", "x"], [["a", 0.123456], ["b", float("nan")], ["c", None]], [("mean", 1234.5)],
                 ["a note"])
    back = Headline.from_dict(json.loads(json.dumps(h.as_dict(), allow_nan=False)))
    assert back.rows[1][1] == "nan" and back.lines == (("mean", 1234.5),) and back.notes == ("a note",)
    text = headline_text(back)
    assert "0.123" in text and "—" in text and "mean: 1234" in text and "(a note)" in text
    assert [cell(x) for x in (0.94, 45.23, -3.47, 1e-5, 12, True)] == ["0.940", "45.2", "-3.47", "1e-05", "12", "yes"]
    assert math.isnan(float(back.rows[1][1]))
    assert copy.deepcopy(h) == h


# ----------------------------------------------------------------------------- real runs


def test_synergy_on_all_zero_activations_is_not_usable(tmp_path, capsys):
    from flycompile import load_model
    from flycompile.cli import main
    from flycompile.experiments.base import EXIT_CHECK_FAILED
    from flycompile.results.tables import columns_text

    from _data import ROOT

    spec = ROOT / "specs" / "drosophila" / "foreleg.yaml"
    names = list(load_model(spec).muscle_names)
    csv = tmp_path / "zero.csv"
    csv.write_text(columns_text(["time_s"] + names, [np.arange(40) / 500.0] + [np.zeros(40)] * len(names)))
    code = main(["run", "synergy", str(spec), "--set", f'inputs={{"z": "{csv}"}}', "--set", "k_max=2",
                 "--set", "plots=false", "--set", "report=false", "-o", str(tmp_path / "s")])
    printed = capsys.readouterr().out
    assert code == EXIT_CHECK_FAILED and "FAILED: z: activations not all zero (not met)" in printed
    assert "k=1" in printed and "k=2" in printed  # the headline, printed before the checks
    assert printed.index("k=1") < printed.index("FAILED")


def test_a_tiny_imitate_run_records_what_its_checks_need(tmp_path):
    pytest.importorskip("stable_baselines3")
    from flycompile import load_model
    from flycompile.paths import default_spec

    tiny = {"total_steps": 64, "n_steps": 64, "batch_size": 64, "n_epochs": 1, "net_arch": [8], "n_envs": 1,
            "eval_every": 64, "eval_episodes": 1, "progress": False, "tensorboard": False}
    r = Imitate().run(load_model(default_spec()), config=tiny, seed=1, outdir=tmp_path / "i")
    s = r.summary
    assert s["policy_finite"] is True and s["final_eval_episodes"] == 1 and s["final_eval_ended_early"] == 0
    assert s["first_eval"]["step"] == 0 and s["final_eval"]["step"] == 64 and s["eval_rewards_nonfinite"] == 0
    names = {c.name: c for c in r.checks}
    assert {"policy finite", "final evaluation reward finite", "evaluation episodes not all ended early"} <= set(names)
    assert not r.failed_hard
    assert r.headline is not None and [row[0] for row in r.headline.rows] == ["first", "best", "final"]


def test_ik_and_fit_headlines():
    from flycompile.experiments.fit import Fit
    from flycompile.experiments.ik import InverseKinematics

    ik = {"frames_solved": 100, "frames_with_a_limit_hit": 25, "frames_missing_keypoints": 3,
          "landmarks_fitted": ["Tib"], "residual_mm": {"Tib": {"median": 0.01, "p95": 0.02, "max": 0.03},
                                                       "Claw": {"median": None, "p95": None, "max": None}},
          "limit_hits": {"a": {"lower_frames": 20, "upper_frames": 5}, "b": {"lower_frames": 0, "upper_frames": 0}},
          "bad_frames": {"total": 28, "missing_keypoints": 3, "at_limit": 25, "residual": 0}}
    text = headline_text(InverseKinematics()._headline(ik, None))
    assert "Tib       fitted" in text and "reported only" in text and "—" in text  # Claw: no finite residual
    assert "25 of 100 (25 %)" in text and "a: 20 frames at the lower, 5 at the upper" in text
    fit = {"fit": {"evaluations": 200, "seconds": 12.0, "joints": {
        "FTi": {"evaluations": 120, "failed_evaluations": 4, "compromise_objectives": {"walk_mse": 0.01, "walk_1-r": 0.2}},
        "CTr": {"evaluations": 80, "failed_evaluations": 0, "compromise_objectives": {"walk_mse": 0.03}}}},
           "fitted_spec": "x.yaml", "replay": {"after_walking": {"mean_r2_moving": 0.95}}}
    h = Fit()._headline(fit, None)
    assert h.columns == ["joint", "evaluations", "failed", "walk_mse", "walk_1-r"]
    assert h.rows == [["FTi", 120, 4, 0.01, 0.2], ["CTr", 80, 0, 0.03, None]]
    assert ("replay after_walking: mean R² over the DoFs that move", 0.95) in h.lines
