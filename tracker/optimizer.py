"""Constrained robust second-order local optimisation: the mode seeker of every search algorithm.

`minimize` is a Levenberg-Marquardt / trust-region method (paper section 4.1, eq. 13): each
iteration solves the damped subproblem (H + lam W) dx = -g on the free variables by Cholesky and
adapts lam from the gain ratio (actual / predicted decrease, Nielsen's rule). The damping matrix is
W = diag(H), floored at 1e-9 max(diag H): Marquardt scaling, so lam is dimensionless and the step
does not depend on the units of a parameter (metres, radians, proportions live in one vector).

Joint limits and other box constraints are hard: the step is projected onto the box, and an active
set, recomputed every iteration, fixes the variables that sit on a bound with the gradient pushing
outward (and any with lower == upper). So x0 may start on a bound, bounds can become active or be
released mid-run, and at a constrained minimum the gradient is non-zero only on active variables.

The objective protocol: `dim`, `lower`, `upper` ((dim,) arrays, +-inf where unbounded) and
`cost(x) -> float`, `cost_grad_hess(x) -> (f, g (dim,), H (dim, dim))` with H the exact or the
Gauss-Newton Hessian. Every trial point is evaluated with `cost_grad_hess` (one evaluation), since
most steps are accepted and then the derivatives are needed anyway.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass
from typing import Protocol

import numba
import numpy as np

_ETA = 1e-4          # minimum gain ratio for accepting a step
_LAM_MAX = 1e16      # beyond this the step is numerically zero: give up
_W_FLOOR = 1e-9      # damping floor, relative to the largest Hessian diagonal
_SINGULAR = 1e-10    # Cholesky pivots below this (relative) mark a singular Hessian block


class Objective(Protocol):
    """The objective protocol shared by the optimizer, the likelihood and the search algorithms."""

    dim: int
    lower: np.ndarray
    upper: np.ndarray

    def cost(self, x: np.ndarray) -> float: ...

    def cost_grad_hess(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]: ...


class Status(enum.Enum):
    """Why `minimize` stopped."""

    CONVERGED_GRADIENT = "converged_gradient"  # max |projected gradient| <= gtol
    CONVERGED_STEP = "converged_step"          # step below xtol (relative to |x|)
    CONVERGED_COST = "converged_cost"          # accepted decrease below ftol (relative to |f|)
    MAX_ITERATIONS = "max_iterations"
    MAX_EVALS = "max_evals"
    STALLED = "stalled"                        # no decrease even at maximal damping
    NOT_FINITE = "not_finite"                  # x0 gives a non-finite cost, gradient or Hessian


_CONVERGED = frozenset({Status.CONVERGED_GRADIENT, Status.CONVERGED_STEP, Status.CONVERGED_COST})


@dataclass(frozen=True)
class OptimizeResult:
    """The outcome of one local optimisation, in the objective's parameter units.

    x: (D,) final point (inside the box). cost: f(x). grad: (D,) full gradient at x (non-zero on
    active variables at a constrained minimum). hessian: (D, D) the objective's Hessian at x.
    active: (D,) bool, variables held on a bound at x. covariance (computed on first use: a fit of
    several optimizer runs reads only its last one's): (D, D) inverse Hessian restricted to the free
    variables, zero rows/columns for the active ones (regularised where the free Hessian is
    singular), zero where the cost, gradient or Hessian is not finite. iterations: trial steps
    taken (accepted or rejected). cost_evals: calls of cost_grad_hess (iterations + 1 unless
    stopped by NOT_FINITE at x0).
    """

    x: np.ndarray
    cost: float
    grad: np.ndarray
    hessian: np.ndarray
    active: np.ndarray
    iterations: int
    cost_evals: int
    status: Status

    @property
    def converged(self) -> bool:
        return self.status in _CONVERGED

    @functools.cached_property
    def covariance(self) -> np.ndarray:
        if not _finite(self.cost, self.grad, self.hessian):
            return np.zeros(self.hessian.shape)
        return free_covariance(self.hessian, self.active)


@numba.njit(cache=True)
def _active_mask(x, g, lo, hi):
    n = x.size
    active = np.zeros(n, np.bool_)
    for i in range(n):
        if lo[i] == hi[i] or (x[i] <= lo[i] and g[i] > 0.0) or (x[i] >= hi[i] and g[i] < 0.0):
            active[i] = True
    return active


@numba.njit(cache=True)
def cholesky_in_place(A, tol):
    """Lower Cholesky factor of symmetric A (its lower triangle read), in place; False when a pivot is
    not above `tol`."""
    m = A.shape[0]
    for j in range(m):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not s > tol:
            return False
        d = np.sqrt(s)
        A[j, j] = d
        for i in range(j + 1, m):
            t = A[i, j]
            for k in range(j):
                t -= A[i, k] * A[j, k]
            A[i, j] = t / d
    return True


@numba.njit(cache=True)
def _cholesky_solve(L, b):
    """Solve L L^T y = b for the factor L of `cholesky_in_place` (lower triangle used)."""
    m = b.size
    y = b.copy()
    for i in range(m):
        t = y[i]
        for k in range(i):
            t -= L[i, k] * y[k]
        y[i] = t / L[i, i]
    for i in range(m - 1, -1, -1):
        t = y[i]
        for k in range(i + 1, m):
            t -= L[k, i] * y[k]
        y[i] = t / L[i, i]
    return y


@numba.njit(cache=True)
def _damped_step(x, g, H, lo, hi, lam):
    """One projected LM step. Returns (x_new, predicted decrease, ok, max |projected g|, max |step|,
    max |x|)."""
    n = x.size
    active = _active_mask(x, g, lo, hi)
    free = np.empty(n, np.int64)
    m = 0
    pg = 0.0
    dmax = 0.0
    xmax = 0.0
    for i in range(n):
        xmax = max(xmax, abs(x[i]))
        if not active[i]:
            free[m] = i
            m += 1
            pg = max(pg, abs(g[i]))
            dmax = max(dmax, H[i, i])
    floor = _W_FLOOR * dmax if dmax > 0.0 else _W_FLOOR
    A = np.empty((m, m))
    b = np.empty(m)
    for a in range(m):
        i = free[a]
        b[a] = -g[i]
        for c in range(m):
            A[a, c] = H[i, free[c]]
        A[a, a] += lam * max(H[i, i], floor)
    x_new = x.copy()
    if not cholesky_in_place(A, 0.0):
        return x_new, 0.0, False, pg, 0.0, xmax
    dx = _cholesky_solve(A, b)
    for a in range(m):
        i = free[a]
        x_new[i] = min(max(x[i] + dx[a], lo[i]), hi[i])
    s = x_new - x
    pred = -(g @ s + 0.5 * (s @ (H @ s)))
    return x_new, pred, True, pg, np.max(np.abs(s)) if n > 0 else 0.0, xmax


@numba.njit(cache=True)
def _free_inverse(H, active):
    """Cholesky inverse of H on the free variables, zero elsewhere; ok=False if not safely positive
    definite (a pivot below _SINGULAR times the largest diagonal entry)."""
    D = H.shape[0]
    free = np.flatnonzero(~active)
    m = free.size
    A = np.empty((m, m))
    for a in range(m):
        for c in range(m):
            A[a, c] = 0.5 * (H[free[a], free[c]] + H[free[c], free[a]])
    cov = np.zeros((D, D))
    dmax = 0.0
    for a in range(m):
        dmax = max(dmax, A[a, a])
    if not cholesky_in_place(A, _SINGULAR * dmax):
        return cov, False
    # H^-1 = L^-T L^-1: invert the triangular factor, then multiply using the triangles only.
    Li = np.zeros((m, m))
    for j in range(m):
        Li[j, j] = 1.0 / A[j, j]
        for i in range(j + 1, m):
            t = 0.0
            for k in range(j, i):
                t -= A[i, k] * Li[k, j]
            Li[i, j] = t / A[i, i]
    for a in range(m):
        for c in range(a + 1):
            t = 0.0
            for k in range(a, m):
                t += Li[k, a] * Li[k, c]
            cov[free[a], free[c]] = t
            cov[free[c], free[a]] = t
    return cov, True


def free_covariance(H: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(D, D) inverse of H on the free variables, zero on active rows/columns (pure).

    Where the free block is singular (unobservable directions, e.g. a straight limb's twist) or
    indefinite, its eigenvalues are floored at 1e-9 of the largest, so the covariance stays finite
    and positive definite (CSS samples from it, projecting onto the joint limits).
    """
    cov, ok = _free_inverse(H, active)
    if ok:
        return cov
    free = np.flatnonzero(~active)
    Hf = H[np.ix_(free, free)]
    w, V = np.linalg.eigh(0.5 * (Hf + Hf.T))
    w = np.maximum(w, _W_FLOOR * max(float(np.max(np.abs(w))), 1.0))
    cov[np.ix_(free, free)] = (V / w) @ V.T
    return cov


@numba.njit(cache=True)
def _all_finite(g, H):
    for v in g:
        if not np.isfinite(v):
            return False
    for v in H.ravel():
        if not np.isfinite(v):
            return False
    return True


def _evaluate(objective: Objective, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    f, g, H = objective.cost_grad_hess(x)
    return float(f), np.ascontiguousarray(g, dtype=float), np.ascontiguousarray(H, dtype=float)


def _finite(f: float, g: np.ndarray, H: np.ndarray) -> bool:
    return math.isfinite(f) and _all_finite(g, H)


def minimize(
    objective: Objective,
    x0: np.ndarray,
    *,
    max_iter: int = 50,
    gtol: float = 1e-6,
    xtol: float = 1e-8,
    ftol: float = 1e-10,
    lam0: float = 1e-3,
    max_cost_evals: int | None = None,
    use_bounds: bool = True,
) -> OptimizeResult:
    """Minimise `objective` from `x0` subject to its box [lower, upper] (ignored if not use_bounds).

    gtol: absolute, on max |projected gradient|. xtol: max |step| <= xtol (xtol + max |x|).
    ftol: accepted decrease <= ftol max(|f before the step|, 1e-300). lam0: initial Marquardt damping (relative to
    diag H). max_cost_evals: total evaluation budget including the one at x0. x0 outside the box is
    projected onto it first.
    """
    dim = int(objective.dim)
    x = np.array(x0, dtype=float).reshape(-1)
    if x.shape != (dim,):
        raise ValueError(f"x0 has shape {np.shape(x0)}, the objective has dim {dim}")
    if use_bounds:
        lo = np.asarray(objective.lower, dtype=float)
        hi = np.asarray(objective.upper, dtype=float)
        x = np.clip(x, lo, hi)
    else:
        lo = np.full(dim, -np.inf)
        hi = np.full(dim, np.inf)
    budget = np.inf if max_cost_evals is None else int(max_cost_evals)

    f, g, H = _evaluate(objective, x)
    evals, iterations = 1, 0
    if not _finite(f, g, H):
        return OptimizeResult(x, float(f), g, H, np.zeros(dim, bool), 0, evals,
                              Status.NOT_FINITE)

    lam, nu = lam0, 2.0
    while True:
        x_new, pred, ok, pg, smax, xmax = _damped_step(x, g, H, lo, hi, lam)
        if pg <= gtol:
            status = Status.CONVERGED_GRADIENT
            break
        if ok and smax <= xtol * (xtol + xmax):
            status = Status.CONVERGED_STEP
            break
        if iterations >= max_iter:
            status = Status.MAX_ITERATIONS
            break
        if evals >= budget:
            status = Status.MAX_EVALS
            break
        if lam > _LAM_MAX:
            status = Status.STALLED
            break
        if not ok or not pred > 0.0:
            # Not positive definite at this damping, or the projected step predicts no decrease.
            lam, nu = lam * nu, nu * 2.0
            continue
        iterations += 1
        f_new, g_new, H_new = _evaluate(objective, x_new)
        evals += 1
        rho = (f - f_new) / pred
        if rho > _ETA and _finite(f_new, g_new, H_new):
            decrease, f_old = f - f_new, f
            x, f, g, H = x_new, f_new, g_new, H_new
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if decrease <= ftol * max(abs(f_old), 1e-300):
                status = Status.CONVERGED_COST
                break
        else:
            lam, nu = lam * nu, nu * 2.0

    active = _active_mask(x, g, lo, hi)
    return OptimizeResult(x, float(f), g, H, active, iterations, evals, status)
