"""`simbench bench init`: accuracy and speed of the initialization (paper section 5) against ground truth.

Each scene of SCENES is generated for sequence seeds SEEDS, first frames only (the initialization
sees frame 0 and its clicks), into a temporary folder. The tracker's initialization
(tracker.initialization.initialize, tracker seed 0) runs on the clicks and frame 0's features, as
a tracking run starts it (simbench.track_output.image_problem). Ground truth is read here only to score the result. Per sequence:

- MPJPE: mean 3D joint error of the best (first) hypothesis, camera frame, mm; "oracle" is the
  lowest MPJPE among all initial hypotheses (what a multi-modal first mixture can still reach);
- root depth error: predicted minus true pelvis depth (camera z), mm (negative: too close), of the
  first hypothesis; "oracle" depth error: the smallest |root depth error| among the hypotheses (the
  initial mixture keeps the true depth interpretation when it is small);
- depth flips: limbs whose depth order (child behind or in front of parent) disagrees with the
  truth, among the limbs simbench.evaluation.metrics scores (not near the image plane);
- reprojection: RMS pixel distance of the projected joints from the clicks;
- stature error: relative, %;
- cross-sections / true: the median over the body parts of the fitted model's cross-section
  semi-axes (a1, a2) divided by the true subject's (its flesh scales in gt.npz): below 1, the
  fitted flesh is too thin;
- time: wall seconds of `initialize` given the features (median of `repeats` runs, measured on
  seed 0 of each scene; the other seeds run once).
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DESCRIPTION = "initialization from first-frame clicks: MPJPE, root depth, depth flips, reprojection, time"
RESULTS_FILE = "results/init.md"
SCENES = ("ci-body", "ci-arm", "body-pivot-clutter", "body-complex-dark", "arm-clutter")
SEEDS = (0, 1, 2, 3, 4, 5)
TRACKER_SEED = 0
FIRST_FRAMES = 2


@dataclass(frozen=True)
class InitScore:
    """One initialization scored against ground truth (see the module docstring for the meanings).

    mpjpe_mm, oracle_mpjpe_mm: mm; root_depth_err_mm: signed, mm, oracle_depth_err_mm: smallest
    |root depth error| over the hypotheses, mm (both None for bodies without a pelvis root); flips / scored_limbs: counts; reprojection_px: RMS pixels; stature_err_pct: %;
    cross_section_ratio: median fitted / true cross-section semi-axis (a1, a2) over the parts;
    hypotheses: initial mixture components; seconds: wall time of `initialize` (median of runs).
    """

    scene: str
    seed: int
    mpjpe_mm: float
    oracle_mpjpe_mm: float
    root_depth_err_mm: float | None
    oracle_depth_err_mm: float | None
    flips: int
    scored_limbs: int
    reprojection_px: float
    stature_err_pct: float
    cross_section_ratio: float
    hypotheses: int
    seconds: float


def cross_section_ratio(fitted, true) -> float:
    """The median over the parts of fitted's cross-section semi-axes (a1, a2) over true's (two
    BodyModels of one skeleton): below 1, the fitted flesh is too thin."""
    return float(np.median(fitted.shape.values[:, :2] / true.shape.values[:, :2]))


def score(scene: str, seed: int, seq_dir: Path, runs: int = 1) -> InitScore:
    """Initialize on `seq_dir` (`runs` times, median time) and score the result against gt.npz."""
    from simbench.evaluation.metrics import scored_limbs, depth_sign_right
    from simbench.sequence import load_ground_truth
    from tracker.body_model import BodyModel
    from tracker.features import FeatureExtractor
    from tracker.initialization import initialize
    from tracker.sequence_input import load_sequence_input
    from tracker.skeleton import skeleton

    seq = load_sequence_input(seq_dir)
    gt = load_ground_truth(seq_dir)
    features = FeatureExtractor(image_size=seq.camera.image_size).extract(None, seq.frame(0), source="frame 0")
    model = BodyModel(skeleton(seq.body_model))
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        res = initialize(model, seq.camera, seq.init, features, rng=np.random.default_rng(TRACKER_SEED))
        times.append(time.perf_counter() - start)
    fitted = res.model

    def joints_cam(q):
        return seq.camera.world_to_cam(fitted.keypoints(fitted.forward(q)))

    truth = gt.joints_cam[0]
    pred = joints_cam(res.q)
    errors = [float(np.mean(np.linalg.norm(joints_cam(h.q) - truth, axis=-1))) * 1e3 for h in res.hypotheses]
    names = list(seq.joint_names)
    depth_err = oracle_depth = None
    if "pelvis" in names and seq.body_model != "arm8":
        k = names.index("pelvis")
        depth_err = float(pred[k, 2] - truth[k, 2]) * 1e3
        oracle_depth = min(abs(float(joints_cam(h.q)[k, 2] - truth[k, 2])) * 1e3 for h in res.hypotheses)
    limbs = np.array([(names.index(p), names.index(c)) for p, c in seq.limbs], dtype=int).reshape(-1, 2)
    ratio = cross_section_ratio(fitted, BodyModel(model.spec, gt.proportions()))
    scored = scored_limbs(truth[None], limbs)[0]
    right = depth_sign_right(pred[None], truth[None], limbs)[0]
    return InitScore(scene, seed, float(np.mean(np.linalg.norm(pred - truth, axis=-1))) * 1e3, min(errors),
                     depth_err, oracle_depth, int(np.count_nonzero(scored & ~right)), int(np.count_nonzero(scored)),
                     float(np.sqrt(np.mean(res.reprojection_px ** 2))),
                     100.0 * (fitted.tree.stature / gt.stature - 1.0), ratio, len(res.hypotheses),
                     float(np.median(times)))


def measure_all(root: Path, repeats: int = 1, scenes=SCENES, seeds=SEEDS) -> list[InitScore]:
    """Generate (where missing) and score every scene x seed under `root`."""
    from simbench.generation.generate import generate_first_frames

    out = []
    for scene in scenes:
        for seed in seeds:
            seq_dir = root / f"{scene}-{seed}"
            if not (seq_dir / "gt.npz").exists():
                generate_first_frames(scene, seq_dir, FIRST_FRAMES, seed, force=True)
            out.append(score(scene, seed, seq_dir, repeats if seed == seeds[0] else 1))
    return out


def _spread(values, fmt: str = ".0f") -> str:
    v = np.asarray(values, dtype=float)
    return f"{v.mean():{fmt}} [{v.min():{fmt}}..{v.max():{fmt}}]"


def table(scores: list[InitScore]) -> list[str]:
    """Markdown rows: one per scene (mean over seeds, [min..max] over seeds) and the overall mean."""
    lines = ["| scene | MPJPE mm | oracle MPJPE mm | root depth err mm | mean abs root depth err mm | "
             "oracle abs root depth err mm | flips / scored limbs | reproj px | stature err % | "
             "cross-sections / true | hypotheses | init s |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for scene in dict.fromkeys(s.scene for s in scores):
        rows = [s for s in scores if s.scene == scene]
        depth = [r.root_depth_err_mm for r in rows if r.root_depth_err_mm is not None]
        oracle = [r.oracle_depth_err_mm for r in rows if r.oracle_depth_err_mm is not None]
        lines.append(
            f"| {scene} | {_spread([r.mpjpe_mm for r in rows])} | {_spread([r.oracle_mpjpe_mm for r in rows])} | "
            f"{_spread(depth, '+.0f') if depth else 'n/a'} | {_spread(np.abs(depth)) if depth else 'n/a'} | "
            f"{_spread(oracle) if oracle else 'n/a'} | "
            f"{sum(r.flips for r in rows)} / {sum(r.scored_limbs for r in rows)} | "
            f"{np.mean([r.reprojection_px for r in rows]):.2f} | "
            f"{_spread([r.stature_err_pct for r in rows], '+.1f')} | "
            f"{_spread([r.cross_section_ratio for r in rows], '.2f')} | {np.mean([r.hypotheses for r in rows]):.1f} | "
            f"{np.median([r.seconds for r in rows]):.2f} |")
    depth = [abs(r.root_depth_err_mm) for r in scores if r.root_depth_err_mm is not None]
    oracle = [r.oracle_depth_err_mm for r in scores if r.oracle_depth_err_mm is not None]
    lines.append(f"| all | {np.mean([r.mpjpe_mm for r in scores]):.0f} | "
                 f"{np.mean([r.oracle_mpjpe_mm for r in scores]):.0f} | | "
                 f"{np.mean(depth):.0f} | {np.mean(oracle):.0f} | "
                 f"{sum(r.flips for r in scores)} / {sum(r.scored_limbs for r in scores)} | "
                 f"{np.mean([r.reprojection_px for r in scores]):.2f} | | "
                 f"{np.mean([r.cross_section_ratio for r in scores]):.2f} | | "
                 f"{np.median([r.seconds for r in scores]):.2f} |")
    return lines


def run(repeats: int = 3) -> str:
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    with tempfile.TemporaryDirectory(prefix="bench-init-") as tmp:
        scores = measure_all(Path(tmp), repeats)
    lines = [
        "# Initialization accuracy (paper section 5)",
        "",
        f"Command: `simbench bench init --repeats {repeats}`. Scenes x sequence seeds {list(SEEDS)} (first "
        f"frame and clicks only), tracker seed {TRACKER_SEED}. Mean over seeds [min..max over seeds]; root depth "
        "error is predicted minus true pelvis depth (negative: too close to the camera), its mean absolute value "
        "beside it; oracle: the best of the initial hypotheses (MPJPE; smallest |root depth error|); flips: limbs with the wrong "
        "depth order among the scored ones, summed over seeds; cross-sections / true: the median over the parts of "
        "the fitted cross-section semi-axes over the true subject's (below 1: too thin); "
        f"init s: median wall time of `initialize` given the features (seed 0 timed {repeats}x). "
        "See the module docstring of simbench.benchmarks.init.",
        "",
        *table(scores),
    ]
    return "\n".join(lines) + "\n"
