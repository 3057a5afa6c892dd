"""The study's folder: ``WORK/study.json`` (the manifest) and one folder per run, and the state of a run on disk."""

from __future__ import annotations

import json
from pathlib import Path

from flycompile.errors import FlycompileError

DEFAULT_WORK = "results/imitate_study/runs"
DEFAULT_OUTDIR = "results/imitate_study"
MANIFEST = "study.json"


def run_dir(work: Path, condition: str, seed: int) -> Path:
    return Path(work) / condition / f"seed{seed}"


def run_state(outdir: Path, budget: int) -> str:
    """'done' (trained to >= budget and rolled out), 'partial' (has a checkpoint) or 'new'."""
    outdir = Path(outdir)
    res = outdir / "result.json"
    if res.is_file() and (outdir / "final_rollout.csv").is_file():
        try:
            if int(json.loads(res.read_text())["steps"]) >= budget:
                return "done"
        except (ValueError, KeyError):  # a damaged marker: redo the end of the run
            pass
    return "partial" if (outdir / "checkpoints" / "latest.zip").is_file() else "new"


def _rel(p: Path) -> str:
    from flycompile.paths import ROOT

    p = Path(p).resolve()
    try:
        return str(p.relative_to(ROOT))
    except ValueError:
        return str(p)


def _abs(p: str) -> Path:
    from flycompile.paths import ROOT

    q = Path(p)
    return q if q.is_absolute() else ROOT / q


def read_manifest(work: Path) -> dict | None:
    p = Path(work) / MANIFEST
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except ValueError as e:
        raise FlycompileError(f"{p}: not valid JSON ({e})") from None
