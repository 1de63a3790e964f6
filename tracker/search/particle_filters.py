"""Sampling-only baselines: CONDENSATION and the annealed particle filter (no local optimization).

Condensation (Isard & Blake 1998) is the bootstrap particle filter: resample by weight, move every
particle through the dynamics with inflated noise (the inflation is what lets it follow motion the
dynamics do not predict), project onto the joint limits, weight by the likelihood exp(-cost / T).

The annealed particle filter (Deutscher, Blake & Reid 2000) runs L layers per frame on the same
budget: layer m weights the particles by exp(-beta_m cost) with beta_m chosen so that about
`survival` of them would survive resampling (effective sample size / N), resamples, and diffuses with
noise whose variance shrinks geometrically from layer to layer, so the cloud settles into the
likelihood's peaks progressively.

Both report their particle cloud as modes: the highest-weight distinct particles, each with the
cloud's weighted covariance; the point estimate is the weighted mean (or the heaviest particle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.mixture import GaussianMixture, log_weights_normalize, normalize_weights
from tracker.optimizer import Objective
from tracker.sampling import gaussian_noise, project_to_bounds
from tracker.search.base import SearchOutcome, Tracker
from tracker.settings import Settings, setting

_ESTIMATES = ("mean", "map")


@dataclass(frozen=True)
class CondensationConfig(Settings):
    """Bootstrap particle filter; particles per frame = the budget's evals_per_frame."""

    noise_inflation: float = setting(2.0, "dynamics noise standard deviation multiplier", min=0.0)
    temperature: float = setting(1.0, "T: likelihood = exp(-cost / T)", min=1e-12)
    estimate: str = setting("mean", "point estimate: weighted mean or heaviest particle", choices=_ESTIMATES)
    max_modes: int = setting(7, "heaviest distinct particles reported as modes", min=1)


@dataclass(frozen=True)
class APFConfig(Settings):
    """Annealed particle filter; particles per layer = evals_per_frame // layers."""

    layers: int = setting(5, "annealing layers per frame (L)", min=1)
    survival: float = setting(0.5, "target particle survival rate per layer (ESS / N)", min=0.01, max=0.99)
    noise_inflation: float = setting(2.0, "first layer's noise standard deviation multiplier", min=0.0)
    diffusion_shrink: float = setting(0.5, "noise variance factor from one layer to the next", min=0.0, max=1.0)
    estimate: str = setting("mean", "point estimate: weighted mean or heaviest particle", choices=_ESTIMATES)
    max_modes: int = setting(7, "heaviest distinct particles reported as modes", min=1)


def systematic_resample(rng: np.random.Generator, weights: np.ndarray) -> np.ndarray:
    """(N,) indices drawn by systematic resampling (one uniform offset, N evenly spaced points)."""
    n = weights.size
    u = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(np.cumsum(weights), u), n - 1)


def survival_rate(weights: np.ndarray) -> float:
    """Effective sample size over N: 1 / (N sum w^2) for normalised weights."""
    return float(1.0 / (weights.size * np.sum(weights ** 2)))


def annealing_beta(costs: np.ndarray, survival: float, iterations: int = 60) -> float:
    """beta such that weights ∝ exp(-beta * cost) have survival rate `survival` (bisection in log beta).

    Survival falls monotonically from 1 at beta = 0; costs that are all equal never reach the target
    and get the largest beta of the bracket, which then weights them uniformly anyway.
    """
    c = costs - costs.min()
    spread = float(c.max())
    if spread <= 0.0:
        return 1.0
    lo, hi = np.log(1e-6 / spread), np.log(1e6 / spread)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if survival_rate(log_weights_normalize(-np.exp(mid) * c)) > survival:
            lo = mid
        else:
            hi = mid
    return float(np.exp(0.5 * (lo + hi)))


class ParticleFilterTracker(Tracker):
    """Shared particle bookkeeping: the cloud, its weights and velocities, and the reported modes."""

    def __init__(self, problem, settings, dynamics, budget, rng, particles: int):
        super().__init__(problem, settings, dynamics, budget, rng)
        self._lower, self._upper = problem.bounds
        self._noise = dynamics.noise_std(problem.linear_dofs, problem.fps)
        init = problem.initial_state()
        chol = np.linalg.cholesky(0.5 * (init.cov + init.cov.T) + 1e-12 * np.eye(problem.dim))
        z = rng.standard_normal((particles, problem.dim))
        self.particles = project_to_bounds(init.x + z @ chol.T, self._lower, self._upper)
        self.weights = np.full(particles, 1.0 / particles)
        self.velocities = np.zeros_like(self.particles)
        #: log of the mean unnormalised likelihood per frame (the filter's evidence estimate).
        self.log_evidence: list[float] = []

    def _resample(self) -> np.ndarray:
        """Resample the cloud by weight (weights become uniform); returns the ancestor indices."""
        idx = systematic_resample(self.rng, self.weights)
        self.particles, self.velocities = self.particles[idx], self.velocities[idx]
        self.weights = np.full(idx.size, 1.0 / idx.size)
        return idx

    def _diffuse(self, std: np.ndarray, *, predict: bool) -> None:
        """Add noise `std` (D,) to every particle, after the dynamics' prediction when `predict`."""
        base = self.dynamics.predict_means(self.particles, self.velocities) if predict else self.particles
        moved = base + gaussian_noise(self.rng, std, len(base))
        self.particles = project_to_bounds(moved, self._lower, self._upper)

    def _report(self, t: int, costs: np.ndarray, estimate: str, max_modes: int) -> SearchOutcome:
        w = self.weights
        mean = w @ self.particles
        dev = self.particles - mean
        cov = (w[:, None] * dev).T @ dev
        _, first = np.unique(self.particles, axis=0, return_index=True)
        top = first[np.argsort(-w[first], kind="stable")][:max_modes]
        modes = GaussianMixture(self.particles[top].copy(), np.repeat(cov[None], top.size, axis=0),
                                normalize_weights(w[top]))
        point = mean if estimate == "mean" else self.particles[top[0]].copy()
        return SearchOutcome(self._estimate(t, modes, costs[top], point), len(self.particles), int(first.size))


class CondensationTracker(ParticleFilterTracker):
    settings: CondensationConfig

    def __init__(self, problem, settings: CondensationConfig, dynamics, budget, rng):
        super().__init__(problem, settings, dynamics, budget, rng, budget.evals_per_frame)

    def _search(self, t: int, objective: Objective) -> SearchOutcome:
        s = self.settings
        if t > 0:
            self._resample()
            previous = self.particles
            self._diffuse(s.noise_inflation * self._noise, predict=True)
            self.velocities = self.particles - previous
        costs = self._costs(objective, self.particles)
        logw = np.where(np.isfinite(costs), -costs / s.temperature, -np.inf)
        m = np.max(logw)
        self.log_evidence.append(float(m + np.log(np.mean(np.exp(logw - m)))) if np.isfinite(m) else -np.inf)
        self.weights = log_weights_normalize(logw)
        return self._report(t, costs, s.estimate, s.max_modes)


class APFTracker(ParticleFilterTracker):
    settings: APFConfig

    def __init__(self, problem, settings: APFConfig, dynamics, budget, rng):
        super().__init__(problem, settings, dynamics, budget, rng, max(1, budget.evals_per_frame // settings.layers))
        #: annealing exponents beta_m chosen in the last frame, layer by layer.
        self.betas: list[float] = []

    def _search(self, t: int, objective: Objective) -> SearchOutcome:
        s = self.settings
        if t > 0:
            self._resample()
        origin = self.particles.copy()
        self.betas = []
        costs = np.zeros(len(self.particles))
        for m in range(s.layers):
            if m > 0:
                origin = origin[self._resample()]
            if t > 0 or m > 0:
                std = s.noise_inflation * self._noise * np.sqrt(s.diffusion_shrink) ** m
                self._diffuse(std, predict=(m == 0))
            costs = self._costs(objective, self.particles)
            finite = np.isfinite(costs)
            safe = np.where(finite, costs, np.max(costs[finite]) if finite.any() else 0.0)
            beta = annealing_beta(safe, s.survival)
            self.betas.append(beta)
            self.weights = log_weights_normalize(np.where(finite, -beta * (safe - safe.min()), -np.inf))
        self.velocities = self.particles - origin if t > 0 else np.zeros_like(self.particles)
        return self._report(t, costs, s.estimate, s.max_modes)
