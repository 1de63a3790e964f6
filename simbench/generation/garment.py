"""A loose garment over the skinned body: an offset shell of the clothed skin that sways with a lag.

The shell is the body mesh's shirt and trousers faces (simbench.generation.textures.GARMENT_OF_GROUP) pushed
out along the bind-pose normals by `loose` times each vertex's distance from its body's long axis
(so `[subject] loose_clothing` inflates the girth by about the same fraction as it inflates the
geoms subject's flesh), skinned with the body's own weights (it is a SkinMesh too, with the body's
texture coordinates). Its hems stay open at the neck, wrists and ankles, so its silhouette is not
the limbs' silhouette.

Sway: each garment vertex trails its skinned target by a first-order lag of time constant
LAG_S, its displacement from the target clipped to SWAY_M and never pushed inwards by more than
INWARD_FRACTION of its offset (so the cloth does not pass through the body). It depends on the
whole trajectory before a frame, so `sway` runs once over all frames, in order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from simbench.generation.skin_mesh import SkinMesh
from simbench.generation.textures import GARMENT_OF_GROUP
from tracker.skeleton import SkeletonSpec

LAG_S = 0.1
SWAY_M = 0.03
INWARD_FRACTION = 0.7
_CLOTH = ("shirt", "trousers")


@dataclass(frozen=True, eq=False)
class Garment:
    """The shell as a SkinMesh in the bind pose, and offsets (G,): each vertex's distance from the
    skin it was pushed out from (metres)."""

    mesh: SkinMesh
    offsets: np.ndarray


def garment_shell(spec: SkeletonSpec, body: SkinMesh, semi_axes: np.ndarray, normals: np.ndarray,
                  loose: float) -> Garment:
    """The garment of `body` (its bind-pose vertex normals (V, 3), flesh semi_axes (B, 3)) with
    girth inflation `loose` (fraction > 0)."""
    clothed = np.array([GARMENT_OF_GROUP[b.group] in _CLOTH for b in spec.bodies])
    faces = np.flatnonzero(clothed[body.face_part])
    used, local = np.unique(body.faces[faces], return_inverse=True)
    dominant = body.influences[used, 0]
    x = np.einsum("nji,nj->ni", body.bind_rot[dominant], body.vertices[used] - body.bind_pos[dominant])
    long_axis = np.argmax(semi_axes[dominant], axis=1)
    x[np.arange(len(x)), long_axis] = 0.0
    offset = loose * np.linalg.norm(x, axis=1)
    vertices = body.vertices[used] + offset[:, None] * normals[used]
    r_used, r_local = np.unique(body.render_faces[faces], return_inverse=True)
    to_garment = np.full(len(body.vertices), -1, np.int64)
    to_garment[used] = np.arange(len(used))
    mesh = SkinMesh(vertices, local.reshape(-1, 3), body.influences[used], body.weights[used],
                    body.face_part[faces], body.bind_pos, body.bind_rot, to_garment[body.render_vertex[r_used]],
                    body.render_uv[r_used], r_local.reshape(-1, 3).astype(np.uint32))
    return Garment(mesh, offset)


def sway(targets: np.ndarray, normals: np.ndarray, offsets: np.ndarray, fps: float) -> np.ndarray:
    """(T, G, 3) garment vertices over a trajectory: targets (T, G, 3) the skinned shell per frame,
    normals (T, G, 3) its unit outward normals there, offsets (G,) its rest offsets (metres)."""
    targets, normals = np.ascontiguousarray(targets, float), np.ascontiguousarray(normals, float)
    out = np.empty_like(targets)
    _sway_kernel(targets, normals, np.ascontiguousarray(offsets, float), np.exp(-1.0 / (fps * LAG_S)), out)
    return out


@numba.njit(cache=True, nogil=True)
def _sway_kernel(targets, normals, offsets, keep, out) -> None:
    """out[t] <- targets[t] + the lagging displacement d: keep times the last frame's, clipped to
    SWAY_M, then pushed back out along the normal to no more than INWARD_FRACTION of the offset."""
    out[0] = targets[0]
    for t in range(1, targets.shape[0]):
        for g in range(targets.shape[1]):
            dx = keep * (out[t - 1, g, 0] - targets[t, g, 0])
            dy = keep * (out[t - 1, g, 1] - targets[t, g, 1])
            dz = keep * (out[t - 1, g, 2] - targets[t, g, 2])
            s = min(1.0, SWAY_M / max(np.sqrt(dx * dx + dy * dy + dz * dz), 1e-12))
            dx, dy, dz = dx * s, dy * s, dz * s
            nx, ny, nz = normals[t, g, 0], normals[t, g, 1], normals[t, g, 2]
            # Summed in the order numpy's einsum used here before (x, z, then y): the same bits.
            inward = (dx * nx + dz * nz) + dy * ny
            push = max(0.0, -INWARD_FRACTION * offsets[g] - inward)
            out[t, g, 0] = targets[t, g, 0] + (dx + push * nx)
            out[t, g, 1] = targets[t, g, 1] + (dy + push * ny)
            out[t, g, 2] = targets[t, g, 2] + (dz + push * nz)
