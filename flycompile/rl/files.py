"""The imitation runs' small CSV files (``eval.csv``, roll-outs), in the results layer's one number format.

Shared by the `imitate` experiment and the study (:mod:`flycompile.rl.study`), below both.  Written by
:func:`flycompile.results.tables.write_csv` itself; read back as rows of floats.
"""

from __future__ import annotations

from pathlib import Path

from flycompile.results import tables
from flycompile.results.tables import write_csv  # noqa: F401  (the one CSV writer; public here for rl callers)


def read_csv(path: Path) -> list[dict]:
    """The rows of a numeric table written by :func:`write_csv`, as {column: float}."""
    return tables.read_csv(path).records()
