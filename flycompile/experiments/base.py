"""The experiment interface: public `run` does bookkeeping (config check, seeding, timing, provenance), `_run` the work.

Pattern from pymoo's Algorithm: a subclass defines ``name``, a pydantic ``Config``
and ``_run(model, config, rng, outdir) -> dict`` (summary numbers); ``run``
validates the config (errors name the key and the valid keys), checks that the backends the
experiment ``needs`` are registered, takes the output folder (:mod:`flycompile.results.folder`: a
lock, a staging folder the run writes into, swapped in when the run has finished; ``resume_files`` carried over
on resume), seeds a ``numpy.random.Generator``, times the work and writes
``summary.json`` atomically with the provenance of the run, then (unless the run's ``report``
setting is false) the results folder's self-contained ``report.html`` (:mod:`flycompile.results.report`).
``report`` is a setting of every experiment, handled here rather than in each ``Config`` so the
experiments' own settings and their recorded ``config`` stay as they were.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pydantic
from pydantic import BaseModel, ConfigDict

from flycompile.errors import FlycompileError
from flycompile.io import atomic_write_text
from flycompile.results.headline import Headline, headline_text  # noqa: F401 - Headline is public here too


class ExperimentConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


BASE_SETTINGS = ("report",)  # settings every experiment takes (handled by Experiment.run)


#: exit status of ``flycompile run`` when the run finished and wrote its results, but a hard check failed
EXIT_CHECK_FAILED = 4


@dataclass(frozen=True)
class Check:
    """One verdict on a run's answer: ``passed`` is whether ``figure`` meets ``threshold``; a failed ``hard`` check
    means the answer is not usable (``flycompile run`` exits with :data:`EXIT_CHECK_FAILED`)."""

    name: str
    passed: bool
    figure: Any
    threshold: Any
    text: str  # what the figure says, in words (shown when the check fails)
    hard: bool = False

    def as_dict(self) -> dict:
        # the words are written for a failure (why it is not met): a passed check's figure and threshold say it all,
        # and its text would read as a failure in summary.json (the report shows it only for failed checks too)
        return {"name": self.name, "passed": bool(self.passed), "hard": bool(self.hard), "figure": self.figure,
                "threshold": self.threshold, "text": None if self.passed else self.text}


@dataclass
class Result:
    name: str
    outdir: Path
    summary: dict
    seconds: float
    files: list[Path] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    headline: Headline | None = None  # the run's headline figures (Experiment._headline)

    @property
    def failed_hard(self) -> list[Check]:
        return [c for c in self.checks if c.hard and not c.passed]

    @property
    def summary_text(self) -> str:
        """What the console shows after a run: how it ended, its headline figures, then each failed check."""
        failed = [c for c in self.checks if not c.passed]
        if not failed:
            head = f"{self.name}: done in {self.seconds:.2f} s; results in {self.outdir}" + (
                f" ({len(self.checks)} checks passed)" if self.checks else "")
        else:
            head = (f"{self.name}: finished in {self.seconds:.2f} s, but the answer is not usable" if self.failed_hard
                    else f"{self.name}: done in {self.seconds:.2f} s, with warnings") + f"; results in {self.outdir}"
        lines = [head] + ([headline_text(self.headline)] if self.headline is not None else [])
        # a check's name is what it expects ("jointly feasible on every frame"): say that it was not met
        lines += [f"  {'FAILED' if c.hard else 'warning'}: {c.name} (not met): {c.text}" for c in failed]
        return "\n".join(lines)


class Experiment:
    name: ClassVar[str]
    Config: ClassVar[type[ExperimentConfig]] = ExperimentConfig
    needs: ClassVar[tuple[str, ...]] = ("mjcf",)  # the backends `run` requires to be registered
    extras: ClassVar[tuple[str, ...]] = ()  # the optional modules `run` requires (flycompile.extras.MODULE_EXTRA)
    #: files and folders of ``outdir`` a resumed run continues from (kept from a killed run's staging folder,
    #: hard-linked from a finished run's folder); replaced by the run, never modified in place
    resume_files: ClassVar[tuple[str, ...]] = ()
    #: settings naming a file the run writes (e.g. fit's ``fitted_spec``): not inputs, so one inside ``outdir`` (left
    #: there by the previous run) is not refused by :func:`~flycompile.results.folder.check_inputs`
    output_settings: ClassVar[tuple[str, ...]] = ()

    def check_needs(self) -> None:
        """Raise a FlycompileError naming every backend in ``needs`` that is not registered (and the ones that are),
        or the first module of ``extras`` that is not installed, with its install command."""
        from flycompile import plugins
        from flycompile.extras import MissingExtraError, missing, missing_message

        absent = missing(self.extras)
        if absent:
            raise MissingExtraError(missing_message(absent[0], f"run {self.name}"))

        installed = plugins.available("backend")
        missing = [n for n in self.needs if n not in installed]
        if missing:
            names = ", ".join(f"'{n}'" for n in missing)
            raise FlycompileError(f"{self.name}: needs the backend{'s' if len(missing) > 1 else ''} {names}, which "
                                  f"{'are' if len(missing) > 1 else 'is'} not installed (entry-point group "
                                  f"'{plugins.GROUPS['backend']}'). Installed backends: "
                                  f"{', '.join(installed) or '(none)'}")

    def config(self, values: dict | ExperimentConfig | None, *, where=None) -> ExperimentConfig:
        """The validated Config of `values`; ``where(loc, error_type) -> str`` prefixes each error (the CLI's
        ``file:line:column:`` of a setting read from a --config file)."""
        if isinstance(values, ExperimentConfig):
            return values
        try:
            return self.Config.model_validate(values or {})
        except pydantic.ValidationError as e:
            lines = []
            for err in e.errors():
                key = ".".join(str(x) for x in err["loc"])
                at = where(tuple(err["loc"]), err["type"]) if where else ""
                if err["type"] == "extra_forbidden":
                    valid = [*self.Config.model_fields, *BASE_SETTINGS]
                    lines.append(f"{at}unknown setting '{key}'. Valid settings: {', '.join(valid)}"
                                 + self._file_option_hint(key, values))
                else:
                    lines.append(f"{at}setting '{key}': {err['msg']}")
            raise FlycompileError(f"{self.name}: invalid configuration:\n  " + "\n  ".join(lines)) from None

    def _file_option_hint(self, key: str, values) -> str:
        """For a setting that is an option of the motion file (its sidecar's keys), where to give it instead."""
        from flycompile.motion.core import SIDECAR_KEYS
        from flycompile.motion.formats import sidecar_path

        if "motion" not in self.Config.model_fields or key not in SIDECAR_KEYS or key == "provenance":
            return ""
        motion = values.get("motion") if isinstance(values, dict) else None
        where = f"the sidecar {sidecar_path(motion)}" if isinstance(motion, str) and motion else \
            "the motion file's sidecar <stem>.motion.yaml, next to it"
        value = values.get(key) if isinstance(values, dict) else None
        shown = value if isinstance(value, str) else json.dumps(value)
        return (f"\n  '{key}' is an option of the motion file, not a {self.name} setting: write `{key}: {shown}` in "
                f"{where} (its keys: {', '.join(k for k in SIDECAR_KEYS if k != 'provenance')}; "
                "flycompile.motion.formats documents them)")

    def run(self, model, *, config=None, seed: int = 0, outdir, overwrite: bool = False) -> Result:
        """Run into ``outdir``, a folder the run owns (:mod:`flycompile.results.folder`): locked while the run
        lasts, written as a staging folder beside it and swapped in only when ``summary.json`` and the report are
        written, so a failed or killed run leaves the previous results (and its resume files) as they were.

        ``outdir``: a path, or an open :class:`~flycompile.results.folder.ResultsFolder` whose owner writes more
        files and commits it (the imitation study).  ``overwrite``: replace a non-empty folder that is not a
        flycompile results folder (never the current folder, its parents or the home folder).
        """
        write_report = True
        if isinstance(config, dict) and "report" in config:
            config = dict(config)
            value = config.pop("report")
            try:
                write_report = pydantic.TypeAdapter(bool).validate_python(value)
            except pydantic.ValidationError:
                raise FlycompileError(f"{self.name}: invalid configuration:\n  setting 'report': must be true or "
                                      f"false, got {value!r}") from None
        cfg = self.config(config)
        self.check_needs()  # before anything is written
        from flycompile.results.folder import ResultsFolder, check_inputs, open_folder

        if isinstance(outdir, ResultsFolder):
            return self._run_in(model, cfg, seed, outdir, write_report)
        check_inputs(outdir, {"spec": getattr(model, "source", None), **cfg.model_dump(mode="json")}, what=self.name,
                     outputs=self.output_settings)
        with open_folder(outdir, what=f"flycompile run {self.name}", resume=bool(getattr(cfg, "resume", False)),
                         resume_files=self.resume_files, overwrite=overwrite) as folder:
            try:
                result = self._run_in(model, cfg, seed, folder, write_report)
            except FlycompileError as e:
                if folder.seeded and e.args and isinstance(e.args[0], str) and type(e) is FlycompileError:
                    raise FlycompileError(folder.relocate_text(e.args[0])) from None  # the files the user has
                raise
            folder.commit()
        result.files = sorted(p for p in folder.target.rglob("*") if p.is_file())
        return result

    def _run_in(self, model, cfg, seed: int, folder, write_report: bool) -> Result:
        outdir = folder.staging  # what `_run` writes into; its paths are recorded as the target's
        rng = np.random.default_rng(seed)
        t0 = time.perf_counter()
        summary = folder.relocate(self._run(model, cfg, rng, outdir))
        dt = time.perf_counter() - t0
        checks = list(self._checks(summary, cfg))
        headline = self._headline(summary, cfg)
        from flycompile import __version__

        record = {
            "experiment": self.name,
            "model": model.name,
            "spec": model.source,
            "seed": seed,
            "config": cfg.model_dump(mode="json"),
            "seconds": round(dt, 6),
            "flycompile": __version__,
            "python": platform.python_version(),
            "checks": [c.as_dict() for c in checks],
            "headline": headline.as_dict() if headline is not None else None,  # what report.html shows first
            "results": summary,
        }
        atomic_write_text(outdir / "summary.json", json.dumps(record, indent=2, sort_keys=False) + "\n")
        if write_report:
            from flycompile.results.report import write_report as _write_report

            try:
                _write_report(outdir, name=folder.target.name)
            except (FlycompileError, OSError) as e:  # the results are written; a missing page must not lose them
                print(f"warning: {self.name}: report.html not written: {e}", file=sys.stderr)
        files = sorted(folder.target / p.relative_to(outdir) for p in outdir.rglob("*") if p.is_file())
        return Result(name=self.name, outdir=folder.target, summary=summary, seconds=dt, files=files, checks=checks,
                      headline=headline)

    def _run(self, model, config, rng: np.random.Generator, outdir: Path) -> dict:  # pragma: no cover
        raise NotImplementedError

    def _checks(self, summary: dict, config) -> list[Check]:
        """Verdicts on the answer `_run` returned (none by default); written to ``summary.json`` as ``checks``."""
        return []

    def _headline(self, summary: dict, config) -> Headline | None:
        """The few figures a reader needs first (none by default): printed after the run, before the failed checks,
        written to ``summary.json`` as ``headline`` and shown at the top of ``report.html``."""
        return None
