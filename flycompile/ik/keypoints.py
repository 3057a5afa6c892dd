"""Keypoints of a recording: reading them from a table, and the model's landmarks in chain order."""

from __future__ import annotations

from typing import Optional

import numpy as np

AXES = ("x", "y", "z")


#: a frame whose keypoints spread more than this many times the median frame's spread is an outlier
OUTLIER_FACTOR = 10.0
#: a frame whose keypoints all lie within this of one point (mm) has them "all at one point"
COLLAPSED_MM = 1e-9


def read_keypoints(path, landmarks, *, leg: str = "", keypoint_columns: Optional[dict] = None,
                   time_column: Optional[str] = "time_s", rate_hz: Optional[float] = None,
                   outliers: str = "error", check_units: bool = True, report: Optional[dict] = None):
    """(t (T,) s, P (T, L, 3) mm, valid (T,) bool) from a keypoint CSV/NPZ; NaN keypoints make a frame invalid.

    Refused (MotionError naming the file, row and columns, and the fix): an infinite coordinate (inf is not a
    missing keypoint: leave the cell empty or write nan for that); frames whose keypoints all lie at one point
    (a placeholder or a failed triangulation: the fit has nothing to fit, scaling divides by zero); frames whose
    keypoints spread more than OUTLIER_FACTOR (10) times as far from the frame's median point as in the median
    frame (a fly leg spans ~1 mm, its segments < ~2 mm: a 1,000 mm keypoint is a tracking outlier or a unit
    mix-up); time steps implying more than 100 kHz or less than 1 Hz (``check_units``).
    ``outliers="mask"``: such collapsed and outlier frames are made invalid instead (bridged like frames with
    missing keypoints); their rows are in ``report["collapsed_rows"]`` / ``report["outlier_rows"]`` if a
    `report` dict is given.
    """
    from flycompile.motion.core import MotionError, nonfinite_counts, nonfinite_word
    from flycompile.motion.formats import Table, _check_time, check_rate, read_table

    if outliers not in ("error", "mask"):
        raise MotionError(f"outliers={outliers!r} is not one of 'error', 'mask'")
    table = path if isinstance(path, Table) else read_table(path)
    path = table.path
    keypoint_columns = keypoint_columns or {}
    P = np.empty((len(table.data), len(landmarks), 3))
    stems = []
    for i, n in enumerate(landmarks):
        stem = keypoint_columns.get(n, f"{leg}_{n}" if leg else n)
        stems.append(stem)
        for a, ax in enumerate(AXES):
            what = f"keypoint '{n}' (landmark of the model" + ("" if leg else "; set leg, e.g. 'LF', if the "
                                                                  "columns carry a leg prefix") + ")"
            P[:, i, a] = table.require(f"{stem}_{ax}", what)
    inf = np.argwhere(np.isinf(P))
    if len(inf):
        r, i, a = (int(x) for x in inf[0])
        raise MotionError(f"{table.where(r)}, column '{stems[i]}_{AXES[a]}': keypoint '{landmarks[i]}' is "
                          f"{nonfinite_word(P[r, i, a])} ({nonfinite_counts(P)} in the keypoint columns). A missing "
                          "keypoint is an empty cell or nan (that frame is then invalid and bridged); inf is not a "
                          "position: fix the tracking output or blank those cells")
    if rate_hz is not None:
        if not rate_hz > 0:
            raise MotionError(f"{path}: rate_hz must be > 0, got {rate_hz!r}")
        t = np.arange(len(table.data)) / float(rate_hz)
        if check_units:
            check_rate(t, where=str(path), how=f"rate_hz {rate_hz!r}",
                       fix="rate_hz is the recording's frames per second (e.g. --set rate_hz=100)")
    else:
        t = table.require(time_column, "the time column").copy()
        _check_time(table, t, time_column)
        if check_units:
            check_rate(t, where=f"{path}, column '{time_column}'", how=f"the time column '{time_column}' read as s",
                       fix="convert the column to s, or give the rate instead (--set rate_hz=<Hz>, which "
                           "replaces the time column)")
    valid = np.all(np.isfinite(P), axis=(1, 2))
    if len(landmarks) >= 2 and valid.any():
        valid = _check_spread(table, P, valid, landmarks, stems, outliers, report)
    return t, P, valid


def _rows_text(rows) -> str:
    rows = [int(r) + 1 for r in rows]
    head = ", ".join(map(str, rows[:5]))
    return head + (f", ... ({len(rows)} rows)" if len(rows) > 5 else "")


def _check_spread(table, P, valid, landmarks, stems, outliers, report) -> np.ndarray:
    from flycompile.motion.core import MotionError

    idx = np.flatnonzero(valid)
    Q = P[idx]
    med = np.median(Q, axis=1, keepdims=True)  # (V, 1, 3) the frame's median point
    dist = np.linalg.norm(Q - med, axis=2)  # (V, L)
    spread = dist.max(axis=1)  # (V,)
    collapsed = idx[spread <= COLLAPSED_MM]
    normal = spread[spread > COLLAPSED_MM]
    typical = float(np.median(normal)) if len(normal) else 0.0
    far = idx[spread > OUTLIER_FACTOR * typical] if typical > 0 else idx[:0]
    if len(collapsed) == len(idx):
        r = int(idx[0])
        raise MotionError(f"{table.where(r)}: every frame with keypoints ({len(idx)} of {len(P)}) has all "
                          f"{len(landmarks)} keypoints ({', '.join(landmarks)}) at one point, e.g. "
                          f"({', '.join(f'{x:.6g}' for x in P[r, 0])}) mm: nothing to fit (a placeholder or a "
                          "failed triangulation?). Check the keypoint columns (leg, keypoint_columns) and the file")
    if len(collapsed) and outliers == "error":
        r = int(collapsed[0])
        raise MotionError(f"{table.where(r)}: all {len(landmarks)} keypoints at one point "
                          f"({', '.join(f'{x:.6g}' for x in P[r, 0])}) mm, in row(s) {_rows_text(collapsed)}: "
                          "a placeholder or a failed triangulation. Blank (empty cells or nan) those rows' keypoint "
                          "cells: a frame with missing keypoints is invalid and bridged")
    if len(far) and outliers == "error":
        j = int(np.argmax(spread > OUTLIER_FACTOR * typical))
        r = int(idx[j])
        i = int(np.argmax(dist[j]))
        raise MotionError(
            f"{table.where(r)}, keypoint '{landmarks[i]}' (columns {stems[i]}_x/_y/_z): at "
            f"({', '.join(f'{x:.6g}' for x in P[r, i])}) mm, {dist[j, i]:.6g} mm from the frame's median keypoint, "
            f"where the keypoints of the median frame lie within {typical:.6g} mm of it (more than "
            f"{OUTLIER_FACTOR:g}× that is refused; a fly leg segment is < ~2 mm): a tracking outlier or a unit "
            f"mix-up, in row(s) {_rows_text(far)}. Blank (empty cells or nan) that keypoint's cells in those rows: "
            "a frame with a missing keypoint is invalid and bridged")
    bad = np.union1d(collapsed, far)
    if report is not None:
        report["collapsed_rows"] = [int(r) for r in collapsed]
        report["outlier_rows"] = [int(r) for r in far]
    if len(bad):
        valid = valid.copy()
        valid[bad] = False
    return valid


def default_landmark_order(model) -> list[str]:
    """The model's landmarks in chain order: by depth of their body in the tree, then spec order."""
    depth = {"ground": 0}
    for b in model.bodies:  # parents first
        depth[b.name] = depth[b.parent] + 1
    idx = {lm.name: i for i, lm in enumerate(model.landmarks)}
    return sorted(idx, key=lambda n: (depth[next(lm.body for lm in model.landmarks if lm.name == n)], idx[n]))
