"""Dual-quaternion skinning of a SkinMesh by the subject's flesh-geom poses of one frame.

Each body's motion from the bind pose, G_b(t) G_b(bind)^-1, becomes a unit dual quaternion; a
vertex blends its influences' dual quaternions (signs aligned with its first influence, so the
blend takes the short way round), normalises, and applies the rigid motion that results. Unlike
linear blend skinning this keeps a joint's cross-section when one side twists against the other
(no candy-wrapper collapse at a shoulder or hip rotation). The per-vertex loops are compiled
(numba): skinning and normals of ~7k vertices take under a millisecond each.
"""

from __future__ import annotations

import numba
import numpy as np

from simbench.generation.skin_mesh import SkinMesh


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) of rotation matrices R (..., 3, 3), w >= 0."""
    R = np.asarray(R, float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # The four candidate magnitudes; the largest component is computed from its own and the rest
    # from it, which is exact where the others would divide by a small number.
    cand = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    k = np.argmax(cand, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], -1)[..., 0], 1e-300)) * 2
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    s21, s02, s10 = R[..., 2, 1] + R[..., 1, 2], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 0] + R[..., 0, 1]
    q = np.stack([
        np.select([k == 0, k == 1, k == 2], [s / 4, d21 / s, d02 / s], d10 / s),
        np.select([k == 0, k == 1, k == 2], [d21 / s, s / 4, s10 / s], s02 / s),
        np.select([k == 0, k == 1, k == 2], [d02 / s, s10 / s, s / 4], s21 / s),
        np.select([k == 0, k == 1, k == 2], [d10 / s, s02 / s, s21 / s], s / 4),
    ], -1)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def body_motions(mesh: SkinMesh, geom_pos: np.ndarray, geom_rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R (B, 3, 3), t (B, 3)): each body's rigid motion from the bind pose to the pose given by
    its flesh geom's world position geom_pos (B, 3) and rotation geom_rot (B, 3, 3)."""
    R = np.einsum("bij,bkj->bik", geom_rot, mesh.bind_rot)
    t = geom_pos - np.einsum("bij,bj->bi", R, mesh.bind_pos)
    return R, t


def deform(mesh: SkinMesh, geom_pos: np.ndarray, geom_rot: np.ndarray) -> np.ndarray:
    """(V, 3) world positions of the mesh's vertices with the bodies at geom_pos / geom_rot."""
    R, t = body_motions(mesh, np.asarray(geom_pos, float), np.asarray(geom_rot, float))
    real = quat_from_matrix(R)                                            # (B, 4)
    dual = 0.5 * _qmul(np.concatenate([np.zeros((len(t), 1)), t], 1), real)
    out = np.empty_like(mesh.vertices)
    _blend_kernel(real, dual, mesh.influences, mesh.weights, mesh.vertices, out)
    return out


@numba.njit(cache=True, nogil=True)
def _blend_kernel(real, dual, influences, weights, vertices, out) -> None:
    """out[v] <- vertices[v] moved by the normalised blend of its influences' dual quaternions
    (real, dual: (B, 4) as w, x, y, z), signs aligned with the first influence."""
    for v in range(vertices.shape[0]):
        r0 = real[influences[v, 0]]
        bw = bx = by = bz = 0.0
        dw = dx = dy = dz = 0.0
        for i in range(influences.shape[1]):
            b = influences[v, i]
            r, d = real[b], dual[b]
            w = weights[v, i]
            if r[0] * r0[0] + r[1] * r0[1] + r[2] * r0[2] + r[3] * r0[3] < 0.0:   # the short way round
                w = -w
            bw += w * r[0]
            bx += w * r[1]
            by += w * r[2]
            bz += w * r[3]
            dw += w * d[0]
            dx += w * d[1]
            dy += w * d[2]
            dz += w * d[3]
        n = np.sqrt(bw * bw + bx * bx + by * by + bz * bz)
        bw, bx, by, bz, dw, dx, dy, dz = bw / n, bx / n, by / n, bz / n, dw / n, dx / n, dy / n, dz / n
        px, py, pz = vertices[v, 0], vertices[v, 1], vertices[v, 2]
        # Rotate by the real part: p + 2 v x (v x p + w p).
        cx, cy, cz = by * pz - bz * py + bw * px, bz * px - bx * pz + bw * py, bx * py - by * px + bw * pz
        rx, ry, rz = px + 2 * (by * cz - bz * cy), py + 2 * (bz * cx - bx * cz), pz + 2 * (bx * cy - by * cx)
        # Translate by 2 vec(dual * conj(real)) (the part of the dual along the real cancels).
        tx = 2 * (-dw * bx + dx * bw - dy * bz + dz * by)
        ty = 2 * (-dw * by + dx * bz + dy * bw - dz * bx)
        tz = 2 * (-dw * bz - dx * by + dy * bx + dz * bw)
        out[v, 0], out[v, 1], out[v, 2] = rx + tx, ry + ty, rz + tz


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals of a counter-clockwise triangle mesh."""
    out = np.zeros_like(vertices)
    _normals_kernel(vertices, np.ascontiguousarray(faces, dtype=np.int64), out)
    return out


@numba.njit(cache=True, nogil=True)
def _normals_kernel(v, faces, out) -> None:
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        e1x, e1y, e1z = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
        e2x, e2y, e2z = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
        nx, ny, nz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
        for k in (a, b, c):
            out[k, 0] += nx
            out[k, 1] += ny
            out[k, 2] += nz
    for k in range(out.shape[0]):
        n = np.sqrt(out[k, 0] ** 2 + out[k, 1] ** 2 + out[k, 2] ** 2)
        if n > 1e-12:
            out[k, 0] /= n
            out[k, 1] /= n
            out[k, 2] /= n
