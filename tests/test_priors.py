"""Prior terms: analytic derivatives against finite differences, stickiness, and the proportion box."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.kinematics import PROPORTION_NAMES
from tracker.optimizer import minimize
from tracker.priors import (AnthropometricPrior, StabiliserPrior, anthropometric_prior, proportion_bounds,
                            stabiliser_prior, standard_proportions)
from tracker.skeleton import SKELETONS, STANDARD_STATURE_M


def fd_grad(fun, x, h=1e-6):
    g = np.zeros_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        g[i] = (fun(x + e) - fun(x - e)) / (2 * h)
    return g


def fd_hess(grad, x, h=1e-6):
    return np.stack([fd_grad(lambda y, i=i: grad(y)[i], x, h) for i in range(x.size)])


def test_anthropometric_prior_derivatives_match_finite_differences():
    rng = np.random.default_rng(1)
    M = rng.normal(size=(4, 4))
    prior = AnthropometricPrior(7, np.array([5, 0, 2, 6]), rng.normal(size=4), M @ M.T + np.eye(4))
    for x in (rng.normal(size=7), np.zeros(7)):
        f, g, H = prior.evaluate(x)
        assert f == pytest.approx(prior.cost(x))
        np.testing.assert_allclose(g, fd_grad(prior.cost, x), atol=1e-6)
        np.testing.assert_allclose(H, fd_hess(lambda y: prior.evaluate(y)[1], x), atol=1e-5)
        assert np.all(g[[1, 3, 4]] == 0) and np.all(H[[1, 3, 4]] == 0)


def test_anthropometric_prior_is_zero_at_standard_and_at_box_edges_has_right_gradient():
    names = PROPORTION_NAMES
    x_std = standard_proportions(names)
    prior = anthropometric_prior(len(names), np.arange(len(names)), names)
    f, g, _ = prior.evaluate(x_std)
    assert f == 0 and not g.any()
    lo, hi = proportion_bounds(x_std, 0.1)
    np.testing.assert_allclose(hi[0], 1.1 * STANDARD_STATURE_M)
    for x in (lo, hi):  # derivatives at the active bounds used by initialization
        f, g, H = prior.evaluate(x)
        np.testing.assert_allclose(g, fd_grad(prior.cost, x), rtol=1e-6)
        np.testing.assert_allclose(H, fd_hess(lambda y: prior.evaluate(y)[1], x), rtol=1e-4, atol=1e-3)
    # Two sigmas on every parameter at the 10% box edge (scale sd 5%), stature 0.175/0.07 = 2.5 sigmas.
    assert prior.cost(hi) == pytest.approx(0.5 * (2.5 ** 2 + 4 * (len(names) - 1)))


def test_stabiliser_gradient_and_gauss_newton_hessian():
    rng = np.random.default_rng(2)
    prior = StabiliserPrior(6, np.array([1, 4]), np.array([0.1, -0.2]), np.array([0.1, 0.3]), weight=0.7)
    for x in (rng.normal(size=6), np.array([0, 0.1, 0, 0, -0.2, 0.0]), rng.normal(size=6) * 3):
        f, g, H = prior.evaluate(x)
        assert f == pytest.approx(prior.cost(x))
        np.testing.assert_allclose(g, fd_grad(prior.cost, x), atol=1e-7)
        # The Gauss-Newton (IRLS) Hessian is the exact Hessian of the surrogate that keeps the
        # robust weight rho'(s0) of the squared deviation s = d^2 fixed at the linearisation point.
        d0 = x[prior.index] - prior.mean
        w0 = prior.weight / (prior.sigma ** 2 + d0 ** 2)

        def surrogate_grad(y, w0=w0):
            gg = np.zeros(6)
            gg[prior.index] = 2 * w0 * (y[prior.index] - prior.mean)
            return gg

        np.testing.assert_allclose(H, fd_hess(surrogate_grad, x), atol=1e-6)
        np.testing.assert_allclose(surrogate_grad(x), g, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(H) >= 0)


def _fit_one_dof(prior, target, strength):
    """Minimise prior + strength/2 (x - target)^2 in one DOF with the constrained optimiser."""

    class Obj:
        dim, lower, upper = 1, np.array([-np.pi]), np.array([np.pi])

        def cost(self, x):
            return prior.cost(x) + 0.5 * strength * (x[0] - target) ** 2

        def cost_grad_hess(self, x):
            f, g, H = prior.evaluate(x)
            return self.cost(x), g + strength * (x - target), H + strength

    return minimize(Obj(), np.zeros(1), max_iter=200, gtol=1e-12).x[0]


def test_stabiliser_sticks_under_weak_observations_and_unsticks_under_strong_ones():
    prior = StabiliserPrior(1, np.array([0]), np.zeros(1), np.array([0.1]), weight=1.0)
    # Weak evidence for a small deviation: the DOF stays near its default.
    assert abs(_fit_one_dof(prior, 0.05, strength=20.0)) < 0.02
    # Strong evidence for a large deviation: the prior lets go (a Gaussian with the same core
    # curvature 2 w / sigma^2 = 200 would hold the DOF at 1.0 * 500 / 700 = 0.71).
    x = _fit_one_dof(prior, 1.0, strength=500.0)
    assert x > 0.99
    gaussian = 1.0 * 500.0 / (500.0 + 2 * prior.weight / prior.sigma[0] ** 2)
    assert x - gaussian > 0.25


@pytest.mark.parametrize("name, expected", [("body34", 7), ("body30", 3), ("arm8", 2)])
def test_stabiliser_prior_covers_exactly_the_stabilised_dofs(name, expected):
    spec = SKELETONS[name]
    prior = stabiliser_prior(spec, sigma=0.1, dim=spec.ndof + 3, offset=3)
    names = [spec.dof_names[i - 3] for i in prior.index]
    assert len(names) == expected
    assert all(spec.joints[spec.dof_names.index(n)].stabilise for n in names)
    lo, hi = spec.bounds()
    assert np.all((prior.mean >= lo[prior.index - 3]) & (prior.mean <= hi[prior.index - 3]))
    # At a joint limit (an active bound in the optimiser) the derivatives are still exact.
    x = np.zeros(spec.ndof + 3)
    x[prior.index] = hi[prior.index - 3]
    np.testing.assert_allclose(prior.evaluate(x)[1], fd_grad(prior.cost, x), atol=1e-7)


def test_bad_arguments_raise():
    with pytest.raises(ValueError):
        proportion_bounds(np.array([1.0, -1.0]))
    with pytest.raises(ValueError):
        StabiliserPrior(3, np.array([0, 0]), np.zeros(2), np.ones(2))
    with pytest.raises(ValueError):
        AnthropometricPrior(3, np.array([0, 1]), np.zeros(2), np.array([[1.0, 2.0], [0.0, 1.0]]))
