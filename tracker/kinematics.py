"""Forward kinematics of a skeleton with analytic Jacobians (MuJoCo's semantics, our own code).

A `KinematicTree` is the static, metric structure of one subject: body parents and offsets, and
each DOF's body, local axis and kind. `forward_kinematics(tree, q)` gives a `Pose`: every body's
world frame and every DOF's world axis and anchor. From a Pose, the position Jacobian of any point
fixed in a body is one line per DOF: `axis` for a slide, `axis x (p - anchor)` for a hinge, zero
where the DOF is not an ancestor of the body. These arrays are what the fused per-node kernels take.

MuJoCo semantics, exactly: a body frame is its parent's frame followed by the body's offset (no
offset rotation); then the body's joints apply left to right in the current body frame: a slide
translates along its current world axis, a hinge rotates about its axis through the current body
origin (joint pos is 0). A DOF's anchor is the body origin just before that DOF applies (MuJoCo's
`xanchor`).

Internal proportions x_i = (stature, one length scale per segment group): every offset is
(fraction of stature) * stature * (scale of the group it belongs to), so body frames are linear in
each x_i for fixed rotations; `proportion_jacobian` gives d(point)/d(x_i) analytically.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from tracker.skeleton import SEGMENT_GROUPS, Proportions, SkeletonSpec

PROPORTION_NAMES: tuple[str, ...] = ("stature",) + tuple(f"length_{g}" for g in SEGMENT_GROUPS)
"""Names of the internal-proportion vector x_i, in order: stature (m), then group scales (1 = standard)."""


@dataclass(frozen=True)
class KinematicTree:
    """Static kinematic structure of one subject (metres, radians). B bodies, D DOFs, G groups.

    body_parent: (B,) int64, parent body index, -1 for the root; bodies are in topological order.
    body_offset: (B, 3) float64, metres, offset of the body origin in its parent's frame (the
        root's offset is in the world frame).
    body_offset_unit: (B, 3) float64, the same offset in fractions of stature (skeleton units).
    body_offset_group: (B,) int64, index into SEGMENT_GROUPS of the group scaling the offset (the
        parent's group), -1 for the root (scaled by stature only).
    body_group: (B,) int64, index into SEGMENT_GROUPS of each body's own group.
    body_ancestor: (B, B) bool, [b, c] true when body c is b or an ancestor of b.
    dof_body: (D,) int64, body moved by each DOF; DOFs are grouped by body in body order.
    body_dof_start: (B + 1,) int64, DOFs of body b are body_dof_start[b]:body_dof_start[b + 1].
    dof_axis_local: (D, 3) float64, unit axis in the body frame.
    is_hinge: (D,) bool, True for hinges (radians), False for slides (metres).
    ancestor: (B, D) bool, [b, d] true when DOF d moves body b.
    stature: metres; group_scale: (G,) float64, the subject's length scale per group.
    """

    body_names: tuple[str, ...]
    dof_names: tuple[str, ...]
    body_parent: np.ndarray
    body_offset: np.ndarray
    body_offset_unit: np.ndarray
    body_offset_group: np.ndarray
    body_group: np.ndarray
    body_ancestor: np.ndarray
    dof_body: np.ndarray
    body_dof_start: np.ndarray
    dof_axis_local: np.ndarray
    is_hinge: np.ndarray
    ancestor: np.ndarray
    stature: float
    group_scale: np.ndarray

    @property
    def nbody(self) -> int:
        return len(self.body_names)

    @property
    def ndof(self) -> int:
        return len(self.dof_names)

    def proportion_vector(self) -> np.ndarray:
        """x_i (1 + G,): stature (m), then per-group length scales, in PROPORTION_NAMES order."""
        return np.concatenate([[self.stature], self.group_scale])


@dataclass(frozen=True)
class Pose:
    """Forward kinematics of one joint vector. Frames: world (MuJoCo, z up), metres.

    q: (D,) float64, the joint vector (MuJoCo qpos order: metres for slides, radians for hinges).
    rotations: (B, 3, 3) float64, world-from-body rotation of each body (MuJoCo xmat).
    origins: (B, 3) float64, metres, world position of each body origin (MuJoCo xpos).
    axes: (D, 3) float64, unit world axis of each DOF (MuJoCo xaxis).
    anchors: (D, 3) float64, metres, world anchor of each DOF (MuJoCo xanchor).
    is_hinge: (D,) bool; ancestor: (B, D) bool (DOF d moves body b) - shared with the tree.
    """

    q: np.ndarray
    rotations: np.ndarray
    origins: np.ndarray
    axes: np.ndarray
    anchors: np.ndarray
    is_hinge: np.ndarray
    ancestor: np.ndarray


def kinematic_tree(spec: SkeletonSpec, props: Proportions) -> KinematicTree:
    """The metric KinematicTree of `spec` for subject `props` (pure)."""
    if not props.stature > 0:
        raise ValueError(f"stature must be positive, got {props.stature}")
    names = tuple(b.name for b in spec.bodies)
    index = {n: i for i, n in enumerate(names)}
    group_index = {g: i for i, g in enumerate(SEGMENT_GROUPS)}
    scale = np.array([props.length_scale(g) for g in SEGMENT_GROUPS])
    if np.any(scale <= 0):
        raise ValueError(f"length scales must be positive, got {dict(zip(SEGMENT_GROUPS, scale))}")
    nb, nd = len(names), spec.ndof
    parent = np.array([-1 if b.parent is None else index[b.parent] for b in spec.bodies], dtype=np.int64)
    if np.any(parent >= np.arange(nb)):
        raise ValueError(f"{spec.name}: bodies must be listed parents first")
    offset_unit = np.array([b.pos if b.parent else spec.base_pos for b in spec.bodies], dtype=float).reshape(nb, 3)
    offset_group = np.array([group_index[spec.body(b.parent).group] if b.parent else -1 for b in spec.bodies],
                            dtype=np.int64)
    body_group = np.array([group_index[b.group] for b in spec.bodies], dtype=np.int64)
    offset_scale = props.stature * np.where(offset_group >= 0, scale[np.maximum(offset_group, 0)], 1.0)

    body_ancestor = np.zeros((nb, nb), dtype=bool)
    for b in range(nb):
        c = b
        while c >= 0:
            body_ancestor[b, c] = True
            c = parent[c]
    dof_body = np.array([index[b.name] for b in spec.bodies for _ in b.joints], dtype=np.int64)
    start = np.zeros(nb + 1, dtype=np.int64)
    start[1:] = np.cumsum([len(b.joints) for b in spec.bodies])
    axis = np.array([j.axis for j in spec.joints], dtype=float).reshape(nd, 3)
    axis = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    return KinematicTree(
        body_names=names, dof_names=spec.dof_names, body_parent=parent,
        body_offset=offset_unit * offset_scale[:, None], body_offset_unit=offset_unit,
        body_offset_group=offset_group, body_group=body_group, body_ancestor=body_ancestor,
        dof_body=dof_body, body_dof_start=start, dof_axis_local=axis,
        is_hinge=np.array([j.kind == "hinge" for j in spec.joints], dtype=bool),
        ancestor=body_ancestor[:, dof_body],
        stature=float(props.stature), group_scale=scale,
    )


@numba.njit(cache=True, nogil=True)
def fk_kernel(parent, offset, dof_start, axis_local, is_hinge, q, rot, org, axes, anchors):
    """Forward kinematics of q (D,) into rot (B, 3, 3), org (B, 3), axes and anchors (D, 3): the
    Pose fields, from the KinematicTree arrays (body_parent, body_offset, body_dof_start,
    dof_axis_local, is_hinge). Callable from other kernels (tracker.evaluator)."""
    # Scalar 3x3 arithmetic in place: numba's `@` on small arrays goes through BLAS and allocates,
    # which cost ten times the arithmetic.
    nb = parent.shape[0]
    R = np.empty((3, 3))
    T = np.empty((3, 3))
    o = np.empty(3)
    for b in range(nb):
        p = parent[b]
        for i in range(3):
            if p < 0:
                for j in range(3):
                    R[i, j] = 1.0 if i == j else 0.0
                o[i] = offset[b, i]
            else:
                for j in range(3):
                    R[i, j] = rot[p, i, j]
                o[i] = org[p, i] + rot[p, i, 0] * offset[b, 0] + rot[p, i, 1] * offset[b, 1] \
                    + rot[p, i, 2] * offset[b, 2]
        for d in range(dof_start[b], dof_start[b + 1]):
            x, y, z = axis_local[d, 0], axis_local[d, 1], axis_local[d, 2]
            for i in range(3):
                axes[d, i] = R[i, 0] * x + R[i, 1] * y + R[i, 2] * z
                anchors[d, i] = o[i]
            if is_hinge[d]:
                # Rodrigues rotation about the local axis, composed on the right (body frame).
                c, s = np.cos(q[d]), np.sin(q[d])
                C = 1.0 - c
                q00, q01, q02 = c + x * x * C, x * y * C - z * s, x * z * C + y * s
                q10, q11, q12 = y * x * C + z * s, c + y * y * C, y * z * C - x * s
                q20, q21, q22 = z * x * C - y * s, z * y * C + x * s, c + z * z * C
                for i in range(3):
                    r0, r1, r2 = R[i, 0], R[i, 1], R[i, 2]
                    T[i, 0] = r0 * q00 + r1 * q10 + r2 * q20
                    T[i, 1] = r0 * q01 + r1 * q11 + r2 * q21
                    T[i, 2] = r0 * q02 + r1 * q12 + r2 * q22
                R[:, :] = T
            else:
                for i in range(3):
                    o[i] += axes[d, i] * q[d]
        rot[b] = R
        org[b] = o


def forward_kinematics(tree: KinematicTree, q: np.ndarray) -> Pose:
    """The Pose of joint vector q (D,) (pure)."""
    q = np.ascontiguousarray(q, dtype=np.float64)
    if q.shape != (tree.ndof,):
        raise ValueError(f"q must have shape ({tree.ndof},), got {q.shape}")
    nb, nd = tree.nbody, tree.ndof
    rot, org = np.empty((nb, 3, 3)), np.empty((nb, 3))
    axes, anchors = np.empty((nd, 3)), np.empty((nd, 3))
    fk_kernel(tree.body_parent, tree.body_offset, tree.body_dof_start, tree.dof_axis_local, tree.is_hinge, q, rot, org,
              axes, anchors)
    return Pose(q, rot, org, axes, anchors, tree.is_hinge, tree.ancestor)


def body_points_to_world(pose: Pose, body: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(N, 3) world positions of points `local` (N, 3, metres, body frames) fixed in bodies `body` (N,)."""
    return np.einsum("nij,nj->ni", pose.rotations[body], local) + pose.origins[body]


def point_jacobian(pose: Pose, body: np.ndarray, points_world: np.ndarray) -> np.ndarray:
    """(N, 3, D) d(point)/dq of points (N, 3, world, metres) fixed in bodies `body` (N,) int.

    Column d is axes[d] for a slide and axes[d] x (p - anchors[d]) for a hinge, where DOF d moves
    the point's body, else 0 (MuJoCo's mj_jac, translational part).
    """
    body = np.asarray(body, dtype=np.int64)
    p = np.asarray(points_world, dtype=float)
    rel = p[:, None, :] - pose.anchors[None, :, :]                              # (N, D, 3)
    cols = np.where(pose.is_hinge[None, :, None], np.cross(pose.axes[None, :, :], rel), pose.axes[None, :, :])
    cols = cols * pose.ancestor[body][:, :, None]
    return np.ascontiguousarray(cols.transpose(0, 2, 1))


def proportion_jacobian(tree: KinematicTree, pose: Pose, body: np.ndarray, local_unit: np.ndarray,
                        local_group: np.ndarray) -> np.ndarray:
    """(N, 3, 1 + G) d(point)/d(x_i) of points fixed in bodies, joint angles held fixed.

    A point is `local_unit` (N, 3, fractions of stature) in the frame of `body` (N,), scaled by
    stature times the scale of group `local_group` (N,) int (-1: a local offset that does not
    scale, pass zeros for local_unit then). Columns follow PROPORTION_NAMES. Slides are absolute
    (root translation in metres) and so do not scale.
    """
    body = np.asarray(body, dtype=np.int64)
    local_unit = np.asarray(local_unit, dtype=float)
    local_group = np.asarray(local_group, dtype=np.int64)
    ng = len(tree.group_scale)
    s = tree.stature
    parent_rot = np.where(tree.body_parent[:, None, None] >= 0,
                          pose.rotations[np.maximum(tree.body_parent, 0)], np.eye(3)[None])
    unit_world = np.einsum("bij,bj->bi", parent_rot, tree.body_offset_unit)      # (B, 3)
    gscale = np.where(tree.body_offset_group >= 0, tree.group_scale[np.maximum(tree.body_offset_group, 0)], 1.0)
    contrib = np.zeros((tree.nbody, 3, 1 + ng))
    contrib[:, :, 0] = unit_world * gscale[:, None]
    has_group = tree.body_offset_group >= 0
    contrib[np.nonzero(has_group)[0], :, 1 + tree.body_offset_group[has_group]] = unit_world[has_group] * s
    jac = np.einsum("nc,cig->nig", tree.body_ancestor[body].astype(float), contrib)
    local_world = np.einsum("nij,nj->ni", pose.rotations[body], local_unit)
    scales = local_group >= 0
    lscale = np.where(scales, tree.group_scale[np.maximum(local_group, 0)], 0.0)
    jac[:, :, 0] += local_world * lscale[:, None]
    idx = np.nonzero(scales)[0]
    jac[idx, :, 1 + local_group[idx]] += local_world[idx] * s
    return jac
