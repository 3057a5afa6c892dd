"""Objectives of a fixed set of fit candidates, to compare two checkouts (a speed change must not change them).

``record``: per joint (ThC, CTr, FTi), ``--candidates`` seeded random candidates (the spec's own values first)
evaluated as the fit evaluates a generation (chunks of :data:`flycompile.fit.problem.CHUNK`), and the objectives
F, failure flags and reasons and the simulated angles q written to an ``.npz``.  ``compare A.npz B.npz``: per
array the max absolute and relative difference, whether the NaN pattern (failures) and the bits agree.

Run (each checkout on its own PYTHONPATH):
    python benchmarks/fit_equivalence.py record OUT.npz [--settings '{...}'] [--candidates 12] [--seed 1]
    python benchmarks/fit_equivalence.py compare A.npz B.npz
``--settings '{"max_deviation_rad": 0.15}'`` (with the run's) makes every candidate fail part-way, which checks
the failure path (which candidates stop, when, and why) too.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"


def record(args) -> None:
    from flycompile import load_model
    from flycompile.fit.problem import JointEvaluator, population_chunks
    from flycompile.fit.run import fit_setup
    from flycompile.fit.settings import FitSettings

    model = load_model(FORELEG)
    fs = fit_setup(model, FitSettings(**args.settings))
    out = {}
    for group in ("ThC", "CTr", "FTi"):
        ev = JointEvaluator(model, group, walking=fs.walking, grooming=fs.grooming, ranges=fs.ranges,
                            settings=fs.settings)
        rng = np.random.default_rng(args.seed)
        X = ev.space.xl + (ev.space.xu - ev.space.xl) * rng.random((args.candidates, ev.space.n_var))
        X[0] = ev.space.identity()
        F, failed, q, reasons = [], [], [], []
        for c in population_chunks(X):
            r = ev.evaluate(c)
            F.append(r.F)
            failed.append(r.failed)
            reasons += [str(x) for x in r.reasons]
            q.append(np.concatenate([r.q_sim[w] for w in sorted(r.q_sim)], axis=1))
        out[f"{group}_F"], out[f"{group}_failed"] = np.concatenate(F), np.concatenate(failed)
        out[f"{group}_q"], out[f"{group}_reasons"] = np.concatenate(q), np.array(reasons)
        print(group, f"{int(out[f'{group}_failed'].sum())} of {args.candidates} failed")
    np.savez(args.out, **out)


def compare(args) -> int:
    a, b = np.load(args.a), np.load(args.b)
    worst = 0.0
    same = True
    for k in a.files:
        x, y = a[k], b[k]
        if x.dtype.kind in "USb":
            eq = np.array_equal(x, y)
            same &= eq
            extra = ""
            if k.endswith("_failed"):  # how many candidates failed, in each file (the failure path is exercised)
                extra = f" ({int(np.sum(x))} and {int(np.sum(y))} of {x.size} failed)"
            elif k.endswith("_reasons"):
                extra = f" ({sum(1 for r in x if str(r) not in ('', 'None'))} reasons)"
            print(f"{k}: {'equal' if eq else 'DIFFER'}{extra}")
            continue
        fin = np.isfinite(x)
        nan_same = np.array_equal(fin, np.isfinite(y))
        d = np.abs(x - y)[fin]
        rel = d / np.maximum(np.abs(x[fin]), np.finfo(float).tiny)
        bits = np.array_equal(x, y, equal_nan=True)
        same &= nan_same
        worst = max(worst, float(rel.max()) if rel.size else 0.0)
        print(f"{k} {x.shape}: NaN pattern {'same' if nan_same else 'DIFFERS'}, {'same bits' if bits else 'bits differ'}, "
              f"max abs {float(d.max()) if d.size else 0.0:.3g}, max rel {float(rel.max()) if rel.size else 0.0:.3g}")
    print(f"max relative difference {worst:.3g}")
    return 0 if same else 1


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("out", type=Path)
    r.add_argument("--settings", type=json.loads, default={})
    r.add_argument("--candidates", type=int, default=12)
    r.add_argument("--seed", type=int, default=1)
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    args = ap.parse_args()
    if args.cmd == "record":
        record(args)
        return 0
    return compare(args)


if __name__ == "__main__":
    sys.exit(main())
