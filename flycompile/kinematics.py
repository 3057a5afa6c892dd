"""Public path kept for plugins: the code is in :mod:`flycompile.model.kinematics` (see docs/plugins.md)."""

from flycompile.model.kinematics import *  # noqa: F401,F403
