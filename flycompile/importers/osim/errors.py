"""The importer's error (file, line and element named) and the tag of an XML element without its namespace."""

from __future__ import annotations

from flycompile.errors import FlycompileError


class OsimImportError(FlycompileError):
    """An .osim file cannot be imported: names the file, the line and the element."""

    def __init__(self, file: str, message: str, element=None):
        self.file = str(file)
        self.element = element
        where = self.file
        if element is not None:
            line = getattr(element, "sourceline", None)
            if line:
                where += f":{line}"
            name = element.get("name")
            what = f"{tag(element)} '{name}'" if name else tag(element)
            message = f"{what}: {message}"
        super().__init__(f"{where}: {message}")


def tag(el) -> str:
    t = el.tag
    return t.split("}", 1)[-1] if isinstance(t, str) else str(t)
