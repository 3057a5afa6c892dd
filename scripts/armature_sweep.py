"""Replay walking and grooming with the armature overridden (flycompile.model.passive): SO feasibility, FD stability, R².

Run:  python scripts/armature_sweep.py specs/drosophila/foreleg_fitted.yaml 5e-4 5e-5 5e-6 0
Prints one line per motion and armature (g·mm²): SO infeasible frames, the time of an FD instability (None:
stable) and R² per DoF of the forward simulation against the reference.
"""
import json
import subprocess
import sys
import tempfile
from pathlib import Path

spec = sys.argv[1]
for motion in ("data/motions/walking.npz", "data/motions/grooming_bout1.npz"):
    for arm in sys.argv[2:]:
        out = Path(tempfile.mkdtemp())
        cmd = ["flycompile", "run", "replay", spec, "-o", str(out), "--set", f"motion={motion}", "--set", "plots=false",
               "--set", "progress=false", "--set", "report=false", "--set", f"armature={arm}"]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode:
            print(r.stderr[-500:]); continue
        s = json.loads((out / "summary.json").read_text())["results"]
        fd = s["forward_dynamics"]
        tr = fd["tracking"]
        print(Path(motion).stem, arm, "infeas", s["static_optimization"]["infeasible_frames"], "inst", (fd["instability"] or {}).get("time_s"),
              " ".join(f"{k.replace('joint_LF','')}={v['r2']:.2f}" for k, v in tr.items()), flush=True)
