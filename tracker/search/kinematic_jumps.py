"""Kinematic jumps: the depth-flip hypotheses that monocular projection cannot tell apart.

For a limb (parent joint p, child joint c) the child can sit 'sloped forwards' or 'sloped backwards'
with the same image projection (paper, footnote 1). The flipped child is the second point of the
child's viewing ray at the limb's length from the parent; under scaled orthography this is the
reflection of the limb in the plane through p parallel to the image plane. The joint angles that
realise it are found by a small damped Gauss-Newton inverse kinematics on the DOFs that move the child
but not the parent (the parent joint's own DOFs), so only the limb's subtree moves; a tracker then
re-optimizes the jumped state on the image objective and keeps it if it is better.
"""

from __future__ import annotations

import numpy as np

from tracker.problem import TrackingProblem
from tracker.sampling import project_to_bounds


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


def solve_joint_ik(problem: TrackingProblem, x: np.ndarray, joint: int, target: np.ndarray, dofs: np.ndarray,
                   lower: np.ndarray, upper: np.ndarray, iterations: int) -> np.ndarray:
    """x with the `dofs` changed so that joint `joint` reaches `target` (camera frame), within bounds.

    Damped Gauss-Newton (Levenberg-Marquardt with a fixed small damping relative to J^T J), each step
    projected onto the bounds.
    """
    x = np.array(x, float)
    idx = np.flatnonzero(dofs)
    for _ in range(iterations):
        r = problem.joints_cam(x)[joint] - target
        if float(r @ r) < 1e-12:
            break
        j = problem.joints_cam_jacobian(x)[joint][:, idx]
        jtj = j.T @ j
        damping = 1e-3 * max(float(np.trace(jtj)), 1e-12)
        step = np.linalg.solve(jtj + damping * np.eye(idx.size), -j.T @ r)
        x[idx] += step
        x = project_to_bounds(x, lower, upper)
    return x


def flip_limb(problem: TrackingProblem, x: np.ndarray, limb: tuple[int, int], lower: np.ndarray,
              upper: np.ndarray, iterations: int = 10) -> np.ndarray | None:
    """The state with `limb` = (parent, child) flipped in depth, or None if no flip is possible."""
    parent, child = limb
    joints = problem.joints_cam(x)
    target = depth_flip_point(joints[parent], joints[child])
    dofs = limb_dofs(problem.joints_cam_jacobian(x), parent, child)
    if target is None or not dofs.any():
        return None
    return solve_joint_ik(problem, x, child, target, dofs, lower, upper, iterations)


def jump_seeds(problem: TrackingProblem, modes_x: np.ndarray, rng: np.random.Generator, lower: np.ndarray,
               upper: np.ndarray, iterations: int) -> list[np.ndarray]:
    """Flip seeds for every mode (M, D) and every limb, limbs in a random order per mode.

    The random order spreads a budget that runs out before the last seed evenly over the limbs.
    """
    seeds = []
    for x in modes_x:
        for k in rng.permutation(len(problem.limbs)):
            flipped = flip_limb(problem, x, problem.limbs[k], lower, upper, iterations)
            if flipped is not None:
                seeds.append(flipped)
    return seeds
