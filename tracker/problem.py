"""What a search algorithm needs from the world: the TrackingProblem protocol.

A tracker never touches images, cameras or files. Per frame t it asks the problem for an objective
(the negative log posterior of the state given frame t: observation likelihood plus priors, with the
shared objective protocol: dim, lower, upper, cost(x), cost_grad_hess(x)), runs the problem's local
optimizer from seeds it chooses, and maps states to 3D joints in the camera frame. Toy problems in
the tests and the image pipeline (ImageTrackingProblem, below) implement the same protocol, so
every algorithm is developed and tested without a renderer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from tracker.optimizer import Objective


class LocalOptimum(Protocol):
    """What a search algorithm reads of a local optimization result (tracker.optimizer.OptimizeResult).

    x: (D,) end point; cost: its objective value; covariance: (D, D) inverse Hessian on the free
    variables (zero rows/columns for DOFs held at a joint limit); cost_evals: evaluations spent.
    """

    x: np.ndarray
    cost: float
    covariance: np.ndarray
    cost_evals: int


@dataclass(frozen=True)
class InitialState:
    """The tracker's starting distribution.

    x: (D,) the best estimate and cov: (D, D) its covariance (same units squared): what a
    single-hypothesis tracker starts from. alternatives: further interpretations of frame 0 (the
    monocular near-ties, e.g. limbs sloped forward or backward) as (x (D,), cov (D, D), weight)
    triples; `best_weight` is x's own weight (the weights of all components sum to one). A mixture
    tracker starts from all of them (`components`).
    """

    x: np.ndarray
    cov: np.ndarray
    alternatives: tuple[tuple[np.ndarray, np.ndarray, float], ...] = ()
    best_weight: float = 1.0

    def components(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, D) means, (K, D, D) covariances and (K,) weights of the first mixture, the best first."""
        means = [np.asarray(self.x, float)] + [np.asarray(a[0], float) for a in self.alternatives]
        covs = [np.asarray(self.cov, float)] + [np.asarray(a[1], float) for a in self.alternatives]
        weights = np.array([self.best_weight] + [float(a[2]) for a in self.alternatives])
        return np.stack(means), np.stack(covs), weights


class TrackingProblem(Protocol):
    """The world as a search algorithm sees it.

    dim: D, the state dimension (MuJoCo qpos order for body models). num_frames: T. fps: frames per
    second (scales the dynamics noise). linear_dofs: (D,) bool, True for translations in metres, False
    for angles in radians. joint_names: the J joints of joints_cam. limbs: (parent, child) joint-index
    pairs that may flip in depth. bounds: (lower, upper) (D,) each, the box the objectives enforce
    (+-inf where unbounded or when limits are switched off).
    """

    dim: int
    num_frames: int
    fps: float
    linear_dofs: np.ndarray
    joint_names: tuple[str, ...]
    limbs: tuple[tuple[int, int], ...]

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]: ...

    def initial_state(self) -> InitialState:
        """The initialization's estimate at frame 0, its covariance and alternatives (the first mixture)."""

    def objective(self, t: int, reference: np.ndarray | None) -> Objective:
        """The objective of frame t (0 <= t < num_frames), one static energy for all hypotheses.

        `reference` is the previous frame's point estimate (None at t = 0): motion cues such as the
        optical-flow term transport its projection into frame t.
        """

    def optimize(self, objective: Objective, x0: np.ndarray, max_cost_evals: int) -> LocalOptimum:
        """Local constrained optimization of `objective` from x0 spending at most max_cost_evals."""

    def joints_cam(self, x: np.ndarray) -> np.ndarray:
        """(J, 3) joint centres of state x, metres, camera frame."""

    def joints_cam_jacobian(self, x: np.ndarray) -> np.ndarray:
        """(J, 3, D) derivative of joints_cam(x) with respect to x (metres per state unit)."""


class ImageTrackingProblem:
    """The TrackingProblem of a sequence folder: frames, camera and clicks in, FrameObjectives out.

    Construction runs the initialization (section 5) on frame 0's clicks and image: it fits the
    subject's body model (kept for the whole run) and gives the initial state, its covariance and the
    other initial hypotheses (tracker.initialization.InitHypothesis). Frame
    t's objective is tracker.objective.FrameObjective over that model with the frame's features
    (edges, and the flow from frame t-1) and the variant's ObjectiveConfig; its flow anchors are the
    `reference` state. Features are computed once per frame, in order, the next frame's ahead. It
    reads only what tracker.sequence_input exposes (never gt.npz).

    Local optimization is tracker.objective.fit_frame, the IRLS fit (frozen labels and edge
    assignments, re-associated between rounds): the full cost is only piecewise smooth, and
    Levenberg-Marquardt on it creeps along in tiny steps until its iteration cap, spending several
    times the evaluations and often ending farther from the true pose.

    sequence: the SequenceInput; config: the variant's ObjectiveConfig; rng: the initialization's
    random stream (its perturbed starts); fit: the IRLS schedule of each local optimization;
    prefetch: extract frame t+1's features in the background while frame t is searched
    (tracker.feature_stream; the results are the same either way). oracle: a
    tracker.feature_stream.FeatureOracle for diagnostic runs (None: every feature measured).
    """

    def __init__(self, sequence, config, *, rng: np.random.Generator, fit=None, prefetch: bool = True,
                 oracle=None):
        # Imported here so the search algorithms (and their toy-problem tests) need no image stack.
        from tracker.body_model import BodyModel
        from tracker.feature_stream import FeatureStream
        from tracker.features import FeatureConfig, FeatureExtractor
        from tracker.initialization import initialize
        from tracker.skeleton import skeleton

        from tracker.objective import FitSettings

        self.sequence, self.config = sequence, config
        self.fit = fit if fit is not None else FitSettings()
        self.camera = sequence.camera
        spec = skeleton(sequence.body_model)
        # The brightness images are only read by the photometric motion term.
        intensity = "photometric" in config.motion_terms
        self._features = FeatureStream(sequence.frame, sequence.num_frames,
                                       FeatureExtractor(FeatureConfig(intensity=intensity), self.camera.image_size),
                                       prefetch=prefetch, oracle=oracle)
        self._interpenetration = None  # built on first use, shared by every frame's objective
        self.init_result = initialize(BodyModel(spec), self.camera, sequence.init, self.features(0), rng=rng)
        self.model = self.init_result.model
        self.dim, self.num_frames, self.fps = self.model.ndof, sequence.num_frames, sequence.fps
        self.linear_dofs = np.array([j.kind == "slide" for j in spec.joints])
        self.joint_names = tuple(sequence.joint_names)
        self.limbs = tuple((self.joint_names.index(p), self.joint_names.index(c)) for p, c in sequence.limbs)
        if config.use_limits:
            self._bounds = (self.model.lower.copy(), self.model.upper.copy())
        else:
            self._bounds = (np.full(self.dim, -np.inf), np.full(self.dim, np.inf))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self._bounds

    def features(self, t: int):
        """FrameFeatures of frame t (with the flow from frame t-1 when t > 0)."""
        return self._features.get(t)

    def initial_state(self) -> InitialState:
        best, *rest = self.init_result.hypotheses
        return InitialState(np.asarray(best.q, float), np.asarray(best.covariance, float),
                            tuple((h.q, h.covariance, h.weight) for h in rest), best.weight)

    def objective(self, t: int, reference: np.ndarray | None) -> Objective:
        from tracker.objective import FrameObjective, interpenetration_term

        if self._interpenetration is None and self.config.use_interpenetration:
            self._interpenetration = interpenetration_term(self.model, self.config)
        return FrameObjective(self.model, self.camera, self.features(t), reference, self.config,
                              interpenetration=self._interpenetration)

    def optimize(self, objective: Objective, x0: np.ndarray, max_cost_evals: int) -> LocalOptimum:
        from tracker.objective import fit_frame

        return fit_frame(objective, x0, settings=self.fit, max_cost_evals=max_cost_evals)

    def joints_cam(self, x: np.ndarray) -> np.ndarray:
        m = self.model
        return self.camera.world_to_cam(m.keypoints(m.forward(np.asarray(x, float))))

    def joints_cam_jacobian(self, x: np.ndarray) -> np.ndarray:
        return np.einsum("ij,kjd->kid", self.camera.R, self.model.keypoint_jacobian(np.asarray(x, float)))
