"""Normalised Millard (2012) muscle curves as segmented quintic Bézier curves.

This module owns the four dimensionless characteristic curves of the
Millard2012EquilibriumMuscle (Millard, Uchida, Seth & Delp 2013, J Biomech Eng
135(2):021005, Sec. 2.2 and Fig. 2), each built once from its shape
parameters (keyword-only, OpenSim 4.6 defaults) and evaluated vectorised:

* :class:`ActiveForceLengthCurve`  f_L(l~)   active force vs normalised fibre length
* :class:`ForceVelocityCurve`      f_V(v~)   force multiplier vs normalised fibre velocity
* :class:`FiberForceLengthCurve`   f_PE(l~)  passive fibre force vs normalised fibre length
* :class:`TendonForceLengthCurve`  f_T(l~T)  tendon force vs normalised tendon length

Every curve is a C1 chain of quintic Bézier segments through design points
with prescribed slopes (see :mod:`flycompile.muscle.bezier`), extended
linearly outside its domain.
"""

from __future__ import annotations

import numpy as np

from flycompile.muscle.bezier import SegmentedQuinticBezier, corner_control_points, scale_curviness

__all__ = [
    "ActiveForceLengthCurve",
    "ForceVelocityCurve",
    "FiberForceLengthCurve",
    "TendonForceLengthCurve",
]


class _MuscleCurve:
    """Shared evaluation interface; subclasses set ``self._curve``."""

    _curve: SegmentedQuinticBezier

    def __call__(self, x) -> np.ndarray:
        """Curve value at ``x`` (any shape)."""
        return self._curve(x)

    def derivative(self, x) -> np.ndarray:
        """First derivative dy/dx at ``x`` (any shape)."""
        return self._curve.derivative(x)

    def value_and_derivative(self, x) -> tuple[np.ndarray, np.ndarray]:
        return self._curve.evaluate(x)

    @property
    def domain(self) -> tuple[float, float]:
        """x range spanned by Bézier segments (linear extrapolation outside)."""
        return self._curve.domain

    @property
    def control_points(self) -> np.ndarray:
        """(n_segments, 2, 6) Bézier control points (x row, y row)."""
        return self._curve.control_points

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.parameters().items())
        return f"{type(self).__name__}({args})"

    def parameters(self) -> dict[str, float]:
        raise NotImplementedError


class ActiveForceLengthCurve(_MuscleCurve):
    """Active force-length multiplier f_L (Millard et al. 2013, Fig. 2A).

    Five segments through: the shortest active length (value
    ``minimum_value``, slope 0), the middle of the steep ascending limb, the
    shallow ascending limb (slope ``shallow_ascending_slope``), the plateau at
    l~ = 1 (value 1, slope 0), the middle of the descending limb (value 0.5)
    and the longest active length (value ``minimum_value``, slope 0).
    """

    def __init__(
        self,
        *,
        min_norm_active_fiber_length: float = 0.4441,
        transition_norm_fiber_length: float = 0.73,
        max_norm_active_fiber_length: float = 1.8123,
        shallow_ascending_slope: float = 0.8616,
        minimum_value: float = 0.1,
    ) -> None:
        self.min_norm_active_fiber_length = float(min_norm_active_fiber_length)
        self.transition_norm_fiber_length = float(transition_norm_fiber_length)
        self.max_norm_active_fiber_length = float(max_norm_active_fiber_length)
        self.shallow_ascending_slope = float(shallow_ascending_slope)
        self.minimum_value = float(minimum_value)
        x0, x1 = self.min_norm_active_fiber_length, self.transition_norm_fiber_length
        x2, x3 = 1.0, self.max_norm_active_fiber_length
        if not (0.0 < x0 < x1 < x2 < x3):
            raise ValueError("need 0 < min < transition < 1 < max normalised length")
        if not 0.0 <= self.minimum_value < 1.0:
            raise ValueError("minimum_value must lie in [0, 1)")
        ylow, slope = self.minimum_value, self.shallow_ascending_slope
        c = scale_curviness(1.0)
        half = 0.05 * x2  # half-width of the rounded plateau
        # Shallow-limb line reaching 1 at the start of the plateau.
        y1 = 1.0 - slope * (x2 - half - x1)
        # Design points (x, y, dy/dx) along the curve.
        pts = [
            (x0, ylow, 0.0),
            (x0 + 0.5 * (x1 - x0), 0.5 * y1, 1.25 * y1 / (x1 - x0)),
            (x1 + 0.5 * (x2 - half - x1), y1 + 0.5 * (1.0 - y1), slope),
            (x2, 1.0, 0.0),
            (x2 + half + 0.5 * (x3 - x2 - half), 0.5, -1.0 / (x3 - x2 - 2.0 * half)),
            (x3, ylow, 0.0),
        ]
        self._curve = _chain(pts, [c] * 5)

    @property
    def min_active_fiber_length(self) -> float:
        """Normalised fibre length below which the curve is flat."""
        return self.min_norm_active_fiber_length

    def parameters(self) -> dict[str, float]:
        return {
            "min_norm_active_fiber_length": self.min_norm_active_fiber_length,
            "transition_norm_fiber_length": self.transition_norm_fiber_length,
            "max_norm_active_fiber_length": self.max_norm_active_fiber_length,
            "shallow_ascending_slope": self.shallow_ascending_slope,
            "minimum_value": self.minimum_value,
        }


class ForceVelocityCurve(_MuscleCurve):
    """Force-velocity multiplier f_V (Millard et al. 2013, Fig. 2C).

    Four segments on v~ in [-1, 1] (v~ = fibre velocity / (v_max l_opt),
    lengthening positive) through (-1, 0), a point near -v_max, the isometric
    point (0, 1), a point near +v_max and (1, f_ecc).  The near-v_max points
    sit at v~ = -0.9 and 0.9, on the average of the end and near slopes.
    """

    def __init__(
        self,
        *,
        concentric_slope_at_vmax: float = 0.0,
        concentric_slope_near_vmax: float = 0.25,
        isometric_slope: float = 5.0,
        eccentric_slope_at_vmax: float = 0.0,
        eccentric_slope_near_vmax: float = 0.15,
        max_eccentric_velocity_force_multiplier: float = 1.4,
        concentric_curviness: float = 0.6,
        eccentric_curviness: float = 0.9,
    ) -> None:
        self.concentric_slope_at_vmax = float(concentric_slope_at_vmax)
        self.concentric_slope_near_vmax = float(concentric_slope_near_vmax)
        self.isometric_slope = float(isometric_slope)
        self.eccentric_slope_at_vmax = float(eccentric_slope_at_vmax)
        self.eccentric_slope_near_vmax = float(eccentric_slope_near_vmax)
        self.max_eccentric_velocity_force_multiplier = float(max_eccentric_velocity_force_multiplier)
        self.concentric_curviness = float(concentric_curviness)
        self.eccentric_curviness = float(eccentric_curviness)
        dc, dnc = self.concentric_slope_at_vmax, self.concentric_slope_near_vmax
        de, dne = self.eccentric_slope_at_vmax, self.eccentric_slope_near_vmax
        diso, fecc = self.isometric_slope, self.max_eccentric_velocity_force_multiplier
        if fecc <= 1.0:
            raise ValueError("max_eccentric_velocity_force_multiplier must exceed 1")
        cc = scale_curviness(self.concentric_curviness)
        ce = scale_curviness(self.eccentric_curviness)
        x_nc, x_ne = -0.9, 0.9
        pts = [
            (-1.0, 0.0, dc),
            (x_nc, 0.5 * (dnc + dc) * (x_nc + 1.0), dnc),
            (0.0, 1.0, diso),
            (x_ne, fecc + 0.5 * (dne + de) * (x_ne - 1.0), dne),
            (1.0, fecc, de),
        ]
        self._curve = _chain(pts, [cc, cc, ce, ce])

    def parameters(self) -> dict[str, float]:
        return {
            "concentric_slope_at_vmax": self.concentric_slope_at_vmax,
            "concentric_slope_near_vmax": self.concentric_slope_near_vmax,
            "isometric_slope": self.isometric_slope,
            "eccentric_slope_at_vmax": self.eccentric_slope_at_vmax,
            "eccentric_slope_near_vmax": self.eccentric_slope_near_vmax,
            "max_eccentric_velocity_force_multiplier": self.max_eccentric_velocity_force_multiplier,
            "concentric_curviness": self.concentric_curviness,
            "eccentric_curviness": self.eccentric_curviness,
        }


class FiberForceLengthCurve(_MuscleCurve):
    """Passive fibre force-length multiplier f_PE (Millard et al. 2013, Fig. 2B).

    Two segments: a short toe from (1 + e0, 0) with slope 0 to a point of
    slope ``stiffness_at_low_force``, then on to (1 + e1, 1) with slope
    ``stiffness_at_one_norm_force``.  Optional parameters default as in
    OpenSim: k_low = 0.2, k_iso = 2 / (e1 - e0), curviness = 0.75.
    """

    def __init__(
        self,
        *,
        strain_at_zero_force: float = 0.0,
        strain_at_one_norm_force: float = 0.7,
        stiffness_at_low_force: float | None = None,
        stiffness_at_one_norm_force: float | None = None,
        curviness: float | None = None,
    ) -> None:
        e0, e1 = float(strain_at_zero_force), float(strain_at_one_norm_force)
        if e1 <= e0:
            raise ValueError("strain_at_one_norm_force must exceed strain_at_zero_force")
        k_iso = 2.0 / (e1 - e0) if stiffness_at_one_norm_force is None else float(stiffness_at_one_norm_force)
        k_low = 0.2 if stiffness_at_low_force is None else float(stiffness_at_low_force)
        curv = 0.75 if curviness is None else float(curviness)
        if not 0.0 < k_low < 1.0 / (e1 - e0) < k_iso:
            raise ValueError("need 0 < stiffness_at_low_force < 1/(e1-e0) < stiffness_at_one_norm_force")
        self.strain_at_zero_force, self.strain_at_one_norm_force = e0, e1
        self.stiffness_at_low_force, self.stiffness_at_one_norm_force = k_low, k_iso
        self.curviness = curv
        x0, x1 = 1.0 + e0, 1.0 + e1
        dx = min(0.1 / k_iso, 0.1 * (x1 - x0))  # length of the low-force toe
        x_low = x0 + dx
        y_low = k_low * (x_low - (x0 + 0.5 * dx))  # toe line starts mid-toe
        c = scale_curviness(curv)
        self._curve = _chain([(x0, 0.0, 0.0), (x_low, y_low, k_low), (x1, 1.0, k_iso)], [c, c])

    def parameters(self) -> dict[str, float]:
        return {
            "strain_at_zero_force": self.strain_at_zero_force,
            "strain_at_one_norm_force": self.strain_at_one_norm_force,
            "stiffness_at_low_force": self.stiffness_at_low_force,
            "stiffness_at_one_norm_force": self.stiffness_at_one_norm_force,
            "curviness": self.curviness,
        }


class TendonForceLengthCurve(_MuscleCurve):
    """Tendon force-length multiplier f_T (Millard et al. 2013, Fig. 2D).

    Zero below slack length, a two-segment toe region from (1, 0) to the end
    of the toe (x_toe, f_toe) where the curve becomes linear with slope
    ``stiffness_at_one_norm_force`` and passes through (1 + e_iso, 1).  The
    toe's middle design point is the midpoint between a foot point
    (1 + 0.1 (x_toe - 1), 0) and the point of the linear region at f_toe / 2,
    with the slope of the chord between them.  Optional parameters default as
    in OpenSim: k_iso = 1.375 / e_iso, f_toe = 2/3, curviness = 0.5.
    """

    def __init__(
        self,
        *,
        strain_at_one_norm_force: float = 0.049,
        stiffness_at_one_norm_force: float | None = None,
        norm_force_at_toe_end: float | None = None,
        curviness: float | None = None,
    ) -> None:
        e_iso = float(strain_at_one_norm_force)
        if e_iso <= 0.0:
            raise ValueError("strain_at_one_norm_force must be positive")
        k_iso = 1.375 / e_iso if stiffness_at_one_norm_force is None else float(stiffness_at_one_norm_force)
        f_toe = 2.0 / 3.0 if norm_force_at_toe_end is None else float(norm_force_at_toe_end)
        curv = 0.5 if curviness is None else float(curviness)
        if not 0.0 < f_toe < 1.0:
            raise ValueError("norm_force_at_toe_end must lie in (0, 1)")
        if k_iso <= 1.0 / e_iso:
            raise ValueError("stiffness_at_one_norm_force must exceed 1/strain_at_one_norm_force")
        self.strain_at_one_norm_force = e_iso
        self.stiffness_at_one_norm_force = k_iso
        self.norm_force_at_toe_end = f_toe
        self.curviness = curv
        x_toe = 1.0 + e_iso - (1.0 - f_toe) / k_iso  # where the linear region starts
        x_foot = 1.0 + 0.1 * (x_toe - 1.0)
        x_half = x_toe - 0.5 * f_toe / k_iso  # linear region at f_toe / 2
        mid = (0.5 * (x_foot + x_half), 0.25 * f_toe, 0.5 * f_toe / (x_half - x_foot))
        c = scale_curviness(curv)
        self._curve = _chain([(1.0, 0.0, 0.0), mid, (x_toe, f_toe, k_iso)], [c, c])

    def parameters(self) -> dict[str, float]:
        return {
            "strain_at_one_norm_force": self.strain_at_one_norm_force,
            "stiffness_at_one_norm_force": self.stiffness_at_one_norm_force,
            "norm_force_at_toe_end": self.norm_force_at_toe_end,
            "curviness": self.curviness,
        }


def _chain(points, curviness) -> SegmentedQuinticBezier:
    """Join consecutive design points (x, y, dy/dx) with corner segments."""
    segs = [corner_control_points(*p, *q, c) for p, q, c in zip(points[:-1], points[1:], curviness)]
    return SegmentedQuinticBezier(segs)
