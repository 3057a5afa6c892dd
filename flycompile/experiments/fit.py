"""The `fit` experiment: NSGA-II fit of unknown muscle parameters so that SO → FD reproduces walking and grooming.

After Özdil, Ning et al. 2025 (Methods, "Muscle parameter optimisation"; their table of operator
settings and curriculum), on pymoo's NSGA-II:

* **Joints are fitted independently**, each with its own muscles (muscle ``group``: ThC 7 MTUs,
  CTr 6, FTi 2) and its own DoFs; the other DoFs follow the reference (:mod:`flycompile.fit.problem`).
* **Decision variables** per MTU (:mod:`flycompile.fit.params`): force ×[0.3, 3], velocity ×[0.4, 2.4],
  optimal fibre and tendon slack length ×[0.8, 1.2] (capped at 95 % of the shortest MTU length), the
  insertion point within a ±5 µm cube (optionally the via point).
* **Objectives** per DoF: MSE and 1 − Pearson r of reference vs simulated angles, walking + grooming.
  A DoF that moves less than ``still_range_deg`` (default 5°) in a window has no 1 − r term from it: the
  correlation with a nearly still angle is noise (walking CTr roll moves 1.8°).  ``still_range_deg=0``
  gives the paper's objectives exactly.
* **Operators** (the paper's table, per joint ThC / CTr / FTi): population 120 / 40 / 300, mutation
  probability 0.7 / 0.7 / 0.5 (polynomial mutation), crossover probability 0.5 / 0.5 / 0.3 (SBX).
  **Curriculum**: ``warmup_generations`` with a conservative distribution index (``warmup_eta`` = 30:
  offspring close to their parents), then ``finetune_generations`` with an exploratory one
  (``finetune_eta`` = 10).  Generation 1 is the initial population (uniform in the box, the spec's own
  values as its first member).
* **Reference windows**: walking = the whole FlyMimic clip (225 frames, 0.448 s); grooming = by default
  the first 0.5 s of ``grooming_bout1`` (250 frames): the bouts are 5–20 s long, and the first 0.5 s of
  bouts 2 and 3 barely move (≤ 6° on every DoF), while bout 1 moves 18–62° on every DoF but CTr roll.
  Both are configurable (``walking``, ``grooming``).
* **Evaluation**: a whole generation is one batch, split into one chunk per worker (local processes by
  default, all cores; ``scheduler``: a Dask scheduler address).  Failed candidates get ``penalty`` on
  every objective and are logged in ``failures.csv``.
* **Checkpoint** after every generation (``checkpoints/<group>.npz``, :mod:`flycompile.fit.checkpoint`);
  ``resume: true`` continues a stopped run where it stopped (finished joints are not rerun).
* **Compromise**: on the final non-dominated front, each objective is scaled to [0, 1] over the front
  and the member with the smallest sum is chosen (ties: the first).

Files: ``pareto_<group>.csv`` (decision variables, decoded physical values, objectives of the
non-dominated front), ``convergence.csv`` / ``convergence.png`` (per generation: evaluations, the
minimum of every objective), ``failures.csv``, ``compromise.json``, the fitted spec
(``<name>_fitted.yaml``, extends the original, provenance "fitted") and its mirror
(``<name>_fitted_right.yaml``), and ``replay/{before,after}_{walking,grooming}/`` (the whole-leg replay
of the original and the fitted model: summary, angles plot), ``summary.json`` (Experiment base).
CLI: ``flycompile run fit [SPEC] --set scheduler=tcp://HOST:PORT --set resume=true``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from flycompile.errors import FlycompileError
from flycompile.experiments.base import Experiment, ExperimentConfig
from flycompile.io import atomic_write_text
from flycompile.paths import ROOT
from flycompile.results.figures import pyplot, save_png
from flycompile.results.tables import write_csv
from flycompile.sim.settings import SimSettings

MOTIONS = ROOT / "data" / "motions"
#: species data beside the spec: how a fitted leg becomes the contralateral one (flycompile.spec.sidecar)
CONTRALATERAL = "contralateral.yaml"
PAPER_POPULATION = {"ThC": 120, "CTr": 40, "FTi": 300}
PAPER_MUTATION = {"ThC": 0.7, "CTr": 0.7, "FTi": 0.5}
PAPER_CROSSOVER = {"ThC": 0.5, "CTr": 0.5, "FTi": 0.3}


class WindowConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    motion: str = Field(description="reference motion file (flycompile .npz or as load_motion reads it)")
    start_s: float = Field(default=0.0, ge=0.0, description="window start, s from the motion's first frame")
    duration_s: Optional[float] = Field(default=None, gt=0.0, description="window length, s (None: to the end)")


def _rw():
    from flycompile.fit.params import Ranges

    return Ranges()


class FitConfig(SimSettings, ExperimentConfig):
    """The fit's settings; the simulation's (timestep, armature, excitation updates, instability limits) are
    :class:`~flycompile.sim.settings.SimSettings`' (the same keys as replay's)."""

    walking: list[WindowConfig] = Field(default_factory=lambda: [WindowConfig(motion=str(MOTIONS / "walking.npz"))])
    grooming: list[WindowConfig] = Field(default_factory=lambda: [
        WindowConfig(motion=str(MOTIONS / "grooming_bout1.npz"), start_s=0.0, duration_s=0.5)])
    joints: list[str] = Field(default_factory=lambda: ["ThC", "CTr", "FTi"], description="muscle groups to fit")
    population: dict[str, int] = Field(default_factory=lambda: dict(PAPER_POPULATION))
    mutation: dict[str, float] = Field(default_factory=lambda: dict(PAPER_MUTATION))
    crossover: dict[str, float] = Field(default_factory=lambda: dict(PAPER_CROSSOVER))
    warmup_generations: int = Field(default=5, ge=1)
    finetune_generations: int = Field(default=5, ge=0)
    warmup_eta: float = Field(default=30.0, gt=0, description="SBX/PM distribution index in the warm-up stage")
    finetune_eta: float = Field(default=10.0, gt=0, description="SBX/PM distribution index in the fine-tuning stage")
    ranges: dict = Field(default_factory=dict, description="decision-variable ranges (flycompile.fit.params.Ranges)")
    penalty: float = Field(default=1e3, gt=0, description="every objective of a failed candidate")
    still_range_deg: float = Field(
        default=5.0, ge=0, description="a DoF whose reference moves less than this (peak to peak, °) in a window has no "
                                       "1 − r objective term from that window, only its MSE (0: the paper's objectives)")
    workers: Optional[int] = Field(default=None, ge=1, description="local worker processes (default: all cores)")
    scheduler: Optional[str] = Field(default=None, description="Dask scheduler address (tcp://host:port)")
    resume: bool = Field(default=False, description="continue from the checkpoints in the output folder")
    fitted_spec: Optional[str] = Field(default=None, description="where to write the fitted spec "
                                                                  "(default: <outdir>/<name>_fitted.yaml)")
    mirror: Optional[dict] = Field(default=None, description="how the fitted leg is mirrored: {plane: xy, rename: "
                                   "[[LF, RF]]} (default: data/contralateral.yaml beside the spec; none: no mirror)")
    replay_fitted: bool = Field(default=True, description="replay the original and fitted models (whole leg)")
    plots: bool = True
    progress: bool = True

    @field_validator("actuation")
    @classmethod
    def _core_only(cls, v):
        if v != "core":
            raise ValueError("the fit evaluates candidates with the reference core: actuation must be 'core'")
        return v


class Fit(Experiment):
    """NSGA-II muscle-parameter fit (see the module docstring)."""

    name = "fit"
    Config = FitConfig
    needs = ("mjcf",)

    #: test hook: called as ``callback(group, generation)`` after each checkpoint (may raise to stop the run)
    callback = None

    def _run(self, model, config: FitConfig, rng, outdir: Path) -> dict:
        from flycompile.fit.params import Ranges
        from flycompile.fit.problem import EvalSettings, JointEvaluator, Window
        from flycompile.model.passive import override_passive
        from flycompile.parallel import Pool

        ranges = Ranges.model_validate(config.ranges)
        spec_model = model  # the fitted spec extends the spec itself, not the run's passive override
        model = override_passive(model, armature=config.armature)
        settings = EvalSettings(**dict(config.sim), penalty=config.penalty, still_range_deg=config.still_range_deg)
        walking = [Window(w.motion, w.start_s, w.duration_s) for w in config.walking]
        grooming = [Window(w.motion, w.start_s, w.duration_s) for w in config.grooming]
        seeds = [int(s) for s in rng.integers(0, 2 ** 31 - 1, size=len(config.joints))]
        (outdir / "checkpoints").mkdir(exist_ok=True)
        pool = Pool(workers=config.workers, scheduler=config.scheduler)
        pool_kind, pool_workers = pool.kind, pool.workers
        results, failures_all, conv_rows = {}, [], []
        t0 = time.perf_counter()
        try:
            for group, seed in zip(config.joints, seeds):
                ev = JointEvaluator(model, group, walking=walking, grooming=grooming, ranges=ranges, settings=settings)
                setup = {"model": model, "group": group, "walking": walking, "grooming": grooming, "ranges": ranges,
                         "settings": settings}
                res = fit_joint(ev, setup, pool, config, group, seed, outdir / "checkpoints" / f"{group}.npz",
                                callback=self.callback)
                results[group] = res
                failures_all += [{"group": group, **f} for f in res.failures]
                conv_rows += [(group, *row) for row in res.history]
                _write_pareto(outdir / f"pareto_{group}.csv", ev, res)
        finally:
            pool.close()
        wall_this_run = time.perf_counter() - t0
        # fitting time summed over the joints' checkpoints, so a resumed run reports the whole fit, not its tail
        fit_seconds = float(sum(r.seconds for r in results.values()))
        n_evals = int(sum(r.n_evals for r in results.values()))
        # failures and convergence
        write_csv(outdir / "failures.csv", FAILURE_COLUMNS, ([f[c] for c in FAILURE_COLUMNS] for f in failures_all),
                  quoted=("reason",))
        write_csv(outdir / "convergence.csv", CONVERGENCE_COLUMNS, _convergence_rows(results))
        if config.plots:
            _convergence_plot(outdir / "convergence.png", results)
        # the fitted spec and its mirror
        spec_path, right_path, fitted = _write_specs(spec_model, model, config, results, outdir, seeds)
        compromise = {g: {"objectives": dict(zip(r.objective_names, map(float, r.F_best))),
                          "values": r.values_best} for g, r in results.items()}
        atomic_write_text(outdir / "compromise.json", json.dumps(compromise, indent=2) + "\n")
        summary = {"fit": {"joints": {g: {"population": r.pop_size, "generations": r.generations,
                                          "evaluations": r.n_evals, "failed_evaluations": r.n_failed,
                                          "seconds": r.seconds, "seconds_per_evaluation": r.seconds / max(1, r.n_evals),
                                          "dofs": list(r.dof_names),
                                          "compromise_objectives": compromise[g]["objectives"],
                                          "identity_objectives": dict(zip(r.objective_names, map(float, r.F_identity)))
                                          if r.F_identity is not None else None}
                                      for g, r in results.items()},
                           "evaluations": n_evals, "seconds": fit_seconds, "wall_seconds_this_run": wall_this_run,
                           "evaluations_per_second": n_evals / fit_seconds if fit_seconds > 0 else None,
                           "workers": pool_workers, "parallel": pool_kind,
                           "walking": [w.model_dump() for w in config.walking],
                           "grooming": [w.model_dump() for w in config.grooming]},
                   "fitted_spec": str(spec_path), "mirrored_spec": str(right_path) if right_path else None}
        if config.replay_fitted:
            summary["replay"] = _replays(model, fitted, config, outdir)
        return summary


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


def fit_joint(ev, setup, pool, config, group, seed, ckpt_path: Path, *, callback=None) -> JointFit:
    """NSGA-II on one joint with the curriculum, a checkpoint per generation and resume (see the module docstring)."""
    import uuid

    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM

    from flycompile.fit import checkpoint
    from flycompile.fit.problem import evaluate_population, make_problem

    space = ev.space
    Dj = len(ev.dofs)
    n_obj = 2 * Dj
    pop_size = int(config.population.get(group, 100))
    p_mut = float(config.mutation.get(group, 0.7))
    p_cx = float(config.crossover.get(group, 0.5))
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
        ck = checkpoint.load(ckpt_path)
        if ck["meta"].get("n_var") != space.n_var or ck["meta"].get("pop_size") != pop_size or ck["meta"].get("seed") != seed:
            raise FlycompileError(f"{ckpt_path}: checkpoint of a different problem (n_var, population or seed differ)")
        # checkpoints from before still_range_deg existed scored with the paper's objectives (= 0)
        if float(ck["meta"].get("still_range_deg", 0.0)) != float(config.still_range_deg):
            raise FlycompileError(f"{ckpt_path}: checkpoint scored with still_range_deg="
                                  f"{ck['meta'].get('still_range_deg', 0.0)}, this run has {config.still_range_deg} "
                                  f"(set it to match, or start in a new folder)")
        checkpoint.restore(algo, ck)
        state["gen"], state["n_evals"], state["failures"] = ck["generation"], ck["n_evals"], ck["failures"]
        state["n_failed"] = int(ck["meta"].get("n_failed", 0))
        state["F_identity"] = ck["meta"].get("F_identity")
        history = ck["history"]
        t_prev = float(ck["meta"].get("seconds", 0.0))
    t0 = time.perf_counter()
    bar = None
    if config.progress:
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
                "still_range_deg": float(config.still_range_deg),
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
    return JointFit(X=X, F=F, rank=rank, front=front, best=int(best), F_best=F[best], values_best=values_best,
                    history=history, failures=state["failures"], n_evals=state["n_evals"],
                    n_failed=state.get("n_failed", 0), pop_size=pop_size, generations=state["gen"],
                    seconds=t_prev + time.perf_counter() - t0, dof_names=ev.dof_names, objective_names=names,
                    F_identity=state["F_identity"], space=space)


# ----------------------------------------------------------------------------- files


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


def _write_pareto(path: Path, ev, res) -> None:
    space = ev.space
    X, F = res["X"][res["front"]], res["F"][res["front"]]
    shortest = np.min(np.stack([ev.geometry(X, r)[0].min(axis=1) for r in ev.refs]), axis=0)
    vals = space.values(X, shortest).reshape(len(X), -1)
    vnames = [f"{v.name}.{k}" for v in space.muscles for k in
              ("max_isometric_force_uN", "max_contraction_velocity", "optimal_fiber_length_mm", "tendon_slack_length_mm")]
    header = ["index", "compromise"] + list(res["objective_names"]) + list(space.names) + vnames
    rows = ([int(i), 1 if int(i) == res["best"] else 0, *map(float, F[j]), *map(float, X[j]), *map(float, vals[j])]
            for j, i in enumerate(res["front"]))
    write_csv(path, header, rows)


FAILURE_COLUMNS = ("group", "generation", "candidate", "reason")
CONVERGENCE_COLUMNS = ("group", "generation", "evaluations", "objective", "min")


def _convergence_rows(results):
    for g, r in results.items():
        for row in r["history"]:
            for name, v in zip(r["objective_names"], row[2:]):
                yield g, int(row[0]), int(row[1]), name, float(v)


def _convergence_plot(path: Path, results) -> None:
    plt = pyplot()

    fig, axes = plt.subplots(1, len(results), figsize=(4.2 * len(results), 3.4), squeeze=False)
    for ax, (g, r) in zip(axes[0], results.items()):
        h = np.asarray(r["history"], dtype=float)
        for j, name in enumerate(r["objective_names"]):
            ax.semilogy(h[:, 1], h[:, 2 + j], lw=1, label=name.replace("joint_LF", ""))
        ax.set_title(f"{g} (population {r['pop_size']})", fontsize=9)
        ax.set_xlabel("evaluations", fontsize=8)
        ax.set_ylabel("min over population", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=5)
    fig.tight_layout()
    save_png(fig, path)


def _write_specs(model, run_model, config, results, outdir: Path, seeds):
    """Write the fitted spec and its mirror; returns (fitted spec, mirrored spec or None, the fitted Model).

    `model`: the spec's Model; `run_model`: the one the fit ran (with its passive override).  The fitted
    Model is made in memory (:func:`flycompile.model.transforms.set_muscle_values` on `run_model`); the
    fitted spec written by :mod:`flycompile.model.derived` lowers to it.
    """
    import pymoo

    from flycompile.model.derived import fitted_spec_text, mirror_spec_text, passive_joints, write_spec
    from flycompile.model.ir import Provenance
    from flycompile.model.passive import passive_values
    from flycompile.model.transforms import set_muscle_values

    base = Path(model.source) if model.source else None
    if base is None or not base.is_file():
        raise FlycompileError("fit: the model has no source spec file to extend")
    out = Path(config.fitted_spec) if config.fitted_spec else outdir / f"{base.stem}_fitted.yaml"
    muscles = {}
    for g, r in results.items():
        for name, v in r["values_best"].items():
            moved = any(k != 0 for k in (config.ranges.get("insertion_half_width_mm", 0.005),
                                         config.ranges.get("via_half_width_mm", 0.0)))
            muscles[name] = {"values": (v["max_isometric_force"], v["max_contraction_velocity"],
                                        v["optimal_fiber_length"], v["tendon_slack_length"]),
                             "path": v["path"] if moved else None}
    order = [m.name for m in model.muscles if m.name in muscles]
    muscles = {n: muscles[n] for n in order}
    budget = ", ".join(f"{g}: {r['pop_size']} x {r['generations']} generations = {r['n_evals']} evaluations"
                       for g, r in results.items())
    source = (f"flycompile fit (NSGA-II, pymoo {pymoo.__version__}; SO -> FD on walking and grooming; {budget}; "
              f"seeds {seeds})")
    value_source = "flycompile fit (NSGA-II); see provenance"
    header = ("Generated by `flycompile run fit` (flycompile/experiments/fit.py): the muscle parameters fitted by\n"
              f"NSGA-II so that SO -> FD reproduces walking and grooming. {budget}.\n"
              "Do not edit by hand; rerun the fit.")
    joints = None
    if config.armature is not None:  # the muscles were fitted with this armature: the fitted leg keeps it
        joints = passive_joints(base, passive_values(run_model, ("armature",)),
                                source=f"the armature the fit ran with (flycompile run fit --set armature="
                                       f"{config.armature!r}; flycompile/model/passive.py)")
        header += f"\nFitted with every DoF's armature set to {config.armature!r} g*mm^2 (restated under joints)."
    name, description = f"{model.name}_fitted", f"{model.description} Muscle parameters fitted (flycompile fit)."
    text = fitted_spec_text(base_spec=base, out_path=out, name=name, description=description,
                            muscles=muscles, source=source, value_source=value_source, header=header, joints=joints)
    write_spec(out, text)
    fitted = set_muscle_values(run_model, muscles, provenance=Provenance(kind="fitted", source=value_source),
                               name=name, description=description, source=str(out.resolve()))
    mirror = _contralateral(base, config)
    if mirror is None:
        return out, None, fitted
    right = out.with_name(out.stem + "_right.yaml")
    write_spec(right, mirror_spec_text(fitted_spec=out, out_path=right, name=f"{model.name}_fitted_right",
                                       plane=mirror["plane"], rename=mirror["rename"],
                                       description=mirror["description"],
                                       header=f"Generated by `flycompile run fit`: {mirror['header']}"))
    return out, right, fitted


def _contralateral(base: Path, config) -> dict | None:
    """How the fitted leg is mirrored: ``config.mirror``, else ``data/contralateral.yaml`` beside the spec
    (species data, e.g. ``specs/drosophila/data/contralateral.yaml``); ``None``: no mirrored spec."""
    from flycompile.spec.sidecar import find_sidecar, read_sidecar

    if config.mirror is not None:
        d, where = config.mirror, "the mirror setting"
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


def _replays(model, fitted, config, outdir: Path) -> dict:
    """Whole-leg replay (ID → SO → FD, all joints free) of the original and the fitted model on each window."""
    from flycompile.experiments.replay import ReplaySettings, replay, write_outputs
    from flycompile.fit.problem import Window, load_window

    # `fitted`: the fitted Model in memory, with the fit's armature when it ran with one (as its spec)
    out = {}
    wins = [("walking", w) for w in config.walking] + [("grooming", w) for w in config.grooming]
    for phase, mdl in (("before", model), ("after", fitted)):
        for i, (kind, w) in enumerate(wins):
            tag = f"{phase}_{kind}" + (f"{i}" if sum(k == kind for k, _ in wins) > 1 else "")
            mo = load_window(mdl, Window(w.motion, w.start_s, w.duration_s))
            r = replay(mdl, mo, ReplaySettings(**dict(config.sim)))  # the fit's simulation settings, replay's others
            d = outdir / "replay" / tag
            d.mkdir(parents=True, exist_ok=True)
            s = write_outputs(d, mdl, r, plots=config.plots)
            fd = s.get("forward_dynamics", {})
            out[tag] = {"tracking": fd.get("tracking"), "instability": fd.get("instability"),
                        "mean_r2": fd.get("mean_r2"), "mean_rmse_over_range": fd.get("mean_rmse_over_range"),
                        "so_infeasible_frames": s["static_optimization"]["infeasible_frames"]}
    return out
