"""Segmented quintic Bézier curves: construction and vectorised evaluation.

This module owns the numerical machinery behind the Millard et al. (2013)
muscle curves (J Biomech Eng 135(2):021005, Sec. 2.2 and Appendix):

* :func:`corner_control_points` builds the six control points of one quintic
  Bézier segment that joins two end points with prescribed slopes; the
  ``curviness`` parameter moves the inner control points along the tangent
  lines towards their intersection (Millard et al. 2013, Appendix, Fig. A1).
* :class:`SegmentedQuinticBezier` chains such segments into a C1 curve
  y(x), evaluated by inverting x(u) = x for the Bézier parameter u (Newton
  iteration from a tabulated initial guess) and then evaluating y(u); outside
  the curve's domain it extrapolates linearly with the end slopes (Millard et
  al. 2013, Sec. 2.2).

Everything is numpy-only and vectorised over arbitrary input shapes.
"""

from __future__ import annotations

import numpy as np

from flycompile.fixedorder import mul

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

_TABLE_KNOTS = 1024  # uniform x intervals per segment in the initial-guess table
_CHUNK = 16384  # points per vectorised pass
_NEWTON_ITERS = 8  # upper bound; 1-2 iterations reach round-off from the table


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
    if not (min(x0, x1) <= xc <= max(x0, x1)):
        raise ValueError("corner lies outside the segment's x range")
    # Inner points on each end's tangent line (so flat ends stay exactly flat).
    xa, ya = x0 + c * (xc - x0), y0 + c * (xc - x0) * dydx0
    xb, yb = x1 + c * (xc - x1), y1 + c * (xc - x1) * dydx1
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
        if np.any(np.diff(pts[:, 0, :], axis=1) < 0) or np.any(pts[:, 0, -1] <= pts[:, 0, 0]):
            raise ValueError("x control points must increase within each segment")
        if not np.allclose(pts[1:, :, 0], pts[:-1, :, -1], rtol=0.0, atol=1e-12):
            raise ValueError("segments must join end to start")
        self.control_points = pts
        # Power-basis coefficients per segment: (n_seg, 6) for x(u) and y(u).
        self._cx = mul(pts[:, 0, :], _BERNSTEIN_TO_POWER.T)  # fixed order: same bits on every CPU
        self._cy = mul(pts[:, 1, :], _BERNSTEIN_TO_POWER.T)
        self.x_start = pts[:, 0, 0].copy()
        self.x_min, self.x_max = float(pts[0, 0, 0]), float(pts[-1, 0, -1])
        self.y_min_end, self.y_max_end = float(pts[0, 1, 0]), float(pts[-1, 1, -1])
        # End slopes from the first/last control-point legs (Bézier tangents).
        self.dydx_left = _leg_slope(pts[0, :, 0], pts[0, :, 1])
        self.dydx_right = _leg_slope(pts[-1, :, 4], pts[-1, :, 5])
        # Coefficients laid out (6, n_seg) so gathers give contiguous arrays.
        self._cxt = np.ascontiguousarray(self._cx.T)
        self._cyt = np.ascontiguousarray(self._cy.T)
        self._dcxt = np.ascontiguousarray((self._cx[:, 1:] * np.arange(1, 6)).T)
        self._dcyt = np.ascontiguousarray((self._cy[:, 1:] * np.arange(1, 6)).T)
        # Per-segment tables of u at x knots spaced uniformly over the
        # segment: O(1) lookup of an accurate Newton initial guess.
        n_seg = len(pts)
        x_end = pts[:, 0, -1]
        self._inv_dx = _TABLE_KNOTS / (x_end - self.x_start)
        frac = np.linspace(0.0, 1.0, _TABLE_KNOTS + 1)
        knot_x = self.x_start[:, None] + frac[None, :] * (x_end - self.x_start)[:, None]
        knot_seg = np.repeat(np.arange(n_seg), _TABLE_KNOTS + 1)
        self._knot_u = self._bisect_u(knot_x.ravel(), knot_seg)
        self._x_tol = 256 * np.finfo(float).eps * max(1.0, abs(self.x_min), abs(self.x_max))

    @property
    def domain(self) -> tuple[float, float]:
        """x range covered by Bézier segments (linear extrapolation outside)."""
        return self.x_min, self.x_max

    def __call__(self, x) -> np.ndarray:
        """y(x), vectorised over any shape."""
        return self._evaluate(x, derivative=False)[0]

    def derivative(self, x) -> np.ndarray:
        """dy/dx at ``x`` (same shape as ``x``)."""
        return self._evaluate(x, derivative=True)[1]

    def evaluate(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Return (y, dy/dx) at ``x``, vectorised over any shape."""
        return self._evaluate(x, derivative=True)

    def _evaluate(self, x, derivative: bool):
        x = np.asarray(x, dtype=float)
        flat = x.ravel()
        # Linear extrapolation outside the Bézier domain (Millard 2013, Sec. 2.2).
        left = flat < self.x_min
        right = flat > self.x_max
        y = np.where(
            left,
            self.y_min_end + self.dydx_left * (flat - self.x_min),
            self.y_max_end + self.dydx_right * (flat - self.x_max),
        )
        dydx = np.where(left, self.dydx_left, self.dydx_right) if derivative else None
        inside = np.flatnonzero(~(left | right))
        # Chunks keep the temporaries cache-resident (about 2x faster).
        for start in range(0, inside.size, _CHUNK):
            idx = inside[start : start + _CHUNK]
            seg, u = self._solve_u(flat[idx])
            y[idx] = _poly(self._cyt, seg, u)
            if derivative:
                with np.errstate(divide="ignore", invalid="ignore"):
                    d = _poly(self._dcyt, seg, u) / _poly(self._dcxt, seg, u)
                # dx/du = 0 only at a degenerate (coincident) end control point.
                dydx[idx] = np.where(np.isfinite(d), d, 0.0)
        return y.reshape(x.shape), (dydx.reshape(x.shape) if derivative else None)

    def _solve_u(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Invert x(u) = x: table interpolation, then Newton on the quintic.

        x(u) is strictly increasing in each segment (the corner construction
        keeps the x control points ordered), so Newton from the tabulated
        guess converges quadratically; u is kept inside [0, 1].
        """
        seg = self._segment_of(x)
        t = (x - self.x_start[seg]) * self._inv_dx[seg]
        i = np.clip(t.astype(np.intp), 0, _TABLE_KNOTS - 1)
        t -= i
        i += seg * (_TABLE_KNOTS + 1)
        u0 = self._knot_u[i]
        u = np.clip(u0 + t * (self._knot_u[i + 1] - u0), 0.0, 1.0)
        cx = [self._cxt[k][seg] for k in range(6)]
        dcx = [self._dcxt[k][seg] for k in range(5)]
        for _ in range(_NEWTON_ITERS):
            f = _horner_list(cx, u) - x
            if np.max(np.abs(f)) <= self._x_tol:
                break
            with np.errstate(divide="ignore", invalid="ignore"):
                step = f / _horner_list(dcx, u)
            u = np.clip(u - np.where(np.isfinite(step), step, 0.0), 0.0, 1.0)
        return seg, u

    def _segment_of(self, x: np.ndarray) -> np.ndarray:
        """Index of the segment containing each x (clipped to the chain)."""
        return np.searchsorted(self.x_start[1:], x, side="right")

    def _bisect_u(self, x: np.ndarray, seg: np.ndarray) -> np.ndarray:
        """Robust (slow) inversion of x(u) = x by bisection, for the table."""
        lo, hi = np.zeros_like(x), np.ones_like(x)
        cx = [self._cxt[k][seg] for k in range(6)]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            above = _horner_list(cx, mid) > x
            hi = np.where(above, mid, hi)
            lo = np.where(above, lo, mid)
        return 0.5 * (lo + hi)


def _leg_slope(p_a: np.ndarray, p_b: np.ndarray) -> float:
    dx = p_b[0] - p_a[0]
    return float((p_b[1] - p_a[1]) / dx) if dx != 0 else 0.0


def _horner_list(c: list[np.ndarray], u: np.ndarray) -> np.ndarray:
    """Horner with per-point coefficient arrays c[k] (lowest order first)."""
    out = c[-1] * u
    out += c[-2]
    for ck in c[-3::-1]:
        out *= u
        out += ck
    return out


def _poly(coef_t: np.ndarray, seg: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Evaluate the polynomial of segment ``seg`` (coefficients (order, n_seg))."""
    return _horner_list([coef_t[k][seg] for k in range(coef_t.shape[0])], u)
