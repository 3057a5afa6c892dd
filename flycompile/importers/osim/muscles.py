"""Muscles (Millard2012EquilibriumMuscle, Thelen2003Muscle, DeGrooteFregly2016Muscle by their common parameters)
with a GeometryPath of plain PathPoints → spec muscles; Millard curve parameters the spec cannot hold are reported."""

from __future__ import annotations

from typing import Optional

from flycompile.importers.osim.defaults import MILLARD_CURVE_DEFAULTS, MILLARD_MAX_PENNATION_DEFAULT, MUSCLE_DEFAULTS
from flycompile.importers.osim.document import objects
from flycompile.importers.osim.errors import tag
from flycompile.importers.osim.frames import Components
from flycompile.importers.osim.poses import point_in
from flycompile.importers.osim.reading import Reading


def muscle(r: Reading, comps: Components, m, kept_bodies: set, notes: dict) -> Optional[dict]:
    """One muscle → spec muscle, or None (warned) when disabled or a path point is on a body not kept.

    notes: collects the non-default Millard curve parameters, note → muscle names (warned once per note).
    """
    d = r.doc
    t = tag(m)
    name = m.get("name")
    defaults = MUSCLE_DEFAULTS[t]
    if not d.boolean(m, "appliesForce", True):
        r.warn(f"muscle '{name}' has appliesForce false (disabled); not imported")
        return None
    gp = m.find("GeometryPath")
    if gp is None:
        other = [c for c in m if isinstance(c.tag, str) and tag(c).endswith("Path")]
        raise d.err(f"no <GeometryPath> (found {', '.join('<' + tag(c) + '>' for c in other) or 'none'}); "
                    "only GeometryPath with PathPoints is supported", m)
    if objects(gp.find("PathWrapSet")):
        raise d.err("path wrapping (PathWrapSet) is not supported", gp)
    path = []
    owner = f"/forceset/{name}/{gp.get('name') or 'path'}"
    dropped = []
    for pp in objects(gp.find("PathPointSet")):
        if tag(pp) != "PathPoint":
            raise d.err(f"<{tag(pp)}> is not supported (only plain PathPoint)", pp)
        body, F = comps.socket_frame(f"{owner}/{pp.get('name')}", d.text(pp, "socket_parent_frame"), pp)
        if body == "ground":
            raise d.err("a path point on Ground is not supported", pp)
        loc = point_in(F, d.floats(pp, "location", 3))
        if body not in kept_bodies:
            dropped.append(body)
        path.append({"name": pp.get("name") or "", "body": body, "pos": list(loc)})
    if dropped:
        r.warn(f"muscle '{name}' dropped: path points on bodies not kept ({', '.join(sorted(set(dropped)))})")
        return None
    if len(path) < 2:
        raise d.err(f"a muscle path needs at least 2 PathPoints, got {len(path)}", gp)

    def val(tag_, key=None):
        return d.num(m, tag_, defaults[key or tag_])

    out = {"name": name, "path": path,
           "max_isometric_force": val("max_isometric_force"),
           "optimal_fiber_length": val("optimal_fiber_length"),
           "tendon_slack_length": val("tendon_slack_length"),
           "max_contraction_velocity": val("max_contraction_velocity"),
           "pennation_angle": val("pennation_angle_at_optimal"),
           "activation_time_constant": val("activation_time_constant"),
           "deactivation_time_constant": val("deactivation_time_constant")}
    if t == "DeGrooteFregly2016Muscle":
        out["minimum_activation"] = d.num(m, "min_control", defaults["min_control"])
    else:
        out["minimum_activation"] = val("minimum_activation")
    out["fiber_damping"] = d.num(m, "fiber_damping", defaults["fiber_damping"]) if t != "Thelen2003Muscle" else 0.0
    out["ignore_tendon_compliance"] = d.boolean(m, "ignore_tendon_compliance", defaults["ignore_tendon_compliance"])
    out["provenance"] = {"kind": "literature", "source": r.src}
    if t != "Millard2012EquilibriumMuscle":
        r.warn(f"muscle '{name}': {t} imported by its common parameters only; flycompile models it as a "
               "Millard2012EquilibriumMuscle with default curves")
    else:
        _curve_notes(r, m, name, notes)
    return out


def _curve_notes(r: Reading, m, name: str, notes_by_text: dict) -> None:
    """The spec has no curve parameters: report every non-default one, so the difference is known."""
    d = r.doc
    notes = []
    damped = d.num(m, "fiber_damping", MUSCLE_DEFAULTS["Millard2012EquilibriumMuscle"]["fiber_damping"]) > 0
    pennated = d.num(m, "pennation_angle_at_optimal", 0.0) != 0
    mp = d.num(m, "maximum_pennation_angle", MILLARD_MAX_PENNATION_DEFAULT)
    if mp != MILLARD_MAX_PENNATION_DEFAULT and pennated:  # without pennation the bound has no effect
        notes.append(f"maximum_pennation_angle={mp!r}")
    for curve, params in MILLARD_CURVE_DEFAULTS.items():
        el = m.find(curve)
        if el is None:
            continue
        for k, dflt in params.items():
            v = d.num(el, k, dflt) if el.find(k) is not None and (el.findtext(k) or "").strip() else dflt
            if curve == "ActiveForceLengthCurve" and k == "minimum_value" and damped:
                # OpenSim's damped Millard model sets this minimum to 0 itself (Millard et al. 2013, sec. 2.4;
                # opensim logs "Parameter update for the damped-model"), so 0 is what OpenSim uses
                dflt = 0.0
            if v != dflt:
                notes.append(f"{curve}.{k}={v!r} (OpenSim default {dflt!r})")
    if notes:
        notes_by_text.setdefault("; ".join(notes), []).append(name)


def curve_warnings(notes: dict) -> list[str]:
    """One warning per distinct set of non-default Millard curve parameters, naming the muscles."""
    return [f"Millard curve parameters not representable in the spec, for {len(names)} muscle(s) "
            f"({', '.join(names)}): {note}" for note, names in notes.items()]
