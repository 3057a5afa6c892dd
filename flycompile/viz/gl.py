"""OpenGL backend selection for off-screen rendering: EGL, OSMesa or GLFW, chosen once per process.

Owns the choice of the OpenGL context every flycompile render uses, and the error a user sees when
there is none.  MuJoCo picks its context class from ``MUJOCO_GL`` when ``import mujoco`` first runs
(``mujoco/rendering/classic/gl_context.py``), and flycompile's experiments import ``mujoco`` long
before they render, so ``mujoco.Renderer`` cannot be steered afterwards.  Instead this module imports
the backend's ``GLContext`` class itself (``mujoco.egl``, ``mujoco.osmesa``, ``mujoco.glfw``: the same
classes ``mujoco.Renderer`` uses) and :class:`flycompile.viz.scene.LegRenderer` drives MuJoCo's
``mjr_*`` functions with it.

Order: a ``MUJOCO_GL`` set by the user is respected (and only that backend is tried); otherwise
``egl`` (headless; mesa's software EGL works without a GPU), then ``osmesa`` (software), then
``glfw`` (needs a display).  The chosen name is written to ``MUJOCO_GL`` so child processes (and a
``mujoco.Renderer`` in a process that had not imported mujoco yet) agree.

PyOpenGL binds one platform per process (``PYOPENGL_PLATFORM``, set by ``mujoco.egl``/``mujoco.osmesa``
on import), so after a failed attempt the ``OpenGL`` modules are dropped from ``sys.modules`` before
the next backend is tried.  If nothing works, :class:`RenderingUnavailable` says what each backend
reported and which OS packages provide one.
"""

from __future__ import annotations

import ctypes.util
import gc
import os
import sys
import threading

from flycompile.errors import FlycompileError

BACKENDS = ("egl", "osmesa", "glfw")
_ALIASES = {"glx": "glfw"}  # MuJoCo's gl_context uses its GLFW context for MUJOCO_GL=glx too

INSTALL_HINT = (
    "flycompile renders off-screen with OpenGL and found none that works. Install one of:\n"
    "  EGL (headless, recommended; software rendering without a GPU): apt install libegl1 libgl1-mesa-dri "
    "libegl-mesa0   (Fedora: dnf install mesa-libEGL mesa-dri-drivers)\n"
    "  OSMesa (software):  apt install libosmesa6   (Fedora: dnf install mesa-libOSMesa)\n"
    "  or run under a display (X11/Wayland, or xvfb-run) with MUJOCO_GL=glfw.\n"
    "Then rerun; set MUJOCO_GL=egl|osmesa|glfw to choose one yourself.")

_lock = threading.Lock()
_chosen: str | None = None


class RenderingUnavailable(FlycompileError):
    """No OpenGL backend could create a context; the message names what to install."""


def _library_present(name: str) -> bool:
    if name == "egl":
        return ctypes.util.find_library("EGL") is not None
    if name == "osmesa":
        return ctypes.util.find_library("OSMesa") is not None
    if name == "glfw":
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform == "darwin"
    return False


def _context_class(name: str):
    """The backend's GLContext class (imports PyOpenGL with the matching platform)."""
    if name == "egl":
        from mujoco.egl import GLContext
    elif name == "osmesa":
        from mujoco.osmesa import GLContext
    elif name == "glfw":
        from mujoco.glfw import GLContext
    else:  # pragma: no cover - guarded by the callers
        raise ValueError(name)
    return GLContext


def _forget_pyopengl(platform_we_set: bool) -> None:
    """Drop PyOpenGL's modules (its platform is bound at import) so another backend can be tried."""
    for mod in [m for m in sys.modules if m == "OpenGL" or m.startswith("OpenGL.")
                or m in ("mujoco.egl", "mujoco.egl.egl_ext", "mujoco.osmesa", "mujoco.glfw")]:
        del sys.modules[mod]
    if platform_we_set:
        os.environ.pop("PYOPENGL_PLATFORM", None)


def _try(name: str, width: int, height: int):
    """(context, None) or (None, reason)."""
    had_platform = "PYOPENGL_PLATFORM" in os.environ
    try:
        cls = _context_class(name)
        ctx = cls(width, height)
        ctx.make_current()
        if name == "glfw" and getattr(ctx, "_context", None) is None:
            raise RuntimeError("GLFW could not create a window (no display?)")
        return ctx, None
    except Exception as e:  # noqa: BLE001 - every failure of a backend is reported, not raised
        _forget_pyopengl(platform_we_set=not had_platform)
        msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
        _free_quietly(e)
        return None, f"{type(e).__name__}: {msg}"[:300]


def _free_quietly(e: BaseException) -> None:
    """Free, now, the half-built context a failed backend leaves in `e`'s traceback, with the AttributeError of
    MuJoCo's ``GLContext.__del__`` silenced (it assumes ``__init__`` finished: ``self._context``).  Otherwise that
    object dies later and prints "Exception ignored ... Traceback" beside the clear message the failure gets."""
    previous = sys.unraisablehook

    def hook(unraisable):
        if not (isinstance(unraisable.exc_value, AttributeError)
                and getattr(unraisable.object, "__qualname__", "").endswith("GLContext.__del__")):
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        while e is not None:
            e.__traceback__ = None  # the traceback's frames hold the half-built object
            e = e.__context__
        gc.collect()
    finally:
        sys.unraisablehook = previous


_NEEDS = {"egl": "apt install libegl1 libgl1-mesa-dri libegl-mesa0",
          "osmesa": "apt install libosmesa6",
          "glfw": "a display (DISPLAY/WAYLAND_DISPLAY, or xvfb-run)"}


def import_mujoco():
    """``import mujoco``, with a clear error when a user-set ``MUJOCO_GL`` breaks it.

    MuJoCo loads the ``MUJOCO_GL`` backend while it is imported and does not catch every failure
    (MUJOCO_GL=osmesa without libOSMesa raises PyOpenGL's AttributeError from ``import mujoco``), so
    without this a missing OS package surfaces as an obscure internal error in whatever imports mujoco first.
    """
    try:
        import mujoco
    except Exception as e:  # re-raised as an explained error, or as is
        user = os.environ.get("MUJOCO_GL")
        if not user:
            raise
        name = _ALIASES.get(user.strip().lower(), user.strip().lower())
        need = f"That backend needs: {_NEEDS[name]}. " if name in _NEEDS else \
            f"Valid values: {', '.join(BACKENDS)}. "
        raise RenderingUnavailable(
            f"`import mujoco` fails because MUJOCO_GL={user} names an OpenGL backend that cannot be loaded here "
            f"({type(e).__name__}: {str(e).strip()[:200]}). {need}Or unset MUJOCO_GL: flycompile then tries egl, "
            f"osmesa and glfw itself.\n{INSTALL_HINT}") from None
    return mujoco


def backend() -> str | None:
    """The backend chosen so far in this process (None before the first context)."""
    return _chosen


def create_context(width: int = 640, height: int = 480):
    """A current OpenGL context of the selected backend (see the module docstring); raises RenderingUnavailable."""
    global _chosen
    with _lock:
        if _chosen is not None:
            ctx, why = _try(_chosen, width, height)
            if ctx is not None:
                return ctx
            raise RenderingUnavailable(f"OpenGL backend '{_chosen}' worked before in this process but now fails "
                                       f"({why}).\n{INSTALL_HINT}")
        user = os.environ.get("MUJOCO_GL", "").strip().lower()
        if user in ("disable", "disabled", "off", "false", "0"):
            raise RenderingUnavailable(f"rendering is disabled by MUJOCO_GL={os.environ['MUJOCO_GL']}; unset it "
                                       "or set MUJOCO_GL=egl|osmesa|glfw")
        if user and user not in ("enable", "enabled", "on", "true", "1"):
            name = _ALIASES.get(user, user)
            if name not in BACKENDS:
                raise RenderingUnavailable(f"MUJOCO_GL={os.environ['MUJOCO_GL']} is not a backend flycompile can "
                                           f"render with; valid: {', '.join(BACKENDS)} (or unset it)")
            ctx, why = _try(name, width, height)
            if ctx is None:
                hint = _NEEDS[name]
                raise RenderingUnavailable(
                    f"MUJOCO_GL={os.environ['MUJOCO_GL']} is set, but its OpenGL context cannot be created ({why}). "
                    f"That backend needs: {hint}. Or unset MUJOCO_GL to let flycompile try egl, osmesa and glfw.\n"
                    + INSTALL_HINT)
            _chosen = name
            return ctx
        tried = []
        for name in BACKENDS:
            if not _library_present(name):
                tried.append(f"{name}: " + ("no display (DISPLAY/WAYLAND_DISPLAY unset)" if name == "glfw"
                                            else f"lib{'EGL' if name == 'egl' else 'OSMesa'} not found"))
                continue
            ctx, why = _try(name, width, height)
            if ctx is not None:
                _chosen = name
                os.environ["MUJOCO_GL"] = name
                return ctx
            tried.append(f"{name}: {why}")
        raise RenderingUnavailable("no OpenGL backend works here:\n  " + "\n  ".join(tried) + "\n" + INSTALL_HINT)
