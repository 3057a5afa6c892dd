"""The MJCF backend's settings (``CompileOptions.extra``): each one's default, valid values and meaning, defined once.

:class:`flycompile_mjcf.MjcfBackend` publishes this table as ``MjcfBackend.options``; the writer and the
length-range search read their defaults from it, and code outside the backend (e.g. the sim layer's
choice of actuation) reads it through the plugin registry, ``flycompile.plugins.backend("mjcf").options``.
"""

from __future__ import annotations

from flycompile.plugins import Option
from flycompile_mjcf import lengthrange as _lr

OPTIONS = {
    "actuation": Option(
        default="native", choices=("native", "core"),
        help="native: MuJoCo <muscle> actuators whose curves are fitted to the Millard core; core: unit-gain "
             "<general> tendon actuators (actuator_force = ctrl) and undamped tendons, for a reference core "
             "(flycompile.sim.actuation.CoreActuation) to apply the tendon tension as ctrl = -tension"),
    "balanceinertia": Option(
        default=False,
        help="let MuJoCo's balanceinertia replace the principal moments of a body that violates the triangle "
             "inequality by their mean (default: such a body is an error)"),
    "lengthrange_samples": Option(default=_lr.SAMPLES, help="Halton samples per muscle of the length-range search"),
    "lengthrange_starts": Option(default=_lr.STARTS, help="local refinements per extreme of the length-range search"),
    "lengthrange_seed": Option(default=_lr.SEED, help="seed of the length-range search's local refinement"),
}

ACTUATION_MODES = OPTIONS["actuation"].choices  # the first is the default
