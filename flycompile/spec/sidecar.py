"""Species data kept beside the specs (e.g. ``specs/drosophila/data/study.yaml``), found from a spec file.

Data that belongs to a species or a leg rather than to the code (the imitation study's spring references,
the bodies the imitation task tracks, the contralateral rename of a fitted leg) lives in a small YAML
in the ``data/`` folder next to the specs that use it, with its source.  :func:`find_sidecar` looks for
the file in the ``data/`` folder beside the spec and then beside every spec it ``extends`` (a fitted spec written elsewhere still finds the data of the
leg it extends), so another leg or species brings its own file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from flycompile.errors import FlycompileError

__all__ = ["DATA_DIR", "find_sidecar", "read_sidecar"]

#: the folder beside the specs that holds their species data (not specs: tests/spec/test_schema_files.py skips it)
DATA_DIR = "data"


def _extends_chain(spec: Path) -> list[Path]:
    from flycompile.spec.yamlpos import load_yaml

    chain, p = [], Path(spec).resolve()
    while p.is_file() and p not in chain:
        chain.append(p)
        try:
            data, _ = load_yaml(p)
        except Exception:  # noqa: BLE001 - a spec that does not parse has no chain to follow; loading reports it
            break
        ext = data.get("extends") if isinstance(data, dict) else None
        if not isinstance(ext, str):
            break
        p = (p.parent / ext).resolve()
    return chain


def find_sidecar(spec, filename: str) -> Optional[Path]:
    """``data/<filename>`` beside `spec`, else beside the nearest spec it extends; ``None`` when there is none."""
    if not spec:
        return None
    for p in _extends_chain(Path(spec)):
        cand = p.parent / DATA_DIR / filename
        if cand.is_file():
            return cand
    return None


def read_sidecar(path) -> dict:
    """The mapping in a species data file (YAML)."""
    from flycompile.spec.yamlpos import load_yaml

    path = Path(path)
    if not path.is_file():
        raise FlycompileError(f"species data file not found: {path}")
    data, _ = load_yaml(path)
    if not isinstance(data, dict):
        raise FlycompileError(f"{path}: a species data file must be a mapping of keys")
    return data
