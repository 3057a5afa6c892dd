"""The tables of a results folder: one number format, CSV written atomically, and read back.

Every CSV an experiment writes goes through :func:`write_csv` (rows) or :func:`write_columns`
(numeric columns, e.g. time series), so every table has the same number format
(:func:`format_float`: shortest round-trip text, ``-0.0`` as ``0.0``, ``nan`` / ``inf`` / ``-inf``
distinct), ``\\n`` line ends, RFC 4180 quoting of cells that need it, and is written atomically
(:mod:`flycompile.io`: a crashed run never leaves half a table).  :func:`read_csv` reads such a
file back, numbers exactly as written.

The number format and the row text live in :mod:`flycompile.io` (plumbing) because motion files
are written below this layer; they are re-exported here, the place a results writer looks.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.io import atomic_write_text, csv_text, format_cell, format_float

__all__ = ["CsvTable", "columns_text", "csv_text", "format_cell", "format_float", "read_csv", "write_columns",
           "write_csv"]


def columns_text(header, columns, *, nan: str = "nan") -> str:
    """CSV text of equally long numeric `columns` (each converted to float) under `header`."""
    cols = [np.asarray(c, dtype=float).ravel() for c in columns]
    if len(cols) != len(header):
        raise ValueError(f"{len(cols)} columns under a header of {len(header)} names")
    n = len(cols[0]) if cols else 0
    if any(len(c) != n for c in cols):
        raise ValueError(f"columns of different lengths: {[len(c) for c in cols]}")
    # tolist() gives Python floats: the same text as the numpy scalars, formatted faster
    return csv_text(header, zip(*[c.tolist() for c in cols]) if cols else (), nan=nan)


def write_csv(path: str | Path, header, rows, *, nan: str = "nan", quoted=()) -> Path:
    """Write rows of cells (numbers, strings, None for empty) as CSV, atomically; returns the path."""
    return atomic_write_text(path, csv_text(header, rows, nan=nan, quoted=quoted))


def write_columns(path: str | Path, header, columns, *, nan: str = "nan") -> Path:
    """Write equally long numeric columns as CSV, atomically; returns the path."""
    return atomic_write_text(path, columns_text(header, columns, nan=nan))


@dataclass(frozen=True)
class CsvTable:
    """A CSV file as written by :func:`write_csv`: its header and its rows of cell texts."""

    path: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]

    def column(self, name: str) -> tuple[str, ...]:
        if name not in self.header:
            raise FlycompileError(f"{self.path}: no column '{name}'. Columns: {', '.join(self.header)}")
        i = self.header.index(name)
        return tuple(r[i] for r in self.rows)

    def numbers(self, columns=None) -> np.ndarray:
        """(rows, columns) floats of `columns` (default: all); an empty cell is NaN.  A cell that is not a
        number is an error naming its file line and column."""
        names = list(self.header) if columns is None else list(columns)
        for n in names:
            self.column(n)  # an unknown name is an error listing the columns
        idx = [self.header.index(n) for n in names]
        out = np.empty((len(self.rows), len(idx)))
        for r, row in enumerate(self.rows):
            for c, i in enumerate(idx):
                s = row[i].strip()
                try:
                    out[r, c] = float(s) if s else math.nan
                except ValueError:
                    raise FlycompileError(f"{self.path}:{r + 2}: column '{self.header[i]}': not a number "
                                          f"('{s}')") from None
        return out

    def records(self) -> list[dict[str, float]]:
        """One {column: float} per row (every column numeric)."""
        data = self.numbers()
        return [dict(zip(self.header, map(float, row))) for row in data]


def read_csv(path: str | Path) -> CsvTable:
    """Read a CSV with one header row; every row must have the header's number of cells."""
    p = Path(path)
    if not p.is_file():
        raise FlycompileError(f"no such file: {p}")
    rows = list(csv.reader(io.StringIO(p.read_text(encoding="utf-8-sig"), newline="")))
    if not rows:
        raise FlycompileError(f"{p}: empty file (no header row)")
    header = tuple(rows[0])
    body = []
    for k, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise FlycompileError(f"{p}:{k}: {len(row)} cells, the header has {len(header)} columns")
        body.append(tuple(row))
    return CsvTable(path=str(p), header=header, rows=tuple(body))
