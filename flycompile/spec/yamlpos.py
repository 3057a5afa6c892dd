"""YAML loading that remembers where every value was written (file:line:column).

Returns plain Python data plus a map from data paths (tuples of keys and list
indices) to :class:`~flycompile.errors.Location`, so that any later error about
``muscles[3].path[0].body`` can point at the line the user wrote.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from flycompile.errors import Location, Problem, SpecError

Locs = dict[tuple, Location]


# libyaml's C parser when available (5x faster on the foreleg spec); node marks are the same
class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    pass


def _build(node, path: tuple, file: str, locs: Locs, loader: _Loader):
    locs[path] = Location(file, node.start_mark.line + 1, node.start_mark.column + 1)
    if isinstance(node, yaml.MappingNode):
        out = {}
        for knode, vnode in node.value:
            key = loader.construct_object(knode, deep=True)
            if key in out:
                loc = Location(file, knode.start_mark.line + 1, knode.start_mark.column + 1)
                raise SpecError([Problem(path + (key,), f"duplicate key '{key}'", loc)])
            # the key's own line is where a user looks for an unknown/duplicate key
            out[key] = _build(vnode, path + (key,), file, locs, loader)
            locs[path + (key, "__key__")] = Location(file, knode.start_mark.line + 1, knode.start_mark.column + 1)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_build(v, path + (i,), file, locs, loader) for i, v in enumerate(node.value)]
    return loader.construct_object(node, deep=True)


def load_yaml(path: str | Path) -> tuple[object, Locs]:
    """Parse a YAML file into (data, locations); a syntax error becomes a SpecError with its position."""
    path = Path(path)
    file = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError([Problem((), f"file not found: {file}")]) from None
    except OSError as e:
        raise SpecError([Problem((), f"cannot read {file}: {e.strerror}")]) from None
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            raise SpecError([Problem((), "the file is empty", Location(file, 1, 1))])
        locs: Locs = {}
        data = _build(node, (), file, locs, loader)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        loc = Location(file, mark.line + 1, mark.column + 1) if mark else None
        what = " ".join(x for x in (e.context, e.problem) if x)
        raise SpecError([Problem((), f"YAML syntax error: {what}", loc)]) from None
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
