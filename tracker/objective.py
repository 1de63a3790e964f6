"""The per-frame objective the optimizer and the search algorithms minimise (paper eqs. 3-4).

f(x) = f_o(x) + f_p(x): the robust observation term of tracker.likelihood at the pose x, plus the
model priors of tracker.priors and tracker.interpenetration (sticky stabilisers on the
hard-to-observe DOFs, non-interpenetration when enabled), plus any extra prior terms the caller
passes (e.g. a temporal prior). Joint limits are hard box constraints: `lower`/`upper`, enforced
by the optimizer, all infinite when the config disables them.

One evaluation runs forward kinematics, node placement and visibility, then the fused likelihood
kernel. The flow term needs where each node was in the previous frame: `x_prev`, the previous
frame's pose estimate (the flow itself, from the previous frame to this one, is in `features`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from tracker.body_model import BodyModel
from tracker.camera import Camera, cam_to_world
from tracker.errors import InputError
from tracker.features import FrameFeatures
from tracker.interpenetration import InterpenetrationTerm
from tracker.kinematics import Pose
from tracker.likelihood import NodeState, ObservationLikelihood, ObservationParams, flow_targets, node_state
from tracker.priors import PriorTerm, stabiliser_prior
from tracker.robust import POTENTIALS, make_potential
from tracker.visibility import view_nodes


def _setting(default, doc: str, *, min=None, max=None, choices=None):
    return dataclasses.field(default=default, metadata={"doc": doc, "min": min, "max": max, "choices": choices})


@dataclass(frozen=True)
class ObjectiveConfig:
    """Everything that defines a frame objective (a variant's [objective] table)."""

    potential: str = _setting("lorentzian", "robust potential of the observation term", choices=tuple(POTENTIALS))
    sigma: float = _setting(4.0, "inlier scale of the potential, pixels", min=1e-3)
    nu: float = _setting(1.0, "outlier weight nu (back-facing cost; rho'(0) = nu / sigma^2)", min=1e-9)
    k_occ: float = _setting(1.2, "occluded-node cost, in units of nu (> 1)", min=1.0)
    search_window_px: int = _setting(15, "half-length of the edge search along contour normals, pixels",
                                     min=1, max=100)
    k_motion: float = _setting(0.3, "edge weight W = 1 - k S_p (motion-boundary emphasis)", min=0.0, max=1.0)
    edge_threshold: float = _setting(0.3, "minimum edge energy of a match", min=0.0, max=1.0)
    orientation_tol_deg: float = _setting(45.0, "largest angle between a match's gradient and the contour normal",
                                          min=0.0, max=90.0)
    contour_cos: float = _setting(0.2, "|cos(normal, ray)| below which a visible node is on the contour",
                                  min=0.0, max=1.0)
    second_order_hessian: bool = _setting(False, "clamped rho' + 2 s rho'' weights instead of IRLS rho'")
    use_flow: bool = _setting(True, "flow residuals for visible interior nodes")
    use_limits: bool = _setting(True, "joint limits as hard box constraints")
    use_interpenetration: bool = _setting(True, "non-interpenetration prior between body parts")
    interpenetration_weight: float = _setting(1.0, "weight of the interpenetration prior", min=0.0)
    use_stabiliser: bool = _setting(True, "sticky prior on the hard-to-observe DOFs (spine, clavicles)")
    stabiliser_weight: float = _setting(0.01, "weight of each stabilised DOF's Lorentzian", min=0.0)
    stabiliser_sigma: float = _setting(0.1, "width of the stabiliser's sticky core, radians", min=1e-6)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value, meta = getattr(self, f.name), f.metadata
            choices, lo, hi = meta["choices"], meta["min"], meta["max"]
            if choices is not None and value not in choices:
                raise InputError("objective config", f.name, f"one of {', '.join(choices)}; got {value!r}")
            if (lo is not None and not value >= lo) or (hi is not None and not value <= hi):
                raise InputError("objective config", f.name, f"a value in [{lo}, {hi}], got {value!r}")

    def observation_params(self) -> ObservationParams:
        return ObservationParams(make_potential(self.potential, self.sigma, self.nu), self.k_occ,
                                 self.search_window_px, self.k_motion, self.edge_threshold,
                                 self.orientation_tol_deg, self.second_order_hessian)


class FrameObjective:
    """The objective of one frame over the joint vector x (model.ndof,), objective protocol.

    model: the subject's BodyModel; camera: the sequence camera; features: this frame's
    FrameFeatures; x_prev: (D,) previous frame's pose estimate (flow anchors), or None (first frame,
    or no flow); config: ObjectiveConfig; priors: extra PriorTerms (each with dim == model.ndof).
    Attributes: dim, lower, upper ((D,), +-inf where unbounded), n_evals (cost evaluations so far).
    """

    def __init__(self, model: BodyModel, camera: Camera, features: FrameFeatures, x_prev: np.ndarray | None = None,
                 config: ObjectiveConfig | None = None, priors: Sequence[PriorTerm] = ()):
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
        self.interpenetration = (InterpenetrationTerm(model, weight=config.interpenetration_weight)
                                 if config.use_interpenetration else None)
        flow = None
        if config.use_flow and features.has_flow and x_prev is not None:
            prev = self._state(np.asarray(x_prev, dtype=float))[0]
            flow = flow_targets(camera, features, prev.positions, prev.labels)
        self.likelihood = ObservationLikelihood(camera, features, model.tree.ancestor, config.observation_params(), flow)
        self.n_evals = 0

    def _state(self, x: np.ndarray) -> tuple[NodeState, Pose, np.ndarray]:
        """(NodeState in the camera frame, Pose, world node positions (N, 3)) at joint vector x."""
        pose = self.model.forward(x)
        view = view_nodes(self.model, pose, self.camera, self.config.contour_cos)
        pos_w = cam_to_world(self.camera.T_cam_world, view.positions_cam)
        return node_state(view, pose, self.model.node_body, self.camera), pose, pos_w

    def _check(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.dim,):
            raise ValueError(f"x must have shape ({self.dim},), got {x.shape}")
        return x

    def cost(self, x: np.ndarray) -> float:
        x = self._check(x)
        self.n_evals += 1
        state, pose, pos_w = self._state(x)
        f = self.likelihood.cost(state)
        if self.interpenetration is not None:
            f += self.interpenetration.cost_pose(pose, pos_w)
        return float(f + sum(p.cost(x) for p in self.priors))

    def cost_grad_hess(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        x = self._check(x)
        self.n_evals += 1
        state, pose, pos_w = self._state(x)
        f, g, H = self.likelihood.cost_grad_hess(state)
        terms = [p.evaluate(x) for p in self.priors]
        if self.interpenetration is not None:
            terms.append(self.interpenetration.evaluate_pose(pose, pos_w))
        for fp, gp, Hp in terms:
            f, g, H = f + fp, g + gp, H + Hp
        return float(f), g, H
