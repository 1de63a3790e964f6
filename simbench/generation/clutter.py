"""Clutter layout: where the backdrop, floor, props and pillar go, and what they look like.

This is pure geometry and texture choice (no GL): `layout_clutter` turns a ClutterSpec, the camera
and the space the subject sweeps during its motion into a tuple of `Prop`s that the renderer
turns into meshes. Props never enter the subject's swept volume and never stand between the
camera and the subject's image region, so clutter can surround the subject but not hide it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simbench.generation import textures
from simbench.generation.scene import PHOTOS, ClutterSpec
from tracker.camera import Camera

_COLOUR_PHOTOS = ("astronaut", "coffee", "rocket", "chelsea", "motorcycle")
_FLOOR_SIZE_M = 14.0
_PILLAR_RADIUS_M = 0.11


@dataclass(frozen=True)
class Prop:
    """One textured object. kind: 'quad' (size = (width, height), in its local x-y plane, normal +z),
    'box' (size = full extents x, y, z) or 'cylinder' (size = (radius, radius, height), axis z).

    pose: (4, 4) local-to-world transform (metres). texture: (h, w, 3) uint8 RGB; uv_repeat: how
    many times the texture repeats across the object. emissive: extra self-lit brightness [0, 1].
    """

    name: str
    kind: str
    size: tuple[float, float, float]
    pose: np.ndarray
    texture: np.ndarray
    uv_repeat: float = 1.0
    emissive: float = 0.0


@dataclass(frozen=True)
class SweptVolume:
    """What the subject occupies over the whole motion: xy centre (2,), xy radius and top height
    (metres, world), and its image bounding box (u0, v0, u1, v1) pixels."""

    center_xy: np.ndarray
    radius: float
    top: float
    bbox: tuple[float, float, float, float]


def swept_volume(points_world: np.ndarray, camera: Camera, margin: float = 0.15) -> SweptVolume:
    """The SweptVolume of subject points (N, 3) world metres (joints of all frames), with `margin`."""
    pts = np.asarray(points_world, float).reshape(-1, 3)
    c = pts[:, :2].mean(axis=0)
    r = float(np.max(np.linalg.norm(pts[:, :2] - c, axis=1))) + margin
    uv = camera.project(pts)
    return SweptVolume(c, r, float(pts[:, 2].max()) + margin,
                       (float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max())))


def _pose(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _yaw(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _surface_texture(name: str, rng: np.random.Generator) -> np.ndarray:
    if name == "procedural":
        return textures.procedural(rng)
    if name == "collage":
        return textures.collage(rng, PHOTOS)
    return textures.tinted_photo(name, rng)


def _view_frame(camera: Camera, vol: SweptVolume) -> tuple[np.ndarray, np.ndarray, float]:
    """Horizontal viewing direction d, lateral direction l (both (3,)), and camera-subject distance."""
    eye = camera.center_world
    d = np.array([vol.center_xy[0] - eye[0], vol.center_xy[1] - eye[1], 0.0])
    dist = float(np.linalg.norm(d))
    d /= dist
    lateral = np.cross([0.0, 0.0, 1.0], d)
    return d, lateral, dist


def _backdrop(spec: ClutterSpec, camera: Camera, vol: SweptVolume, rng: np.random.Generator) -> Prop:
    d, lateral, dist = _view_frame(camera, vol)
    w_img, h_img = camera.image_size
    fx, fy = camera.K[0, 0], camera.K[1, 1]
    depth = dist + vol.radius + spec.backdrop_distance_m
    # Wide and tall enough to fill the view at that depth (with headroom for camera jitter).
    width = 1.6 * depth * w_img / fx
    height = max(1.6 * depth * h_img / fy + abs(camera.center_world[2]), vol.top + 1.0)
    centre = np.array([camera.center_world[0], camera.center_world[1], 0.0]) + d * depth
    centre[2] = height / 2.0 - 0.05
    # Local x = image right (-lateral), local y = world up, so the photo is upright; normal = -d faces the camera.
    R = np.stack([-lateral, np.array([0.0, 0.0, 1.0]), -d], axis=1)
    return Prop("backdrop", "quad", (width, height, 0.0), _pose(R, centre), _surface_texture(spec.background, rng))


def _floor(spec: ClutterSpec, vol: SweptVolume, rng: np.random.Generator) -> Prop:
    if spec.floor == "checker":
        tex, repeat = textures.checker(rng), _FLOOR_SIZE_M / 1.0
    else:
        tex, repeat = _surface_texture(spec.floor, rng), _FLOOR_SIZE_M / 2.0
    centre = np.array([vol.center_xy[0], vol.center_xy[1], 0.0])
    return Prop("floor", "quad", (_FLOOR_SIZE_M, _FLOOR_SIZE_M, 0.0), _pose(np.eye(3), centre), tex, repeat)


def _pillar(camera: Camera, vol: SweptVolume, spec: ClutterSpec, rng: np.random.Generator) -> Prop:
    d, lateral, _ = _view_frame(camera, vol)
    behind = vol.radius + _PILLAR_RADIUS_M + min(0.4, 0.5 * spec.backdrop_distance_m)
    side = rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.45)
    base = np.array([vol.center_xy[0], vol.center_xy[1], 0.0]) + d * behind + lateral * side
    height = vol.top + 1.5
    base[2] = height / 2.0
    white = np.full((8, 8, 3), 245, np.uint8)
    return Prop("pillar", "cylinder", (_PILLAR_RADIUS_M, _PILLAR_RADIUS_M, height), _pose(np.eye(3), base),
                white, 1.0, emissive=0.6)


def _occludes(camera: Camera, vol: SweptVolume, corners: np.ndarray) -> bool:
    """True if any corner (N, 3) is nearer the camera than the subject and the prop's image box
    overlaps the subject's."""
    p = camera.world_to_cam(corners)
    subj_depth = float(camera.world_to_cam(np.array([*vol.center_xy, 1.0]))[2]) - vol.radius
    if np.all(p[:, 2] > subj_depth):
        return False
    if np.any(p[:, 2] <= 0.05):
        return True
    uv = camera.project(corners)
    u0, v0, u1, v1 = vol.bbox
    return not (uv[:, 0].max() < u0 or uv[:, 0].min() > u1 or uv[:, 1].max() < v0 or uv[:, 1].min() > v1)


def _props(spec: ClutterSpec, camera: Camera, vol: SweptVolume, rng: np.random.Generator,
           taken: list[tuple[np.ndarray, float]]) -> list[Prop]:
    """Up to spec.props textured boxes and cylinders on the floor between the subject and the
    backdrop, by rejection sampling (a bounded number of tries, so a crowded view gets fewer)."""
    d, lateral, dist = _view_frame(camera, vol)
    eye_xy = camera.center_world[:2]
    fx, w_img = camera.K[0, 0], camera.image_size[0]
    out: list[Prop] = []
    for _ in range(40 * spec.props):
        if len(out) == spec.props:
            break
        kind = "box" if rng.random() < 0.6 else "cylinder"
        if kind == "box":
            size = (rng.uniform(0.2, 0.7), rng.uniform(0.2, 0.7), rng.uniform(0.3, 1.6))
            footprint = 0.5 * float(np.hypot(size[0], size[1]))
        else:
            r = rng.uniform(0.08, 0.3)
            size = (r, r, rng.uniform(0.4, 1.9))
            footprint = r
        # Anywhere from just before the subject to just before the backdrop, across the view.
        along = rng.uniform(-0.8, vol.radius + spec.backdrop_distance_m - footprint)
        half_w = 0.55 * (dist + along) * w_img / fx
        across = rng.uniform(-half_w, half_w)
        xy = vol.center_xy + d[:2] * along + lateral[:2] * across
        if np.linalg.norm(xy - vol.center_xy) < vol.radius + footprint + 0.1:
            continue
        if np.linalg.norm(xy - eye_xy) < footprint + 0.5:
            continue
        if any(np.linalg.norm(xy - c) < footprint + r_ for c, r_ in taken):
            continue
        R = _yaw(rng.uniform(0, np.pi)) if kind == "box" else np.eye(3)
        centre = np.array([xy[0], xy[1], size[2] / 2.0])
        sx, sy = (size[0], size[1]) if kind == "box" else (2 * size[0], 2 * size[0])
        offs = np.array([[a * sx / 2, b * sy / 2, c * size[2] / 2] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
        corners = offs @ R.T + centre
        if _occludes(camera, vol, corners):
            continue
        src = rng.random()
        if src < 0.6:
            tex = textures.random_crop(textures.tinted_photo(str(rng.choice(PHOTOS)), rng), rng, rng.uniform(0.3, 0.7))
        else:
            tex = textures.procedural(rng, size=256, shapes=30)
        taken.append((xy, footprint))
        out.append(Prop(f"prop{len(out)}", kind, tuple(float(s) for s in size), _pose(R, centre), tex))
    return out


def layout_clutter(spec: ClutterSpec, camera: Camera, vol: SweptVolume, rng: np.random.Generator) -> tuple[Prop, ...]:
    """Every clutter object of the scene for a camera and the subject's swept volume (pure in `rng`)."""
    out: list[Prop] = []
    if spec.background != "black":
        out.append(_backdrop(spec, camera, vol, rng))
    if spec.floor != "none":
        out.append(_floor(spec, vol, rng))
    taken: list[tuple[np.ndarray, float]] = []
    if spec.pillar:
        pillar = _pillar(camera, vol, spec, rng)
        taken.append((pillar.pose[:2, 3], _PILLAR_RADIUS_M))
        out.append(pillar)
    out.extend(_props(spec, camera, vol, rng, taken))
    return tuple(out)
