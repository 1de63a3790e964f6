"""Camera conventions and every conversion between them (the one module that owns them).

Convention: world frame is MuJoCo's (z up). Camera frame is OpenCV's: x right, y down, z forward
(the optical axis). `K` is the 3x3 pinhole intrinsic matrix in pixels; `T_cam_world` is the 4x4
rigid transform taking homogeneous world points to camera points. Pixel (0, 0) is the centre of
the top-left pixel. pyrender (OpenGL) cameras look down -z with y up: `opengl_pose_from_T_cam_world`
gives the camera-to-world pose pyrender wants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# OpenCV camera axes expressed in OpenGL camera axes (and back: it is its own inverse).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Camera:
    """A pinhole camera. K: (3, 3) pixels; T_cam_world: (4, 4) world->camera; image_size: (W, H) pixels."""

    K: np.ndarray
    T_cam_world: np.ndarray
    image_size: tuple[int, int]

    @property
    def R(self) -> np.ndarray:
        """(3, 3) rotation world->camera."""
        return self.T_cam_world[:3, :3]

    @property
    def t(self) -> np.ndarray:
        """(3,) translation world->camera, metres."""
        return self.T_cam_world[:3, 3]

    @property
    def center_world(self) -> np.ndarray:
        """(3,) camera centre in the world frame, metres."""
        return -self.R.T @ self.t

    def world_to_cam(self, p_world: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) camera-frame points."""
        return world_to_cam(self.T_cam_world, p_world)

    def project(self, p_world: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 2) pixels."""
        return project_cam(self.K, self.world_to_cam(p_world))


def world_to_cam(T_cam_world: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """(..., 3) world points -> (..., 3) camera-frame points (OpenCV frame)."""
    p = np.asarray(p_world, dtype=float)
    return p @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]


def cam_to_world(T_cam_world: np.ndarray, p_cam: np.ndarray) -> np.ndarray:
    """(..., 3) camera-frame points -> (..., 3) world points."""
    p = np.asarray(p_cam, dtype=float)
    return (p - T_cam_world[:3, 3]) @ T_cam_world[:3, :3]


def project_cam(K: np.ndarray, p_cam: np.ndarray) -> np.ndarray:
    """(..., 3) camera-frame points (z > 0) -> (..., 2) pixel coordinates."""
    p = np.asarray(p_cam, dtype=float)
    uvw = p @ K.T
    return uvw[..., :2] / uvw[..., 2:3]


def intrinsics_from_fovy(fovy_rad: float, image_size: tuple[int, int]) -> np.ndarray:
    """K for a vertical field of view `fovy_rad` and (W, H), square pixels, principal point at the centre."""
    w, h = image_size
    f = 0.5 * h / np.tan(0.5 * fovy_rad)
    return np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """T_cam_world (4, 4) of an OpenCV camera at `eye` looking at `target`, image 'up' towards `up`."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world coordinates
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ eye
    return T


def opengl_pose_from_T_cam_world(T_cam_world: np.ndarray) -> np.ndarray:
    """The 4x4 camera-to-world pose of the equivalent OpenGL camera (pyrender's `scene.add(cam, pose=...)`)."""
    T_world_cam = np.linalg.inv(T_cam_world)
    pose = T_world_cam.copy()
    pose[:3, :3] = T_world_cam[:3, :3] @ _CV_TO_GL
    return pose


def opengl_projection_params(K: np.ndarray) -> dict[str, float]:
    """fx, fy, cx, cy for pyrender.IntrinsicsCamera matching K.

    pyrender maps cx, cy in window coordinates, where pixel i spans [i, i + 1] (its centre is at
    i + 0.5), measuring cy from the top; K puts pixel centres at integers. Hence the half pixel.
    """
    return {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]) + 0.5, "cy": float(K[1, 2]) + 0.5}


def validate_camera(K: np.ndarray, T_cam_world: np.ndarray) -> str | None:
    """None if (K, T_cam_world) is a camera, else a short reason (for one-line input errors)."""
    K = np.asarray(K, dtype=float)
    T = np.asarray(T_cam_world, dtype=float)
    if K.shape != (3, 3) or T.shape != (4, 4):
        return f"K must be 3x3 and T_cam_world 4x4 (got {K.shape} and {T.shape})"
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(T))):
        return "K and T_cam_world must be finite"
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        return "K must be upper triangular with fx, fy > 0 and K[2,2] = 1"
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        return "T_cam_world must be a rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)"
    return None
