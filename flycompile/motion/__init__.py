"""Reference motions: the Motion data class and its resampling splines (core), CSV/NPZ formats with their
sidecar, the loader and the writer (formats), OpenSim .sto (sto).  May import: plumbing only.

``flycompile.motion`` re-exports the Motion API (``Motion``, ``load_motion``, ``save_motion``, ...), its public path.
"""

from flycompile.motion.core import *  # noqa: F401,F403
from flycompile.motion.formats import *  # noqa: F401,F403
