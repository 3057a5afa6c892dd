"""The plugin interface and registry: backends and experiments found through entry points, loaded lazily by name.

Entry-point groups: ``flycompile.backends`` and ``flycompile.experiments``.
A backend is a class with ``name``, ``suffix`` and ``compile(model, options) -> Artifact``
(optionally ``check(path) -> str``, ``options`` documenting the ``CompileOptions.extra`` settings it
reads as :class:`Option` s, and hooks found by name such as ``report_muscles(model) -> str``);
built-in backends use only this public API.  The plugin contract (backends and experiments, what is
public) is documented in docs/plugins.md.
"""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, ClassVar, Mapping

from flycompile.errors import FlycompileError, UnknownPluginError

GROUPS = {"backend": "flycompile.backends", "experiment": "flycompile.experiments"}


@dataclass(frozen=True)
class Artifact:
    """Compiled output: file name -> bytes, the main model first; meshes alongside."""

    files: dict[str, bytes]
    main: str

    def write(self, outdir: str | Path) -> list[Path]:
        """Write every file atomically (temporary file, then rename); returns the paths, main first."""
        from flycompile.io import atomic_write_bytes

        outdir = Path(outdir)
        written = []
        for name in [self.main] + [n for n in self.files if n != self.main]:
            p = outdir / name
            atomic_write_bytes(p, self.files[name])
            written.append(p)
        return written


@dataclass(frozen=True)
class CompileOptions:
    """Options shared by backends; backends read only what they understand."""

    timestep: float = 1e-4  # s
    mesh_dir: str = "meshes"  # folder (relative to the main file) the meshes are written to
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Option:
    """One backend-specific setting of ``CompileOptions.extra``: its default, its valid values (if a fixed set), what it does.

    A backend lists the settings it reads in ``Backend.options`` (name -> Option), so the value set and the
    default are defined once, by the backend, and other code (the sim layer, the docs) reads them from there.
    """

    default: Any
    help: str
    choices: tuple | None = None


class Backend:
    """Base class (optional) for backends."""

    name: ClassVar[str]
    suffix: ClassVar[str]
    options: ClassVar[Mapping[str, Option]] = {}  # the CompileOptions.extra settings this backend reads

    def option(self, options: CompileOptions | None, key: str):
        """The value of the documented setting `key` in ``options.extra`` (its default when absent), checked against its choices."""
        opt = self.options[key]
        value = ((options.extra if options is not None else None) or {}).get(key, opt.default)
        if opt.choices is not None and value not in opt.choices:
            raise FlycompileError(f"unknown {key} '{value}' (CompileOptions.extra['{key}']). "
                                  f"Available: {', '.join(map(str, opt.choices))}")
        return value

    def compile(self, model, options: CompileOptions | None = None) -> Artifact:  # pragma: no cover - interface
        raise NotImplementedError

    def check(self, path: str | Path) -> str:
        """Load the written main file in its engine (if installed); return a one-line report or raise."""
        return "no check available"


def _entry_points(kind: str) -> dict[str, metadata.EntryPoint]:
    return dict(_scan(GROUPS[kind], kind, tuple(sys.path)))


@functools.lru_cache(maxsize=16)
def _scan(group: str, kind: str, path: tuple[str, ...]) -> tuple[tuple[str, metadata.EntryPoint], ...]:
    """The group's entry points, read once per ``sys.path`` (the lazily filled registry).

    Reading the installed distributions' metadata costs ~10-30 ms, and simulations look the backend's options up
    on every actuation they build; keyed on ``sys.path`` so a folder added at run time (a plugin installed into a
    temporary folder, as the tests do) is seen.
    """
    found: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=group):
        if ep.name in found and found[ep.name].value != ep.value:
            raise UnknownPluginError(
                f"two {kind}s named '{ep.name}': {found[ep.name].value} and {ep.value}; uninstall one")
        found[ep.name] = ep
    return tuple(found.items())


def available(kind: str) -> list[str]:
    return sorted(_entry_points(kind))


def describe(kind: str) -> list[tuple[str, str]]:
    return [(n, ep.value) for n, ep in sorted(_entry_points(kind).items())]


def load(kind: str, name: str):
    """The plugin class registered under `name`; unknown names list what is available."""
    eps = _entry_points(kind)
    if name not in eps:
        import difflib

        close = difflib.get_close_matches(name, list(eps), n=1)
        hint = f" Did you mean '{close[0]}'?" if close else ""
        raise UnknownPluginError(f"Unknown {kind} '{name}'.{hint} Available: {', '.join(sorted(eps)) or '(none)'}")
    return eps[name].load()


def backend(name: str):
    return load("backend", name)()


def experiment(name: str):
    return load("experiment", name)()
