"""The 3D-joint to 2D-joint reprojection objective (tracker.joint_reprojection)."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.body_model import BodyModel
from tracker.camera import Camera, intrinsics_from_fovy, look_at, project_cam
from tracker.joint_reprojection import JointReprojectionCost, projection_jacobian
from tracker.skeleton import Proportions, skeleton

IMAGE = (640, 480)


def scene(name: str, seed: int, props: Proportions | None = None):
    spec = skeleton(name)
    model = BodyModel(spec, props, nodes_total=200)
    rng = np.random.default_rng(seed)
    lo, hi = spec.bounds()
    q = rng.uniform(np.where(np.isfinite(lo), lo, -0.3), np.where(np.isfinite(hi), hi, 0.3))
    if name != "arm8":
        q[2] += 1.0
    K = intrinsics_from_fovy(np.deg2rad(45), IMAGE)
    K[0, 1] = 0.5  # a little skew, so the projection derivative's full form is exercised
    cam = Camera(K, look_at([3.5, 1.0, 1.4], [0.0, 0.0, 1.0]), IMAGE)
    return model, cam, q


def fd_jacobian(fun, x, h=1e-6):
    cols = []
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def test_projection_jacobian_matches_finite_differences():
    K = intrinsics_from_fovy(1.0, IMAGE)
    K[0, 1] = 2.0
    p = np.random.default_rng(0).uniform([-1, -1, 2], [1, 1, 4], (20, 3))
    fd = np.stack([fd_jacobian(lambda x: project_cam(K, x), pi) for pi in p])
    np.testing.assert_allclose(projection_jacobian(K, p), fd, atol=1e-5)


@pytest.mark.parametrize("name", ["body34", "arm8"])
def test_residual_zero_at_generating_pose(name):
    model, cam, q = scene(name, 1)
    joints_2d = cam.project(model.keypoints(model.forward(q)))
    cost = JointReprojectionCost(model, cam, joints_2d, sigma_px=2.0)
    assert cost.dim == model.ndof and cost.lower.shape == cost.upper.shape == (model.ndof,)
    np.testing.assert_allclose(cost.residuals(q), 0.0, atol=1e-9)
    f, g, H = cost.cost_grad_hess(q)
    assert f < 1e-18 and np.abs(g).max() < 1e-9
    # Moving away from the generating pose costs something.
    assert cost.cost(q + 0.05) > 1.0


@pytest.mark.parametrize("name,fit", [("body34", False), ("body30", True), ("arm8", False), ("arm8", True)])
def test_gradient_and_gauss_newton_hessian_match_finite_differences(name, fit):
    model, cam, q = scene(name, 2, Proportions(1.68, {"forearm": 1.04, "thigh": 0.97}))
    rng = np.random.default_rng(3)
    target = cam.project(model.keypoints(model.forward(q))) + rng.normal(0, 4.0, (len(model.joint_names), 2))
    weights = rng.uniform(0.2, 1.5, len(model.joint_names))
    cost = JointReprojectionCost(model, cam, target, sigma_px=3.0, weights=weights, fit_proportions=fit)
    x = np.concatenate([q, model.tree.proportion_vector()]) if fit else q
    assert cost.dim == len(x) == len(cost.names)
    f, g, H = cost.cost_grad_hess(x)
    assert f == pytest.approx(cost.cost(x))
    np.testing.assert_allclose(g, fd_jacobian(lambda y: np.array(cost.cost(y)), x), rtol=1e-6, atol=1e-6)
    J_fd = fd_jacobian(cost.residuals, x)
    np.testing.assert_allclose(cost.jacobian(x), J_fd, atol=1e-6 * np.abs(J_fd).max())
    np.testing.assert_allclose(H, J_fd.T @ J_fd, atol=1e-5 * np.abs(H).max())


def test_missing_and_zero_weight_joints_do_not_count():
    model, cam, q = scene("body34", 4)
    target = cam.project(model.keypoints(model.forward(q)))
    target[3] = np.nan
    weights = np.ones(len(model.joint_names))
    weights[5] = 0.0
    target[5] += 100.0
    cost = JointReprojectionCost(model, cam, target, weights=weights)
    np.testing.assert_allclose(cost.residuals(q), 0.0, atol=1e-9)
    J = cost.jacobian(q + 0.1)
    assert np.all(J[[6, 7, 10, 11]] == 0.0) and np.abs(J[:6]).max() > 0
    with pytest.raises(ValueError):
        JointReprojectionCost(model, cam, target[:-1])
    with pytest.raises(ValueError):
        JointReprojectionCost(model, cam, target, sigma_px=0.0)
