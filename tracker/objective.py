"""The per-frame objective the optimizer and the search algorithms minimise (paper eqs. 3-4).

f(x) = f_o(x) + f_p(x): the robust observation term of tracker.likelihood at the pose x, plus the
model priors of tracker.priors and tracker.interpenetration (sticky stabilisers on the
hard-to-observe DOFs, non-interpenetration when enabled), plus any extra prior terms the caller
passes (e.g. a temporal prior). Joint limits are hard box constraints: `lower`/`upper`, enforced
by the optimizer, all infinite when the config disables them.

One evaluation runs forward kinematics, node placement and visibility, then the fused likelihood
kernel. The motion term (`motion_term`: photometric, or eq. 9's flow) needs where each node was in
the previous frame: `x_prev`, the previous frame's pose estimate (the previous frame's image and
the flow from it to this one are in `features`).

The full cost re-labels the nodes and re-associates edges at every pose, so it is only piecewise
smooth: a node changing label or a match appearing moves it in steps that a Gauss-Newton model
cannot predict. `FrameObjective.freeze(x)` is the same cost with the labels and edge assignments of
x held fixed, a smooth function of the pose with exact gradient and Gauss-Newton Hessian, and
`fit_frame` is the paper's IRLS local fit: minimise the frozen cost, re-associate at the result,
repeat while the full cost decreases (section 3.1 with 4.1).

Pixel scales (`sigma`, `search_window_px`) are given for an image `reference_width_px` wide and
scale with the frame's width, so one configuration behaves alike at 320x240 and 640x480.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numba
import numpy as np

from tracker.body_model import BodyModel
from tracker.camera import Camera
from tracker.features import FrameFeatures
from tracker.interpenetration import InterpenetrationTerm
from tracker.kinematics import forward_kinematics_into
from tracker.likelihood import (Associations, CostBreakdown, NodeState, ObservationLikelihood, ObservationParams,
                                flow_targets, photometric_templates)
from tracker.priors import PriorTerm, stabiliser_prior
from tracker.optimizer import OptimizeResult, Status, minimize
from tracker.robust import POTENTIALS, make_potential
from tracker.settings import Settings, setting
from tracker.visibility import visibility


@dataclass(frozen=True)
class ObjectiveConfig(Settings):
    """Everything that defines a frame objective (a variant's [objective] table)."""

    potential: str = setting("lorentzian", "robust potential of the observation term", choices=tuple(POTENTIALS))
    sigma: float = setting(4.0, "inlier scale of the potential, pixels at reference_width_px", min=1e-3)
    nu: float = setting(1.0, "outlier weight nu (back-facing cost; rho'(0) = nu / sigma^2)", min=1e-9)
    k_occ: float = setting(1.2, "occluded-node cost, in units of nu (> 1)", min=1.0)
    k_unmeasured: float = setting(1.0, "cost of a visible node without a measurement (no edge in its window, "
                                   "no valid flow), in units of nu", min=0.0)
    flow_sigma: float = setting(4.0, "inlier scale of the flow residuals, pixels at reference_width_px", min=1e-3)
    search_window_px: int = setting(15, "half-length of the edge search along contour normals, pixels at "
                                     "reference_width_px", min=1, max=100)
    reference_width_px: int = setting(640, "image width at which sigma and search_window_px are given; they "
                                       "scale with the frame's width (0: use them as they are)", min=0)
    k_motion: float = setting(0.3, "edge weight W = 1 - k S_p (motion-boundary emphasis)", min=0.0, max=1.0)
    edge_threshold: float = setting(0.3, "minimum edge energy of a match", min=0.0, max=1.0)
    orientation_tol_deg: float = setting(45.0, "largest angle between a match's gradient and the contour normal",
                                          min=0.0, max=90.0)
    contour_cos: float = setting(0.2, "|cos(normal, ray)| below which a visible node is on the contour",
                                  min=0.0, max=1.0)
    second_order_hessian: bool = setting(False, "clamped rho' + 2 s rho'' weights instead of IRLS rho'")
    use_flow: bool = setting(True, "a motion term for visible interior nodes (motion_term says which)")
    # Which motion term is the default was decided end to end. Started on the truth (bench drift's
    # protocol: robust-single-limits, true subject, 16 frames, sequence seeds 0-5; mean MPJPE
    # ci-arm / ci-body) the brightness term helps: flow 146 / 75 mm, photometric 154 / 82,
    # flow+photometric 75 / 71. From the clicks (css, 40 frames, seeds 0-5, root-aligned MPJPE) it
    # does not: flow 163 / 95 mm, flow+photometric 244 / 109 (photometric_sigma 16) and 180 / 98
    # (32). The striped and plaid clothes give brightness periodic minima a stripe apart, which a
    # model started a few pixels off (the fitted proportions are not the subject's) locks onto;
    # the dense flow is biased short (bench flow: 0.46-0.98 of the true motion) but has one basin.
    motion_term: str = setting("flow", "how the motion from the previous pose is measured: 'flow' "
                                "(eq. 9's dense flow residuals), 'photometric' (brightness constancy of the model's "
                                "nodes) or both, summed per node", choices=("flow", "photometric", "flow+photometric"))
    photometric_sigma: float = setting(16.0, "inlier scale of the brightness residuals, grey levels", min=1e-3)
    use_limits: bool = setting(True, "joint limits as hard box constraints")
    use_interpenetration: bool = setting(True, "non-interpenetration prior between body parts")
    interpenetration_weight: float = setting(1.0, "weight of the interpenetration prior", min=0.0)
    use_stabiliser: bool = setting(True, "sticky prior on the hard-to-observe DOFs (spine, clavicles)")
    stabiliser_weight: float = setting(0.01, "weight of each stabilised DOF's Lorentzian", min=0.0)
    stabiliser_sigma: float = setting(0.1, "width of the stabiliser's sticky core, radians", min=1e-6)

    @property
    def motion_terms(self) -> tuple[str, ...]:
        """The motion terms this config evaluates: () without use_flow, else motion_term's parts."""
        return tuple(self.motion_term.split("+")) if self.use_flow else ()

    def observation_params(self, image_width: int | None = None) -> ObservationParams:
        """The observation settings for frames `image_width` pixels wide (None: unscaled)."""
        scale = 1.0
        if image_width is not None and self.reference_width_px > 0:
            scale = image_width / self.reference_width_px
        window = max(2, int(round(self.search_window_px * scale)))
        return ObservationParams(make_potential(self.potential, self.sigma * scale, self.nu), self.k_occ,
                                 window, self.k_motion, self.edge_threshold,
                                 self.orientation_tol_deg, self.second_order_hessian, self.k_unmeasured,
                                 self.flow_sigma * scale, self.photometric_sigma)


@numba.njit(cache=True, nogil=True)
def _place_nodes(rot, org, axes_w, anchors_w, R, t, body, local, normal, part_offset, part_rotation,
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


class _PoseBuffers:
    """World forward kinematics of one evaluation, reused from call to call (B bodies, D DOFs)."""

    def __init__(self, nb: int, nd: int):
        self.rot, self.org = np.empty((nb, 3, 3)), np.empty((nb, 3))
        self.axes, self.anchors = np.empty((nd, 3)), np.empty((nd, 3))


@dataclass(frozen=True)
class _PartFrames:
    """Each body part's centre (B, 3) and camera-from-part rotation (B, 3, 3), camera frame, metres:
    the occluders of visibility and the frames of the interpenetration term."""

    centres: np.ndarray
    rotations: np.ndarray


def _model_frames(state: NodeState, parts: _PartFrames) -> tuple:
    """The camera-frame model as InterpenetrationTerm's *_frames methods take it."""
    return state.positions, parts.rotations, parts.centres, state.axes, state.anchors


@dataclass(frozen=True)
class ObjectiveBreakdown:
    """A frame objective's value split into its terms (all in the objective's units).

    observation: the likelihood's CostBreakdown; priors: the prior terms (stabiliser and any
    extra ones); interpenetration: the non-interpenetration prior (0 when disabled).
    """

    observation: CostBreakdown
    priors: float
    interpenetration: float

    @property
    def total(self) -> float:
        return self.observation.total + self.priors + self.interpenetration

    def as_dict(self) -> dict[str, float]:
        """Every term by name, the observation's terms first."""
        return {**self.observation.as_dict(), "priors": self.priors, "interpenetration": self.interpenetration}


def interpenetration_term(model: BodyModel, config: ObjectiveConfig) -> InterpenetrationTerm:
    """The non-interpenetration prior a FrameObjective of `model` under `config` uses."""
    return InterpenetrationTerm(model, weight=config.interpenetration_weight)


class FrameObjective:
    """The objective of one frame over the joint vector x (model.ndof,), objective protocol.

    model: the subject's BodyModel; camera: the sequence camera; features: this frame's
    FrameFeatures; x_prev: (D,) previous frame's pose estimate (flow anchors), or None (first frame,
    or no flow); config: ObjectiveConfig; priors: extra PriorTerms (each with dim == model.ndof).
    Attributes: dim, lower, upper ((D,), +-inf where unbounded), n_evals (cost evaluations so far,
    including those of frozen views).
    """

    def __init__(self, model: BodyModel, camera: Camera, features: FrameFeatures, x_prev: np.ndarray | None = None,
                 config: ObjectiveConfig | None = None, priors: Sequence[PriorTerm] = (), *,
                 interpenetration: InterpenetrationTerm | None = None):
        self.model, self.camera, self.features = model, camera, features
        self.config = config = config or ObjectiveConfig()
        self.dim = model.ndof
        if config.use_limits:
            self.lower, self.upper = model.lower.copy(), model.upper.copy()
        else:
            self.lower, self.upper = np.full(self.dim, -np.inf), np.full(self.dim, np.inf)
        for p in priors:
            if p.dim != self.dim:
                raise ValueError(f"prior term has dim {p.dim}, the objective {self.dim}")
        self.priors: tuple[PriorTerm, ...] = tuple(priors)
        if config.use_stabiliser:
            self.priors += (stabiliser_prior(model.spec, sigma=config.stabiliser_sigma, weight=config.stabiliser_weight),)
        self.interpenetration = None
        if config.use_interpenetration:
            # Its set-up samples every part's surface (~10 ms), so a tracker passes one term built
            # for the model once and reuses it on every frame.
            if interpenetration is None:
                interpenetration = interpenetration_term(model, config)
            elif interpenetration.model is not model or interpenetration.weight != config.interpenetration_weight:
                raise ValueError("interpenetration term was built for another model or weight")
            self.interpenetration = interpenetration
        self._R = np.ascontiguousarray(camera.R, dtype=np.float64)
        self._t = np.ascontiguousarray(camera.t, dtype=np.float64)
        self._semi_axes = np.ascontiguousarray(model.shape.values[:, :3])
        self._part_rotation = np.ascontiguousarray(model.part_rotation, dtype=np.float64)
        self._part_offset = np.ascontiguousarray(model.part_offset, dtype=np.float64)
        self._world = _PoseBuffers(len(model.body_names), self.dim)
        flow = photometric = None
        if config.motion_terms and features.has_flow and x_prev is not None:
            prev = self._state(np.asarray(x_prev, dtype=float))[0]
            if "flow" in config.motion_terms:
                flow = flow_targets(camera, features, prev.positions, prev.labels)
            if "photometric" in config.motion_terms:
                photometric = photometric_templates(camera, features, prev.positions, prev.labels)
        self.likelihood = ObservationLikelihood(camera, features, model.tree.ancestor,
                                                config.observation_params(features.image_size[0]), flow, photometric)
        # The leading nodes on bodies no DOF moves (arm8's torso and head): the same at every pose.
        self.unmoved_nodes = self.likelihood.unmoved_prefix(model.node_body)
        self.n_evals = 0

    def _state(self, x: np.ndarray) -> tuple[NodeState, _PartFrames]:
        """(NodeState, part frames), both in the camera frame, at joint vector x (D,) float64, with
        the visibility labels of that pose. The world pose goes into buffers reused by the next
        call; everything returned is fresh."""
        m = self.model
        state, parts = self._state_buffers(None)
        self._place(x, state, parts)
        labels = visibility(state.positions, state.normals, m.node_body, m.node_neighbours, parts.centres,
                            parts.rotations, self._semi_axes, self.config.contour_cos)
        return dataclasses.replace(state, labels=labels), parts

    def _state_buffers(self, labels: np.ndarray | None) -> tuple[NodeState, _PartFrames]:
        """A NodeState with `labels` and part frames whose arrays _place fills."""
        m = self.model
        n, nb = m.nnodes, len(m.body_names)
        return (NodeState(np.empty((n, 3)), np.empty((n, 3)), m.node_body, labels, np.empty((self.dim, 3)),
                          np.empty((self.dim, 3)), m.tree.is_hinge),
                _PartFrames(np.empty((nb, 3)), np.empty((nb, 3, 3))))

    def _place(self, x: np.ndarray, state: NodeState, parts: _PartFrames, first_node: int = 0) -> None:
        """Forward kinematics at x, the camera-frame nodes (from node `first_node` on), DOFs and part
        frames written into the arrays of `state` and `parts` (its labels untouched)."""
        m, w = self.model, self._world
        forward_kinematics_into(m.tree, x, w.rot, w.org, w.axes, w.anchors)
        _place_nodes(w.rot, w.org, w.axes, w.anchors, self._R, self._t, m.node_body, m.node_local,
                     m.node_local_normal, self._part_offset, self._part_rotation, state.positions, state.normals,
                     parts.centres, parts.rotations, state.axes, state.anchors, first_node)

    def _check(self, x) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=float)
        if x.shape != (self.dim,):
            raise ValueError(f"x must have shape ({self.dim},), got {x.shape}")
        return x

    def _priors_cost(self, x: np.ndarray, state: NodeState, parts: _PartFrames) -> float:
        f = sum(p.cost(x) for p in self.priors)
        if self.interpenetration is not None:
            f += self.interpenetration.cost_frames(*_model_frames(state, parts))
        return float(f)

    def _add_priors(self, x, state: NodeState, parts: _PartFrames, f, g, H):
        """The priors added to the observation term's (f, g, H); g and H are updated in place."""
        for p in self.priors:
            f = f + p.add_to(x, g, H)
        if self.interpenetration is not None:
            f = f + self.interpenetration.add_frames_to(*_model_frames(state, parts), g, H)
        return float(f), g, H

    def cost(self, x: np.ndarray) -> float:
        x = self._check(x)
        self.n_evals += 1
        state, parts = self._state(x)
        return float(self.likelihood.cost(state)) + self._priors_cost(x, state, parts)

    def cost_grad_hess(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        x = self._check(x)
        self.n_evals += 1
        state, parts = self._state(x)
        f, g, H = self.likelihood.cost_grad_hess(state)
        return self._add_priors(x, state, parts, f, g, H)

    def breakdown(self, x: np.ndarray) -> "ObjectiveBreakdown":
        """The full cost at x (labels and edges re-associated there) split into its terms."""
        x = self._check(x)
        state, parts = self._state(x)
        obs = self.likelihood.breakdown(state, self.likelihood.associate(state))
        inter = 0.0 if self.interpenetration is None else self.interpenetration.cost_frames(
            *_model_frames(state, parts))
        return ObjectiveBreakdown(obs, float(sum(p.cost(x) for p in self.priors)), float(inter))

    def freeze(self, x: np.ndarray) -> "FrozenFrameObjective":
        """This objective with the node labels and edge assignments of pose x held fixed."""
        x = self._check(x)
        state, parts = self._state(x)
        return FrozenFrameObjective(self, x, state.labels, self.likelihood.associate(state), (state, parts))


class FrozenFrameObjective:
    """A FrameObjective with labels (N,) and Associations fixed at the anchor pose `x_anchor` (D,).

    Objective protocol (dim, lower, upper, cost, cost_grad_hess), smooth in x: visibility and the
    edge search are not re-run, so an evaluation is forward kinematics, node placement and the
    likelihood kernel. At x_anchor it equals the full objective.
    """

    def __init__(self, parent: FrameObjective, x_anchor: np.ndarray, labels: np.ndarray, assoc: Associations,
                 anchor_state: tuple[NodeState, _PartFrames] | None = None):
        self.parent, self.x_anchor, self.labels, self.assoc = parent, x_anchor.copy(), labels, assoc
        self._anchor_bytes = self.x_anchor.tobytes()
        self.dim, self.lower, self.upper = parent.dim, parent.lower, parent.upper
        self._at_anchor: tuple[float, np.ndarray, np.ndarray] | None = None
        # The anchor's node state, when the caller has it (freeze): the first evaluation, at the
        # anchor, then needs no forward kinematics.
        self._anchor_state = anchor_state
        # Every other evaluation places the model into one scratch state: nothing of it outlives
        # the evaluation, and allocating it would cost a sixth of an arm8 evaluation.
        self._scratch = parent._state_buffers(labels)
        # The scratch state's unmoved nodes are placed by its first use only: they never move.
        self._scratch_from = 0
        self._prefix: tuple[int, float] | None = None  # the unmoved nodes' cost, after the first evaluation

    def _run(self, x: np.ndarray, derivs: bool, at_anchor: bool = False):
        p = self.parent
        x = p._check(x)
        p.n_evals += 1
        if at_anchor and self._anchor_state is not None:
            state, parts = self._anchor_state
        else:
            state, parts = self._scratch
            p._place(x, state, parts, self._scratch_from)
            self._scratch_from = p.unmoved_nodes
        f, g, H, self._prefix = p.likelihood.evaluate_resumed(state, self.assoc, derivs, self._prefix, p.unmoved_nodes)
        if not derivs:
            return float(f) + p._priors_cost(x, state, parts)
        return p._add_priors(x, state, parts, f, g, H)

    def _is_anchor(self, x) -> bool:
        # The same bytes, so the same evaluation to the bit; a fifth of the cost of an array
        # comparison, which ran once per evaluation.
        a = self.x_anchor
        return (isinstance(x, np.ndarray) and x.dtype == a.dtype and x.shape == a.shape
                and x.tobytes() == self._anchor_bytes)

    def cost(self, x: np.ndarray) -> float:
        at_anchor = self._is_anchor(x)
        if at_anchor and self._at_anchor is not None:
            return self._at_anchor[0]
        return self._run(x, False, at_anchor)

    def cost_grad_hess(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        # The anchor's evaluation is kept: every IRLS round starts its optimizer run there.
        at_anchor = self._is_anchor(x)
        if at_anchor and self._at_anchor is not None:
            f, g, H = self._at_anchor
            return f, g.copy(), H.copy()
        out = self._run(x, True, at_anchor)
        if at_anchor:
            self._at_anchor = (out[0], out[1].copy(), out[2].copy())
        return out


@dataclass(frozen=True)
class FitSettings(Settings):
    """Schedule of the IRLS fit (fit_frame): each round minimises a smooth frozen cost (labels and
    edge assignments held), so a few Gauss-Newton steps suffice per round."""

    max_rounds: int = setting(6, "re-associations at most", min=1)
    round_iter: int = setting(6, "optimizer iterations per round", min=1)
    ftol: float = setting(1e-4, "a round stops when an accepted step lowers the cost by less than this "
                          "fraction of the cost", min=0.0)
    step_tol: float = setting(1e-3, "radians / metres: a round that moves no DOF by more than this ends the fit",
                              min=0.0)
    lam0: float = setting(1e-4, "initial Marquardt damping (the frozen cost is close to quadratic near the "
                          "anchor, so little damping is needed)", min=0.0)


def fit_frame(objective: FrameObjective, x0: np.ndarray, *, settings: FitSettings | None = None,
              max_cost_evals: int | None = None) -> OptimizeResult:
    """IRLS local fit of a frame objective from x0: minimise the frozen cost (labels and edge
    assignments of the current pose), re-associate at the result, and repeat while the full cost
    decreases, at most settings.max_rounds times.

    Returns an OptimizeResult whose cost, gradient, Hessian and covariance are those of the full
    objective at x (the frozen view anchored there); iterations and cost_evals add up all rounds
    (cost_evals counts every evaluation, the re-associations included); status is that of the
    last round's optimizer run.
    """
    s = settings or FitSettings()
    budget = np.inf if max_cost_evals is None else int(max_cost_evals)
    x = np.clip(np.asarray(x0, dtype=float), objective.lower, objective.upper)
    frozen = objective.freeze(x)
    start = objective.n_evals
    f, g, H = frozen.cost_grad_hess(x)
    iterations, status = 0, Status.MAX_ITERATIONS
    for _ in range(s.max_rounds):
        left = budget - (objective.n_evals - start)
        if left < 2:
            status = Status.MAX_EVALS
            break
        # One evaluation of the budget stays reserved for the re-association at the round's end.
        res = minimize(frozen, x, max_iter=s.round_iter, ftol=s.ftol, lam0=s.lam0,
                       max_cost_evals=None if np.isinf(left) else int(left) - 1)
        iterations += res.iterations
        status = res.status
        if res.status is Status.NOT_FINITE or not res.cost < f:
            break
        moved = float(np.max(np.abs(res.x - x)))
        candidate = objective.freeze(res.x)
        f_new, g_new, H_new = candidate.cost_grad_hess(res.x)
        if not f_new < f:
            break  # the re-associated cost did not go down: keep the last pose
        x, frozen, f, g, H = res.x, candidate, f_new, g_new, H_new
        if moved <= s.step_tol:
            break
    lo, hi = objective.lower, objective.upper
    active = (lo == hi) | ((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0))
    return OptimizeResult(x, float(f), g, H, active, iterations,
                          objective.n_evals - start, status)
