"""Per-generation checkpoints of a joint's NSGA-II run, and resuming from them safely.

A checkpoint is one NPZ (written atomically: a crash mid-write leaves the previous one) with no
pickled objects: ``format``, the pymoo version, the joint's ``group``, ``generation`` (completed
generations), the surviving population ``X``, ``F``, NSGA-II's ``rank`` and ``crowding`` (so the next
mating sees exactly the state an uninterrupted run would), the algorithm's RNG state
(``numpy.random.Generator.bit_generator.state`` as JSON), the convergence history (per generation:
evaluations, min of every objective), the failure log (JSON) and ``meta`` (JSON), which holds
``settings``: what the joint's answer depends on (:func:`run_settings`).  ``restore`` rebuilds a set-up
pymoo NSGA2 from it; a run resumed after generation k then produces the same populations as one that
never stopped (tests/experiments/test_fit.py checks it; benchmarks/fault_injection_fit.py kills runs
with SIGKILL at random moments and compares).

**What a resume checks** (:func:`check_resume`, through :func:`flycompile.resume.refuse_changed`: each
change is named with both values, and the run is refused with exit 1):

* every setting that affects the joint's answer: the simulation's (timestep, armature, ...), the
  windows' timing, this joint's population / mutation / crossover, the distribution indices, ranges
  (as :class:`~flycompile.fit.params.Ranges` reads them), penalty, ``still_range_deg``, ``--seed`` and
  the joint's own seed (drawn from ``--seed`` by its place in ``joints``);
* the **model**: a SHA-256 of the lowered Model the fit evaluates (every body, joint, DoF and muscle
  value, mesh files by content; not the spec's path, name or description), so an edited spec, or an
  edited spec it extends, is refused; the same content under another path is not a change;
* each window's **motion file** by content (SHA-256 of the file and of its ``.motion.yaml`` sidecar, which
  changes how it is read), naming the file; the same bytes under another path are not a change.

Allowed to differ (they cannot change the answer): ``progress``, ``plots``, ``report``, ``workers``,
``scheduler`` (a candidate's objectives do not depend on the pool or on how a generation is split into
chunks: tests/experiments/test_fit.py checks the split, and the fault-injection benchmark resumes with
another worker count), ``resume``; ``fitted_spec``, ``mirror``, ``replay_fitted``, ``validation`` and
``validate_front`` (the held-out replays, :mod:`flycompile.fit.validation`), which act only after the last
generation, on the final population, and are computed by the resumed run itself; ``cv`` (each fold is
checkpointed as a fit of its own, in ``checkpoints/fold_<k>/``, whose windows are the fold's training bouts, so a
changed ``cv`` is refused through the windows it changes); the other
joints' population/mutation/crossover entries and joints added after this one.
**A larger generation budget is an allowed extension** when the resumed run continues the exact sequence
an uninterrupted run with the new budget makes: every completed generation ran in the same stage
(``min(done, warmup_generations)`` unchanged) and the new total is not below the generations done.
So ``finetune_generations`` may grow (a finished fit continues), and ``warmup_generations`` may grow while
the run is still in its warm-up; otherwise both are named as changed.

A checkpoint that cannot be read (empty, truncated, garbage, a zip ``np.load`` rejects, another format,
another joint's, or one of format ``flycompile-fit-checkpoint/1``, which did not record its settings)
is a :class:`FlycompileError` naming the file and the fix: delete it (that joint then starts afresh,
as an uninterrupted run would), or run without ``resume`` / into a new folder.
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.io import atomic_write_bytes

FORMAT = "flycompile-fit-checkpoint/2"
#: formats this version recognises but refuses (what they lack)
OLD_FORMATS = {"flycompile-fit-checkpoint/1": "it does not record the settings its run was made with, so this "
                                              "resume cannot check that it continues the same fit"}
#: settings that cannot change a joint's answer (see the module docstring)
NEUTRAL = ("progress", "plots", "report", "workers", "scheduler", "resume", "fitted_spec", "fitted_description",
           "mirror", "replay_fitted",
           "validation", "validate_front",
           # a cross-validated run checkpoints each fold as a fit of its own (cv: null) whose walking and grooming
           # windows are the fold's training bouts: a changed `cv` is named through them
           "cv")
#: settings added after checkpoints of this format were first written, with the value a checkpoint that does not
#: record them ran with (the default): such a checkpoint resumes with it
ADDED = {"feasibility_margin": 1.0}
#: the budget: checked by :func:`budget_extends`, not by equality
BUDGET = ("warmup_generations", "finetune_generations")
_KEYS = ("format", "pymoo", "group", "generation", "n_evals", "X", "F", "rank", "crowding", "rng", "history",
         "failures", "meta")


def _fix(path) -> str:
    return (f"Delete {path} (that joint's fit then starts afresh), or run without --set resume=true, or into a new "
            "folder (-o).")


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


def load(path, *, group: str | None = None) -> dict:
    """The checkpoint at `path` (``group``: the joint it must belong to); a FlycompileError naming the file and the
    fix for anything that is not a complete checkpoint of this format."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            fmt = str(z["format"]) if "format" in files else None
            if fmt in OLD_FORMATS:
                raise FlycompileError(f"{path}: a fit checkpoint of format {fmt}, which this flycompile does not "
                                      f"resume: {OLD_FORMATS[fmt]}. {_fix(path)}")
            if fmt != FORMAT:
                raise FlycompileError(f"{path}: not a fit checkpoint of this flycompile (format "
                                      f"{fmt if fmt is not None else '(none)'}, expected {FORMAT}). {_fix(path)}")
            missing = [k for k in _KEYS if k not in files]
            if missing:
                raise FlycompileError(f"{path}: incomplete fit checkpoint (no {', '.join(missing)}). {_fix(path)}")
            out = {k: z[k] for k in _KEYS}
        out["generation"] = int(out["generation"])
        out["n_evals"] = int(out["n_evals"])
        out["group"] = str(out["group"])
        out["rng"] = json.loads(str(out["rng"]))
        out["failures"] = json.loads(str(out["failures"]))
        out["meta"] = json.loads(str(out["meta"]))
        out["history"] = [list(r) for r in out["history"]]
        X, F = out["X"], out["F"]
        if X.ndim != 2 or F.ndim != 2 or len(X) != len(F) or out["rank"].shape != (len(X),) \
                or out["crowding"].shape != (len(X),) or not isinstance(out["meta"], dict) \
                or not isinstance(out["rng"], dict) or not isinstance(out["failures"], list):
            raise ValueError("arrays or records of inconsistent shape")
    except FlycompileError:
        raise
    except FileNotFoundError:
        raise FlycompileError(f"{path}: no such checkpoint") from None
    except Exception as e:  # noqa: BLE001 - whatever np.load, zipfile or json raise on a damaged file
        # numpy's own advice for pickled data (load it unsafely) is not one to follow for a checkpoint
        why = "it holds pickled data, which a fit checkpoint never does" if "pickle" in str(e) else \
            f"{type(e).__name__}: {e}"
        raise FlycompileError(f"{path}: not a readable fit checkpoint (empty, truncated or damaged: {why}). "
                              f"{_fix(path)}") from None
    if group is not None and out["group"] != group:
        raise FlycompileError(f"{path}: the checkpoint of joint {out['group']}, not of {group} (a file copied or "
                              f"renamed?). {_fix(path)}")
    return out


def restore(algorithm, ck: dict, *, path="checkpoint") -> None:
    """Put a set-up (``algorithm.setup(...)`` done, not yet asked) pymoo GA into the checkpointed state."""
    import pymoo
    from pymoo.core.population import Population

    if str(ck["pymoo"]) != pymoo.__version__:
        raise FlycompileError(f"{path}: written with pymoo {ck['pymoo']!s}, this is pymoo {pymoo.__version__}: the "
                              f"resumed run would not continue the same sequence. {_fix(path)}")
    algorithm._initialize()
    pop = Population.new("X", ck["X"], "F", ck["F"], "rank", ck["rank"].astype(int), "crowding", ck["crowding"])
    algorithm.pop = pop
    algorithm.off = None
    algorithm.is_initialized = True
    algorithm.n_iter = ck["generation"] + 1  # pymoo counts the initial population as generation 1
    try:
        algorithm.random_state.bit_generator.state = ck["rng"]
    except (TypeError, ValueError, KeyError) as e:
        raise FlycompileError(f"{path}: its RNG state is not one numpy reads ({e}). {_fix(path)}") from None


# ----------------------------------------------------------------------------- what a resume checks


def file_digest(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def motion_digest(path) -> dict:
    """{"file", "sha256"} of a motion file, plus its ``.motion.yaml`` sidecar's (it changes how the file is read)."""
    from flycompile.motion.formats import sidecar_path

    p = Path(path)
    try:
        out = {"file": str(p.resolve()), "sha256": file_digest(p)}
    except OSError:  # reading the motion says what is wrong with it, with its fix
        return {"file": str(p), "sha256": None}
    side = sidecar_path(p)
    if side.is_file():
        out["sidecar_sha256"] = file_digest(side)
    return out


def model_digest(model) -> dict:
    """{"spec", "sha256"}: a digest of everything in the lowered Model the fit evaluates (not its path, name or
    description; mesh files by content)."""
    import dataclasses

    skip = {"source", "description", "credits", "name"}

    def plain(o, top=False):
        if dataclasses.is_dataclass(o):
            d = {f.name: getattr(o, f.name) for f in dataclasses.fields(o)}
            if top:
                d = {k: v for k, v in d.items() if k not in skip}
            if type(o).__name__ == "MeshRef":
                try:
                    d["file"] = file_digest(d["file"])
                except OSError:
                    d["file"] = Path(d["file"]).name
            return {"type": type(o).__name__, **{k: plain(v) for k, v in d.items()}}
        if isinstance(o, dict):
            return {str(k): plain(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [plain(v) for v in o]
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        return o

    text = json.dumps(plain(model, top=True), sort_keys=True, default=repr)
    return {"spec": str(model.source), "sha256": hashlib.sha256(text.encode()).hexdigest()}


def run_settings(config, group: str, *, run_seed, joint_seed: int, model: dict, motions: dict) -> dict:
    """What joint `group`'s answer depends on, as recorded in its checkpoint and compared on resume.

    `config`: the run's FitSettings; `model`: :func:`model_digest` of the spec's Model; `motions`:
    {path: :func:`motion_digest`} of every window's file.
    """
    from flycompile.fit.params import Ranges

    d = config.model_dump(mode="json")
    out = {k: v for k, v in d.items() if k not in NEUTRAL and k not in
           ("joints", "population", "mutation", "crossover", "walking", "grooming", "ranges")}
    # each range on its own (as Ranges reads them, defaults included), so a message names only the one that changed
    out.update({f"ranges.{k}": v for k, v in Ranges.model_validate(config.ranges).model_dump(mode="json").items()})
    out[f"population.{group}"] = int(config.population.get(group, 100))
    out[f"mutation.{group}"] = float(config.mutation.get(group, 0.7))
    out[f"crossover.{group}"] = float(config.crossover.get(group, 0.5))
    out["--seed"] = run_seed
    out[f"seed of {group} (drawn from --seed by its place in joints)"] = int(joint_seed)
    out["model"] = model
    for kind in ("walking", "grooming"):
        wins = getattr(config, kind)
        # another leg's columns (motion_leg) are other data; recorded only when used, so older checkpoints resume
        out[kind] = [{"start_s": w.start_s, "duration_s": w.duration_s,
                      **({"motion_leg": w.motion_leg, "leg": w.as_leg()} if w.motion_leg else {})} for w in wins]
        for i, w in enumerate(wins):
            out[f"{kind}[{i}].motion"] = motions[w.motion]
    return out


def budget_extends(recorded: dict, current: dict, done: int) -> bool:
    """Whether a resume after `done` generations with the current budget continues the exact sequence (the module
    docstring): every completed generation in the same stage, and no more done than the new total."""
    try:
        w0, w1 = int(recorded["warmup_generations"]), int(current["warmup_generations"])
        total = w1 + int(current["finetune_generations"])
    except (KeyError, TypeError, ValueError):
        return False
    return min(done, w0) == min(done, w1) and done <= total


def _same_content(recorded: dict, current: dict) -> dict:
    """`current` with each file entry (model, motions) whose digests match the recorded one replaced by it: the same
    bytes under another path are not a change."""
    out = dict(current)
    for k, v in current.items():
        old = recorded.get(k)
        if isinstance(v, dict) and isinstance(old, dict) and "sha256" in v and \
                {a: b for a, b in v.items() if a not in ("file", "spec")} == \
                {a: b for a, b in old.items() if a not in ("file", "spec")}:
            out[k] = old
    return out


def check_resume(path, ck: dict, current: dict) -> None:
    """Refuse (FlycompileError, exit 1) to resume checkpoint `ck` (read from `path`) with settings `current`
    (:func:`run_settings`) if anything that affects the answer differs; see the module docstring."""
    from flycompile.resume import refuse_changed

    recorded = ck["meta"].get("settings")
    if not isinstance(recorded, dict):
        raise FlycompileError(f"{path}: the checkpoint records no settings, so this resume cannot check that it "
                              f"continues the same fit. {_fix(path)}")
    recorded = {**ADDED, **recorded}
    ignore = BUDGET if budget_extends(recorded, current, ck["generation"]) else ()
    done = ck["generation"]
    refuse_changed(f"fit: resume of joint {ck['group']} ({done} generation{'s' if done != 1 else ''} done)",
                   recorded, _same_content(recorded, current), ignore=ignore, where=str(path))
