"""Whole-leg replay of every member of one joint's final NSGA-II front, to see what the compromise rule chooses.

The fit scores each joint in isolation (the other DoFs follow the reference); the issue's measure is the
whole-leg replay (ID → SO → FD, every DoF free).  This script takes a fit's results folder, decodes every
member of ``--group``'s final non-dominated front, puts its muscle values into the fitted spec (the other
joints' muscles as fitted), replays walking and grooming with the whole leg and writes one CSV row per
member: its fit objectives, the compromise rules' picks, and the replay's R² and RMSE/range per DoF.

Run:  python scripts/fit_front_replay.py results/fit_foreleg_arm5e-5_ctr120 --group CTr [-o front_CTr_replay.csv]
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fit_dir", type=Path)
    ap.add_argument("--group", default="CTr")
    ap.add_argument("-o", "--out", type=Path)
    args = ap.parse_args(argv)

    from flycompile import load_model
    from flycompile.experiments.fit import FitConfig  # the experiment's config, as its summary.json records it
    from flycompile.fit import checkpoint
    from flycompile.fit.params import Ranges
    from flycompile.fit.problem import EvalSettings, JointEvaluator, Window, load_window
    from flycompile.fit.run import compromise_index, decode_candidate
    from flycompile.model.passive import override_passive
    from flycompile.model.transforms import set_muscle_values
    from flycompile.sim.replay import replay

    summary = json.loads((args.fit_dir / "summary.json").read_text())
    cfg = FitConfig.model_validate(summary["config"])
    spec = Path(summary["spec"])
    fitted = Path(summary["results"]["fitted_spec"])
    model = override_passive(load_model(spec), armature=cfg.armature)
    walking = [Window(w.motion, w.start_s, w.duration_s) for w in cfg.walking]
    grooming = [Window(w.motion, w.start_s, w.duration_s) for w in cfg.grooming]
    ev = JointEvaluator(model, args.group, walking=walking, grooming=grooming,
                        ranges=Ranges.model_validate(cfg.ranges), settings=EvalSettings(timestep=cfg.timestep))
    ck = checkpoint.load(args.fit_dir / "checkpoints" / f"{args.group}.npz")
    X, F, rank = ck["X"], ck["F"], ck["rank"]
    front = np.flatnonzero(rank == 0)
    best = compromise_index(F, front)
    names = [f"{k}_{d}" for k in ("mse", "one_minus_r") for d in ev.dof_names]
    rows = []
    fitted_model = load_model(fitted)  # each front member: the fitted leg with its muscles, in memory
    for n, i in enumerate(front):
        vals = decode_candidate(ev, X[i])
        muscles = {nm: {"values": (v["max_isometric_force"], v["max_contraction_velocity"],
                                   v["optimal_fiber_length"], v["tendon_slack_length"]), "path": v["path"]}
                   for nm, v in vals.items()}
        mdl = set_muscle_values(fitted_model, muscles)
        row = {"index": int(i), "compromise": int(i == best), **dict(zip(names, map(float, F[i])))}
        for kind, w in [("walking", walking[0]), ("grooming", grooming[0])]:
            mo = load_window(mdl, w)
            r = replay(mdl, mo, timestep=cfg.timestep)
            tr = r.metrics or {}
            for d, t in tr.items():
                row[f"{kind}_r2_{d}"] = t["r2"]
                row[f"{kind}_rmse_over_range_{d}"] = t["rmse_over_range"]
            row[f"{kind}_so_infeasible"] = len(r.so.infeasible)
        rows.append(row)
        ys = [row.get(f"walking_r2_{d}", np.nan) for d in ev.dof_names]
        print(f"[{n + 1}/{len(front)}] member {i}{' (compromise)' if i == best else ''}: walking R² "
              + " ".join(f"{y:.3f}" for y in ys), file=sys.stderr)
    out = args.out or args.fit_dir / f"front_{args.group}_replay.csv"
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    print(out)


if __name__ == "__main__":
    main()
