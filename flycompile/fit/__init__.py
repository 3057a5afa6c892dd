"""NSGA-II fitting of unknown muscle parameters (the ``fit`` experiment's machinery).

Owns the machinery of :mod:`flycompile.experiments.fit`: its settings (:mod:`.settings`), the decision
variables and their mapping to muscle parameters and path points (:mod:`.params`), the batched SO → FD
evaluation of a population as a pymoo problem (:mod:`.problem`), one joint's NSGA-II run with its
compromise and decoded values (:mod:`.run`) and per-generation checkpoints (:mod:`.checkpoint`).  The fitted spec
is written by :mod:`flycompile.model.derived`, the pool is :mod:`flycompile.parallel`.  pymoo and dask are
imported inside the functions that need them.

May import: plumbing, spec, model, muscle, motion, sim, results.
"""
