"""simbench.benchmarks.flow_checks: its rows are valid settings and its paired differences are right."""

import pytest

from simbench.benchmarks import TARGETS, load_target
from simbench.benchmarks import flow_checks as fc
from tracker.features import FeatureConfig
from tracker.variants import load_variant


def test_registered():
    target = load_target("flow-checks")
    assert TARGETS["flow-checks"] == target.__name__ and target.RESULTS_FILE == "results/flow_checks.md"


@pytest.mark.parametrize("row", list(fc.ROWS))
def test_every_row_builds_its_settings(row):
    features, objective = fc.ROWS[row]
    assert FeatureConfig(**features).backward_preset == features.get("backward_preset", FeatureConfig().backward_preset)
    config = load_variant(fc.VARIANT, {"objective": objective} if objective else None)
    for key, value in objective.items():
        assert getattr(config.objective, key) == value


def test_the_rows_differ_and_the_default_row_is_the_default():
    settings = [(tuple(sorted(f.items())), tuple(sorted(o.items()))) for f, o in fc.ROWS.values()]
    assert len(set(settings)) == len(settings)
    assert ((), ()) in settings


def test_report_has_a_row_per_protocol_scene_and_check():
    table = {(p, s, r): {0: (100.0 + i, 0.9), 1: (110.0 + i, 1.0)}
             for p in fc.PROTOCOLS for s in fc.SCENES[:2] for i, r in enumerate(fc.ROWS)}
    text = fc.report(table, fc.SCENES[:2], (0, 1))
    assert text.count("\n| truth | ci-") == text.count("\n| clicks | ci-") == 2 * len(fc.ROWS)
    assert "+1.0 ± 0.0" in text and "+2.0 ± 0.0" in text
