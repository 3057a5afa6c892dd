"""Markdown table of a cross-validated fit's held-out replays, from its folds' ``fold_summary.json`` (also of
folds whose run has not finished: each fold writes its summary when it is done).

    python scripts/cv_table.py results/cv_foreleg/fold_*/fold_summary.json

Per fold and held-out window: R² per DoF (whole leg, no reserves; "still" when the DoF moves < 5°), the
SO-infeasible frames and the unmet torque share, as the fit's own validation reports them.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    paths = [Path(p) for p in (argv if argv is not None else sys.argv[1:])]
    if not paths:
        raise SystemExit(__doc__)
    header = None
    for p in sorted(paths):
        s = json.loads(p.read_text())
        fold = p.parent.name
        for name, w in s["validation"]["windows"].items():
            dofs = list(w["per_dof"])
            if header is None:
                header = dofs
                short = [d.replace("joint_", "").replace("LF", "") for d in dofs]
                print("| fold | held out | " + " | ".join(short) + " | SO infeasible | unmet torque |")
                print("|---|---|" + "---|" * (len(dofs) + 2))
            cells = []
            for d in header:
                x = w["per_dof"][d]
                r2 = x.get("r2")
                cells.append("—" if r2 is None else (f"{r2:.2f}" if x.get("moving", True) else f"still ({r2:.2f})"))
            frames = w.get("frames")
            inf = w.get("so_infeasible_frames")
            share = f"{inf} / {frames} ({100 * inf / frames:.0f} %)" if frames else str(inf)
            print(f"| {fold} | {name} | " + " | ".join(cells) + f" | {share} | {100 * w['unmet_torque_share']:.1f} % |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
