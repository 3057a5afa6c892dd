"""NSGA-II fitting of unknown muscle parameters (the ``fit`` experiment's machinery).

Owns the pieces of :mod:`flycompile.experiments.fit`: the decision variables and their mapping to
muscle parameters and path points (:mod:`.params`), the batched SO → FD evaluation of a population
as a pymoo problem (:mod:`.problem`), per-generation checkpoints (:mod:`.checkpoint`) and the fitted
spec writer (:mod:`.spec_out`).  pymoo and dask are imported inside the functions that need them.
"""
