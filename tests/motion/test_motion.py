"""Tests of flycompile.motion: loader errors, resampling/differentiation accuracy, masking, round trips."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import flycompile
from flycompile.errors import FlycompileError
from flycompile.motion.core import Motion, MotionError, flag_on_bounds, smooth_motion
from flycompile.motion.formats import load_motion, read_csv_table, save_motion, sidecar_path

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "specs" / "tiny" / "two_link.yaml"
FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"
REC = ROOT / "data" / "recordings"


@pytest.fixture(scope="module")
def tiny():
    return flycompile.load_model(TINY)


def write_csv(path: Path, header, rows) -> Path:
    lines = [",".join(header)] + [",".join(str(v) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def good_rows(n=20, rate=100.0):
    t = np.arange(n) / rate
    return [[repr(float(ti)), repr(float(0.1 * np.sin(ti))), repr(0.2), repr(float(1.0 + 0.1 * ti))] for ti in t]


HEADER = ["time_s", "q_hip_pitch", "q_hip_roll", "q_knee_pitch"]


# ----------------------------------------------------------------------------- errors, one per kind


def test_missing_column_is_named_with_the_file_and_the_available_columns(tmp_path, tiny):
    p = write_csv(tmp_path / "m.csv", HEADER, good_rows())
    with pytest.raises(MotionError) as e:
        load_motion(p, tiny, columns={"q_hip_pitch": "hip_pitch", "q_hip_rol": "hip_roll", "q_knee_pitch": "knee_pitch"})
    msg = str(e.value)
    assert "m.csv" in msg and "missing column 'q_hip_rol'" in msg and "DoF 'hip_roll'" in msg
    assert "Did you mean 'q_hip_roll'?" in msg and "time_s" in msg


def test_unknown_dof_is_named_with_a_suggestion(tmp_path, tiny):
    p = write_csv(tmp_path / "m.csv", HEADER, good_rows())
    with pytest.raises(MotionError) as e:
        load_motion(p, tiny, columns={"q_hip_pitch": "hip_pich", "q_hip_roll": "hip_roll", "q_knee_pitch": "knee_pitch"})
    msg = str(e.value)
    assert "column 'q_hip_pitch'" in msg and "unknown DoF 'hip_pich'" in msg
    assert "Did you mean 'hip_pitch'?" in msg and "Valid DoFs: hip_pitch, hip_roll, knee_pitch" in msg


def test_non_monotonic_time_names_line_row_and_values(tmp_path, tiny):
    rows = good_rows()
    rows[5][0] = rows[3][0]  # 0.03 after 0.04
    p = write_csv(tmp_path / "m.csv", HEADER, rows)
    with pytest.raises(MotionError) as e:
        load_motion(p, tiny)
    msg = str(e.value)
    # header is line 1, data row 6 is line 7
    assert "m.csv:7: row 6, column 'time_s': time is not increasing (0.04 s on the previous row, then 0.03 s)" in msg


def test_nan_names_line_row_and_column(tmp_path, tiny):
    rows = good_rows()
    rows[2][2] = "nan"
    rows[9][2] = ""
    p = write_csv(tmp_path / "m.csv", HEADER, rows)
    with pytest.raises(MotionError) as e:
        load_motion(p, tiny)
    msg = str(e.value)
    assert "m.csv:4: row 3, column 'q_hip_roll': NaN" in msg and "2 such row(s)" in msg and "nan='mask'" in msg


def test_non_numeric_value_and_ragged_row(tmp_path, tiny):
    rows = good_rows()
    rows[1][3] = "abc"
    p = write_csv(tmp_path / "m.csv", HEADER, rows)
    with pytest.raises(MotionError, match=r"m.csv:3: row 2, column 'q_knee_pitch': not a number \('abc'\)"):
        load_motion(p, tiny)
    rows = good_rows()
    rows[4] = rows[4][:3]
    p = write_csv(tmp_path / "r.csv", HEADER, rows)
    with pytest.raises(MotionError, match=r"r.csv:6: row 5: 3 values, the header has 4 columns"):
        load_motion(p, tiny)


def test_unmapped_dofs_error_or_default(tmp_path, tiny):
    p = write_csv(tmp_path / "m.csv", HEADER[:2], [r[:2] for r in good_rows()])
    with pytest.raises(MotionError, match=r"no column for DoF\(s\) hip_roll, knee_pitch of 'two_link'"):
        load_motion(p, tiny)
    m = load_motion(p, tiny, missing="default")
    assert np.allclose(m.column("knee_pitch"), tiny.dof("knee_pitch").default)
    assert m.provenance["held_at_default"] == ["hip_roll", "knee_pitch"]


def test_other_bad_inputs(tmp_path, tiny):
    p = write_csv(tmp_path / "m.csv", HEADER, good_rows())
    with pytest.raises(MotionError, match="unknown angle unit 'grad'. Valid units: rad, deg"):
        load_motion(p, tiny, angle_unit="grad")
    with pytest.raises(MotionError, match="no such file"):
        load_motion(tmp_path / "nope.csv", tiny)
    sidecar_path(p).write_text("columns: {q_hip_pitch: hip_pitch}\nangle_units: deg\n")
    with pytest.raises(MotionError, match=r"m.motion.yaml: unknown key 'angle_units'. Did you mean 'angle_unit'\?"):
        load_motion(p, tiny)
    with pytest.raises(MotionError, match="DoF 'hip_pitch' is mapped twice"):
        load_motion(p, tiny, sidecar=False, columns={"q_hip_pitch": "hip_pitch", "q_hip_roll": "hip_pitch"})
    assert issubclass(MotionError, FlycompileError)


# ----------------------------------------------------------------------------- accuracy


def test_resampling_and_derivatives_of_an_analytic_signal():
    """100 Hz samples of sin(2π·3t) resampled to 500 Hz: q, qd, qdd against the analytic values."""
    w = 2 * np.pi * 3.0
    t = np.arange(0, 1.0 + 1e-12, 0.01)
    q = np.stack([np.sin(w * t), 0.5 * np.cos(w * t)], axis=1)
    m = smooth_motion(t, q, dof_names=["a", "b"], resample_hz=500.0)
    assert m.n_frames == 501 and m.rate_hz == pytest.approx(500.0)
    tt = m.t
    exact = np.stack([np.sin(w * tt), 0.5 * np.cos(w * tt)], axis=1)
    d1 = np.stack([w * np.cos(w * tt), -0.5 * w * np.sin(w * tt)], axis=1)
    d2 = -w ** 2 * exact
    inner = (tt > 0.05) & (tt < 0.95)  # not-a-knot end effects are larger at the ends
    assert np.max(np.abs(m.q - exact)) < 2e-5
    assert np.max(np.abs(m.qd - d1)[inner]) / w < 1e-5
    assert np.max(np.abs(m.qdd - d2)[inner]) / w ** 2 < 1e-4
    assert np.max(np.abs(m.qdd - d2)) / w ** 2 < 5e-3
    # Savitzky-Golay on the resampled grid: less accurate, still close
    s = smooth_motion(t, q, dof_names=["a", "b"], resample_hz=500.0, derivative="savgol", savgol_window=11)
    assert np.max(np.abs(s.qd - d1)[inner]) / w < 5e-3
    assert np.max(np.abs(s.qdd - d2)[inner]) / w ** 2 < 5e-2


def test_quintic_spline_is_exact_for_a_quintic_on_uneven_time_stamps():
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 1, 40))
    c = [0.3, -1.0, 0.5, 2.0, -1.5, 0.7]
    p = np.polynomial.Polynomial(c)
    m = smooth_motion(t, p(t), dof_names=["x"], resample_hz=250.0)
    assert np.allclose(m.q[:, 0], p(m.t), atol=1e-9)
    assert np.allclose(m.qd[:, 0], p.deriv(1)(m.t), atol=1e-7)
    assert np.allclose(m.qdd[:, 0], p.deriv(2)(m.t), atol=1e-5)


def test_pchip_never_leaves_the_samples_range_where_quintic_overshoots():
    t = np.arange(30) / 100.0
    q = np.clip(3 * np.sin(2 * np.pi * 4 * t), -1.0, 1.0)[:, None]  # clipped at 'bounds' ±1
    quintic = smooth_motion(t, q, dof_names=["x"], resample_hz=500.0)
    pchip = smooth_motion(t, q, dof_names=["x"], resample_hz=500.0, interpolant="pchip")
    assert np.max(np.abs(quintic.q)) > 1.01
    assert np.max(np.abs(pchip.q)) <= 1.0 + 1e-12


def test_degrees_rate_and_smoothing(tmp_path, tiny):
    t = np.arange(50) / 100.0
    rows = [[repr(float(np.degrees(0.1 * np.sin(x)))), "0", repr(float(np.degrees(1.0)))] for x in t]
    p = write_csv(tmp_path / "deg.csv", ["hp", "hr", "kp"], rows)
    m = load_motion(p, tiny, columns={"hp": "hip_pitch", "hr": "hip_roll", "kp": "knee_pitch"}, angle_unit="deg",
                    rate_hz=100.0)
    assert np.allclose(m.t, t) and np.allclose(m.column("hip_pitch"), 0.1 * np.sin(t), atol=1e-12)
    assert np.allclose(m.column("knee_pitch"), 1.0)
    noisy = 0.1 * np.sin(t) + np.random.default_rng(0).normal(0, 1e-3, len(t))
    s = smooth_motion(t, noisy, dof_names=["x"], smoothing=1e-3)
    assert np.sqrt(np.mean((s.q[:, 0] - 0.1 * np.sin(t)) ** 2)) < 1e-3


# ----------------------------------------------------------------------------- masking


def test_mask_column_nan_masking_and_resampled_mask(tmp_path, tiny):
    rows = good_rows(40)
    header = HEADER + ["ok"]
    for i, r in enumerate(rows):
        r.append("0" if i == 10 else "1")
    rows[20][1] = "nan"
    p = write_csv(tmp_path / "m.csv", header, rows)
    m = load_motion(p, tiny, mask_column="ok", nan="mask")
    assert list(np.flatnonzero(~m.mask)) == [10, 20]
    assert np.all(np.isfinite(m.q))  # the NaN sample is bridged by the spline
    assert m.column("hip_pitch")[20] == pytest.approx(0.1 * np.sin(0.2), abs=1e-6)
    r = load_motion(p, tiny, mask_column="ok", nan="mask", resample_hz=500.0)
    bad_t = r.t[~r.mask]
    # bad at the bad samples' own times and in the intervals next to them, nowhere else
    assert np.all((np.abs(bad_t - 0.1) < 0.01 + 1e-9) | (np.abs(bad_t - 0.2) < 0.01 + 1e-9))
    assert len(bad_t) == 2 * 9  # 0.092 ... 0.108 and 0.192 ... 0.208 (0.09, 0.11 are good samples)


def test_mask_on_model_bounds_and_plateaus(tmp_path, tiny):
    hi = tiny.dof("hip_pitch").range[1]
    rows = good_rows(30)
    for i in (5, 6, 7):
        rows[i][1] = repr(hi)
    p = write_csv(tmp_path / "m.csv", HEADER, rows)
    m = load_motion(p, tiny, mask_on_bounds="model")
    assert list(np.flatnonzero(~m.mask)) == [5, 6, 7]
    assert m.provenance["bad_samples_on_bounds"] == 3
    m2 = load_motion(p, tiny, mask_on_bounds="plateau")  # same samples: a repeated maximum
    assert list(np.flatnonzero(~m2.mask)) == [5, 6, 7]
    assert not flag_on_bounds(np.array([0.0, 1.0, 2.0])).any()  # single extremes are not plateaus


def test_seqikpy_grooming_angles_plateaus_match_the_data_readme():
    """The data README: a few frames sit exactly on IK bounds (TiTa 3.6 %, CTr roll 1.1 %)."""
    t = read_csv_table(REC / "grooming_seqikpy_220525_aJO_fly001.csv")
    assert flag_on_bounds(t.col("LF_TiTa_pitch")).mean() == pytest.approx(0.036, abs=0.001)
    assert flag_on_bounds(t.col("LF_CTr_roll")).mean() == pytest.approx(0.011, abs=0.001)


# ----------------------------------------------------------------------------- the data class and files


def test_motion_is_frozen_and_checked():
    m = smooth_motion(np.arange(10) * 0.01, np.zeros((10, 1)), dof_names=["x"])
    with pytest.raises(ValueError):
        m.q[0, 0] = 1.0
    with pytest.raises(Exception):
        m.t = np.zeros(10)
    with pytest.raises(MotionError, match="not strictly increasing at sample 2"):
        Motion(t=[0, 1, 1], q=np.zeros((3, 1)), qd=np.zeros((3, 1)), qdd=np.zeros((3, 1)), mask=[1, 1, 1],
               dof_names=("x",))
    with pytest.raises(MotionError, match=r"q must have shape \(T, n_dof\) = \(3, 2\)"):
        Motion(t=[0, 1, 2], q=np.zeros((3, 1)), qd=np.zeros((3, 2)), qdd=np.zeros((3, 2)), mask=[1, 1, 1],
               dof_names=("x", "y"))


def test_npz_round_trip_is_exact_and_byte_identical(tmp_path, tiny):
    p = write_csv(tmp_path / "m.csv", HEADER, good_rows())
    m = load_motion(p, tiny, resample_hz=500.0)
    a = save_motion(m, tmp_path / "a.npz")
    b = save_motion(m, tmp_path / "b.npz")
    assert a.read_bytes() == b.read_bytes()
    r = load_motion(a, tiny)
    for k in ("t", "q", "qd", "qdd", "mask"):
        assert np.array_equal(getattr(r, k), getattr(m, k))
    assert r.dof_names == m.dof_names and r.provenance == json.loads(json.dumps(m.provenance))
    raw = np.load(a)
    assert str(raw["format"]) == "flycompile-motion/1"


def test_csv_round_trip_through_its_sidecar(tmp_path, tiny):
    p = write_csv(tmp_path / "m.csv", HEADER, good_rows())
    m = load_motion(p, tiny, mask_on_bounds="model")
    out = save_motion(m, tmp_path / "out.csv")
    assert sidecar_path(out).is_file()
    r = load_motion(out, tiny)
    for k in ("t", "q", "qd", "qdd", "mask"):
        assert np.array_equal(getattr(r, k), getattr(m, k)), k


def test_npz_motion_file_errors(tmp_path, tiny):
    m = smooth_motion(np.arange(10) * 0.01, np.zeros((10, 1)), dof_names=["hip_pich"])
    p = save_motion(m, tmp_path / "x.npz")
    with pytest.raises(MotionError, match=r"x.npz: the file has an unknown DoF 'hip_pich'. Did you mean 'hip_pitch'\?"):
        load_motion(p, tiny)


@pytest.mark.skipif(not FORELEG.is_file(), reason="bundled foreleg spec not present")
def test_walking_clip_loads_into_the_foreleg_as_is():
    model = flycompile.load_model(FORELEG)
    cols = {"q_" + d.removeprefix("joint_"): d for d in model.dof_names}
    m = load_motion(REC / "walking_flymimic_clip0002.csv", model, columns=cols, time_column="time_s")
    raw = read_csv_table(REC / "walking_flymimic_clip0002.csv")
    assert m.n_frames == 225 and m.rate_hz == pytest.approx(500.0)
    for c, d in cols.items():
        assert np.array_equal(m.column(d), raw.col(c))  # the angles are the clip's, unaltered
    committed = ROOT / "data" / "motions" / "walking.npz"
    if committed.is_file():
        c = load_motion(committed, model)
        assert np.array_equal(c.q, m.q) and np.allclose(c.qd, m.qd, rtol=0, atol=1e-9)
