"""Decision variables of the muscle-parameter fit and their mapping to muscle parameters and path points.

Per muscle-tendon unit, as in Özdil, Ning et al. 2025 (Methods, "Muscle parameter optimisation"):

* ``force``: max isometric force = base × scale, scale in [0.3, 3] (base: the spec's value, which is
  PCSA × specific tension when the spec gives those);
* ``velocity``: max contraction velocity = base × [0.4, 2.4];
* ``fiber``: optimal fibre length = base × [0.8, 1.2];
* ``slack``: tendon slack length = base × [0.8, 1.2];
  both lengths are capped at ``length_cap`` (0.95) × the *shortest* muscle–tendon length the
  candidate's own path reaches over the reference frames of the fit, so a fibre never has to be
  longer than its MTU (the cap is applied on decoding, after the scale);
* ``insertion``: the last path point (on the distal body) moved by an offset in a cube of
  half-width ``insertion_half_width_mm`` (default 5 µm; the paper's 5–10 µm);
* optionally ``via``: the middle path point of muscles with three or more points, same cube
  (``via_half_width_mm``; 0 = not a variable), giving 9 dimensions per such muscle.

Layout of a decision vector (one joint = one independent problem): muscle after muscle in the
Model's order, each ``[force, velocity, fiber, slack, ins_x, ins_y, ins_z(, via_x, via_y, via_z)]``.
Scales are the variables (1 = the spec's value); offsets are in mm in the path point's body frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from flycompile.errors import FlycompileError


class Ranges(BaseModel):
    """Ranges of the decision variables (scales of the spec's values; offsets in mm)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    force: tuple[float, float] = Field(default=(0.3, 3.0), description="scale of the max isometric force")
    velocity: tuple[float, float] = Field(default=(0.4, 2.4), description="scale of the max contraction velocity")
    fiber: tuple[float, float] = Field(default=(0.8, 1.2), description="scale of the optimal fibre length")
    slack: tuple[float, float] = Field(default=(0.8, 1.2), description="scale of the tendon slack length")
    insertion_half_width_mm: float = Field(default=0.005, ge=0.0, description="insertion cube half-width, mm")
    via_half_width_mm: float = Field(default=0.0, ge=0.0, description="via-point cube half-width, mm (0: fixed)")
    length_cap: float = Field(default=0.95, gt=0.0, le=1.0,
                              description="fibre and slack lengths capped at this fraction of the shortest MTU length")


SCALES = ("force", "velocity", "fiber", "slack")


@dataclass(frozen=True)
class MuscleVars:
    name: str
    start: int  # first column of this muscle in a decision vector
    insertion: int  # path-point index of the insertion
    via: Optional[int]  # path-point index of the via point (None: not a variable)

    @property
    def width(self) -> int:
        return 7 + (3 if self.via is not None else 0)


@dataclass(frozen=True)
class ParamSpace:
    """Decision variables of one joint's muscles (see the module docstring)."""

    muscles: tuple[MuscleVars, ...]
    xl: np.ndarray
    xu: np.ndarray
    names: tuple[str, ...]
    base: dict = field(repr=False)  # name -> (F_max, v_max, l_opt, l_ts) of the spec
    length_cap: float = 0.95

    @classmethod
    def build(cls, model, muscle_names, ranges: Ranges) -> "ParamSpace":
        mv, xl, xu, names, base = [], [], [], [], {}
        col = 0
        for name in muscle_names:
            m = model.muscle(name)
            if len(m.path) < 2:
                raise FlycompileError(f"muscle '{name}' has fewer than two path points")
            via = len(m.path) // 2 if (ranges.via_half_width_mm > 0 and len(m.path) >= 3) else None
            v = MuscleVars(name=name, start=col, insertion=len(m.path) - 1, via=via)
            for key in SCALES:
                lo, hi = getattr(ranges, key)
                if not 0 < lo < hi:
                    raise FlycompileError(f"fit range '{key}': need 0 < min < max, got [{lo}, {hi}]")
                xl.append(lo)
                xu.append(hi)
                names.append(f"{name}.{key}")
            pts = [("insertion", ranges.insertion_half_width_mm)] + ([("via", ranges.via_half_width_mm)] if via is not None else [])
            for tag, w in pts:
                for ax in "xyz":
                    xl.append(-w)
                    xu.append(w)
                    names.append(f"{name}.{tag}_{ax}")
            mv.append(v)
            col += v.width
            base[name] = (m.max_isometric_force, m.max_contraction_velocity, m.optimal_fiber_length,
                          m.tendon_slack_length)
        return cls(muscles=tuple(mv), xl=np.array(xl), xu=np.array(xu), names=tuple(names), base=base,
                   length_cap=ranges.length_cap)

    @property
    def n_var(self) -> int:
        return len(self.xl)

    def identity(self) -> np.ndarray:
        """The decision vector of the spec's own values (scales 1, offsets 0), clipped into the box."""
        x = np.zeros(self.n_var)
        for v in self.muscles:
            x[v.start:v.start + 4] = 1.0
        return np.clip(x, self.xl, self.xu)

    def offsets(self, X) -> dict[tuple[int, int], np.ndarray]:
        """{(muscle index, path-point index): (P, 3) offset in mm} for every moved point."""
        X = np.atleast_2d(X)
        out = {}
        for i, v in enumerate(self.muscles):
            out[(i, v.insertion)] = X[:, v.start + 4:v.start + 7]
            if v.via is not None:
                out[(i, v.via)] = X[:, v.start + 7:v.start + 10]
        return out

    def scaled(self, X) -> np.ndarray:
        """(P, n, 4) the physical values (F_max µN, v_max l_opt/s, l_opt mm, l_ts mm) before the length cap."""
        X = np.atleast_2d(X)
        base = np.array([self.base[v.name] for v in self.muscles])  # (n, 4)
        sc = np.stack([X[:, v.start:v.start + 4] for v in self.muscles], axis=1)  # (P, n, 4)
        return sc * base[None]

    def values(self, X, shortest_mtu_mm) -> np.ndarray:
        """(P, n, 4) physical values with l_opt and l_ts capped at ``length_cap`` × the shortest MTU length (P, n)."""
        vals = self.scaled(X).copy()
        cap = self.length_cap * np.asarray(shortest_mtu_mm, dtype=float)
        vals[..., 2] = np.minimum(vals[..., 2], cap)
        vals[..., 3] = np.minimum(vals[..., 3], cap)
        return vals

    def muscle_params(self, model, values):
        """:class:`~flycompile.muscle.MuscleParams` with fields (P, n) for the decoded ``values`` (P, n, 4)."""
        from flycompile.sim.static_opt import muscle_params

        base = muscle_params(model, [v.name for v in self.muscles])
        P, n = values.shape[:2]
        bc = lambda a: np.broadcast_to(np.asarray(a, dtype=float), (P, n))  # noqa: E731
        import dataclasses

        return dataclasses.replace(
            base.broadcast(), max_isometric_force=values[..., 0], max_contraction_velocity=values[..., 1],
            optimal_fiber_length=values[..., 2], tendon_slack_length=values[..., 3],
            pennation_angle_at_optimal=bc(base.pennation_angle_at_optimal), fiber_damping=bc(base.fiber_damping),
            activation_time_constant=bc(base.activation_time_constant),
            deactivation_time_constant=bc(base.deactivation_time_constant),
            minimum_activation=bc(base.minimum_activation), maximum_pennation_angle=bc(base.maximum_pennation_angle))
