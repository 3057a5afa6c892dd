"""Every bundled spec file validates against the committed JSON Schema (what a schema-aware editor checks); the species'
data files kept beside the specs (literature_roles.yaml) are not specs, and validate as their own format."""

import json
from pathlib import Path

import pytest
import yaml

from flycompile.spec.literature import FILE_NAME as LITERATURE_ROLES
from flycompile.spec.literature import load_literature_roles

jsonschema = pytest.importorskip("jsonschema")

ROOT = Path(__file__).resolve().parents[2]
DATA_FILES = ("params.yaml", LITERATURE_ROLES)  # a template's parameters; a species' literature roles
# species data files (specs/<species>/data/, flycompile.spec.sidecar) and template parameters are not specs
SPECS = sorted(p for p in (ROOT / "specs").rglob("*.yaml") if p.name not in DATA_FILES and "data" not in p.parent.parts)
ROLE_FILES = sorted((ROOT / "specs").rglob(LITERATURE_ROLES))


@pytest.fixture(scope="module")
def schema():
    return json.loads((ROOT / "schemas" / "spec.schema.json").read_text())


@pytest.mark.parametrize("path", SPECS, ids=lambda p: str(p.relative_to(ROOT)))
def test_bundled_spec_matches_schema(schema, path):
    jsonschema.validate(yaml.safe_load(path.read_text()), schema)


def test_species_literature_roles_are_valid():
    assert ROLE_FILES, "specs/drosophila/data/literature_roles.yaml is bundled"
    for path in ROLE_FILES:
        roles = load_literature_roles(path)
        assert roles.source and roles.muscles, path


def test_schema_rejects_a_spec_without_bodies_or_composition(schema):
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"name": "x", "units": {"length": "mm"}}, schema)


def test_entries_may_be_partial_only_in_a_file_that_extends(schema):
    # a joint restated by name without its parent and child (its dofs list is replaced whole, so it is complete)
    partial = {"name": "j", "dofs": [{"name": "q", "axis": [0, 0, 1], "range": [-1, 1], "default": 0.0}]}
    jsonschema.validate({"name": "x", "extends": "base.yaml", "joints": [partial]}, schema)
    with pytest.raises(jsonschema.ValidationError, match="required"):
        jsonschema.validate({"name": "x", "units": {"length": "mm"}, "bodies": [{"name": "a"}]}, schema)
