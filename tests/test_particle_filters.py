"""CONDENSATION against the exact Kalman filter on a linear-Gaussian model; the annealed particle filter."""

import numpy as np
import pytest

from tracker.problem import InitialState
from tracker.search.base import BudgetConfig, DynamicsConfig
from tracker.search.particle_filters import (APFConfig, APFTracker, CondensationConfig, CondensationTracker,
                                             annealing_beta, survival_rate, systematic_resample)
from tracker.mixture import log_weights_normalize

R = np.array([[0.04, 0.01], [0.01, 0.09]])   # observation noise covariance
Q_STD = 0.15                                  # process noise per frame, both DOFs
M0, P0 = np.array([0.2, -0.1]), np.diag([0.25, 0.16])


class Quadratic:
    """cost(x) = 0.5 (y - x)^T R^-1 (y - x): exactly -log N(y; x, R) up to its normalising constant."""

    def __init__(self, y):
        self.y, self.dim = y, 2
        self.lower, self.upper = np.full(2, -np.inf), np.full(2, np.inf)
        self._rinv = np.linalg.inv(R)

    def cost(self, x):
        d = self.y - x
        return float(0.5 * d @ self._rinv @ d)

    def cost_grad_hess(self, x):
        d = self.y - x
        return self.cost(x), -self._rinv @ d, self._rinv


class LinearGaussianProblem:
    def __init__(self, ys):
        self.ys = ys
        self.dim, self.num_frames, self.fps = 2, len(ys), 1.0
        self.linear_dofs = np.zeros(2, bool)
        self.joint_names, self.limbs = ("p",), ()
        self.bounds = (np.full(2, -np.inf), np.full(2, np.inf))

    def initial_state(self):
        return InitialState(M0, P0)

    def objective(self, t, reference=None, predicted=None):
        return Quadratic(self.ys[t])

    def joints_cam(self, x):
        return np.array([[x[0], x[1], 2.0]])


def kalman(ys):
    """Posterior means, covariances and log predictive likelihoods of the random-walk model."""
    m, p, out = M0, P0, []
    for t, y in enumerate(ys):
        if t:
            p = p + Q_STD ** 2 * np.eye(2)
        s = p + R
        k = p @ np.linalg.inv(s)
        d = y - m
        loglik = -0.5 * (d @ np.linalg.solve(s, d) + np.linalg.slogdet(2 * np.pi * s)[1])
        m, p = m + k @ d, (np.eye(2) - k) @ p
        out.append((m, p, loglik))
    return out


def test_condensation_agrees_with_the_kalman_filter_within_monte_carlo_error():
    rng = np.random.default_rng(11)
    truth = M0 + np.cumsum(rng.normal(0, Q_STD, (8, 2)), axis=0)
    ys = truth + rng.multivariate_normal(np.zeros(2), R, 8)
    n = 6000
    tracker = CondensationTracker(
        LinearGaussianProblem(ys), CondensationConfig(noise_inflation=1.0, temperature=1.0),
        DynamicsConfig(rot_speed_rad_s=Q_STD), BudgetConfig(evals_per_frame=n), np.random.default_rng(0))
    norm_const = -0.5 * np.linalg.slogdet(2 * np.pi * R)[1]
    for t, (m, p, loglik) in enumerate(kalman(ys)):
        est = tracker.step(t)
        w, x = tracker.weights, tracker.particles
        ess = 1.0 / np.sum(w ** 2)
        assert ess > 0.1 * n
        mean = w @ x
        cov = ((x - mean) * w[:, None]).T @ (x - mean)
        np.testing.assert_allclose(est.estimate_x, mean)
        # Five standard errors of a weighted mean, and ~5 sigma relative error on the variances.
        assert np.all(np.abs(mean - m) < 5 * np.sqrt(np.diag(p) / ess))
        np.testing.assert_allclose(np.diag(cov), np.diag(p), rtol=5 * np.sqrt(2 / ess) + 0.02)
        # The weights' normaliser estimates the evidence p(y_t | y_<t).
        assert tracker.log_evidence[-1] + norm_const == pytest.approx(loglik, abs=0.06)
        assert tracker.stats[-1].cost_evals == n


def test_condensation_reports_distinct_particles_as_modes():
    ys = np.zeros((2, 2))
    tracker = CondensationTracker(LinearGaussianProblem(ys), CondensationConfig(max_modes=5, estimate="map"),
                                  DynamicsConfig(), BudgetConfig(evals_per_frame=300), np.random.default_rng(1))
    est = tracker.run().frames[-1]
    assert est.modes.size == 5
    assert len({tuple(m) for m in est.modes.means}) == 5
    assert np.all(np.diff(est.modes.weights) <= 0) and est.modes.weights.sum() == pytest.approx(1.0)
    np.testing.assert_array_equal(est.estimate_x, est.modes.means[0])


def test_annealing_beta_hits_the_survival_target():
    costs = np.random.default_rng(0).gamma(2.0, 3.0, 500)
    for target in (0.2, 0.5, 0.8):
        beta = annealing_beta(costs, target)
        assert survival_rate(log_weights_normalize(-beta * costs)) == pytest.approx(target, abs=1e-3)


def test_systematic_resampling_is_proportional_to_weight():
    w = np.array([0.5, 0.25, 0.125, 0.125])
    counts = np.bincount(systematic_resample(np.random.default_rng(0), np.repeat(w, 100) / 100), minlength=400)
    np.testing.assert_array_equal(counts.reshape(4, 100).sum(1), [200, 100, 50, 50])


def test_apf_anneals_onto_the_minimum():
    y = np.array([1.0, -0.5])
    ys = np.repeat(y[None], 4, axis=0)
    tracker = APFTracker(LinearGaussianProblem(ys), APFConfig(layers=4),
                         DynamicsConfig(rot_speed_rad_s=0.2), BudgetConfig(evals_per_frame=2000),
                         np.random.default_rng(3))
    res = tracker.run()
    assert all(s.cost_evals == 2000 for s in res.stats)
    # Each layer sharpens: the exponents grow, and the final estimate sits on the minimum.
    assert np.all(np.diff(tracker.betas) > 0)
    np.testing.assert_allclose(res.frames[-1].estimate_x, y, atol=0.05)
