"""Held-out validation of a fitted leg: whole-leg replays, without reserves, on windows the fit never saw.

Owns what the ``fit`` experiment's ``validation`` setting does after the last generation
(:mod:`flycompile.experiments.fit`) and what ``benchmarks/heldout_replay.py`` prints, so both give the same
numbers from the same code:

* :func:`heldout_replay`: the replay of :mod:`flycompile.sim.replay` (inverse dynamics → static optimisation →
  open-loop forward dynamics, every joint free) with **no reserve actuators**, at the given simulation settings
  (the fit's own: timestep, actuation, armature as the Model carries it).  It is the replay ``replay_fitted``
  makes of the training windows.
* :func:`heldout_figures`: per DoF the reference's range, R² = 1 − SS_res/SS_tot, RMSE (°) and RMSE/range
  (:func:`flycompile.sim.replay.tracking_metrics`, the paper's Fig. 3C metrics), whether the DoF *moves* (range
  > :data:`MOVING_RANGE_DEG`, 5°: the R² of a nearly still angle divides by its tiny variance and says nothing),
  the share of frames static optimisation could not meet (SO-infeasible), and the **unmet torque share**:
  Σ|τ_unmet| / (Σ|τ_muscle| + Σ|τ_reserve| + Σ|τ_unmet|) over the frames, overall and per DoF, where τ_unmet is
  SO's residual τ_ID − τ_passive − τ_muscle − τ_reserve (zero on feasible frames).  It is the reserve share of
  :mod:`flycompile.experiments.replay` with the deficit in the reserves' place: 0 = the muscles meet every
  torque, 1 = they meet none.
* :func:`overlaps`: whether a held-out window shares frames with a training window (same motion file, by
  resolved path or content; time intervals that intersect), which would make it not held out.
* :func:`check_motions`: every held-out motion file exists (a clear error naming the file otherwise).

May import: plumbing, model, motion, sim, fit.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import numpy as np

from flycompile.errors import FlycompileError

__all__ = ["MOVING_RANGE_DEG", "check_motions", "heldout_figures", "heldout_replay", "heldout_windows", "load_heldout",
           "markdown_table", "overlaps"]

#: a DoF moves when its reference spans more than this, ° (the replay experiment's and the fit's still_range_deg)
MOVING_RANGE_DEG = 5.0
_EPS = 1e-9  # s: window bounds are frame times; a window starting where another ends does not overlap it


def check_motions(windows, *, what: str = "validation", model=None, fit_setting: bool = True) -> None:
    """A FlycompileError naming every held-out motion file that does not exist, and with `model`, the first window
    that does not read as the model's motion (e.g. a `motion_leg` the file does not have): before any work is done,
    not after the fit."""
    missing = [w.motion for w in windows if not Path(w.motion).is_file()]
    if missing:
        files = f"no such motion file{'s' if len(missing) > 1 else ''}: " + ", ".join(missing)
        if not fit_setting:  # `what` is a script's option (benchmarks/heldout_replay.py --motions)
            raise FlycompileError(f"{what}: {files}")
        raise FlycompileError(f"fit: setting '{what}': {files} (give the {what} windows that exist, e.g. --set "
                              f"'{what}=[{{\"motion\": \"data/motions/grooming_bout2.npz\"}}]', or --set {what}=[] "
                              "for none)")
    for w in windows if model is not None else ():
        try:
            load_heldout(model, w)
        except FlycompileError as e:  # MotionError included
            raise FlycompileError(f"fit: setting '{what}': window {w.name()}: {e}") from None


def _same_file(a: str, b: str) -> bool:
    pa, pb = Path(a), Path(b)
    try:
        if pa.resolve() == pb.resolve():
            return True
        if pa.stat().st_size != pb.stat().st_size:
            return False
        from flycompile.fit.checkpoint import file_digest

        return file_digest(pa) == file_digest(pb)
    except OSError:
        return False


def _interval(w) -> tuple[float, float]:
    return w.start_s, math.inf if w.duration_s is None else w.start_s + w.duration_s


def _source_leg(w) -> Optional[str]:
    """The leg whose columns window `w` reads when it renames them (`motion_leg`), None for the model's own."""
    return w.motion_leg if w.motion_leg and w.motion_leg != w.as_leg() else None


def overlaps(held, trained) -> bool:
    """Whether window `held` shares frames with window `trained` (the same motion file, by path or content, the same
    leg's columns (`motion_leg`: the other side's legs of one recording are other data, the held-out legs of
    issue 18), and time intervals [start, start + duration) that intersect; no duration: to the motion's end)."""
    if _source_leg(held) != _source_leg(trained):  # another leg's columns: other data
        return False
    if not _same_file(held.motion, trained.motion):
        return False
    a0, a1 = _interval(held)
    b0, b1 = _interval(trained)
    return max(a0, b0) < min(a1, b1) - _EPS


def heldout_windows(validation, training, *, explicit: bool, setting: str = "validation"):
    """(the held-out windows to replay, notes on the ones left out).  A window of `validation` that shares frames
    with a window of `training` (:func:`overlaps`) is not held out: refused (FlycompileError naming both) when the
    setting was given (`explicit`), left out with a note when it is a default."""
    kept, notes, bad = [], [], []
    for w in validation:
        hit = next((t for t in training if overlaps(w, t)), None)
        if hit is None:
            kept.append(w)
            continue
        what = (f"{w.name()} ({w.motion}, from {w.start_s:g} s, "
                f"{'to the end' if w.duration_s is None else f'{w.duration_s:g} s'}) overlaps the training window "
                f"{hit.motion} from {hit.start_s:g} s, "
                f"{'to the end' if hit.duration_s is None else f'{hit.duration_s:g} s'}")
        (bad if explicit else notes).append(what)
    if bad:
        fix = "or --set validation=[] for none" if setting == "validation" else \
            "so that no bout shares frames with another or with the walking and grooming windows"
        raise FlycompileError(f"fit: setting '{setting}': held-out windows must not share frames with the walking or "
                              "grooming windows the fit sees: " + "; ".join(bad) + ". Give windows outside them "
                              f"(start_s, duration_s), {fix}")
    return kept, [f"default held-out window left out: {n}" for n in notes]


def load_heldout(model, w):
    """The window `w` (a WindowConfig) of its motion, in `model`'s DoF order, time from 0 at the window's start (the
    fit's own windowing, :func:`flycompile.fit.problem.load_window`)."""
    from flycompile.fit.problem import Window, load_window

    return load_window(model, Window.of(w))


def heldout_replay(model, motion, sim, *, progress: bool = False, reserves: Optional[dict] = None):
    """The whole-leg replay of `motion` by `model` (no reserve actuators unless ``reserves``), at simulation settings
    `sim` (a :class:`~flycompile.sim.settings.SimSettings`); a :class:`~flycompile.sim.replay.ReplayOutput`.

    ``reserves`` ({DoF: optimal torque, µN·mm}, replay's setting) gives some DoFs a reserve actuator: an analysis
    of which DoFs the muscles fail on (``benchmarks/heldout_replay.py --reserves-on``), never the fit's validation,
    which has none."""
    from flycompile.sim.replay import ReplaySettings, replay

    return replay(model, motion, ReplaySettings(**dict(sim), reserves=reserves or None), progress=progress)


def _share(num: np.ndarray, den: np.ndarray) -> Optional[float]:
    d = float(den.sum())
    return float(num.sum()) / d if d > 0 else None


def heldout_figures(out) -> dict:
    """The held-out figures of a replay (`out`: a ReplayOutput): see the module docstring."""
    mo, so, fwd = out.motion, out.so, out.forward
    dofs = list(so.dof_names)
    n = len(mo.t)
    metrics = out.metrics or {}
    unmet, mus, res = np.abs(so.residual_torque), np.abs(so.muscle_torque), np.abs(so.reserve_torque)
    total = mus + res + unmet
    has_reserves = bool(np.any(so.reserve_torque))
    per_dof = {}
    for j, d in enumerate(dofs):
        m = metrics.get(d) or {}
        rng = m.get("range_deg")
        if rng is None:  # no forward dynamics scored: the reference's own range
            good = np.asarray(mo.mask, dtype=bool)
            rng = float(np.degrees(np.ptp(mo.q[good, j]))) if good.any() else None
        per_dof[d] = {"range_deg": rng, "moving": bool(rng is not None and rng > MOVING_RANGE_DEG),
                      "r2": m.get("r2"), "rmse_deg": m.get("rmse_deg"), "rmse_over_range": m.get("rmse_over_range"),
                      "unmet_share": _share(unmet[:, j], total[:, j]),
                      "reserve_share": _share(res[:, j], total[:, j]) if has_reserves else None}
    moving = [d for d, v in per_dof.items() if v["moving"]]
    r2 = [per_dof[d]["r2"] for d in moving if per_dof[d]["r2"] is not None]
    rr = [per_dof[d]["rmse_over_range"] for d in moving if per_dof[d]["rmse_over_range"] is not None]
    inf = len(so.infeasible)
    return {
        "frames": int(n), "duration_s": float(mo.t[-1] - mo.t[0]) if n else 0.0,
        "simulated_frames": int(len(fwd.t)) if fwd is not None else 0,
        "instability": fwd.instability if fwd is not None else None,
        "moving_range_deg": MOVING_RANGE_DEG, "moving_dofs": moving,
        "mean_r2_moving": float(np.mean(r2)) if r2 else None,
        "min_r2_moving": float(np.min(r2)) if r2 else None,
        "mean_rmse_over_range_moving": float(np.mean(rr)) if rr else None,
        "so_infeasible_frames": int(inf), "so_infeasible_share": inf / n if n else None,
        "unmet_torque_share": _share(unmet, total),
        "reserve_share": _share(res, total) if has_reserves else None,
        "per_dof": per_dof,
    }


def _short(dof: str) -> str:
    return dof.removeprefix("joint_")


def markdown_table(rows, *, reserves: bool = False) -> str:
    """A markdown table of held-out figures, one row per window: `rows` = [(name, :func:`heldout_figures`)].

    Per DoF its R² (a DoF that moves ≤ 5° in the window is marked "still": its R² is not meaningful), then the
    mean and minimum R² over the moving DoFs, the SO-infeasible frames and the unmet torque share (and, with
    ``reserves``, the reserves' share of the torque)."""
    rows = list(rows)
    dofs = list(dict.fromkeys(d for _, f in rows for d in f["per_dof"]))
    head = ["window", *map(_short, dofs), "mean R² (moving)", "min R² (moving)", "SO infeasible", "unmet torque",
            *(["reserve share"] if reserves else [])]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, f in rows:
        cells = [name]
        for d in dofs:
            v = f["per_dof"].get(d)
            if v is None:
                cells.append("")
            elif v["r2"] is None:
                cells.append("—")
            elif not v["moving"]:
                cells.append(f"({v['r2']:.2f}, still {v['range_deg']:.1f}°)")
            else:
                cells.append(f"{v['r2']:.2f}")
        for k in ("mean_r2_moving", "min_r2_moving"):
            cells.append("—" if f[k] is None else f"{f[k]:.2f}")
        cells.append(f"{f['so_infeasible_frames']} / {f['frames']} ({100 * f['so_infeasible_share']:.0f} %)")
        u = f["unmet_torque_share"]
        cells.append("—" if u is None else f"{100 * u:.1f} %")
        if reserves:  # reserves given but never used: 0 (SO leaves reserve_torque all zero)
            r = f.get("reserve_share")
            cells.append(f"{100 * (r or 0.0):.1f} %")
        if f.get("instability"):
            cells[0] += f" (FD unstable at {f['instability'].get('time_s')} s)"
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
