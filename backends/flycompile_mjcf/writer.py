"""Model → MJCF XML: the MuJoCo document, its mesh assets and the mapping of Millard muscles to MuJoCo muscles.

Owns every decision about how a flycompile Model appears in MuJoCo:

* Units: the Model's mm, g, s, rad (forces uN, torques uN*mm) are written unchanged,
  recorded in a comment and in ``<custom><text name="flycompile.units">``.  MuJoCo in SI
  metres rejects a fly leg ("inertia must have positive eigenvalues"); in mm it runs
  (measured with mujoco 4.0.1).
* Kinematics: a Joint is ``child = parent · PF · R(a1,q1)·R(a2,q2)·R(a3,q3) · CF⁻¹``
  (OpenSim CustomJoint, successive body-fixed rotations).  MuJoCo places a body at
  ``parent · (pos, quat)`` and then applies its hinges in order, each a body-fixed
  rotation about an axis through ``pos_j`` (both in the body frame):
  ``B = parent · (pos, quat) · Π_i [T(p_i) R(axis_i, q_i) T(-p_i)]`` (MuJoCo
  ``mj_kinematics``).  Writing ``(pos, quat) = PF · CF⁻¹`` and, for every hinge,
  ``p_i = t_CF``, ``axis_i = R_CF · a_i`` gives
  ``CF·R(a,q)·CF⁻¹ = T(t_CF) R(R_CF a, q) T(-t_CF)``, hence exactly the OpenSim
  transform, with qpos equal to the OpenSim coordinate value and qpos0 = 0 (no ``ref``);
  the default pose is the keyframe ``default``.
* Joint limits: ``solreflimit`` time constant 2×timestep (the default lets limits
  overshoot by ~1.8 rad at fly scale; 2×dt keeps them within ~0.02 rad, and MuJoCo
  clamps smaller values to 2×dt anyway), ``solimplimit`` MuJoCo's default impedance
  written explicitly (measured on the published foreleg: limits hold within 0.002 rad with
  any single muscle, or all muscles, fully active).
* Inertia: ``fullinertia`` (order Ixx Iyy Izz Ixy Ixz Iyz, about the COM, in the body
  frame — the same as the Model's), ``inertiafromgeom="false"`` so visual meshes carry no
  mass.  A body whose principal moments violate the triangle inequality is an error
  (MuJoCo would reject it) unless ``options.extra["balanceinertia"]`` is true, which
  lets MuJoCo's ``balanceinertia`` replace the moments by their mean.
* Muscles: one spatial tendon through one site per path point and one actuator per Model
  muscle, both named as the muscle.  ``options.extra["actuation"]``: ``"native"`` (default)
  writes MuJoCo ``<muscle>`` actuators whose curves :func:`native_muscle_params` fits to the
  Millard core (:mod:`flycompile_mjcf.musclefit`; the fit's error is written next to each
  actuator); ``"core"`` writes unit-gain ``<general>`` tendon actuators (``actuator_force =
  ctrl``, unlimited) and undamped tendons, for ``flycompile.sim.actuation.CoreActuation`` to apply
  the reference core's tension as ``ctrl = -tension``.
* Output is deterministic: document order follows the Model's order, floats are written
  with ``repr`` (shortest round-trip form), no time stamps or absolute paths.
"""

from __future__ import annotations

import math
import posixpath
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from flycompile.errors import FlycompileError
from flycompile.fixedorder import apply, mul
from flycompile.kinematics import matrix_to_quat
from flycompile.model import GROUND
from flycompile_mjcf.options import ACTUATION_MODES

UNITS_TEXT = "length=mm mass=g time=s angle=rad force=uN"

SOLIMPLIMIT = (0.9, 0.95, 0.001, 0.5, 2.0)  # MuJoCo's default solimp, written explicitly
SITE_SIZE = 0.005  # mm: drawing radius of path-point and landmark sites
TENDON_WIDTH = 0.003  # mm: drawing width of tendons


# ----------------------------------------------------------------------------- formatting


def fmt(x) -> str:
    """A float as its shortest round-trip repr ('-0.0' written as '0.0'); ints as floats."""
    x = float(x)
    if not math.isfinite(x):
        raise FlycompileError(f"cannot write a non-finite number ({x}) to MJCF")
    if x == 0.0:
        x = 0.0  # drop the sign of -0.0 so equal models give equal bytes
    return repr(x)


def fmtv(v) -> str:
    return " ".join(fmt(x) for x in v)


def _sub(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    """A child element with attributes in the order given (ElementTree keeps insertion order)."""
    el = ET.SubElement(parent, tag)
    for k, v in attrs.items():
        if v is not None:
            el.set(k.rstrip("_"), v)
    return el


# ----------------------------------------------------------------------------- muscles


def native_muscle_params(muscle, lengthrange) -> dict:
    """MuJoCo ``<muscle>`` attribute values (floats / tuples, model units) for a Millard muscle.

    ``lengthrange`` is ``(Lmin, Lmax)`` of the muscle-tendon length in mm.

    Length map: MuJoCo's muscle (``mju_muscleGain``/``mju_muscleBias``) normalises the actuator length
    as ``l = range[0] + (L - Lmin)/L0`` with ``L0 = (Lmax - Lmin)/(range[1] - range[0])``.  With a rigid
    tendon (Millard 2013, ``ignore_tendon_compliance``) the normalised fibre length is
    ``l_f = sqrt((L - l_ts)^2 + h^2)/l_opt`` with the constant fibre height ``h = l_opt·sin(alpha_opt)``.
    Choosing ``range = l_f(Lmin), l_f(Lmax)`` makes MuJoCo's ``l`` equal Millard's normalised fibre
    length at both ends of the range and, for pennation 0, everywhere (then ``L0 = l_opt`` exactly,
    independently of how tight the length range is).  With pennation the map is the chord of the
    (slightly convex) exact one.

    Curves: ``lmin, lmax, vmax, fpmax, fvmax`` and ``force`` are fitted to the reference Millard core
    over the muscle's operating domain (lengthrange, |v| <= 0.5 l_opt v_max, a in [0, 1]) by
    :func:`flycompile_mjcf.musclefit.fit_native_muscle` (least squares on MuJoCo's fixed
    piecewise-quadratic family; ``vmax`` is in L0/s); ``fit`` is a one-line summary of the fit's
    error, written next to the actuator.  ``timeconst`` = (activation, deactivation) time constants:
    MuJoCo uses the same activation-dependent form tau_a·(0.5 + 1.5a), tau_d/(0.5 + 1.5a) as
    Millard et al. 2013; Millard's minimum activation has no MuJoCo counterpart.

    If the shortest length is below the tendon slack length (fibre length <= 0 reachable in a
    corner of the joint box), the returned ``lengthrange`` starts at ``l_ts`` instead (comment below).
    """
    from flycompile_mjcf.musclefit import VELOCITY_FRACTION, fit_native_muscle

    lo, hi = float(lengthrange[0]), float(lengthrange[1])
    lopt, lts = muscle.optimal_fiber_length, muscle.tendon_slack_length
    h = lopt * math.sin(muscle.pennation_angle)

    def norm_fibre(L):
        return math.hypot(L - lts, h) / lopt

    if hi <= lts:
        raise FlycompileError(
            f"muscle '{muscle.name}': tendon slack length {lts!r} mm is not shorter than the longest "
            f"muscle-tendon length {hi!r} mm over the joint ranges, so the (rigid-tendon) fibre length is "
            "never positive; shorten tendon_slack_length or check the path points")
    if lo < lts:
        # Part of the joint box would need a non-positive fibre length (unphysical; it happens at box
        # corners of the published foreleg).  MuJoCo's <muscle> requires range[0] >= 0, so anchor the
        # affine map at L = l_ts instead; MuJoCo extrapolates the same map below it (zero active and
        # passive force there), so force(L) is unchanged — only the written lengthrange starts at l_ts.
        lo = lts
    rng = (norm_fibre(lo), norm_fibre(hi))
    fit = fit_native_muscle(muscle, lengthrange=(lo, hi), range_=rng, damping=tendon_damping(muscle))
    return {
        "lengthrange": (lo, hi),
        "range": rng,
        "force": fit["force"],
        "lmin": fit["lmin"],
        "lmax": fit["lmax"],
        "vmax": fit["vmax"],
        "fpmax": fit["fpmax"],
        "fvmax": fit["fvmax"],
        "timeconst": (muscle.activation_time_constant, muscle.deactivation_time_constant),
        "fit": (f"curves fitted to the Millard core over this lengthrange, |v| <= {VELOCITY_FRACTION:g} "
                f"l_opt v_max, activation 0..1: tension error rms {fit['fit_rms_pct']:.2f} %, max "
                f"{fit['fit_max_pct']:.2f} % of F_max (flycompile check-muscles evaluates MuJoCo itself)"),
    }


def tendon_damping(muscle) -> float:
    """Millard's fibre damping as a tendon damping coefficient (uN·s/mm).

    Millard et al. (2013) add ``beta·v/(l_opt·v_max)`` (times F_max) to the fibre force; with
    a rigid tendon and no pennation the fibre velocity is the tendon velocity, so
    MuJoCo's tendon damping ``d·v`` reproduces it with ``d = beta·F_max/(l_opt·v_max)``.
    """
    return muscle.fiber_damping * muscle.max_isometric_force / (
        muscle.optimal_fiber_length * muscle.max_contraction_velocity)


# ----------------------------------------------------------------------------- checks


def check_inertia(body, *, allow_balance: bool) -> bool:
    """True if the body's inertia needs MuJoCo's balanceinertia; raises if it is invalid and not allowed."""
    Ixx, Iyy, Izz, Ixy, Ixz, Iyz = body.inertia
    I = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]], dtype=float)
    ev = np.linalg.eigvalsh(I)
    if not ev[0] > 0.0:
        raise FlycompileError(
            f"body '{body.name}': inertia {list(body.inertia)} g*mm^2 is not positive definite "
            f"(principal moments {ev.tolist()}); MuJoCo requires positive principal moments")
    a, b, c = ev  # ascending: the only inequality that can fail is a + b >= c
    if a + b >= c:
        return False
    if allow_balance:
        return True
    raise FlycompileError(
        f"body '{body.name}': principal moments of inertia {ev.tolist()} g*mm^2 violate the triangle "
        f"inequality (A + B >= C: {a!r} + {b!r} < {c!r}); MuJoCo rejects such a body. Fix the spec, or "
        "compile with options.extra={'balanceinertia': True} to let MuJoCo replace the moments by their mean")


def _site_name(muscle, point) -> str:
    prefix = f"{muscle.name}-"
    return point.name if point.name.startswith(prefix) else prefix + point.name


# ----------------------------------------------------------------------------- meshes


def _mesh_assets(model, mesh_dir: str):
    """Unique mesh assets: {(file, scale): (asset name, artifact file name)} and the files' bytes, in body order.

    The files were found when the spec was lowered (``flycompile.model.assets``); ``MeshRef.read`` raises a
    FlycompileError naming the body if one has gone since.
    """
    assets: dict[tuple, tuple[str, str]] = {}
    files: dict[str, bytes] = {}
    by_file: dict[str, str] = {}  # source file -> artifact name
    used_names: set[str] = set()
    for body in model.bodies:
        for ref in body.meshes:
            key = (ref.file, tuple(ref.scale))
            if key in assets:
                continue
            src = Path(ref.file)
            if ref.file not in by_file:
                data = ref.read(owner=f"body '{body.name}'")
                fname = src.name
                k = 2
                while posixpath.join(mesh_dir, fname) in files:
                    fname = f"{src.stem}_{k}{src.suffix}"
                    k += 1
                out = posixpath.join(mesh_dir, fname) if mesh_dir else fname
                files[out] = data
                by_file[ref.file] = out
            name = src.stem
            k = 2
            while name in used_names:
                name = f"{src.stem}_{k}"
                k += 1
            used_names.add(name)
            assets[key] = (name, by_file[ref.file])
    return assets, files


# ----------------------------------------------------------------------------- the document


def _body_placement(joint):
    """(pos, quat) of the child body in its parent at q = 0: parent_frame · child_frame⁻¹."""
    Rp = joint.parent_frame.matrix()
    Rc = joint.child_frame.matrix()
    R = mul(Rp, Rc.T)
    t = np.asarray(joint.parent_frame.translation, dtype=float) - apply(R, joint.child_frame.translation)
    return t, matrix_to_quat(R)


def build(model, *, timestep: float, mesh_dir: str, lengthranges: dict, balanceinertia: bool = False,
          lengthrange_note: str = "", actuation: str = "native") -> tuple[bytes, dict[str, bytes]]:
    """The MJCF document (bytes) and the mesh files {artifact name: bytes}.

    ``actuation``: ``"native"`` writes MuJoCo ``<muscle>`` actuators (parameters fitted to the Millard
    core, :func:`native_muscle_params`); ``"core"`` writes one ``<general>`` actuator per muscle with
    ``actuator_force = ctrl`` on its tendon and no tendon damping, for the reference core to drive
    (``flycompile.sim.actuation.CoreActuation``; MuJoCo's sign: ``ctrl = -tension``).
    """
    if not timestep > 0:
        raise FlycompileError(f"timestep must be > 0 s, got {timestep!r}")
    if actuation not in ACTUATION_MODES:
        raise FlycompileError(f"unknown actuation '{actuation}' (CompileOptions.extra['actuation']). "
                              f"Available: {', '.join(ACTUATION_MODES)}")
    needs_balance = [b.name for b in model.bodies if check_inertia(b, allow_balance=balanceinertia)]
    assets, mesh_files = _mesh_assets(model, mesh_dir)

    root = ET.Element("mujoco", {"model": model.name})
    root.append(ET.Comment(
        f" Generated by flycompile from the spec '{Path(model.source).name if model.source else model.name}'. "
        "Units: length mm, mass g, time s, angle rad; force uN (= g*mm/s^2), torque uN*mm, "
        "stiffness uN*mm/rad, damping uN*mm*s/rad, inertia and armature g*mm^2. "
        "qpos is the OpenSim coordinate value (qpos0 = 0 is the pose at q = 0); "
        "reset to the keyframe 'default' for the model's default pose. "))
    compiler = _sub(root, "compiler", angle="radian", autolimits="true", inertiafromgeom="false",
                    balanceinertia="true" if needs_balance else "false")
    # explicit lengthrange on every muscle; MuJoCo's simulation-based computation hangs at fly scale
    _sub(compiler, "lengthrange", mode="none")
    _sub(root, "option", timestep=fmt(timestep), gravity=fmtv(model.gravity))
    custom = _sub(root, "custom")
    _sub(custom, "text", name="flycompile.units", data=UNITS_TEXT)
    _sub(custom, "text", name="flycompile.model", data=model.name)
    if actuation != "native":  # the default output stays as it was
        _sub(custom, "text", name="flycompile.sim.actuation", data=actuation)
    default = _sub(root, "default")
    # muscles: keep activation in [0, 1]; with tau_act ~ dt (0.1 ms at dt 0.1 ms) MuJoCo's explicit
    # activation step overshoots to 2 from rest without this clamp (measured, mujoco 4.0.1)
    _sub(default, "general", actlimited="true", actrange="0 1")

    if assets:
        asset = _sub(root, "asset")
        for (src, scale), (name, fname) in assets.items():
            _sub(asset, "mesh", name=name, file=fname, scale=fmtv(scale))

    # sites per body: path points (muscle order, point order), then landmarks
    sites: dict[str, list[tuple[str, tuple]]] = {b.name: [] for b in model.bodies}
    seen: dict[str, str] = {}

    def add_site(name, body, pos, what):
        if name in seen:
            raise FlycompileError(f"MJCF site name '{name}' is used twice ({seen[name]} and {what}); rename one")
        if body not in sites:
            raise FlycompileError(f"{what} is on body '{body}', which cannot carry an MJCF site (ground?)")
        seen[name] = what
        sites[body].append((name, pos))

    for m in model.muscles:
        for p in m.path:
            add_site(_site_name(m, p), p.body, p.pos, f"path point '{p.name}' of muscle '{m.name}'")
    for lm in model.landmarks:
        add_site(lm.name, lm.body, lm.pos, f"landmark '{lm.name}'")

    world = _sub(root, "worldbody")
    elements = {GROUND: world}
    for body in model.bodies:  # parents first
        joint = model.joint_of(body.name)
        pos, quat = _body_placement(joint)
        el = _sub(elements[body.parent], "body", name=body.name, pos=fmtv(pos), quat=fmtv(quat))
        elements[body.name] = el
        _sub(el, "inertial", pos=fmtv(body.com), mass=fmt(body.mass), fullinertia=fmtv(body.inertia))
        Rc = joint.child_frame.matrix()
        for d in joint.dofs:
            _sub(el, "joint", name=d.name, type="hinge",
                 pos=fmtv(joint.child_frame.translation), axis=fmtv(apply(Rc, d.axis)),
                 range=fmtv(d.range), limited="true" if d.clamped else "false",
                 stiffness=fmt(d.stiffness), springref=fmt(d.spring_ref),
                 damping=fmt(d.damping), armature=fmt(d.armature),
                 solreflimit=fmtv((2.0 * timestep, 1.0)), solimplimit=fmtv(SOLIMPLIMIT))
        for i, ref in enumerate(body.meshes):
            name, _ = assets[(ref.file, tuple(ref.scale))]
            _sub(el, "geom", name=f"{body.name}-mesh{i + 1}" if len(body.meshes) > 1 else f"{body.name}-mesh",
                 type="mesh", mesh=name, contype="0", conaffinity="0", group="1")
        for name, p in sites[body.name]:
            _sub(el, "site", name=name, pos=fmtv(p), size=fmt(SITE_SIZE))

    params = {}
    if model.muscles:
        tendon = _sub(root, "tendon")
        for m in model.muscles:
            lr = lengthranges[m.name]
            if actuation == "native":
                params[m.name] = native_muscle_params(m, (lr.min, lr.max))
            # core: the Millard core contains the fibre damping, so the tendon has none
            damping = tendon_damping(m) if actuation == "native" else 0.0
            sp = _sub(tendon, "spatial", name=m.name, width=fmt(TENDON_WIDTH), damping=fmt(damping))
            for p in m.path:
                _sub(sp, "site", site=_site_name(m, p))
        act = _sub(root, "actuator")
        if actuation == "core":
            act.append(ET.Comment(
                " actuation=core: actuator_force = ctrl (uN) on the muscle's tendon; the reference Millard core "
                "(flycompile.sim.actuation.CoreActuation) sets ctrl = -(tendon tension) every physics step "
                "(MuJoCo: a negative tendon force shortens the tendon); ctrl is unlimited "))
            for m in model.muscles:
                _sub(act, "general", name=m.name, tendon=m.name, ctrllimited="false", dyntype="none",
                     actlimited="false", gaintype="fixed", gainprm="1", biastype="none")
        elif lengthrange_note:
            act.append(ET.Comment(f" {lengthrange_note} "))
        for m in model.muscles if actuation == "native" else ():
            pr = params[m.name]
            lr = lengthranges[m.name]
            if pr["lengthrange"][0] != lr.min:
                act.append(ET.Comment(
                    f" {m.name}: reachable length {fmt(lr.min)}..{fmt(lr.max)} mm, but below the tendon slack "
                    f"length {fmt(m.tendon_slack_length)} mm the rigid-tendon fibre length is not positive: "
                    "lengthrange starts there; MuJoCo extrapolates the same length map below it "))
            if "fit" in pr:
                act.append(ET.Comment(f" {m.name}: {pr['fit']} "))
            _sub(act, "muscle", name=m.name, tendon=m.name, ctrllimited="true", ctrlrange="0 1",
                 lengthrange=fmtv(pr["lengthrange"]), force=fmt(pr["force"]), range=fmtv(pr["range"]),
                 lmin=fmt(pr["lmin"]), lmax=fmt(pr["lmax"]), vmax=fmt(pr["vmax"]),
                 fpmax=fmt(pr["fpmax"]), fvmax=fmt(pr["fvmax"]), timeconst=fmtv(pr["timeconst"]))
        sensor = _sub(root, "sensor")
        for m in model.muscles:
            _sub(sensor, "tendonpos", name=f"{m.name}-length", tendon=m.name)
            _sub(sensor, "tendonvel", name=f"{m.name}-velocity", tendon=m.name)
            _sub(sensor, "actuatorfrc", name=f"{m.name}-force", actuator=m.name)

    if model.dofs:
        key = _sub(root, "keyframe")
        _sub(key, "key", name="default", qpos=fmtv(model.default_q()))

    ET.indent(root, space="  ")
    text = "<?xml version='1.0' encoding='utf-8'?>\n" + ET.tostring(root, encoding="unicode") + "\n"
    return text.encode("utf-8"), mesh_files
