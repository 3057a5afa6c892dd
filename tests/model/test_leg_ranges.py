"""The middle and hind legs' joint ranges (make_legs.py via leg_ranges.py): every range labelled with its source,
the shares of recorded frames inside them that the specs claim recomputed from the recordings, and the mirroring
of the right legs' keypoints checked against the right leg fly.yaml builds (include: {mirror: xz})."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

import flycompile  # noqa: E402
from flycompile import load_spec  # noqa: E402

from _data import generator  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SPECS = ROOT / "specs" / "drosophila"
LEGS = {"LM": SPECS / "midleg.yaml", "LH": SPECS / "hindleg.yaml"}
lr = generator("leg_ranges")
CLAIM = re.compile(r"frames inside: ((?:[LR][MH] \d+/\d+(?:, )?)+)")


@pytest.fixture(scope="module")
def solved():
    """Each leg's model and every recording side solved on it (the generator's own IK settings)."""
    out = {}
    for leg, path in LEGS.items():
        model = flycompile.load_model(path)
        out[leg] = (model, lr.solve_all(model, leg))
    return out


@pytest.mark.parametrize("leg", LEGS)
def test_every_range_is_labelled_with_its_source(leg):
    spec = load_spec(LEGS[leg]).spec
    recordings = list(lr.RECORDINGS_USED)
    for j in spec.joints:
        for d in j.dofs:
            assert d.provenance.kind in ("estimated", "literature"), d.name
            src = d.provenance.source
            assert "range" in src and "literature" in src, (d.name, src)
            if not d.name.endswith("Trochanter_yaw"):  # the CTr yaw is the foreleg's: the recordings hold it at 0
                assert all(r in src for r in recordings) and "mirrored" in src, (d.name, src)
                assert CLAIM.search(src), (d.name, src)
    assert "NOT YET GOOD FOR muscle-driven replay" in spec.description and "GOOD FOR kinematics" in spec.description


@pytest.mark.parametrize("leg", LEGS)
def test_the_shares_of_frames_inside_the_ranges_are_what_the_spec_claims(solved, leg):
    """Each DoF's source says how many frames of each side lie inside its range, and the description how many
    have every DoF inside: both recomputed here from the recordings, on the spec's own ranges."""
    model, sides = solved[leg]
    by = {s.name: s for s in sides}
    assert sorted(by) == sorted([leg, "R" + leg[1]])
    spec = load_spec(LEGS[leg]).spec
    sources = {d.name: d.provenance.source for j in spec.joints for d in j.dofs}
    every = {n: np.ones(len(s.frames), bool) for n, s in by.items()}
    checked = 0
    for i, d in enumerate(model.dofs):
        lo, hi = np.degrees(d.range)
        m = CLAIM.search(sources[d.name])
        if m is None:
            continue
        for item in m.group(1).split(", "):
            name, frac = item.split(" ")
            k, n = (int(x) for x in frac.split("/"))
            s = by[name]
            ins = lr.inside(s.q_deg[:, i], lo, hi)
            assert (int(ins.sum()), len(ins)) == (k, n), f"{d.name} on {name}: the spec claims {k}/{n}, " \
                                                         f"the recording gives {int(ins.sum())}/{len(ins)}"
            every[name] &= ins
            checked += 1
    # every recorded DoF (all but a CTr yaw, which the recordings hold at 0), two sides
    assert checked == 2 * sum(not d.name.endswith("Trochanter_yaw") for d in model.dofs) == 2 * {"LM": 6, "LH": 5}[leg]
    total = sum(len(s.frames) for s in sides)
    claimed = re.search(r"(\d+) of (\d+) frames have every DoF inside", spec.description)
    assert claimed, "the description states the share of frames with every DoF inside"
    assert (int(claimed.group(1)), int(claimed.group(2))) == (int(sum(v.sum() for v in every.values())), total)


def test_the_ranges_follow_the_rule_from_the_pooled_sides(solved):
    """Each recorded DoF's range is the pooled recorded range widened by leg_ranges' margin, so the right legs are
    inside by construction, not by a hand-set number."""
    for leg, (model, sides) in solved.items():
        Q = np.concatenate([s.q_deg for s in sides])
        for i, d in enumerate(model.dofs):
            if d.name.endswith("Trochanter_yaw"):
                continue
            lo, hi = lr.estimate_range(Q[:, i])[:2]
            # 0.05 deg: the generator solved on its provisional model, whose default pose (the IK prior's pull, 0.001
            # mm/rad) is the foreleg's; here the spec's own (measured: <= 0.003 deg apart)
            assert np.allclose(np.degrees(d.range), [lo, hi], atol=0.05), (d.name, np.degrees(d.range), lo, hi)


def test_mirrored_keypoints_are_the_right_legs_angles(solved):
    """The right middle leg's own keypoints solved on the right leg built as fly.yaml builds it (include with
    mirror: xz) give the angles of its keypoints reflected (y -> -y) and solved on the left leg."""
    model, sides = solved["LM"]
    right = lr.mirrored_leg_model(LEGS["LM"], "LM")
    assert [d.name for d in right.dofs] == [d.name.replace("LM", "RM") for d in model.dofs]
    Qr = lr.solve_right_on_mirrored(right, "LM")
    Qm = next(s for s in sides if s.side == "R").q_deg
    assert Qr.shape == Qm.shape
    assert np.max(np.abs(Qr - Qm)) < 1e-3  # degrees; the same least-squares problem, reflected


def test_mirrored_keypoints_negate_y_only(tmp_path):
    src = tmp_path / "k.csv"
    src.write_text("time_s,RM_ThC_x,RM_ThC_y,RM_ThC_z,LM_ThC_x,LM_ThC_y,LM_ThC_z\n0.0,1.5,-2.0,3.0,9,9,9\n"
                   "0.01,1.0,,2.0,9,9,9\n")
    out = lr.mirrored_keypoints(src, "RM", "LM", tmp_path / "m.csv")
    lines = out.read_text().splitlines()
    assert lines[0] == "time_s,LM_ThC_x,LM_ThC_y,LM_ThC_z"
    assert lines[1].split(",") == ["0.0", "1.5", "2.0", "3.0"]
    assert lines[2].split(",") == ["0.01", "1.0", "", "2.0"]  # a missing keypoint stays missing
