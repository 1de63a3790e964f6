"""The writing half of the sequence-folder contract, and the ground-truth reader for evaluators.

`SequenceWriter` writes frames (and masks/, depth/, parts/, flow/ where a scene asks) through a small
thread pool, so PNG encoding overlaps rendering; meta.json, init.json and gt.npz go through
simbench.atomic. Their keys are those of docs/design.md ('Sequence folder'); tracker.sequence_input
reads meta.json and init.json back. gt.npz is for the evaluator only (the tracker never opens it);
`load_ground_truth` reads it with allow_pickle=False and checks every array's shape.

On-disk encodings: frames/ RGB PNG; masks/ 8-bit PNG, 255 = subject; depth/ 16-bit PNG of camera
z in millimetres (0 = nothing hit, saturating at 65.535 m); parts/ 8-bit PNG of body index + 1
(0 = not the subject), body order = gt.npz's body_names; flow/ the true forward image motion
(simbench.generation.gt_flow): flow/000001.npz ... (frames 1 to T-1, none for frame 0), read with
`load_flow(seq_dir, t)`, which returns (H, W, 2) float32 pixels on frame t-1's pixel grid, pixel
(x, y) of frame t-1 being at (x, y) + flow[y, x] in frame t (subject pixels move with their body
part, the static background by 0; NaN only where a point would end behind the camera). Each file
is a deflate-compressed NPZ of `schema_version` (FLOW_SCHEMA_VERSION), `image_size` [W, H],
`origin` [x0, y0] and `flow` (h, w, 2) float32: the field on the smallest box holding every
nonzero vector, its top-left pixel at `origin`, the field being 0 outside it (a 640x480 field is
mostly the static background; the box halves the writer's compression time).
"""

from __future__ import annotations

import io
import math
import zipfile
import zlib
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from simbench.atomic import write_json, write_npz
from tracker.errors import InputError
from tracker.sequence_input import FRAMES_DIR, GT_FILE, INIT_FILE, META_FILE, SCHEMA_VERSION, frame_name, read_meta
from tracker.skeleton import SEGMENT_GROUPS, Proportions

GT_SCHEMA_VERSION = 1
FLOW_SCHEMA_VERSION = 1
MASKS_DIR, DEPTH_DIR, PARTS_DIR, FLOW_DIR = "masks", "depth", "parts", "flow"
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


def read_npz(path: Path, what: str) -> dict[str, np.ndarray]:
    """Every array of the NPZ file `path`, read eagerly so that a truncated or corrupt member fails
    here: InputError (naming `what` wrote it) for a missing file, a single .npy, pickled objects or
    damage."""
    if not path.is_file():
        raise InputError(path, "file", f"must exist ({what})")
    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise InputError(path, "file", f"an NPZ archive of named arrays ({what}), got a single .npy array")
        with z:
            return {k: z[k] for k in z.files}
    # zipfile raises RuntimeError for a member flagged encrypted, NotImplementedError for an unknown
    # compression method: both only a damaged archive gives.
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, KeyError, RuntimeError,
            NotImplementedError) as exc:
        if isinstance(exc, InputError):
            raise
        msg = " ".join(str(exc).split())
        raise InputError(path, "file", f"a complete NPZ archive without pickled objects ({what}); "
                         f"it is truncated or corrupt: {msg}") from None


def check_schema_version(path: Path, data: dict[str, np.ndarray], want: int) -> None:
    """InputError unless data['schema_version'] is the integer scalar `want`."""
    v = data.get("schema_version")
    if v is None or v.shape != () or v.dtype.kind not in "iu" or int(v) != want:  # int() of 'x' or 1+0j raises
        raise InputError(path, "schema_version", f"{want}, got {None if v is None else v}")


def load_ground_truth(seq_dir: str | Path) -> GroundTruth:
    """Read and check gt.npz of the sequence folder `seq_dir` (InputError on any problem)."""
    path = Path(seq_dir) / GT_FILE
    data = read_npz(path, "written by `simbench generate`")
    check_schema_version(path, data, GT_SCHEMA_VERSION)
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


def load_parts(seq_dir: str | Path, t: int) -> np.ndarray:
    """The part map of frame t of the sequence folder `seq_dir`: (H, W) uint8, 0 = not the subject,
    b + 1 = body b (gt.npz's body_names order). InputError when it is missing (the scene did not ask
    for [outputs] parts or flow) or unreadable."""
    path = Path(seq_dir) / PARTS_DIR / frame_name(int(t))
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path.is_file() else None
    if img is None or img.ndim != 2 or img.dtype != np.uint8:
        raise InputError(path, "file", "an 8-bit single-channel PNG written by `simbench generate` (the scene's "
                         "[outputs] parts or flow on)")
    return img


def flow_name(t: int) -> str:
    """File name inside flow/ of the flow from frame t-1 to frame t (t >= 1)."""
    return f"{t:06d}.npz"


def load_flow(seq_dir: str | Path, t: int) -> np.ndarray:
    """The true forward flow from frame t-1 to frame t of the sequence folder `seq_dir`.

    Returns (H, W, 2) float32 pixels on frame t-1's grid (see the module docstring). InputError
    when t is not a frame 1..T-1 of meta.json, the file is missing (the scene did not ask for
    [outputs] flow) or unreadable, or its schema, sizes or dtype are wrong.
    """
    root = Path(seq_dir)
    meta = read_meta(root)
    T, size = meta.get("num_frames"), meta.get("image_size")
    if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or not (isinstance(T, int) and 1 <= t < T):
        raise InputError(root / FLOW_DIR, "t", f"a frame 1..{T - 1 if isinstance(T, int) else 'T-1'} "
                         f"(the flow of frame t is from t-1 to t; frame 0 has none), got {t!r}")
    path = root / FLOW_DIR / flow_name(int(t))
    data = read_npz(path, "written by `simbench generate` when the scene's [outputs] flow is on")
    check_schema_version(path, data, FLOW_SCHEMA_VERSION)
    for k in ("image_size", "origin", "flow"):
        if k not in data:
            raise InputError(path, k, "required array is missing")
    stored, origin, crop = data["image_size"], data["origin"], data["flow"]
    if stored.shape != (2,) or list(stored) != list(size):
        raise InputError(path, "image_size", f"meta.json's image_size {size}, got {stored.tolist()}")
    w, h = int(size[0]), int(size[1])
    if crop.dtype != np.float32 or crop.ndim != 3 or crop.shape[2] != 2:
        raise InputError(path, "flow", f"a float32 array of shape (h, w, 2), got {crop.dtype} {crop.shape}")
    if (origin.shape != (2,) or not np.issubdtype(origin.dtype, np.integer) or origin.min() < 0
            or origin[0] + crop.shape[1] > w or origin[1] + crop.shape[0] > h):
        raise InputError(path, "origin", f"an integer [x0, y0] placing `flow` {crop.shape[:2]} inside the "
                         f"{w}x{h} image, got {origin.tolist()}")
    flow = np.zeros((h, w, 2), np.float32)
    x0, y0 = int(origin[0]), int(origin[1])
    flow[y0:y0 + crop.shape[0], x0:x0 + crop.shape[1]] = crop
    return flow


def _write_flow(path: Path, flow: np.ndarray | Callable[[], np.ndarray]) -> None:
    """Write one flow/ file (see the module docstring): the box of the nonzero vectors, deflate level 1."""
    if callable(flow):
        flow = flow()
    flow = np.asarray(flow, dtype=np.float32)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"flow must have shape (H, W, 2), got {flow.shape}")
    h, w = flow.shape[:2]
    # A pixel's two float32 components as one 8-byte word: nonzero unless both are +0 (NaN is kept).
    moving = np.ascontiguousarray(flow).view(np.uint64)[..., 0] != 0
    rows, cols = np.flatnonzero(moving.any(axis=1)), np.flatnonzero(moving.any(axis=0))
    if rows.size:
        y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    else:
        y0 = y1 = x0 = x1 = 0
    arrays = {"schema_version": np.array(FLOW_SCHEMA_VERSION), "image_size": np.array([w, h], np.int64),
              "origin": np.array([x0, y0], np.int64), "flow": np.ascontiguousarray(flow[y0:y1, x0:x1])}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for key, arr in arrays.items():
            with zf.open(f"{key}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, arr, allow_pickle=False)
    path.write_bytes(buf.getvalue())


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


def init_json(*, body_model: str, joint_names, joints_2d: np.ndarray, click_noise_px: float | None) -> dict:
    """init.json's object: the user's first-frame clicks, joints_2d (J, 2) pixels; a NaN row (a joint
    not clicked) is written [null, null], unobserved; click_noise_px None: not stated (key left out)."""
    rows = [[float(x), float(y)] if math.isfinite(x) and math.isfinite(y) else [None, None]
            for x, y in np.asarray(joints_2d, float)]
    doc = {"schema_version": SCHEMA_VERSION, "body_model": body_model, "frame": 0,
           "joint_names": list(joint_names), "joints_2d": rows}
    if click_noise_px is not None:
        doc["click_noise_px"] = float(click_noise_px)
    return doc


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
                 flow: bool = False, workers: int = 2, max_pending: int = 12):
        self.root = Path(root)
        self.want = {MASKS_DIR: masks, DEPTH_DIR: depth, PARTS_DIR: parts, FLOW_DIR: flow}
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

    def write_flow(self, t: int, flow: np.ndarray | Callable[[], np.ndarray]) -> None:
        """Queue flow/ file t (the flow from frame t-1 to t, t >= 1): an (H, W, 2) array of pixels,
        or a function returning it, which then runs in a writer thread (off the render loop)."""
        if not self.want[FLOW_DIR]:
            raise ValueError("write_flow: this writer was not asked to write flow")
        if t < 1:
            raise ValueError(f"write_flow: the flow of frame t is from t-1 to t, so t >= 1 (got {t})")
        self._drain(self.max_pending)
        self.pending.append(self.pool.submit(_write_flow, self.root / FLOW_DIR / flow_name(t), flow))

    def write_meta(self, meta: dict) -> None:
        write_json(self.root / META_FILE, meta)

    def write_init(self, init: dict) -> None:
        write_json(self.root / INIT_FILE, init)

    def write_ground_truth(self, gt: GroundTruth) -> None:
        write_ground_truth(self.root, gt)
