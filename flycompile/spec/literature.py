"""Literature roles of a species' muscles: a data file kept beside the species' specs, its format and how it is found.

A species' ``data/`` folder beside its specs (e.g. ``specs/drosophila/data/``) may hold ``literature_roles.yaml``: for each muscle, by
its name in the specs, the role the literature gives it (verbatim), optionally its number in the
literature's numbering and the roles a spec declares as actions from it, with one ``source`` for
the table.  Generic code (the ``momentarms`` sign table) reads it through
:func:`literature_roles_beside`, so no species' muscle names live in flycompile; a spec with no
such file beside it simply has no literature roles.
"""

from __future__ import annotations

from pathlib import Path

import pydantic
import yaml
from pydantic import Field, field_validator

from flycompile.errors import FlycompileError
from flycompile.spec.language import StrictModel

FILE_NAME = "literature_roles.yaml"


class MuscleRole(StrictModel):
    """One muscle's entry."""

    role: str = Field(description="the role as the source writes it, verbatim, e.g. 'coxa promotion (swing)'")
    number: str = Field(default="", description="the muscle's number in the source's numbering (e.g. Miller's)")
    declared: tuple[str, ...] = Field(default=(), description="the roles a spec declares as actions, read from `role`")

    @field_validator("number", mode="before")
    @classmethod
    def _number_text(cls, v):
        return str(v) if isinstance(v, int) and not isinstance(v, bool) else v


class LiteratureRoles(StrictModel):
    """The whole file: the source of the table and one entry per muscle."""

    source: str = Field(description="citation of the roles, e.g. 'Soler et al. 2004; Azevedo et al. 2024'")
    note: str = Field(default="", description="where the table was taken from, and how")
    muscles: dict[str, MuscleRole]

    def roles(self) -> dict[str, str]:
        """{muscle: literature role}."""
        return {name: entry.role for name, entry in self.muscles.items()}

    def role(self, muscle: str) -> str:
        """The literature role of a muscle, '' when the table does not name it."""
        entry = self.muscles.get(muscle)
        return entry.role if entry is not None else ""


def load_literature_roles(path: str | Path) -> LiteratureRoles:
    """Read and check a literature-roles file; errors name the file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as e:
        raise FlycompileError(f"{path}: cannot read the literature roles: {e}") from None
    try:
        return LiteratureRoles.model_validate(data)
    except pydantic.ValidationError as e:
        lines = [f"{'.'.join(str(x) for x in err['loc'])}: {err['msg']}" for err in e.errors()]
        raise FlycompileError(f"{path}: invalid literature roles:\n  " + "\n  ".join(lines)) from None


def literature_roles_beside(spec_file: str | Path | None) -> tuple[LiteratureRoles | None, Path | None]:
    """The literature roles kept beside a spec file (``data/literature_roles.yaml``, found as every species data
    file is: :func:`flycompile.spec.sidecar.find_sidecar`, also beside the specs it extends), and that file;
    (None, None) when there are none."""
    from flycompile.spec.sidecar import find_sidecar

    path = find_sidecar(spec_file, FILE_NAME) if spec_file else None
    if path is None:
        return None, None
    return load_literature_roles(path), path
