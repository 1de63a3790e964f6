"""What the paper's claims are decided from: a results folder read as a study (load_study).

A study is the suite's successful jobs (each with its per-frame root-aligned error and, where it
was measured, its interpenetration), its failed jobs, the flip-injection trials under
results/<suite>/claims/ (simbench.layout), each scene's clock and the suite's recovery window.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from simbench.evaluation.evaluation import METRICS_FILE, read_metrics
from simbench.studies.flip_injection import FLIP_FILE, FlipOutcome, LimbRecovery
from simbench.studies.interpenetration import Penetration, read_penetration
from simbench.layout import flip_files, penetration_path
from simbench.runner import JobStatus, ResultRow, load_results
from simbench.stats import Stat, missing_as_nan
from tracker.errors import InputError

TURN_MOTIONS = ("turn", "pivot")  # motion primitives whose segment is "the turn"
# The flip-trial outcomes that are evidence of a tracker: a limb that could not be flipped, was
# never scored, or came right no sooner than the flipped start held still (the motion's doing) is
# evidence neither way.
EVIDENCE = (FlipOutcome.RECOVERED, FlipOutcome.NOT_RECOVERED)


@dataclass(frozen=True)
class SceneTiming:
    """A scene's clock: fps, frames, and the turn segment [start_s, end_s) if it has one."""

    fps: float
    num_frames: int
    turn: tuple[float, float] | None

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps


def scene_timing(scene: str) -> SceneTiming | None:
    """The built-in scene's timing (its spec's fps, frames and first turn/pivot motion); None if
    `scene` is not a built-in scene."""
    from simbench.generation.scenes import load_scene, scene_names

    if scene not in scene_names():
        return None
    spec = load_scene(scene)
    turn = next(((m.start_s, m.start_s + m.duration_s) for m in spec.motion if m.name in TURN_MOTIONS), None)
    return SceneTiming(spec.sequence.fps, spec.sequence.num_frames, turn)


@dataclass(frozen=True)
class JobView:
    """One successful job as the claims see it. error_mm: (T,) root-aligned 3D error per frame, mm
    (NaN where nothing was predicted); penetration: None where it was not measured."""

    scene: str
    seed: int
    variant: str
    metrics: Mapping[str, float | int | None]
    error_mm: np.ndarray
    penetration: Penetration | None


@dataclass(frozen=True)
class FlipRecord:
    """A finished flip-injection trial read from its flip_trial.json; at_frame: the injection frame."""

    scene: str
    seed: int
    variant: str
    limbs: tuple[LimbRecovery, ...]
    at_frame: int = 0


@dataclass(frozen=True)
class StudyResults:
    """Everything the claims are decided from: a suite's successful jobs, its failed ones, the
    flip-injection trials, each scene's timing and the suite's recovery window (frames)."""

    suite: str
    jobs: tuple[JobView, ...]
    failed: tuple[ResultRow, ...]
    flips: tuple[FlipRecord, ...]
    timing: Mapping[str, SceneTiming | None]
    recover_window: int

    def ok(self, scene: str, variant: str) -> tuple[JobView, ...]:
        return tuple(j for j in self.jobs if j.scene == scene and j.variant == variant)

    def stat(self, scene: str, variant: str, key: str) -> Stat:
        return Stat.of([j.metrics.get(key) for j in self.ok(scene, variant)])

    def scenes(self) -> tuple[str, ...]:
        return tuple(sorted({j.scene for j in self.jobs} | {r.scene for r in self.failed}))

    def variants(self) -> tuple[str, ...]:
        return tuple(sorted({j.variant for j in self.jobs} | {r.variant for r in self.failed}))


def flip_records(suite_root: Path) -> tuple[FlipRecord, ...]:
    """Every finished flip-injection trial under results/<suite>/claims/ (simbench.layout)."""
    out = []
    for place, path in flip_files(suite_root, FLIP_FILE):
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            limbs = tuple(LimbRecovery.from_json(l) for l in doc["limbs"])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            raise InputError(path, "file", "a flip_trial.json written by `simbench claims`") from None
        out.append(FlipRecord(place.job.scene, place.job.seed, place.job.variant, limbs, place.frame))
    return tuple(out)


def load_study(suite_root: str | Path, recover_window: int) -> StudyResults:
    """Read results/<suite>/: job folders, cached interpenetration measurements, flip trials."""
    suite_root = Path(suite_root)
    rows = load_results(suite_root)
    jobs = []
    for r in rows:
        if r.status is not JobStatus.OK:
            continue
        doc = read_metrics(r.job_dir / METRICS_FILE)
        pen = read_penetration(penetration_path(suite_root, r.scene, r.seed, r.variant), r.record.get("finished_at"))
        jobs.append(JobView(r.scene, r.seed, r.variant, r.metrics,
                            missing_as_nan(doc.get("per_frame", {}).get("mpjpe_root_mm", [])), pen))
    scenes = {r.scene for r in rows}
    flips = flip_records(suite_root)
    scenes |= {f.scene for f in flips}
    return StudyResults(suite_root.name, tuple(jobs), tuple(r for r in rows if r.status is not JobStatus.OK),
                        flips, {s: scene_timing(s) for s in sorted(scenes)}, int(recover_window))
