"""Mixture operations of Figure 6: Bhattacharyya distance, matching, reweighting, pruning (order + take, as css.py does it), merging."""

import numpy as np
import pytest
from scipy import integrate, stats

from tracker.mixture import (GaussianMixture, bhattacharyya_distance, bhattacharyya_table, distinct_indices,
                             log_density, match_to_prior, regularize_covariance, reweight_by_prior,
                             weights_from_costs)
from tracker.sampling import ProposalKind, draw_proposals, regular_offsets, spherical_radius


def _mix(means, variances, weights):
    means = np.asarray(means, float).reshape(len(means), -1)
    covs = np.array([np.eye(means.shape[1]) * v for v in variances])
    return GaussianMixture(means, covs, np.asarray(weights, float))


def test_bhattacharyya_matches_the_overlap_integral():
    # Textbook definition: B = -log \int sqrt(p q) dx, checked by quadrature in 1D.
    mu_a, var_a, mu_b, var_b = 0.3, 0.5, 1.7, 2.0
    bc, _ = integrate.quad(lambda x: np.sqrt(stats.norm.pdf(x, mu_a, np.sqrt(var_a))
                                             * stats.norm.pdf(x, mu_b, np.sqrt(var_b))), -30, 30)
    b = bhattacharyya_distance(np.array([mu_a]), np.array([[var_a]]), np.array([mu_b]), np.array([[var_b]]))
    assert b == pytest.approx(-np.log(bc), rel=1e-8)


def test_bhattacharyya_figure6_form_by_hand():
    # dmu = 2, S = (1 + 3)/2 = 2: Mahalanobis term 4/2 = 2 (no 1/8), log term 0.5 log(2 / sqrt(3)).
    b = bhattacharyya_distance(np.array([0.0]), np.eye(1), np.array([2.0]), 3 * np.eye(1), mean_factor=1.0)
    assert b == pytest.approx(2.0 + 0.5 * np.log(2.0 / np.sqrt(3.0)))


def _spd(rng, k, d):
    a = rng.normal(size=(k, d, d))
    return a @ a.transpose(0, 2, 1) + 0.1 * np.eye(d)


@pytest.mark.parametrize("d", [1, 8, 34])
def test_bhattacharyya_table_matches_the_formula_in_numpy(d):
    rng = np.random.default_rng(d)
    ma, mb = rng.normal(size=(5, d)), rng.normal(size=(3, d))
    ca, cb = _spd(rng, 5, d), _spd(rng, 3, d)
    table = bhattacharyya_table(ma, ca, mb, cb, mean_factor=0.125)
    for j in range(5):
        for i in range(3):
            s = 0.5 * (ca[j] + cb[i])
            dm = ma[j] - mb[i]
            want = (0.125 * dm @ np.linalg.solve(s, dm)
                    + 0.5 * (np.linalg.slogdet(s)[1] - 0.5 * (np.linalg.slogdet(ca[j])[1] + np.linalg.slogdet(cb[i])[1])))
            assert table[j, i] == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_bhattacharyya_table_rejects_a_singular_covariance():
    rng = np.random.default_rng(0)
    cb = _spd(rng, 2, 3)
    cb[1] = np.diag([1.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="positive definite"):
        bhattacharyya_table(rng.normal(size=(2, 3)), _spd(rng, 2, 3), rng.normal(size=(2, 3)), cb, mean_factor=1.0)


def test_matching_carries_prior_weights_forward_hand_computed():
    prior = _mix([[0.0], [10.0]], [1.0, 1.0], [0.7, 0.3])
    new = _mix([[9.5], [0.2]], [1.0, 1.0], [0.6, 0.4])
    out, match = reweight_by_prior(new, prior, mean_factor=1.0)
    assert match.tolist() == [1, 0]
    # 0.6 * 0.3 = 0.18 and 0.4 * 0.7 = 0.28, renormalised.
    np.testing.assert_allclose(out.weights, [0.18 / 0.46, 0.28 / 0.46])


def test_matched_prior_mode_is_discarded_then_pool_refills():
    prior = _mix([[0.0], [10.0]], [1.0, 1.0], [0.5, 0.5])
    # Both heavy new modes are nearest prior 0; the heavier takes it, the next must take prior 1;
    # the third finds the pool empty, which refills, and takes its nearest (prior 0) again.
    new = _mix([[0.1], [0.3], [0.2]], [1.0, 1.0, 1.0], [0.5, 0.3, 0.2])
    assert match_to_prior(new, prior, mean_factor=1.0).tolist() == [0, 1, 0]


def test_order_then_take_keeps_the_k_best_renormalised():
    # Figure 6 step 4 as css.py does it: mixture.take(mixture.order()[:K]).
    rng = np.random.default_rng(3)
    w = rng.random(9)
    mix = _mix(rng.normal(size=(9, 2)), np.ones(9), w / w.sum())
    out = mix.take(mix.order()[:4])
    best = np.argsort(-w)[:4]
    np.testing.assert_allclose(out.means, mix.means[best])
    np.testing.assert_allclose(out.weights, w[best] / w[best].sum())
    assert mix.take(mix.order()[:20]).size == 9


def test_distinct_indices_merges_converged_duplicates_keeping_lowest_cost():
    pts = np.array([[0.0, 0.0], [0.001, -0.002], [1.0, 0.0], [1.003, 0.0], [0.0, 0.5]])
    costs = np.array([2.0, 1.0, 5.0, 4.0, 3.0])
    keep = distinct_indices(pts, costs, np.full(2, 0.01))
    assert sorted(keep.tolist()) == [1, 3, 4]


def test_weights_from_costs_is_a_boltzmann_distribution_and_survives_huge_costs():
    w = weights_from_costs(np.array([1000.0, 1001.0, np.inf]), temperature=1.0)
    np.testing.assert_allclose(w, [1 / (1 + np.exp(-1)), np.exp(-1) / (1 + np.exp(-1)), 0.0])


def test_regularize_covariance_bounds_standard_deviations():
    cov = np.diag([0.0, 1e-6, 100.0])
    out = regularize_covariance(cov, np.full(3, 0.01), np.full(3, 0.5))
    sd = np.sqrt(np.diag(out))
    assert np.all(sd >= 0.01 - 1e-12) and np.all(sd <= np.hypot(0.5, 0.01) + 1e-12)
    np.linalg.cholesky(out)


def test_css_gaussian_samples_have_the_scaled_covariance():
    rng = np.random.default_rng(0)
    cov = np.array([[0.04, 0.01], [0.01, 0.09]])
    mix = GaussianMixture.single(np.array([0.5, -0.2]), cov)
    big = np.full(2, np.inf)
    draw = draw_proposals(rng, mix, 20000, 8.0, ProposalKind.GAUSSIAN, -big, big)
    np.testing.assert_allclose(np.cov(draw.samples.T), 8.0 * cov, atol=0.03)


def test_spherical_volume_matches_the_scaled_ellipsoid():
    cov = np.diag([0.01, 0.04, 0.25])
    r = spherical_radius(cov, 8.0)
    assert r ** 3 == pytest.approx(np.prod(np.sqrt(8.0 * np.diag(cov))))


def test_regular_pattern_lies_on_the_largest_variance_directions():
    cov = np.diag([0.01, 4.0, 0.25])
    off = regular_offsets(cov, 2.0, 6, directions=2)
    # First the largest-variance axis (index 1) at +-sqrt(2 * 4), then axis 2 at +-sqrt(2 * 0.25), then ring 2.
    np.testing.assert_allclose(np.abs(off[:4]).max(axis=1), [np.sqrt(8), np.sqrt(8), np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(np.abs(off[4]), [0, 2 * np.sqrt(8), 0])


def test_proposals_respect_joint_limits_and_weights():
    rng = np.random.default_rng(1)
    mix = _mix([[0.0], [5.0]], [1.0, 1.0], [0.8, 0.2])
    lo, hi = np.array([-0.5]), np.array([5.2])
    for kind in ProposalKind:
        draw = draw_proposals(rng, mix, 4000, 8.0, kind, lo, hi)
        assert draw.samples.min() >= -0.5 and draw.samples.max() <= 5.2
        assert np.mean(draw.component == 0) == pytest.approx(0.8, abs=0.03)
    heavy = draw_proposals(rng, mix, 4000, 8.0, ProposalKind.STUDENT_T, np.array([-np.inf]), np.array([np.inf]))
    gauss = draw_proposals(rng, mix, 4000, 8.0, ProposalKind.GAUSSIAN, np.array([-np.inf]), np.array([np.inf]))
    # Heavy tails: more mass far out than the Gaussian with the same scale matrix.
    far = lambda d: np.mean(np.abs(d.samples[d.component == 0, 0]) > 4 * np.sqrt(8.0))
    assert far(heavy) > far(gauss) + 0.01


def test_log_density_is_the_mixture_density():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 3))
    mix = GaussianMixture(np.array([[0.0, 1.0, 2.0], [1.0, -1.0, 0.5]]),
                          np.stack([a @ a.T + 0.1 * np.eye(3), np.diag([0.5, 2.0, 1.0])]), np.array([0.3, 0.7]))
    x = rng.normal(size=(5, 3))
    ref = sum(w * stats.multivariate_normal(m, c).pdf(x) for m, c, w in zip(mix.means, mix.covs, mix.weights))
    np.testing.assert_allclose(log_density(mix, x), np.log(ref), rtol=1e-10)
    # Far from every mode the log stays finite (no underflow to -inf).
    assert np.isfinite(log_density(mix, np.full((1, 3), 60.0)))[0]
