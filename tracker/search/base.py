"""The steppable Tracker interface shared by every search algorithm, and its typed results.

A tracker owns a TrackingProblem, its algorithm settings, the dynamics, a budget and a numpy
Generator. `step(t)` processes frame t (frames in order, starting at 0) and returns a FrameEstimate;
the frame's objective is built around the previous point estimate (the reference for motion cues
such as optical flow). Frame 0 is the initialization's own frame: the optimizing trackers report
the initial distribution there (see `_first_frame`) and search from frame 1 on. `run()` steps through the whole sequence. Each step records a frozen
StepStats (modes, samples, distinct minima, cost evaluations, wall time) in `stats`: statistics are
data, never printed.

Budget semantics are the same for every algorithm: at most `evals_per_frame` objective evaluations
per frame (a local optimization counts the evaluations it reports; a particle weight counts one), and
at most `evals_per_optimization` for any single local optimization.

Settings dataclasses declare their allowed values in field metadata (tracker.settings.setting) and
check them at construction (tracker.settings.Settings).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable

import numpy as np

from tracker.mixture import GaussianMixture
from tracker.optimizer import Objective
from tracker.problem import LocalOptimum, TrackingProblem
from tracker.settings import Settings, setting


@dataclass(frozen=True)
class BudgetConfig(Settings):
    """Objective evaluations allowed per frame and per local optimization."""

    evals_per_frame: int = setting(1500, "objective evaluations per frame, all work included", min=1)
    evals_per_optimization: int = setting(60, "objective evaluations per local optimization", min=1)


@dataclass(frozen=True)
class DynamicsConfig(Settings):
    """The dynamical prior p(x_t | x_{t-1}).

    'diffusion' is the paper's trivial driftless diffusion: x_t = x_{t-1} + w. 'constant_velocity'
    adds each mode's last displacement (damped). w ~ N(0, diag(std^2)) with std per frame =
    typical speed / fps: rot_speed_rad_s for angles, trans_speed_m_s for translations.
    """

    # css with 'constant_velocity' (damping 0.8), paired to the diffusion (sequence seeds 0-5, mm ± SE),
    # from the truth: body-complex-dark -14.6 ± 11.7 (seeds 0-11: -9.9 ± 6.7, lower on 7 of 12;
    # tracked 0.57 -> 0.70), arm-clutter +2.1 ± 11.0, ci-arm +1.0 ± 3.4, body-pivot-clutter
    # +1.1 ± 2.7, ci-body -0.9 ± 1.5; from the clicks: arm-clutter +11.9 ± 17.5 (tracked 0.69 ->
    # 0.60), body-complex-dark +3.5 ± 2.9, body-pivot-clutter +1.7 ± 1.4, ci-arm -1.4 ± 1.8, ci-body
    # +0.7 ± 2.3. Within the spread, so css keeps the paper's diffusion. Under the aperture-weighted
    # flow residual (ObjectiveConfig.flow_aperture_noise 12), from the truth (seeds 0-5): ci-arm
    # -4.4 ± 2.5 (lower on 5 of 6), arm-clutter -12.3 ± 11.7, body-complex-dark +4.1 ± 2.4,
    # body-pivot-clutter +1.7 ± 1.3, ci-body -0.1 ± 1.5: within the spread again.
    model: str = setting("diffusion", "dynamical model", choices=("diffusion", "constant_velocity"))
    # The generated motions' joint speeds have their 90th percentile at 0.5-2.2 rad/s (the moving
    # angles of the five CI and paper scenes, seeds 0-5, per scene). Twice 1.5 (wider proposals,
    # and a prior density that charges a fast-moving mode less) is no better: css from the truth,
    # sequence seeds 0-5, paired (mm ± SE), arm-clutter +10 ± 9 (lower on 1 of 6),
    # body-complex-dark +3.4 ± 3.0 (1 of 6), body-pivot-clutter +3.2 ± 3.9, ci-body +1.9 ± 1.4,
    # ci-arm -0.1 ± 2.6.
    rot_speed_rad_s: float = setting(1.5, "typical joint angular speed (rad/s): diffusion noise", min=0.0)
    trans_speed_m_s: float = setting(0.5, "typical root speed (m/s): diffusion noise", min=0.0)
    velocity_damping: float = setting(0.8, "fraction of the last displacement kept (constant_velocity)",
                                      min=0.0, max=1.0)

    def noise_std(self, linear_dofs: np.ndarray, fps: float) -> np.ndarray:
        """(D,) per-frame standard deviation of the process noise."""
        return per_dof(linear_dofs, self.rot_speed_rad_s, self.trans_speed_m_s) / fps

    def predict_means(self, means: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """(K, D) predicted means from (K, D) means and their last per-frame displacements."""
        if self.model == "constant_velocity":
            return means + self.velocity_damping * velocities
        return means.copy()


def per_dof(linear_dofs: np.ndarray, angular: float, linear: float) -> np.ndarray:
    """(D,) vector holding `linear` on translation DOFs (metres) and `angular` on the others (radians)."""
    return np.where(np.asarray(linear_dofs, bool), float(linear), float(angular))


@dataclass(frozen=True)
class FrameEstimate:
    """A tracker's output for frame t.

    modes: the posterior mixture, K modes in decreasing weight order (means (K, D), covs (K, D, D),
    weights (K,)). costs: (K,) objective value at each mode. joints_cam: (K, J, 3) joints of each mode,
    metres, camera frame. estimate_x: (D,) the point estimate (the best mode, or a particle filter's
    weighted mean); estimate_joints_cam: (J, 3) its joints, metres, camera frame.
    """

    t: int
    modes: GaussianMixture
    costs: np.ndarray
    joints_cam: np.ndarray
    estimate_x: np.ndarray
    estimate_joints_cam: np.ndarray


@dataclass(frozen=True)
class StepStats:
    """Statistics of one step: live modes, proposal samples, distinct minima, evaluations, seconds."""

    t: int
    modes: int
    samples: int
    distinct_minima: int
    cost_evals: int
    time_s: float


@dataclass(frozen=True)
class TrackResult:
    """A whole run: one FrameEstimate and one StepStats per frame, in frame order."""

    frames: tuple[FrameEstimate, ...]
    stats: tuple[StepStats, ...]


@dataclass(frozen=True)
class SearchOutcome:
    """What an algorithm's `_search` returns to the base: the estimate and its sampling counts."""

    estimate: FrameEstimate
    samples: int
    distinct_minima: int


class Tracker(ABC):
    """A steppable tracker over a TrackingProblem (see the module docstring for budget semantics)."""

    def __init__(self, problem: TrackingProblem, settings, dynamics: DynamicsConfig, budget: BudgetConfig,
                 rng: np.random.Generator):
        self.problem, self.settings, self.dynamics, self.budget, self.rng = problem, settings, dynamics, budget, rng
        self.stats: list[StepStats] = []
        self._evals = 0
        self._next_t = 0
        self._reference: np.ndarray | None = None

    # --- the interface ---------------------------------------------------------------------------
    def step(self, t: int) -> FrameEstimate:
        """Process frame t; frames must come in order 0, 1, 2, ..."""
        if t != self._next_t:
            raise ValueError(f"frames must be stepped in order: expected {self._next_t}, got {t}")
        self._evals = 0
        start = time.perf_counter()
        anchors = self._anchors() if t > 0 else None
        if anchors is not None:
            self.problem.prepare(t, anchors)
        objective = self.problem.objective(t, self._reference, self._prediction() if t > 0 else None)
        out = self._first_frame(objective) if t == 0 else self._search(t, objective)
        elapsed = time.perf_counter() - start
        self.stats.append(StepStats(t, out.estimate.modes.size, out.samples, out.distinct_minima,
                                    self._evals, elapsed))
        self._next_t = t + 1
        self._reference = out.estimate.estimate_x
        return out.estimate

    def run(self, progress: Callable[[StepStats], None] | None = None) -> TrackResult:
        """Track every frame of the problem; `progress` is called with each frame's StepStats."""
        frames = []
        for t in range(self._next_t, self.problem.num_frames):
            frames.append(self.step(t))
            if progress is not None:
                progress(self.stats[-1])
        return TrackResult(tuple(frames), tuple(self.stats))

    def _prediction(self) -> np.ndarray | None:
        """Where the tracker expects the state whose previous value is the reference: a motion
        measurement may start there (ObjectiveConfig.lk_guess). None (the default): no expectation."""
        return None

    def _anchors(self) -> np.ndarray | None:
        """(K, D) previous states frame t's objectives will be built on, when there are several
        (the problem may then measure what they share at once: TrackingProblem.prepare), else None
        (the default: one objective per frame, built on the reference)."""
        return None

    def _first_frame(self, objective: Objective) -> SearchOutcome:
        """Frame 0. By default the frame is searched like any other (a particle filter weights its
        initial cloud by frame 0's likelihood, as a Bayes filter does). The optimizing trackers
        override it to report the initialization itself: that is already the local optimum of frame
        0's joint clicks and image contour, and searching frame 0's image cost again without the
        clicks only throws the clicks' evidence away."""
        return self._search(0, objective)

    @abstractmethod
    def _search(self, t: int, objective: Objective) -> SearchOutcome:
        """The algorithm's work for frame t > 0 (evaluations go through `_optimize` and `_costs`)."""

    # --- budgeted access to the problem ----------------------------------------------------------
    @property
    def remaining_evals(self) -> int:
        return self.budget.evals_per_frame - self._evals

    def _optimize(self, objective: Objective, x0: np.ndarray, max_evals: int | None = None) -> LocalOptimum:
        """One budgeted local optimization from x0; `max_evals` lowers the per-optimization cap."""
        cap = min(self.budget.evals_per_optimization, self.remaining_evals)
        if max_evals is not None:
            cap = min(cap, max_evals)
        cap = max(1, cap)
        res = self.problem.optimize(objective, x0, cap)
        self._evals += int(res.cost_evals)
        return res

    def _costs(self, objective: Objective, xs: np.ndarray) -> np.ndarray:
        """(N,) objective values at the (N, D) states `xs`; each counts one evaluation."""
        self._evals += len(xs)
        return np.array([objective.cost(x) for x in xs], dtype=float)

    def _estimate(self, t: int, modes: GaussianMixture, costs: np.ndarray,
                  estimate_x: np.ndarray | None = None) -> FrameEstimate:
        """A FrameEstimate whose point estimate is `estimate_x`, else the highest-weight mode."""
        joints = np.stack([self.problem.joints_cam(x) for x in modes.means])
        if estimate_x is None:
            best = int(np.argmax(modes.weights))
            return FrameEstimate(t, modes, costs, joints, modes.means[best].copy(), joints[best].copy())
        return FrameEstimate(t, modes, costs, joints, estimate_x, self.problem.joints_cam(estimate_x))
