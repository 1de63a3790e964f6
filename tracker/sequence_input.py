"""What the tracker may read of a sequence folder: frames, meta.json's camera and init.json.

This module is the reading half of the sequence-folder contract (DESIGN.md); simbench's writer
produces exactly these keys. It never opens gt.npz: the tracker sees what a user with their own
footage would have. Every problem is reported as an InputError naming the file and the field.

meta.json: schema_version, scene, seed, fps, num_frames, image_size [W, H], K (3x3),
T_cam_world (4x4), body_model, joint_names (J), dof_names, limbs ([[parent, child], ...]),
renderer {backend, gl_vendor, gl_renderer}, simbench_version.
init.json: schema_version, body_model, frame (0), joint_names (J), joints_2d (J x 2 pixels),
click_noise_px.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from tracker.camera import Camera, validate_camera
from tracker.errors import InputError
from tracker.skeleton import SKELETONS

SCHEMA_VERSION = 1
META_FILE, INIT_FILE, FRAMES_DIR, GT_FILE = "meta.json", "init.json", "frames", "gt.npz"


def frame_name(t: int) -> str:
    """File name of frame t inside frames/."""
    return f"{t:06d}.png"


@dataclass(frozen=True)
class InitClicks:
    """The user's initialization: 2D joint positions in frame 0. joints_2d: (J, 2) pixels.
    click_noise_px: the stated standard deviation of the clicks (pixels), None when not stated."""

    body_model: str
    joint_names: tuple[str, ...]
    joints_2d: np.ndarray
    click_noise_px: float | None = None


@dataclass(frozen=True)
class SequenceInput:
    """A sequence as the tracker sees it. Frames are read lazily with `frame(t)` -> (H, W, 3) uint8 RGB."""

    root: Path
    camera: Camera
    fps: float
    num_frames: int
    body_model: str
    joint_names: tuple[str, ...]
    limbs: tuple[tuple[str, str], ...]
    init: InitClicks

    def frame(self, t: int) -> np.ndarray:
        path = self.root / FRAMES_DIR / frame_name(t)
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise InputError(path, "frame", "a readable PNG image")
        if img.ndim == 3 and img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)  # a tenth of the time of a reversed-view copy
        return validate_frame(img, self.camera.image_size, path)


def validate_frame(img: np.ndarray, image_size: tuple[int, int], source: str | Path) -> np.ndarray:
    """`img` as (H, W, 3) uint8 RGB, or an InputError naming what is wrong."""
    w, h = image_size
    if img.dtype != np.uint8:
        raise InputError(source, "dtype", f"8-bit images (uint8), got {img.dtype}")
    if img.ndim != 3 or img.shape[2] != 3:
        raise InputError(source, "channels", f"RGB images of shape (H, W, 3), got {img.shape}")
    if img.shape[:2] != (h, w):
        raise InputError(source, "image_size", f"{w}x{h} as in meta.json, got {img.shape[1]}x{img.shape[0]}")
    return np.ascontiguousarray(img)


def _read_json(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except FileNotFoundError:
        raise InputError(path, "file", "must exist") from None
    except json.JSONDecodeError as exc:
        raise InputError(path, f"line {exc.lineno}", f"valid JSON ({exc.msg})") from None
    if not isinstance(data, dict):
        raise InputError(path, "top level", "a JSON object")
    if data.get("schema_version") != SCHEMA_VERSION:
        raise InputError(path, "schema_version", f"{SCHEMA_VERSION}, got {data.get('schema_version')!r}")
    return data


def _get(data: dict, path: Path, key: str):
    if key not in data:
        raise InputError(path, key, "required key is missing")
    return data[key]


def _array(data: dict, path: Path, key: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(_get(data, path, key), dtype=float)
    except (TypeError, ValueError):
        raise InputError(path, key, f"numbers of shape {shape}") from None
    if arr.shape != shape:
        raise InputError(path, key, f"shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(path, key, "finite numbers (no NaN or inf)")
    return arr


def read_camera(meta: dict, path: Path) -> Camera:
    size = _get(meta, path, "image_size")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
        raise InputError(path, "image_size", "[W, H] with positive integers")
    K = _array(meta, path, "K", (3, 3))
    T = _array(meta, path, "T_cam_world", (4, 4))
    reason = validate_camera(K, T)
    if reason:
        raise InputError(path, "K/T_cam_world", reason)
    return Camera(K, T, (size[0], size[1]))


def read_init(root: Path, body_model: str, joint_names: tuple[str, ...]) -> InitClicks:
    path = root / INIT_FILE
    data = _read_json(path)
    model = _get(data, path, "body_model")
    if model != body_model:
        raise InputError(path, "body_model", f"{body_model!r} as in meta.json, got {model!r}")
    names = tuple(_get(data, path, "joint_names"))
    missing = [n for n in joint_names if n not in names]
    if missing:
        raise InputError(path, "joint_names", f"all joints of {body_model}; missing {', '.join(missing)}")
    j2d = _array(data, path, "joints_2d", (len(names), 2))
    order = [names.index(n) for n in joint_names]
    noise = data.get("click_noise_px")
    if noise is not None and (isinstance(noise, bool) or not isinstance(noise, (int, float)) or not 0 <= noise < 1e3):
        raise InputError(path, "click_noise_px", f"a non-negative number of pixels, got {noise!r}")
    return InitClicks(body_model, joint_names, j2d[order], None if noise is None else float(noise))


def read_meta(root: str | Path) -> dict:
    """meta.json of the sequence folder `root` as a dict (schema-checked; InputError if unreadable)."""
    return _read_json(Path(root) / META_FILE)


def load_sequence_input(root: str | Path) -> SequenceInput:
    """Read and validate what the tracker may see of the sequence folder `root`."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "sequence folder", "an existing directory made by `simbench generate`")
    path = root / META_FILE
    meta = read_meta(root)
    camera = read_camera(meta, path)
    body_model = _get(meta, path, "body_model")
    if body_model not in SKELETONS:
        raise InputError(path, "body_model", f"one of {', '.join(SKELETONS)}, got {body_model!r}")
    joint_names = tuple(_get(meta, path, "joint_names"))
    if joint_names != SKELETONS[body_model].joint_names:
        raise InputError(path, "joint_names", f"the joints of {body_model} in their order")
    fps = float(_get(meta, path, "fps"))
    if not fps > 0:
        raise InputError(path, "fps", "a positive number")
    n = _get(meta, path, "num_frames")
    if not (isinstance(n, int) and n > 0):
        raise InputError(path, "num_frames", "a positive integer")
    if not (root / FRAMES_DIR / frame_name(n - 1)).exists():
        raise InputError(root / FRAMES_DIR, "frames", f"{n} PNG files 000000.png ... {frame_name(n - 1)}")
    limbs = tuple(tuple(l) for l in _get(meta, path, "limbs"))
    init = read_init(root, body_model, joint_names)
    return SequenceInput(root, camera, fps, n, body_model, joint_names, limbs, init)
