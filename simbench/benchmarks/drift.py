"""`simbench bench drift`: is the ground truth a minimum of the frame cost, and how fast does a
tracker started on it drift away? (A diagnostic: it reads gt.npz, as evaluation may.)

Three measurements per scene and sequence seed, all with the robust-single-limits variant's
objective (tracker.variants) and its local fit (tracker.irls.fit_frame, that variant's
per-optimization budget):

(a) GT basin: at frames t >= 1, with flow anchored at the true pose of t-1, fit_frame starts at
    the true pose of t; reported are how far it moves (mean 3D joint distance, mm), the cost
    change, and the per-term cost at the truth and at the fit. Done with the true subject's body
    model and with the tracker's standard proportions (same pose vector).
(b) drift: a single tracker started at the true pose of frame 0 (true subject), each frame
    fitted from the previous estimate with flow anchored there; MPJPE per frame (camera frame, mm).
(c) what drives the departure: along the run of (b), each term at the tracker's estimate minus
    the same term at the true pose, in the same frame objective, summed over frames (negative:
    the term prefers the estimate to the truth).
"""

from __future__ import annotations

import dataclasses
import os
import platform
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simbench.generation.generate import generate_first_frames
from simbench.sequence import load_ground_truth
from tracker.body_model import BodyModel
from tracker.camera import project_cam
from tracker.features import FeatureExtractor, FrameFeatures
from tracker.likelihood_kernel import TERM_NAMES
from tracker.irls import FitSettings, fit_frame
from tracker.objective import FrameObjective, ObjectiveConfig
from tracker.sequence_input import load_sequence_input
from tracker.skeleton import skeleton
from tracker.variants import load_variant

DESCRIPTION = "GT-basin stability of the frame cost and drift of a single tracker started on the ground truth"
RESULTS_FILE = "results/drift.md"
VARIANT = "robust-single-limits"
# (scene, sequence seeds, frames): the CI scenes over 16 frames, a 640x480 clutter scene over 5.
CASES = (("ci-body", (0, 1), 16), ("ci-arm", (0, 1), 16), ("body-pivot-clutter", (0,), 5))
BASIN_FRAMES = (1, 4, 8, 12)
TERMS = TERM_NAMES + ("priors", "interpenetration")


@dataclass(frozen=True)
class BasinCheck:
    """fit_frame started at the true pose of one frame.

    frame: t; moved_mm: mean distance between the joints at the start and at the fit (world, mm);
    err_start_mm, err_end_mm: mean 3D joint error against the true joints (mm; nonzero at the start
    only when the body model is not the true subject); cost_true, cost_fit: the full objective;
    terms_true, terms_fit: (len(TERMS),) the objective's terms at the start and at the fit.
    """

    frame: int
    moved_mm: float
    err_start_mm: float
    err_end_mm: float
    cost_true: float
    cost_fit: float
    terms_true: np.ndarray
    terms_fit: np.ndarray


@dataclass(frozen=True)
class DriftRun:
    """A single tracker started at the true pose of frame 0.

    mpjpe_mm: (T,) mean joint error per frame, camera frame, mm (0 at frame 0); err2d_px: (T,) mean
    joint reprojection error, pixels; depth_mm: (T,) mean |depth error| of the joints, camera frame,
    mm. term_delta: (T, len(TERMS))
    each term at the estimate minus at the true pose, in that frame's objective (row 0 zero).
    """

    mpjpe_mm: np.ndarray
    err2d_px: np.ndarray
    depth_mm: np.ndarray
    term_delta: np.ndarray


def _terms(obj: FrameObjective, x: np.ndarray) -> np.ndarray:
    d = obj.breakdown(x).as_dict()
    return np.array([d[k] for k in TERMS])


class Frames:
    """A sequence folder's features (frame t with the flow from t-1), computed once each."""

    def __init__(self, seq_dir: Path):
        self.seq = load_sequence_input(seq_dir)
        self.gt = load_ground_truth(seq_dir)
        self.camera = self.seq.camera
        ex = FeatureExtractor(image_size=self.camera.image_size)
        n = self.seq.num_frames
        self.features: list[FrameFeatures] = [ex.extract(self.seq.frame(t - 1) if t else None, self.seq.frame(t))
                                              for t in range(n)]

    def model(self, true_subject: bool) -> BodyModel:
        spec = skeleton(self.seq.body_model)
        return BodyModel(spec, self.gt.proportions()) if true_subject else BodyModel(spec)


def basin_checks(frames: Frames, model: BodyModel, config: ObjectiveConfig, max_evals: int,
                 ts=BASIN_FRAMES) -> list[BasinCheck]:
    """BasinCheck at each frame t in `ts` (1 <= t < T)."""
    gt, cam = frames.gt, frames.camera
    out = []
    for t in ts:
        obj = FrameObjective(model, cam, frames.features[t], gt.qpos[t - 1], config)
        x0 = gt.qpos[t]
        res = fit_frame(obj, x0, settings=FitSettings(), max_cost_evals=max_evals)
        j0, j1 = model.keypoints(model.forward(x0)), model.keypoints(model.forward(res.x))
        truth = gt.joints_world[t]
        out.append(BasinCheck(t, 1e3 * float(np.linalg.norm(j1 - j0, axis=1).mean()),
                              1e3 * float(np.linalg.norm(j0 - truth, axis=1).mean()),
                              1e3 * float(np.linalg.norm(j1 - truth, axis=1).mean()),
                              obj.cost(x0), float(res.cost), _terms(obj, x0), _terms(obj, res.x)))
    return out


def drift_run(frames: Frames, model: BodyModel, config: ObjectiveConfig, max_evals: int) -> DriftRun:
    """The single tracker of (b) over all frames of the sequence."""
    gt, cam = frames.gt, frames.camera
    n = len(frames.features)
    x = gt.qpos[0].copy()
    mpjpe, err2d, depth, delta = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, len(TERMS)))
    for t in range(1, n):
        obj = FrameObjective(model, cam, frames.features[t], x, config)
        x = fit_frame(obj, x, settings=FitSettings(), max_cost_evals=max_evals).x
        joints = cam.world_to_cam(model.keypoints(model.forward(x)))
        mpjpe[t] = 1e3 * np.linalg.norm(joints - gt.joints_cam[t], axis=1).mean()
        depth[t] = 1e3 * np.abs(joints[:, 2] - gt.joints_cam[t][:, 2]).mean()
        err2d[t] = np.linalg.norm(project_cam(cam.K, joints) - gt.joints_2d[t], axis=1).mean()
        delta[t] = _terms(obj, x) - _terms(obj, gt.qpos[t])
    return DriftRun(mpjpe, err2d, depth, delta)


def measure(config: ObjectiveConfig | None = None, cases=CASES) -> list[str]:
    """The report's tables (Markdown lines) for `config` (default: the variant's objective)."""
    variant = load_variant(VARIANT)
    config = config or variant.objective
    max_evals = variant.budget.evals_per_optimization
    basin = ["| scene | seed | body model | moved mm (median [max]) | 3D error mm start -> end | "
             "cost true -> fit (median) | fit lower than truth |", "|---|---|---|---|---|---|---|"]
    terms_hdr = " | ".join(TERMS)
    basin_terms = [f"| scene | seed | body model | {terms_hdr} |", "|---|---|---|" + "---|" * len(TERMS)]
    drift = ["| scene | seed | MPJPE mm by frame (1, 2, 4, 8, last) | mean over frames | 2D px, mean | "
             "depth part mm, mean |", "|---|---|---|---|---|---|"]
    drive = [f"| scene | seed | {terms_hdr} |", "|---|---|" + "---|" * len(TERMS)]
    with tempfile.TemporaryDirectory(prefix="bench_drift_") as tmp:
        for name, seeds, n in cases:
            for seed in seeds:
                frames = Frames(generate_first_frames(name, Path(tmp) / f"{name}-{seed}", n, seed))
                ts = tuple(t for t in BASIN_FRAMES if t < n)
                for label, true_subject in (("true", True), ("standard", False)):
                    checks = basin_checks(frames, frames.model(true_subject), config, max_evals, ts)
                    mv = np.array([c.moved_mm for c in checks])
                    e0 = np.median([c.err_start_mm for c in checks])
                    e1 = np.median([c.err_end_mm for c in checks])
                    ct, cf = np.median([c.cost_true for c in checks]), np.median([c.cost_fit for c in checks])
                    lower = sum(c.cost_fit < c.cost_true for c in checks)
                    basin.append(f"| {name} | {seed} | {label} | {np.median(mv):.1f} [{mv.max():.1f}] | "
                                 f"{e0:.1f} -> {e1:.1f} | {ct:.4f} -> {cf:.4f} | {lower}/{len(checks)} |")
                    dt = np.mean([c.terms_fit - c.terms_true for c in checks], axis=0)
                    basin_terms.append(f"| {name} | {seed} | {label} | " + " | ".join(f"{v:+.4f}" for v in dt) + " |")
                run = drift_run(frames, frames.model(True), config, max_evals)
                picks = [t for t in (1, 2, 4, 8, n - 1) if t < n]
                picks = sorted(set(picks))
                drift.append(f"| {name} | {seed} | " + ", ".join(f"{run.mpjpe_mm[t]:.0f}" for t in picks)
                             + f" | {run.mpjpe_mm[1:].mean():.1f} | {run.err2d_px[1:].mean():.1f} "
                             f"| {run.depth_mm[1:].mean():.1f} |")
                drive.append(f"| {name} | {seed} | " + " | ".join(f"{v:+.4f}" for v in run.term_delta.sum(axis=0))
                             + " |")
    return (["### (a) GT basin: fit_frame started at the true pose (frames "
             f"{', '.join(map(str, BASIN_FRAMES))} where present)", ""] + basin
            + ["", "Per-term change fit - truth, mean over those frames (negative: the term prefers the fit):", ""]
            + basin_terms
            + ["", "### (b) drift of a single tracker started at the true pose of frame 0 (true subject)", ""]
            + drift
            + ["", "### (c) terms along the run of (b): estimate - truth in the same frame objective, summed over "
                   "frames (negative: the term prefers the estimate)", ""]
            + drive)


def run(repeats: int) -> str:
    """`repeats` is unused: the measurements are deterministic, not timings."""
    del repeats
    variant = load_variant(VARIANT)
    lines = ["# simbench bench drift", "",
             f"Variant {VARIANT}: objective {dataclasses.asdict(variant.objective)}; local fit "
             f"fit_frame (default FitSettings, at most {variant.budget.evals_per_optimization} evaluations). "
             "Term columns are the objective's terms (tracker.likelihood_kernel.TERM_NAMES, then priors "
             "and interpenetration), in objective units (eq. 5's 1 / (N nu) included).",
             f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}.", ""]
    return "\n".join(lines + measure()) + "\n"
