"""The bundled specs, one folder per species (and the small test specs); a species folder holds its data and generators.

A package only so that generators run with ``python -m specs.<species>.generators.<name>`` from the repository root.
"""
