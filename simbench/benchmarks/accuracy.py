"""`simbench bench accuracy`: end-to-end 3D joint error of the main tracker variants on the CI scenes,
over six sequence seeds, under two protocols -> results/tracking_ci.md.

- clicks: the tracker as a user runs it, initialized from init.json's noisy 2D clicks;
- truth: the same tracker started at the true pose of frame 0 (its own fitted body model, every
  initial hypothesis replaced by the true pose with the initialization's covariance), which
  isolates tracking from initialization. A benchmark may read gt.npz; the tracker does not.

Each (scene, sequence seed) is generated once; every variant tracks all of its frames at one stated
budget of objective evaluations per frame (a cap), tracker seed = sequence seed. Variants: css,
css-fig6 (Figure 6 step 5 as printed), robust-single-limits and condensation, plus oracle runs of
css (simbench.oracle), labelled as such, which split its error into what each ground truth removes:
+oracle-model (the body model of the subject's true proportions instead of the fitted one) alone;
+oracle-flow (the generator's true image motion instead of the measured motion), then
+oracle-edges-flow (edges from the true part maps as well), then +oracle-edges-flow-model (and the
true body model): what is left with all three is the search and the monocular ambiguity. Reported
per (protocol, scene, variant): mean ± SD over the seeds of the root-aligned MPJPE, its part along
the viewing rays (metrics.along_ray_mm), the tracked fraction, the best-mode MPJPE (oracle over the
live modes: what the mixture holds, not what it chose) and the limb coverage (scored frame-limb
pairs where some live mode has the limb's depth sign right), from simbench.evaluation.evaluation;
and seconds per frame (median).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simbench.benchmarks.seed_runs import map_over_sequences, score_track
from simbench.stats import mean_sd_cell

DESCRIPTION = "tracker variants from the clicks and from the truth, six seeds: MPJPE, tracked, best mode, coverage"
RESULTS_FILE = "results/tracking_ci.md"
SCENES = ("ci-body", "ci-arm")
SEEDS = (0, 1, 2, 3, 4, 5)
VARIANTS = ("css", "css-fig6", "robust-single-limits", "condensation", "css+oracle-model", "css+oracle-flow",
            "css+oracle-edges-flow", "css+oracle-edges-flow-model")
PROTOCOLS = ("clicks", "truth")
EVALS_PER_FRAME = 300
METRICS = ("mpjpe_root_mm", "tracked_frac", "best_mode_mpjpe_root_mm", "limb_coverage")
ALONG_RAY = "along_ray_mm"      # the root-aligned error's part along the viewing rays (metrics.along_ray_mm)


@dataclass(frozen=True)
class AccuracyRow:
    """One tracked run. mpjpe_mm, pa_mpjpe_mm: mean over frames and joints (mm, camera frame);
    init_mpjpe_mm: the initialization's error at frame 0 (mm); s_per_frame: median step time over
    frames 1.. (s); evals_per_frame: mean objective evaluations per frame."""

    variant: str
    mpjpe_mm: float
    pa_mpjpe_mm: float
    init_mpjpe_mm: float
    s_per_frame: float
    evals_per_frame: float


def _config(variant: str, evals_per_frame: int):
    from simbench.oracle import split_oracle, with_oracle_overrides
    from tracker.variants import load_variant

    name, oracle = split_oracle(variant)
    budget = {"evals_per_frame": evals_per_frame}
    config = load_variant(name, with_oracle_overrides({"budget": budget}, oracle))
    if config.budget.evals_per_optimization > evals_per_frame:
        budget["evals_per_optimization"] = evals_per_frame
        config = load_variant(name, with_oracle_overrides({"budget": budget}, oracle))
    return config, oracle


def measure(seq_dir: str | Path, variant: str, *, seed: int, evals_per_frame: int = EVALS_PER_FRAME) -> AccuracyRow:
    """Track `seq_dir` with `variant` from the clicks (budget capped at `evals_per_frame`) and score
    it against gt.npz."""
    from simbench.evaluation.metrics import mpjpe_mm, pa_mpjpe_mm
    from simbench.sequence import load_ground_truth
    from simbench.track_output import run_variant

    config, oracle = _config(variant, evals_per_frame)
    result = run_variant(seq_dir, config, seed=seed, oracle=oracle)
    gt = load_ground_truth(seq_dir)
    pred = np.stack([f.estimate_joints_cam for f in result.frames])
    init_err = float(np.mean(np.linalg.norm(result.frames[0].estimate_joints_cam - gt.joints_cam[0], axis=-1))) * 1e3
    times = [s.time_s for s in result.stats[1:]] or [result.stats[0].time_s]
    return AccuracyRow(variant, mpjpe_mm(pred, gt.joints_cam).mean, pa_mpjpe_mm(pred, gt.joints_cam).mean,
                       init_err, float(np.median(times)), float(np.mean([s.cost_evals for s in result.stats])))


def _job(args) -> tuple:
    """One (protocol, scene, seed, variant) run, tracked, written and evaluated; returns its metrics."""
    protocol, scene, seed, variant, seq_dir, out_dir = args
    from simbench.sequence import load_ground_truth
    from simbench.track_output import run_variant

    from simbench.evaluation.metrics import along_ray_mm, root_joint_index

    config, oracle = _config(variant, EVALS_PER_FRAME)
    gt = load_ground_truth(seq_dir)
    start = gt.qpos[0] if protocol == "truth" else None
    result = run_variant(seq_dir, config, seed=seed, oracle=oracle, start_at=start)
    path = Path(out_dir) / f"{protocol}-{scene}-{seed}-{variant}.npz"
    m = score_track(seq_dir, result, config, path, oracle)
    pred = np.stack([f.estimate_joints_cam for f in result.frames])
    along = along_ray_mm(pred, gt.joints_cam, root_joint_index(gt.joint_names)).mean
    times = [s.time_s for s in result.stats[1:]]
    return protocol, scene, seed, variant, {**{k: m[k] for k in METRICS}, ALONG_RAY: along}, float(np.median(times))


def run(repeats: int = 3) -> str:
    """`repeats` is unused: the sequence seeds are the repeats (the metrics are not timings)."""
    del repeats
    done = map_over_sequences("bench-accuracy-", SCENES, SEEDS,
                              lambda scene, seed, seq, tmp: [(p, scene, seed, v, seq, tmp)
                                                             for p in PROTOCOLS for v in VARIANTS],
                              _job, parts=True)
    table: dict[tuple, list] = {}
    for protocol, scene, seed, variant, metrics, spf in done:
        table.setdefault((protocol, scene, variant), []).append((metrics, spf))
    lines = [
        "# Tracking accuracy on the CI scenes",
        "",
        f"Command: `simbench bench accuracy`. Sequence seeds {SEEDS[0]}-{SEEDS[-1]} (40 frames, 320x240), tracker "
        f"seed = sequence seed; budget {EVALS_PER_FRAME} objective evaluations per frame for every variant (a cap). "
        "Protocols: clicks (initialized from init.json) and truth (started at the true pose of frame 0). "
        "Cells: mean ± SD over the seeds. MPJPE: root-aligned, camera frame, mm; best mode: the live mode "
        "closest to the truth per frame (oracle over modes); limb coverage: scored frame-limb pairs where some "
        "live mode has the depth sign right; along the ray: the mean part of the root-aligned error along each "
        "true joint's viewing ray, which a monocular camera sees least. `+oracle-...` rows are diagnostics fed "
        "ground truth: flow, the true image motion; edges, edges of the true part maps; model, the body model "
        "of the true proportions.",
        "",
        "| protocol | scene | variant | MPJPE mm | along the ray mm | tracked | best-mode MPJPE mm | limb coverage "
        "| s/frame |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for protocol in PROTOCOLS:
        for scene in SCENES:
            for variant in VARIANTS:
                rows = table[protocol, scene, variant]
                cells = [mean_sd_cell([m[k] for m, _ in rows]) for k in (METRICS[0], ALONG_RAY) + METRICS[1:]]
                lines.append(f"| {protocol} | {scene} | {variant} | " + " | ".join(cells)
                             + f" | {np.median([s for _, s in rows]):.3f} |")
    return "\n".join(lines) + "\n"
