"""Public path kept for plugins: the code is in :mod:`flycompile.sim.mjmodel` (see docs/plugins.md)."""

from flycompile.sim.mjmodel import *  # noqa: F401,F403
