"""simbench.benchmarks.flow_oracle: the degraded oracle flows it feeds the tracker."""

import dataclasses

import numpy as np

from simbench.benchmarks import TARGETS, load_target
from simbench.benchmarks import flow_oracle as fo

NAN = np.nan
TRUE = np.array([[[1.0, 2.0], [NAN, NAN]], [[4.0, 0.0], [0.0, -2.0]]], np.float32)   # (2, 2, 2)
MEASURED = np.array([[[0.5, 1.0], [3.0, 3.0]], [[9.0, 9.0], [0.0, -1.0]]], np.float32)
OUTLIER = np.array([[False, False], [True, False]])
RNG = np.random.default_rng(0)


@dataclasses.dataclass(frozen=True)
class Features:
    """The FrameFeatures fields a flow oracle reads and replaces (no flow: a first frame)."""

    flow: object = None
    flow_outlier: object = None
    flow_fb_error: object = None

    @property
    def has_flow(self):
        return self.flow is not None


def test_registered():
    target = load_target("flow-oracle")
    assert TARGETS["flow-oracle"] == target.__name__ and target.RESULTS_FILE == "results/flow_oracle.md"


def test_every_mix_reaches_the_dense_flow_term_and_the_measured_row_is_the_variant():
    """The mixes replace the DIS flow, which only flow_source 'dense' reads: every oracle row runs it,
    as does the DIS-alone row they are compared with; the measured row is the variant as it is."""
    from tracker.variants import load_variant

    assert fo.row_config(fo.MEASURED) == load_variant(fo.VARIANT)
    assert load_variant(fo.VARIANT).objective.flow_source != "dense"
    for row in fo.ROWS:
        if row != fo.MEASURED:
            assert fo.row_config(row).objective.flow_source == "dense", row
            assert fo.row_config(row).objective.motion_term == "flow", row


def test_true_flow_marks_undefined_pixels():
    flow, bad = fo.true_flow(TRUE, MEASURED, OUTLIER, RNG)
    assert bad.tolist() == [[False, True], [False, False]]
    assert np.isnan(flow[0, 1]).all() and flow[1, 0].tolist() == [4.0, 0.0]


def test_shortened_scales_the_true_motion():
    flow, bad = fo.shortened(TRUE, MEASURED, OUTLIER, RNG)
    assert np.allclose(flow[0, 0], [fo.SHORT_FACTOR, 2 * fo.SHORT_FACTOR]) and bad[0, 1]


def test_every_scale_factor_is_a_row_that_scales_the_true_motion():
    labels = [row for row in fo.ROWS if "shortened" in row]
    assert len(labels) == 1 + len(fo.SCALE_FACTORS)
    for f in fo.SCALE_FACTORS:
        flow, bad = fo.ROWS[f"oracle, shortened (x{f})"](TRUE, MEASURED, OUTLIER, RNG)
        assert np.allclose(flow[1, 0], [4 * f, 0.0]) and bad[0, 1] and not bad[1, 0]


def test_smooth_noise_has_the_stated_spread_no_mean_and_a_correlation_length():
    h, w = 240, 320
    true = np.zeros((h, w, 2), np.float32)
    true[0, 0] = NAN
    mix = fo.smooth_noise(1.0)
    flow, bad = mix(true, true, np.zeros((h, w), bool), np.random.default_rng(3))
    assert bad.sum() == 1 and np.isnan(flow[0, 0]).all()
    err = flow[np.isfinite(flow).all(axis=2)]
    # 1 px at 640 px wide is 0.5 px on a 320 px frame; the noise is zero-mean.
    assert abs(err.std() - 0.5) < 0.02 and abs(err.mean()) < 0.05
    # Neighbours err alike, pixels far apart do not.
    a, b = flow[100:140, 100:140, 0].ravel(), flow[101:141, 100:140, 0].ravel()
    far = flow[100:140, 200:240, 0].ravel()
    assert np.corrcoef(a, b)[0, 1] > 0.9 and abs(np.corrcoef(a, far)[0, 1]) < 0.5
    # The same stream gives the same noise; the oracle draws each frame's from the run's seed.
    again, _ = mix(true, true, np.zeros((h, w), bool), np.random.default_rng(3))
    assert np.array_equal(flow, again, equal_nan=True)


def test_the_oracle_draws_a_fresh_noise_per_frame_from_its_seed():
    true = np.zeros((16, 16, 2), np.float32)
    feats = Features(true, np.zeros((16, 16), bool))
    noisy = fo.smooth_noise(1.0)
    run = fo.MixedFlowOracle(lambda t: true, noisy, seed=4)
    f1, f2 = run.apply(1, feats).flow, run.apply(2, feats).flow
    assert not np.array_equal(f1, f2)
    assert np.array_equal(f1, fo.MixedFlowOracle(lambda t: true, noisy, seed=4).apply(1, feats).flow)
    assert not np.array_equal(f1, fo.MixedFlowOracle(lambda t: true, noisy, seed=5).apply(1, feats).flow)


def test_measured_outliers_join_the_undefined_ones():
    flow, bad = fo.with_measured_outliers(TRUE, MEASURED, OUTLIER, RNG)
    assert bad.tolist() == [[False, True], [True, False]]
    # No motion measurement where the measured flow failed its checks, whether or not a variant rejects outliers.
    assert np.isnan(flow[1, 0]).all() and np.isnan(flow[0, 1]).all() and flow[0, 0].tolist() == [1.0, 2.0]


def test_measured_where_valid_takes_the_truth_only_where_the_measurement_failed():
    flow, bad = fo.measured_where_valid(TRUE, MEASURED, OUTLIER, RNG)
    assert flow[0, 0].tolist() == [0.5, 1.0]          # measured, valid
    assert flow[1, 0].tolist() == [4.0, 0.0]          # measured failed: the truth
    assert flow[0, 1].tolist() == [3.0, 3.0]          # truth undefined, measurement valid
    assert not bad.any()


def test_the_oracle_leaves_a_first_frame_alone():
    oracle = fo.MixedFlowOracle(lambda t: TRUE, fo.shortened, seed=0)
    first = Features()
    assert oracle.apply(0, first) is first
    later = oracle.apply(1, Features(MEASURED, OUTLIER, np.ones(OUTLIER.shape, np.float32)))
    assert np.allclose(later.flow[0, 0], [fo.SHORT_FACTOR, 2 * fo.SHORT_FACTOR])
    # The measured forward-backward error does not describe a mix: it is dropped.
    assert later.flow_fb_error is None
