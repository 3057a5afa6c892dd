"""Importers: other model formats → flycompile spec data (plain dicts), and writing that data as spec YAML.

- :mod:`flycompile.importers.osim`: OpenSim 4.x ``.osim`` (lxml only, no opensim);
- :mod:`flycompile.importers.specyaml`: deterministic, readable YAML for spec data.

May import: plumbing and spec.
"""

from __future__ import annotations

from flycompile.importers.osim import OsimImportError, import_osim, import_osim_to_file, parse_units, relative_meshes
from flycompile.importers.specyaml import dump_spec_yaml, write_spec_yaml

__all__ = ["import_osim", "import_osim_to_file", "write_spec_yaml", "dump_spec_yaml", "relative_meshes",
           "parse_units", "OsimImportError"]
