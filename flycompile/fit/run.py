"""One joint's NSGA-II fit and what it yields: the shared setup of a run, the fit itself, the compromise, the decoded values.

Owns the machinery the ``fit`` experiment (:mod:`flycompile.experiments.fit`, which documents the protocol and writes
the results) runs per muscle group: :func:`fit_setup` (the run's Model, reference windows, decision-variable ranges
and evaluator settings, shared by every joint) and :meth:`FitSetup.joint` (a joint's evaluator and the picklable setup
its workers rebuild it from), :func:`fit_joint` (pymoo's NSGA-II with the warm-up / fine-tuning curriculum, a
checkpoint per generation, resume that is refused when anything affecting the answer changed:
:mod:`flycompile.fit.checkpoint`) returning a frozen :class:`JointFit`, :func:`compromise_index`,
:func:`decode_candidate`, and :func:`contralateral` (how the fitted leg is mirrored).  pymoo is imported inside
:func:`fit_joint`.  May import: plumbing, spec, model, muscle, motion, sim, results.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.fit.params import Ranges
from flycompile.fit.problem import EvalSettings, JointEvaluator, Window

__all__ = ["CONTRALATERAL", "FitSetup", "JointFit", "compromise_index", "contralateral", "decode_candidate",
           "fit_joint", "fit_setup"]

#: species data beside the spec: how a fitted leg becomes the contralateral one (flycompile.spec.sidecar)
CONTRALATERAL = "contralateral.yaml"

# ----------------------------------------------------------------------------- the run's setup


@dataclass(frozen=True)
class FitSetup:
    """What every joint's fit in a run shares: the Model it runs (with its passive override), the walking and
    grooming windows, the decision-variable ranges and the evaluator's settings."""

    model: object
    walking: list
    grooming: list
    ranges: Ranges
    settings: EvalSettings

    def joint(self, group: str):
        """(the joint's :class:`~flycompile.fit.problem.JointEvaluator`, the setup dict its workers rebuild it from)."""
        ev = JointEvaluator(self.model, group, walking=self.walking, grooming=self.grooming, ranges=self.ranges,
                            settings=self.settings)
        setup = {"model": self.model, "group": group, "walking": self.walking, "grooming": self.grooming,
                 "ranges": self.ranges, "settings": self.settings}
        return ev, setup


def fit_setup(model, config) -> FitSetup:
    """The setup of a run of `model` with `config` (a :class:`~flycompile.fit.settings.FitSettings`)."""
    ranges = Ranges.model_validate(config.ranges)
    settings = EvalSettings(**dict(config.sim), penalty=config.penalty, still_range_deg=config.still_range_deg,
                            objectives=config.objectives, feasibility_margin=config.feasibility_margin)
    walking = [Window.of(w) for w in config.walking]
    grooming = [Window.of(w) for w in config.grooming]
    return FitSetup(model=model, walking=walking, grooming=grooming, ranges=ranges, settings=settings)


# ----------------------------------------------------------------------------- one joint


@dataclass(frozen=True)
class JointFit:
    """The result of one joint's fit (pymoo's Result pattern): the final population and how it was reached.

    Read by attribute; ``result["name"]`` reads the same field (the dict this replaced).
    """

    X: np.ndarray  # (pop, n_var) the final population's decision vectors
    F: np.ndarray  # (pop, n_obj) their objectives
    rank: np.ndarray  # (pop,) non-domination rank (0: the front)
    front: np.ndarray  # indices of the non-dominated members
    best: int  # the compromise (compromise_index)
    F_best: np.ndarray
    values_best: dict  # decode_candidate of the compromise
    history: list  # per generation: [generation, evaluations, min of every objective...]
    failures: list  # {"generation", "candidate", "reason"}
    n_evals: int
    n_failed: int
    pop_size: int
    generations: int
    seconds: float  # fitting time, summed over resumed runs
    dof_names: tuple
    objective_names: list
    F_identity: Optional[list]  # objectives of the spec's own values (generation 1, member 0)
    space: object  # the ParamSpace

    def __getitem__(self, key: str):
        return getattr(self, key)


def fit_joint(ev, setup, pool, config, group, seed, ckpt_path: Path, *, callback=None, progress: bool = False,
              settings: Optional[dict] = None) -> JointFit:
    """NSGA-II on one joint with the curriculum, a checkpoint per generation and resume (see the module docstring).

    `ev`, `setup`: :meth:`FitSetup.joint`; `config`: the run's :class:`~flycompile.fit.settings.FitSettings`;
    `callback(group, generation)` after each checkpoint; `progress`: a progress bar over the generations;
    `settings`: what the joint's answer depends on (:func:`flycompile.fit.checkpoint.run_settings`), recorded in
    every checkpoint and, on resume, compared with the checkpoint's (:func:`flycompile.fit.checkpoint.check_resume`:
    any change that affects the answer is refused, naming it with both values).
    """
    import uuid

    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM

    from flycompile.fit import checkpoint
    from flycompile.fit.problem import evaluate_population, make_problem

    space = ev.space
    Dj = len(ev.dofs)
    n_obj = 2 * Dj + ev.settings.n_objectives
    # every fitted group has its operators: FitSettings merges partial mappings with the paper's and refuses the rest
    pop_size = int(config.population[group])
    p_mut = float(config.mutation[group])
    p_cx = float(config.crossover[group])
    total = config.warmup_generations + config.finetune_generations
    key = f"{group}-{uuid.uuid4().hex}"
    state = {"n_evals": 0, "failures": [], "gen": 0, "F_identity": None}

    def evaluate(X):
        r = evaluate_population(pool, key, setup, X)
        for i in np.flatnonzero(r.failed):
            state["failures"].append({"generation": state["gen"] + 1, "candidate": int(i), "reason": r.reasons[i]})
        state["n_evals"] += len(X)
        state["n_failed"] = state.get("n_failed", 0) + int(r.failed.sum())
        return r.F

    problem = make_problem(space, n_obj, evaluate)
    init_rng = np.random.default_rng(seed)
    X0 = space.xl + (space.xu - space.xl) * init_rng.random((pop_size, space.n_var))
    X0[0] = space.identity()  # the spec's own values take part

    def ops(stage):
        eta = config.warmup_eta if stage == 0 else config.finetune_eta
        return SBX(prob=p_cx, eta=eta), PM(prob=p_mut, eta=eta)

    cx, mu = ops(0)
    algo = NSGA2(pop_size=pop_size, sampling=X0, crossover=cx, mutation=mu, eliminate_duplicates=True)
    algo.setup(problem, termination=("n_gen", 10 ** 9), seed=seed, verbose=False)
    history = []
    t_prev = 0.0
    if config.resume and ckpt_path.is_file():
        ck = checkpoint.load(ckpt_path, group=group)
        if settings is not None:
            checkpoint.check_resume(ckpt_path, ck, settings)
        # a backstop behind the settings check: the arrays must be this problem's
        if ck["meta"].get("n_var") != space.n_var or ck["meta"].get("pop_size") != pop_size \
                or ck["X"].shape[1] != space.n_var or ck["F"].shape[1] != n_obj or ck["meta"].get("seed") != seed:
            raise FlycompileError(f"{ckpt_path}: the checkpoint of a different problem (population "
                                  f"{ck['meta'].get('pop_size')}, {ck['X'].shape[1]} variables, {ck['F'].shape[1]} "
                                  f"objectives, seed {ck['meta'].get('seed')}; this run: {pop_size}, {space.n_var}, "
                                  f"{n_obj}, {seed}). {checkpoint._fix(ckpt_path)}")
        checkpoint.restore(algo, ck, path=ckpt_path)
        state["gen"], state["n_evals"], state["failures"] = ck["generation"], ck["n_evals"], ck["failures"]
        state["n_failed"] = int(ck["meta"].get("n_failed", 0))
        state["F_identity"] = ck["meta"].get("F_identity")
        history = ck["history"]
        t_prev = float(ck["meta"].get("seconds", 0.0))
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=state["gen"], desc=f"fit {group}", unit="gen", leave=False)
    while state["gen"] < total:
        stage = 0 if state["gen"] < config.warmup_generations else 1
        algo.mating.crossover, algo.mating.mutation = ops(stage)
        off = algo.ask()
        X = off.get("X")
        F = problem.evaluate(X, return_values_of=["F"])
        if state["gen"] == 0:
            state["F_identity"] = [float(v) for v in F[0]]
        off.set("F", F)
        algo.tell(infills=off)
        state["gen"] += 1
        Fp = algo.pop.get("F")
        history.append([state["gen"], state["n_evals"]] + [float(v) for v in Fp.min(axis=0)])
        meta = {"n_var": space.n_var, "pop_size": pop_size, "seed": seed, "n_failed": state.get("n_failed", 0),
                "still_range_deg": float(config.still_range_deg), "settings": settings,
                "F_identity": state["F_identity"], "seconds": t_prev + time.perf_counter() - t0}
        checkpoint.save(ckpt_path, group=group, generation=state["gen"], algorithm=algo, history=history,
                        failures=state["failures"], n_evals=state["n_evals"], meta=meta)
        if bar is not None:
            bar.update(1)
        if callback is not None:
            callback(group, state["gen"])
    if bar is not None:
        bar.close()
    X, F, rank = algo.pop.get("X"), algo.pop.get("F"), algo.pop.get("rank")
    front = np.flatnonzero(rank == 0)
    best = compromise_index(F, front)
    values_best = decode_candidate(ev, X[best])
    names = [f"{kind}_{d}" for kind in ("mse", "one_minus_r") for d in ev.dof_names]
    names += ["so_deficit"] * ev.settings.n_objectives
    return JointFit(X=X, F=F, rank=rank, front=front, best=int(best), F_best=F[best], values_best=values_best,
                    history=history, failures=state["failures"], n_evals=state["n_evals"],
                    n_failed=state.get("n_failed", 0), pop_size=pop_size, generations=state["gen"],
                    seconds=t_prev + time.perf_counter() - t0, dof_names=ev.dof_names, objective_names=names,
                    F_identity=state["F_identity"], space=space)


# ----------------------------------------------------------------------------- its results


def compromise_index(F, front) -> int:
    """The compromise of a front: each objective scaled to [0, 1] over the front, the smallest sum (ties: the first)."""
    Ff = F[front]
    lo, hi = Ff.min(axis=0), Ff.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    return int(front[int(np.argmin(np.sum((Ff - lo) / span, axis=1)))])


def decode_candidate(ev, x) -> dict:
    """Physical values of one candidate (decision vector `x`) of evaluator `ev`: {muscle: force, velocity, fibre and
    slack lengths, path [(point, body, pos)]}.  The length cap needs the candidate's own geometry."""
    x = np.asarray(x, dtype=float)[None, :]
    space = ev.space
    shortest = np.min(np.stack([ev.geometry(x, r)[0].min(axis=1) for r in ev.refs]), axis=0)
    vals = space.values(x, shortest)[0]
    offs = space.offsets(x)
    out = {}
    for i, v in enumerate(space.muscles):
        mu_ = ev.model.muscle(v.name)
        path = []
        for k, p in enumerate(mu_.path):
            o = offs.get((i, k))
            pos = np.asarray(p.pos) + (o[0] if o is not None else 0.0)
            path.append((p.name, p.body, [float(c) for c in pos]))
        out[v.name] = {"max_isometric_force": float(vals[i, 0]), "max_contraction_velocity": float(vals[i, 1]),
                       "optimal_fiber_length": float(vals[i, 2]), "tendon_slack_length": float(vals[i, 3]),
                       "path": path}
    return out


# ----------------------------------------------------------------------------- the mirrored leg


def contralateral(base: Path, mirror: dict | None) -> dict | None:
    """How the fitted leg is mirrored: the `mirror` setting, else ``data/contralateral.yaml`` beside the spec `base`
    (species data, e.g. ``specs/drosophila/data/contralateral.yaml``); ``None``: no mirrored spec."""
    from flycompile.spec.sidecar import find_sidecar, read_sidecar

    if mirror is not None:
        d, where = mirror, "the mirror setting"
    else:
        p = find_sidecar(base, CONTRALATERAL)
        if p is None:
            return None
        d, where = read_sidecar(p), str(p)
    plane, rename = d.get("plane"), d.get("rename") or []
    ok = plane in ("xy", "yz", "xz") and isinstance(rename, list) and all(
        isinstance(r, (list, tuple)) and len(r) == 2 and all(isinstance(x, str) for x in r) for r in rename)
    if not ok:
        raise FlycompileError(f"{where}: needs plane (xy, yz or xz) and rename [[from, to], ...], got {d!r}")
    return {"plane": plane, "rename": [tuple(r) for r in rename], "description": d.get("description"),
            "header": d.get("header") or "the fitted leg mirrored."}
