"""The share of recorded frames inside the middle and hind legs' joint ranges, before and after (issue 18, item 1).

    python scripts/leg_ranges.py [--before REF] [-o results/leg_ranges]

For LM and LH, every recording side the project has (specs/drosophila/generators/leg_ranges.py: the
DeepFly3D six-leg walking, the left leg's own keypoints and the right leg's mirrored onto it) is solved
by IK on the spec's model (CTr yaw held at 0 where the leg has one: the hind leg's CTr is a 1-DoF hinge; only
NeuroMechFly's branch bounded: the spec's ranges do not bound the solve), and each frame is tested against:

* ``before``: the ranges of midleg.yaml / hindleg.yaml at git revision REF (default: the branch point
  ``main``; read with ``git show``, only the ranges are used),
* ``after``: the ranges of the specs in the working tree,
* ``held out``: the range rule (leg_ranges.estimate_range) applied to the *other* side only, so each side
  is tested against ranges it did not set.  The project has no other recording of these legs (the
  grooming keypoints and the FlyMimic clip are front legs only), so the other side is the only held-out
  data there is.

Also the sign check of the mirroring: the right leg's own keypoints solved on the right leg made as
fly.yaml makes it (``include: {mirror: xz}``) against the mirrored keypoints solved on the left leg.

Writes ``leg_ranges.json`` and ``leg_ranges.md`` (the tables) into the output folder, atomically.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "backends")]

import flycompile  # noqa: E402
from flycompile.io import atomic_write_text  # noqa: E402
from specs.drosophila.generators import leg_ranges as lr  # noqa: E402

SPECS = {"LM": ROOT / "specs" / "drosophila" / "midleg.yaml", "LH": ROOT / "specs" / "drosophila" / "hindleg.yaml"}


def ranges_at(ref: str, leg: str) -> dict:
    """DoF -> (lo, hi) deg of the leg spec at git revision `ref` (only its ranges are read)."""
    import yaml

    rel = SPECS[leg].relative_to(ROOT).as_posix()
    try:
        text = subprocess.run(["git", "show", f"{ref}:{rel}"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout
    except subprocess.CalledProcessError as e:
        raise SystemExit(f"--before {ref}: cannot read {rel} at that revision ({e.stderr.strip()})") from None
    data = yaml.safe_load(text)
    return {d["name"]: (math.degrees(d["range"][0]), math.degrees(d["range"][1]))
            for j in data["joints"] for d in j["dofs"]}


def shares(a: lr.Angles, R: dict) -> dict:
    """Per DoF and for every DoF at once: the share of frames inside R (None where R has no range)."""
    ins = {d: lr.inside(a.q_deg[:, i], *R[d]) for i, d in enumerate(a.dofs)}
    out = {d: float(v.mean()) for d, v in ins.items()}
    out["all"] = float(np.all(list(ins.values()), axis=0).mean())
    return out


def held_out_ranges(sides: list, a: lr.Angles) -> dict:
    """The range rule applied to the sides other than `a` (the CTr yaw, never recorded: its spec range)."""
    others = [b for b in sides if b is not a]
    Q = np.concatenate([b.q_deg for b in others])
    return {d: lr.estimate_range(Q[:, i])[:2] for i, d in enumerate(a.dofs)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="main", help="git revision of the specs before (default: main)")
    ap.add_argument("-o", "--outdir", type=Path, default=ROOT / "results" / "leg_ranges")
    ap.add_argument("--no-mirror-check", action="store_true", help="skip the IK on the include-mirrored leg")
    a = ap.parse_args(argv)
    out: dict = {"before": a.before, "recordings": {k: list(v) for k, v in lr.RECORDINGS_USED.items()},
                 "legs": {}}
    md = [f"# Share of recorded frames inside the joint ranges (scripts/leg_ranges.py, before = `{a.before}`)", "",
          "Recordings: " + ", ".join(f"{k} (sides {', '.join(v)}; right legs mirrored)"
                                     for k, v in lr.RECORDINGS_USED.items()) + ". "
          "Held out: ranges made by the same rule from the other side only.", ""]
    for leg, path in SPECS.items():
        model = flycompile.load_model(path)
        after = lr.spec_ranges_deg(model)
        before = ranges_at(a.before, leg)
        sides = lr.solve_all(model, leg)
        legd: dict = {"after_ranges_deg": after, "before_ranges_deg": before, "sides": {}}
        md += [f"## {leg} ({path.name})", "",
               "| side | frames | DoF | recorded deg | before range | in before | after range | in after "
               "| in held out |",
               "|---|---|---|---|---|---|---|---|---|"]
        for s in sides:
            sb, sa, sh = shares(s, before), shares(s, after), shares(s, held_out_ranges(sides, s))
            legd["sides"][s.name] = {"frames": len(s.frames), "before": sb, "after": sa, "held_out": sh,
                                     "worst_residual_um": {"median": float(np.median(s.worst_um)),
                                                           "p95": float(np.percentile(s.worst_um, 95))},
                                     "recorded_deg": {d: [float(s.q_deg[:, i].min()), float(s.q_deg[:, i].max())]
                                                      for i, d in enumerate(s.dofs)}}
            for i, d in enumerate(s.dofs):
                rec = f"{s.q_deg[:, i].min():.1f}..{s.q_deg[:, i].max():.1f}"
                md.append(f"| {s.name} | {len(s.frames)} | {d.split('_', 1)[1][2:]} | {rec} | "
                          f"{before[d][0]:.1f}..{before[d][1]:.1f} | {100 * sb[d]:.0f} % | "
                          f"{after[d][0]:.1f}..{after[d][1]:.1f} | {100 * sa[d]:.0f} % | {100 * sh[d]:.0f} % |")
            md.append(f"| {s.name} | {len(s.frames)} | **every DoF** | | | **{100 * sb['all']:.0f} %** | | "
                      f"**{100 * sa['all']:.0f} %** | **{100 * sh['all']:.0f} %** |")
        if not a.no_mirror_check:
            right = lr.mirrored_leg_model(path, leg)
            Qr = lr.solve_right_on_mirrored(right, leg)
            Qm = next(s for s in sides if s.side == "R").q_deg
            dq = float(np.max(np.abs(Qr - Qm))) if Qr.shape == Qm.shape else float("nan")
            legd["mirror_check_max_abs_deg"] = dq
            md += ["", f"Mirror check: R{leg[1]}'s own keypoints on the include-mirrored leg vs its mirrored "
                   f"keypoints on {leg}: largest angle difference {dq:.2g} deg over {len(Qm)} frames."]
        md.append("")
        out["legs"][leg] = legd
        print(f"{leg}: " + "; ".join(f"{n} inside before {100 * v['before']['all']:.0f} %, after "
                                     f"{100 * v['after']['all']:.0f} %, held out {100 * v['held_out']['all']:.0f} %"
                                     for n, v in legd["sides"].items()), flush=True)
    a.outdir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(a.outdir / "leg_ranges.json", json.dumps(out, indent=1) + "\n")
    atomic_write_text(a.outdir / "leg_ranges.md", "\n".join(md) + "\n")
    print(a.outdir / "leg_ranges.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
