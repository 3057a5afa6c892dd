"""Public path kept for plugins: the code is in :mod:`flycompile.sim.momentarm` (see docs/plugins.md)."""

from flycompile.sim.momentarm import *  # noqa: F401,F403
