"""The tracker's own body model: skeleton kinematics plus superquadric flesh sampled as surface nodes.

A BodyModel is one subject: a SkeletonSpec, internal proportions x_i (tracker.skeleton.Proportions)
and nine superquadric shape parameters x_d per body (ShapeParams). It starts as the standard
humanoid (each body's ellipsoidal flesh as a superquadric with e1 = e2 = 1, no taper, no bend) and
initialization re-builds it with `with_params` / `with_param_vector`.

Each body carries one part. The part frame sits at the body's flesh centre and is a cyclic
permutation of the body axes that puts the flesh's longest axis on part z, the superquadric's
taper/bend axis. Semi-axes are absolute (metres), so proportions (bone lengths, flesh-centre
offsets) and shape are separate parameter blocks: derivatives with respect to one hold the other.

Nodes: every part is sampled on a cell-centred angular grid (tracker.superquadric.angular_grid),
about `nodes_total` nodes in all, distributed by surface area. The grid sizes are fixed when the
model is first built and kept by `with_params`, so node count and order never change during
initialization. Per-node arrays (N nodes):
    node_body (N,) int64            body (= part) index of each node; nodes are contiguous per body
    node_part_local, node_part_normal (N, 3) float64  position and unit normal in the part frame
    node_local (N, 3) float64       position in the body frame, metres
    node_local_normal (N, 3) float64  unit outward normal in the body frame
    node_eta, node_omega (N,) float64  angular coordinates on the part
    node_neighbours (N, 4) int64    grid neighbours (eta-1, eta+1, omega-1, omega+1), -1 past a pole

Flat parameter vector (for initialization): x = (x_i, x_d) named by `param_names`: the 11
PROPORTION_NAMES, then '<key>.<param>' for each shape key, where a key is a body name without its
'l_'/'r_' prefix; mirrored bodies share one set of shape parameters (the paper holds left and right
equal), mapped through the mirror reflection of their part frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from tracker.kinematics import (
    PROPORTION_NAMES, KinematicTree, Pose, body_points_to_world, forward_kinematics, kinematic_tree,
    point_jacobian, proportion_jacobian,
)
from tracker.skeleton import SEGMENT_GROUPS, Proportions, SkeletonSpec, body_geometry
from tracker.superquadric import (
    NPARAM, PARAM_NAMES, Superquadric, angular_grid, ellipsoid_area, grid_shape, surface, surface_shape_jacobian,
)

MIN_NODES_PER_PART = 8

# Physical validity box of the flat parameter vector (initialization adds its own priors/intervals).
_STATURE_RANGE = (1.0, 2.3)
_LENGTH_SCALE_RANGE = (0.6, 1.5)
_SHAPE_RANGE = {"a": (0.004, 0.4), "e": (0.2, 1.8), "taper": (-0.8, 0.8)}
_BEND_REACH = 0.5  # |curvature| * (largest standard cross-section radius) stays below this


@dataclass(frozen=True)
class ShapeParams:
    """Superquadric parameters of every part. values: (B, 9) float64, bodies in spec order, PARAM_NAMES columns.

    Semi-axes a1..a3 in metres (part frame: a3 along the long axis), exponents dimensionless,
    taper factors dimensionless, bend curvature in 1/m, bend angle in radians.
    """

    values: np.ndarray

    def part(self, b: int) -> Superquadric:
        return Superquadric.from_vector(self.values[b])


def _long_axis(semi_axes: np.ndarray) -> int:
    return int(np.argmax(semi_axes))


def _part_rotation(long_axis: int) -> np.ndarray:
    """Body-from-part rotation: part z = body axis `long_axis`, a cyclic (proper) permutation."""
    cols = [(long_axis + 1) % 3, (long_axis + 2) % 3, long_axis]
    return np.eye(3)[:, cols]


def standard_shape(spec: SkeletonSpec, props: Proportions) -> ShapeParams:
    """The skeleton's ellipsoidal flesh for `props` as superquadrics (e = 1, no taper, no bend)."""
    geo = body_geometry(spec, props)
    rows = []
    for b in spec.bodies:
        P = _part_rotation(_long_axis(np.asarray(b.flesh_semi_axes)))
        a = P.T @ geo[b.name].flesh_semi_axes
        rows.append([a[0], a[1], a[2], 1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    return ShapeParams(np.array(rows, dtype=float))


def _shape_key(name: str) -> str:
    return name[2:] if name[:2] in ("l_", "r_") else name


def _mirror_sign(P: np.ndarray) -> np.ndarray:
    """(9,) signs: a mirrored part's parameters are sign * x.

    Mirroring the body (y -> -y) is, in the part frame, the reflection of the part axis that is
    body y. Reflecting part z negates both tapers; reflecting part y maps the bend angle alpha to
    -alpha; reflecting part x maps it to pi - alpha, and bending by (k, pi - alpha) is the same map
    as bending by (-k, -alpha).
    """
    d = np.diag(P.T @ np.diag([1.0, -1.0, 1.0]) @ P)
    sign = np.ones(NPARAM)
    if d[2] < 0:
        sign[[PARAM_NAMES.index("taper_x"), PARAM_NAMES.index("taper_y")]] = -1.0
    else:
        sign[PARAM_NAMES.index("bend_angle")] = -1.0
        if d[0] < 0:
            sign[PARAM_NAMES.index("bend_curvature")] = -1.0
    return sign


@numba.njit(cache=True)
def _transform_nodes(rot, org, body, local, normal, pos, nrm):
    for n in range(body.shape[0]):
        b = body[n]
        for i in range(3):
            pos[n, i] = org[b, i] + rot[b, i, 0] * local[n, 0] + rot[b, i, 1] * local[n, 1] + rot[b, i, 2] * local[n, 2]
            nrm[n, i] = rot[b, i, 0] * normal[n, 0] + rot[b, i, 1] * normal[n, 1] + rot[b, i, 2] * normal[n, 2]


class BodyModel:
    """One subject's articulated superquadric body model (immutable; see the module docstring).

    Attributes: spec, props, shape, tree (KinematicTree), ndof, dof_names, body_names, joint_names,
    lower/upper (ndof,) joint bounds (root unbounded), part_rotation (B, 3, 3) body-from-part,
    part_offset (B, 3) part origin in the body frame (m), grid ((n_eta, n_omega) per part), the
    per-node arrays of the module docstring, keypoint_body (J,) int64, keypoint_local (J, 3) metres in
    the body frames, keypoint_unit (J, 3) the same in fractions of stature (before scaling).
    """

    def __init__(self, spec: SkeletonSpec, props: Proportions | None = None, shape: ShapeParams | None = None,
                 nodes_total: int = 1000, *, grid: tuple[tuple[int, int], ...] | None = None):
        props = props or Proportions()
        self.spec, self.props = spec, props
        self.tree: KinematicTree = kinematic_tree(spec, props)
        self.shape = shape if shape is not None else standard_shape(spec, props)
        nb = len(spec.bodies)
        if self.shape.values.shape != (nb, NPARAM):
            raise ValueError(f"shape values must be ({nb}, {NPARAM}), got {self.shape.values.shape}")
        for b, body in enumerate(spec.bodies):
            reason = self.shape.part(b).invalid_reason()
            if reason:
                raise ValueError(f"shape of part {body.name!r}: {reason}")
        self.ndof, self.dof_names = spec.ndof, spec.dof_names
        self.body_names, self.joint_names = self.tree.body_names, spec.joint_names
        self.lower, self.upper = spec.bounds()

        geo = body_geometry(spec, props)
        long_axes = [_long_axis(np.asarray(b.flesh_semi_axes)) for b in spec.bodies]
        self.part_rotation = np.array([_part_rotation(ax) for ax in long_axes])
        self.part_offset = np.array([geo[b.name].flesh_center for b in spec.bodies])
        self._flesh_center_unit = np.array([b.flesh_center for b in spec.bodies], dtype=float)

        if grid is None:
            areas = np.array([ellipsoid_area(*row[:3]) for row in self.shape.values])
            counts = np.maximum(MIN_NODES_PER_PART, np.round(nodes_total * areas / areas.sum()))
            grid = tuple(grid_shape(int(c)) for c in counts)
        if len(grid) != nb:
            raise ValueError(f"grid must give (n_eta, n_omega) for each of the {nb} parts, got {len(grid)}")
        self.grid = grid
        self._build_nodes()

        index = {n: i for i, n in enumerate(self.body_names)}
        self.keypoint_body = np.array([index[k.body] for k in spec.keypoints], dtype=np.int64)
        self.keypoint_unit = np.array([k.pos for k in spec.keypoints], dtype=float)
        self.keypoint_local = self.keypoint_unit * props.stature * self.tree.group_scale[
            self.tree.body_group[self.keypoint_body]][:, None]
        self._build_param_view()

    # --- nodes ------------------------------------------------------------------------------------

    def _build_nodes(self) -> None:
        bodies, part_pts, part_nrm, pts, nrm, etas, omegas, nbrs = [], [], [], [], [], [], [], []
        start = 0
        for b, (n_eta, n_omega) in enumerate(self.grid):
            eta, omega, nb = angular_grid(n_eta, n_omega)
            p, n = surface(self.shape.part(b), eta, omega)
            P = self.part_rotation[b]
            bodies.append(np.full(len(eta), b, dtype=np.int64))
            part_pts.append(p)
            part_nrm.append(n)
            pts.append(p @ P.T + self.part_offset[b])
            nrm.append(n @ P.T)
            etas.append(eta)
            omegas.append(omega)
            nbrs.append(np.where(nb >= 0, nb + start, -1))
            start += len(eta)
        self.node_body = np.concatenate(bodies)
        self.node_part_local, self.node_part_normal = np.concatenate(part_pts), np.concatenate(part_nrm)
        self.node_local = np.concatenate(pts)
        self.node_local_normal = np.concatenate(nrm)
        self.node_eta, self.node_omega = np.concatenate(etas), np.concatenate(omegas)
        self.node_neighbours = np.concatenate(nbrs)

    @property
    def nnodes(self) -> int:
        return len(self.node_body)

    # --- kinematics -------------------------------------------------------------------------------

    def forward(self, q: np.ndarray) -> Pose:
        """Pose (body frames, DOF axes/anchors, world) of joint vector q (ndof,)."""
        return forward_kinematics(self.tree, q)

    def _pose(self, q_or_pose: np.ndarray | Pose) -> Pose:
        return q_or_pose if isinstance(q_or_pose, Pose) else self.forward(q_or_pose)

    def keypoints(self, pose: Pose) -> np.ndarray:
        """(J, 3) world keypoint (3D joint) positions, metres, in joint_names order."""
        return body_points_to_world(pose, self.keypoint_body, self.keypoint_local)

    def keypoint_jacobian(self, q: np.ndarray | Pose) -> np.ndarray:
        """(J, 3, D) d(keypoints_world)/dq at q (or at a Pose already computed)."""
        pose = self._pose(q)
        return point_jacobian(pose, self.keypoint_body, self.keypoints(pose))

    def keypoint_proportion_jacobian(self, pose: Pose) -> np.ndarray:
        """(J, 3, 11) d(keypoints_world)/d(x_i), PROPORTION_NAMES columns, joint angles held fixed."""
        return proportion_jacobian(self.tree, pose, self.keypoint_body, self.keypoint_unit,
                                   self.tree.body_group[self.keypoint_body])

    def nodes_world(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """World node positions (N, 3), metres, and unit outward normals (N, 3)."""
        pos, nrm = np.empty((self.nnodes, 3)), np.empty((self.nnodes, 3))
        _transform_nodes(pose.rotations, pose.origins, self.node_body, self.node_local, self.node_local_normal, pos, nrm)
        return pos, nrm

    def node_jacobian(self, pose: Pose) -> np.ndarray:
        """(N, 3, D) d(node_world)/dq (reference implementation; hot loops use the Pose arrays directly)."""
        return point_jacobian(pose, self.node_body, self.nodes_world(pose)[0])

    def occluders(self, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per part, the ellipsoid used for occlusion tests: centres (B, 3) world, rotations (B, 3, 3)
        world-from-part, semi-axes (B, 3) metres. Exact for ellipsoidal parts (e = 1, no taper or bend),
        an approximation of squarer, tapered or bent ones."""
        centres = np.einsum("bij,bj->bi", pose.rotations, self.part_offset) + pose.origins
        return centres, pose.rotations @ self.part_rotation, self.shape.values[:, :3].copy()

    # --- parameters -------------------------------------------------------------------------------

    def with_params(self, props: Proportions, shape: ShapeParams | None = None) -> "BodyModel":
        """The same skeleton and node grid with new proportions and shape (standard shape of `props` if None)."""
        return BodyModel(self.spec, props, shape, grid=self.grid)

    def _build_param_view(self) -> None:
        keys: list[str] = []
        primary: dict[str, int] = {}
        for b, name in enumerate(self.body_names):
            k = _shape_key(name)
            if k not in primary:
                primary[k] = b
                keys.append(k)
        self.shape_keys = tuple(keys)
        npr = len(PROPORTION_NAMES)
        self.param_names = PROPORTION_NAMES + tuple(f"{k}.{p}" for k in keys for p in PARAM_NAMES)
        index = np.empty((len(self.body_names), NPARAM), dtype=np.int64)
        sign = np.ones((len(self.body_names), NPARAM))
        for b, name in enumerate(self.body_names):
            k = _shape_key(name)
            index[b] = npr + keys.index(k) * NPARAM + np.arange(NPARAM)
            if primary[k] != b:
                sign[b] = _mirror_sign(self.part_rotation[b])
        self.shape_param_index, self.shape_param_sign = index, sign
        self._shape_primary = np.array([primary[_shape_key(n)] == b for b, n in enumerate(self.body_names)])

    def param_vector(self) -> np.ndarray:
        """x = (x_i, x_d) (P,) in param_names order; x_d read from each key's first body."""
        x = np.empty(len(self.param_names))
        x[: len(PROPORTION_NAMES)] = self.tree.proportion_vector()
        for b in np.nonzero(self._shape_primary)[0]:
            x[self.shape_param_index[b]] = self.shape.values[b]
        return x

    def with_param_vector(self, x: np.ndarray) -> "BodyModel":
        """The model with x = (x_i, x_d); mirrored bodies get their key's parameters, reflected."""
        x = np.asarray(x, dtype=float)
        if x.shape != (len(self.param_names),):
            raise ValueError(f"parameter vector must have shape ({len(self.param_names)},), got {x.shape}")
        npr = len(PROPORTION_NAMES)
        props = Proportions(stature=float(x[0]), lengths=dict(zip(SEGMENT_GROUPS, map(float, x[1:npr]))),
                            flesh=self.props.flesh)
        values = self.shape_param_sign * x[self.shape_param_index]
        return BodyModel(self.spec, props, ShapeParams(values), grid=self.grid)

    def param_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) (P,) physical validity box of the flat parameter vector."""
        npr = len(PROPORTION_NAMES)
        lo, hi = np.empty(len(self.param_names)), np.empty(len(self.param_names))
        lo[0], hi[0] = _STATURE_RANGE
        lo[1:npr], hi[1:npr] = _LENGTH_SCALE_RANGE
        standard = standard_shape(self.spec, Proportions())
        (a_lo, a_hi), (e_lo, e_hi), (t_lo, t_hi) = _SHAPE_RANGE["a"], _SHAPE_RANGE["e"], _SHAPE_RANGE["taper"]
        for b in np.nonzero(self._shape_primary)[0]:
            kmax = _BEND_REACH / standard.values[b, :2].max()
            i = self.shape_param_index[b]
            lo[i] = [a_lo] * 3 + [e_lo] * 2 + [t_lo] * 2 + [-kmax, -np.pi]
            hi[i] = [a_hi] * 3 + [e_hi] * 2 + [t_hi] * 2 + [kmax, np.pi]
        return lo, hi

    def node_proportion_jacobian(self, pose: Pose) -> np.ndarray:
        """(N, 3, 11) d(node_world)/d(x_i), PROPORTION_NAMES columns; shape (absolute) and angles held fixed."""
        return proportion_jacobian(self.tree, pose, self.node_body, self._flesh_center_unit[self.node_body],
                                   self.tree.body_group[self.node_body])

    def node_shape_jacobian(self, pose: Pose | None = None) -> np.ndarray:
        """(N, 3, 9) d(node)/d(own part's x_d): world frame at `pose`, or body frame if pose is None.

        Column c of node n maps to flat parameter shape_param_index[node_body[n], c] with factor
        shape_param_sign[node_body[n], c] (mirrored bodies).
        """
        blocks = []
        for b, (n_eta, n_omega) in enumerate(self.grid):
            eta, omega, _ = angular_grid(n_eta, n_omega)
            blocks.append(self.part_rotation[b] @ surface_shape_jacobian(self.shape.part(b), eta, omega))
        jac = np.concatenate(blocks)
        return jac if pose is None else pose.rotations[self.node_body] @ jac

    def node_param_jacobian(self, pose: Pose) -> np.ndarray:
        """(N, 3, P) d(node_world)/dx over the whole flat parameter vector (dense)."""
        jac = np.zeros((self.nnodes, 3, len(self.param_names)))
        jac[:, :, : len(PROPORTION_NAMES)] = self.node_proportion_jacobian(pose)
        shape = self.node_shape_jacobian(pose) * self.shape_param_sign[self.node_body][:, None, :]
        n = np.arange(self.nnodes)
        for c in range(NPARAM):
            jac[n, :, self.shape_param_index[self.node_body, c]] += shape[:, :, c]
        return jac
