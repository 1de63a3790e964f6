"""`simbench bench accuracy`: end-to-end 3D joint error of the main tracker variants on the CI scenes.

Each CI scene is generated once (sequence seed 0) into a temporary folder; each variant tracks all
of its frames at one stated budget of objective evaluations per frame (a cap: a single-hypothesis
tracker stops when its fit converges, a particle filter spends it all on particles) with tracker
seeds 0 .. repeats-1 (a seed drives both the initialization's perturbed starts and the search, so
all variants of one seed start from the same initialization). Reported: MPJPE and PA-MPJPE (simbench.metrics, camera frame, mm) as the
mean over the seeds with their range, seconds per frame (median over frames 1.., frame 0 also pays
for features) and evaluations per frame (mean).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DESCRIPTION = "tracker variants: MPJPE / PA-MPJPE, s/frame and evaluations/frame on ci-body and ci-arm"
RESULTS_FILE = "results/tracking_ci.md"
SCENES = ("ci-body", "ci-arm")
VARIANTS = ("css", "robust-single", "robust-single-limits", "condensation")
EVALS_PER_FRAME = 300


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


def measure(seq_dir: str | Path, variant: str, *, seed: int, evals_per_frame: int = EVALS_PER_FRAME) -> AccuracyRow:
    """Track `seq_dir` with `variant` (budget capped at `evals_per_frame`) and score it against gt.npz."""
    from simbench.metrics import mpjpe_mm, pa_mpjpe_mm
    from simbench.sequence import load_ground_truth
    from simbench.track_output import run_variant
    from tracker.variants import load_variant

    budget = {"evals_per_frame": evals_per_frame}
    config = load_variant(variant, {"budget": budget})
    if config.budget.evals_per_optimization > evals_per_frame:
        config = load_variant(variant, {"budget": {**budget, "evals_per_optimization": evals_per_frame}})
    result = run_variant(seq_dir, config, seed=seed)
    gt = load_ground_truth(seq_dir)
    pred = np.stack([f.estimate_joints_cam for f in result.frames])
    init_err = float(np.mean(np.linalg.norm(result.frames[0].estimate_joints_cam - gt.joints_cam[0], axis=-1))) * 1e3
    times = [s.time_s for s in result.stats[1:]] or [result.stats[0].time_s]
    return AccuracyRow(variant, mpjpe_mm(pred, gt.joints_cam).mean, pa_mpjpe_mm(pred, gt.joints_cam).mean,
                       init_err, float(np.median(times)), float(np.mean([s.cost_evals for s in result.stats])))


def run(repeats: int = 3) -> str:
    import os

    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from simbench.generate import generate
    from simbench.scenes import load_scene

    rows: dict[tuple[str, str], list[AccuracyRow]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-accuracy-") as tmp:
        for scene in SCENES:
            seq_dir = generate(load_scene(scene), Path(tmp) / scene, 0, force=True, progress=False)
            for name in VARIANTS:
                rows[scene, name] = [measure(seq_dir, name, seed=s) for s in range(repeats)]
    lines = [
        "# Tracking accuracy on the CI scenes",
        "",
        f"Command: `simbench bench accuracy --repeats {repeats}`. Sequence seed 0 (40 frames, 320x240); "
        f"tracker seeds 0-{repeats - 1}; budget {EVALS_PER_FRAME} objective evaluations per frame for every "
        "variant (a cap). MPJPE / PA-MPJPE: mean over the seeds [min-max], mm, camera frame, all frames "
        "including frame 0. s/frame: median over frames 1.. and seeds. Frame 0 of every optimizing "
        "tracker is the initialization, the same for all variants of a seed (seed 0's MPJPE at frame 0: "
        + ", ".join(f"{s} {rows[s, 'css'][0].init_mpjpe_mm:.0f} mm" for s in SCENES) + ").",
        "",
        "| scene | variant | MPJPE mm | PA-MPJPE mm | s/frame | evals/frame |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for scene in SCENES:
        for name in VARIANTS:
            r = rows[scene, name]
            mp = np.array([x.mpjpe_mm for x in r])
            pa = np.array([x.pa_mpjpe_mm for x in r])
            lines.append(f"| {scene} | {name} | {mp.mean():.0f} [{mp.min():.0f}-{mp.max():.0f}] | "
                         f"{pa.mean():.0f} [{pa.min():.0f}-{pa.max():.0f}] | "
                         f"{np.median([x.s_per_frame for x in r]):.3f} | {np.mean([x.evals_per_frame for x in r]):.0f} |")
    return "\n".join(lines) + "\n"
