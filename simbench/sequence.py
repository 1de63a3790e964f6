"""The writing half of the sequence-folder contract, and the ground-truth reader for evaluators.

`SequenceWriter` writes frames (and masks/, depth/, parts/ where a scene asks) through a small
thread pool, so PNG encoding overlaps rendering; meta.json, init.json and gt.npz go through
simbench.atomic. The keys of meta.json and init.json are exactly those tracker.sequence_input
documents and reads back. gt.npz is for the evaluator only (the tracker never opens it);
`load_ground_truth` reads it with allow_pickle=False and checks every array's shape.

On-disk encodings: frames/ RGB PNG; masks/ 8-bit PNG, 255 = subject; depth/ 16-bit PNG of camera
z in millimetres (0 = nothing hit, saturating at 65.535 m); parts/ 8-bit PNG of body index + 1
(0 = not the subject), body order = gt.npz's body_names.
"""

from __future__ import annotations

import zipfile
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from simbench.atomic import write_json, write_npz
from tracker.errors import InputError
from tracker.sequence_input import FRAMES_DIR, GT_FILE, INIT_FILE, META_FILE, SCHEMA_VERSION, frame_name
from tracker.skeleton import SEGMENT_GROUPS, Proportions

GT_SCHEMA_VERSION = 1
MASKS_DIR, DEPTH_DIR, PARTS_DIR = "masks", "depth", "parts"
# Frames are stored (zlib level 0, no filter): the tracker decodes every frame on its critical path,
# and inflating a noisy cluttered 640x480 frame written at level 1 (Huffman-only, 'up' filter) took
# ~5.6 ms against ~1.4 ms stored, for files 1.9x larger (0.92 against 0.49 MB). Still lossless PNG,
# which every reader opens.
_PNG_FRAME = (cv2.IMWRITE_PNG_COMPRESSION, 0, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE)
# Masks, depth and part maps (read by the evaluator only) compress well: zlib level 1 with
# Huffman-only coding, the fastest to encode here, and the 'up' filter alone (libpng would try all
# five per row).
_PNG_MAP = (cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
            cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP)


@dataclass(frozen=True)
class GroundTruth:
    """gt.npz. T frames, J joints, B bodies, G segment groups; world frame z up, camera frame OpenCV.

    qpos: (T, nq) MuJoCo qpos (m / rad, order dof_names); joints_world: (T, J, 3) metres, world;
    joints_cam: (T, J, 3) metres, camera frame; joints_2d: (T, J, 2) pixels; visible: (T, J) bool
    (render.joint_visibility's rule). The subject: stature (metres), length_scales (G,) per segment
    group (order group_names), flesh_scales (B, 3) per body (order body_names).
    """

    qpos: np.ndarray
    joints_world: np.ndarray
    joints_cam: np.ndarray
    joints_2d: np.ndarray
    visible: np.ndarray
    stature: float
    length_scales: np.ndarray
    flesh_scales: np.ndarray
    dof_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    body_names: tuple[str, ...]
    group_names: tuple[str, ...]

    def proportions(self) -> Proportions:
        """The subject as tracker.skeleton.Proportions."""
        return Proportions(
            stature=self.stature,
            lengths=dict(zip(self.group_names, (float(v) for v in self.length_scales))),
            flesh={b: tuple(float(v) for v in s) for b, s in zip(self.body_names, self.flesh_scales)},
        )


def write_ground_truth(root: Path, gt: GroundTruth) -> None:
    write_npz(root / GT_FILE, schema_version=np.array(GT_SCHEMA_VERSION), qpos=gt.qpos,
              joints_world=gt.joints_world, joints_cam=gt.joints_cam, joints_2d=gt.joints_2d,
              visible=gt.visible.astype(bool), stature=np.array(gt.stature, float),
              length_scales=gt.length_scales, flesh_scales=gt.flesh_scales, dof_names=np.array(gt.dof_names),
              joint_names=np.array(gt.joint_names), body_names=np.array(gt.body_names),
              group_names=np.array(gt.group_names))


def subject_ground_truth(props: Proportions, body_names: tuple[str, ...]) -> dict:
    """The GroundTruth fields describing the subject `props` (stature and scale arrays, names)."""
    return {
        "stature": float(props.stature),
        "length_scales": np.array([props.length_scale(g) for g in SEGMENT_GROUPS], float),
        "flesh_scales": np.array([props.flesh_scale(b) for b in body_names], float).reshape(len(body_names), 3),
        "body_names": tuple(body_names), "group_names": SEGMENT_GROUPS,
    }


def load_ground_truth(seq_dir: str | Path) -> GroundTruth:
    """Read and check gt.npz of the sequence folder `seq_dir` (InputError on any problem)."""
    path = Path(seq_dir) / GT_FILE
    if not path.is_file():
        raise InputError(path, "file", "must exist (written by `simbench generate`)")
    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise InputError(path, "file", "an NPZ archive of named arrays (written by `simbench generate`), "
                                           "got a single .npy array")
        with z:
            data = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        if isinstance(exc, InputError):
            raise
        msg = " ".join(str(exc).split())
        raise InputError(path, "file", f"a readable NPZ without pickled objects ({msg})") from None
    version = data.get("schema_version")
    if version is None or version.shape != () or int(version) != GT_SCHEMA_VERSION:
        raise InputError(path, "schema_version", f"{GT_SCHEMA_VERSION}, got {version!r}")
    need = ("qpos", "joints_world", "joints_cam", "joints_2d", "visible", "stature", "length_scales",
            "flesh_scales", "dof_names", "joint_names", "body_names", "group_names")
    for k in need:
        if k not in data:
            raise InputError(path, k, "required array is missing")
    T, nq = data["qpos"].shape if data["qpos"].ndim == 2 else (None, None)
    if T is None:
        raise InputError(path, "qpos", f"shape (T, nq), got {data['qpos'].shape}")
    J, B, G = len(data["joint_names"]), len(data["body_names"]), len(data["group_names"])
    shapes = {"joints_world": (T, J, 3), "joints_cam": (T, J, 3), "joints_2d": (T, J, 2), "visible": (T, J),
              "stature": (), "length_scales": (G,), "flesh_scales": (B, 3), "dof_names": (nq,)}
    for k, shape in shapes.items():
        if data[k].shape != shape:
            raise InputError(path, k, f"shape {shape}, got {data[k].shape}")
    if data["visible"].dtype != bool:
        raise InputError(path, "visible", f"a bool array, got {data['visible'].dtype}")
    for k in ("qpos", "joints_world", "joints_cam", "joints_2d", "stature", "length_scales", "flesh_scales"):
        a = data[k]
        if a.dtype.kind not in ("f" if k.startswith("joints") else "fiu"):
            raise InputError(path, k, f"a float array (metres, radians, pixels), got dtype {a.dtype}")
        bad = ~np.isfinite(a)
        if bad.any():
            where = f" at frame {int(np.argwhere(bad)[0][0])}" if a.ndim >= 2 else ""
            raise InputError(path, k, f"finite numbers; it holds NaN or infinity{where}")
    return GroundTruth(
        qpos=data["qpos"].astype(float), joints_world=data["joints_world"].astype(float),
        joints_cam=data["joints_cam"].astype(float), joints_2d=data["joints_2d"].astype(float),
        visible=data["visible"], stature=float(data["stature"]), length_scales=data["length_scales"].astype(float),
        flesh_scales=data["flesh_scales"].astype(float), dof_names=tuple(str(s) for s in data["dof_names"]),
        joint_names=tuple(str(s) for s in data["joint_names"]), body_names=tuple(str(s) for s in data["body_names"]),
        group_names=tuple(str(s) for s in data["group_names"]),
    )


def meta_json(*, scene: str, seed: int, fps: float, num_frames: int, image_size: tuple[int, int], K: np.ndarray,
              T_cam_world: np.ndarray, body_model: str, joint_names, dof_names, limbs, renderer: dict,
              version: str) -> dict:
    """meta.json's object: exactly the keys tracker.sequence_input reads."""
    return {
        "schema_version": SCHEMA_VERSION, "scene": scene, "seed": int(seed), "fps": float(fps),
        "num_frames": int(num_frames), "image_size": [int(image_size[0]), int(image_size[1])],
        "K": np.asarray(K, float).tolist(), "T_cam_world": np.asarray(T_cam_world, float).tolist(),
        "body_model": body_model, "joint_names": list(joint_names), "dof_names": list(dof_names),
        "limbs": [list(l) for l in limbs], "renderer": dict(renderer), "simbench_version": version,
    }


def init_json(*, body_model: str, joint_names, joints_2d: np.ndarray, click_noise_px: float) -> dict:
    """init.json's object: the user's first-frame clicks, joints_2d (J, 2) pixels."""
    return {
        "schema_version": SCHEMA_VERSION, "body_model": body_model, "frame": 0,
        "joint_names": list(joint_names), "joints_2d": np.asarray(joints_2d, float).tolist(),
        "click_noise_px": float(click_noise_px),
    }


def _imwrite(path: Path, img: np.ndarray, params: tuple[int, ...]) -> None:
    if not cv2.imwrite(str(path), img, params):
        raise OSError(f"could not write {path}")


def _write_rgb(path: Path, rgb: np.ndarray, postprocess: Callable[[np.ndarray], np.ndarray] | None) -> None:
    if postprocess is not None:
        rgb = postprocess(rgb)
    _imwrite(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), _PNG_FRAME)


class SequenceWriter:
    """Writes a sequence folder's per-frame images in background threads (cv2 releases the GIL).

    Use as a context manager; leaving it waits for every write and re-raises the first failure.
    At most `max_pending` image writes are queued, so memory stays bounded when encoding lags rendering.
    """

    def __init__(self, root: Path, *, masks: bool = False, depth: bool = False, parts: bool = False,
                 workers: int = 2, max_pending: int = 12):
        self.root = Path(root)
        self.want = {MASKS_DIR: masks, DEPTH_DIR: depth, PARTS_DIR: parts}
        for d in [FRAMES_DIR] + [k for k, v in self.want.items() if v]:
            (self.root / d).mkdir(parents=True, exist_ok=True)
        self.pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="png")
        self.pending: list[Future] = []
        self.max_pending = max_pending

    def __enter__(self) -> "SequenceWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._drain(0)
        finally:
            self.pool.shutdown(wait=True, cancel_futures=exc_type is not None)

    def _drain(self, keep: int) -> None:
        while len(self.pending) > keep:
            self.pending.pop(0).result()

    def write_frame(self, t: int, rgb: np.ndarray, *, depth: np.ndarray | None = None,
                    parts: np.ndarray | None = None,
                    postprocess: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        """Queue frame t: rgb (H, W, 3) uint8; depth (H, W) metres; parts (H, W) body index or -1.

        `postprocess` (rgb -> rgb, e.g. pixel noise) runs in the writer thread, off the render loop.
        `parts` is needed when masks or parts are written, `depth` when depth is.
        """
        if (self.want[MASKS_DIR] or self.want[PARTS_DIR]) and parts is None:
            raise ValueError("write_frame: this writer writes masks/parts, so it needs `parts`")
        if self.want[DEPTH_DIR] and depth is None:
            raise ValueError("write_frame: this writer writes depth, so it needs `depth`")
        name = frame_name(t)
        self._drain(self.max_pending)
        self.pending.append(self.pool.submit(_write_rgb, self.root / FRAMES_DIR / name, rgb, postprocess))
        jobs = []
        if self.want[MASKS_DIR]:
            jobs.append((self.root / MASKS_DIR / name, np.where(parts >= 0, 255, 0).astype(np.uint8)))
        if self.want[PARTS_DIR]:
            jobs.append((self.root / PARTS_DIR / name, (parts + 1).astype(np.uint8)))
        if self.want[DEPTH_DIR]:
            mm = np.clip(np.rint(np.asarray(depth, float) * 1000.0), 0, 65535).astype(np.uint16)
            jobs.append((self.root / DEPTH_DIR / name, mm))
        self.pending.extend(self.pool.submit(_imwrite, p, img, _PNG_MAP) for p, img in jobs)

    def write_meta(self, meta: dict) -> None:
        write_json(self.root / META_FILE, meta)

    def write_init(self, init: dict) -> None:
        write_json(self.root / INIT_FILE, init)

    def write_ground_truth(self, gt: GroundTruth) -> None:
        write_ground_truth(self.root, gt)
