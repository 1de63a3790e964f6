"""Single-hypothesis trackers: one local optimization per frame from the predicted previous estimate.

These are the paper's "Gaussian single mode" (least squares, no constraints), "robust single mode"
and "robust single mode with joint limits" trackers (section 6); which one is decided by the
variant's objective settings, not here. The reported covariance is the optimizer's inverse Hessian,
bounded like the mixture trackers' so the output is comparable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.mixture import GaussianMixture, regularize_covariance
from tracker.optimizer import Objective
from tracker.sampling import project_to_bounds
from tracker.search.base import SearchOutcome, Tracker, per_dof
from tracker.settings import Settings, setting


@dataclass(frozen=True)
class SingleConfig(Settings):
    """Settings of the single-hypothesis tracker."""

    temperature: float = setting(1.0, "T: cost = T * negative log likelihood (reported covariance T H^-1)",
                                 min=1e-12)
    cov_min_std_rad: float = setting(0.005, "floor on the reported angular standard deviation", min=1e-9)
    cov_min_std_m: float = setting(0.002, "floor on the reported translational standard deviation", min=1e-9)
    cov_max_std_rad: float = setting(0.5, "ceiling on the reported angular standard deviation", min=1e-9)
    cov_max_std_m: float = setting(0.3, "ceiling on the reported translational standard deviation", min=1e-9)


class SingleTracker(Tracker):
    settings: SingleConfig

    def __init__(self, problem, settings: SingleConfig, dynamics, budget, rng):
        super().__init__(problem, settings, dynamics, budget, rng)
        lin = problem.linear_dofs
        self._floor = per_dof(lin, settings.cov_min_std_rad, settings.cov_min_std_m)
        self._ceiling = per_dof(lin, settings.cov_max_std_rad, settings.cov_max_std_m)
        self._lower, self._upper = problem.bounds
        self.x = np.asarray(problem.initial_state().x, float)
        self.velocity = np.zeros(problem.dim)

    def _prediction(self) -> np.ndarray | None:
        return self.x + self.velocity if np.any(self.velocity != 0) else None

    def _first_frame(self, objective: Objective) -> SearchOutcome:
        cost = self._costs(objective, self.x[None])
        cov = regularize_covariance(np.asarray(self.problem.initial_state().cov, float), self._floor, self._ceiling)
        return SearchOutcome(self._estimate(0, GaussianMixture.single(self.x, cov), cost), 1, 1)

    def _search(self, t: int, objective: Objective) -> SearchOutcome:
        x0 = self.dynamics.predict_means(self.x[None], self.velocity[None])[0]
        res = self._optimize(objective, project_to_bounds(x0, self._lower, self._upper))
        x = np.asarray(res.x, float)
        if not (np.isfinite(res.cost) and np.all(np.isfinite(x))):
            # A diverged optimization keeps the previous estimate (the track is lost, not fabricated).
            x, cost = self.x.copy(), float(self._costs(objective, self.x[None])[0])
        else:
            cost = float(res.cost)
        raw = np.asarray(res.covariance, float)
        raw = self.settings.temperature * raw if np.all(np.isfinite(raw)) else np.zeros((x.size, x.size))
        cov = regularize_covariance(raw, self._floor, self._ceiling)
        self.velocity = x - self.x
        self.x = x
        modes = GaussianMixture.single(x, cov)
        return SearchOutcome(self._estimate(t, modes, np.array([cost])), 1, 1)
