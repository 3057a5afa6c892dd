"""Time to compile the bundled foreleg (load + validate + lower + both backends, in memory and written to disk).

    python benchmarks/bench_compile.py [SPEC] [--repeat N]

Goal (issue 2): <= 0.5 s for both targets.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import flycompile
from flycompile.paths import default_spec


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("spec", nargs="?", default=str(default_spec()))
    ap.add_argument("--repeat", type=int, default=10)
    a = ap.parse_args()
    stages = {"load+lower": [], "mjcf": [], "osim": [], "write": [], "total": []}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            model = flycompile.load_model(a.spec)
            t1 = time.perf_counter()
            arts = {}
            last = t1
            for target in ("mjcf", "osim"):
                arts[target] = flycompile.compile_model(model, target)
                now = time.perf_counter()
                stages[target].append(now - last)
                last = now
            for art in arts.values():
                art.write(Path(tmp))
            t2 = time.perf_counter()
            stages["load+lower"].append(t1 - t0)
            stages["write"].append(t2 - last)
            stages["total"].append(t2 - t0)
    print(f"spec: {a.spec}  ({len(model.bodies)} bodies, {len(model.dofs)} DoFs, {len(model.muscles)} muscles), {a.repeat} runs")
    for k, v in stages.items():
        print(f"  {k:12s} median {statistics.median(v) * 1e3:8.1f} ms   min {min(v) * 1e3:8.1f} ms")
    print(f"compile to both targets: {statistics.median(stages['total']):.3f} s (goal <= 0.5 s)")


if __name__ == "__main__":
    main()
