"""Motion capture as a motion source: a [[motion]] of kind "bvh", retargeted onto the body model.

    [[motion]]
    kind = "bvh"
    file = "motions/ci-body-pivot.bvh"   # relative to the scene file
    joint_map = "simbench"                  # or "cmu", or a table { BvhJoint = "model_body", ... }
    frames = [0, 40]                        # source frames [first, last), default: all
    source_fps = 25                         # default: 1 / the file's Frame Time
    root = "in_place"                       # or "keep": the file's horizontal root trajectory
    start_s = 0.0                           # the segment in the scene, as for primitives
    duration_s = 1.6                        # default: the clip's length, cut at the sequence's end

Retargeting (`retarget`): the file's joints are posed by forward kinematics (scipy rotations), and
each mapped model body gets the world rotation of its BVH joint times a fixed rest alignment: the
shortest rotation taking the model's rest bone (towards its next mapped child) onto the file's rest
bone, so a T-pose file drives a model that rests with its arms down (twist about a bone is not
aligned). A body's local rotation relative to its nearest mapped ancestor is split into its hinges
(every hinge is about a body axis: an Euler decomposition in the hinges' order; bodies with fewer
than three hinges keep their hinges' part); unmapped bodies stay at the neutral pose. The root's
position is scaled by the model's standard pelvis height over the file's. Angles are then clamped
into the joint limits (less LIMIT_MARGIN_RAD) and the frames where any angle was clamped are
counted (`Retarget.clamped_frames`, printed by `simbench generate`). The source frames are
resampled to the scene's frame rate by linear interpolation (the root's heading unwrapped first).

Joint maps: "simbench" is the identity on the model's body names (what `simbench export --format
bvh` writes); "cmu" names the joints of the CMU motion capture database's BVH conversions (Hips,
LowerBack, Spine1, Head, LeftShoulder, LeftArm, LeftForeArm, LeftHand, LeftUpLeg, LeftLeg,
LeftFoot and the Right ones); a table maps any other file.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from simbench.generation.motions.params import MotionContext, MotionError, Primitive
from tracker.skeleton import SKELETONS, Proportions, SkeletonSpec, body_geometry, keypoint_offsets

LIMIT_MARGIN_RAD = 0.03          # as simbench.generation.motions.compose (the compositor clips with the same)
CLAMP_TOLERANCE_RAD = 1e-6       # BVH files round angles (ours: 1e-6 degrees)
ROOT_MODES = ("in_place", "keep")
_SIDES = (("Left", "l"), ("Right", "r"))
JOINT_MAPS: Mapping[str, Mapping[str, str] | None] = MappingProxyType({
    "simbench": None,      # BVH joints named after the model's bodies
    "cmu": MappingProxyType({
        "Hips": "pelvis", "Spine1": "torso", "Head": "head",
        **{f"{side}{bvh}": f"{s}_{ours}" for side, s in _SIDES for bvh, ours in (
            ("Shoulder", "clavicle"), ("Arm", "upper_arm"), ("ForeArm", "forearm"), ("Hand", "hand"),
            ("UpLeg", "thigh"), ("Leg", "shin"), ("Foot", "foot"))},
    }),
})
FROM_MODEL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])   # as simbench.formats.bvh


@dataclass(frozen=True)
class Retarget:
    """Joint angles from a BVH clip. q: (N, ndof) per source frame in spec.dof_names order, rad / m
    (root position in the model's world frame, scaled); clamped: (N,) bool, frames where any angle
    was clamped into its limits; clamped_by_dof: DOF -> frames clamped; fps: the source frame rate;
    driven: the DOFs the file moves (the others keep the neutral pose)."""

    q: np.ndarray
    clamped: np.ndarray
    clamped_by_dof: Mapping[str, int]
    fps: float
    driven: tuple[str, ...]

    @property
    def clamped_frames(self) -> int:
        return int(self.clamped.sum())


def _fk(motion) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per BVH joint: world rotations (T, 3, 3), world positions (T, 3) and rest positions (3,), file axes."""
    rot, pos, rest = {}, {}, {}
    T = len(motion.frames)
    col = 0
    for j in motion.joints:
        values = motion.frames[:, col:col + len(j.channels)]
        col += len(j.channels)
        letters = "".join(c[0].upper() for c in j.channels if c.lower().endswith("rotation"))
        angles = values[:, [i for i, c in enumerate(j.channels) if c.lower().endswith("rotation")]]
        local = Rotation.from_euler(letters, angles, degrees=True).as_matrix() if letters else np.tile(np.eye(3), (T, 1, 1))
        shift = np.zeros((T, 3))
        for i, c in enumerate(j.channels):
            if c.lower().endswith("position"):
                shift[:, "XYZ".index(c[0].upper())] = values[:, i]
        offset = np.asarray(j.offset, float)
        if j.parent is None:
            pos[j.name], rot[j.name], rest[j.name] = offset + shift, local, offset
        else:
            pos[j.name] = pos[j.parent] + np.einsum("tij,tj->ti", rot[j.parent], offset + shift)
            rot[j.name] = rot[j.parent] @ local
            rest[j.name] = rest[j.parent] + offset
    return rot, pos, rest


def _shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking direction a onto direction b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis, c = np.cross(a, b), float(np.dot(a, b))
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return Rotation.from_rotvec(np.pi * perp / np.linalg.norm(perp)).as_matrix()
    return Rotation.from_rotvec(axis / s * math.atan2(s, c)).as_matrix()


def _hinge_letters(spec: SkeletonSpec, body: str) -> tuple[str, tuple[float, ...], tuple[str, ...]]:
    """The body's hinges as model-frame axis letters, their signs and DOF names."""
    letters, signs, names = "", [], []
    for j in spec.body(body).joints:
        if j.kind != "hinge":
            continue
        k = int(np.argmax(np.abs(j.axis)))
        letters += "XYZ"[k]
        signs.append(float(np.sign(j.axis[k])))
        names.append(j.name)
    return letters, tuple(signs), tuple(names)


def _split(R: np.ndarray, letters: str) -> np.ndarray:
    """(T, n) angles about the `letters` axes (intrinsic, in order) of rotations R (T, 3, 3); for
    fewer than three axes the sequence is completed and the extra angles dropped."""
    full = letters + "".join(a for a in "XYZ" if a not in letters)
    return Rotation.from_matrix(R).as_euler(full[:3])[:, :len(letters)]


def retarget(motion, spec: SkeletonSpec, joint_map: Mapping[str, str] | None) -> Retarget:
    """The BVH `motion` (simbench.formats.bvh.BvhMotion) as `spec`'s joint angles, clamped into the limits."""
    bodies = {b.name for b in spec.bodies}
    names = {j.name for j in motion.joints}
    mapping = ({n: n for n in names if n in bodies} if joint_map is None
               else {bvh: body for bvh, body in joint_map.items() if bvh in names and body in bodies})
    of_body = {body: bvh for bvh, body in mapping.items()}
    rot, pos, rest = _fk(motion)
    T = len(motion.frames)
    props = Proportions()
    geo = body_geometry(spec, props)
    parent = {b.name: b.parent for b in spec.bodies}

    def mapped_ancestor(b: str) -> str | None:
        p = parent[b]
        while p is not None and p not in of_body:
            p = parent[p]
        return p

    def model_rest(b: str) -> np.ndarray:   # rest position of body b's origin, model frame
        return geo[b].pos + (model_rest(parent[b]) if parent[b] else 0.0)

    world: dict[str, np.ndarray] = {}
    for b in (b.name for b in spec.bodies if b.name in of_body):
        child = next((c.name for c in spec.bodies if c.name in of_body and mapped_ancestor(c.name) == b), None)
        align = np.eye(3)
        if child is not None:
            ours = model_rest(child) - model_rest(b)
            theirs = FROM_MODEL.T @ (rest[of_body[child]] - rest[of_body[b]])
            if np.linalg.norm(ours) > 1e-9 and np.linalg.norm(theirs) > 1e-9:
                align = _shortest_arc(ours, theirs)
        elif mapped_ancestor(b) in world:
            align = world[mapped_ancestor(b)][1]
        world[b] = (FROM_MODEL.T @ rot[of_body[b]] @ FROM_MODEL @ align, align)
    q = np.zeros((T, spec.ndof))
    index = {n: i for i, n in enumerate(spec.dof_names)}
    driven: set[str] = set()
    for b, (W, _) in world.items():
        up = mapped_ancestor(b)
        if parent[b] is None and "root_rz" in index:
            ang = Rotation.from_matrix(W).as_euler("ZYX")
            for k, n in enumerate(("root_rz", "root_ry", "root_rx")):
                q[:, index[n]] = np.unwrap(ang[:, k]) if n == "root_rz" else ang[:, k]
            driven.update(("root_rz", "root_ry", "root_rx"))
            continue
        letters, signs, dofs = _hinge_letters(spec, b)
        if not letters:
            continue
        local = W if up is None else np.einsum("tji,tjk->tik", world[up][0], W)
        angles = _split(local, letters)
        if len(letters) == 3:   # the other Euler solution where it fits the limits better (arms raised high)
            lo, hi = (np.array(v) for v in zip(*(spec.joints[index[n]].range for n in dofs)))
            s = np.array(signs)
            alt = np.arctan2(np.sin(angles + [np.pi, 0.0, np.pi]), np.cos(angles + [np.pi, 0.0, np.pi]))
            alt[:, 1] = np.arctan2(np.sin(np.pi - angles[:, 1]), np.cos(np.pi - angles[:, 1]))
            excess = lambda a: (np.maximum(lo - s * a, 0) + np.maximum(s * a - hi, 0)).sum(axis=1)  # noqa: E731
            angles = np.where((excess(alt) < excess(angles) - 1e-12)[:, None], alt, angles)
        for k, (s, n) in enumerate(zip(signs, dofs)):
            q[:, index[n]] = s * angles[:, k]
        driven.update(dofs)
    if "root_tx" in index and spec.bodies[0].name in of_body:
        root = FROM_MODEL.T @ pos[of_body[spec.bodies[0].name]].T
        lowest = min(float((FROM_MODEL.T @ r)[2]) for r in rest.values())
        height = float((FROM_MODEL.T @ rest[of_body[spec.bodies[0].name]])[2]) - lowest
        ours = _standard_pelvis_height(spec)
        scale = ours / height if height > 1e-9 else 1.0
        for k, n in enumerate(("root_tx", "root_ty", "root_tz")):
            q[:, index[n]] = root[k] * scale
        driven.update(("root_tx", "root_ty", "root_tz"))
    lo, hi = spec.bounds()
    lo, hi = lo + LIMIT_MARGIN_RAD, hi - LIMIT_MARGIN_RAD
    clamped = (q < lo - CLAMP_TOLERANCE_RAD) | (q > hi + CLAMP_TOLERANCE_RAD)
    q = np.clip(q, lo, hi)
    by_dof = {n: int(clamped[:, i].sum()) for i, n in enumerate(spec.dof_names) if clamped[:, i].any()}
    return Retarget(q, clamped.any(axis=1), MappingProxyType(by_dof), 1.0 / motion.frame_time,
                    tuple(n for n in spec.dof_names if n in driven))


def _standard_pelvis_height(spec: SkeletonSpec) -> float:
    """The standard body's pelvis height over its lowest keypoint at rest (metres)."""
    geo = body_geometry(spec, Proportions())
    parent = {b.name: b.parent for b in spec.bodies}

    def origin(b):
        return geo[b].pos + (origin(parent[b]) if parent[b] else 0.0)
    offsets = keypoint_offsets(spec, Proportions())
    z = [float((origin(k.body) + off)[2]) for k, off in zip(spec.keypoints, offsets)]
    return float(origin(spec.bodies[0].name)[2] - min(z))


# --- the scene entry and the primitive -----------------------------------------------------------

@functools.lru_cache(maxsize=8)
def _load(path: str, mtime_ns: int):
    from simbench.formats.bvh import read_bvh
    return read_bvh(path)


def load_clip(params: Mapping[str, Any], model: str) -> tuple[Retarget, int, int]:
    """The retargeted clip of a resolved bvh entry, with its source frame range [first, last)."""
    path = Path(params["file"])
    motion = _load(str(path), path.stat().st_mtime_ns)
    table = params["joint_map"]
    joint_map = JOINT_MAPS[table] if isinstance(table, str) else dict(table)
    clip = retarget(motion, SKELETONS[model], joint_map)
    first, last = params["frames"]
    last = len(motion.frames) if last is None else last
    fps = params["source_fps"] or clip.fps
    return Retarget(clip.q, clip.clamped, clip.clamped_by_dof, fps, clip.driven), first, last


def clamp_summary(params: Mapping[str, Any], model: str) -> str:
    """One line: how many of the clip's frames had angles clamped into the joint limits, and where."""
    clip, first, last = load_clip(params, model)
    worst = sorted(clip.clamped_by_dof.items(), key=lambda kv: -kv[1])[:4]
    where = f" ({', '.join(f'{n} {k}' for n, k in worst)})" if worst else ""
    return (f"{Path(params['file']).name} frames {first}-{last - 1}: {int(clip.clamped[first:last].sum())} of "
            f"{last - first} frames clamped to the joint limits{where}")


def _validate(params: Mapping[str, Any]) -> Mapping[str, Any]:
    """The compositor's check of a bvh segment's params (parse_entry made them)."""
    need = {"file", "joint_map", "frames", "source_fps", "root"}
    if set(params) != need or not Path(str(params["file"])).is_file():
        raise MotionError("params", f"a [[motion]] of kind 'bvh' with {', '.join(sorted(need))} (see simbench.generation.motions.bvh_source)")
    return MappingProxyType(dict(params))


def _bvh_fn(ctx: MotionContext, tau: np.ndarray, params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, np.ndarray]:
    del rng   # a recording: no variation drawn
    clip, first, last = load_clip(params, ctx.spec.name)
    q = clip.q[first:last]
    src = np.clip(np.asarray(tau, float) * clip.fps, 0.0, len(q) - 1)
    k0 = np.floor(src).astype(int)
    k1 = np.minimum(k0 + 1, len(q) - 1)
    f = (src - k0)[:, None]
    at = q[k0] * (1 - f) + q[k1] * f
    names = ctx.spec.dof_names
    out = {}
    for i, n in enumerate(names):
        if n in ("root_tx", "root_ty", "root_tz") or n not in clip.driven:
            continue
        if n == "root_rz":
            out[n] = at[:, i] - q[0, i]        # the clip starts facing the scene's facing_deg
        else:
            out[n] = at[:, i] - ctx.neutral[n] if not n.startswith("root_") else at[:, i]
    if params["root"] == "keep" and "root_tx" in names:
        ix, iy, iz = (names.index(n) for n in ("root_tx", "root_ty", "root_rz"))
        turn = ctx.facing_yaw - q[0, iz]
        d = at[:, [ix, iy]] - q[0, [ix, iy]]
        c, s = math.cos(turn), math.sin(turn)
        out["root_tx"], out["root_ty"] = c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]
    return out


BVH_PRIMITIVE = Primitive(
    "bvh", "a motion capture clip from a BVH file, retargeted (a [[motion]] of kind 'bvh')",
    tuple(SKELETONS), {}, _bvh_fn, ramp_s=0.0, max_ramp_fraction=0.0, persistent=True,
    validate=_validate, keeps_root_xy=True)


def parse_entry(table: Mapping[str, Any], scene_file: str, model: str, duration_s: float):
    """(start_s, duration_s, params) of a [[motion]] table of kind "bvh" from `scene_file`;
    MotionError(field, allowed) on a bad entry."""
    allowed = {"kind", "file", "joint_map", "frames", "source_fps", "root", "start_s", "duration_s"}
    extra = sorted(set(table) - allowed)
    if extra:
        raise MotionError(extra[0], f"a key of a bvh motion ({', '.join(sorted(allowed))})")
    file = table.get("file")
    if not isinstance(file, str) or not file:
        raise MotionError("file", "a BVH file path, relative to the scene file")
    path = (Path(scene_file).parent / file).resolve()
    if not path.is_file():
        raise MotionError("file", f"an existing BVH file ({path} does not exist)")
    joint_map = table.get("joint_map", "simbench")
    if isinstance(joint_map, str):
        if joint_map not in JOINT_MAPS:
            raise MotionError("joint_map", f"one of {', '.join(JOINT_MAPS)} or a table of BVH joint = model body")
    elif isinstance(joint_map, dict):
        bodies = [b.name for b in SKELETONS[model].bodies]
        for k, v in joint_map.items():
            if v not in bodies:
                raise MotionError(f"joint_map.{k}", f"a body of {model} ({', '.join(bodies)}), got {v!r}")
        joint_map = tuple(sorted(joint_map.items()))
    else:
        raise MotionError("joint_map", "a preset name or a table of BVH joint = model body")
    root = table.get("root", "in_place")
    if root not in ROOT_MODES:
        raise MotionError("root", f"one of {', '.join(ROOT_MODES)}, got {root!r}")
    fps = table.get("source_fps")
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps <= 10_000):
        raise MotionError("source_fps", f"frames per second in (0, 10000], got {fps!r}")
    from simbench.formats.bvh import read_bvh
    from tracker.errors import InputError
    try:
        motion = read_bvh(path)
    except InputError as exc:
        raise MotionError("file", f"a readable BVH file ({exc})") from None
    frames = table.get("frames", [0, len(motion.frames)])
    n = len(motion.frames)
    if not (isinstance(frames, list) and len(frames) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                                   for v in frames) and 0 <= frames[0] < frames[1] <= n):
        raise MotionError("frames", f"[first, last) source frame indices within the file's {n} frames, got {frames!r}")
    names = {j.name for j in motion.joints}
    preset = JOINT_MAPS[joint_map] if isinstance(joint_map, str) else dict(joint_map)
    bodies = {b.name for b in SKELETONS[model].bodies}
    driven = (names & bodies) if preset is None else {v for k, v in preset.items() if k in names and v in bodies}
    if not driven:
        raise MotionError("joint_map", f"a map naming joints of the file ({', '.join(sorted(names)[:8])}, ...) "
                                       f"as bodies of {model}")
    start = table.get("start_s", 0.0)
    if isinstance(start, bool) or not isinstance(start, (int, float)) or not 0 <= start <= duration_s:
        raise MotionError("start_s", f"seconds in [0, {duration_s:g}], got {start!r}")
    clip_s = (frames[1] - frames[0] - 1) / float(fps or 1.0 / motion.frame_time)
    dur = table.get("duration_s", max(min(clip_s, duration_s - start), 1e-3))
    if isinstance(dur, bool) or not isinstance(dur, (int, float)) or not 0 < dur <= duration_s - start + 1e-9:
        raise MotionError("duration_s", f"seconds in (0, {duration_s - start:g}] (the segment ends by the sequence's end)")
    params = {"file": str(path), "joint_map": joint_map, "frames": (frames[0], frames[1]), "source_fps": fps,
              "root": root}
    return float(start), float(dur), MappingProxyType(params)
