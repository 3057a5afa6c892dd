"""A run owns its results folder (flycompile.results.folder): the lock, the staging folder swapped in when the run
finished, recovery of an interrupted swap, resume files, foreign folders; with a small experiment of the test's own,
then with replay and fit as a user runs them (kill -9 included)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from flycompile.errors import FlycompileError
from flycompile.experiments.base import Experiment, ExperimentConfig
from flycompile.results import folder as rf

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "specs" / "tiny" / "two_link.yaml"
WALKING = ROOT / "data" / "motions" / "walking.npz"
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "backends"),
                                                       os.environ.get("PYTHONPATH", "")])}


class WritesConfig(ExperimentConfig):
    files: tuple[str, ...] = ("a.txt", "b.txt")
    fail: bool = False
    resume: bool = False
    input: str | None = None  # a file the run reads


class Writes(Experiment):
    """Writes the named files (and a checkpoint), or fails after writing them."""

    name = "writes"
    Config = WritesConfig
    needs = ()
    resume_files = ("checkpoints",)

    def _run(self, model, cfg, rng, outdir):
        (outdir / "checkpoints").mkdir(exist_ok=True)
        ck = outdir / "checkpoints" / "state.txt"
        before = ck.read_text() if ck.is_file() else ""
        from flycompile.io import atomic_write_text

        atomic_write_text(ck, before + "x")  # resume files are replaced, never changed in place
        for f in cfg.files:
            (outdir / f).write_text(f)
        if cfg.fail:
            raise FlycompileError("writes: failed on purpose")
        return {"checkpoint": str(ck), "resumed": before}


MODEL = SimpleNamespace(name="m", source=None)


def _names(d: Path) -> set[str]:
    return {p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file()}


def _beside(d: Path) -> list[str]:
    return sorted(p.name for p in d.parent.iterdir() if p.name.startswith(f".{d.name}."))


def test_a_run_is_swapped_in_whole_and_a_rerun_with_fewer_outputs_leaves_none_of_the_old(tmp_path):
    out = tmp_path / "res"
    r = Writes().run(MODEL, config={"files": ["a.txt", "b.txt"]}, outdir=out)
    assert r.outdir == out and _names(out) == {"a.txt", "b.txt", "checkpoints/state.txt", "summary.json", "report.html"}
    # paths the run recorded point into the folder it became, not into its staging folder
    assert r.summary["checkpoint"] == str(out / "checkpoints" / "state.txt")
    assert json.loads((out / "summary.json").read_text())["results"]["checkpoint"] == r.summary["checkpoint"]
    assert ".res.partial" not in (out / "report.html").read_text() and _beside(out) == []
    Writes().run(MODEL, config={"files": ["a.txt"]}, outdir=out)
    assert _names(out) == {"a.txt", "checkpoints/state.txt", "summary.json", "report.html"}  # no b.txt
    assert _beside(out) == []  # no lock, staging or old folder left


def test_a_failed_run_keeps_the_previous_results_and_leaves_no_folder(tmp_path):
    class NoCheckpoint(Writes):
        resume_files = ()

    new = tmp_path / "a" / "b" / "res"
    with pytest.raises(FlycompileError, match="on purpose"):
        NoCheckpoint().run(MODEL, config={"fail": True}, outdir=new)
    assert not (tmp_path / "a").exists()  # neither the folder nor the parents it created
    out = tmp_path / "res"
    Writes().run(MODEL, config={"files": ["a.txt"]}, outdir=out)
    before = {n: (out / n).read_bytes() for n in _names(out)}
    with pytest.raises(FlycompileError, match="on purpose"):
        NoCheckpoint().run(MODEL, config={"files": ["c.txt"], "fail": True}, outdir=out)
    assert {n: (out / n).read_bytes() for n in _names(out)} == before and _beside(out) == []


def test_a_failed_run_keeps_its_resume_files_for_a_resume_and_a_fresh_run_discards_them(tmp_path):
    out = tmp_path / "res"
    with pytest.raises(FlycompileError):
        Writes().run(MODEL, config={"fail": True}, outdir=out)
    assert not out.exists() and _names(rf.staging_path(out)) == {"a.txt", "b.txt", "checkpoints/state.txt"}
    r = Writes().run(MODEL, config={"resume": True, "files": ["a.txt"]}, outdir=out)
    assert r.summary["resumed"] == "x" and "b.txt" not in _names(out)  # continued; the killed run's other files gone
    # a resume of the finished run starts from hard links to its resume files; the finished run is untouched
    # until the resumed one is swapped in
    with pytest.raises(FlycompileError):
        Writes().run(MODEL, config={"resume": True, "fail": True}, outdir=out)
    assert (out / "checkpoints" / "state.txt").read_text() == "xx"
    assert (rf.staging_path(out) / "checkpoints" / "state.txt").read_text() == "xxx"
    assert Writes().run(MODEL, config={"resume": True}, outdir=out).summary["resumed"] == "xxx"
    staging = rf.staging_path(out)
    with rf.open_folder(out, resume=True, resume_files=("checkpoints",)) as f:
        assert os.path.samestat(os.stat(f.staging / "checkpoints" / "state.txt"),
                                os.stat(out / "checkpoints" / "state.txt"))  # a hard link, not a copy
    # left without a commit holding only links of the finished run's files: nothing to keep (the next resume
    # starts from the finished run again); the finished run is untouched
    assert not staging.exists() and (out / "checkpoints" / "state.txt").read_text() == "xxxx"
    with pytest.raises(FlycompileError):
        Writes().run(MODEL, config={"fail": True}, outdir=out)
    Writes().run(MODEL, config={}, outdir=out)  # not a resume: the stale staging folder is discarded
    assert (out / "checkpoints" / "state.txt").read_text() == "x"


def test_an_input_inside_the_output_folder_is_refused(tmp_path):
    """e.g. `imitate --evaluate OUT/checkpoints/latest.zip -o OUT`: the swap would delete the checkpoint."""
    out = tmp_path / "res"
    Writes().run(MODEL, outdir=out)
    before = _names(out)
    with pytest.raises(FlycompileError, match=r"setting 'input' names .*inside the output folder"):
        Writes().run(MODEL, config={"input": str(out / "checkpoints" / "state.txt")}, outdir=out)
    assert _names(out) == before
    Writes().run(MODEL, config={"input": str(out / "checkpoints" / "state.txt")}, outdir=out / "ev")  # beside: fine



def test_an_output_setting_inside_the_output_folder_is_not_refused(tmp_path):
    """A setting the experiment declares an output (fit's fitted_spec) names a file the previous run left in the
    folder: a rerun is not refused, while the same path given as an input still is."""

    class WritesOut(Writes):
        output_settings = ("input",)

    out = tmp_path / "res"
    Writes().run(MODEL, outdir=out)
    WritesOut().run(MODEL, config={"input": str(out / "a.txt")}, outdir=out)
    with pytest.raises(FlycompileError, match=r"setting 'input' names"):
        Writes().run(MODEL, config={"input": str(out / "a.txt")}, outdir=out)


def test_into_staging_maps_paths_inside_the_target_only(tmp_path, monkeypatch):
    """A path inside the target (given relative or absolute, or through a symlink to the target) goes to the same
    place in the staging folder; any other path, or a folder that is not a staging folder, is left as it is."""
    monkeypatch.chdir(tmp_path)
    staging = rf.staging_path(Path("out"))
    assert rf.into_staging("out/x.yaml", staging) == staging / "x.yaml"
    assert rf.into_staging(tmp_path / "out" / "sub" / "x.yaml", staging) == staging / "sub" / "x.yaml"
    assert rf.into_staging("out/../out/x.yaml", staging.resolve()) == staging.resolve() / "x.yaml"
    assert rf.into_staging("elsewhere/x.yaml", staging) == Path("elsewhere/x.yaml")
    assert rf.into_staging("outer/x.yaml", staging) == Path("outer/x.yaml")  # a name that only starts like it
    assert rf.into_staging("out/x.yaml", Path("out")) == Path("out/x.yaml")  # not a staging folder
    (tmp_path / "out").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "out")
    assert rf.into_staging("link/x.yaml", staging) == staging / "x.yaml"


def _hold_lock(target: Path, then: str) -> subprocess.Popen:
    code = ("import os, signal, sys, time\nfrom flycompile.results.folder import FolderLock\n"
            f"lock = FolderLock({str(target)!r}, 'the holder').acquire()\nprint('locked', flush=True)\n"
            + ("os.kill(os.getpid(), signal.SIGKILL)\n" if then == "die" else "time.sleep(60)\n"))
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=ENV)
    assert p.stdout.readline().strip() == "locked"
    return p


def test_a_second_run_into_a_folder_in_use_is_refused(tmp_path, capsys):
    from flycompile.cli import main

    out = tmp_path / "res"
    holder = _hold_lock(out, "hold")
    try:
        with pytest.raises(rf.FolderInUse, match=rf"in use by the holder \(pid {holder.pid} on .+, started 20"):
            Writes().run(MODEL, outdir=out)
        assert not out.exists()
        assert main(["run", "momentarms", str(TINY), "-o", str(out), "--set", "points=3"]) == 1
        err = capsys.readouterr().err
        assert f"pid {holder.pid}" in err and "Traceback" not in err
    finally:
        holder.kill()
        holder.wait()
    Writes().run(MODEL, outdir=out)  # the holder is gone: the lock is free again
    assert (out / "summary.json").is_file()


def test_a_lock_left_by_a_killed_run_is_taken_over(tmp_path, capsys):
    out = tmp_path / "res"
    dead = _hold_lock(out, "die")
    assert dead.wait() == -signal.SIGKILL and rf.lock_path(out).is_file()  # the killed run's lock file is left
    Writes().run(MODEL, outdir=out)
    err = capsys.readouterr().err
    assert "taking over the lock of a run that ended without releasing it" in err and f"pid {dead.pid}" in err
    assert (out / "summary.json").is_file() and not rf.lock_path(out).exists()


def test_an_interrupted_swap_is_finished_by_the_next_run(tmp_path):
    """kill -9 between the renames of a commit: the target or .ready holds complete results at every moment."""
    out = tmp_path / "res"
    Writes().run(MODEL, config={"files": ["old.txt"]}, outdir=out)
    ready, old = out.parent / ".res.ready", out.parent / ".res.old"
    for state in ("ready beside target", "target moved aside", "old not yet deleted"):
        (out.parent / ".new").mkdir()
        (out.parent / ".new" / "summary.json").write_text('{"experiment": "writes"}')
        (out.parent / ".new" / "new.txt").write_text(state)
        if state == "ready beside target":
            os.rename(out.parent / ".new", ready)
        elif state == "target moved aside":
            os.rename(out.parent / ".new", ready)
            os.rename(out, old)
        else:
            os.rename(out, old)
            os.rename(out.parent / ".new", out)
        assert rf.committed(out) in (out, ready)
        assert (rf.committed(out) / "new.txt").read_text() == state  # what the study reads meanwhile
        rf.recover(out)
        assert (out / "new.txt").read_text() == state and not ready.exists() and not old.exists()
        for p in out.iterdir():
            p.unlink()
        (out / "summary.json").write_text('{"experiment": "writes"}')


def test_foreign_folders_files_and_the_current_folder_are_refused(tmp_path, monkeypatch, capsys):
    from flycompile.cli import main

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("my work")
    with pytest.raises(FlycompileError, match=r"not empty and not a flycompile results folder .*thesis.tex.*--overwrite"):
        Writes().run(MODEL, outdir=mine)
    assert (mine / "thesis.tex").read_text() == "my work" and _beside(mine) == []
    assert main(["run", "momentarms", str(TINY), "-o", str(mine), "--set", "points=3"]) == 1
    Writes().run(MODEL, outdir=mine, overwrite=True)
    assert not (mine / "thesis.tex").exists() and (mine / "summary.json").is_file()
    # -o naming a file: exit 1, not an internal error
    f = tmp_path / "notes.txt"
    f.write_text("x")
    capsys.readouterr()
    assert main(["run", "momentarms", str(TINY), "-o", str(f), "--set", "points=3"]) == 1
    assert "is a file, not a folder" in capsys.readouterr().err and f.read_text() == "x"
    # the current folder, its parents and the home folder: refused even with --overwrite
    work = tmp_path / "here" / "deep"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    for o in (".", "..", str(tmp_path)):
        with pytest.raises(FlycompileError, match="current folder"):
            Writes().run(MODEL, outdir=o, overwrite=True)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    (tmp_path / "home").mkdir()
    with pytest.raises(FlycompileError, match="home folder"):
        Writes().run(MODEL, outdir=tmp_path / "home", overwrite=True)
    assert work.is_dir() and not list(work.iterdir())


# ----------------------------------------------------------------------------- with the real experiments


@pytest.fixture(scope="module")
def foreleg():
    from flycompile import load_model
    from flycompile.paths import default_spec

    return load_model(default_spec())


REPLAY = {"motion": str(WALKING), "frames": [0, 10], "reserves": 1.0, "progress": False, "plots": False}
FD_FILES = {"angles.csv", "angles_simulated.sto", "forward_activations.csv"}


def _replay_pair(foreleg, out: Path) -> dict:
    """The files of a complete replay with forward dynamics ('previous'), then of one without ('new')."""
    from flycompile.experiments.replay import Replay

    files = {}
    for which, forward in (("previous", True), ("new", False)):
        Replay().run(foreleg, config={**REPLAY, "forward": forward}, outdir=out)
        files[which] = _names(out)
    return files


def test_a_replay_rerun_without_forward_dynamics_leaves_no_old_files(tmp_path, foreleg):
    out = tmp_path / "replay"
    files = _replay_pair(foreleg, out)
    assert FD_FILES <= files["previous"] and not FD_FILES & files["new"]
    assert files["new"] < files["previous"] and json.loads((out / "summary.json").read_text())["config"]["forward"] is False


def _replay_cmd(out: Path, forward: bool) -> list[str]:
    sets = [f"{k}={json.dumps(v) if not isinstance(v, str) else v}" for k, v in {**REPLAY, "forward": forward}.items()]
    return [sys.executable, "-m", "flycompile.cli", "run", "replay", "-o", str(out), *sum((["--set", s] for s in sets), [])]


def _coherent(out: Path, files: dict) -> str | None:
    """'previous' / 'new' when ``out`` holds exactly one run's complete results, else None."""
    try:
        forward = json.loads((out / "summary.json").read_text())["config"]["forward"]
    except (OSError, ValueError, KeyError):
        return None
    which = "previous" if forward else "new"
    return which if _names(out) == files[which] else None


def test_kill_9_during_a_replay_leaves_the_previous_or_the_new_complete_results(tmp_path, foreleg):
    import random
    import shutil

    out, keep = tmp_path / "replay", tmp_path / "previous"
    files = _replay_pair(foreleg, out)
    from flycompile.experiments.replay import Replay

    Replay().run(foreleg, config={**REPLAY, "forward": True}, outdir=out)
    shutil.copytree(out, keep)
    t0 = time.monotonic()  # one uninterrupted run in a subprocess: how long a run takes here
    subprocess.run(_replay_cmd(out, False), env=ENV, check=True, capture_output=True)
    duration = time.monotonic() - t0
    assert _coherent(out, files) == "new"
    rng = random.Random(15)
    for _ in range(3):  # seeded random moments over the whole run (start-up, work, writing, swap)
        shutil.rmtree(out)
        shutil.copytree(keep, out)
        p = subprocess.Popen(_replay_cmd(out, False), env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.2, duration))
        p.send_signal(signal.SIGKILL)
        p.wait()
        rf.recover(out)  # what the next run into the folder does first
        state = _coherent(out, files)
        assert state is not None, f"incoherent after kill -9: {sorted(_names(out))}"
        if state == "previous":  # untouched, byte for byte
            assert all((out / n).read_bytes() == (keep / n).read_bytes() for n in files["previous"])


def test_resume_from_a_killed_fits_staging_folder(tmp_path, foreleg):
    """kill -9 of a fit after generation 2: its checkpoint is in the staging folder, and a resume there gives the
    uninterrupted run's population."""
    import numpy as np

    from flycompile.experiments.fit import Fit
    from flycompile.fit import checkpoint

    cfg = {"joints": ["FTi"], "population": {"FTi": 6}, "warmup_generations": 2, "finetune_generations": 2,
           "walking": [{"motion": str(WALKING), "duration_s": 0.03}],
           "grooming": [{"motion": str(ROOT / "data" / "motions" / "grooming_bout1.npz"), "duration_s": 0.03}],
           "workers": 1, "progress": False, "plots": False, "replay_fitted": False}
    out = tmp_path / "split"
    code = ("import os, signal, sys, json\nfrom flycompile import load_model\nfrom flycompile.paths import "
            "default_spec\nfrom flycompile.experiments.fit import Fit\nexp = Fit()\n"
            "exp.callback = lambda g, gen: gen == 2 and os.kill(os.getpid(), signal.SIGKILL)\n"
            f"exp.run(load_model(default_spec()), config=json.loads(sys.argv[1]), seed=7, outdir={str(out)!r})\n")
    p = subprocess.run([sys.executable, "-c", code, json.dumps(cfg)], env=ENV, capture_output=True, text=True)
    assert p.returncode == -signal.SIGKILL, p.stderr
    assert not out.exists()
    assert checkpoint.load(rf.staging_path(out) / "checkpoints" / "FTi.npz")["generation"] == 2
    res = Fit().run(foreleg, config={**cfg, "resume": True}, seed=7, outdir=out)
    Fit().run(foreleg, config=cfg, seed=7, outdir=tmp_path / "full")
    ck, full = (checkpoint.load(d / "checkpoints" / "FTi.npz") for d in (out, tmp_path / "full"))
    assert ck["generation"] == full["generation"] == 4
    np.testing.assert_array_equal(ck["X"], full["X"])
    np.testing.assert_array_equal(ck["F"], full["F"])
    assert Path(res.summary["fitted_spec"]).parent == out and Path(res.summary["fitted_spec"]).is_file()
    assert _beside(out) == []
