"""MP4 videos of a leg moving: the experiments' ``video`` setting (replay, ik, imitate --evaluate).

Owns which frames a video shows, its playback speed, the encoding and the ``video`` setting's schema.
Frames are the trajectory's own samples (the motion's frame rate or the policy's control rate, never
physics steps): with playback speed ``s`` (1 = real time, 0.1 = ten times slower) a recording at
``R`` Hz plays at ``R·s`` frames per second if that is at most ``fps``, otherwise ``fps`` frames per
second of video are taken from the recording at the nearest sample (so a 500 Hz walking clip at
0.1× speed plays at 30 fps, showing every ~1.7th sample).  ``max_frames`` caps the count by spacing
frames further apart (the video keeps its duration).

The camera is fitted once to the leg over a subsample of the poses (and the reference), so it does not
jump.  Muscles are coloured by activation (matplotlib's "plasma", a colour bar bottom right); the
reference is a translucent cyan ghost leg (the simulated leg then tinted orange, both named in the
legend), its landmark positions as spheres (``keypoints``; ik shows the measured keypoints), a second
panel (``beside``) or nothing.

Encoding: H.264 in MP4 (yuv420p, plays in browsers) with the ffmpeg binary that the ``imageio-ffmpeg``
wheel ships (no system ffmpeg needed); written to a temporary file beside the target and renamed, so a
crash never leaves half a video.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Literal, Optional, Sequence, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from flycompile.errors import FlycompileError
from flycompile.io import atomic_path


class VideoSettings(BaseModel):
    """The ``video`` setting of an experiment, when given as an object instead of ``true``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    speed: float = Field(default=0.1, gt=0, le=100, description="playback speed: 1 = real time, 0.1 = 10x slower")
    fps: float = Field(default=30.0, gt=0, le=120, description="at most this many frames per second of video")
    max_frames: Optional[int] = Field(default=None, ge=2, description="at most this many frames (spaced evenly)")
    camera: Literal["lateral", "frontal", "dorsal", "oblique"] = Field(
        default="lateral", description="view direction (as `flycompile render --camera`); fitted once to the whole "
        "motion")
    reference: Optional[Literal["ghost", "keypoints", "beside", "none"]] = Field(
        default=None, description="how the reference is shown (default: the experiment's: ghost, or keypoints for ik)")
    width: int = Field(default=640, ge=32, le=3840, multiple_of=2, description="frame width, pixels (of each "
                       "panel with reference='beside')")
    height: int = Field(default=480, ge=32, le=2160, multiple_of=2, description="frame height, pixels")
    landmarks: bool = Field(default=False, description="draw and label the model's landmarks")
    joint_axes: bool = Field(default=False, description="draw the joint axes")
    antialias: bool = Field(default=False, description="4x multisampling (about 3x slower with software OpenGL)")
    quality: int = Field(default=7, ge=1, le=10, description="H.264 quality (imageio-ffmpeg scale, 10 = best)")
    progress: Optional[bool] = Field(default=None, description="show a progress bar while rendering (stderr); null: "
                                     "as the experiment's own `progress` setting (on when the video is written alone)")


VideoSetting = Union[bool, VideoSettings]
VIDEO_DESCRIPTION = ("write an MP4 of the result (true, or settings such as {\"speed\": 0.25, \"camera\": \"frontal\", "
                     "\"reference\": \"beside\"}; see flycompile.viz.video.VideoSettings)")


def video_settings(value, *, reference: str = "ghost", progress: bool = True) -> Optional[VideoSettings]:
    """None for ``False``; the settings (with the experiment's default `reference` filled in) otherwise.
    A video ``progress`` left at null follows ``progress`` (the experiment's own setting); true or false in the
    video's settings wins (a null survives ``--print-config`` → ``--config``, which an unset field would not)."""
    if value is None or value is False:
        return None
    s = VideoSettings() if value is True else value if isinstance(value, VideoSettings) else \
        VideoSettings.model_validate(value)
    if s.reference is None:
        s = s.model_copy(update={"reference": reference})
    if s.progress is None:
        s = s.model_copy(update={"progress": bool(progress)})
    return s


def frame_plan(t, *, speed: float, fps: float, max_frames: Optional[int] = None) -> tuple[np.ndarray, float]:
    """(indices into t of the frames to show, video frames per second); see the module docstring."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) == 0:
        raise FlycompileError("video: no frames to show")
    if len(t) == 1:
        return np.array([0]), float(fps)
    dur = float(t[-1] - t[0])
    if not dur > 0:
        raise FlycompileError("video: the trajectory's times do not increase")
    rate = (len(t) - 1) / dur  # mean recording rate, Hz
    if rate * speed <= fps:
        idx, out_fps = np.arange(len(t)), rate * speed
    else:
        n = int(math.floor(dur * fps / speed + 1e-9)) + 1
        ts = t[0] + np.arange(n) * speed / fps
        idx = np.clip(np.searchsorted(t, ts), 0, len(t) - 1)
        # nearest sample, not the next one
        prev = np.clip(idx - 1, 0, len(t) - 1)
        idx = np.where(np.abs(t[prev] - ts) <= np.abs(t[idx] - ts), prev, idx)
        out_fps = float(fps)
    if max_frames is not None and len(idx) > max_frames:
        keep = np.unique(np.linspace(0, len(idx) - 1, max_frames).round().astype(int))
        idx = idx[keep]
        out_fps = (len(idx) - 1) / (dur / speed) if dur > 0 else out_fps
    return idx.astype(int), float(out_fps)


def require_video_support() -> None:
    """Raise a FlycompileError naming the package to install if MP4s cannot be written (call before long work)."""
    from flycompile.extras import missing, missing_message

    if missing(["imageio_ffmpeg"]):  # it ships its own ffmpeg
        raise FlycompileError(missing_message("imageio_ffmpeg", "video"))


def _writer(path: Path, width: int, height: int, fps: float, quality: int):
    require_video_support()
    import imageio_ffmpeg

    gen = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps, codec="libx264", pix_fmt_in="rgb24",
                                      pix_fmt_out="yuv420p", quality=quality, macro_block_size=2,
                                      ffmpeg_log_level="error", output_params=["-movflags", "+faststart"])
    gen.send(None)  # start ffmpeg
    return gen


def write_video(path, model, t, q, *, activation=None, reference_q=None, reference_points=None,
                point_labels: Sequence[str] = (), settings: Optional[VideoSettings] = None, title: str = "") -> dict:
    """Render the trajectory (t (T,), q (T, D) in the model's DoF order) to an MP4 at `path`; returns numbers.

    ``activation`` (T, M) colours the muscles; ``reference_q`` (T, D) and/or ``reference_points`` (T, K, 3)
    are the reference, shown as ``settings.reference`` says.
    """
    from flycompile.viz.scene import LegRenderer

    s = settings or VideoSettings(reference="ghost")
    ref_mode = s.reference or "ghost"
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    T = len(t)
    if q.shape != (T, len(model.dofs)):
        raise FlycompileError(f"video: q has shape {q.shape}, expected {(T, len(model.dofs))}")
    for name, arr, width in (("activation", activation, len(model.muscles)),
                             ("reference_q", reference_q, len(model.dofs))):
        if arr is not None and np.shape(arr) != (T, width):
            raise FlycompileError(f"video: {name} has shape {np.shape(arr)}, expected {(T, width)}")
    if reference_points is not None and (np.ndim(reference_points) != 3 or np.shape(reference_points)[0] != T):
        raise FlycompileError(f"video: reference_points has shape {np.shape(reference_points)}, expected (T, K, 3)")
    ok = np.all(np.isfinite(q), axis=1)
    if not ok.any():
        raise FlycompileError("video: no frame has finite joint angles")
    sel = np.flatnonzero(ok)
    idx_rel, fps = frame_plan(t[sel], speed=s.speed, fps=s.fps, max_frames=s.max_frames)
    idx = sel[idx_rel]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    panels = 2 if ref_mode == "beside" and reference_q is not None else 1
    t0 = time.perf_counter()
    with LegRenderer(model, width=s.width, height=s.height, panels=panels, landmarks=s.landmarks,
                     joint_axes=s.joint_axes, multisample=4 if s.antialias else 0) as r:
        show_points = ref_mode != "none" and (reference_points is not None or ref_mode == "keypoints")
        pts_all = None
        if show_points:
            if reference_points is not None:
                pts_all = np.asarray(reference_points, dtype=float)
            elif reference_q is not None:
                pts_all = np.full((T, len(model.landmarks), 3), np.nan)
                for k in idx:
                    pts_all[k] = r.landmark_positions(reference_q[k])
                point_labels = point_labels or [lm.name for lm in model.landmarks]
        # one camera for the whole video, fitted to a subsample of the shown poses (and the reference)
        sub = idx[np.unique(np.linspace(0, len(idx) - 1, min(len(idx), 12)).round().astype(int))]
        poses = [q[k] for k in sub] + ([reference_q[k] for k in sub]
                                       if reference_q is not None and ref_mode in ("ghost", "beside") else [])
        view = r.fit_view(s.camera, poses, points=None if pts_all is None else pts_all[sub])
        t_setup = time.perf_counter() - t0
        render_s = 0.0
        with atomic_path(path, suffix=".tmp.mp4") as tmp:  # flycompile.io: renamed into place on success
            gen = _writer(tmp, s.width * panels, s.height, fps, s.quality)
            it = idx
            if s.progress is not False:  # null (written outside an experiment): on
                from tqdm import tqdm

                it = tqdm(idx, desc=f"video {path.name}", unit="frame", leave=False)
            head = title or model.name
            speed = "real time" if s.speed == 1 else f"{s.speed:g}x speed"
            for k in it:
                t1 = time.perf_counter()
                img = r.render(q[k], activation=None if activation is None else activation[k],
                               reference_q=None if reference_q is None else reference_q[k],
                               reference_points=None if pts_all is None else pts_all[k],
                               reference=ref_mode, view=view,
                               legend="activation" if activation is not None else "groups",
                               text=f"{head}\nt = {t[k] - t[0]:.3f} s   ({speed})", point_labels=point_labels)
                render_s += time.perf_counter() - t1
                gen.send(np.ascontiguousarray(img))
            gen.close()
    total = time.perf_counter() - t0
    n = len(idx)
    return {"file": path.name, "frames": int(n), "fps": round(fps, 4), "speed": s.speed,
            "duration_s": round(n / fps, 4) if fps > 0 else None, "camera": s.camera, "reference": ref_mode,
            "size": [s.width * panels, s.height], "seconds": round(total, 3), "setup_s": round(t_setup, 3),
            "render_ms_per_frame": round(1000 * render_s / max(n, 1), 2)}
