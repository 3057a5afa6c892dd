"""The core's muscle curves as a fast table, and the rigid-tendon tendon force evaluated with it (numpy only).

This module owns what the numpy actuation (:class:`flycompile.sim.actuation.CoreActuation`) and the
compiled step loop (:mod:`flycompile.sim.steploop`) share, so neither imports the other:

* :class:`CurveTable`: the three normalised curves of the reference core (f_L, f_PE, f_V; Millard et
  al. 2013, Sec. 2.2) as one piecewise-polynomial table on one number line z — f_L at z = l~,
  f_PE at z = ``FPE_SHIFT`` − l~, f_V at z = clip(v~, −1, 1) + ``FV_SHIFT`` — with an O(1) bucket
  lookup; :attr:`CurveTable.lookup` hands its arrays to a scalar evaluator.
* :class:`CoreForce`: the rigid-tendon Millard tendon force of :func:`flycompile.muscle.tendon_force`
  (Millard et al. 2013, Sec. 2.4) for whole arrays into preallocated buffers;
  :meth:`CoreForce.packed` gives its per-muscle constants in the compiled loop's layout.

Accuracy (measured): the table deviates from the core's Bézier curves by at most 1e-14 per piece; the
force from :func:`~flycompile.muscle.tendon_force` by 3e-14 F_max (tests/sim/test_actuation.py checks
< 1e-12).  May import: numpy and :mod:`flycompile.muscle`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flycompile.muscle.millard import DEFAULT_CURVES, MillardCurves, MuscleParams, minimum_fiber_length

__all__ = ["FPE_SHIFT", "FV_SHIFT", "CoreForce", "CurveTable", "TableLookup"]


class TableLookup(NamedTuple):
    """A :class:`CurveTable`'s arrays and bucket constants (see :attr:`CurveTable.lookup`)."""

    first: np.ndarray  # (buckets,) intp: the first piece of each bucket
    split: np.ndarray  # (buckets,) the break inside a bucket (inf: none)
    start: np.ndarray  # (pieces,) origin of each piece's polynomial variable t = z - start
    coef: np.ndarray  # (degree + 1, pieces) coefficients in t, lowest degree first
    inv_w: float  # 1 / bucket width
    off: float  # bucket index offset
    top: float  # last bucket index


# Where each curve's argument is looked up on the one number line z of the table (see CurveTable):
FPE_SHIFT = -2.2  # f_PE(l~) at z = -l~ - 2.2: zero for z in (-3.2, -2.2], its linear extension below -3.9
FV_SHIFT = -1.1  # f_V(v~) at z = clip(v~, -1, 1) - 1.1 in [-2.1, -0.1] (f_V is constant outside [-1, 1])
_GAP = -0.05  # start of f_L's zero piece below its domain (f_L at z = l~ >= 0)


class CurveTable:
    """The core's three normalised curves f_L, f_PE, f_V as one piecewise-polynomial table, built once.

    The three arguments are mapped to disjoint parts of one number line z (``FPE_SHIFT``,
    ``FV_SHIFT``; f_L at z = l~ >= 0), so a stacked (3, ...) argument is evaluated with one
    ``searchsorted``, one gather and one Horner pass on contiguous arrays.  Pieces: every Bézier
    segment join is a breakpoint (a curve is analytic inside a segment); pieces are bisected until the
    degree-``degree`` interpolant on Chebyshev nodes deviates from the core's own curve by at most
    ``tol`` at 2·(degree+1) test points per piece; beyond a curve's domain the pieces are its exact
    linear extensions (Millard et al. 2013, Sec. 2.2).  Each polynomial is written in t = z - start.
    """

    def __init__(self, curves: MillardCurves = DEFAULT_CURVES, *, degree: int = 5, tol: float = 1e-14,
                 min_width: float = 1e-6):
        afl, fpe, fv = curves.active_force_length, curves.fiber_force_length, curves.force_velocity
        ext = np.array([-1e3, 1e3])
        if (fv.domain != (-1.0, 1.0) or np.any(fv.derivative(ext) != 0) or np.any(afl.derivative(ext) != 0)
                or fpe.derivative(ext)[0] != 0 or afl.domain[0] <= 0 or fpe.domain[0] <= 0):
            raise ValueError("CurveTable expects f_V on [-1, 1] and f_L constant outside their domains, "
                             "f_PE constant below its domain, both length domains above 0")
        self.degree = d = degree
        d1 = d + 1
        nodes = 0.5 * (1.0 - np.cos(np.pi * (np.arange(d1) + 0.5) / d1))  # Chebyshev nodes on [0, 1]
        vander = nodes[:, None] ** np.arange(d1)[None, :]
        test = (np.arange(2 * d1) + 0.5) / (2 * d1)

        def fit(g, a, b):
            """Coefficients (d1, pieces) in t of the interpolants of g on [a, b], and their max errors."""
            h = b - a
            c = np.linalg.solve(vander, g(a[None, :] + nodes[:, None] * h[None, :]))
            c *= h[None, :] ** -np.arange(d1)[:, None]
            tt = test[:, None] * h[None, :]
            approx = np.zeros_like(tt)
            for k in range(d, -1, -1):
                approx = approx * tt + c[k][None, :]
            return c, np.max(np.abs(approx - g(a[None, :] + tt)), axis=0)

        def refine(g, joins):
            a, b = np.array(joins[:-1]), np.array(joins[1:])
            out_a, out_c = [], []
            while len(a):
                c, err = fit(g, a, b)
                good = (err <= tol) | (b - a <= min_width)
                out_a.append(a[good])
                out_c.append(c[:, good])
                m = 0.5 * (a[~good] + b[~good])
                a, b = np.concatenate([a[~good], m]), np.concatenate([m, b[~good]])
            a, c = np.concatenate(out_a), np.concatenate(out_c, axis=1)
            order = np.argsort(a, kind="stable")
            return a[order], c[:, order]

        def poly(*c):
            return np.array(list(c) + [0.0] * (d1 - len(c)))[:, None]

        def joins(curve, sign, shift):
            cp = curve.control_points
            xs = [float(x) for x in cp[:, 0, 0]] + [float(cp[-1, 0, -1])]
            return sorted(sign * x + shift for x in xs)

        pieces = []  # (lower end z, origin of t, coefficients (d1, k)), in increasing z

        def block(a, c, origin=None):
            pieces.append((np.atleast_1d(a), np.atleast_1d(a) if origin is None else np.atleast_1d(origin), c))

        # f_PE(l~) at z = -l~ + FPE_SHIFT: linear extension for l~ > its domain (z below), pieces, 0 below its domain
        zp = joins(fpe, -1.0, FPE_SHIFT)
        y_hi, k_hi = fpe.value_and_derivative(np.array(fpe.domain[1]))
        block(-np.inf, poly(float(y_hi), -float(k_hi)), origin=zp[0])
        block(*refine(lambda z: fpe(FPE_SHIFT - z), zp))
        block(zp[-1], poly(0.0))
        # f_V(v~) at z = clip(v~) + FV_SHIFT; f_V(1) from the upper end up to the gap
        zv = joins(fv, 1.0, FV_SHIFT)
        block(*refine(lambda z: fv(z - FV_SHIFT), zv))
        block(zv[-1], poly(float(fv(np.array(1.0)))))
        # f_L(l~) at z = l~ >= 0: 0 below its domain, pieces, its constant extension above
        block(_GAP, poly(float(afl(np.array(afl.domain[0])))))
        block(*refine(afl, joins(afl, 1.0, 0.0)))
        block(afl.domain[1], poly(float(afl(np.array(afl.domain[1])))))
        lower = np.concatenate([p[0] for p in pieces])
        if np.any(np.diff(lower) <= 0):
            raise AssertionError("CurveTable pieces out of order")
        self._start = np.concatenate([p[1] for p in pieces])
        self._coef = np.ascontiguousarray(np.concatenate([p[2] for p in pieces], axis=1))  # (d1, pieces)
        self.n_pieces = len(lower)
        # O(1) piece lookup: uniform buckets narrower than the narrowest piece, so a bucket holds at most
        # one break; piece = first[bucket] + (z >= split[bucket]).  (np.searchsorted costs ~35 ns per
        # element here, the buckets ~10.)  Buckets beyond both ends clip to the extension pieces.
        breaks = lower[1:]
        w = 0.99 * float(np.min(np.diff(breaks)))
        z0 = float(breaks[0]) - w
        n_b = int(math.ceil((float(breaks[-1]) - z0) / w)) + 1
        b_lo = z0 + w * np.arange(n_b)
        self._first = np.searchsorted(breaks, b_lo, side="right").astype(np.intp)
        nxt = np.minimum(self._first, len(breaks) - 1)
        inside = (breaks[nxt] > b_lo) & (breaks[nxt] < b_lo + w)
        self._split = np.where(inside, breaks[nxt], np.inf)
        self._inv_w, self._off, self._top = 1.0 / w, -z0 / w, float(n_b - 1)
        self.n_buckets = n_b

    @property
    def lookup(self) -> TableLookup:
        """The table's arrays and bucket constants, for a scalar evaluator (the compiled loop's ``curve``).

        Evaluating z: ``b = int(clip(z·inv_w + off, 0, top))``; piece ``i = first[b] + (z >= split[b])``;
        ``y = Σ_k coef[k, i] (z − start[i])^k`` by Horner from the highest degree, the order of :meth:`__call__`.
        """
        return TableLookup(self._first, self._split, self._start, self._coef, float(self._inv_w), float(self._off),
                           float(self._top))

    def buffers(self, shape) -> dict:
        """Work arrays and same-shape constants for a stacked argument of ``shape`` (3, ...)."""
        shape = tuple(shape)
        C = np.empty((self.degree + 1,) + shape)
        full = lambda v: np.full(shape, v)  # noqa: E731 (same-shape operands are the fastest numpy case)
        return {"t": np.empty(shape), "f": np.empty(shape), "ge": np.empty(shape, dtype=bool), "C": C,
                "rows": [C[k] for k in range(self.degree + 1)], "inv_w": full(self._inv_w),
                "off": full(self._off), "top": full(self._top), "zero": full(0.0)}

    def __call__(self, Z, Y, buf) -> np.ndarray:
        """Y = the curves at the table coordinates Z (any shape; usually (3, ...) = f_L, f_PE, f_V rows).

        Small temporaries (bucket and piece indices, 1-D gathers) are allocated: numpy's fancy
        indexing is ~10x faster than ``np.take(..., out=)`` on arrays this small (measured).
        """
        t, f, ge, rows = buf["t"], buf["f"], buf["ge"], buf["rows"]
        np.multiply(Z, buf["inv_w"], out=f)
        np.add(f, buf["off"], out=f)
        np.minimum(f, buf["top"], out=f)
        np.maximum(f, buf["zero"], out=f)
        b = f.astype(np.intp)  # truncation = floor for f >= 0
        np.greater_equal(Z, self._split[b], out=ge)
        idx = self._first[b]
        idx += ge  # second piece of a bucket that holds a break
        np.subtract(Z, self._start[idx], out=t)
        np.take(self._coef, idx, axis=1, out=buf["C"], mode="clip")
        np.multiply(rows[-1], t, out=Y)
        for c in rows[-2:0:-1]:
            np.add(Y, c, out=Y)
            np.multiply(Y, t, out=Y)
        np.add(Y, rows[0], out=Y)
        return Y

    def evaluate(self, x, which: str) -> np.ndarray:
        """One curve ('active_force_length', 'fiber_force_length' or 'force_velocity') at x (tests, plots)."""
        x = np.asarray(x, dtype=float)
        z = {"active_force_length": lambda: np.maximum(x, 0.0),  # both are 0 below l~ = 0.44
             "fiber_force_length": lambda: FPE_SHIFT - np.maximum(x, 0.0),
             "force_velocity": lambda: np.clip(x, -1.0, 1.0) + FV_SHIFT}[which]()
        return self(z, np.empty_like(z), self.buffers(z.shape))


class CoreForce:
    """Rigid-tendon Millard tendon force for arrays of shape ``shape`` (..., n_muscles), into preallocated buffers.

    Evaluates the equations of :func:`flycompile.muscle.tendon_force` (Millard et al. 2013, Sec. 2.4;
    the curves through :class:`CurveTable`):
    ``F = max(0, F_iso cos(alpha) (a f_L(l~) f_V(v~) + f_PE(l~) + beta v~))``, 0 while the fibre is
    held at its minimum length, with l~ = sqrt((L - l_ts)^2 + h^2)/l_opt, v~ = v cos(alpha)/(l_opt v_max).
    """

    def __init__(self, params: MuscleParams, shape, *, curves: MillardCurves = DEFAULT_CURVES,
                 table: CurveTable | None = None):
        self.shape = tuple(shape)
        p = params.broadcast()
        if p.shape[-1:] != self.shape[-1:]:
            raise ValueError(f"parameters for {p.shape[-1:]} muscles, arrays of shape {self.shape}")
        bc = lambda v: np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), self.shape))  # noqa: E731
        self.f_iso, self.l_ts = bc(p.max_isometric_force), bc(p.tendon_slack_length)
        self.inv_lopt = bc(1.0 / p.optimal_fiber_length)
        self.inv_vel = bc(1.0 / (p.optimal_fiber_length * p.max_contraction_velocity))
        self.beta = bc(p.fiber_damping)
        self.l_min = bc(minimum_fiber_length(p, curves))
        h = p.optimal_fiber_length * np.sin(p.pennation_angle_at_optimal)
        self.h2, self.h = bc(h * h), bc(h)
        self.pennated = bool(np.any(h > 0))
        self.table = table if table is not None else CurveTable(curves)
        e = lambda: np.empty(self.shape)  # noqa: E731
        self._Z, self._Y = np.empty((3,) + self.shape), np.empty((3,) + self.shape)
        self._buf = self.table.buffers(self._Z.shape)
        self._lm, self._vn, self._cos, self._tmp = e(), e(), e(), e()
        self._ok = np.empty(self.shape, dtype=bool)
        full = lambda v: np.full(self.shape, v)  # noqa: E731
        self._c = {"fpe": full(FPE_SHIFT), "fv": full(FV_SHIFT), "one": full(1.0), "mone": full(-1.0),
                   "zero": full(0.0)}

    def packed(self) -> np.ndarray:
        """The per-muscle constants as one contiguous (P, n, 8) array, P = the product of the leading dimensions.

        Columns, in this order (the compiled loop's layout, :func:`flycompile.sim.steploop.run_block`):
        f_iso, l_ts, 1/l_opt, 1/(l_opt v_max), beta, l_min, h², h.
        """
        P = 1 if len(self.shape) == 1 else int(np.prod(self.shape[:-1]))
        n = self.shape[-1]
        cols = [self.f_iso, self.l_ts, self.inv_lopt, self.inv_vel, self.beta, self.l_min, self.h2, self.h]
        return np.ascontiguousarray(np.stack([np.reshape(c, (P, n)) for c in cols], axis=-1))

    def __call__(self, length, velocity, activation, out) -> np.ndarray:
        """Tendon tension (units of max_isometric_force, uN) into ``out``; ``activation`` already in [a_min, 1]."""
        lm, vn, tmp, Z, Y = self._lm, self._vn, self._tmp, self._Z, self._Y
        np.subtract(length, self.l_ts, out=tmp)  # fibre length along the tendon (rigid tendon)
        if self.pennated:
            np.multiply(tmp, tmp, out=lm)
            np.add(lm, self.h2, out=lm)
            np.sqrt(lm, out=lm)  # fixed-width pennation: l_M = sqrt(h^2 + l_AT^2)
            np.maximum(lm, self.l_min, out=tmp)
            np.divide(self.h, tmp, out=tmp)  # sin(alpha) at the (clamped) fibre length
            np.multiply(tmp, tmp, out=tmp)
            np.subtract(1.0, tmp, out=tmp)
            np.sqrt(tmp, out=self._cos)
            np.multiply(velocity, self._cos, out=vn)  # v_M = v_MT cos(alpha)
            np.multiply(vn, self.inv_vel, out=vn)
        else:
            np.abs(tmp, out=lm)  # sqrt((L - l_ts)^2), as the core computes it for h = 0
            np.multiply(velocity, self.inv_vel, out=vn)
        np.greater_equal(lm, self.l_min, out=self._ok)  # not held at the minimum fibre length
        np.multiply(lm, self.inv_lopt, out=Z[0])  # f_L at l~
        c = self._c
        np.subtract(c["fpe"], Z[0], out=Z[1])  # f_PE at -l~ + shift
        np.minimum(vn, c["one"], out=Z[2])
        np.maximum(Z[2], c["mone"], out=Z[2])
        np.add(Z[2], c["fv"], out=Z[2])  # f_V at clip(v~) + shift
        self.table(Z, Y, self._buf)
        np.multiply(Y[0], Y[2], out=out)
        np.multiply(out, activation, out=out)
        np.multiply(vn, self.beta, out=tmp)
        np.add(tmp, Y[1], out=tmp)
        np.add(out, tmp, out=out)
        np.multiply(out, self.f_iso, out=out)
        if self.pennated:
            np.multiply(out, self._cos, out=out)  # tendon force = fibre force along the tendon
        np.multiply(out, self._ok, out=out)
        np.maximum(out, c["zero"], out=out)  # fibres cannot push
        return out
