"""Segmented quintic Bézier curves: construction and vectorised evaluation.

This module owns the numerical machinery behind the Millard et al. (2013)
muscle curves (J Biomech Eng 135(2):021005, Sec. 2.2 and Appendix):

* :func:`corner_control_points` builds the six control points of one quintic
  Bézier segment that joins two end points with prescribed slopes; the
  ``curviness`` parameter moves the inner control points along the tangent
  lines towards their intersection (Millard et al. 2013, Appendix, Fig. A1).
* :class:`SegmentedQuinticBezier` chains such segments into a C1 curve
  y(x), evaluated by inverting x(u) = x for the Bézier parameter u (safeguarded
  Newton iteration) and then evaluating y(u); outside the curve's domain it
  extrapolates linearly with the end slopes (Millard et al. 2013, Sec. 2.2).

Everything is numpy-only and vectorised over arbitrary input shapes.
"""

from __future__ import annotations

import numpy as np

__all__ = ["scale_curviness", "corner_control_points", "SegmentedQuinticBezier"]

# Bernstein -> power basis for a quintic: p(u) = sum_k c_k u^k, c = M @ P.
_BERNSTEIN_TO_POWER = np.array(
    [
        [1, 0, 0, 0, 0, 0],
        [-5, 5, 0, 0, 0, 0],
        [10, -20, 10, 0, 0, 0],
        [-10, 30, -30, 10, 0, 0],
        [5, -20, 30, -20, 5, 0],
        [-1, 5, -10, 10, -5, 1],
    ],
    dtype=float,
)

_TABLE_SAMPLES = 33  # samples of x(u) per segment used for the initial guess
_NEWTON_ITERS = 5  # quadratic convergence from a 1/32 bracket: ~1e-16 after 4


def scale_curviness(curviness: float) -> float:
    """Map user curviness in [0, 1] to the tangent fraction in [0.1, 0.9]."""
    if not 0.0 <= curviness <= 1.0:
        raise ValueError(f"curviness must lie in [0, 1], got {curviness}")
    return 0.1 + 0.8 * curviness


def corner_control_points(
    x0: float, y0: float, dydx0: float, x1: float, y1: float, dydx1: float, c: float
) -> np.ndarray:
    """Control points (2, 6) of a quintic Bézier from (x0, y0) to (x1, y1).

    The tangent lines through both end points intersect at the "corner"
    (xc, yc).  Control points 1 = 2 lie a fraction ``c`` (already scaled, see
    :func:`scale_curviness`) of the way from point 0 towards the corner and
    control points 3 = 4 the same fraction from point 5 towards it, so the
    segment leaves and arrives with the prescribed slopes and zero curvature
    at both ends (Millard et al. 2013, Appendix).
    """
    if abs(dydx0 - dydx1) < np.sqrt(np.finfo(float).eps):
        raise ValueError("end slopes are (nearly) parallel: corner undefined")
    xc = (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1)
    yc = (xc - x1) * dydx1 + y1
    if not (min(x0, x1) <= xc <= max(x0, x1)):
        raise ValueError("corner lies outside the segment's x range")
    xa, ya = x0 + c * (xc - x0), y0 + c * (yc - y0)
    xb, yb = x1 + c * (xc - x1), y1 + c * (yc - y1)
    return np.array([[x0, xa, xa, xb, xb, x1], [y0, ya, ya, yb, yb, y1]], dtype=float)


class SegmentedQuinticBezier:
    """A C1 curve y(x) made of quintic Bézier segments, linear outside.

    Parameters
    ----------
    control_points:
        Sequence of (2, 6) arrays (x row, y row), one per segment, ordered in
        x with each segment starting where the previous one ended.
    """

    def __init__(self, control_points) -> None:
        pts = np.asarray(control_points, dtype=float)
        if pts.ndim != 3 or pts.shape[1:] != (2, 6):
            raise ValueError("control_points must have shape (n_segments, 2, 6)")
        if np.any(np.diff(pts[:, 0, :], axis=1) < 0):
            raise ValueError("x control points must be non-decreasing in each segment")
        self.control_points = pts
        # Power-basis coefficients per segment: (n_seg, 6) for x(u) and y(u).
        self._cx = pts[:, 0, :] @ _BERNSTEIN_TO_POWER.T
        self._cy = pts[:, 1, :] @ _BERNSTEIN_TO_POWER.T
        self.x_start = pts[:, 0, 0].copy()
        self.x_min, self.x_max = float(pts[0, 0, 0]), float(pts[-1, 0, -1])
        self.y_min_end, self.y_max_end = float(pts[0, 1, 0]), float(pts[-1, 1, -1])
        # End slopes from the first/last control-point legs (Bézier tangents).
        self.dydx_left = _leg_slope(pts[0, :, 0], pts[0, :, 1])
        self.dydx_right = _leg_slope(pts[-1, :, 4], pts[-1, :, 5])
        # Monotone table of x(u) over the whole chain for the initial bracket.
        u = np.linspace(0.0, 1.0, _TABLE_SAMPLES)
        xs = np.stack([_horner(self._cx[k], u) for k in range(len(pts))])
        self._table_x = xs.ravel()
        self._table_seg = np.repeat(np.arange(len(pts)), _TABLE_SAMPLES)
        self._table_u = np.tile(u, len(pts))

    @property
    def domain(self) -> tuple[float, float]:
        """x range covered by Bézier segments (linear extrapolation outside)."""
        return self.x_min, self.x_max

    def __call__(self, x) -> np.ndarray:
        return self.evaluate(x)[0]

    def derivative(self, x) -> np.ndarray:
        """dy/dx at ``x`` (same shape as ``x``)."""
        return self.evaluate(x)[1]

    def evaluate(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Return (y, dy/dx) at ``x``, vectorised over any shape."""
        x = np.asarray(x, dtype=float)
        flat = x.ravel()
        y = np.empty_like(flat)
        dydx = np.empty_like(flat)
        left = flat < self.x_min
        right = flat > self.x_max
        inside = ~(left | right)
        # Linear extrapolation outside the Bézier domain (Millard 2013, Sec. 2.2).
        y[left] = self.y_min_end + self.dydx_left * (flat[left] - self.x_min)
        dydx[left] = self.dydx_left
        y[right] = self.y_max_end + self.dydx_right * (flat[right] - self.x_max)
        dydx[right] = self.dydx_right
        if inside.any():
            xi = flat[inside]
            seg, u = self._solve_u(xi)
            cx, cy = self._cx[seg], self._cy[seg]
            y[inside] = _horner_rows(cy, u)
            dxdu = _horner_rows_deriv(cx, u)
            dydu = _horner_rows_deriv(cy, u)
            with np.errstate(divide="ignore", invalid="ignore"):
                d = dydu / dxdu
            # Degenerate dx/du = 0 only at a coincident end control point.
            dydx[inside] = np.where(np.isfinite(d), d, 0.0)
        return y.reshape(x.shape), dydx.reshape(x.shape)

    def _solve_u(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Invert x(u) = x: bracket from the table, then safeguarded Newton."""
        tx = self._table_x
        hi_idx = np.clip(np.searchsorted(tx, x, side="right"), 1, len(tx) - 1)
        lo_idx = hi_idx - 1
        # The bracket must lie within one segment; at a segment junction the
        # table repeats x, so move the lower end onto the upper's segment.
        seg = self._table_seg[hi_idx]
        same = self._table_seg[lo_idx] == seg
        lo = np.where(same, self._table_u[lo_idx], 0.0)
        hi = self._table_u[hi_idx]
        cx = self._cx[seg]
        x_lo = np.where(same, tx[lo_idx], self.x_start[seg])
        x_hi = tx[hi_idx]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = lo + (hi - lo) * np.clip((x - x_lo) / (x_hi - x_lo), 0.0, 1.0)
        u = np.where(np.isfinite(u), u, lo)
        for _ in range(_NEWTON_ITERS):
            f = _horner_rows(cx, u) - x
            # Shrink the bracket (x(u) is non-decreasing within a segment).
            pos = f > 0
            hi = np.where(pos, u, hi)
            lo = np.where(pos, lo, u)
            df = _horner_rows_deriv(cx, u)
            with np.errstate(divide="ignore", invalid="ignore"):
                step = u - f / df
            bad = ~np.isfinite(step) | (step < lo) | (step > hi)
            u = np.where(bad, 0.5 * (lo + hi), step)
        return seg, u


def _leg_slope(p_a: np.ndarray, p_b: np.ndarray) -> float:
    dx = p_b[0] - p_a[0]
    return float((p_b[1] - p_a[1]) / dx) if dx != 0 else 0.0


def _horner(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    out = np.full_like(u, c[5])
    for k in range(4, -1, -1):
        out = out * u + c[k]
    return out


def _horner_rows(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Evaluate polynomial k with coefficients c[k] at u[k] (row-wise)."""
    out = c[:, 5].copy()
    for k in range(4, -1, -1):
        out *= u
        out += c[:, k]
    return out


def _horner_rows_deriv(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    out = 5.0 * c[:, 5]
    for k in range(4, 0, -1):
        out = out * u + k * c[:, k]
    return out
