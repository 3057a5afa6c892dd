"""Reading the .osim XML: the file checked as an OpenSim 4 document, numbers and flags read from element text, Sets and socket paths.

``float()`` parses exactly as OpenSim's reader does (round to nearest), so
the numbers are the file's.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

from flycompile.importers.osim.errors import OsimImportError, tag


class Doc:
    """The parsed file (its path, name and root) and typed reads of child elements; errors name file and line."""

    def __init__(self, path: Path, root):
        self.path = path
        self.name = path.name
        self.root = root

    def err(self, message: str, el=None) -> OsimImportError:
        return OsimImportError(str(self.path), message, el)

    def floats(self, el, tag: str, n: Optional[int], default=None) -> Optional[tuple]:
        sub = el.find(tag)
        if sub is None or sub.text is None or not sub.text.strip():
            if default is None:
                raise self.err(f"missing <{tag}>", el)
            return tuple(default) if isinstance(default, (tuple, list)) else default
        text = sub.text.replace("(", " ").replace(")", " ").replace(",", " ")
        try:
            vals = tuple(float(x) for x in text.split())
        except ValueError:
            raise self.err(f"<{tag}> is not a list of numbers: {sub.text.strip()!r}", sub) from None
        if n is not None and len(vals) != n:
            raise self.err(f"<{tag}> needs {n} numbers, got {len(vals)}: {sub.text.strip()!r}", sub)
        for v in vals:
            if not math.isfinite(v):
                raise self.err(f"<{tag}> holds a non-finite number: {sub.text.strip()!r}", sub)
        return vals

    def num(self, el, tag: str, default: Optional[float] = None) -> float:
        v = self.floats(el, tag, 1, None if default is None else (default,))
        return v[0]

    def boolean(self, el, tag: str, default: bool) -> bool:
        sub = el.find(tag)
        if sub is None or sub.text is None or not sub.text.strip():
            return default
        t = sub.text.strip().lower()
        if t in ("true", "1"):
            return True
        if t in ("false", "0"):
            return False
        raise self.err(f"<{tag}> must be true or false, got {sub.text.strip()!r}", sub)

    def text(self, el, tag: str, default: str = "") -> str:
        sub = el.find(tag)
        return default if sub is None or sub.text is None else sub.text.strip()


def read_document(path: Path) -> tuple[Doc, object]:
    """Parse the file (comments dropped) and check it is an OpenSim 4 document; returns (Doc, its <Model>)."""
    from lxml import etree

    if not path.is_file():
        raise OsimImportError(str(path), "file not found" if not path.exists() else "not a file")
    try:
        tree = etree.parse(str(path), etree.XMLParser(remove_comments=True, remove_blank_text=True))
    except etree.XMLSyntaxError as e:
        line = e.lineno if getattr(e, "lineno", None) else "?"
        raise OsimImportError(f"{path}:{line}", f"not valid XML: {e.msg}") from None
    root = tree.getroot()
    doc = Doc(path, root)
    if tag(root) != "OpenSimDocument":
        raise doc.err(f"the root element is <{tag(root)}>, not <OpenSimDocument>: not an .osim file", root)
    version = root.get("Version", "")
    if not version.isdigit() or int(version) < 40000:
        raise doc.err(f"OpenSimDocument Version {version or '(none)'} is older than OpenSim 4.0; "
                      "open and save the model in OpenSim 4 first", root)
    model = root.find("Model")
    if model is None:
        raise doc.err("no <Model> element", root)
    return doc, model


def objects(el) -> list:
    """The components listed in a Set's <objects> (comments skipped)."""
    if el is None:
        return []
    objs = el.find("objects")
    return [c for c in (objs if objs is not None else []) if isinstance(c.tag, str)]


def children(el, holder: str) -> list:
    """The elements under ``el``'s child ``holder`` (e.g. a joint's <coordinates>), comments skipped."""
    h = el.find(holder)
    return [c for c in (h if h is not None else []) if isinstance(c.tag, str)]


def resolve(owner: str, ref: str) -> str:
    """OpenSim 4 socket path → absolute component path ('/bodyset/X'); relative paths start at the owner."""
    ref = ref.strip()
    parts = [] if ref.startswith("/") else [p for p in owner.split("/") if p]
    for seg in ref.split("/"):
        if seg in ("", "."):
            continue
        if seg == "..":
            if parts:
                parts.pop()
        else:
            parts.append(seg)
    return "/" + "/".join(parts)
