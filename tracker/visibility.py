"""Which surface nodes the camera sees: back-facing, occluded, occluding-contour or visible interior.

For a pose and a camera every node gets one NodeLabel:
- BACK_FACING: its outward normal points away from the camera (n . p >= 0 with p the node in the
  camera frame, the camera centre at the origin);
- OCCLUDED: front-facing, but the segment from the camera centre to the node crosses another part
  (an exact ray-ellipsoid test against every other part's occluder ellipsoid, which also catches
  nodes buried inside a neighbouring part), or the node is not in front of the camera;
- CONTOUR: visible and on the occluding contour: the normal is nearly perpendicular to the viewing
  ray (|cos| < contour_cos) or a grid neighbour on the same part is back-facing (n . v changes sign);
- VISIBLE: the remaining, interior visible nodes.
The observation likelihood matches CONTOUR nodes to edges and VISIBLE ones to flow, and charges
BACK_FACING and OCCLUDED nodes constant penalties (paper eq. 5).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numba
import numpy as np

from tracker.body_model import BodyModel
from tracker.camera import Camera
from tracker.kinematics import Pose

DEFAULT_CONTOUR_COS = 0.2
_T_EPS = 1e-9  # segment parameter margin so a node on another part's surface is not self-blocking


class NodeLabel(IntEnum):
    """Per-node visibility class; stored as int8."""

    VISIBLE = 0
    CONTOUR = 1
    BACK_FACING = 2
    OCCLUDED = 3


@numba.njit(cache=True, nogil=True)
def _visibility_kernel(pos, nrm, part, nbrs, centres, rotations, semi_axes, contour_cos, out):
    n_nodes, n_parts = pos.shape[0], centres.shape[0]
    # Per part: M maps camera-frame vectors to the unit-sphere frame of its ellipsoid; y0 is the
    # camera centre there.
    M = np.empty((n_parts, 3, 3))
    y0 = np.empty((n_parts, 3))
    # A part's bounding sphere (a hair wider than its longest semi-axis): a segment that misses it
    # misses the ellipsoid by a margin far above rounding, so the exact test is skipped there.
    r2 = np.empty(n_parts)
    for p in range(n_parts):
        r = 1.001 * max(semi_axes[p, 0], max(semi_axes[p, 1], semi_axes[p, 2]))
        r2[p] = r * r
        for i in range(3):
            for j in range(3):
                M[p, i, j] = rotations[p, j, i] / semi_axes[p, i]
        for i in range(3):
            y0[p, i] = -(M[p, i, 0] * centres[p, 0] + M[p, i, 1] * centres[p, 1] + M[p, i, 2] * centres[p, 2])
    facing = np.empty(n_nodes, dtype=np.bool_)
    for n in range(n_nodes):
        x0, x1, x2 = pos[n, 0], pos[n, 1], pos[n, 2]
        dot = nrm[n, 0] * x0 + nrm[n, 1] * x1 + nrm[n, 2] * x2
        facing[n] = dot < 0.0
        if x2 <= 0.0:
            out[n] = 3
            continue
        if not facing[n]:
            out[n] = 2
            continue
        label = 0
        xx = x0 * x0 + x1 * x1 + x2 * x2
        for p in range(n_parts):
            if p == part[n]:
                continue
            # Closest point of the segment camera -> node to the part's centre.
            c0, c1, c2 = centres[p, 0], centres[p, 1], centres[p, 2]
            s = min(max((c0 * x0 + c1 * x1 + c2 * x2) / xx, 0.0), 1.0)
            e0, e1, e2 = c0 - s * x0, c1 - s * x1, c2 - s * x2
            if e0 * e0 + e1 * e1 + e2 * e2 > r2[p]:
                continue
            d0 = M[p, 0, 0] * (x0 - centres[p, 0]) + M[p, 0, 1] * (x1 - centres[p, 1]) + M[p, 0, 2] * (x2 - centres[p, 2]) - y0[p, 0]
            d1 = M[p, 1, 0] * (x0 - centres[p, 0]) + M[p, 1, 1] * (x1 - centres[p, 1]) + M[p, 1, 2] * (x2 - centres[p, 2]) - y0[p, 1]
            d2 = M[p, 2, 0] * (x0 - centres[p, 0]) + M[p, 2, 1] * (x1 - centres[p, 1]) + M[p, 2, 2] * (x2 - centres[p, 2]) - y0[p, 2]
            a = d0 * d0 + d1 * d1 + d2 * d2
            b = y0[p, 0] * d0 + y0[p, 1] * d1 + y0[p, 2] * d2
            c = y0[p, 0] * y0[p, 0] + y0[p, 1] * y0[p, 1] + y0[p, 2] * y0[p, 2] - 1.0
            disc = b * b - a * c
            if disc <= 0.0:
                continue
            root = np.sqrt(disc)
            t0, t1 = (-b - root) / a, (-b + root) / a
            if t0 < 1.0 - _T_EPS and t1 > _T_EPS:
                label = 3
                break
        out[n] = label
    for n in range(n_nodes):
        if out[n] != 0:
            continue
        dot = nrm[n, 0] * pos[n, 0] + nrm[n, 1] * pos[n, 1] + nrm[n, 2] * pos[n, 2]
        norm = np.sqrt(pos[n, 0] ** 2 + pos[n, 1] ** 2 + pos[n, 2] ** 2)
        if -dot < contour_cos * norm:
            out[n] = 1
            continue
        for k in range(nbrs.shape[1]):
            m = nbrs[n, k]
            if m >= 0 and not facing[m]:
                out[n] = 1
                break


def visibility(positions_cam: np.ndarray, normals_cam: np.ndarray, node_part: np.ndarray, neighbours: np.ndarray,
               occluder_centres: np.ndarray, occluder_rotations: np.ndarray, occluder_semi_axes: np.ndarray,
               contour_cos: float = DEFAULT_CONTOUR_COS) -> np.ndarray:
    """(N,) int8 NodeLabel values of nodes in the camera frame (OpenCV, metres, camera at the origin).

    positions_cam, normals_cam: (N, 3) float64; node_part: (N,) int64 part of each node;
    neighbours: (N, K) int64 grid neighbours on the same part (-1: none); occluders (P parts):
    centres (P, 3), rotations (P, 3, 3) camera-from-part, semi_axes (P, 3), camera frame.
    """
    pos = np.ascontiguousarray(positions_cam, dtype=np.float64)
    out = np.empty(len(pos), dtype=np.int8)
    _visibility_kernel(pos, np.ascontiguousarray(normals_cam, dtype=np.float64),
                       np.ascontiguousarray(node_part, dtype=np.int64), np.ascontiguousarray(neighbours, dtype=np.int64),
                       np.ascontiguousarray(occluder_centres, dtype=np.float64),
                       np.ascontiguousarray(occluder_rotations, dtype=np.float64),
                       np.ascontiguousarray(occluder_semi_axes, dtype=np.float64), float(contour_cos), out)
    return out


@dataclass(frozen=True)
class NodeView:
    """A model's nodes seen by a camera. positions_cam, normals_cam: (N, 3) float64, camera frame
    (metres; unit normals); labels: (N,) int8 NodeLabel values."""

    positions_cam: np.ndarray
    normals_cam: np.ndarray
    labels: np.ndarray


def view_nodes(model: BodyModel, pose: Pose, camera: Camera, contour_cos: float = DEFAULT_CONTOUR_COS) -> NodeView:
    """Camera-frame nodes of `model` at `pose` and their visibility labels."""
    R, t = camera.R, camera.t
    pos_w, nrm_w = model.nodes_world(pose)
    centres, rotations, semi_axes = model.occluders(pose)
    pos, nrm = pos_w @ R.T + t, nrm_w @ R.T
    labels = visibility(pos, nrm, model.node_body, model.node_neighbours, centres @ R.T + t, R @ rotations,
                        semi_axes, contour_cos)
    return NodeView(pos, nrm, labels)
