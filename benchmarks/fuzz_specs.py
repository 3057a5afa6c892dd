"""The long spec fuzzer: >= 2,000 mutations of the bundled specs, validated, compiled, loaded in MuJoCo and OpenSim.

    PYTHONPATH=$PWD:$PWD/backends python benchmarks/fuzz_specs.py [--cases 2000] [--seed 0] [--no-osim] [--show 5]

Each case (tests/_fuzz_specs.py: deleted keys, changed types, NaN/±inf/negative/huge/subnormal numbers, renamed
bodies, duplicates, broken YAML, byte flips, truncation, other encodings, binary junk, aliases) is validated
(what ``flycompile validate`` runs); an accepted one is compiled to both targets in memory, loaded in MuJoCo
(``mj_forward`` and 200 steps from the default pose, finite) and, when opensim is installed, in OpenSim
(``initSystem``, every muscle's length).  Prints the table: cases, clean errors (and how many lack a
file:line), valid, internal errors, accepted specs that fail to compile, that an engine refuses, and that give
a non-finite state; then a few examples of each bad class.  Exit status 1 if any bad case was found.
The goal (issue 15): 0 in every bad row.  tests/spec/test_fuzz_specs.py is the CI-sized run of the same cases.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import _fuzz_specs as F  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import seed as hyp_seed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-osim", action="store_true", help="skip the OpenSim load")
    ap.add_argument("--show", type=int, default=5, help="examples printed per bad class")
    args = ap.parse_args(argv)
    osim = not args.no_osim
    if osim:
        try:
            import opensim  # noqa: F401
        except ImportError:
            osim = False
            print("opensim is not installed: the .osim files are not loaded")
        else:
            opensim.Logger.setLevelString("off")  # its per-component info lines
    counts: Counter = Counter()
    unlocated = 0
    examples: dict = defaultdict(list)
    bases = {**F.BASES, **F.LONG_BASES}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="fuzz-specs-") as tmp:
        folder = Path(tmp)

        @hyp_seed(args.seed)
        @settings(max_examples=args.cases, deadline=None, database=None, derandomize=False,
                  suppress_health_check=list(HealthCheck))
        @given(F.cases(bases))
        def one(case):
            nonlocal unlocated
            name, desc, raw = case
            outcome, detail = F.run_case(raw, folder=folder, osim=osim)
            counts[outcome] += 1
            if outcome == "clean error" and detail:
                unlocated += 1
                examples["clean error without file:line"].append((name, desc, detail))
            if outcome in F.BAD:
                examples[outcome].append((name, desc, detail))
                print(f"  BAD {outcome}: {name}: {desc[:200]}\n    {detail[:400]}", file=sys.stderr, flush=True)
            n = sum(counts.values())
            if n % 100 == 0:
                print(f"  {n} cases, {time.perf_counter() - t0:.0f} s: " +
                      ", ".join(f"{k} {v}" for k, v in counts.items()), file=sys.stderr, flush=True)

        one()
    n = sum(counts.values())
    print(f"\nspec fuzzer: {n} cases of {len(bases)} bundled specs in {time.perf_counter() - t0:.0f} s "
          f"(MuJoCo forward + 200 steps{', OpenSim initSystem + muscle lengths' if osim else ''})\n")
    rows = [("cases", n), ("clean errors (exit 1)", counts["clean error"]),
            ("  of which without file:line", unlocated), ("valid, load and simulate", counts["valid"])]
    rows += [(k, counts[k]) for k in F.BAD]
    w = max(len(r[0]) for r in rows)
    print(f"| {'':{w}s} | {'count':>6s} |\n|{'-' * (w + 2)}|{'-' * 8}|")
    for k, v in rows:
        print(f"| {k:{w}s} | {v:6d} |")
    for k, ex in examples.items():
        print(f"\n{k}: {len(ex)}")
        for name, desc, detail in ex[:args.show]:
            print(f"  {name}: {desc[:200]}\n    {detail[:400]}")
    return 1 if any(counts[k] for k in F.BAD) else 0


if __name__ == "__main__":
    sys.exit(main())
