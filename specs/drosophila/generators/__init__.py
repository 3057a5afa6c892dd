"""The generators of the Drosophila specs; run from the repository root, each writes its specs deterministically.

* ``python -m specs.drosophila.generators.make_foreleg``: ``foreleg.yaml`` from the paper's .osim (``source/``);
* ``python -m specs.drosophila.generators.make_legs``: ``midleg.yaml``, ``hindleg.yaml`` (by homology with the
  foreleg) and ``fly.yaml`` (the six legs composed with ``include:``);
* :mod:`.common`: what both share (bundled inputs, the foreleg's DoF naming, moment-arm geometry, text helpers).

The generated specs name these modules by their file names (``make_foreleg.py``, ``make_legs.py``); the credits
still say ``specs/drosophila/make_foreleg.py``, the path before the generators became this package: the credits
are compiled into the .osim, whose bytes are kept.
"""
