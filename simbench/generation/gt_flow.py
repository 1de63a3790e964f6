"""Ground-truth image motion: the true forward flow of every pixel of frame t-1 to frame t.

The renderer gives, per pixel of frame t-1, the metric depth (camera z) and which body part it
shows (the part map). A subject pixel is back-projected with the camera to the 3D surface point it
shows, expressed in its part's local (flesh-geom) frame at t-1, moved rigidly with that part's
pose at t (each part's mesh is rigid and posed by exactly that transform) and projected again:
flow = projection at t - pixel at t-1. Every other pixel shows the static world (clutter, floor,
backdrop) or nothing: it moves only if the camera does, then by the same back-projection with the
camera pose of t (rays that hit nothing are points at infinity and move by the camera's rotation
alone). The scenes' cameras and props never move, so background flow is exactly 0.

A skinned subject (simbench.generation.skin_mesh) deforms instead of moving rigidly: `skinned_flow` takes the
mesh face each pixel shows and carries the pixel's surface point with its face's vertices.

What the flow does not say: whether the point is still visible at t (it may move behind another
part or out of the image). Compare the moved point's depth with frame t's depth map for that.

Conventions (tracker.camera): pixel (0, 0) is the centre of the top-left pixel, x right, y down;
flow[y, x] = (dx, dy) in pixels, so pixel (x, y) of frame t-1 is at (x + dx, y + dy) in frame t.
The per-pixel loop is one compiled kernel (about 1 ms per 640x480 frame) that inlines
tracker.camera's pinhole projection (K upper triangular, as validate_camera requires);
tests/test_gt_flow.py checks it against tracker.camera's conversions pixel by pixel.
"""

from __future__ import annotations

import numba
import numpy as np


def _rigid(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def pixel_rays(K: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) camera-frame rays through the pixel centres, scaled to z = 1 (ray * depth is the point)."""
    w, h = image_size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    rays = pix @ np.linalg.inv(K).T
    return np.ascontiguousarray(rays / rays[..., 2:3])


def part_motion(T_cam_world_prev: np.ndarray, T_cam_world_next: np.ndarray, part_pos_prev: np.ndarray,
                part_rot_prev: np.ndarray, part_pos_next: np.ndarray, part_rot_next: np.ndarray) -> np.ndarray:
    """(B, 4, 4) rigid motions taking a camera-frame point of part b at t-1 to the camera frame at t.

    part_pos_*: (B, 3) world positions (metres) and part_rot_*: (B, 3, 3) world rotations (columns:
    the part's axes) of each part's frame at t-1 and t; T_cam_world_*: (4, 4) world->camera.
    M_b = T_cam_world_next . G_b(t) . G_b(t-1)^-1 . T_cam_world_prev^-1.
    """
    cam_prev_inv = np.linalg.inv(T_cam_world_prev)
    out = np.empty((len(part_pos_prev), 4, 4))
    for b in range(len(part_pos_prev)):
        g_prev = _rigid(part_rot_prev[b], part_pos_prev[b])
        g_next = _rigid(part_rot_next[b], part_pos_next[b])
        out[b] = T_cam_world_next @ g_next @ np.linalg.inv(g_prev) @ cam_prev_inv
    return out


def true_flow(depth: np.ndarray, parts: np.ndarray, K: np.ndarray, T_cam_world_prev: np.ndarray,
              T_cam_world_next: np.ndarray, part_pos_prev: np.ndarray, part_rot_prev: np.ndarray,
              part_pos_next: np.ndarray, part_rot_next: np.ndarray, rays: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 2) float32 true forward flow (pixels) of frame t-1's pixels to frame t.

    depth: (H, W) metres, camera z at t-1, 0 where nothing was hit; parts: (H, W) int part index at
    t-1 (-1 = not the subject); K: (3, 3); T_cam_world_*: (4, 4) the camera at t-1 and t; part
    poses (world) at t-1 and t as in part_motion. rays: pixel_rays(K, (W, H)), when the caller
    has it (it depends only on the camera). NaN where a moved point ends behind the camera.
    """
    h, w = depth.shape
    if rays is None:
        rays = pixel_rays(K, (w, h))
    M = part_motion(T_cam_world_prev, T_cam_world_next, part_pos_prev, part_rot_prev, part_pos_next, part_rot_next)
    moving_camera = not np.array_equal(T_cam_world_prev, T_cam_world_next)
    cam = T_cam_world_next @ np.linalg.inv(T_cam_world_prev)
    flow = np.empty((h, w, 2), np.float32)
    _flow_kernel(np.ascontiguousarray(depth, dtype=np.float32), np.ascontiguousarray(parts, dtype=np.int16),
                 np.ascontiguousarray(rays, dtype=np.float64), np.ascontiguousarray(M[:, :3, :]),
                 np.ascontiguousarray(cam[:3, :]), moving_camera, np.ascontiguousarray(K, dtype=np.float64), flow)
    return flow


@numba.njit(cache=True, nogil=True)
def _flow_kernel(depth, parts, rays, M, cam, moving_camera, K, out) -> None:
    """out[y, x] <- flow of pixel (x, y): the point rays[y, x] * depth[y, x] moved by M[parts[y, x]]
    (3, 4) for subject pixels, by cam (3, 4) otherwise when moving_camera (rotation only where
    depth is 0: a point at infinity), else 0; projected with K (3, 3)."""
    h, w = depth.shape
    nan = np.float32(np.nan)
    for y in range(h):
        for x in range(w):
            b = parts[y, x]
            if b < 0 and not moving_camera:
                out[y, x, 0] = 0.0
                out[y, x, 1] = 0.0
                continue
            z = np.float64(depth[y, x])
            rx, ry, rz = rays[y, x, 0], rays[y, x, 1], rays[y, x, 2]
            T = M[b] if b >= 0 else cam
            if b < 0 and z <= 0.0:
                px, py, pz, s = rx, ry, rz, 0.0       # a point at infinity: no translation
            else:
                px, py, pz, s = rx * z, ry * z, rz * z, 1.0
            qx = T[0, 0] * px + T[0, 1] * py + T[0, 2] * pz + s * T[0, 3]
            qy = T[1, 0] * px + T[1, 1] * py + T[1, 2] * pz + s * T[1, 3]
            qz = T[2, 0] * px + T[2, 1] * py + T[2, 2] * pz + s * T[2, 3]
            if qz <= 1e-9:
                out[y, x, 0] = nan
                out[y, x, 1] = nan
                continue
            u = (K[0, 0] * qx + K[0, 1] * qy + K[0, 2] * qz) / qz
            v = (K[1, 1] * qy + K[1, 2] * qz) / qz
            out[y, x, 0] = u - x
            out[y, x, 1] = v - y


def skinned_flow(triangles: np.ndarray, K: np.ndarray, vertices_cam_prev: np.ndarray, vertices_cam_next: np.ndarray,
                 faces: np.ndarray, rays: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 2) float32 true forward flow of a skinned subject (static camera and world).

    triangles: (H, W) the mesh face each pixel of frame t-1 shows (-1 = not the subject;
    simbench.generation.skin_raster); vertices_cam_*: (V, 3) the mesh's camera-frame vertices at t-1 and t;
    faces (F, 3). A subject pixel's ray meets its face's plane at barycentric coordinates (a, b, c)
    of the face at t-1; skinning moves each vertex on its own, and a point of a face moves with the
    same barycentric combination of its vertices' motions, so the point at t is a A' + b B' + c C'.
    That is exact for the piecewise-linear surface the renderer draws. Background pixels: 0.
    """
    h, w = triangles.shape
    if rays is None:
        rays = pixel_rays(K, (w, h))
    flow = np.empty((h, w, 2), np.float32)
    _skinned_flow_kernel(np.ascontiguousarray(triangles, dtype=np.int32), np.ascontiguousarray(rays, dtype=np.float64),
                         np.ascontiguousarray(vertices_cam_prev, dtype=np.float64),
                         np.ascontiguousarray(vertices_cam_next, dtype=np.float64),
                         np.ascontiguousarray(faces, dtype=np.int64), np.ascontiguousarray(K, dtype=np.float64), flow)
    return flow


@numba.njit(cache=True, nogil=True)
def _skinned_flow_kernel(tri, rays, v0, v1, faces, K, out) -> None:
    """out[y, x] <- flow of pixel (x, y): its ray's point on face tri[y, x] of v0, carried to v1 by
    its barycentric coordinates and projected with K; 0 off the subject, NaN behind the camera."""
    h, w = tri.shape
    nan = np.float32(np.nan)
    for y in range(h):
        for x in range(w):
            f = tri[y, x]
            if f < 0:
                out[y, x, 0] = 0.0
                out[y, x, 1] = 0.0
                continue
            a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
            dx, dy, dz = rays[y, x, 0], rays[y, x, 1], rays[y, x, 2]
            e1x, e1y, e1z = v0[b, 0] - v0[a, 0], v0[b, 1] - v0[a, 1], v0[b, 2] - v0[a, 2]
            e2x, e2y, e2z = v0[c, 0] - v0[a, 0], v0[c, 1] - v0[a, 1], v0[c, 2] - v0[a, 2]
            hx, hy, hz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
            det = e1x * hx + e1y * hy + e1z * hz
            if abs(det) < 1e-15:                      # a ray in the face's plane: take the first vertex
                u, vv = 0.0, 0.0
            else:
                sx, sy, sz = -v0[a, 0], -v0[a, 1], -v0[a, 2]
                u = (sx * hx + sy * hy + sz * hz) / det
                qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
                vv = (dx * qx + dy * qy + dz * qz) / det
            wa = 1.0 - u - vv
            px = wa * v1[a, 0] + u * v1[b, 0] + vv * v1[c, 0]
            py = wa * v1[a, 1] + u * v1[b, 1] + vv * v1[c, 1]
            pz = wa * v1[a, 2] + u * v1[b, 2] + vv * v1[c, 2]
            if pz <= 1e-9:
                out[y, x, 0] = nan
                out[y, x, 1] = nan
                continue
            out[y, x, 0] = (K[0, 0] * px + K[0, 1] * py + K[0, 2] * pz) / pz - x
            out[y, x, 1] = (K[1, 1] * py + K[1, 2] * pz) / pz - y
