"""Muscle-tendon length ranges over the joint-range box, computed by flycompile (not by MuJoCo).

Why: MuJoCo's simulation-based ``lengthrange`` computation (``mj_setLengthRange``,
``<compiler><lengthrange/>``) hangs (NaN, endless resets) or does not converge for a
fly leg in mm-g-s units (measured with mujoco 4.0.1), so the MJCF
backend writes an explicit ``lengthrange`` per muscle and switches MuJoCo's own
computation off.

Method (per muscle; only the DoFs the muscle spans are varied, the rest cannot change
its length; a DoF that is not clamped is sampled over its declared range too):

1. *Spanned DoFs*: the DoFs of every joint on the tree paths from the bodies carrying
   the muscle's path points up to their lowest common ancestor.
2. *Global sampling* of the box ``[q_min, q_max]^k`` of those k DoFs, vectorised numpy
   forward kinematics (independent of flycompile.kinematics' per-pose loop, but the same
   composition ``parent · parent_frame · R(a1,q1)·R(a2,q2)·R(a3,q3) · child_frame⁻¹``; products
   by ``flycompile.kinematics.mul``/``apply``, summed in a fixed order, not by the CPU's BLAS kernel):
   all 2^k corners (path lengths of straight segments are often extremal at corners),
   the box centre and face centres, and a Halton sequence of ``samples``
   points (a Halton sequence: deterministic).
3. *Local refinement*: from the ``starts`` best samples for the minimum and for the
   maximum, a shrinking random-box search clipped to the joint ranges (``_zoom``; all
   starts of a muscle in one vectorised batch per iteration).  The extreme over all
   samples and refined optima is kept.
4. *Safety margin*: the interval is widened by ``margin`` (relative to the length,
   default 1e-9) so that lengths evaluated by MuJoCo's own kinematics (which differ
   from numpy's by rounding, ~1e-15 relative) always lie inside it.

Accuracy: every reported extreme is a length actually attained at a pose inside the box
(an inner bound), widened by the margin; it is the global extreme whenever that lies in the
basin of one of the refined starts.  Measured (scipy 1.17) on the foreleg built from
the published .osim (15 muscles, 1–3 DoFs each) and on specs/tiny/two_link.yaml: the default
search (1024 Halton points, 3 starts, 12 zoom iterations) agrees with 4096 Sobol + 4 L-BFGS-B
starts to < 1e-15 relative (benchmarks/bench_compile.py prints the check), every one of
10^6 uniform random poses per muscle lies inside the range, and the refinement tightens the
range by up to 1 % of its span over the best sample alone (interior extremes are common).  tests/backends/test_backend_mjcf.py checks 2000 MuJoCo tendon lengths per model against it.

Physically the MJCF muscle does *not* depend on how tight the range is: the backend
derives MuJoCo's ``range`` from the same ``lengthrange`` so that MuJoCo's optimal length
L0 equals the optimal fibre length exactly (see ``writer.native_muscle_params``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.fixedorder import apply, mul, norm
from flycompile.model import GROUND

_FD_STEP = 1e-6  # rad; central differences, truncation ~ h^2 * L''' ~ 1e-13 mm


@dataclass(frozen=True)
class LengthRange:
    """Shortest and longest path length (mm) of one muscle over its spanned joint ranges, and where they occur."""

    muscle: str
    min: float
    max: float
    dofs: tuple[str, ...]  # the DoFs the muscle spans, model order
    q_min: tuple[float, ...]  # values of `dofs` at the shortest length
    q_max: tuple[float, ...]  # values of `dofs` at the longest length


# ----------------------------------------------------------------------------- vectorised kinematics


def _rot_batch(axis, angles: np.ndarray) -> np.ndarray:
    """Rodrigues rotation matrices (N, 3, 3) about one fixed unit axis for N angles."""
    x, y, z = np.asarray(axis, dtype=float) / norm(axis)
    c, s = np.cos(angles), np.sin(angles)
    C = 1.0 - c
    R = np.empty(angles.shape + (3, 3))
    R[..., 0, 0] = c + x * x * C
    R[..., 0, 1] = x * y * C - z * s
    R[..., 0, 2] = x * z * C + y * s
    R[..., 1, 0] = y * x * C + z * s
    R[..., 1, 1] = c + y * y * C
    R[..., 1, 2] = y * z * C - x * s
    R[..., 2, 0] = z * x * C - y * s
    R[..., 2, 1] = z * y * C + x * s
    R[..., 2, 2] = c + z * z * C
    return R


class _Chain:
    """The sub-tree a muscle's path points live on, with vectorised forward kinematics relative to its root."""

    def __init__(self, model, muscle):
        bodies = {p.body for p in muscle.path}
        ancestors = {b: self._ancestors(model, b) for b in bodies}  # body, parent, ..., ground
        common = set.intersection(*(set(a) for a in ancestors.values()))
        # lowest common ancestor: the first ancestor of any body that all share
        root = next(a for a in next(iter(ancestors.values())) if a in common)
        needed: set[str] = set()
        for a in ancestors.values():
            for b in a:
                if b == root:
                    break
                needed.add(b)
        self.root = root
        self.joints = [j for j in model.joints if j.child in needed]  # model order = parents first
        self.dof_names = tuple(d.name for j in self.joints for d in j.dofs)
        index = {n: i for i, n in enumerate(model.dof_names)}
        self.dof_index = np.array([index[n] for n in self.dof_names], dtype=int)
        self.path = muscle.path

    @staticmethod
    def _ancestors(model, body: str) -> list[str]:
        out = [body]
        while out[-1] != GROUND:
            out.append(model.joint_of(out[-1]).parent)
        return out

    def lengths(self, q: np.ndarray) -> np.ndarray:
        """Path lengths (N,) for spanned-DoF values q (N, k)."""
        q = np.atleast_2d(q)
        n = q.shape[0]
        R = {self.root: np.broadcast_to(np.eye(3), (n, 3, 3))}
        t = {self.root: np.zeros((n, 3))}
        k = 0
        for j in self.joints:
            Rp, tp = R[j.parent], t[j.parent]
            Pf = j.parent_frame.matrix()
            Rc = j.child_frame.matrix()
            # frame after the parent offset: parent · parent_frame
            Rj = mul(Rp, Pf)
            tj = tp + apply(Rp, np.asarray(j.parent_frame.translation, dtype=float))
            for d in j.dofs:  # successive body-fixed rotations (OpenSim CustomJoint)
                Rj = mul(Rj, _rot_batch(d.axis, q[:, k]))
                k += 1
            # · child_frame⁻¹ = (Rc^T, -Rc^T tc)
            Rchild = mul(Rj, Rc.T)
            t[j.child] = tj - apply(Rchild, np.asarray(j.child_frame.translation, dtype=float))
            R[j.child] = Rchild
        pts = np.stack([t[p.body] + apply(R[p.body], np.asarray(p.pos, dtype=float)) for p in self.path], axis=1)
        return np.sum(np.linalg.norm(np.diff(pts, axis=1), axis=2), axis=1)


# ----------------------------------------------------------------------------- the search


_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37)


def _halton(n: int, k: int) -> np.ndarray:
    """First n points of the k-dimensional Halton sequence (radical inverses in the first k primes).

    A deterministic low-discrepancy cover in pure numpy: importing scipy.stats for its Sobol
    generator alone costs about a second, more than the whole search.
    """
    i = np.arange(1, n + 1)
    out = np.empty((n, k))
    for d in range(k):
        b = _PRIMES[d]
        f, x, j = 1.0, np.zeros(n), i.copy()
        while np.any(j > 0):
            f /= b
            x += f * (j % b)
            j //= b
        out[:, d] = x
    return out


def _candidates(lo: np.ndarray, hi: np.ndarray, samples: int, seed: int) -> np.ndarray:
    """Corners, centre, face centres and a Halton cover of the box [lo, hi] (k dims)."""
    k = lo.size
    corners = np.array(np.meshgrid(*[[0.0, 1.0]] * k, indexing="ij")).reshape(k, -1).T
    centre = np.full((1, k), 0.5)
    faces = np.repeat(centre, 2 * k, axis=0)
    for i in range(k):
        faces[2 * i, i], faces[2 * i + 1, i] = 0.0, 1.0
    sobol = _halton(samples, k)
    u = np.vstack([corners, centre, faces, sobol])
    return lo + u * (hi - lo)


def _zoom(chain: _Chain, starts: np.ndarray, lo: np.ndarray, hi: np.ndarray, signs: np.ndarray,
          rng: np.random.Generator, *, iters: int, n: int, shrink: float):
    """Shrinking random-box search from each start, all starts in one vectorised batch per iteration.

    Around each incumbent a box of half-width w (a quarter of the range at first, times `shrink`
    per iteration) is sampled and *clipped* to the joint ranges, so points land exactly on faces
    and corners where bound-constrained extremes live.  After `iters` iterations w is
    0.25·shrink^iters of the range (8e-7 for the defaults): interior extremes are then exact to
    O(w²) and face extremes are reached exactly.  (L-BFGS-B did the same job 10x slower here,
    dominated by per-call overhead at this problem size.)
    """
    s, k = starts.shape
    xb = starts.copy()
    lb = signs * chain.lengths(xb)
    w = 0.25 * (hi - lo)
    for _ in range(iters):
        X = np.clip(xb[:, None, :] + (2 * rng.random((s, n, k)) - 1) * w, lo, hi)
        L = signs[:, None] * chain.lengths(X.reshape(-1, k)).reshape(s, n)
        i = np.argmin(L, axis=1)
        better = L[np.arange(s), i] < lb
        xb[better] = X[better, i[better]]
        lb[better] = L[better, i[better]]
        w = w * shrink
    return xb, signs * lb


SAMPLES, STARTS, SEED = 1024, 3, 0  # the search's defaults (the backend's lengthrange_* options)


def muscle_length_range(model, muscle, *, samples: int = SAMPLES, starts: int = STARTS, seed: int = SEED,
                        margin: float = 1e-9, iters: int = 12, zoom_samples: int = 64,
                        shrink: float = 0.3) -> LengthRange:
    """Length range (mm) of one muscle over the box of the joint ranges it spans (see the module docstring)."""
    chain = _Chain(model, muscle)
    if not chain.dof_names:
        raise FlycompileError(
            f"muscle '{muscle.name}' spans no degree of freedom (its path points are on bodies "
            f"{sorted({p.body for p in muscle.path})}, rigidly connected): its length is constant, and a "
            "MuJoCo muscle needs a length range; attach a path point across a joint")
    rng = model.q_range()[chain.dof_index]
    lo, hi = rng[:, 0].copy(), rng[:, 1].copy()
    X = _candidates(lo, hi, samples, seed)
    L = chain.lengths(X)
    lo_idx = np.argsort(L, kind="stable")[:starts]
    hi_idx = np.argsort(-L, kind="stable")[:starts]
    signs = np.concatenate([np.ones(len(lo_idx)), -np.ones(len(hi_idx))])
    xs, ls = _zoom(chain, X[np.concatenate([lo_idx, hi_idx])], lo, hi, signs, np.random.default_rng(seed),
                   iters=iters, n=zoom_samples, shrink=shrink)
    nlo = len(lo_idx)
    imin = int(np.argmin(ls[:nlo]))
    imax = nlo + int(np.argmax(ls[nlo:]))
    lmin, lmax = float(min(ls[imin], L.min())), float(max(ls[imax], L.max()))
    xmin, xmax = xs[imin], xs[imax]
    lmin -= margin * abs(lmin)
    lmax += margin * abs(lmax)
    return LengthRange(muscle=muscle.name, min=lmin, max=lmax, dofs=chain.dof_names,
                       q_min=tuple(float(v) for v in xmin), q_max=tuple(float(v) for v in xmax))


def length_ranges(model, **kwargs) -> dict[str, LengthRange]:
    """Length range of every muscle of the model, in model order (keyword arguments as muscle_length_range)."""
    return {m.name: muscle_length_range(model, m, **kwargs) for m in model.muscles}


def spanned_dofs(model, muscle) -> tuple[str, ...]:
    """The DoFs whose motion can change the muscle's length (joints between its path-point bodies)."""
    return _Chain(model, muscle).dof_names
