"""Fixtures shared by several test modules (each compiled once per worker)."""

from __future__ import annotations

import pytest
from _data import ROOT

FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"


@pytest.fixture(scope="session")
def foreleg_core():
    """The bundled foreleg and its MJCF compiled for `core` actuation: (Model, MjModel)."""
    from flycompile import load_model
    from flycompile.sim.actuation import compile_for

    model = load_model(FORELEG)
    return model, compile_for(model, "core")
