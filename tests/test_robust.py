"""Robust potentials: closed forms, derivatives, the rho'(0) = nu/sigma^2 normalisation, and robustness."""

import numpy as np
import pytest
from scipy.optimize import minimize

from tracker.errors import InputError
from tracker.robust import POTENTIALS, make_potential

S = np.array([0.0, 0.3, 1.0, 4.0, 17.0, 250.0])


def test_closed_forms():
    sigma, nu = 2.0, 0.7
    np.testing.assert_allclose(make_potential("lorentzian", sigma, nu).rho(S), nu * np.log(1 + S / sigma**2))
    np.testing.assert_allclose(make_potential("leclerc", sigma, nu).rho(S), nu * (1 - np.exp(-S / sigma**2)))
    np.testing.assert_allclose(make_potential("gaussian", sigma, nu).rho(S), nu * S / sigma**2)


@pytest.mark.parametrize("name", list(POTENTIALS))
def test_zero_and_slope_at_zero(name):
    p = make_potential(name, 1.5, 0.4)
    assert p.rho(0.0) == 0.0
    np.testing.assert_allclose(p.drho(0.0), 0.4 / 1.5**2, rtol=1e-12)
    assert np.all(np.diff(p.rho(S)) > 0), "a potential increases with the squared residual"


@pytest.mark.parametrize("name", list(POTENTIALS))
def test_derivatives_match_finite_differences(name):
    p = make_potential(name, 1.3, 2.0)
    s = S[1:]
    h = 1e-5 * (1 + s)
    np.testing.assert_allclose(p.drho(s), (p.rho(s + h) - p.rho(s - h)) / (2 * h), rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(p.d2rho(s), (p.drho(s + h) - p.drho(s - h)) / (2 * h), rtol=1e-5, atol=1e-12)
    # second-order weight = half the curvature of rho(r^2) in r, where that is positive
    r = np.sqrt(s)
    hr = 1e-4
    curv = (p.rho((r + hr) ** 2) - 2 * p.rho(r**2) + p.rho((r - hr) ** 2)) / hr**2
    np.testing.assert_allclose(p.second_order_weight(s), np.maximum(curv / 2, 0), rtol=1e-4, atol=1e-7)


def test_robust_potentials_saturate_or_grow_slowly():
    big = 1e6
    assert make_potential("leclerc", 1.0, 1.0).rho(big) <= 1.0
    assert make_potential("lorentzian", 1.0, 1.0).rho(big) < 1e-3 * make_potential("gaussian", 1.0, 1.0).rho(big)


def test_shape_preserved_and_negative_rejected():
    p = make_potential("lorentzian", 1.0, 1.0)
    assert p.rho(np.ones((2, 3))).shape == (2, 3)
    with pytest.raises(ValueError):
        p.rho(-1.0)


@pytest.mark.parametrize("field,kwargs", [
    ("potential", dict(name="huber", sigma=1.0, nu=1.0)),
    ("sigma", dict(name="leclerc", sigma=0.0, nu=1.0)),
    ("nu", dict(name="leclerc", sigma=1.0, nu=float("nan"))),
])
def test_bad_config_is_input_error(field, kwargs):
    with pytest.raises(InputError, match=field):
        make_potential(source="variant.toml", **kwargs)


@pytest.mark.parametrize("name", ["lorentzian", "leclerc"])
def test_robust_line_fit_beats_least_squares_with_outliers(name):
    rng = np.random.default_rng(3)
    x = np.linspace(-1, 1, 120)
    y = 2.0 * x + 0.5 + rng.normal(0, 0.02, x.size)
    bad = rng.choice(x.size, 30, replace=False)
    y[bad] += rng.uniform(2, 6, bad.size)  # one-sided gross outliers bias least squares
    truth = np.array([2.0, 0.5])

    def cost(theta, pot):
        r = y - (theta[0] * x + theta[1])
        return float(np.sum(pot.rho(r * r)))

    ls = minimize(cost, np.zeros(2), args=(make_potential("gaussian", 0.05, 1.0),)).x
    robust = ls
    for sigma in (1.0, 0.3, 0.1, 0.05):  # graduated non-convexity: shrink the inlier scale
        robust = minimize(cost, robust, args=(make_potential(name, sigma, 1.0),), method="Nelder-Mead",
                          options=dict(xatol=1e-7, fatol=1e-10, maxiter=4000)).x
    assert np.linalg.norm(ls - truth) > 0.5
    assert np.linalg.norm(robust - truth) < 0.02
