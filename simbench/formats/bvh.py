"""BVH motion files: the model's joint angles written as BVH (`simbench export --format bvh`), and BVH
files read back (a [[motion]] of kind "bvh": simbench.generation.motions.bvh_source).

The hierarchy is the body model's (tracker.skeleton): one JOINT per body, named after it, its OFFSET
the body's offset from its parent for the subject's proportions, in centimetres; bodies with no
degrees of freedom get three zero rotation channels, and a leaf body's End Site is its extra
keypoint (head_top, the toes, arm8's hand tip) or its origin. Every hinge of the model is about a
coordinate axis of its body, so each DOF is one BVH channel (Xrotation, ...) in the model's order,
its value the angle in degrees with the axis' sign; the root's slides are its position channels.

Axes: BVH tools expect Y up, the model is z up facing +x, so the file's frame is the model's with
axes renamed, X_bvh = y, Y_bvh = z, Z_bvh = x (a rotation: the subject faces +Z, up is +Y), which
FROM_MODEL applies to every offset, axis and position.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simbench.atomic import write_bytes
from tracker.errors import InputError
from tracker.sequence_input import read_meta
from tracker.skeleton import SKELETONS, Proportions, SkeletonSpec, body_geometry, keypoint_offsets

FROM_MODEL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""(3, 3) model (z up, facing +x) -> BVH (Y up, facing +Z) coordinates."""
CM_PER_M = 100.0
_AXIS = "XYZ"


def channel_of(axis) -> tuple[str, float]:
    """A model axis (a signed unit coordinate axis) as a BVH channel letter and the sign of its value."""
    a = FROM_MODEL @ np.asarray(axis, float)
    k = int(np.argmax(np.abs(a)))
    if not math.isclose(abs(a[k]), 1.0, abs_tol=1e-9):
        raise ValueError(f"axis {tuple(axis)} is not a coordinate axis: BVH has no channel for it")
    return _AXIS[k], float(np.sign(a[k]))


@dataclass(frozen=True)
class Channel:
    """One BVH channel of the model: `body`'s `kind` ("Xrotation", "Yposition", ...) carrying DOF
    `dof` (None: a zero channel of a body without DOFs) times `sign`."""

    body: str
    kind: str
    dof: str | None
    sign: float


def model_channels(spec: SkeletonSpec) -> tuple[Channel, ...]:
    """Every channel of the BVH file of `spec`, in file order (the bodies' order, each body's DOFs)."""
    out = []
    for b in spec.bodies:
        if not b.joints:
            kinds = ("Position",) * 3 if b.parent is None else ("rotation",) * 3
            out += [Channel(b.name, f"{a}{k}", None, 1.0) for a, k in zip("XYZ", kinds)]
            continue
        for j in b.joints:
            letter, sign = channel_of(j.axis)
            out.append(Channel(b.name, f"{letter}{'position' if j.kind == 'slide' else 'rotation'}", j.name, sign))
    return tuple(out)


def _end_sites(spec: SkeletonSpec, props: Proportions) -> dict[str, np.ndarray]:
    """Per leaf body, its End Site offset (metres, model frame)."""
    parents = {b.parent for b in spec.bodies}
    offsets = keypoint_offsets(spec, props)
    ends = {b.name: np.zeros(3) for b in spec.bodies if b.name not in parents}
    for k, off in zip(spec.keypoints, offsets):
        if k.body in ends and np.linalg.norm(off) > 0:
            ends[k.body] = off
    return ends


def bvh_text(spec: SkeletonSpec, props: Proportions, q: np.ndarray, fps: float) -> str:
    """The BVH file of joint angles `q` (T, ndof) in `spec.dof_names` order (metres, radians)."""
    geo = body_geometry(spec, props)
    ends = _end_sites(spec, props)
    channels = model_channels(spec)
    children: dict[str | None, list[str]] = {}
    for b in spec.bodies:
        children.setdefault(b.parent, []).append(b.name)
    lines = ["HIERARCHY"]

    def fmt(v) -> str:
        return " ".join(f"{x:.6f}" for x in FROM_MODEL @ np.asarray(v, float) * CM_PER_M)

    def body(name: str, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {fmt(geo[name].pos if depth else np.zeros(3))}")  # the root's: its channels
        mine = [c.kind for c in channels if c.body == name]
        lines.append(f"{pad}  CHANNELS {len(mine)} {' '.join(mine)}")
        for child in children.get(name, []):
            body(child, depth + 1)
        if name in ends:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {fmt(ends[name])}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    root = children[None][0]
    body(root, 0)
    q = np.asarray(q, float)
    index = {n: i for i, n in enumerate(spec.dof_names)}
    base = FROM_MODEL @ geo[root].pos * CM_PER_M
    lines += ["MOTION", f"Frames: {len(q)}", f"Frame Time: {1.0 / fps:.8f}"]
    for row in q:
        values = []
        for c in channels:
            position = c.kind.endswith("position")
            if c.dof is None:
                values.append(base["XYZ".index(c.kind[0])] if position else 0.0)
            elif position:
                values.append(base["XYZ".index(c.kind[0])] + c.sign * row[index[c.dof]] * CM_PER_M)
            else:
                values.append(c.sign * math.degrees(row[index[c.dof]]))
        lines.append(" ".join(f"{v:.6f}" for v in values))
    return "\n".join(lines) + "\n"


def _best_mode_q(track: dict) -> np.ndarray:
    """(T, D) the highest-weight mode's mean per frame (NaN rows where a frame has none)."""
    w = np.asarray(track["modes_w"], float)
    best = np.argmax(np.where(np.isfinite(w), w, -np.inf), axis=1)
    return np.asarray(track["modes_x"], float)[np.arange(len(best)), best]


def export_bvh(seq_dir: str | Path, out: str | Path, track: str | Path | None = None) -> None:
    """BVH of the ground truth's joint angles (gt.npz qpos, the subject's proportions), or of a track's
    best mode (the standard proportions: track.npz keeps no body size)."""
    from simbench.evaluation.evaluation import load_track
    from simbench.sequence import load_ground_truth

    meta = read_meta(seq_dir)
    spec = SKELETONS[meta["body_model"]]
    if track is None:
        gt = load_ground_truth(seq_dir)
        order = [gt.dof_names.index(n) for n in spec.dof_names]
        q, props = gt.qpos[:, order], gt.proportions()
    else:
        q, props = _best_mode_q(load_track(track, seq_dir)), Proportions()
        if q.shape[1] != spec.ndof:
            raise InputError(track, "modes_x", f"{spec.ndof} joint angles of {spec.name} per mode, got {q.shape[1]}")
        q = np.nan_to_num(q)
    write_bytes(out, bvh_text(spec, props, q, float(meta["fps"])).encode("utf-8"))


# --- reading -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BvhJoint:
    """A joint of a BVH hierarchy: offset (3,) in the file's units, its channels in order."""

    name: str
    parent: str | None
    offset: tuple[float, float, float]
    channels: tuple[str, ...]


@dataclass(frozen=True)
class BvhMotion:
    """A BVH file: joints in file order, frames (T, C) of channel values, frame_time seconds."""

    joints: tuple[BvhJoint, ...]
    frames: np.ndarray
    frame_time: float

    def column(self, joint: str, channel: str) -> int | None:
        """The frames column of `joint`'s `channel`, None if it has none."""
        k = 0
        for j in self.joints:
            if j.name == joint:
                return k + j.channels.index(channel) if channel in j.channels else None
            k += len(j.channels)
        return None


def read_bvh(path: str | Path) -> BvhMotion:
    """Parse a BVH file (InputError naming the line on any problem)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except (FileNotFoundError, IsADirectoryError):
        raise InputError(path, "file", "an existing BVH file") from None
    lines = text.splitlines()
    joints: list[BvhJoint] = []
    stack: list[str | None] = []
    pending: dict | None = None
    i = 0
    while i < len(lines) and lines[i].strip().upper() != "MOTION":
        words = lines[i].split()
        i += 1
        if not words:
            continue
        head = words[0].upper()
        try:
            if head in ("ROOT", "JOINT"):
                pending = {"name": words[1] if len(words) > 1 else f"joint{len(joints)}",
                           "parent": stack[-1] if stack else None}
            elif head == "END":
                pending = {"name": None, "parent": stack[-1] if stack else None}
            elif head == "{":
                stack.append(pending["name"] if pending else None)
            elif head == "}":
                stack.pop()
            elif head == "OFFSET" and pending is not None:
                pending["offset"] = tuple(float(v) for v in words[1:4])
                if pending["name"] is None:
                    pending = None    # an End Site: no channels, not a joint
            elif head == "CHANNELS" and pending is not None:
                n = int(words[1])
                joints.append(BvhJoint(pending["name"], pending["parent"], pending.get("offset", (0.0, 0.0, 0.0)),
                                       tuple(words[2:2 + n])))
                pending = None
        except (IndexError, ValueError, TypeError):
            raise InputError(path, f"line {i}", "a BVH hierarchy line (ROOT/JOINT name, {, }, OFFSET x y z, "
                                                "CHANNELS n names...)") from None
    if not joints or i >= len(lines):
        raise InputError(path, "MOTION", "a HIERARCHY with joints, then a MOTION section")
    try:
        count = int(re.split(r"[:\s]+", lines[i + 1].strip())[1])
        frame_time = float(lines[i + 2].split(":")[1])
        rows = [[float(v) for v in line.split()] for line in lines[i + 3:i + 3 + count]]
        frames = np.array(rows, float)
    except (IndexError, ValueError):
        raise InputError(path, f"line {i + 2}", "'Frames: N', 'Frame Time: seconds' and N rows of numbers") from None
    width = sum(len(j.channels) for j in joints)
    if frames.shape != (count, width) or not np.isfinite(frames).all() or not frame_time > 0:
        raise InputError(path, "MOTION", f"{count} rows of {width} finite channel values and a positive frame time")
    return BvhMotion(tuple(joints), frames, frame_time)
