"""How far the six-leg walking's right legs walk at the left legs' angles: per leg pair and DoF, the mean angle of
the left leg minus that of its (mirrored) right partner, and the share of the right leg's samples inside the left
leg's recorded range, for the plain and the symmetry-aligned IK motions (data/motions/README.md, "Six-leg walking").

    python scripts/sixleg_symmetry.py [data/motions/walking_df3d_sixleg.npz data/motions/walking_df3d_sixleg_symmetric.npz]

A right leg's angles are in the left leg's convention (fly.yaml mirrors the left specs), so a symmetric gait gives
equal angles.  Markdown table on stdout.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DOFS = ("Coxa_yaw", "Coxa_pitch", "Coxa_roll", "Trochanter_yaw", "Trochanter_pitch", "Trochanter_roll", "Tibia_pitch")
DEFAULT = [ROOT / "data" / "motions" / "walking_df3d_sixleg.npz", ROOT / "data" / "motions" / "walking_df3d_sixleg_symmetric.npz"]


def pair_table(path: Path) -> dict:
    z = np.load(path, allow_pickle=False)
    names = [str(n) for n in z["dof_names"]]
    q = np.degrees(z["q"])
    out = {}
    for leg in "FMH":
        for d in DOFS:
            if f"joint_L{leg}{d}" not in names:  # a DoF this leg does not have (the hind legs' 1-DoF CTr)
                continue
            L = q[:, names.index(f"joint_L{leg}{d}")]
            R = q[:, names.index(f"joint_R{leg}{d}")]
            out[(leg, d)] = (float(L.mean() - R.mean()), float(np.mean((R >= L.min()) & (R <= L.max()))))
    return out


def main(argv=None) -> int:
    paths = [Path(p) for p in (argv if argv is not None else sys.argv[1:])] or DEFAULT
    tables = [pair_table(p) for p in paths]
    print("| pair | DoF | " + " | ".join(f"{p.stem}: L − R mean (°) | R inside L's range" for p in paths) + " |")
    print("|---|---|" + "---|---|" * len(paths))
    for leg in "FMH":
        for d in DOFS:
            if any((leg, d) not in t for t in tables):
                continue
            cells = " | ".join(f"{t[(leg, d)][0]:+.1f} | {100 * t[(leg, d)][1]:.0f} %" for t in tables)
            print(f"| L{leg}/R{leg} | {d} | {cells} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
