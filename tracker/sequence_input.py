"""What the tracker may read of a sequence folder: frames, meta.json's camera and init.json.

This module is the reading half of the sequence-folder contract (docs/design.md, 'Sequence folder',
lists the keys of meta.json and init.json); simbench's writer produces exactly those keys. It never
opens gt.npz: the tracker sees what a user with their own footage would have. Every problem is
reported as an InputError naming the file and the field, and `load_sequence_input` finds them all
before the first frame is tracked: besides the JSON files, every frame's PNG header (signature,
8-bit RGB, meta.json's image size) and its end (IEND: not truncated) are checked up front.

init.json's joints_2d must observe the pelvis, where the model has one (REQUIRED_CLICKS), and at
least MIN_CLICKS joints; an unobserved joint ([null, null]) is skipped by the click term.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from tracker.camera import Camera, validate_camera
from tracker.errors import InputError
from tracker.skeleton import SKELETONS

SCHEMA_VERSION = 1
META_FILE, INIT_FILE, FRAMES_DIR, GT_FILE = "meta.json", "init.json", "frames", "gt.npz"
MIN_FRAMES = 2          # a track needs a frame to start from and one to follow
MAX_FPS = 10_000.0
# Clicks may lie off the image (a joint out of frame), but not more than this many image sizes out.
CLICK_MARGIN = 1.0
REQUIRED_CLICKS = ("pelvis",)   # where the model has it: the root is placed on its viewing ray
MIN_CLICKS = 3
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"
_PNG_COLOUR = {0: "grey", 2: "RGB", 3: "palette", 4: "grey + alpha", 6: "RGBA"}


def frame_name(t: int) -> str:
    """File name of frame t inside frames/."""
    return f"{t:06d}.png"


@dataclass(frozen=True)
class InitClicks:
    """The user's initialization: 2D joint positions in frame 0. joints_2d: (J, 2) pixels, NaN rows unobserved.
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


def check_png_header(path: Path, image_size: tuple[int, int]) -> None:
    """InputError unless `path` is a complete-looking 8-bit RGB PNG of `image_size` (W, H): reads
    only its first 33 and last 12 bytes (signature, IHDR, IEND)."""
    w, h = image_size
    try:
        with open(path, "rb") as f:
            head = f.read(33)
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 12))
            tail = f.read(12)
    except FileNotFoundError:
        raise InputError(path, "frame", "must exist (frames 000000.png ... as many as meta.json's num_frames)") from None
    except OSError as exc:
        raise InputError(path, "frame", f"a readable PNG file ({exc.strerror or exc})") from None
    if len(head) < 33 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise InputError(path, "frame", "a PNG image (it does not start with a PNG signature and header)")
    width, height, depth, colour = struct.unpack(">IIBB", head[16:26])
    if depth != 8:
        raise InputError(path, "dtype", f"8-bit images (uint8 PNG), got {depth}-bit")
    if colour != 2:
        raise InputError(path, "channels", f"RGB images (3 channels), got {_PNG_COLOUR.get(colour, colour)}")
    if (width, height) != (w, h):
        raise InputError(path, "image_size", f"{w}x{h} as in meta.json, got {width}x{height}")
    if tail != _PNG_IEND:
        raise InputError(path, "frame", "a complete PNG image (it is truncated: no IEND chunk at its end)")


def _read_json(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except FileNotFoundError:
        raise InputError(path, "file", "must exist") from None
    except IsADirectoryError:
        raise InputError(path, "file", "a JSON file, got a folder") from None
    except UnicodeDecodeError as exc:
        raise InputError(path, "file", f"UTF-8 encoded JSON (byte {exc.start} is not UTF-8)") from None
    except OSError as exc:
        raise InputError(path, "file", f"a readable JSON file ({exc.strerror or exc})") from None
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


def _names(data: dict, path: Path, key: str) -> tuple[str, ...]:
    names = _get(data, path, key)
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise InputError(path, key, f"a list of joint names (strings), got {type(names).__name__}")
    if len(set(names)) != len(names):
        raise InputError(path, key, "joint names without repeats")
    return tuple(names)


def _limbs(data: dict, path: Path, joint_names: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    limbs = _get(data, path, "limbs")
    if not (isinstance(limbs, list) and all(isinstance(l, list) and len(l) == 2
                                            and all(isinstance(n, str) for n in l) for l in limbs)):
        raise InputError(path, "limbs", "a list of [parent, child] pairs of joint names")
    for i, (a, b) in enumerate(limbs):
        for n in (a, b):
            if n not in joint_names:
                raise InputError(path, f"limbs[{i}]", f"names in joint_names; {n!r} is not a joint")
    return tuple((a, b) for a, b in limbs)


def _check_clicks(j2d: np.ndarray, names: tuple[str, ...], image_size: tuple[int, int], path: Path) -> None:
    w, h = image_size
    lo, hi = -CLICK_MARGIN * np.array([w, h]), (1 + CLICK_MARGIN) * np.array([w, h])
    out = np.flatnonzero(np.any((j2d < lo) | (j2d > hi), axis=1))
    if out.size:
        i = int(out[0])
        raise InputError(path, "joints_2d", f"pixel positions within {CLICK_MARGIN:g} image size of the {w}x{h} "
                                            f"image, got {names[i]} at ({j2d[i, 0]:.4g}, {j2d[i, 1]:.4g})")


def _clicks(data: dict, path: Path, names: tuple[str, ...]) -> np.ndarray:
    """joints_2d as (J, 2) pixels, NaN rows for the unobserved joints ([null, null] in the file)."""
    rows = _get(data, path, "joints_2d")
    if isinstance(rows, list) and len(rows) == len(names):
        rows = [[np.nan, np.nan] if r == [None, None] else r for r in rows]
    try:
        j2d = np.asarray(rows, dtype=float)
    except (TypeError, ValueError):
        raise InputError(path, "joints_2d", f"[x, y] pixels or [null, null] (unobserved) per joint, "
                                            f"shape ({len(names)}, 2)") from None
    if j2d.shape != (len(names), 2):
        raise InputError(path, "joints_2d", f"shape ({len(names)}, 2), got {j2d.shape}")
    observed = np.isfinite(j2d).all(axis=1)
    if not np.all(observed | np.isnan(j2d).all(axis=1)) or np.isinf(j2d).any():
        raise InputError(path, "joints_2d", "finite numbers, or [null, null] for an unobserved joint")
    for joint in REQUIRED_CLICKS:
        if joint in names and not observed[names.index(joint)]:
            raise InputError(path, "joints_2d", f"{joint} observed (the body is placed on its viewing ray)")
    if observed.sum() < MIN_CLICKS:
        raise InputError(path, "joints_2d", f"at least {MIN_CLICKS} observed joints, got {int(observed.sum())}")
    return j2d


def read_init(root: Path, body_model: str, joint_names: tuple[str, ...],
              image_size: tuple[int, int] | None = None) -> InitClicks:
    path = root / INIT_FILE
    data = _read_json(path)
    model = _get(data, path, "body_model")
    if model != body_model:
        raise InputError(path, "body_model", f"{body_model!r} as in meta.json, got {model!r}")
    names = _names(data, path, "joint_names")
    missing = [n for n in joint_names if n not in names]
    if missing:
        raise InputError(path, "joint_names", f"all joints of {body_model} ({', '.join(joint_names)}; "
                                              f"[null, null] in joints_2d for one not observed); "
                                              f"missing {', '.join(missing)}")
    j2d = _clicks(data, path, names)
    if image_size is not None:
        _check_clicks(j2d, names, image_size, path)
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
    if not isinstance(body_model, str) or body_model not in SKELETONS:
        raise InputError(path, "body_model", f"one of {', '.join(SKELETONS)}, got {body_model!r}")
    joint_names = _names(meta, path, "joint_names")
    if joint_names != SKELETONS[body_model].joint_names:
        raise InputError(path, "joint_names", f"the joints of {body_model} in their order")
    fps = _get(meta, path, "fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise InputError(path, "fps", f"a finite positive number of frames per second (at most {MAX_FPS:g}), "
                                      f"got {fps!r}")
    n = _get(meta, path, "num_frames")
    if isinstance(n, bool) or not (isinstance(n, int) and n >= MIN_FRAMES):
        raise InputError(path, "num_frames", f"an integer >= {MIN_FRAMES} (a track needs two frames), got {n!r}")
    limbs = _limbs(meta, path, joint_names)
    init = read_init(root, body_model, joint_names, camera.image_size)
    frames = root / FRAMES_DIR
    if not frames.is_dir():
        raise InputError(frames, "frames", f"a folder of {n} PNG files 000000.png ... {frame_name(n - 1)}")
    for t in range(n):  # every frame's header before the first is tracked
        check_png_header(frames / frame_name(t), camera.image_size)
    return SequenceInput(root, camera, float(fps), n, body_model, joint_names, limbs, init)
