"""CSS and the sample-and-optimize trackers on toy TrackingProblems with known minima (no images)."""

from dataclasses import replace

import numpy as np
import pytest

from tracker.optimizer import minimize
from tracker.problem import InitialState
from tracker.search.base import BudgetConfig, DynamicsConfig
from tracker.search.css import CSSConfig, CSSTracker
from tracker.depth_flip import depth_flip_point, flip_limb
from tracker.search.mht import MHTConfig, MHTTracker
from tracker.search.single import SingleConfig, SingleTracker


class ResidualObjective:
    """f = |r(x)|^2 with a central-difference Jacobian; Gauss-Newton Hessian 2 J^T J."""

    def __init__(self, residual, lower, upper):
        self.residual, self.lower, self.upper = residual, np.asarray(lower, float), np.asarray(upper, float)
        self.dim = self.lower.size

    def cost(self, x):
        r = self.residual(x)
        return float(r @ r)

    def cost_grad_hess(self, x):
        r = self.residual(x)
        h = 1e-6
        jac = np.stack([(self.residual(x + h * e) - self.residual(x - h * e)) / (2 * h) for e in np.eye(self.dim)], 1)
        return float(r @ r), 2 * jac.T @ r, 2 * jac.T @ jac


class ToyProblem:
    """A static cost over T frames; joints_cam maps the state to J points in front of a camera."""

    def __init__(self, residual, joints, init_x, init_cov, lower, upper, num_frames=6, limbs=()):
        self._objective = ResidualObjective(residual, lower, upper)
        self._joints = joints
        self.dim = len(init_x)
        self.num_frames, self.fps = num_frames, 25.0
        self.linear_dofs = np.zeros(self.dim, bool)
        self.limbs = limbs
        self.joint_names = tuple(f"j{k}" for k in range(len(joints(np.asarray(init_x, float)))))
        self._init = InitialState(np.asarray(init_x, float), np.asarray(init_cov, float))

    @property
    def bounds(self):
        return self._objective.lower, self._objective.upper

    def initial_state(self):
        return self._init

    def objective(self, t, reference=None, predicted=None):
        return self._objective

    def prepare(self, t, references):
        """Nothing to measure ahead: the cost is given."""

    def optimize(self, objective, x0, max_cost_evals):
        return minimize(objective, x0, max_cost_evals=max_cost_evals)

    def joints_cam(self, x):
        return self._joints(x)

    def joints_cam_jacobian(self, x):
        h = 1e-6
        return np.stack([(self._joints(x + h * e) - self._joints(x - h * e)) / (2 * h) for e in np.eye(self.dim)], -1)


def double_well(num_frames=6):
    """Minima at (+-1, 0), equal cost 0, barrier of height 1 at x0 = 0; starts in the right well."""
    res = lambda x: np.array([x[0] ** 2 - 1.0, 0.5 * x[1]])
    joints = lambda x: np.array([[x[0], x[1], 3.0]])
    # Covariance of the right well: inverse GN Hessian 2 J^T J = diag(8, 0.5).
    return ToyProblem(res, joints, [1.0, 0.0], np.diag([1 / 8, 2.0]), [-3, -3], [3, 3], num_frames)


STILL = DynamicsConfig(rot_speed_rad_s=0.5)
BUDGET = BudgetConfig(evals_per_frame=600, evals_per_optimization=40)


def test_css_finds_both_modes_of_a_two_mode_cost_and_keeps_them():
    problem = double_well()
    cfg = CSSConfig(samples=20, max_modes=4, mode_weights="likelihood")
    tracker = CSSTracker(problem, cfg, STILL, BUDGET, np.random.default_rng(0))
    result = tracker.run()
    for frame in result.frames[1:]:
        x0 = np.sort(frame.modes.means[:, 0])
        assert frame.modes.size == 2
        np.testing.assert_allclose(x0, [-1.0, 1.0], atol=1e-3)
        np.testing.assert_allclose(frame.modes.weights, [0.5, 0.5], atol=0.05)
        np.testing.assert_allclose(frame.costs, 0.0, atol=1e-8)
    # Statistics are recorded per frame, never printed.
    assert [s.t for s in result.stats] == list(range(problem.num_frames))
    assert all(0 < s.cost_evals <= BUDGET.evals_per_frame for s in result.stats)


def test_unscaled_sampling_stays_trapped_where_scaled_sampling_escapes():
    # Scale 0.05 keeps the samples inside the starting basin: the left mode is never found.
    problem = double_well(num_frames=3)
    narrow = CSSTracker(problem, CSSConfig(samples=20, scale=0.05), STILL, BUDGET, np.random.default_rng(0)).run()
    assert all(f.modes.size == 1 and f.modes.means[0, 0] > 0 for f in narrow.frames)


@pytest.mark.parametrize("proposal", ["student_t", "regular", "spherical"])
def test_css_proposal_options_find_the_second_mode(proposal):
    tracker = CSSTracker(double_well(num_frames=3), CSSConfig(samples=20, proposal=proposal, scale=14.0),
                         STILL, BUDGET, np.random.default_rng(2))
    last = tracker.run().frames[-1]
    assert np.any(last.modes.means[:, 0] < -0.99) and np.any(last.modes.means[:, 0] > 0.99)


def test_same_seed_same_track_and_budget_is_respected():
    def run(seed):
        return CSSTracker(double_well(3), CSSConfig(samples=30), STILL, BudgetConfig(120, 20),
                          np.random.default_rng(seed)).run()
    a, b = run(5), run(5)
    for fa, fb in zip(a.frames, b.frames):
        np.testing.assert_array_equal(fa.modes.means, fb.modes.means)
    assert all(s.cost_evals <= 120 for s in a.stats)
    assert all(s.samples < 30 for s in a.stats)


def test_single_tracker_follows_one_basin():
    res = SingleTracker(double_well(3), SingleConfig(), STILL, BUDGET, np.random.default_rng(0)).run()
    assert all(f.modes.size == 1 for f in res.frames)
    np.testing.assert_allclose(res.frames[-1].estimate_x, [1.0, 0.0], atol=1e-4)


def test_mht_tracker_runs_the_mixture_pipeline():
    res = MHTTracker(double_well(3), MHTConfig(samples=12, noise_std_rad=0.05), STILL, BUDGET,
                     np.random.default_rng(0)).run()
    # Unscaled covariance support plus small spherical noise: the seeds stay near the tracked mode.
    assert all(np.all(f.modes.means[:, 0] > 0) for f in res.frames)
    np.testing.assert_allclose(res.frames[-1].estimate_x, [1.0, 0.0], atol=1e-3)


# --- kinematic jumps ------------------------------------------------------------------------------

PARENT = np.array([0.1, -0.05, 3.0])
LENGTH = 0.4
F_PX = 500.0


def limb_joints(x):
    """A limb hanging from a fixed parent: x = (azimuth about the camera's y axis, elevation)."""
    az, el = x
    child = PARENT + LENGTH * np.array([np.sin(az) * np.cos(el), np.sin(el), -np.cos(az) * np.cos(el)])
    return np.stack([PARENT, child])


def limb_problem(target_x):
    """Cost: pixel error of the child's projection; the limb sloped towards or away fits equally."""
    uv = lambda p: F_PX * p[:2] / p[2]
    target = uv(limb_joints(np.asarray(target_x))[1])
    res = lambda x: (uv(limb_joints(x)[1]) - target) / 2.0
    return ToyProblem(res, limb_joints, target_x, np.diag([1e-4, 1e-4]), [-np.pi, -1.4], [np.pi, 1.4],
                      num_frames=3, limbs=((0, 1),))


def test_depth_flip_keeps_the_projection_and_the_limb_length():
    p, c = PARENT, limb_joints(np.array([0.5, 0.2]))[1]
    f = depth_flip_point(p, c)
    np.testing.assert_allclose(f[:2] / f[2], c[:2] / c[2], atol=1e-12)
    assert np.linalg.norm(f - p) == pytest.approx(LENGTH)
    assert (f[2] - p[2]) * (c[2] - p[2]) < 0


def test_flip_limb_solves_the_joint_angles_of_the_flipped_limb():
    problem = limb_problem([0.5, 0.2])
    x = np.array([0.5, 0.2])
    flipped = flip_limb(problem, x, (0, 1), *problem.bounds, iterations=20)
    j0, j1 = problem.joints_cam(x)[1], problem.joints_cam(flipped)[1]
    np.testing.assert_allclose(j1[:2] / j1[2], j0[:2] / j0[2], atol=1e-6)
    assert (j1[2] - PARENT[2]) * (j0[2] - PARENT[2]) < 0


def test_css_kj_finds_the_depth_flipped_mode_that_narrow_sampling_misses():
    problem = limb_problem([0.5, 0.2])
    narrow = CSSConfig(samples=6, scale=0.05)
    plain = CSSTracker(problem, narrow, STILL, BUDGET, np.random.default_rng(0)).run().frames[-1]
    kj = CSSTracker(problem, replace(narrow, kinematic_jumps=True), STILL, BUDGET,
                    np.random.default_rng(0)).run().frames[-1]
    depth_sign = lambda f: {bool(np.sign(j[1, 2] - PARENT[2]) > 0) for j in f.joints_cam}
    assert len(depth_sign(plain)) == 1
    assert depth_sign(kj) == {True, False}
    np.testing.assert_allclose(kj.costs, 0.0, atol=1e-6)


def test_frame_zero_reports_the_initialization_for_optimizing_trackers():
    problem = double_well(2)
    init = problem.initial_state()
    for tracker in (CSSTracker(problem, CSSConfig(samples=10), STILL, BUDGET, np.random.default_rng(0)),
                    SingleTracker(problem, SingleConfig(), STILL, BUDGET, np.random.default_rng(0))):
        first = tracker.step(0)
        np.testing.assert_array_equal(first.estimate_x, init.x)
        assert tracker.stats[0].cost_evals == 1 and tracker.stats[0].samples <= 1


def quartic_wells(num_frames=3):
    """Four equal minima at (+-1, +-1): a proposal wide enough reaches all, most seeds repeat one."""
    res = lambda x: np.array([x[0] ** 2 - 1.0, x[1] ** 2 - 1.0])
    joints = lambda x: np.array([[x[0], x[1], 3.0]])
    return ToyProblem(res, joints, [1.0, 1.0], np.diag([1 / 8, 1 / 8]), [-3, -3], [3, 3], num_frames)


def test_probe_finds_the_same_modes_with_fewer_evaluations():
    def run(probe):
        problem = quartic_wells()
        # Heavy initial damping and no tolerance: each full fit crawls towards its cap, as on the image cost.
        problem.optimize = lambda obj, x0, cap: minimize(obj, x0, max_cost_evals=cap, gtol=1e-14, xtol=0, ftol=0, lam0=1e3)
        tracker = CSSTracker(problem, CSSConfig(samples=30, scale=14.0, probe_evals=probe),
                             STILL, BudgetConfig(2000, 40), np.random.default_rng(4))
        res = tracker.run()
        return res.frames[-1], sum(s.cost_evals for s in res.stats[1:])
    full, full_evals = run(0)
    probed, probed_evals = run(4)
    corners = lambda f: {tuple(np.sign(m).astype(int)) for m in f.modes.means}
    assert corners(probed) == corners(full)
    assert len(corners(full)) >= 3
    np.testing.assert_allclose(np.abs(probed.modes.means), 1.0, atol=1e-3)
    assert probed_evals < 0.8 * full_evals


def test_posterior_weights_prefer_the_mode_the_track_came_from():
    # Two equal-cost minima: with eq. 3 weighting the one under the temporal prior (x0 = +1) wins.
    def last(weights):
        cfg = CSSConfig(samples=20, max_modes=4, scale=14.0, mode_weights=weights)
        return CSSTracker(double_well(3), cfg, STILL, BUDGET, np.random.default_rng(0)).run().frames[-1]
    weighted = last("posterior")
    assert weighted.modes.size == 2
    right = int(np.argmax(weighted.modes.means[:, 0]))
    assert weighted.modes.weights[right] > 0.99
    assert weighted.estimate_x[0] > 0.99


class ShiftingWells(ToyProblem):
    """The double well with a per-frame cost lift on each well: `lifts(t)` -> (left, right), added
    near x0 = -1 and x0 = +1. The track starts in the right well (weight 0.9) with the left one as
    the alternative (0.1)."""

    def __init__(self, lifts, num_frames=8):
        res = lambda x: np.array([x[0] ** 2 - 1.0, 0.5 * x[1]])
        joints = lambda x: np.array([[x[0], x[1], 3.0]])
        super().__init__(res, joints, [1.0, 0.0], np.diag([1 / 8, 2.0]), [-3, -3], [3, 3], num_frames)
        self._init = InitialState(np.array([1.0, 0.0]), np.diag([1 / 8, 2.0]),
                                  ((np.array([-1.0, 0.0]), np.diag([1 / 8, 2.0]), 0.1),), 0.9)
        lo, hi = self._objective.lower, self._objective.upper

        def frame(left, right):
            bump = lambda x, c, h: np.sqrt(h) * np.exp(-4 * (x[0] - c) ** 2)
            return ResidualObjective(lambda x: np.append(res(x), [bump(x, -1, left), bump(x, 1, right)]), lo, hi)
        self._frames = [frame(*lifts(t)) for t in range(num_frames)]

    def objective(self, t, reference=None, predicted=None):
        return self._frames[t]


def _track_wells(lifts, weights):
    # Each prior mean is re-optimized (as the image variants do), so an unlikely well is kept.
    cfg = CSSConfig(samples=20, max_modes=4, scale=0.05, temperature=0.01, mode_weights=weights,
                    optimize_prior_means=True)
    return CSSTracker(ShiftingWells(lifts), cfg, STILL, BUDGET, np.random.default_rng(0)).run().frames


def test_likelihood_weights_ignore_the_prior_and_figure6_carries_the_ancestors_weights():
    """Equal costs in every frame: the likelihood weights split evenly; Figure 6's step 5 keeps the
    initialization's 9:1 split frame after frame (each mode times its matched ancestor's weight)."""
    for weights, expected in (("likelihood", [0.5, 0.5]), ("fig6", [0.9, 0.1])):
        for f in _track_wells(lambda t: (0.0, 0.0), weights)[1:]:
            right_first = np.argsort(-f.modes.means[:, 0])
            np.testing.assert_allclose(f.modes.weights[right_first], expected, atol=0.02)


def test_figure6_locks_in_the_incumbent_mode_and_likelihood_weights_do_not():
    """Frames 1-3 favour the right well by e^10 each (lift 0.1 at T = 0.01), frames 4-7 the left by
    e^15 each. Weighted by the likelihood the estimate moves to the left well at frame 4; Figure 6's
    product compounds the first three frames' e^-30 into the left mode's weight, so the incumbent
    keeps the estimate past frame 4. The posterior (eq. 3) compounds too, through the prior's
    weights, so it switches no earlier than the likelihood weights."""
    lifts = lambda t: (0.1, 0.0) if 1 <= t <= 3 else ((0.0, 0.15) if t >= 4 else (0.0, 0.0))
    first_left = {}
    for weights in ("likelihood", "fig6", "posterior"):
        frames = _track_wells(lifts, weights)
        assert all(f.modes.size == 2 for f in frames), "both wells stay in the mixture"
        left = [t for t, f in enumerate(frames) if f.estimate_x[0] < 0]
        assert left and left == list(range(left[0], len(frames))), f"{weights}: once left, stays left"
        first_left[weights] = left[0]
    assert first_left["likelihood"] == 4
    assert first_left["fig6"] > 4
    assert first_left["posterior"] >= 4


class MovingWells(ToyProblem):
    """Two wells that both move by +0.1 per frame (at -1 + 0.1 t and 1 + 0.1 t), plus a motion term
    that says "x moved by +0.1 from where the frame's reference was": 0.5 (x - reference - 0.1)^2.
    Judged from its own previous mean, each well's mode is explained equally well; judged from the
    other well's, a mode pays for a jump of two units."""

    def __init__(self, num_frames=4):
        self._wells = lambda x, t: np.array([(x[0] - 0.1 * t) ** 2 - 1.0, 0.5 * x[1]])
        joints = lambda x: np.array([[x[0], x[1], 3.0]])
        super().__init__(lambda x: self._wells(x, 0), joints, [1.0, 0.0], np.diag([1 / 8, 2.0]), [-3, -3], [3, 3],
                         num_frames)
        self._init = InitialState(np.array([1.0, 0.0]), np.diag([1 / 8, 2.0]),
                                  ((np.array([-1.0, 0.0]), np.diag([1 / 8, 2.0]), 0.4),), 0.6)

    def objective(self, t, reference=None, predicted=None):
        lo, hi = self.bounds
        if reference is None:
            return ResidualObjective(lambda x: self._wells(x, t), lo, hi)
        ref = np.array(reference, float)
        return ResidualObjective(lambda x: np.append(self._wells(x, t), np.sqrt(0.5) * (x[0] - ref[0] - 0.1)), lo, hi)


@pytest.mark.parametrize("anchor", ["mode", "estimate"])
def test_each_mode_is_judged_by_the_motion_from_its_own_previous_mean(anchor):
    cfg = CSSConfig(samples=20, max_modes=4, scale=0.05, optimize_prior_means=True, mode_weights="likelihood",
                    motion_anchor=anchor)
    frames = CSSTracker(MovingWells(), cfg, STILL, BUDGET, np.random.default_rng(0)).run().frames
    for t, f in enumerate(frames[1:], start=1):
        assert f.modes.size == 2
        order = np.argsort(f.modes.means[:, 0])
        np.testing.assert_allclose(f.modes.means[order[1], 0], 1 + 0.1 * t, atol=1e-3)
        if anchor == "mode":
            np.testing.assert_allclose(f.modes.means[order[0], 0], -1 + 0.1 * t, atol=1e-3)
            np.testing.assert_allclose(f.costs[order], 0.0, atol=1e-6)  # both explained by their own motion
        else:
            assert f.costs[order][0] > 0.5, "the left mode is charged the motion from the right mode's pose"


class RecordingWells(MovingWells):
    """MovingWells that keeps every (frame, reference, predicted) its objectives were built with."""

    def __init__(self):
        super().__init__(num_frames=4)
        self.asked = []
        self.prepared = []

    def objective(self, t, reference=None, predicted=None):
        if reference is not None:
            self.asked.append((t, np.array(reference), None if predicted is None else np.array(predicted)))
        return super().objective(t, reference, predicted)

    def prepare(self, t, references):
        self.prepared.append((t, np.array(references)))


def _recorded_run(tracker: str) -> RecordingWells:
    """RecordingWells after a whole run of css (both wells' modes kept) or of the single tracker."""
    problem = RecordingWells()
    if tracker == "css":
        cfg = CSSConfig(samples=20, max_modes=4, scale=0.05, optimize_prior_means=True, mode_weights="likelihood")
        CSSTracker(problem, cfg, STILL, BUDGET, np.random.default_rng(0)).run()
    else:
        SingleTracker(problem, SingleConfig(), STILL, BUDGET, np.random.default_rng(0)).run()
    return problem


@pytest.mark.parametrize("tracker", ["css", "single"])
def test_each_reference_comes_with_its_last_motion_carried_on(tracker):
    """Both wells move +0.1 per frame: from frame 2 on, every objective's prediction is its
    reference (a mode's previous mean, or the single estimate) moved on by that state's last
    displacement; at frame 1 nothing has moved yet, so there is none."""
    problem = _recorded_run(tracker)
    assert {t for t, _, _ in problem.asked} == {1, 2, 3}
    assert all(p is None for t, _, p in problem.asked if t == 1)
    later = [(r, p) for t, r, p in problem.asked if t >= 2]
    assert len(later) >= (4 if tracker == "css" else 2)        # css: both modes, every frame
    for r, p in later:
        np.testing.assert_allclose(p - r, [0.1, 0.0], atol=2e-3)


def test_css_starts_from_every_initial_hypothesis_with_its_weight():
    # Narrow sampling cannot cross the barrier, so the left mode exists only if the first mixture
    # carried it: the initialization's alternative interpretation.
    problem = double_well(num_frames=3)
    problem._init = InitialState(np.array([1.0, 0.0]), np.diag([1 / 8, 2.0]),
                                 ((np.array([-1.0, 0.0]), np.diag([1 / 8, 2.0]), 0.25),), 0.75)
    tracker = CSSTracker(problem, CSSConfig(samples=20, scale=0.05), STILL, BUDGET, np.random.default_rng(0))
    first = tracker.step(0)
    np.testing.assert_allclose(first.modes.means[:, 0], [1.0, -1.0])
    np.testing.assert_allclose(first.modes.weights, [0.75, 0.25])
    np.testing.assert_allclose(first.estimate_x, [1.0, 0.0])
    later = tracker.step(1)
    assert np.any(later.modes.means[:, 0] < -0.99) and np.any(later.modes.means[:, 0] > 0.99)


def test_initial_state_components_put_the_best_first():
    init = InitialState(np.zeros(2), np.eye(2), ((np.ones(2), 2 * np.eye(2), 0.4),), 0.6)
    means, covs, weights = init.components()
    np.testing.assert_array_equal(means, [[0, 0], [1, 1]])
    np.testing.assert_array_equal(covs[1], 2 * np.eye(2))
    np.testing.assert_allclose(weights, [0.6, 0.4])
    single = InitialState(np.zeros(2), np.eye(2)).components()
    assert single[0].shape == (1, 2) and single[2].tolist() == [1.0]


@pytest.mark.parametrize("tracker", ["css", "single"])
def test_css_prepares_each_frame_on_the_means_its_objectives_are_built_on(tracker):
    """css anchors each mode's objective on that mode's previous mean (motion_anchor 'mode'): before
    building any of frame t's, it hands the problem all of those means at once (TrackingProblem.
    prepare), and every reference an objective of frame t is then built on is one of them. A single-
    hypothesis tracker has one reference a frame and prepares nothing."""
    problem = _recorded_run(tracker)
    if tracker == "single":
        assert problem.prepared == []
        return
    assert [t for t, _ in problem.prepared] == [1, 2, 3]
    for t, refs in problem.prepared:
        assert refs.shape == (2, 2)                             # both wells' modes
        asked = [r for u, r, _ in problem.asked if u == t]
        assert asked and all(any(np.array_equal(r, m) for m in refs) for r in asked)
