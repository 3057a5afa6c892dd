"""Bad motion and keypoint files get a clear error (exit 1: the file, row or column, and a fix naming a setting
that exists), inputs in the wrong unit are refused before the work, and NaN and inf are named apart (issue 15).

Every bad input is made from the bundled files in data/motions/ and data/recordings/.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

import flycompile
from flycompile.cli import main
from flycompile.ik.keypoints import read_keypoints
from flycompile.motion.core import MotionError
from flycompile.motion.formats import load_motion, read_csv_table

ROOT = Path(__file__).resolve().parents[2]
FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"
MOTIONS = ROOT / "data" / "motions"
REC = ROOT / "data" / "recordings"
WALK = MOTIONS / "walking.npz"
CLIP = REC / "walking_flymimic_clip0002.csv"
POSE3D = REC / "grooming_seqikpy_220525_aJO_fly001_pose3d.csv"
LANDMARKS = ["ThC", "CTr", "FTi", "TiTa", "Claw"]

pytestmark = pytest.mark.skipif(not (FORELEG.is_file() and WALK.is_file() and CLIP.is_file()),
                                reason="bundled foreleg, motions or recordings not present")


@pytest.fixture(scope="module")
def foreleg():
    return flycompile.load_model(FORELEG)


@pytest.fixture(scope="module")
def clip_columns(foreleg):
    return {"q_" + d.removeprefix("joint_"): d for d in foreleg.dof_names}


def walking(**changes) -> dict:
    z = dict(np.load(WALK, allow_pickle=False))
    z.update(changes)
    return z


def save_npz(path: Path, arrays: dict) -> Path:
    np.savez(path, **arrays)
    return path


def clip_rows() -> list[list[str]]:
    with open(CLIP, newline="") as f:
        return list(csv.reader(f))


def write_rows(path: Path, rows) -> Path:
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    return path


def run_cli(capsys, *argv) -> tuple[int, str]:
    code = main(list(argv))
    err = capsys.readouterr().err
    return code, err


def replay(capsys, tmp_path, motion, *sets) -> tuple[int, str]:
    args = ["run", "replay", str(FORELEG), "-o", str(tmp_path / "out"), "--set", f"motion={motion}"]
    for s in sets:
        args += ["--set", s]
    return run_cli(capsys, *args)


# ----------------------------------------------------------------------------- NPZ motions that crashed (exit 3)


def test_transposed_q_in_an_npz_is_named_with_the_fix(tmp_path, capsys):
    z = walking()
    p = save_npz(tmp_path / "transposed.npz", walking(q=z["q"].T.copy()))
    code, err = replay(capsys, tmp_path, p, "forward=false")
    assert code == 1, err
    assert "transposed.npz: array 'q' has shape (7, 225)" in err and "(225, 7)" in err
    assert "transposed" in err and "q=q.T" in err and "internal error" not in err


def test_six_columns_for_seven_dof_names(tmp_path, capsys):
    z = walking()
    p = save_npz(tmp_path / "six.npz", walking(q=z["q"][:, :6].copy(), qd=z["qd"][:, :6].copy(),
                                               qdd=z["qdd"][:, :6].copy()))
    code, err = replay(capsys, tmp_path, p, "forward=false")
    assert code == 1, err
    assert "six.npz: array 'q' has shape (225, 6)" in err and "6 column(s) for the 7 DoF name(s)" in err
    assert "joint_LFTibia_pitch" in err  # the names, so the missing one can be found
    # the other arrays and the mask are checked too
    p = save_npz(tmp_path / "mask.npz", walking(mask=z["mask"][:-1].copy()))
    with pytest.raises(MotionError, match=r"mask.npz: array 'mask' has shape \(224,\).*\(225,\)"):
        load_motion(p)


def test_one_frame_npz_with_plots_is_refused_before_the_work(tmp_path, capsys):
    z = walking()
    one = walking(**{k: z[k][:1] for k in ("t", "q", "qd", "qdd", "mask")})
    p = save_npz(tmp_path / "one.npz", one)
    code, err = replay(capsys, tmp_path, p, "plots=true")
    assert code == 1, err
    assert "one.npz: 1 frame(s); a reference motion needs at least 2 frames" in err
    assert not (tmp_path / "out" / "summary.json").exists()  # refused before the work
    assert load_motion(p, min_frames=1).n_frames == 1  # a single pose, when asked for
    two = walking(**{k: z[k][:2] for k in ("t", "q", "qd", "qdd", "mask")})
    assert load_motion(save_npz(tmp_path / "two.npz", two)).n_frames == 2
    # the same for a CSV table
    rows = clip_rows()[:2]
    with pytest.raises(MotionError, match=r"clip1.csv: 1 frame\(s\); a reference motion needs at least 2 frames"):
        load_motion(write_rows(tmp_path / "clip1.csv", rows), columns={"q_LFCoxa_yaw": "a"})


def test_unreadable_npz_is_exit_1_naming_the_file(tmp_path, capsys):
    p = tmp_path / "junk.npz"
    p.write_bytes(WALK.read_bytes()[:300])  # truncated
    code, err = replay(capsys, tmp_path, p, "forward=false")
    assert code == 1 and "junk.npz: not a readable .npz file" in err, err


# ----------------------------------------------------------------------------- wrong units, refused before the work


def test_degrees_read_as_radians_are_refused_suggesting_angle_unit_deg(tmp_path, capsys, foreleg, clip_columns):
    rows = clip_rows()
    header = rows[0]
    qcols = [i for i, c in enumerate(header) if c in clip_columns]
    deg = [header] + [[repr(math.degrees(float(v))) if i in qcols else v for i, v in enumerate(r)] for r in rows[1:]]
    p = write_rows(tmp_path / "deg.csv", deg)
    code, err = replay(capsys, tmp_path, p, "columns=" + json.dumps(clip_columns), "forward=false")
    assert code == 1, err
    m = re.search(r"deg.csv:(\d+): row (\d+), column '(\w+)' \(DoF '(\w+)'\)", err)
    assert m and int(m.group(1)) == int(m.group(2)) + 1, err  # file:line: row N, column
    assert "more than a full turn" in err and "degrees read as radians" in err
    assert "`angle_unit: deg` in the sidecar" in err and "deg.motion.yaml" in err
    assert not (tmp_path / "out" / "summary.json").exists()
    # the fix it names works: the sidecar key gives the clip's radians back
    (tmp_path / "deg.motion.yaml").write_text("angle_unit: deg\n")
    got = load_motion(p, foreleg, columns=clip_columns)
    ref = load_motion(CLIP, foreleg, columns=clip_columns)
    assert np.allclose(got.q, ref.q, rtol=0, atol=1e-12)
    # a flycompile NPZ written from degrees
    z = walking()
    p = save_npz(tmp_path / "deg.npz", walking(q=np.degrees(z["q"])))
    with pytest.raises(MotionError, match=r"deg.npz: row \d+, q of DoF 'joint_\w+': the angle spans .* "
                                          r"degrees read as radians.*numpy.radians"):
        load_motion(p, foreleg)
    assert load_motion(p, foreleg, check_units=False).n_frames == 225  # the documented override
    # a span below 2π but values beyond ±2π (an offset in degrees) is refused as well
    q = z["q"].copy()
    q[:, 0] = 7.0 + 0.01 * np.arange(len(q))
    with pytest.raises(MotionError, match=r"offset.npz: row 225, q of DoF 'joint_LFCoxa_yaw': the angle reaches "):
        load_motion(save_npz(tmp_path / "offset.npz", walking(q=q)), foreleg)


def test_times_in_ms_read_as_s_are_refused_naming_time_column_and_rate_hz(tmp_path, capsys, foreleg, clip_columns):
    rows = clip_rows()
    ms = [rows[0]] + [[repr(float(r[0]) * 1000.0)] + r[1:] for r in rows[1:]]
    p = write_rows(tmp_path / "ms.csv", ms)
    code, err = replay(capsys, tmp_path, p, "columns=" + json.dumps(clip_columns), "forward=false")
    assert code == 1, err
    assert "ms.csv, column 'time_s': the median time step is 2 s, i.e. 0.5 Hz" in err
    assert "in ms this is 500 Hz" in err and "`rate_hz: <Hz>` in the sidecar" in err and "time_column" in err
    assert not (tmp_path / "out" / "summary.json").exists()
    (tmp_path / "ms.motion.yaml").write_text("rate_hz: 500\n")  # the fix it names
    assert load_motion(p, foreleg, columns=clip_columns).rate_hz == pytest.approx(500.0)
    # a rate in the wrong unit, both ways
    for rate, word in ((0.5, "below the 1 Hz"), (5e5, "above the 100000 Hz")):
        with pytest.raises(MotionError, match=f"rate_hz {rate!r}, {word}"):
            load_motion(p, foreleg, columns=clip_columns, rate_hz=rate, sidecar=False)
    # a flycompile NPZ with ms
    with pytest.raises(MotionError, match=r"ms.npz, array 't': the median time step is 2 s.*convert 't' to s"):
        load_motion(save_npz(tmp_path / "ms.npz", walking(t=walking()["t"] * 1000.0)), foreleg)
    # 100 kHz itself is plausible; beyond it is not
    z = walking()
    t = np.arange(len(z["t"])) * 1e-5
    assert load_motion(save_npz(tmp_path / "fast.npz", walking(t=t)), foreleg).n_frames == 225
    with pytest.raises(MotionError, match="above the 100000 Hz"):
        load_motion(save_npz(tmp_path / "faster.npz", walking(t=t / 2)), foreleg)


# ----------------------------------------------------------------------------- NaN and inf, named apart


def test_nan_and_inf_are_named_distinctly(tmp_path, foreleg, clip_columns):
    rows = clip_rows()
    rows[4][1] = ""
    rows[9][1] = "nan"
    rows[12][1] = "inf"
    p = write_rows(tmp_path / "nan.csv", rows)
    with pytest.raises(MotionError) as e:
        load_motion(p, foreleg, columns=clip_columns)
    msg = str(e.value)
    assert "nan.csv:5: row 4, column 'q_LFCoxa_yaw': NaN (an empty cell or 'nan')" in msg
    assert "3 such row(s) in the column (2 NaN, 1 inf)" in msg and "`nan: mask` in the sidecar" in msg
    rows = clip_rows()
    rows[7][2] = "-inf"
    p = write_rows(tmp_path / "inf.csv", rows)
    with pytest.raises(MotionError) as e:
        load_motion(p, foreleg, columns=clip_columns)
    msg = str(e.value)
    assert "inf.csv:8: row 7, column 'q_LFCoxa_pitch': -inf;" in msg and "(1 -inf)" in msg
    assert "NaN (" not in msg
    # the sidecar's nan: mask (the fix named) flags both
    (tmp_path / "inf.motion.yaml").write_text("nan: mask\n")
    mo = load_motion(p, foreleg, columns=clip_columns)
    assert list(np.flatnonzero(~mo.mask)) == [6] and np.all(np.isfinite(mo.q))
    # time and mask columns
    rows = clip_rows()
    rows[3][0] = "inf"
    with pytest.raises(MotionError, match=r"t.csv:4: row 3, column 'time_s': time is inf \(1 inf in the column\)"):
        load_motion(write_rows(tmp_path / "t.csv", rows), foreleg, columns=clip_columns)
    rows = clip_rows()
    rows[0].append("ok")
    for i, r in enumerate(rows[1:]):
        r.append("inf" if i == 2 else "1")
    with pytest.raises(MotionError, match=r"m.csv:4: row 3, column 'ok': inf in the mask column"):
        load_motion(write_rows(tmp_path / "m.csv", rows), foreleg, columns=clip_columns, mask_column="ok")
    # a flycompile NPZ
    q = walking()["q"].copy()
    q[5, 2] = np.inf
    q[8, 1] = np.nan
    with pytest.raises(MotionError, match=r"q.npz: row 6, q of DoF 'joint_LFCoxa_roll': inf \(1 NaN, 1 inf in 'q'\)"):
        load_motion(save_npz(tmp_path / "q.npz", walking(q=q)), foreleg)


# ----------------------------------------------------------------------------- settings named by the messages exist


def test_set_nan_mask_points_to_the_sidecar_key_that_exists(tmp_path, capsys, clip_columns):
    rows = clip_rows()
    rows[4][1] = ""
    p = write_rows(tmp_path / "gap.csv", rows)
    code, err = replay(capsys, tmp_path, p, "columns=" + json.dumps(clip_columns), "nan=mask")
    assert code == 1
    assert "unknown setting 'nan'" in err and "'nan' is an option of the motion file, not a replay setting" in err
    assert f"`nan: mask` in the sidecar {tmp_path / 'gap.motion.yaml'}" in err


def test_raw_recording_csv_message_gives_a_working_set_columns(tmp_path, capsys, foreleg):
    code, err = replay(capsys, tmp_path, CLIP, "forward=false")
    assert code == 1
    m = re.search(r"--set columns='(\{.*?\})'", err)
    assert m, err
    mapping = json.loads(m.group(1))
    assert len(mapping) == 7 and set(mapping.values()) == set(foreleg.dof_names)
    assert "`columns:` in the sidecar" in err
    mo = load_motion(CLIP, foreleg, columns=mapping)  # the suggested mapping is the right one
    raw = read_csv_table(CLIP)
    assert np.array_equal(mo.q[:, 0], raw.col("q_LFCoxa_yaw"))
    # a recording whose names do not match still gets the form of the mapping
    code, err = replay(capsys, tmp_path, REC / "grooming_seqikpy_220525_aJO_fly001.csv", "forward=false")
    assert code == 1 and "--set columns='{\"LF_ThC_yaw\": \"joint_LFCoxa_yaw\"" in err, err


def test_set_value_that_is_not_valid_json(tmp_path, capsys):
    code, err = replay(capsys, tmp_path, WALK, "columns={q_LFCoxa_yaw: joint_LFCoxa_yaw}")
    assert code == 1
    assert "--set columns: the value is not valid JSON" in err and "double-quoted keys" in err
    code, err = replay(capsys, tmp_path, WALK, "frames=[0, 10")
    assert code == 1 and "--set frames: the value is not valid JSON" in err


# ----------------------------------------------------------------------------- keypoints


def pose3d_rows(n=60) -> list[list[str]]:
    with open(POSE3D, newline="") as f:
        return list(csv.reader(f))[: n + 1]


def test_keypoints_all_at_one_point_are_refused(tmp_path, capsys):
    rows = pose3d_rows()
    header = rows[0]
    lf = [i for i, c in enumerate(header) if c.startswith("LF_")]
    for r in rows[1:]:
        for i in lf:
            r[i] = ["0.33", "0.17", "1.07"][(i - lf[0]) % 3]
    p = write_rows(tmp_path / "point.csv", rows)
    code, err = run_cli(capsys, "run", "ik", str(FORELEG), "-o", str(tmp_path / "ik"), "--set", f"keypoints={p}",
                        "--set", "leg=LF")
    assert code == 1, err
    assert "point.csv:2: row 1: every frame with keypoints (60 of 60) has all 5 keypoints" in err
    assert "at one point, e.g. (0.33, 0.17, 1.07) mm" in err and not (tmp_path / "ik" / "summary.json").exists()
    # one collapsed frame among good ones: the row, and the fix (blank it)
    rows = pose3d_rows()
    for i in lf:
        rows[11][i] = ["0.33", "0.17", "1.07"][(i - lf[0]) % 3]
    p = write_rows(tmp_path / "one.csv", rows)
    with pytest.raises(MotionError, match=r"one.csv:12: row 11: all 5 keypoints at one point .* in row\(s\) 11: "):
        read_keypoints(p, LANDMARKS, leg="LF")
    rep: dict = {}
    _, _, valid = read_keypoints(p, LANDMARKS, leg="LF", outliers="mask", report=rep)
    assert rep["collapsed_rows"] == [10] and list(np.flatnonzero(~valid)) == [10]


def test_a_1000_mm_keypoint_outlier_is_refused_with_its_row(tmp_path, capsys):
    rows = pose3d_rows()
    col = rows[0].index("LF_Claw_x")
    rows[31][col] = repr(float(rows[31][col]) + 1000.0)
    p = write_rows(tmp_path / "outlier.csv", rows)
    code, err = run_cli(capsys, "run", "ik", str(FORELEG), "-o", str(tmp_path / "ik"), "--set", f"keypoints={p}",
                        "--set", "leg=LF")
    assert code == 1, err
    assert "outlier.csv:32: row 31, keypoint 'Claw' (columns LF_Claw_x/_y/_z)" in err
    assert "a tracking outlier or a unit mix-up, in row(s) 31" in err and "Blank" in err
    # the fix it names: blank cells make that frame invalid (bridged), the rest is read as before
    for ax in "xyz":
        rows[31][rows[0].index(f"LF_Claw_{ax}")] = ""
    t, _, valid = read_keypoints(write_rows(tmp_path / "blank.csv", rows), LANDMARKS, leg="LF")
    assert list(np.flatnonzero(~valid)) == [30] and len(t) == 60
    # the bundled recordings have no such frame: every leg reads as before, every frame valid
    for leg in ("LF", "RF"):
        _, _, valid = read_keypoints(POSE3D, LANDMARKS, leg=leg)
        assert valid.all()


def test_keypoint_inf_and_time_unit(tmp_path):
    rows = pose3d_rows()
    rows[5][rows[0].index("LF_FTi_y")] = "inf"
    with pytest.raises(MotionError, match=r"kinf.csv:6: row 5, column 'LF_FTi_y': keypoint 'FTi' is inf "
                                          r"\(1 inf in the keypoint columns\)"):
        read_keypoints(write_rows(tmp_path / "kinf.csv", rows), LANDMARKS, leg="LF")
    rows = pose3d_rows()
    ms = [rows[0]] + [[repr(float(r[0]) * 1000.0)] + r[1:] for r in rows[1:]]
    with pytest.raises(MotionError, match=r"kms.csv, column 'time_s': the median time step is 10 s.*rate_hz"):
        read_keypoints(write_rows(tmp_path / "kms.csv", ms), LANDMARKS, leg="LF")


# ----------------------------------------------------------------------------- the bundled data is unchanged


def test_bundled_motions_load_unchanged(foreleg):
    """Every bundled motion loads bit for bit as stored: the foreleg's on the foreleg, the six-leg one on fly.yaml."""
    fly = None
    for p in sorted(MOTIONS.glob("*.npz")):
        z = np.load(p, allow_pickle=False)
        model = foreleg
        if [str(x) for x in z["dof_names"]] != list(foreleg.dof_names):
            fly = fly or flycompile.load_model(FORELEG.parent / "fly.yaml")
            model = fly
        mo = load_motion(p, model)
        assert list(mo.dof_names) == [str(x) for x in z["dof_names"]]
        assert set(mo.dof_names) <= set(model.dof_names), p.name
        if model is foreleg:
            assert list(mo.dof_names) == list(foreleg.dof_names), p.name
        for k in ("t", "q", "qd", "qdd", "mask"):
            a = np.asarray(z[k])
            assert getattr(mo, k).tobytes() == a.tobytes(), (p.name, k)


def test_non_finite_velocity_column_is_named(tmp_path, foreleg, clip_columns):
    rows = clip_rows()
    col = rows[0].index("qd_LFCoxa_roll")
    rows[3][col] = "inf"
    p = write_rows(tmp_path / "v.csv", rows)
    vel = {"qd_" + d.removeprefix("joint_"): d for d in foreleg.dof_names}
    with pytest.raises(MotionError, match=r"v.csv:4: row 3, column 'qd_LFCoxa_roll' \(velocity_columns of DoF "
                                          r"'joint_LFCoxa_roll'\): inf \(1 inf in the column\).*velocity_columns"):
        load_motion(p, foreleg, columns=clip_columns, velocity_columns=vel)


def test_replay_takes_the_loader_options_as_a_setting_and_refuses_a_one_frame_window(tmp_path):
    """`--set motion_options=...` reaches the motion loader (degrees read as degrees); a 1-frame window is exit 1."""
    import json
    import subprocess
    import sys

    import numpy as np

    from _data import ROOT

    src = np.load(ROOT / "data" / "motions" / "walking.npz", allow_pickle=False)
    names = [str(n) for n in src["dof_names"]]
    csv = tmp_path / "deg.csv"
    rows = ["time_s," + ",".join(f"q_{n}" for n in names)]
    for t, q in zip(src["t"][:40], np.degrees(src["q"][:40])):
        rows.append(",".join(repr(float(x)) for x in (t, *q)))
    csv.write_text("\n".join(rows) + "\n")
    run = [sys.executable, "-m", "flycompile.cli", "run", "replay", "--set", f"motion={csv}", "--set", "plots=false",
           "--set", "forward=false", "--set", "progress=false", "--set", "reserves=1.0"]
    bad = subprocess.run(run + ["-o", str(tmp_path / "a")], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 1 and "angle_unit" in bad.stderr, bad.stderr[-2000:]
    good = subprocess.run(run + ["--set", json.dumps({"angle_unit": "deg"}).join(["motion_options=", ""]),
                                 "-o", str(tmp_path / "b")], capture_output=True, text=True, cwd=ROOT)
    assert good.returncode == 0, good.stderr[-2000:]
    one = subprocess.run(run + ["--set", "motion_options={\"angle_unit\": \"deg\"}", "--set", "frames=[0,1]",
                                "-o", str(tmp_path / "c")], capture_output=True, text=True, cwd=ROOT)
    assert one.returncode == 1 and "at least 2" in one.stderr, one.stderr[-2000:]


def test_a_legs_dofs_the_model_lacks_are_refused_when_they_move(tmp_path, capsys):
    """A motion of a leg with more DoFs than the model (a motion made for the 3-DoF coxa-trochanter, read on the
    1-DoF hind leg) describes poses the model cannot take: refused naming the DoFs and their spans, not silently
    dropped; a DoF held at 0 (NeuroMechFly's absent CTr yaw written as 0) and other legs' columns are fine."""
    from flycompile.motion.core import ExtraDofs, Motion

    t = np.linspace(0.0, 0.1, 11)
    swing = 0.2 * np.sin(40 * t)
    names = ("joint_LHCoxa_yaw", "joint_LHTrochanter_yaw", "joint_LMTrochanter_yaw")

    def motion(ctr_yaw):
        q = np.stack([swing, ctr_yaw, swing], axis=1)
        return Motion(t=t, q=q, qd=np.zeros_like(q), qdd=np.zeros_like(q), mask=np.ones(len(t), bool),
                      dof_names=names, source="m.npz")

    span = re.escape(f"joint_LHTrochanter_yaw ({np.degrees(swing.min()):.1f}..{np.degrees(swing.max()):.1f} deg)")
    with pytest.raises(ExtraDofs, match=r"leg 'LH' has DoFs this model does not have.*" + span):
        motion(swing).for_leg(["joint_LHCoxa_yaw"], dst="LH")
    held = motion(np.zeros_like(t)).for_leg(["joint_LHCoxa_yaw"], dst="LH")  # held at 0: the same pose
    assert held.dof_names == ("joint_LHCoxa_yaw",) and np.array_equal(held.q[:, 0], swing)
    # read as another leg (the right hind leg's columns as the left's), the renamed leg's columns are what count
    right = Motion(t=t, q=np.stack([swing, swing], axis=1), qd=np.zeros((11, 2)), qdd=np.zeros((11, 2)),
                   mask=np.ones(11, bool), dof_names=("joint_RHCoxa_yaw", "joint_RHTrochanter_yaw"), source="r.npz")
    with pytest.raises(ExtraDofs, match="joint_RHTrochanter_yaw"):
        right.for_leg(["joint_LHCoxa_yaw"], src="RH", dst="LH")
    # the replay says so (exit 1), instead of replaying the other angles of that pose
    from flycompile.motion.formats import save_motion

    hind = ROOT / "specs" / "drosophila" / "hindleg.yaml"
    dofs = (*flycompile.load_model(hind).dof_names, "joint_LHTrochanter_yaw")
    q = np.tile(swing[:, None], (1, len(dofs))) + np.asarray([d.default for d in flycompile.load_model(hind).dofs]
                                                             + [0.0])
    path = save_motion(Motion(t=t, q=q, qd=np.zeros_like(q), qdd=np.zeros_like(q), mask=np.ones(len(t), bool),
                              dof_names=dofs, source="m.npz"), tmp_path / "m.npz")
    rc = main(["run", "replay", str(hind), "--set", f"motion={path}",
               "--set", "leg=LH", "--set", "progress=false", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 1 and "joint_LHTrochanter_yaw" in err and "cannot take" in err and "Traceback" not in err
