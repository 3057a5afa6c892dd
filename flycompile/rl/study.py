"""The passive-joint-property study (Özdil, Ning et al. 2025, Fig. 5): four conditions x N seeds of `imitate`, analysed.

Owns the four conditions (as spec overrides), the sweep over local processes, and the analysis:
evaluation reward curves (mean and 5th-95th percentile across seeds), early and late windows scaled
with the budget, two-sided Mann-Whitney U tests between every pair of conditions with Holm-Bonferroni
correction (scipy), and the plots (learning curves, per-seed window dots, joint trajectories of each
condition's best seed vs the reference, time-averaged activation heatmap per condition).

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

Windows: the paper compared 2.5-3 M and 14.5-15 M of 15 M steps, i.e. the fractions [1/6, 1/5] and
[29/30, 1] of the budget; a seed's window value is its mean evaluation reward over the evaluations in
the window (if a small budget leaves a window without an evaluation, the evaluation nearest the
window's centre is used and the analysis says so).

Usage::

    python -m flycompile.rl.study run --steps 40000 --seeds 3 --parallel 2 \
        --work out/imitate_study_runs --outdir results/imitate_study
    python -m flycompile.rl.study analyse --work out/imitate_study_runs --outdir results/imitate_study

Dask (``--scheduler``) is not implemented: the sweep uses local processes (``concurrent.futures``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import FlycompileError
from ..io import atomic_write_text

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

    from ..load import load_raw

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


# ----------------------------------------------------------------------------- the sweep


def run_one(spec: str, condition: str, seed: int, config: dict, outdir: str) -> dict:
    """One training run (in a worker process) plus its final deterministic roll-out."""
    import torch

    from .. import load_model
    from ..experiments.imitate import ImitateConfig, Imitate, rollout_policy, write_rollout

    torch.set_num_threads(1)
    cfg = {**config, "condition": condition}
    out = Path(outdir)
    res = Imitate().run(load_model(spec), config=cfg, seed=seed, outdir=out)
    c = ImitateConfig.model_validate(cfg)
    from ..experiments.imitate import resolve_model

    model = resolve_model(load_model(spec), c, out)
    tr = rollout_policy(model, c, out / "checkpoints" / "latest.zip")
    write_rollout(tr, out, "final_rollout")
    return {"condition": condition, "seed": seed, **res.summary}


def run_study(*, spec=None, work: Path, steps: int, seeds: int, parallel: int, conditions=None, extra=None) -> list[dict]:
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing as mp

    from ..paths import default_spec

    spec = str(Path(spec or default_spec()).resolve())
    conditions = list(conditions or CONDITIONS)
    config = {"total_steps": steps, "n_envs": 1, "vec_env": "dummy", "progress": False, "torch_threads": 1,
              "checkpoint_every": max(steps, 1), **(extra or {})}
    jobs = [(c, s) for s in range(seeds) for c in conditions]  # seed-major: every condition gets seed 0 first
    t0 = time.perf_counter()
    out = []
    with ProcessPoolExecutor(max_workers=parallel, mp_context=mp.get_context("spawn")) as ex:
        futs = {ex.submit(run_one, spec, c, s, config, str(work / c / f"seed{s}")): (c, s) for c, s in jobs}
        from concurrent.futures import as_completed

        for f in as_completed(futs):
            r = f.result()
            out.append(r)
            print(f"[{time.perf_counter() - t0:7.1f} s] {r['condition']} seed {r['seed']}: final eval reward "
                  f"{r['final_eval_reward']:.4f} "
                  f"({r.get('steps_per_s')} steps/s)", flush=True)
    return out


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


def compare(groups: dict[str, list[float]]) -> list[dict]:
    """Two-sided Mann-Whitney U for every pair of conditions, Holm-Bonferroni across the pairs."""
    from scipy.stats import mannwhitneyu

    pairs = list(itertools.combinations(groups, 2))
    rows = []
    for a, b in pairs:
        res = mannwhitneyu(groups[a], groups[b], alternative="two-sided", method="exact")
        rows.append({"a": a, "b": b, "U": float(res.statistic), "p": float(res.pvalue),
                     "median_a": float(np.median(groups[a])), "median_b": float(np.median(groups[b]))})
    for r, adj in zip(rows, holm([r["p"] for r in rows])):
        r["p_holm"] = float(adj)
    return rows


def analyse(work: Path, outdir: Path, budget: int | None = None) -> dict:
    from ..experiments.imitate import read_csv, write_csv

    work, outdir = Path(work), Path(outdir)
    runs = {}
    for c in CONDITIONS:
        for d in sorted((work / c).glob("seed*")) if (work / c).is_dir() else []:
            if (d / "eval.csv").is_file() and (d / "summary.json").is_file():
                runs[(c, int(d.name[4:]))] = d
    if not runs:
        raise FlycompileError(f"no finished runs under {work}")
    conds = [c for c in CONDITIONS if any(k[0] == c for k in runs)]
    evals = {k: read_csv(d / "eval.csv") for k, d in runs.items()}
    if budget is None:
        budget = max(int(json.loads((d / "summary.json").read_text())["config"]["total_steps"]) for d in runs.values())
    outdir.mkdir(parents=True, exist_ok=True)
    (outdir / "runs").mkdir(exist_ok=True)
    for (c, s), d in sorted(runs.items()):  # small per-run files only (no checkpoints)
        shutil.copyfile(d / "eval.csv", outdir / "runs" / f"{c}_seed{s}_eval.csv")
    # curves on the common step grid (evaluations happen on rollout boundaries, the same for every run)
    curve_rows, curves = [], {}
    for c in conds:
        seeds = sorted(s for (cc, s) in runs if cc == c)
        grid = sorted(set.intersection(*[{int(r["step"]) for r in evals[(c, s)]} for s in seeds]))
        V = np.array([[next(r["eval_reward"] for r in evals[(c, s)] if int(r["step"]) == g) for g in grid] for s in seeds])
        mean, p5, p95 = V.mean(0), np.percentile(V, 5, axis=0), np.percentile(V, 95, axis=0)
        curves[c] = (np.array(grid), mean, p5, p95, V)
        curve_rows += [(c, g, m, a, b, len(seeds)) for g, m, a, b in zip(grid, mean, p5, p95)]
    write_csv(outdir / "curves.csv", ("condition", "step", "mean", "p5", "p95", "n_seeds"), curve_rows)
    # "gain" = late - initial evaluation: at small budgets the level is dominated by the passive dynamics
    # under the untrained policy, the gain isolates what training added
    win_rows, groups, nearest = [], {"early": {}, "late": {}, "gain": {}}, False
    for (c, s) in sorted(runs):
        st = [r["step"] for r in evals[(c, s)]]
        v = [r["eval_reward"] for r in evals[(c, s)]]
        e, ne = window_value(st, v, EARLY, budget)
        l, nl = window_value(st, v, LATE, budget)
        v0 = v[int(np.argmin(st))]
        nearest |= ne or nl
        groups["early"].setdefault(c, []).append(e)
        groups["late"].setdefault(c, []).append(l)
        groups["gain"].setdefault(c, []).append(l - v0)
        win_rows.append((c, s, v0, e, l, l - v0))
    write_csv(outdir / "windows.csv", ("condition", "seed", "initial", "early", "late", "gain"), win_rows)
    tests = {w: compare(g) for w, g in groups.items()}
    auc = {c: float(np.trapezoid(curves[c][1], curves[c][0]) / max(curves[c][0][-1] - curves[c][0][0], 1))
           for c in conds}
    fastest = {w: max(conds, key=lambda c: np.mean(groups[w][c])) for w in groups}
    order = {w: sorted(conds, key=lambda c: -np.mean(groups[w][c])) for w in groups}
    # best seed per condition (late window) and its final roll-out; activation averaged over seeds
    best, act = {}, {}
    for c in conds:
        seeds = sorted(s for (cc, s) in runs if cc == c)
        s_best = max(seeds, key=lambda s: groups["late"][c][seeds.index(s)])
        best[c] = s_best
        A = []
        for s in seeds:
            p = runs[(c, s)] / "final_rollout.csv"
            if p.is_file():
                rows = read_csv(p)
                A.append([np.mean([r[k] for r in rows[1:]]) for k in rows[0] if k.startswith("a_")])
                names = [k[2:] for k in rows[0] if k.startswith("a_")]
        if A:
            act[c] = (names, np.mean(A, axis=0))
        src = runs[(c, s_best)] / "final_rollout.csv"
        if src.is_file():
            shutil.copyfile(src, outdir / f"best_rollout_{c}.csv")
    summary = {
        "budget_steps": budget, "conditions": {c: CONDITIONS[c][0] for c in conds},
        "seeds": {c: sorted(s for (cc, s) in runs if cc == c) for c in conds},
        "windows_steps": {"early": [EARLY[0] * budget, EARLY[1] * budget], "late": [LATE[0] * budget, LATE[1] * budget]},
        "window_used_nearest_evaluation": nearest,
        "window_means": {w: {c: float(np.mean(g[c])) for c in conds} for w, g in groups.items()},
        "mean_reward_over_training": auc, "fastest": fastest, "ranking": order,
        "paper_ordering_fastest": "ADS", "agrees_with_paper_early": fastest["early"] == "ADS",
        "tests": tests, "best_seed": best,
    }
    atomic_write_text(outdir / "stats.json", json.dumps(summary, indent=2) + "\n")
    plot_study(curves, groups, act, runs, best, outdir)
    return summary


def plot_study(curves, groups, act, runs, best, outdir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..experiments.imitate import read_csv

    meta = {"Software": None}
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for i, (c, (g, m, lo, hi, _)) in enumerate(curves.items()):
        ax.plot(g, m, color=f"C{i}", label=CONDITIONS[c][0])
        ax.fill_between(g, lo, hi, color=f"C{i}", alpha=0.2, lw=0)
    ax.set_xlabel("training steps")
    ax.set_ylabel("evaluation reward per step")
    ax.legend(fontsize=8)
    ax.set_title("learning curves (mean, 5th-95th percentile across seeds)", fontsize=9)
    fig.tight_layout()
    fig.savefig(outdir / "learning_curves.png", dpi=110, metadata=meta)
    plt.close(fig)
    fig, axs = plt.subplots(1, 3, figsize=(11, 3.5))
    for ax, w in zip(axs, ("early", "late", "gain")):
        for i, c in enumerate(groups[w]):
            v = groups[w][c]
            ax.scatter(np.full(len(v), i) + np.linspace(-0.08, 0.08, len(v)), v, color=f"C{i}", s=25)
            ax.hlines(np.mean(v), i - 0.25, i + 0.25, color="k", lw=1)
        ax.set_xticks(range(len(groups[w])), list(groups[w]))
        ax.set_title(f"{w} window" if w != "gain" else "gain (late - initial)", fontsize=9)
        ax.set_ylabel("evaluation reward per step")
    fig.tight_layout()
    fig.savefig(outdir / "windows.png", dpi=110, metadata=meta)
    plt.close(fig)
    # joint trajectories of each condition's best seed
    conds = [c for c in curves if (runs[(c, best[c])] / "final_rollout.csv").is_file()]
    if conds:
        rows0 = read_csv(runs[(conds[0], best[conds[0]])] / "final_rollout.csv")
        dofs = [k[2:] for k in rows0[0] if k.startswith("q_")]
        fig, axs = plt.subplots(len(dofs), len(conds), figsize=(3 * len(conds), 1.3 * len(dofs)), sharex=True, squeeze=False)
        for ci, c in enumerate(conds):
            rows = read_csv(runs[(c, best[c])] / "final_rollout.csv")
            t = np.array([r["time_s"] for r in rows])
            for j, dname in enumerate(dofs):
                ax = axs[j, ci]
                ax.plot(t, np.degrees([r["qref_" + dname] for r in rows]), "k--", lw=0.8)
                ax.plot(t, np.degrees([r["q_" + dname] for r in rows]), color=f"C{ci}", lw=1)
                ax.tick_params(labelsize=6)
                if ci == 0:
                    ax.set_ylabel(dname.replace("joint_", ""), fontsize=6)
            axs[0, ci].set_title(f"{c} seed {best[c]}", fontsize=8)
        fig.tight_layout()
        fig.savefig(outdir / "best_seed_joints.png", dpi=100, metadata=meta)
        plt.close(fig)
    if act:
        names = next(iter(act.values()))[0]
        M = np.array([act[c][1] for c in act])
        fig, ax = plt.subplots(figsize=(8, 2.8))
        im = ax.imshow(M, aspect="auto", cmap="viridis", vmin=0)
        ax.set_yticks(range(len(act)), list(act))
        ax.set_xticks(range(len(names)), [n[:22] for n in names], rotation=70, fontsize=6, ha="right")
        fig.colorbar(im, ax=ax, label="time-averaged activation")
        fig.tight_layout()
        fig.savefig(outdir / "activation_heatmap.png", dpi=110, metadata=meta)
        plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m flycompile.rl.study", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--spec")
    r.add_argument("--steps", type=int, default=40_000)
    r.add_argument("--seeds", type=int, default=3)
    r.add_argument("--parallel", type=int, default=2)
    r.add_argument("--conditions", nargs="*")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="imitate config value (JSON)")
    r.add_argument("--work", default="out/imitate_study_runs")
    r.add_argument("--outdir", default="results/imitate_study")
    a = sub.add_parser("analyse")
    a.add_argument("--work", default="out/imitate_study_runs")
    a.add_argument("--outdir", default="results/imitate_study")
    args = p.parse_args(argv)
    if args.cmd == "run":
        extra = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
        t0 = time.perf_counter()
        run_study(spec=args.spec, work=Path(args.work), steps=args.steps, seeds=args.seeds, parallel=args.parallel,
                  conditions=args.conditions, extra=extra)
        print(f"sweep done in {time.perf_counter() - t0:.1f} s")
    s = analyse(Path(args.work), Path(args.outdir))
    print(json.dumps({k: s[k] for k in ("window_means", "fastest", "agrees_with_paper_early")}, indent=1))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
