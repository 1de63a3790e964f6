"""Rendering the skinned subject: one deforming mesh instead of rigid flesh ellipsoids.

`SkinnedSceneRenderer` is simbench.generation.render's SceneRenderer (camera, lights, clutter, composited
background) whose subject is a SkinMesh: one pyrender primitive per garment texture, whose vertex
buffer is rewritten in place each frame with the dual-quaternion-skinned positions and their
normals (pyrender keeps no API for that: the buffer is the primitive's first, interleaved position,
normal, uv, as pyrender lays it out). The part map is the dominant body of the triangle each
subject pixel shows (simbench.generation.skin_raster), and the frame also carries that triangle map and the
world vertices, from which the generator computes the exact flow (simbench.generation.gt_flow.skinned_flow).

A loose garment (simbench.generation.garment) is a second, open mesh drawn the same way. What the
garment covers is not drawn: body faces farther than HIDDEN_SKIN_M along the clothed skin from the
garment's open edges, and the garment's inner side farther than INNER_SIDE_M from them (the inner
side is drawn as a second, inside-out copy of the faces near the hems, instead of drawing every
garment face double-sided). llvmpipe's cost grows with the triangles drawn, hidden or not: drawing
this much less took body-pivot-clutter-skinned from 46.8 to 40.0 ms a frame at 640x480 (interleaved
runs; results/bench_generate.md has the end-to-end rate). Only where the skin poked through its own
garment does the frame change: the garment shows there now, as it should. The part-map rasteriser
draws the same faces (so the part map, triangle map and flow describe the pixels shown), in a worker
thread while GL draws.

`mesh_joint_visibility` is the ground-truth visibility rule of simbench.generation.render.joint_visibility
for a mesh: what lies in front of a joint along its ray are the mesh crossings there.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pyrender
from OpenGL import GL
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from simbench.generation.render import FrameRender, SceneRenderer, joint_rays, shared_materials
from simbench.generation.skin_mesh import SkinMesh
from simbench.generation.skin_raster import rasterize, ray_crossings, triangles_on_mask
from simbench.generation.skinning import deform, vertex_normals

# A pixel is the subject's (full renders, no cached clutter layer) where the rasterised mesh is
# within this depth of the rendered depth.
_DEPTH_MATCH_M = 0.005
# Skin this far (metres, along the clothed skin) from the garment's open edges is covered by it: a
# wrist, neck or waist opening shows the skin within a few centimetres of the hem. The garment's
# inner side is seen only through its openings, near them. With these two, the 88 frames of
# body-pivot-clutter-skinned seed 3 change in 4,668 pixels (0.02 %) against drawing everything;
# tests/test_skinned.py checks on ci-body-skinned that pixels change only where an undrawn face
# was in front, and that undrawn skin showed only where it poked out through the cloth.
HIDDEN_SKIN_M = 0.08
INNER_SIDE_M = 0.10
# One worker thread for the part-map rasteriser, which runs while GL draws (numba, no GIL).
_RASTER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="skin-raster")


def _edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unique edges (E, 2) sorted vertex pairs, how many faces use each (E,))."""
    e = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return np.unique(e, axis=0, return_counts=True)


def edge_distance(vertices: np.ndarray, faces: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """(V,) length of the shortest path along the edges of `faces` from any of the `sources` vertex
    indices to each vertex (metres; inf where none leads)."""
    e, _ = _edges(faces)
    n = len(vertices)
    if len(sources) == 0 or len(e) == 0:
        return np.full(n, np.inf)
    w = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    graph = coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return dijkstra(graph, directed=False, indices=np.asarray(sources), min_only=True)


def covered_skin(body: SkinMesh, clothed_parts: np.ndarray, margin_m: float) -> np.ndarray:
    """(F,) bool: the body faces a garment over the parts `clothed_parts` covers: every vertex more
    than margin_m along the clothed skin from its edge (the edges it shares with unclothed skin)."""
    clothed = np.isin(body.face_part, clothed_parts)
    n = len(body.vertices)
    inside, outside = (_edges(f)[0] for f in (body.faces[clothed], body.faces[~clothed]))
    shared = np.isin(inside[:, 0] * n + inside[:, 1], outside[:, 0] * n + outside[:, 1])
    d = edge_distance(body.vertices, body.faces[clothed], np.unique(inside[shared]))
    return clothed & (d[body.faces].min(axis=1) > margin_m)


def near_hems(garment: SkinMesh, margin_m: float) -> np.ndarray:
    """(F,) bool: garment faces with a vertex within margin_m of an open edge (used by one face)."""
    e, uses = _edges(garment.faces)
    d = edge_distance(garment.vertices, garment.faces, np.unique(e[uses == 1]))
    return d[garment.faces].min(axis=1) <= margin_m


class _Group:
    """The faces of one garment texture: their render vertices and a pyrender primitive (`inside_out`:
    wound the other way round, so that a culled material draws their inner side)."""

    def __init__(self, mesh: SkinMesh, faces: np.ndarray, material, inside_out: bool = False):
        used, local = np.unique(mesh.render_faces[faces], return_inverse=True)
        local = local.reshape(-1, 3)[:, ::-1] if inside_out else local.reshape(-1, 3)
        self.source = mesh.render_vertex[used]                  # mesh vertex of each primitive vertex
        self.uv = mesh.render_uv[used].astype(np.float32)
        pos = mesh.vertices[self.source]
        self.primitive = pyrender.Primitive(
            positions=pos.astype(np.float32), normals=np.tile(np.float32([0, 0, 1]), (len(pos), 1)),
            texcoord_0=self.uv, indices=np.ascontiguousarray(local, np.uint32), material=material)
        # The vertex buffer as pyrender lays it out (position, normal, uv per vertex), kept so that
        # a frame rewrites only positions and normals.
        self._data = np.zeros((len(pos), 8), np.float32)
        self._data[:, 6:] = self.uv

    def update(self, vertices: np.ndarray, normals: np.ndarray) -> None:
        """Rewrite the buffer with the mesh's vertices and unit normals (V, 3) float32."""
        data, prim = self._data, self.primitive
        data[:, 0:3] = vertices[self.source]
        data[:, 3:6] = normals[self.source]
        prim.positions, prim.normals = data[:, 0:3], data[:, 3:6]
        if prim._vaid is not None:                           # already uploaded: rewrite its buffer
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, prim._buffers[0])
            GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, data.nbytes, data)
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)


class SkinnedSceneRenderer(SceneRenderer):
    """SceneRenderer of a skinned subject: `mesh` with part textures `body_textures` (one per
    skeleton body; a face wears its part's texture) and optionally a `garment` shell (a SkinMesh
    of simbench.generation.garment, open at its hems). `render` takes the flesh-geom
    poses, as the ellipsoid renderer does, and skins the meshes by them; the garment's vertices
    may be given instead (its swaying positions).

    faces (F, 3) and face_part (F,): the body's faces then the garment's, indexing the vertices
    of FrameRender.vertices (the body's, then the garment's); closed_faces: how many of them
    belong to the body (a closed surface; the garment is open); drawn (F,) bool: the faces drawn
    (all but the skin the garment covers, see the module docstring); inside_out (F,) bool: the
    garment faces whose inner side is drawn too."""

    def __init__(self, camera, mesh: SkinMesh, body_textures: list[np.ndarray], clutter, lighting, light_target,
                 *, garment: SkinMesh | None = None, **kwargs):
        self.meshes = (mesh,) if garment is None else (mesh, garment)
        offsets = np.cumsum([0] + [len(m.vertices) for m in self.meshes])
        self.faces = np.concatenate([m.faces + o for m, o in zip(self.meshes, offsets)])
        self.face_part = np.concatenate([m.face_part for m in self.meshes])
        self.closed_faces = len(mesh.faces)
        self.drawn = np.ones(len(self.faces), bool)
        self.inside_out = np.zeros(len(self.faces), bool)
        if garment is not None:
            self.drawn[:len(mesh.faces)] = ~covered_skin(mesh, np.unique(garment.face_part), HIDDEN_SKIN_M)
            self.inside_out[len(mesh.faces):] = near_hems(garment, INNER_SIDE_M)
        self._drawn_index = np.flatnonzero(self.drawn)
        self._drawn_faces = self.faces[self._drawn_index]
        super().__init__(camera, np.zeros((0, 3)), body_textures, clutter, lighting, light_target, **kwargs)

    def _add_subject(self, _semi_axes, body_textures: list[np.ndarray], roughness: float) -> None:
        self.groups: list[tuple[int, _Group]] = []
        materials = shared_materials(body_textures, roughness)
        slot = {key: i for i, key in enumerate(materials)}
        start = 0
        for k, m in enumerate(self.meshes):
            tex_of_face = np.array([slot[id(t)] for t in body_textures])[m.face_part]
            drawn, inside_out = (a[start:start + len(m.faces)] for a in (self.drawn, self.inside_out))
            for sides, inner in ((drawn, False), (inside_out, True)):
                self.groups += [(k, _Group(m, np.flatnonzero((tex_of_face == g) & sides), mat, inner))
                                for g, mat in enumerate(materials.values()) if np.any((tex_of_face == g) & sides)]
            start += len(m.faces)
        # One node holding every primitive: pyrender draws a mesh's primitives in list order, while
        # nodes at the same distance come in the order of a set (which changes from run to run and,
        # where two surfaces tie in depth, which of them a pixel shows).
        self.body_nodes = [self.scene.add(pyrender.Mesh([g.primitive for _, g in self.groups]), pose=np.eye(4))]

    def render(self, geom_pos: np.ndarray, geom_rot: np.ndarray, *, parts: bool = False,
               garment: np.ndarray | None = None) -> FrameRender:
        """Render the subject skinned to these flesh-geom poses (the garment's vertices (G, 3) world
        given, or skinned too); parts also gives the triangle map."""
        verts = [np.asarray(garment, float) if k == 1 and garment is not None else deform(m, geom_pos, geom_rot)
                 for k, m in enumerate(self.meshes)]
        # float32 once per mesh (what the vertex buffer holds), before each group gathers its vertices
        normals = [vertex_normals(v, m.faces).astype(np.float32) for v, m in zip(verts, self.meshes)]
        verts32 = [v.astype(np.float32) for v in verts]
        cam = self.camera
        vertices = np.concatenate(verts)
        vertices_cam = cam.world_to_cam(vertices)
        raster = _RASTER.submit(rasterize, vertices_cam, self._drawn_faces, cam.K, cam.image_size, 1e-3) if parts else None
        self.renderer._platform.make_current()
        try:
            for k, g in self.groups:
                g.update(verts32[k], normals[k])
        finally:
            self.renderer._platform.make_uncurrent()
        rgb, depth, subject = self._render_composited()
        if raster is None:
            return FrameRender(rgb, depth, None, None, vertices, vertices_cam)
        drawn_tri, zbuf = raster.result()
        tri = np.where(drawn_tri >= 0, self._drawn_index[np.maximum(drawn_tri, 0)], -1).astype(drawn_tri.dtype)
        if subject is None:
            subject = (tri >= 0) & (depth > 0) & (np.abs(zbuf - depth) < _DEPTH_MATCH_M)
        tri = triangles_on_mask(tri, subject)
        part_map = np.where(tri >= 0, self.face_part[np.maximum(tri, 0)], -1).astype(np.int16)
        return FrameRender(rgb, depth, part_map, tri, vertices, vertices_cam)


def mesh_joint_visibility(depth: np.ndarray, K: np.ndarray, joints_cam: np.ndarray, vertices_cam: np.ndarray,
                          faces: np.ndarray, face_part: np.ndarray, allowed_front: np.ndarray,
                          closed_faces: int | None = None, tol: float = 0.01) -> np.ndarray:
    """(J,) bool: simbench.generation.render.joint_visibility's rule with the skinned mesh as the flesh.

    Along each joint's ray the body mesh (faces[:closed_faces], all of them if None) is crossed at
    sorted depths. That surface is closed and the camera outside it, so the joint is inside the
    flesh when an odd number of crossings lie before it; then the last of them is the skin
    enclosing the joint, which hides nothing if its face belongs to a body in `allowed_front`
    (J, B). Any other body crossing more than `tol` in front hides the joint (self-occlusion), and
    so does a crossing of the open garment (the faces after closed_faces) more than `tol` in front
    whose part is not in allowed_front, and a non-subject surface in the depth buffer nearer than
    both the joint and the subject's first crossing, at all four pixels around its projection.
    """
    closed = len(faces) if closed_faces is None else closed_faces
    z = joints_cam[:, 2]
    dirs, inside, d = joint_rays(depth, K, joints_cam)
    cross_z, cross_f = ray_crossings(dirs, vertices_cam, faces)
    self_ok = np.ones(len(z), bool)
    for j in range(len(z)):
        before = np.flatnonzero(cross_z[j] < z[j])
        body = before[cross_f[j, before] < closed]
        cloth = before[cross_f[j, before] >= closed]
        if body.size % 2 == 1 and allowed_front[j, face_part[cross_f[j, body[-1]]]]:
            body = body[:-1]                            # the skin enclosing the joint
        cloth = cloth[~allowed_front[j, face_part[cross_f[j, cloth]]]]
        self_ok[j] = not np.any(cross_z[j, np.concatenate([body, cloth])] < z[j] - tol)
    subject_front = cross_z[:, 0]
    other_in_front = (d > 0) & (d < np.minimum(z, subject_front) - tol)
    return inside & self_ok & ~other_in_front
