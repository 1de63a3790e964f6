"""The skinned subject (simbench.generation.skin_mesh, skinning, skin_raster, skin_render, gt_flow.skinned_flow).

Unit tests (no GL): the bind-pose mesh is one closed, outward-facing, self-intersection-free
surface; its weights blend smoothly; dual-quaternion skinning is exact for rigid motions and keeps
a twisted joint's girth where linear blending collapses it; a sweep of every joint to each limit
tears nothing and keeps the volume; the rasteriser and the flow kernel against direct geometry;
the scene key and the built-in twins. Render tests generate short noise-free skinned CI sequences
and check the ground-truth joints against the geoms twin, the part maps against the masks, and
the flow against the skinned vertices' own motion and the next frame.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from scipy.sparse import csgraph, csr_matrix
from scipy.spatial import cKDTree

from simbench.generation.bodies import load_model
from simbench.generation.generate import skin_mesh
from simbench.generation.gt_flow import skinned_flow
from simbench.generation.scenes import load_scene, scene_names, scene_path
from simbench.generation.skin_mesh import (BELLY_RANGE, CHEST_RANGE, GIRTH_RANGE, GRID_SPACING_M, TAPER_RANGE,
                                          bind_qpos, draw_build)
from simbench.generation.skin_raster import rasterize, ray_crossings
from simbench.generation.skinning import deform, quat_from_matrix
from tracker.camera import intrinsics_from_fovy, project_cam
from tracker.errors import InputError
from tracker.skeleton import skeleton


class _Subject:
    """A standard subject's model, skinned mesh and flesh-geom poses at any qpos."""

    def __init__(self, name: str, seed: int = 0):
        self.spec = skeleton(name)
        self.model = load_model(self.spec)
        self.data = mujoco.MjData(self.model)
        self.geoms = [self.model.geom(f"{b.name}_flesh").id for b in self.spec.bodies]
        self.mesh = skin_mesh(self.spec, self.model, np.random.default_rng(seed))

    def poses(self, q):
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.geom_xpos[self.geoms].copy(), self.data.geom_xmat[self.geoms].reshape(-1, 3, 3).copy()

    def deformed(self, q):
        return deform(self.mesh, *self.poses(q))


@pytest.fixture(scope="module", params=["body34", "arm8"])
def subject(request):
    return _Subject(request.param)


def _volume(v, faces):
    return np.einsum("ij,ij->i", v[faces[:, 0]], np.cross(v[faces[:, 1]], v[faces[:, 2]])).sum() / 6


def _edges(faces):
    return np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)


def test_bind_mesh_is_one_closed_outward_surface(subject):
    m = subject.mesh
    edges, counts = np.unique(_edges(m.faces), axis=0, return_counts=True)
    assert np.all(counts == 2)                                  # watertight: every edge has two faces
    n = len(m.vertices)
    adj = csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    assert csgraph.connected_components(adj, directed=False)[0] == 1
    assert n - len(edges) + len(m.faces) == 2                   # Euler characteristic of a sphere
    assert _volume(m.vertices, m.faces) > 0                      # counter-clockwise seen from outside
    np.testing.assert_allclose(m.weights.sum(axis=1), 1.0)
    assert set(np.unique(m.face_part)) == set(range(len(subject.spec.bodies)))   # every body has skin


def _segments_cross_triangles(p0, p1, a, b, c, eps=1e-9):
    """(N,) bool: segment p0-p1 crosses triangle abc's interior (Moller-Trumbore), rows paired."""
    d = p1 - p0
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-15
    det = np.where(ok, det, 1.0)
    s = p0 - a
    u = np.einsum("ij,ij->i", s, h) / det
    q = np.cross(s, e1)
    v = np.einsum("ij,ij->i", d, q) / det
    t = np.einsum("ij,ij->i", e2, q) / det
    return ok & (u > eps) & (v > eps) & (u + v < 1 - eps) & (t > eps) & (t < 1 - eps)


def _self_crossings(v, f) -> tuple[int, int]:
    """(pairs examined, edge-face crossings) over every pair of faces near enough to touch (their
    centroids closer than twice the largest centroid-to-corner distance) that shares no vertex."""
    tri = v[f]
    centroid = tri.mean(axis=1)
    reach = np.max(np.linalg.norm(tri - centroid[:, None], axis=2))
    pairs = cKDTree(centroid).query_pairs(2 * reach, output_type="ndarray")
    shared = (f[pairs[:, 0], :, None] == f[pairs[:, 1], None, :]).any(axis=(1, 2))
    pairs = pairs[~shared]
    hits = 0
    for i, j in (pairs.T, pairs[:, ::-1].T):
        for e in range(3):
            p0, p1 = tri[i, e], tri[i, (e + 1) % 3]
            hits += int(_segments_cross_triangles(p0, p1, tri[j, 0], tri[j, 1], tri[j, 2]).sum())
    return len(pairs), hits


def test_bind_mesh_does_not_intersect_itself(subject):
    v, f = subject.mesh.vertices, subject.mesh.faces
    examined, hits = _self_crossings(v, f)
    assert examined > 10 * len(f) and hits == 0
    if subject.spec.name == "arm8":
        # The check sees intersections: the hand overlapped with a copy of itself 5 mm away does,
        # at dozens of edges (97 on this mesh; the count grows with the mesh's resolution).
        hand = f[subject.mesh.face_part == len(subject.spec.bodies) - 1]
        both = np.concatenate([v, v + [0.005, 0.0, 0.0]])
        assert _self_crossings(both, np.concatenate([hand, hand + len(v)]))[1] > 50



@pytest.mark.parametrize("body", ["r_forearm", "l_shin"])
def test_limb_cross_sections_are_round(body):
    """The mesh cut by the plane through the middle of a forearm or shin, across its long axis, is a
    ring of more than 10 sides (no gap between cut points as wide as 36 degrees seen from the axis)
    whose radius varies by under 5 % (the flesh section is near-circular): a round limb, not a
    faceted box (4 to 8 sides, radius varying by 20 % or more)."""
    s = _Subject("body34")
    m, i = s.mesh, [b.name for b in s.spec.bodies].index(body)
    k = int(np.argmax(s.model.geom_size[s.geoms[i]]))
    centre, axis = m.bind_pos[i], m.bind_rot[i][:, k]
    across = m.bind_rot[i][:, [j for j in range(3) if j != k]]
    e = np.unique(_edges(m.faces[m.face_part == i]), axis=0)
    d = (m.vertices - centre) @ axis
    e = e[np.sign(d[e[:, 0]]) != np.sign(d[e[:, 1]])]
    t = d[e[:, 0]] / (d[e[:, 0]] - d[e[:, 1]])
    cut = (m.vertices[e[:, 0]] + t[:, None] * (m.vertices[e[:, 1]] - m.vertices[e[:, 0]]) - centre) @ across
    radius = np.linalg.norm(cut, axis=1)
    angle = np.sort(np.arctan2(cut[:, 1], cut[:, 0]))
    assert np.degrees(np.diff(np.concatenate([angle, angle[:1] + 2 * np.pi])).max()) < 36
    assert (radius.max() - radius.min()) / radius.mean() < 0.05

def test_weights_blend_smoothly_across_joints(subject):
    m = subject.mesh
    B = len(subject.spec.bodies)
    dense = np.zeros((len(m.vertices), B))
    np.put_along_axis(dense, m.influences, m.weights, axis=1)
    e = np.unique(_edges(m.faces), axis=0)
    jump = np.abs(dense[e[:, 0]] - dense[e[:, 1]]).max(axis=1)
    assert jump.max() < 0.35                                     # no seam where one body takes over
    assert np.mean(m.weights[:, 0] < 0.9) > 0.05                 # and the joints do blend


def test_dual_quaternions_are_exact_for_rigid_motion_and_the_rotation():
    rng = np.random.default_rng(4)
    from scipy.spatial.transform import Rotation

    R = Rotation.random(20, random_state=3).as_matrix()
    q = quat_from_matrix(R)
    np.testing.assert_allclose(Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix(), R, atol=1e-12)
    s = _Subject("arm8")
    pos, rot = s.poses(bind_qpos(s.spec))
    np.testing.assert_allclose(deform(s.mesh, pos, rot), s.mesh.vertices, atol=1e-12)
    Rw, tw = R[0], rng.normal(size=3)
    moved = deform(s.mesh, pos @ Rw.T + tw, np.einsum("ij,bjk->bik", Rw, rot))
    np.testing.assert_allclose(moved, s.mesh.vertices @ Rw.T + tw, atol=1e-12)


def _girth(s: _Subject, verts, body: str):
    """Mean distance of the joint's blend-region vertices (both sides weigh >= 0.3) to the joint centre."""
    m, names = s.mesh, [b.name for b in s.spec.bodies]
    child = names.index(body)
    parent = names.index(s.spec.body(body).parent)
    w = np.zeros((len(m.vertices), len(names)))
    np.put_along_axis(w, m.influences, m.weights, axis=1)
    ring = (w[:, child] >= 0.3) & (w[:, parent] >= 0.3)
    assert ring.sum() >= 20
    centre = s.data.xpos[s.model.body(body).id]
    return np.linalg.norm(verts[ring] - centre, axis=1).mean()


def test_a_twisted_shoulder_keeps_its_girth():
    """r_shoulder_rot to its limit (1.4 rad) from the bind pose: with dual quaternions the blend
    region keeps > 95 % of its mean distance from the shoulder centre; linear blending of the same
    weights (the candy wrapper) would lose more than 5 %."""
    s = _Subject("arm8")
    q = bind_qpos(s.spec)
    i = s.spec.dof_names.index("r_shoulder_rot")
    s.poses(q)
    rest = _girth(s, s.mesh.vertices, "r_upper_arm")
    q[i] = s.spec.joints[i].range[1]
    pos, rot = s.poses(q)
    dqs = _girth(s, deform(s.mesh, pos, rot), "r_upper_arm")
    from simbench.generation.skinning import body_motions

    R, t = body_motions(s.mesh, pos, rot)
    lbs = np.einsum("vi,vij->vj", s.mesh.weights,
                    np.einsum("vijk,vk->vij", R[s.mesh.influences], s.mesh.vertices) + t[s.mesh.influences])
    assert dqs > 0.95 * rest
    assert _girth(s, lbs, "r_upper_arm") < 0.95 * rest


def test_every_joint_at_each_limit_tears_nothing_and_keeps_the_volume(subject):
    """Each non-root DOF to its lower and upper limit (the others at the bind pose). The mesh keeps
    its connectivity, so a crack would show as skin pulled apart between neighbouring vertices of
    different weights: no edge grows past 2.3 grid-cell diagonals (bind edges are at most one) nor
    past 7 times its bind length (floored at 4 mm; the largest, 6.8, is at the outer shoulder at
    full abduction, where skin must stretch over the joint), and the volume stays within 3 %."""
    s, m = subject, subject.mesh
    e = np.unique(_edges(m.faces), axis=0)
    rest_len = np.linalg.norm(m.vertices[e[:, 0]] - m.vertices[e[:, 1]], axis=1)
    diagonal = np.sqrt(3) * GRID_SPACING_M
    assert rest_len.max() < diagonal
    rest_vol = _volume(m.vertices, m.faces)
    q0 = bind_qpos(s.spec)
    longest, stretch, dvol = 0.0, 0.0, 0.0
    for i, j in enumerate(s.spec.joints):
        if j.range is None:
            continue
        for limit in j.range:
            q = q0.copy()
            q[i] = limit
            v = s.deformed(q)
            length = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
            longest = max(longest, float(length.max()))
            stretch = max(stretch, float((length / np.maximum(rest_len, 0.004)).max()))
            dvol = max(dvol, abs(_volume(v, m.faces) / rest_vol - 1))
    assert longest < 2.3 * diagonal, longest
    assert stretch < 7.0, stretch
    assert dvol < 0.03, dvol


def test_build_is_drawn_within_its_ranges_and_reproducibly():
    builds = [draw_build(np.random.default_rng(k)) for k in range(30)]
    for field, (lo, hi) in zip(("girth", "chest", "belly", "taper"), (GIRTH_RANGE, CHEST_RANGE, BELLY_RANGE, TAPER_RANGE)):
        vals = np.array([getattr(b, field) for b in builds])
        assert np.all((vals >= lo) & (vals <= hi)) and vals.std() > 0
    assert draw_build(np.random.default_rng(5)) == draw_build(np.random.default_rng(5))


def _two_triangle_square(z: float):
    """A 0.4 m square facing the camera at depth z (two triangles), vertices camera frame."""
    v = np.array([[-0.2, -0.2, z], [0.2, -0.2, z], [0.2, 0.2, z], [-0.2, 0.2, z]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_rasteriser_and_ray_crossings_match_direct_geometry():
    K = intrinsics_from_fovy(np.radians(50), (64, 48))
    v, f = _two_triangle_square(2.0)
    tri, z = rasterize(v, f, K, (64, 48), 0.01)
    corners = project_cam(K, v)
    ys, xs = np.nonzero(tri >= 0)
    assert xs.min() >= corners[:, 0].min() - 1e-9 and xs.max() <= corners[:, 0].max() + 1e-9
    assert len(xs) == pytest.approx(np.ptp(corners[:, 0]) * np.ptp(corners[:, 1]), rel=0.15)
    np.testing.assert_allclose(z[tri >= 0], 2.0)
    back, fb = _two_triangle_square(3.0)
    both = np.concatenate([back, v])
    tri2, _ = rasterize(both, np.concatenate([fb, f + 4]), K, (64, 48), 0.01)
    assert np.all(tri2[tri >= 0] >= 2)                           # the nearer square wins
    depth, face = ray_crossings(np.array([[0.03, 0.01, 1.0], [1.0, 0.0, 1.0]]), both, np.concatenate([fb, f + 4]))
    assert depth[0, 0] == pytest.approx(2.0) and depth[0, 1] == pytest.approx(3.0) and face[0, 0] >= 2
    assert np.all(np.isinf(depth[1]))


def _sphere(center, r, part):
    """A closed marching-cubes sphere (vertices, faces, face parts), counter-clockwise outside."""
    from skimage import measure

    g = np.linspace(-1.3 * r, 1.3 * r, 24)
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    v, f, _, _ = measure.marching_cubes(np.sqrt(x ** 2 + y ** 2 + z ** 2) - r, 0.0, spacing=(g[1] - g[0],) * 3)
    return v + g[0] + np.asarray(center, float), f, np.full(len(f), part)


def test_mesh_visibility_rule_self_occlusion_own_flesh_garment_and_clutter():
    """Two closed spheres (parts 0 at 3 m, 1 in front of it at 2 m) and an open patch of part 1
    (a garment) in front of a third joint: a joint inside its own flesh is seen, one behind
    another part is not, a garment of a part not allowed in front hides, an allowed one does not,
    and a nearer non-subject surface in the depth buffer hides."""
    from simbench.generation.skin_render import mesh_joint_visibility

    K = intrinsics_from_fovy(np.radians(45), (160, 120))
    a, b = _sphere([0, 0, 3.0], 0.1, 0), _sphere([0, 0, 2.0], 0.1, 1)
    patch = np.array([[0.4, -0.1, 2.8], [0.6, -0.1, 2.8], [0.6, 0.1, 2.8], [0.4, 0.1, 2.8]])
    c = _sphere([0.5, 0, 3.0], 0.1, 0)
    body = [a, b, c]
    verts = np.concatenate([m[0] for m in body] + [patch])
    offs = np.cumsum([0] + [len(m[0]) for m in body])
    faces = np.concatenate([m[1] + o for m, o in zip(body, offs)] + [np.array([[0, 1, 2], [0, 2, 3]]) + offs[-1]])
    parts = np.concatenate([m[2] for m in body] + [np.array([1, 1])])
    closed = sum(len(m[1]) for m in body)                  # the spheres; the patch is open
    joints = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 2.0], [0.5, 0.01, 3.0]])
    own = np.array([[True, False], [False, True], [True, False]])
    depth = np.full((120, 160), 5.0, np.float32)          # a wall far behind
    vis = mesh_joint_visibility(depth, K, joints, verts, faces, parts, own, closed)
    assert vis.tolist() == [False, True, False]
    allowed = own.copy()
    allowed[2, 1] = True                                    # the garment's part may lie in front
    assert mesh_joint_visibility(depth, K, joints, verts, faces, parts, allowed, closed).tolist() == [False, True, True]
    near = depth.copy()
    near[:, :] = 1.0                                        # clutter in front of everything
    assert not mesh_joint_visibility(near, K, joints, verts, faces, parts, allowed, closed).any()


def test_skinned_flow_carries_each_pixel_with_its_face():
    """A square at 2 m moved and tilted: each pixel's ray point, mapped by its barycentric
    coordinates, lands where the flow says (reference through the affine map of each face)."""
    K = intrinsics_from_fovy(np.radians(50), (64, 48))
    v0, f = _two_triangle_square(2.0)
    v1 = v0 + [0.05, -0.03, 0.1] + 0.05 * v0[:, [1, 0, 2]] * [1, -1, 0]
    tri, _ = rasterize(v0, f, K, (64, 48), 0.01)
    flow = skinned_flow(tri, K, v0, v1, f)
    assert np.all(flow[tri < 0] == 0)
    ys, xs = np.nonzero(tri >= 0)
    for x, y in zip(xs[::7], ys[::7]):
        a, b, c = f[tri[y, x]]
        ray = np.linalg.solve(K, [x, y, 1.0])
        p = ray * 2.0 / ray[2]
        lam = np.linalg.solve(np.stack([v0[a], v0[b], v0[c]]).T, p)   # barycentric (the plane is z = 2)
        q = lam @ np.stack([v1[a], v1[b], v1[c]])
        np.testing.assert_allclose(flow[y, x], project_cam(K, q) - (x, y), atol=1e-4)


def test_body_key_defaults_to_geoms_and_rejects_other_values(tmp_path):
    assert load_scene("ci-arm").subject.body == "geoms"
    bad = tmp_path / "bad.toml"
    bad.write_text(scene_path("ci-arm").read_text().replace('model = "arm8"', 'model = "arm8"\nbody = "smpl"'))
    with pytest.raises(InputError, match=r"bad\.toml: subject\.body: one of geoms, skinned, got 'smpl'"):
        load_scene(bad)


@pytest.mark.parametrize("name", ["ci-arm", "ci-body", "arm-clutter", "body-pivot-clutter", "body-complex-dark"])
def test_each_skinned_twin_is_its_scene_with_a_skinned_body(name):
    """The twin changes the body only; loose clothing becomes a loose garment."""
    assert f"{name}-skinned" in scene_names()
    geoms, twin = load_scene(name), load_scene(f"{name}-skinned")
    assert twin.subject.body == "skinned"
    assert twin.subject.garment == ("loose" if geoms.subject.loose_clothing > 0 else "none")
    same = lambda s: dataclasses.replace(s, name="", description="", source="",  # noqa: E731
                                         subject=dataclasses.replace(s.subject, body="geoms", garment="none"))
    assert same(geoms) == same(twin)


def test_garment_key_needs_a_skinned_body_and_loose_clothing(tmp_path):
    text = scene_path("ci-body-skinned").read_text()
    for old, new, why in [('body = "skinned"', 'body = "geoms"', 'none unless body = "skinned"'),
                          ("loose_clothing = 0.15", "loose_clothing = 0.0", "none when loose_clothing is 0"),
                          ('garment = "loose"', 'garment = "cape"', "one of none, loose, got 'cape'")]:
        bad = tmp_path / "bad.toml"
        bad.write_text(text.replace(old, new))
        with pytest.raises(InputError, match=r"bad\.toml: subject\.garment: " + why.replace("(", r"\(")):
            load_scene(bad)


def test_garment_shell_lies_outside_the_skin_and_sways_within_its_bounds():
    """ci-body-skinned seed 1: the shell's rest offsets are the loose fraction of the girth (a few
    cm on the torso, none under half a millimetre); over the sequence every garment vertex stays
    within SWAY_M of its skinned target and never sinks more than INWARD_FRACTION of its offset
    inwards, and it does lag (moves by more than 5 mm from the target somewhere)."""
    from simbench.generation.garment import INWARD_FRACTION, SWAY_M
    from simbench.generation.generate import plan_sequence
    from simbench.generation.skinning import vertex_normals

    scene = load_scene("ci-body-skinned")
    scene = dataclasses.replace(scene, sequence=dataclasses.replace(scene.sequence, duration_s=20 / scene.sequence.fps))
    plan = plan_sequence(scene, 1)
    g = plan.garment
    assert g.offsets.min() > 0.0005 and 0.01 < g.offsets.max() < 0.05
    lag = []
    for t in range(plan.qpos.shape[0]):
        target = deform(g.mesh, plan.kin.geom_pos[t], plan.kin.geom_rot[t])
        d = plan.garment_track[t] - target
        n = vertex_normals(target, g.mesh.faces)
        assert np.all(np.linalg.norm(d, axis=1) <= SWAY_M + 1e-9)
        assert np.all(np.einsum("gi,gi->g", d, n) >= -INWARD_FRACTION * g.offsets - 1e-9)
        lag.append(np.linalg.norm(d, axis=1).max())
    assert max(lag) > 0.005 and lag[0] == 0.0


# --- on generated sequences (GL) ----------------------------------------------------------------

FRAMES = 12


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    """ci-arm-skinned and ci-body-skinned (seed 1) and ci-arm, first 12 frames, noise-free, with
    depth and parts."""
    from simbench.generation.generate import generate

    root = tmp_path_factory.mktemp("skinned")
    out = {}
    for name in ("ci-arm-skinned", "ci-body-skinned", "ci-arm"):
        scene = load_scene(name)
        scene = dataclasses.replace(
            scene, sequence=dataclasses.replace(scene.sequence, duration_s=FRAMES / scene.sequence.fps),
            outputs=dataclasses.replace(scene.outputs, masks=True, depth=True, parts=True),
            noise=dataclasses.replace(scene.noise, sigma=0.0, motion_blur=0.0))
        out[name] = generate(scene, root / name, seed=1, progress=False)
    return out


def _maps(seq_dir, t):
    import cv2

    read = lambda kind: cv2.imread(str(seq_dir / kind / f"{t:06d}.png"), cv2.IMREAD_UNCHANGED)  # noqa: E731
    return read("masks") > 0, read("parts").astype(int) - 1, read("depth").astype(np.float32) / 1000.0


@pytest.mark.render
def test_skinned_ground_truth_joints_equal_the_geoms_twin(sequences):
    from simbench.sequence import load_ground_truth

    a, b = load_ground_truth(sequences["ci-arm"]), load_ground_truth(sequences["ci-arm-skinned"])
    for field in ("qpos", "joints_world", "joints_cam", "joints_2d"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert b.visible.mean() > 0.5


@pytest.mark.render
@pytest.mark.parametrize("name", ["ci-arm-skinned", "ci-body-skinned"])
def test_part_maps_cover_the_mask_and_every_visible_body(sequences, name):
    for t in range(0, FRAMES, 3):
        mask, parts, _ = _maps(sequences[name], t)
        assert mask.sum() > 1000
        np.testing.assert_array_equal(parts >= 0, mask)
    n_bodies = len(skeleton(load_scene(name).subject.model).bodies)
    assert parts.max() < n_bodies and len(np.unique(parts[mask])) >= 4


class _SkinTruth:
    """The skinned vertices of a generated sequence (body, then garment), re-derived from gt.npz's
    qpos and the scene's plan (the garment's swaying track)."""

    def __init__(self, name, seq_dir):
        from simbench.generation.generate import plan_sequence
        from simbench.sequence import load_ground_truth
        from tracker.sequence_input import load_sequence_input

        self.seq, self.gt = load_sequence_input(seq_dir), load_ground_truth(seq_dir)
        scene = load_scene(name)
        scene = dataclasses.replace(scene, sequence=dataclasses.replace(scene.sequence, duration_s=FRAMES / scene.sequence.fps))
        self.plan = plan_sequence(scene, 1)
        self.cam = self.seq.camera
        self.subject = _Subject.__new__(_Subject)
        self.subject.spec, self.subject.model = self.plan.spec, self.plan.model
        self.subject.data = mujoco.MjData(self.plan.model)
        self.subject.geoms = [self.plan.model.geom(f"{b.name}_flesh").id for b in self.plan.spec.bodies]
        self.subject.mesh = self.plan.skin

    def candidates(self) -> np.ndarray:
        """(V + G,) bool: vertices whose flow the depth check can single out: the skin the garment
        does not cover (a few tenths of a millimetre can separate the two at a hem, less than the
        depth check) and the garment's but for its hems (the vertices of its open edges, where the
        pixels around one can show the skin just beneath, within the check's 3 mm, moving
        without the cloth's sway)."""
        skin, garment = self.plan.skin, self.plan.garment
        out = np.ones(len(skin.vertices) + (0 if garment is None else len(garment.mesh.vertices)), bool)
        if garment is not None:
            from simbench.generation.garment import _CLOTH
            from simbench.generation.textures import GARMENT_OF_GROUP

            clothed = np.array([GARMENT_OF_GROUP[b.group] in _CLOTH for b in self.plan.spec.bodies])
            out[np.unique(skin.faces[clothed[skin.face_part]])] = False
            edges, count = np.unique(_edges(garment.mesh.faces), axis=0, return_counts=True)
            out[len(skin.vertices) + np.unique(edges[count == 1])] = False
        return out

    def vertices_cam(self, t):
        v = self.subject.deformed(self.gt.qpos[t])
        if self.plan.garment_track is not None:
            v = np.concatenate([v, self.plan.garment_track[t]])
        return self.cam.world_to_cam(v)


@pytest.mark.render
@pytest.mark.parametrize("name", ["ci-arm-skinned", "ci-body-skinned"])
def test_flow_at_visible_vertices_is_their_skinned_motion(sequences, name):
    """Each mesh vertex (body or garment) seen at frame t-1 (the depth map at all four pixels
    around its projection within 3 mm of its depth) moves, by the flow sampled there, to its
    projection at t: median error < 0.02 px; each skin vertex < 0.1 px + 2 % of its motion
    (bilinear sampling across a face edge), each garment vertex < 0.3 px (the swaying cloth's
    motion, clipped per vertex, varies faster across a pixel than bilinear sampling follows)."""
    from simbench.sequence import load_flow

    truth = _SkinTruth(name, sequences[name])
    K = truth.cam.K
    n_skin = len(truth.plan.skin.vertices)
    errs, motions, cloth = [], [], []
    for t in range(1, FRAMES):
        flow = load_flow(sequences[name], t)
        _, parts, depth = _maps(sequences[name], t - 1)
        v0, v1 = truth.vertices_cam(t - 1), truth.vertices_cam(t)
        uv0, uv1 = project_cam(K, v0), project_cam(K, v1)
        h, w = depth.shape
        x0, y0 = np.floor(uv0[:, 0]).astype(int), np.floor(uv0[:, 1]).astype(int)
        inside = (x0 >= 0) & (y0 >= 0) & (x0 < w - 1) & (y0 < h - 1) & truth.candidates()
        x0, y0, k = x0[inside], y0[inside], np.flatnonzero(inside)
        quad = np.stack([depth[y0, x0], depth[y0, x0 + 1], depth[y0 + 1, x0], depth[y0 + 1, x0 + 1]], 1)
        seen = np.all(np.abs(quad - v0[k, 2:3]) < 0.003, axis=1) & np.all(
            np.stack([parts[y0, x0], parts[y0, x0 + 1], parts[y0 + 1, x0], parts[y0 + 1, x0 + 1]], 1) >= 0, axis=1)
        k, x0, y0 = k[seen], x0[seen], y0[seen]
        ax, ay = (uv0[k, 0] - x0)[:, None], (uv0[k, 1] - y0)[:, None]
        f = ((1 - ay) * ((1 - ax) * flow[y0, x0] + ax * flow[y0, x0 + 1])
             + ay * ((1 - ax) * flow[y0 + 1, x0] + ax * flow[y0 + 1, x0 + 1]))
        motion = uv1[k] - uv0[k]
        errs.append(np.linalg.norm(f - motion, axis=1))
        motions.append(np.linalg.norm(motion, axis=1))
        cloth.append(k >= n_skin)
    errs, motions, cloth = np.concatenate(errs), np.concatenate(motions), np.concatenate(cloth)
    assert errs.size > 500 and np.sum(motions > 0.5) > 200
    assert np.median(errs) < 0.02, np.median(errs)
    skin = ~cloth
    assert skin.sum() > 100 and np.all(errs[skin] < 0.1 + 0.02 * motions[skin]), np.max(errs[skin] - 0.02 * motions[skin])
    assert np.all(errs[cloth] < 0.3), errs[cloth].max()
    assert cloth.any() == (name == "ci-body-skinned")


@pytest.mark.render
@pytest.mark.parametrize("name", ["ci-arm-skinned", "ci-body-skinned"])
def test_warping_by_the_flow_reproduces_the_next_frame(sequences, name):
    """Frame t sampled at x + flow(x) reproduces frame t-1 on subject pixels whose destination
    lies well inside the subject at t (2 px in from its silhouette): the true flow's mean absolute error is below 0.5 of the unwarped
    frame's and, on ci-arm-skinned (stripes), below the flow scaled by 0.8 or 1.2; on
    ci-body-skinned, where the pivoting torso's shading stays with the lights and the fine plaid
    aliases at 320x240, below 0.75 of the unwarped frame's (tests/test_gt_flow.py measures the same
    for the geoms subject: appearance there moves at about 0.8 of the surface's speed)."""
    import cv2

    from simbench.sequence import load_flow

    seq = sequences[name]
    err = {s: [] for s in (0.0, 0.8, 1.0, 1.2)}
    for t in range(2, FRAMES):
        flow = load_flow(seq, t)
        mask0, _, d0 = _maps(seq, t - 1)
        mask1, _, d1 = _maps(seq, t)
        h, w = d0.shape
        gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        mx, my = gx + flow[..., 0], gy + flow[..., 1]
        inner = cv2.erode(mask1.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(np.float32)
        dest = cv2.remap(inner, mx, my, cv2.INTER_NEAREST, borderValue=0) > 0
        ok = mask0 & dest & (np.linalg.norm(flow, axis=2) > 0.5)
        prev = _frame(seq, t - 1)
        cur = _frame(seq, t)
        for s in err:
            warped = cv2.remap(cur, gx + s * flow[..., 0], gy + s * flow[..., 1], cv2.INTER_LINEAR)
            err[s].append(np.abs(warped - prev).mean(axis=2)[ok])
    mean = {s: float(np.concatenate(v).mean()) for s, v in err.items()}
    assert np.concatenate(err[1.0]).size > 500
    if name == "ci-arm-skinned":
        assert mean[1.0] < 0.5 * mean[0.0], mean
        assert mean[1.0] < min(mean[0.8], mean[1.2]), mean
    else:
        assert mean[1.0] < 0.75 * mean[0.0], mean


def _frame(seq_dir, t):
    import cv2

    return cv2.imread(str(seq_dir / "frames" / f"{t:06d}.png")).astype(np.float32)


@pytest.mark.render
def test_the_trackers_true_model_covers_the_geoms_subject_but_not_the_skinned_one(sequences):
    """simbench bench subject's model IoU: the tracker's superquadric model of the true
    proportions at the true pose matches the geoms subject's mask (its own model family: IoU > 0.97)
    and misses the skinned one's by more (IoU at least 0.05 lower)."""
    from simbench.benchmarks.subject import model_iou
    from simbench.sequence import load_ground_truth
    from tracker.body_model import BodyModel

    ious = {}
    for name in ("ci-arm", "ci-arm-skinned"):
        model = BodyModel(skeleton("arm8"), load_ground_truth(sequences[name]).proportions())
        ious[name] = model_iou(sequences[name], model, stride=4)
    assert ious["ci-arm"] > 0.97, ious
    assert ious["ci-arm-skinned"] < ious["ci-arm"] - 0.05, ious


@pytest.mark.render
def test_culling_what_the_garment_covers_changes_only_skin_that_poked_through_it(monkeypatch):
    """ci-body-skinned seed 1, 12 frames, rendered as generated (the skin the garment covers and its
    inner side away from the hems not drawn, simbench.generation.skin_render) and with every face
    drawn (both sides of the garment). The renders differ only at pixels where the full mesh shows
    an undrawn face (within a pixel: GL's and the rasteriser's tie rules differ at edges), and at
    every such pixel of undrawn skin the garment lies behind it, facing the camera: skin that pokes
    out through the cloth, not skin seen through an opening."""
    import cv2

    from simbench.generation import skin_render
    from simbench.generation.generate import build_renderer, plan_sequence

    scene = load_scene("ci-body-skinned")
    scene = dataclasses.replace(scene, sequence=dataclasses.replace(scene.sequence, duration_s=FRAMES / scene.sequence.fps))
    plan = plan_sequence(scene, 1)

    def frames(renderer):
        return [renderer.render(plan.kin.geom_pos[t], plan.kin.geom_rot[t], parts=True, garment=plan.garment_track[t])
                for t in range(plan.qpos.shape[0])]

    culled = build_renderer(plan)
    assert 0 < np.count_nonzero(~culled.drawn) < culled.closed_faces
    shown = frames(culled)
    monkeypatch.setattr(skin_render, "HIDDEN_SKIN_M", np.inf)
    monkeypatch.setattr(skin_render, "INNER_SIDE_M", np.inf)
    full = build_renderer(plan)
    assert full.drawn.all()
    reference = frames(full)
    cam, faces, body = plan.camera, culled.faces, culled.closed_faces
    changed = outside = 0
    for a, b in zip(shown, reference):
        tri, z = rasterize(b.vertices_cam, faces, cam.K, cam.image_size, 1e-3)
        uv = project_cam(cam.K, b.vertices_cam)
        f = faces[np.maximum(tri, 0)]
        p0, p1, p2 = uv[f[..., 0]], uv[f[..., 1]], uv[f[..., 2]]
        # Counter-clockwise from outside is clockwise on screen (image y points down).
        front = ((p1[..., 0] - p0[..., 0]) * (p2[..., 1] - p0[..., 1])
                 - (p2[..., 0] - p0[..., 0]) * (p1[..., 1] - p0[..., 1])) < 0
        k = np.maximum(tri, 0)
        skin = (tri >= 0) & ~culled.drawn[k]
        inner = (tri >= 0) & (k >= body) & ~front & ~culled.inside_out[k]
        near = cv2.dilate((skin | inner).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        diff = (a.rgb != b.rgb).any(axis=2)
        changed += diff.sum()
        outside += (diff & ~near).sum()
        cloth, cz = rasterize(b.vertices_cam, faces[body:], cam.K, cam.image_size, 1e-3)
        ys, xs = np.nonzero(skin)
        behind = (cloth[ys, xs] >= 0) & (cz[ys, xs] > z[ys, xs])
        g = faces[body:][np.maximum(cloth[ys, xs], 0)]
        q0, q1, q2 = uv[g[:, 0]], uv[g[:, 1]], uv[g[:, 2]]
        facing = ((q1[:, 0] - q0[:, 0]) * (q2[:, 1] - q0[:, 1]) - (q2[:, 0] - q0[:, 0]) * (q1[:, 1] - q0[:, 1])) < 0
        assert np.count_nonzero(behind & facing) == len(ys)
    assert changed > 0 and outside <= 0.05 * changed, (changed, outside)
