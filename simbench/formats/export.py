"""Exports of a sequence's ground truth, or of a track, to formats other tools read (`simbench export`).

- `h36m17`: Human3.6M's 17 joints (H36M17 below) as NPZ: positions_3d_cam_mm (T, 17, 3) camera frame
  (OpenCV), positions_3d_world_mm (T, 17, 3) world frame (z up), positions_2d_px (T, 17, 2),
  joint_names, source ("gt" or the track's variant).
- `videopose3d`: the layout of VideoPose3D's data files, positions_3d by subject and action,
  positions_2d by subject, action and camera, as flat NPZ keys `positions_3d/<subject>/<action>`
  (T, 17, 3) metres, world frame, and `positions_2d/<subject>/<action>/0` (T, 17, 2) pixels, in H36M17
  order: VideoPose3D stores these as pickled dicts, which this project never writes;
  `{k.split('/')[1]: {k.split('/')[2]: f[k]} ...}` rebuilds them (the README has the lines).
- `coco`: COCO keypoints JSON (images, annotations, categories) of the 2D joints of every frame:
  v = 2 visible, 1 occluded (the ground truth's visibility; a track's joints are all 2), 0 for
  keypoints the model lacks (eyes, ears, nose), mapped by simbench.formats.keypoint_formats.COCO17.
- `bvh`: joint angles as BVH motion (simbench.formats.bvh).

The source is gt.npz unless a track is given (its best mode's joints_cam per frame).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simbench.atomic import write_bytes, write_npz
from simbench.formats.export_formats import FORMATS
from simbench.formats.keypoint_formats import COCO17
from tracker.camera import cam_to_world, project_cam
from tracker.errors import InputError
from tracker.sequence_input import FRAMES_DIR, frame_name, read_meta

EXPORT_SCHEMA_VERSION = 1

# Human3.6M's 17-joint order (VideoPose3D, mmpose) and each joint as a mean of the model's joints.
H36M17: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Hip", ("pelvis",)),
    ("RHip", ("r_hip",)), ("RKnee", ("r_knee",)), ("RFoot", ("r_ankle",)),
    ("LHip", ("l_hip",)), ("LKnee", ("l_knee",)), ("LFoot", ("l_ankle",)),
    ("Spine", ("spine",)),
    ("Thorax", ("neck",)),
    ("Neck/Nose", ("neck", "head_top")),
    ("Head", ("head_top",)),
    ("LShoulder", ("l_shoulder",)), ("LElbow", ("l_elbow",)), ("LWrist", ("l_wrist",)),
    ("RShoulder", ("r_shoulder",)), ("RElbow", ("r_elbow",)), ("RWrist", ("r_wrist",)),
)
H36M17_NAMES = tuple(n for n, _ in H36M17)
# COCO's keypoint skeleton (1-based indices into COCO17.names), as the COCO annotations publish it.
COCO_SKELETON = ((16, 14), (14, 12), (17, 15), (15, 13), (12, 13), (6, 12), (7, 13), (6, 7), (6, 8), (7, 9),
                 (8, 10), (9, 11), (2, 3), (1, 2), (1, 3), (2, 4), (3, 5), (4, 6), (5, 7))


@dataclass(frozen=True)
class Joints:
    """What an export writes. joints_cam (T, J, 3) metres camera frame; joints_2d (T, J, 2) pixels;
    visible (T, J) bool; T_cam_world (4, 4); source: "gt" or the track's variant."""

    joint_names: tuple[str, ...]
    joints_cam: np.ndarray
    joints_2d: np.ndarray
    visible: np.ndarray
    T_cam_world: np.ndarray
    image_size: tuple[int, int]
    fps: float
    source: str


def load_joints(seq_dir: str | Path, track: str | Path | None = None) -> Joints:
    """The ground truth of `seq_dir`, or the track `track` on it (needs no gt.npz)."""
    from simbench.evaluation.evaluation import load_track
    from simbench.sequence import load_ground_truth

    seq_dir = Path(seq_dir)
    meta = read_meta(seq_dir)
    K, T = np.asarray(meta["K"], float), np.asarray(meta["T_cam_world"], float)
    names = tuple(meta["joint_names"])
    if track is None:
        gt = load_ground_truth(seq_dir)
        return Joints(names, gt.joints_cam, gt.joints_2d, gt.visible, T, tuple(meta["image_size"]),
                      float(meta["fps"]), "gt")
    tr = load_track(track, seq_dir)
    cam = np.asarray(tr["joints_cam"], float)
    return Joints(names, cam, project_cam(K, cam), np.isfinite(cam).all(axis=-1), T, tuple(meta["image_size"]),
                  float(meta["fps"]), str(tr.get("variant", "track")))


def to_h36m17(points: np.ndarray, joint_names: tuple[str, ...], source: str = "joints") -> np.ndarray:
    """(..., 17, D) H36M17 joints from (..., J, D) model joints; InputError if the model lacks one
    (arm8 has no legs)."""
    missing = sorted({j for _, src in H36M17 for j in src} - set(joint_names))
    if missing:
        raise InputError(source, "joint_names", f"a full-body model for H36M's 17 joints; missing {', '.join(missing)}")
    return np.stack([np.mean([points[..., joint_names.index(j), :] for j in src], axis=0) for _, src in H36M17],
                    axis=-2)


def write_h36m17(joints: Joints, out: Path) -> None:
    cam = to_h36m17(joints.joints_cam, joints.joint_names)
    write_npz(out, schema_version=np.int64(EXPORT_SCHEMA_VERSION),
              positions_3d_cam_mm=cam * 1000.0,
              positions_3d_world_mm=cam_to_world(joints.T_cam_world, cam) * 1000.0,
              positions_2d_px=to_h36m17(joints.joints_2d, joints.joint_names),
              joint_names=np.array(H36M17_NAMES), source=np.array(joints.source))


def write_videopose3d(joints: Joints, out: Path, subject: str, action: str) -> None:
    cam = to_h36m17(joints.joints_cam, joints.joint_names)
    write_npz(out, **{f"positions_3d/{subject}/{action}": cam_to_world(joints.T_cam_world, cam),
                      f"positions_2d/{subject}/{action}/0": to_h36m17(joints.joints_2d, joints.joint_names),
                      "joint_names": np.array(H36M17_NAMES), "schema_version": np.int64(EXPORT_SCHEMA_VERSION)})


def coco_document(joints: Joints) -> dict:
    """A COCO keypoints dataset document: one image and one person annotation per frame."""
    w, h = joints.image_size
    images, annotations = [], []
    index = COCO17.inverse(joints.joint_names)
    for t in range(len(joints.joints_2d)):
        kp = joints.joints_2d[t][np.maximum(index, 0)]
        present = (index >= 0) & np.isfinite(kp).all(axis=1)
        v = np.where(present, np.where(joints.visible[t][np.maximum(index, 0)], 2, 1), 0)
        kp = np.where(present[:, None], kp, 0.0)
        flat = [float(x) for row, vv in zip(kp, v) for x in (row[0], row[1], int(vv))]
        xy = kp[present]
        x0, y0 = (xy.min(axis=0) if len(xy) else (0.0, 0.0))
        x1, y1 = (xy.max(axis=0) if len(xy) else (0.0, 0.0))
        images.append({"id": t, "file_name": f"{FRAMES_DIR}/{frame_name(t)}", "width": int(w), "height": int(h)})
        annotations.append({"id": t + 1, "image_id": t, "category_id": 1, "iscrowd": 0,
                            "num_keypoints": int((v > 0).sum()), "keypoints": flat,
                            "bbox": [float(x0), float(y0), float(x1 - x0), float(y1 - y0)],
                            "area": float((x1 - x0) * (y1 - y0))})
    return {"info": {"description": f"simbench export ({joints.source})", "schema_version": EXPORT_SCHEMA_VERSION},
            "images": images, "annotations": annotations,
            "categories": [{"id": 1, "name": "person", "supercategory": "person", "keypoints": list(COCO17.names),
                            "skeleton": [list(e) for e in COCO_SKELETON]}]}


def export(seq_dir: str | Path, out: str | Path, fmt: str, track: str | Path | None = None, *,
           subject: str = "S1", action: str | None = None) -> Path:
    """Write `seq_dir`'s ground truth (or `track`) to `out` in format `fmt` (one of FORMATS)."""
    seq_dir, out = Path(seq_dir), Path(out)
    if fmt not in FORMATS:
        raise InputError(fmt, "--format", f"one of {', '.join(FORMATS)}")
    if fmt == "bvh":
        from simbench.formats.bvh import export_bvh
        export_bvh(seq_dir, out, track)
        return out
    joints = load_joints(seq_dir, track)
    if fmt == "h36m17":
        write_h36m17(joints, out)
    elif fmt == "videopose3d":
        write_videopose3d(joints, out, subject, action or seq_dir.name)
    else:
        write_bytes(out, json.dumps(coco_document(joints)).encode("utf-8"))
    return out
