"""`simbench bench subject`: what model mismatch costs -> results/subject_gap.md.

Each paper scene is generated twice per sequence seed: with the geoms subject (flesh ellipsoids,
the tracker's own model family) and with its skinned twin (`<scene>-skinned`: the same subject,
motion, camera and clutter, one skinned mesh; simbench.generation.skin_mesh). Per (scene, subject) it reports

- model IoU: how well the tracker's superquadric model can cover the rendered subject at the true
  pose, intersection over union with the rendered mask, mean over every `IOU_STRIDE`-th frame:
  'true model' is the standard-shape model of the subject's true proportions (gt.npz), 'fitted
  model' the one the tracker's initialization fits to the first frame's clicks;
- tracking accuracy of css / robust-single-limits / condensation from the clicks, exactly as
  `simbench bench accuracy` runs them (its clicks protocol and budget): root-aligned MPJPE and the
  tracked fraction, mean ± SD over the seeds.

The difference between the two subjects' rows is the error that model mismatch costs. The model's
silhouette is its parts' surfaces triangulated on a fine angular grid and rasterised
(simbench.generation.skin_raster) with the sequence camera. `study` runs any configuration; `run` the full one.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from simbench.stats import mean_sd_cell

DESCRIPTION = "model IoU and tracking accuracy, geoms vs. skinned subject, on the paper scenes (>= 4 seeds)"
RESULTS_FILE = "results/subject_gap.md"
SCENES = ("arm-clutter", "body-complex-dark", "body-pivot-clutter")
SUBJECTS = ("geoms", "skinned")
SEEDS = (0, 1, 2, 3)
VARIANTS = ("css", "robust-single-limits", "condensation")
IOU_STRIDE = 5
_GRID = (24, 48)          # (latitude, longitude) samples per part for the model's silhouette


def _twin(scene: str, subject: str) -> str:
    return scene if subject == "geoms" else f"{scene}-{subject}"


def _part_mesh(n_lat: int, n_lon: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(eta (M,), omega (M,), faces (F, 3)) of a latitude-longitude grid closed by the two poles
    (the last two points; their angles sit just inside the poles, where superquadric powers are finite)."""
    eta = np.linspace(-np.pi / 2, np.pi / 2, n_lat + 2)[1:-1]
    omega = np.linspace(-np.pi, np.pi, n_lon, endpoint=False)
    e, o = (a.ravel() for a in np.meshgrid(eta, omega, indexing="ij"))
    e = np.concatenate([e, [-np.pi / 2 + 1e-6, np.pi / 2 - 1e-6]])
    o = np.concatenate([o, [0.0, 0.0]])
    idx = np.arange(n_lat * n_lon).reshape(n_lat, n_lon)
    nxt = np.roll(idx, -1, axis=1)
    quads = [np.stack([idx[:-1], nxt[:-1], nxt[1:]], -1), np.stack([idx[:-1], nxt[1:], idx[1:]], -1)]
    south, north = n_lat * n_lon, n_lat * n_lon + 1
    caps = [np.stack([np.full(n_lon, south), nxt[0], idx[0]], -1), np.stack([np.full(n_lon, north), idx[-1], nxt[-1]], -1)]
    return e, o, np.concatenate([q.reshape(-1, 3) for q in quads] + caps)


def model_silhouette(model, q: np.ndarray, camera) -> np.ndarray:
    """(H, W) bool: the pixels the tracker BodyModel `model` covers at joint vector q through `camera`."""
    from simbench.generation.skin_raster import rasterize
    from tracker.superquadric import surface

    eta, omega, faces = _part_mesh(*_GRID)
    pose = model.forward(np.asarray(q, float))
    verts, tris = [], []
    for b in range(len(model.body_names)):
        p, _ = surface(model.shape.part(b), eta, omega)
        local = p @ model.part_rotation[b].T + model.part_offset[b]
        verts.append(local @ pose.rotations[b].T + pose.origins[b])
        tris.append(faces + b * len(eta))
    tri, _ = rasterize(camera.world_to_cam(np.concatenate(verts)), np.concatenate(tris), camera.K,
                       camera.image_size, 1e-3)
    return tri >= 0


def model_iou(seq_dir: str | Path, model, stride: int = IOU_STRIDE) -> float:
    """Mean IoU over frames 0, stride, ... of `model` at gt.npz's true pose with the rendered mask."""
    import cv2

    from simbench.sequence import MASKS_DIR, load_ground_truth
    from tracker.sequence_input import load_sequence_input

    seq_dir = Path(seq_dir)
    seq, gt = load_sequence_input(seq_dir), load_ground_truth(seq_dir)
    ious = []
    for t in range(0, seq.num_frames, stride):
        mask = cv2.imread(str(seq_dir / MASKS_DIR / f"{t:06d}.png"), cv2.IMREAD_GRAYSCALE) > 0
        sil = model_silhouette(model, gt.qpos[t], seq.camera)
        ious.append((mask & sil).sum() / max((mask | sil).sum(), 1))
    return float(np.mean(ious))


def _models(seq_dir: Path, seed: int):
    """(true model, fitted model): the standard-shape model of gt.npz's proportions, and the one
    the tracker's initialization fits to the clicks (css settings, tracker seed `seed`, as
    simbench.track_output.run_variant draws it)."""
    from simbench.sequence import load_ground_truth
    from simbench.track_output import image_problem
    from tracker.body_model import BodyModel
    from tracker.sequence_input import load_sequence_input
    from tracker.skeleton import skeleton
    from tracker.variants import load_variant

    seq = load_sequence_input(seq_dir)
    true = BodyModel(skeleton(seq.body_model), load_ground_truth(seq_dir).proportions())
    problem = image_problem(seq, load_variant("css").objective, seed=seed, prefetch=False)
    return true, problem.model


def _iou_job(args) -> tuple:
    scene, subject, seed, seq_dir = args
    true, fitted = _models(Path(seq_dir), seed)
    return scene, subject, seed, model_iou(seq_dir, true), model_iou(seq_dir, fitted)


def _track_job(args) -> tuple:
    from simbench.benchmarks.accuracy import _job

    scene, subject, seed, variant, seq_dir, out_dir = args
    _, _, _, _, metrics, _ = _job(("clicks", f"{scene}.{subject}", seed, variant, seq_dir, out_dir))
    return scene, subject, seed, variant, metrics


def study(scenes=SCENES, seeds=SEEDS, variants=VARIANTS, *, frames: int | None = None, workers: int = 2,
          command: str = "simbench bench subject") -> str:
    """Generate every (scene, subject, seed), measure model IoU and track with every variant; the
    report as Markdown. frames: the first `frames` frames of each scene only (None: all of them)."""
    import os

    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from simbench.benchmarks.accuracy import EVALS_PER_FRAME
    from simbench.generation.generate import generate
    from simbench.generation.scenes import load_scene

    with tempfile.TemporaryDirectory(prefix="bench-subject-") as tmp:
        iou_jobs, track_jobs = [], []
        for scene in scenes:
            for subject in SUBJECTS:
                spec = load_scene(_twin(scene, subject))
                if frames is not None:
                    spec = dataclasses.replace(spec, sequence=dataclasses.replace(
                        spec.sequence, duration_s=frames / spec.sequence.fps),
                        outputs=dataclasses.replace(spec.outputs, masks=True))
                else:
                    spec = dataclasses.replace(spec, outputs=dataclasses.replace(spec.outputs, masks=True))
                for seed in seeds:
                    seq = generate(spec, Path(tmp) / f"{scene}-{subject}-{seed}", seed, force=True, progress=False)
                    iou_jobs.append((scene, subject, seed, seq))
                    track_jobs += [(scene, subject, seed, v, seq, tmp) for v in variants]
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            ious = list(pool.map(_iou_job, iou_jobs))
            tracks = list(pool.map(_track_job, track_jobs))
    iou: dict[tuple, list] = {}
    for scene, subject, _, true_iou, fitted_iou in ious:
        iou.setdefault((scene, subject), []).append((true_iou, fitted_iou))
    acc: dict[tuple, list] = {}
    for scene, subject, _, variant, metrics in tracks:
        acc.setdefault((scene, subject, variant), []).append(metrics)
    length = "all frames" if frames is None else f"first {frames} frames"
    lines = [
        "# Model mismatch: the geoms subject against its skinned twin",
        "",
        f"Command: `{command}`. Scenes {', '.join(scenes)} ({length}) and their `-skinned` twins, sequence seeds "
        f"{', '.join(map(str, seeds))}; tracker seed = sequence seed, from the clicks, "
        f"{EVALS_PER_FRAME} objective evaluations per frame (as `simbench bench accuracy`). Cells: mean ± SD over "
        f"the seeds. Model IoU: the tracker's superquadric model at the true pose against the rendered mask, "
        f"every {IOU_STRIDE}th frame ('true': standard shape of the true proportions; 'fitted': the "
        "initialization's fit to the clicks). MPJPE: root-aligned, camera frame, mm.",
        "",
        "| scene | subject | true-model IoU | fitted-model IoU | " + " | ".join(
            f"{v} MPJPE mm | {v} tracked" for v in variants) + " |",
        "|---|---|---:|---:|" + "---:|---:|" * len(variants),
    ]
    for scene in scenes:
        for subject in SUBJECTS:
            rows = iou[scene, subject]
            cells = [mean_sd_cell([r[0] for r in rows]), mean_sd_cell([r[1] for r in rows])]
            for v in variants:
                ms = acc[scene, subject, v]
                cells += [mean_sd_cell([m["mpjpe_root_mm"] for m in ms]), mean_sd_cell([m["tracked_frac"] for m in ms])]
            lines.append(f"| {scene} | {subject} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def run(repeats: int = 3) -> str:
    """`repeats` is unused: the sequence seeds are the repeats (the metrics are not timings)."""
    del repeats
    return study()
