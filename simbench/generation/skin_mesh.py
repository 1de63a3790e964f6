"""The skinned subject's surface: one smooth, watertight mesh around the skeleton, made here.

No scanned or licensed body model is used. Each body of the skeleton contributes a *volume* built
from its flesh ellipsoid: a capsule with an elliptical cross-section along the ellipsoid's long
axis (limbs tapering from the proximal joint to the distal one), plus connector capsules from each
joint centre to the axes of the two bodies it joins (they fill the shoulders, neck, waist, hips).
The volumes' fields are blended by a smooth minimum and the zero level set is meshed with marching
cubes (scikit-image), so the surface is closed, has no self-intersections and flows smoothly from
one segment into the next instead of showing two primitives meeting.

The mesh is built in a *bind pose* (arms and legs slightly spread, so no limb fuses with the
torso) from MuJoCo's own body poses, which is also where the skinning weights are computed: each
vertex weighs the bodies by how close it is to their volumes (a softmin of the per-body fields,
limited to the dominant body's kinematic neighbours and smoothed over the mesh), at most
`MAX_INFLUENCES` of them. simbench.generation.skinning deforms it per frame.

Shape beyond proportions: a `Build` (limb girth, chest breadth, belly, limb taper) drawn per subject
within the stated ranges, from the generator passed in.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import scipy.sparse
from skimage import measure

from tracker.skeleton import SkeletonSpec

# Ranges of the per-subject build (uniform draws, in this order).
GIRTH_RANGE = (0.92, 1.12)     # scale of the limbs' cross-section radii
CHEST_RANGE = (0.95, 1.12)     # scale of torso and pelvis breadth and depth
BELLY_RANGE = (0.0, 0.15)      # extra torso depth (front-back), fraction
TAPER_RANGE = (0.10, 0.30)     # limb radius at the proximal end over the distal one, minus 1

MAX_INFLUENCES = 4
# Marching-cubes cell size. 2 cm keeps a forearm's cross-section round (more than 10 sides, radius
# within 5 %) with 40 % of the triangles of 1.25 cm: llvmpipe's cost per frame grows with them.
GRID_SPACING_M = 0.02
BLEND_M = 0.012                # smooth-minimum width: how softly volumes merge
WEIGHT_SOFTNESS_M = 0.03       # softmin width of the skinning weights
_WEIGHT_SMOOTHING_STEPS = 8
_CONNECTOR_RADIUS = 0.7        # connector radius over the thinner of the two joined bodies' radii
_LIMB_GROUPS = ("upper_arm", "forearm", "thigh", "shank")
_TRUNK_GROUPS = ("pelvis", "thorax")
# Bind pose: arms and legs spread (radians) so no limb touches the torso or the other leg.
_BIND_ANGLES = {"shoulder_abd": 0.55, "hip_abd": 0.12}


@dataclass(frozen=True)
class Build:
    """Shape of one subject beyond its proportions (see the *_RANGE constants)."""

    girth: float
    chest: float
    belly: float
    taper: float


def draw_build(rng: np.random.Generator) -> Build:
    """A random build: girth, chest, belly, taper, each uniform in its range (in that order)."""
    return Build(*(float(rng.uniform(*r)) for r in (GIRTH_RANGE, CHEST_RANGE, BELLY_RANGE, TAPER_RANGE)))


@dataclass(frozen=True, eq=False)
class SkinMesh:
    """A skinned surface in its bind pose (world metres).

    vertices (V, 3); faces (F, 3) counter-clockwise from outside; influences (V, MAX_INFLUENCES)
    body indices (skeleton order) and weights (V, MAX_INFLUENCES) summing to 1; face_part (F,)
    the body each face belongs to (its dominant skinning weight); bind_pos (B, 3) and bind_rot
    (B, 3, 3): the flesh-geom poses of the bind pose, relative to which frames are skinned.
    Texture layout: render_vertex (R,) the mesh vertex of each render vertex, render_uv (R, 2),
    render_faces (F, 3) into the render vertices (vertices are split where the texture wraps or
    the part changes, so every face maps its part's texture without a seam smear).
    """

    vertices: np.ndarray
    faces: np.ndarray
    influences: np.ndarray
    weights: np.ndarray
    face_part: np.ndarray
    bind_pos: np.ndarray
    bind_rot: np.ndarray
    render_vertex: np.ndarray
    render_uv: np.ndarray
    render_faces: np.ndarray


@dataclass(frozen=True)
class _Volume:
    """One body's capsule with an elliptical cross-section, in bind-pose world coordinates.

    long axis `axis` (3,) through `center`; half segment length `half`; cross-section radii
    `radii` (2,) along `cross` (2, 3); end-cap radius `cap`; radius factor 1 + taper * s along the
    segment, s in [-1, 1] growing towards the proximal end."""

    body: int
    center: np.ndarray
    axis: np.ndarray
    cross: np.ndarray
    half: float
    radii: np.ndarray
    cap: float
    taper: float

    def field(self, x: np.ndarray) -> np.ndarray:
        """(N,) approximate signed distance (metres; negative inside) of points x (N, 3)."""
        q = x - self.center
        along = q @ self.axis
        t = np.clip(along / self.half, -1.0, 1.0) if self.half > 0 else np.zeros_like(along)
        a = q @ self.cross[0] / self.radii[0]
        b = q @ self.cross[1] / self.radii[1]
        c = (along - t * self.half) / self.cap
        scale = 1.0 + self.taper * t
        return (np.sqrt(a * a + b * b + c * c) - scale) * self.radii.mean()

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        r = self.half + (self.cap + self.radii.max()) * (1 + abs(self.taper))
        return self.center - r, self.center + r


@dataclass(frozen=True)
class _Capsule:
    """A round capsule from p0 to p1 of `radius`, belonging to `body`."""

    body: int
    p0: np.ndarray
    p1: np.ndarray
    radius: float

    def field(self, x: np.ndarray) -> np.ndarray:
        d = self.p1 - self.p0
        t = np.clip((x - self.p0) @ d / max(d @ d, 1e-12), 0.0, 1.0)
        return np.linalg.norm(x - self.p0 - t[:, None] * d, axis=1) - self.radius

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.minimum(self.p0, self.p1) - self.radius, np.maximum(self.p0, self.p1) + self.radius


def bind_qpos(spec: SkeletonSpec) -> np.ndarray:
    """(nq,) the bind pose: every DOF zero except the shoulder and hip abductions of _BIND_ANGLES."""
    q = np.zeros(spec.ndof)
    for i, name in enumerate(spec.dof_names):
        for key, angle in _BIND_ANGLES.items():
            if name.endswith(key):
                q[i] = angle
    return q


def _volumes(spec: SkeletonSpec, geom_pos, geom_rot, semi_axes, joint_pos, build: Build):
    """The per-body volumes and the joint connectors, in bind-pose world coordinates."""
    names = [b.name for b in spec.bodies]
    vols: list[_Volume] = []
    for i, b in enumerate(spec.bodies):
        a = np.array(semi_axes[i], float)
        k = int(np.argmax(a))
        cross_idx = [j for j in range(3) if j != k]
        radii = a[cross_idx].copy()
        taper = 0.0
        if b.group in _LIMB_GROUPS:
            radii *= build.girth
            # The radius factor 1 + taper * t grows along +axis: its sign puts the thick end at the
            # body's own origin, the proximal joint.
            towards_joint = np.sign((joint_pos[i] - geom_pos[i]) @ geom_rot[i][:, k]) or 1.0
            taper = towards_joint * build.taper / 2
        elif b.group in _TRUNK_GROUPS:
            radii *= build.chest
            if b.group == "thorax" and 0 in cross_idx:          # body x is front-back
                radii[cross_idx.index(0)] *= 1.0 + build.belly
        cap = float(radii.mean())
        axis = geom_rot[i][:, k]
        vols.append(_Volume(i, geom_pos[i], axis, geom_rot[i][:, cross_idx].T, max(a[k] - cap, 0.0), radii, cap,
                            taper))

    caps: list[_Capsule] = []
    for i, b in enumerate(spec.bodies):
        if b.parent is None:
            continue
        p = names.index(b.parent)
        r = _CONNECTOR_RADIUS * min(vols[i].radii.min(), vols[p].radii.min())
        for owner in (p, i):
            v = vols[owner]
            t = np.clip((joint_pos[i] - v.center) @ v.axis, -v.half, v.half)
            caps.append(_Capsule(owner, joint_pos[i], v.center + t * v.axis, float(r)))
    return vols, caps


def _body_fields(parts, x: np.ndarray, n_bodies: int) -> np.ndarray:
    """(N, B) per-body field: the minimum over each body's volumes and connectors."""
    out = np.full((len(x), n_bodies), np.inf)
    for v in parts:
        np.minimum(out[:, v.body], v.field(x), out=out[:, v.body])
    return out


def _near_term(v, lo: np.ndarray, shape: tuple[int, int, int], h: float, margin: float):
    """(i0, i1, term): volume v's smooth-minimum term exp(-min(field, margin) / BLEND_M) on the
    grid cells i0 <= index < i1 (3,) around it (its bounds plus margin)."""
    c0, c1 = v.bounds()
    i0 = np.clip(np.floor((c0 - margin - lo) / h).astype(int), 0, np.array(shape) - 1)
    i1 = np.clip(np.ceil((c1 + margin - lo) / h).astype(int) + 1, 0, np.array(shape))
    axes = [lo[d] + h * np.arange(i0[d], i1[d]) for d in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    f = v.field(pts).reshape(i1 - i0)
    return i0, i1, np.exp(-np.minimum(f, margin) / BLEND_M)


def _blended_grid(parts, lo: np.ndarray, shape: tuple[int, int, int], h: float) -> np.ndarray:
    """The smooth-minimum field on the grid lo + h * index, each volume evaluated near itself only."""
    acc = np.zeros(shape)
    margin = 6 * BLEND_M + 2 * h
    # numpy's array loops release the GIL: the terms are computed two at a time and summed in
    # the volumes' order, so the sum is the same as one thread's.
    with ThreadPoolExecutor(max_workers=2) as pool:
        for i0, i1, term in pool.map(lambda v: _near_term(v, lo, shape, h, margin), parts):
            acc[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]] += term
    return -BLEND_M * np.log(np.maximum(acc, 1e-300))


def _smooth_weights(w: np.ndarray, faces: np.ndarray, steps: int) -> np.ndarray:
    """Average each vertex's weights with its mesh neighbours' `steps` times (umbrella operator)."""
    n = len(w)
    i = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2], faces[:, 1], faces[:, 2], faces[:, 0]])
    j = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0], faces[:, 0], faces[:, 1], faces[:, 2]])
    A = scipy.sparse.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    A.data[:] = 1.0                                   # each edge once, whatever its face count
    A = A + scipy.sparse.identity(n, format="csr")
    A = scipy.sparse.diags(1.0 / np.asarray(A.sum(axis=1)).ravel()) @ A
    for _ in range(steps):
        w = A @ w
    return w


def _neighbourhood(spec: SkeletonSpec) -> np.ndarray:
    """(B, B) bool: body j may weigh on a vertex dominated by body i (itself, parent, children)."""
    names = [b.name for b in spec.bodies]
    out = np.eye(len(names), dtype=bool)
    for i, b in enumerate(spec.bodies):
        if b.parent is not None:
            p = names.index(b.parent)
            out[i, p] = out[p, i] = True
    return out


def _skin_weights(spec, parts, vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    B = len(spec.bodies)
    f = _body_fields(parts, vertices, B)
    dominant = np.argmin(f, axis=1)
    rel = f - f[np.arange(len(f)), dominant][:, None]
    w = np.exp(-rel / WEIGHT_SOFTNESS_M) * _neighbourhood(spec)[dominant]
    w = _smooth_weights(w / w.sum(axis=1, keepdims=True), faces, _WEIGHT_SMOOTHING_STEPS)
    idx = np.argsort(-w, axis=1)[:, :MAX_INFLUENCES]
    top = np.take_along_axis(w, idx, axis=1)
    top /= top.sum(axis=1, keepdims=True)
    return idx.astype(np.int32), top


def _texture_layout(vertices, faces, face_part, geom_pos, geom_rot, semi_axes):
    """Per-face-corner UVs in the frame of the face's part (u around its long axis, v along it),
    then corners merged into render vertices wherever (vertex, part, wrap) agree."""
    corner_v = faces.reshape(-1)
    corner_p = np.repeat(face_part, 3)
    x = vertices[corner_v] - geom_pos[corner_p]
    local = np.einsum("nji,nj->ni", geom_rot[corner_p], x)
    a = semi_axes[corner_p]
    k = np.argmax(a, axis=1)
    # Axes (across 1, across 2, along) per corner: a right-handed cyclic order after the long one.
    e1, e2 = (k + 1) % 3, (k + 2) % 3
    rows = np.arange(len(local))
    u = (np.arctan2(local[rows, e2], local[rows, e1]) / (2 * np.pi)) % 1.0
    v = np.clip(0.5 + 0.5 * local[rows, k] / a[rows, k], 0.0, 1.0)
    u3 = u.reshape(-1, 3)
    wraps = (u3.max(axis=1) - u3.min(axis=1)) > 0.5
    lifted = wraps[:, None] & (u3 < 0.5)
    u3 = np.where(lifted, u3 + 1.0, u3)
    key = np.stack([corner_v, corner_p, lifted.reshape(-1)], axis=1)
    uniq, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    uv = np.stack([u3.reshape(-1)[first], v[first]], axis=1)
    return uniq[:, 0].astype(np.int64), uv, inverse.reshape(-1, 3).astype(np.uint32)


def build_skin_mesh(spec: SkeletonSpec, geom_pos: np.ndarray, geom_rot: np.ndarray, semi_axes: np.ndarray,
                    joint_pos: np.ndarray, build: Build, *, spacing: float = GRID_SPACING_M) -> SkinMesh:
    """The skinned surface of one subject from its bind-pose flesh geoms and body origins.

    geom_pos (B, 3), geom_rot (B, 3, 3), semi_axes (B, 3): the MuJoCo flesh ellipsoids in the bind
    pose (world metres, skeleton body order); joint_pos (B, 3): each body's origin (its proximal
    joint centre) there; build: the subject's Build. Pure: the same input gives the same mesh.
    """
    vols, caps = _volumes(spec, geom_pos, geom_rot, semi_axes, joint_pos, build)
    parts = [*vols, *caps]
    boxes = np.array([v.bounds() for v in parts])
    lo = boxes[:, 0].min(axis=0) - 4 * spacing
    hi = boxes[:, 1].max(axis=0) + 4 * spacing
    shape = tuple(int(n) for n in np.ceil((hi - lo) / spacing).astype(int) + 1)
    grid = _blended_grid(parts, lo, shape, spacing)
    verts, faces, _, _ = measure.marching_cubes(grid, level=0.0, spacing=(spacing,) * 3, allow_degenerate=False,
                                                gradient_direction="descent")
    verts = verts + lo
    faces = faces.astype(np.int64)
    influences, weights = _skin_weights(spec, parts, verts, faces)
    B = len(spec.bodies)
    face_w = np.zeros((len(faces), B))
    for c in range(3):
        np.add.at(face_w, (np.arange(len(faces))[:, None], influences[faces[:, c]]), weights[faces[:, c]])
    face_part = np.argmax(face_w, axis=1).astype(np.int16)
    rv, ruv, rf = _texture_layout(verts, faces, face_part, geom_pos, geom_rot, np.asarray(semi_axes, float))
    return SkinMesh(verts, faces, influences, weights, face_part, np.array(geom_pos, float),
                    np.array(geom_rot, float), rv, ruv, rf)
