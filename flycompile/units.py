"""Units: the one place where numbers cross a unit boundary.

The internal system (the Model) is millimetre, gram, second, radian; force is
then g*mm/s^2 = micronewton (uN) and torque uN*mm.  Both engines are stable in
this system at insect scale (MuJoCo rejects a fly leg in SI metres:
"inertia must have positive eigenvalues").
"""

from __future__ import annotations

import math

LENGTH_TO_MM = {"m": 1e3, "cm": 10.0, "mm": 1.0, "um": 1e-3}
MASS_TO_G = {"kg": 1e3, "g": 1.0, "mg": 1e-3, "ug": 1e-6}
TIME_TO_S = {"s": 1.0, "ms": 1e-3}
ANGLE_TO_RAD = {"rad": 1.0, "deg": math.pi / 180.0}
LENGTH_SI = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6}
MASS_SI = {"kg": 1.0, "g": 1e-3, "mg": 1e-6, "ug": 1e-9}
FORCE_SI = {"N": 1.0, "mN": 1e-3, "uN": 1e-6, "nN": 1e-9}

INTERNAL = {"length": "mm", "mass": "g", "time": "s", "angle": "rad", "force": "uN", "torque": "uN*mm"}


def derived_force_si(*, length: str, mass: str, time: str) -> float:
    """Newtons in one mass*length/time^2 of the given units."""
    return MASS_SI[mass] * LENGTH_SI[length] / TIME_TO_S[time] ** 2


class Converter:
    """Factors from a spec's units to the internal mm-g-s-rad system."""

    def __init__(self, *, length: str, mass: str, time: str, angle: str):
        self.L = LENGTH_TO_MM[length]
        self.M = MASS_TO_G[mass]
        self.T = TIME_TO_S[time]
        self.A = ANGLE_TO_RAD[angle]
        self.F = self.M * self.L / self.T**2  # force unit of the spec in uN

    @classmethod
    def of(cls, units) -> "Converter":
        return cls(length=units.length, mass=units.mass, time=units.time, angle=units.angle)

    def length(self, x):
        return x * self.L

    def mass(self, x):
        return x * self.M

    def time(self, x):
        return x * self.T

    def angle(self, x):
        return x * self.A

    def force(self, x):
        return x * self.F

    def inertia(self, x):
        return x * self.M * self.L**2

    def acceleration(self, x):
        return x * self.L / self.T**2

    # rotational passive properties: torque per angle, torque*time per angle, mass*length^2
    def stiffness(self, x):
        return x * self.F * self.L / self.A

    def damping(self, x):
        return x * self.F * self.L * self.T / self.A

    def rate(self, x):
        """Per time (e.g. max contraction velocity in optimal fibre lengths per time)."""
        return x / self.T

    def stress(self, x):
        return x * self.F / self.L**2

    def area(self, x):
        return x * self.L**2

    def back(self, kind: str, x: float) -> float:
        """The number in the spec's units that ``getattr(self, kind)`` converts to exactly `x` (internal units).

        The inverse of lowering, for the one writer of derived specs (:mod:`flycompile.model.derived`):
        x / factor rounds differently from the forward product, so the floats next to it are tried and
        the one whose forward conversion gives back `x` bit for bit is returned.  A product with a
        factor other than 1 skips some floats (a few per cent of them for 1e-3 or 1e9), so when no spec
        number gives `x` exactly the one whose conversion is nearest is returned (1 ulp away, 2 for the
        conversions of several factors; tests/model/test_derived.py).  A factor of 1 returns `x` itself.
        """
        forward = getattr(self, kind)
        x = float(x)
        if x == 0.0 or not math.isfinite(x):
            return x
        return preimage(forward, x, x / forward(1.0))


def preimage(forward, x: float, guess: float) -> float:
    """The float near `guess` (within 4 ulps) whose ``forward(s)`` is nearest `x`: exact when one is; ties go
    to the one nearest `guess`.  The inverse of a conversion made of floating-point products."""
    candidates = [guess]
    up = down = guess
    for _ in range(4):
        up, down = math.nextafter(up, math.inf), math.nextafter(down, -math.inf)
        candidates += [up, down]
    return min(candidates, key=lambda s: (abs(forward(s) - x), abs(s - guess)))
