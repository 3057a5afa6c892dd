"""The Model: the frozen IR (ir), lowering from a Spec (lower), numpy kinematics, mesh files (assets), and Model transforms
(legs, passive overrides, the OpenSim peer, the derived-spec writer).  May import: plumbing and spec.

``flycompile.model`` re-exports the IR dataclasses (``Model``, ``Body``, ``Joint``, ...), its public path.
"""

from flycompile.model.ir import *  # noqa: F401,F403
