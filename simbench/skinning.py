"""Dual-quaternion skinning of a SkinMesh by the subject's flesh-geom poses of one frame.

Each body's motion from the bind pose, G_b(t) G_b(bind)^-1, becomes a unit dual quaternion; a
vertex blends its influences' dual quaternions (signs aligned with its first influence, so the
blend takes the short way round), normalises, and applies the rigid motion that results. Unlike
linear blend skinning this keeps a joint's cross-section when one side twists against the other
(no candy-wrapper collapse at a shoulder or hip rotation). Pure numpy functions.
"""

from __future__ import annotations

import numpy as np

from simbench.skin_mesh import SkinMesh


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
    qr, qd = real[mesh.influences], dual[mesh.influences]                 # (V, I, 4)
    sign = np.where(np.sum(qr * qr[:, :1], axis=-1) < 0, -1.0, 1.0)       # the short way round
    w = mesh.weights * sign
    br = np.einsum("vi,vij->vj", w, qr)
    bd = np.einsum("vi,vij->vj", w, qd)
    n = np.linalg.norm(br, axis=1, keepdims=True)
    br, bd = br / n, bd / n
    # Rigid motion of the normalised dual quaternion (br, bd): rotate by br, translate by
    # 2 * vec(bd * conj(br)) (the part of bd along br cancels in that product).
    w0, v = br[:, :1], br[:, 1:]
    p = mesh.vertices
    rotated = p + 2 * np.cross(v, np.cross(v, p) + w0 * p)
    conj = br * np.array([1.0, -1.0, -1.0, -1.0])
    trans = 2 * _qmul(bd, conj)[:, 1:]
    return rotated + trans


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals of a counter-clockwise triangle mesh."""
    fn = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    n = np.zeros_like(vertices)
    for c in range(3):
        for k in range(3):
            n[:, k] += np.bincount(faces[:, c], weights=fn[:, k], minlength=len(vertices))
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
