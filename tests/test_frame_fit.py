"""Single-frame fits on rendered frames: from a perturbed ground-truth pose the IRLS fit descends
to a lower image cost and a lower 3D joint error (generated ci-arm and ci-body, first frames only)."""

import numpy as np
import pytest

from simbench.benchmarks.fit import fit_trials
from simbench.generation.generate import generate_first_frames

pytestmark = [pytest.mark.slow, pytest.mark.render]

FRAMES = (1, 3)
DRAWS = 8


@pytest.fixture(scope="session")
def sequences(tmp_path_factory):
    root = tmp_path_factory.mktemp("frame_fit")
    return {name: generate_first_frames(name, root / name, max(FRAMES) + 1, seed=1) for name in ("ci-arm", "ci-body")}


def test_body_fit_descends_in_cost_and_3d_error(sequences):
    r = fit_trials(sequences["ci-body"], FRAMES, DRAWS, np.random.default_rng(11))
    # Measured (results/frame_fit.md): about 0.95 of the draws descend, 111 -> ~25 mm median.
    assert r.descended.mean() >= 0.8
    assert np.all(r.cost_end <= r.cost_start)
    assert np.median(r.err3d_end) < 0.5 * np.median(r.err3d_start)
    assert np.median(r.err2d_end) < 0.3 * np.median(r.err2d_start)


def test_arm_fit_descends_in_the_image_and_mostly_in_3d(sequences):
    """The arm's perturbations are largely motions in depth, which one view barely observes: the
    fit always descends in cost and in the image, and in 3D for at least half of the draws."""
    r = fit_trials(sequences["ci-arm"], FRAMES, DRAWS, np.random.default_rng(12))
    assert np.all(r.cost_end <= r.cost_start)
    assert np.mean(r.err2d_end < r.err2d_start) >= 0.8
    assert np.median(r.err_xy_end) < np.median(r.err_xy_start)
    assert r.descended.mean() >= 0.5


def test_single_tracker_started_on_the_truth_stays_near_it(tmp_path):
    """robust-single-limits started at the true pose of frame 0 of ci-body (true subject), 8 frames.
    Measured (results/drift.md, seeds 0-2): 2D joint error 4-7 px and MPJPE 60-124 mm at frame 8,
    mostly depth; mean MPJPE over frames 1-8 30-51 mm."""
    from simbench.benchmarks.drift import VARIANT, Frames, drift_run
    from tracker.variants import load_variant

    variant = load_variant(VARIANT)
    frames = Frames(generate_first_frames("ci-body", tmp_path / "ci-body", 9, seed=0))
    run = drift_run(frames, frames.model(True), variant.objective, variant.budget.evals_per_optimization)
    assert np.all(run.err2d_px[1:] < 9.0)
    assert np.all(run.mpjpe_mm[1:] < 160.0)
    assert run.mpjpe_mm[1:].mean() < 70.0
    assert run.mpjpe_mm[1:4].max() < 30.0  # the first frames hold the truth
