"""Tests of the OpenSim importer (flycompile.importers.osim), the spec YAML writer, and the bundled foreleg spec.

OpenSim (when installed) is the oracle: the importer must reproduce every number
of the paper's .osim, and world poses / muscle lengths must agree to round-off.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

import flycompile
from flycompile.errors import FlycompileError
from flycompile.importers import OsimImportError, dump_spec_yaml, import_osim, import_osim_to_file, parse_units
from flycompile.model.kinematics import body_transforms, path_length, point_world
from flycompile.model.lower import lower
from flycompile.spec.language import Spec
from flycompile.spec.load import load_spec

ROOT = Path(__file__).resolve().parents[2]
DROSO = ROOT / "specs" / "drosophila"
OSIM = DROSO / "source" / "flymimic_best_combined.osim"
FORELEG = DROSO / "foreleg.yaml"
LEG = r"^(Thorax|LF(Coxa|Trochanter|Femur|Tibia|Tarsus[1-5]))$"
MESHES = [DROSO / "meshes"]  # the .osim's '../meshes/stl/' does not exist next to the project copy


def _model(data: dict):
    return lower(Spec.model_validate(data))


@pytest.fixture(scope="module")
def paper():
    w: list[str] = []
    return import_osim(OSIM, units="mm,g,s", mesh_search=MESHES, warnings=w), w


@pytest.fixture(scope="module")
def osim_model():
    osim = pytest.importorskip("opensim")
    m = osim.Model(str(OSIM))
    s = m.initSystem()
    return osim, m, s


def _v(vec, n=3):
    return tuple(vec.get(i) for i in range(n))


# ----------------------------------------------------------------------------- the paper's model vs OpenSim
def test_paper_numbers_match_opensim_exactly(paper, osim_model):
    osim, om, _ = osim_model
    data, _ = paper
    bodies = {b["name"]: b for b in data["bodies"]}
    assert set(bodies) == {om.getBodySet().get(i).getName() for i in range(om.getBodySet().getSize())}
    for name, b in bodies.items():
        ob = om.getBodySet().get(name)
        assert b["mass"] == ob.getMass(), name
        assert tuple(b["com"]) == _v(ob.getMassCenter()), name
        assert tuple(b["inertia"]) == _v(ob.get_inertia(), 6), name
        if re.match(LEG, name):  # the bodies whose meshes are bundled
            assert len(b["meshes"]) == 1, name
        for mesh in b.get("meshes", []):
            g = osim.Mesh.safeDownCast(ob.get_attached_geometry(0))
            assert Path(mesh["file"]).name == Path(g.get_mesh_file()).name
            assert tuple(mesh["scale"]) == _v(g.get_scale_factors())
    dofs = {d["name"]: d for j in data["joints"] for d in j["dofs"]}
    cs = om.getCoordinateSet()
    free = [cs.get(i) for i in range(cs.getSize()) if not cs.get(i).getDefaultLocked()]
    assert sorted(dofs) == sorted(c.getName() for c in free)
    for c in free:
        d = dofs[c.getName()]
        assert tuple(d["range"]) == (c.getRangeMin(), c.getRangeMax())
        assert d["default"] == c.getDefaultValue()
        assert d["clamped"] == c.getDefaultClamped()
    muscles = {m["name"]: m for m in data["muscles"]}
    assert len(muscles) == om.getMuscles().getSize() == 15
    for i in range(om.getMuscles().getSize()):
        om_mu = osim.Millard2012EquilibriumMuscle.safeDownCast(om.getMuscles().get(i))
        mu = muscles[om_mu.getName()]
        assert mu["max_isometric_force"] == om_mu.getMaxIsometricForce()
        assert mu["optimal_fiber_length"] == om_mu.getOptimalFiberLength()
        assert mu["tendon_slack_length"] == om_mu.getTendonSlackLength()
        assert mu["pennation_angle"] == om_mu.getPennationAngleAtOptimalFiberLength()
        assert mu["max_contraction_velocity"] == om_mu.getMaxContractionVelocity()
        assert mu["activation_time_constant"] == om_mu.get_activation_time_constant()
        assert mu["deactivation_time_constant"] == om_mu.get_deactivation_time_constant()
        assert mu["minimum_activation"] == om_mu.get_minimum_activation()
        assert mu["fiber_damping"] == om_mu.get_fiber_damping()
        assert mu["ignore_tendon_compliance"] == om_mu.get_ignore_tendon_compliance()
        pps = om_mu.getGeometryPath().getPathPointSet()
        assert len(mu["path"]) == pps.getSize()
        for k, p in enumerate(mu["path"]):
            pp = osim.PathPoint.safeDownCast(pps.get(k))
            assert p["name"] == pp.getName()
            assert p["body"] == pp.getParentFrame().getName()
            assert tuple(p["pos"]) == _v(pp.get_location())
    assert tuple(data["gravity"]) == _v(om.getGravity())


def _set_and_compare(osim, om, s, model, q):
    cs = om.getCoordinateSet()
    for n, v in zip(model.dof_names, q):
        cs.get(n).setValue(s, float(v), False)
    om.realizePosition(s)
    Ts = body_transforms(model, q)
    pos = rot = length = 0.0
    for b in model.bodies:
        T = om.getBodySet().get(b.name).getTransformInGround(s)
        p = np.array(_v(T.p()))
        R = np.array([[T.R().get(i, j) for j in range(3)] for i in range(3)])
        pos = max(pos, float(np.abs(p - Ts[b.name][:3, 3]).max()))
        rot = max(rot, float(np.abs(R - Ts[b.name][:3, :3]).max()))
    for mu in model.muscles:
        length = max(length, abs(om.getMuscles().get(mu.name).getLength(s) - path_length(Ts, mu.path)))
    return pos, rot, length


def test_paper_kinematics_match_opensim(paper, osim_model):
    osim, om, s = osim_model
    model = _model(paper[0])
    rng = np.random.default_rng(0)
    lo, hi = model.q_range().T
    worst = np.zeros(3)
    for k in range(15):
        q = model.default_q() if k == 0 else lo + (hi - lo) * rng.random(len(lo))
        worst = np.maximum(worst, _set_and_compare(osim, om, s, model, q))
    assert worst[0] < 1e-9 and worst[1] < 1e-12 and worst[2] < 1e-9, worst


def test_locked_coordinates_fold_into_welds(osim_model):
    """The paper's right foreleg has every coordinate locked: it must come out welded, in OpenSim's place."""
    osim, om, s = osim_model
    w: list[str] = []
    data = import_osim(OSIM, units="mm,g,s", mesh_search=MESHES, keep=r"^(Thorax|RF.*)$", warnings=w)
    assert data["joints"] == []
    assert all("frame" in b for b in data["bodies"])
    assert sum("is locked" in x for x in w) == 7
    model = _model(data)
    cs = om.getCoordinateSet()
    for i in range(cs.getSize()):  # the paper's default pose
        c = cs.get(i)
        c.setValue(s, c.getDefaultValue(), False)
    pos, rot, _ = _set_and_compare(osim, om, s, model, np.zeros(0))
    assert pos < 1e-9 and rot < 1e-12


# ----------------------------------------------------------------------------- a synthetic model covering the cases
SYN = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40600">
<Model name="synthetic">
  <gravity>0 0 -9806.65</gravity>
  <length_units>mm</length_units>
  <force_units>uN</force_units>
  <BodySet name="bodyset"><objects>
    <Body name="base"><mass>0.001</mass><mass_center>0 0 0</mass_center><inertia>1e-6 1e-6 1e-6 0 0 0</inertia></Body>
    <Body name="a"><mass>0.0001</mass><mass_center>0.01 0.02 -0.2</mass_center><inertia>2e-7 2e-7 3e-8 1e-9 0 0</inertia></Body>
    <Body name="b"><mass>0.0001</mass><mass_center>0 0 -0.2</mass_center><inertia>2e-7 2e-7 3e-8 0 0 0</inertia></Body>
    <Body name="c"><mass>0.0001</mass><mass_center>0 0 -0.1</mass_center><inertia>2e-7 2e-7 3e-8 0 0 0</inertia></Body>
    <Body name="d"><mass>0.0001</mass><mass_center>0 0 -0.1</mass_center><inertia>2e-7 2e-7 3e-8 0 0 0</inertia></Body>
    <Body name="e"><mass>0.0001</mass><mass_center>0 0 -0.1</mass_center><inertia>2e-7 2e-7 3e-8 0 0 0</inertia></Body>
  </objects></BodySet>
  <JointSet name="jointset"><objects>
    <WeldJoint name="j_base">
      <socket_parent_frame>ground_offset</socket_parent_frame><socket_child_frame>base_offset</socket_child_frame>
      <frames>
        <PhysicalOffsetFrame name="ground_offset"><socket_parent>/ground</socket_parent><translation>0 4 0.5</translation><orientation>-1.57 0.2 0.1</orientation></PhysicalOffsetFrame>
        <PhysicalOffsetFrame name="base_offset"><socket_parent>/bodyset/base</socket_parent><translation>0.1 0 0.05</translation><orientation>0 0.3 0</orientation></PhysicalOffsetFrame>
      </frames>
    </WeldJoint>
    <CustomJoint name="j_a">
      <socket_parent_frame>base_offset</socket_parent_frame><socket_child_frame>a_offset</socket_child_frame>
      <coordinates>
        <Coordinate name="a_yaw"><default_value>0.2</default_value><range>-1 1</range></Coordinate>
        <Coordinate name="a_pitch"><default_value>0.7</default_value><range>-1 1.5</range><locked>true</locked></Coordinate>
        <Coordinate name="a_roll"><default_value>-0.3</default_value><range>-1 1</range><clamped>true</clamped></Coordinate>
      </coordinates>
      <frames>
        <PhysicalOffsetFrame name="base_offset"><socket_parent>/bodyset/base</socket_parent><translation>0.1 0.2 -0.3</translation><orientation>0.1 -0.2 0.3</orientation></PhysicalOffsetFrame>
        <PhysicalOffsetFrame name="a_offset"><socket_parent>/bodyset/a</socket_parent><translation>0.01 -0.02 0.03</translation><orientation>0.05 0 -0.1</orientation></PhysicalOffsetFrame>
      </frames>
      <SpatialTransform>
        <TransformAxis name="rotation1"><coordinates>a_yaw</coordinates><axis>1 0 0</axis><LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction></TransformAxis>
        <TransformAxis name="rotation2"><coordinates>a_pitch</coordinates><axis>0 1 0</axis><LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction></TransformAxis>
        <TransformAxis name="rotation3"><coordinates>a_roll</coordinates><axis>0 0.6 0.8</axis><LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction></TransformAxis>
        <TransformAxis name="translation1"><coordinates/><axis>1 0 0</axis><Constant name="function"><value>0.05</value></Constant></TransformAxis>
        <TransformAxis name="translation2"><coordinates/><axis>0 1 0</axis><Constant name="function"><value>-0.02</value></Constant></TransformAxis>
        <TransformAxis name="translation3"><coordinates/><axis>0 0 1</axis><Constant name="function"><value>0</value></Constant></TransformAxis>
      </SpatialTransform>
    </CustomJoint>
    <PinJoint name="j_b">
      <socket_parent_frame>a_offset</socket_parent_frame><socket_child_frame>b_offset</socket_child_frame>
      <coordinates><Coordinate name="b_flex"><default_value>0.5</default_value><range>0 2</range></Coordinate></coordinates>
      <frames>
        <PhysicalOffsetFrame name="a_offset"><socket_parent>/bodyset/a</socket_parent><translation>0 0 -0.5</translation><orientation>1.5707963267948966 0 0</orientation></PhysicalOffsetFrame>
        <PhysicalOffsetFrame name="b_offset"><socket_parent>/bodyset/b</socket_parent><translation>0 0 0.02</translation><orientation>0 0 0.2</orientation></PhysicalOffsetFrame>
      </frames>
    </PinJoint>
    <CustomJoint name="j_c">
      <socket_parent_frame>b_offset</socket_parent_frame><socket_child_frame>/bodyset/c</socket_child_frame>
      <coordinates>
        <Coordinate name="c_1"><default_value>0.4</default_value><range>-1 1</range><locked>true</locked></Coordinate>
        <Coordinate name="c_2"><default_value>-0.6</default_value><range>-1 1</range><locked>true</locked></Coordinate>
      </coordinates>
      <frames>
        <PhysicalOffsetFrame name="b_offset"><socket_parent>../../../bodyset/b</socket_parent><translation>0.01 0 -0.4</translation><orientation>0 0.1 0</orientation></PhysicalOffsetFrame>
      </frames>
      <SpatialTransform>
        <TransformAxis name="rotation1"><coordinates>c_1</coordinates><axis>0 0 1</axis><LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction></TransformAxis>
        <TransformAxis name="rotation2"><coordinates></coordinates><axis>1 0 0</axis><Constant name="function"><value>0.25</value></Constant></TransformAxis>
        <TransformAxis name="rotation3"><coordinates>c_2</coordinates><axis>0 1 0</axis><LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction></TransformAxis>
        <TransformAxis name="translation1"><coordinates/><axis>0 0 1</axis><Constant name="function"><value>-0.03</value></Constant></TransformAxis>
        <TransformAxis name="translation2"><coordinates/><axis>0 1 0</axis><Constant name="function"><value>0</value></Constant></TransformAxis>
        <TransformAxis name="translation3"><coordinates/><axis>1 0 0</axis><Constant name="function"><value>0</value></Constant></TransformAxis>
      </SpatialTransform>
    </CustomJoint>
    <CustomJoint name="j_d">
      <socket_parent_frame>/bodyset/c</socket_parent_frame><socket_child_frame>d_offset</socket_child_frame>
      <coordinates>
        <Coordinate name="d_1"><default_value>0.1</default_value><range>-1 1</range></Coordinate>
        <Coordinate name="d_2"><default_value>0.3</default_value><range>-1 1</range></Coordinate>
      </coordinates>
      <frames>
        <PhysicalOffsetFrame name="d_offset"><socket_parent>/bodyset/d</socket_parent><translation>0 0 0.01</translation><orientation>0.2 0 0</orientation></PhysicalOffsetFrame>
      </frames>
      <SpatialTransform>
        <TransformAxis name="rotation1"><coordinates>d_1</coordinates><axis>0 0 1</axis><LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction></TransformAxis>
        <TransformAxis name="rotation2"><coordinates></coordinates><axis>1 0 0</axis><Constant name="function"><value>0.4</value></Constant></TransformAxis>
        <TransformAxis name="rotation3"><coordinates>d_2</coordinates><axis>0 1 0</axis><LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction></TransformAxis>
        <TransformAxis name="translation1"><coordinates/><axis>0 0 1</axis><Constant name="function"><value>0</value></Constant></TransformAxis>
        <TransformAxis name="translation2"><coordinates/><axis>0 1 0</axis><Constant name="function"><value>0</value></Constant></TransformAxis>
        <TransformAxis name="translation3"><coordinates/><axis>1 0 0</axis><Constant name="function"><value>0</value></Constant></TransformAxis>
      </SpatialTransform>
    </CustomJoint>
    <WeldJoint name="j_e">
      <socket_parent_frame>/bodyset/d</socket_parent_frame><socket_child_frame>e_offset</socket_child_frame>
      <frames>
        <PhysicalOffsetFrame name="e_offset"><socket_parent>/bodyset/e</socket_parent><translation>0.02 0.01 0.3</translation><orientation>0.1 0.2 0.3</orientation></PhysicalOffsetFrame>
      </frames>
    </WeldJoint>
  </objects></JointSet>
  <ForceSet name="forceset"><objects>
    <Millard2012EquilibriumMuscle name="m1">
      <GeometryPath name="path"><PathPointSet><objects>
        <PathPoint name="p1"><socket_parent_frame>/bodyset/base</socket_parent_frame><location>0.1 0.2 0.1</location></PathPoint>
        <PathPoint name="p2"><socket_parent_frame>/jointset/j_a/base_offset</socket_parent_frame><location>0.0 0.05 -0.1</location></PathPoint>
        <PathPoint name="p3"><socket_parent_frame>/bodyset/b</socket_parent_frame><location>0.03 0 -0.2</location></PathPoint>
        <PathPoint name="p4"><socket_parent_frame>/bodyset/e</socket_parent_frame><location>0.01 0 -0.1</location></PathPoint>
      </objects></PathPointSet></GeometryPath>
      <max_isometric_force>10</max_isometric_force><optimal_fiber_length>0.2</optimal_fiber_length><tendon_slack_length>0.05</tendon_slack_length>
    </Millard2012EquilibriumMuscle>
    <Thelen2003Muscle name="m2">
      <GeometryPath name="path"><PathPointSet><objects>
        <PathPoint name="p1"><socket_parent_frame>/bodyset/a</socket_parent_frame><location>0.02 0.0 -0.1</location></PathPoint>
        <PathPoint name="p2"><socket_parent_frame>/bodyset/c</socket_parent_frame><location>0.01 0.01 -0.05</location></PathPoint>
      </objects></PathPointSet></GeometryPath>
      <max_isometric_force>5</max_isometric_force><optimal_fiber_length>0.15</optimal_fiber_length><tendon_slack_length>0.05</tendon_slack_length>
    </Thelen2003Muscle>
    <DeGrooteFregly2016Muscle name="m3">
      <GeometryPath name="path"><PathPointSet><objects>
        <PathPoint name="p1"><socket_parent_frame>/bodyset/c</socket_parent_frame><location>0.02 0.0 -0.01</location></PathPoint>
        <PathPoint name="p2"><socket_parent_frame>/bodyset/e</socket_parent_frame><location>0.01 0.01 -0.05</location></PathPoint>
      </objects></PathPointSet></GeometryPath>
      <max_isometric_force>7</max_isometric_force><optimal_fiber_length>0.12</optimal_fiber_length><tendon_slack_length>0.04</tendon_slack_length>
    </DeGrooteFregly2016Muscle>
    <SpringGeneralizedForce name="s_b"><coordinate>b_flex</coordinate><stiffness>0.4</stiffness><rest_length>1.0</rest_length><viscosity>0.02</viscosity></SpringGeneralizedForce>
  </objects></ForceSet>
  <MarkerSet name="markerset"><objects>
    <Marker name="tip"><socket_parent_frame>/bodyset/e</socket_parent_frame><location>0 0 -0.2</location></Marker>
  </objects></MarkerSet>
</Model>
</OpenSimDocument>
"""


@pytest.fixture()
def syn(tmp_path):
    p = tmp_path / "syn.osim"
    p.write_text(SYN)
    return p


def test_synthetic_model_matches_opensim(syn):
    """Partially locked CustomJoint, constant rotations and translations, PinJoint, chained/relative frames."""
    osim = pytest.importorskip("opensim")
    w: list[str] = []
    data = import_osim(syn, warnings=w)
    model = _model(data)
    assert model.dof_names == ("a_yaw", "a_roll", "b_flex", "d_1", "d_2")
    assert [j.name for j in model.joints if j.is_weld] == ["base_weld", "c_weld", "e_weld"]
    om = osim.Model(str(syn))
    s = om.initSystem()
    rng = np.random.default_rng(1)
    lo, hi = model.q_range().T
    worst = np.zeros(3)
    for k in range(10):
        q = model.default_q() if k == 0 else lo + (hi - lo) * rng.random(len(lo))
        worst = np.maximum(worst, _set_and_compare(osim, om, s, model, q))
    assert worst[0] < 1e-12 and worst[1] < 1e-12 and worst[2] < 1e-12, worst
    # markers become landmarks; station positions agree
    lm = model.landmarks[0]
    st = om.getBodySet().get(lm.body).findStationLocationInGround(s, osim.Vec3(*lm.pos))
    assert np.abs(np.array(_v(st)) - point_world(body_transforms(model, q), lm.body, lm.pos)).max() < 1e-12


def test_synthetic_model_without_opensim(syn):
    w: list[str] = []
    data = import_osim(syn, warnings=w)
    assert data["units"] == {"length": "mm", "mass": "g", "time": "s", "angle": "rad", "force": "uN"}
    dof = {d["name"]: d for j in data["joints"] for d in j["dofs"]}
    # the spring becomes the DoF's passive properties
    assert dof["b_flex"]["stiffness"]["value"] == 0.4 and dof["b_flex"]["spring_ref"] == 1.0
    assert dof["b_flex"]["damping"]["value"] == 0.02
    assert dof["a_roll"]["clamped"] is True and dof["a_yaw"]["clamped"] is False  # OpenSim 4.6 default: false
    mus = {m["name"]: m for m in data["muscles"]}
    assert mus["m2"]["activation_time_constant"] == 0.015  # Thelen2003 default
    assert mus["m3"]["deactivation_time_constant"] == 0.06  # DeGrooteFregly2016 default
    assert mus["m1"]["fiber_damping"] == 0.1 and mus["m1"]["minimum_activation"] == 0.01  # Millard defaults
    # a path point on an offset frame is expressed in its body
    assert mus["m1"]["path"][1]["body"] == "base"
    assert sum("is locked" in x for x in w) == 3
    assert any("Thelen2003Muscle" in x for x in w)


def test_keep_regex_prunes_bodies_and_muscles(paper):
    w: list[str] = []
    leg = import_osim(OSIM, units="mm,g,s", mesh_search=MESHES, keep=LEG, warnings=w)
    assert [b["name"] for b in leg["bodies"]] == ["Thorax", "LFCoxa", "LFTrochanter", "LFFemur", "LFTibia",
                                                  "LFTarsus1", "LFTarsus2", "LFTarsus3", "LFTarsus4", "LFTarsus5"]
    assert len(leg["muscles"]) == 15 and w == []
    # ancestors are kept; muscles with a point on a dropped body are dropped, with a warning naming them
    w = []
    coxa = import_osim(OSIM, units="mm,g,s", mesh_search=MESHES, keep=r"^LFCoxa$", warnings=w)
    assert [b["name"] for b in coxa["bodies"]] == ["Thorax", "LFCoxa"]
    assert coxa["joints"][0]["name"] == "joint_LFCoxa" and len(coxa["muscles"]) == 7
    dropped = [x for x in w if x.startswith("muscle ")]
    assert len(dropped) == 8 and all("dropped" in x for x in dropped)
    assert any("LFTibia_extensor_93932" in x and "LFFemur" in x for x in dropped)
    # a regex that also matches LFuniculus (an antenna segment) pulls in its ancestors: Head and LPedicel
    wide = import_osim(OSIM, units="mm,g,s", mesh_search=MESHES, keep=r"^(Thorax|LF.*)$", warnings=[])
    assert {"LFuniculus", "LPedicel", "Head"} <= {b["name"] for b in wide["bodies"]}
    with pytest.raises(FlycompileError, match="matches no body"):
        import_osim(OSIM, units="mm,g,s", mesh_search=MESHES, keep=r"^Wing$")
    # the full import keeps every body; imported values are the file's (provenance names it)
    full, _ = paper
    assert len(full["bodies"]) == 71
    assert full["bodies"][0]["provenance"] == {"kind": "literature", "source": OSIM.name}


def test_units_from_file_and_option():
    w: list[str] = []
    data = import_osim(OSIM, keep=LEG, mesh_search=MESHES, warnings=w)  # the file says m and N
    assert data["units"] == {"length": "m", "mass": "kg", "time": "s", "angle": "rad", "force": "N"}
    assert any("gravity" in x and "mm" in x for x in w)  # 9806.65 m/s^2 is suspicious: the hint names mm
    assert parse_units("mm,g,s") == {"length": "mm", "mass": "g", "time": "s", "angle": "rad", "force": "uN"}
    assert parse_units("s g mm")["force"] == "uN"
    assert parse_units("m,kg")["force"] == "N"
    with pytest.raises(FlycompileError, match="cannot place"):
        parse_units("mm,g,furlong")
    with pytest.raises(FlycompileError, match="no mass unit"):
        parse_units("mm,s")


# ----------------------------------------------------------------------------- clear errors
def _broken(tmp_path, edits) -> Path:
    text = SYN
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    p = tmp_path / "broken.osim"
    p.write_text(text)
    return p


_ROLL = '<coordinates>a_roll</coordinates><axis>0 0.6 0.8</axis><LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction>'
_T1 = '<TransformAxis name="translation1"><coordinates/><axis>1 0 0</axis><Constant name="function"><value>0.05</value></Constant>'
_P3 = '<PathPoint name="p3"><socket_parent_frame>/bodyset/b</socket_parent_frame><location>0.03 0 -0.2</location></PathPoint>'


@pytest.mark.parametrize("edits,message,element", [
    ([('<PinJoint name="j_b">', '<BallJoint name="j_b">'), ("</PinJoint>", "</BallJoint>")],
     "unsupported joint type <BallJoint> (supported: WeldJoint, PinJoint, CustomJoint)", "BallJoint 'j_b'"),
    ([(_ROLL, _ROLL.replace("> 1 0<", "> 2 0<"))], "coefficients 2 0 of coordinate 'a_roll' are not the identity",
     "LinearFunction 'function'"),
    ([(_ROLL, '<coordinates>a_roll</coordinates><axis>0 0.6 0.8</axis><SimmSpline name="function"><x> 0 1</x><y> 0 1</y></SimmSpline>')],
     "function <SimmSpline> of coordinate 'a_roll' is not supported", "SimmSpline 'function'"),
    ([(_T1, '<TransformAxis name="translation1"><coordinates>a_yaw</coordinates><axis>1 0 0</axis>'
             '<LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction>')],
     "coordinate-driven translation ('a_yaw') is not supported", "TransformAxis 'translation1'"),
    ([(_P3, _P3.replace("<PathPoint", "<ConditionalPathPoint").replace("</PathPoint>", "</ConditionalPathPoint>"))],
     "is not supported (only plain PathPoint)", "ConditionalPathPoint 'p3'"),
    ([(_P3, _P3.replace("/bodyset/b", "/bodyset/nowhere"))], "frame '/bodyset/nowhere' not found", "PathPoint 'p3'"),
    ([('<Thelen2003Muscle name="m2">', '<Schutte1993Muscle_Deprecated name="m2">'),
      ("</Thelen2003Muscle>", "</Schutte1993Muscle_Deprecated>")], "unsupported muscle type", "Schutte1993Muscle_Deprecated 'm2'"),
    ([('<Coordinate name="b_flex"><default_value>0.5</default_value>', '<Coordinate name="b_flex"><default_value>5</default_value>')],
     "default_value 5.0 is outside its range", "Coordinate 'b_flex'"),
])
def test_unsupported_elements_are_named(tmp_path, edits, message, element):
    p = _broken(tmp_path, edits)
    with pytest.raises(OsimImportError) as e:
        import_osim(p)
    msg = str(e.value)
    assert isinstance(e.value, FlycompileError)
    assert msg.startswith(str(p) + ":"), msg  # file:line: element: message
    assert message in msg and element in msg, msg
    line = int(msg[len(str(p)) + 1:].split(":", 1)[0])
    assert p.read_text().splitlines()[line - 1].strip().startswith("<")


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(OsimImportError, match="file not found") as e:
        import_osim(tmp_path / "nope.osim")
    assert "nope.osim" in str(e.value)
    bad = tmp_path / "bad.osim"
    bad.write_text("<OpenSimDocument Version='40600'><Model>")
    with pytest.raises(OsimImportError, match="not valid XML"):
        import_osim(bad)
    old = tmp_path / "old.osim"
    old.write_text("<OpenSimDocument Version='30000'><Model/></OpenSimDocument>")
    with pytest.raises(OsimImportError, match="older than OpenSim 4.0"):
        import_osim(old)


# ----------------------------------------------------------------------------- YAML writer
def test_yaml_writer_round_trips_exactly():
    data = {
        "name": "x", "n": 3, "flag": True, "none": None,
        "strings": ["yes", "null", "1.0", "a: b", "µN", "", "plain_name-1", "#x"],
        "vec": [1e-05, 1e16, -0.0, 5e-324, 0.1 + 0.2, 1.7976931348623157e308, 2.5, -3.0],
        "items": [{"name": "a", "pos": [0.1, 0.2, 0.3], "sub": {"value": 1e-7, "provenance": "literature"}},
                  {"name": "b", "list": [{"k": 1.0}]}],
    }
    text = dump_spec_yaml(data, header="head", comments={("items", 0): "first", ("name",): "the name"})
    back = yaml.safe_load(text)
    assert back == data
    for a, b in zip(back["vec"], data["vec"]):
        assert math.copysign(1, a) == math.copysign(1, b) and a == b
    assert text == dump_spec_yaml(data, header="head", comments={("items", 0): "first", ("name",): "the name"})
    assert "1.0e-05" in text and "# first" in text and text.startswith("# head\n")


def test_import_osim_to_file(tmp_path):
    out = tmp_path / "sub" / "leg.yaml"
    w = import_osim_to_file(OSIM, out, keep=LEG, units="mm,g,s", mesh_search=[DROSO / "meshes"])
    assert w == []
    raw = yaml.safe_load(out.read_text())
    mesh = raw["bodies"][0]["meshes"][0]["file"]
    assert not Path(mesh).is_absolute() and (out.parent / mesh).resolve() == (DROSO / "meshes" / "Thorax.stl").resolve()
    loaded = load_spec(out)
    assert len(loaded.spec.muscles) == 15


# ----------------------------------------------------------------------------- the bundled foreleg spec
def test_foreleg_spec_loads():
    m = flycompile.load_model(FORELEG)
    assert m.dof_names == ("joint_LFCoxa_yaw", "joint_LFCoxa_pitch", "joint_LFCoxa_roll", "joint_LFTrochanter_yaw",
                           "joint_LFTrochanter_pitch", "joint_LFTrochanter_roll", "joint_LFTibia_pitch")
    assert len(m.muscles) == 15
    assert [j.name for j in m.joints if j.dofs] == ["thorax_coxa", "coxa_trochanter", "femur_tibia"]
    assert {mu.group for mu in m.muscles} == {"ThC", "CTr", "FTi"}
    assert all(mu.actions for mu in m.muscles)
    assert [d.spring_ref for d in m.dofs] == [-0.11, 0.35, 0.5, -0.1, -2.8, 0.0, 2.0]
    assert all(d.armature == 5e-4 and d.damping == 0.02 and d.stiffness == 0.4 for d in m.dofs)
    assert [lm.name for lm in m.landmarks] == ["ThC", "CTr", "FTi", "TiTa", "Claw"]
    for b in m.bodies:
        assert b.meshes and all(Path(x.file).is_file() for x in b.meshes)
    # flexors and extensors about the same DoF have opposite moment arms at the default pose (paper, Fig. 3D)
    q0 = m.default_q()
    for mu in m.muscles:
        for a in mu.actions:
            i = m.dof_names.index(a.dof)
            qp, qm = q0.copy(), q0.copy()
            qp[i] += 1e-6
            qm[i] -= 1e-6
            r = -(path_length(body_transforms(m, qp), mu.path) - path_length(body_transforms(m, qm), mu.path)) / 2e-6
            assert np.sign(r) == a.direction, (mu.name, a.dof, r)


def test_foreleg_spec_is_what_make_foreleg_produces(tmp_path):
    from _data import generator

    mod = generator("make_foreleg")
    out = tmp_path / "foreleg.yaml"
    warnings = mod.make(out, OSIM)
    assert warnings == []
    assert out.read_bytes() == FORELEG.read_bytes(), \
        "specs/drosophila/foreleg.yaml is stale: run python -m specs.drosophila.generators.make_foreleg"
    for f in (tmp_path / "meshes").iterdir():
        assert f.read_bytes() == (DROSO / "meshes" / f.name).read_bytes()
    # every mesh the foreleg needs is bundled (meshes/ also holds the middle and hind legs', from make_legs.py)
    assert {p.name for p in (tmp_path / "meshes").iterdir()} <= {p.name for p in (DROSO / "meshes").iterdir()}
