"""Reference motions: the Motion data class, resampling splines, CSV/NPZ formats with their sidecar, OpenSim .sto.
May import: plumbing only.

``flycompile.motion`` re-exports the Motion API (``Motion``, ``load_motion``, ``save_motion``, ...), its public path.
"""

from flycompile.motion.core import *  # noqa: F401,F403
