"""A body model's joints seen from a camera: the one place that maps a pose to camera-frame joints.

ModelView(model, camera) is a tracker.depth_flip.JointView: joints_cam(q) (J, 3) metres in the
camera frame, and their Jacobian (J, 3, D) with respect to the pose q. The image tracking problem and
the initialization both read joints through it.
"""

from __future__ import annotations

import numpy as np

from tracker.body_model import BodyModel
from tracker.camera import Camera


class ModelView:
    """Joints of `model` (with its current proportions) in `camera`'s frame."""

    def __init__(self, model: BodyModel, camera: Camera):
        self.model, self.camera = model, camera

    def joints_cam(self, q: np.ndarray) -> np.ndarray:
        """(J, 3) joint centres of pose q (D,), metres, camera frame."""
        m = self.model
        return self.camera.world_to_cam(m.keypoints(m.forward(np.asarray(q, float))))

    def joints_cam_jacobian(self, q: np.ndarray) -> np.ndarray:
        """(J, 3, D) derivative of joints_cam(q), metres per pose unit."""
        return np.einsum("ij,kjd->kid", self.camera.R, self.model.keypoint_jacobian(np.asarray(q, float)))
