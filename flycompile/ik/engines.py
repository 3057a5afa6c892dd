"""Landmark positions and their Jacobians d x / d q: MuJoCo (``mj_jacSite`` on the compiled MJCF's landmark sites)
or numpy (forward kinematics of :mod:`flycompile.model.kinematics`, revolute columns a × (x − anchor))."""

from __future__ import annotations

import numpy as np

from flycompile.errors import FlycompileError


class MujocoLandmarks:
    """Landmark positions and Jacobians of the compiled MJCF (one MjData, not thread-safe)."""

    engine = "mujoco"

    def __init__(self, model, landmarks, mjmodel=None):
        import mujoco

        from flycompile.sim.mjmodel import dof_indices, mjmodel_for, qpos_indices, site_ids

        self.model = model
        self.landmarks = tuple(landmarks)
        self.m = mjmodel_for(model, "kinematics") if mjmodel is None else mjmodel
        self.d = mujoco.MjData(self.m)
        self.qadr = np.array(qpos_indices(self.m, model.dof_names))
        self.vadr = np.array(dof_indices(self.m, model.dof_names))
        self.sites = site_ids(self.m, self.landmarks)
        self._jac = np.zeros((3, self.m.nv))
        self._mj = mujoco

    def positions(self, q) -> np.ndarray:
        """(L, 3) world positions (mm) at full coordinates q (model DoF order)."""
        self.d.qpos[self.qadr] = q
        self._mj.mj_kinematics(self.m, self.d)
        return self.d.site_xpos[self.sites].copy()

    def positions_jacobian(self, q):
        """(L, 3) positions and (3L, n_dof) Jacobian d x / d q (model DoF order)."""
        mj = self._mj
        self.d.qpos[self.qadr] = q
        mj.mj_kinematics(self.m, self.d)
        mj.mj_comPos(self.m, self.d)  # mj_jac reads cdof and subtree_com
        L = len(self.sites)
        J = np.empty((3 * L, len(self.qadr)))
        for k, s in enumerate(self.sites):
            mj.mj_jacSite(self.m, self.d, self._jac, None, s)
            J[3 * k:3 * k + 3] = self._jac[:, self.vadr]
        return self.d.site_xpos[self.sites].copy(), J

    def body_rotation(self, body: str, q) -> np.ndarray:
        from flycompile.sim.mjmodel import body_ids

        self.positions(q)
        return self.d.xmat[body_ids(self.m, [body])[0]].reshape(3, 3).copy()


class NumpyLandmarks:
    """The same from flycompile.model.kinematics (numpy FK; revolute Jacobian columns a × (x − anchor))."""

    engine = "numpy"

    def __init__(self, model, landmarks):
        from flycompile.model import kinematics as K

        self.model = model
        self.K = K
        by_name = {lm.name: lm for lm in model.landmarks}
        self.landmarks = tuple(landmarks)
        self.lms = [by_name[n] for n in self.landmarks]
        # ancestors of each body (to know which DoFs move a landmark)
        self.ancestors: dict[str, set] = {}
        for b in model.bodies:  # parents first
            self.ancestors[b.name] = {b.name} | self.ancestors.get(b.parent, set())

    def positions(self, q) -> np.ndarray:
        Ts = self.K.body_transforms(self.model, q)
        return np.array([self.K.point_world(Ts, lm.body, lm.pos) for lm in self.lms])

    def positions_jacobian(self, q):
        K = self.K
        q = np.asarray(q, dtype=float)
        Ts = {"ground": np.eye(4)}
        axes = []  # (world axis, anchor, child body) per DoF
        k = 0
        for j in self.model.joints:
            T = Ts[j.parent] @ K.pose_matrix(j.parent_frame)
            for d in j.dofs:
                axes.append((T[:3, :3] @ np.asarray(d.axis), T[:3, 3].copy(), j.child))
                T = T @ K.transform(K.axis_angle_matrix(d.axis, q[k]), (0, 0, 0))
                k += 1
            Ts[j.child] = T @ K.inv_transform(K.pose_matrix(j.child_frame))
        X = np.array([K.point_world(Ts, lm.body, lm.pos) for lm in self.lms])
        J = np.zeros((3 * len(self.lms), len(axes)))
        for i, lm in enumerate(self.lms):
            anc = self.ancestors[lm.body]
            for c, (a, o, child) in enumerate(axes):
                if child in anc:
                    J[3 * i:3 * i + 3, c] = np.cross(a, X[i] - o)
        return X, J

    def body_rotation(self, body: str, q) -> np.ndarray:
        return self.K.body_transforms(self.model, q)[body][:3, :3].copy()


def landmark_engine(model, landmarks, engine: str = "mujoco"):
    if engine == "mujoco":
        return MujocoLandmarks(model, landmarks)
    if engine == "numpy":
        return NumpyLandmarks(model, landmarks)
    raise FlycompileError(f"unknown IK engine '{engine}'. Valid engines: mujoco, numpy")
