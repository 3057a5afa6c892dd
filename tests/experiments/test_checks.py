"""A run ends with a verdict: `checks` in summary.json, the failed ones on the console, exit 4 on a failed hard
check (issue 15, item 3; replay so far)."""

from __future__ import annotations

import json

import pytest

from flycompile import plugins
from flycompile.cli import main
from flycompile.experiments.base import EXIT_CHECK_FAILED, Check, Experiment, ExperimentConfig
from flycompile.experiments.replay import Replay, ReplayConfig

from _data import ROOT

WALK = ROOT / "data" / "motions" / "walking.npz"


def _summary(*, infeasible=0, frames=100, out=0, instability=None, r2=0.95, range_deg=20.0, scored=100):
    return {"motion": {"frames": frames}, "inverse_dynamics": {"frames_out_of_joint_range": out},
            "static_optimization": {"infeasible_frames": infeasible},
            "forward_dynamics": {"instability": instability, "scored_frames": scored,
                                 "tracking": {"a": {"r2": r2, "range_deg": range_deg},
                                              "still": {"r2": -500.0, "range_deg": 1.8}}}}


def _verdict(summary):
    checks = Replay()._checks(summary, ReplayConfig(motion=str(WALK)))
    return {c.name: (c.passed, c.hard) for c in checks}


def test_replay_checks_pass_on_a_good_answer_and_ignore_dofs_that_do_not_move():
    v = _verdict(_summary())
    assert all(passed for passed, _ in v.values()), v


@pytest.mark.parametrize("kw, name", [
    ({"infeasible": 100}, "static optimisation feasible on some frame"),
    ({"instability": {"time_s": 0.01, "dof": "a", "reason": "runaway speed"}}, "forward dynamics stable"),
    ({"r2": float("nan"), "scored": 0}, "tracking metric computable"),
])
def test_replay_hard_checks_fail_on_an_unusable_answer(kw, name):
    passed, hard = _verdict(_summary(**kw))[name]
    assert hard and not passed


@pytest.mark.parametrize("kw, name", [
    ({"infeasible": 60}, "static optimisation feasible on most frames"),
    ({"out": 3}, "reference within the joint ranges"),
    ({"r2": 0.5}, "moving DoFs tracked (R² >= 0.9)"),
])
def test_replay_warnings(kw, name):
    passed, hard = _verdict(_summary(**kw))[name]
    assert not hard and not passed


class _Cfg(ExperimentConfig):
    hard_fail: bool = False


class _Stub(Experiment):
    name = "stub"
    Config = _Cfg
    needs = ()

    def _run(self, model, config, rng, outdir):
        return {"figure": 1.0}

    def _checks(self, summary, config):
        return [Check("figure is two", not config.hard_fail, summary["figure"], 2.0, "the figure is 1, not 2",
                      hard=True)]


@pytest.mark.parametrize("hard_fail, code", [(False, 0), (True, EXIT_CHECK_FAILED)])
def test_the_cli_prints_the_verdict_and_exits_4_on_a_failed_hard_check(tmp_path, monkeypatch, capsys, hard_fail, code):
    monkeypatch.setattr(plugins, "experiment", lambda name: _Stub())
    out = tmp_path / "run"
    args = ["run", "stub", str(ROOT / "specs" / "tiny" / "two_link.yaml"), "-o", str(out), "--set", "report=false"]
    assert main(args + ["--set", f"hard_fail={str(hard_fail).lower()}"]) == code
    printed = capsys.readouterr().out
    checks = json.loads((out / "summary.json").read_text())["checks"]
    assert checks == [{"name": "figure is two", "passed": not hard_fail, "hard": True, "figure": 1.0,
                       "threshold": 2.0, "text": "the figure is 1, not 2" if hard_fail else None}]
    assert ("FAILED: figure is two (not met): the figure is 1, not 2" in printed) == hard_fail


def test_a_real_replay_writes_its_checks(tmp_path):
    args = ["run", "replay", "--set", f"motion={WALK}", "--set", "frames=[0, 40]", "--set", "reserves=1.0",
            "--set", "plots=false", "--set", "progress=false", "--set", "report=false", "-o", str(tmp_path / "r")]
    code = main(args)
    checks = {c["name"]: c for c in json.loads((tmp_path / "r" / "summary.json").read_text())["checks"]}
    assert checks["forward dynamics stable"]["hard"] and "static optimisation feasible on some frame" in checks
    assert code == (EXIT_CHECK_FAILED if any(c["hard"] and not c["passed"] for c in checks.values()) else 0)
    assert checks["static optimisation feasible on some frame"]["passed"]  # reserves make every frame feasible


def _ik_summary(*, solved=100, hits=0, p95=0.01):
    return {"frames_solved": solved, "frames_with_a_limit_hit": hits, "landmarks_fitted": ["Tib", "Claw"],
            "residual_mm": {"Tib": {"p95": p95}, "Claw": {"p95": 0.01}}}


def _ik_verdict(summary):
    from flycompile.experiments.ik import InverseKinematics

    return {c.name: (c.passed, c.hard) for c in InverseKinematics()._checks(summary, None)}


def test_ik_checks():
    assert all(p for p, _ in _ik_verdict(_ik_summary()).values())
    wrong_leg = _ik_verdict(_ik_summary(hits=99))  # 5,984 of 6,000 frames at a limit: the other leg's keypoints
    assert wrong_leg["frames off the joint limits"] == (False, True)
    assert _ik_verdict(_ik_summary(hits=20))["few frames at a joint limit"] == (False, False)
    assert _ik_verdict(_ik_summary(p95=0.2))["landmark residuals (p95) <= 0.05 mm"] == (False, False)
    nothing = _ik_summary(solved=0)
    nothing["residual_mm"] = {"Tib": {"p95": None}, "Claw": {"p95": None}}
    assert _ik_verdict(nothing)["frames solved with finite residuals"] == (False, True)


def test_fit_checks():
    from flycompile.experiments.fit import Fit

    def verdict(n, bad):
        s = {"fit": {"joints": {"FTi": {"evaluations": n, "failed_evaluations": bad}}}}
        return {c.name: (c.passed, c.hard) for c in Fit()._checks(s, None)}

    assert all(p for p, _ in verdict(100, 3).values())
    assert verdict(100, 30)["FTi: failed evaluations <= 10 %"] == (False, False)
    assert verdict(100, 100)["FTi: some evaluations succeeded"] == (False, True)
