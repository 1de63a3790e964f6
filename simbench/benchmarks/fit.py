"""`simbench bench fit`: does a single-frame fit from a perturbed ground-truth pose descend?

For rendered frames of a scene, the tracker's frame objective (tracker.objective.FrameObjective,
flow anchored at the previous frame's true pose) is fitted by the IRLS local fit
(tracker.irls.fit_frame), and for comparison by plain minimize on the full re-associating
cost, from the true pose perturbed by seeded draws. The body model is
the true subject (its proportions from gt.npz), so what is measured is the likelihood and the
optimizer, not the initialization. Per draw: the full image cost before and after, and the mean
3D joint error (world, mm) and mean 2D joint reprojection error (px) before and after. Reported:
the fraction of draws whose fit lowers both the cost and the 3D error, the medians, iterations,
evaluations and the fit time. Monocular depth is weakly observed, so the 3D error is also split
into its image-plane and depth parts (camera frame).
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from simbench.generation.generate import generate_first_frames
from simbench.sequence import load_ground_truth
from tracker.body_model import BodyModel
from tracker.features import FeatureExtractor
from tracker.irls import FitSettings, fit_frame
from tracker.objective import FrameObjective, ObjectiveConfig
from tracker.optimizer import OptimizeResult, minimize
from tracker.sequence_input import load_sequence_input
from tracker.skeleton import skeleton

DESCRIPTION = "single-frame IRLS fit from perturbed ground-truth poses: descent rate, 3D/2D error, time"
RESULTS_FILE = "results/frame_fit.md"
SCENES = ("ci-arm", "ci-body", "arm-clutter", "body-pivot-clutter")
FRAMES = (1, 3, 5)
DRAWS = 7
SEED = 1


@dataclass(frozen=True)
class Perturbation:
    """Standard deviations of the perturbation: joint hinges (rad), root translation (m), root rotation (rad)."""

    joint_rad: float = 0.15
    root_m: float = 0.03
    root_rad: float = 0.05


def perturb(model: BodyModel, x: np.ndarray, rng: np.random.Generator, p: Perturbation = Perturbation()) -> np.ndarray:
    """x (D,) plus independent normal draws per DOF (root slides, root hinges, joints), clipped to the limits."""
    sd = np.array([p.root_m if n.startswith("root_t") else p.root_rad if n.startswith("root_r") else p.joint_rad
                   for n in model.dof_names])
    return np.clip(x + rng.normal(0.0, 1.0, len(x)) * sd, model.lower, model.upper)


@dataclass(frozen=True)
class FitTrials:
    """Per-draw results of fits from perturbed true poses (K draws).

    cost_true, cost_start, cost_end: (K,) full frame-objective values at the true pose, the start
    and the fit. err3d_start/err3d_end: (K,) mean 3D joint error, mm, world frame. err_xy_*/err_z_*:
    (K,) its image-plane and depth parts (camera frame, mm). err2d_start/err2d_end: (K,) mean joint
    reprojection error, pixels. iterations, cost_evals: (K,) int. seconds: (K,) fit wall time.
    """

    cost_true: np.ndarray
    cost_start: np.ndarray
    cost_end: np.ndarray
    err3d_start: np.ndarray
    err3d_end: np.ndarray
    err_xy_start: np.ndarray
    err_xy_end: np.ndarray
    err_z_start: np.ndarray
    err_z_end: np.ndarray
    err2d_start: np.ndarray
    err2d_end: np.ndarray
    iterations: np.ndarray
    cost_evals: np.ndarray
    seconds: np.ndarray

    @property
    def descended(self) -> np.ndarray:
        """(K,) bool: the fit lowered both the image cost and the 3D joint error."""
        return (self.cost_end < self.cost_start) & (self.err3d_end < self.err3d_start)


def irls_fit(objective: FrameObjective, x0: np.ndarray) -> OptimizeResult:
    """The tracker's local fit: tracker.irls.fit_frame with default settings."""
    return fit_frame(objective, x0, settings=FitSettings())


def plain_fit(objective: FrameObjective, x0: np.ndarray) -> OptimizeResult:
    """The baseline: tracker.optimizer.minimize on the full (re-associating) cost, 50 iterations."""
    return minimize(objective, x0, max_iter=50)


def fit_trials(seq_dir: str | Path, frames, draws: int, rng: np.random.Generator, *,
               perturbation: Perturbation = Perturbation(), config: ObjectiveConfig | None = None,
               fit: Callable[[FrameObjective, np.ndarray], OptimizeResult] = irls_fit) -> FitTrials:
    """Fit `draws` perturbed starts at each frame t in `frames` (t >= 1) of a sequence folder with `fit`."""
    seq, gt = load_sequence_input(seq_dir), load_ground_truth(seq_dir)
    cam = seq.camera
    model = BodyModel(skeleton(seq.body_model), gt.proportions())
    extractor = FeatureExtractor(image_size=cam.image_size)
    rows = []
    for t in frames:
        if t < 1:
            raise ValueError("fit trials need a previous frame (t >= 1) for the flow term")
        obj = FrameObjective(model, cam, extractor.extract(seq.frame(t - 1), seq.frame(t)), gt.qpos[t - 1], config)
        truth = gt.joints_world[t]
        truth_cam, truth_2d = cam.world_to_cam(truth), gt.joints_2d[t]

        def errors(x):
            j = model.keypoints(model.forward(x))
            d = cam.world_to_cam(j) - truth_cam
            return (1e3 * np.linalg.norm(j - truth, axis=1).mean(), 1e3 * np.linalg.norm(d[:, :2], axis=1).mean(),
                    1e3 * np.abs(d[:, 2]).mean(), np.linalg.norm(cam.project(j) - truth_2d, axis=1).mean())

        f_true = obj.cost(gt.qpos[t])
        for _ in range(draws):
            x0 = perturb(model, gt.qpos[t], rng, perturbation)
            f0 = obj.cost(x0)
            t0 = time.perf_counter()
            res = fit(obj, x0)
            dt = time.perf_counter() - t0
            rows.append((f_true, f0, res.cost, *errors(x0), *errors(res.x), res.iterations, res.cost_evals, dt))
    a = np.array(rows, dtype=float)
    return FitTrials(cost_true=a[:, 0], cost_start=a[:, 1], cost_end=a[:, 2],
                     err3d_start=a[:, 3], err_xy_start=a[:, 4], err_z_start=a[:, 5], err2d_start=a[:, 6],
                     err3d_end=a[:, 7], err_xy_end=a[:, 8], err_z_end=a[:, 9], err2d_end=a[:, 10],
                     iterations=a[:, 11].astype(int), cost_evals=a[:, 12].astype(int), seconds=a[:, 13])


def run(repeats: int) -> str:
    """`repeats` is unused: every draw is its own measurement and medians are taken over draws."""
    del repeats
    p = Perturbation()
    lines = [
        "# simbench bench fit",
        "",
        f"Single-frame fits (IRLS: tracker.irls.fit_frame with default FitSettings; plain: minimize on the full "
        f"re-associating cost, 50 iterations; default ObjectiveConfig) from the "
        f"ground-truth pose perturbed by N(0, {p.joint_rad} rad) per joint DOF, N(0, {p.root_m} m) per root "
        f"translation, N(0, {p.root_rad} rad) per root rotation; {DRAWS} draws at each of frames "
        f"{', '.join(map(str, FRAMES))} (seed {SEED}); the true subject's body model; flow anchored at the "
        "previous frame's true pose. 'descended': the fit lowered both the image cost and the mean 3D joint error.",
        "",
        "| scene | image | fit | descended | 3D error mm, median start -> end | image-plane / depth part mm, start -> end "
        "| 2D error px, start -> end | cost: true / start / end (median) | iterations | evaluations | fit ms |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    with tempfile.TemporaryDirectory(prefix="bench_fit_") as tmp:
        for k, name in enumerate(SCENES):
            out = generate_first_frames(name, Path(tmp) / name, max(FRAMES) + 1, SEED)
            size = load_sequence_input(out).camera.image_size
            for label, fit in (("IRLS fit_frame", irls_fit), ("plain minimize", plain_fit)):
                # The same draws for both fits: the same seed.
                r = fit_trials(out, FRAMES, DRAWS, np.random.default_rng([SEED, k]), fit=fit)
                lines.append(_row(f"{name} | {size[0]}x{size[1]} | {label}", r))
    lines.insert(3, f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}; "
                    f"load average at the end {os.getloadavg()[0]:.1f} (other jobs inflate the times).")
    return "\n".join(lines) + "\n"


def _row(head: str, r: FitTrials) -> str:
    med = np.median
    return (f"| {head} | {r.descended.mean():.2f} ({r.descended.sum()}/{r.descended.size}) "
            f"| {med(r.err3d_start):.1f} -> {med(r.err3d_end):.1f} "
            f"| {med(r.err_xy_start):.1f} / {med(r.err_z_start):.1f} -> {med(r.err_xy_end):.1f} / {med(r.err_z_end):.1f} "
            f"| {med(r.err2d_start):.1f} -> {med(r.err2d_end):.1f} "
            f"| {med(r.cost_true):.4f} / {med(r.cost_start):.4f} / {med(r.cost_end):.4f} "
            f"| {med(r.iterations):.0f} | {med(r.cost_evals):.0f} | {1e3 * med(r.seconds):.1f} |")
