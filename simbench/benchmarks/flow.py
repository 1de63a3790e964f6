"""`simbench bench flow`: how much of the subject's true image motion the tracker's motion evidence
measures, and how much of the true joint motion a one-frame fit recovers from it. (A diagnostic:
it reads gt.npz and the generator's flow/, as evaluation may; the tracker never does.)

For each scene (SCENES, seed SEED, generated with part maps up to its last measured frame) and
each frame t in FRAMES (offsets from the scene's FRAME_START, 0 unless given), the true subject's
tracker body model (its proportions from gt.npz) is put at the true pose of t-1 and its visible
interior nodes (tracker.visibility label VISIBLE) are projected. A node counts when the rendered
part map shows its own body on all four pixels around its projection (so the pixel's true motion
is that body's) and it is *moving*: true image motion > MOVING_PX. The truth at a node is the
generator's flow/ (simbench.generation.gt_flow) sampled bilinearly at its projection; it is checked against
the node's own projected motion (the model at the true poses of t-1 and t: the model's surface is
not the rendered mesh, so they differ a little).

(1) Dense flow, per tracker.features.FeatureExtractor configuration (DENSE_CONFIGS), and the
measurements made at the nodes (NODE_CONFIGS: flow_source values, their targets from
tracker.objective.motion_targets, the true model at the true pose of t-1; a row with an lk_guess
starts Lucas-Kanade where the tracker's prediction would put each node were its last two
estimates exact: the true model at q_{t-1} + (q_{t-1} - q_{t-2}), the ceiling of that option):
the measured motion at the node (the
flow sampled bilinearly, as tracker.likelihood.flow_targets samples it; a node measurement's target
minus the node's projection, none where it has no measurement), and
  ratio = (measured . true) / |true|^2, the measured motion projected onto the true motion's
          direction over the true motion's length (1: all of it; 0: none; per node, median);
  fastest quarter: the same median over the nodes whose true motion is in the top quarter of
          the scene's moving nodes; valid only: over the nodes whose flow the extractor does not
          flag as an outlier;
  end-point error |measured - true| (px, median); valid: the fraction of moving nodes not
          flagged by flow_outlier (the ones the flow term uses);
  extraction time: FeatureExtractor.extract(previous, current) per frame, wall and CPU ms,
          median over frames and repeats, at the scene's size.
(2) One-frame fit recovery, per objective row (FIT_ROWS: a label and ObjectiveConfig overrides
on the VARIANT's objective): fit_frame (its budget) started at the true pose of t-1 with the
flow anchored there, on frame t's features (default FeatureConfig). Per frame,
  recovery = mean over moving joints of 1 - |j_fit - j_t| / |j_t - j_{t-1}|
(joints: the model's keypoints at the fitted and the true poses, world frame; moving: the true
joint moves more than MOVING_JOINT_M), 1 = all of the motion recovered, 0 = no better than not
moving, < 0 = further off than not moving; reported: the median over frames, and the mean 3D
joint error of the fit against not moving at all.
(3) By true speed: the same ratio and end-point error of SPEED_CONFIGS, binned by the node's true
image motion (SPEED_BINS_PX), over SPEED_FRAMES (offsets from FRAME_START) of SPEED_SEEDS. FRAMES
cover each scene's slow start; these run into its fast motion (arm-clutter's hand reaches 20-48 px
per frame by frame 12-28), where the track is lost.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from simbench.generation.generate import generate
from simbench.generation.scenes import load_scene
from simbench.sequence import load_flow, load_ground_truth
from tracker.body_model import BodyModel
from tracker.camera import project_cam
from tracker.features import FeatureConfig, FeatureExtractor, FrameFeatures
from tracker.irls import FitSettings, fit_frame
from tracker.objective import FrameObjective, ObjectiveConfig, motion_targets
from tracker.sequence_input import load_sequence_input
from tracker.skeleton import skeleton
from tracker.variants import load_variant
from tracker.visibility import NodeLabel, view_nodes

DESCRIPTION = "measured vs true image motion on the subject's moving nodes, and one-frame fit recovery"
RESULTS_FILE = "results/bench_flow.md"
SCENES = ("ci-arm", "ci-body", "arm-clutter", "body-pivot-clutter", "body-complex-dark")
SEED = 0
FRAMES = (3, 5, 7, 9, 11, 13)
# Where each scene's measured frames start (FRAMES are offsets from it): body-complex-dark (50 fps)
# only turns slowly at first (under 1.3 px per frame) and reaches from frame ~75 on.
FRAME_START = {"body-complex-dark": 76}
MOVING_PX = 0.5
MOVING_JOINT_M = 0.005
VARIANT = "robust-single-limits"
DENSE_CONFIGS: tuple[tuple[str, FeatureConfig], ...] = (
    ("DIS default (FeatureConfig())", FeatureConfig()),
    ("DIS default, coarse backward check (backward_preset 'ultrafast')", FeatureConfig(backward_preset="ultrafast")),
    ("DIS finer (medium, finest 0, stride 4)",
     FeatureConfig(flow_preset="medium", flow_finest_scale=0, flow_patch_stride=4)),
)
# (label, flow_source, extraction, lk_guess): the rows of the motion table measured at the nodes, each
# as the objective builds its targets (tracker.objective.motion_targets, default ObjectiveConfig
# otherwise; a guided row's guess from the true poses, see the module docstring).
_NODE_FEATURES = FeatureConfig(grey=True, point_tracks=True)
_GREY = dataclasses.replace(_NODE_FEATURES, lk_colour=False)
_COLOUR = dataclasses.replace(_NODE_FEATURES, lk_specular_free=False)
_AS_IS = dataclasses.replace(_GREY, lk_texture_sigma_px=0.0)
_GUIDED_LABEL = ("the default, each node without a target tracked again from the true previous motion "
                 "(lk_guess 'velocity-fill' at the true poses t-2, t-1)")
NODE_CONFIGS: tuple[tuple[str, str, FeatureConfig, str], ...] = (
    ("part matching (flow_source 'parts')", "parts", _NODE_FEATURES, "none"),
    ("part matching beside DIS default (flow_source 'parts+dense')", "parts+dense", _NODE_FEATURES, "none"),
    (f"Lucas-Kanade at the nodes on the grey images as they are (flow_source 'lk', "
     f"{ObjectiveConfig().lk_window_px} px windows, lk_texture_sigma_px 0)", "lk", _AS_IS, "none"),
    ("the same, DIS default where it has none ('lk+dense', lk_texture_sigma_px 0)", "lk+dense", _AS_IS, "none"),
    (f"Lucas-Kanade at the nodes on the grey texture images (flow_source 'lk', lk_texture_sigma_px "
     f"{_NODE_FEATURES.lk_texture_sigma_px:g}, lk_colour off)", "lk", _GREY, "none"),
    ("the same, DIS default where it has none ('lk+dense', lk_colour off)", "lk+dense", _GREY, "none"),
    ("Lucas-Kanade at the nodes on the colour texture images (flow_source 'lk', lk_specular_free off)", "lk",
     _COLOUR, "none"),
    ("the same, DIS default where it has none ('lk+dense', lk_specular_free off)", "lk+dense", _COLOUR, "none"),
    ("Lucas-Kanade at the nodes on the specular-free colour and the grey texture (flow_source 'lk', "
     "lk_specular_free)", "lk", _NODE_FEATURES, "none"),
    ("the same, DIS default where it has none ('lk+dense', the default)", "lk+dense", _NODE_FEATURES, "none"),
    (_GUIDED_LABEL, "lk+dense", _NODE_FEATURES, "velocity-fill"),
)
SPEED_FRAMES = tuple(range(3, 32, 2))
SPEED_SEEDS = (0, 1)
SPEED_BINS_PX = (MOVING_PX, 3.0, 8.0, 16.0, 32.0, np.inf)
# (label, dense FeatureConfig or None, flow_source or None, lk_guess): the dense flow as configured by
# default, the finer one, the default node measurement, and the same guided from the true poses.
SPEED_CONFIGS: tuple[tuple[str, FeatureConfig | None, str | None, str], ...] = (
    DENSE_CONFIGS[0] + (None, "none"),
    DENSE_CONFIGS[2] + (None, "none"),
    ("Lucas-Kanade at the nodes, DIS default where it has none ('lk+dense', the default)", None, "lk+dense", "none"),
    (_GUIDED_LABEL, None, "lk+dense", "velocity-fill"),
)
# (label, ObjectiveConfig overrides on the variant's objective): add rows here.
FIT_ROWS: tuple[tuple[str, dict], ...] = (
    ("the variant's objective as is", {}),
    ("eq. 9 dense flow", {"motion_term": "flow", "flow_source": "dense"}),
    ("eq. 9 with part matching", {"flow_source": "parts"}),
    ("eq. 9 with part matching beside the dense flow", {"flow_source": "parts+dense"}),
    ("eq. 9 with Lucas-Kanade at the nodes", {"flow_source": "lk"}),
    ("eq. 9 with Lucas-Kanade, DIS where it has none", {"flow_source": "lk+dense"}),
    ("photometric", {"motion_term": "photometric"}),
    ("no motion term", {"use_flow": False}),
)


def generate_with_parts(name: str, out_dir: Path, num_frames: int, seed: int = SEED) -> Path:
    """The first `num_frames` frames of built-in scene `name`, with part maps and flow written."""
    scene = load_scene(name)
    scene = dataclasses.replace(
        scene, sequence=dataclasses.replace(scene.sequence, duration_s=num_frames / scene.sequence.fps),
        outputs=dataclasses.replace(scene.outputs, parts=True, flow=True))
    return generate(scene, out_dir, seed, force=True, progress=False)


def _bilinear(field: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """field (H, W, C) sampled at uv (n, 2) pixels (inside the image)."""
    h, w = field.shape[:2]
    x, y = uv[:, 0], uv[:, 1]
    x0 = np.minimum(x.astype(np.int64), w - 2)
    y0 = np.minimum(y.astype(np.int64), h - 2)
    ax, ay = (x - x0)[:, None], (y - y0)[:, None]
    return ((1 - ay) * ((1 - ax) * field[y0, x0] + ax * field[y0, x0 + 1])
            + ay * ((1 - ax) * field[y0 + 1, x0] + ax * field[y0 + 1, x0 + 1]))


@dataclass(frozen=True)
class MovingNodes:
    """The counted nodes of one frame pair (n nodes): uv (n, 2) their projections at t-1 (px);
    true (n, 2) the generator's flow there (px); projected (n, 2) the model nodes' own projected
    motion from the true pose of t-1 to that of t (px); index (n,) their indices among the model's
    nodes."""

    uv: np.ndarray
    true: np.ndarray
    projected: np.ndarray
    index: np.ndarray


class Sequence:
    """A generated sequence folder with its truth: frames, gt.npz, flow/, part maps, the true
    subject's tracker model."""

    def __init__(self, seq_dir: Path):
        self.dir = Path(seq_dir)
        self.seq = load_sequence_input(seq_dir)
        self.gt = load_ground_truth(seq_dir)
        self.camera = self.seq.camera
        self.model = BodyModel(skeleton(self.seq.body_model), self.gt.proportions())
        # The part map's body index (gt.npz body_names) of each model node.
        index = {n: i for i, n in enumerate(self.gt.body_names)}
        self.node_part = np.array([index[self.model.body_names[b]] for b in self.model.node_body])

    def parts(self, t: int) -> np.ndarray:
        img = cv2.imread(str(self.dir / "parts" / f"{t:06d}.png"), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise FileNotFoundError(self.dir / "parts" / f"{t:06d}.png")
        return img.astype(np.int64) - 1

    def moving_nodes(self, t: int, moving_px: float = MOVING_PX) -> MovingNodes:
        """The visible interior nodes of the true model at the true pose of t-1 that lie on their own
        body in the rendered part map and move by more than `moving_px` (true image motion)."""
        m, cam = self.model, self.camera
        view = view_nodes(m, m.forward(self.gt.qpos[t - 1]), cam)
        uv = project_cam(cam.K, view.positions_cam)
        w, h = cam.image_size
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] < h - 1)
        keep = (view.labels == NodeLabel.VISIBLE) & inside
        parts = self.parts(t - 1)
        x0, y0 = uv[:, 0].astype(np.int64), uv[:, 1].astype(np.int64)
        x0, y0 = np.clip(x0, 0, w - 2), np.clip(y0, 0, h - 2)
        own = self.node_part
        on_own = ((parts[y0, x0] == own) & (parts[y0, x0 + 1] == own) & (parts[y0 + 1, x0] == own)
                  & (parts[y0 + 1, x0 + 1] == own))
        keep &= on_own
        true = _bilinear(load_flow(self.dir, t), uv[keep])
        pos_t, _ = m.nodes_world(m.forward(self.gt.qpos[t]))
        projected = cam.project(pos_t[keep]) - uv[keep]
        fast = np.linalg.norm(true, axis=1) > moving_px
        return MovingNodes(uv[keep][fast], true[fast], projected[fast], np.flatnonzero(keep)[fast])


@dataclass(frozen=True)
class DenseFlowResult:
    """One scene and one feature configuration, nodes pooled over the frames (n nodes).

    ratio: (n,) measured . true / |true|^2; speed: (n,) |true| px; epe: (n,) |measured - true| px;
    valid: (n,) bool not flagged by flow_outlier; truth_gap: (n,) |true - projected node motion| px;
    wall_ms, cpu_ms: extraction time per frame pair (median); pixels: W * H of the frames.
    """

    ratio: np.ndarray
    speed: np.ndarray
    epe: np.ndarray
    valid: np.ndarray
    truth_gap: np.ndarray
    wall_ms: float
    cpu_ms: float
    pixels: int

    def summary(self) -> dict[str, float]:
        if self.ratio.size == 0:
            nan = float("nan")
            return {"nodes": 0.0, **{k: nan for k in ("ratio", "ratio_fastest", "ratio_valid", "epe", "valid",
                                                      "truth_gap", "speed")},
                    "wall_ms": self.wall_ms, "cpu_ms": self.cpu_ms,
                    "wall_ms_640": self.wall_ms * 640 * 480 / self.pixels}
        fastest = self.speed >= np.quantile(self.speed, 0.75)
        return {
            "nodes": float(self.ratio.size),
            "ratio": float(np.median(self.ratio)),
            "ratio_fastest": float(np.median(self.ratio[fastest])),
            "ratio_valid": float(np.median(self.ratio[self.valid])) if self.valid.any() else float("nan"),
            "epe": float(np.median(self.epe)),
            "valid": float(self.valid.mean()),
            "truth_gap": float(np.median(self.truth_gap)),
            "speed": float(np.median(self.speed)),
            "wall_ms": self.wall_ms, "cpu_ms": self.cpu_ms,
            "wall_ms_640": self.wall_ms * 640 * 480 / self.pixels,
        }


def measure_dense_flow(sequence: Sequence, frames, config: FeatureConfig, repeats: int = 1) -> DenseFlowResult:
    """Dense flow of FeatureExtractor(config) at the moving nodes of each frame t in `frames`."""
    cam = sequence.camera
    ex = FeatureExtractor(config, image_size=cam.image_size)
    ratio, speed, epe, valid, gap, wall, cpu = [], [], [], [], [], [], []
    ex.extract(sequence.seq.frame(0), sequence.seq.frame(1))     # warm-up (compiled kernels, DIS buffers)
    for t in frames:
        prev, cur = sequence.seq.frame(t - 1), sequence.seq.frame(t)
        for _ in range(repeats):
            w0, c0 = time.perf_counter(), time.process_time()
            feats = ex.extract(prev, cur)
            wall.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
        nodes = sequence.moving_nodes(t)
        measured = _bilinear(feats.flow, nodes.uv)
        s2 = np.sum(nodes.true ** 2, axis=1)
        ratio.append(np.sum(measured * nodes.true, axis=1) / s2)
        speed.append(np.sqrt(s2))
        epe.append(np.linalg.norm(measured - nodes.true, axis=1))
        px = np.rint(nodes.uv).astype(np.int64)
        valid.append(~feats.flow_outlier[px[:, 1], px[:, 0]])
        gap.append(np.linalg.norm(nodes.true - nodes.projected, axis=1))
    w, h = cam.image_size
    return DenseFlowResult(*(np.concatenate(a) for a in (ratio, speed, epe, valid, gap)),
                           1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu)), w * h)


def measure_node_flow(sequence: Sequence, frames, flow_source: str, repeats: int = 1,
                      features: FeatureConfig = _NODE_FEATURES, lk_guess: str = "none") -> DenseFlowResult:
    """The motion a node measurement (ObjectiveConfig.flow_source `flow_source`) finds at the moving
    nodes of each frame t in `frames` (t >= 2), the true model at the true pose of t-1 giving its
    starting points. lk_guess (ObjectiveConfig.lk_guess): other than 'none', Lucas-Kanade starts
    where the true model at q_{t-1} + (q_{t-1} - q_{t-2}) puts each node. A node without a
    measurement counts as measuring no motion (ratio 0) and as not valid; the times are the
    extraction (`features`: by default FeatureConfig's, both kinds of grey images on) plus the
    measurement."""
    m, cam = sequence.model, sequence.camera
    config = ObjectiveConfig(flow_source=flow_source, lk_guess=lk_guess)
    if lk_guess != "none" and min(frames) < 2:
        raise ValueError(f"a guided measurement needs frames t >= 2 (the true poses t-2, t-1), got {min(frames)}")
    ex = FeatureExtractor(features, image_size=cam.image_size)
    ratio, speed, epe, valid, gap, wall, cpu = [], [], [], [], [], [], []
    ex.extract(sequence.seq.frame(0), sequence.seq.frame(1))     # warm-up, as measure_dense_flow
    for t in frames:
        prev, cur = sequence.seq.frame(t - 1), sequence.seq.frame(t)
        view = view_nodes(m, m.forward(sequence.gt.qpos[t - 1]), cam)
        guess = None
        if lk_guess != "none":
            q = sequence.gt.qpos
            guess = view_nodes(m, m.forward(q[t - 1] + (q[t - 1] - q[t - 2])), cam).positions_cam
        for _ in range(repeats):
            w0, c0 = time.perf_counter(), time.process_time()
            feats = ex.extract(prev, cur)
            found = motion_targets(config, cam, feats, view.positions_cam, view.labels, m.node_body, guess)
            wall.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
        nodes = sequence.moving_nodes(t)
        ok = found.valid[nodes.index]
        measured = np.where(ok[:, None], found.target[nodes.index] - nodes.uv, 0.0)
        s2 = np.sum(nodes.true ** 2, axis=1)
        ratio.append(np.sum(measured * nodes.true, axis=1) / s2)
        speed.append(np.sqrt(s2))
        epe.append(np.linalg.norm(measured - nodes.true, axis=1))
        valid.append(ok)
        gap.append(np.linalg.norm(nodes.true - nodes.projected, axis=1))
    w, h = cam.image_size
    return DenseFlowResult(*(np.concatenate(a) for a in (ratio, speed, epe, valid, gap)),
                           1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu)), w * h)


@dataclass(frozen=True)
class FitRecovery:
    """One-frame fits from the true pose of t-1 (one entry per frame): recovery (fraction of the
    true joint motion recovered, see the module docstring), err_fit_mm and err_still_mm (mean 3D
    joint error of the fit and of not moving, mm), evals (cost evaluations)."""

    recovery: np.ndarray
    err_fit_mm: np.ndarray
    err_still_mm: np.ndarray
    evals: np.ndarray


def fit_recovery(sequence: Sequence, frames, config: ObjectiveConfig, max_evals: int | None,
                 features: dict[int, FrameFeatures] | None = None) -> FitRecovery:
    """fit_frame from the true pose of t-1 (flow anchored there) on each frame t in `frames`."""
    m, cam, gt = sequence.model, sequence.camera, sequence.gt
    ex = FeatureExtractor(image_size=cam.image_size)
    rec, e_fit, e_still, evals = [], [], [], []
    for t in frames:
        feats = features[t] if features and t in features else ex.extract(sequence.seq.frame(t - 1),
                                                                          sequence.seq.frame(t))
        x_prev = gt.qpos[t - 1]
        obj = FrameObjective(m, cam, feats, x_prev, config)
        res = fit_frame(obj, x_prev, settings=FitSettings(), max_cost_evals=max_evals)
        j_prev, j_true, j_fit = (m.keypoints(m.forward(x)) for x in (x_prev, gt.qpos[t], res.x))
        motion = np.linalg.norm(j_true - j_prev, axis=1)
        off = np.linalg.norm(j_fit - j_true, axis=1)
        moving = motion > MOVING_JOINT_M
        rec.append(float(np.mean(1.0 - off[moving] / motion[moving])) if moving.any() else np.nan)
        e_fit.append(1e3 * off.mean())
        e_still.append(1e3 * motion.mean())
        evals.append(res.cost_evals)
    return FitRecovery(*(np.array(a, float) for a in (rec, e_fit, e_still, evals)))


def speed_rows(tmp: Path, scenes: tuple[str, ...] = SCENES, offsets: tuple[int, ...] = SPEED_FRAMES,
               seeds: tuple[int, ...] = SPEED_SEEDS) -> list[str]:
    """Section (3)'s table rows: per scene and SPEED_CONFIGS entry, the median ratio and end-point
    error of the moving nodes in each SPEED_BINS_PX bin, pooled over `seeds` and the frames
    `offsets` (from FRAME_START); sequences generated under `tmp`."""
    rows = []
    for name in scenes:
        frames = tuple(FRAME_START.get(name, 0) + f for f in offsets)
        seqs = [Sequence(generate_with_parts(name, tmp / f"{name}-speed-{seed}", max(frames) + 1, seed))
                for seed in seeds]
        for label, dense_config, source, guess in SPEED_CONFIGS:
            found = [measure_dense_flow(s, frames, dense_config) if source is None
                     else measure_node_flow(s, frames, source, lk_guess=guess) for s in seqs]
            ratio, speed, epe = (np.concatenate([getattr(r, k) for r in found]) for k in ("ratio", "speed", "epe"))
            cells = []
            for lo, hi in zip(SPEED_BINS_PX[:-1], SPEED_BINS_PX[1:]):
                m = (speed >= lo) & (speed < hi)
                cells.append(f"{np.median(ratio[m]):.2f} / {np.median(epe[m]):.1f} ({m.sum()})" if m.any() else "-")
            rows.append(f"| {name} | {label} | " + " | ".join(cells) + " |")
    return rows


def objective_for(overrides: dict, base: ObjectiveConfig) -> ObjectiveConfig | str:
    """`base` with `overrides`, or why not (a field this ObjectiveConfig does not have)."""
    fields = {f.name for f in dataclasses.fields(ObjectiveConfig)}
    missing = sorted(set(overrides) - fields)
    if missing:
        return f"ObjectiveConfig has no field {', '.join(missing)}"
    return dataclasses.replace(base, **overrides)


def run(repeats: int = 3) -> str:
    variant = load_variant(VARIANT)
    base, max_evals = variant.objective, variant.budget.evals_per_optimization
    dense = ["| scene | image | configuration | moving nodes | true motion px (median) | measured / true "
             "(median) | fastest quarter | valid nodes only | end-point error px | valid | truth check px | "
             "extract ms (wall / CPU) | ms per 640x480 |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    fits = ["| scene | objective | recovered (median over frames) | per frame | 3D error fit / not moving mm "
            "(median) | evaluations |", "|---|---|---:|---|---:|---:|"]
    per_640: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_flow_") as tmp:
        for name in SCENES:
            frames = tuple(FRAME_START.get(name, 0) + f for f in FRAMES)
            s = Sequence(generate_with_parts(name, Path(tmp) / name, max(frames) + 1))
            w, h = s.camera.image_size
            results = [(label, measure_dense_flow(s, frames, cfg, repeats)) for label, cfg in DENSE_CONFIGS]
            results += [(label, measure_node_flow(s, frames, source, repeats, feats, guess))
                        for label, source, feats, guess in NODE_CONFIGS]
            for label, result in results:
                r = result.summary()
                if (w, h) == (640, 480):
                    per_640.setdefault(label, []).append(r["wall_ms"])
                dense.append(f"| {name} | {w}x{h} | {label} | {r['nodes']:.0f} | {r['speed']:.2f} | "
                             f"**{r['ratio']:.2f}** | {r['ratio_fastest']:.2f} | {r['ratio_valid']:.2f} | "
                             f"{r['epe']:.2f} | {r['valid']:.2f} | {r['truth_gap']:.2f} | "
                             f"{r['wall_ms']:.1f} / {r['cpu_ms']:.1f} | "
                             + (f"{r['wall_ms']:.1f} |" if (w, h) == (640, 480) else "- |"))
            # The grey images change no other feature; the part-matching and Lucas-Kanade fit rows read them.
            ex = FeatureExtractor(_NODE_FEATURES, image_size=s.camera.image_size)
            feats = {t: ex.extract(s.seq.frame(t - 1), s.seq.frame(t)) for t in frames}
            for label, overrides in FIT_ROWS:
                cfg = objective_for(overrides, base)
                if isinstance(cfg, str):
                    fits.append(f"| {name} | {label} | n/a ({cfg}) | | | |")
                    continue
                f = fit_recovery(s, frames, cfg, max_evals, feats)
                fits.append(f"| {name} | {label} | **{np.nanmedian(f.recovery):.2f}** | "
                            + ", ".join(f"{v:.2f}" for v in f.recovery)
                            + f" | {np.median(f.err_fit_mm):.1f} / {np.median(f.err_still_mm):.1f} | "
                            f"{np.median(f.evals):.0f} |")
        speed = speed_rows(Path(tmp))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    timing = "; ".join(f"{label}: {np.median(v):.1f} ms" for label, v in per_640.items())
    rows = "; ".join(f"{label} = {overrides or 'no override'}" for label, overrides in FIT_ROWS)
    lines = [
        "# simbench bench flow",
        "",
        f"Scenes {', '.join(SCENES)} (seed {SEED}), frames t = {', '.join(map(str, FRAMES))} (motion t-1 -> t; "
        + ", ".join(f"{n} from frame {k} on: {k} + those" for n, k in FRAME_START.items()) + "). "
        "The truth is the generator's flow/ (simbench.generation.gt_flow: each pixel's surface point moved with its body "
        "part) sampled at the nodes.",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}; load average "
        f"{load:.1f} at the end (timings: medians of {repeats} repeats per frame; other jobs inflate wall times).",
        "",
        "## Dense flow and the node measurements on the moving nodes of the true model at the true pose of t-1",
        "",
        "Nodes: the true subject's tracker model at the true pose of t-1, visible interior nodes (label VISIBLE) "
        "whose projection has their own body on all four surrounding pixels of the rendered part map, and whose "
        f"true image motion exceeds {MOVING_PX} px; pooled over the frames. **measured / true** = (measured . "
        "true) / |true|^2 per node, the measured flow projected onto the true motion's direction over the true "
        "motion's length (1: all of it, 0: none), median over the nodes; fastest quarter: the nodes whose true "
        "motion is in the scene's top quarter; valid nodes only: those not flagged by flow_outlier. End-point "
        "error |measured - true| px, median. valid: fraction of moving nodes not flagged by flow_outlier (the "
        "ones eq. 9's flow term uses). truth check: median |generator flow - the node's own projected motion| "
        "(the model's surface is not the rendered mesh, so a little above 0). extract ms: FeatureExtractor."
        "extract per frame pair (edges too, its worker thread on), wall / CPU ms at the scene's size; ms per "
        "640x480: the wall time of the 640x480 scenes (not extrapolated from 320x240). Part matching and "
        "Lucas-Kanade rows (measured from the same true model at the true pose of t-1, as their flow_source "
        "does): a node without a measurement counts as measuring no motion, and valid is the fraction with one "
        "(Lucas-Kanade: converged both ways, round trip within lk_fb_threshold_px); their times include the "
        "extraction.",
        "",
        *dense,
        "",
        f"Extraction wall ms per 640x480 frame, median over the 640x480 scenes: {timing}.",
        "",
        "## One-frame fit recovery from the true pose of t-1",
        "",
        f"fit_frame (default FitSettings, at most {max_evals} evaluations: the {VARIANT} variant's budget) started "
        "at the true pose of t-1 with the flow (and brightness) anchored there, on frame t's features (default "
        f"FeatureConfig), the true subject's model; objective: the {VARIANT} variant's, with each row's "
        f"ObjectiveConfig overrides ({rows}). **recovered** = mean over the joints that truly move more than "
        f"{1e3 * MOVING_JOINT_M:.0f} mm of 1 - |j_fit - j_true(t)| / |j_true(t) - j_true(t-1)| (model keypoints, "
        "world frame): 1 = all of the true joint motion recovered, 0 = no better than not moving, < 0 = further "
        "off than not moving; median over the frames.",
        "",
        *fits,
        "",
        "## Measured / true by the true speed",
        "",
        f"The moving nodes as in the first table, over frames t = {SPEED_FRAMES[0]}, {SPEED_FRAMES[1]}, ..., "
        f"{SPEED_FRAMES[-1]} (from each scene's first measured frame, as above) of sequence seeds "
        f"{', '.join(map(str, SPEED_SEEDS))}, binned by the node's true image motion. Cells: median measured / "
        "true / median end-point error px (nodes); a node measurement without a measurement counts as none of "
        "the motion.",
        "",
        "| scene | measurement | " + " | ".join(
            f"{lo:g}-{hi:g} px" if np.isfinite(hi) else f">= {lo:g} px"
            for lo, hi in zip(SPEED_BINS_PX[:-1], SPEED_BINS_PX[1:])) + " |",
        "|---|---|" + "---:|" * (len(SPEED_BINS_PX) - 1),
        *speed,
        "",
    ]
    return "\n".join(lines)
