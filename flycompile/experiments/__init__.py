"""Experiment plugins: one module per experiment, registered under the `flycompile.experiments` entry point."""
