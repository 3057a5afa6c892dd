"""The `imitate` experiment (tiny PPO run, checkpoint, resume, evaluate) and the study's statistics and analysis."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from flycompile import load_model  # noqa: E402
from flycompile.errors import FlycompileError  # noqa: E402
from flycompile.experiments.imitate import Imitate, eval_start_frames, write_csv  # noqa: E402
from flycompile.paths import default_spec  # noqa: E402
from flycompile.rl import study  # noqa: E402

TINY = {"total_steps": 256, "n_steps": 128, "batch_size": 64, "n_epochs": 2, "net_arch": [16, 16], "n_envs": 1,
        "eval_every": 128, "eval_episodes": 1, "progress": False, "torch_threads": 1}


@pytest.fixture(scope="module")
def model():
    return load_model(default_spec())


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_tiny_ppo_run_checkpoints_and_resumes(model, tmp_path):
    out = tmp_path / "run"
    r = Imitate().run(model, config=TINY, seed=3, outdir=out)
    assert r.summary["steps"] == 256 and r.summary["resumed_from"] is None
    assert (out / "checkpoints" / "latest.zip").is_file() and (out / "checkpoints" / "ppo_000000256.zip").is_file()
    rows = _rows(out / "eval.csv")
    assert [int(x["step"]) for x in rows] == [0, 128, 256]
    assert all(0 <= float(x["eval_reward"]) <= 1 for x in rows)
    assert any((out / "tb").rglob("events.out.tfevents*"))
    r2 = Imitate().run(model, config={**TINY, "total_steps": 384, "resume": True}, seed=3, outdir=out)
    assert r2.summary["resumed_from"] == 256 and r2.summary["steps"] == 384
    steps = [int(x["step"]) for x in _rows(out / "eval.csv")]
    assert steps == [0, 128, 256, 384]
    ev = Imitate().run(model, config={"evaluate": str(out / "checkpoints" / "latest.zip")}, seed=0, outdir=out / "ev")
    assert {"rollout.csv", "rollout_joints.png", "rollout_activation.png"} <= set(ev.summary["files"])
    roll = _rows(out / "ev" / "rollout.csv")
    assert len(roll) == 225 and 0 <= ev.summary["mean_reward"] <= 1


def test_config_errors(model, tmp_path):
    with pytest.raises(FlycompileError, match="unknown setting 'totl_steps'"):
        Imitate().run(model, config={"totl_steps": 5}, outdir=tmp_path)
    with pytest.raises(FlycompileError, match="resume: no checkpoint"):
        Imitate().run(model, config={**TINY, "resume": True}, outdir=tmp_path / "none")
    with pytest.raises(FlycompileError, match="evaluate: no checkpoint"):
        Imitate().run(model, config={"evaluate": str(tmp_path / "x.zip")}, outdir=tmp_path / "e")
    with pytest.raises(FlycompileError, match="unknown passive condition"):
        Imitate().run(model, config={**TINY, "condition": "XYZ"}, outdir=tmp_path / "c")


def test_eval_start_frames():
    f = eval_start_frames(225, 4)
    assert f[0] == 0 and f[-1] == 111 and len(f) == 4


def test_conditions_as_model_transforms_and_as_spec_files(model, tmp_path):
    data = study.study_data(default_spec())  # specs/drosophila/data/study.yaml
    assert data.path.name == "study.yaml" and data.spring_ref["joint_LFTibia_pitch"] == 2.0
    for c, (_, damp, stiff) in study.CONDITIONS.items():
        m = study.condition_model(model, c)  # in memory
        for d in m.dofs:
            assert d.armature == 5e-4 and d.damping == (0.02 if damp else 0.0) and d.stiffness == (0.4 if stiff else 0.0)
            assert d.spring_ref == data.spring_ref[d.name]
        assert m.muscles == model.muscles and m.bodies == model.bodies
        # the same condition kept as a spec file (the derived-spec writer) lowers to the same Model
        assert load_model(study.condition_spec(default_spec(), c, tmp_path / f"{c}.yaml")).dofs == m.dofs
    assert study.condition_model(model, "ADS").dofs == model.dofs  # the bundled foreleg is the ADS condition
    assert study.condition_model(model, None) is model


def test_conditions_need_the_species_data(tmp_path):
    from flycompile.model.derived import passive_spec_text

    # a spec outside specs/drosophila that extends the foreleg finds its data through the extends chain
    p = tmp_path / "leg.yaml"
    p.write_text(passive_spec_text(base_spec=default_spec(), out_path=p, values={}, source="test"))
    assert study.study_data(load_model(p)).path == study.study_data(default_spec()).path
    alone = tmp_path / "alone.yaml"  # a leg of another species without a data file
    alone.write_text((default_spec().parent.parent / "tiny" / "two_link.yaml").read_text())
    with pytest.raises(FlycompileError, match="no species study data"):
        study.condition_model(load_model(alone), "A")
    # its own data file: the conditions work for it, on its own DoFs
    (tmp_path / "data").mkdir()
    m = load_model(alone)
    dof = m.dof_names[0]
    (tmp_path / "data" / "study.yaml").write_text(
        f"source: test\npassive: {{armature: 1.0e-3, damping: 0.1, stiffness: 2.0, spring_ref: {{{dof}: 0.25}}}}\n"
        "tracked_bodies: []\n")
    got = study.condition_model(m, "AS").dof(dof)
    assert (got.armature, got.damping, got.stiffness, got.spring_ref) == (1e-3, 0.0, 2.0, 0.25)


def test_holm():
    adj = study.holm([0.01, 0.04, 0.03, 0.005])
    np.testing.assert_allclose(adj, [0.03, 0.06, 0.06, 0.02])
    assert list(study.holm([0.5, 0.9])) == [1.0, 1.0]


def test_mann_whitney_and_windows():
    rows = study.compare({"a": [1.0, 2.0, 3.0], "b": [4.0, 5.0, 6.0], "c": [1.5, 2.5, 3.5]})
    ab = next(r for r in rows if (r["a"], r["b"]) == ("a", "b"))
    assert ab["U"] == 0.0 and ab["p"] == pytest.approx(0.1)  # exact: 2/20, two-sided
    assert all(r["p_holm"] >= r["p"] for r in rows)
    v, nearest = study.window_value([0, 100, 200, 300], [0.1, 0.2, 0.3, 0.4], (0.25, 0.5), 600)
    assert (v, nearest) == (pytest.approx(0.35), False)
    v, nearest = study.window_value([0, 300], [0.1, 0.4], (0.21, 0.29), 1000)
    assert (v, nearest) == (0.4, True)


def test_analyse_synthetic_runs(tmp_path):
    """The analysis on fake runs: ADS learns fastest by construction."""
    from flycompile.experiments.imitate import EVAL_COLUMNS

    work = tmp_path / "work"
    rng = np.random.default_rng(0)
    slope = {"A": 1.0, "AD": 2.0, "ADS": 4.0, "AS": 3.0}
    for c in study.CONDITIONS:
        for s in range(3):
            d = work / c / f"seed{s}"
            d.mkdir(parents=True)
            steps = np.arange(0, 6001, 500)
            rew = 0.1 + slope[c] * steps / 6000 * 0.1 + 0.005 * rng.standard_normal(len(steps))
            write_csv(d / "eval.csv", EVAL_COLUMNS, [(int(t), r, 0.1, 0.1, 1.0, r, 1, 0.0) for t, r in zip(steps, rew)])
            (d / "summary.json").write_text(json.dumps({"config": {"total_steps": 6000}}))
    s = study.analyse(work, tmp_path / "out")
    assert s["fastest"] == {"early": "ADS", "late": "ADS", "gain": "ADS"} and s["agrees_with_paper_early"]
    assert len(s["tests"]["late"]) == 6
    for f in ("curves.csv", "windows.csv", "stats.json", "learning_curves.png", "windows.png"):
        assert (tmp_path / "out" / f).is_file()
