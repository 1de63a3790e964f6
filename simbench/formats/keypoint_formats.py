"""2D keypoint formats of other tools and their mapping to the model's joints: one table per format.

Each format lists its keypoint names in file order and, per model joint (tracker.skeleton's names),
the format's keypoints whose mean is that joint; a joint the format has no keypoint for is absent
from the table and imported as unobserved. A joint with one source keypoint maps both ways (the
COCO export writes exactly those); a mean of several is import only.

    model joint   COCO-17 (mmpose, Detectron2)      OpenPose BODY_25 / COCO-18
    pelvis        mean(left_hip, right_hip)         MidHip (BODY_25) / mean(RHip, LHip) (COCO-18)
    spine         -                                 -
    neck          mean(left_shoulder, right_shoulder) Neck
    head_top      -                                 -
    l_shoulder    left_shoulder                     LShoulder
    l_elbow       left_elbow                        LElbow
    l_wrist       left_wrist                        LWrist
    l_hip         left_hip                          LHip
    l_knee        left_knee                         LKnee
    l_ankle       left_ankle                        LAnkle
    l_toe         -                                 LBigToe (BODY_25 only)
    r_*           right_* likewise                  R* likewise
    r_hand_tip    -                                 -

Left and right are the subject's own in every format. CSV clicks use the model's joint names.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import numpy as np

_SIDES = (("l", "left", "L"), ("r", "right", "R"))
_LIMB_JOINTS = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")


@dataclass(frozen=True)
class KeypointFormat:
    """A 2D keypoint layout: `names` in file order; `to_model[joint]` = the keypoints averaged into it."""

    name: str
    names: tuple[str, ...]
    to_model: Mapping[str, tuple[str, ...]]

    def model_joints(self, keypoints: np.ndarray, observed: np.ndarray,
                     joint_names: tuple[str, ...]) -> np.ndarray:
        """(J, 2) pixels of the model's `joint_names` from this format's (N, 2) `keypoints` and (N,)
        bool `observed`; NaN rows for joints the format lacks or whose sources are not all observed."""
        index = {n: i for i, n in enumerate(self.names)}
        out = np.full((len(joint_names), 2), np.nan)
        for j, joint in enumerate(joint_names):
            sources = [index[s] for s in self.to_model.get(joint, ())]
            if sources and all(observed[s] for s in sources):
                out[j] = keypoints[sources].mean(axis=0)
        return out

    def inverse(self, joint_names: tuple[str, ...]) -> np.ndarray:
        """(N,) int: for each of this format's keypoints the index of the model joint it is, -1 where
        none is (a keypoint the model lacks, or a joint that is a mean of several keypoints)."""
        out = np.full(len(self.names), -1)
        for joint, sources in self.to_model.items():
            if len(sources) == 1 and joint in joint_names:
                out[self.names.index(sources[0])] = joint_names.index(joint)
        return out


def _limbs(fmt: str) -> dict[str, tuple[str, ...]]:
    table = {}
    for ours, long, short in _SIDES:
        for j in _LIMB_JOINTS:
            table[f"{ours}_{j}"] = (f"{long}_{j}",) if fmt == "coco" else (f"{short}{j.capitalize()}",)
    return table


COCO17 = KeypointFormat(
    "coco17",
    ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder", "left_elbow",
     "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
     "right_ankle"),
    MappingProxyType({"pelvis": ("left_hip", "right_hip"), "neck": ("left_shoulder", "right_shoulder"),
                      **_limbs("coco")}),
)

OPENPOSE_BODY25 = KeypointFormat(
    "openpose-body25",
    ("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "MidHip", "RHip", "RKnee",
     "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar", "LBigToe", "LSmallToe", "LHeel",
     "RBigToe", "RSmallToe", "RHeel"),
    MappingProxyType({"pelvis": ("MidHip",), "neck": ("Neck",), "l_toe": ("LBigToe",), "r_toe": ("RBigToe",),
                      **_limbs("openpose")}),
)

OPENPOSE_COCO18 = KeypointFormat(
    "openpose-coco18",
    ("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "RHip", "RKnee", "RAnkle",
     "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar"),
    MappingProxyType({"pelvis": ("RHip", "LHip"), "neck": ("Neck",), **_limbs("openpose")}),
)

OPENPOSE = {len(f.names): f for f in (OPENPOSE_BODY25, OPENPOSE_COCO18)}
"""OpenPose layouts by keypoint count (the JSON does not name its model)."""
