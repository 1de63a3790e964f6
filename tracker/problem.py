"""What a search algorithm needs from the world: the TrackingProblem protocol.

A tracker never touches images, cameras or files. Per frame t it asks the problem for an objective
(the negative log posterior of the state given frame t: observation likelihood plus priors, with the
shared objective protocol: dim, lower, upper, cost(x), cost_grad_hess(x)), runs the problem's local
optimizer from seeds it chooses, and maps states to 3D joints in the camera frame. Toy problems in
the tests and the image pipeline (tracker.image_problem.ImageTrackingProblem) implement the same protocol, so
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

    def objective(self, t: int, reference: np.ndarray | None, predicted: np.ndarray | None = None) -> Objective:
        """The objective of frame t (0 <= t < num_frames), one static energy for all hypotheses.

        `reference` is the previous frame's point estimate (None at t = 0): motion cues such as the
        optical-flow term transport its projection into frame t. `predicted`: where the tracker
        expects that state now (its last motion carried on), or None; a motion measurement may
        start its search there.
        """

    def prepare(self, t: int, references: np.ndarray) -> None:
        """Frame t's objectives are about to be built on each of `references` (K, D): a problem may
        measure now, in one go, what they will ask of frame t's features. It changes no objective,
        so doing nothing is a valid implementation."""

    def optimize(self, objective: Objective, x0: np.ndarray, max_cost_evals: int) -> LocalOptimum:
        """Local constrained optimization of `objective` from x0 spending at most max_cost_evals."""

    def joints_cam(self, x: np.ndarray) -> np.ndarray:
        """(J, 3) joint centres of state x, metres, camera frame."""

    def joints_cam_jacobian(self, x: np.ndarray) -> np.ndarray:
        """(J, 3, D) derivative of joints_cam(x) with respect to x (metres per state unit)."""
