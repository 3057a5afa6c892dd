"""Inverse kinematics: 3D keypoints of a leg to joint angles of a compiled model, by bounded least squares.
Owns the kinematics engines, the alignment of a recording, the solver, its result (:class:`~flycompile.ik.result.IKResult`)
and its summary; may import plumbing, spec, model, motion, sim and results.  The `ik` experiment
(:mod:`flycompile.experiments.ik`) is its plugin.
"""
