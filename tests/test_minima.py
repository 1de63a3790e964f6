"""The section-7 sampling study: minima merging, Mahalanobis distances, volume matching, CSS vs SS."""

from __future__ import annotations

import numpy as np
import pytest

from simbench.studies.minima import (
    ExploreSettings, MergeTolerance, SamplingMethod, absorb_unconverged, explore_minima, find_minimum, merge_minima,
    observable_covariance, std_distance,
)
from tracker.sampling import spherical_radius

TOL = MergeTolerance(param=0.05, cost_rel=0.01)


def test_samples_closer_than_tolerance_count_once():
    x = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0]])
    minima = merge_minima(x, np.array([1.0, 1.005]), TOL)
    assert minima.n_new == 1
    assert minima.hits.tolist() == [2]
    assert minima.labels.tolist() == [0, 0]


def test_samples_farther_than_tolerance_count_twice():
    x = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0]])
    minima = merge_minima(x, np.array([1.0, 1.0]), TOL)
    assert minima.n_new == 2
    assert minima.hits.tolist() == [1, 1]


def test_equal_positions_but_different_costs_are_different_minima():
    x = np.zeros((2, 3))
    assert merge_minima(x, np.array([1.0, 1.5]), TOL).n_new == 2


def test_samples_back_in_the_starting_minimum_are_not_new():
    ref = (np.zeros(3), 2.0)
    x = np.array([[0.01, 0.0, 0.0], [1.0, 0.0, 0.0], [1.02, 0.0, 0.0], [0.0, -0.02, 0.0]])
    f = np.array([2.001, 3.0, 3.01, 2.0])
    minima = merge_minima(x, f, TOL, reference=ref)
    assert minima.n_new == 1
    assert minima.hits.tolist() == [2, 2]
    assert minima.labels.tolist() == [0, 1, 1, 0]
    # The lowest-cost sample represents its minimum.
    np.testing.assert_allclose(minima.x[1], [1.0, 0.0, 0.0])


def test_unconverged_samples_count_only_at_known_minima():
    minima = merge_minima(np.array([[1.0, 0.0]]), np.array([3.0]), TOL, reference=(np.zeros(2), 2.0))
    stuck = np.array([[0.01, 0.0], [1.0, 0.02], [5.0, 5.0]])
    minima2, labels = absorb_unconverged(minima, stuck, np.array([2.0, 3.0, 2.5]), TOL)
    assert labels.tolist() == [0, 1, -1]
    assert minima2.hits.tolist() == [1, 2]
    assert minima2.n_new == 1


def test_std_distance_is_mahalanobis_and_skips_pinned_directions():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4))
    cov = A @ A.T + 0.1 * np.eye(4)
    mu = rng.normal(size=4)
    x = rng.normal(size=(5, 4))
    expected = np.sqrt(np.einsum("ij,jk,ik->i", x - mu, np.linalg.inv(cov), x - mu))
    np.testing.assert_allclose(std_distance(x, mu, cov), expected, rtol=1e-10)
    # A DOF pinned on a limit has zero variance: motion along it is not counted.
    pinned = np.diag([4.0, 1.0, 0.0])
    d = std_distance(np.array([[2.0, 1.0, 5.0]]), np.zeros(3), pinned)
    np.testing.assert_allclose(d, [np.sqrt(2.0)])


def test_observable_covariance_leaves_out_active_dofs_and_flat_directions():
    rng = np.random.default_rng(8)
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    block = Q @ np.diag([5.0, 0.5, 1e-14]) @ Q.T      # one flat, non-axis-aligned direction
    H = np.zeros((4, 4))
    H[np.ix_([0, 1, 3], [0, 1, 3])] = block
    H[2, 2] = 7.0
    cov, flat = observable_covariance(H, np.array([False, False, True, False]))
    assert flat == 1
    expected = np.zeros((4, 4))
    expected[np.ix_([0, 1, 3], [0, 1, 3])] = Q[:, :2] @ np.diag([1 / 5.0, 1 / 0.5]) @ Q[:, :2].T
    np.testing.assert_allclose(cov, expected, atol=1e-12)


def _log_unit_ball_volume(n: int) -> float:
    from scipy.special import gammaln
    return 0.5 * n * np.log(np.pi) - gammaln(0.5 * n + 1.0)


@pytest.mark.parametrize("scale", [1.0, 4.0, 8.0])
def test_spherical_radius_gives_the_scaled_css_ellipsoid_volume(scale):
    rng = np.random.default_rng(11)
    n = 7
    A = rng.normal(size=(n, n)) * np.logspace(-2, 1, n)
    cov = A @ A.T
    r = spherical_radius(cov, scale)
    semi_axes = np.sqrt(scale * np.linalg.eigvalsh(cov))
    log_ellipsoid = _log_unit_ball_volume(n) + np.sum(np.log(semi_axes))
    log_ball = _log_unit_ball_volume(n) + n * np.log(r)
    assert log_ball == pytest.approx(log_ellipsoid, abs=1e-9)


def test_spherical_radius_volume_by_monte_carlo_in_3d():
    """Count uniform points of a box inside the scaled ellipsoid and inside the ball: same fraction."""
    rng = np.random.default_rng(5)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    cov = R @ np.diag([0.5, 0.08, 0.01]) @ R.T
    scale = 4.0
    r = spherical_radius(cov, scale)
    half = np.sqrt(scale * 0.5) * 1.01
    pts = rng.uniform(-half, half, size=(400_000, 3))
    inside_ellipsoid = np.einsum("ij,jk,ik->i", pts, np.linalg.inv(scale * cov), pts) <= 1.0
    inside_ball = np.einsum("ij,ij->i", pts, pts) <= r * r
    assert inside_ball.mean() == pytest.approx(inside_ellipsoid.mean(), rel=0.03)


class CurvedValley:
    """A 4-D cost with a narrow, curved, low-cost valley along x0 holding 9 minima.

    f = 0.5 ((x1 - A x0^2) / W)^2 + 0.5 |x[2:] / W|^2 + C (1 - cos(2 pi x0)); minima at x0 = -4..4
    (bounds |x0| <= 4.5), x1 = A x0^2, x[2:] = 0. At x = 0 the valley direction has standard deviation
    1 / (2 pi sqrt(C)) ~ 0.32 while the others have W = 0.01: an ill-conditioned covariance, as
    for monocular depth. Exact gradient; Gauss-Newton Hessian for the valley term.
    """

    A, W, C = 0.3, 0.01, 0.25
    dim = 4
    lower = np.array([-4.5, -np.inf, -np.inf, -np.inf])
    upper = np.array([4.5, np.inf, np.inf, np.inf])

    def cost(self, x):
        return self.cost_grad_hess(x)[0]

    def cost_grad_hess(self, x):
        r = np.concatenate([[x[1] - self.A * x[0] ** 2], x[2:]]) / self.W
        J = np.zeros((3, 4))
        J[0, 0], J[0, 1] = -2 * self.A * x[0] / self.W, 1 / self.W
        J[1, 2] = J[2, 3] = 1 / self.W
        w = 2 * np.pi
        f = 0.5 * r @ r + self.C * (1 - np.cos(w * x[0]))
        g = J.T @ r
        g[0] += self.C * w * np.sin(w * x[0])
        H = J.T @ J
        H[0, 0] += self.C * w * w * np.cos(w * x[0])
        return f, g, H


def test_css_finds_more_minima_than_spherical_sampling_in_a_narrow_valley():
    valley = CurvedValley()
    start = find_minimum(valley, np.array([0.05, 0.01, 0.0, 0.0]), max_iter=100)
    np.testing.assert_allclose(start.x, 0.0, atol=1e-6)
    settings = ExploreSettings(scales=(4.0, 8.0), samples=40, max_iter=100, merge=TOL)
    runs = explore_minima(valley, start, settings, np.random.default_rng(2024))
    found = {(r.method, r.scale): r.minima.n_new for r in runs}
    for s in settings.scales:
        assert found[SamplingMethod.CSS, s] > found[SamplingMethod.SS, s]
    assert found[SamplingMethod.CSS, 8.0] >= 3
    for r in runs:
        # Every minimum found is one of the valley's true minima (integer x0 on the parabola).
        new = r.minima.x[r.minima.new]
        np.testing.assert_allclose(new[:, 0], np.round(new[:, 0]), atol=1e-4)
        np.testing.assert_allclose(new[:, 1], valley.A * new[:, 0] ** 2, atol=1e-4)
        assert np.all(r.samples_x[:, 0] >= -4.5) and np.all(r.samples_x[:, 0] <= 4.5)


class Quadratic:
    """f = 0.5 x^T H x in 6-D with a 10^4 spread of curvatures, bounds far away."""

    dim = 6
    lower = np.full(6, -1e3)
    upper = np.full(6, 1e3)
    H = np.diag(np.logspace(0, 4, 6))

    def cost(self, x):
        return 0.5 * x @ self.H @ x

    def cost_grad_hess(self, x):
        return self.cost(x), self.H @ x, self.H


def test_css_samples_have_lower_median_cost_than_equal_volume_spherical_ones():
    """On a quadratic the CSS cost is 0.5 s chi2_n while SS's has mean 0.5 s n GM(lambda) AM(1/lambda) >= it."""
    q = Quadratic()
    start = find_minimum(q, np.full(6, 0.01), max_iter=50)
    runs = explore_minima(q, start, ExploreSettings(scales=(1.0, 8.0), samples=200, merge=TOL),
                          np.random.default_rng(7))
    by = {(r.method, r.scale): r for r in runs}
    for s in (1.0, 8.0):
        css, ss = by[SamplingMethod.CSS, s], by[SamplingMethod.SS, s]
        assert np.median(css.samples_cost) < 0.2 * np.median(ss.samples_cost)
        # Both fall back into the single minimum: nothing new to find.
        assert css.minima.n_new == ss.minima.n_new == 0
        assert css.minima.hits[0] == ss.minima.hits[0] == 200


def _cli_args(*argv: str):
    import argparse

    from simbench.cli import minima as cli

    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    return parser.parse_args(["minima", *argv])


@pytest.mark.parametrize("argv, field", [
    (("--scales", "1,x"), "--scales"),
    (("--scales", "0,4"), "--scales"),
    (("--seeds", "1,1"), "--seeds"),
    (("--spectrum-models", "arm9"), "--spectrum-models"),
    (("--merge-param", "-1"), "--merge-param"),
])
def test_cli_bad_flags_are_input_errors(tmp_path, argv, field):
    from tracker.errors import InputError

    args = _cli_args(*argv, "--synthetic", "--out", str(tmp_path / "out"))
    with pytest.raises(InputError) as exc:
        args.func(args)
    assert exc.value.source == field
    assert not (tmp_path / "out").exists()


def test_cli_synthetic_study_writes_the_report(tmp_path):
    out = tmp_path / "minima"
    args = _cli_args("--synthetic", "--model", "arm8", "--spectrum-models", "arm8,body34", "--scales", "1,8",
                     "--samples", "6", "--seeds", "0,1", "--max-iter", "60", "--out", str(out))
    assert args.func(args) == 0
    assert sorted(p.name for p in out.iterdir()) == ["figure13.png", "figure5.png", "study.json", "table1.csv",
                                                     "table1.md"]
    rows = (out / "table1.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2 * 2  # header + seeds x methods x scales
    md = (out / "table1.md").read_text()
    assert "| CSS | 8 | 180 |" in md and "sigma_max / sigma_min at a minimum, body34" in md
    assert (out / "figure5.png").read_bytes()[:4] == b"\x89PNG"
    # An existing output folder is refused without --force.
    from tracker.errors import InputError

    with pytest.raises(InputError):
        args.func(args)


@pytest.mark.render
def test_study_problem_from_a_generated_sequence(tmp_path):
    from simbench.generation.generate import generate
    from simbench.studies.minima import joint_objective, sequence_problem
    from simbench.generation.scenes import load_scene
    from simbench.sequence import load_ground_truth
    from tracker.errors import InputError

    seq = generate(load_scene("ci-arm"), tmp_path / "ci-arm", 3, progress=False)
    problem = sequence_problem(seq, "arm8")
    gt = load_ground_truth(seq)
    np.testing.assert_allclose(problem.q_true, gt.qpos[0])
    assert problem.model.props.stature == gt.stature
    objective = joint_objective(problem, sigma_px=2.0)
    # init.json clicks are the true projections plus 2 px noise: the cost at the truth is ~ chi2 / 2.
    assert objective.cost(problem.q_true) < 0.5 * 2 * len(problem.model.joint_names) * 4
    start = find_minimum(objective, problem.q_true, max_iter=500)
    assert start.cost <= objective.cost(problem.q_true)
    with pytest.raises(InputError):
        sequence_problem(seq, "body34")
