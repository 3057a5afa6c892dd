"""Spec templates: small parameter files that generate a whole, valid spec (``flycompile template NAME``).

A template turns a handful of parameters (segment lengths and radii, joint axes and
ranges, muscle counts per joint, a few physiological priors) into a spec whose every
generated number carries its provenance (``estimated`` when any input is an estimate,
``derived`` otherwise) and the formula it came from as its source.  This package owns the
registry of templates; each template module owns its parameter schema and its generator.

Templates: ``insect-leg`` (:mod:`flycompile.templates.insect_leg`).

May import: plumbing and spec.
"""

from __future__ import annotations

from importlib import import_module

from flycompile.errors import FlycompileError, suggest

#: template name -> module (each has ``generate_file(params_path, output, overrides=None)``)
TEMPLATES = {"insect-leg": "flycompile.templates.insect_leg"}


def template(name: str):
    """The module of the template registered as `name`; unknown names list the valid ones."""
    if name not in TEMPLATES:
        raise FlycompileError(suggest(name, list(TEMPLATES), "template"))
    return import_module(TEMPLATES[name])


__all__ = ["TEMPLATES", "template"]
