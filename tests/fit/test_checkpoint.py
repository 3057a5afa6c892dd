"""flycompile.fit.checkpoint: what a resume compares (budget extension, digests, neutral settings)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flycompile.errors import FlycompileError
from flycompile.experiments.fit import FitConfig
from flycompile.fit import checkpoint
from flycompile.fit.settings import FitSettings

ROOT = Path(__file__).resolve().parents[2]
FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"
WALK = ROOT / "data" / "motions" / "walking.npz"


@pytest.mark.parametrize("w0, f0, done, w1, f1, ok", [
    (2, 2, 4, 2, 5, True),  # a finished fit continues in the fine-tuning stage
    (2, 2, 2, 2, 0, True),  # fewer fine-tuning generations, none run yet
    (2, 2, 3, 2, 0, False),  # fewer generations than done
    (2, 2, 2, 4, 2, True),  # a longer warm-up while still warming up
    (2, 2, 3, 4, 2, False),  # generation 3 ran the fine-tuning stage, it would now be warm-up
    (3, 0, 2, 1, 5, False),  # generation 2 ran the warm-up, it would now be fine-tuning
])
def test_a_budget_extends_the_run_only_if_the_sequence_is_the_same(w0, f0, done, w1, f1, ok):
    rec = {"warmup_generations": w0, "finetune_generations": f0}
    cur = {"warmup_generations": w1, "finetune_generations": f1}
    assert checkpoint.budget_extends(rec, cur, done) is ok


def _settings(config, model_digest=None, motions=None):
    model_digest = model_digest or {"spec": "leg.yaml", "sha256": "a" * 64}
    motions = motions or {w.motion: {"file": w.motion, "sha256": "b" * 64} for w in [*config.walking, *config.grooming]}
    return checkpoint.run_settings(config, "FTi", run_seed=1, joint_seed=2, model=model_digest, motions=motions)


def _ck(settings, generation=2):
    return {"group": "FTi", "generation": generation,
            "meta": {"settings": {**settings, "warmup_generations": 1, "finetune_generations": 1}}}


@pytest.mark.parametrize("change, shown", [
    ({"armature": 1e-3}, "armature: the checkpoint's run used null, this resume has 0.001"),
    ({"still_range_deg": 0.0}, "still_range_deg: the checkpoint's run used 5, this resume has 0"),
    ({"population": {"FTi": 8}}, "population.FTi: the checkpoint's run used 6, this resume has 8"),
    ({"ranges": {"via_half_width_mm": 0.01}}, ("ranges.via_half_width_mm: the checkpoint's run used 0, this resume "
                                              "has 0.01")),
    ({"grooming": [{"motion": str(WALK), "start_s": 0.1}]}, 'grooming: the checkpoint\'s run used [{"duration_s": 0.5'),
    ({"objectives": "paper+feasibility", "feasibility_margin": 2.0},
     "feasibility_margin: the checkpoint's run used 1, this resume has 2"),
])
def test_a_setting_that_changes_the_answer_is_refused(change, shown):
    base = {"population": {"FTi": 6}, "warmup_generations": 1, "finetune_generations": 1}
    rec = _settings(FitSettings(**base))
    cur = _settings(FitSettings(**{**base, **change}))
    with pytest.raises(FlycompileError, match="refused") as e:
        checkpoint.check_resume("ck.npz", _ck(rec), cur)
    assert shown in str(e.value) and "ck.npz" in str(e.value)


def test_neutral_settings_and_other_joints_entries_may_change():
    base = {"population": {"FTi": 6}, "warmup_generations": 1, "finetune_generations": 1}
    rec = _settings(FitConfig(**base))
    cur = _settings(FitConfig(**{**base, "population": {"FTi": 6, "ThC": 9}}, workers=3, scheduler="tcp://h:1",
                              resume=True, joints=["FTi", "CTr"], plots=False, progress=False, replay_fitted=False,
                              fitted_spec="x.yaml", mirror={"plane": "xy", "rename": []}))
    checkpoint.check_resume("ck.npz", _ck(rec), cur)  # no error
    # the equivalent ranges spelt out are the same ranges
    from flycompile.fit.params import Ranges

    spelt = _settings(FitSettings(**base, ranges=Ranges().model_dump()))
    checkpoint.check_resume("ck.npz", _ck(rec), spelt)


def test_a_checkpoint_made_before_feasibility_margin_resumes_with_the_default():
    """A checkpoint whose settings do not name feasibility_margin (made before the setting existed) ran with the
    muscles as they are: it resumes with the default, and is refused with another margin, naming it."""
    base = {"population": {"FTi": 6}, "warmup_generations": 1, "finetune_generations": 1,
            "objectives": "paper+feasibility"}
    old = {k: v for k, v in _settings(FitSettings(**base)).items() if k != "feasibility_margin"}
    checkpoint.check_resume("ck.npz", _ck(old), _settings(FitSettings(**base)))  # no error
    with pytest.raises(FlycompileError, match="feasibility_margin: the checkpoint's run used 1, this resume has 1.5"):
        checkpoint.check_resume("ck.npz", _ck(old), _settings(FitSettings(**base, feasibility_margin=1.5)))


def test_the_model_digest_is_the_content_not_the_path(tmp_path):
    from flycompile import load_model

    same = tmp_path / "same.yaml"
    same.write_text(f"extends: {FORELEG}\nname: another_name\n")
    edited = tmp_path / "edited.yaml"
    edited.write_text(f"extends: {FORELEG}\nmuscles:\n- name: LFTibia_flex_93434\n  tendon_slack_length: 0.06\n")
    d0, d1, d2 = (checkpoint.model_digest(load_model(p)) for p in (FORELEG, same, edited))
    assert d0["sha256"] == d1["sha256"] != d2["sha256"]
    assert d1["spec"] == str(same)


def test_a_checkpoint_without_settings_is_refused():
    with pytest.raises(FlycompileError, match="records no settings"):
        checkpoint.check_resume("ck.npz", {"group": "FTi", "generation": 1, "meta": {}}, {})
