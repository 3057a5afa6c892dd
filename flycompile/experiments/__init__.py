"""Experiment plugins: one module per experiment, registered under the `flycompile.experiments` entry point.

May import: every layer below (ik, fit, rl, viz, results, sim, ...); nothing imports an experiment but the registry.
"""
