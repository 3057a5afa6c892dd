"""Per-generation checkpoints of a joint's NSGA-II run, and resuming from them.

A checkpoint is one NPZ (written atomically: a crash mid-write leaves the previous one) with no
pickled objects: ``format``, the pymoo version, the joint's ``group``, ``generation`` (completed
generations), the surviving population ``X``, ``F``, NSGA-II's ``rank`` and ``crowding`` (so the next
mating sees exactly the state an uninterrupted run would), the algorithm's RNG state
(``numpy.random.Generator.bit_generator.state`` as JSON), the convergence history (per generation:
evaluations, min of every objective) and the failure log (JSON).  ``restore`` rebuilds a set-up pymoo
NSGA2 from it; a run resumed after generation k then produces the same populations as one that never
stopped (tests/experiments/test_fit.py checks it).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.io import atomic_write_bytes

FORMAT = "flycompile-fit-checkpoint/1"


def save(path, *, group: str, generation: int, algorithm, history, failures, n_evals: int, meta: dict) -> None:
    import pymoo

    pop = algorithm.pop
    buf = io.BytesIO()
    np.savez(buf, format=np.array(FORMAT), pymoo=np.array(pymoo.__version__), group=np.array(group),
             generation=np.array(int(generation)), n_evals=np.array(int(n_evals)),
             X=np.asarray(pop.get("X"), dtype=float), F=np.asarray(pop.get("F"), dtype=float),
             rank=np.asarray(pop.get("rank"), dtype=float), crowding=np.asarray(pop.get("crowding"), dtype=float),
             rng=np.array(json.dumps(algorithm.random_state.bit_generator.state, default=int)),
             history=np.asarray(history, dtype=float).reshape(len(history), -1) if len(history) else np.zeros((0, 0)),
             failures=np.array(json.dumps(failures)), meta=np.array(json.dumps(meta, sort_keys=True)))
    atomic_write_bytes(Path(path), buf.getvalue())


def load(path) -> dict:
    with np.load(Path(path), allow_pickle=False) as z:
        if str(z["format"]) != FORMAT:
            raise FlycompileError(f"{path}: not a fit checkpoint (format {z['format']!s}, expected {FORMAT})")
        out = {k: z[k] for k in z.files}
    out["generation"] = int(out["generation"])
    out["n_evals"] = int(out["n_evals"])
    out["group"] = str(out["group"])
    out["rng"] = json.loads(str(out["rng"]))
    out["failures"] = json.loads(str(out["failures"]))
    out["meta"] = json.loads(str(out["meta"]))
    out["history"] = [list(r) for r in out["history"]]
    return out


def restore(algorithm, ck: dict) -> None:
    """Put a set-up (``algorithm.setup(...)`` done, not yet asked) pymoo GA into the checkpointed state."""
    import pymoo
    from pymoo.core.population import Population

    if str(ck["pymoo"]) != pymoo.__version__:
        raise FlycompileError(f"checkpoint written with pymoo {ck['pymoo']!s}, this is pymoo {pymoo.__version__}: "
                              "the resumed run would not continue the same sequence")
    algorithm._initialize()
    pop = Population.new("X", ck["X"], "F", ck["F"], "rank", ck["rank"].astype(int), "crowding", ck["crowding"])
    algorithm.pop = pop
    algorithm.off = None
    algorithm.is_initialized = True
    algorithm.n_iter = ck["generation"] + 1  # pymoo counts the initial population as generation 1
    algorithm.random_state.bit_generator.state = ck["rng"]
