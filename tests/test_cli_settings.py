"""The command line documents itself: `run` lists the experiments, `run EXP --help` every setting, --config /
--set / --print-config, malformed --set JSON, partial mapping settings, the long-run notice."""

from __future__ import annotations

import json
import re

import pytest
import yaml
from _data import ROOT

from flycompile import plugins
from flycompile.cli import DESCRIPTIONS, SUBCOMMANDS, main
from flycompile.experiments.configdoc import field_default, nested_models

TINY = ROOT / "specs" / "tiny" / "two_link.yaml"
WALKING = str(ROOT / "data" / "motions" / "walking.npz")
#: the settings an experiment cannot run without (no default), to print a complete configuration
REQUIRED = {"replay": ["motion=" + WALKING], "ik": ["keypoints=keypoints.csv"],
            "synergy": ['inputs={"walking": "results/replay-foreleg"}']}


def _own_experiments() -> list[str]:
    """The project's experiments (a test may have put the example plugin on sys.path; its config is not ours)."""
    return [n for n, ep in plugins.describe("experiment") if ep.startswith("flycompile.")]


def _flat(text: str) -> str:
    return " ".join(text.split())


def _help(capsys, *argv) -> str:
    with pytest.raises(SystemExit) as e:
        main(list(argv))
    assert e.value.code == 0
    return capsys.readouterr().out


def _models(config) -> list:
    """The config and every model nested in its fields (VideoSettings, WindowConfig), each once."""
    out = [config]
    for m in out:
        for info in m.model_fields.values():
            out += [n for n in nested_models(info.annotation) if n not in out]
    return out


def test_run_without_an_experiment_lists_every_registered_experiment(capsys):
    assert main(["run"]) == 0
    out = capsys.readouterr().out
    names = plugins.available("experiment")
    assert len(names) >= 6
    for name in names:
        line = next((ln for ln in out.splitlines() if ln.split()[:1] == [name]), None)
        assert line is not None, f"{name} not listed:\n{out}"
        cls = plugins.load("experiment", name)
        summary = getattr(cls, "summary", None) or cls.__doc__.strip().split("\n\n")[0]
        assert _flat(summary.replace("``", "")) in _flat(line)


@pytest.mark.parametrize("experiment", ["replay", "fit", "imitate", "ik", "synergy", "momentarms"])
def test_run_exp_help_shows_every_setting_with_its_default_and_description(capsys, experiment):
    out = _help(capsys, "run", experiment, "--help")
    flat = _flat(out)
    config = plugins.load("experiment", experiment).Config
    for model in _models(config):
        # the config's own settings at indent 2; a nested model's under its heading, indented further
        where = out if model is config else out[out.index(f"      {model.__name__}"):]
        for name, info in model.model_fields.items():
            head = re.search(rf"^{'  ' if model is config else ' {8,}'}{name}: (.*)$", where, re.MULTILINE)
            assert head, f"{experiment}: setting {model.__name__}.{name} is not in --help"
            has, default = field_default(info)
            shown = json.dumps(default, ensure_ascii=False)
            assert (f"= {shown}" in head.group(1)) if has else "(required)" in head.group(1), (name, head.group(1))
            assert info.description and _flat(info.description) in flat, f"{name}: description missing from --help"
    assert re.search(r"^\s+report: bool = true", out, re.MULTILINE)  # the setting every experiment takes


def test_help_groups_the_settings_as_the_config_is(capsys):
    out = _help(capsys, "run", "replay", "--help")
    order = [out.index(s) for s in ("\nSimSettings:", "  timestep:", "\nReplaySettings:", "  exponent:",
                                    "\nReplayConfig:", "  motion:", "VideoSettings", "    speed:")]
    assert order == sorted(order)
    fit = _help(capsys, "run", "fit", "--help")
    assert fit.index("\nSimSettings:") < fit.index("\nFitSettings:") < fit.index("  population:") < \
        fit.index("\nFitConfig:") < fit.index("  fitted_spec:")


def test_every_setting_of_every_experiment_has_a_description():
    missing = [f"{e}: {m.__name__}.{n}" for e in _own_experiments()
               for m in _models(plugins.load("experiment", e).Config)
               for n, info in m.model_fields.items() if not (info.description or "").strip()]
    assert not missing, "settings without a description: " + ", ".join(missing)


def test_every_subcommand_describes_itself(capsys):
    top = (main(["--help"]), capsys.readouterr().out)[1]
    for sub in SUBCOMMANDS:
        if sub != "compile":
            assert re.search(rf"^\s+flycompile {sub}\b", top, re.MULTILINE), f"--help leaves out {sub}"
        out = _help(capsys, sub, "--help")
        assert "The `flycompile` command line." not in out
        assert _flat(DESCRIPTIONS[sub]) in _flat(out), sub
    assert len(set(DESCRIPTIONS.values())) == len(SUBCOMMANDS)


def _config(capsys, *argv) -> dict:
    assert main(["run", *argv, "--print-config"]) == 0, capsys.readouterr().err
    return yaml.safe_load(capsys.readouterr().out)


def test_config_file_then_set_then_flags(tmp_path, capsys):
    f = tmp_path / "fit.yaml"
    f.write_text("# a small fit\nwarmup_generations: 3\nfinetune_generations: 4\nworkers: 1\n")
    cfg = _config(capsys, "fit", "--config", str(f), "--set", "finetune_generations=7")
    assert (cfg["warmup_generations"], cfg["finetune_generations"], cfg["workers"]) == (3, 7, 1)
    assert cfg["penalty"] == 1e3 and cfg["report"] is True  # the rest: the defaults
    r = tmp_path / "replay.yaml"
    r.write_text(f"motion: {WALKING}\nvideo: false\nreport: false\n")
    cfg = _config(capsys, "replay", "--config", str(r), "--video")
    assert cfg["video"] is False and cfg["report"] is False  # --video does not override the file's video
    assert _config(capsys, "replay", "--config", str(r), "--set", "video=true")["video"] is True


@pytest.mark.parametrize("experiment", ["replay", "fit", "imitate", "ik", "synergy", "momentarms"])
def test_print_config_round_trips_through_config(tmp_path, capsys, experiment):
    sets = [a for s in REQUIRED.get(experiment, []) for a in ("--set", s)]
    if experiment == "replay":
        sets += ["--set", 'video={"speed": 0.25}', "--set", 'reserves={"joint_a": 3}', "--set", "frames=[0, 10]"]
    assert main(["run", experiment, *sets, "--print-config"]) == 0
    text = capsys.readouterr().out
    f = tmp_path / "cfg.yaml"
    f.write_text(text)
    assert main(["run", experiment, "--config", str(f), "--print-config"]) == 0
    assert capsys.readouterr().out == text
    data = yaml.safe_load(text)
    config = plugins.load("experiment", experiment).Config
    assert set(data) == set(config.model_fields) | {"report"}
    data.pop("report")
    assert config.model_validate(data).model_dump(mode="json") == data


def test_print_config_runs_nothing(tmp_path, capsys, monkeypatch):
    from flycompile.experiments.imitate import Imitate

    monkeypatch.setattr(Imitate, "run", lambda *a, **k: pytest.fail("--print-config ran the experiment"))
    monkeypatch.chdir(tmp_path)
    assert main(["run", "imitate", "--print-config"]) == 0
    assert capsys.readouterr().err == "" and not any(tmp_path.iterdir())


def test_config_file_errors_name_the_line_and_column(tmp_path, capsys):
    f = tmp_path / "bad.yaml"
    f.write_text("timestep: 1e-4\nwarmup_generations: zero\npopulaton: {ThC: 3}\nmutation: {ThC: high}\n")
    assert main(["run", "fit", "--config", str(f), "--print-config"]) == 1
    err = capsys.readouterr().err
    assert f"{f}:2:21: setting 'warmup_generations'" in err
    assert f"{f}:3:1: unknown setting 'populaton'" in err
    assert f"{f}:4:17: setting 'mutation.ThC'" in err
    assert "flycompile run fit --help" in err and "Traceback" not in err
    # a --set of the same key is not the file's: no file position for it
    assert main(["run", "fit", "--config", str(f), "--set", "warmup_generations=-1", "--print-config"]) == 1
    assert f"{f}:2" not in capsys.readouterr().err
    f.write_text("timestep: 1e-4\nwalking: [unclosed\n")
    assert main(["run", "fit", "--config", str(f)]) == 1
    err = capsys.readouterr().err
    assert re.search(rf"{re.escape(str(f))}:\d+:\d+: YAML syntax error", err), err
    f.write_text("- timestep\n")
    assert main(["run", "fit", "--config", str(f)]) == 1
    assert f"{f}:1:1: a settings file is a mapping" in capsys.readouterr().err
    assert main(["run", "fit", "--config", str(tmp_path / "none.yaml")]) == 1
    assert "file not found" in capsys.readouterr().err


@pytest.mark.parametrize("value, where", [('{"ThC": 10,}', 12), ("ThC:10", 1), ("{ThC: 10}", 2), ('{"ThC": 10', 11)])
def test_malformed_set_json_is_reported_as_such_with_its_position(capsys, value, where):
    assert main(["run", "fit", "--set", f"population={value}", "--print-config"]) == 1
    err = capsys.readouterr().err
    assert "--set population: the value is not valid JSON ('population' takes a mapping)" in err
    assert f"at character {where} of {value!r}" in err
    assert "Input should be a valid dictionary" not in err
    assert "--set 'population={\"ThC\": 60}'" in err  # how to quote it in a shell


def test_a_plain_word_is_still_a_string(capsys):
    cfg = _config(capsys, "fit", "--set", "scheduler=tcp://10.0.0.1:8786", "--set", "actuation=core")
    assert cfg["scheduler"] == "tcp://10.0.0.1:8786"
    assert _config(capsys, "ik", "--set", "keypoints=k.csv", "--set", "leg=LF")["leg"] == "LF"
    # a list setting whose validator takes a comma list: the word is its value, not malformed JSON
    assert _config(capsys, "momentarms", "--set", "protocols=mid,default")["protocols"] == ["mid", "default"]


def test_a_misspelt_or_missing_setting_names_the_one_meant(capsys):
    assert main(["run", "fit", "--set", "populaton=3", "--print-config"]) == 1
    err = capsys.readouterr().err
    assert "'populaton': did you mean 'population'? NSGA-II population size per muscle group" in err
    assert main(["run", "replay", "--print-config"]) == 1
    assert "required: motion; give it with --set motion=..." in capsys.readouterr().err


def test_partial_per_group_settings_merge_with_the_paper_defaults():
    from flycompile.experiments.fit import FitConfig
    from flycompile.fit.settings import PAPER_CROSSOVER, PAPER_MUTATION, PAPER_POPULATION

    c = FitConfig(population={"CTr": 60}, mutation={"FTi": 0.9})
    assert c.population == {**PAPER_POPULATION, "CTr": 60}
    assert c.mutation == {**PAPER_MUTATION, "FTi": 0.9} and c.crossover == PAPER_CROSSOVER
    # a fitted group with no value (not given, not among the defaults) is refused, never given a made-up number
    with pytest.raises(ValueError, match="no value for the joint group Tar"):
        FitConfig(joints=["ThC", "Tar"], population={"Tar": 10}, mutation={"Tar": 0.5})
    ok = FitConfig(joints=["Tar"], population={"Tar": 10}, mutation={"Tar": 0.5}, crossover={"Tar": 0.4})
    assert ok.population["Tar"] == 10


def test_partial_ranges_keep_their_defaults_and_unknown_keys_are_refused(capsys):
    from flycompile.fit.params import Ranges

    cfg = _config(capsys, "fit", "--set", 'ranges={"force": [0.5, 2]}')
    r = Ranges.model_validate(cfg["ranges"])
    assert r.force == (0.5, 2.0) and r.velocity == Ranges().velocity
    assert main(["run", "fit", "--set", 'ranges={"forces": [0.5, 2]}', "--print-config"]) == 1
    assert "valid keys: force, velocity" in capsys.readouterr().err


def test_the_fit_reads_no_fallback_operator_values():
    """The per-group operators come from the validated config only (was: `.get(group, 100)`)."""
    import inspect

    from flycompile.fit import run

    src = inspect.getsource(run.fit_joint)
    assert "population[group]" in src and not re.search(r"\.get\(group,", src)


def _run_recording_stderr(monkeypatch, capsys, cls, argv):
    """main(argv) with the experiment's run replaced by a stub; the stderr printed before the run started."""
    from flycompile.experiments.base import Result

    seen = []

    def fake_run(self, model, *, config=None, seed=0, outdir, overwrite=False):
        seen.append(capsys.readouterr().err)
        return Result(name=self.name, outdir=outdir, summary={}, seconds=0.0)

    monkeypatch.setattr(cls, "run", fake_run)
    assert main(argv) == 0
    assert len(seen) == 1
    return seen[0]


def test_a_long_run_says_how_long_before_it_starts(monkeypatch, capsys, tmp_path):
    from flycompile.experiments.fit import SECONDS_PER_EVALUATION, Fit
    from flycompile.experiments.imitate import TRAIN_STEPS_PER_S, Imitate

    err = _run_recording_stderr(monkeypatch, capsys, Imitate, ["run", "imitate", str(TINY), "-o", str(tmp_path)])
    hours = 15e6 / TRAIN_STEPS_PER_S / 3600
    assert 6 < hours < 10  # the paper's budget is a working day on one core
    assert f"imitate: expect this run to take about {hours:.1f} h" in err and "total_steps" in err
    short = ["run", "imitate", str(TINY), "-o", str(tmp_path), "--set", "total_steps=4096"]
    assert _run_recording_stderr(monkeypatch, capsys, Imitate, short) == ""
    # fit: the defaults (10 generations) take minutes and say nothing; the paper's 43 generations say so
    fit = ["run", "fit", str(TINY), "-o", str(tmp_path), "--set", "workers=2"]
    assert _run_recording_stderr(monkeypatch, capsys, Fit, fit) == ""
    err = _run_recording_stderr(monkeypatch, capsys, Fit, fit + ["--set", "finetune_generations=33",
                                                                 "--set", "warmup_generations=10"])
    minutes = 19780 * SECONDS_PER_EVALUATION / 2 / 60  # the default windows
    assert f"fit: expect this run to take about {minutes:.0f} min" in err and "19,780 evaluations" in err
    # longer windows take proportionally longer: twice the grooming window, 0.448 + 1.0 s of motion
    longer = fit + ["--set", "finetune_generations=33", "--set", "warmup_generations=10", "--set",
                    'grooming=[{"motion": "data/motions/grooming_bout1.npz", "duration_s": 1.0}]']
    err = _run_recording_stderr(monkeypatch, capsys, Fit, longer)
    minutes2 = minutes * (0.448 + 1.0) / 0.948
    assert f"fit: expect this run to take about {minutes2:.0f} min" in err and "1.4 s of motion" in err


def test_run_exp_help_of_an_unknown_experiment_names_the_available_ones(capsys):
    out = _help(capsys, "run", "replya", "--help")
    assert "Unknown experiment 'replya'" in out and "Did you mean 'replay'" in out
