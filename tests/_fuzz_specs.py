"""The spec fuzzer's machinery, shared by tests/spec/test_fuzz_specs.py (a CI-sized run) and benchmarks/fuzz_specs.py.

A *case* is one mutation of a bundled spec (:data:`BASES`), drawn by the hypothesis strategy :func:`cases`:

* on the data: a deleted key, a value of another type, a number made NaN, ±inf, negative, 0, huge,
  subnormal or 1000x off, a renamed element (empty, spaces, characters engines refuse, another element's
  name), a duplicated list item, a changed unit;
* on the text: a broken YAML token, flipped bytes, a truncation, another encoding (UTF-16, latin-1,
  cp1252), binary junk, a recursive alias or an alias bomb.

:func:`run_case` validates the mutated file (``flycompile.load_model``, what ``flycompile validate`` runs)
and, when it is accepted, compiles it to both targets in memory, loads the MJCF in MuJoCo and runs
``mj_forward`` and 200 steps from the default pose, and (``osim=True``, when opensim is installed) loads the
.osim in OpenSim (``initSystem``, every muscle's length).  The outcome is one of :data:`OUTCOMES`:
``clean error`` and ``valid`` are fine; the others are bugs of the validator (or of the code behind it).
"""

from __future__ import annotations

import copy
import math
import tempfile
from pathlib import Path

import yaml
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]

#: the bundled specs (specs/**/*.yaml but data/, params.yaml and the species tables), with how often a case uses
#: each (compiling the 15-muscle foreleg takes ~0.7 s, the tiny leg ~0.15 s: the CI run leans on the small ones)
BASES = {
    "specs/tiny/two_link.yaml": 6,
    "specs/stick_insect/foreleg.yaml": 3,
    "specs/drosophila/foreleg.yaml": 2,
    "specs/drosophila/foreleg_fitted.yaml": 1,
    "specs/drosophila/foreleg_fitted_right.yaml": 1,
    "specs/drosophila/midleg.yaml": 1,
    "specs/drosophila/hindleg.yaml": 1,
}
#: composed specs (include:), slow to compile: the long run only
LONG_BASES = {"specs/drosophila/fly.yaml": 1}

OUTCOMES = ("clean error", "valid", "internal error", "accepted, compile fails", "engine refuses", "non-finite")
BAD = OUTCOMES[2:]

NUMBERS = [math.nan, math.inf, -math.inf, 0.0, -1.0, 5e-324, 1e-30, 1e-300, 1e30, 1e300, 1e308, -1e308,
           2.0 ** 1023, 1e6, 1e-6, 1e15, math.pi / 2, math.pi, 100.0]
NAMES = ["", " ", "a b", "a/b", "a*b", "a+b", "a\\b", "a--b", "-a", ".", "..", "ground", "world", "é", "名前",
         "x" * 300, "0", "a.b", "a:b", "a\tb"]
OTHER_TYPES = [None, True, False, "abc", "1.5", "yes", [], {}, [1, 2], {"value": 1}, 7, -3, [[1]], "nan"]
YAML_JUNK = ["\n", ":", ": :", "[", "]", "{", "}", "- ", "&a ", "*a", "*nope ", "!!python/object:os.system ",
             "\t", "'", '"', "? ", "%YAML 1.1\n", "---\n", "...\n", "\x00", "\x07", "\\u0001", "&x [*x]",
             "!!binary aGk= ", "<<: *a\n", "2001-13-45", "0x1F", "1e400", ".nan", "~"]
ENCODINGS = ["utf-16", "utf-16-le", "utf-16-be", "latin-1", "cp1252", "utf-32", "utf-8-sig"]


# ---------------------------------------------------------------- the base specs, composable from anywhere

def _absolute(data: dict, folder: Path) -> dict:
    """Relative file references of spec data (extends, include specs, meshes) made absolute, so a mutation
    written to any folder reads the same files."""
    data = copy.deepcopy(data)
    if isinstance(data.get("extends"), str):
        data["extends"] = str((folder / data["extends"]).resolve())
    for inc in data.get("include") or []:
        if isinstance(inc, dict) and isinstance(inc.get("spec"), str):
            inc["spec"] = str((folder / inc["spec"]).resolve())
    for b in data.get("bodies") or []:
        for m in (b.get("meshes") or []) if isinstance(b, dict) else []:
            if isinstance(m, dict) and isinstance(m.get("file"), str):
                m["file"] = str((folder / m["file"]).resolve())
    return data


_BASE_CACHE: dict = {}


def base(name: str) -> tuple[dict, str]:
    """(data, text) of a bundled spec with absolute file references."""
    if name not in _BASE_CACHE:
        path = ROOT / name
        data = _absolute(yaml.safe_load(path.read_text(encoding="utf-8")), path.parent)
        _BASE_CACHE[name] = (data, dump(data))
    return copy.deepcopy(_BASE_CACHE[name][0]), _BASE_CACHE[name][1]


def dump(data) -> str:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=120)


# ---------------------------------------------------------------- mutations

def _paths(node, prefix=()):
    """Every path (tuple of keys and indices) in nested data, parents before children."""
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, prefix + (i,))
    return out


def _get(data, path):
    for p in path:
        data = data[p]
    return data


def _set(data, path, value):
    _get(data, path[:-1])[path[-1]] = value


def _numbers(data):
    return [p for p in _paths(data) if p and isinstance(_get(data, p), (int, float)) and not isinstance(_get(data, p), bool)]


@st.composite
def data_mutation(draw, data: dict) -> tuple[str, object]:
    """(description, mutated data): one or a few mutations of spec data."""
    kind = draw(st.sampled_from(["delete", "type", "number", "number", "number", "rename", "duplicate", "units",
                                 "swap"]))
    paths = [p for p in _paths(data) if p]
    if kind == "delete":
        cand = [p for p in paths if isinstance(_get(data, p[:-1]), dict)]
        if not cand:
            return "no-op", data
        p = draw(st.sampled_from(cand))
        del _get(data, p[:-1])[p[-1]]
        return f"delete {p}", data
    if kind == "type":
        if not paths:
            return "no-op", data
        p = draw(st.sampled_from(paths))
        v = draw(st.sampled_from(OTHER_TYPES))
        _set(data, p, copy.deepcopy(v))
        return f"type {p} = {v!r}", data
    if kind == "number":
        cand = _numbers(data)
        if not cand:
            return "no-op", data
        n = draw(st.integers(1, 3))
        done = []
        for _ in range(n):
            p = draw(st.sampled_from(cand))
            old = _get(data, p)
            how = draw(st.sampled_from(["const", "scale", "neg", "float"]))
            if how == "const":
                v = draw(st.sampled_from(NUMBERS))
            elif how == "scale":
                v = old * draw(st.sampled_from([1e3, 1e-3, 1e6, 1e-6, 10.0, 0.1, 1e100]))
            elif how == "neg":
                v = -old
            else:
                v = draw(st.floats(allow_nan=True, allow_infinity=True, width=64))
            _set(data, p, v)
            done.append(f"{p}: {old!r} -> {v!r}")
        return "number " + "; ".join(done), data
    if kind == "rename":
        cand = [p for p in paths if p[-1] in ("name", "body", "parent", "child", "dof")
                and isinstance(_get(data, p), str)]
        if not cand:
            return "no-op", data
        p = draw(st.sampled_from(cand))
        names = sorted({_get(data, q) for q in cand})
        v = draw(st.one_of(st.sampled_from(NAMES), st.sampled_from(names), st.text(max_size=12)))
        _set(data, p, v)
        return f"rename {p} = {v!r}", data
    if kind == "duplicate":
        cand = [p for p in paths if isinstance(_get(data, p), list) and _get(data, p)]
        if not cand:
            return "no-op", data
        p = draw(st.sampled_from(cand))
        lst = _get(data, p)
        i = draw(st.integers(0, len(lst) - 1))
        lst.insert(draw(st.integers(0, len(lst))), copy.deepcopy(lst[i]))
        return f"duplicate {p}[{i}]", data
    if kind == "units":
        if not isinstance(data.get("units"), dict):
            return "no-op", data
        key = draw(st.sampled_from(["length", "mass", "time", "angle", "force", "check_scale"]))
        v = draw(st.sampled_from({"length": ["m", "cm", "mm", "um", "km"], "mass": ["kg", "g", "mg", "ug"],
                                  "time": ["s", "ms"], "angle": ["rad", "deg"], "force": ["N", "mN", "uN", "nN"],
                                  "check_scale": [False, True, "no"]}[key]))
        data["units"][key] = v
        return f"units.{key} = {v!r}", data
    # swap two leaves
    leaves = [p for p in paths if not isinstance(_get(data, p), (dict, list))]
    if not leaves:
        return "no-op", data
    a, b = draw(st.sampled_from(leaves)), draw(st.sampled_from(leaves))
    va, vb = _get(data, a), _get(data, b)
    _set(data, a, vb)
    _set(data, b, va)
    return f"swap {a} <-> {b}", data


@st.composite
def text_mutation(draw, text: str) -> tuple[str, bytes]:
    """(description, file bytes): a mutation of the spec's text or bytes."""
    kind = draw(st.sampled_from(["junk", "junk", "flip", "truncate", "truncate", "encoding", "binary", "alias"]))
    raw = text.encode("utf-8")
    if kind == "junk":
        n = draw(st.integers(1, 3))
        for _ in range(n):
            i = draw(st.integers(0, len(text)))
            text = text[:i] + draw(st.sampled_from(YAML_JUNK)) + text[i:]
        return f"yaml junk x{n}", text.encode("utf-8", "surrogatepass")
    if kind == "flip":
        b = bytearray(raw)
        n = draw(st.integers(1, 8))
        for _ in range(n):
            i = draw(st.integers(0, len(b) - 1))
            b[i] ^= 1 << draw(st.integers(0, 7))
        return f"{n} bit flips", bytes(b)
    if kind == "truncate":
        i = draw(st.integers(0, len(raw)))
        return f"truncated at byte {i}", raw[:i]
    if kind == "encoding":
        enc = draw(st.sampled_from(ENCODINGS))
        t = text
        if enc in ("latin-1", "cp1252"):
            t = t.replace("description: ", "description: café ", 1) if "description: " in t else "# café\n" + t
        return f"encoded {enc}", t.encode(enc)
    if kind == "binary":
        n = draw(st.sampled_from([0, 1, 16, 1000, 100_000]))
        return f"{n} random bytes", draw(st.binary(min_size=n, max_size=n)) if n <= 1000 else \
            bytes(draw(st.randoms()).getrandbits(8) for _ in range(n))
    # aliases: a recursive one, or a bomb
    which = draw(st.sampled_from(["recursive", "bomb"]))
    if which == "recursive":
        return "recursive alias", (text + "credits: &c [*c]\n").encode()
    bomb = "a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
        for p, c in zip("abcdefgh", "bcdefghi"))
    return "alias bomb", (bomb + text).encode()


@st.composite
def cases(draw, bases: dict = BASES) -> tuple[str, str, bytes]:
    """(base spec, description, file bytes) of one mutated spec."""
    names = [n for n, w in bases.items() for _ in range(w)]
    name = draw(st.sampled_from(names))
    data, text = base(name)
    if draw(st.integers(0, 9)) < 6:
        desc, mutated = draw(data_mutation(data))
        try:
            raw = dump(mutated).encode("utf-8", "surrogatepass")
        except (yaml.YAMLError, UnicodeError) as e:  # a text hypothesis drew that YAML cannot write
            raw = text.encode()
            desc += f" (not representable: {type(e).__name__}; base text)"
    else:
        desc, raw = draw(text_mutation(text))
    return name, desc, raw


# ---------------------------------------------------------------- running a case

def _mujoco_check(artifact) -> tuple[str, str]:
    import mujoco
    import numpy as np

    from flycompile.errors import FlycompileError
    from flycompile.plugins import backend

    try:
        m = backend("mjcf").load(artifact)
    except FlycompileError as e:
        return "engine refuses", f"MuJoCo: {e}"
    d = mujoco.MjData(m)
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "default")
    if key >= 0:
        mujoco.mj_resetDataKeyframe(m, d, key)
    mujoco.mj_forward(m, d)
    arrays = ("qpos", "qvel", "qacc", "ten_length", "actuator_force", "act")
    if not all(np.all(np.isfinite(getattr(d, a))) for a in arrays):
        return "non-finite", "MuJoCo: non-finite state at the default pose (mj_forward)"
    mujoco.mj_step(m, d, 200)
    bad = [w for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
                       mujoco.mjtWarning.mjWARN_BADQPOS) if d.warning[w].number > 0]
    if bad or not all(np.all(np.isfinite(getattr(d, a))) for a in arrays):
        return "non-finite", f"MuJoCo: non-finite state within 200 steps ({', '.join(str(w) for w in bad)})"
    return "valid", ""


def _opensim_check(artifact) -> tuple[str, str]:
    try:
        import opensim
    except ImportError:
        return "valid", ""
    import math as _m

    with tempfile.TemporaryDirectory(prefix="fuzz-osim-") as tmp:
        paths = artifact.write(Path(tmp))
        level = opensim.Logger.getLevelString()
        if level.lower() != "off":
            opensim.Logger.setLevelString("off")
        try:
            model = opensim.Model(str(paths[0]))
            state = model.initSystem()
            model.realizePosition(state)
            muscles = model.getMuscles()
            lengths = [muscles.get(i).getLength(state) for i in range(muscles.getSize())]
        except Exception as e:  # noqa: BLE001 - OpenSim raises RuntimeError with its message
            return "engine refuses", f"OpenSim: {str(e)[:300]}"
        finally:
            if level.lower() != "off":
                opensim.Logger.setLevelString(level)
    if not all(_m.isfinite(x) for x in lengths):
        return "non-finite", "OpenSim: non-finite muscle length at the default pose"
    return "valid", ""


def run_case(raw: bytes, *, folder: Path, osim: bool = False) -> tuple[str, str]:
    """(outcome, detail) of a mutated spec file's bytes (see the module docstring)."""
    from flycompile import compile_model, load_model
    from flycompile.errors import FlycompileError, SpecError

    path = folder / "fuzzed.yaml"
    path.write_bytes(raw)
    try:
        model = load_model(path)
    except SpecError as e:
        located = any(p.location is not None for p in e.problems)
        return "clean error", "" if located else f"no position: {e}"
    except FlycompileError as e:
        return "clean error", f"no position: {e}"
    except Exception as e:  # noqa: BLE001 - what the fuzzer looks for
        return "internal error", f"validate: {type(e).__name__}: {e}"
    artifacts = {}
    for target in ("mjcf", "osim"):
        try:
            artifacts[target] = compile_model(model, target)
        except Exception as e:  # noqa: BLE001 - any error here is one validate should have reported
            return "accepted, compile fails", f"{target}: {type(e).__name__}: {str(e)[:300]}"
    try:
        outcome = _mujoco_check(artifacts["mjcf"])
    except Exception as e:  # noqa: BLE001
        return "internal error", f"MuJoCo check: {type(e).__name__}: {e}"
    if outcome[0] != "valid" or not osim:
        return outcome
    return _opensim_check(artifacts["osim"])
