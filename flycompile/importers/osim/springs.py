"""SpringGeneralizedForce on a coordinate → that DoF's stiffness, spring_ref and damping (several springs summed)."""

from __future__ import annotations

from flycompile.importers.osim.reading import Reading


def spring(r: Reading, f, dofs_by_name: dict, *, locked: list, all_coords: set) -> None:
    """Set the stiffness, spring_ref and damping of the DoF the spring acts on (in ``dofs_by_name``, in place)."""
    d = r.doc
    cname = d.text(f, "coordinate")
    if cname not in dofs_by_name:
        why = "is locked" if cname in locked else ("belongs to a body not kept" if cname in all_coords else "does not exist")
        if cname not in all_coords:
            raise d.err(f"coordinate '{cname}' not found", f)
        r.warn(f"SpringGeneralizedForce '{f.get('name')}' on '{cname}' not imported: the coordinate {why}")
        return
    if not d.boolean(f, "appliesForce", True):
        r.warn(f"SpringGeneralizedForce '{f.get('name')}' has appliesForce false; not imported")
        return
    k = d.num(f, "stiffness", 0.0)
    rest = d.num(f, "rest_length", 0.0)
    c = d.num(f, "viscosity", 0.0)
    dof = dofs_by_name[cname]
    prov = {"provenance": "literature", "source": f"{r.src} (SpringGeneralizedForce {f.get('name')})"}
    if "stiffness" in dof or "damping" in dof:
        # two springs on one coordinate: k1(q-r1) + k2(q-r2) = (k1+k2)(q - (k1 r1 + k2 r2)/(k1+k2))
        k0 = dof.get("stiffness", {"value": 0.0})["value"]
        r0 = dof.get("spring_ref", dof["default"])
        c0 = dof.get("damping", {"value": 0.0})["value"]
        ksum = k0 + k
        rest = (k0 * r0 + k * rest) / ksum if ksum else rest
        k, c = ksum, c0 + c
        prov["source"] = f"{r.src} (sum of SpringGeneralizedForces on {cname})"
    if k < 0 or c < 0:
        raise d.err("negative stiffness or viscosity is not supported", f)
    dof["stiffness"] = {"value": k, **prov}
    dof["spring_ref"] = rest
    dof["damping"] = {"value": c, **prov}
