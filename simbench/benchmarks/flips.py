"""`simbench bench flips`: do the trackers recover from a depth flip injected mid-sequence? ->
results/flip_recovery.md.

Claim 6's flip-injection trials (simbench.studies.flip_injection, run as `simbench claims` runs them:
simbench.studies.claims_study on the runner's local pool, two processes) on the paper's scenes,
each generated per sequence seed by the project's generator into the runner's sequence cache: the
limbs claim 6 flips (arm-clutter: right upper arm and forearm; body-pivot-clutter: both upper arms
and forearms) put on the wrong side in depth in the variant's own estimate at each injection frame
(frame 0 is the initialization's best hypothesis). Tracker seed = sequence seed, the variants'
default settings and budgets. Reported per scene and variant: trials, injected limbs (those with a
valid flip whose true limb is out of the image plane), the recovery rate = recovered / (recovered +
motion + not recovered) with its Wilson 95 % interval, the motion share (right again no sooner than
the flipped state held still), the median frames from the injection to recovery, and the frozen
baseline's rate (the flipped state held still from the injection on ever comes right: the motion's
recoveries). Trials are kept under TRIALS_DIR and a rerun reuses finished ones; `repeats` is not used
(nothing here is a timing but the stated wall time).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

from simbench.evaluation.evaluation import EvalConfig
from simbench.studies.claims import ARM_FLIP_LIMBS, BODY_FLIP_LIMBS
from simbench.studies.claims_results import flip_records
from simbench.studies.claims_study import FlipJob, run_flip_trials
from simbench.studies.flip_injection import recovery_summary
from simbench.layout import flip_dir, sequence_dir
from simbench.runner import Outcome

DESCRIPTION = "flip-injection trials at several frames and seeds: recovery rate with a 95 % CI vs the frozen baseline"
RESULTS_FILE = "results/flip_recovery.md"
VARIANTS = ("css", "css-kj", "robust-single-limits", "condensation")
# scene: (limbs flipped, injection frames, variants); arm-clutter has 200 frames, body-pivot-clutter 88.
# Every trial tracks the whole sequence whatever its frame (the frames before the injection give the
# variant's own estimate there), so a css trial costs about one tracked sequence: 4 frames per
# scene, as claim 6 asks, over 6 seeds, 168 trials, took 2361 s on two cores shared with another
# run (load 3-4). condensation (1500 evaluations per frame, ~10 min per arm-clutter trial on two
# shared cores at load 12) runs only on the shorter scene.
SCENES = {
    "arm-clutter": (ARM_FLIP_LIMBS, (40, 80, 120, 160), VARIANTS[:3]),
    "body-pivot-clutter": (BODY_FLIP_LIMBS, (15, 30, 45, 60), VARIANTS),
}
SEEDS = (0, 1, 2, 3, 4, 5)
WORKERS = 2
SEQUENCES_DIR = Path("runs/sequences")      # the runner's default sequence cache
TRIALS_DIR = Path("runs/bench-flips")       # a results folder of its own: trials under claims/flip-injection/
EVAL = EvalConfig()


def jobs() -> tuple[FlipJob, ...]:
    """Every trial of the benchmark, seed by seed (an interrupted run has whole seeds done)."""
    return tuple(FlipJob(scene, seed, v, limbs, sequence_dir(SEQUENCES_DIR, scene, seed),
                         flip_dir(TRIALS_DIR, scene, seed, v, k), {}, EVAL, k)
                 for seed in SEEDS for scene, (limbs, frames, variants) in SCENES.items() for v in variants
                 for k in frames)


def _f(x: float, digits: int = 2) -> str:
    return "-" if math.isnan(x) else f"{x:.{digits}f}"


def run(repeats: int) -> str:
    load_before = os.getloadavg()
    start = time.perf_counter()
    todo = jobs()
    runs = run_flip_trials(todo, workers=WORKERS)
    wall = time.perf_counter() - start
    load_after = os.getloadavg()
    failed = [r for r in runs if r.outcome is Outcome.FAILED]
    reused = sum(r.outcome is Outcome.SKIPPED for r in runs)
    wanted = {(j.scene, j.seed, j.variant, j.at_frame) for j in todo}
    flips = [f for f in flip_records(TRIALS_DIR) if (f.scene, f.seed, f.variant, f.at_frame) in wanted]
    lines = [
        "# Flip recovery: depth flips injected mid-sequence", "",
        "Command: `simbench bench flips`. " + __doc__.split("\n\n", 1)[1].split("Trials are kept")[0].strip(), "",
        f"Scenes, injection frames and variants: "
        f"{'; '.join(f'{s} at {list(f)}: {list(v)}' for s, (_, f, v) in SCENES.items())}; "
        f"sequence seeds {list(SEEDS)}; {len(runs)} trials ({reused} reused from an earlier run, "
        f"{len(failed)} failed), {WORKERS} workers, {wall:.0f} s wall; load average (1, 5, 15 min) "
        f"{', '.join(f'{x:.1f}' for x in load_before)} before, {', '.join(f'{x:.1f}' for x in load_after)} after.",
        "",
        "| scene | variant | trials | injected limbs | recovery rate [95 % CI] | motion share | "
        "median frames to recover | frozen baseline rate |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for scene, (_, _, variants) in SCENES.items():
        for v in variants:
            recs = [f for f in flips if f.scene == scene and f.variant == v]
            s = recovery_summary([l for f in recs for l in f.limbs])
            ci = f"{_f(s.rate)} [{_f(s.rate_ci[0])}, {_f(s.rate_ci[1])}]" if s.trialled else "-"
            lines.append(f"| {scene} | {v} | {len(recs)} | {s.trialled} | {ci} | {_f(s.motion_share)} | "
                         f"{_f(s.median_frames, 1)} | {_f(s.frozen_rate)} |")
    lines += ["", "Per injection frame: recovered / injected limbs (over the seeds).", "",
              "| scene | frame | " + " | ".join(VARIANTS) + " |", "|---|---:|" + "---:|" * len(VARIANTS)]
    for scene, (_, frames, variants) in SCENES.items():
        for k in frames:
            cells = []
            for v in VARIANTS:
                recs = [f for f in flips if f.scene == scene and f.variant == v and f.at_frame == k]
                s = recovery_summary([l for f in recs for l in f.limbs])
                cells.append(f"{s.recovered}/{s.trialled}" if v in variants else "not run")
            lines.append(f"| {scene} | {k} | " + " | ".join(cells) + " |")
    if failed:
        lines += ["", "Failed trials:", ""] + [f"- {r.job.scene} seed {r.job.seed} {r.job.variant} frame "
                                               f"{r.job.at_frame}: {r.error}" for r in failed]
    return "\n".join(lines) + "\n"
