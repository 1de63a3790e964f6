"""The constrained Levenberg-Marquardt optimiser on analytic problems with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.optimizer import Status, free_covariance, minimize


class Rosenbrock:
    """f = (1 - a)^2 + 100 (b - a^2)^2 with the exact (indefinite away from the minimum) Hessian."""

    dim = 2

    def __init__(self, lower=(-np.inf, -np.inf), upper=(np.inf, np.inf)):
        self.lower, self.upper = np.array(lower, float), np.array(upper, float)
        self.calls = 0

    def cost(self, x):
        a, b = x
        return (1 - a) ** 2 + 100 * (b - a * a) ** 2

    def cost_grad_hess(self, x):
        self.calls += 1
        a, b = x
        g = np.array([-2 * (1 - a) - 400 * a * (b - a * a), 200 * (b - a * a)])
        H = np.array([[2 - 400 * (b - 3 * a * a), -400 * a], [-400 * a, 200.0]])
        return self.cost(x), g, H


class Quadratic:
    """f = 0.5 (x - m)^T A (x - m) inside a box."""

    def __init__(self, A, m, lower, upper):
        self.A, self.m = np.asarray(A, float), np.asarray(m, float)
        self.dim = self.m.size
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)

    def cost(self, x):
        d = x - self.m
        return 0.5 * d @ self.A @ d

    def cost_grad_hess(self, x):
        return self.cost(x), self.A @ (x - self.m), self.A.copy()


class LineFit:
    """Fit y = a x + b with a robust (Lorentzian) or least-squares potential; IRLS Gauss-Newton Hessian."""

    dim = 2
    lower = np.full(2, -np.inf)
    upper = np.full(2, np.inf)

    def __init__(self, t, y, sigma, robust):
        self.J = np.stack([t, np.ones_like(t)], axis=1)
        self.y, self.s2, self.robust = y, sigma ** 2, robust

    def _r(self, x):
        return self.J @ x - self.y

    def cost(self, x):
        r2 = self._r(x) ** 2
        return float(np.sum(np.log1p(r2 / self.s2)) if self.robust else np.sum(r2 / self.s2))

    def cost_grad_hess(self, x):
        r = self._r(x)
        w = 1.0 / (self.s2 + r * r) if self.robust else np.full_like(r, 1.0 / self.s2)
        return self.cost(x), 2 * self.J.T @ (w * r), 2 * (self.J.T * w) @ self.J


def test_rosenbrock_unbounded_reaches_minimum():
    res = minimize(Rosenbrock(), np.array([-1.2, 1.0]), max_iter=200, gtol=1e-10)
    assert res.converged
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-6)
    assert res.cost < 1e-12
    assert not res.active.any()
    assert res.cost_evals == res.iterations + 1


def test_bound_excluding_minimum_ends_on_bound_with_zero_projected_gradient():
    obj = Rosenbrock(upper=(0.5, np.inf))
    res = minimize(obj, np.array([-1.2, 1.0]), max_iter=200, gtol=1e-7, xtol=0.0, ftol=0.0)
    assert res.status is Status.CONVERGED_GRADIENT
    np.testing.assert_allclose(res.x, [0.5, 0.25], atol=1e-8)
    np.testing.assert_array_equal(res.active, [True, False])
    assert res.grad[0] < -0.5          # the cost still pushes against the bound ...
    assert abs(res.grad[1]) <= 1e-7     # ... and the projected gradient is zero
    assert res.covariance[0, 0] == 0 and res.covariance[0, 1] == 0
    assert res.covariance[1, 1] == pytest.approx(1 / res.hessian[1, 1])


def test_x0_exactly_on_bound():
    obj = Rosenbrock(upper=(0.5, np.inf))
    res = minimize(obj, np.array([0.5, 1.0]), max_iter=200, gtol=1e-10)
    np.testing.assert_allclose(res.x, [0.5, 0.25], atol=1e-8)
    np.testing.assert_array_equal(res.active, [True, False])


def test_x0_outside_box_is_projected_and_bound_released_when_gradient_points_inward():
    # Minimum at (0.3, 0.3), inside the box; x0 beyond the upper bound of x[0].
    obj = Quadratic([[2.0, 0.3], [0.3, 1.0]], [0.3, 0.3], [-1, -1], [1, 1])
    res = minimize(obj, np.array([5.0, -1.0]), gtol=1e-12)
    np.testing.assert_allclose(res.x, [0.3, 0.3], atol=1e-9)
    assert not res.active.any()


def test_bound_becomes_active_mid_run():
    # Unconstrained minimum (2, 2) lies outside x[0] <= 1; x0 is strictly interior.
    A = np.array([[1.0, 0.0], [0.0, 4.0]])
    obj = Quadratic(A, [2.0, 2.0], [-5, -5], [1.0, 5])
    x0 = np.array([-4.0, -4.0])
    assert not (x0 >= obj.upper).any()
    res = minimize(obj, x0, lam0=10.0, gtol=1e-12)
    np.testing.assert_allclose(res.x, [1.0, 2.0], atol=1e-9)
    np.testing.assert_array_equal(res.active, [True, False])
    assert res.iterations > 1


def test_use_bounds_false_ignores_the_box():
    obj = Rosenbrock(upper=(0.5, np.inf))
    res = minimize(obj, np.array([-1.2, 1.0]), max_iter=200, gtol=1e-10, use_bounds=False)
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-6)


def test_covariance_is_inverse_hessian_on_free_block():
    A = np.array([[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]])
    obj = Quadratic(A, [0.0, 0.0, 3.0], [-1, -1, -1], [1, 1, 1])
    res = minimize(obj, np.zeros(3), gtol=1e-12)
    np.testing.assert_array_equal(res.active, [False, False, True])
    expected = np.zeros((3, 3))
    expected[:2, :2] = np.linalg.inv(A[:2, :2])
    np.testing.assert_allclose(res.covariance, expected, atol=1e-12)


def test_singular_free_block_gives_finite_positive_covariance():
    H = np.array([[1.0, 1.0], [1.0, 1.0]])
    cov = free_covariance(H, np.zeros(2, bool))
    assert np.all(np.isfinite(cov))
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_robust_potential_beats_least_squares_on_line_with_outliers():
    rng = np.random.default_rng(7)
    t = np.linspace(-1, 1, 60)
    truth = np.array([2.0, 0.5])
    y = truth[0] * t + truth[1] + rng.normal(0, 0.02, t.size)
    out = rng.choice(t.size, 15, replace=False)
    y[out] += rng.uniform(2.0, 5.0, out.size)
    ls = minimize(LineFit(t, y, 0.05, robust=False), np.zeros(2), max_iter=100)
    # The robust fit starts from the least-squares answer, as a tracker would from a prediction.
    rb = minimize(LineFit(t, y, 0.05, robust=True), ls.x, max_iter=200)
    assert ls.converged and rb.converged
    err_ls, err_rb = np.linalg.norm(ls.x - truth), np.linalg.norm(rb.x - truth)
    assert err_rb < 0.05 < err_ls
    assert err_rb < err_ls / 5


def test_max_iterations_status():
    res = minimize(Rosenbrock(), np.array([-1.2, 1.0]), max_iter=3)
    assert res.status is Status.MAX_ITERATIONS
    assert res.iterations == 3 and not res.converged


def test_max_evals_status_counts_calls():
    obj = Rosenbrock()
    res = minimize(obj, np.array([-1.2, 1.0]), max_iter=100, max_cost_evals=5)
    assert res.status is Status.MAX_EVALS
    assert res.cost_evals == obj.calls == 5


def test_not_finite_at_x0():
    class Nan(Quadratic):
        def cost_grad_hess(self, x):
            f, g, H = super().cost_grad_hess(x)
            return np.nan, g, H

    res = minimize(Nan(np.eye(2), [1, 1], [-1, -1], [2, 2]), np.zeros(2))
    assert res.status is Status.NOT_FINITE and not res.converged


def test_non_finite_trial_points_are_rejected_not_accepted():
    class Barrier(Quadratic):
        # Infinite beyond x[0] > 0.8 (a domain edge the optimiser does not know about).
        def cost_grad_hess(self, x):
            f, g, H = super().cost_grad_hess(x)
            return (np.inf if x[0] > 0.8 else f), g, H

    obj = Barrier(np.diag([1.0, 1.0]), [0.7, 0.0], [-5, -5], [5, 5])
    res = minimize(obj, np.array([-3.0, 2.0]), lam0=1e-8, gtol=1e-10)
    assert res.converged and np.isfinite(res.cost)
    np.testing.assert_allclose(res.x, [0.7, 0.0], atol=1e-8)


def test_step_and_cost_convergence_statuses():
    obj = Quadratic(np.diag([1.0, 10.0]), [0.5, -0.5], [-5, -5], [5, 5])
    step = minimize(obj, np.array([3.0, 3.0]), gtol=0.0, ftol=0.0, xtol=1e-6)
    assert step.status is Status.CONVERGED_STEP and step.converged
    # Heavy initial damping: the first accepted step decreases the cost by ~1e-6 relative.
    cost = minimize(obj, np.array([3.0, 3.0]), gtol=0.0, xtol=0.0, ftol=1e-3, lam0=1e6)
    assert cost.status is Status.CONVERGED_COST and cost.converged


def test_fixed_variable_with_equal_bounds_never_moves():
    obj = Quadratic(np.eye(3), [1.0, 1.0, 1.0], [-2, 0.25, -2], [2, 0.25, 2])
    res = minimize(obj, np.array([0.0, 0.25, 0.0]), gtol=1e-12)
    np.testing.assert_allclose(res.x, [1.0, 0.25, 1.0], atol=1e-10)
    assert res.active[1]


def test_x0_shape_mismatch_raises():
    with pytest.raises(ValueError, match="dim 2"):
        minimize(Rosenbrock(), np.zeros(3))
