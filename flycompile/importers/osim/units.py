"""Units: the ``units=`` option parsed, the file's <length_units>/<force_units> read, and gravity as a units sanity check."""

from __future__ import annotations

import re
from typing import Mapping, Optional

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.importers.osim.document import Doc
from flycompile.units import FORCE_SI, LENGTH_SI, MASS_SI, TIME_TO_S

_LENGTH_NAMES = {"m": "m", "meter": "m", "meters": "m", "metre": "m", "metres": "m",
                 "cm": "cm", "centimeter": "cm", "centimeters": "cm",
                 "mm": "mm", "millimeter": "mm", "millimeters": "mm", "millimetre": "mm", "millimetres": "mm",
                 "um": "um", "micrometer": "um", "micrometers": "um"}
_FORCE_NAMES = {"n": "N", "newton": "N", "newtons": "N", "mn": "mN", "un": "uN", "nn": "nN"}


def parse_units(units) -> dict:
    """'mm,g,s' (any order; also a mapping) → spec units {length, mass, time, angle: rad, force}."""
    if isinstance(units, Mapping):
        out = {k: units[k] for k in ("length", "mass", "time") if k in units}
    else:
        out = {}
        for tok in re.split(r"[,\s]+", str(units).strip()):
            if not tok:
                continue
            if tok in LENGTH_SI and "length" not in out:
                out["length"] = tok
            elif tok in MASS_SI and "mass" not in out:
                out["mass"] = tok
            elif tok in TIME_TO_S and "time" not in out:
                out["time"] = tok
            elif tok == "rad":
                continue
            else:
                raise FlycompileError(
                    f"units {units!r}: cannot place {tok!r}; give a length ({', '.join(LENGTH_SI)}), "
                    f"a mass ({', '.join(MASS_SI)}) and optionally a time ({', '.join(TIME_TO_S)}), e.g. 'mm,g,s'")
    for k in ("length", "mass"):
        if k not in out:
            raise FlycompileError(f"units {units!r}: no {k} unit given (e.g. 'mm,g,s')")
    out.setdefault("time", "s")
    out["angle"] = "rad"  # OpenSim coordinates and frame orientations are always radians
    force = _force_of(out)
    if force:
        out["force"] = force
    return {k: out[k] for k in ("length", "mass", "time", "angle", "force") if k in out}


def _force_of(u: dict) -> Optional[str]:
    si = MASS_SI[u["mass"]] * LENGTH_SI[u["length"]] / TIME_TO_S[u["time"]] ** 2
    for k, v in FORCE_SI.items():
        if abs(v / si - 1) < 1e-9:
            return k
    return None


def file_units(doc: Doc, model) -> dict:
    """Units from <length_units>/<force_units> (mass follows, as OpenSim assumes force = mass·length/s²)."""
    lu_raw = doc.text(model, "length_units", "meters")
    fu_raw = doc.text(model, "force_units", "N")
    lu = _LENGTH_NAMES.get(lu_raw.lower())
    fu = _FORCE_NAMES.get(fu_raw.lower())
    if lu is None:
        raise doc.err(f"unknown <length_units> {lu_raw!r}; pass units= (e.g. 'mm,g,s')", model.find("length_units"))
    if fu is None:
        raise doc.err(f"unknown <force_units> {fu_raw!r}; pass units= (e.g. 'mm,g,s')", model.find("force_units"))
    mass_si = FORCE_SI[fu] / LENGTH_SI[lu]
    mass = next((k for k, v in MASS_SI.items() if abs(v / mass_si - 1) < 1e-9), None)
    if mass is None:
        raise doc.err(f"<length_units> {lu_raw} with <force_units> {fu_raw} implies a mass unit of {mass_si:g} kg, "
                      "which flycompile does not know; pass units= (e.g. 'mm,g,s')", model)
    return parse_units({"length": lu, "mass": mass, "time": "s"})


def gravity_warning(g, units: dict) -> Optional[str]:
    """A cheap units sanity check: Earth's gravity in the declared units should read 9.80665 m/s²; else the warning."""
    mag = float(np.linalg.norm(g))
    if not mag:
        return None
    si = mag * LENGTH_SI[units["length"]] / TIME_TO_S[units["time"]] ** 2
    if abs(si / 9.80665 - 1) > 0.05:
        guess = next((u for u, f in LENGTH_SI.items() if abs(mag * f / TIME_TO_S[units["time"]] ** 2 / 9.80665 - 1) < 0.05), None)
        return (f"gravity {mag:g} {units['length']}/{units['time']}^2 is {si:g} m/s^2, not Earth's 9.80665"
                + (f": are the lengths really in {guess}? (pass units=, e.g. '{guess},g,s')" if guess else ""))
    return None
