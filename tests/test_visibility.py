"""Node visibility labels (tracker.visibility) against analytic sphere geometry and a full body."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.body_model import BodyModel
from tracker.camera import Camera, intrinsics_from_fovy, look_at, project_cam
from tracker.skeleton import skeleton
from tracker.superquadric import Superquadric, angular_grid, surface
from tracker.visibility import NodeLabel, view_nodes, visibility

K = intrinsics_from_fovy(np.deg2rad(50), (640, 480))


def spheres(centres, radii, n_eta=40, n_omega=80, pole=np.eye(3)):
    """Nodes of spheres (camera frame; `pole` rotates their grid) with part ids, grid neighbours, eta, occluders."""
    pos, nrm, part, nbrs, etas = [], [], [], [], []
    start = 0
    for p, (c, r) in enumerate(zip(centres, radii)):
        eta, omega, nb = angular_grid(n_eta, n_omega)
        x, n = surface(Superquadric(r, r, r), eta, omega)
        pos.append(x @ pole.T + c)
        nrm.append(n @ pole.T)
        part.append(np.full(len(eta), p))
        nbrs.append(np.where(nb >= 0, nb + start, -1))
        etas.append(eta)
        start += len(eta)
    occ = (np.array(centres, float), np.repeat(np.eye(3)[None], len(radii), axis=0),
           np.repeat(np.array(radii, float)[:, None], 3, axis=1))
    return np.concatenate(pos), np.concatenate(nrm), np.concatenate(part), np.concatenate(nbrs), np.concatenate(etas), occ


def ray_distance(pix, centre):
    """Distance from `centre` (camera frame) to the viewing ray through each pixel (N, 2)."""
    rays = np.c_[pix, np.ones(len(pix))] @ np.linalg.inv(K).T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    return np.linalg.norm(centre - (rays @ centre)[:, None] * rays, axis=1)


def test_sphere_back_facing_area_fraction():
    r, d = 0.1, 1.0
    # Grid poles across the line of sight, so the visibility boundary cuts through grid rows.
    pos, nrm, part, nbrs, eta, occ = spheres([[0.0, 0.0, d]], [r], pole=np.eye(3)[:, [1, 2, 0]])
    labels = visibility(pos, nrm, part, nbrs, *occ)
    area = np.cos(eta)  # sphere area element on the equal-angle grid
    back = np.sum(area[labels == NodeLabel.BACK_FACING]) / area.sum()
    # From distance d the visible cap is cos(theta) > r / d: back-facing area fraction (1 + r/d) / 2.
    assert abs(back - (1 + r / d) / 2) < 0.01
    assert not np.any(labels == NodeLabel.OCCLUDED)


def test_part_behind_another_is_occluded():
    front_c, back_c = np.array([0.03, 0.0, 1.0]), np.array([0.0, 0.0, 1.6])
    r_front, r_back = 0.08, 0.2
    pos, nrm, part, nbrs, _, occ = spheres([front_c, back_c], [r_front, r_back])
    labels = visibility(pos, nrm, part, nbrs, *occ)
    assert not np.any(labels[part == 0] == NodeLabel.OCCLUDED)
    rear = (part == 1) & (labels != NodeLabel.BACK_FACING)
    dist = ray_distance(project_cam(K, pos[rear]), front_c)
    clear = np.abs(dist - r_front) > 2e-3        # away from the shadow's rim
    occluded = labels[rear] == NodeLabel.OCCLUDED
    np.testing.assert_array_equal(occluded[clear], (dist < r_front)[clear])
    assert occluded.sum() > 50 and (~occluded).sum() > 50


def test_node_inside_another_part_is_occluded():
    pos, nrm, part, nbrs, _, occ = spheres([[0.0, 0.0, 1.0], [0.0, 0.12, 1.0]], [0.1, 0.05])
    labels = visibility(pos, nrm, part, nbrs, *occ)
    inside = (part == 1) & (np.linalg.norm(pos - [0.0, 0.0, 1.0], axis=1) < 0.099) & (np.einsum("ij,ij->i", pos, nrm) < 0)
    assert inside.sum() > 10
    assert np.all(labels[inside] == NodeLabel.OCCLUDED)


def test_contour_nodes_lie_on_the_silhouette():
    centre, r = np.array([0.25, -0.15, 1.2]), 0.12
    pos, nrm, part, nbrs, _, occ = spheres([centre], [r])
    labels = visibility(pos, nrm, part, nbrs, *occ)
    contour = labels == NodeLabel.CONTOUR
    # Analytic outline: pixels whose viewing ray is tangent to the sphere (ray distance = r).
    pix = project_cam(K, pos)
    dist = ray_distance(pix, centre)
    assert contour.sum() >= 40
    assert np.all(np.abs(dist[contour] / r - 1) < 0.03)
    assert np.all(dist[labels == NodeLabel.VISIBLE] < r * 0.99)
    # The contour goes all the way round the outline.
    c_pix = project_cam(K, centre[None])[0]
    angles = np.arctan2(*(pix[contour] - c_pix).T[::-1])
    assert len(np.unique(np.floor((angles + np.pi) / (np.pi / 6)))) == 12


def test_full_body_side_view_hides_the_far_arm():
    model = BodyModel(skeleton("body34"))
    q = np.zeros(model.ndof)
    q[2] = 1.0
    # Camera on the subject's left (+y), looking at the torso: the right upper arm is behind it.
    cam = Camera(K, look_at([0.0, 3.0, 1.3], [0.0, 0.0, 1.3]), (640, 480))
    view = view_nodes(model, model.forward(q), cam)
    labels = view.labels
    assert labels.dtype == np.int8 and labels.shape == (model.nnodes,)
    assert set(np.unique(labels)) == {int(v) for v in NodeLabel}
    far_arm = model.node_body == model.body_names.index("r_upper_arm")
    near_arm = model.node_body == model.body_names.index("l_upper_arm")
    facing = np.einsum("ij,ij->i", view.positions_cam, view.normals_cam) < 0
    assert np.mean(labels[far_arm & facing] == NodeLabel.OCCLUDED) > 0.8
    assert np.mean(labels[near_arm & facing] == NodeLabel.OCCLUDED) < 0.2


def _occluded_brute_force(pos, part, centres, rotations, semi_axes, eps=1e-9):
    """(N,) bool: the segment camera -> node crosses another part's ellipsoid (no culling), numpy."""
    occluded = np.zeros(len(pos), bool)
    for p in range(len(centres)):
        # Unit-sphere coordinates of the camera centre (y0) and of each node (y1).
        y0 = (rotations[p].T @ -centres[p]) / semi_axes[p]
        y1 = ((pos - centres[p]) @ rotations[p]) / semi_axes[p]
        d = y1 - y0
        a, b, c = np.sum(d * d, 1), d @ y0, y0 @ y0 - 1.0
        disc = b * b - a * c
        root = np.sqrt(np.maximum(disc, 0.0))
        t0, t1 = (-b - root) / a, (-b + root) / a
        occluded |= (part != p) & (disc > 0) & (t0 < 1 - eps) & (t1 > eps)
    return occluded


@pytest.mark.parametrize("name", ["body34", "arm8"])
def test_occlusion_culling_keeps_every_crossing(name):
    """The kernel's bounding-sphere culling changes no label: random poses against the exact
    ray-ellipsoid test over every part (fails with a culling sphere narrower than the longest axis)."""
    model = BodyModel(skeleton(name))
    rng = np.random.default_rng(5)
    cam = Camera(K, look_at([0.4, -3.0, 1.4], [0.0, 0.0, 1.2]), (640, 480))
    tested = 0
    for _ in range(12):
        q = rng.uniform(np.maximum(model.lower, -2.0), np.minimum(model.upper, 2.0))
        if name == "body34":
            q[:3] = [0.0, 0.0, 1.0]
        pose = model.forward(q)
        view = view_nodes(model, pose, cam)
        centres, rotations, semi_axes = model.occluders(pose)
        R, t = cam.R, cam.t
        facing = (np.einsum("ij,ij->i", view.positions_cam, view.normals_cam) < 0) & (view.positions_cam[:, 2] > 0)
        exact = _occluded_brute_force(view.positions_cam, model.node_body, centres @ R.T + t, R @ rotations, semi_axes)
        np.testing.assert_array_equal(view.labels[facing] == NodeLabel.OCCLUDED, exact[facing])
        tested += int(exact[facing].sum())
    assert tested > 100
