"""The figure of an IK solve: the angles over time (:mod:`flycompile.results.figures`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flycompile.ik.result import IKResult
from flycompile.results.figures import pyplot, save_png


def plot_angles(res: IKResult, path: Path, title: str = "") -> Path:
    """Angles (deg) over time, one panel per DoF, bounds dashed, limit hits marked; PNG, written atomically."""
    plt = pyplot()
    dofs = res.dofs
    n = len(dofs)
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.5 + 1.3 * n), sharex=True, squeeze=False)
    t = res.t
    for i, d in enumerate(dofs):
        ax = axes[i, 0]
        for a, b in res.bouts:
            ax.plot(t[a:b], np.degrees(res.q[a:b, i]), lw=0.8, color="C0")
            hit = (res.at_lower[a:b, i] | res.at_upper[a:b, i])
            if hit.any():
                ax.plot(t[a:b][hit], np.degrees(res.q[a:b, i][hit]), ".", ms=2, color="C3")
        for bound in (res.lo[i], res.hi[i]):
            if np.isfinite(bound):
                ax.axhline(np.degrees(bound), ls="--", lw=0.6, color="0.5")
        ax.set_ylabel(f"{d}\n(deg)" + (" locked" if d in res.locked else ""), fontsize=7)
        ax.tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("time (s)")
    if title:
        axes[0, 0].set_title(title + " (red: at a joint limit; dashed: bounds)", fontsize=8)
    fig.tight_layout()
    return save_png(fig, path, dpi=110)
