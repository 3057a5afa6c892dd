"""Reinforcement learning on compiled models: the imitation task (:mod:`.env`), its gymnasium face
(:mod:`.gym`, registered on import as ``flycompile/Imitate-v0``), PPO training with its evaluation and
checkpoints (:mod:`.training`), a saved policy's roll-out (:mod:`.rollout`),
the runs' CSV files (:mod:`.files`) and the passive-property study (:mod:`.study`, a package).
May import: plumbing, spec, model, sim, results; never experiments (the study finds `imitate` by its plugin name).

Importing this package registers the gymnasium id if gymnasium is installed (the ``imitate`` extra);
``gymnasium.make("flycompile.rl:flycompile/Imitate-v0", ...)`` imports it on demand.

May import: plumbing, spec, model, muscle, motion, sim, results (never experiments: the study finds `imitate` through the registry).
"""

from __future__ import annotations

from flycompile.rl.env import ImitationEnv, TaskOptions, imitation_reward, kinematic_targets

ENV_ID = "flycompile/Imitate-v0"

try:  # gymnasium is optional (the `imitate` extra)
    from flycompile.rl.gym import register as _register

    _register()
except ImportError:  # pragma: no cover - without gymnasium the numpy env still works
    pass

__all__ = ["ENV_ID", "ImitationEnv", "TaskOptions", "imitation_reward", "kinematic_targets"]
