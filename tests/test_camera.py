"""tracker.camera against independent references: OpenCV's projectPoints, look-at geometry, and a
pyrender rendering of a small sphere at a known world point (render-marked)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracker.camera import (
    Camera, cam_to_world, intrinsics_from_fovy, look_at, opengl_pose_from_T_cam_world,
    opengl_projection_params, project_cam, validate_camera, world_to_cam,
)


def _random_camera(rng: np.random.Generator, size=(320, 240)) -> Camera:
    eye = rng.uniform([-4, -4, 0.5], [4, 4, 2.5])
    target = rng.uniform([-0.5, -0.5, 0.5], [0.5, 0.5, 1.5])
    K = intrinsics_from_fovy(np.deg2rad(rng.uniform(30, 70)), size)
    K[0, 2] += rng.uniform(-20, 20)  # off-centre principal point: catches swapped or mirrored axes
    K[1, 2] += rng.uniform(-20, 20)
    return Camera(K, look_at(eye, target), size)


def test_projection_matches_opencv_project_points():
    rng = np.random.default_rng(0)
    for _ in range(10):
        cam = _random_camera(rng)
        pts = np.array(cam.center_world) + rng.normal(0, 1, (50, 3))
        front = cam.world_to_cam(pts)[:, 2] > 0.2
        pts = pts[front]
        rvec, _ = cv2.Rodrigues(cam.R)
        ref, _ = cv2.projectPoints(pts, rvec, cam.t, cam.K, np.zeros(5))
        np.testing.assert_allclose(cam.project(pts), ref[:, 0, :], atol=1e-6)


def test_world_cam_round_trip_and_centre():
    rng = np.random.default_rng(1)
    cam = _random_camera(rng)
    p = rng.normal(0, 2, (20, 3))
    np.testing.assert_allclose(cam_to_world(cam.T_cam_world, world_to_cam(cam.T_cam_world, p)), p, atol=1e-12)
    np.testing.assert_allclose(cam.world_to_cam(cam.center_world), 0.0, atol=1e-12)


def test_look_at_geometry():
    eye, target = np.array([3.0, -1.0, 1.6]), np.array([0.0, 0.5, 1.0])
    T = look_at(eye, target)
    assert validate_camera(np.eye(3), T) is None
    R = T[:3, :3]
    np.testing.assert_allclose(-R.T @ T[:3, 3], eye, atol=1e-12)          # camera centre is the eye
    d = (target - eye) / np.linalg.norm(target - eye)
    np.testing.assert_allclose(R[2], d, atol=1e-12)                       # optical axis towards target
    K = intrinsics_from_fovy(np.deg2rad(50), (640, 480))
    np.testing.assert_allclose(project_cam(K, world_to_cam(T, target)), K[:2, 2], atol=1e-9)
    # World up appears up in the image (smaller v), and the camera x axis is horizontal (no roll).
    above = project_cam(K, world_to_cam(T, target + [0, 0, 0.3]))
    assert above[1] < K[1, 2] - 10
    assert abs(R[0, 2]) < 1e-12
    with pytest.raises(ValueError):
        look_at([0, 0, 3], [0, 0, 0])


def test_fovy_puts_the_half_angle_on_the_image_edge():
    w, h = 320, 240
    fovy = np.deg2rad(60)
    K = intrinsics_from_fovy(fovy, (w, h))
    top = project_cam(K, np.array([0.0, -np.tan(fovy / 2), 1.0]))
    # Pixel centres are integers, so the top edge of the image is at v = -0.5.
    assert top[1] == pytest.approx(-0.5)


def test_opengl_pose_looks_down_minus_z():
    T = look_at([2.0, 1.0, 1.5], [0.0, 0.0, 1.0])
    pose = opengl_pose_from_T_cam_world(T)
    fwd_world = -pose[:3, 2]      # OpenGL cameras look along their -z
    up_world = pose[:3, 1]        # and have y up
    R = T[:3, :3]
    np.testing.assert_allclose(fwd_world, R[2], atol=1e-12)
    np.testing.assert_allclose(up_world, -R[1], atol=1e-12)
    np.testing.assert_allclose(pose[:3, 3], [2.0, 1.0, 1.5], atol=1e-12)


@pytest.mark.render
def test_pyrender_sphere_lands_on_its_projected_pixel():
    import pyrender
    import trimesh

    from simbench.generation.render import offscreen_renderer

    size = (200, 150)
    rng = np.random.default_rng(3)
    for _ in range(3):
        cam = _random_camera(rng, size)
        # A point well inside the image, 2-4 m in front of the camera.
        uv = rng.uniform([40, 30], [160, 120])
        z = rng.uniform(2.0, 4.0)
        p_cam = np.array([(uv[0] - cam.K[0, 2]) * z / cam.K[0, 0], (uv[1] - cam.K[1, 2]) * z / cam.K[1, 1], z])
        p_world = cam_to_world(cam.T_cam_world, p_cam)
        scene = pyrender.Scene(bg_color=[0, 0, 0, 1])
        sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.08)
        node_pose = np.eye(4)
        node_pose[:3, 3] = p_world
        scene.add(pyrender.Mesh.from_trimesh(sphere), pose=node_pose)
        scene.add(pyrender.IntrinsicsCamera(**opengl_projection_params(cam.K), znear=0.05, zfar=20.0),
                  pose=opengl_pose_from_T_cam_world(cam.T_cam_world))
        depth = offscreen_renderer(*size).render(scene, pyrender.RenderFlags.DEPTH_ONLY)
        vs, us = np.nonzero(depth > 0)
        assert len(us) > 30
        np.testing.assert_allclose([us.mean(), vs.mean()], cam.project(p_world), atol=0.35)
