"""The figures of a results folder: one PNG writer, with matplotlib's Agg backend and no time stamp.

:func:`pyplot` selects the non-interactive Agg backend (no display needed, the same pixels on every
machine with the same matplotlib and fonts) and returns ``matplotlib.pyplot``; :func:`save_png` writes a
figure as PNG atomically (:mod:`flycompile.io`) and closes it.  The PNG carries no ``Software`` entry
(matplotlib writes its version there) and Agg's PNGs carry no date, so the same figure gives the same bytes.
"""

from __future__ import annotations

import io
from pathlib import Path

from flycompile.io import atomic_write_bytes

#: PNG metadata: matplotlib's default ``Software`` key (its version) removed, so an upgrade alone changes no byte
PNG_METADATA = {"Software": None}


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (imported here: matplotlib is needed only for plots)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def png_bytes(fig, *, dpi: int = 100) -> bytes:
    """The PNG of `fig` at `dpi`; the figure is closed."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi, metadata=PNG_METADATA)
    finally:
        plt.close(fig)
    return buf.getvalue()


def save_png(fig, path: str | Path, *, dpi: int = 100) -> Path:
    """Write `fig` as a PNG at `path` atomically and close it; returns the path."""
    return atomic_write_bytes(path, png_bytes(fig, dpi=dpi))
