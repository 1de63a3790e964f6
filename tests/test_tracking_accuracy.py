"""End-to-end accuracy gate (slow): on ci-body, CSS beats robust-single and CONDENSATION in MPJPE.

The stated budget: at most 300 objective evaluations per frame for every variant (a cap; the single
hypothesis tracker stops when its fit converges, CONDENSATION weights 300 particles). One sequence
(ci-body, seed 0, 40 frames at 320x240) is generated per module; each variant tracks it with
tracker seed 0 and is scored by simbench.evaluation.metrics' MPJPE (camera frame, all joints, all frames).
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

BUDGET = 300

pytestmark = [pytest.mark.slow, pytest.mark.render]


@pytest.fixture(scope="module")
def ci_body(tmp_path_factory):
    from simbench.generation.generate import generate
    from simbench.generation.scenes import load_scene

    return generate(load_scene("ci-body"), tmp_path_factory.mktemp("acc") / "ci-body", 0, progress=False)


def test_css_beats_robust_single_and_condensation_on_ci_body(ci_body):
    from simbench.benchmarks.accuracy import measure

    rows = {v: measure(ci_body, v, seed=0, evals_per_frame=BUDGET)
            for v in ("css", "robust-single", "condensation")}
    for r in rows.values():
        assert r.evals_per_frame <= BUDGET
    css = rows["css"].mpjpe_mm
    summary = ", ".join(f"{v} {r.mpjpe_mm:.0f} mm" for v, r in rows.items())
    assert css < rows["robust-single"].mpjpe_mm, summary
    assert css < rows["condensation"].mpjpe_mm, summary
