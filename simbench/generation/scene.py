"""Scene specs: a TOML file turned into a frozen, validated description of one synthetic sequence.

A scene says how long the sequence is and at what frame rate and size ([sequence]), where the
camera is ([camera]), who the subject is ([subject]), what they do ([[motion]] segments, checked
against the motion primitives' typed parameters), what surrounds them ([clutter], [lighting]),
how the image is degraded ([noise]), how noisy the user's first-frame clicks are ([init]), which
extra outputs to write ([outputs]) and whether physics filters the motion ([physics]). Every
problem is an InputError naming the file, the `section.key` and what is allowed; unknown keys are
errors too, so a typo never silently falls back to a default.

Units: metres, seconds, degrees in the file (converted where noted); world frame z up, the
subject faces +x at facing_deg = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from simbench.generation.motions import PRIMITIVES
from simbench.generation.motions.params import MotionError
from simbench.generation.scene_tables import REQUIRED, Section, SequenceSpec, parse_sequence
from simbench.generation.subject import MAX_DEVIATION, MAX_LOOSE_CLOTHING, STATURE_LIMITS_M
from tracker.camera import intrinsics_from_fovy, look_at, project_cam, world_to_cam
from tracker.errors import InputError
from tracker.tomlfile import read_toml
from tracker.skeleton import SKELETONS, Proportions, keypoint_offsets, skeleton

TEXTURES = ("plain", "stripes", "loose-plaid")
# How the subject's surface is made: rigid flesh ellipsoids (the tracker's own model family) or one
# skinned, watertight mesh around the skeleton (simbench.generation.skin_mesh).
BODY_SURFACES = ("geoms", "skinned")
# A skinned subject may wear a loose garment layer over its shirt and trousers (simbench.generation.garment).
GARMENTS = ("none", "loose")
# Real photographs shipped inside scikit-image (no download); grey ones are tinted when used.
PHOTOS = ("astronaut", "coffee", "rocket", "chelsea", "motorcycle", "brick", "grass", "gravel",
          "camera", "coins", "page", "text")
BACKGROUNDS = ("collage", "procedural", "black") + PHOTOS
FLOORS = ("checker", "procedural", "none") + PHOTOS

# The subject model's stature limits, rounded inwards to whole millimetres for the message.
_STATURE_MM = (math.ceil(STATURE_LIMITS_M[0] * 1000) / 1000, math.floor(STATURE_LIMITS_M[1] * 1000) / 1000)
# Rest-pose pelvis height as a fraction of stature (hip-joint line, tracker.skeleton's table).
_PELVIS_HEIGHT = 0.530


@dataclass(frozen=True)
class CameraSpec:
    """Pinhole camera: either a vertical field of view or explicit intrinsics (pixels).

    position / look_at: (3,) world metres. jitter_position_m: per-axis standard deviation of the
    per-seed camera displacement; jitter_angle_deg: standard deviation of the per-seed rotation of
    the viewing direction. znear / zfar: clipping distances, metres.
    """

    fovy_deg: float | None
    intrinsics: tuple[float, float, float, float] | None  # fx, fy, cx, cy
    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    jitter_position_m: float
    jitter_angle_deg: float
    znear: float
    zfar: float

    def K(self, image_size: tuple[int, int]) -> np.ndarray:
        """(3, 3) intrinsic matrix, pixels."""
        if self.intrinsics is not None:
            fx, fy, cx, cy = self.intrinsics
            return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return intrinsics_from_fovy(math.radians(self.fovy_deg), image_size)

    def T_cam_world(self) -> np.ndarray:
        """(4, 4) world->camera transform of the nominal (unjittered) camera."""
        return look_at(np.array(self.position), np.array(self.look_at))


@dataclass(frozen=True)
class SubjectSpec:
    """Who is tracked: body model, stature range (metres), symmetric length / flesh variation
    (fractions, e.g. 0.05 = +-5 %), clothing texture, loose clothing (girth inflation of clothed
    flesh, fraction), facing yaw (degrees, 0 = facing +x), position: (x, y) of the pelvis (or
    arm8's torso) on the floor, metres, body: the surface rendered (one of BODY_SURFACES), and
    garment: a loose cloth layer over a skinned body (GARMENTS; 'loose' inflates by loose_clothing
    as a swaying shell instead of inflating the flesh)."""

    model: str
    stature_range: tuple[float, float]
    length_variation: float
    flesh_variation: float
    texture: str
    loose_clothing: float
    facing_deg: float
    position: tuple[float, float]
    body: str = "geoms"
    garment: str = "none"


@dataclass(frozen=True)
class MotionEntry:
    """One [[motion]] segment as written: primitive `name`, start and duration (seconds), params."""

    name: str
    start_s: float
    duration_s: float
    params: Mapping[str, Any]


@dataclass(frozen=True)
class ClutterSpec:
    """Surroundings: textured backdrop, floor, `props` textured boxes/cylinders, a bright pillar.

    backdrop_distance_m: distance of the backdrop behind the subject along the viewing direction.
    """

    background: str
    floor: str
    props: int
    pillar: bool
    backdrop_distance_m: float


@dataclass(frozen=True)
class LightingSpec:
    """uneven: strong off-axis key light with fall-off; specular: glossy clothing; shadows: shadow maps."""

    uneven: bool
    specular: bool
    shadows: bool
    intensity: float


@dataclass(frozen=True)
class RenderSpec:
    """multisample: 4x MSAA (off by default: it doubles the CPU render time on llvmpipe)."""

    multisample: bool


@dataclass(frozen=True)
class NoiseSpec:
    """Image degradation. sigma: Gaussian pixel noise, 8-bit levels; motion_blur: shutter as a
    fraction of the frame interval (0 = off), rendered as `blur_samples` averaged sub-frames."""

    sigma: float
    motion_blur: float
    blur_samples: int


@dataclass(frozen=True)
class InitSpec:
    """click_noise_px: standard deviation of the simulated user's first-frame clicks, pixels."""

    click_noise_px: float


@dataclass(frozen=True)
class OutputsSpec:
    """Extra per-frame outputs: masks/ (subject mask), depth/ (metric depth), parts/ (body index),
    flow/ (true forward image motion from the previous frame, simbench.generation.gt_flow; on by default)."""

    masks: bool
    depth: bool
    parts: bool
    flow: bool = True


@dataclass(frozen=True)
class PhysicsSpec:
    """enabled: the scripted motion is tracked by a MuJoCo simulation (contacts, gravity)."""

    enabled: bool


@dataclass(frozen=True)
class SceneSpec:
    """A whole scene. `source` is the file it was read from (for error messages)."""

    name: str
    description: str
    source: str
    sequence: SequenceSpec
    camera: CameraSpec
    subject: SubjectSpec
    motion: tuple[MotionEntry, ...]
    clutter: ClutterSpec
    lighting: LightingSpec
    render: RenderSpec
    noise: NoiseSpec
    init: InitSpec
    outputs: OutputsSpec
    physics: PhysicsSpec


_SECTIONS = ("description", "sequence", "camera", "subject", "motion", "clutter", "lighting", "render",
             "noise", "init", "outputs", "physics")


def _camera(s: Section) -> CameraSpec:
    fovy = s.number("fovy_deg", None, 5.0, 150.0)
    fx, fy, cx, cy = (s.number(k, None, -1e5, 1e5) for k in ("fx", "fy", "cx", "cy"))
    given = [v is not None for v in (fx, fy, cx, cy)]
    if any(given) and not all(given):
        missing = [k for k, g in zip(("fx", "fy", "cx", "cy"), given) if not g]
        raise s.error(missing[0], "fx, fy, cx and cy together (or fovy_deg alone)")
    if fovy is not None and any(given):
        raise s.error("fovy_deg", "either fovy_deg or fx/fy/cx/cy, not both")
    if fovy is None and not any(given):
        raise s.error("fovy_deg", "required: fovy_deg or fx/fy/cx/cy")
    if any(given) and (fx <= 0 or fy <= 0):
        raise s.error("fx" if fx <= 0 else "fy", "a positive focal length in pixels", fx if fx <= 0 else fy)
    position = s.vector("position", REQUIRED, 3)
    target = s.vector("look_at", REQUIRED, 3)
    jitter = s.take("jitter", {})
    j = Section(jitter, s.source, f"{s.name}.jitter")
    jpos = j.number("position_m", 0.0, 0.0, 1.0)
    jang = j.number("angle_deg", 0.0, 0.0, 20.0)
    j.done()
    znear = s.number("znear", 0.05, 0.001, 10.0, lo_open=True)
    zfar = s.number("zfar", 50.0, 0.1, 1e4)
    if zfar <= znear:
        raise s.error("zfar", f"greater than znear ({znear:g})", zfar)
    d = np.subtract(target, position)
    if np.linalg.norm(d) < 1e-6:
        raise s.error("look_at", "a point different from camera.position", list(target))
    if np.linalg.norm(np.cross(d / np.linalg.norm(d), [0.0, 0.0, 1.0])) < 1e-3:
        raise s.error("look_at", "a point not straight above or below the camera (image 'up' is world z)")
    s.done()
    intr = (fx, fy, cx, cy) if any(given) else None
    return CameraSpec(fovy, intr, position, target, jpos, jang, znear, zfar)


def _subject(s: Section) -> SubjectSpec:
    model = s.choice("model", REQUIRED, tuple(SKELETONS))
    stature = s.vector("stature_range", [1.65, 1.85], 2, *_STATURE_MM)
    if stature[0] > stature[1]:
        raise s.error("stature_range", "[min, max] with min <= max", list(stature))
    length = s.number("length_variation", 0.05, 0.0, MAX_DEVIATION)
    flesh = s.number("flesh_variation", 0.05, 0.0, MAX_DEVIATION)
    texture = s.choice("texture", "plain", TEXTURES)
    loose = s.number("loose_clothing", 0.0, 0.0, MAX_LOOSE_CLOTHING)
    facing = s.number("facing_deg", 0.0, -360.0, 360.0)
    position = s.vector("position", [0.0, 0.0], 2, -20.0, 20.0)
    body = s.choice("body", "geoms", BODY_SURFACES)
    garment = s.choice("garment", "none", GARMENTS)
    if garment != "none" and body != "skinned":
        raise s.error("garment", 'none unless body = "skinned" (the geoms subject inflates its flesh instead)', garment)
    if garment != "none" and loose == 0.0:
        raise s.error("garment", "none when loose_clothing is 0 (it sets the garment's looseness)", garment)
    if "root_tz" not in skeleton(model).dof_names:
        # A fixed-torso model (arm8) stands where its skeleton puts it, facing +x.
        if facing != 0.0:
            raise s.error("facing_deg", f"0 for {model} (its torso is fixed, facing +x)", facing)
        if position != (0.0, 0.0):
            raise s.error("position", f"[0, 0] for {model} (its torso is fixed)", list(position))
    s.done()
    return SubjectSpec(model, stature, length, flesh, texture, loose, facing, position, body, garment)


def _motion(entries: Any, source: str, model: str, duration_s: float) -> tuple[MotionEntry, ...]:
    if not isinstance(entries, list) or not entries:
        raise InputError(source, "motion", "one or more [[motion]] tables")
    out = []
    for i, e in enumerate(entries):
        if isinstance(e, dict) and e.get("kind", "primitive") != "primitive":
            out.append(_recorded_motion(e, source, model, duration_s, i))
            continue
        s = Section({k: v for k, v in e.items() if k != "kind"} if isinstance(e, dict) else e, source, f"motion[{i}]")
        name = s.text("name", REQUIRED)
        start = s.number("start_s", 0.0, 0.0, duration_s)
        dur = s.number("duration_s", duration_s - start, 0.0, 600.0, lo_open=True)
        params = s.take("params", {})
        if not isinstance(params, dict):
            raise s.error("params", "a TOML table of the primitive's parameters", params)
        s.done()
        prim = PRIMITIVES.get(name)
        if prim is None:
            raise s.error("name", f"one of {', '.join(sorted(PRIMITIVES))}", name)
        if model not in prim.models:
            raise s.error("name", f"a primitive for {model} ({name!r} supports {', '.join(prim.models)})", name)
        try:
            resolved = prim.resolve(params)
        except MotionError as exc:
            raise InputError(source, f"motion[{i}].{exc.field}", exc.allowed) from None
        dofs = skeleton(model).dof_names
        for key in ("arm", "leg"):
            side = resolved.get(key)
            if side is not None and not any(n.startswith(side[0] + "_") for n in dofs):
                raise InputError(source, f"motion[{i}].params.{key}", f"a side that {model} has, got {side!r}")
        if start + dur > duration_s + 1e-9:
            raise s.error("duration_s", f"a segment ending by sequence.duration_s ({duration_s:g} s)", dur)
        out.append(MotionEntry(name, start, dur, resolved))
    return tuple(out)


def _recorded_motion(e: dict, source: str, model: str, duration_s: float, i: int) -> MotionEntry:
    """A [[motion]] of kind "bvh" (simbench.generation.motions.bvh_source): a motion capture clip."""
    from simbench.generation.motions.bvh_source import parse_entry

    if e.get("kind") != "bvh":
        raise InputError(source, f"motion[{i}].kind", f"'primitive' (the default) or 'bvh', got {e.get('kind')!r}")
    try:
        start, dur, params = parse_entry(e, source, model, duration_s)
    except MotionError as exc:
        raise InputError(source, f"motion[{i}].{exc.field}", exc.allowed) from None
    return MotionEntry("bvh", start, dur, params)


def _clutter(s: Section) -> ClutterSpec:
    bg = s.choice("background", "black", BACKGROUNDS)
    floor = s.choice("floor", "none" if bg == "black" else "checker", FLOORS)
    props = s.integer("props", 0, 0, 24)
    pillar = s.boolean("pillar", False)
    dist = s.number("backdrop_distance_m", 1.5, 0.3, 20.0)
    s.done()
    return ClutterSpec(bg, floor, props, pillar, dist)


def _lighting(s: Section) -> LightingSpec:
    out = LightingSpec(s.boolean("uneven", False), s.boolean("specular", False), s.boolean("shadows", False),
                       s.number("intensity", 1.0, 0.05, 10.0))
    s.done()
    return out


def _noise(s: Section) -> NoiseSpec:
    out = NoiseSpec(s.number("sigma", 0.0, 0.0, 50.0), s.number("motion_blur", 0.0, 0.0, 1.0),
                    s.integer("blur_samples", 4, 2, 16))
    s.done()
    return out


def rest_keypoints_world(subject: SubjectSpec, stature: float) -> np.ndarray:
    """(J, 3) world joints of the subject standing at rest at its scene position (world metres).

    With all joint angles zero every body frame is parallel to the world's (up to the facing yaw),
    so the keypoints are sums of metric offsets; used to check that the camera sees the subject.
    """
    spec = skeleton(subject.model)
    props = Proportions(stature=stature)
    kp = keypoint_offsets(spec, props)
    origin: dict[str, np.ndarray] = {}
    for b in spec.bodies:
        if b.parent is None:
            base = np.asarray(spec.base_pos, float) * stature
            if any(j.name == "root_tz" for j in b.joints):
                base = np.array([0.0, 0.0, _PELVIS_HEIGHT * stature])
            origin[b.name] = base
        else:
            origin[b.name] = origin[b.parent] + np.asarray(b.pos, float) * stature
    local = np.array([origin[k.body] + off for k, off in zip(spec.keypoints, kp)])
    yaw = math.radians(subject.facing_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return local @ Rz.T + np.array([subject.position[0], subject.position[1], 0.0])


def view_problem(K: np.ndarray, T_cam_world: np.ndarray, image_size: tuple[int, int],
                 joints_world: np.ndarray, znear: float) -> str | None:
    """None if every joint (J, 3, world) is in front of the camera and inside the image, else why."""
    p_cam = world_to_cam(T_cam_world, joints_world)
    if np.any(p_cam[:, 2] <= znear):
        return "the subject is behind the camera or closer than znear; place the camera in front of the subject"
    uv = project_cam(K, p_cam)
    w, h = image_size
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    if not np.all(inside):
        return f"the whole subject in view ({int((~inside).sum())} joints fall outside the {w}x{h} image)"
    return None


def parse_scene(data: dict, source: str, name: str) -> SceneSpec:
    """Validate the parsed TOML `data` (from `source`) into a SceneSpec called `name`."""
    extra = sorted(set(data) - set(_SECTIONS))
    if extra:
        raise InputError(source, extra[0], f"unknown section; allowed are {', '.join(_SECTIONS)}")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise InputError(source, "description", f"a string, got {desc!r}")
    sec = lambda key: Section(data.get(key, {}), source, key)  # noqa: E731
    if "sequence" not in data:
        raise InputError(source, "sequence", "required section is missing")
    if "camera" not in data:
        raise InputError(source, "camera", "required section is missing")
    if "subject" not in data:
        raise InputError(source, "subject", "required section is missing")
    sequence = parse_sequence(sec("sequence"))
    camera = _camera(sec("camera"))
    subject = _subject(sec("subject"))
    motion = _motion(data.get("motion"), source, subject.model, sequence.duration_s)
    clutter = _clutter(sec("clutter"))
    lighting = _lighting(sec("lighting"))
    r = sec("render")
    render = RenderSpec(r.boolean("multisample", False))
    r.done()
    noise = _noise(sec("noise"))
    i = sec("init")
    init = InitSpec(i.number("click_noise_px", 0.0, 0.0, 20.0))
    i.done()
    o = sec("outputs")
    outputs = OutputsSpec(o.boolean("masks", False), o.boolean("depth", False), o.boolean("parts", False),
                          o.boolean("flow", True))
    o.done()
    p = sec("physics")
    physics = PhysicsSpec(p.boolean("enabled", False))
    p.done()

    K = camera.K(sequence.image_size)
    for stature in subject.stature_range:
        why = view_problem(K, camera.T_cam_world(), sequence.image_size,
                           rest_keypoints_world(subject, stature), camera.znear)
        if why:
            raise InputError(source, "camera.position", why)
    return SceneSpec(name, desc, source, sequence, camera, subject, motion, clutter, lighting, render,
                     noise, init, outputs, physics)


def load_scene_file(path: str | Path) -> SceneSpec:
    """Read and validate the scene file `path`; its name is the file's stem."""
    path = Path(path)
    return parse_scene(read_toml(path, "scene .toml file"), str(path), path.stem)
