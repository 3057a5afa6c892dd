"""Held-out replay table of a spec: whole-leg replay (no reserves unless --reserves-on) on motions or windows, as a
markdown table.

For each window: per DoF R² of forward dynamics against the reference (a DoF that moves ≤ 5° in the window is
marked "still"), the mean and minimum R² over the moving DoFs, the frames static optimisation could not meet and
the unmet torque share (Σ|τ_unmet| / Σ(|τ_muscle| + |τ_reserve| + |τ_unmet|)).  The replay and the figures are the
fit's held-out validation's own (:mod:`flycompile.fit.validation`), so the numbers agree with a fit's
``summary.json`` → ``validation``.

A window is ``PATH`` (the whole motion) or ``PATH:START`` (from START s to the end) or ``PATH:START:DURATION``
(seconds from the motion's first frame); ``PATH@LEG...`` reads leg LEG's columns of a multi-leg motion as its
contralateral leg's, the spec's (``walking_df3d_sixleg.npz@RM`` on midleg.yaml: the right middle leg, mirrored; the
fit's ``motion_leg``, whose ``leg`` defaults so); a LEG the motion does not have is an error.  Default: the fit's default held-out windows
(:data:`flycompile.fit.settings.HELDOUT_DEFAULTS`).

``--reserves-on Trochanter_yaw Trochanter_roll`` gives the DoFs whose names contain one of these a reserve actuator
(1 µN·mm optimal torque, ``--reserve-torque``) and no others: whether the muscles drive the rest of the leg when
those DoFs are taken off them (the table's "reserve share" column: Σ|τ_reserve| / the total; the fit's own
validation never has reserves).

Run:  python benchmarks/heldout_replay.py specs/drosophila/foreleg_fitted.yaml \\
        --motions data/motions/grooming_bout2.npz data/motions/grooming_bout3.npz data/motions/grooming_bout1.npz \\
        [--armature 5e-5] [--timestep 1e-4] [--reserves-on NAME ...] [--markdown table.md] [--json figures.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def window(text: str):
    from flycompile.fit.settings import ValidationWindow

    parts = text.split(":")
    try:
        start = float(parts[1]) if len(parts) > 1 else 0.0
        duration = float(parts[2]) if len(parts) > 2 else None
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give PATH, PATH:START or PATH:START:DURATION (seconds)") from None
    if len(parts) > 3:
        raise argparse.ArgumentTypeError(f"{text!r}: give PATH, PATH:START or PATH:START:DURATION (seconds)")
    from flycompile.paths import resolve_input

    path, _, leg = parts[0].partition("@")  # PATH@RM: the right middle leg's columns read as its contralateral's
    # a bundled name (data/motions/...) is found from any folder, as `flycompile run` finds it
    return ValidationWindow(motion=str(resolve_input(path)), start_s=start, duration_s=duration,
                            motion_leg=leg or None)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("spec", type=Path)
    ap.add_argument("--motions", nargs="+", type=window, default=None,
                    help="windows PATH[@LEG][:START[:DURATION]] (@LEG: that leg's columns of a multi-leg motion, "
                    "read as its contralateral leg; default: the fit's default held-out windows)")
    ap.add_argument("--armature", type=float, default=None, help="override every DoF's armature, g*mm^2 (default: "
                    "the spec's; the bundled fitted spec restates the armature it was fitted with)")
    ap.add_argument("--timestep", type=float, default=1e-4, help="physics timestep, s (the fit's default 1e-4)")
    ap.add_argument("--reserves-on", nargs="+", default=None, metavar="NAME",
                    help="give a reserve actuator to every DoF whose name contains one of these (default: none)")
    ap.add_argument("--reserve-torque", type=float, default=1.0, help="the reserves' optimal torque, uN*mm "
                    "(default 1.0)")
    ap.add_argument("--markdown", type=Path, help="also write the table to this file")
    ap.add_argument("--json", type=Path, help="also write every figure to this file")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)

    from flycompile import load_model
    from flycompile.errors import FlycompileError
    from flycompile.fit.settings import HELDOUT_DEFAULTS
    from flycompile.fit.validation import check_motions, heldout_figures, heldout_replay, load_heldout, markdown_table
    from flycompile.io import atomic_write_text
    from flycompile.model.passive import override_passive
    from flycompile.sim.settings import SimSettings

    wins = list(args.motions or HELDOUT_DEFAULTS)
    try:
        check_motions(wins, what="--motions", fit_setting=False)
        model = override_passive(load_model(args.spec), armature=args.armature)
        sim = SimSettings(timestep=args.timestep)
        reserves = None
        if not args.reserve_torque > 0:
            raise FlycompileError(f"--reserve-torque must be > 0 uN*mm, got {args.reserve_torque}")
        if args.reserves_on:
            reserves = {d: args.reserve_torque for d in model.dof_names if any(s in d for s in args.reserves_on)}
            if not reserves:
                raise FlycompileError(f"--reserves-on {' '.join(args.reserves_on)}: no DoF of {model.name} has "
                                      f"such a name (its DoFs: {', '.join(model.dof_names)})")
        rows, record = [], {"spec": str(args.spec), "armature": args.armature, "timestep_s": args.timestep,
                            "reserves": reserves, "windows": {}}
        for w in wins:
            t0 = time.perf_counter()
            mo = load_heldout(model, w)
            f = heldout_figures(heldout_replay(model, mo, sim, progress=not args.no_progress, reserves=reserves))
            name = w.name()
            print(f"  {name}: {f['frames']} frames, mean R² (moving) "
                  f"{'—' if f['mean_r2_moving'] is None else format(f['mean_r2_moving'], '.3f')}, SO infeasible "
                  f"{f['so_infeasible_frames']}, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            rows.append((name, f))
            record["windows"][name] = {"window": w.model_dump(), **f}
    except FlycompileError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    table = markdown_table(rows, reserves=bool(reserves))
    print(table)
    if args.markdown:
        atomic_write_text(args.markdown, table)
    if args.json:
        atomic_write_text(args.json, json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
