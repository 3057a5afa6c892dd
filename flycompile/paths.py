"""Where the project's bundled files are (specs, schemas)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SPECS = ROOT / "specs"
SCHEMAS = ROOT / "schemas"
BUNDLED_FORELEG = SPECS / "drosophila" / "foreleg.yaml"


def default_spec() -> Path:
    if not BUNDLED_FORELEG.is_file():
        from flycompile.errors import FlycompileError

        raise FlycompileError(f"the bundled foreleg spec is missing ({BUNDLED_FORELEG}); pass a spec path")
    return BUNDLED_FORELEG
