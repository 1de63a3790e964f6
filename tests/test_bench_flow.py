"""`simbench bench flow`'s measurements on one tiny generated sequence (no timing assertions)."""

from __future__ import annotations

import numpy as np
import pytest


def test_flow_benchmark_target_is_registered():
    from simbench.benchmarks import TARGETS, load_target
    from tracker.features import FeatureConfig

    target = load_target("flow")
    assert TARGETS["flow"] == target.__name__
    assert target.RESULTS_FILE == "results/bench_flow.md" and target.DESCRIPTION and callable(target.run)
    labels = [label for label, _ in target.FIT_ROWS]
    assert "eq. 9 dense flow" in labels and "no motion term" in labels
    assert {o.get("flow_source") for _, o in target.FIT_ROWS} >= {"parts", "lk"}
    assert {source for _, source, _, _ in target.NODE_CONFIGS} == {"parts", "parts+dense", "lk", "lk+dense"}
    # One guided row each, the default measurement started from the true previous motion.
    for configs in (target.NODE_CONFIGS, target.SPEED_CONFIGS):
        assert [c[-1] for c in configs if c[-1] != "none"] == ["velocity-fill"]
    # The speed table: the default dense flow, the finer one and the default node measurement, in
    # ascending bins from the moving threshold up.
    assert target.SPEED_CONFIGS[0][1] == FeatureConfig() and target.SPEED_CONFIGS[-2][2:] == ("lk+dense", "none")
    bins = np.array(target.SPEED_BINS_PX)
    assert bins[0] == target.MOVING_PX and np.all(np.diff(bins) > 0) and np.isinf(bins[-1])
    # Lucas-Kanade on the grey images as they are, on their texture, on the colour texture, and on
    # the specular-free colour and grey texture (the default).
    sigma = FeatureConfig().lk_texture_sigma_px
    assert {(f.lk_texture_sigma_px, f.lk_colour, f.lk_colour and f.lk_specular_free)
            for _, source, f, _ in target.NODE_CONFIGS if source == "lk"} == {
        (0.0, False, False), (sigma, False, False), (sigma, True, False), (sigma, True, True)}
    assert FeatureConfig().lk_colour and FeatureConfig().lk_specular_free


@pytest.mark.render
def test_flow_benchmark_measures_motion_on_a_tiny_sequence(tmp_path):
    from simbench.benchmarks import flow as bench
    from tracker.features import FeatureConfig
    from tracker.objective import ObjectiveConfig

    seq = bench.Sequence(bench.generate_with_parts("ci-arm", tmp_path / "arm", 9))
    nodes = seq.moving_nodes(8)
    assert len(nodes.uv) >= 10
    assert np.all(np.linalg.norm(nodes.true, axis=1) > bench.MOVING_PX)
    # The generator's flow and the true model's own projected node motion agree closely.
    assert np.median(np.linalg.norm(nodes.true - nodes.projected, axis=1)) < 0.2
    for label, source, features, guess in bench.NODE_CONFIGS:
        found = bench.measure_node_flow(seq, (7, 8), source, features=features, lk_guess=guess).summary()
        assert found["nodes"] == len(seq.moving_nodes(7).uv) + len(nodes.uv) and 0 <= found["valid"] <= 1, label
        assert 0.0 < found["ratio_valid"] < 1.5 and found["wall_ms"] > 0, label
    r = bench.measure_dense_flow(seq, (7, 8), FeatureConfig()).summary()
    assert r["nodes"] >= 10 and 0 <= r["valid"] <= 1 and r["epe"] >= 0 and r["wall_ms"] > 0
    assert 0.0 < r["ratio"] < 1.5             # DIS measures some, and not wildly more, of the motion
    fit = bench.fit_recovery(seq, (8,), ObjectiveConfig(use_flow=False), max_evals=30)
    assert fit.recovery.shape == (1,) and np.isfinite(fit.err_fit_mm).all() and fit.err_still_mm[0] > 0
    assert isinstance(bench.objective_for({"no_such_field": 1}, ObjectiveConfig()), str)
    assert bench.objective_for({"use_flow": False}, ObjectiveConfig()).use_flow is False


@pytest.mark.render
def test_speed_rows_bin_the_moving_nodes_of_each_measurement(tmp_path):
    from simbench.benchmarks import flow as bench

    rows = bench.speed_rows(tmp_path, scenes=("ci-arm",), offsets=(7, 8), seeds=(0,))
    assert len(rows) == len(bench.SPEED_CONFIGS)
    counts = []
    for row, (label, _, _, _) in zip(rows, bench.SPEED_CONFIGS):
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[:2] == ["ci-arm", label] and len(cells) == 2 + len(bench.SPEED_BINS_PX) - 1
        n = [int(c.split("(")[1].rstrip(")")) if c != "-" else 0 for c in cells[2:]]
        ratios = [float(c.split(" / ")[0]) for c in cells[2:] if c != "-"]
        assert sum(n) > 0 and all(-1.0 < r < 1.5 for r in ratios), row
        counts.append(n)
    # Every measurement is binned over the same moving nodes.
    seq = bench.Sequence(tmp_path / "ci-arm-speed-0")
    assert all(c == counts[0] for c in counts) and sum(counts[0]) == sum(len(seq.moving_nodes(t).uv) for t in (7, 8))


@pytest.mark.render
def test_the_guided_row_starts_from_the_true_previous_motion(tmp_path):
    """On ci-arm's fast swing (the hand moves 17-32 px a frame over frames 7-13) the guided row
    re-tracks the nodes the default measurement has no Lucas-Kanade target for and finds more of the
    motion; it needs the true poses of t-2 and t-1."""
    from simbench.benchmarks import flow as bench

    seq = bench.Sequence(bench.generate_with_parts("ci-arm", tmp_path / "arm", 11))
    plain = bench.measure_node_flow(seq, (8, 9, 10), "lk+dense")
    guided = bench.measure_node_flow(seq, (8, 9, 10), "lk+dense", lk_guess="velocity-fill")
    np.testing.assert_array_equal(plain.speed, guided.speed)
    assert not np.array_equal(plain.ratio, guided.ratio)
    fast = plain.speed > 8.0
    assert fast.sum() >= 10 and np.median(guided.ratio[fast]) > np.median(plain.ratio[fast])
    with pytest.raises(ValueError, match="t >= 2"):
        bench.measure_node_flow(seq, (1, 2), "lk+dense", lk_guess="velocity-fill")
