"""The renderer and the ground-truth visibility rule.

Pure geometry first (ellipsoid meshes, ray casting, the visibility rule on hand-made depth maps),
then render-marked checks: a lone ellipsoid's segment centroid is its projected centre, the
composited frame equals a full render, and visible GT joints lie on the rendered subject.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from simbench.generation.render import ellipsoid_mesh, joint_visibility, ray_ellipsoid_depths
from simbench.generation.scene import LightingSpec
from tracker.camera import Camera, intrinsics_from_fovy, look_at

K = intrinsics_from_fovy(np.deg2rad(45), (160, 120))


def test_ellipsoid_mesh_lies_on_the_surface_and_faces_outwards():
    axes = np.array([0.1, 0.05, 0.2])
    pos, nrm, uv, faces = ellipsoid_mesh(axes)
    np.testing.assert_allclose(np.sum((pos / axes) ** 2, axis=1), 1.0, atol=1e-12)
    a, b, c = pos[faces[:, 0]], pos[faces[:, 1]], pos[faces[:, 2]]
    n = np.cross(b - a, c - a)
    big = np.linalg.norm(n, axis=1) > 1e-12           # pole triangles are degenerate
    centroid = (a + b + c) / 3
    assert np.all(np.sum(n[big] * centroid[big], axis=1) > 0)   # counter-clockwise seen from outside
    assert np.all(np.sum(nrm * pos, axis=1) > 0)
    assert uv.min() >= 0 and uv.max() <= 1


def test_ray_ellipsoid_depths_match_a_sphere():
    c = np.array([[0.2, -0.1, 3.0]])
    dirs = np.array([[0.2 / 3.0, -0.1 / 3.0, 1.0], [1.0, 0.0, 1.0]])
    entry, exit_ = ray_ellipsoid_depths(dirs, c, np.eye(3)[None], np.full((1, 3), 0.25))
    # The ray through the centre enters and leaves 0.25 m (along the ray) either side of it.
    along = np.linalg.norm(dirs[0])
    assert entry[0, 0] == pytest.approx(3.0 - 0.25 / along)
    assert exit_[0, 0] == pytest.approx(3.0 + 0.25 / along)
    assert np.isinf(entry[1, 0])


def _two_bodies():
    """Body 0 at 3 m, body 1 (a different part) in front of it at 2 m, both spheres r = 0.1."""
    centers = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 2.0]])
    return centers, np.repeat(np.eye(3)[None], 2, 0), np.full((2, 3), 0.1)


def test_visibility_rule_self_occlusion_own_flesh_and_clutter():
    centers, rots, axes = _two_bodies()
    # Joints: 0 at the centre of body 0 (behind body 1), 1 at the centre of body 1, 2 at the
    # centre of body 0 but off to the side of body 1's silhouette.
    joints = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 2.0], [0.5, 0.0, 3.0]])
    own = np.array([[True, False], [False, True], [True, False]])
    # The depth map a renderer would give: body 1's front surface over joints 0 and 1, a wall
    # behind joint 2.
    depth = np.zeros((120, 160), np.float32)
    uv = (joints / joints[:, 2:]) @ K.T
    for (u, v), z in zip(uv[:, :2], [1.9, 1.9, 3.5]):
        depth[int(v) - 2:int(v) + 3, int(u) - 2:int(u) + 3] = z
    vis = joint_visibility(depth, K, joints, centers, rots, axes, own)
    assert vis.tolist() == [False, True, True]
    # If body 1 is a kinematic neighbour that *encloses* joint 0 it would not hide it; it does not
    # enclose it here (the joint is 0.9 m behind), so it still hides.
    assert not joint_visibility(depth, K, joints, centers, rots, axes, np.ones((3, 2), bool))[0]
    # A non-subject surface in front of joint 2 (depth 1 m over its whole neighbourhood) hides it.
    u, v = uv[2, :2].astype(int)
    depth[v - 2:v + 3, u - 2:u + 3] = 1.0
    assert joint_visibility(depth, K, joints, centers, rots, axes, own).tolist() == [False, True, False]
    # Behind the camera or outside the image: not visible.
    far = np.array([[0.0, 0.0, -1.0], [50.0, 0.0, 3.0], [0.0, 0.0, 2.0]])
    own_far = np.array([[True, False], [True, False], [False, True]])
    assert joint_visibility(depth, K, far, centers, rots, axes, own_far).tolist() == [False, False, True]


@pytest.mark.render
def test_ellipsoid_segment_centroid_is_its_projected_centre():
    from simbench.generation.render import SceneRenderer

    size = (160, 120)
    cam = Camera(intrinsics_from_fovy(np.deg2rad(45), size), look_at([2.5, 0.3, 1.0], [0.0, 0.0, 1.0]), size)
    rng = np.random.default_rng(0)
    tex = np.full((8, 8, 3), 200, np.uint8)
    r = SceneRenderer(cam, np.array([[0.12, 0.06, 0.18]]), [tex], (), LightingSpec(False, False, False, 1.0),
                      np.zeros(3))
    for _ in range(4):
        centre = np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.3, 0.3, 3)
        R = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
        frame = r.render(centre[None], R[None], parts=True)
        vs, us = np.nonzero(frame.parts == 0)
        assert len(us) > 50 and np.all(frame.parts[frame.depth == 0] == -1)
        np.testing.assert_allclose([us.mean(), vs.mean()], cam.project(centre), atol=1.0)
        # Depth at the centre pixel is the ellipsoid's near surface: nearer than its centre.
        u, v = np.rint(cam.project(centre)).astype(int)
        assert 0 < cam.world_to_cam(centre)[2] - frame.depth[v, u] <= 0.18 + 1e-3


@pytest.fixture(scope="module")
def ci_body_plan():
    from simbench.generation.generate import plan_sequence
    from simbench.generation.scenes import load_scene

    return plan_sequence(load_scene("ci-body"), 5)


@pytest.mark.render
def test_composited_frames_equal_full_renders(ci_body_plan):
    from simbench.generation.generate import build_renderer

    plan = ci_body_plan
    fast, full = build_renderer(plan), build_renderer(plan, composite=False)
    assert fast.composited and not full.composited
    for t in (0, 20):
        a = fast.render(plan.kin.geom_pos[t], plan.kin.geom_rot[t], parts=True)
        b = full.render(plan.kin.geom_pos[t], plan.kin.geom_rot[t], parts=True)
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.parts, b.parts)
        # The clutter really is there (a textured, edge-rich background, not a flat colour).
        assert len(np.unique(a.rgb.reshape(-1, 3), axis=0)) > 500


@pytest.mark.render
def test_direct_read_back_equals_pyrenders_blit_and_read(ci_body_plan):
    """The renderer reads its single-sample buffer directly (no blit, the SEG pass's red channel
    only); pyrender's own read-back of the same frame (blit, then read) gives the same colour,
    depth (0 where nothing was hit: the subject alone is drawn over the cached clutter) and body
    indices."""
    import pyrender

    from simbench.generation.generate import build_renderer

    plan = ci_body_plan
    r = build_renderer(plan)
    r._pose_bodies(plan.kin.geom_pos[10], plan.kin.geom_rot[10])
    off, base = r.renderer, pyrender.renderer.Renderer._read_main_framebuffer
    for flags, seg_map in ((r.flags, None), (pyrender.RenderFlags.SEG, r._seg_map)):
        ours = off.render(r.scene, flags, seg_map)
        off._platform.make_current()
        try:
            theirs = base(off._renderer, r.scene, flags | pyrender.RenderFlags.OFFSCREEN)
        finally:
            off._platform.make_uncurrent()
        if flags & pyrender.RenderFlags.SEG:
            assert ours[1] is None and ours[0].shape[2] == 1
            np.testing.assert_array_equal(ours[0][..., 0], theirs[0][..., 0])
            assert len(np.unique(ours[0])) > 10                    # background and the bodies seen
        else:
            np.testing.assert_array_equal(ours[0], theirs[0])
            np.testing.assert_array_equal(ours[1], theirs[1])
            assert ours[1].dtype == theirs[1].dtype == np.float32 and 0 < np.mean(ours[1] > 0) < 1


@pytest.mark.render
def test_visible_gt_joints_fall_on_the_rendered_subject(ci_body_plan):
    """Visible joints inside flesh project onto the subject mask; surface keypoints outside every
    ellipsoid (toe tips) project within a few pixels of it."""
    import cv2

    from simbench.generation.generate import allowed_front, build_renderer

    plan = ci_body_plan
    r = build_renderer(plan)
    cam = plan.camera
    front = allowed_front(plan.spec)
    frames = range(0, plan.qpos.shape[0], 8)
    n_visible = 0
    for t in frames:
        frame = r.render(plan.kin.geom_pos[t], plan.kin.geom_rot[t], parts=True)
        dist = cv2.distanceTransform((frame.parts < 0).astype(np.uint8), cv2.DIST_L2, 5)
        jc = cam.world_to_cam(plan.kin.joints_world[t])
        centers = cam.world_to_cam(plan.kin.geom_pos[t])
        rots = np.einsum("ij,bjk->bik", cam.R, plan.kin.geom_rot[t])
        vis = joint_visibility(frame.depth, cam.K, jc, centers, rots, plan.semi_axes, front)
        entry, exit_ = ray_ellipsoid_depths(jc / jc[:, 2:], centers, rots, plan.semi_axes)
        inside = np.any((entry <= jc[:, 2:] + 1e-3) & (exit_ >= jc[:, 2:] - 1e-3), axis=1)
        uv = np.rint(cam.project(plan.kin.joints_world[t])).astype(int)
        for (u, v), ins in zip(uv[vis], inside[vis]):
            assert dist[v, u] <= (1.0 if ins else 4.0)
        n_visible += int(vis.sum())
    assert n_visible >= 0.6 * len(frames) * len(plan.spec.keypoints)
