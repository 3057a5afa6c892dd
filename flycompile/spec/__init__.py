"""The spec language: the pydantic classes of the YAML (language), positions (yamlpos), extends/include
(load), reflection and renaming for include/mirror (mirror), semantic checks (validate), the JSON schema (schema).
May import: plumbing (errors, io, paths, units).

``flycompile.spec`` re-exports the language (``Spec``, ``Quantity``, ``value_of``, ...), its public path.
"""

from flycompile.spec.language import *  # noqa: F401,F403
