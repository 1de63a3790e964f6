"""`simbench bench history`: does css's objective prefer the truth, each pose judged by its own history?

css tracks the CI scenes from the clicks (bench accuracy's clicks protocol: sequence seeds 0-5,
tracker seed = sequence seed, 300 evaluations per frame), with the measured flow and with the true
image motion (`css+oracle-flow`). Then, in every frame t >= 1 of each run, four costs of frame t's
objective, on the run's own features:

- estimate: the point estimate x_t, its motion term anchored at the previous point estimate x_{t-1};
- truth, own history: the true pose q_t (gt.npz's qpos, the tracker's joint vector), anchored at
  the true previous pose q_{t-1}; and the minimum of the truth's basin there, the tracker's local fit
  started at q_t (at most FIT_EVALS evaluations): the estimate is a minimum of its objective, while
  q_t in the tracker's body model (fitted to the clicks) need not be one;
- truth, the estimate's history: q_t anchored at x_{t-1}.

The motion term says where each node should be now given where the pose put it a frame before, so
a pose is only as right as the history it is anchored on. Reported per scene and flow: the tracking
error, the fraction of frames in which the truth (and its basin) costs less than the estimate,
and the median cost gap (estimate - truth) in units of the search temperature T, i.e. a log
likelihood ratio (positive: the truth is the likelier). Measured (results/history.md): with its own
history the truth's basin costs less than the estimate in 56-68 % of the frames (median gaps +2 to
+10); with the estimate's history the truth almost never does (at most 2 %; -66 to -279). The
truth columns read gt.npz after tracking: diagnostics; the tracker never sees it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simbench.benchmarks.seed_runs import map_over_sequences, score_track
from simbench.stats import mean_sd_cell

DESCRIPTION = "css from the clicks: the estimate's cost against the truth's, each anchored on its own history"
RESULTS_FILE = "results/history.md"
SCENES = ("ci-arm", "ci-body")
SEEDS = (0, 1, 2, 3, 4, 5)
VARIANTS = ("css", "css+oracle-flow")
FIT_EVALS = 60


def frame_costs(problem, estimates: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(T-1, 4) costs of frames 1..T-1 of `problem` (a tracker.problem.TrackingProblem): the
    estimate anchored at the previous estimate; the truth at the previous truth, and the local
    minimum reached from it there; the truth at the previous estimate. estimates, truth (T, D)
    joint vectors per frame."""
    out = np.empty((len(truth) - 1, 4))
    for t in range(1, len(truth)):
        after_estimate, after_truth = problem.objective(t, estimates[t - 1]), problem.objective(t, truth[t - 1])
        basin = min(problem.optimize(after_truth, truth[t], FIT_EVALS).cost, after_truth.cost(truth[t]))
        out[t - 1] = (after_estimate.cost(estimates[t]), after_truth.cost(truth[t]), basin,
                      after_estimate.cost(truth[t]))
    return out


def _job(args) -> tuple:
    scene, seed, variant, seq_dir = args
    from simbench.benchmarks.accuracy import EVALS_PER_FRAME, _config
    from simbench.oracle import feature_oracle, true_proportions
    from simbench.sequence import load_ground_truth
    from simbench.track_output import variant_tracker
    from tracker.sequence_input import load_sequence_input

    config, oracle = _config(variant, EVALS_PER_FRAME)
    tracker = variant_tracker(load_sequence_input(seq_dir), config, seed=seed, oracle=feature_oracle(seq_dir, oracle),
                              body_props=true_proportions(seq_dir, oracle))
    result = tracker.run()
    path = Path(seq_dir).parent / f"{scene}-{seed}-{VARIANTS.index(variant)}.npz"
    mpjpe = score_track(seq_dir, result, config, path, oracle)["mpjpe_root_mm"]
    estimates = np.stack([f.estimate_x for f in result.frames])
    costs = frame_costs(tracker.problem, estimates, load_ground_truth(seq_dir).qpos)
    return scene, seed, variant, mpjpe, costs / config.search.temperature


def study(scenes=SCENES, seeds=SEEDS, variants=VARIANTS, *, workers: int = 2) -> dict:
    """{(scene, variant): [(mpjpe_root_mm, (T-1, 4) frame_costs / T) per seed]}."""
    done = map_over_sequences("bench-history-", scenes, seeds,
                              lambda scene, seed, seq, tmp: [(scene, seed, v, seq) for v in variants], _job,
                              workers=workers)
    table: dict = {}
    for scene, seed, variant, mpjpe, costs in done:
        table.setdefault((scene, variant), []).append((mpjpe, costs))
    return table


def summary(costs: np.ndarray) -> tuple[float, ...]:
    """Of (n, 4) frame_costs: for the truth with its own history, its basin's minimum there and the
    truth with the estimate's history, the fraction of frames where it costs less than the estimate,
    then the median gaps estimate - it, in that order."""
    gaps = costs[:, :1] - costs[:, 1:]
    return (*(float(v) for v in np.mean(gaps > 0, axis=0)), *(float(v) for v in np.median(gaps, axis=0)))


def report(table: dict, scenes=SCENES, seeds=SEEDS, variants=VARIANTS) -> str:
    lines = [
        "# Each pose judged by its own history: the estimate against the truth",
        "",
        f"Command: `simbench bench history`. Variants {', '.join(variants)} from the clicks (bench accuracy's "
        f"protocol), scenes {', '.join(scenes)}, sequence seeds {seeds[0]}-{seeds[-1]}. In each frame t >= 1, "
        "frame t's objective on the run's own features: the estimate x_t anchored at x_{t-1}, the true pose "
        "q_t anchored at q_{t-1} (its own history; basin: the local fit from q_t there, at most "
        f"{FIT_EVALS} evaluations, the minimum of the truth's basin) and at x_{{t-1}} (the estimate's). Lower: the fraction "
        "of frames (pooled over the seeds) where the truth costs less than the estimate; gap: the median of "
        "cost(estimate) - cost(truth) over those frames, in units of the search temperature (a log likelihood "
        "ratio; positive: the truth is the likelier). The truth columns read gt.npz after tracking "
        "(diagnostics), and `+oracle-flow` tracks with the true image motion. MPJPE: root-aligned, mean ± SD "
        "over the seeds, mm.",
        "",
        "| scene | variant | MPJPE mm | truth lower, own history | its basin lower | truth lower, estimate's "
        "history | gap, own history | gap, its basin | gap, estimate's history |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for scene in scenes:
        for variant in variants:
            runs = table[scene, variant]
            s = summary(np.concatenate([c for _, c in runs]))
            lines.append(f"| {scene} | {variant} | {mean_sd_cell([m for m, _ in runs])} | "
                         + " | ".join(f"{v:.2f}" for v in s[:3]) + " | " + " | ".join(f"{v:+.1f}" for v in s[3:]) + " |")
    return "\n".join(lines) + "\n"


def run(repeats: int = 3) -> str:
    """`repeats` is unused: the sequence seeds are the repeats (the metrics are not timings)."""
    del repeats
    return report(study())
