"""Covariance Scaled Sampling (Figure 6 of the paper) and the sample-and-optimize family around it.

MixtureSearchTracker is the shared skeleton of every mixture-of-modes tracker (CSS, SS, CSS with
kinematic jumps, and Cham & Rehg's MHT in tracker.search.mht). One frame, given the posterior
p(x_{t-1}) = sum_i pi_i N(mu_i, Sigma_i):

  0. temporal prior: the dynamics move each mean and add the process noise to each covariance;
  1-2. draw N seeds from a proposal built on that prior (the subclass's choice; for CSS
     N(mu_i, s Sigma_i) with component i chosen with probability pi_i), projected onto the limits,
     and optimize each with the constrained optimizer to a mode mu_j with Sigma_j = T H(mu_j)^-1;
     seeds converging to a minimum already found are merged into it. Each seed is optimized in
     the frame objective whose motion term starts at the previous mean of the mode it was drawn
     from (`motion_anchor`): a hypothesis is judged by the motion of its own history, not by the
     motion measured from another hypothesis's pose. With `probe_evals` > 0 each
     seed is optimized in two legs: after a short probe, a seed already inside a found minimum's
     merge tolerance is merged at once, and one whose cost is so far above the best that its
     posterior weight would be below exp(-prune_log_weight) is dropped; only the rest are
     optimized to convergence. Most seeds of a frame fall into a few basins, so this saves most of
     the evaluations without changing which modes are found;
  3. weight the distinct modes by their posterior, pi_j ∝ exp(-cost_j / T) p(mu_j | R_{t-1}): the
     likelihood times the temporal prior's density at the mode (eq. 3; `mode_weights`);
  4. prune to the K best;
  5. match each survivor to its closest prior mode (Bhattacharyya), which gives it its ancestor
     (and so its velocity); with mode_weights = 'fig6' the weights are also multiplied by the
     matched prior mode's, as Figure 6 prints it;
  6. renormalise.

Why the default is not Figure 6's step 5 as printed: multiplying by the matched ancestor's weight
compounds frame after frame, so a mode that was once dominant keeps a weight near one however much
better a newcomer explains the image (measured with the oracle flow on ci-arm: the chosen mode
275 mm off at weight ~1 while a mode 18 mm off with a likelihood e^19 higher had weight 1e-18).
Eq. 3's posterior needs no such product: the temporal prior already enters through its density at
each new mode. The variant css-fig6 keeps the printed rule measurable.

T (`temperature`) relates the objective to a negative log likelihood (cost = T * NLL), so the same
T scales the covariance. Covariances are kept positive definite by bounding their standard
deviations per DOF (limits on angles in rad, on translations in m), which keeps DOFs held at a joint
limit (zero inverse-Hessian rows) samplable and stops flat valleys from sending samples to infinity.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import Callable

import numpy as np

from tracker.mixture import (GaussianMixture, distinct_indices, log_density, log_weights_normalize,
                             near_any, normalize_weights, regularize_covariance, reweight_by_prior)
from tracker.optimizer import Objective
from tracker.problem import TrackingProblem
from tracker.sampling import Draw, ProposalKind, draw_proposals, project_to_bounds
from tracker.search import kinematic_jumps
from tracker.search.base import BudgetConfig, DynamicsConfig, SearchOutcome, Tracker, per_dof
from tracker.settings import Settings, setting


MODE_WEIGHTS = ("posterior", "likelihood", "fig6")
MOTION_ANCHORS = ("mode", "estimate")


@dataclass(frozen=True)
class MixtureSearchConfig(Settings):
    """Settings shared by every sample-and-optimize mixture tracker."""

    samples: int = setting(24, "proposal samples per frame (N), each locally optimized", min=1)
    # The K slots often hold copies of one interpretation: on arm-clutter (sequence seed 0, from the
    # truth) 5 of the 7 modes at frame 13 lie within 11 mm of each other (mean over the joints) and
    # 135 mm from the other two, which keep the forearm's true depth, until from frame 15 none does.
    # Keeping instead the K best that stay apart (a mode dropped where every joint lies within 5 or
    # 10 cm of the same joint of a better kept mode) did worse: css from the truth, sequence seeds
    # 0-5, paired (mm ± SE), 5 cm: ci-arm +6 ± 1 and body-pivot-clutter +8 ± 3 (worse on 6 of 6),
    # arm-clutter +17 ± 20, body-complex-dark +3 ± 3, ci-body +2 ± 2; 10 cm: ci-arm +38 ± 29,
    # arm-clutter +3 ± 21, the full-body scenes +1 to +6; and slower (arm-clutter 0.064 -> 0.090-0.098
    # s/frame: more distinct anchors to measure the motion from). Fewer or more slots measure as 7
    # (css, paired, mm ± SE): K = 4 from the truth, seeds 0-5 / 6-11, arm-clutter -4 ± 8 / -11 ± 12,
    # ci-arm -2 ± 3 / +4 ± 6, the full-body scenes -1 to +3; from the clicks arm-clutter +7 ± 16,
    # body-complex-dark -6 ± 5, body-pivot-clutter +0 ± 2, with no steady change in the time per
    # frame; K = 12 from the truth (seeds 0-5) arm-clutter +11 ± 9, the others within 5.
    max_modes: int = setting(7, "modes kept after pruning (K)", min=1)
    temperature: float = setting(1.0, "T: cost = T * negative log likelihood (weights and covariances)",
                                 min=1e-12)
    bhattacharyya_mean_factor: float = setting(
        1.0, "weight of the Mahalanobis term in the matching distance (1 = Figure 6, 0.125 = textbook)",
        min=0.0)
    merge_tol_rad: float = setting(0.05, "angles within this of a found minimum are the same mode", min=0.0)
    merge_tol_m: float = setting(0.02, "translations within this of a found minimum are the same mode", min=0.0)
    cov_min_std_rad: float = setting(0.005, "floor on a mode's angular standard deviation", min=1e-9)
    cov_min_std_m: float = setting(0.002, "floor on a mode's translational standard deviation", min=1e-9)
    cov_max_std_rad: float = setting(0.5, "ceiling on a mode's angular standard deviation", min=1e-9)
    cov_max_std_m: float = setting(0.3, "ceiling on a mode's translational standard deviation", min=1e-9)
    optimize_prior_means: bool = setting(False, "also optimize each predicted prior mean as a seed")
    # Without the prior's density ('likelihood': the frame's evidence alone) css tracks worse. From
    # the truth, sequence seeds 0-5, paired to 'posterior' (mm ± SE): body-pivot-clutter +10.7 ± 4.4
    # (higher on 6 of 6), arm-clutter +18 ± 19, ci-body +2.5 ± 1.2, ci-arm -2.9 ± 3.3,
    # body-complex-dark -0 ± 3; fed the true image motion (css+oracle-flow) ci-arm -8 ± 13 (lower
    # on 2 of 6, one of them the seed the default loses: 107 -> 36 mm), arm-clutter +8 ± 26,
    # body-complex-dark +5.5 ± 3.2.
    mode_weights: str = setting(
        "posterior", "how the optimized modes are weighted: 'posterior', exp(-cost / T) times the temporal "
        "prior's density at the mode (eq. 3); 'likelihood', exp(-cost / T) alone; 'fig6', Figure 6 step 5 as "
        "printed, exp(-cost / T) times the weight of the Bhattacharyya-matched prior mode",
        choices=MODE_WEIGHTS)
    motion_anchor: str = setting(
        "mode", "where each seed's motion term starts: 'mode', the previous mean of the prior mode the seed was "
        "drawn from (each hypothesis keeps its own motion history); 'estimate', the previous point estimate, "
        "one objective for every seed", choices=MOTION_ANCHORS)
    probe_evals: int = setting(0, "evaluations of each seed's first optimization leg (0: one leg, no early stop)",
                               min=0)
    prune_log_weight: float = setting(12.0, "after the probe, drop a seed whose weight exp(-(cost - best) / T) "
                                      "is below exp(-this)", min=0.0)


@dataclass(frozen=True)
class CSSConfig(MixtureSearchConfig):
    """Covariance Scaled Sampling: proposal N(mu_i, s Sigma_i) or its variants (see tracker.sampling)."""

    scale: float = setting(8.0, "covariance scale s (the paper uses 4-14)", min=1e-6)
    proposal: str = setting("gaussian", "proposal tails / pattern", choices=tuple(k.value for k in ProposalKind))
    student_dof: float = setting(3.0, "degrees of freedom of the Student-t tails", min=0.5)
    regular_directions: int = setting(4, "eigen-directions used by the regular pattern", min=1)
    kinematic_jumps: bool = setting(False, "add depth-flip (kinematic jump) hypotheses per limb")
    jump_modes: int = setting(2, "best modes that get kinematic-jump hypotheses", min=1)
    jump_budget_fraction: float = setting(0.3, "share of the frame budget kept for kinematic jumps",
                                          min=0.0, max=1.0)
    ik_iterations: int = setting(10, "damped Gauss-Newton steps of the jump's inverse kinematics", min=1)


class MixtureSearchTracker(Tracker):
    """Figure 6 with a pluggable proposal (`_propose`) and an optional refinement hook (`_refine`)."""

    settings: MixtureSearchConfig

    def __init__(self, problem: TrackingProblem, settings: MixtureSearchConfig, dynamics: DynamicsConfig,
                 budget: BudgetConfig, rng: np.random.Generator):
        super().__init__(problem, settings, dynamics, budget, rng)
        lin = problem.linear_dofs
        self._floor = per_dof(lin, settings.cov_min_std_rad, settings.cov_min_std_m)
        self._ceiling = per_dof(lin, settings.cov_max_std_rad, settings.cov_max_std_m)
        self._tol = per_dof(lin, settings.merge_tol_rad, settings.merge_tol_m)
        self._noise = dynamics.noise_std(lin, problem.fps)
        self._lower, self._upper = problem.bounds
        means, covs, weights = problem.initial_state().components()
        self.mixture = GaussianMixture(means, np.stack([self._regularize(c) for c in covs]), normalize_weights(weights))
        self.velocities = np.zeros_like(means)

    def _regularize(self, cov: np.ndarray) -> np.ndarray:
        return regularize_covariance(cov, self._floor, self._ceiling)

    def _temporal_prior(self, t: int) -> GaussianMixture:
        """p(x_t | R_{t-1}): the last posterior pushed through the dynamics (frame 0: the initialization)."""
        if t == 0:
            return self.mixture
        means = project_to_bounds(self.dynamics.predict_means(self.mixture.means, self.velocities),
                                  self._lower, self._upper)
        q = np.diag(self._noise ** 2)
        covs = np.stack([self._regularize(c + q) for c in self.mixture.covs])
        return GaussianMixture(means, covs, self.mixture.weights.copy())

    @abstractmethod
    def _propose(self, prior: GaussianMixture, n: int) -> Draw:
        """n seeds drawn from the proposal built on `prior`, inside the bounds, with the index of the
        prior mode each was drawn from."""

    def _objectives(self, t: int, objective: Objective) -> Callable[[int], Objective]:
        """Frame t's objective for the seeds of prior mode i, built on first use: with motion_anchor =
        'mode' its motion term starts at that mode's previous mean (`objective`, anchored on the
        previous estimate, serves the mode that estimate came from), else `objective` for all."""
        means = self.mixture.means
        if t == 0 or self._anchors() is None:
            return lambda i: objective
        built: dict[int, Objective] = {}

        def objective_of(i: int) -> Objective:
            if i not in built:
                m = means[i]
                built[i] = (objective if np.array_equal(m, self._reference)
                            else self.problem.objective(t, m, self._carried(i)))
            return built[i]
        return objective_of

    def _anchors(self) -> np.ndarray | None:
        """The prior modes' means with motion_anchor 'mode' (each mode's objective anchored on its
        own), else None (every seed shares the reference's objective)."""
        return self.mixture.means if self.settings.motion_anchor == "mode" else None

    def _carried(self, i: int) -> np.ndarray | None:
        """Prior mode i's previous mean moved on by its last displacement (None: it did not move)."""
        # Each mode by its own displacement, not the estimate's: moving every mode by the estimate's
        # (ObjectiveConfig.lk_guess 'velocity-fill', paired, mm ± SE) gave, from the truth (sequence
        # seeds 0-5), arm-clutter +34 ± 20 (higher on 5 of 6) and ci-arm -5 ± 4, and from the clicks
        # ci-body -3 ± 2 (seeds 0-11).
        v = self.velocities[i]
        return self.mixture.means[i] + v if np.any(v != 0) else None

    def _prediction(self) -> np.ndarray | None:
        same = np.flatnonzero(np.all(self.mixture.means == self._reference, axis=1)) if self._reference is not None else []
        return self._carried(int(same[0])) if len(same) else None

    def _reserve(self) -> int:
        """Evaluations the sampling phase leaves for `_refine`."""
        return 0

    def _refine(self, objective: Objective, xs: list, costs: list, covs: list) -> None:
        """Hook after sampling: may append further optimized modes to xs/costs/covs."""

    def _add(self, objective: Objective, seed: np.ndarray, xs: list, costs: list, covs: list) -> None:
        """Optimize `seed` and append its minimum to the pool (see the module docstring for the probe)."""
        s = self.settings
        probe = s.probe_evals
        res = self._optimize(objective, seed, probe or None)
        if not _finite(res):
            return
        if probe:
            if costs and res.cost > min(costs) + s.temperature * s.prune_log_weight:
                return
            if near_any(res.x, np.array(xs), self._tol):
                return
            if res.cost_evals >= probe and self.remaining_evals > 0:
                rest = self._optimize(objective, res.x, self.budget.evals_per_optimization - int(res.cost_evals))
                if _finite(rest) and rest.cost <= res.cost:
                    res = rest
        xs.append(np.asarray(res.x, float))
        costs.append(float(res.cost))
        # Regularised only once pruned (most minima are merged or pruned away).
        covs.append(self.settings.temperature * np.asarray(res.covariance, float))

    def _first_frame(self, objective: Objective) -> SearchOutcome:
        costs = self._costs(objective, self.mixture.means)
        return SearchOutcome(self._estimate(0, self.mixture, costs), 0, self.mixture.size)

    def _search(self, t: int, objective: Objective) -> SearchOutcome:
        s = self.settings
        prior = self._temporal_prior(t)
        draw = self._propose(prior, s.samples)
        seeds, source = draw.samples, draw.component
        if s.optimize_prior_means:
            seeds = np.concatenate([prior.means, seeds])
            source = np.concatenate([np.arange(prior.size), source])
        objectives = self._objectives(t, objective)
        xs: list = []
        costs: list = []
        covs: list = []
        tried = 0
        reserve = self._reserve()
        for seed, i in zip(seeds, source):
            if self.remaining_evals <= reserve and tried > 0:
                break
            self._add(objectives(int(i)), seed, xs, costs, covs)
            tried += 1
        self._refine(objective, xs, costs, covs)

        keep = distinct_indices(np.array(xs), np.array(costs), self._tol) if xs else np.empty(0, int)
        if keep.size == 0:
            # Every optimization failed (non-finite): carry the prior forward rather than invent modes.
            new_costs = self._costs(objective, prior.means)
            self.velocities = np.zeros_like(prior.means)
            self.mixture = prior
            return SearchOutcome(self._estimate(t, prior, new_costs), tried, 0)

        x_arr, c_arr, s_arr = np.array(xs)[keep], np.array(costs)[keep], np.array(covs)[keep]
        logw = -c_arr / s.temperature
        if s.mode_weights == "posterior" and t > 0:
            logw = logw + log_density(prior, x_arr)
        unpruned = GaussianMixture(x_arr, s_arr, log_weights_normalize(logw))
        top = unpruned.order()[:s.max_modes]
        pruned = unpruned.take(top)
        pruned = GaussianMixture(pruned.means, np.stack([self._regularize(c) for c in pruned.covs]), pruned.weights)
        # The matching gives each mode its ancestor (for its velocity) whatever the weights.
        reweighted, match = reweight_by_prior(pruned, prior, mean_factor=s.bhattacharyya_mean_factor)
        if s.mode_weights != "fig6":
            reweighted = GaussianMixture(reweighted.means, reweighted.covs, pruned.weights)
        order = reweighted.order()
        final = reweighted.take(order)
        previous = self.mixture.means
        self.velocities = (np.zeros_like(final.means) if t == 0
                           else final.means - previous[match[order]])
        self.mixture = final
        return SearchOutcome(self._estimate(t, final, c_arr[top][order]), tried, int(keep.size))


def _finite(res) -> bool:
    return bool(np.isfinite(res.cost) and np.all(np.isfinite(res.x)))


class CSSTracker(MixtureSearchTracker):
    """Covariance Scaled Sampling; with proposal='spherical' it is the SS baseline of section 7."""

    settings: CSSConfig

    def _propose(self, prior: GaussianMixture, n: int) -> Draw:
        s = self.settings
        return draw_proposals(self.rng, prior, n, s.scale, ProposalKind(s.proposal), self._lower, self._upper,
                              student_dof=s.student_dof, regular_directions=s.regular_directions)

    def _reserve(self) -> int:
        if not self.settings.kinematic_jumps:
            return 0
        return int(self.settings.jump_budget_fraction * self.budget.evals_per_frame)

    def _refine(self, objective: Objective, xs: list, costs: list, covs: list) -> None:
        """Kinematic jumps: depth-flip hypotheses of the best modes, re-optimized, added to the pool."""
        if not self.settings.kinematic_jumps or not xs:
            return
        best = np.argsort(np.array(costs), kind="stable")
        best = best[:self.settings.jump_modes]
        for seed in kinematic_jumps.jump_seeds(self.problem, np.array(xs)[best], self.rng,
                                               self._lower, self._upper, self.settings.ik_iterations):
            if self.remaining_evals <= 0:
                break
            self._add(objective, seed, xs, costs, covs)
