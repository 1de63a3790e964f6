"""The generator pipeline: scene spec + seed -> a complete sequence folder (or none at all).

Steps: draw the subject ('subject' stream), synthesise the scripted motion ('motion'), optionally
track it with physics, place the jittered camera ('camera') and check it sees the subject, lay out
the clutter ('clutter'), then render frame by frame while PNGs are encoded in background threads,
computing the ground truth (joints, projections, depth-buffer visibility and, unless the scene turns
it off, the true forward flow of every pixel: simbench.generation.gt_flow) as it goes; pixel noise
and the first-frame click noise come from 'noise'. Everything is written inside
simbench.atomic.staging_dir, so an interrupted run leaves no folder behind.

Same scene + seed -> identical gt.npz and init.json (and identical frames on the same renderer).
"""

from __future__ import annotations

import importlib.metadata
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numba
import numpy as np
from scipy.special import ndtri
from tqdm import tqdm

from simbench.generation import textures
from simbench.atomic import staging_dir
from simbench.generation.bodies import load_model
from simbench.generation.clutter import Prop, SweptVolume, layout_clutter, swept_volume
from simbench.generation.garment import Garment, garment_shell, sway
from simbench.generation.gt_flow import pixel_rays, skinned_flow, true_flow
from simbench.generation.motions import MotionError, MotionSegment, synthesize
from simbench.generation.render import SceneRenderer, joint_visibility
from simbench.generation.scene import SceneSpec, view_problem
from simbench.generation.scenes import load_scene
from simbench.seeding import rng
from simbench.generation.skin_mesh import SkinMesh, bind_qpos, build_skin_mesh, draw_build
from simbench.generation.skin_render import SkinnedSceneRenderer, mesh_joint_visibility
from simbench.generation.skinning import deform, vertex_normals
from simbench.sequence import GroundTruth, SequenceWriter, init_json, meta_json, subject_ground_truth
from simbench.generation.subject import draw_proportions
from tracker.camera import Camera, look_at, project_cam
from tracker.errors import InputError
from tracker.skeleton import Proportions, SkeletonSpec, body_geometry, skeleton

_BACKGROUND_GREY = (70, 70, 70)


@dataclass(frozen=True)
class Kinematics:
    """World poses over a trajectory. joints_world: (T, J, 3) metres; geom_pos: (T, B, 3) metres;
    geom_rot: (T, B, 3, 3) flesh-ellipsoid axes (columns) in world coordinates; B in skeleton body order."""

    joints_world: np.ndarray
    geom_pos: np.ndarray
    geom_rot: np.ndarray


@dataclass(frozen=True)
class SequencePlan:
    """Everything drawn for one (scene, seed) before rendering.

    qpos: (T, nq); model: the subject's MuJoCo model; semi_axes: (B, 3) metres; body_textures: B images (shared per garment);
    volume: space the subject sweeps; clutter: props in the world; skin: the skinned surface
    when the scene's subject is `body = "skinned"`, else None (flesh ellipsoids are rendered);
    garment: its loose garment when the scene asks (`garment = "loose"`), and garment_track
    (T, G, 3): the garment's swaying world vertices in every frame.
    """

    scene: SceneSpec
    seed: int
    spec: SkeletonSpec
    props: Proportions
    qpos: np.ndarray
    model: mujoco.MjModel
    kin: Kinematics
    semi_axes: np.ndarray
    camera: Camera
    volume: SweptVolume
    clutter: tuple[Prop, ...]
    body_textures: tuple[np.ndarray, ...]
    skin: SkinMesh | None = None
    garment: Garment | None = None
    garment_track: np.ndarray | None = None


class _Poser:
    """MuJoCo forward kinematics of one subject: qpos -> keypoint sites and flesh geom poses."""

    def __init__(self, spec: SkeletonSpec, model: mujoco.MjModel):
        self.model, self.data = model, mujoco.MjData(model)
        self.sites = [model.site(k.name).id for k in spec.keypoints]
        self.geoms = [model.geom(f"{b.name}_flesh").id for b in spec.bodies]

    def __call__(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        return (self.data.site_xpos[self.sites].copy(), self.data.geom_xpos[self.geoms].copy(),
                self.data.geom_xmat[self.geoms].reshape(-1, 3, 3).copy())

    def trajectory(self, qpos: np.ndarray) -> Kinematics:
        out = [self(q) for q in qpos]
        return Kinematics(*(np.stack(a) for a in zip(*out)))


def _jittered_camera(scene: SceneSpec, r: np.random.Generator) -> Camera:
    """The scene camera moved by its per-seed jitter: position noise, then yaw/pitch of the view."""
    cam = scene.camera
    eye = np.array(cam.position) + r.normal(0.0, cam.jitter_position_m, 3)
    d = np.array(cam.look_at) - np.array(cam.position)
    yaw, pitch = r.normal(0.0, math.radians(cam.jitter_angle_deg), 2)
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]])
    horiz = math.hypot(d[0], d[1])
    elev = math.atan2(d[2], horiz) + pitch
    n = np.linalg.norm(d)
    d = np.array([d[0] / horiz * math.cos(elev), d[1] / horiz * math.cos(elev), math.sin(elev)]) * n
    size = scene.sequence.image_size
    return Camera(cam.K(size), look_at(eye, eye + d), size)


def _check_view(scene: SceneSpec, camera: Camera, joints_world: np.ndarray, seed: int) -> None:
    """InputError unless every joint is in front of the camera in every frame and frame 0 is fully in view."""
    zmin = camera.world_to_cam(joints_world)[..., 2].min(axis=1)
    bad = np.flatnonzero(zmin <= scene.camera.znear)
    if bad.size:
        raise InputError(scene.source, "camera.position",
                         f"a camera in front of the subject in every frame (seed {seed}: behind it at frame {bad[0]})")
    why = view_problem(camera.K, camera.T_cam_world, camera.image_size, joints_world[0], scene.camera.znear)
    if why:
        raise InputError(scene.source, "camera.position", f"{why} (seed {seed}, frame 0)")


def skin_mesh(spec: SkeletonSpec, model: mujoco.MjModel, rng_build: np.random.Generator,
              semi_axes: np.ndarray | None = None) -> SkinMesh:
    """The skinned surface of the subject `model`, meshed in the bind pose, with a Build drawn
    from `rng_build`; semi_axes (B, 3): the flesh to wrap (default: the model's flesh geoms)."""
    data = mujoco.MjData(model)
    data.qpos[:] = bind_qpos(spec)
    mujoco.mj_kinematics(model, data)
    geoms = [model.geom(f"{b.name}_flesh").id for b in spec.bodies]
    bodies = [model.body(b.name).id for b in spec.bodies]
    semi_axes = model.geom_size[geoms] if semi_axes is None else semi_axes
    return build_skin_mesh(spec, data.geom_xpos[geoms], data.geom_xmat[geoms].reshape(-1, 3, 3),
                           semi_axes, data.xpos[bodies], draw_build(rng_build))


def _garment_track(garment: Garment, kin: Kinematics, fps: float) -> np.ndarray:
    """(T, G, 3) the garment skinned to every frame, then swayed (simbench.generation.garment.sway)."""
    targets = np.stack([deform(garment.mesh, p, r) for p, r in zip(kin.geom_pos, kin.geom_rot)])
    normals = np.stack([vertex_normals(v, garment.mesh.faces) for v in targets])
    return sway(targets, normals, garment.offsets, fps)


def plan_sequence(scene: SceneSpec, seed: int) -> SequencePlan:
    """Draw subject, motion, camera and clutter for `scene` and `seed` (no rendering)."""
    spec = skeleton(scene.subject.model)
    sub = scene.subject
    props = draw_proportions(rng(seed, "subject"), stature_range=sub.stature_range,
                             length_variation=sub.length_variation, flesh_variation=sub.flesh_variation,
                             loose_clothing=sub.loose_clothing)
    segments = [MotionSegment(m.name, m.start_s, m.duration_s, m.params) for m in scene.motion]
    seq = scene.sequence
    try:
        qpos = synthesize(spec, props, segments, seq.fps, seq.num_frames, rng(seed, "motion"),
                          facing_yaw=math.radians(sub.facing_deg), origin_xy=sub.position)
    except MotionError as exc:
        raise InputError(scene.source, f"motion.{exc.field}", exc.allowed) from None
    model = load_model(spec, props)
    if scene.physics.enabled:
        from simbench.generation.physics import simulate  # physics is optional: MuJoCo stepping costs time

        qpos = simulate(model, qpos, seq.fps)
    poser = _Poser(spec, model)
    kin = poser.trajectory(qpos)
    camera = _jittered_camera(scene, rng(seed, "camera"))
    _check_view(scene, camera, kin.joints_world, seed)
    volume = swept_volume(kin.joints_world, camera)
    clutter = layout_clutter(scene.clutter, camera, volume, rng(seed, "clutter"))
    garments = textures.clothing(sub.texture, rng(seed, "subject", "texture"))
    body_textures = tuple(garments[textures.GARMENT_OF_GROUP[b.group]] for b in spec.bodies)
    semi_axes = model.geom_size[poser.geoms].copy()
    skin = garment = track = None
    if sub.body == "skinned":
        flesh = None
        if sub.garment == "loose":
            # The garment, not the flesh, is loose: the same draws without the girth inflation.
            bare = draw_proportions(rng(seed, "subject"), stature_range=sub.stature_range,
                                    length_variation=sub.length_variation, flesh_variation=sub.flesh_variation)
            geo = body_geometry(spec, bare)
            flesh = np.array([geo[b.name].flesh_semi_axes for b in spec.bodies])
        # The build has its own sub-stream: a geoms scene and its skinned twin draw the same subject.
        skin = skin_mesh(spec, model, rng(seed, "subject", "build"), flesh)
        if flesh is not None:
            garment = garment_shell(spec, skin, flesh, vertex_normals(skin.vertices, skin.faces), sub.loose_clothing)
            track = _garment_track(garment, kin, seq.fps)
    return SequencePlan(scene, seed, spec, props, qpos, model, kin, semi_axes, camera, volume, clutter, body_textures,
                        skin, garment, track)


def build_renderer(plan: SequencePlan, *, composite: bool = True) -> SceneRenderer:
    """The SceneRenderer of a plan (lights aimed at the middle of the subject's swept volume);
    composite=False renders the full scene every frame (the benchmark's bare-render baseline)."""
    scene = plan.scene
    target = np.array([*plan.volume.center_xy, 0.55 * plan.volume.top])
    bg = (0, 0, 0) if scene.clutter.background == "black" else _BACKGROUND_GREY
    kw = dict(multisample=scene.render.multisample, znear=scene.camera.znear, zfar=scene.camera.zfar,
              background_rgb=bg, composite=composite)
    if plan.skin is None:
        return SceneRenderer(plan.camera, plan.semi_axes, list(plan.body_textures), plan.clutter, scene.lighting,
                             target, **kw)
    return SkinnedSceneRenderer(plan.camera, plan.skin, list(plan.body_textures), plan.clutter, scene.lighting,
                                target, garment=None if plan.garment is None else plan.garment.mesh, **kw)


def allowed_front(spec: SkeletonSpec) -> np.ndarray:
    """(J, B) bool: the bodies whose flesh may enclose joint j without hiding it: the joint's own
    body, its parent and its children (a joint centre sits inside the flesh on both sides)."""
    names = [b.name for b in spec.bodies]
    out = np.zeros((len(spec.keypoints), len(names)), bool)
    for j, k in enumerate(spec.keypoints):
        body = spec.body(k.body)
        near = {body.name, body.parent} | {b.name for b in spec.bodies if b.parent == body.name}
        out[j] = [n in near for n in names]
    return out


def _render(renderer: SceneRenderer, plan: SequencePlan, poser: _Poser, t: int, parts: bool):
    """(rgb, FrameRender) of frame t; rgb is averaged over the shutter when the scene asks for
    motion blur (sub-frame poses interpolated in qpos), depth and parts are those at time t."""
    noise = plan.scene.noise
    track = plan.garment_track
    cloth = {} if track is None else {"garment": track[t]}
    frame = renderer.render(plan.kin.geom_pos[t], plan.kin.geom_rot[t], parts=parts, **cloth)
    if noise.motion_blur <= 0:
        return frame.rgb, frame
    T = plan.qpos.shape[0]
    acc = np.zeros(frame.rgb.shape, float)
    for s in np.linspace(-0.5, 0.5, noise.blur_samples) * noise.motion_blur:
        x = float(np.clip(t + s, 0, T - 1))
        i = min(int(x), T - 2) if T > 1 else 0
        w = x - i
        q = plan.qpos[i] if T == 1 else (1 - w) * plan.qpos[i] + w * plan.qpos[i + 1]
        _, gp, gr = poser(q)
        if track is not None:
            cloth = {"garment": track[i] if T == 1 else (1 - w) * track[i] + w * track[i + 1]}
        acc += renderer.render(gp, gr, **cloth).rgb
    return np.clip(np.rint(acc / noise.blur_samples), 0, 255).astype(np.uint8), frame


# Standard-normal quantiles at 65536 equally likely levels: indexing it with uniform 16-bit
# integers draws Gaussian noise (tails cut at 4.3 sigma) three times faster than standard_normal.
_GAUSS_QUANTILES = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)


@dataclass(frozen=True)
class _PixelNoise:
    """Gaussian pixel noise of frame t (sigma in 8-bit levels) from its own 'noise' sub-stream, so
    frames can be noised in any order, in writer threads, with the same result."""

    sigma: float
    seed: int
    t: int

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        u = rng(self.seed, "noise", "pixels", str(self.t)).integers(0, 65536, rgb.shape, dtype=np.uint16)
        out = np.empty(rgb.shape, np.uint8)
        _noise_kernel(np.ascontiguousarray(rgb, dtype=np.uint8), u, _GAUSS_QUANTILES, np.float32(self.sigma), out)
        return out


@numba.njit(cache=True, nogil=True)
def _noise_kernel(rgb, u, quantiles, sigma, out) -> None:
    """out <- rgb + sigma * quantiles[u], rounded to nearest and clipped to 0..255, in float32
    one step at a time (the same roundings as the array expression it replaces)."""
    a, b, o = rgb.reshape(-1), u.reshape(-1), out.reshape(-1)
    for i in range(a.size):
        x = quantiles[b[i]] * sigma
        x += np.float32(a[i])
        x += np.float32(0.5)                    # round to nearest when truncating to uint8
        o[i] = np.uint8(min(max(x, np.float32(0.0)), np.float32(255.0)))


def generate(scene_spec: SceneSpec, out_dir: str | Path, seed: int, force: bool = False,
             progress: bool = True) -> Path:
    """Generate the sequence folder `out_dir` for `scene_spec` and `seed`; returns its path.

    An existing `out_dir` is an InputError unless `force` (then it is replaced only on success).
    """
    out = Path(out_dir)
    if out.exists() and not force:
        raise InputError(out, "--out", "a folder that does not exist yet (pass --force to replace it)")
    scene = scene_spec
    plan = plan_sequence(scene, seed)
    renderer = build_renderer(plan)
    poser = _Poser(plan.spec, plan.model)
    spec, cam, T, skin = plan.spec, plan.camera, plan.qpos.shape[0], plan.skin
    front = allowed_front(spec)
    want_flow = scene.outputs.flow and T > 1
    want_parts = scene.outputs.masks or scene.outputs.parts or want_flow
    rays = pixel_rays(cam.K, cam.image_size) if want_flow else None
    joints_cam = cam.world_to_cam(plan.kin.joints_world)
    joints_2d = project_cam(cam.K, joints_cam)
    visible = np.zeros(joints_cam.shape[:2], bool)
    R = cam.R
    with staging_dir(out, force=force) as tmp:
        with SequenceWriter(tmp, masks=scene.outputs.masks, depth=scene.outputs.depth,
                            parts=scene.outputs.parts, flow=want_flow) as writer:
            for t in tqdm(range(T), desc=f"generate {scene.name}", unit="frame", disable=not progress, leave=False):
                rgb, frame = _render(renderer, plan, poser, t, want_parts)
                if skin is None:
                    centers = cam.world_to_cam(plan.kin.geom_pos[t])
                    rots = np.einsum("ij,bjk->bik", R, plan.kin.geom_rot[t])
                    visible[t] = joint_visibility(frame.depth, cam.K, joints_cam[t], centers, rots, plan.semi_axes,
                                                  front)
                else:
                    visible[t] = mesh_joint_visibility(frame.depth, cam.K, joints_cam[t], frame.vertices_cam,
                                                       renderer.faces, renderer.face_part, front, renderer.closed_faces)
                noise = _PixelNoise(scene.noise.sigma, seed, t) if scene.noise.sigma > 0 else None
                writer.write_frame(t, rgb, depth=frame.depth, parts=frame.parts, postprocess=noise)
                if want_flow and skin is not None and t > 0:
                    # The skinned surface's flow of frame t-1's pixels to t needs both frames' vertices.
                    writer.write_flow(t, lambda tri=prev.triangles, a=prev.vertices_cam, b=frame.vertices_cam: skinned_flow(
                        tri, cam.K, a, b, renderer.faces, rays))
                prev = frame
                if want_flow and skin is None and t + 1 < T:
                    # The flow of frame t's pixels to t + 1 (flow/ file t + 1), computed in a writer
                    # thread from this frame's depth and part map and the part poses of t and t + 1.
                    kin = plan.kin
                    writer.write_flow(t + 1, lambda d=frame.depth, pm=frame.parts, i=t: true_flow(
                        d, pm, cam.K, cam.T_cam_world, cam.T_cam_world, kin.geom_pos[i], kin.geom_rot[i],
                        kin.geom_pos[i + 1], kin.geom_rot[i + 1], rays))
            clicks = joints_2d[0] + rng(seed, "noise", "clicks").normal(0.0, scene.init.click_noise_px, joints_2d[0].shape)
            writer.write_init(init_json(body_model=spec.name, joint_names=spec.joint_names, joints_2d=clicks,
                                        click_noise_px=scene.init.click_noise_px))
            writer.write_meta(meta_json(
                scene=scene.name, seed=seed, fps=scene.sequence.fps, num_frames=T, image_size=cam.image_size,
                K=cam.K, T_cam_world=cam.T_cam_world, body_model=spec.name, joint_names=spec.joint_names,
                dof_names=spec.dof_names, limbs=spec.limbs, renderer=renderer.info.as_json(),
                version=importlib.metadata.version("simbench")))
            writer.write_ground_truth(GroundTruth(
                qpos=plan.qpos, joints_world=plan.kin.joints_world, joints_cam=joints_cam, joints_2d=joints_2d,
                visible=visible, dof_names=spec.dof_names, joint_names=spec.joint_names,
                **subject_ground_truth(plan.props, tuple(b.name for b in spec.bodies))))
    return out


def generate_first_frames(scene_name: str, out_dir: str | Path, num_frames: int, seed: int,
                          force: bool = False) -> Path:
    """The first `num_frames` frames of built-in scene `scene_name` (its duration shortened), for
    benchmarks and tests that need a few real frames rather than a whole sequence."""
    scene = load_scene(scene_name)
    seq = dataclasses.replace(scene.sequence, duration_s=num_frames / scene.sequence.fps)
    return generate(dataclasses.replace(scene, sequence=seq), out_dir, seed, force=force, progress=False)
