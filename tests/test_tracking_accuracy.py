"""End-to-end accuracy check (slow): on ci-body, CSS beats CONDENSATION in MPJPE at the same budget.

The stated budget: at most 300 objective evaluations per frame for both (a cap; CONDENSATION weights
300 particles). One sequence (ci-body, seed 0, 40 frames at 320x240) is generated per module; each
variant tracks it with tracker seed 0 and is scored by simbench.evaluation.metrics' MPJPE (camera
frame, all joints, all frames). The margin is wide (about 110 against 300 mm), so one seed decides it.
CSS against robust-single is not asserted here: their gap on ci-body is within the seed-to-seed
spread (six seeds from the clicks, root-aligned: css 89.7 +- 9.7 mm, robust-single-limits 101.1 +-
11.7), so one seed measures noise (seed 0 reversed when the initialization gained its stance prior);
`simbench bench accuracy` reports it over six seeds.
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


def test_css_beats_condensation_on_ci_body(ci_body):
    from simbench.benchmarks.accuracy import measure

    rows = {v: measure(ci_body, v, seed=0, evals_per_frame=BUDGET) for v in ("css", "condensation")}
    for r in rows.values():
        assert r.evals_per_frame <= BUDGET
    summary = ", ".join(f"{v} {r.mpjpe_mm:.0f} mm" for v, r in rows.items())
    assert rows["css"].mpjpe_mm < rows["condensation"].mpjpe_mm, summary
