"""Off-screen rendering of a sequence's world with pyrender: one renderer per process, reused.

The subject's flesh ellipsoids become textured meshes built once per sequence; each frame only
moves their nodes to MuJoCo's geom poses (no scene rebuild). Clutter props (simbench.generation.clutter) and
lights are added once, and the static clutter is rendered only once per sequence (see
SceneRenderer). A frame gives RGB, metric depth (camera-frame z, metres, 0 where nothing
was hit) and, when asked, a part map (index of the body seen at each pixel, -1 elsewhere).

EGL is the default platform (Mesa llvmpipe works on CPU-only machines). Multisampling and shadows
are off unless the scene asks: pyrender always renders into a 4x multisampled framebuffer, which
doubles the CPU render time, so `_SampleCountRenderer` allocates that framebuffer with the sample
count the scene wants, and reads a single-sampled frame straight from it (pyrender would first
copy it whole into a second buffer). Every camera conversion goes through tracker.camera.

`joint_visibility` is the ground-truth visibility rule (see its docstring).
"""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
import pyrender  # noqa: E402
import pyrender.renderer  # noqa: E402
from OpenGL import GL  # noqa: E402

from simbench.generation.clutter import Prop  # noqa: E402
from simbench.generation.scene import LightingSpec  # noqa: E402
from tracker.camera import Camera, look_at, opengl_pose_from_T_cam_world, opengl_projection_params  # noqa: E402

_ELLIPSOID_LAT, _ELLIPSOID_LON = 18, 28


@dataclass(frozen=True)
class RendererInfo:
    """What drew the frames: pyrender platform and the GL strings of the context."""

    backend: str
    gl_vendor: str
    gl_renderer: str

    def as_json(self) -> dict[str, str]:
        return {"backend": self.backend, "gl_vendor": self.gl_vendor, "gl_renderer": self.gl_renderer}


@dataclass(frozen=True)
class FrameRender:
    """One rendered frame. rgb: (H, W, 3) uint8; depth: (H, W) float32 metres, camera z, 0 = empty;
    parts: (H, W) int16 index into the subject's bodies (-1 = not the subject), or None. A skinned
    subject (simbench.generation.skin_render) also gives triangles: (H, W) int32 face of its mesh seen at each
    subject pixel (-1 elsewhere), and vertices / vertices_cam: (V, 3) its mesh's vertices this
    frame, metres, in the world and in the camera frame."""

    rgb: np.ndarray
    depth: np.ndarray
    parts: np.ndarray | None
    triangles: np.ndarray | None = None
    vertices: np.ndarray | None = None
    vertices_cam: np.ndarray | None = None


class _SampleCountRenderer(pyrender.renderer.Renderer):
    """pyrender's Renderer with a configurable multisample count (pyrender hard-codes 4)."""

    samples = 0

    def _configure_main_framebuffer(self):
        real = pyrender.renderer.glRenderbufferStorageMultisample
        samples = self.samples

        def storage(target, _samples, fmt, w, h):
            real(target, samples, fmt, w, h)

        # pyrender calls the GL function through its module namespace; swap it only for this call.
        pyrender.renderer.glRenderbufferStorageMultisample = storage
        try:
            super()._configure_main_framebuffer()
        finally:
            pyrender.renderer.glRenderbufferStorageMultisample = real

    def _read_main_framebuffer(self, scene, flags):
        """pyrender's read-back, minus two full-frame copies when nothing is multisampled.

        pyrender blits its (multisampled) render buffer into a second one before reading; with
        0 samples that blit is an exact copy, so the pixels are read from the render buffer
        itself, and depth is linearised with pyrender's float32 arithmetic on the whole frame
        (no boolean gathers): the same values. A SEG pass returns only the red channel,
        (H, W, 1), the body index, and no depth.
        """
        RF = pyrender.RenderFlags
        if self.samples or flags & (RF.DEPTH_ONLY | RF.RGBA):
            return super()._read_main_framebuffer(scene, flags)
        width, height = self._main_fb_dims
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
        if flags & RF.SEG:
            red = GL.glReadPixels(0, 0, width, height, GL.GL_RED, GL.GL_UNSIGNED_BYTE)
            return np.frombuffer(red, np.uint8).reshape(height, width, 1)[::-1], None
        raw = np.frombuffer(GL.glReadPixels(0, 0, width, height, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT),
                            np.float32).reshape(height, width)[::-1]
        cam = scene.main_camera_node.camera
        zn, zf = cam.znear, cam.zfar
        ndc = np.float32(2.0) * raw - np.float32(1.0)
        if zf is None:
            with np.errstate(divide="ignore"):                  # the far plane's pixels, zeroed below
                depth = np.float32(2 * zn) / (np.float32(1.0) - ndc)
        else:
            depth = np.float32(2.0 * zn * zf) / (np.float32(zf + zn) - ndc * np.float32(zf - zn))
        depth[raw == 1.0] = 0.0
        rgb = GL.glReadPixels(0, 0, width, height, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
        return np.frombuffer(rgb, np.uint8).reshape(height, width, 3)[::-1], depth


_RENDERERS: dict[tuple[int, int, int], pyrender.OffscreenRenderer] = {}


def offscreen_renderer(width: int, height: int, multisample: bool = False) -> pyrender.OffscreenRenderer:
    """The process's OffscreenRenderer for this size and sampling (created once, then reused)."""
    samples = 4 if multisample else 0
    key = (int(width), int(height), samples)
    r = _RENDERERS.get(key)
    if r is None:
        r = pyrender.OffscreenRenderer(width, height)
        r._renderer._delete_main_framebuffer()
        r._renderer.__class__ = _SampleCountRenderer
        r._renderer.samples = samples
        # Tightly packed rows for texture uploads and read-backs: GL's default 4-byte row alignment
        # makes RGB images whose width is not a multiple of 4 shear, and read past their buffer.
        r._platform.make_current()
        try:
            GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
            GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        finally:
            r._platform.make_uncurrent()
        _RENDERERS[key] = r
    return r


def renderer_info(r: pyrender.OffscreenRenderer) -> RendererInfo:
    """Platform and GL vendor/renderer strings of `r`'s context."""
    r._platform.make_current()
    try:
        vendor, name = (GL.glGetString(k).decode() for k in (GL.GL_VENDOR, GL.GL_RENDERER))
    finally:
        r._platform.make_uncurrent()
    return RendererInfo(f"pyrender-{os.environ.get('PYOPENGL_PLATFORM', 'pyglet')}", vendor, name)


# --- meshes with texture coordinates -----------------------------------------------------------

def ellipsoid_mesh(semi_axes, n_lat: int = _ELLIPSOID_LAT, n_lon: int = _ELLIPSOID_LON):
    """(positions, normals, uv, faces) of an ellipsoid with semi-axes (3,) in its own frame.

    A latitude-longitude grid with a duplicated seam column, so u = longitude / 2 pi runs around
    the z axis without a wrap-around smear and v = 1 - polar angle / pi runs from the +z pole (1)
    to the -z pole (0).
    """
    a = np.asarray(semi_axes, float)
    theta = np.linspace(0.0, np.pi, n_lat + 1)
    phi = np.linspace(0.0, 2 * np.pi, n_lon + 1)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    unit = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1).reshape(-1, 3)
    pos = unit * a
    nrm = unit / a
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    uv = np.stack([ph / (2 * np.pi), 1.0 - th / np.pi], axis=-1).reshape(-1, 2)
    idx = np.arange((n_lat + 1) * (n_lon + 1)).reshape(n_lat + 1, n_lon + 1)
    p00, p01, p10, p11 = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    # Counter-clockwise seen from outside (theta grows downwards, phi grows eastwards).
    faces = np.concatenate([np.stack([p00, p10, p11], -1).reshape(-1, 3), np.stack([p00, p11, p01], -1).reshape(-1, 3)])
    return pos, nrm, uv, faces


def _quad(w: float, h: float, repeat: float):
    pos = np.array([[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0], [-w / 2, h / 2, 0]], float)
    # pyrender uploads image row 0 at v = 1: v grows upwards so the texture is upright.
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float) * repeat
    return pos, np.tile([0.0, 0.0, 1.0], (4, 1)), uv, np.array([[0, 1, 2], [0, 2, 3]])


def _box(size):
    parts = []
    sx, sy, sz = size
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(n, u)
            half = np.array([sx, sy, sz]) / 2
            corners = [n * half[axis] + su * u * half[(axis + 1) % 3] + sv * v * half[(axis + 2) % 3]
                       for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            parts.append((np.array(corners), np.tile(n, (4, 1)), np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)))
    pos = np.concatenate([p[0] for p in parts])
    nrm = np.concatenate([p[1] for p in parts])
    uv = np.concatenate([p[2] for p in parts])
    faces = np.concatenate([np.array([[0, 1, 2], [0, 2, 3]]) + 4 * i for i in range(6)])
    return pos, nrm, uv, faces


def _cylinder(radius: float, height: float, n: int = 32):
    phi = np.linspace(0.0, 2 * np.pi, n + 1)
    ring = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], -1)
    bottom = ring * radius + [0, 0, -height / 2]
    top = ring * radius + [0, 0, height / 2]
    pos = np.concatenate([bottom, top])
    nrm = np.concatenate([ring, ring])
    uv = np.concatenate([np.stack([phi / (2 * np.pi), np.zeros_like(phi)], -1),
                         np.stack([phi / (2 * np.pi), np.ones_like(phi)], -1)])
    i = np.arange(n)
    faces = np.concatenate([np.stack([i, i + 1, n + 2 + i], -1), np.stack([i, n + 2 + i, n + 1 + i], -1)])
    # Caps: a centre vertex each, fanned.
    cap_pos = [pos, [[0, 0, -height / 2]], [[0, 0, height / 2]]]
    c_lo, c_hi = 2 * (n + 1), 2 * (n + 1) + 1
    cap_faces = [faces, np.stack([np.full(n, c_lo), i + 1, i], -1), np.stack([np.full(n, c_hi), n + 1 + i, n + 2 + i], -1)]
    pos = np.concatenate(cap_pos)
    nrm = np.concatenate([nrm, [[0, 0, -1]], [[0, 0, 1]]])
    uv = np.concatenate([uv, [[0.5, 0.0]], [[0.5, 1.0]]])
    return pos, nrm, uv, np.concatenate(cap_faces)


def _material(texture: np.ndarray, *, roughness: float, emissive: float = 0.0,
              double_sided: bool = False) -> pyrender.MetallicRoughnessMaterial:
    return pyrender.MetallicRoughnessMaterial(
        baseColorTexture=pyrender.Texture(source=np.ascontiguousarray(texture), source_channels="RGB"),
        metallicFactor=0.0, roughnessFactor=roughness, doubleSided=double_sided,
        emissiveFactor=np.full(3, emissive))


def shared_materials(textures: list[np.ndarray], roughness: float) -> dict[int, pyrender.MetallicRoughnessMaterial]:
    """One material per distinct texture array (by identity), so a garment is uploaded once."""
    out: dict[int, pyrender.MetallicRoughnessMaterial] = {}
    for tex in textures:
        if id(tex) not in out:
            out[id(tex)] = _material(tex, roughness=roughness)
    return out


def _mesh(geometry, material: pyrender.MetallicRoughnessMaterial) -> pyrender.Mesh:
    pos, nrm, uv, faces = geometry
    prim = pyrender.Primitive(positions=pos.astype(np.float32), normals=nrm.astype(np.float32),
                              texcoord_0=uv.astype(np.float32), indices=faces.astype(np.uint32), material=material)
    return pyrender.Mesh([prim])


def _prop_mesh(prop: Prop) -> pyrender.Mesh:
    if prop.kind == "quad":
        geom = _quad(prop.size[0], prop.size[1], prop.uv_repeat)
    elif prop.kind == "box":
        geom = _box(prop.size)
    elif prop.kind == "cylinder":
        geom = _cylinder(prop.size[0], prop.size[2])
    else:
        raise ValueError(f"unknown prop kind {prop.kind!r}")
    return _mesh(geom, _material(prop.texture, roughness=0.9, emissive=prop.emissive, double_sided=prop.kind == "quad"))


def _lights(spec: LightingSpec, camera: Camera, target: np.ndarray) -> list[tuple[object, np.ndarray]]:
    """(light, OpenGL pose) pairs: a key light from the camera side, a fill, or an uneven spot."""
    eye = camera.center_world
    d = target - eye
    d[2] = 0.0
    d /= np.linalg.norm(d)
    lateral = np.cross([0.0, 0.0, 1.0], d)
    I = spec.intensity

    def aimed(pos):
        return opengl_pose_from_T_cam_world(look_at(pos, target))

    if spec.uneven:
        # A strong spot from one side low in front, a weak fill from the far side: a bright/dark
        # gradient across subject and backdrop, as in the paper's unevenly lit clutter sequences.
        key = target + 2.2 * lateral - 1.2 * d + [0, 0, 1.4]
        fill = target - 2.5 * lateral - 1.5 * d + [0, 0, 2.0]
        return [(pyrender.SpotLight(color=np.ones(3), intensity=60.0 * I, innerConeAngle=0.25, outerConeAngle=0.9),
                 aimed(key)),
                (pyrender.PointLight(color=np.ones(3), intensity=6.0 * I), aimed(fill))]
    key = eye + np.array([0.0, 0.0, 1.5]) + 0.8 * lateral
    top = target + np.array([0.0, 0.0, 3.0]) - 0.5 * d
    return [(pyrender.DirectionalLight(color=np.ones(3), intensity=2.8 * I), aimed(key)),
            (pyrender.DirectionalLight(color=np.ones(3), intensity=1.2 * I), aimed(top))]


class SceneRenderer:
    """The world of one sequence, ready to render frame after frame.

    body_semi_axes: (B, 3) flesh semi-axes (metres) of the subject's bodies, in skeleton order;
    body_textures: B texture images (the same array object for bodies sharing a garment shares
    one GL texture); light_target: (3,) world point the lights aim at (the subject). `render` takes
    each body's flesh pose in the world: geom_pos (B, 3) metres, geom_rot (B, 3, 3).

    The camera and the clutter never move, and without shadows or multisampling the subject does
    not change how the clutter looks. So the clutter is rendered once (colour and depth) and each
    frame renders only the subject and z-composites it over that layer: the same pixels a full
    render gives, at a fraction of llvmpipe's per-frame cost. With shadows or multisampling (or
    composite=False) every frame is a full render.

    SceneRenderers of the same image size share one GL context, and pyrender keeps only the last
    rendered scene's meshes uploaded: render one sequence at a time, not two interleaved.
    """

    def __init__(self, camera: Camera, body_semi_axes: np.ndarray, body_textures: list[np.ndarray],
                 clutter: tuple[Prop, ...], lighting: LightingSpec, light_target, *, multisample: bool = False,
                 znear: float = 0.05, zfar: float = 50.0, background_rgb=(0, 0, 0), composite: bool = True):
        w, h = camera.image_size
        self.camera = camera
        self.renderer = offscreen_renderer(w, h, multisample)
        self.info = renderer_info(self.renderer)
        self.scene = pyrender.Scene(bg_color=[*(np.asarray(background_rgb) / 255.0), 1.0],
                                    ambient_light=np.full(3, (0.12 if lighting.uneven else 0.25) * lighting.intensity))
        self.flags = pyrender.RenderFlags.NONE
        if lighting.shadows:
            self.flags |= pyrender.RenderFlags.SHADOWS_DIRECTIONAL | pyrender.RenderFlags.SHADOWS_SPOT
        cam = pyrender.IntrinsicsCamera(**opengl_projection_params(camera.K), znear=znear, zfar=zfar)
        self.scene.add(cam, pose=opengl_pose_from_T_cam_world(camera.T_cam_world))
        for light, pose in _lights(lighting, camera, np.asarray(light_target, float)):
            self.scene.add(light, pose=pose)
        self.clutter_nodes = [self.scene.add(_prop_mesh(p), pose=p.pose) for p in clutter]

        self.composited = composite and not (lighting.shadows or multisample)
        self._background = None
        if self.composited:
            rgb, depth = self.renderer.render(self.scene, self.flags)
            self._background = (np.array(rgb), np.array(depth))
            for n in self.clutter_nodes:
                n.mesh.is_visible = False

        self._add_subject(body_semi_axes, body_textures, 0.3 if lighting.specular else 0.85)

    def _add_subject(self, body_semi_axes: np.ndarray, body_textures: list[np.ndarray], roughness: float) -> None:
        # Bodies that wear the same garment share one material (one GL texture upload).
        materials = shared_materials(body_textures, roughness)
        self.body_nodes = []
        for axes, tex in zip(np.asarray(body_semi_axes, float), body_textures):
            self.body_nodes.append(self.scene.add(_mesh(ellipsoid_mesh(axes), materials[id(tex)]), pose=np.eye(4)))
        self._seg_map = {n: (i + 1, 0, 0) for i, n in enumerate(self.body_nodes)}
        self._seg_map.update({n: (0, 0, 0) for n in self.clutter_nodes})

    def _pose_bodies(self, geom_pos: np.ndarray, geom_rot: np.ndarray) -> None:
        T = np.eye(4)
        for node, p, R in zip(self.body_nodes, geom_pos, geom_rot):
            T[:3, :3], T[:3, 3] = R, p
            self.scene.set_pose(node, T.copy())

    def render(self, geom_pos: np.ndarray, geom_rot: np.ndarray, *, parts: bool = False) -> FrameRender:
        """Render the subject at this pose: RGB and depth, plus the part map if `parts`."""
        self._pose_bodies(geom_pos, geom_rot)
        rgb, depth, subject = self._render_composited()
        part_map = None
        if parts:
            seg, _ = self.renderer.render(self.scene, pyrender.RenderFlags.SEG, self._seg_map)
            part_map = seg[..., 0].astype(np.int16) - 1
            if subject is not None:
                part_map[~subject] = -1
        return FrameRender(rgb, depth, part_map)

    def _render_composited(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(rgb, depth, subject mask or None): the posed subject rendered, z-composited over the
        cached clutter layer when there is one (the mask then says which pixels the subject won)."""
        rgb, depth = self.renderer.render(self.scene, self.flags)
        if self._background is None:
            return rgb, depth, None
        bg_rgb, bg_depth = self._background
        out_rgb, out_depth, subject = bg_rgb.copy(), bg_depth.copy(), np.zeros(depth.shape, bool)
        # Only the box around the subject's pixels can differ from the cached layer.
        hit = depth > 0
        rows, cols = np.flatnonzero(hit.any(axis=1)), np.flatnonzero(hit.any(axis=0))
        if rows.size:
            box = np.s_[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
            d, bg = depth[box], bg_depth[box]
            won = (d > 0) & ((bg == 0) | (d < bg))
            subject[box] = won
            np.copyto(out_rgb[box], rgb[box], where=won[..., None])
            np.copyto(out_depth[box], d, where=won)
        return out_rgb, out_depth, subject


# --- ground-truth visibility ---------------------------------------------------------------------

def ray_ellipsoid_depths(dirs: np.ndarray, centers: np.ndarray, rots: np.ndarray, semi_axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit depths of camera rays through ellipsoids (all in the camera frame).

    dirs: (J, 3) ray directions scaled so that z = 1 (a point at depth s is s * dir);
    centers: (B, 3); rots: (B, 3, 3) ellipsoid axes in camera coordinates (columns); semi_axes: (B, 3).
    Returns (entry, exit), each (J, B) camera-z depths in metres, +inf where the ray misses.
    """
    # In each ellipsoid's normalised frame the surface is the unit sphere: |o + s r|^2 = 1.
    o = np.einsum("bij,bi->bj", rots, -centers) / semi_axes               # (B, 3)
    r = np.einsum("bij,ni->nbj", rots, dirs) / semi_axes[None]           # (J, B, 3)
    A = np.sum(r * r, axis=-1)
    B = np.sum(r * o[None], axis=-1)
    C = np.sum(o * o, axis=-1)[None] - 1.0
    disc = B * B - A * C
    hit = disc >= 0
    sq = np.sqrt(np.where(hit, disc, 0.0))
    entry = np.where(hit, (-B - sq) / A, np.inf)
    exit_ = np.where(hit, (-B + sq) / A, np.inf)
    return entry, exit_


def joint_rays(depth: np.ndarray, K: np.ndarray, joints_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the visibility rules read of each joint's pixel: dirs (J, 3) its ray scaled to z = 1;
    inside (J,) bool, in front of the camera and projecting into the image; d (J,) metres, the
    farthest rendered depth of the four pixel centres around its projection (0 where any of them is
    empty or the joint is not inside). A surface hides a joint only if it covers all four, so the
    depth slope of a grazing floor cannot fake an occluder."""
    h, w = depth.shape
    z = joints_cam[:, 2]
    in_front = z > 1e-6
    dirs = joints_cam / np.where(in_front, z, 1.0)[:, None]
    uv = dirs @ K.T
    inside = in_front & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    u0 = np.clip(np.floor(uv[:, 0]).astype(int), 0, w - 2)
    v0 = np.clip(np.floor(uv[:, 1]).astype(int), 0, h - 2)
    quad = np.stack([depth[v0, u0], depth[v0, u0 + 1], depth[v0 + 1, u0], depth[v0 + 1, u0 + 1]], axis=1)
    d = np.where(inside, np.where(np.any(quad == 0, axis=1), 0.0, quad.max(axis=1)), 0.0)
    return dirs, inside, d


def joint_visibility(depth: np.ndarray, K: np.ndarray, joints_cam: np.ndarray, body_centers_cam: np.ndarray,
                     body_rots_cam: np.ndarray, body_semi_axes: np.ndarray, allowed_front: np.ndarray,
                     tol: float = 0.01) -> np.ndarray:
    """(J,) bool: which joints a camera sees, from the rendered depth buffer and the flesh geometry.

    The rule: a joint is visible when it projects inside the image and nothing lies in front of it
    along its pixel ray except flesh that *encloses the joint itself* and belongs to a body in
    `allowed_front` (J, B) bool (the joint's own body and its kinematic neighbours). Anything else
    in front by more than `tol` metres hides it: another body part (self-occlusion, found by
    casting the joint's ray through the flesh ellipsoids), or any non-subject surface, found when
    the depth buffer at all four pixels around the joint's projection is nearer than both the
    joint and the subject's nearest flesh along the ray (empty pixels never hide).

    depth: (H, W) metres, camera z, 0 = empty; K: (3, 3); joints_cam: (J, 3) camera frame metres;
    body_*: flesh ellipsoids in the camera frame (see ray_ellipsoid_depths).
    """
    z = joints_cam[:, 2]
    dirs, inside, d = joint_rays(depth, K, joints_cam)
    entry, exit_ = ray_ellipsoid_depths(dirs, body_centers_cam, body_rots_cam, body_semi_axes)
    blocks = (entry < z[:, None] - tol) & (entry > 0)
    encloses = allowed_front & (exit_ >= z[:, None] - tol)
    self_ok = np.all(~blocks | encloses, axis=1)
    subject_front = np.min(np.where(entry > 0, entry, np.inf), axis=1)
    other_in_front = (d > 0) & (d < np.minimum(z, subject_front) - tol)
    return inside & self_ok & ~other_in_front
