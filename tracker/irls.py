"""The IRLS local fit of one frame (paper sections 3.1 with 4.1): iteratively reweighted least squares.

The full frame cost re-labels the nodes and re-associates the edges at every pose, so it is only
piecewise smooth. `fit_frame` alternates the two halves of IRLS: with the labels and edge
assignments of the current pose held (FrameObjective.freeze, a smooth cost with exact gradient and
Gauss-Newton Hessian, the robust weights rho' re-evaluated at every step) it runs a few steps of
the constrained second-order optimizer (tracker.optimizer, joint limits as bounds); then it
re-associates at the result and keeps it while the full cost decreases.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.objective import FrameObjective
from tracker.optimizer import OptimizeResult, Status, minimize
from tracker.settings import Settings, setting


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
