"""simbench.benchmarks.history: the three costs are the right ones, and the summary and report count right."""

import numpy as np

from simbench.benchmarks import TARGETS, load_target
from simbench.benchmarks import history


def test_registered():
    target = load_target("history")
    assert TARGETS["history"] == target.__name__ and target.RESULTS_FILE == "results/history.md"


class _Objective:
    """A motion term alone: cost = |x - (anchor + 1)|^2 (every DOF moves by 1 a frame)."""

    def __init__(self, anchor):
        self.anchor = np.asarray(anchor, float)

    def cost(self, x):
        return float(np.sum((np.asarray(x, float) - self.anchor - 1.0) ** 2))


class _Optimum:
    def __init__(self, x, cost):
        self.x, self.cost = x, cost


class _Problem:
    def objective(self, t, reference, predicted=None):
        return _Objective(reference)

    def optimize(self, objective, x0, max_cost_evals):
        """Half way from x0 to the objective's minimum."""
        x = 0.5 * (np.asarray(x0, float) + objective.anchor + 1.0)
        return _Optimum(x, objective.cost(x))


def test_frame_costs_anchor_each_pose_where_the_columns_say():
    truth = np.array([[0.0], [1.5], [2.0]])            # moves by 1.5, then 0.5
    estimates = np.array([[0.5], [1.5], [2.0]])
    costs = history.frame_costs(_Problem(), estimates, truth)
    # Frame 1: estimate 1.5 after 0.5 -> 0; truth 1.5 after 0 -> 0.25, its fit 1.25 -> 0.0625;
    # truth 1.5 after the estimate's 0.5 -> 0. Frame 2: estimate 2 after 1.5 -> 0.25; truth 2 after 1.5
    # -> 0.25, its fit 2.25 -> 0.0625; truth 2 after the estimate's 1.5 -> 0.25.
    np.testing.assert_allclose(costs, [[0.0, 0.25, 0.0625, 0.0], [0.25, 0.25, 0.0625, 0.25]])


def test_summary_counts_the_frames_where_the_truth_costs_less():
    costs = np.array([[1.0, 0.5, 0.5, 2.0], [1.0, 2.0, 0.0, 0.0], [3.0, 1.0, 1.0, 4.0], [1.0, 1.0, 0.5, 1.0]])
    # gaps own: +0.5 -1 +2 0; basin: +0.5 +1 +2 +0.5; the estimate's history: -1 +1 -1 0
    assert history.summary(costs) == (0.5, 1.0, 0.25, 0.25, 0.75, -0.5)


def test_report_has_a_row_per_scene_and_variant():
    costs = np.array([[1.0, 0.4, 0.4, 2.0], [1.0, 2.0, 0.0, 0.0]])   # gaps own +0.6 -1; basin +0.6 +1; estimate's -1 +1
    table = {(s, v): [(100.0, costs), (120.0, costs)] for s in history.SCENES for v in history.VARIANTS}
    text = history.report(table, seeds=(0, 1))
    for s in history.SCENES:
        for v in history.VARIANTS:
            assert f"| {s} | {v} | 110 ± 14 | 0.50 | 1.00 | 0.50 | -0.2 | +0.8 | +0.0 |" in text
