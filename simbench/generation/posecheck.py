"""Physical plausibility checks of a joint trajectory against a MuJoCo body model (pure functions).

A trajectory is checked for joint-limit violations, self-interpenetration (the deepest MuJoCo
contact between flesh geoms of non-adjacent bodies; the floor is ignored, since kinematic playback
may graze it) and its joint velocity / acceleration maxima (finite differences at the frame rate).
The numbers land in a frozen TrajectoryReport; `problems(tol)` names what is wrong as enums.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import mujoco
import numpy as np

INTERPENETRATION_TOL_M = 0.01
"""Self-interpenetration accepted in a generated pose: 1 cm of flesh overlap (soft tissue)."""
LIMIT_TOL_RAD = 1e-6
"""Joint-limit excess accepted (numerical noise only)."""
FLOOR_GEOM = "floor"


class PoseProblem(enum.Enum):
    JOINT_LIMIT = "joint_limit"
    INTERPENETRATION = "interpenetration"


@dataclass(frozen=True)
class TrajectoryReport:
    """Plausibility numbers of a (T, nq) trajectory.

    max_limit_violation: largest excess over a joint range (rad for hinges, m for slides; 0 if none),
    at `worst_limit_dof` (None if none). max_penetration_m: deepest self-contact overlap (metres, >= 0)
    over the checked frames, between `worst_pair` geoms at frame `worst_frame` (None if none).
    frames_checked: frames whose contacts were evaluated (every `stride`-th).
    Speeds/accelerations are maxima over all frames and DOFs of the finite differences: hinge DOFs
    in rad/s and rad/s^2, slide (root translation) DOFs in m/s and m/s^2 (0 when there are none).
    """

    num_frames: int
    frames_checked: int
    max_limit_violation: float
    worst_limit_dof: str | None
    max_penetration_m: float
    worst_pair: tuple[str, str] | None
    worst_frame: int | None
    max_hinge_speed_rad_s: float
    max_hinge_accel_rad_s2: float
    max_slide_speed_m_s: float
    max_slide_accel_m_s2: float

    def problems(self, tol: float = INTERPENETRATION_TOL_M) -> tuple[PoseProblem, ...]:
        """What fails: limits beyond LIMIT_TOL_RAD, interpenetration deeper than `tol` metres."""
        out = []
        if self.max_limit_violation > LIMIT_TOL_RAD:
            out.append(PoseProblem.JOINT_LIMIT)
        if self.max_penetration_m > tol:
            out.append(PoseProblem.INTERPENETRATION)
        return tuple(out)

    def ok(self, tol: float = INTERPENETRATION_TOL_M) -> bool:
        return not self.problems(tol)


def limit_violations(model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    """(T, nq) excess of each DOF over its range (>= 0; 0 for unlimited DOFs). Needs nq == njnt."""
    lo, hi = _limits(model)
    return np.maximum(0.0, np.maximum(lo - qpos, qpos - hi))


def _qpos_order(model: mujoco.MjModel) -> np.ndarray:
    """Joint ids in qpos order (one scalar DOF per joint)."""
    if model.nq != model.njnt:
        raise ValueError("posecheck expects one scalar DOF per joint (slide/hinge only)")
    return np.argsort(model.jnt_qposadr)


def _limits(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    order = _qpos_order(model)
    limited = model.jnt_limited[order].astype(bool)
    lo = np.where(limited, model.jnt_range[order, 0], -np.inf)
    hi = np.where(limited, model.jnt_range[order, 1], np.inf)
    return lo, hi


def max_self_penetration(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray) -> tuple[float, tuple[str, str] | None]:
    """Deepest overlap (metres, >= 0) between non-floor geoms at pose `q`, and the geom pair."""
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM)
    depth, pair = 0.0, None
    for c in data.contact[: data.ncon]:
        if floor >= 0 and floor in (c.geom1, c.geom2):
            continue
        if -c.dist > depth:
            depth, pair = float(-c.dist), (model.geom(c.geom1).name, model.geom(c.geom2).name)
    return depth, pair


def check_trajectory(model: mujoco.MjModel, qpos: np.ndarray, fps: float, *, stride: int = 1) -> TrajectoryReport:
    """Check a (T, nq) trajectory sampled at `fps`; contacts on every `stride`-th frame (and the last)."""
    qpos = np.asarray(qpos, dtype=float)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ValueError(f"qpos must be (T, {model.nq}), got {qpos.shape}")
    if fps <= 0 or stride < 1:
        raise ValueError("fps must be > 0 and stride >= 1")
    T = qpos.shape[0]

    excess = limit_violations(model, qpos)
    worst = np.unravel_index(np.argmax(excess), excess.shape) if excess.size else None
    max_excess = float(excess[worst]) if worst is not None else 0.0
    order = _qpos_order(model)
    worst_dof = model.joint(int(order[worst[1]])).name if max_excess > 0 else None

    data = mujoco.MjData(model)
    frames = sorted(set(range(0, T, stride)) | ({T - 1} if T else set()))
    depth, pair, frame = 0.0, None, None
    for t in frames:
        d, p = max_self_penetration(model, data, qpos[t])
        if d > depth:
            depth, pair, frame = d, p, t

    slide = model.jnt_type[order] == mujoco.mjtJoint.mjJNT_SLIDE
    vel = np.diff(qpos, axis=0) * fps
    acc = np.diff(qpos, n=2, axis=0) * fps**2

    def peak(x: np.ndarray, cols: np.ndarray) -> float:
        return float(np.abs(x[:, cols]).max()) if x.shape[0] and cols.any() else 0.0

    return TrajectoryReport(
        num_frames=T, frames_checked=len(frames),
        max_limit_violation=max_excess, worst_limit_dof=worst_dof,
        max_penetration_m=depth, worst_pair=pair, worst_frame=frame,
        max_hinge_speed_rad_s=peak(vel, ~slide), max_hinge_accel_rad_s2=peak(acc, ~slide),
        max_slide_speed_m_s=peak(vel, slide), max_slide_accel_m_s2=peak(acc, slide),
    )
