"""The 3D-joint to 2D-joint reprojection cost: initialization's first stage and the sampling study.

With keypoints p_j(q) (world), camera (K, T_cam_world) and target pixels u_j, the residuals are
    r_j = sqrt(w_j) (pi(R p_j(q) + t) - u_j) / sigma_px        (2 per joint)
and the cost is f = 1/2 |r|^2, with gradient J^T r and Gauss-Newton Hessian J^T J, J analytic
(keypoint Jacobian, then the pinhole projection's derivative). A joint with weight 0 (or a NaN
target) does not count.

JointReprojectionCost follows the objective protocol the optimizer minimises: attributes dim, lower,
upper (dim,), and methods cost(x) -> float and cost_grad_hess(x) -> (f, g (dim,), H (dim, dim)).
With fit_proportions=True the variable is x = (q, x_i): joint angles then internal proportions
(tracker.kinematics.PROPORTION_NAMES), bounded to +-proportion_tolerance around the model's own.
"""

from __future__ import annotations

import numpy as np

from tracker.body_model import BodyModel
from tracker.camera import Camera, project_cam
from tracker.kinematics import (
    PROPORTION_NAMES, KinematicTree, Pose, body_points_to_world, forward_kinematics, kinematic_tree, point_jacobian,
    proportion_jacobian,
)
from tracker.skeleton import SEGMENT_GROUPS, Proportions


def projection_jacobian(K: np.ndarray, p_cam: np.ndarray) -> np.ndarray:
    """(..., 2, 3) d(pixel)/d(p_cam) of tracker.camera.project_cam at camera-frame points (..., 3), z > 0."""
    p = np.asarray(p_cam, dtype=float)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    fx, s, fy = K[0, 0], K[0, 1], K[1, 1]
    J = np.zeros(p.shape[:-1] + (2, 3))
    J[..., 0, 0] = fx / z
    J[..., 0, 1] = s / z
    J[..., 0, 2] = -(fx * x + s * y) / z**2
    J[..., 1, 1] = fy / z
    J[..., 1, 2] = -fy * y / z**2
    return J


class JointReprojectionCost:
    """f(x) = 1/2 sum_j w_j |pi(p_j) - u_j|^2 / sigma_px^2 over the model's keypoints (see module doc).

    joints_2d: (J, 2) pixels in model.joint_names order (NaN rows are ignored); sigma_px: pixels;
    weights: (J,) non-negative, default 1.
    """

    def __init__(self, model: BodyModel, camera: Camera, joints_2d: np.ndarray, sigma_px: float = 1.0,
                 weights: np.ndarray | None = None, *, fit_proportions: bool = False,
                 proportion_tolerance: float = 0.1):
        nj = len(model.joint_names)
        u = np.asarray(joints_2d, dtype=float)
        if u.shape != (nj, 2):
            raise ValueError(f"joints_2d must have shape ({nj}, 2) for {model.spec.name}, got {u.shape}")
        if not sigma_px > 0:
            raise ValueError(f"sigma_px must be positive, got {sigma_px}")
        w = np.ones(nj) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (nj,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"weights must be {nj} finite non-negative numbers")
        missing = ~np.all(np.isfinite(u), axis=1)
        w = np.where(missing, 0.0, w)
        self.model, self.camera, self.sigma_px = model, camera, float(sigma_px)
        self.joints_2d = np.where(missing[:, None], 0.0, u)
        self._sqrt_w = np.repeat(np.sqrt(w) / self.sigma_px, 2)
        self.fit_proportions = fit_proportions
        lo, hi = model.lower, model.upper
        if fit_proportions:
            x_i = model.tree.proportion_vector()
            lo = np.concatenate([lo, x_i * (1 - proportion_tolerance)])
            hi = np.concatenate([hi, x_i * (1 + proportion_tolerance)])
        self.lower, self.upper = lo, hi
        self.dim = len(lo)
        self.names = model.dof_names + (PROPORTION_NAMES if fit_proportions else ())

    def _tree_and_q(self, x: np.ndarray) -> tuple[KinematicTree, np.ndarray]:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.dim,):
            raise ValueError(f"x must have shape ({self.dim},), got {x.shape}")
        nd = self.model.ndof
        if not self.fit_proportions:
            return self.model.tree, x
        props = Proportions(stature=float(x[nd]), lengths=dict(zip(SEGMENT_GROUPS, map(float, x[nd + 1:]))))
        return kinematic_tree(self.model.spec, props), x[:nd]

    def _keypoints_world(self, tree: KinematicTree, pose: Pose) -> np.ndarray:
        m = self.model
        local = m.keypoint_unit * tree.stature * tree.group_scale[tree.body_group[m.keypoint_body]][:, None]
        return body_points_to_world(pose, m.keypoint_body, local)

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """(2J,) weighted, sigma-normalised pixel residuals (u0, v0, u1, v1, ...)."""
        p_cam = self.camera.world_to_cam(self.keypoints_world(x))
        return self._sqrt_w * (project_cam(self.camera.K, p_cam) - self.joints_2d).ravel()

    def keypoints_world(self, x: np.ndarray) -> np.ndarray:
        """(J, 3) world keypoints (metres) at x."""
        tree, q = self._tree_and_q(x)
        return self._keypoints_world(tree, forward_kinematics(tree, q))

    def keypoints_world_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J, 3) world keypoints (metres) at x and their analytic Jacobian d(p_world)/dx (J, 3, dim)."""
        m = self.model
        tree, q = self._tree_and_q(x)
        pose = forward_kinematics(tree, q)
        p_world = self._keypoints_world(tree, pose)
        blocks = [point_jacobian(pose, m.keypoint_body, p_world)]
        if self.fit_proportions:
            blocks.append(proportion_jacobian(tree, pose, m.keypoint_body, m.keypoint_unit,
                                              tree.body_group[m.keypoint_body]))
        return p_world, np.concatenate(blocks, axis=2)

    def residuals_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (2J,) and their analytic Jacobian (2J, dim)."""
        p_world, jac_w = self.keypoints_world_jacobian(x)
        p_cam = self.camera.world_to_cam(p_world)
        r = self._sqrt_w * (project_cam(self.camera.K, p_cam) - self.joints_2d).ravel()
        dpix_dw = projection_jacobian(self.camera.K, p_cam) @ self.camera.R          # (J, 2, 3)
        jac = dpix_dw @ jac_w                                                         # (J, 2, dim)
        return r, self._sqrt_w[:, None] * jac.reshape(-1, self.dim)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """(2J, dim) d(residuals)/dx."""
        return self.residuals_jacobian(x)[1]

    def cost(self, x: np.ndarray) -> float:
        r = self.residuals(x)
        return 0.5 * float(r @ r)

    def cost_grad_hess(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """(f, gradient (dim,), Gauss-Newton Hessian J^T J (dim, dim))."""
        r, J = self.residuals_jacobian(x)
        return 0.5 * float(r @ r), J.T @ r, J.T @ J
