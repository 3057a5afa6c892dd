"""The `replay` experiment on every leg of a multi-leg Model at once (``specs/drosophila/fly.yaml``: six legs).

Owns the six-leg run of :class:`flycompile.experiments.replay.Replay` (``leg: all``, or no ``leg`` with a motion
that has every leg's DoFs): its motion check, the legs' loop, the results folder's per-leg part, the whole fly's
video, and the per-leg verdicts and headline tables.

**Leg by leg, which is the whole fly exactly.**  With the thorax welded to ground (as for one leg) the legs are
dynamically independent: each is its own branch of the kinematic tree, so the mass matrix is block-diagonal over
the legs and a leg's gravity, Coriolis and passive forces depend on its own state alone; no muscle spans two legs
(:func:`flycompile.model.legs.select_leg` refuses one) and no geometry collides.  Inverse dynamics, static
optimisation (per frame, separable over the legs: the cost Σ aᵖ and the torque constraints split by leg) and
forward dynamics of the whole fly are therefore those of the six legs run one by one.  Each run checks the
structure that makes it so (:func:`structural_independence`: ``summary.json`` ``legwise.coupling``; a hard
check); the numbers on the compiled whole fly (mass matrix between legs exactly 0; replayed at once, the whole
fly gives every leg's torques, activations and angles to 1e-11) are checked by the tests and measured by
``benchmarks/bench_sixleg.py`` (:func:`flycompile.sim.legcoupling.leg_coupling`), not recompiled each run: the
whole fly's compile alone costs about as much as a leg's replay.  Each leg is then replayed as ``leg=<prefix>``
would, with the same settings, on the motion's columns of that leg (and its own good samples,
:func:`leg_mask`).  One leg's instability stops only that leg's forward dynamics.

Files: ``legs/<leg>/`` holds each leg's files exactly as a one-leg replay writes them (``activations.csv``,
``torques.csv``, ``angles.csv``, ... and its plots); ``summary.json``'s ``results.legs.<leg>`` its numbers (as a
one-leg replay's ``results``), ``results.legwise`` the independence check, ``results.timings_s`` the times; ``report.html`` a table
per leg (the one-leg headline per DoF) after a table of the legs; with ``video``, ``replay.mp4`` of the whole fly
(a leg whose forward dynamics stopped early holds its last simulated pose, marked in ``results.video``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.experiments.base import Check, Headline
from flycompile.results.headline import Table

ALL_LEGS = "all"  # the `leg` setting that replays every leg
LEGS_DIR = "legs"


def leg_labels(model) -> dict[str, str]:
    """{label: selection prefix} of the model's legs, in the model's order: the label is the shortest prefix of the
    leg's first moving body that no other leg's shares ('LF' for LFCoxa beside LMCoxa)."""
    from flycompile.model.legs import leg_roots

    roots = leg_roots(model)
    names = [b.name for b in model.bodies]
    out = {}
    for r in roots:
        others = [o for o in roots if o != r]
        n = next((k for k in range(1, len(r) + 1) if not any(o.startswith(r[:k]) for o in others)), len(r))
        label = r[:n]
        # the label selects the leg when every body it prefixes is this leg's (else select by the root's name)
        below = _subtree(model, r)
        out[label] = label if all(b in below for b in names if b.startswith(label)) else r
    return out


def _subtree(model, root: str) -> set:
    children: dict[str, list[str]] = {}
    for b in model.bodies:
        children.setdefault(b.parent, []).append(b.name)
    out, todo = set(), [root]
    while todo:
        n = todo.pop()
        if n not in out:
            out.add(n)
            todo.extend(children.get(n, []))
    return out


def check_fly_motion(model, cfg, legs: dict) -> None:
    """A clear error (exit 1) when the motion lacks some leg's DoFs, naming them per leg."""
    from flycompile.motion.core import MotionError
    from flycompile.motion.formats import load_motion

    if cfg.motion_leg:
        raise FlycompileError(f"replay: motion_leg={cfg.motion_leg!r} renames one leg's DoFs; it cannot be combined "
                              f"with leg={cfg.leg or ALL_LEGS!r} (all legs). Give a motion with every leg's DoFs, or "
                              "replay one leg: --set leg=<prefix>")
    if (cfg.motion_options or {}).get("missing") == "default":
        return  # the user asked for absent DoFs to be held at their defaults
    try:
        raw = load_motion(cfg.motion, None, columns=cfg.columns, frames=cfg.frames, **cfg.motion_options)
    except MotionError:
        return  # the loader's own message comes from loading it against the model (load_reference)
    have = set(raw.dof_names) | set((cfg.columns or {}).values())
    missing = {leg: [d for d in sub.dof_names if d not in have] for leg, sub in legs.items()}
    missing = {leg: ds for leg, ds in missing.items() if ds}
    if missing:
        parts = "; ".join(f"leg {leg}: {', '.join(ds)}" for leg, ds in missing.items())
        whole = next((leg for leg in legs if leg not in missing), next(iter(legs)))  # a leg the motion has
        raise MotionError(f"{cfg.motion}: a replay of every leg needs every leg's DoFs; the motion has no data for "
                          f"{sum(map(len, missing.values()))} DoF(s): {parts}\n  model '{model.name}' has {len(legs)} "
                          f"legs ({', '.join(legs)}): to replay one, set leg=<prefix>, e.g. --set "
                          f"leg={whole}"
                          "; to hold the absent DoFs at their defaults, motion_options={\"missing\": \"default\"}")


def structural_independence(model, legs: dict) -> dict:
    """Why the legs of `model` are dynamically independent, from the Model itself (no compile): each leg hangs from
    a body welded to ground (:func:`flycompile.model.legs.leg_roots` finds a leg only where ground is reached
    through welds alone), every DoF and every muscle belongs to exactly one leg, and the model has no
    constraints or contacts (the IR holds none; the MJCF writer disables contact on every geom).  Raises when
    a DoF or muscle is in no leg or in several (it would be left out, or counted twice).  The numbers on the
    compiled whole fly (mass matrix between legs exactly 0, bias forces unchanged to 2e-16 by the other legs'
    states; :func:`flycompile.sim.legcoupling.leg_coupling`) are checked by tests/experiments/test_replay_fly.py
    and reported by benchmarks/bench_sixleg.py, with the whole fly replayed at once for comparison."""
    bad = {}
    for what, names, per_leg in (("DoF", model.dof_names, [sub.dof_names for sub in legs.values()]),
                                 ("muscle", model.muscle_names, [sub.muscle_names for sub in legs.values()])):
        counts = {n: sum(n in p for p in per_leg) for n in names}
        bad[what] = sorted(n for n, c in counts.items() if c != 1)
    if bad["DoF"] or bad["muscle"]:
        raise FlycompileError(f"replay: {', '.join(bad['DoF'] + bad['muscle'])} of '{model.name}' are in no leg or "
                              "in several; the legs cannot be replayed one by one. Replay one leg with "
                              "--set leg=<prefix>")
    return {"legs_on_welded_bodies": True, "every_dof_and_muscle_in_one_leg": True,
            "constraints_or_contacts": 0, "independent": True,
            "muscles_per_leg": {lab: len(sub.muscle_names) for lab, sub in legs.items()},
            "dofs_per_leg": {lab: len(sub.dof_names) for lab, sub in legs.items()},
            "numerical_check": "mass matrix block-diagonal over the legs and bias forces independent of the other "
                               "legs, to machine precision (tests/experiments/test_replay_fly.py, "
                               "benchmarks/bench_sixleg.py)"}


def leg_motion(motion, dofs, mask=None):
    """The motion's columns of `dofs` (a leg's), in that order; `mask`: the leg's own (default: the motion's)."""
    from flycompile.motion.core import Motion

    idx = [list(motion.dof_names).index(d) for d in dofs]
    return Motion(t=motion.t, q=motion.q[:, idx], qd=motion.qd[:, idx], qdd=motion.qdd[:, idx],
                  mask=motion.mask if mask is None else mask, dof_names=tuple(dofs), source=motion.source,
                  provenance=motion.provenance)


def leg_mask(motion, leg: str):
    """The leg's own good samples when the motion records them (provenance ``bad_samples_by_leg``: {leg: [file
    rows]}, as scripts/make_sixleg_motion.py writes), else None (the motion's mask, good on every leg, is used).
    A leg is then scored on its own good samples, not only where every leg is good."""
    bad = ((motion.provenance or {}).get("bad_samples_by_leg") or {}).get(leg)
    if bad is None:
        return None
    fr = (motion.provenance or {}).get("frames")
    if isinstance(fr, dict) and {"start", "stop", "step"} <= set(fr):  # the rows load_motion read
        rows = np.arange(fr["start"], fr["stop"], fr["step"])[:len(motion.t)]
    elif isinstance(fr, (list, tuple)) and len(fr) in (2, 3):  # the replay's `frames` (load_reference)
        rows = np.arange(*[int(x) for x in fr])[:len(motion.t)]
    else:
        rows = np.arange(len(motion.t))
    if len(rows) != len(motion.t):
        return None
    # a sample bad for another reason than some leg's (e.g. the loader's own masking) stays bad
    return ~np.isin(rows, np.asarray(bad, dtype=int)) & (np.asarray(motion.mask, dtype=bool)
                                                         | _union_bad(motion, rows))


def _union_bad(motion, rows):
    """Samples bad on some leg by the provenance: the motion's mask beyond these is the loader's own (kept)."""
    bad = set()
    for v in ((motion.provenance or {}).get("bad_samples_by_leg") or {}).values():
        bad.update(int(x) for x in v)
    return np.isin(rows, np.asarray(sorted(bad), dtype=int))


def check_fly_reserves(model, config) -> None:
    """``reserves`` as {DoF: torque} names the whole fly's DoFs (every leg's): checked against them, as static
    optimisation checks a leg's, before any leg runs."""
    from flycompile.sim.static_opt import reserve_vector

    reserve_vector(config.reserves, list(model.dof_names))


def leg_config(config, sub):
    """The replay settings of one leg: ``reserves`` as {DoF: torque} keeps the leg's own DoFs (none left: no
    reserves on that leg); one torque for every DoF applies to every leg as it is."""
    if not isinstance(config.reserves, dict):
        return config
    own = {k: v for k, v in config.reserves.items() if k in sub.dof_names}
    return config.model_copy(update={"reserves": own or None})


def run_fly(model, config, outdir: Path, *, load_reference, write_outputs) -> tuple[dict, object]:
    """Every leg of `model` (armature applied) replayed leg by leg into ``outdir``; returns (summary, the outputs
    per leg) for the video.  ``load_reference``/``write_outputs``: the one-leg replay's (flycompile.experiments
    .replay), so a leg's files and numbers are exactly a one-leg replay's."""
    from flycompile.model.legs import select_leg

    t_start = time.perf_counter()
    labels = leg_labels(model)
    legs = {lab: select_leg(model, sel) for lab, sel in labels.items()}
    check_fly_motion(model, config, legs)
    check_fly_reserves(model, config)
    mo = load_reference(model, config)  # the whole fly's motion, in the model's DoF order
    coupling = structural_independence(model, legs)
    per_leg, outs, seconds = {}, {}, {}
    masks = {lab: leg_mask(mo, lab) for lab in legs}
    motions = {lab: leg_motion(mo, sub.dof_names, masks[lab]) for lab, sub in legs.items()}
    workers = min(config.workers, len(legs))
    pool, futures = None, {}
    if workers > 1:  # the legs are independent: replayed at once, written below in the legs' order
        from flycompile.parallel import Pool

        pool = Pool(workers=workers)
        futures = {lab: pool.submit(_replay_leg, sub, motions[lab], leg_config(config, sub))
                   for lab, sub in legs.items()}
    try:
        for k, (lab, sub) in enumerate(legs.items()):
            if config.progress:
                import sys

                print(f"replay: leg {lab} ({k + 1} of {len(legs)})", file=sys.stderr, flush=True)
            # a leg's time: its replay's (in a worker, the legs overlapping in wall time), then its files here
            out, replay_s = (futures[lab].result() if pool is not None else
                             _replay_leg(sub, motions[lab], leg_config(config, sub), config.progress))
            t1 = time.perf_counter()
            per_leg[lab] = _leg_files(lab, sub, out, masks[lab], motions[lab], labels[lab], config, outdir,
                                      write_outputs)
            outs[lab] = out
            seconds[lab] = replay_s + time.perf_counter() - t1
            per_leg[lab]["timings_s"]["leg_total_s"] = seconds[lab]
    finally:
        if pool is not None:
            pool.close()
    total = time.perf_counter() - t_start
    summary = {
        "motion": {"source": str(mo.source), "frames": int(len(mo.t)), "duration_s": float(mo.t[-1] - mo.t[0]),
                   "rate_hz": mo.rate_hz, "bad_samples_in_motion": int((~mo.mask).sum())},
        "legwise": {"mode": "leg by leg (the legs are dynamically independent on the fixed thorax)",
                    "legs": list(legs), "coupling": coupling, "workers": workers},
        "legs": per_leg,
        "timings_s": {"per_leg_s": seconds, "legs_total_s": float(sum(seconds.values())), "total_s": total},
    }
    return summary, (mo, legs, outs)


def _replay_leg(sub, motion, settings, progress: bool = False):
    """One leg's replay (here or in a worker process): (the output, its wall time, s)."""
    from flycompile.sim.replay import replay

    t0 = time.perf_counter()
    out = replay(sub, motion, settings, progress=progress)
    return out, time.perf_counter() - t0


def _leg_files(lab, sub, out, own, lm, prefix, config, outdir, write_outputs) -> dict:
    """A leg's files under legs/<leg>/, as a one-leg replay writes them; returns its summary."""
    d = outdir / LEGS_DIR / lab
    d.mkdir(parents=True, exist_ok=True)
    s = write_outputs(d, sub, out, plots=config.plots)
    s["leg"] = {"prefix": prefix, "model": sub.name, "dofs": list(sub.dof_names),
                "muscles": list(sub.muscle_names), "folder": f"{LEGS_DIR}/{lab}",
                "mask": "the leg's own good samples (motion provenance bad_samples_by_leg)" if own is not None
                else "the motion's (good on every leg)"}
    s["motion"]["bad_samples_in_motion"] = int((~lm.mask).sum())
    if "forward_dynamics" in s:
        s["forward_dynamics"]["timestep_s"] = config.timestep
    return s


def fly_video(model, mo, legs: dict, outs: dict, path: Path, setting, *, progress: bool = True) -> dict:
    """MP4 of the whole fly: each leg's forward simulation (FD activations) with the reference as a ghost; a leg
    whose forward dynamics stopped early holds its last simulated pose (without forward dynamics: the reference
    with the SO activations)."""
    from flycompile.viz.video import video_settings, write_video

    s = video_settings(setting, reference="ghost", progress=progress)
    dofs, muscles = list(model.dof_names), list(model.muscle_names)
    fwd = {lab: o.forward for lab, o in outs.items()}
    if all(f is not None for f in fwd.values()):
        K = max(len(f.t) for f in fwd.values())
        q = np.asarray(mo.q[:K], dtype=float).copy()
        act = np.zeros((K, len(muscles)))
        held = {}
        for lab, sub in legs.items():
            f, k = fwd[lab], len(fwd[lab].t)
            cols = [dofs.index(d) for d in sub.dof_names]
            mcols = [muscles.index(m) for m in sub.muscle_names]
            q[:k, cols], act[:k, mcols] = f.q, f.activation
            if k < K:  # stopped at an instability: hold its last good pose, muscles off (shown, not hidden)
                q[k:, cols], act[k:, mcols] = f.q[-1], 0.0
                held[lab] = {"simulated_frames": int(k), "held_from_time_s": float(mo.t[k])}
        info = write_video(path, model, mo.t[:K], q, activation=act, reference_q=np.asarray(mo.q[:K]), settings=s,
                           title=f"{model.name}: replay of {len(legs)} legs (forward dynamics)")
        info["legs_held_after_instability"] = held
        return info
    act = np.zeros((len(mo.t), len(muscles)))
    for lab, sub in legs.items():
        act[:, [muscles.index(m) for m in sub.muscle_names]] = outs[lab].so.activations
    return write_video(path, model, mo.t, np.asarray(mo.q), activation=act, settings=s,
                       title=f"{model.name}: reference, SO activations ({len(legs)} legs)")


def fly_checks(summary: dict, leg_checks) -> list[Check]:
    """The coupling check (hard) and each leg's one-leg checks, named by the leg."""
    c = summary["legwise"]["coupling"]
    checks = [Check("legs dynamically independent (leg-by-leg replay = whole fly)", bool(c["independent"]),
                    bool(c["independent"]), True, "the legs are coupled; a leg-by-leg replay is not the whole fly's",
                    hard=True)]
    for lab, s in summary["legs"].items():
        for ch in leg_checks(s):
            checks.append(Check(f"{lab}: {ch.name}", ch.passed, ch.figure, ch.threshold, ch.text,
                                hard=ch.hard))
    return checks


def fly_headline(summary: dict, leg_headline) -> Headline:
    """A row per leg (mean R² and RMSE/range over the DoFs that move, SO infeasible frames, reserves' share,
    forward dynamics), then each leg's one-leg table per DoF."""
    rows, tables = [], []
    for lab, s in summary["legs"].items():
        n = s["motion"]["frames"]
        so, fd = s["static_optimization"], s.get("forward_dynamics")
        inst = (fd or {}).get("instability")
        rows.append([lab, len(s["leg"]["dofs"]), len(s["leg"]["muscles"]),
                     (fd or {}).get("mean_r2_moving"), (fd or {}).get("mean_rmse_over_range_moving"),
                     f"{so['infeasible_frames']} of {n}", (so.get("reserve_share") or {}).get("overall"),
                     "not run" if fd is None else "stable" if inst is None else f"unstable at {inst.get('time_s')} s",
                     s["timings_s"].get("leg_total_s")])
        h = leg_headline(s)
        tables.append(Table(f"{lab}: tracking per DoF (forward dynamics vs reference)", h.columns, h.rows,
                            tuple(f"{k}: {_cell(v)}" for k, v in h.lines) + tuple(h.notes)))
    t = summary["timings_s"]
    lines = [("legs", ", ".join(summary["legs"])),
             ("replayed", summary["legwise"]["mode"]),
             ("time, all legs (s)", t["total_s"])]
    notes = ["Means over the DoFs that move (range > 5°). Reserve share: Σ|τ_reserve| / (Σ|τ_muscle| + "
             "Σ|τ_reserve|) over the frames; a share near 1 means the reserve actuators, not the muscles, move the "
             "leg."]
    stuck = [lab for lab, s in summary["legs"].items()
             if s["static_optimization"]["infeasible_frames"] >= s["motion"]["frames"]]
    if stuck:
        notes.append(f"Static optimisation is infeasible on every frame of {', '.join(stuck)}: those legs' muscles "
                     "cannot produce the motion's torques (see the spec's description of what its muscles are good "
                     "for); --set reserves=1.0 adds reserve actuators and shows what is missing.")
    return Headline("replay of every leg: one row per leg", ["leg", "DoFs", "MTUs", "mean R² (moving)",
                                                              "mean RMSE/range (moving)", "SO infeasible",
                                                              "reserve share", "forward dynamics", "time (s)"],
                    rows, lines, notes, tuple(tables))


def _cell(v):
    from flycompile.results.headline import cell

    return cell(v)


__all__ = ["ALL_LEGS", "LEGS_DIR", "leg_labels", "check_fly_motion", "leg_motion", "run_fly", "fly_video",
           "fly_checks", "fly_headline"]
