"""The body rotation estimated from a recording's left-right symmetry (flycompile.ik.align.symmetry_rotation)."""

from __future__ import annotations

import numpy as np
import pytest

from flycompile.errors import FlycompileError
from flycompile.ik.align import symmetry_rotation
from flycompile.model.kinematics import euler_xyz_matrix
from flycompile.motion.formats import read_table

PAIRS = [("LF", "RF"), ("LM", "RM"), ("LH", "RH")]
KPS = ["ThC", "CTr", "FTi", "TiTa"]


def _recording(tmp_path, yaw_deg, roll_deg, rng, T=40):
    """Six symmetric legs (random walk about mean poses, right = mirror of left), then the whole body rotated by
    R_z(yaw) R_x(roll) about each leg's thorax-coxa point, as if the fly sat rotated in the template's axes."""
    Q = euler_xyz_matrix(np.radians([0.0, 0.0, yaw_deg])) @ euler_xyz_matrix(np.radians([roll_deg, 0.0, 0.0]))
    M = np.diag([1.0, -1.0, 1.0])
    cols = {"time_s": np.arange(T) / 100.0}
    for (left, right), thc in zip(PAIRS, ([0.35, 0.27, 0.4], [0.0, 0.12, 0.0], [-0.2, 0.09, -0.07])):
        base = np.cumsum(rng.normal(0, 0.2, (len(KPS) - 1, 3)), axis=0)  # mean keypoints relative to ThC
        wiggle = rng.normal(0, 0.02, (T, len(KPS) - 1, 3))
        rel_l = base + wiggle
        rel_r = (base + wiggle[::-1]) @ M  # the right leg: mirror image, its own time course
        for leg, rel, o in ((left, rel_l, np.array(thc)), (right, rel_r, M @ np.array(thc))):
            pts = [np.tile(o, (T, 1))] + [o + rel[:, k] @ Q.T for k in range(len(KPS) - 1)]
            for kp, p in zip(KPS, pts):
                for i, a in enumerate("xyz"):
                    cols[f"{leg}_{kp}_{a}"] = p[:, i]
    path = tmp_path / "rec.csv"
    names = list(cols)
    rows = np.stack([cols[n] for n in names], axis=1)
    path.write_text(",".join(names) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")
    return read_table(path)


@pytest.mark.parametrize("yaw, roll", [(8.0, -2.0), (-5.0, 3.0), (0.0, 0.0)])
def test_recovers_the_rotation_of_a_symmetric_body(tmp_path, yaw, roll):
    table = _recording(tmp_path, yaw, roll, np.random.default_rng(1))
    r = symmetry_rotation(table, PAIRS, KPS)
    assert r["yaw_deg"] == pytest.approx(yaw, abs=0.5) and r["roll_deg"] == pytest.approx(roll, abs=0.5)
    assert r["rms_after_mm"] < 0.2 * max(r["rms_before_mm"], 1e-3) or (yaw, roll) == (0.0, 0.0)
    for p in r["pairs"].values():  # each pair alone points to the same yaw
        assert p["yaw_deg"] == pytest.approx(yaw, abs=2.0)
    # the rotations handed to ik undo it: applied to a left leg's keypoints (about its ThC) they give the body's
    left = euler_xyz_matrix(np.radians(r["rotation_xyz_deg_left"]))
    Q = euler_xyz_matrix(np.radians([0.0, 0.0, yaw])) @ euler_xyz_matrix(np.radians([roll, 0.0, 0.0]))
    assert np.allclose(left @ Q, np.eye(3), atol=0.02)
    M = np.diag([1.0, -1.0, 1.0])
    right = euler_xyz_matrix(np.radians(r["rotation_xyz_deg_right_mirrored"]))
    assert np.allclose(right @ (M @ Q @ M), np.eye(3), atol=0.02)  # a right leg mirrored onto the left spec


def test_a_missing_leg_is_a_clear_error(tmp_path):
    table = _recording(tmp_path, 0.0, 0.0, np.random.default_rng(2))
    with pytest.raises(FlycompileError, match="no columns LX_CTr"):
        symmetry_rotation(table, [("LX", "RX")], KPS)
