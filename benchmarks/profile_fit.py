"""Where a fit evaluation's time goes: per joint, the split of one core's seconds per candidate evaluation.

The candidates are evaluated as the fit evaluates a generation (:func:`flycompile.fit.problem.population_chunks`:
chunks of ``CHUNK`` = 4 candidates, each one :meth:`JointEvaluator.evaluate` call), in one process.  Split:

* ``geometry``, ``static_optimization``: the evaluator's own timers (vectorised numpy; SO = DAQP per frame);
* ``forward_dynamics`` cut into ``mujoco_and_core`` (the compiled block :func:`flycompile.sim.steploop.run_block`:
  MuJoCo's ``mj_step1``/``mj_step2`` and the Hill core per physics step), ``activation_solve``
  (:func:`flycompile.sim.steploop.activation_ends`: the exact activation of each step of a held excitation),
  ``candidate_models`` (one ``MjModel`` copy per candidate) and ``python_frame_loop`` (the rest: the per-frame
  loop of :func:`flycompile.sim.forward.simulate`, prescribed DoFs, applied torques, instability checks, MjData);
  where the whole frame loop is compiled (:func:`flycompile.sim.steploop.run_frames`) its time is
  ``compiled_frame_loop``, which then holds the MuJoCo steps, the Hill core and the activation solve too, and
  ``python_frame_loop`` is what remains around it (the held values, the set-up of each window's batch);
* ``objectives``: :func:`flycompile.fit.problem.window_objectives`;
* ``pickling``: what a process pool sends per chunk (the setup dict, rebuilt into an evaluator once per worker,
  and the chunk) and returns (the :class:`EvalResult`), ``pickle.dumps`` + ``loads`` per evaluation.

``cpu_seconds_per_evaluation`` (the process's CPU time) is what an A/B comparison on a shared machine should
read: the wall time there also counts the time other jobs held the core.  Timers wrap the functions (``time.perf_counter`` per call, ~1 µs against calls of 0.1–1 ms), so the numbers are
nearly those of an unwrapped run; time comparisons belong to ``benchmarks/bench_fit.py``, run interleaved.

Run:  python benchmarks/profile_fit.py [--candidates 16] [--settings '{...fit settings...}'] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import pickle
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"


def _timed(store: dict, name: str, fn):
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            store[name] = store.get(name, 0.0) + time.perf_counter() - t0

    return wrapper


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--candidates", type=int, default=16)
    ap.add_argument("--settings", type=json.loads, default={}, help="fit settings (JSON), e.g. the windows")
    ap.add_argument("--joints", nargs="+", default=["ThC", "CTr", "FTi"])
    ap.add_argument("--json", type=Path, help="also write the numbers to this file")
    args = ap.parse_args()

    from flycompile import load_model
    from flycompile.fit import problem
    from flycompile.fit.run import fit_setup
    from flycompile.fit.settings import FitSettings
    from flycompile.sim import steploop

    if not steploop.available():
        raise SystemExit("profile_fit: the compiled step loop is not available (numba, libmujoco, FLYCOMPILE_JIT)")
    acc: dict = {}
    steploop.run_block = _timed(acc, "mujoco_and_core", steploop.run_block)
    steploop.activation_ends = _timed(acc, "activation_solve", steploop.activation_ends)
    if hasattr(steploop, "run_frames"):  # the whole frame loop compiled: its kernels run inside, unwrapped
        steploop.run_frames = _timed(acc, "compiled_frame_loop", steploop.run_frames)
    steploop._compiled.cache_clear()  # rebind the wrapped kernels
    problem.window_objectives = _timed(acc, "objectives", problem.window_objectives)
    if hasattr(problem.JointEvaluator, "candidate_models"):
        problem.JointEvaluator.candidate_models = _timed(acc, "candidate_models",
                                                         problem.JointEvaluator.candidate_models)

    model = load_model(FORELEG)
    cfg = FitSettings(**args.settings)
    fs = fit_setup(model, cfg)
    out = {"candidates": args.candidates, "chunk": problem.CHUNK, "settings": args.settings}
    for group in args.joints:
        ev = problem.JointEvaluator(model, group, walking=fs.walking, grooming=fs.grooming, ranges=fs.ranges,
                                    settings=fs.settings)
        setup = {"model": model, "group": group, "walking": fs.walking, "grooming": fs.grooming,
                 "ranges": fs.ranges, "settings": fs.settings}
        rng = np.random.default_rng(0)
        X = ev.space.xl + (ev.space.xu - ev.space.xl) * rng.random((args.candidates, ev.space.n_var))
        X[0] = ev.space.identity()
        ev.evaluate(X[:2])  # warm-up (imports, the compiled kernels)
        acc.clear()
        secs: dict = {}
        t_pickle = 0.0
        t0, c0 = time.perf_counter(), time.process_time()
        for c in problem.population_chunks(X):
            r = ev.evaluate(c)
            for k, v in r.seconds.items():
                secs[k] = secs.get(k, 0.0) + v
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        for c in problem.population_chunks(X):  # what a process pool pickles per chunk, both ways
            r = problem.EvalResult(F=np.zeros((len(c), 2)), failed=np.zeros(len(c), dtype=bool), reasons=[None] * len(c),
                                   infeasible_frames=np.zeros(len(c), dtype=int), seconds=dict(secs))
            tp = time.perf_counter()
            pickle.loads(pickle.dumps((problem.evaluate_chunk, "key", setup, c)))
            pickle.loads(pickle.dumps(r))
            t_pickle += time.perf_counter() - tp
        P = args.candidates
        fd = secs["forward_dynamics"]
        inner = (acc.get("mujoco_and_core", 0.0) + acc.get("activation_solve", 0.0) + acc.get("candidate_models", 0.0)
                 + acc.get("compiled_frame_loop", 0.0))
        split = {"geometry": secs["geometry"] / P, "static_optimization": secs["static_optimization"] / P,
                 "forward_dynamics": fd / P,
                 "fd_mujoco_and_core": acc.get("mujoco_and_core", 0.0) / P,
                 "fd_activation_solve": acc.get("activation_solve", 0.0) / P,
                 "fd_candidate_models": acc.get("candidate_models", 0.0) / P,
                 "fd_compiled_frame_loop": acc.get("compiled_frame_loop", 0.0) / P,
                 "fd_python_frame_loop": (fd - inner) / P,
                 "objectives": acc.get("objectives", 0.0) / P,
                 "other": (wall - secs["geometry"] - secs["static_optimization"] - fd - acc.get("objectives", 0.0)) / P,
                 "pickling_per_evaluation": t_pickle / P}
        out[group] = {"seconds_per_evaluation_one_core": wall / P, "cpu_seconds_per_evaluation": cpu / P,
                      "split_s_per_evaluation": split,
                      "share_of_evaluation": {k: v / (wall / P) for k, v in split.items()}}
        print(group, f"wall {wall / P:.4f} s/eval, cpu {cpu / P:.4f} s/eval",
              json.dumps({k: round(v, 3) for k, v in out[group]["share_of_evaluation"].items()}))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2).replace(str(ROOT) + "/", "") + "\n")


if __name__ == "__main__":
    main()
