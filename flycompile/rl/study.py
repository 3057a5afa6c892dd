"""The passive-joint-property study (Özdil, Ning et al. 2025, Fig. 5): four conditions x N seeds of `imitate`, analysed.

Owns the four conditions (as spec overrides), the resumable sweep (local processes, or Dask distributed
with ``--scheduler``), and the analysis: evaluation reward curves (mean and 5th-95th percentile across
seeds), early and late windows scaled with the budget, two-sided Mann-Whitney U tests between every pair
of conditions with Holm-Bonferroni correction (scipy), and the plots (learning curves, per-seed window
dots, joint trajectories of each condition's best seed vs the reference, time-averaged activation
heatmap per condition).  The analysis works on a partial study and says how far each condition got.

Conditions (values: the data README's facts about the paper's MuJoCo variants: armature 5e-4 g mm^2 in
all, damping 0.02 uN mm s/rad, stiffness 0.4 uN mm/rad with spring references
(-0.11, 0.35, 0.5, -0.1, -2.8, 0, 2.0) rad in the foreleg's DoF order); each is a spec file that
``extends`` the base spec and restates every DoF of every joint (``extends`` replaces nested lists, so
the DoF list is copied from the base with the passive fields set):

=======  ===================================
``A``    armature only
``AD``   armature + damping
``ADS``  armature + damping + stiffness (the bundled foreleg's own values)
``AS``   armature + stiffness
=======  ===================================

The sweep.  ``WORK/study.json`` records the study (spec, conditions, seeds, budget, training config);
every run lives in ``WORK/<condition>/seed<k>/`` (the `imitate` outputs: ``eval.csv``,
``checkpoints/latest.zip`` every ``checkpoint_every`` steps, ``tb/``, ``summary.json``, then
``final_rollout.csv`` and ``result.json``, the marker of a finished run).  ``--resume`` continues a
study: finished runs are skipped, runs with a checkpoint resume from it, the rest start; ``--steps``
larger than the recorded budget extends every run (resuming from its checkpoint), ``--seeds`` /
``--conditions`` add runs.  The training config must match the recorded one (except budget, evaluation
and checkpoint cadence).  Runs are ordered seed-major so an interrupted study stays balanced across
conditions.  Each run is one process with one torch thread (benchmarks/bench_imitate.py: 2 threads
per process are no faster on this 2-core machine and far slower when the other core is busy; two
single-thread runs in parallel give ~2x the aggregate throughput).  With ``--scheduler ADDRESS`` the
runs are Dask tasks; ``WORK`` must then be on a filesystem the workers share, and workers should run
one thread each (``dask worker ADDRESS --nthreads 1 --nworkers 2``).  The analysis is re-run after each
finished run and every ``--analyse-every`` seconds.

Windows: the paper compared 2.5-3 M and 14.5-15 M of 15 M steps, i.e. the fractions [1/6, 1/5] and
[29/30, 1] of the budget; a seed's window value is its mean evaluation reward over the evaluations in
the window (if a small budget leaves a window without an evaluation, the evaluation nearest the
window's centre is used and the analysis says so).  A seed enters a window only once it has been
evaluated past the window's end; ``gain`` = late window - initial evaluation.

Usage (from the repository root; ``nice -n 19`` so the study uses only idle CPU)::

    nice -n 19 python -m flycompile.rl.study run --steps 102400 --seeds 5 --parallel 2
    nice -n 19 python -m flycompile.rl.study run --resume                 # continue (same budget)
    nice -n 19 python -m flycompile.rl.study run --resume --steps 1024000  # extend every run
    python -m flycompile.rl.study status
    python -m flycompile.rl.study analyse [--budget N]

Defaults: ``--work results/imitate_study/runs --outdir results/imitate_study``.
"""

from __future__ import annotations

import argparse
import datetime
import io
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.io import atomic_write_bytes, atomic_write_text

ARMATURE = 5e-4  # g mm^2
DAMPING = 0.02  # uN mm s/rad
STIFFNESS = 0.4  # uN mm/rad
#: spring references (rad) per DoF of the paper's foreleg (data README), by DoF name
SPRING_REF = {"joint_LFCoxa_yaw": -0.11, "joint_LFCoxa_pitch": 0.35, "joint_LFCoxa_roll": 0.5,
              "joint_LFTrochanter_yaw": -0.1, "joint_LFTrochanter_pitch": -2.8, "joint_LFTrochanter_roll": 0.0,
              "joint_LFTibia_pitch": 2.0}
CONDITIONS = {  # name: (label, damping on, stiffness on)
    "A": ("armature", False, False),
    "AD": ("armature + damping", True, False),
    "ADS": ("armature + damping + stiffness", True, True),
    "AS": ("armature + stiffness", False, True),
}
SOURCE = "Özdil, Ning et al. 2025, MuJoCo variants (FlyMimic); ../shared/data/README.md"
EARLY = (1 / 6, 1 / 5)
LATE = (29 / 30, 1.0)
WINDOWS = {"early": EARLY, "late": LATE}
DEFAULT_WORK = "results/imitate_study/runs"
DEFAULT_OUTDIR = "results/imitate_study"
MANIFEST = "study.json"
#: training config of every run unless given (`--set`); the rest are ImitateConfig's (the paper's) defaults
RUN_DEFAULTS = {"actuation": "native", "n_envs": 2, "vec_env": "dummy", "torch_threads": 1, "progress": False,
                "tensorboard": True, "keep_checkpoints": 0}
#: config keys that may differ between invocations of one study (cadence and bookkeeping, not training)
MUTABLE = {"total_steps", "eval_every", "checkpoint_every", "keep_checkpoints", "progress", "tensorboard", "resume",
           "torch_threads", "condition"}


# ----------------------------------------------------------------------------- conditions as spec overrides


def condition_overrides(condition: str) -> dict:
    """{dof name: {armature, damping, stiffness, spring_ref}} of a condition."""
    if condition not in CONDITIONS:
        raise FlycompileError(f"unknown passive condition '{condition}'. Available: {', '.join(CONDITIONS)}")
    _, damp, stiff = CONDITIONS[condition]
    return {d: {"armature": ARMATURE, "damping": DAMPING if damp else 0.0, "stiffness": STIFFNESS if stiff else 0.0,
                "spring_ref": ref} for d, ref in SPRING_REF.items()}


def condition_spec(base_spec: str | Path, condition: str, path: str | Path) -> Path:
    """Write the spec that ``extends`` `base_spec` with the passive properties of `condition`; returns its path."""
    import yaml

    from flycompile.spec.load import load_raw

    base_spec, path = Path(base_spec).resolve(), Path(path)
    data, _ = load_raw(base_spec)
    over = condition_overrides(condition)
    joints = []
    seen = set()
    for j in data.get("joints") or []:
        dofs = []
        for d in j.get("dofs") or []:
            d = dict(d)
            if d.get("name") in over:
                d.update(over[d["name"]])
                seen.add(d["name"])
            dofs.append(d)
        if dofs:
            joints.append({"name": j["name"], "dofs": dofs})
    missing = sorted(set(over) - seen)
    if missing:
        raise FlycompileError(f"{base_spec}: the passive conditions are defined for the foreleg's DoFs; missing {missing}")
    label = CONDITIONS[condition][0]
    head = (f"# Passive condition {condition} ({label}) of the imitation study, written by flycompile.rl.study.\n"
            f"# Values: {SOURCE}.\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    rel = os.path.relpath(base_spec, path.parent.resolve())
    body = yaml.safe_dump({"extends": rel, "joints": joints}, sort_keys=False, allow_unicode=True, width=120)
    atomic_write_text(path, head + body)
    return path


# ----------------------------------------------------------------------------- one run


def run_dir(work: Path, condition: str, seed: int) -> Path:
    return Path(work) / condition / f"seed{seed}"


def run_state(outdir: Path, budget: int) -> str:
    """'done' (trained to >= budget and rolled out), 'partial' (has a checkpoint) or 'new'."""
    outdir = Path(outdir)
    res = outdir / "result.json"
    if res.is_file() and (outdir / "final_rollout.csv").is_file():
        try:
            if int(json.loads(res.read_text())["steps"]) >= budget:
                return "done"
        except (ValueError, KeyError):  # a damaged marker: redo the end of the run
            pass
    return "partial" if (outdir / "checkpoints" / "latest.zip").is_file() else "new"


def checkpoint_interval(budget: int, n_steps: int = 2048) -> int:
    """Checkpoint every ~1/10 of the budget in whole rollouts, between 1 and 10 rollouts (<= ~1 min lost)."""
    k = min(10, max(1, round(budget / 10 / n_steps)))
    return int(k * n_steps)


def run_one(spec: str, condition: str, seed: int, config: dict, outdir: str, budget: int) -> dict:
    """One training run to `budget` steps (fresh, resumed or skipped, decided from what is on disk) + its roll-out.

    Runs in a worker process (local pool or Dask); deciding the state here makes a retried task resume.
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # before torch is first imported in this process
    out = Path(outdir)
    state = run_state(out, budget)
    if state == "done":
        r = json.loads((out / "result.json").read_text())
        return {**r, "status": "skipped"}
    import torch

    from flycompile import load_model
    from flycompile.experiments.imitate import Imitate, ImitateConfig, resolve_model, rollout_policy, write_rollout

    torch.set_num_threads(int(config.get("torch_threads", 1)) or 1)
    if state == "new":  # a restart (e.g. a fresh clone without checkpoints): drop the outputs of an older budget
        for old in [out / "result.json", *out.glob("final_rollout*")]:
            old.unlink(missing_ok=True)
    cfg = {**config, "condition": condition, "total_steps": int(budget), "resume": state == "partial"}
    res = Imitate().run(load_model(spec), config=cfg, seed=seed, outdir=out)
    c = ImitateConfig.model_validate(cfg)
    model = resolve_model(load_model(spec), c, out)
    tr = rollout_policy(model, c, out / "checkpoints" / "latest.zip")
    write_rollout(tr, out, "final_rollout")
    result = {"condition": condition, "seed": seed, "budget": int(budget), **res.summary,
              "final_rollout_reward": float(np.mean(tr["reward"][1:])),
              "finished": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    atomic_write_text(out / "result.json", json.dumps(result, indent=2) + "\n")  # written last: the done marker
    return {**result, "status": "resumed" if state == "partial" else "new"}


# ----------------------------------------------------------------------------- the sweep


def _rel(p: Path) -> str:
    from flycompile.paths import ROOT

    p = Path(p).resolve()
    try:
        return str(p.relative_to(ROOT))
    except ValueError:
        return str(p)


def _abs(p: str) -> Path:
    from flycompile.paths import ROOT

    q = Path(p)
    return q if q.is_absolute() else ROOT / q


def read_manifest(work: Path) -> dict | None:
    p = Path(work) / MANIFEST
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except ValueError as e:
        raise FlycompileError(f"{p}: not valid JSON ({e})") from None


def plan_study(*, work: Path, spec=None, steps=None, seeds=None, conditions=None, extra=None, resume=False,
               command=None) -> dict:
    """Create or update WORK/study.json (checking a resumed study's config) and return it."""
    from flycompile.experiments.imitate import ImitateConfig
    from flycompile.paths import default_spec

    work = Path(work)
    old = read_manifest(work)
    if old is not None and not resume:
        raise FlycompileError(f"{work} already holds a study ({MANIFEST}: {old['budget']} steps x {old['seeds']} seeds); "
                              "pass --resume to continue or extend it, or choose another --work")
    if old is None and resume:
        raise FlycompileError(f"--resume: no study at {work} (no {MANIFEST}); run without --resume to start one")
    old = old or {}
    conditions = list(conditions or old.get("conditions") or CONDITIONS)
    for c in conditions:
        condition_overrides(c)  # validates the name
    if old.get("conditions"):
        conditions = list(old["conditions"]) + [c for c in conditions if c not in old["conditions"]]
    seeds = int(seeds if seeds is not None else old.get("seeds", 3))
    seeds = max(seeds, int(old.get("seeds", 0)))
    budget = int(steps if steps is not None else old.get("budget", 40_960))
    if seeds < 1 or budget < 1:
        raise FlycompileError("--seeds and --steps must be >= 1")
    spec_path = Path(spec).resolve() if spec else (_abs(old["spec"]) if old.get("spec") else Path(default_spec()).resolve())
    if not spec_path.is_file():
        raise FlycompileError(f"spec not found: {spec_path}")
    config = {**RUN_DEFAULTS, **(old.get("config") or {}), **(extra or {})} if old else {**RUN_DEFAULTS, **(extra or {})}
    config.pop("total_steps", None)
    try:
        cfg = ImitateConfig.model_validate({**config, "total_steps": budget})
    except Exception as e:  # noqa: BLE001 - pydantic's message names the key
        raise FlycompileError(f"invalid run config: {e}") from None
    if cfg.evaluate is not None:
        raise FlycompileError("the study trains; 'evaluate' is not a run setting")
    if old:
        full_new = cfg.model_dump(mode="json")
        try:
            full_old = ImitateConfig.model_validate({**old["config"], "total_steps": budget}).model_dump(mode="json")
        except Exception as e:  # noqa: BLE001 - any validation problem, reported as such
            raise FlycompileError(f"--resume: the study's recorded config is no longer valid: {e}") from None
        diff = {k: (full_old[k], full_new[k]) for k in full_new if k not in MUTABLE and full_old.get(k) != full_new[k]}
        if diff:
            raise FlycompileError("--resume: the training config differs from the study's "
                                  + ", ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in diff.items()))
        if _rel(spec_path) != old["spec"]:
            raise FlycompileError(f"--resume: the study's spec is {old['spec']}, not {_rel(spec_path)}")
    # record the complete config (not only what differs from today's defaults), so that a later change of
    # a default cannot silently alter a resumed study; checkpoint_every only if it was chosen explicitly
    config = {k: v for k, v in cfg.model_dump(mode="json").items()
              if k not in ("total_steps", "resume", "condition", "evaluate") and (k != "checkpoint_every" or k in config)}
    history = list(old.get("history", [])) + [{
        "time": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"), "budget": budget,
        "seeds": seeds, "conditions": conditions, "command": command}]
    manifest = {"format": 1, "spec": _rel(spec_path), "conditions": conditions, "seeds": seeds, "budget": budget,
                "config": config, "history": history}
    work.mkdir(parents=True, exist_ok=True)
    atomic_write_text(work / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return manifest


def _log(t0: float, msg: str) -> None:
    print(f"[{datetime.datetime.now().strftime('%H:%M:%S')} +{time.perf_counter() - t0:8.1f} s] {msg}", flush=True)


def run_study(*, work: Path, spec=None, steps=None, seeds=None, parallel: int = 2, scheduler: str | None = None,
              conditions=None, extra=None, resume: bool = False, outdir: Path | None = None,
              analyse_every: float = 1800.0, command=None) -> dict:
    """Run (or continue) the sweep; returns {"runs": [...], "failed": [...], "manifest": ...}.

    ``parallel``: local worker processes (1 = in this process); ``scheduler``: a Dask scheduler address
    instead.  ``outdir``: re-analyse there after each finished run and every ``analyse_every`` s.
    """
    work = Path(work).resolve()
    man = plan_study(work=work, spec=spec, steps=steps, seeds=seeds, conditions=conditions, extra=extra,
                     resume=resume, command=command)
    spec_path, budget, config = str(_abs(man["spec"])), int(man["budget"]), dict(man["config"])
    # checkpoint cadence follows the budget unless set explicitly (it is not part of the recorded config)
    config.setdefault("checkpoint_every", checkpoint_interval(budget, int(config.get("n_steps", 2048))))
    jobs = [(c, s) for s in range(man["seeds"]) for c in man["conditions"]]  # seed-major: balanced when cut short
    t0 = time.perf_counter()
    states = {j: run_state(run_dir(work, *j), budget) for j in jobs}
    counts = {k: sum(v == k for v in states.values()) for k in ("done", "partial", "new")}
    where = f"Dask scheduler {scheduler}" if scheduler else (f"{parallel} local processes" if parallel > 1 else "this process")
    _log(t0, f"study {work}: {len(jobs)} runs x {budget} steps ({counts['done']} done, {counts['partial']} to resume, "
             f"{counts['new']} new) on {where}")
    results, failed = [], []
    last_analysis = time.perf_counter()

    def analyse_now(reason):
        nonlocal last_analysis
        last_analysis = time.perf_counter()
        if outdir is None:
            return
        try:
            analyse(work, outdir)
            _log(t0, f"analysis written to {outdir} ({reason})")
        except Exception as e:  # noqa: BLE001 - the sweep must not die of a plotting problem
            _log(t0, f"analysis failed: {type(e).__name__}: {e}")

    def report(job, fut_result=None, exc=None):
        c, s = job
        if exc is not None:
            failed.append({"condition": c, "seed": s, "error": f"{type(exc).__name__}: {exc}"})
            _log(t0, f"{c} seed {s}: FAILED {type(exc).__name__}: {exc}")
            return
        r = fut_result
        results.append(r)
        fe = r.get("final_eval_reward")
        _log(t0, f"{c} seed {s}: {r['status']}; {r.get('steps')} steps, final eval reward "
                 f"{'n/a' if fe is None else f'{fe:.4f}'} ({r.get('steps_per_s')} steps/s in this invocation)")
        if r["status"] != "skipped" and time.perf_counter() - last_analysis > min(analyse_every, 30.0):
            analyse_now(f"after {c} seed {s}")  # throttled: quick runs (tests) only get the final analysis

    todo = [j for j in jobs if states[j] != "done"]
    for j in jobs:
        if states[j] == "done":
            results.append({**json.loads((run_dir(work, *j) / "result.json").read_text()), "status": "skipped"})
    args = lambda j: (spec_path, j[0], j[1], config, str(run_dir(work, *j)), budget)
    if scheduler:
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover
            raise FlycompileError("--scheduler needs dask[distributed] (the 'fit' extra)") from None
        client = Client(scheduler)
        pool = None
        futs = {client.submit(run_one, *args(j), key=f"imitate-{j[0]}-seed{j[1]}-{budget}-{os.getpid()}-{time.time_ns()}",
                              pure=False): j for j in todo}
    elif parallel > 1 and len(todo) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        client = None
        # spawn: torch and MuJoCo must not be forked from a parent that may hold their threads
        pool = ProcessPoolExecutor(max_workers=min(parallel, len(todo)), mp_context=mp.get_context("spawn"))
        futs = {pool.submit(run_one, *args(j)): j for j in todo}
    else:
        client = pool = None
        futs = {}
        for j in todo:
            try:
                report(j, run_one(*args(j)))
            except Exception as e:  # noqa: BLE001 - as in the pools: a failed run is reported, the others go on
                report(j, exc=e)
    try:
        pending = dict(futs)
        while pending:
            for f in [f for f in pending if f.done()]:
                j = pending.pop(f)
                try:
                    report(j, f.result())
                except Exception as e:  # noqa: BLE001 - a failed run is reported, the others go on
                    report(j, exc=e)
            if pending:
                if time.perf_counter() - last_analysis > analyse_every:
                    analyse_now("periodic")
                time.sleep(2.0)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        if client is not None:
            client.close()
    _log(t0, f"sweep finished: {len(results)} runs ok, {len(failed)} failed")
    analyse_now("end of sweep")
    return {"runs": results, "failed": failed, "manifest": man}


# ----------------------------------------------------------------------------- analysis


def holm(pvalues) -> np.ndarray:
    """Holm-Bonferroni adjusted p-values (step-down, monotone, capped at 1)."""
    p = np.asarray(pvalues, dtype=float)
    m = len(p)
    order = np.argsort(p, kind="stable")
    adj = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, (m - rank) * p[i])
        adj[i] = min(1.0, running)
    return adj


def window_value(steps, values, frac, budget) -> tuple[float, bool]:
    """Mean of `values` at `steps` inside [frac0, frac1]·budget; (value, True if the nearest evaluation was used)."""
    steps, values = np.asarray(steps, dtype=float), np.asarray(values, dtype=float)
    lo, hi = frac[0] * budget, frac[1] * budget
    inside = (steps >= lo) & (steps <= hi)
    if inside.any():
        return float(np.mean(values[inside])), False
    return float(values[np.argmin(np.abs(steps - 0.5 * (lo + hi)))]), True


def compare(groups: dict[str, list[float]], min_n: int = 2) -> list[dict]:
    """Two-sided Mann-Whitney U for every pair of conditions, Holm-Bonferroni across the pairs tested.

    A pair where a condition has fewer than `min_n` values is listed untested (U, p None).
    """
    from scipy.stats import mannwhitneyu

    rows = []
    for a, b in itertools.combinations(groups, 2):
        ga, gb = list(groups[a]), list(groups[b])
        row = {"a": a, "b": b, "n_a": len(ga), "n_b": len(gb),
               "median_a": float(np.median(ga)) if ga else None, "median_b": float(np.median(gb)) if gb else None}
        if min(len(ga), len(gb)) < min_n:
            row.update(U=None, p=None, p_holm=None, note=f"untested: fewer than {min_n} seeds")
        else:
            res = mannwhitneyu(ga, gb, alternative="two-sided", method="exact")
            row.update(U=float(res.statistic), p=float(res.pvalue))
        rows.append(row)
    tested = [r for r in rows if r["p"] is not None]
    for r, adj in zip(tested, holm([r["p"] for r in tested]) if tested else []):
        r["p_holm"] = float(adj)
    return rows


@dataclass
class RunData:
    condition: str
    seed: int
    path: Path
    steps: np.ndarray
    reward: np.ndarray
    done: bool  # trained to the analysed budget and rolled out

    @property
    def reached(self) -> int:
        return int(self.steps.max())


def collect_runs(work: Path, budget: int | None = None) -> tuple[dict, int, dict | None]:
    """{(condition, seed): RunData} of every run with an evaluation, the budget analysed, the manifest."""
    from flycompile.experiments.imitate import read_csv

    work = Path(work)
    man = read_manifest(work)
    found = {}
    for c in CONDITIONS:
        for d in sorted((work / c).glob("seed*")) if (work / c).is_dir() else []:
            if not d.name[4:].isdigit() or not (d / "eval.csv").is_file():
                continue
            rows = read_csv(d / "eval.csv")
            if rows:
                found[(c, int(d.name[4:]))] = (d, rows)
    if not found:
        raise FlycompileError(f"no runs with evaluations under {work}")
    if budget is None:
        if man is not None:
            budget = int(man["budget"])
        else:  # a study written without a manifest: the largest per-run budget
            totals = []
            for d, _ in found.values():
                if (d / "summary.json").is_file():
                    totals.append(int(json.loads((d / "summary.json").read_text())["config"]["total_steps"]))
            budget = max(totals) if totals else max(max(r["step"] for r in rows) for _, rows in found.values())
    runs = {}
    for (c, s), (d, rows) in found.items():
        st = np.array([r["step"] for r in rows])
        rw = np.array([r["eval_reward"] for r in rows])
        # done for this analysis: evaluated at the budget (a finished run, or one past an analysed --budget)
        finished = st.max() >= budget or run_state(d, budget) == "done"
        runs[(c, s)] = RunData(c, s, d, st, rw, bool(finished))
    return runs, int(budget), man


def _cond_label(c: str, rs: list[RunData]) -> str:
    lo, hi = min(r.reached for r in rs), max(r.reached for r in rs)
    span = _kfmt(hi) if lo == hi else f"{_kfmt(lo)}-{_kfmt(hi)}"
    return (f"{c} ({CONDITIONS[c][0]}): {len(rs)} seed{'s' if len(rs) != 1 else ''}, {sum(r.done for r in rs)} done, "
            f"{span} steps")


def _kfmt(n: float) -> str:
    return f"{n / 1e6:.2f} M" if n >= 1e6 else (f"{n / 1e3:.0f} k" if n >= 1e3 else f"{n:.0f}")


def analyse(work: Path, outdir: Path, budget: int | None = None) -> dict:
    """Analyse every run under `work` (finished or not) into `outdir`; returns the summary (+ tests)."""
    from flycompile.experiments.imitate import read_csv, write_csv

    work, outdir = Path(work).resolve(), Path(outdir).resolve()
    runs, budget, man = collect_runs(work, budget)
    n_steps = int(((man or {}).get("config") or {}).get("n_steps", 2048))
    conds = [c for c in CONDITIONS if any(k[0] == c for k in runs)]
    by_cond = {c: [runs[k] for k in sorted(runs) if k[0] == c] for c in conds}
    outdir.mkdir(parents=True, exist_ok=True)
    if (outdir / "runs").resolve() != work:  # work elsewhere: keep a copy of the small per-run files
        for (c, s), r in sorted(runs.items()):
            atomic_write_bytes(outdir / "runs" / f"{c}_seed{s}_eval.csv", (r.path / "eval.csv").read_bytes())
    # curves on the union of evaluation steps (<= budget); each point over the seeds evaluated there
    curve_rows, curves = [], {}
    for c in conds:
        rs = by_cond[c]
        # up to the budget plus the last rollout's overshoot (training stops on a rollout boundary)
        grid = sorted({int(t) for r in rs for t in r.steps if t < budget + n_steps})
        m, lo, hi, n = [], [], [], []
        for g in grid:
            v = np.array([r.reward[r.steps == g][0] for r in rs if (r.steps == g).any()])
            m.append(v.mean()), lo.append(np.percentile(v, 5)), hi.append(np.percentile(v, 95)), n.append(len(v))
        curves[c] = tuple(np.array(x) for x in (grid, m, lo, hi, n))
        curve_rows += list(zip([c] * len(grid), grid, m, lo, hi, n))
    write_csv(outdir / "curves.csv", ("condition", "step", "mean", "p5", "p95", "n_seeds"), curve_rows)
    # windows: a seed counts once evaluated past the window's end
    wins = {w: (f[0] * budget, f[1] * budget) for w, f in WINDOWS.items()}
    groups = {"early": {c: [] for c in conds}, "late": {c: [] for c in conds}, "gain": {c: [] for c in conds}}
    seeds_in = {w: {c: [] for c in conds} for w in groups}
    win_rows, nearest = [], False
    for (c, s), r in sorted(runs.items()):
        v0 = float(r.reward[np.argmin(r.steps)])
        vals = {}
        for w, (lo_, hi_) in wins.items():
            if r.reached >= hi_ * (1 - 1e-9) or r.done:
                val, ne = window_value(r.steps, r.reward, WINDOWS[w], budget)
                nearest |= ne
                vals[w] = val
        if "late" in vals:
            vals["gain"] = vals["late"] - v0
        for w in groups:
            if w in vals:
                groups[w][c].append(vals[w])
                seeds_in[w][c].append(s)
        win_rows.append((c, s, r.reached, int(r.done), v0, *(vals.get(w, math.nan) for w in ("early", "late", "gain"))))
    write_csv(outdir / "windows.csv", ("condition", "seed", "steps_reached", "done", "initial", "early", "late", "gain"),
              win_rows)
    tests = {w: compare({c: g[c] for c in conds}) for w, g in groups.items()}
    present = {w: [c for c in conds if groups[w][c]] for w in groups}
    means = {w: {c: float(np.mean(groups[w][c])) for c in present[w]} for w in groups}
    order = {w: sorted(present[w], key=lambda c: -means[w][c]) for w in groups}
    fastest = {w: (order[w][0] if order[w] else None) for w in groups}
    # mean reward over [0, S], S = the progress every run has reached (comparable across partial runs)
    s_common = min(r.reached for r in runs.values())
    auc = {}
    for c in conds:
        per = []
        for r in by_cond[c]:
            k = r.steps <= s_common
            if k.sum() >= 2:
                per.append(float(np.trapezoid(r.reward[k], r.steps[k]) / max(r.steps[k].max() - r.steps[k].min(), 1)))
        auc[c] = float(np.mean(per)) if per else None
    # best seed per condition (late window, else last evaluation) among rolled-out runs; activations over them
    best, act = {}, {}
    for c in conds:
        rolled = [r for r in by_cond[c] if (r.path / "final_rollout.csv").is_file()]
        if not rolled:
            continue
        late, late_seeds = groups["late"][c], seeds_in["late"][c]
        b = max(rolled, key=lambda r: late[late_seeds.index(r.seed)] if r.seed in late_seeds
                else float(r.reward[np.argmax(r.steps)]))
        best[c] = b.seed
        atomic_write_bytes(outdir / f"best_rollout_{c}.csv", (b.path / "final_rollout.csv").read_bytes())
        A, names = [], None
        for r in rolled:
            rows = read_csv(r.path / "final_rollout.csv")
            names = [k[2:] for k in rows[0] if k.startswith("a_")]
            A.append([np.mean([x["a_" + n] for x in rows[1:]]) for n in names])
        act[c] = (names, np.mean(A, axis=0), len(rolled))
    expected = ([(c, s) for s in range(int(man["seeds"])) for c in man["conditions"]] if man else sorted(runs))
    n_done = sum(runs[k].done for k in runs)
    partial = n_done < len(expected)
    status = {c: {"label": CONDITIONS[c][0], "seeds": [r.seed for r in by_cond[c]],
                  "seeds_done": [r.seed for r in by_cond[c] if r.done],
                  "steps_reached": {str(r.seed): r.reached for r in by_cond[c]},
                  "n_seeds_in_window": {w: len(groups[w][c]) for w in groups}} for c in conds}
    summary = {
        "study": str(_rel(work)), "budget_steps": budget, "partial": partial,
        "runs_expected": len(expected), "runs_done": n_done, "runs_started": len(runs),
        "actuation": (man or {}).get("config", {}).get("actuation"),
        "config": (man or {}).get("config"),
        "conditions": status,
        "windows_steps": {w: list(v) for w, v in wins.items()},
        "window_used_nearest_evaluation": nearest,
        "window_means": means, "ranking": order, "fastest": fastest,
        "mean_reward_over_common_progress": {"steps": s_common, "by_condition": auc},
        "paper_ordering_fastest": "ADS",
        "agrees_with_paper_early": (fastest["early"] == "ADS") if len(present["early"]) == len(CONDITIONS) else None,
        "best_seed": best,
        "files": ["curves.csv", "windows.csv", "stats.json", "learning_curves.png", "windows.png",
                  "best_seed_joints.png", "activation_heatmap.png"] + [f"best_rollout_{c}.csv" for c in best],
    }
    stats = {"budget_steps": budget, "partial": partial, "windows_steps": summary["windows_steps"],
             "test": "two-sided Mann-Whitney U (exact), Holm-Bonferroni over the condition pairs tested",
             "seeds_in_window": seeds_in, "values": groups, "window_means": means, "tests": tests}
    atomic_write_text(outdir / "stats.json", json.dumps(stats, indent=2) + "\n")
    atomic_write_text(outdir / "summary.json", json.dumps(summary, indent=2) + "\n")
    title = (f"partial study: {n_done} of {len(expected)} runs finished, budget {_kfmt(budget)} steps" if partial
             else f"{len(expected)} runs x {_kfmt(budget)} steps")
    plot_study(curves, groups, act, runs, best, by_cond, outdir, title)
    return {**summary, "tests": tests}


def _savefig(fig, path: Path, dpi: int) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    atomic_write_bytes(path, buf.getvalue())


def plot_study(curves, groups, act, runs, best, by_cond, outdir: Path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flycompile.experiments.imitate import read_csv

    cidx = {c: i for i, c in enumerate(CONDITIONS)}
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for c, (g, m, lo, hi, n) in curves.items():
        col = f"C{cidx[c]}"
        ax.plot(g, m, color=col, label=_cond_label(c, by_cond[c]))
        k = n >= 2  # a percentile band needs seeds
        ax.fill_between(g, np.where(k, lo, np.nan), np.where(k, hi, np.nan), color=col, alpha=0.2, lw=0)
    ax.set_xlabel("training steps")
    ax.set_ylabel("evaluation reward per step")
    ax.legend(fontsize=7)
    ax.set_title("learning curves (mean, 5th-95th percentile across seeds)" + (f"\n{title}" if title else ""), fontsize=9)
    fig.tight_layout()
    _savefig(fig, outdir / "learning_curves.png", 110)
    plt.close(fig)
    fig, axs = plt.subplots(1, 3, figsize=(11, 3.6))
    for ax, w in zip(axs, ("early", "late", "gain")):
        conds = list(groups[w])
        for i, c in enumerate(conds):
            v = groups[w][c]
            if v:
                ax.scatter(np.full(len(v), i) + np.linspace(-0.08, 0.08, len(v)), v, color=f"C{cidx[c]}", s=25)
                ax.hlines(np.mean(v), i - 0.25, i + 0.25, color="k", lw=1)
        ax.set_xticks(range(len(conds)), [f"{c}\nn={len(groups[w][c])}" for c in conds], fontsize=8)
        ax.set_title(f"{w} window" if w != "gain" else "gain (late - initial)", fontsize=9)
        ax.set_ylabel("evaluation reward per step")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    _savefig(fig, outdir / "windows.png", 110)
    plt.close(fig)
    # joint trajectories of each condition's best seed
    conds = [c for c in curves if c in best]
    if conds:
        rows0 = read_csv(runs[(conds[0], best[conds[0]])].path / "final_rollout.csv")
        dofs = [k[2:] for k in rows0[0] if k.startswith("q_")]
        fig, axs = plt.subplots(len(dofs), len(conds), figsize=(3 * len(conds), 1.3 * len(dofs)), sharex=True, squeeze=False)
        for ci, c in enumerate(conds):
            r = runs[(c, best[c])]
            rows = read_csv(r.path / "final_rollout.csv")
            t = np.array([x["time_s"] for x in rows])
            for j, dname in enumerate(dofs):
                ax = axs[j, ci]
                ax.plot(t, np.degrees([x["qref_" + dname] for x in rows]), "k--", lw=0.8)
                ax.plot(t, np.degrees([x["q_" + dname] for x in rows]), color=f"C{cidx[c]}", lw=1)
                ax.tick_params(labelsize=6)
                if ci == 0:
                    ax.set_ylabel(dname.replace("joint_", ""), fontsize=6)
            steps = (json.loads((r.path / "result.json").read_text()).get("steps", r.reached)
                     if (r.path / "result.json").is_file() else r.reached)  # the roll-out's own checkpoint
            axs[0, ci].set_title(f"{c} seed {best[c]} ({_kfmt(steps)} steps)", fontsize=8)
        fig.tight_layout()
        _savefig(fig, outdir / "best_seed_joints.png", 100)
        plt.close(fig)
    if act:
        names = next(iter(act.values()))[0]
        M = np.array([act[c][1] for c in act])
        fig, ax = plt.subplots(figsize=(8, 2.8))
        im = ax.imshow(M, aspect="auto", cmap="viridis", vmin=0)
        ax.set_yticks(range(len(act)), [f"{c} (n={act[c][2]})" for c in act], fontsize=7)
        ax.set_xticks(range(len(names)), [n[:22] for n in names], rotation=70, fontsize=6, ha="right")
        fig.colorbar(im, ax=ax, label="time-averaged activation")
        fig.tight_layout()
        _savefig(fig, outdir / "activation_heatmap.png", 110)
        plt.close(fig)


def status_table(work: Path) -> str:
    """One line per run: condition, seed, state, steps evaluated."""
    work = Path(work)
    man = read_manifest(work)
    if man is None:
        raise FlycompileError(f"no study at {work} (no {MANIFEST})")
    from flycompile.experiments.imitate import read_csv

    budget = int(man["budget"])
    lines = [f"study {work}: budget {budget} steps, {man['seeds']} seeds, conditions {' '.join(man['conditions'])}"]
    for s in range(int(man["seeds"])):
        for c in man["conditions"]:
            d = run_dir(work, c, s)
            st = run_state(d, budget)
            ev = read_csv(d / "eval.csv") if (d / "eval.csv").is_file() else []
            lines.append(f"  {c:4s} seed {s}: {st:8s} {int(ev[-1]['step']) if ev else 0:>9d} steps evaluated")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m flycompile.rl.study", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run, resume or extend the sweep, then analyse")
    r.add_argument("--spec", help="base spec (default: the bundled foreleg; a resumed study keeps its own)")
    r.add_argument("--steps", type=int, help="budget per run (default 40960; resumed: the recorded budget)")
    r.add_argument("--seeds", type=int, help="seeds per condition (default 3; resumed: the recorded number)")
    r.add_argument("--parallel", type=int, default=2, help="local worker processes (1 = in this process)")
    r.add_argument("--scheduler", help="Dask scheduler address (tcp://HOST:PORT) instead of local processes")
    r.add_argument("--conditions", nargs="*", help=f"subset of {' '.join(CONDITIONS)}")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="imitate config value (JSON)")
    r.add_argument("--resume", action="store_true", help="continue the study in --work (skip finished runs, "
                   "resume partial ones; a larger --steps extends them)")
    r.add_argument("--analyse-every", type=float, default=1800.0, help="seconds between analyses while waiting")
    r.add_argument("--work", default=DEFAULT_WORK)
    r.add_argument("--outdir", default=DEFAULT_OUTDIR)
    a = sub.add_parser("analyse", help="analyse the runs (finished or not)")
    a.add_argument("--work", default=DEFAULT_WORK)
    a.add_argument("--outdir", default=DEFAULT_OUTDIR)
    a.add_argument("--budget", type=int, help="analyse as if the budget were this (default: the study's)")
    st = sub.add_parser("status", help="state of every run")
    st.add_argument("--work", default=DEFAULT_WORK)
    args = p.parse_args(argv)
    try:
        if args.cmd == "status":
            print(status_table(Path(args.work)))
            return 0
        if args.cmd == "run":
            extra = {}
            for item in args.set:
                if "=" not in item:
                    raise FlycompileError(f"--set expects KEY=VALUE, got '{item}'")
                k, v = item.split("=", 1)
                try:
                    extra[k] = json.loads(v)
                except ValueError:
                    extra[k] = v
            out = run_study(work=Path(args.work), spec=args.spec, steps=args.steps, seeds=args.seeds,
                            parallel=args.parallel, scheduler=args.scheduler, conditions=args.conditions, extra=extra,
                            resume=args.resume, outdir=Path(args.outdir), analyse_every=args.analyse_every,
                            command=" ".join(sys.argv[1:]) if argv is None else " ".join(argv))
            if out["failed"]:
                print(f"{len(out['failed'])} run(s) failed; fix the cause and re-run with --resume", file=sys.stderr)
                return 1
            s = json.loads((Path(args.outdir) / "summary.json").read_text())
        else:
            s = analyse(Path(args.work), Path(args.outdir), budget=args.budget)
    except FlycompileError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(json.dumps({k: s[k] for k in ("budget_steps", "partial", "runs_done", "runs_expected", "window_means",
                                        "fastest", "agrees_with_paper_early")}, indent=1))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
