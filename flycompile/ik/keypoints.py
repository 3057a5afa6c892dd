"""Keypoints of a recording: reading them from a table, and the model's landmarks in chain order."""

from __future__ import annotations

from typing import Optional

import numpy as np

AXES = ("x", "y", "z")


def read_keypoints(path, landmarks, *, leg: str = "", keypoint_columns: Optional[dict] = None,
                   time_column: Optional[str] = "time_s", rate_hz: Optional[float] = None):
    """(t (T,) s, P (T, L, 3) mm, valid (T,) bool) from a keypoint CSV/NPZ; NaN keypoints make a frame invalid."""
    from flycompile.motion.core import MotionError
    from flycompile.motion.formats import Table, _check_time, read_table

    table = path if isinstance(path, Table) else read_table(path)
    path = table.path
    keypoint_columns = keypoint_columns or {}
    P = np.empty((len(table.data), len(landmarks), 3))
    for i, n in enumerate(landmarks):
        stem = keypoint_columns.get(n, f"{leg}_{n}" if leg else n)
        for a, ax in enumerate(AXES):
            what = f"keypoint '{n}' (landmark of the model" + ("" if leg else "; set leg, e.g. 'LF', if the "
                                                                  "columns carry a leg prefix") + ")"
            P[:, i, a] = table.require(f"{stem}_{ax}", what)
    if rate_hz is not None:
        if not rate_hz > 0:
            raise MotionError(f"{path}: rate_hz must be > 0, got {rate_hz!r}")
        t = np.arange(len(table.data)) / float(rate_hz)
    else:
        t = table.require(time_column, "the time column").copy()
        _check_time(table, t, time_column)
    valid = np.all(np.isfinite(P), axis=(1, 2))
    return t, P, valid


def default_landmark_order(model) -> list[str]:
    """The model's landmarks in chain order: by depth of their body in the tree, then spec order."""
    depth = {"ground": 0}
    for b in model.bodies:  # parents first
        depth[b.name] = depth[b.parent] + 1
    idx = {lm.name: i for i, lm in enumerate(model.landmarks)}
    return sorted(idx, key=lambda n: (depth[next(lm.body for lm in model.landmarks if lm.name == n)], idx[n]))
