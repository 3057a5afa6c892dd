"""The fit's settings, stated once: the simulation's (:class:`~flycompile.sim.settings.SimSettings`, restricted to the
reference core by :class:`CoreSimSettings`) and the NSGA-II run's (:class:`FitSettings`: windows, operators, curriculum,
ranges, scoring, pool, resume).  The ``fit`` experiment's config and the evaluator's settings
(:class:`flycompile.fit.problem.EvalSettings`) extend these, so a key, its default and its check exist only here.
May import: plumbing, sim (settings).
"""

from __future__ import annotations

from typing import Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from flycompile.paths import ROOT
from flycompile.sim.settings import SimSettings

__all__ = ["HELDOUT_DEFAULTS", "MOTIONS", "PAPER_CROSSOVER", "PAPER_MUTATION", "PAPER_POPULATION", "CoreSimSettings",
           "CrossValidation", "FitSettings", "ValidationWindow", "WindowConfig"]

MOTIONS = ROOT / "data" / "motions"
#: the paper's operator settings per joint (Özdil, Ning et al. 2025, Methods)
PAPER_POPULATION = {"ThC": 120, "CTr": 40, "FTi": 300}
PAPER_MUTATION = {"ThC": 0.7, "CTr": 0.7, "FTi": 0.5}
PAPER_CROSSOVER = {"ThC": 0.5, "CTr": 0.5, "FTi": 0.3}


class CoreSimSettings(SimSettings):
    """:class:`SimSettings` whose actuation must be ``core``: the fit scores candidates with the reference Hill core
    (batched over a population, :mod:`flycompile.fit.problem`), which native MuJoCo muscles cannot be."""

    @field_validator("actuation")
    @classmethod
    def _core_only(cls, v):
        if v != "core":
            raise ValueError("the fit evaluates candidates with the reference core: actuation must be 'core'")
        return v


class WindowConfig(BaseModel):
    """One reference window a candidate is simulated on: a motion file and the part of it to use."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    motion: str = Field(description="reference motion file (flycompile .npz or as load_motion reads it)")
    start_s: float = Field(default=0.0, ge=0.0, description="window start, s from the motion's first frame")
    duration_s: Optional[float] = Field(default=None, gt=0.0, description="window length, s (None: to the end)")
    motion_leg: Optional[str] = Field(default=None, description="read this leg's columns of a multi-leg motion as "
                                      "the fitted leg's: a body-name prefix such as 'RM' (the right middle leg of "
                                      "walking_df3d_sixleg.npz held out from a fit of midleg.yaml). A mirrored right "
                                      "leg at the angles q is the mirror image of its left leg at q, so its angles "
                                      "drive the left leg as they are. None: the fitted leg's own columns")
    leg: Optional[str] = Field(default=None, description="with motion_leg: the fitted model's leg prefix its DoF "
                               "names are read as (None: motion_leg's contralateral leg, 'RM' -> 'LM')")

    def as_leg(self) -> Optional[str]:
        """The fitted model's leg prefix the motion's `motion_leg` columns are read as (None: no renaming)."""
        if not self.motion_leg:
            return None
        if self.leg:
            return self.leg
        return {"L": "R", "R": "L"}.get(self.motion_leg[:1], self.motion_leg[:1]) + self.motion_leg[1:]


class ValidationWindow(WindowConfig):
    """A held-out window: replayed after the fit, never seen by it (:mod:`flycompile.fit.validation`)."""

    label: Optional[str] = Field(default=None, description="its name in summary.json, the report and the folder "
                                 "validation/<label>/ (default: the motion file's stem, with the window's times)")
    behaviour: Optional[str] = Field(default=None, description="what the motion shows (walking, grooming, ...), "
                                     "for the report; free text")

    def name(self) -> str:
        """The window's label, or ``<stem>`` (whole motion) / ``<stem>_from<start>s`` / ``<stem>_<start>-<end>s``."""
        if self.label:
            return self.label
        from pathlib import Path

        stem = Path(self.motion).stem + (f"_{self.motion_leg}" if self.motion_leg else "")
        if self.start_s == 0 and self.duration_s is None:
            return stem
        if self.duration_s is None:
            return f"{stem}_from{self.start_s:g}s"
        return f"{stem}_{self.start_s:g}-{self.start_s + self.duration_s:g}s"


#: the default held-out windows: what the default fit windows (walking.npz, the first 0.5 s of grooming bout 1) leave
#: out of the bundled motions, and a walking trial of another fly (the DeepFly3D recording's left foreleg through
#: ``ik``, data/motions/README.md)
HELDOUT_DEFAULTS = (
    ValidationWindow(motion=str(MOTIONS / "grooming_bout1.npz"), start_s=0.5, label="grooming_bout1_after_0.5s",
                     behaviour="grooming"),
    ValidationWindow(motion=str(MOTIONS / "grooming_bout2.npz"), label="grooming_bout2", behaviour="grooming"),
    ValidationWindow(motion=str(MOTIONS / "grooming_bout3.npz"), label="grooming_bout3", behaviour="grooming"),
    ValidationWindow(motion=str(MOTIONS / "walking_df3d_lf.npz"), label="walking_df3d_lf", behaviour="walking"),
)


class CrossValidation(BaseModel):
    """Cross-validation by bout (the ``cv`` setting of the fit, :mod:`flycompile.experiments.fit`): per fold, the fit
    trains on the bouts outside the fold's test set (with the ``walking`` and ``grooming`` windows, which every fold
    trains on) and the held-out validation replays the fold's test bouts."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    bouts: list[ValidationWindow] = Field(
        min_length=2, description="the bouts (motion windows) to split: {motion, start_s, duration_s, label, "
        "behaviour}, behaviour 'walking' or 'grooming' (which of the fit's objectives a training bout joins)")
    folds: Union[None, int, list[list[int]]] = Field(
        default=None, description="null: leave one bout out (k = number of bouts); k: bout i is tested in fold i mod "
        "k; or the test sets themselves, as lists of bout indices (e.g. [[2]]: one train/test split, bout 2 held out)")

    @field_validator("bouts")
    @classmethod
    def _behaviours(cls, v):
        bad = [w.name() for w in v if w.behaviour not in ("walking", "grooming")]
        if bad:
            raise ValueError(f"every bout needs behaviour 'walking' or 'grooming' (the objectives it trains); "
                             f"not given or other on {', '.join(bad)}")
        names = [w.name() for w in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"bout names must differ (give each a label): {', '.join(dup)}")
        return v

    @model_validator(mode="after")
    def _folds(self):
        n = len(self.bouts)
        f = self.folds
        if isinstance(f, int) and not 2 <= f <= n:
            raise ValueError(f"folds: k = {f}, but it must be between 2 and the number of bouts ({n})")
        if isinstance(f, list):
            for s in f:
                if not s or any(not 0 <= i < n for i in s) or len(set(s)) == n:
                    raise ValueError(f"folds: each test set is a non-empty list of bout indices 0..{n - 1} that "
                                     f"leaves some bout to train on; got {s}")
        return self

    def test_sets(self) -> list[list[int]]:
        """The bout indices each fold holds out."""
        n = len(self.bouts)
        if self.folds is None:
            return [[i] for i in range(n)]
        if isinstance(self.folds, int):
            return [[i for i in range(n) if i % self.folds == k] for k in range(self.folds)]
        return [list(s) for s in self.folds]


class FitSettings(CoreSimSettings):
    """How the NSGA-II fit runs (see :mod:`flycompile.experiments.fit` for the protocol) and the simulation it scores."""

    walking: list[WindowConfig] = Field(
        default_factory=lambda: [WindowConfig(motion=str(MOTIONS / "walking.npz"))],
        description="the walking reference windows each candidate is simulated on (default: the whole walking clip, "
        "0.448 s); their objectives are summed with the grooming windows'")
    grooming: list[WindowConfig] = Field(
        default_factory=lambda: [WindowConfig(motion=str(MOTIONS / "grooming_bout1.npz"), start_s=0.0, duration_s=0.5)],
        description="the grooming reference windows (default: the first 0.5 s of grooming bout 1)")
    joints: list[str] = Field(default_factory=lambda: ["ThC", "CTr", "FTi"], description="muscle groups to fit (the "
                              "muscles' `group` in the spec), each fitted on its own, in this order")
    population: dict[str, int] = Field(
        default_factory=lambda: dict(PAPER_POPULATION), validate_default=True,
        description="NSGA-II population size per muscle group (the paper's: ThC 120, CTr 40, FTi 300). A partial "
        "mapping is merged with these defaults (--set 'population={\"CTr\": 60}' keeps ThC 120, FTi 300); a group "
        "in `joints` that is neither given nor among the defaults is refused")
    mutation: dict[str, float] = Field(
        default_factory=lambda: dict(PAPER_MUTATION), validate_default=True,
        description="polynomial-mutation probability per muscle group, 0-1 (the paper's: ThC 0.7, CTr 0.7, FTi 0.5); "
        "partial mappings are merged with these defaults, as for population")
    crossover: dict[str, float] = Field(
        default_factory=lambda: dict(PAPER_CROSSOVER), validate_default=True,
        description="SBX crossover probability per muscle group, 0-1 (the paper's: ThC 0.5, CTr 0.5, FTi 0.3); "
        "partial mappings are merged with these defaults, as for population")
    warmup_generations: int = Field(default=5, ge=1, description="generations of the warm-up stage (distribution "
                                    "index warmup_eta: offspring close to their parents); generation 1 is the "
                                    "initial population")
    finetune_generations: int = Field(default=5, ge=0, description="generations of the fine-tuning stage after the "
                                      "warm-up (distribution index finetune_eta: more exploratory)")
    warmup_eta: float = Field(default=30.0, gt=0, description="SBX/PM distribution index in the warm-up stage")
    finetune_eta: float = Field(default=10.0, gt=0, description="SBX/PM distribution index in the fine-tuning stage")
    ranges: dict = Field(
        default_factory=dict, description="decision-variable ranges (flycompile.fit.params.Ranges): force, velocity, "
        "fiber, slack = [low, high] scales of the spec's value (defaults [0.3, 3], [0.4, 2.4], [0.8, 1.2], "
        "[0.8, 1.2]); insertion_half_width_mm (0.005), via_half_width_mm (0: fixed), length_cap (0.95 of the "
        "shortest MTU length). Keys left out keep these defaults; unknown keys are refused")
    penalty: float = Field(default=1e3, gt=0, description="the value of every objective of a failed (unstable or "
                           "infeasible) candidate")
    still_range_deg: float = Field(
        default=5.0, ge=0, description="a DoF whose reference moves less than this (peak to peak, °) in a window has no "
                                       "1 − r objective term from that window, only its MSE (0: the paper's objectives)")
    objectives: Literal["paper", "paper+feasibility"] = Field(
        default="paper", description="what a candidate is scored on. 'paper': per DoF of the joint, MSE and 1 − r of "
        "reference vs simulated angles, walking + grooming (Özdil, Ning et al. 2025; with still_range_deg). "
        "'paper+feasibility': the same and one more objective, the joint's mean static-optimisation deficit: per "
        "frame the largest torque the muscles leave unmet on one of the joint's DoFs, in units of that DoF's muscle "
        "capacity (the scaling static optimisation uses), averaged over the frames of each behaviour's windows and "
        "summed over walking and grooming. 0 when every frame is feasible; it rewards muscles strong enough for the "
        "poses without reserves, which 1 − r and MSE see only through the tracking error")
    feasibility_margin: float = Field(
        default=1.0, ge=1.0, allow_inf_nan=False, description="with objectives 'paper+feasibility': the deficit scored is that of muscles "
        "1/feasibility_margin as strong (active force scaled, passive forces kept), so the fit prefers muscles with "
        "that much strength in reserve on its windows, for poses and speeds they did not see. 1: the muscles as they "
        "are. The activations that drive the simulation are the muscles' own either way")
    workers: Optional[int] = Field(default=None, ge=1, description="local worker processes (default: all cores)")
    scheduler: Optional[str] = Field(default=None, description="Dask scheduler address (tcp://host:port)")
    resume: bool = Field(default=False, description="continue from the checkpoints in the output folder (refused, "
                                                    "naming each change, if a setting, the model or a motion file "
                                                    "that affects the answer differs: flycompile.fit.checkpoint)")

    @field_validator("population", "mutation", "crossover", mode="before")
    @classmethod
    def _merge_with_paper(cls, v, info):
        """A partial per-group mapping keeps the paper's values for the groups it leaves out (never another number)."""
        defaults = {"population": PAPER_POPULATION, "mutation": PAPER_MUTATION, "crossover": PAPER_CROSSOVER}
        return {**defaults[info.field_name], **v} if isinstance(v, dict) else v

    @field_validator("ranges")
    @classmethod
    def _known_ranges(cls, v):
        import pydantic

        from flycompile.fit.params import Ranges

        try:  # checked here, where the setting is given; the fit reads the same mapping through Ranges
            Ranges.model_validate(v)
        except pydantic.ValidationError as e:
            raise ValueError("; ".join(f"{'.'.join(map(str, err['loc']))}: {err['msg']}" for err in e.errors())
                             + f" (valid keys: {', '.join(Ranges.model_fields)})") from None
        return v

    @field_validator("feasibility_margin")
    @classmethod
    def _margin_needs_the_objective(cls, v, info):
        # `objectives` is declared above, so info.data has it unless it was invalid itself (then that is the error)
        if v != 1.0 and "objectives" in info.data and info.data["objectives"] != "paper+feasibility":
            raise ValueError(f"feasibility_margin={v} scores the feasibility objective, which objectives="
                             f"{info.data.get('objectives')!r} does not have: set objectives=paper+feasibility")
        return v

    @field_validator("population", "mutation", "crossover")
    @classmethod
    def _covers_joints(cls, v, info):
        """Every fitted group has a value (``joints`` is declared first, so it is validated by now)."""
        missing = [j for j in info.data.get("joints") or () if j not in v]
        if missing:
            raise ValueError(f"no value for the joint group{'s' if len(missing) > 1 else ''} "
                             f"{', '.join(missing)} of `joints` (the defaults cover {', '.join(PAPER_POPULATION)}); "
                             f"give one, e.g. --set '{info.field_name}={{\"{missing[0]}\": ...}}'")
        return v
