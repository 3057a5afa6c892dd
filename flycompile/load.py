"""Loading a spec file: YAML with positions, `extends:` composition, pydantic validation, semantic checks.

``load_spec(path)`` is the one edge where user input is validated; everything
downstream trusts the returned :class:`~flycompile.spec.Spec`.  Every problem
becomes a :class:`~flycompile.errors.Problem` carrying file:line:column.
"""

from __future__ import annotations

import types
import typing
from dataclasses import dataclass
from pathlib import Path

import pydantic
from pydantic import BaseModel

from .errors import Location, Problem, SpecError, format_path, suggest
from .spec import Spec
from .yamlpos import Locs, load_yaml, locate

#: lists of named elements that `extends:` merges by name
NAMED_LISTS = ("bodies", "joints", "muscles", "landmarks")


@dataclass(frozen=True)
class LoadedSpec:
    spec: Spec
    locs: Locs
    path: Path  # the file the user named

    def where(self, path: tuple) -> Location | None:
        return locate(self.locs, path)


def _absolutise_meshes(data: dict, base: Path) -> None:
    """Mesh paths are relative to the file that wrote them; make them absolute before merging files."""
    for body in data.get("bodies") or []:
        if isinstance(body, dict):
            for mesh in body.get("meshes") or []:
                if isinstance(mesh, dict) and isinstance(mesh.get("file"), str):
                    p = Path(mesh["file"])
                    if not p.is_absolute():
                        mesh["file"] = str((base / p).resolve())


def _shift_locs(locs: Locs, old: tuple, new: tuple, out: Locs) -> None:
    n = len(old)
    for k, v in locs.items():
        if k[:n] == old:
            out[new + k[n:]] = v


def _deep_merge(base, over):
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = _deep_merge(base[k], v) if k in base else v
        return out
    return over


def _merge(parent: dict, plocs: Locs, child: dict, clocs: Locs) -> tuple[dict, Locs]:
    """Child overrides parent: scalars and nested lists replace, named lists merge by `name`."""
    data: dict = {}
    locs: Locs = {(): clocs.get((), plocs.get(()))}
    for key in list(parent) + [k for k in child if k not in parent]:
        if key == "extends":
            continue
        if key in NAMED_LISTS and isinstance(parent.get(key), list) and isinstance(child.get(key), list):
            merged: list = []
            index: dict = {}
            for i, item in enumerate(parent[key]):
                nm = item.get("name") if isinstance(item, dict) else None
                if nm is not None:
                    index[nm] = len(merged)
                _shift_locs(plocs, (key, i), (key, len(merged)), locs)
                merged.append(item)
            for i, item in enumerate(child[key]):
                nm = item.get("name") if isinstance(item, dict) else None
                if nm is not None and nm in index:
                    j = index[nm]
                    merged[j] = _deep_merge(merged[j], item)
                    _shift_locs(clocs, (key, i), (key, j), locs)
                else:
                    _shift_locs(clocs, (key, i), (key, len(merged)), locs)
                    merged.append(item)
            data[key] = merged
            _shift_locs(clocs, (key,), (key,), locs) if (key,) in clocs else None
            continue
        if key in child:
            base = parent.get(key)
            data[key] = _deep_merge(base, child[key]) if isinstance(base, dict) else child[key]
            if isinstance(base, dict):
                _shift_locs(plocs, (key,), (key,), locs)
            _shift_locs(clocs, (key,), (key,), locs)
        else:
            data[key] = parent[key]
            _shift_locs(plocs, (key,), (key,), locs)
    return data, locs


def load_raw(path: str | Path, _chain: tuple = ()) -> tuple[dict, Locs]:
    """Read a spec file and everything it extends, merged, without validation."""
    path = Path(path).resolve()
    data, locs = load_yaml(path)
    if not isinstance(data, dict):
        raise SpecError([Problem((), "a spec must be a mapping of keys (name, units, bodies, ...)", locs.get(()))])
    _absolutise_meshes(data, path.parent)
    ext = data.get("extends")
    if ext is None:
        return data, locs
    if not isinstance(ext, str):
        raise SpecError([Problem(("extends",), "must be a file path", locate(locs, ("extends",)))])
    target = (path.parent / ext).resolve()
    if target == path or target in _chain:
        cycle = " -> ".join(str(p) for p in (*_chain, path, target))
        raise SpecError([Problem(("extends",), f"extends cycle: {cycle}", locate(locs, ("extends",)))])
    if not target.is_file():
        raise SpecError([Problem(("extends",), f"extended spec not found: {ext} (looked for {target})", locate(locs, ("extends",)))])
    parent, plocs = load_raw(target, _chain + (path,))
    return _merge(parent, plocs, data, locs)


# ---------------------------------------------------------------- pydantic errors

def _unwrap(tp):
    """The BaseModel (or None) behind Optional[...]/list[...]/Union annotations."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        for a in typing.get_args(tp):
            m = _unwrap(a)
            if m is not None:
                return m
        return None
    if origin in (list, tuple):
        args = typing.get_args(tp)
        return _unwrap(args[0]) if args else None
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return tp
    return None


def _model_at(path: tuple):
    model = Spec
    for p in path:
        if isinstance(p, int):
            continue
        if model is None or p not in model.model_fields:
            return None
        model = _unwrap(model.model_fields[p].annotation)
    return model


def _data_path(data, loc: tuple) -> tuple:
    """Drop pydantic's union-member tags ('float', 'Quantity', ...) from an error location."""
    out: list = []
    node = data
    for p in loc:
        if isinstance(node, dict) and p in node:
            node = node[p]
        elif isinstance(node, list) and isinstance(p, int) and 0 <= p < len(node):
            node = node[p]
        elif isinstance(p, int) and isinstance(node, list):
            node = None  # a missing item of a too-short vector
        elif isinstance(p, str) and isinstance(node, dict) and (m := _model_at(tuple(out))) is not None and p in m.model_fields:
            node = None  # a missing field
        else:
            continue
        out.append(p)
    return tuple(out)


def _describe(err: dict, path: tuple, data) -> str:
    typ = err["type"]
    if typ == "extra_forbidden":
        model = _model_at(path[:-1])
        valid = list(model.model_fields) if model else []
        return suggest(str(path[-1]), valid, "key")
    if typ == "missing":
        if path and isinstance(path[-1], int):
            return f"expected more items: item {path[-1]} is missing (wrong vector length?)"
        return f"missing required field '{path[-1]}'"
    if typ in ("too_long", "too_short", "tuple_type") and "ctx" in err:
        ctx = err["ctx"]
        exp = ctx.get("max_length", ctx.get("min_length"))
        return f"wrong length: {err['msg']} (expected {exp})"
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    got = err.get("input")
    if typ not in ("model_type",) and not isinstance(got, (dict, list)) and "got" not in msg:
        msg += f" (got {got!r})"
    return msg


def _pydantic_problems(e: pydantic.ValidationError, data, locs: Locs) -> list[Problem]:
    problems = []
    seen = set()
    # A field declared as `float | Quantity` fails twice (once per member); keep the first message per path
    for err in e.errors():
        path = _data_path(data, tuple(err["loc"]))
        if path in seen:
            continue
        seen.add(path)
        problems.append(Problem(path, _describe(err, path, data), locate(locs, path, key=err["type"] == "extra_forbidden")))
    return problems


def load_spec(path: str | Path) -> LoadedSpec:
    """Load, compose and validate a spec; raises SpecError listing every problem with its position."""
    from .validate import semantic_problems

    data, locs = load_raw(path)
    data.pop("extends", None)
    try:
        spec = Spec.model_validate(data)
    except pydantic.ValidationError as e:
        raise SpecError(_pydantic_problems(e, data, locs)) from None
    problems = [Problem(p, m, locate(locs, p)) for p, m in semantic_problems(spec)]
    if problems:
        raise SpecError(problems)
    return LoadedSpec(spec=spec, locs=locs, path=Path(path))


__all__ = ["load_spec", "load_raw", "LoadedSpec", "format_path"]
