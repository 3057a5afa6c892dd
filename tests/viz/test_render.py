"""Tests of flycompile.viz: off-screen renders and videos of the compiled foreleg are not blank and show what they claim.

Small images (at most 320x240) and 3–4 video frames, on the CPU (software OpenGL).  "Not blank" is
measured against the renderer's own background colour: the leg must cover a real part of the frame.
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flycompile
from flycompile.errors import FlycompileError
from flycompile.viz import colors

ROOT = Path(__file__).resolve().parents[2]
FORELEG = ROOT / "specs" / "drosophila" / "foreleg.yaml"
WALKING = ROOT / "data" / "motions" / "walking.npz"
W, H = 320, 240
BG = np.round(255 * np.asarray(colors.BACKGROUND)).astype(int)


@pytest.fixture(scope="module")
def foreleg():
    return flycompile.load_model(FORELEG)


@pytest.fixture(scope="module")
def renderer(foreleg):
    from flycompile.viz.scene import LegRenderer

    with LegRenderer(foreleg, width=W, height=H, panels=2) as r:
        yield r


def foreground(img: np.ndarray, tol: int = 12) -> np.ndarray:
    """Pixels that differ from the background colour by more than `tol` in some channel."""
    return np.any(np.abs(img.astype(int) - BG) > tol, axis=-1)


def assert_not_blank(img: np.ndarray, lo: float = 0.03, hi: float = 0.9):
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    frac = foreground(img).mean()
    assert lo < frac < hi, f"foreground covers {frac:.3f} of the image"


# ----------------------------------------------------------------------------- stills


def test_render_is_not_blank_and_depends_on_pose_and_camera(renderer, foreleg):
    q0, qm = foreleg.default_q(), foreleg.q_range().mean(axis=1)
    lat = renderer.render(q0, view=renderer.fit_view("lateral", [q0]), legend="")
    assert lat.shape == (H, W, 3)
    assert_not_blank(lat)
    # the background really is the background: corners far from the leg keep its colour
    assert not foreground(lat)[:3, :3].any()
    mid = renderer.render(qm, view=renderer.fit_view("lateral", [q0]), legend="")
    assert (foreground(lat) ^ foreground(mid)).mean() > 0.005  # another pose, other pixels
    front = renderer.render(q0, view=renderer.fit_view("frontal", [q0]), legend="")
    dors = renderer.render(q0, view=renderer.fit_view("dorsal", [q0]), legend="")
    for img in (front, dors):
        assert_not_blank(img)
        assert (foreground(img) ^ foreground(lat)).mean() > 0.01


def test_muscles_are_drawn_in_their_colours(renderer, foreleg):
    q0 = foreleg.default_q()
    view = renderer.fit_view("lateral", [q0])
    lo = renderer.render(q0, activation=np.zeros(len(foreleg.muscles)), view=view, legend="").astype(int)
    hi = renderer.render(q0, activation=np.ones(len(foreleg.muscles)), view=view, legend="").astype(int)
    changed = np.any(np.abs(hi - lo) > 30, axis=-1)
    assert changed.sum() > 30, "muscle colours do not show"
    # activation 1 is plasma's yellow: red and green well above blue where the muscles are
    px = hi[changed]
    assert np.median(px[:, 0]) > np.median(px[:, 2]) + 40 and np.median(px[:, 1]) > np.median(px[:, 2])
    # group colours: every group's colour appears (shaded) in the default render
    grp = renderer.render(q0, view=view, legend="").astype(int)
    for g, rgb in colors.group_colors(foreleg).items():
        target = 255 * np.asarray(rgb)
        # hue direction: the pixel's colour, normalised, points the same way as the group's
        v = grp.reshape(-1, 3).astype(float)
        v_n = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1)
        t_n = target / np.linalg.norm(target)
        close = (v_n @ t_n > 0.985) & (np.linalg.norm(v, axis=1) > 60)
        assert close.sum() > 10, f"group {g}: no pixels of its colour"


def test_reference_ghost_keypoints_and_beside(renderer, foreleg):
    q0 = foreleg.default_q()
    q1 = q0 + 0.4 * (foreleg.q_range()[:, 1] - q0)
    view = renderer.fit_view("lateral", [q0, q1])
    plain = renderer.render(q0, view=view, legend="")
    ghost = renderer.render(q0, reference_q=q1, reference="ghost", view=view, legend="")
    assert np.any(np.abs(ghost.astype(int) - plain) > 10, axis=-1).mean() > 0.005
    pts = renderer.landmark_positions(q1)
    kp = renderer.render(q0, reference_points=pts, reference="keypoints", view=view, legend="")
    diff = np.any(np.abs(kp.astype(int) - plain) > 10, axis=-1)
    assert diff.sum() > 5 * len(pts)
    side = renderer.render(q0, reference_q=q1, reference="beside", view=view, legend="")
    assert side.shape == (H, 2 * W, 3)
    assert_not_blank(side[:, :W])
    assert_not_blank(side[:, W:])
    with pytest.raises(FlycompileError, match="reference"):
        renderer.render(q0, reference="sideways")


def test_a_leg_without_meshes_is_drawn_as_sticks():
    from flycompile.viz.scene import LegRenderer

    tiny = flycompile.load_model(ROOT / "specs" / "tiny" / "two_link.yaml")
    assert not any(b.meshes for b in tiny.bodies)
    with LegRenderer(tiny, width=160, height=120) as r:
        img = r.render(view=r.fit_view("lateral"), legend="")
        assert_not_blank(img, lo=0.01)
        bone = 255 * np.asarray(colors.BONE_RGBA[:3])
        # the stick segments have the bone colour (shaded), not only the muscles
        v = img.reshape(-1, 3).astype(float)
        cos = (v @ bone) / np.maximum(np.linalg.norm(v, axis=1) * np.linalg.norm(bone), 1)
        assert ((cos > 0.995) & (np.linalg.norm(v, axis=1) > 120)).sum() > 20


def test_parse_pose(foreleg):
    from flycompile.motion.formats import load_motion
    from flycompile.viz.scene import parse_pose

    assert np.allclose(parse_pose(foreleg, "mid"), foreleg.q_range().mean(axis=1))
    assert np.allclose(parse_pose(foreleg, "default"), foreleg.default_q())
    mo = load_motion(WALKING, foreleg)
    assert np.allclose(parse_pose(foreleg, f"{WALKING}:7"), mo.q[7])
    assert np.allclose(parse_pose(foreleg, str(WALKING), frame=3), mo.q[3])
    with pytest.raises(FlycompileError, match="outside the motion"):
        parse_pose(foreleg, f"{WALKING}:100000")
    with pytest.raises(FlycompileError, match="not 'default', 'mid'"):
        parse_pose(foreleg, "sitting")


def test_cli_render_writes_a_png(tmp_path, capsys):
    from PIL import Image

    from flycompile.cli import main

    out = tmp_path / "leg.png"
    rc = main(["render", str(FORELEG), "-o", str(out), "--size", "200x150", "--pose", "mid", "--camera", "frontal",
               "--landmarks", "--joint-axes"])
    assert rc == 0 and "wrote" in capsys.readouterr().out
    img = np.asarray(Image.open(io.BytesIO(out.read_bytes())).convert("RGB"))
    assert img.shape == (150, 200, 3)
    assert_not_blank(img)
    assert main(["render", "-o", str(tmp_path / "x.png"), "--pose", "nonsense.npz"]) == 1
    assert "not 'default', 'mid'" in capsys.readouterr().err


# ----------------------------------------------------------------------------- OpenGL selection


def test_no_opengl_names_what_to_install(monkeypatch):
    from flycompile.viz import gl

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(gl, "_chosen", None)
    monkeypatch.setattr(gl, "_library_present", lambda name: False)
    with pytest.raises(gl.RenderingUnavailable) as e:
        gl.create_context(16, 16)
    msg = str(e.value)
    assert "libegl1" in msg and "libosmesa6" in msg and "MUJOCO_GL" in msg
    for name in gl.BACKENDS:
        assert f"{name}:" in msg


@pytest.mark.skipif(__import__("ctypes.util").util.find_library("OSMesa") is not None,
                    reason="OSMesa is installed here, so MUJOCO_GL=osmesa works")
def test_cli_with_a_missing_backend_says_what_to_install(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    p = subprocess.run([sys.executable, "-m", "flycompile.cli", "render", "-o", str(tmp_path / "x.png")],
                       capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 1, p.stderr
    assert "apt install libosmesa6" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "x.png").exists()


# ----------------------------------------------------------------------------- videos


def read_video(path: Path):
    import imageio_ffmpeg

    r = imageio_ffmpeg.read_frames(str(path))
    meta = next(r)
    w, h = meta["size"]
    return meta, [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in r]


def test_frame_plan():
    from flycompile.viz.video import frame_plan

    t = np.arange(225) / 500.0  # the walking clip: 500 Hz, 0.448 s
    idx, fps = frame_plan(t, speed=0.1, fps=30)
    assert fps == 30 and len(idx) == 135 and idx[0] == 0 and np.all(np.diff(idx) >= 1)
    # each shown frame is the sample nearest to its playback time
    assert np.max(np.abs(t[idx] - np.arange(135) * 0.1 / 30)) <= 0.5 / 500 + 1e-12
    idx, fps = frame_plan(t, speed=1.0, fps=30)
    assert fps == 30 and len(idx) == 14
    idx, fps = frame_plan(np.arange(40) / 30.0, speed=0.5, fps=30)  # slower than the cap: every frame
    assert len(idx) == 40 and fps == pytest.approx(15.0)
    idx, fps = frame_plan(t, speed=0.1, fps=30, max_frames=4)
    assert len(idx) == 4 and fps == pytest.approx(3 / 4.48)
    with pytest.raises(FlycompileError):
        frame_plan(np.zeros(3), speed=1, fps=30)


def test_the_experiments_progress_setting_reaches_the_video_bar():
    from flycompile.viz.video import video_settings

    assert video_settings(True).progress is True
    assert video_settings(True, progress=False).progress is False  # --set progress=false: no bar at all
    assert video_settings({"fps": 10}, progress=False).progress is False
    assert video_settings({"progress": True}, progress=False).progress is True  # the video's own setting wins
    assert video_settings({"progress": False}).progress is False
    assert video_settings(False, progress=False) is None
    # a saved configuration (--print-config writes every field) read back keeps following the experiment
    from flycompile.viz.video import VideoSettings

    saved = VideoSettings.model_validate(VideoSettings.model_validate({"fps": 10}).model_dump())
    assert video_settings(saved, progress=False).progress is False and video_settings(saved).progress is True


def test_video_frames_are_not_blank_and_move(tmp_path, foreleg):
    from flycompile.motion.formats import load_motion
    from flycompile.viz.video import VideoSettings, write_video

    mo = load_motion(WALKING, foreleg)
    a = np.linspace(0, 1, mo.n_frames)[:, None] * np.ones(len(foreleg.muscles))
    s = VideoSettings(max_frames=4, width=160, height=120, progress=False)
    info = write_video(tmp_path / "walk.mp4", foreleg, mo.t, mo.q, activation=a, reference_q=mo.q[::-1].copy(),
                       settings=s)
    assert info["frames"] == 4 and info["reference"] == "ghost" and info["render_ms_per_frame"] > 0
    meta, frames = read_video(tmp_path / "walk.mp4")
    assert meta["size"] == (160, 120) and len(frames) == 4
    for f in frames:
        assert_not_blank(f, lo=0.02)
    assert np.abs(frames[0].astype(int) - frames[-1]).mean() > 1.0  # the leg moved
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no temporary file left


def test_replay_video_and_report(tmp_path, foreleg, capsys):
    from flycompile.experiments.replay import Replay

    cfg = {"motion": str(WALKING), "frames": [0, 12], "reserves": 1.0, "progress": False, "plots": False,
           "video": {"max_frames": 3, "width": 160, "height": 120}}
    res = Replay().run(foreleg, config=cfg, outdir=tmp_path)
    assert "frame/s" not in capsys.readouterr().err  # progress=false: the video's bar is off too
    v = res.summary["video"]
    assert v["file"] == "replay.mp4" and v["frames"] == 3
    _, frames = read_video(tmp_path / "replay.mp4")
    assert len(frames) == 3 and all(foreground(f).mean() > 0.02 for f in frames)
    html = (tmp_path / "report.html").read_text()
    assert "data:video/mp4;base64," in html and "replay" in html


def test_ik_video_shows_the_keypoints(tmp_path, foreleg):
    from flycompile.experiments.ik import InverseKinematics, NumpyLandmarks

    names = [lm.name for lm in foreleg.landmarks]
    lo, hi = foreleg.q_range().T
    T = 4
    Q = (lo + hi) / 2 + 0.2 * (hi - lo) * np.sin(np.linspace(0, 1.5, T))[:, None]
    kin = NumpyLandmarks(foreleg, names)
    P = np.array([kin.positions(q) for q in Q])
    cols = ["time_s"] + [f"{n}_{a}" for n in names for a in "xyz"]
    np.savetxt(tmp_path / "kp.csv", np.hstack([np.arange(T)[:, None] / 100.0, P.reshape(T, -1)]), delimiter=",",
               header=",".join(cols), comments="", fmt="%.17g")
    cfg = {"keypoints": str(tmp_path / "kp.csv"), "frame": "ground", "scale": "none", "restarts": 1, "plot": False,
           "video": {"width": 160, "height": 120, "speed": 1.0, "fps": 100, "progress": False}, "report": False}
    res = InverseKinematics().run(foreleg, config=cfg, outdir=tmp_path / "out")
    assert res.summary["video"]["frames"] == T and res.summary["video"]["reference"] == "keypoints"
    _, frames = read_video(tmp_path / "out" / "ik.mp4")
    assert len(frames) == T
    # keypoint spheres are drawn in their colour
    kc = 255 * np.asarray(colors.KEYPOINT_RGBA[:3])
    assert any((np.linalg.norm(f.astype(float) - kc, axis=-1) < 60).sum() > 3 for f in frames)
    assert not (tmp_path / "out" / "report.html").exists()  # report=false


def test_imitate_evaluate_video(tmp_path, foreleg, monkeypatch):
    """The evaluate path's video, with a synthetic roll-out in place of a trained policy (no torch needed)."""
    from flycompile.experiments import imitate
    from flycompile.motion.formats import load_motion

    mo = load_motion(WALKING, foreleg)
    k = np.arange(0, 40)
    M = len(foreleg.muscles)

    def fake_rollout(model, cfg, checkpoint, **kw):
        return {"t": mo.t[k], "q": mo.q[k] + 0.05, "q_ref": mo.q[k], "qd": mo.qd[k], "qd_ref": mo.qd[k],
                "excitation": np.full((len(k), M), 0.2), "activation": np.full((len(k), M), 0.3),
                "force": np.zeros((len(k), M)), "reward": np.r_[np.nan, np.ones(len(k) - 1)],
                "dof_names": list(model.dof_names), "muscle_names": list(model.muscle_names)}

    monkeypatch.setattr(imitate, "rollout_policy", fake_rollout)
    cfg = imitate.ImitateConfig(video={"max_frames": 3, "width": 160, "height": 120, "progress": False})
    out = imitate.rollout(foreleg, cfg, tmp_path, tmp_path / "policy.zip")
    assert out["video"]["frames"] == 3 and "rollout.mp4" in out["files"]
    _, frames = read_video(tmp_path / "rollout.mp4")
    assert len(frames) == 3 and all(foreground(f).mean() > 0.02 for f in frames)


def test_missing_video_package_is_reported_before_the_work(tmp_path, foreleg, monkeypatch):
    from flycompile.experiments.replay import Replay

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # `import imageio_ffmpeg` raises ImportError
    with pytest.raises(FlycompileError, match=r"pip install 'flycompile\[viz\]' \(or just its packages: pip install 'imageio-ffmpeg"):
        Replay().run(foreleg, config={"motion": str(WALKING), "video": True}, outdir=tmp_path)
    assert not (tmp_path / "activations.csv").exists()  # nothing was computed
