"""Ground-truth image motion (simbench.generation.gt_flow, flow/ of a sequence folder, simbench.sequence.load_flow).

Unit tests (no GL): the flow of synthetic depth and part maps against an independent computation
through tracker.camera, the flow/ file round trip and the loader's errors, the scene key. Render
tests generate short noise-free CI sequences with depth and part maps and check the generator's
flow against the rendered frames (warping), the rendered depth of the next frame, surface points
moved with MuJoCo from gt.npz's qpos, the projected joints, and a static background.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from simbench.generation.gt_flow import part_motion, pixel_rays, true_flow
from simbench.generation.scenes import load_scene
from simbench.sequence import FLOW_DIR, _write_flow, flow_name, load_flow
from tracker.camera import cam_to_world, intrinsics_from_fovy, look_at, project_cam, world_to_cam
from tracker.errors import InputError


def _random_rotation(rng: np.random.Generator, angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _synthetic(rng):
    """A 64x48 camera looking at a wall 3 m away, two 'parts' in front of it, and their poses."""
    size = (64, 48)
    K = intrinsics_from_fovy(np.radians(50), size)
    T0 = look_at(np.array([3.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]))
    depth = np.full((48, 64), 3.0, np.float32) + rng.uniform(0, 0.2, (48, 64)).astype(np.float32)
    parts = np.full((48, 64), -1, np.int16)
    parts[10:30, 5:25], parts[20:40, 30:60] = 0, 1
    depth[parts >= 0] = rng.uniform(2.0, 2.4, int((parts >= 0).sum()))
    depth[:3, :] = 0.0                                   # rays that hit nothing
    pos0, pos1 = rng.normal(0, 0.3, (2, 3)) + [0, 0, 1], rng.normal(0, 0.3, (2, 3)) + [0, 0, 1]
    rot0 = np.stack([_random_rotation(rng, 1.0) for _ in range(2)])
    rot1 = np.stack([_random_rotation(rng, 0.1) @ r for r in rot0])
    return size, K, T0, depth, parts, (pos0, rot0, pos1, rot1)


def _reference_flow(K, T0, T1, depth, parts, poses) -> np.ndarray:
    """Pixel by pixel through tracker.camera: back-project, to the part's frame, move, project."""
    pos0, rot0, pos1, rot1 = poses
    h, w = depth.shape
    out = np.zeros((h, w, 2))
    for y in range(h):
        for x in range(w):
            ray = np.linalg.solve(K, [x, y, 1.0])
            ray /= ray[2]
            b, z = parts[y, x], float(depth[y, x])
            if b < 0 and z == 0:
                d = ray @ T0[:3, :3]                        # world direction of a point at infinity
                q = d @ T1[:3, :3].T
            else:
                p = cam_to_world(T0, ray * z)
                if b >= 0:
                    p = pos1[b] + rot1[b] @ (rot0[b].T @ (p - pos0[b]))
                q = world_to_cam(T1, p)
            out[y, x] = project_cam(K, q) - (x, y)
    return out


def test_true_flow_equals_an_independent_computation_through_the_camera_module():
    rng = np.random.default_rng(3)
    size, K, T0, depth, parts, poses = _synthetic(rng)
    flow = true_flow(depth, parts, K, T0, T0, *poses)
    assert flow.dtype == np.float32 and flow.shape == (48, 64, 2)
    ref = _reference_flow(K, T0, T0, depth, parts, poses)
    np.testing.assert_allclose(flow, ref, atol=1e-3)
    assert np.all(flow[parts < 0] == 0)                   # a static camera: the background does not move
    assert np.abs(flow[parts >= 0]).max() > 1.0
    # A moving camera moves the static background (hit points rigidly, the void by its rotation).
    T1 = look_at(np.array([3.0, 0.2, 1.05]), np.array([0.0, 0.1, 1.0]))
    moved = true_flow(depth, parts, K, T0, T1, *poses, rays=pixel_rays(K, size))
    np.testing.assert_allclose(moved, _reference_flow(K, T0, T1, depth, parts, poses), atol=1e-3)
    assert np.abs(moved[parts < 0]).min() > 0


def test_part_motion_is_the_identity_for_unmoved_parts_and_camera():
    rng = np.random.default_rng(0)
    _, _, T0, _, _, (pos0, rot0, _, _) = _synthetic(rng)
    np.testing.assert_allclose(part_motion(T0, T0, pos0, rot0, pos0, rot0), np.broadcast_to(np.eye(4), (2, 4, 4)),
                               atol=1e-12)


def _sequence_stub(tmp_path, num_frames=3, size=(8, 6)):
    (tmp_path / FLOW_DIR).mkdir()
    (tmp_path / "meta.json").write_text(json.dumps({"schema_version": 1, "num_frames": num_frames,
                                                    "image_size": list(size)}))
    return tmp_path


def test_flow_files_round_trip_exactly(tmp_path):
    root = _sequence_stub(tmp_path)
    flow = np.zeros((6, 8, 2), np.float32)
    flow[2:4, 3:7] = np.random.default_rng(1).normal(size=(2, 4, 2))
    flow[5, 0, 1] = np.nan
    _write_flow(root / FLOW_DIR / flow_name(1), flow)
    _write_flow(root / FLOW_DIR / flow_name(2), np.zeros((6, 8, 2), np.float32))
    np.testing.assert_array_equal(load_flow(root, 1), flow)
    np.testing.assert_array_equal(load_flow(root, 2), np.zeros((6, 8, 2), np.float32))
    with np.load(root / FLOW_DIR / flow_name(1), allow_pickle=False) as z:
        assert sorted(z.files) == ["flow", "image_size", "origin", "schema_version"]
        assert z["flow"].shape == (4, 7, 2) and z["origin"].tolist() == [0, 2]   # the box of the nonzero vectors


def test_flow_loader_rejects_bad_requests_and_files(tmp_path):
    root = _sequence_stub(tmp_path)
    for t in (0, 3, -1, 1.0):
        with pytest.raises(InputError, match=r"flow: t: a frame 1\.\.2"):
            load_flow(root, t)
    with pytest.raises(InputError, match=r"000001\.npz: file: must exist .*\[outputs\] flow"):
        load_flow(root, 1)
    path = root / FLOW_DIR / flow_name(1)
    path.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="000001.npz: file: a complete NPZ archive"):
        load_flow(root, 1)
    np.savez(path, schema_version=np.array(1), image_size=np.array([8, 6]), origin=np.array([0, 0]),
             flow=np.array([None, 1], dtype=object))
    with pytest.raises(InputError, match="000001.npz: file: a complete NPZ archive without pickled objects"):
        load_flow(root, 1)
    np.savez(path, schema_version=np.array(7))
    with pytest.raises(InputError, match="000001.npz: schema_version: 1, got"):
        load_flow(root, 1)
    np.savez(path, schema_version=np.array(1), image_size=np.array([8, 6]), origin=np.array([0, 0]))
    with pytest.raises(InputError, match="000001.npz: flow: required array is missing"):
        load_flow(root, 1)
    np.savez(path, schema_version=np.array(1), image_size=np.array([16, 12]), origin=np.array([0, 0]),
             flow=np.zeros((6, 8, 2), np.float32))
    with pytest.raises(InputError, match=r"image_size: meta.json's image_size \[8, 6\]"):
        load_flow(root, 1)
    np.savez(path, schema_version=np.array(1), image_size=np.array([8, 6]), origin=np.array([0, 0]),
             flow=np.zeros((6, 8, 2), np.float64))
    with pytest.raises(InputError, match="flow: a float32 array"):
        load_flow(root, 1)
    np.savez(path, schema_version=np.array(1), image_size=np.array([8, 6]), origin=np.array([4, 0]),
             flow=np.zeros((6, 8, 2), np.float32))
    with pytest.raises(InputError, match="origin: an integer"):
        load_flow(root, 1)


def test_flow_output_is_on_by_default_and_can_be_turned_off(tmp_path):
    from simbench.generation.scenes import scene_path

    for name in ("ci-arm", "ci-body", "arm-clutter", "body-pivot-clutter", "body-complex-dark"):
        assert load_scene(name).outputs.flow
    off = tmp_path / "off.toml"
    off.write_text(scene_path("ci-arm").read_text() + "flow = false\n")    # ci-arm ends with [outputs]
    assert not load_scene(off).outputs.flow
    bad = tmp_path / "bad.toml"
    bad.write_text(scene_path("ci-arm").read_text() + "flow = 1\n")
    with pytest.raises(InputError, match="outputs.flow"):
        load_scene(bad)


# --- on generated sequences (GL) ----------------------------------------------------------------

FRAMES = 16


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    """ci-arm and ci-body (seed 1), first 16 frames, with depth and part maps, no noise or blur."""
    from simbench.generation.generate import generate

    root = tmp_path_factory.mktemp("gtflow")
    out = {}
    for name in ("ci-arm", "ci-body"):
        scene = load_scene(name)
        scene = dataclasses.replace(
            scene, sequence=dataclasses.replace(scene.sequence, duration_s=FRAMES / scene.sequence.fps),
            outputs=dataclasses.replace(scene.outputs, depth=True, parts=True),
            noise=dataclasses.replace(scene.noise, sigma=0.0, motion_blur=0.0))
        out[name] = generate(scene, root / name, seed=1, progress=False)
    return out


class _Truth:
    """A generated sequence's frames, maps and ground truth, with the subject's flesh poses from
    MuJoCo at gt.npz's qpos (independent of the generator's stored kinematics)."""

    def __init__(self, seq_dir):
        import cv2
        import mujoco

        from simbench.generation.bodies import load_model
        from simbench.sequence import load_ground_truth
        from tracker.sequence_input import load_sequence_input
        from tracker.skeleton import skeleton

        self.dir, self.cv2 = seq_dir, cv2
        self.seq, self.gt = load_sequence_input(seq_dir), load_ground_truth(seq_dir)
        self.cam = self.seq.camera
        self.spec = skeleton(self.seq.body_model)
        self.model = load_model(self.spec, self.gt.proportions())
        self.data = mujoco.MjData(self.model)
        self.geoms = [self.model.geom(f"{b.name}_flesh").id for b in self.spec.bodies]
        self.semi_axes = self.model.geom_size[self.geoms]
        self._mujoco = mujoco

    def map(self, kind, t):
        img = self.cv2.imread(str(self.dir / kind / f"{t:06d}.png"), self.cv2.IMREAD_UNCHANGED)
        return img.astype(int) - 1 if kind == "parts" else img.astype(np.float32) / 1000.0

    def flesh_world(self, t):
        """(B, 3) positions and (B, 3, 3) rotations of the flesh geoms at frame t (world)."""
        self.data.qpos[:] = self.gt.qpos[t]
        self._mujoco.mj_kinematics(self.model, self.data)
        return self.data.geom_xpos[self.geoms].copy(), self.data.geom_xmat[self.geoms].reshape(-1, 3, 3).copy()

    def flesh_cam(self, t):
        pos, rot = self.flesh_world(t)
        return self.cam.world_to_cam(pos), np.einsum("ij,bjk->bik", self.cam.R, rot)


def _interior_destinations(truth, t, flow, erode_px=2):
    """(H, W) bool: subject pixels of frame t-1 whose destination in frame t shows the same part with
    every pixel within `erode_px` of it (visible, not occluded, away from part boundaries)."""
    cv2 = truth.cv2
    p0, p1 = truth.map("parts", t - 1), truth.map("parts", t)
    h, w = p0.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mx, my = xs + flow[..., 0], ys + flow[..., 1]
    ok = np.zeros((h, w), bool)
    kernel = np.ones((2 * erode_px + 1, 2 * erode_px + 1), np.uint8)
    for part in np.unique(p0[p0 >= 0]):
        inner = cv2.erode((p1 == part).astype(np.uint8), kernel).astype(np.float32)
        ok |= (p0 == part) & (cv2.remap(inner, mx, my, cv2.INTER_NEAREST, borderValue=0) > 0)
    return ok, mx, my


@pytest.mark.render
@pytest.mark.parametrize("name", ["ci-arm", "ci-body"])
def test_warping_by_the_flow_reproduces_the_next_frame(sequences, name):
    """Frame t sampled at x + flow(x) reproduces frame t-1 at x on the visible, non-occluded, moving
    subject pixels, and frame t's rendered depth there is the moved point's depth.

    Tolerances. Geometry: the moved point's camera depth equals frame t's rendered depth to the
    depth PNG's 1 mm quantisation (median < 1 mm, against several mm for the flow scaled by 0.8 or
    1.2). Appearance can only match approximately, whatever the flow: the lights stay fixed while
    a limb turns, so shading (and, on ci-body's fine plaid at 320x240, aliasing) does not move
    with the surface, and bilinear resampling of a textured 8-bit image adds its own error. So the
    warp is compared with alternatives: on ci-arm (stripes) the true flow's mean absolute error is
    below 0.3 of the unwarped frame's and below that of the flow scaled by 0.8 or 1.2; on ci-body,
    where the pivoting torso's shading stays with the camera (the appearance there moves at about
    0.8 of the surface's speed, measured), below 0.75 of the unwarped frame's.
    """
    truth = _Truth(sequences[name])
    cv2 = truth.cv2
    err = {s: [] for s in (0.0, 0.8, 1.0, 1.2)}
    dz = {s: [] for s in (0.8, 1.0, 1.2)}
    for t in range(2, FRAMES):
        flow = load_flow(truth.dir, t)
        ok, _, _ = _interior_destinations(truth, t, flow)
        moving = ok & (np.linalg.norm(flow, axis=2) > 0.5)
        if moving.sum() < 20:
            continue
        prev = truth.seq.frame(t - 1).astype(np.float32)
        cur = truth.seq.frame(t).astype(np.float32)
        d0, d1 = truth.map("depth", t - 1), truth.map("depth", t)
        p0 = truth.map("parts", t - 1)
        # The moved points' depth at t, from MuJoCo's flesh poses at gt.npz's qpos.
        ys, xs = np.nonzero(moving)
        (c0, r0), (c1, r1) = truth.flesh_cam(t - 1), truth.flesh_cam(t)
        ray = np.linalg.solve(truth.cam.K, np.stack([xs, ys, np.ones_like(xs)]).astype(float)).T
        p = ray / ray[:, 2:3] * d0[ys, xs, None]
        b = p0[ys, xs]
        q = np.einsum("nij,nj->ni", r1[b], np.einsum("nji,nj->ni", r0[b], p - c0[b])) + c1[b]
        h, w = d0.shape
        gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        for s in err:
            mx, my = gx + s * flow[..., 0], gy + s * flow[..., 1]
            warped = cv2.remap(cur, mx, my, cv2.INTER_LINEAR)
            err[s].append(np.abs(warped - prev).mean(axis=2)[moving])
            if s in dz:
                dz[s].append(cv2.remap(d1, mx, my, cv2.INTER_LINEAR)[moving] - q[:, 2])
    err = {s: np.concatenate(v) for s, v in err.items()}
    dz = {s: np.abs(np.concatenate(v)) for s, v in dz.items()}
    assert err[1.0].size > 1000
    assert np.median(dz[1.0]) < 1e-3 and np.median(dz[1.0]) < 0.5 * min(np.median(dz[0.8]), np.median(dz[1.2]))
    mean = {s: float(v.mean()) for s, v in err.items()}
    if name == "ci-arm":
        assert mean[1.0] < 0.3 * mean[0.0], mean
        assert mean[1.0] < min(mean[0.8], mean[1.2]), mean
    else:
        assert mean[1.0] < 0.75 * mean[0.0], mean


@pytest.mark.render
@pytest.mark.parametrize("name", ["ci-arm", "ci-body"])
def test_flow_at_the_joints_is_their_surface_motion(sequences, name):
    """At each visible joint, the point of its own body's flesh seen along the joint's pixel ray
    (an ellipsoid intersection, moved with MuJoCo's flesh pose at gt.npz's qpos[t]) projects to
    where the flow, sampled there, sends it: median error < 0.03 px, each < 0.1 px + 1.5 % of the
    motion. (The flesh meshes are tessellated ellipsoids whose facets lie up to a few tenths of a
    millimetre inside the analytic surface, more along oblique rays, so the two points differ by
    that much and, on a fast-turning hand, move differently by about a percent of the motion;
    rays grazing the surface, at a cosine below 0.3, are left out: along them the gap grows.)
    The joint centre itself lies inside the flesh, so its projected motion (gt.npz joints_2d)
    agrees with the flow at its pixel only approximately: the median difference on moving joints
    is below half their median motion, and below 1.5 px."""
    from simbench.generation.render import ray_ellipsoid_depths

    truth = _Truth(sequences[name])
    gt, K = truth.gt, truth.cam.K
    names = [b.name for b in truth.spec.bodies]
    own = np.array([names.index(k.body) for k in truth.spec.keypoints])
    surface_err, surface_motion, joint_err, joint_motion = [], [], [], []
    for t in range(1, FRAMES):
        flow = load_flow(truth.dir, t)
        p0 = truth.map("parts", t - 1)
        (c0, r0), (c1, r1) = truth.flesh_cam(t - 1), truth.flesh_cam(t)
        jc = gt.joints_cam[t - 1]
        dirs = jc / jc[:, 2:3]
        entry, _ = ray_ellipsoid_depths(dirs, c0, r0, truth.semi_axes)
        for j in np.flatnonzero(gt.visible[t - 1]):
            b = own[j]
            uv = gt.joints_2d[t - 1, j]
            x0, y0 = int(np.floor(uv[0])), int(np.floor(uv[1]))
            if not np.isfinite(entry[j, b]) or not np.all(p0[y0:y0 + 2, x0:x0 + 2] == b):
                continue
            ax, ay = uv[0] - x0, uv[1] - y0
            f = ((1 - ay) * ((1 - ax) * flow[y0, x0] + ax * flow[y0, x0 + 1])
                 + ay * ((1 - ax) * flow[y0 + 1, x0] + ax * flow[y0 + 1, x0 + 1]))
            p = dirs[j] * entry[j, b]
            local = r0[b].T @ (p - c0[b])
            normal = r0[b] @ (local / truth.semi_axes[b] ** 2)
            if abs(normal @ p) < 0.3 * np.linalg.norm(normal) * np.linalg.norm(p):
                continue        # a grazing ray: there the mesh's depth departs from the ellipsoid's
            q = r1[b] @ local + c1[b]
            motion = project_cam(K, q) - project_cam(K, p)
            surface_err.append(np.linalg.norm(motion - f))
            surface_motion.append(np.linalg.norm(motion))
            m = gt.joints_2d[t, j] - gt.joints_2d[t - 1, j]
            joint_err.append(np.linalg.norm(f - m))
            joint_motion.append(np.linalg.norm(m))
    surface_err, surface_motion, joint_err, joint_motion = map(
        np.array, (surface_err, surface_motion, joint_err, joint_motion))
    assert surface_err.size >= 30
    assert np.all(surface_err < 0.1 + 0.015 * surface_motion), np.max(surface_err - 0.015 * surface_motion)
    assert np.median(surface_err) < 0.03
    moving = joint_motion > 0.5
    assert moving.sum() >= 10
    assert np.median(joint_err[moving]) < min(0.5 * np.median(joint_motion[moving]), 1.5)


@pytest.mark.render
@pytest.mark.parametrize("name", ["ci-arm", "ci-body"])
def test_flow_files_cover_frames_1_on_and_the_static_background_does_not_move(sequences, name):
    truth = _Truth(sequences[name])
    names = sorted(p.name for p in (truth.dir / FLOW_DIR).iterdir())
    assert names == [flow_name(t) for t in range(1, FRAMES)]
    for t in range(1, FRAMES):
        flow = load_flow(truth.dir, t)
        assert flow.shape == (240, 320, 2) and np.all(np.isfinite(flow))
        assert np.all(flow[truth.map("parts", t - 1) < 0] == 0)
    assert np.abs(load_flow(truth.dir, FRAMES - 1)).max() > 1.0
