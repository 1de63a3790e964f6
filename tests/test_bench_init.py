"""simbench.benchmarks.init: its registration and the cross-section score on hand-made subjects."""

import pytest

from simbench.benchmarks import TARGETS, load_target
from simbench.benchmarks import init
from tracker.body_model import BodyModel
from tracker.skeleton import Proportions, skeleton


def test_registered():
    target = load_target("init")
    assert TARGETS["init"] == target.__name__ and target.RESULTS_FILE == "results/init.md"


def test_cross_section_ratio_of_a_heavier_subject():
    """A subject whose every part is 1.25 times the standard's across (lengths alike): the standard
    model's cross-sections are 0.8 of the subject's, its own 1.0; scaling a3 alone changes nothing."""
    spec = skeleton("body34")
    standard = BodyModel(spec)
    names = [b.name for b in spec.bodies]
    heavy = BodyModel(spec, Proportions(flesh={n: (1.25, 1.25, 1.0) for n in names}))
    longer = BodyModel(spec, Proportions(flesh={n: (1.0, 1.0, 1.3) for n in names}))
    assert init.cross_section_ratio(standard, heavy) == pytest.approx(0.8)
    assert init.cross_section_ratio(heavy, heavy) == pytest.approx(1.0)
    assert init.cross_section_ratio(heavy, standard) == pytest.approx(1.25)
    assert init.cross_section_ratio(longer, standard) == pytest.approx(1.0)
