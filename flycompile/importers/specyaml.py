"""Writing spec data (plain dicts and lists) as clean, readable, deterministic YAML.

This module owns the *text form* of a spec that a program produced (an importer,
a curation script): the same data always gives byte-identical text, and reading
it back with any YAML 1.1 loader (PyYAML's ``safe_load``) gives exactly the same
numbers.

Layout rules (what a person reading the spec expects):

- top-level lists (``bodies``, ``joints``, ``muscles``, ...) are block
  sequences of block mappings (a list whose items are all short leaf mappings,
  such as ``landmarks``, keeps one flow mapping per item);
- short vectors (lists of scalars) are flow sequences ``[x, y, z]``;
- "leaf" mappings (whose values are scalars, vectors or other leaf mappings: a
  DoF, a path point, a mesh, an action, a provenance) are flow mappings
  ``{name: ..., axis: [...]}``, wrapped at item boundaries when long;
- floats are written with ``repr`` (shortest string that round-trips), with a
  ``.0`` added to the mantissa of exponent forms (``1.0e-05``) because YAML 1.1
  resolves ``1e-05`` to a string, not a float.

Comments can be attached to any element by its data path
(``{("muscles", 3): "text"}``); they are written on the lines above it.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Mapping, Optional

#: words YAML 1.1 resolves to booleans or null: always quote them as strings
_RESERVED = {"y", "n", "yes", "no", "on", "off", "true", "false", "null", "~", ""}
_PLAIN = re.compile(r"^[A-Za-z_][A-Za-z0-9_./+-]*$")

WIDTH = 110  # wrap flow mappings longer than this at item boundaries


def format_float(x: float) -> str:
    """repr-exact float text that YAML 1.1 loaders read back as the same float."""
    x = float(x)
    if math.isnan(x):
        return ".nan"
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    s = repr(x)
    if "e" in s:
        mant, exp = s.split("e")
        if "." not in mant:
            mant += ".0"
        if exp[0] not in "+-":  # repr always writes a sign; keep YAML 1.1's required sign regardless
            exp = "+" + exp
        s = f"{mant}e{exp}"
    return s


def format_scalar(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return format_float(v)
    if isinstance(v, str):
        if _PLAIN.match(v) and v.lower() not in _RESERVED:
            return v
        return json.dumps(v, ensure_ascii=False)  # a JSON string is a valid YAML double-quoted scalar
    if hasattr(v, "__float__"):  # numpy scalars
        return format_float(float(v))
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as a YAML scalar")


def _is_scalar(v) -> bool:
    return not isinstance(v, (dict, list, tuple))


def _is_vector(v) -> bool:
    return isinstance(v, (list, tuple)) and all(_is_scalar(x) for x in v)


def _is_leaf_mapping(v) -> bool:
    """A mapping of scalars, vectors and leaf mappings: written in flow style."""
    return isinstance(v, dict) and all(_is_scalar(x) or _is_vector(x) or _is_leaf_mapping(x) for x in v.values())


def _flow(v) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{format_scalar(k)}: {_flow(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_flow(x) for x in v) + "]"
    return format_scalar(v)


def _flow_wrapped(v: dict, first_col: int, cont_indent: int) -> list[str]:
    """A flow mapping split at top-level item boundaries so no line exceeds WIDTH (when items allow)."""
    items = [f"{format_scalar(k)}: {_flow(x)}" for k, x in v.items()]
    lines: list[str] = []
    cur = "{"
    col = first_col
    for i, it in enumerate(items):
        piece = it + ("}" if i == len(items) - 1 else ",")
        if cur not in ("{",) and col + len(cur) + 1 + len(piece) > WIDTH:
            lines.append(cur)
            cur = " " * cont_indent + piece
            col = 0
        else:
            cur = cur + ("" if cur == "{" else " ") + piece
    lines.append(cur)
    return lines


class _Writer:
    def __init__(self, comments: Mapping[tuple, str]):
        self.out: list[str] = []
        self.comments = {tuple(k): v for k, v in comments.items()}

    def comment(self, path: tuple, indent: int) -> None:
        text = self.comments.get(path)
        if text:
            for line in text.splitlines():
                self.out.append(" " * indent + ("# " + line if line else "#"))

    def mapping(self, d: dict, indent: int, path: tuple, first_prefix: Optional[str] = None) -> None:
        """Block mapping; `first_prefix` replaces the indentation of the first key (for '- ' items)."""
        for n, (k, v) in enumerate(d.items()):
            p = path + (k,)
            if first_prefix is None or n > 0:
                self.comment(p, indent)
            lead = (first_prefix if (first_prefix is not None and n == 0) else " " * indent) + f"{format_scalar(k)}:"
            if _is_scalar(v):
                self.out.append(f"{lead} {format_scalar(v)}")
            elif _is_vector(v):
                self.out.append(f"{lead} {_flow(v)}")
            elif isinstance(v, dict) and not v:
                self.out.append(f"{lead} {{}}")
            elif _is_leaf_mapping(v):
                lines = _flow_wrapped(v, len(lead) + 1, indent + 2)
                self.out.append(f"{lead} {lines[0]}")
                self.out.extend(lines[1:])
            elif isinstance(v, dict):
                self.out.append(lead)
                self.mapping(v, indent + 2, p)
            else:  # a list holding mappings or lists
                self.out.append(lead)
                self.sequence(list(v), indent + 2, p)

    def sequence(self, items: list, indent: int, path: tuple, flow: bool = True) -> None:
        for i, it in enumerate(items):
            p = path + (i,)
            self.comment(p, indent)
            lead = " " * indent + "- "
            if _is_scalar(it) or _is_vector(it):
                self.out.append(lead + _flow(it))
            elif isinstance(it, dict) and it and flow and _is_leaf_mapping(it):
                lines = _flow_wrapped(it, len(lead), indent + 3)
                self.out.append(lead + lines[0])
                self.out.extend(lines[1:])
            elif isinstance(it, dict):
                self.mapping(it, indent + 2, p, first_prefix=lead)
            else:
                raise TypeError(f"nested lists of lists are not supported at {path + (i,)}")


def dump_spec_yaml(data: dict, *, header: str = "", comments: Mapping[tuple, str] | None = None) -> str:
    """The YAML text of spec data (see the module docstring for the layout)."""
    w = _Writer(comments or {})
    if header:
        for line in header.strip("\n").splitlines():
            w.out.append("# " + line if line else "#")
    for n, (k, v) in enumerate(data.items()):
        p = (k,)
        top_list = isinstance(v, (list, tuple)) and not _is_vector(v)
        if top_list and n > 0:
            w.out.append("")  # a blank line before each top-level list, for reading
        if top_list:
            w.comment(p, 0)
            w.out.append(f"{format_scalar(k)}:")
            # one style per top-level list: flow items only if every item is a short leaf mapping
            flow = all(_is_leaf_mapping(it) and len(_flow(it)) <= 2 * WIDTH for it in v)
            w.sequence(list(v), 2, p, flow=flow)
        else:
            w.mapping({k: v}, 0, ())
    return "\n".join(w.out) + "\n"


def write_spec_yaml(data: dict, path: str | Path, *, header: str = "", comments: Mapping[tuple, str] | None = None) -> Path:
    """Write spec data as YAML atomically; same data -> byte-identical file."""
    from flycompile.io import atomic_write_text

    return atomic_write_text(path, dump_spec_yaml(data, header=header, comments=comments))


__all__ = ["dump_spec_yaml", "write_spec_yaml", "format_float", "format_scalar"]
