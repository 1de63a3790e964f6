"""Depth flips: the limb configurations that monocular projection cannot tell apart (paper, footnote 1).

For a limb (parent joint p, child joint c) the child can sit 'sloped forwards' or 'sloped backwards'
with the same image projection. The flipped child is the second point of the child's viewing ray at
the limb's length from the parent; under scaled orthography this is the reflection of the limb in the
plane through p parallel to the image plane. The joint angles that realise it are found by a small
damped Gauss-Newton inverse kinematics on the DOFs that move the child but not the parent (the
parent joint's own DOFs), so only the limb's subtree moves.

The geometry reads a state only through a JointView (joints in the camera frame and their
Jacobian): a tracking problem is one, and so is tracker.model_view.ModelView for a body model and a
camera, which the initialization and the flip-recovery trials use.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from tracker.sampling import project_to_bounds


class JointView(Protocol):
    """Joints of a state x (D,): joints_cam(x) (J, 3) metres, camera frame; joints_cam_jacobian(x)
    (J, 3, D), metres per state unit."""

    def joints_cam(self, x: np.ndarray) -> np.ndarray: ...

    def joints_cam_jacobian(self, x: np.ndarray) -> np.ndarray: ...


def depth_flip_point(parent: np.ndarray, child: np.ndarray) -> np.ndarray | None:
    """The child joint (3,) flipped in depth about `parent` (3,), both in the camera frame (metres).

    Points lambda * child on the child's viewing ray at distance |child - parent| from the parent solve
    a quadratic in lambda with roots 1 and (|p|^2 - L^2) / |c|^2. None when the other root is not in
    front of the camera.
    """
    p, c = np.asarray(parent, float), np.asarray(child, float)
    length2 = float(np.sum((c - p) ** 2))
    lam = (float(p @ p) - length2) / float(c @ c)
    if lam <= 0.0:
        return None
    return lam * c


def limb_dofs(jacobian: np.ndarray, parent: int, child: int) -> np.ndarray:
    """(D,) bool: DOFs that move joint `child` but not joint `parent` (from the (J, 3, D) Jacobian)."""
    moves_child = np.any(jacobian[child] != 0.0, axis=0)
    moves_parent = np.any(jacobian[parent] != 0.0, axis=0)
    return moves_child & ~moves_parent


def solve_joint_ik(view: JointView, x: np.ndarray, joint: int, target: np.ndarray, dofs: np.ndarray,
                   lower: np.ndarray, upper: np.ndarray, iterations: int) -> np.ndarray:
    """x with the `dofs` changed so that joint `joint` reaches `target` (camera frame), within bounds.

    Damped Gauss-Newton (Levenberg-Marquardt with a fixed small damping relative to J^T J), each step
    projected onto the bounds.
    """
    x = np.array(x, float)
    idx = np.flatnonzero(dofs)
    for _ in range(iterations):
        r = view.joints_cam(x)[joint] - target
        if float(r @ r) < 1e-12:
            break
        j = view.joints_cam_jacobian(x)[joint][:, idx]
        jtj = j.T @ j
        damping = 1e-3 * max(float(np.trace(jtj)), 1e-12)
        step = np.linalg.solve(jtj + damping * np.eye(idx.size), -j.T @ r)
        x[idx] += step
        x = project_to_bounds(x, lower, upper)
    return x


def flip_limb(view: JointView, x: np.ndarray, limb: tuple[int, int], lower: np.ndarray,
              upper: np.ndarray, iterations: int = 10) -> np.ndarray | None:
    """The state with `limb` = (parent, child) flipped in depth, or None if no flip is possible."""
    parent, child = limb
    joints = view.joints_cam(x)
    target = depth_flip_point(joints[parent], joints[child])
    dofs = limb_dofs(view.joints_cam_jacobian(x), parent, child)
    if target is None or not dofs.any():
        return None
    return solve_joint_ik(view, x, child, target, dofs, lower, upper, iterations)
