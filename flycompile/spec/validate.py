"""Semantic checks of a spec that need context: references, uniqueness, the body tree, muscle paths, units,
the names and numbers the engines accept, and the scale the units imply.

Returns ``(path, message)`` pairs; :func:`flycompile.spec.load.load_spec` attaches file positions.
Checks that need the lowered Model (a tendon slack length against the path's length over the joint
box) are :func:`flycompile.model.lower.model_problems`.  Together they are the whole check: a spec
they accept compiles to both targets, loads in MuJoCo and OpenSim and has a finite state at the
default pose (tests/spec/test_fuzz_specs.py and benchmarks/fuzz_specs.py fuzz that claim).

The bounds (:data:`BOUNDS`) are in the internal units (mm, g, s, rad, uN) and far outside any insect
(every bundled spec is inside them by orders of magnitude); each says why it is there.
"""

from __future__ import annotations

import math
import re
from collections import Counter

import numpy as np

from flycompile.errors import suggest
from flycompile.spec.language import Spec, value_of
from flycompile.units import FORCE_SI, LENGTH_TO_MM, MASS_TO_G, TIME_TO_S, Converter, derived_force_si

#: names the engines accept: OpenSim refuses whitespace and \ / * + in component names (they are path
#: separators and wildcards of its ComponentPath), MuJoCo an empty name; XML comments cannot hold "--"
#: (the writers put names in comments); a leading letter, digit or _ keeps "." and ".." (OpenSim paths) out.
NAME = re.compile(r"[A-Za-z0-9_](?:[A-Za-z0-9_.]|-(?!-))*")
NAME_RULE = "letters, digits, _ . and single - (not first), e.g. 'LFTibia' or 'tibia_flexor-1'"

_LEN = "mm"
#: (low, high, unit, why) per kind of number, internal units.  low is inclusive unless noted by the check.
BOUNDS = {
    # positions, frame offsets, centres of mass, path points, landmarks: squared in inertias and moments;
    # 1e6 mm (1 km) keeps m*r^2 of any accepted body far from the float range (1e30 gave a non-finite state)
    "position": (0.0, 1e6, _LEN, "beyond 1 km the dynamics overflow (squares of lengths in inertias)"),
    # fibre and tendon lengths divide the muscle's normalised lengths and its damping
    "muscle length": (1e-6, 1e6, _LEN, "lengths are divided by (normalised fibre length, damping); "
                      "1 nm .. 1 km"),
    "mass": (1e-12, 1e9, "g", "MuJoCo refuses moving bodies lighter than 1e-15 (mjMINVAL); 1e6 g keeps "
             "forces finite"),
    "inertia": (0.0, 1e21, "g*mm^2", "mass x length^2 at the mass and position bounds"),
    "area": (0.0, 1e12, "mm^2", "float range of a cross-section"),
    # sin and cos lose all precision beyond ~1e15 rad; more than two turns is a unit check (SCALE)
    "angle": (0.0, 1e6, "rad", "sin and cos of larger angles lose their precision"),
    "stiffness": (0.0, 1e18, "uN*mm/rad", "1e308 overflowed the spring torque"),
    "damping": (0.0, 1e18, "uN*mm*s/rad", "float range of the damping torque"),
    "armature": (0.0, 1e18, "g*mm^2", "float range of the joint inertia"),
    "force": (1e-6, 1e18, "uN", "MuJoCo refuses a muscle of 5e-324 uN; 1e18 uN is 1e12 N"),
    "rate": (1e-3, 1e6, "1/s", "the tendon damping divides by l_opt*v_max (5e-324 divided by zero)"),
    "time": (1e-9, 1e6, "s", "MuJoCo refuses time constants of 1e-30 s (its mjMINVAL is 1e-15)"),
    # normalised by F_max/(l_opt v_max); Millard et al. 2013 use 0.1; 1e30 made MuJoCo refuse the tendon
    "fiber damping": (0.0, 10.0, "", "Millard's normalised damping (0.1 in Millard et al. 2013)"),
    "scale": (1e-6, 1e6, "", "MuJoCo refuses a mesh scale of 0"),
    "gravity": (0.0, 1e15, "mm/s^2", "float range of weights"),
    # OpenSim's Millard2012EquilibriumMuscle needs the pennation at optimal fibre length below its
    # maximum_pennation_angle (acos(0.1), 84.26 deg); the fibre height l_opt*sin(alpha) diverges at pi/2
    "pennation": (0.0, math.acos(0.1), "rad", "OpenSim's maximum pennation angle acos(0.1)"),
}
#: heaviest over lightest body: the bundled legs are below 6e3 (the fly's thorax over a tarsus segment)
MAX_MASS_RATIO = 1e6
GROUND = "ground"
#: MuJoCo calls its root body "world": a body of that name would clash
RESERVED_BODIES = ("ground", "world")



def _duplicates(items, key: str, what: str):
    names = [getattr(x, "name") for x in items]
    counts = Counter(names)
    for i, n in enumerate(names):
        if counts[n] > 1 and names.index(n) != i:
            yield (key, i, "name"), f"duplicate {what} name '{n}' (first defined at {key}[{names.index(n)}])"


def semantic_problems(spec: Spec) -> list[tuple[tuple, str]]:
    out: list[tuple[tuple, str]] = []
    u = spec.units
    if u.force is not None:
        want = derived_force_si(length=u.length, mass=u.mass, time=u.time)
        if abs(FORCE_SI[u.force] / want - 1) > 1e-9:
            match = [k for k, v in FORCE_SI.items() if abs(v / want - 1) < 1e-9]
            out.append((("units", "force"), f"unit mismatch: {u.mass}*{u.length}/{u.time}^2 is "
                        f"{match[0] if match else f'{want:g} N'}, not {u.force}"))

    out += _duplicates(spec.bodies, "bodies", "body")
    out += _duplicates(spec.joints, "joints", "joint")
    out += _duplicates(spec.muscles, "muscles", "muscle")
    out += _duplicates(spec.landmarks, "landmarks", "landmark")
    seen_dof: dict[str, tuple] = {}
    for ji, j in enumerate(spec.joints):
        for di, d in enumerate(j.dofs):
            if d.name in seen_dof:
                out.append((("joints", ji, "dofs", di, "name"), f"duplicate DoF name '{d.name}' (also in joint '{spec.joints[seen_dof[d.name][0]].name}')"))
            else:
                seen_dof[d.name] = (ji, di)

    bodies = {b.name: b for b in spec.bodies}
    body_names = list(bodies)
    n_before_tree = len(out)
    for i, b in enumerate(spec.bodies):
        if b.name == GROUND:
            out.append((("bodies", i, "name"), "'ground' is reserved for the world frame"))
        if b.parent != GROUND and b.parent not in bodies:
            out.append((("bodies", i, "parent"), suggest(b.parent, [GROUND] + body_names, "body")))
        if b.parent == b.name:
            out.append((("bodies", i, "parent"), f"body '{b.name}' cannot be its own parent"))

    # cycles in the parent chain: report each cycle once, at its first body
    in_cycle: set[str] = set()
    for i, b in enumerate(spec.bodies):
        seen = [b.name]
        cur = b.parent
        while cur in bodies and cur != GROUND and cur not in in_cycle:
            if cur in seen:
                if cur == b.name:
                    in_cycle.update(seen)
                    out.append((("bodies", i, "parent"), "cycle in the body tree: " + " -> ".join(seen + [cur])))
                break
            seen.append(cur)
            cur = bodies[cur].parent
    tree_ok = len(out) == n_before_tree

    joint_of: dict[str, int] = {}
    for ji, j in enumerate(spec.joints):
        for side in ("parent", "child"):
            n = getattr(j, side)
            if n not in bodies and not (side == "parent" and n == GROUND):
                out.append((("joints", ji, side), suggest(n, ([GROUND] if side == "parent" else []) + body_names, "body")))
        if j.child in bodies:
            b = bodies[j.child]
            if j.child in joint_of:
                other = spec.joints[joint_of[j.child]]
                out.append((("joints", ji, "child"), f"body '{j.child}' has two parents: joint '{other.name}' ({other.parent}) and joint '{j.name}' ({j.parent})"))
            else:
                joint_of[j.child] = ji
            if j.parent != b.parent and (j.parent in bodies or j.parent == GROUND):
                out.append((("joints", ji, "parent"), f"body '{j.child}' has two parents: its 'parent' is '{b.parent}' but joint '{j.name}' connects it to '{j.parent}'"))
            if b.frame is not None:
                bi = body_names.index(j.child)
                out.append((("bodies", bi, "frame"), f"body '{j.child}' is placed by joint '{j.name}' (parent_frame/child_frame); remove its 'frame'"))
        if j.child == j.parent:
            out.append((("joints", ji, "child"), "a joint cannot connect a body to itself"))

    def ancestors(name: str) -> list[str]:
        chain, cur = [], name
        while cur in bodies and cur not in chain:
            chain.append(cur)
            cur = bodies[cur].parent
        return chain

    moving = {spec.joints[ji].child for ji in joint_of.values()}

    dof_names = list(seen_dof)
    for mi, m in enumerate(spec.muscles):
        ok = True
        for pi, p in enumerate(m.path):
            if p.body not in bodies:
                out.append((("muscles", mi, "path", pi, "body"), suggest(p.body, body_names, "body")))
                ok = False
        if len(m.path) < 2:
            out.append((("muscles", mi, "path"), f"a muscle path needs at least 2 points, got {len(m.path)}"))
            ok = False
        if ok and tree_ok:
            on = [p.body for p in m.path]
            if len(set(on)) == 1:
                out.append((("muscles", mi, "path"), f"all path points are on body '{on[0]}': the muscle spans no joint"))
            else:
                for pi in range(1, len(on)):
                    a, b = on[pi - 1], on[pi]
                    if a != b and a not in ancestors(b) and b not in ancestors(a):
                        out.append((("muscles", mi, "path", pi, "body"),
                                    f"path bodies are not a connected chain: '{a}' and '{b}' are on different branches of the body tree"))
                        break
                else:
                    # the bodies strictly between the path's extreme bodies must include a moving one
                    chains = [set(ancestors(x)) for x in on]
                    common = set.intersection(*chains)
                    spanned = set.union(*chains) - common
                    if not spanned & moving:
                        out.append((("muscles", mi, "path"), "the path spans no degree of freedom (only welded bodies in between)"))
        for ai, a in enumerate(m.actions):
            if a.dof not in seen_dof:
                out.append((("muscles", mi, "actions", ai, "dof"), suggest(a.dof, dof_names, "DoF")))
    for li, lm in enumerate(spec.landmarks):
        if lm.body not in bodies:
            out.append((("landmarks", li, "body"), suggest(lm.body, body_names, "body")))
    if spec.mirror is not None:
        for ri, (a, b) in enumerate(spec.mirror.rename):
            if not a:
                out.append((("mirror", "rename", ri), "the text to replace must not be empty"))
    out += _name_problems(spec)
    out += _number_problems(spec)
    return out


# ---------------------------------------------------------------- names the engines accept

def _name_problems(spec: Spec) -> list:
    out = []

    def check(path, name, what, *, optional=False):
        if optional and name == "":
            return
        if not isinstance(name, str) or not NAME.fullmatch(name):
            got = "an empty name" if name == "" else repr(name)
            out.append((path, f"{what} name {got} is not accepted by OpenSim and MuJoCo: use {NAME_RULE}"))

    check(("name",), spec.name, "spec (the model's and the output file's)")
    for i, b in enumerate(spec.bodies):
        check(("bodies", i, "name"), b.name, "body")
        if b.name == "world":
            out.append((("bodies", i, "name"), "'world' is MuJoCo's root body; rename this body"))
    for ji, j in enumerate(spec.joints):
        check(("joints", ji, "name"), j.name, "joint")
        for di, d in enumerate(j.dofs):
            check(("joints", ji, "dofs", di, "name"), d.name, "DoF")
    sites: dict[str, tuple] = {}
    seen_muscles: set = set()
    for mi, m in enumerate(spec.muscles):
        check(("muscles", mi, "name"), m.name, "muscle")
        check(("muscles", mi, "group"), m.group, "group", optional=True)
        if m.name in seen_muscles:
            continue  # a duplicate muscle name is reported once, above
        seen_muscles.add(m.name)
        points: dict[str, int] = {}
        for pi, p in enumerate(m.path):
            check(("muscles", mi, "path", pi, "name"), p.name, "path point", optional=True)
            name = p.name or f"{m.name}-P{pi + 1}"  # as lowering names an unnamed point
            if name in points:
                out.append((("muscles", mi, "path", pi, "name"), f"duplicate path point name '{name}' in muscle "
                            f"'{m.name}' (also point {points[name] + 1}): OpenSim needs unique names in a path"))
                continue
            points[name] = pi
            # the MJCF site of a point: its name, prefixed with the muscle's unless it already is
            site = name if name.startswith(f"{m.name}-") else f"{m.name}-{name}"
            if site in sites:
                out.append((("muscles", mi, "path", pi, "name"), f"path point '{name}' of muscle '{m.name}' "
                            f"would be MuJoCo site '{site}', as {sites[site][1]}; rename one"))
            sites.setdefault(site, (("muscles", mi, "path", pi), f"point '{name}' of muscle '{m.name}'"))
    for li, lm in enumerate(spec.landmarks):
        check(("landmarks", li, "name"), lm.name, "landmark")
        if lm.name in sites and sites[lm.name][0][0] != "landmarks":  # duplicate landmarks: reported above
            out.append((("landmarks", li, "name"), f"landmark '{lm.name}' has the MuJoCo site name of "
                        f"{sites[lm.name][1]}; rename one"))
        sites.setdefault(lm.name, (("landmarks", li), f"landmark '{lm.name}'"))
    # OpenSim's JointSet holds the joints and a '<body>_weld' for every body no joint places;
    # its ForceSet the muscles and a '<dof>_passive' spring for every DoF with stiffness or damping
    jointed = {j.child for j in spec.joints}
    joint_names = {j.name for j in spec.joints}
    for i, b in enumerate(spec.bodies):
        if b.name not in jointed and f"{b.name}_weld" in joint_names:
            out.append((("bodies", i, "name"), f"body '{b.name}' is welded, so OpenSim gets a joint "
                        f"'{b.name}_weld', which is already a joint's name; rename that joint"))
    muscles = {m.name for m in spec.muscles}
    for ji, j in enumerate(spec.joints):
        for di, d in enumerate(j.dofs):
            if (value_of(d.stiffness) or value_of(d.damping)) and f"{d.name}_passive" in muscles:
                out.append((("joints", ji, "dofs", di, "name"), f"DoF '{d.name}' has a passive spring, written "
                            f"to OpenSim as '{d.name}_passive', which is a muscle's name; rename one"))
    return out


# ---------------------------------------------------------------- numbers the engines accept

def _number_problems(spec: Spec) -> list:
    """Every number within :data:`BOUNDS` in internal units; joint axes independent; inertias physical."""
    cv = Converter.of(spec.units)
    out = []

    def bound(path, x, kind, convert):
        """|x| in internal units within BOUNDS[kind]: lo <= |x| (when lo > 0) and |x| <= hi (< hi for pennation)."""
        if x is None:
            return
        lo, hi, unit, why = BOUNDS[kind]
        try:
            v = float(convert(x))
        except OverflowError:
            v = math.inf
        mag = abs(v)
        bad_lo = lo > 0 and mag < lo
        bad_hi = not mag < hi if kind == "pennation" else mag > hi
        if bad_lo or bad_hi or not math.isfinite(v):
            u = f" {unit}" if unit else ""
            rng = f"{lo:g}..{hi:g}{u}" if lo > 0 else f"|x| <= {hi:g}{u}" if kind != "pennation" \
                else f"0 <= x < {hi:g} rad"
            shown = f"{v!r}{u}" + (" in internal units" if v != x else "")
            out.append((path, f"{kind} {shown} is out of range ({rng}): {why}"))

    def vec(path, values, kind, convert):
        for k, x in enumerate(values):
            bound(path + (k,), x, kind, convert)

    vec(("gravity",), spec.gravity, "gravity", cv.acceleration)
    for i, b in enumerate(spec.bodies):
        bound(("bodies", i, "mass"), value_of(b.mass), "mass", cv.mass)
        vec(("bodies", i, "com"), b.com, "position", cv.length)
        vec(("bodies", i, "inertia"), b.inertia, "inertia", cv.inertia)
        out += _inertia_problems(("bodies", i, "inertia"), b, cv, check_scale=spec.units.check_scale)
        if b.frame is not None:
            vec(("bodies", i, "frame", "translation"), b.frame.translation, "position", cv.length)
            vec(("bodies", i, "frame", "rotation_xyz"), b.frame.rotation_xyz, "angle", cv.angle)
        for k, mesh in enumerate(b.meshes):
            vec(("bodies", i, "meshes", k, "scale"), mesh.scale, "scale", float)
    masses = [float(cv.mass(value_of(b.mass))) for b in spec.bodies]
    if masses and min(masses) > 0 and max(masses) / min(masses) > MAX_MASS_RATIO:
        i, k = masses.index(max(masses)), masses.index(min(masses))
        out.append((("bodies", i, "mass"), f"body '{spec.bodies[i].name}' is {max(masses) / min(masses):.3g} times as "
                    f"heavy as body '{spec.bodies[k].name}' (at most {MAX_MASS_RATIO:g}): MuJoCo's step diverges with "
                    "such a mass ratio (a fuzzed 100 g tarsus on a 1 mg leg); check the masses and their unit"))
    for ji, j in enumerate(spec.joints):
        for side in ("parent_frame", "child_frame"):
            f = getattr(j, side)
            vec(("joints", ji, side, "translation"), f.translation, "position", cv.length)
            vec(("joints", ji, side, "rotation_xyz"), f.rotation_xyz, "angle", cv.angle)
        for di, d in enumerate(j.dofs):
            path = ("joints", ji, "dofs", di)
            big = max(abs(c) for c in d.axis)
            if not 1e-12 <= big <= 1e12:
                out.append((path + ("axis",), f"axis {list(d.axis)} is not usable as a direction (largest component "
                            f"{big:g}); write it with components of order 1"))
            vec(path + ("range",), d.range, "angle", cv.angle)
            bound(path + ("default",), d.default, "angle", cv.angle)
            bound(path + ("spring_ref",), d.spring_ref, "angle", cv.angle)
            bound(path + ("stiffness",), value_of(d.stiffness), "stiffness", cv.stiffness)
            bound(path + ("damping",), value_of(d.damping), "damping", cv.damping)
            bound(path + ("armature",), value_of(d.armature), "armature", cv.inertia)
        if len(j.dofs) > 1 and all(1e-12 <= max(abs(c) for c in d.axis) <= 1e12 for d in j.dofs):
            A = np.array([np.asarray(d.axis, float) / np.linalg.norm(d.axis) for d in j.dofs])
            sv = np.linalg.svd(A, compute_uv=False)
            # OpenSim needs independent rotation axes (its writer checks rank at 1e-9); 1e-6 leaves room
            if not sv[-1] > 1e-6:
                names = ", ".join(d.name for d in j.dofs)
                out.append((("joints", ji, "dofs"), f"the axes of DoFs {names} are linearly dependent (or nearly: "
                            f"smallest singular value {sv[-1]:.3g}): OpenSim needs independent rotation axes; "
                            "give each DoF of a joint its own direction"))
    for mi, m in enumerate(spec.muscles):
        path = ("muscles", mi)
        for pi, p in enumerate(m.path):
            vec(path + ("path", pi, "pos"), p.pos, "position", cv.length)
        force_at = "max_isometric_force" if m.max_isometric_force is not None else "specific_tension"
        bound(path + (force_at,), m.max_isometric_force_value(), "force", cv.force)
        if m.pcsa is not None:
            bound(path + ("pcsa",), value_of(m.pcsa), "area", cv.area)
        bound(path + ("optimal_fiber_length",), value_of(m.optimal_fiber_length), "muscle length", cv.length)
        bound(path + ("tendon_slack_length",), value_of(m.tendon_slack_length), "muscle length", cv.length)
        bound(path + ("max_contraction_velocity",), value_of(m.max_contraction_velocity), "rate", cv.rate)
        bound(path + ("pennation_angle",), value_of(m.pennation_angle), "pennation", cv.angle)
        bound(path + ("activation_time_constant",), value_of(m.activation_time_constant), "time", cv.time)
        bound(path + ("deactivation_time_constant",), value_of(m.deactivation_time_constant), "time", cv.time)
        bound(path + ("fiber_damping",), value_of(m.fiber_damping), "fiber damping", float)
    for li, lm in enumerate(spec.landmarks):
        vec(("landmarks", li, "pos"), lm.pos, "position", cv.length)
    return out


#: the smallest principal moment of inertia, g*mm^2: 10x MuJoCo's mjMINVAL (a fuzzed 1e-15 was refused:
#: "inertia must have positive eigenvalues"); the bundled bodies' smallest is 4e-11
MIN_PRINCIPAL_INERTIA = 1e-14


def _inertia_problems(path, body, cv, *, check_scale: bool = True) -> list:
    """Positive principal moments obeying the triangle inequality: MuJoCo and OpenSim (SimTK) refuse others."""
    try:
        Ixx, Iyy, Izz, Ixy, Ixz, Iyz = (float(cv.inertia(x)) for x in body.inertia)
    except OverflowError:
        return []  # reported by the bounds
    I = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]], dtype=float)
    if not np.all(np.isfinite(I)) or np.max(np.abs(I)) > BOUNDS["inertia"][1]:
        return []  # reported by the bounds
    ev = np.linalg.eigvalsh(I)
    # the absolute floor is MuJoCo's: a model declared outside insect scale (check_scale: false, e.g. a leg of
    # 1 um) is held to positive moments only
    floor = MIN_PRINCIPAL_INERTIA if check_scale else 0.0
    if not (ev[0] >= floor and ev[0] > 0):
        what = "is not positive definite" if not ev[0] > 0 else "has a principal moment too small for MuJoCo"
        return [(path, f"inertia of body '{body.name}' {what} (principal moments {ev.tolist()} g*mm^2): MuJoCo "
                 f"needs every principal moment above its mjMINVAL 1e-15 (here >= {MIN_PRINCIPAL_INERTIA:g}), "
                 "OpenSim positive ones")]
    a, b, c = ev
    if a + b < c:  # the same test as the MJCF writer, on the same (internal-unit) numbers
        return [(path, f"principal moments of inertia of body '{body.name}' {ev.tolist()} g*mm^2 violate the "
                 f"triangle inequality (A + B >= C): no rigid body has them, and MuJoCo and OpenSim refuse them")]
    return []


# ---------------------------------------------------------------- insect scale: a wrong unit shows

#: plausible ranges of a spec of insect legs, internal units; out of them a unit is almost certainly wrong
EARTH_G = 9806.65  # mm/s^2
SCALE = {
    "gravity": (1 / 20, 20.0),  # times Earth's: Mars and the Moon are inside; a m/mm or s/ms mix-up is 1000x out
    "length": (1e-3, 1e3),  # mm, the largest length written: 1 um .. 1 m (legs of insects are 0.1 .. 300 mm)
    "mass": (1e-9, 200.0),  # g, all bodies: 1 ng .. 200 g (the heaviest insects weigh ~70 g)
    # a muscle's force over the weight of all bodies: insect leg muscles pull 10^2 times the weight (the bundled
    # stick insect 200x, the fly ~100x); 10^5 times is a unit mistake, and a muscle that strong against these
    # masses makes MuJoCo's step diverge (a fuzzed 10^11 uN muscle on a 36 mg leg)
    "force": 1e5,
    "angle": 4 * math.pi,  # rad, joint ranges and frame rotations: two turns (a hinge of insects turns < 1)
}


def _unit_fix(value_internal: float, table: dict, declared: str, target: tuple[float, float]) -> str:
    """'if the numbers are in mm, declare it': the unit that brings the number nearest the middle of `target`
    (log scale), among those that bring it into `target`."""
    raw = value_internal / table[declared]
    mid = (math.log10(target[0]) + math.log10(target[1])) / 2
    fits = sorted((abs(math.log10(raw * f) - mid), u) for u, f in table.items()
                  if u != declared and raw > 0 and target[0] <= raw * f <= target[1])
    return f"; if the numbers are in {fits[0][1]}, declare it" if fits else ""


def scale_problems(spec: Spec) -> list:
    """Insect-scale checks of the declared units (:data:`SCALE`), unless ``units.check_scale: false``.

    Separate from :func:`semantic_problems` because an importer may take a file's declared units as they are
    (and warn); loading a spec (:func:`flycompile.spec.load.load_spec`) runs both.
    """
    u = spec.units
    if not u.check_scale:
        return []
    cv = Converter.of(u)
    out = []
    off = " (units.check_scale: false if the model really is outside insect scale)"
    g = math.hypot(*(float(cv.acceleration(x)) for x in spec.gravity))  # hypot: no overflow
    if g > 0 and math.isfinite(g):
        r = g / EARTH_G
        lo, hi = SCALE["gravity"]
        if not lo <= r <= hi:
            fix = ""
            for length in LENGTH_TO_MM:
                for time in TIME_TO_S:
                    rr = g / cv.L * cv.T ** 2 * LENGTH_TO_MM[length] / TIME_TO_S[time] ** 2 / EARTH_G
                    if 0.5 <= rr <= 2 and not fix:
                        fix = f"; in length: {length}, time: {time} it is {rr:.3g} g"
            out.append((("gravity",), f"gravity is {r:.3g} times Earth's in the declared units (length: {u.length}, "
                        f"time: {u.time}): almost certainly a unit mistake{fix}{off}"))
    biggest, where = 0.0, None

    def consider(path, v):
        nonlocal biggest, where
        n = math.hypot(*(float(x) for x in v))
        if math.isfinite(n) and n > biggest:
            biggest, where = n, path

    for i, b in enumerate(spec.bodies):
        consider(("bodies", i, "com"), b.com)
        if b.frame is not None:
            consider(("bodies", i, "frame", "translation"), b.frame.translation)
    for ji, j in enumerate(spec.joints):
        consider(("joints", ji, "parent_frame", "translation"), j.parent_frame.translation)
        consider(("joints", ji, "child_frame", "translation"), j.child_frame.translation)
    for mi, m in enumerate(spec.muscles):
        for pi, p in enumerate(m.path):
            consider(("muscles", mi, "path", pi, "pos"), p.pos)
    if where is not None:
        mm = float(cv.length(biggest))
        lo, hi = SCALE["length"]
        if not lo <= mm <= hi:
            fix = _unit_fix(mm, LENGTH_TO_MM, u.length, (0.1, 100.0))
            shown = f"{biggest:g} {u.length}" + (f" = {mm / 1e3:g} m" if u.length != "m" else "")
            out.append((where, f"the longest length in the spec is {shown}: not an "
                        f"insect leg ({lo:g} .. {hi:g} mm); almost certainly a unit mistake{fix}{off}"))
    turns = []
    for ji, j in enumerate(spec.joints):
        for di, d in enumerate(j.dofs):
            for k, x in enumerate(d.range):
                turns.append((("joints", ji, "dofs", di, "range", k), x))
    for ji, j in enumerate(spec.joints):
        for side in ("parent_frame", "child_frame"):
            for k, x in enumerate(getattr(j, side).rotation_xyz):
                turns.append((("joints", ji, side, "rotation_xyz", k), x))
    for path, x in turns:
        rad = float(cv.angle(x))
        if abs(rad) > SCALE["angle"]:
            fix = "; if the numbers are in degrees, declare angle: deg" if u.angle == "rad" else ""
            out.append((path, f"angle {x:g} {u.angle} is more than two turns: almost certainly a unit mistake{fix}{off}"))
            break  # one is enough to show the unit
    total = sum(float(cv.mass(value_of(b.mass))) for b in spec.bodies)
    weight = total * EARTH_G  # uN
    for mi, m in enumerate(spec.muscles):
        f = float(cv.force(m.max_isometric_force_value()))
        if weight > 0 and math.isfinite(f) and f > SCALE["force"] * weight:
            at = "max_isometric_force" if m.max_isometric_force is not None else "specific_tension"
            out.append((("muscles", mi, at), f"muscle '{m.name}' pulls {f:g} uN, {f / weight:.3g} times the weight of "
                        f"all bodies ({weight:g} uN): almost certainly a unit mistake (force or mass), and too stiff "
                        f"to simulate{off}"))
    lo, hi = SCALE["mass"]
    if math.isfinite(total) and not lo <= total <= hi:
        fix = _unit_fix(total, MASS_TO_G, u.mass, (1e-6, 1.0))
        out.append((("units", "mass"), f"the bodies weigh {total:g} g in all (mass: {u.mass}): not an insect "
                    f"({lo:g} .. {hi:g} g); almost certainly a unit mistake{fix}{off}"))
    return out
