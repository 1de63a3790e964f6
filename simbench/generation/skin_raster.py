"""Which triangle of the skinned surface each pixel shows, and what lies along a joint's ray.

The skinned subject is one deforming mesh, so its part map, ground-truth flow and joint visibility
need the triangle behind each pixel, not just a body index. GL gives colour and depth; this module
finds the triangle with a small z-buffer rasteriser (compiled with numba; pixel centres at integer
coordinates as in tracker.camera, depth interpolated perspective-correctly) and then gives every
pixel of the rendered subject mask a triangle: where GL and this rasteriser disagree about
coverage at a silhouette edge (tie rules differ), the nearest covered pixel's triangle within
`_FILL_RADIUS` px is taken (its plane, extended, still holds the pixel's ray).

`ray_crossings` casts camera rays (the joints') through the mesh for the visibility rule.
"""

from __future__ import annotations

import numba
import numpy as np

_FILL_RADIUS = 3


@numba.njit(cache=True, nogil=True)
def _raster(px, py, z, faces, znear, tri, zbuf) -> None:
    h, w = tri.shape
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        if z[a] <= znear or z[b] <= znear or z[c] <= znear:
            continue
        x0, y0, x1, y1, x2, y2 = px[a], py[a], px[b], py[b], px[c], py[c]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if area == 0.0:
            continue
        xmin = max(int(np.ceil(min(x0, min(x1, x2)))), 0)
        xmax = min(int(np.floor(max(x0, max(x1, x2)))), w - 1)
        ymin = max(int(np.ceil(min(y0, min(y1, y2)))), 0)
        ymax = min(int(np.floor(max(y0, max(y1, y2)))), h - 1)
        iz0, iz1, iz2 = 1.0 / z[a], 1.0 / z[b], 1.0 / z[c]
        for y in range(ymin, ymax + 1):
            for x in range(xmin, xmax + 1):
                w0 = ((x1 - x) * (y2 - y) - (x2 - x) * (y1 - y)) / area
                w1 = ((x2 - x) * (y0 - y) - (x0 - x) * (y2 - y)) / area
                w2 = 1.0 - w0 - w1
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                d = 1.0 / (w0 * iz0 + w1 * iz1 + w2 * iz2)
                if d < zbuf[y, x]:
                    zbuf[y, x] = d
                    tri[y, x] = f


def rasterize(vertices_cam: np.ndarray, faces: np.ndarray, K: np.ndarray, image_size: tuple[int, int],
              znear: float) -> tuple[np.ndarray, np.ndarray]:
    """(triangle (H, W) int32, -1 where none; depth (H, W) float64 camera z, inf where none) of the
    mesh vertices_cam (V, 3, camera frame metres) / faces (F, 3) seen through K (3, 3)."""
    w, h = image_size
    v = np.asarray(vertices_cam, float)
    z = v[:, 2]
    safe = np.where(z > 1e-9, z, 1.0)
    px = (K[0, 0] * v[:, 0] + K[0, 1] * v[:, 1]) / safe + K[0, 2]
    py = K[1, 1] * v[:, 1] / safe + K[1, 2]
    tri = np.full((h, w), -1, np.int32)
    zbuf = np.full((h, w), np.inf)
    _raster(px, py, z, np.ascontiguousarray(faces, dtype=np.int64), float(znear), tri, zbuf)
    return tri, zbuf


@numba.njit(cache=True, nogil=True)
def _fill(tri, mask, radius, out) -> None:
    h, w = tri.shape
    for y in range(h):
        for x in range(w):
            if not mask[y, x]:
                out[y, x] = -1
                continue
            if tri[y, x] >= 0:
                out[y, x] = tri[y, x]
                continue
            best, best_d = -1, 1 << 30
            for dy in range(-radius, radius + 1):
                for dx in range(-radius, radius + 1):
                    yy, xx = y + dy, x + dx
                    if 0 <= yy < h and 0 <= xx < w and tri[yy, xx] >= 0 and dx * dx + dy * dy < best_d:
                        best, best_d = tri[yy, xx], dx * dx + dy * dy
            out[y, x] = best


def triangles_on_mask(tri: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W) int32: the rasterised triangle of every pixel of the subject `mask` (H, W bool),
    borrowed from the nearest covered pixel where the rasteriser missed it; -1 off the mask."""
    out = np.empty_like(tri)
    _fill(tri, np.ascontiguousarray(mask), _FILL_RADIUS, out)
    return out


@numba.njit(cache=True, nogil=True)
def _crossings(dirs, v, faces, depth, face) -> None:
    eps = 1e-12
    # Each vertex's ray direction (x / z, y / z): a face can hold a ray only if the ray's direction
    # lies inside the box of its vertices' directions (all vertices are in front of the camera).
    # Faces are the outer loop, so each face's box is found once for all the rays; a ray still
    # meets its faces in index order.
    nx = v[:, 0] / v[:, 2]
    ny = v[:, 1] / v[:, 2]
    count = np.zeros(dirs.shape[0], np.int64)
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        x0, x1 = min(nx[a], min(nx[b], nx[c])), max(nx[a], max(nx[b], nx[c]))
        y0, y1 = min(ny[a], min(ny[b], ny[c])), max(ny[a], max(ny[b], ny[c]))
        for j in range(dirs.shape[0]):
            dx, dy, dz = dirs[j, 0], dirs[j, 1], dirs[j, 2]
            if dx < x0 or dx > x1 or dy < y0 or dy > y1:
                continue
            e1x, e1y, e1z = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
            e2x, e2y, e2z = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
            hx, hy, hz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
            det = e1x * hx + e1y * hy + e1z * hz
            if abs(det) < eps:
                continue
            sx, sy, sz = -v[a, 0], -v[a, 1], -v[a, 2]
            u = (sx * hx + sy * hy + sz * hz) / det
            if u < 0.0 or u > 1.0:
                continue
            qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
            vv = (dx * qx + dy * qy + dz * qz) / det
            if vv < 0.0 or u + vv > 1.0:
                continue
            s = (e2x * qx + e2y * qy + e2z * qz) / det
            n = count[j]
            if s > 0.0 and n < depth.shape[1]:
                depth[j, n] = s
                face[j, n] = f
                count[j] = n + 1


def ray_crossings(dirs: np.ndarray, vertices_cam: np.ndarray, faces: np.ndarray,
                  max_crossings: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Where camera rays cross the mesh. dirs (J, 3) with z = 1 (a point at depth s is s * dir);
    vertices_cam (V, 3), every one in front of the camera (z > 0); faces (F, 3). Returns (depth (J, N), face (J, N)) sorted by depth, padded
    with inf / -1, N = max_crossings."""
    depth = np.full((len(dirs), max_crossings), np.inf)
    face = np.full((len(dirs), max_crossings), -1, np.int64)
    _crossings(np.ascontiguousarray(dirs, dtype=float), np.ascontiguousarray(vertices_cam, dtype=float),
               np.ascontiguousarray(faces, dtype=np.int64), depth, face)
    order = np.argsort(depth, axis=1)
    return np.take_along_axis(depth, order, 1), np.take_along_axis(face, order, 1)
