"""``python -m flycompile.rl.study run | analyse | status``: the study's command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flycompile.errors import FlycompileError
from flycompile.rl.study.conditions import CONDITIONS
from flycompile.rl.study.layout import DEFAULT_OUTDIR, DEFAULT_WORK


def _description() -> str:
    import flycompile.rl.study as package

    return package.__doc__.split("\n\n")[0]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m flycompile.rl.study", description=_description())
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
    from flycompile.rl.study.runner import run_study, status_table
    from flycompile.rl.study.statistics import analyse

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
