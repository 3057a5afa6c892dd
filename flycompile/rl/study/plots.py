"""The study's figures: learning curves, per-seed window values, best seeds' joints, activation heatmap."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from flycompile.results.figures import pyplot, save_png
from flycompile.rl.files import read_csv
from flycompile.rl.study.conditions import CONDITIONS


def _cond_label(c: str, rs: list) -> str:
    lo, hi = min(r.reached for r in rs), max(r.reached for r in rs)
    span = _kfmt(hi) if lo == hi else f"{_kfmt(lo)}-{_kfmt(hi)}"
    return (f"{c} ({CONDITIONS[c][0]}): {len(rs)} seed{'s' if len(rs) != 1 else ''}, {sum(r.done for r in rs)} done, "
            f"{span} steps")


def _kfmt(n: float) -> str:
    return f"{n / 1e6:.2f} M" if n >= 1e6 else (f"{n / 1e3:.0f} k" if n >= 1e3 else f"{n:.0f}")


def plot_study(curves, groups, act, runs, best, by_cond, outdir: Path, title: str = "") -> None:
    plt = pyplot()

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
    save_png(fig, outdir / "learning_curves.png", dpi=110)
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
    save_png(fig, outdir / "windows.png", dpi=110)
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
        save_png(fig, outdir / "best_seed_joints.png", dpi=100)
    if act:
        names = next(iter(act.values()))[0]
        M = np.array([act[c][1] for c in act])
        fig, ax = plt.subplots(figsize=(8, 2.8))
        im = ax.imshow(M, aspect="auto", cmap="viridis", vmin=0)
        ax.set_yticks(range(len(act)), [f"{c} (n={act[c][2]})" for c in act], fontsize=7)
        ax.set_xticks(range(len(names)), [n[:22] for n in names], rotation=70, fontsize=6, ha="right")
        fig.colorbar(im, ax=ax, label="time-averaged activation")
        fig.tight_layout()
        save_png(fig, outdir / "activation_heatmap.png", dpi=110)
