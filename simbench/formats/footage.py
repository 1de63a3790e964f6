"""A user's own footage as a sequence folder that `simbench track` accepts (`simbench import`).

Frames come from a video file (OpenCV) or a folder of JPG/PNG images (sorted by name); each is
written to frames/ as an 8-bit RGB PNG. meta.json gets the camera: K from a vertical field of view
(default DEFAULT_FOVY_DEG, principal point at the centre) or from fx, fy, cx, cy; T_cam_world a
camera at `camera_height_m` (default DEFAULT_CAMERA_HEIGHT_M) above the world origin, looking along
world +x, level unless `pitch_deg` tilts it down (the world is MuJoCo's, z up: the tracker's floor
and upright priors need the camera's height and tilt; its position along the floor does not matter).
init.json gets the first frame's 2D joints from a keypoint file (simbench.formats.keypoint_formats):

- COCO keypoints JSON (what mmpose and Detectron2 write): either a results list
  [{"image_id", "keypoints": [x, y, v] * 17, "score"}, ...] or a dataset document with "images" and
  "annotations"; the first frame is the lowest image_id, and of its people the one with the most
  observed keypoints (then the highest score). A keypoint is observed when v > min_confidence.
- OpenPose JSON ({"people": [{"pose_keypoints_2d": [x, y, c] * 25 or 18}]}, BODY_25 or COCO-18 by
  count): one file per frame, so the first frame's file (or a folder of them: the first by name).
- CSV of clicks: a header `joint,x,y`, one row per clicked joint by the model's joint names; a joint
  with no row (or empty x, y) is unobserved.

Joints the file lacks are written as [null, null] (unobserved): the tracker's click term skips them.
Everything is written inside simbench.atomic.staging_dir: an import that fails leaves no folder.
"""

from __future__ import annotations

import csv
import importlib.metadata
import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from simbench.atomic import staging_dir
from simbench.formats.footage_defaults import (DEFAULT_BODY_MODEL, DEFAULT_CAMERA_HEIGHT_M, DEFAULT_FOVY_DEG, DEFAULT_FPS,
                                       KEYPOINT_FORMATS)
from simbench.formats.keypoint_formats import COCO17, OPENPOSE, KeypointFormat
from simbench.sequence import SequenceWriter, init_json, meta_json
from tracker.camera import intrinsics_from_fovy
from tracker.errors import InputError
from tracker.sequence_input import MIN_FRAMES
from tracker.skeleton import SKELETONS

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


@dataclass(frozen=True)
class CameraSettings:
    """How meta.json's camera is made: K from `fovy_deg` unless `K` = (fx, fy, cx, cy) is given."""

    fovy_deg: float = DEFAULT_FOVY_DEG
    K: tuple[float, float, float, float] | None = None
    height_m: float = DEFAULT_CAMERA_HEIGHT_M
    pitch_deg: float = 0.0

    def intrinsics(self, image_size: tuple[int, int]) -> np.ndarray:
        if self.K is None:
            return intrinsics_from_fovy(math.radians(self.fovy_deg), image_size)
        fx, fy, cx, cy = self.K
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def T_cam_world(self) -> np.ndarray:
        """A camera at (0, 0, height) looking along world +x, tilted down by pitch (OpenCV frame)."""
        p = math.radians(self.pitch_deg)
        forward = np.array([math.cos(p), 0.0, -math.sin(p)])
        down = np.array([-math.sin(p), 0.0, -math.cos(p)])
        right = np.cross(down, forward)
        R = np.stack([right, down, forward])   # rows: the camera's x, y, z axes in the world
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = -R @ np.array([0.0, 0.0, self.height_m])
        return T


# --- frames --------------------------------------------------------------------------------------

def _image_files(folder: Path) -> list[Path]:
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError(folder, "frames", f"a folder of images ({', '.join(IMAGE_SUFFIXES)})")
    return files


def _read_image(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)  # grey, RGBA and 16-bit become 8-bit 3-channel BGR
    if img is None:
        raise InputError(path, "frame", "a readable JPG or PNG image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def iter_frames(source: Path, max_frames: int | None):
    """(the video's fps or None, generator of (H, W, 3) uint8 RGB frames)."""
    if source.is_dir():
        files = _image_files(source)[:max_frames]
        return None, (_read_image(p) for p in files)
    if not source.is_file():
        raise InputError(source, "source", "an existing video file or a folder of JPG/PNG images")
    cap = cv2.VideoCapture(str(source))
    if not cap.isOpened():
        raise InputError(source, "source", "a video file OpenCV can open (or a folder of JPG/PNG images)")
    fps = cap.get(cv2.CAP_PROP_FPS)

    def frames():
        try:
            n = 0
            while max_frames is None or n < max_frames:
                ok, bgr = cap.read()
                if not ok:
                    break
                n += 1
                yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        finally:
            cap.release()
    return (fps if fps and math.isfinite(fps) and fps > 0 else None), frames()


# --- keypoints -----------------------------------------------------------------------------------

def _load_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(path, "file", "an existing keypoint file") from None
    except (UnicodeDecodeError, IsADirectoryError):
        raise InputError(path, "file", "a UTF-8 JSON file") from None
    except json.JSONDecodeError as exc:
        raise InputError(path, f"line {exc.lineno}", f"valid JSON ({exc.msg})") from None


def _triples(values, path: Path, field: str, count: int, min_confidence: float) -> tuple[np.ndarray, np.ndarray]:
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (3 * count,):
        raise InputError(path, field, f"{3 * count} numbers (x, y, confidence for {count} keypoints)")
    arr = arr.reshape(count, 3)
    observed = np.isfinite(arr).all(axis=1) & (arr[:, 2] > min_confidence)
    return arr[:, :2], observed


def _coco_first_person(path: Path, min_confidence: float) -> tuple[np.ndarray, np.ndarray]:
    doc = _load_json(path)
    anns = doc.get("annotations") if isinstance(doc, dict) else doc
    if not (isinstance(anns, list) and anns and all(isinstance(a, dict) for a in anns)):
        raise InputError(path, "annotations", "a COCO keypoints file: a non-empty list of annotations "
                                              "(or a document with one under 'annotations')")
    ids = [a.get("image_id") for a in anns]
    if any(isinstance(i, bool) or not isinstance(i, (int, str)) for i in ids):
        raise InputError(path, "image_id", "an image id on every annotation")
    first = min(ids, key=lambda i: (isinstance(i, str), i))
    best = None
    for k, ann in enumerate(anns):
        if ann.get("image_id") != first:
            continue
        kp, obs = _triples(ann.get("keypoints"), path, f"annotations[{k}].keypoints", len(COCO17.names),
                           min_confidence)
        score = ann.get("score", 0.0)
        rank = (int(obs.sum()), float(score) if isinstance(score, (int, float)) else 0.0)
        if best is None or rank > best[0]:
            best = (rank, kp, obs)
    return best[1], best[2]


def _openpose_first_person(path: Path, min_confidence: float) -> tuple[KeypointFormat, np.ndarray, np.ndarray]:
    if path.is_dir():
        files = sorted(path.glob("*.json"))
        if not files:
            raise InputError(path, "keypoints", "an OpenPose JSON file or a folder of them")
        path = files[0]
    doc = _load_json(path)
    people = doc.get("people") if isinstance(doc, dict) else None
    if not (isinstance(people, list) and people and all(isinstance(p, dict) for p in people)):
        raise InputError(path, "people", "an OpenPose JSON file with at least one person")
    best = None
    for k, person in enumerate(people):
        values = person.get("pose_keypoints_2d")
        count = len(values) // 3 if isinstance(values, list) else 0
        if count not in OPENPOSE:
            raise InputError(path, f"people[{k}].pose_keypoints_2d",
                             f"x, y, c triples of {' or '.join(str(n) for n in OPENPOSE)} keypoints (BODY_25 or COCO-18)")
        fmt = OPENPOSE[count]
        kp, obs = _triples(values, path, f"people[{k}].pose_keypoints_2d", count, min_confidence)
        if best is None or obs.sum() > best[2].sum():
            best = (fmt, kp, obs)
    return best


def _csv_clicks(path: Path, joint_names: tuple[str, ...]) -> np.ndarray:
    out = np.full((len(joint_names), 2), np.nan)
    try:
        rows = list(csv.DictReader(path.read_text(encoding="utf-8").splitlines()))
    except FileNotFoundError:
        raise InputError(path, "file", "an existing CSV file of clicks") from None
    except UnicodeDecodeError:
        raise InputError(path, "file", "UTF-8 text") from None
    if not rows or not {"joint", "x", "y"} <= set(rows[0]):
        raise InputError(path, "header", "a header row joint,x,y and one row per clicked joint")
    for line, row in enumerate(rows, start=2):
        name = (row.get("joint") or "").strip()
        if name not in joint_names:
            raise InputError(path, f"line {line}", f"a joint of the model ({', '.join(joint_names)}), got {name!r}")
        x, y = ((row.get(k) or "").strip() for k in ("x", "y"))
        if not x and not y:
            continue                      # listed but not clicked: unobserved
        try:
            xy = float(x), float(y)
        except ValueError:
            raise InputError(path, f"line {line}", f"numbers x, y in pixels, got {x!r}, {y!r}") from None
        if not all(math.isfinite(v) for v in xy):
            raise InputError(path, f"line {line}", "finite x, y in pixels")
        out[joint_names.index(name)] = xy
    return out


def read_keypoints(path: str | Path, fmt: str, joint_names: tuple[str, ...],
                   min_confidence: float = 0.0) -> np.ndarray:
    """The first frame's (J, 2) pixel positions of `joint_names` from a keypoint file of format
    `fmt` (one of KEYPOINT_FORMATS); NaN rows for joints the file does not observe."""
    path = Path(path)
    if fmt == "coco":
        kp, obs = _coco_first_person(path, min_confidence)
        return COCO17.model_joints(kp, obs, joint_names)
    if fmt == "openpose":
        layout, kp, obs = _openpose_first_person(path, min_confidence)
        return layout.model_joints(kp, obs, joint_names)
    if fmt == "csv":
        return _csv_clicks(path, joint_names)
    raise InputError(fmt, "--keypoints-format", f"one of {', '.join(KEYPOINT_FORMATS)}")


def guess_format(path: str | Path) -> str:
    """The keypoint format of `path` from its name and, for JSON, its top level."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return "csv"
    if path.is_dir():
        return "openpose"
    doc = _load_json(path)
    return "openpose" if isinstance(doc, dict) and "people" in doc else "coco"


# --- the sequence folder -------------------------------------------------------------------------

def import_footage(source: str | Path, keypoints: str | Path, out: str | Path, *, fmt: str | None = None,
                   body_model: str = DEFAULT_BODY_MODEL, camera: CameraSettings = CameraSettings(),
                   fps: float | None = None, max_frames: int | None = None, min_confidence: float = 0.0,
                   click_noise_px: float | None = None, force: bool = False) -> Path:
    """Write the sequence folder `out` from footage `source` and the first frame's `keypoints`."""
    source, out = Path(source), Path(out)
    if body_model not in SKELETONS:
        raise InputError(body_model, "--model", f"one of {', '.join(SKELETONS)}")
    spec = SKELETONS[body_model]
    fmt = fmt or guess_format(keypoints)
    joints_2d = read_keypoints(keypoints, fmt, spec.joint_names, min_confidence)
    observed = np.isfinite(joints_2d).all(axis=1)
    if "pelvis" in spec.joint_names and not observed[spec.joint_names.index("pelvis")]:
        raise InputError(keypoints, "pelvis", "the first frame's pelvis (COCO/OpenPose: both hips) observed: "
                                              "the tracker places the body on its viewing ray")
    if observed.sum() < 3:
        raise InputError(keypoints, "joints", f"at least 3 observed joints of {body_model}, got {int(observed.sum())}")
    video_fps, frames = iter_frames(source, max_frames)
    fps = fps or video_fps or DEFAULT_FPS
    with staging_dir(out, force=force) as tmp:
        size = None
        n = 0
        with SequenceWriter(tmp) as writer:
            for t, rgb in enumerate(frames):
                h, w = rgb.shape[:2]
                if size is None:
                    size = (w, h)
                elif size != (w, h):
                    raise InputError(source, f"frame {t}", f"every frame {size[0]}x{size[1]} like the first, got {w}x{h}")
                writer.write_frame(t, rgb)
                n = t + 1
            if n < MIN_FRAMES:
                raise InputError(source, "frames", f"at least {MIN_FRAMES} frames, got {n}")
            writer.write_meta(meta_json(
                scene=source.stem, seed=0, fps=fps, num_frames=n, image_size=size, K=camera.intrinsics(size),
                T_cam_world=camera.T_cam_world(), body_model=body_model, joint_names=spec.joint_names,
                dof_names=spec.dof_names, limbs=spec.limbs,
                renderer={"backend": "footage", "source": str(source), "keypoints": str(keypoints),
                          "keypoints_format": fmt},
                version=importlib.metadata.version("simbench")))
            writer.write_init(init_json(body_model=body_model, joint_names=spec.joint_names, joints_2d=joints_2d,
                                        click_noise_px=click_noise_px))
    return out
