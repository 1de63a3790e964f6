"""Kinematic playback: a schedule of motion segments composed into a (T, ndof) qpos trajectory.

Each segment's DOF offsets are faded in and out with minimum-jerk envelopes. On a joint, the
overlapping segments are averaged by their weights (a cross-fade where they overlap, plain
layering where they drive different joints); root rotations add up (turns accumulate). Joints are
then clipped into their limits with a margin, and a full body is grounded: root_tz puts the
lowest flesh point on the floor (a soft minimum, so the height stays smooth when the support
switches feet) and root_tx/ty keep the supporting feet from sliding (squats move the pelvis back,
kicks shift it over the standing foot).

Additive primitives (idle sway) are simply added on top, so a whole-sequence `stand` does not
dilute the motions over it. A primitive that keeps its root path (a BVH clip with root = "keep")
sets root_tx/ty itself where it is active, after the grounding; one with no ramp is not faded.

The neutral pose stands upright, elbows slightly bent, arms abducted just enough for the
subject's forearms and hands to clear the hips with ARM_CLEARANCE_M (more for loose clothing).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import mujoco
import numpy as np

from simbench.generation.bodies import load_model
from simbench.generation.motions.envelope import envelope
from simbench.generation.motions.params import MotionContext, MotionError, MotionSegment
from simbench.generation.motions.primitives import SOURCES
from tracker.skeleton import Proportions, SkeletonSpec

LIMIT_MARGIN_RAD = 0.03
"""Joints are kept this far inside their ranges."""
ARM_CLEARANCE_M = 0.025
"""Gap between the hanging forearms/hands and the hips/thighs in the neutral pose."""
NEUTRAL_ELBOW_RAD = 0.15
GROUND_SOFTNESS_M = 0.002
"""Temperature of the soft minimum over flesh heights: the body floats at most ~1.4 mm."""
STANCE_SOFTNESS_M = 0.01
"""Height scale over which a lifting foot stops anchoring the body."""
ROOT_RETURN_S = 1.5
"""Time constant of the slow pull of the root back over its rest spot (feet creep, never jump)."""
_ABD_GRID = np.arange(0.04, 0.80, 0.02)


def _has_root(spec: SkeletonSpec) -> bool:
    return "root_tz" in spec.dof_names


def neutral_pose(spec: SkeletonSpec, props: Proportions, facing_yaw: float = 0.0,
                 model: mujoco.MjModel | None = None) -> dict[str, float]:
    """The resting pose (DOF name -> value) for this subject; `model` may be a prebuilt floorless model."""
    q = {n: 0.0 for n in spec.dof_names}
    lo, hi = spec.bounds()
    for n, l, h in zip(spec.dof_names, lo, hi):
        if np.isfinite(l):
            q[n] = float(np.clip(0.0, l + LIMIT_MARGIN_RAD, h - LIMIT_MARGIN_RAD))
    for s in "lr":
        if f"{s}_elbow" in q:
            q[f"{s}_elbow"] = NEUTRAL_ELBOW_RAD
    if _has_root(spec):
        q["root_rz"] = float(facing_yaw)
    abd = _clearing_abduction(spec, model or load_model(spec, props, floor=False), q)
    for s in "lr":
        if f"{s}_shoulder_abd" in q:
            q[f"{s}_shoulder_abd"] = abd
    return q


def _clearing_abduction(spec: SkeletonSpec, model: mujoco.MjModel, q: Mapping[str, float]) -> float:
    """Smallest shoulder abduction on the grid at which each hanging arm clears the trunk and legs."""
    arm = [b.name for b in spec.bodies if b.name.endswith(("_forearm", "_hand"))]
    trunk = [b.name for b in spec.bodies if b.name in ("pelvis", "torso") or b.name.endswith("_thigh")]
    gid = {b.name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{b.name}_flesh") for b in spec.bodies}
    data = mujoco.MjData(model)
    base = np.array([q[n] for n in spec.dof_names])
    abd_idx = [i for i, n in enumerate(spec.dof_names) if n.endswith("_shoulder_abd")]
    for abd in _ABD_GRID:
        data.qpos[:] = base
        data.qpos[abd_idx] = abd
        mujoco.mj_kinematics(model, data)
        gap = min(mujoco.mj_geomDistance(model, data, gid[a], gid[b], 1.0, None) for a in arm for b in trunk)
        if gap >= ARM_CLEARANCE_M:
            return float(abd)
    return float(_ABD_GRID[-1])


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and bool(np.isfinite(x))


def _check_segment(spec: SkeletonSpec, seg: MotionSegment):
    prim = SOURCES.get(seg.name)
    if prim is None:
        raise MotionError("name", f"one of {', '.join(SOURCES)}, got {seg.name!r}")
    if spec.name not in prim.models:
        raise MotionError("name", f"{seg.name!r} supports body models {', '.join(prim.models)}, not {spec.name!r}")
    if not (_is_number(seg.start_s) and seg.start_s >= 0):
        raise MotionError("start", f"a time >= 0 s, got {seg.start_s!r}")
    if not (_is_number(seg.duration_s) and seg.duration_s > 0):
        raise MotionError("duration", f"a duration > 0 s, got {seg.duration_s!r}")
    params = prim.resolve(seg.params)
    for key in ("arm", "leg"):
        side = params.get(key)
        if side is not None and not any(n.startswith(side[0] + "_") for n in spec.dof_names):
            sides = sorted({"left" if n[0] == "l" else "right" for n in spec.dof_names if n[:2] in ("l_", "r_")})
            raise MotionError(f"params.{key}", f"{' or '.join(repr(s) for s in sides)} for {spec.name!r}, got {side!r}")
    return prim, params


def synthesize(
    spec: SkeletonSpec,
    props: Proportions,
    segments: Sequence[MotionSegment],
    fps: float,
    num_frames: int,
    rng: np.random.Generator,
    facing_yaw: float = 0.0,
    *,
    origin_xy: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """qpos (num_frames, spec.ndof) in spec.dof_names order (rad, m; frame t at time t / fps).

    The subject faces `facing_yaw` (rad about world z; 0 = +x) and stands at `origin_xy` (m, world)
    on the floor z = 0; arm8 has a fixed torso and ignores both. Segments may overlap and may run
    past the end. Raises MotionError for a bad segment (unknown name, a model the primitive does
    not support, bad timing or parameters), ValueError for bad fps / num_frames.
    """
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be > 0, got {fps!r}")
    if int(num_frames) != num_frames or num_frames < 1:
        raise ValueError(f"num_frames must be a positive integer, got {num_frames!r}")
    checked = [_check_segment(spec, seg) for seg in segments]

    facing_yaw = float(facing_yaw) if _has_root(spec) else 0.0  # a fixed torso faces +x
    model = load_model(spec, props, floor=False)
    neutral = neutral_pose(spec, props, facing_yaw, model)
    index = {n: i for i, n in enumerate(spec.dof_names)}
    t = np.arange(int(num_frames)) / float(fps)
    shape = (t.size, spec.ndof)
    add_sum, joint_sum, weight_sum = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    keep_sum, keep_weight = np.zeros(shape), np.zeros(shape)  # root paths kept past the grounding

    seg_rngs = rng.spawn(len(segments)) if segments else []
    for seg, (prim, params), seg_rng in zip(segments, checked, seg_rngs):
        ctx = MotionContext(spec, float(seg.duration_s), float(facing_yaw), neutral)
        tau = np.clip(t - seg.start_s, 0.0, seg.duration_s)
        offsets = prim.fn(ctx, tau, params, seg_rng)
        ramp = min(prim.ramp_s, prim.max_ramp_fraction * seg.duration_s)
        if ramp > 0:
            w = envelope(t, seg.start_s, seg.duration_s, ramp)
            w_root = envelope(t, seg.start_s, seg.duration_s, ramp, hold_after=True) if prim.persistent else w
        else:  # no fades (a recording): on for the segment's frames, from its first
            on = t >= seg.start_s - 1e-9
            w = (on & (t <= seg.start_s + seg.duration_s + 1e-9)).astype(float)
            w_root = on.astype(float) if prim.persistent else w
        for name, off in offsets.items():
            i = index.get(name)
            if i is None:  # e.g. clavicles on body30, spine on arm8
                continue
            if prim.keeps_root_xy and name in ("root_tx", "root_ty"):
                keep_sum[:, i] += w * off
                keep_weight[:, i] += w
            elif name.startswith("root_"):
                add_sum[:, i] += w_root * off
            elif prim.additive:
                add_sum[:, i] += w * off
            else:
                joint_sum[:, i] += w * off
                weight_sum[:, i] += w

    rest = np.array([neutral[n] for n in spec.dof_names])
    qpos = rest + add_sum + joint_sum / np.maximum(1.0, weight_sum)
    lo, hi = spec.bounds()
    qpos = np.clip(qpos, lo + LIMIT_MARGIN_RAD, hi - LIMIT_MARGIN_RAD)
    if _has_root(spec):
        qpos = ground(spec, model, qpos, fps, origin_xy, rest)
        for k, name in enumerate(("root_tx", "root_ty")):
            i, w = index[name], np.minimum(1.0, keep_weight[:, index[name]])
            kept = origin_xy[k] + keep_sum[:, i] / np.maximum(1.0, keep_weight[:, i])
            qpos[:, i] = (1.0 - w) * qpos[:, i] + w * kept
    return qpos


def ground(spec: SkeletonSpec, model: mujoco.MjModel, qpos: np.ndarray, fps: float,
           origin_xy: tuple[float, float], rest_qpos: np.ndarray) -> np.ndarray:
    """`qpos` with root_tx/ty/tz replaced so the body stands on z = 0 and the supporting feet stay put.

    root_tz: minus the soft minimum of the flesh's lowest points. root_tx/ty: the root moves
    against the stance-weighted horizontal velocity of the ankles (a foot on the floor does not
    slide; a lifted one carries no weight), so a change of support foot never makes the body jump.
    A leak with time constant ROOT_RETURN_S pulls the root back towards where the weighted ankles
    sit on their rest spots (their place in `rest_qpos` (ndof,) with the pelvis at `origin_xy`,
    turned with the current yaw), so long sequences do not drift. `model` is floorless.
    """
    ix = [spec.dof_names.index(n) for n in ("root_tx", "root_ty", "root_tz")]
    yaw_i = spec.dof_names.index("root_rz")
    geoms = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{b.name}_flesh") for b in spec.bodies]
    feet = [geoms[i] for i, b in enumerate(spec.bodies) if b.name.endswith("_foot")]
    ankles = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{s}_ankle") for s in "lr"]
    data = mujoco.MjData(model)
    data.qpos[:] = rest_qpos
    data.qpos[ix + [yaw_i]] = 0.0
    mujoco.mj_kinematics(model, data)
    rest = data.site_xpos[ankles, :2].copy()
    leak = 1.0 - np.exp(-1.0 / (fps * ROOT_RETURN_S))
    origin = np.asarray(origin_xy, dtype=float)
    out = qpos.copy()
    prev_ankles, xy = None, None
    for t in range(qpos.shape[0]):
        data.qpos[:] = qpos[t]
        data.qpos[ix] = 0.0
        mujoco.mj_kinematics(model, data)
        floor_z = _softmin(_lowest_z(data, model, geoms), GROUND_SOFTNESS_M)
        foot_low = _lowest_z(data, model, feet)
        w = np.exp(-(foot_low - foot_low.min()) / STANCE_SOFTNESS_M)
        w /= w.sum()
        ank = data.site_xpos[ankles, :2].copy()  # relative to the pelvis, which is at xy = 0 here
        c, s = np.cos(qpos[t, yaw_i]), np.sin(qpos[t, yaw_i])
        spots = rest @ np.array([[c, s], [-s, c]])  # rest spots turned by yaw (row vectors)
        target = origin - w @ (ank - spots)
        xy = target if xy is None else xy - w @ (ank - prev_ankles)
        xy = xy + leak * (target - xy)
        prev_ankles = ank
        out[t, ix] = (xy[0], xy[1], -floor_z)
    return out


def _lowest_z(data: mujoco.MjData, model: mujoco.MjModel, geoms: list[int]) -> np.ndarray:
    """World z of the lowest point of each ellipsoid geom: centre_z - |R[2, :] * semi_axes|."""
    rz = data.geom_xmat[geoms].reshape(-1, 3, 3)[:, 2, :]
    return data.geom_xpos[geoms, 2] - np.linalg.norm(rz * model.geom_size[geoms], axis=1)


def _softmin(x: np.ndarray, tau: float) -> float:
    m = float(x.min())
    return m - tau * float(np.log(np.exp(-(x - m) / tau).sum()))
