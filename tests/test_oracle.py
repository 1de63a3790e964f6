"""Oracle runs: names, the ground-truth feature stand-ins, the gate's refusal, and an end-to-end run."""

import dataclasses
import json

import numpy as np
import pytest

from simbench.studies.gate import GateStatus, check_gates, load_gates
from simbench.oracle import oracle_name, part_edges, split_oracle, with_oracle_overrides
from simbench.runner import SuiteRecord, load_results
from tracker.errors import InputError
from tracker.feature_stream import FeatureOracle
from tracker.features import FrameFeatures


def test_oracle_names_round_trip_and_refuse_unknown_kinds():
    assert oracle_name("css", ()) == "css" and split_oracle("css") == ("css", ())
    name = oracle_name("css-kj", ("flow", "edges"))
    assert name == "css-kj+oracle-edges-flow"
    assert split_oracle(name) == ("css-kj", ("edges", "flow"))
    assert split_oracle("css+oracle-edges-flow-model") == ("css", ("edges", "flow", "model"))
    for bad in ("css+oracle-depth", "css+oracle-flow-flow", "+oracle-flow"):
        with pytest.raises(InputError):
            split_oracle(bad)


def test_a_flow_oracle_switches_the_objective_to_the_dense_flow_term_alone():
    out = with_oracle_overrides({"objective": {"sigma": 3.0, "motion_term": "photometric", "flow_source": "parts"}},
                                ("flow",))
    assert out == {"objective": {"sigma": 3.0, "motion_term": "flow", "use_flow": True, "flow_source": "dense"}}
    assert with_oracle_overrides(None, ("edges",)) == {}


def test_part_edges_peak_on_the_true_boundaries_with_normal_directions():
    parts = np.zeros((40, 60), np.uint8)
    parts[10:30, 20:40] = 3            # one body part, a square
    parts[10:30, 40:50] = 5            # a second part beside it
    edge, direction = part_edges(parts)
    assert edge.dtype == np.float32 and 0.0 <= edge.min() and edge.max() < 1.0
    row = edge[20]
    # Maxima across the left silhouette edge (between columns 19 and 20) and the part boundary
    # (39 / 40); nothing in the middle of a part.
    assert row[19:21].max() == pytest.approx(row.max(), rel=0.05)
    assert row[39:41].max() > 0.8 * row.max()
    assert row[30] < 0.05 * row.max() and edge[20, 5] == 0.0
    # The gradient at a vertical boundary is horizontal (either sign: direction is mod pi).
    assert abs(np.cos(direction[20, 20])) > 0.95
    assert abs(np.sin(direction[10, 30])) > 0.95


def test_feature_oracle_replaces_only_what_it_has():
    h, w = 8, 10
    measured = FrameFeatures(np.full((h, w), 0.5, np.float32), np.zeros((h, w), np.float32),
                             np.ones((h, w, 2), np.float32), np.zeros((h, w), bool), np.ones((h, w), np.float32))
    truth = np.zeros((h, w, 2), np.float32)
    truth[2, 3] = np.nan
    out = FeatureOracle(flow=lambda t: truth).apply(1, measured)
    assert np.isnan(out.flow[2, 3]).all() and out.flow_outlier[2, 3] and out.flow_outlier.sum() == 1
    assert np.all(out.flow[~out.flow_outlier] == 0.0)
    assert out.flow_fb_error.shape == (h, w) and not out.flow_fb_error.any()   # the true motion is exact
    assert out.edge is measured.edge and out.motion_potential is measured.motion_potential
    edges = FeatureOracle(edges=lambda t: (np.zeros((h, w)), np.ones((h, w)))).apply(1, measured)
    assert edges.flow is measured.flow and edges.edge.max() == 0.0 and edges.edge.dtype == np.float32


def test_gate_refuses_oracle_runs_unless_a_gate_names_them(tmp_path):
    from test_runner import FAKES, load, write_suite
    from simbench.runner import run_suite

    suite = load(write_suite(tmp_path, variants=("good",), seeds=(0, 1)))
    run_suite(suite, tmp_path / "results", sequences=tmp_path / "seqs", workers=1, fns=FAKES)
    rows = load_results(tmp_path / "results" / "toy")
    oracle = tuple(dataclasses.replace(r, variant="good+oracle-flow") for r in rows)
    record = SuiteRecord("toy", tuple(sorted({r.scene for r in rows})), (0, 1), ("good", "good+oracle-flow"))
    (tmp_path / "g.toml").write_text(
        "schema_version = 1\n"
        '[[gate]]\nvariant = "*"\nmetric = "mpjpe_mm"\nmax = 1.0\n'
        '[[gate]]\nvariant = "good+oracle-*"\nmetric = "mpjpe_mm"\nmax = 1.0\n')
    checks = check_gates(load_gates(tmp_path / "g.toml"), rows + oracle, record)
    by_rule = [[c.variant for c in checks if c.rule is rule] for rule in dict.fromkeys(c.rule for c in checks)]
    assert by_rule[0] == ["good"] * len(record.scenes), "'*' must not gate the oracle run"
    assert by_rule[1] == ["good+oracle-flow"] * len(record.scenes)
    assert all(c.status is GateStatus.PASS for c in checks)


@pytest.mark.render
@pytest.mark.slow
def test_track_with_the_flow_oracle_records_and_labels_it(tmp_path):
    from simbench.evaluation.evaluation import evaluate
    from simbench.generation.generate import generate_first_frames
    from simbench.track_output import track_to_file

    seq = generate_first_frames("ci-arm", tmp_path / "seq", 4, seed=0)
    overrides = {"budget": {"evals_per_frame": 60}}
    normal = track_to_file(seq, "robust-single-limits", tmp_path / "n.npz", seed=0, overrides=overrides)
    oracle = track_to_file(seq, "robust-single-limits+oracle-flow", tmp_path / "o.npz", seed=0, overrides=overrides)
    with np.load(normal) as n, np.load(oracle) as o:
        assert str(n["variant"]) == "robust-single-limits" and json.loads(str(n["config"]))["oracle"] == []
        cfg = json.loads(str(o["config"]))
        assert str(o["variant"]) == "robust-single-limits+oracle-flow" and cfg["oracle"] == ["flow"]
        assert cfg["objective"]["motion_term"] == "flow"
        # Frame 0 is the initialization (no flow yet): the same; later frames differ.
        np.testing.assert_array_equal(n["joints_cam"][0], o["joints_cam"][0])
        assert not np.array_equal(n["joints_cam"][1:], o["joints_cam"][1:])
    assert evaluate(seq, oracle).variant == "robust-single-limits+oracle-flow"


@pytest.mark.render
def test_a_model_oracle_swaps_in_the_true_proportions_and_keeps_the_fitted_start(tmp_path):
    from simbench.generation.generate import generate_first_frames
    from simbench.oracle import feature_oracle, true_proportions
    from simbench.sequence import load_ground_truth
    from simbench.track_output import variant_tracker
    from tracker.sequence_input import load_sequence_input
    from tracker.variants import load_variant

    seq = generate_first_frames("ci-body", tmp_path / "seq", 2, seed=1)
    assert true_proportions(seq, ("flow",)) is None and feature_oracle(seq, ("model",)) is None
    props = true_proportions(seq, ("model",))
    assert props == load_ground_truth(seq).proportions()
    config = load_variant("robust-single-limits")
    normal = variant_tracker(load_sequence_input(seq), config, seed=0, prefetch=False).problem
    oracle = variant_tracker(load_sequence_input(seq), config, seed=0, prefetch=False, body_props=props).problem
    assert oracle.model.props == props and normal.model.props != props
    # The first mixture is the initialization's either way; only the body it poses differs.
    np.testing.assert_array_equal(oracle.initial_state().x, normal.initial_state().x)
    assert not np.allclose(oracle.joints_cam(oracle.initial_state().x), normal.joints_cam(normal.initial_state().x))
