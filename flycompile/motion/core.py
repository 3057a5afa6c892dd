"""Reference motions: the `Motion` data class (time, angles, velocities, accelerations, good-sample mask,
provenance), its error type, and resampling with smooth derivatives (quintic, cubic or PCHIP splines through
the good samples; smoothing splines or Savitzky–Golay derivatives).  The file formats, the loader and the
writer are :mod:`flycompile.motion.formats`, whose docstring gives the reasons for these choices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from flycompile.errors import FlycompileError, suggest

FORMAT = "flycompile-motion/1"
SIDECAR_SUFFIX = ".motion.yaml"
SIDECAR_KEYS = ("columns", "angle_unit", "time_column", "rate_hz", "mask_column", "velocity_columns",
                "acceleration_columns", "nan", "missing", "check_units", "provenance")
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
DERIVATIVES = ("spline", "savgol")
INTERPOLANTS = ("quintic", "cubic", "pchip")


class MotionError(FlycompileError):
    """A reference-motion file or its column mapping is invalid (names file, row and column)."""


class ExtraDofs(MotionError):
    """A motion's leg has DoFs, away from 0, that the model does not have (:meth:`Motion.for_leg`)."""


#: unit plausibility of recorded data (``check_units``): angles beyond ±2π or spanning more than 2π on a DoF
#: are degrees read as radians; a median time step above 1 s (< 1 Hz) or below 10 µs (> 100 kHz) is a time
#: column in ms (or µs) read as s, or a rate given in the wrong unit
MAX_ANGLE_RAD = 2 * math.pi
MIN_RATE_HZ = 1.0
MAX_RATE_HZ = 1e5
#: rad: a motion column of a DoF the model lacks, for the leg being read, may be this far from 0 everywhere (a DoF
#: held at 0, e.g. NeuroMechFly's absent CTr yaw written as 0); beyond it the column describes another pose
HELD_TOL_RAD = 1e-3


def nonfinite_word(x) -> str:
    """'NaN', 'inf' or '-inf': what a non-finite value is, named as it is (inf is not NaN)."""
    x = float(x)
    if math.isnan(x):
        return "NaN"
    return "inf" if x > 0 else "-inf"


def nonfinite_counts(a) -> str:
    """'2 NaN', '1 inf', '2 NaN, 1 -inf', ... of the non-finite values in `a`."""
    a = np.asarray(a, dtype=float)
    parts = [(int(np.isnan(a).sum()), "NaN"), (int(np.isposinf(a).sum()), "inf"), (int(np.isneginf(a).sum()), "-inf")]
    return ", ".join(f"{n} {w}" for n, w in parts if n)


# ----------------------------------------------------------------------------- the data class


def _frozen(a, dtype=float) -> np.ndarray:
    a = np.array(a, dtype=dtype)  # a private copy
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Motion:
    """A reference motion in a Model's DoF order.

    t: (T,) s, strictly increasing.  q, qd, qdd: (T, n_dof) rad, rad/s, rad/s².
    mask: (T,) bool, **True where the sample is good** (``~mask`` are the bad samples).
    dof_names: the DoF of each column.  source: where it came from (file or procedure).
    provenance: free-form, JSON-serialisable notes (mapping, resampling, masking counts).
    Arrays are read-only copies.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    mask: np.ndarray
    dof_names: tuple[str, ...]
    source: str = ""
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        t = _frozen(self.t)
        n = len(self.dof_names)
        if t.ndim != 1 or len(t) == 0:
            raise MotionError(f"Motion: t must be a non-empty 1-D array, got shape {t.shape}")
        T = len(t)
        if T > 1 and not np.all(np.diff(t) > 0):
            i = int(np.argmax(~(np.diff(t) > 0))) + 1
            raise MotionError(f"Motion: time is not strictly increasing at sample {i} ({t[i - 1]!r} then {t[i]!r} s)")
        if len(set(self.dof_names)) != n:
            raise MotionError(f"Motion: duplicate DoF names in {list(self.dof_names)}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "dof_names", tuple(str(x) for x in self.dof_names))
        for name in ("q", "qd", "qdd"):
            a = _frozen(getattr(self, name))
            if a.shape != (T, n):
                raise MotionError(f"Motion: {name} must have shape (T, n_dof) = {(T, n)}, got {a.shape}")
            object.__setattr__(self, name, a)
        m = _frozen(self.mask, dtype=bool)
        if m.shape != (T,):
            raise MotionError(f"Motion: mask must have shape ({T},), got {m.shape}")
        object.__setattr__(self, "mask", m)
        object.__setattr__(self, "provenance", dict(self.provenance))

    @property
    def n_frames(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def rate_hz(self) -> Optional[float]:
        """The sampling rate if the samples are uniform (to 1e-9 relative), else None."""
        if len(self.t) < 2:
            return None
        dt = np.diff(self.t)
        if np.max(np.abs(dt - dt.mean())) > 1e-9 * dt.mean() + 1e-12:
            return None
        return float(1.0 / dt.mean())

    @property
    def bad(self) -> np.ndarray:
        return ~self.mask

    def column(self, dof: str) -> np.ndarray:
        """q of one DoF (rad)."""
        if dof not in self.dof_names:
            raise MotionError(suggest(dof, self.dof_names, "DoF"))
        return self.q[:, self.dof_names.index(dof)]

    def for_leg(self, dof_names: Sequence[str], *, src: Optional[str] = None, dst: Optional[str] = None,
                what: str = "") -> "Motion":
        """This motion's columns of the DoFs `dof_names` (a one-leg model's), in that order: with `src` and `dst`, the
        motion's DoF names with the leg prefix `src` read as `dst` (e.g. the right middle leg's columns ``joint_RM*``
        as ``joint_LM*``: a mirrored right leg at the angles q is the mirror image of its left leg at q, so its
        angles drive the left leg's model as they are); `dst` alone (or equal to `src`): that leg's own columns.  The other columns (other legs) are left out; the mask is
        kept (a multi-leg motion's mask may also flag the other legs' bad samples)."""
        names = list(self.dof_names)
        if src and not any(src in n for n in names):  # a leg the motion does not have (a typo): never a silent no-op
            raise MotionError(f"{what or self.source}: the motion has no leg {src!r} (no DoF name contains it); its "
                              f"DoFs: {', '.join(self.dof_names)}")
        renaming = bool(src and dst and src != dst)
        if renaming:  # only `src`'s columns: the motion may also have `dst`'s own
            names = [n.replace(src, dst, 1) if src in n else None for n in names]
        absent = [d for d in dof_names if d not in names]
        if absent:
            how = f" with the leg {src!r} read as {dst!r}" if renaming else ""
            hint = f" (to read {src!r} as another leg, name that leg: the window's `leg`)" if renaming else ""
            raise MotionError(f"{what or self.source}: the motion{how} has no data for DoF(s) {', '.join(absent)}"
                              f"{hint}; its DoFs: {', '.join(self.dof_names)}")
        leg = dst or src
        if leg:  # the leg's own columns of DoFs the model does not have: a pose the model cannot take, if they move
            extra = [i for i, n in enumerate(names) if n is not None and leg in n and n not in dof_names
                     and np.nanmax(np.abs(self.q[:, i]), initial=0.0) > HELD_TOL_RAD]
            if extra:
                span = ", ".join(f"{self.dof_names[i]} ({np.degrees(np.nanmin(self.q[:, i])):.1f}.."
                                 f"{np.degrees(np.nanmax(self.q[:, i])):.1f} deg)" for i in extra)
                raise ExtraDofs(
                    f"{what or self.source}: the motion's leg {leg!r} has DoFs this model does not have, away from 0: "
                    f"{span}. The other angles are of a pose with those DoFs, which this model cannot take (e.g. a "
                    "motion made for a 3-DoF coxa-trochanter on a leg with a 1-DoF one): solve the motion again on "
                    "this model (the ik experiment, or scripts/make_sixleg_motion.py for the bundled walking), or map "
                    "the columns yourself with the replay's `columns` setting")
        order = [names.index(d) for d in dof_names]
        how = ({"renamed": {"from": src, "to": dst}} if renaming else
               {"selected_leg": dst} if dst else {"selected_dofs": len(order)})
        return Motion(t=self.t, q=self.q[:, order], qd=self.qd[:, order], qdd=self.qdd[:, order], mask=self.mask,
                      dof_names=tuple(dof_names), source=self.source, provenance={**self.provenance, **how})

    def resample(self, rate_hz: float, **kwargs) -> "Motion":
        """This motion on a uniform grid at `rate_hz` (see :func:`smooth_motion` for the options)."""
        return smooth_motion(self.t, self.q, dof_names=self.dof_names, mask=self.mask, resample_hz=rate_hz,
                             source=self.source, provenance=self.provenance, **kwargs)


# ----------------------------------------------------------------------------- resampling and derivatives


def _uniform_grid(t0: float, t1: float, rate_hz: float) -> np.ndarray:
    n = int(math.floor((t1 - t0) * rate_hz + 1e-9)) + 1
    return t0 + np.arange(n) / rate_hz


def _spline(t, y, k_max: int, smoothing: Optional[float], kind: str = "quintic"):
    """A spline per column of y (T × n); returns a callable f(t, nu) -> (len(t), n)."""
    from scipy.interpolate import PchipInterpolator, UnivariateSpline, make_interp_spline

    n = len(t)
    if kind == "pchip":
        p = PchipInterpolator(t, y, axis=0, extrapolate=True)
        return lambda tt, nu=0: p(tt, nu)
    k = min(k_max, n - 1)
    if k % 2 == 0:  # odd degrees keep the not-a-knot conditions symmetric
        k -= 1
    if k < 1:
        return lambda tt, nu=0: np.repeat(y[:1] if nu == 0 else np.zeros_like(y[:1]), len(tt), axis=0)
    if smoothing is None or smoothing == 0:
        s = make_interp_spline(t, y, k=k, axis=0)
        return lambda tt, nu=0: s(tt, nu)
    cols = [UnivariateSpline(t, y[:, j], k=k, s=n * smoothing ** 2) for j in range(y.shape[1])]
    return lambda tt, nu=0: np.stack([c(tt, nu) for c in cols], axis=1)


def _resample_mask(t, mask, t_out) -> np.ndarray:
    """Bad if either original sample around an output time is bad (an exact hit uses that sample only)."""
    if mask.all():
        return np.ones(len(t_out), dtype=bool)
    i = np.clip(np.searchsorted(t, t_out, side="right") - 1, 0, len(t) - 1)
    j = np.minimum(i + 1, len(t) - 1)
    dt = np.diff(t).min() if len(t) > 1 else 1.0
    exact = np.abs(t_out - t[i]) <= 1e-9 * dt
    return np.where(exact, mask[i], mask[i] & mask[j])


def smooth_motion(t, q, *, dof_names: Sequence[str], mask=None, resample_hz: Optional[float] = None,
                  derivative: str = "spline", smoothing: Optional[float] = None, savgol_window: int = 11,
                  interpolant: str = "quintic", fit_bad: bool = False, source: str = "",
                  provenance: Optional[dict] = None) -> Motion:
    """A Motion from samples q(t) (rad): spline fit through the good samples, optional resampling, qd and qdd.

    `interpolant`: "quintic" (default: C⁴, exact for degree-5 polynomials), "cubic" (C²) or
    "pchip" (shape-preserving piecewise cubic Hermite, Fritsch & Carlson 1980: never leaves the
    range of neighbouring samples, so resampled angles stay within the joint bounds when the
    samples do; C¹ only, qdd jumps at the samples).  `smoothing` needs quintic or cubic.
    `fit_bad`: False (default): bad samples are left out of the fit and bridged; True: the fit goes
    through every finite sample and bad ones are only flagged (e.g. IK frames that are valid poses).
    `derivative`: "spline" (analytic derivatives of the quintic spline; default) or "savgol"
    (Savitzky–Golay, polyorder 3, `savgol_window` samples of the output grid, which must be
    uniform).  `smoothing`: None (interpolate) or the RMS deviation (rad) a quintic smoothing
    spline may have from the samples.
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[:, None]
    mask = np.ones(len(t), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if derivative not in DERIVATIVES:
        raise MotionError(f"unknown derivative method '{derivative}'. Valid methods: {', '.join(DERIVATIVES)}")
    if interpolant not in INTERPOLANTS:
        raise MotionError(f"unknown interpolant '{interpolant}'. Valid interpolants: {', '.join(INTERPOLANTS)}")
    if smoothing and interpolant == "pchip":
        raise MotionError("smoothing needs interpolant='quintic' or 'cubic' (pchip interpolates)")
    k_max = 3 if interpolant == "cubic" else 5
    finite = np.all(np.isfinite(q), axis=1)
    good = mask & finite
    use = finite if fit_bad else good
    if use.sum() < 2:
        raise MotionError(f"{source or 'motion'}: fewer than 2 good samples ({int(use.sum())} of {len(t)}); "
                          "nothing to fit")
    f = _spline(t[use], q[use], k_max, smoothing, interpolant)
    t_out = t if resample_hz is None else _uniform_grid(float(t[0]), float(t[-1]), float(resample_hz))
    mask_out = _resample_mask(t, good, t_out) if resample_hz is not None else good
    qo = f(t_out, 0)
    if resample_hz is None:
        # on the samples' own times the angles are the samples themselves (to the bit); only samples left
        # out of the fit (bad or NaN) take the interpolant's value
        qo = np.where(use[:, None], q, qo)
    if derivative == "spline":
        qdo, qddo = f(t_out, 1), f(t_out, 2)
        through = "every finite sample (bad ones flagged only)" if fit_bad else "the good samples"
        if interpolant == "pchip":
            how = ("shape-preserving cubic Hermite interpolant (scipy PchipInterpolator) through " + through +
                   ", analytic derivatives")
        elif not smoothing:
            how = (f"interpolating {interpolant} B-spline (scipy make_interp_spline, k={k_max}) through " + through +
                   ", analytic derivatives")
        else:
            how = (f"{interpolant} smoothing spline (scipy UnivariateSpline, k={k_max}, s=n*{smoothing!r}^2), "
                   "analytic derivatives")
    else:
        from scipy.signal import savgol_filter

        dt = np.diff(t_out)
        if len(t_out) < 3 or np.max(np.abs(dt - dt.mean())) > 1e-9 * dt.mean():
            raise MotionError("derivative='savgol' needs a uniform grid: give resample_hz or uniform time stamps")
        w = int(savgol_window) | 1  # odd
        if w > len(t_out):
            w = len(t_out) if len(t_out) % 2 else len(t_out) - 1
        if w < 5:
            raise MotionError(f"derivative='savgol' needs at least 5 samples, got {len(t_out)}")
        h = float(dt.mean())
        qo, qdo, qddo = (savgol_filter(qo, w, 3, deriv=k, delta=h, axis=0, mode="interp") for k in (0, 1, 2))
        how = (f"{interpolant} resampling, then Savitzky-Golay (scipy savgol_filter, polyorder 3, window {w} "
               f"samples = {w * h!r} s)")
    prov = dict(provenance or {})
    prov.setdefault("steps", [])
    prov["steps"] = list(prov["steps"]) + [{
        "smoothing": how,
        "resample_hz": resample_hz,
        "good_samples_in": int(good.sum()), "samples_in": int(len(t)),
        "good_samples_out": int(mask_out.sum()), "samples_out": int(len(t_out)),
    }]
    return Motion(t=t_out, q=qo, qd=qdo, qdd=qddo, mask=mask_out, dof_names=tuple(dof_names),
                  source=source, provenance=prov)


def flag_on_bounds(q, *, bounds=None, tol: float = 1e-6) -> np.ndarray:
    """(T,) bool: True where any angle sits on a bound (within `tol`, rad).

    ``bounds``: (n_dof, 2) [min, max] per column (e.g. the Model's joint ranges or an IK's
    bounds).  ``bounds=None``: the bounds are unknown, so a sample is flagged if it equals its
    column's minimum or maximum and that extreme value is reached by at least two samples (a
    plateau: a clipped IK solution, as in SeqIKPy's grooming angles); constant columns are not flagged.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[:, None]
    if bounds is not None:
        b = np.asarray(bounds, dtype=float).reshape(-1, 2)
        on = (np.abs(q - b[:, 0]) <= tol) | (np.abs(q - b[:, 1]) <= tol)
        return np.any(on, axis=1)
    out = np.zeros(len(q), dtype=bool)
    for j in range(q.shape[1]):
        col = q[:, j]
        fin = np.isfinite(col)
        if not fin.any():
            continue
        lo, hi = np.min(col[fin]), np.max(col[fin])
        if hi - lo <= tol:  # a constant column shows no clipping
            continue
        for ext in (lo, hi):
            hit = np.abs(col - ext) <= tol
            if hit.sum() >= 2:
                out |= hit
    return out


