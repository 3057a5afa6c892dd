"""The `fit` experiment: NSGA-II fit of unknown muscle parameters so that SO → FD reproduces walking and grooming.

After Özdil, Ning et al. 2025 (Methods, "Muscle parameter optimisation"; their table of operator
settings and curriculum), on pymoo's NSGA-II.  This module is the config, the run and its files; the
machinery is :mod:`flycompile.fit` (settings, the windows' setup and one joint's fit in :mod:`flycompile.fit.run`;
its names stay importable from here):

* **Joints are fitted independently**, each with its own muscles (muscle ``group``: ThC 7 MTUs,
  CTr 6, FTi 2) and its own DoFs; the other DoFs follow the reference (:mod:`flycompile.fit.problem`).
* **Decision variables** per MTU (:mod:`flycompile.fit.params`): force ×[0.3, 3], velocity ×[0.4, 2.4],
  optimal fibre and tendon slack length ×[0.8, 1.2] (capped at 95 % of the shortest MTU length), the
  insertion point within a ±5 µm cube (optionally the via point).
* **Objectives** per DoF: MSE and 1 − Pearson r of reference vs simulated angles, walking + grooming.
  A DoF that moves less than ``still_range_deg`` (default 5°) in a window has no 1 − r term from it: the
  correlation with a nearly still angle is noise (walking CTr roll moves 1.8°).  ``still_range_deg=0``
  gives the paper's objectives exactly.  ``objectives: paper+feasibility`` adds one objective per joint, the
  mean static-optimisation deficit (per frame the largest torque the joint's muscles leave unmet, in units of the
  DoF's muscle capacity): a fit on the paper's terms alone sees muscles too weak for a pose only through the
  tracking error they cause, so it can pick a front whose held-out frames are mostly infeasible.
  ``feasibility_margin`` m > 1 scores that deficit on muscles 1/m as strong (active forces scaled, passive kept;
  the deficit then in units of the weakened capacity), for strength in reserve; the tracking terms keep the
  muscles' own activations.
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
  ``resume: true`` continues a stopped run where it stopped (finished joints are not rerun), exactly: the
  resumed fit is the one an uninterrupted run would have made.  So a resume is **refused** (exit 1), naming
  each change with both values, when anything that affects the answer differs from the checkpointed run:
  any fit or simulation setting (armature, timestep, windows, operators, ranges, penalty, ``--seed``, ...),
  the model (a digest of the lowered spec, so an edited spec or a spec it extends) or a motion file's
  content (named).  Allowed: ``progress``, ``plots``, ``report``, ``workers``, ``scheduler`` (objectives do
  not depend on the pool), ``fitted_spec``, ``mirror``, ``replay_fitted``, ``validation``, ``validate_front``
  (applied after the fit), and a
  larger generation budget when it continues the same sequence (more ``finetune_generations``; more
  ``warmup_generations`` while still warming up).  A damaged or foreign checkpoint is exit 1 naming the
  file (delete it, or run without resume).  A run writes into a staging folder beside ``outdir``
  (``.<name>.partial/``, :mod:`flycompile.results.folder`) that replaces ``outdir`` when the run has
  finished; a killed or failed run's checkpoints stay there for the resume, and the previous results in
  ``outdir`` are untouched until then.
* **Compromise**: on the final non-dominated front, each objective is scaled to [0, 1] over the front
  and the member with the smallest sum is chosen (ties: the first).
* **Held-out validation** (``validation``, :mod:`flycompile.fit.validation`): after the fit, the fitted leg (the
  compromise of every joint, as the fitted spec) is replayed on windows the fit never saw, with the whole leg
  free and no reserves (the replay ``replay_fitted`` makes of the training windows, at the fit's simulation
  settings), into ``validation/<name>/``.  Per window: per-DoF R², RMSE (°), RMSE/range, whether the DoF moves
  (> 5°), the share of SO-infeasible frames and the unmet torque share (Σ|τ_unmet| / Σ(|τ_muscle| + |τ_unmet|));
  in ``summary.json`` → ``validation``, in the checks (warnings against R² ≥ 0.9 on every moving DoF and SO
  feasible on ≥ 90 % of frames) and in the report's headline, one table with the fit's own windows (after)
  and the held-out ones side by side.  Defaults: grooming bout 1 from 0.5 s to its end, grooming bouts 2 and 3
  whole, ``data/motions/walking_df3d_lf.npz`` (another fly's walking, the DeepFly3D recording's left foreleg
  through ``ik``).  A held-out window that shares frames with a training window (same file by path or content,
  intersecting times) is refused when given and left out, with a note, when it is a default; a missing motion
  file is refused (exit 1, naming it) before the fit starts.  ``validate_front: true`` also replays every member
  of each joint's final front: fronts are per joint, so a member is the fitted spec with that joint's muscles
  replaced by the member's, the other joints at the compromise (``validation_front.csv``).
  ``replay_fitted: false`` turns off every replay after the fit, validation included.
* **Cross-validation by bout** (``cv``): ``{bouts: [...], folds: null | k | [[test bouts], ...]}``.  Each fold is a
  whole fit (cost: k fits) on the ``walking`` and ``grooming`` windows plus the bouts outside its test set (each
  bout joins the objectives of its ``behaviour``), validated on its test bouts (and on the ``validation`` windows
  it does not train on), into ``fold_<k>/`` with checkpoints in ``checkpoints/fold_<k>/`` (resumable).  ``cv.csv``,
  ``summary.json`` → ``cv.per_bout`` and the headline give each bout's figures from the fold that held it out;
  ``cv.mean_over_bouts`` their means.  ``folds: [[i]]`` is one train/test split.  A cross-validated run writes no
  fitted spec at ``fitted_spec``: the model to use is a fit on every bout, run without ``cv``.

Files: ``pareto_<group>.csv`` (decision variables, decoded physical values, objectives of the
non-dominated front), ``convergence.csv`` / ``convergence.png`` (per generation: evaluations, the
minimum of every objective), ``failures.csv``, ``compromise.json``, the fitted spec
(``<name>_fitted.yaml``, extends the original, provenance "fitted") and its mirror
(``<name>_fitted_right.yaml``), ``replay/{before,after}_{walking,grooming}/`` (the whole-leg replay
of the original and the fitted model: summary, angles plot), ``validation/<name>/`` (the held-out replays),
``validation_front.csv`` (``validate_front``), with ``cv`` ``fold_<k>/`` (each fold's files, its
``fold_summary.json``) and ``cv.csv``, and ``summary.json`` (Experiment base).
CLI: ``flycompile run fit [SPEC] --set scheduler=tcp://HOST:PORT --set resume=true``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Literal, Optional, Union

import numpy as np
from pydantic import Field, field_validator

from flycompile.errors import FlycompileError
from flycompile.experiments.base import Check, Experiment, ExperimentConfig, Headline
from flycompile.results.headline import Table, cell
from flycompile.fit.run import contralateral, fit_joint, fit_setup
from flycompile.fit.settings import FitSettings
from flycompile.io import atomic_write_text
from flycompile.results.figures import pyplot, save_png
from flycompile.results.tables import write_csv

# The fitting machinery moved to flycompile.fit (settings, run); this module stays its public path.
from flycompile.fit.run import CONTRALATERAL, JointFit, compromise_index, decode_candidate  # noqa: E402, F401, I001
from flycompile.fit.settings import (MOTIONS, PAPER_CROSSOVER, PAPER_MUTATION,  # noqa: E402, F401, I001
                                     PAPER_POPULATION, WindowConfig)
from flycompile.fit.settings import CrossValidation, HELDOUT_DEFAULTS, ValidationWindow  # noqa: E402, I001


class FitConfig(FitSettings, ExperimentConfig):
    """The fit's settings: :class:`~flycompile.fit.settings.FitSettings` (the simulation's, the same keys as replay's,
    and the NSGA-II run's), then what the experiment writes (the fitted spec, its mirror, the replays, the plots)."""

    fitted_spec: Optional[str] = Field(default=None, description="where to write the fitted spec "
                                                                  "(default: <outdir>/<name>_fitted.yaml)")
    fitted_description: Optional[str] = Field(
        default=None, description="the fitted spec's description (default: the spec's, with 'Muscle parameters "
        "fitted (flycompile fit).' appended); give one when the spec's own says what the fit changes (e.g. 'unfitted')")
    mirror: Optional[dict] = Field(default=None, description="how the fitted leg is mirrored into the contralateral "
                                   "spec: {plane: xy|yz|xz (required), rename: [[LF, RF], ...] (name prefixes; "
                                   "default none), description, header (optional texts)}, nothing else filled in. "
                                   "Default null: data/contralateral.yaml beside the spec, and no mirrored spec "
                                   "when there is none")
    replay_fitted: bool = Field(default=True, description="replay the original and fitted models (whole leg) on the "
                                "walking and grooming windows, into replay/{before,after}_<behaviour>/, and the "
                                "fitted model on the `validation` windows (false: no replay after the fit at all)")
    validation: Union[Literal["default"], list[ValidationWindow]] = Field(
        default="default",
        description="held-out windows the fit does not see: {motion, start_s, duration_s, label, behaviour}; after "
        "the fit the compromise (the fitted spec) is replayed on each with the whole leg and no reserves, as "
        "replay_fitted replays the training windows (flycompile.fit.validation), into validation/<label>/, and its "
        "per-DoF R², RMSE, SO-infeasible share and unmet torque share go into summary.json (`validation`) and the "
        "report's headline beside the training windows'. \"default\": grooming bout 1 from 0.5 s to its end, "
        "grooming bouts 2 and 3 whole, and data/motions/walking_df3d_lf.npz (the DeepFly3D walking, left foreleg, "
        "through ik) (flycompile.fit.settings.HELDOUT_DEFAULTS). A window that shares frames with a walking or "
        "grooming window (same motion file, intersecting times) is refused when given, and left out with a note when "
        "it is one of the defaults; a missing motion file is refused (exit 1) before the fit starts. Does not affect "
        "the fit: may change on resume. [] for none")
    validate_front: bool = Field(
        default=False, description="also replay every member of each joint's final front on the validation "
        "windows: the fitted spec with that joint's muscles replaced by the member's (the other joints keep the "
        "compromise; fronts are per joint), into validation_front.csv and summary.json validation.front. Costs "
        "(front sizes summed) x validation windows replays")
    cv: Optional[CrossValidation] = Field(
        default=None, description="cross-validation by bout: {bouts: [{motion, start_s, duration_s, label, "
        "behaviour: walking|grooming}, ...], folds: null (leave one bout out) | k | [[test bout indices], ...]}. "
        "Each fold is a whole fit (cost: k fits) on the `walking` and `grooming` windows plus the bouts outside its "
        "test set, validated on its test bouts (and on the `validation` windows it does not train on), into "
        "fold_<k>/ (fitted spec, replays, validation/), checkpoints/fold_<k>/; cv.csv and the headline give each "
        "bout's figures from the fold that held it out. No fitted spec at `fitted_spec`: fit on every bout for "
        "that. null: one fit")
    plots: bool = Field(default=True, description="write PNG plots (convergence.png, the replays' angles)")
    progress: bool = Field(default=True, description="show a progress bar over each joint's generations (stderr)")

    def validation_windows(self) -> tuple[list, bool]:
        """(the held-out windows asked for, whether they were given rather than the defaults)."""
        if self.validation == "default":
            return list(HELDOUT_DEFAULTS), False
        return list(self.validation), True

    @field_validator("validation")
    @classmethod
    def _unique_names(cls, v):
        if isinstance(v, str):
            return v
        names = [w.name() for w in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"held-out window names must differ (they name the folders validation/<name>/; give "
                             f"each a label): {', '.join(dup)}")
        return v


#: CPU seconds per second of reference motion of one candidate evaluation (geometry, SO, lockstep FD of every
#: training window) at the default timestep, measured: the foreleg refit (results/fit_foreleg_refit/README.md,
#: "Time", with the compiled frame loop) took 1,528 s of fitting on 2 workers for 9,800 evaluations of 1.448 s of
#: motion each (2 x 1528 / 9800 / 1.448 = 0.215; per joint 0.25 ThC and CTr, 0.17 FTi) on this project's 2-core
#: machine.  Cost grows with the windows' length and 1/timestep.
SECONDS_PER_MOTION_SECOND = 0.22
#: the default windows' motion (the FlyMimic walking clip, 0.448 s, and 0.5 s of grooming bout 1), s
DEFAULT_WINDOW_SECONDS = 0.948
#: CPU seconds of one evaluation on the default windows (for the record: SECONDS_PER_MOTION_SECOND x their length)
SECONDS_PER_EVALUATION = SECONDS_PER_MOTION_SECOND * DEFAULT_WINDOW_SECONDS


def _window_seconds(w) -> float:
    """A training window's length in s, for the time estimate: its ``duration_s``, else its motion's length after
    ``start_s`` (read from the file's time axis, an .npz's ``t``); the default grooming window's 0.5 s when that
    cannot be read cheaply (the estimate is only an estimate; the run reads the file properly)."""
    if w.duration_s is not None:
        return float(w.duration_s)
    try:
        from flycompile.paths import resolve_input

        with np.load(resolve_input(w.motion), allow_pickle=False) as z:
            t = np.asarray(z["t"], dtype=float)
        return max(0.0, float(t[-1] - t[0]) - float(w.start_s))
    except Exception:  # noqa: BLE001  (CSV or other formats: not read here)
        return 0.5
DEFAULT_TIMESTEP = 1e-4


class Fit(Experiment):
    """NSGA-II fit of the muscle parameters, joint by joint, so that SO → FD reproduces walking and grooming.

    The protocol is the module docstring's."""

    name = "fit"
    Config = FitConfig
    needs = ("mjcf",)
    extras = ("pymoo",)
    resume_files = ("checkpoints",)  # checkpoints/<group>.npz: what `resume: true` continues from
    output_settings = ("fitted_spec",)  # written (into the staging folder when inside outdir), never read

    #: test hook: called as ``callback(group, generation)`` after each checkpoint (may raise to stop the run)
    callback = None

    def expected_seconds(self, config: FitConfig):
        """(seconds, how estimated) of the fit: evaluations (population x generations per joint) at the measured
        :data:`SECONDS_PER_EVALUATION`, over the local workers (None with a Dask scheduler: its size is unknown)."""
        import os

        if config.scheduler:
            return None
        generations = config.warmup_generations + config.finetune_generations
        evaluations = sum(config.population[j] * generations for j in config.joints)
        workers = config.workers or os.cpu_count() or 1
        windows = [*config.walking, *config.grooming]
        if config.cv is not None:  # one fit per fold, each on the windows plus its training bouts
            folds = [[*windows, *[b for i, b in enumerate(config.cv.bouts) if i not in test]]
                     for test in config.cv.test_sets()]
        else:
            folds = [windows]
        motion_s = [sum(_window_seconds(w) for w in f) for f in folds]
        per_eval = [SECONDS_PER_MOTION_SECOND * m * DEFAULT_TIMESTEP / config.timestep for m in motion_s]
        upto = "up to " if config.resume else ""  # finished joints are not rerun
        how = (f"{upto}{evaluations:,} evaluations (population x {generations} generations per joint) of "
               f"{max(motion_s):.2g} s of motion at ~{max(per_eval):.2g} CPU s each (measured: the foreleg refit), "
               f"over {workers} worker(s)")
        if config.replay_fitted:  # not timed here: they are replays, not evaluations
            how += ("; then the whole-leg replays after the fit (training and held-out windows: ~3 min with the "
                    "default validation windows, 30 s of motion, on this machine)")
        if config.cv is not None:
            how = f"{len(folds)} folds of " + how
        return sum(evaluations * p for p in per_eval) / workers, how

    def _run(self, model, config: FitConfig, rng, outdir: Path) -> dict:
        if config.cv is not None:
            return self._cross_validate(model, config, rng, outdir)
        return self._fit_once(model, config, rng, outdir, outdir / "checkpoints")

    def _cross_validate(self, model, config: FitConfig, rng, outdir: Path) -> dict:
        """One fit per fold of ``cv`` (see the setting), each into ``fold_<k>/`` with its checkpoints in
        ``checkpoints/fold_<k>/`` (so a resume continues every fold); the held-out figures of each bout come from
        the fold that held it out."""
        from flycompile.fit.validation import heldout_windows

        if not config.replay_fitted:
            raise FlycompileError("fit: setting 'cv' validates each fold by replaying its held-out bouts after the "
                                  "fit: it needs replay_fitted: true")
        cv = config.cv
        seed_seq = getattr(rng.bit_generator, "seed_seq", None)
        run_seed = getattr(seed_seq, "entropy", 0)
        base = config.model_dump(mode="json")
        plans = []
        for k, test in enumerate(cv.test_sets(), start=1):
            train = [b for i, b in enumerate(cv.bouts) if i not in test]
            held = [cv.bouts[i] for i in test]
            walking = [*config.walking, *[_window(b) for b in train if b.behaviour == "walking"]]
            grooming = [*config.grooming, *[_window(b) for b in train if b.behaviour == "grooming"]]
            if not walking and not grooming:
                raise FlycompileError(f"fit: setting 'cv': fold {k} has nothing to train on")
            try:  # a test bout that shares frames with the fold's training would not be held out
                heldout_windows(held, [*walking, *grooming], explicit=True, setting="cv")
            except FlycompileError as e:
                raise FlycompileError(f"fit: fold {k} of cv (test bouts {', '.join(b.name() for b in held)}): "
                                      f"{str(e).removeprefix('fit: ')}") from None
            # the `validation` windows this fold does not train on (the others are left out, with a note)
            extra, notes = heldout_windows([w for w in config.validation_windows()[0]
                                            if w.name() not in {b.name() for b in held}],
                                           [*walking, *grooming], explicit=False)
            sub = FitConfig.model_validate({**base, "cv": None, "fitted_spec": None,
                                            "walking": [w.model_dump() for w in walking],
                                            "grooming": [w.model_dump() for w in grooming],
                                            "validation": [w.model_dump() for w in [*held, *extra]]})
            plans.append((k, sub, [b.name() for b in held], [b.name() for b in train], notes))
        folds = []
        for k, sub, held, train, notes in plans:
            d = outdir / f"fold_{k}"
            d.mkdir(exist_ok=True)
            s = self._fit_once(model, sub, np.random.default_rng([int(run_seed or 0), k]), d,
                               outdir / "checkpoints" / f"fold_{k}")
            if notes:
                s.setdefault("validation", {}).setdefault("notes", []).extend(notes)
            atomic_write_text(d / "fold_summary.json", json.dumps(s, indent=2) + "\n")
            folds.append({"fold": k, "test": held, "train": train, **s})
        per_bout = {}
        for f in folds:
            for name in f["test"]:
                per_bout[name] = {"fold": f["fold"], **f["validation"]["windows"][name]}
        _write_cv_csv(outdir / "cv.csv", per_bout, list(model.dof_names))
        return {"cv": {"bouts": [b.model_dump() for b in cv.bouts], "test_sets": cv.test_sets(), "per_bout": per_bout,
                       "mean_over_bouts": _mean_over_bouts(per_bout)},
                "folds": folds,
                "fit": {"evaluations": int(sum(f["fit"]["evaluations"] for f in folds)),
                        "seconds": float(sum(f["fit"]["seconds"] for f in folds))}}

    def _fit_once(self, model, config: FitConfig, rng, outdir: Path, ckpt_dir: Path) -> dict:
        from flycompile.model.passive import override_passive
        from flycompile.parallel import Pool

        from flycompile.fit import checkpoint

        from flycompile.fit.validation import check_motions, heldout_windows

        spec_model = model  # the fitted spec extends the spec itself, not the run's passive override
        # the held-out windows, checked before any work: none may share frames with a training window, all must exist
        heldout, heldout_notes = [], []
        wanted, explicit = config.validation_windows()
        if config.replay_fitted and wanted:
            heldout, heldout_notes = heldout_windows(wanted, [*config.walking, *config.grooming], explicit=explicit)
            check_motions(heldout, model=model)
        # --seed, to name it when a resume changes it (Experiment.run seeds `rng` with it)
        seed_seq = getattr(rng.bit_generator, "seed_seq", None)
        run_seed = getattr(seed_seq, "entropy", None)
        seeds = [int(s) for s in rng.integers(0, 2 ** 31 - 1, size=len(config.joints))]
        # what each joint's answer depends on, recorded in its checkpoints; a resume is checked against it first,
        # before the (slow) setup, so a refused resume costs nothing
        digest = checkpoint.model_digest(spec_model)
        motions = {w.motion: checkpoint.motion_digest(w.motion) for w in [*config.walking, *config.grooming]}
        settings = {g: checkpoint.run_settings(config, g, run_seed=run_seed, joint_seed=s, model=digest,
                                               motions=motions) for g, s in zip(config.joints, seeds)}
        ckpts = {g: ckpt_dir / f"{g}.npz" for g in config.joints}
        if config.resume:
            for g, path in ckpts.items():
                if path.exists():
                    checkpoint.check_resume(path, checkpoint.load(path, group=g), settings[g])
        model = override_passive(model, armature=config.armature)
        run = fit_setup(model, config)
        ckpt_dir.mkdir(parents=True, exist_ok=True)
        pool = Pool(workers=config.workers, scheduler=config.scheduler)
        pool_kind, pool_workers = pool.kind, pool.workers
        results, failures_all, front_values = {}, [], {}
        t0 = time.perf_counter()
        try:
            for group, seed in zip(config.joints, seeds):
                ev, setup = run.joint(group)
                res = fit_joint(ev, setup, pool, config, group, seed, ckpts[group], callback=self.callback,
                                progress=config.progress, settings=settings[group])
                results[group] = res
                if config.validate_front and heldout:  # decoded now, while the joint's evaluator is at hand
                    front_values[group] = [(int(i), decode_candidate(ev, res.X[i])) for i in res.front]
                failures_all += [{"group": group, **f} for f in res.failures]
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
            if heldout or heldout_notes:
                summary["validation"] = _validation(fitted, heldout, heldout_notes, config, outdir, front_values,
                                                    {g: r.best for g, r in results.items()})
        return summary

    def _checks(self, summary: dict, config) -> list[Check]:
        """Verdicts on the fit: hard when every evaluation of a joint failed (its compromise is meaningless);
        a warning when more than 10 % of a joint's evaluations failed (unstable candidates: see failures.csv); per
        held-out window, warnings against the goal of issue 17 (forward dynamics stable, R² >= 0.9 on every DoF that
        moves, SO feasible on >= 90 % of the frames): a fit that misses them is still the fit it is.  With ``cv``:
        the same per fold, and per bout from the fold that held it out."""
        if "cv" in summary:
            checks = [c for f in summary["folds"] for c in _fit_checks(f["fit"], f"fold {f['fold']}: ")]
            return checks + _heldout_checks(summary["cv"]["per_bout"])
        return _fit_checks(summary["fit"]) + _heldout_checks((summary.get("validation") or {}).get("windows") or {})

    def _headline(self, summary: dict, config) -> Headline:
        """Per joint: evaluations, failures and the compromise's objectives (one column per objective name); then
        the fitted leg's whole-leg replays of the fit's windows and the held-out ones, side by side.  With ``cv``: per
        fold its bouts and evaluations, then each bout's held-out figures from the fold that held it out."""
        if "cv" in summary:
            return _cv_headline(summary)
        joints = summary["fit"]["joints"]
        names = list(dict.fromkeys(k for j in joints.values() for k in j["compromise_objectives"]))
        rows = [[g, j["evaluations"], j["failed_evaluations"], *[j["compromise_objectives"].get(k) for k in names]]
                for g, j in joints.items()]
        lines = [("evaluations", summary["fit"]["evaluations"]), ("fitting time (s)", summary["fit"]["seconds"]),
                 ("fitted spec", summary.get("fitted_spec"))]
        for label, r in (summary.get("replay") or {}).items():
            if isinstance(r, dict) and "mean_r2_moving" in r:
                lines.append((f"replay {label}: mean R² over the DoFs that move", r.get("mean_r2_moving")))
        replays = summary.get("replay") or {}
        rows_in = [(f"fit: {tag.removeprefix('after_')}", r["figures"]) for tag, r in replays.items()
                   if tag.startswith("after_") and isinstance(r, dict) and r.get("figures")]
        rows_in += [(f"held out: {n}", f) for n, f in ((summary.get("validation") or {}).get("windows") or {}).items()]
        table = _tracking_table(rows_in, "whole-leg replay of the fitted leg: the fit's windows and the held-out ones "
                                "(R² per DoF)", (summary.get("validation") or {}).get("notes") or [])
        return Headline("fit: evaluations and the compromise's objectives per joint (lower is better)",
                        ["joint", "evaluations", "failed"] + names, rows, lines,
                        tables=[table] if table is not None else [])


def _window(b) -> WindowConfig:
    return WindowConfig(motion=b.motion, start_s=b.start_s, duration_s=b.duration_s, motion_leg=b.motion_leg,
                        leg=b.leg)


def _fit_checks(fit: dict, prefix: str = "") -> list[Check]:
    checks = []
    for g, j in fit["joints"].items():
        n, bad = j["evaluations"], j["failed_evaluations"]
        checks.append(Check(f"{prefix}{g}: some evaluations succeeded", bad < n, bad, f"< {n}",
                            f"all {n} evaluations of {g} failed (failures.csv says why)", hard=True))
        checks.append(Check(f"{prefix}{g}: failed evaluations <= 10 %", bad <= 0.1 * n, bad, round(0.1 * n, 1),
                            f"{bad} of {n} evaluations of {g} failed (failures.csv)"))
    return checks


def _heldout_checks(windows: dict) -> list[Check]:
    checks = []
    for name, f in windows.items():
        inst = f.get("instability")
        checks.append(Check(f"held out {name}: forward dynamics stable", inst is None,
                            None if inst is None else inst.get("time_s"), None,
                            "" if inst is None else f"unstable at t = {inst.get('time_s')} s, {inst.get('dof')}: "
                            f"{inst.get('reason')}"))
        weak = {d: None if v["r2"] is None else round(v["r2"], 3) for d, v in f["per_dof"].items()
                if v["moving"] and (v["r2"] is None or v["r2"] < 0.9)}
        checks.append(Check(f"held out {name}: moving DoFs tracked (R² >= 0.9)", not weak, weak or None, 0.9,
                            "R² below 0.9 on " + ", ".join(f"{d} ({x})" for d, x in weak.items())))
        share = f["so_infeasible_share"]
        checks.append(Check(f"held out {name}: SO feasible on >= 90 % of frames", share <= 0.1, round(share, 4),
                            0.1, f"static optimisation infeasible on {f['so_infeasible_frames']} of {f['frames']} "
                            "frames: the muscles cannot produce the motion's torques there"))
    return checks


def _cv_headline(summary: dict) -> Headline:
    folds = summary["folds"]
    rows = [[f["fold"], ", ".join(f["test"]), ", ".join(f["train"]), f["fit"]["evaluations"],
             sum(j["failed_evaluations"] for j in f["fit"]["joints"].values())] for f in folds]
    mean = summary["cv"]["mean_over_bouts"]
    lines = [("evaluations (all folds)", summary["fit"]["evaluations"]),
             ("fitting time, all folds (s)", summary["fit"]["seconds"]),
             ("held-out bouts: mean of their mean R² over the moving DoFs", mean.get("mean_r2_moving")),
             ("held-out bouts: lowest R² of a moving DoF", mean.get("min_r2_moving")),
             ("held-out bouts: mean SO-infeasible share", mean.get("so_infeasible_share"))]
    per_bout = summary["cv"]["per_bout"]
    table = _tracking_table([(f"{n} (fold {f['fold']})", f) for n, f in per_bout.items()],
                            "cross-validation by bout: each bout replayed by the fold that held it out (R² per DoF)",
                            [n for f in folds for n in (f.get("validation") or {}).get("notes") or []])
    return Headline(f"fit, cross-validated by bout: {len(folds)} folds (one fit each)",
                    ["fold", "held out", "trained on", "evaluations", "failed"], rows, lines,
                    tables=[table] if table is not None else [])


def _mean_over_bouts(per_bout: dict) -> dict:
    """Means over the held-out bouts (each from the fold that held it out): of each moving DoF's R², of the mean R²
    over the moving DoFs, of the SO-infeasible and unmet shares; the lowest R² of a moving DoF."""
    def mean(xs):
        xs = [x for x in xs if x is not None]
        return float(np.mean(xs)) if xs else None

    dofs = list(dict.fromkeys(d for f in per_bout.values() for d in f["per_dof"]))
    return {"r2_per_dof_moving": {d: mean([f["per_dof"][d]["r2"] for f in per_bout.values()
                                           if d in f["per_dof"] and f["per_dof"][d]["moving"]]) for d in dofs},
            "mean_r2_moving": mean([f["mean_r2_moving"] for f in per_bout.values()]),
            "min_r2_moving": min((f["min_r2_moving"] for f in per_bout.values() if f["min_r2_moving"] is not None),
                                 default=None),
            "so_infeasible_share": mean([f["so_infeasible_share"] for f in per_bout.values()]),
            "unmet_torque_share": mean([f["unmet_torque_share"] for f in per_bout.values()])}


CV_COLUMNS = ("bout", "fold", "behaviour", "frames", "mean_r2_moving", "min_r2_moving", "so_infeasible_share",
              "unmet_torque_share")


def _write_cv_csv(path: Path, per_bout: dict, dofs: list) -> None:
    rows = ([n, f["fold"], f.get("behaviour"), f["frames"], f["mean_r2_moving"], f["min_r2_moving"],
             f["so_infeasible_share"], f["unmet_torque_share"],
             *[(f["per_dof"].get(d) or {}).get("r2") for d in dofs],
             *[int(bool((f["per_dof"].get(d) or {}).get("moving"))) for d in dofs]]
            for n, f in per_bout.items())
    write_csv(path, [*CV_COLUMNS, *[f"r2_{d}" for d in dofs], *[f"moving_{d}" for d in dofs]], rows,
              quoted=("bout", "behaviour"))


def _tracking_table(rows_in, title: str, notes=()):
    """The fitted leg's whole-leg replay without reserves, one row per window (`rows_in`: [(name, figures of
    :func:`flycompile.fit.validation.heldout_figures`)]): per DoF R² (a DoF that moves <= 5° in a window: its R²
    marked "still", not in the means), mean and minimum R² over the moving DoFs, SO-infeasible frames, unmet torque
    share, forward dynamics stable or not."""
    if not rows_in:
        return None
    dofs = list(dict.fromkeys(d for _, f in rows_in for d in f["per_dof"]))
    rows = []
    for name, f in rows_in:
        cells = [name, f["frames"]]
        for d in dofs:
            v = f["per_dof"].get(d) or {}
            r2 = v.get("r2")
            cells.append(r2 if v.get("moving") or r2 is None else f"{cell(r2)} (still)")
        inst = f.get("instability")
        cells += [f["mean_r2_moving"], f["min_r2_moving"], f["so_infeasible_share"], f["unmet_torque_share"],
                  "stable" if inst is None else f"unstable at {inst.get('time_s')} s"]
        rows.append(cells)
    text = ["Whole-leg replay of the fitted leg, no reserves, the fit's simulation settings (flycompile.fit."
            "validation). A DoF moves when its reference spans more than 5° in the window; a still DoF's R² is "
            "marked and left out of the means. Unmet torque: Σ|τ_unmet| / Σ(|τ_muscle| + |τ_unmet|), the torque "
            "SO could not meet."]
    return Table(title, ["window", "frames", *[d.removeprefix("joint_") for d in dofs], "mean R² (moving)",
                         "min R² (moving)", "SO infeasible (share of frames)", "unmet torque share",
                         "forward dynamics"], rows, [*text, *notes])


# ----------------------------------------------------------------------------- files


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


def _muscle_entries(config, values: dict) -> dict:
    """:func:`~flycompile.fit.run.decode_candidate`'s values as :func:`flycompile.model.transforms.set_muscle_values`
    and the fitted spec take them (paths only when the fit moved path points)."""
    moved = any(k != 0 for k in (config.ranges.get("insertion_half_width_mm", 0.005),
                                 config.ranges.get("via_half_width_mm", 0.0)))
    return {name: {"values": (v["max_isometric_force"], v["max_contraction_velocity"], v["optimal_fiber_length"],
                              v["tendon_slack_length"]),
                   "path": v["path"] if moved else None} for name, v in values.items()}


def fitted_name(model_name: str, base_stem: str, out_stem: str) -> str:
    """The fitted model's name: ``<model>_fitted``, or, when the fitted spec's file is named otherwise
    (``fitted_spec=specs/drosophila/foreleg_refit.yaml``), ``<model>_<what the file name adds>``
    (``drosophila_foreleg_refit``): two fits of one leg written to two specs get two names, so their results folders
    (``results/<experiment>-<model name>``) and reports do not take each other's place."""
    if out_stem in (base_stem, f"{base_stem}_fitted"):
        return f"{model_name}_fitted"
    suffix = out_stem[len(base_stem):].lstrip("_") if out_stem.startswith(base_stem) else out_stem
    return f"{model_name}_{suffix}"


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
    from flycompile.results.folder import into_staging

    base = Path(model.source) if model.source else None
    if base is None or not base.is_file():
        raise FlycompileError("fit: the model has no source spec file to extend")
    # a fitted_spec inside the results folder is written into its staging folder (outdir), which becomes it
    out = into_staging(config.fitted_spec, outdir) if config.fitted_spec else outdir / f"{base.stem}_fitted.yaml"
    muscles = {}
    for g, r in results.items():
        muscles.update(_muscle_entries(config, r["values_best"]))
    order = [m.name for m in model.muscles if m.name in muscles]
    muscles = {n: muscles[n] for n in order}
    budget = ", ".join(f"{g}: {r['pop_size']} x {r['generations']} generations = {r['n_evals']} evaluations"
                       for g, r in results.items())
    seen = " and ".join(k for k in ("walking", "grooming") if getattr(config, k)) or "its windows"
    source = (f"flycompile fit (NSGA-II, pymoo {pymoo.__version__}; SO -> FD on {seen}; {budget}; "
              f"seeds {seeds})")
    value_source = "flycompile fit (NSGA-II); see provenance"
    header = ("Generated by `flycompile run fit` (flycompile/experiments/fit.py): the muscle parameters fitted by\n"
              f"NSGA-II so that SO -> FD reproduces {seen}. {budget}.\n"
              "Do not edit by hand; rerun the fit.")
    joints = None
    if config.armature is not None:  # the muscles were fitted with this armature: the fitted leg keeps it
        joints = passive_joints(base, passive_values(run_model, ("armature",)),
                                source=f"the armature the fit ran with (flycompile run fit --set armature="
                                       f"{config.armature!r}; flycompile/model/passive.py)")
        header += f"\nFitted with every DoF's armature set to {config.armature!r} g*mm^2 (restated under joints)."
    name = fitted_name(model.name, base.stem, out.stem)
    description = config.fitted_description or f"{model.description} Muscle parameters fitted (flycompile fit)."
    text = fitted_spec_text(base_spec=base, out_path=out, name=name, description=description,
                            muscles=muscles, source=source, value_source=value_source, header=header, joints=joints)
    write_spec(out, text)
    fitted = set_muscle_values(run_model, muscles, provenance=Provenance(kind="fitted", source=value_source),
                               name=name, description=description, source=str(out.resolve()))
    mirror = contralateral(base, config.mirror)
    if mirror is None:
        return out, None, fitted
    right = out.with_name(out.stem + "_right.yaml")
    write_spec(right, mirror_spec_text(fitted_spec=out, out_path=right, name=f"{name}_right",
                                       plane=mirror["plane"], rename=mirror["rename"],
                                       description=mirror["description"],
                                       header=f"Generated by `flycompile run fit`: {mirror['header']}"))
    return out, right, fitted


def _replays(model, fitted, config, outdir: Path) -> dict:
    """Whole-leg replay (ID → SO → FD, all joints free) of the original and the fitted model on each window."""
    from flycompile.experiments.replay import write_outputs
    from flycompile.fit.validation import heldout_figures, heldout_replay, load_heldout

    # `fitted`: the fitted Model in memory, with the fit's armature when it ran with one (as its spec); the replay is
    # the held-out validation's (no reserves, the fit's simulation settings), so the two sets of figures compare
    out = {}
    wins = [("walking", w) for w in config.walking] + [("grooming", w) for w in config.grooming]
    for phase, mdl in (("before", model), ("after", fitted)):
        for i, (kind, w) in enumerate(wins):
            tag = f"{phase}_{kind}" + (f"{i}" if sum(k == kind for k, _ in wins) > 1 else "")
            r = heldout_replay(mdl, load_heldout(mdl, w), config.sim)
            d = outdir / "replay" / tag
            d.mkdir(parents=True, exist_ok=True)
            s = write_outputs(d, mdl, r, plots=config.plots)
            fd = s.get("forward_dynamics", {})
            out[tag] = {"tracking": fd.get("tracking"), "instability": fd.get("instability"),
                        "mean_r2": fd.get("mean_r2"), "mean_rmse_over_range": fd.get("mean_rmse_over_range"),
                        "mean_r2_moving": fd.get("mean_r2_moving"),
                        "so_infeasible_frames": s["static_optimization"]["infeasible_frames"],
                        "figures": heldout_figures(r)}
    return out


def _validation(fitted, windows, notes, config, outdir: Path, front_values: dict, best: dict) -> dict:
    """The held-out validation (:mod:`flycompile.fit.validation`): the fitted Model replayed on each held-out window,
    whole leg, no reserves, into ``validation/<name>/``; with ``validate_front``, every front member too."""
    from flycompile.experiments.replay import write_outputs
    from flycompile.fit.validation import MOVING_RANGE_DEG, heldout_figures, heldout_replay, load_heldout

    out = {"replay": "whole leg, no reserves, the fit's simulation settings (flycompile.fit.validation)",
           "moving_range_deg": MOVING_RANGE_DEG, "notes": list(notes), "windows": {}}
    motions, figures = {}, {}
    for w in windows:
        name = w.name()
        mo = motions[name] = load_heldout(fitted, w)
        r = heldout_replay(fitted, mo, config.sim, progress=config.progress)
        d = outdir / "validation" / name
        d.mkdir(parents=True, exist_ok=True)
        write_outputs(d, fitted, r, plots=config.plots)
        f = figures[name] = heldout_figures(r)
        out["windows"][name] = {"window": w.model_dump(), "behaviour": w.behaviour, **f}
    if config.validate_front and front_values:
        out["front"] = _validate_front(fitted, motions, figures, config, outdir, front_values, best)
    return out


VALIDATION_FRONT_COLUMNS = ("group", "member", "compromise", "window", "mean_r2_moving", "min_r2_moving",
                            "so_infeasible_share", "unmet_torque_share")


def _validate_front(fitted, motions: dict, figures: dict, config, outdir: Path, front_values: dict, best: dict) -> dict:
    """Every member of each joint's final front on the held-out windows.  Fronts are per joint (each joint's NSGA-II
    is its own), so a member is replayed as the fitted spec with that joint's muscles replaced by the member's and
    the other joints at the compromise: the question it answers is "would another member of this joint's front
    have held better?".  Written to ``validation_front.csv``; per joint, the member whose worst window (lowest
    minimum R² over the moving DoFs) is best."""
    from flycompile.fit.validation import heldout_figures, heldout_replay
    from flycompile.model.transforms import set_muscle_values

    dofs = list(fitted.dof_names)
    rows, out = [], {}
    bar = None
    if config.progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(len(m) for m in front_values.values()), desc="validation of the fronts", unit="member",
                   leave=False)
    for g, members in front_values.items():
        worst = {}
        for idx, values in members:
            if idx == best[g]:
                figs = figures
            else:
                mdl = set_muscle_values(fitted, _muscle_entries(config, values))
                figs = {n: heldout_figures(heldout_replay(mdl, mo, config.sim)) for n, mo in motions.items()}
            for n, f in figs.items():
                rows.append([g, idx, int(idx == best[g]), n, f["mean_r2_moving"], f["min_r2_moving"],
                             f["so_infeasible_share"], f["unmet_torque_share"],
                             *[f["per_dof"][d]["r2"] for d in dofs]])
            mins = [f["min_r2_moving"] for f in figs.values()]
            worst[idx] = min((m for m in mins if m is not None), default=None)
            if bar is not None:
                bar.update(1)
        scored = {i: v for i, v in worst.items() if v is not None}
        top = max(scored, key=lambda i: scored[i]) if scored else None
        out[g] = {"members": len(members), "compromise": best[g], "compromise_worst_min_r2": worst.get(best[g]),
                  "best_member": top, "best_member_worst_min_r2": scored.get(top) if top is not None else None}
    if bar is not None:
        bar.close()
    write_csv(outdir / "validation_front.csv", [*VALIDATION_FRONT_COLUMNS, *[f"r2_{d}" for d in dofs]], rows)
    return out
