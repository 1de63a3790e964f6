"""One frame's cost evaluation in one compiled call: the evaluator behind tracker.objective.

A frozen evaluation (labels and edge assignments held, tracker.objective.FrozenFrameObjective) is
forward kinematics, node placement in the camera frame, the observation kernel
(tracker.likelihood_kernel.accumulate), the stabiliser prior and the interpenetration prior.
Called one by one from Python, those kernels took ~105 arguments per evaluation, whose checking and
unboxing cost as much as their arithmetic on an arm8 frame. Here everything fixed for the frame
(model, camera, motion evidence, prior parameters and the world-pose buffers) sits in one numba
structref, `FrameData`, everything fixed for one frozen view (labels, associations, the anchor's
state and a scratch state) in another, `FrozenData`, and an evaluation is one call taking the two,
the pose and the output arrays.

The operations and their order are those of the kernels called one by one, so an evaluation gives
the same bits: observation, then (with derivatives) + stabiliser + interpenetration, (cost only)
+ (stabiliser + interpenetration), the stabiliser's cost summed in DOF order as numpy sums fewer
than eight values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numba.core import types
from numba.experimental import structref

from tracker.body_model import BodyModel
from tracker.camera import Camera
from tracker.interpenetration import InterpenetrationTerm, interpenetration_kernel
from tracker.kinematics import fk_kernel, forward_kinematics
from tracker.likelihood import Associations, NodeState, ObservationLikelihood
from tracker.likelihood_kernel import accumulate
from tracker.priors import StabiliserPrior, stabiliser_add, stabiliser_cost


@structref.register
class _FrameDataType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class FrameData(structref.StructRefProxy):
    """Compiled-side record of what one frame objective's evaluations share (fields: `_FRAME_FIELDS`)."""


class FrozenData(structref.StructRefProxy):
    """Compiled-side record of one frozen view: labels, associations, anchor and scratch states."""

    @property
    def prefix(self) -> tuple[int, float] | None:
        """(P, their running cost): the P leading unmoved nodes' cost, known after the first evaluation."""
        has, start, cost = _frozen_prefix(self)
        return (int(start), float(cost)) if has else None


@structref.register
class _FrozenDataType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


structref.define_boxing(_FrameDataType, FrameData)
structref.define_boxing(_FrozenDataType, FrozenData)


@numba.njit(cache=True, nogil=True)
def place_nodes(rot, org, axes_w, anchors_w, R, t, body, local, normal, part_offset, part_rotation,
                pos_c, nrm_c, occ_centre, occ_rot, axes_c, anchors_c, first_node):
    """Camera-frame nodes, part frames and DOF axes of one pose, in one pass.

    rot, org: (B, 3, 3), (B, 3) world body frames; axes_w, anchors_w: (D, 3) world DOF axes and
    anchors; R, t: world->camera. Writes pos_c, nrm_c (N, 3) from node `first_node` on, occ_centre
    (B, 3) and occ_rot (B, 3, 3) camera-from-part (each part's centre and rotation), axes_c and
    anchors_c (D, 3).
    """
    nb = rot.shape[0]
    Rb = np.empty((nb, 3, 3))
    ob = np.empty((nb, 3))
    for b in range(nb):
        for i in range(3):
            for j in range(3):
                Rb[b, i, j] = R[i, 0] * rot[b, 0, j] + R[i, 1] * rot[b, 1, j] + R[i, 2] * rot[b, 2, j]
            ob[b, i] = R[i, 0] * org[b, 0] + R[i, 1] * org[b, 1] + R[i, 2] * org[b, 2] + t[i]
        for i in range(3):
            occ_centre[b, i] = ob[b, i] + Rb[b, i, 0] * part_offset[b, 0] + Rb[b, i, 1] * part_offset[b, 1] \
                + Rb[b, i, 2] * part_offset[b, 2]
            for j in range(3):
                occ_rot[b, i, j] = Rb[b, i, 0] * part_rotation[b, 0, j] + Rb[b, i, 1] * part_rotation[b, 1, j] \
                    + Rb[b, i, 2] * part_rotation[b, 2, j]
    for d in range(axes_w.shape[0]):
        for i in range(3):
            axes_c[d, i] = R[i, 0] * axes_w[d, 0] + R[i, 1] * axes_w[d, 1] + R[i, 2] * axes_w[d, 2]
            anchors_c[d, i] = R[i, 0] * anchors_w[d, 0] + R[i, 1] * anchors_w[d, 1] + R[i, 2] * anchors_w[d, 2] + t[i]
    for n in range(first_node, body.shape[0]):
        b = body[n]
        x, y, z = local[n, 0], local[n, 1], local[n, 2]
        nx, ny, nz = normal[n, 0], normal[n, 1], normal[n, 2]
        for i in range(3):
            pos_c[n, i] = ob[b, i] + Rb[b, i, 0] * x + Rb[b, i, 1] * y + Rb[b, i, 2] * z
            nrm_c[n, i] = Rb[b, i, 0] * nx + Rb[b, i, 1] * ny + Rb[b, i, 2] * nz


_F1, _F2, _F3 = types.float64[::1], types.float64[:, ::1], types.float64[:, :, ::1]
_I1, _I2, _B1, _B2 = types.int64[::1], types.int64[:, ::1], types.boolean[::1], types.boolean[:, ::1]

_FRAME_TYPE = _FrameDataType([
    # kinematics (tracker.kinematics.KinematicTree) and the world pose it is written into
    ("parent", _I1), ("offset", _F2), ("dof_start", _I1), ("axis_local", _F2), ("is_hinge", _B1),
    ("rot", _F3), ("org", _F2), ("axes_w", _F2), ("anchors_w", _F2),
    # camera and nodes; unmoved: the leading nodes on bodies no DOF moves
    ("R", _F2), ("t", _F1), ("K", _F2), ("node_body", _I1), ("node_local", _F2), ("node_normal", _F2),
    ("part_offset", _F2), ("part_rotation", _F3), ("unmoved", types.int64),
    # the observation kernel's frame arguments (tracker.likelihood_kernel.accumulate)
    ("codes", _I1), ("flow_target", _F2), ("flow_valid", _B1), ("flow_extra2", _F1), ("flow_whiten", _F2),
    ("template", _F1),
    ("photo_valid", _B1),
    ("intensity", types.float32[:, ::1]), ("dof_set", _I1), ("set_mask", _B2), ("pair_set", _I2), ("moved", _B1),
    ("potential", types.int64), ("sigma2", types.float64), ("flow_sigma2", types.float64),
    ("photo_sigma2", types.float64), ("nu", types.float64), ("k_occ", types.float64), ("unmeasured", types.float64),
    ("width", types.int64), ("height", types.int64), ("second_order", types.boolean),
    # the stabiliser prior (an empty index: none)
    ("stab_index", _I1), ("stab_mean", _F1), ("stab_sigma", _F1), ("stab_weight", types.float64),
    # the interpenetration prior (tracker.interpenetration's kernel arguments)
    ("use_inter", types.boolean), ("pairs", _I2), ("body_chunks", _I1), ("chunk_nodes", _I1),
    ("chunk_centre", _F2), ("chunk_radius", _F1), ("node_order", _I1), ("prm", _F2), ("depth_scale", _F1),
    ("radius", _F1), ("reach", _F1), ("box", _F2), ("ellipsoid", _F1), ("ancestor", _B2),
    ("power", types.float64), ("inter_norm", types.float64),
    # no depth records (tracker.interpenetration's test output)
    ("no_records", _F2),
])

_FROZEN_TYPE = _FrozenDataType([
    # the labels and associations held
    ("labels", types.int8[::1]), ("n_match", _I1), ("fused_uv", _F2), ("match_nrm", _F2), ("fused_w", _F1),
    # the anchor's state (camera frame) and a scratch state the other poses are placed into
    ("a_pos", _F2), ("a_centres", _F2), ("a_rot", _F3), ("a_axes", _F2), ("a_anchors", _F2),
    ("s_pos", _F2), ("s_nrm", _F2), ("s_centres", _F2), ("s_rot", _F3), ("s_axes", _F2), ("s_anchors", _F2),
    # the kernel's per-node scratch; the scratch nodes placed so far; the unmoved nodes' running cost
    ("node_term", types.int8[::1]), ("node_cost", _F1), ("first_node", types.int64), ("has_prefix", types.boolean),
    ("prefix_start", types.int64), ("prefix_cost", types.float64),
])


@numba.njit(cache=True)
def _make_frame(parent, offset, dof_start, axis_local, is_hinge, R, t, K, node_body, node_local, node_normal,
                part_offset, part_rotation, unmoved, codes, flow_target, flow_valid, flow_extra2, flow_whiten, template,
                photo_valid, intensity, dof_set, set_mask, pair_set, moved, potential, sigma2, flow_sigma2, photo_sigma2, nu, k_occ,
                unmeasured, width, height, second_order, stab_index, stab_mean, stab_sigma, stab_weight, use_inter,
                pairs, body_chunks, chunk_nodes, chunk_centre, chunk_radius, node_order, prm, depth_scale, radius,
                reach, box, ellipsoid, ancestor, power, inter_norm):
    # structref's own constructor would be compiled afresh in every process; this one is cached.
    s = structref.new(_FRAME_TYPE)
    nb, nd = parent.shape[0], axis_local.shape[0]
    s.parent, s.offset, s.dof_start, s.axis_local, s.is_hinge = parent, offset, dof_start, axis_local, is_hinge
    s.rot, s.org, s.axes_w, s.anchors_w = np.empty((nb, 3, 3)), np.empty((nb, 3)), np.empty((nd, 3)), np.empty((nd, 3))
    s.R, s.t, s.K, s.node_body, s.node_local, s.node_normal = R, t, K, node_body, node_local, node_normal
    s.part_offset, s.part_rotation, s.unmoved = part_offset, part_rotation, unmoved
    s.codes, s.flow_target, s.flow_valid, s.flow_extra2 = codes, flow_target, flow_valid, flow_extra2
    s.flow_whiten = flow_whiten
    s.template, s.photo_valid = template, photo_valid
    s.intensity, s.dof_set, s.set_mask, s.pair_set, s.moved = intensity, dof_set, set_mask, pair_set, moved
    s.potential, s.sigma2, s.flow_sigma2, s.photo_sigma2, s.nu = potential, sigma2, flow_sigma2, photo_sigma2, nu
    s.k_occ, s.unmeasured, s.width, s.height, s.second_order = k_occ, unmeasured, width, height, second_order
    s.stab_index, s.stab_mean, s.stab_sigma, s.stab_weight = stab_index, stab_mean, stab_sigma, stab_weight
    s.use_inter, s.pairs, s.body_chunks, s.chunk_nodes = use_inter, pairs, body_chunks, chunk_nodes
    s.chunk_centre, s.chunk_radius, s.node_order, s.prm = chunk_centre, chunk_radius, node_order, prm
    s.depth_scale, s.radius, s.reach, s.box, s.ellipsoid = depth_scale, radius, reach, box, ellipsoid
    s.ancestor, s.power, s.inter_norm = ancestor, power, inter_norm
    s.no_records = np.empty((0, 3))
    return s


@numba.njit(cache=True)
def _make_frozen(labels, n_match, fused_uv, match_nrm, fused_w, a_pos, a_centres, a_rot, a_axes, a_anchors):
    s = structref.new(_FROZEN_TYPE)
    n, nb, nd = labels.shape[0], a_centres.shape[0], a_axes.shape[0]
    s.labels, s.n_match, s.fused_uv, s.match_nrm, s.fused_w = labels, n_match, fused_uv, match_nrm, fused_w
    s.a_pos, s.a_centres, s.a_rot, s.a_axes, s.a_anchors = a_pos, a_centres, a_rot, a_axes, a_anchors
    s.s_pos, s.s_nrm, s.s_centres, s.s_rot = np.empty((n, 3)), np.empty((n, 3)), np.empty((nb, 3)), np.empty((nb, 3, 3))
    s.s_axes, s.s_anchors = np.empty((nd, 3)), np.empty((nd, 3))
    s.node_term, s.node_cost = np.empty(n, np.int8), np.empty(n)
    s.first_node, s.has_prefix, s.prefix_start, s.prefix_cost = 0, False, 0, 0.0
    return s


@numba.njit(cache=True)
def _frozen_prefix(fz):
    return fz.has_prefix, fz.prefix_start, fz.prefix_cost


@numba.njit(cache=True, nogil=True)
def _place_all(fr, x, pos, nrm, centres, rot, axes, anchors):
    """Forward kinematics at x and every node, part frame and DOF in the camera frame."""
    fk_kernel(fr.parent, fr.offset, fr.dof_start, fr.axis_local, fr.is_hinge, x, fr.rot, fr.org, fr.axes_w,
              fr.anchors_w)
    place_nodes(fr.rot, fr.org, fr.axes_w, fr.anchors_w, fr.R, fr.t, fr.node_body, fr.node_local, fr.node_normal,
                fr.part_offset, fr.part_rotation, pos, nrm, centres, rot, axes, anchors, 0)


@numba.njit(cache=True, nogil=True)
def _frozen_evaluate(fr, fz, x, derivs, at_anchor, g, H):
    """The frozen cost at x (D,); with `derivs`, its gradient and Gauss-Newton Hessian written into
    g (D,) and H (D, D) (zeros on entry). `at_anchor`: x is the anchor, whose state fz holds."""
    if at_anchor:
        pos, centres, rot, axes, anchors = fz.a_pos, fz.a_centres, fz.a_rot, fz.a_axes, fz.a_anchors
    else:
        fk_kernel(fr.parent, fr.offset, fr.dof_start, fr.axis_local, fr.is_hinge, x, fr.rot, fr.org, fr.axes_w,
                  fr.anchors_w)
        # The scratch state's unmoved nodes are placed by its first use only: they never move.
        place_nodes(fr.rot, fr.org, fr.axes_w, fr.anchors_w, fr.R, fr.t, fr.node_body, fr.node_local,
                    fr.node_normal, fr.part_offset, fr.part_rotation, fz.s_pos, fz.s_nrm, fz.s_centres, fz.s_rot,
                    fz.s_axes, fz.s_anchors, fz.first_node)
        fz.first_node = fr.unmoved
        pos, centres, rot, axes, anchors = fz.s_pos, fz.s_centres, fz.s_rot, fz.s_axes, fz.s_anchors
    # After the first evaluation the leading unmoved nodes' running cost is known: they are not
    # visited again (their labels and associations are held, so their cost cannot change).
    if fz.has_prefix:
        start, start_cost, split = fz.prefix_start, fz.prefix_cost, fz.prefix_start
    else:
        start, start_cost, split = 0, 0.0, fr.unmoved
    f, split_cost = accumulate(pos, fr.node_body, fz.labels, fr.codes, fr.K, fr.flow_target, fr.flow_valid,
                               fr.flow_extra2, fr.flow_whiten, fr.template, fr.photo_valid, fr.intensity, fz.n_match, fz.fused_uv,
                               fz.match_nrm, fz.fused_w, axes, anchors, fr.is_hinge, fr.dof_set, fr.set_mask,
                               fr.pair_set, fr.moved,
                               fr.potential, fr.sigma2, fr.flow_sigma2, fr.photo_sigma2, fr.nu, fr.k_occ,
                               fr.unmeasured, fr.width, fr.height, fr.second_order, derivs, g, H, fz.node_term,
                               fz.node_cost, start, start_cost, split)
    if not fz.has_prefix:
        fz.has_prefix = True
        fz.prefix_start = fr.unmoved
        fz.prefix_cost = split_cost
    if derivs:
        f = f + stabiliser_add(x, fr.stab_index, fr.stab_mean, fr.stab_sigma, fr.stab_weight, g, H)
        if fr.use_inter:
            f = f + fr.inter_norm * interpenetration_kernel(
                fr.pairs, fr.body_chunks, fr.chunk_nodes, fr.chunk_centre, fr.chunk_radius, fr.node_order, pos, rot,
                centres, fr.prm, fr.depth_scale, fr.radius, fr.reach, fr.box, fr.ellipsoid, axes, anchors, fr.is_hinge,
                fr.ancestor, fr.power, True, g, H, 0, fr.inter_norm, fr.no_records)
        return f
    p = stabiliser_cost(x, fr.stab_index, fr.stab_mean, fr.stab_sigma, fr.stab_weight)
    if fr.use_inter:
        p = p + fr.inter_norm * interpenetration_kernel(
            fr.pairs, fr.body_chunks, fr.chunk_nodes, fr.chunk_centre, fr.chunk_radius, fr.node_order, pos, rot,
            centres, fr.prm, fr.depth_scale, fr.radius, fr.reach, fr.box, fr.ellipsoid, axes, anchors, fr.is_hinge,
            fr.ancestor, fr.power, False, g, H, 0, fr.inter_norm, fr.no_records)
    return f + p


def _own(a, dtype) -> np.ndarray:
    """a as a writable C-contiguous array of dtype (a itself when it is one), as the records' field
    types declare them."""
    a = np.asarray(a)
    if a.dtype == dtype and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=dtype, order="C")


@dataclass(frozen=True)
class PartFrames:
    """Each body part's centre (B, 3) and camera-from-part rotation (B, 3, 3), camera frame, metres:
    the occluders of visibility and the frames of the interpenetration term."""

    centres: np.ndarray
    rotations: np.ndarray


def state_buffers(model: BodyModel, labels: np.ndarray | None) -> tuple[NodeState, PartFrames]:
    """A NodeState of `model` with `labels` and its part frames: fresh arrays to place a pose into."""
    n, nb, nd = model.nnodes, len(model.body_names), model.ndof
    return (NodeState(np.empty((n, 3)), np.empty((n, 3)), model.node_body, labels, np.empty((nd, 3)),
                      np.empty((nd, 3)), model.tree.is_hinge),
            PartFrames(np.empty((nb, 3)), np.empty((nb, 3, 3))))


def place_pose(model: BodyModel, camera: Camera, x: np.ndarray, state: NodeState, parts: PartFrames) -> None:
    """FrameEvaluator.place without an evaluator (the same arithmetic): for the pose a frame
    objective needs before its evaluator exists, the previous frame's (motion evidence)."""
    pose = forward_kinematics(model.tree, x)
    place_nodes(pose.rotations, pose.origins, pose.axes, pose.anchors, _own(camera.R, np.float64),
                _own(camera.t, np.float64), model.node_body, model.node_local, model.node_local_normal,
                _own(model.part_offset, np.float64), _own(model.part_rotation, np.float64), state.positions,
                state.normals, parts.centres, parts.rotations, state.axes, state.anchors, 0)


class _EntryPoint:
    """Calls a numba dispatcher through the compiled entry point of the signature it first ran with.

    The dispatcher types every argument of every call (a structref through a Python-level typeof,
    a few microseconds); the entry point of a compiled signature only unboxes them. The caller
    guarantees that later calls have the first call's argument types (the evaluator's own records,
    contiguous float64 arrays, Python bools).
    """

    def __init__(self, dispatcher):
        self._dispatcher = dispatcher
        self._entry = None

    def __call__(self, *args):
        if self._entry is not None:
            return self._entry(*args)
        out = self._dispatcher(*args)
        # numba internals: a release without them leaves the dispatcher in charge (slower, same bits).
        cres = getattr(self._dispatcher, "overloads", {}).get(tuple(numba.typeof(a) for a in args))
        self._entry = getattr(cres, "entry_point", None)
        return out


class FrameEvaluator:
    """The compiled evaluations of one frame objective, with the frame's fixed data and buffers.

    model, camera: the subject and the camera; likelihood: the frame's ObservationLikelihood (its
    motion evidence included); stabiliser: the stabiliser prior or None; interpenetration: the
    interpenetration term of `model` on the joint vector alone, or None.
    """

    def __init__(self, model: BodyModel, camera: Camera, likelihood: ObservationLikelihood,
                 stabiliser: StabiliserPrior | None, interpenetration: InterpenetrationTerm | None):
        tree, nb = model.tree, len(model.body_names)
        self.dim = model.ndof
        f8, i8, b1 = np.float64, np.int64, np.bool_
        flow_target, flow_valid, flow_extra2, flow_whiten, template, photo_valid, intensity = \
            likelihood.motion_args(model.nnodes)
        st = likelihood.structure
        if stabiliser is not None:
            stab = (_own(stabiliser.index, i8), _own(stabiliser.mean, f8), _own(stabiliser.sigma, f8),
                    float(stabiliser.weight))
        else:
            stab = (np.empty(0, i8), np.empty(0), np.empty(0), 0.0)
        if interpenetration is not None:
            if interpenetration.model is not model or interpenetration.offset != 0 or interpenetration.dim != self.dim:
                raise ValueError("the interpenetration term must be the model's, on the joint vector alone")
            (pairs, body_chunks, chunk_nodes, chunk_centre, chunk_radius, node_order), shape = \
                interpenetration.kernel_geometry()
            inter = (True, _own(pairs, i8), _own(body_chunks, i8), _own(chunk_nodes, i8), _own(chunk_centre, f8),
                     _own(chunk_radius, f8), _own(node_order, i8), *(_own(a, f8) for a in shape),
                     float(interpenetration.power), float(interpenetration.norm))
        else:
            inter = (False, np.empty((0, 2), i8), np.zeros(nb + 1, i8), np.zeros(1, i8), np.empty((0, 3)),
                     np.empty(0), np.empty(0, i8), np.empty((nb, 9)), np.empty(nb), np.empty(nb), np.empty(nb),
                     np.empty((nb, 3)), np.empty(nb), 2.0, 0.0)
        unmoved = likelihood.unmoved_prefix(model.node_body)
        self.data: FrameData = _make_frame(
            _own(tree.body_parent, i8), _own(tree.body_offset, f8), _own(tree.body_dof_start, i8),
            _own(tree.dof_axis_local, f8), _own(tree.is_hinge, b1),
            _own(camera.R, f8), _own(camera.t, f8), _own(camera.K, f8), _own(model.node_body, i8),
            _own(model.node_local, f8), _own(model.node_local_normal, f8), _own(model.part_offset, f8),
            _own(model.part_rotation, f8), unmoved,
            _own(likelihood.label_codes, i8), _own(flow_target, f8), _own(flow_valid, b1), _own(flow_extra2, f8),
            _own(flow_whiten, f8), _own(template, f8),
            _own(photo_valid, b1), _own(intensity, np.float32),
            _own(st.dof_set, i8), _own(st.set_mask, b1), _own(st.pair_set, i8), _own(st.moved, b1),
            *likelihood.kernel_scalars, *stab, *inter[:13], _own(tree.ancestor, b1), inter[13], inter[14])
        self._frozen = _EntryPoint(_frozen_evaluate)
        self._no_g, self._no_H = np.empty(0), np.empty((0, 0))

    def place(self, x: np.ndarray, state: NodeState, parts: PartFrames) -> None:
        """Forward kinematics at x (D,) contiguous float64; every node, DOF and part frame, camera
        frame, written into the arrays of `state` and `parts` (its labels untouched)."""
        _place_all(self.data, x, state.positions, state.normals, parts.centres, parts.rotations, state.axes,
                   state.anchors)

    def frozen(self, labels: np.ndarray, assoc: Associations, anchor: tuple[NodeState, PartFrames]) -> FrozenData:
        """The record of a frozen view: labels (N,) int8 and associations held, the anchor's state
        (as `place` wrote it) for evaluations at the anchor."""
        # All fresh contiguous arrays (visibility, the association, place): a field of another
        # type would fail to compile, not pass silently.
        a, parts = anchor
        return _make_frozen(labels, assoc.n_match, assoc.fused_uv, assoc.match_nrm, assoc.fused_w, a.positions,
                            parts.centres, parts.rotations, a.axes, a.anchors)

    def frozen_cost(self, frozen: FrozenData, x: np.ndarray, at_anchor: bool) -> float:
        """The frozen view's cost at x (D,) contiguous float64; `at_anchor`: x is its anchor."""
        return self._frozen(self.data, frozen, x, False, at_anchor, self._no_g, self._no_H)

    def frozen_cost_grad_hess(self, frozen: FrozenData, x: np.ndarray,
                              at_anchor: bool) -> tuple[float, np.ndarray, np.ndarray]:
        """(f, g (D,), H (D, D) Gauss-Newton) of the frozen view at x; g and H are fresh arrays."""
        g, H = np.zeros(self.dim), np.zeros((self.dim, self.dim))
        return self._frozen(self.data, frozen, x, True, at_anchor, g, H), g, H
