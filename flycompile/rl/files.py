"""The imitation runs' small CSV files (``eval.csv``, roll-outs): written with repr-exact floats, read as floats.

Shared by the `imitate` experiment and the study (:mod:`flycompile.rl.study`), below both.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from flycompile.io import atomic_write_text


def _fmt(x) -> str:
    return repr(float(x)) if isinstance(x, (float, np.floating)) else str(x)


def write_csv(path: Path, header, rows) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([_fmt(x) for x in r])
    atomic_write_text(path, buf.getvalue())


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
