"""YAML loading that remembers where every value was written (file:line:column).

Returns plain Python data plus a map from data paths (tuples of keys and list
indices) to :class:`~flycompile.errors.Location`, so that any later error about
``muscles[3].path[0].body`` can point at the line the user wrote.

A file that is not a readable YAML text is an input error with its position, never a crash:
binary data (a NUL byte), another encoding than UTF-8 (UTF-16, latin-1: the first byte that is not
UTF-8), characters YAML or XML cannot carry (control characters, also when written as escapes in a
quoted string: every name and text ends up in an XML file), a recursive alias (``&a [*a]``), an
alias bomb (more than :data:`MAX_NODES` values after expanding aliases), nesting deeper than
Python's recursion limit, keys that are not plain scalars, and scalars PyYAML cannot construct
(``2001-13-45`` as a date).
"""

from __future__ import annotations

from pathlib import Path

import yaml

from flycompile.errors import Location, Problem, SpecError

Locs = dict[tuple, Location]

#: values (after expanding aliases) a spec may hold: the whole drosophila fly has ~10^4; an alias bomb has 10^9
MAX_NODES = 1_000_000
_UTF16_BOMS = (b"\xff\xfe", b"\xfe\xff")


def _xml_bad_char(text: str) -> int:
    """Index of the first character XML 1.0 cannot carry (C0 controls but tab/LF/CR, surrogates, U+FFFE/FFFF), or -1."""
    for i, c in enumerate(text):
        o = ord(c)
        if (o < 0x20 and c not in "\t\n\r") or 0xD800 <= o <= 0xDFFF or o in (0xFFFE, 0xFFFF):
            return i
    return -1


def _line_col(data, index: int) -> tuple[int, int]:
    """1-based line and column of `index` in a str or bytes."""
    nl = "\n" if isinstance(data, str) else b"\n"
    line = data.count(nl, 0, index) + 1
    return line, index - (data.rfind(nl, 0, index) + 1) + 1


def _read_text(path: Path, file: str) -> str:
    """The file as text: UTF-8 (a BOM allowed); anything else a SpecError with the position of the first bad byte."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise SpecError([Problem((), f"file not found: {file}")]) from None
    except IsADirectoryError:
        raise SpecError([Problem((), f"{file} is a folder, not a spec file")]) from None
    except OSError as e:
        raise SpecError([Problem((), f"cannot read {file}: {e.strerror}")]) from None
    if raw.startswith(_UTF16_BOMS):
        raise SpecError([Problem((), "the file is UTF-16 encoded; save it as UTF-8 (a spec is a UTF-8 YAML text)",
                                 Location(file, 1, 1))])
    nul = raw.find(b"\x00")
    if nul >= 0:
        line, col = _line_col(raw, nul)
        hint = ("it looks UTF-16 encoded; save it as UTF-8" if raw[1:2] == b"\x00" or raw[:1] == b"\x00"
                else "this is binary data, not a YAML text")
        raise SpecError([Problem((), f"NUL byte at byte {nul}: {hint}", Location(file, line, col))])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line, col = _line_col(raw, e.start)
        raise SpecError([Problem((), f"not UTF-8: byte 0x{raw[e.start]:02x} at byte {e.start} cannot be decoded "
                                 "(latin-1 or another encoding?); save the file as UTF-8", Location(file, line, col))]) \
            from None
    if text.startswith("\ufeff"):
        text = text[1:]
    bad = _xml_bad_char(text)
    if bad >= 0:
        line, col = _line_col(text, bad)
        raise SpecError([Problem((), f"control character U+{ord(text[bad]):04X} in the text: a spec may hold only "
                                 "printable characters, tabs and line breaks", Location(file, line, col))])
    return text


# libyaml's C parser when available (5x faster on the foreleg spec); node marks are the same
class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    pass


def _mark(file: str, node) -> Location:
    return Location(file, node.start_mark.line + 1, node.start_mark.column + 1)


def _scalar(node, path: tuple, file: str, loader: _Loader):
    try:
        value = loader.construct_object(node, deep=True)
    except yaml.YAMLError:
        raise
    except (ValueError, TypeError, OverflowError) as e:  # e.g. the date 2001-13-45
        raise SpecError([Problem(path, f"cannot read the value {node.value!r}: {e}", _mark(file, node))]) from None
    if isinstance(value, str) and (bad := _xml_bad_char(value)) >= 0:
        raise SpecError([Problem(path, f"control character U+{ord(value[bad]):04X} in a text (an escape in a quoted "
                                 "string?): names and texts are written to XML, which cannot carry it",
                                 _mark(file, node))])
    if isinstance(value, (bytes, bytearray)):
        raise SpecError([Problem(path, "binary (!!binary) values are not part of the spec language",
                                 _mark(file, node))])
    return value


def _build(node, path: tuple, file: str, locs: Locs, loader: _Loader, stack: set, count: list):
    locs[path] = _mark(file, node)
    count[0] += 1
    if count[0] > MAX_NODES:
        raise SpecError([Problem(path, f"the file expands to more than {MAX_NODES:,} values (aliases of aliases?)",
                                 _mark(file, node))])
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        if id(node) in stack:
            raise SpecError([Problem(path, "recursive YAML alias: this value contains itself", _mark(file, node))])
        stack.add(id(node))
    try:
        if isinstance(node, yaml.MappingNode):
            out = {}
            for knode, vnode in node.value:
                if not isinstance(knode, yaml.ScalarNode):
                    raise SpecError([Problem(path, "a key must be a plain name, not a list or mapping",
                                             _mark(file, knode))])
                key = _scalar(knode, path, file, loader)
                try:
                    hash(key)
                except TypeError:
                    raise SpecError([Problem(path, "a key must be a plain name", _mark(file, knode))]) from None
                if key == "<<" or knode.tag == "tag:yaml.org,2002:merge":
                    raise SpecError([Problem(path, "YAML merge keys (<<) are not supported in specs; use `extends:`",
                                             _mark(file, knode))])
                if key in out:
                    raise SpecError([Problem(path + (key,), f"duplicate key '{key}'", _mark(file, knode))])
                # the key's own line is where a user looks for an unknown/duplicate key
                out[key] = _build(vnode, path + (key,), file, locs, loader, stack, count)
                locs[path + (key, "__key__")] = _mark(file, knode)
            return out
        if isinstance(node, yaml.SequenceNode):
            return [_build(v, path + (i,), file, locs, loader, stack, count) for i, v in enumerate(node.value)]
        return _scalar(node, path, file, loader)
    finally:
        stack.discard(id(node))


def load_yaml(path: str | Path) -> tuple[object, Locs]:
    """Parse a YAML file into (data, locations); a syntax error becomes a SpecError with its position."""
    path = Path(path)
    file = str(path)
    text = _read_text(path, file)
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            raise SpecError([Problem((), "the file is empty", Location(file, 1, 1))])
        locs: Locs = {}
        data = _build(node, (), file, locs, loader, set(), [0])
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        loc = Location(file, mark.line + 1, mark.column + 1) if mark else None
        what = " ".join(x for x in (e.context, e.problem) if x)
        raise SpecError([Problem((), f"YAML syntax error: {what}", loc)]) from None
    except yaml.reader.ReaderError as e:  # a character YAML cannot read (the reader gives a character index)
        line, col = _line_col(text, e.position)
        raise SpecError([Problem((), f"YAML cannot read this file: {e.reason} "
                                 f"(character {e.character!r})", Location(file, line, col))]) from None
    except yaml.YAMLError as e:
        raise SpecError([Problem((), f"YAML error: {e}", Location(file, 1, 1))]) from None
    except RecursionError:
        raise SpecError([Problem((), "the YAML is nested too deeply to be a spec", Location(file, 1, 1))]) from None
    finally:
        loader.dispose()
    return data, locs


def locate(locs: Locs, path: tuple, *, key: bool = False):
    """The location of the longest prefix of `path` that exists (the key's position when key=True)."""
    if key and path + ("__key__",) in locs:
        return locs[path + ("__key__",)]
    p = tuple(path)
    while p:
        if p in locs:
            return locs[p]
        if p[:-1] + (p[-1], "__key__") in locs:
            return locs[p[:-1] + (p[-1], "__key__")]
        p = p[:-1]
    return locs.get(())
