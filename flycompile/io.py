"""File output every layer shares: atomic writes, and the one text form of numbers and CSV rows.

Atomic: write to a temporary file in the same folder, then rename, so a crash never leaves half a file.
Numbers: :func:`format_float` is the only float-to-text conversion of flycompile's CSV files (results
tables in :mod:`flycompile.results.tables`, motion files in :mod:`flycompile.motion`); it lives here,
below every layer, because motion files are written below the results layer.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | Path, *, suffix: str = ".tmp"):
    """Yield a temporary path beside `path` for a writer that needs a file name (e.g. ffmpeg); on success it
    becomes `path` in one rename, with a plain file's mode; on any error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp creates 0600; give the file the mode a plain open() would (0666 minus the umask)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


# ----------------------------------------------------------------------------- the text of numbers and CSV rows


def format_float(x, *, nan: str = "nan") -> str:
    """`x` as the shortest text that reads back (``float(text)``) as the same double: ``repr``, so the same
    numbers always give the same bytes.  ``-0.0`` is written ``0.0`` (the sign of a zero result carries no
    information and would make equal tables differ); NaN, +inf and -inf are written ``nan``, ``inf`` and
    ``-inf``, each distinct and each read back by ``float``.  `nan` replaces NaN's text in a table whose
    empty cell means "not computed" (the momentarms tables without OpenSim)."""
    x = float(x)
    if math.isnan(x):
        return nan
    if x == 0.0:
        return "0.0"
    return repr(x)


def format_cell(value, *, nan: str = "nan") -> str:
    """One CSV cell: floats (Python or numpy) by :func:`format_float`, ``None`` empty, anything else ``str``."""
    if value is None:
        return ""
    if isinstance(value, float) or (hasattr(value, "dtype") and getattr(value.dtype, "kind", "") == "f"):
        return format_float(value, nan=nan)
    return str(value)


_NEEDS_QUOTES = (",", '"', "\r", "\n")


def _quote(text: str, always: bool) -> str:
    # RFC 4180 / Python's csv.QUOTE_MINIMAL: quote a cell holding the delimiter, a quote or a line break
    if always or any(c in text for c in _NEEDS_QUOTES):
        return '"' + text.replace('"', '""') + '"'
    return text


def csv_text(header, rows, *, nan: str = "nan", quoted=()) -> str:
    """CSV text: the `header` row, then one line per row of cells (:func:`format_cell`), ``\\n`` line ends and a
    final line end.  Columns named in `quoted` are always quoted (a free-text column such as a failure reason);
    other cells only when they must be."""
    header = [str(h) for h in header]
    always = [h in set(quoted) for h in header]
    lines = [",".join(_quote(h, False) for h in header)]
    for row in rows:
        cells = [format_cell(v, nan=nan) for v in row]
        if len(cells) != len(header):
            raise ValueError(f"CSV row of {len(cells)} cells under a header of {len(header)} columns: {cells[:4]}...")
        lines.append(",".join(_quote(c, a) for c, a in zip(cells, always)))
    return "\n".join(lines) + "\n"
