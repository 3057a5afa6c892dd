"""The imitation runs' small CSV files (``eval.csv``, roll-outs), in the results layer's one number format.

Shared by the `imitate` experiment and the study (:mod:`flycompile.rl.study`), below both.
"""

from __future__ import annotations

from pathlib import Path

from flycompile.results import tables


def write_csv(path: Path, header, rows) -> None:
    """A table (``eval.csv``, roll-outs; also the study's), by :func:`flycompile.results.tables.write_csv`."""
    tables.write_csv(path, header, rows)


def read_csv(path: Path) -> list[dict]:
    """The rows of a numeric table written by :func:`write_csv`, as {column: float}."""
    return tables.read_csv(path).records()
