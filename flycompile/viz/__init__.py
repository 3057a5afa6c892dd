"""Pictures of a compiled leg: still renders (:mod:`.scene`; poses and cameras :mod:`.camera`, overlay and PNG
:mod:`.image`), MP4 videos of a motion (:mod:`.video`), OpenGL selection (:mod:`.gl`).

Nothing here imports ``mujoco`` or OpenGL at import time; the backend is chosen on the first render.

May import: plumbing, spec, model, motion, sim, results.
"""
