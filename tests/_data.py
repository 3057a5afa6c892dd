"""Paths of the real data the tests use: the project's own copies (users and CI have no ../shared)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER_OSIM = ROOT / "specs" / "drosophila" / "source" / "flymimic_best_combined.osim"
WALK_CSV = ROOT / "data" / "recordings" / "walking_flymimic_clip0002.csv"
