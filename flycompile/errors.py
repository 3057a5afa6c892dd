"""Error types that reach the user: each names where (file:line:column), what, and the valid choices."""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Iterable, Optional, Sequence


@dataclass(frozen=True)
class Location:
    file: str
    line: int  # 1-based
    column: int  # 1-based

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"


def format_path(path: Sequence) -> str:
    """('muscles', 3, 'path', 0, 'body') -> 'muscles[3].path[0].body'."""
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out or "<root>"


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a spec."""

    path: tuple
    message: str
    location: Optional[Location] = None

    def __str__(self) -> str:
        where = f"{self.location}: " if self.location else ""
        field = f"{format_path(self.path)}: " if self.path else ""
        return f"{where}{field}{self.message}"


class FlycompileError(Exception):
    """Base of every error flycompile reports to a user (the CLI prints it, exit 1)."""


class SpecError(FlycompileError):
    """A spec is invalid; carries every problem found."""

    def __init__(self, problems: Iterable[Problem]):
        self.problems = list(problems)
        super().__init__(str(self))

    def __str__(self) -> str:
        n = len(self.problems)
        head = f"invalid spec ({n} problem{'s' if n != 1 else ''}):"
        return "\n".join([head] + [f"  {p}" for p in self.problems])


class UnknownPluginError(FlycompileError):
    pass


def _plural(what: str) -> str:
    # body -> bodies, key -> keys
    return what[:-1] + "ies" if what.endswith("y") and what[-2:-1] not in "aeiou" else what + "s"


def suggest(name: str, choices: Iterable[str], what: str) -> str:
    """"unknown body 'X'. Did you mean 'Y'? Valid bodies: A, B" (choices listed in given order)."""
    choices = list(choices)
    msg = f"unknown {what} '{name}'."
    close = difflib.get_close_matches(name, choices, n=1, cutoff=0.6)
    if close:
        msg += f" Did you mean '{close[0]}'?"
    shown = ", ".join(choices) if choices else "(none)"
    return msg + f" Valid {_plural(what)}: {shown}"
